"""protocol/pymavlink_dialect.py: pymavlink's stock mavlogdump.py decodes every message of our
dialect with --dialect vamex (and shows them as UNKNOWN_<id> without it)."""
import subprocess
import sys
from pathlib import Path

from protocol import mavlink_vamex as mv
from protocol import pymavlink_dialect
from protocol.tlog import TlogWriter

MAVLOGDUMP = Path(sys.executable).parent / "mavlogdump.py"
# the vamex.xml messages: ours (61000-61099) and ESC_STATUS (291, common.xml's, not in pymavlink's)
OURS = [mv.MAVLINK_MSG_ID_ESC_STATUS] + sorted(i for i, cls in mv.mavlink_map.items() if i >= 61000)


def _tlog(path: Path) -> list[str]:
    """A tlog holding one message of each of our own types and a HEARTBEAT; their names."""
    mav = mv.MAVLink(None, srcSystem=1, srcComponent=1)
    names = []
    with TlogWriter(path) as log:
        for msg_id in OURS:
            cls = mv.mavlink_map[msg_id]
            args = [b"" if t.startswith("char") else ([0] * n if n else 0)
                    for t, n in zip(cls.fieldtypes, [cls.array_lengths[cls.ordered_fieldnames.index(f)]
                                                     for f in cls.fieldnames])]
            log.write_frame(cls(*args).pack(mav), 1_700_000_000_000_000)
            mav.seq = (mav.seq + 1) % 256
            names.append(cls.msgname)
        log.write_frame(mv.MAVLink_heartbeat_message(2, 12, 0, 0, 4, 3).pack(mav), 1_700_000_000_000_000)
    return names


def _dump(path: Path, *args: str) -> str:
    r = subprocess.run([sys.executable, str(MAVLOGDUMP), *args, str(path)], capture_output=True, text=True, timeout=120)
    assert r.returncode == 0, r.stderr
    return r.stdout


def test_mavlogdump_decodes_our_messages_with_the_installed_dialect(tmp_path):
    pymavlink_dialect.install()                      # idempotent; scripts/setup.sh runs it too
    assert pymavlink_dialect.current() and pymavlink_dialect.main(["check"]) == 0
    assert pymavlink_dialect.install() == []         # nothing to rewrite when current
    path = tmp_path / "flight.tlog"
    names = _tlog(path)
    assert names == ["ESC_STATUS", "ROPE_STATE", "BEACON_RANGES", "ROPE_SENSOR", "SENSOR_STEP", "HIL_ACTUATOR_SCALE"]
    out = _dump(path, "--dialect", "vamex")
    for name in names + ["HEARTBEAT"]:
        assert f"{name} {{" in out, (name, out)
    assert "UNKNOWN" not in out
    # the stock default dialect: what a user without it sees
    stock = _dump(path)
    assert "UNKNOWN_61000" in stock and "UNKNOWN_291" in stock


def test_a_stale_copy_is_rewritten(tmp_path):
    pymavlink_dialect.install()
    target = pymavlink_dialect.targets()[0]
    good = target.read_bytes()
    try:
        target.write_bytes(b"# stale\n")
        assert not pymavlink_dialect.current() and pymavlink_dialect.main(["check"]) == 1
        assert target in pymavlink_dialect.install()
        assert target.read_bytes() == good and pymavlink_dialect.current()
    finally:
        if target.read_bytes() != good:
            target.write_bytes(good)
    assert pymavlink_dialect.main(["bogus"]) == 2
