import os
import signal
import struct
import subprocess
import sys
import textwrap
from pathlib import Path

import pytest
from pymavlink import mavutil

from protocol import mavlink_vamex as mv
from protocol.frames import RxCounters
from protocol.tlog import TlogWriter, read_tlog, use_with_pymavlink

ROOT = Path(__file__).resolve().parent.parent
T0 = 1_765_000_000_000_000  # a wall-clock time in us (Dec 2025)


def frames():
    mav = mv.MAVLink(None, srcSystem=1, srcComponent=1)
    hb = mv.MAVLink_heartbeat_message(mv.MAV_TYPE_HEXAROTOR, mv.MAV_AUTOPILOT_GENERIC, 0, 0, mv.MAV_STATE_ACTIVE, 3)
    out = []
    for k in range(3):
        out.append(hb.pack(mav))
        out.append(mv.MAVLink_rope_state_message(1000 * k, 0.5, 0, -19.5, 0, 0, 0.25, 19.5, 1.0, 1.5, 0.0).pack(mav))
        mav.seq += 1
    return out


def write_sample(path: Path) -> list[bytes]:
    fs = frames()
    with TlogWriter(path) as w:
        w.write(fs[0] + fs[1], timestamp_us=T0)  # what one send() carried: one record per frame
        for k, f in enumerate(fs[2:]):
            w.write_frame(f, timestamp_us=T0 + 1000 * (k + 1))
    return fs


def test_record_layout_is_big_endian_us_then_frame(tmp_path):
    path = tmp_path / "a.tlog"
    fs = write_sample(path)
    data = path.read_bytes()
    assert data[:8] == struct.pack(">Q", T0)
    assert data[8 : 8 + len(fs[0])] == fs[0]
    assert len(data) == 8 * len(fs) + sum(map(len, fs))


def test_own_reader_yields_timestamps_and_messages(tmp_path):
    path = tmp_path / "a.tlog"
    write_sample(path)
    got = [(t, m.get_type()) for t, m in read_tlog(path)]
    assert got[:3] == [(T0, "HEARTBEAT"), (T0, "ROPE_STATE"), (T0 + 1000, "HEARTBEAT")]
    assert len(got) == 6
    ropes = [m for _, m in read_tlog(path) if m.get_type() == "ROPE_STATE"]
    assert [m.time_usec for m in ropes] == [0, 1000, 2000] and ropes[0].z == -19.5


@pytest.fixture
def restore_pymavlink_dialect():
    before = mavutil.current_dialect
    yield
    mavutil.set_dialect(before)


def read_with_pymavlink(path: Path, dialect: str) -> list:
    conn = mavutil.mavlink_connection(str(path), dialect=dialect)
    out = []
    try:
        for _ in range(100):
            m = conn.recv_msg()
            if m is None:
                break
            out.append(m)
    finally:
        conn.close()
    return out


def test_pymavlink_reads_common_messages_of_our_tlog(tmp_path, monkeypatch, restore_pymavlink_dialect):
    monkeypatch.setenv("MAVLINK20", "1")
    path = tmp_path / "a.tlog"
    write_sample(path)
    msgs = read_with_pymavlink(path, "common")
    assert [m.get_type() for m in msgs] == ["HEARTBEAT", "UNKNOWN_61000"] * 3  # stock dialect lacks ROPE_STATE
    assert msgs[0]._timestamp == pytest.approx(T0 * 1e-6)
    assert msgs[2]._timestamp == pytest.approx((T0 + 1000) * 1e-6)
    assert msgs[0].type == mv.MAV_TYPE_HEXAROTOR


def test_pymavlink_reads_rope_state_with_the_vamex_dialect(tmp_path, monkeypatch, restore_pymavlink_dialect):
    monkeypatch.setenv("MAVLINK20", "1")
    path = tmp_path / "a.tlog"
    write_sample(path)
    use_with_pymavlink()
    msgs = read_with_pymavlink(path, "vamex")
    assert [m.get_type() for m in msgs] == ["HEARTBEAT", "ROPE_STATE"] * 3
    assert [m.time_usec for m in msgs if m.get_type() == "ROPE_STATE"] == [0, 1000, 2000]
    assert msgs[1].length == 19.5 and msgs[1]._timestamp == pytest.approx(T0 * 1e-6)


def test_truncated_last_record_ends_reading_cleanly(tmp_path):
    path = tmp_path / "a.tlog"
    write_sample(path)
    data = path.read_bytes()
    path.write_bytes(data[:-5])
    counters = RxCounters()
    assert len(list(read_tlog(path, counters))) == 5
    assert counters.rx_truncated == 1


def test_corrupt_record_is_skipped_and_counted(tmp_path):
    path = tmp_path / "a.tlog"
    fs = write_sample(path)
    data = bytearray(path.read_bytes())
    data[8 + 12] ^= 0xFF  # payload byte of the first frame
    path.write_bytes(bytes(data))
    counters = RxCounters()
    assert [m.get_type() for _, m in read_tlog(path, counters)][:1] == ["ROPE_STATE"]
    assert counters.rx_bad_crc == 1 and len(fs) == 6


def test_sigkill_loses_no_record_already_written(tmp_path):
    path = tmp_path / "killed.tlog"
    child = textwrap.dedent(
        f"""
        import sys, time
        sys.path.insert(0, {str(ROOT)!r})
        from protocol import mavlink_vamex as mv
        from protocol.tlog import TlogWriter
        mav = mv.MAVLink(None, 1, 1)
        w = TlogWriter({str(path)!r})
        for k in range(50):
            w.write_frame(mv.MAVLink_rope_state_message(k, 0, 0, -20, 0, 0, 0, 20, 1, 1.5, 0).pack(mav), k)
        print("written", flush=True)
        time.sleep(60)
        """
    )
    proc = subprocess.Popen([sys.executable, "-c", child], stdout=subprocess.PIPE, text=True)
    try:
        assert proc.stdout.readline().strip() == "written"
        os.kill(proc.pid, signal.SIGKILL)
        proc.wait(timeout=10)
    finally:
        if proc.poll() is None:
            proc.kill()
            proc.wait(timeout=10)
    got = [(t, m.time_usec) for t, m in read_tlog(path)]
    assert got == [(k, k) for k in range(50)]
