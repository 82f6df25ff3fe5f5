"""Vehicle files: a missing key, a wrong type or a non-physical value is a clear error."""
import re

import pytest

from simulator.params import DEFAULT_VEHICLE, ParameterError, load_vehicle

TEXT = DEFAULT_VEHICLE.read_text()


def _write(tmp_path, text):
    f = tmp_path / "bad.toml"
    f.write_text(text)
    return f


def test_default_file_loads():
    vp = load_vehicle()
    assert vp.multicopter.mass_kg == 2.317
    assert vp.multicopter.rotor_spin == (1, -1, 1, -1, 1, -1)
    assert len(vp.contact.legs_body_m) == 4


@pytest.mark.parametrize("old, new, key, why", [
    ("mass_kg = 2.317", "", "multicopter.mass_kg", "missing"),
    ("mass_kg = 2.317", "mass_kg = -2.317", "multicopter.mass_kg", "non-physical"),
    ("volume_m3 = 5.51", "volume_m3 = 0.0", "balloon.volume_m3", "non-physical"),
    ("volume_m3 = 5.51", 'volume_m3 = "big"', "balloon.volume_m3", "expected a number"),
    ("inertia_kg_m2 = [0.131, 0.131, 0.261]", "inertia_kg_m2 = [0.131, 0.131]",
     "multicopter.inertia_kg_m2", "expected a list of 3"),
    ("rotor_spin = [1, -1, 1, -1, 1, -1]", "rotor_spin = [1, -1, 1, -1, 1, 2]",
     "multicopter.rotor_spin[5]", "non-physical"),
    ("stiffness_N_m = 0.5", "stiffness_N_m = nan", "rope.stiffness_N_m", "not finite"),
    ("eta = 1.1821", "eta = 0.9", "atmosphere.lower.eta", "non-physical"),
    ("rpm_max = 6000.0", "rpm_max = true", "propulsion.rpm_max", "expected a number"),
])
def test_bad_value_names_file_and_key(tmp_path, old, new, key, why):
    assert old in TEXT
    f = _write(tmp_path, TEXT.replace(old, new, 1))
    with pytest.raises(ParameterError) as e:
        load_vehicle(f)
    msg = str(e.value)
    assert str(f) in msg
    assert f"'{key}'" in msg
    assert why in msg


def test_not_toml(tmp_path):
    f = _write(tmp_path, "this is = = not toml")
    with pytest.raises(ParameterError, match=re.escape(str(f)) + ".*not valid TOML"):
        load_vehicle(f)


def test_missing_file(tmp_path):
    with pytest.raises(ParameterError, match="file not found"):
        load_vehicle(tmp_path / "nope.toml")


def test_params_are_frozen():
    vp = load_vehicle()
    with pytest.raises(AttributeError):
        vp.multicopter.mass_kg = 3.0
