import re
import subprocess
import sys
from pathlib import Path

from protocol import mavlink_vamex as mv

ROOT = Path(__file__).resolve().parent.parent
DIALECT_DIR = ROOT / "protocol" / "dialect"


def test_committed_module_is_what_the_generator_produces(tmp_path):
    out = tmp_path / "regenerated.py"
    subprocess.run(
        [sys.executable, str(ROOT / "scripts" / "gen_dialect.py"), "--output", str(out)],
        check=True,
        capture_output=True,
        timeout=60,
    )
    committed = (ROOT / "protocol" / "mavlink_vamex.py").read_bytes()
    assert out.read_bytes() == committed, "protocol/mavlink_vamex.py is stale: run scripts/gen_dialect.py"
    text = committed.decode()
    assert str(tmp_path) not in text and str(DIALECT_DIR) not in text  # nothing machine-specific


def test_rope_state_id_collides_with_no_definition_shipped_with_pymavlink():
    import pymavlink

    ids: dict[int, set[str]] = {}
    for xml in Path(pymavlink.__file__).parent.joinpath("dialects").rglob("*.xml"):
        for msg_id in re.findall(r'<message id="(\d+)"', xml.read_text(encoding="utf-8", errors="replace")):
            ids.setdefault(int(msg_id), set()).add(xml.name)
    assert mv.MAVLINK_MSG_ID_ROPE_STATE == 61000
    assert 61000 not in ids
    assert not any(61000 <= i <= 61099 for i in ids)  # the whole range we claim is free


def test_rope_state_fields_units_and_wire_types():
    cls = mv.MAVLink_rope_state_message
    assert cls.fieldnames == ["time_usec", "x", "y", "z", "vx", "vy", "vz", "length", "tension", "gamma", "chi"]
    assert cls.fieldtypes == ["uint64_t"] + ["float"] * 10
    units = cls.fieldunits_by_name
    assert units["time_usec"] == "us" and units["x"] == "m" and units["vz"] == "m/s"
    assert units["tension"] == "N" and units["gamma"] == "rad" and units["chi"] == "rad"
    assert mv.WIRE_PROTOCOL_VERSION == "2.0"


def _parse_all(data: bytes):
    parser = mv.MAVLink(None)
    return parser.parse_buffer(data) or []


def test_rope_state_pack_parse_round_trip():
    sender = mv.MAVLink(None, srcSystem=1, srcComponent=1)
    msg = mv.MAVLink_rope_state_message(123456789, 0.5, -0.25, -19.5, 0.125, 2.0, -3.0, 19.75, 1.5, 1.25, -0.75)
    frame = msg.pack(sender)
    assert frame[0] == mv.PROTOCOL_MARKER_V2
    assert frame[7] | frame[8] << 8 | frame[9] << 16 == 61000  # 24-bit message id in the v2 header
    (got,) = _parse_all(frame)
    assert got.get_type() == "ROPE_STATE"
    for name, value in zip(msg.fieldnames, (123456789, 0.5, -0.25, -19.5, 0.125, 2.0, -3.0, 19.75, 1.5, 1.25, -0.75)):
        assert getattr(got, name) == value  # all exactly representable in float32


def test_hil_state_quaternion_pack_parse_round_trip():
    sender = mv.MAVLink(None, srcSystem=1, srcComponent=1)
    q = [0.5, -0.5, 0.5, 0.5]
    msg = mv.MAVLink_hil_state_quaternion_message(
        10_000, q, 0.25, -0.5, 1.0, -140350000, -585000000, -4906000, 300, -300, 100, 0, 450, 12, -34, -1000
    )
    (got,) = _parse_all(msg.pack(sender))
    assert got.get_type() == "HIL_STATE_QUATERNION"
    assert list(got.attitude_quaternion) == q
    assert (got.lat, got.lon, got.alt, got.vx, got.vy, got.vz) == (-140350000, -585000000, -4906000, 300, -300, 100)
    assert (got.true_airspeed, got.xacc, got.yacc, got.zacc) == (450, 12, -34, -1000)
    assert (got.rollspeed, got.pitchspeed, got.yawspeed) == (0.25, -0.5, 1.0)


def test_xml_copies_of_common_definitions_are_present_for_offline_generation():
    for name in ("vamex.xml", "common.xml", "standard.xml", "minimal.xml"):
        assert (DIALECT_DIR / name).is_file()
    assert "<include>common.xml</include>" in (DIALECT_DIR / "vamex.xml").read_text()
