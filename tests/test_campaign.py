"""vamex-campaign's pieces without a cluster: the campaign file, the sampling, the inputs, one
flight's row (an error too), the store's parts and deduplication, the statistics."""
import json
import math
import tomllib
from pathlib import Path

import numpy as np
import pyarrow.parquet as pq
import pytest

from campaign import inputs as I
from campaign.engine import make_row, run_meta
from campaign.flight import FIGURES, fly
from campaign.sampling import Distribution, draw, uniforms
from campaign.spec import CampaignError, load_campaign
from campaign.stats import flights_for_lower_bound, spearman, wilson
from campaign.store import Store, StoreError, read_results
from campaign.tomlwrite import dumps
from simulator.params import DEFAULT_VEHICLE, load_vehicle

ROOT = Path(__file__).resolve().parent.parent

BASE = """
[campaign]
name = "unit"
configurations = ["none", "pca"]
samples = 6
seed = 7
t_end_s = 2.0

[dispersion]
"vehicle.multicopter.mass_kg" = { dist = "normal", sd_rel = 0.02, low = 2.2, high = 2.45 }
"vehicle.multicopter.inertia_kg_m2.2" = { dist = "uniform", rel = 0.1 }
"wind.speed_m_s" = { dist = "uniform", low = 0.0, high = 3.0 }
"wind.toward_deg" = { dist = "uniform", low = 0.0, high = 360.0 }
"wind.turbulence" = { dist = "choice", values = [true, false], weights = [0, 1] }
"""


def write(tmp_path, text, name="c.toml"):
    p = tmp_path / name
    p.write_text(text)
    return p


def test_campaign_file_flights_and_seed(tmp_path):
    spec = load_campaign(write(tmp_path, BASE))
    flights = spec.flights()
    assert len(flights) == 12 and len({f["id"] for f in flights}) == 12
    # every configuration flies the same draws and seeds (common random numbers)
    a = [f for f in flights if f["mode"] == "none"]
    b = [f for f in flights if f["mode"] == "pca"]
    assert [f["inputs"] for f in a] == [f["inputs"] for f in b] and [f["seed"] for f in a] == [f["seed"] for f in b]
    masses = [f["inputs"]["vehicle.multicopter.mass_kg"] for f in a]
    assert all(2.2 <= m <= 2.45 for m in masses) and len(set(masses)) == 6
    assert all(f["inputs"]["wind.turbulence"] is False for f in flights)     # weight 0 never drawn
    # the same seed draws the same, another seed other values
    assert load_campaign(write(tmp_path, BASE, "d.toml")).flights() == flights
    other = load_campaign(write(tmp_path, BASE.replace("seed = 7", "seed = 8"), "e.toml")).flights()
    assert [f["inputs"] for f in other] != [f["inputs"] for f in flights]


def test_draws_do_not_depend_on_the_number_of_samples_or_other_inputs():
    d = {"x": Distribution("uniform", low=0, high=1), "y": Distribution("normal", mean=5, sd=1)}
    few, many = draw(d, 5, 3), draw(d, 50, 3)
    assert many[:5] == few
    assert [r["y"] for r in draw({"y": d["y"]}, 5, 3)] == [r["y"] for r in few]


def test_latin_hypercube_has_one_sample_per_stratum():
    u = uniforms(["a", "b"], 40, seed=1, sampling="lhs")
    for j in range(2):
        assert sorted(np.floor(u[:, j] * 40).astype(int)) == list(range(40))
    assert np.array_equal(u, uniforms(["a", "b"], 40, seed=1, sampling="lhs"))


def test_distributions_match_their_laws():
    n = 4000
    x = [r["v"] for r in draw({"v": Distribution("normal", mean=2.0, sd=0.5)}, n, 11, "lhs")]
    assert abs(np.mean(x) - 2.0) < 0.01 and abs(np.std(x) - 0.5) < 0.01
    t = [Distribution("normal", mean=0, sd=1, low=-0.5, high=2.0).value(u) for u in np.linspace(0.001, 0.999, 99)]
    assert min(t) >= -0.5 and max(t) <= 2.0
    c = Distribution("choice", values=("a", "b", "c"), weights=(1.0, 2.0, 1.0))
    got = [c.value(u) for u in (np.arange(1000) + 0.5) / 1000]
    assert got.count("b") == 500 and got.count("a") == 250


@pytest.mark.parametrize("broken, key", [
    ('"vehicle.multicopter.mass" = { dist = "normal", sd = 0.1 }', 'dispersion."vehicle.multicopter.mass"'),
    ('"vehicle.multicopter.mass_kg" = { dist = "gauss", sd = 0.1 }', 'dispersion."vehicle.multicopter.mass_kg".dist'),
    ('"vehicle.multicopter.mass_kg" = { dist = "normal", sigma = 0.1 }', 'dispersion."vehicle.multicopter.mass_kg".sigma'),
    ('"vehicle.multicopter.mass_kg" = { dist = "uniform", low = 3.0, high = 2.0 }', 'dispersion."vehicle.multicopter.mass_kg".high'),
    ('"vehicle.multicopter.inertia_kg_m2" = { dist = "uniform", rel = 0.1 }', 'dispersion."vehicle.multicopter.inertia_kg_m2"'),
    ('"wind.gusty" = { dist = "uniform", low = 0.0, high = 1.0 }', 'dispersion."wind.gusty"'),
    ('"wind.turbulence" = { dist = "uniform", low = 0.0, high = 1.0 }', 'dispersion."wind.turbulence"'),
    ('"wind.seed" = { dist = "choice", values = [1.5] }', 'dispersion."wind.seed"'),
])
def test_a_broken_dispersion_names_its_key(tmp_path, broken, key):
    text = BASE.split("[dispersion]")[0] + "[dispersion]\n" + broken + "\n"
    with pytest.raises(CampaignError) as e:
        load_campaign(write(tmp_path, text))
    assert f"key '{key}'" in str(e.value) and "c.toml" in str(e.value)


@pytest.mark.parametrize("old, new, key", [
    ('samples = 6', 'samples = -1', "campaign.samples"),
    ('samples = 6', 'sampels = 6', "campaign.sampels"),
    ('configurations = ["none", "pca"]', 'configurations = ["none", "lqr"]', "campaign.configurations"),
    ('t_end_s = 2.0', 't_end_s = 2.0\ncontrol_rate_hz = 300.0', "campaign.control_rate_hz"),
    ('t_end_s = 2.0', 't_end_s = 2.0\nmission = "nowhere.plan"', "campaign.mission"),
    ('[dispersion]', '[wind]\nsteady_ned_m_s = [1.0, 2.0]\n[dispersion]', "wind"),
    ('[dispersion]', '[[sweep]]\naxes = { "wind.speed_m_s" = [] }\n[dispersion]', 'sweep[0].axes."wind.speed_m_s"'),
])
def test_a_broken_campaign_table_names_its_key(tmp_path, old, new, key):
    with pytest.raises(CampaignError) as e:
        load_campaign(write(tmp_path, BASE.replace(old, new)))
    assert f"key '{key}'" in str(e.value)


def test_not_toml_is_a_clear_error(tmp_path):
    with pytest.raises(CampaignError, match="not valid TOML"):
        load_campaign(write(tmp_path, "[campaign\nname="))


def test_inputs_reach_the_vehicle_file_and_the_wind():
    tree = tomllib.loads(DEFAULT_VEHICLE.read_text())
    wind = I.wind_dict()
    t2, w2, opts, scen = I.apply({"vehicle.rope.stiffness_N_m": 0.61, "vehicle.multicopter.inertia_kg_m2.1": 0.2,
                                  "wind.speed_m_s": 2.0, "wind.toward_deg": 90.0, "flight.sensor_seed": 5}, tree, wind)
    assert tree["rope"]["stiffness_N_m"] == 0.5            # the base is not touched
    assert np.allclose(w2["steady_ned_m_s"], [0.0, 2.0, 0.0], atol=1e-12) and opts == {"sensor_seed": 5}
    # the dispersed tree written as TOML reads back as a valid vehicle with those values
    import tempfile
    with tempfile.NamedTemporaryFile("w", suffix=".toml", delete=False) as fh:
        fh.write(dumps(t2))
    vp = load_vehicle(fh.name)
    assert vp.rope.stiffness_N_m == 0.61 and vp.multicopter.inertia_kg_m2 == (0.131, 0.2, 0.261)
    assert load_vehicle(DEFAULT_VEHICLE).balloon == vp.balloon
    with pytest.raises(I.InputError, match="wind.speed_m_s"):
        I.apply({"wind.speed_m_s": -1.0}, tree, wind)


def _run_and_flights(tmp_path, extra=""):
    spec = load_campaign(write(tmp_path, BASE.replace("samples = 6", "samples = 2") + extra))
    return spec, run_meta(spec), spec.flights()


def test_a_flight_row_and_a_flight_that_raises(tmp_path):
    spec, run_, flights = _run_and_flights(tmp_path)
    row = fly(run_, flights[0])
    assert row["status"] == "ok" and row["id"] == flights[0]["id"]
    assert 0.0 < row["min_gamma_deg"] <= 90.0 and row["lost"] is False
    assert len(row["gamma_t"]) == 5 and min(row["gamma_t"]) == pytest.approx(row["min_gamma_deg"], abs=1e-4)
    again = fly(run_, flights[0])                 # deterministic: the same row again
    assert {k: again[k] for k in FIGURES} == {k: row[k] for k in FIGURES} and again["gamma_t"] == row["gamma_t"]
    # a non-physical rope stiffness: the vehicle file's own check raises; the flight is an error row
    bad = dict(flights[1], inputs={**flights[1]["inputs"], "vehicle.rope.stiffness_N_m": -0.5})
    err = fly(run_, bad)
    assert err["status"] == "error" and "rope.stiffness_N_m" in err["error"] and "dispersed vehicle file" in err["error"]
    assert "min_gamma_deg" not in err


def test_store_parts_resume_and_dedup(tmp_path):
    spec, run_, flights = _run_and_flights(tmp_path)
    types = Store.input_types(flights)
    out = tmp_path / "r.parquet"
    store = Store(out, run_["digest"], len(flights), types)
    assert store.open(resume=False) == set()
    fake = {"status": "ok", "error": "", "gamma_t": [1.0], "wall_s": 0.1, "worker": "w",
            "min_gamma_deg": 50.0, "lost": False, "success": True}
    rows = [make_row(run_, f, {**fake, "id": f["id"]}, types) for f in flights]
    store.write_part(rows[:2])
    store.write_part(rows[1:3])                  # a doubled row (as a careless retry would write)
    (store.parts / ".tmp-part-cut.parquet").write_bytes(b"PAR1 cut short")
    with pytest.raises(StoreError, match="--resume"):
        Store(out, run_["digest"], len(flights), types).open(resume=False)
    with pytest.raises(StoreError, match="another campaign"):
        Store(out, "0" * 16, len(flights), types).open(resume=True)
    again = Store(out, run_["digest"], len(flights), types)
    assert again.open(resume=True) == {f["id"] for f in flights[:3]}
    assert not list(store.parts.glob(".tmp-*"))
    assert read_results(out).num_rows == 3       # unfinished: the parts, deduplicated
    again.write_part(rows[3:])
    t = again.consolidate()
    assert t.column("id").to_pylist() == [f["id"] for f in flights] and not store.parts.exists()
    assert pq.read_table(out).num_rows == len(flights)
    assert json.loads(t.schema.metadata[b"vamex.inputs"]) == list(types)


def test_wilson_and_spearman():
    lo, hi = wilson(100, 100)
    assert lo == pytest.approx(0.963, abs=5e-4) and hi == 1.0
    lo, hi = wilson(50, 100)                      # the textbook value 0.404 - 0.596
    assert lo == pytest.approx(0.4038, abs=1e-3) and hi == pytest.approx(0.5962, abs=1e-3)
    assert flights_for_lower_bound(0.99) in range(375, 390)
    x = np.arange(20.0)
    assert spearman(x, x ** 3) == pytest.approx(1.0) and spearman(x, -np.exp(x)) == pytest.approx(-1.0)
    assert spearman([1, 2, 2, 3], [1, 2, 3, 4]) == pytest.approx(0.9487, abs=1e-4)    # ties: average ranks
    assert math.isnan(spearman(x, np.ones(20)))


SCENARIO = """
[campaign]
name = "scen"
scenario = "{scenario}"
configurations = ["pca"]
samples = 2
seed = 3
t_end_s = 2.0

[dispersion]
"scenario.steady.direction_deg" = {{ dist = "uniform", low = 0.0, high = 360.0 }}
{extra}

[[sweep]]
label = "gust"
axes = {{ "scenario.gusts.0.amplitude_m_s" = [0.0, 4.0] }}
"""


def scenario_campaign(tmp_path, extra=""):
    sc = ROOT / "scenarios" / "melas_gusty.toml"
    return write(tmp_path, SCENARIO.format(scenario=sc, extra=extra))


def test_scenario_inputs_reach_the_flight_and_its_row_replays(tmp_path):
    from simulator.scenario import Scenario, load_scenario
    from campaign.flight import Files, resolve
    spec = load_campaign(scenario_campaign(tmp_path))
    run_ = run_meta(spec)
    assert run_["scenario"] == load_scenario(ROOT / "scenarios" / "melas_gusty.toml").to_dict()
    flights = spec.flights()
    f = flights[-1]
    cfg, _, _ = resolve(run_, f, Files.get(run_["files"], run_["mission_name"]))
    assert cfg.wind is None and isinstance(cfg.scenario, Scenario)
    assert cfg.scenario.gusts[0].amplitude_m_s == 4.0
    assert cfg.scenario.steady.direction_deg == f["inputs"]["scenario.steady.direction_deg"]
    assert cfg.scenario.turbulence.seed == f["seed"]             # the flight's own seed drives it
    # the dispersed scenario written as TOML (what vamex-sim --scenario reads) is the same scenario
    assert Scenario.from_dict(tomllib.loads(dumps(cfg.scenario.to_dict()))) == cfg.scenario
    row = fly(run_, f)
    assert row["status"] == "ok", row["error"]


@pytest.mark.parametrize("extra, key", [
    ('"scenario.gusts.5.amplitude_m_s" = { dist = "uniform", low = 0.0, high = 1.0 }', 'dispersion."scenario.gusts.5.amplitude_m_s"'),
    ('"scenario.steady.speed" = { dist = "uniform", low = 0.0, high = 1.0 }', 'dispersion."scenario.steady.speed"'),
    ('"scenario.steady.speed_m_s" = { dist = "uniform", low = -5.0, high = -1.0 }', 'dispersion."scenario.steady.speed_m_s"'),
    ('"wind.speed_m_s" = { dist = "uniform", low = 0.0, high = 1.0 }', 'dispersion."wind.speed_m_s"'),
])
def test_a_broken_scenario_input_names_its_key(tmp_path, extra, key):
    with pytest.raises(CampaignError) as e:
        load_campaign(scenario_campaign(tmp_path, extra))
    assert f"key '{key}'" in str(e.value)
