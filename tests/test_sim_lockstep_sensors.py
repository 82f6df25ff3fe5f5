"""vamex-sim's sensor messages on a real link (the closing rule of docs/processes.md, "Sensor
messages"): the real process, answered by the scripted stand-in of tests/test_sim_process.py.

Each step's sensor messages come before its HIL_STATE_QUATERNION + ROPE_STATE, in the closing
order, with the step's time_usec; a re-send repeats them byte for byte; runs are bit-identical
across runs, links and speeds; --sensors off sends none; and FrameAssembler rebuilds from the
wire the frames the suite gives in-process, to the wire's float32 rounding.
"""
from __future__ import annotations

import math
import shutil
import subprocess
import sys

import numpy as np
import pytest

from protocol import codec
from protocol import mavlink_vamex as mv
from protocol import sensor_frame as F
from protocol.sensor_messages import MESSAGE_BITS, FrameAssembler
from simulator.lockstep import Lockstep
from simulator.sensors import suite as SU
from simulator.sensors.suite import DEFAULT_DIR, SensorSuite

import test_sim_process as T

ORDER = ["HIL_SENSOR", "DISTANCE_SENSOR", "HIL_OPTICAL_FLOW", "BEACON_RANGES", "ROPE_SENSOR"]
SENSOR_TYPES = set(ORDER)
STEPS = 300                  # 1.2 s at 250 Hz


class Recorder(T.StandIn):
    """The stand-in, also keeping every message in arrival order."""

    def __init__(self, *a, **kw):
        super().__init__(*a, **kw)
        self.all: list = []

    def _take(self, msg) -> None:
        self.all.append(msg)
        super()._take(msg)


def fly(tmp_path, answer, *args, transport="udp", **kw):
    """T.fly with the recording stand-in."""
    orig = T.StandIn
    T.StandIn = Recorder
    try:
        return T.fly(tmp_path, answer, *args, transport=transport, **kw)
    finally:
        T.StandIn = orig


def sends(run):
    """Per received closing pair: (time_usec, [sensor messages since the previous pair])."""
    out, pending = [], []
    for m in run.fsw.all:
        kind = m.get_type()
        if kind in SENSOR_TYPES:
            pending.append(m)
        elif kind == "HIL_STATE_QUATERNION":
            out.append((m.time_usec, pending))
            pending = []
    return out


def stamp(m) -> int:
    return m.time_boot_ms * 1000 if m.get_type() == "DISTANCE_SENSOR" else m.time_usec


def payloads(run):
    """{time_usec: [payload bytes of its sensor messages]} of the first copy of every step."""
    got = {}
    for t, msgs in sends(run):
        got.setdefault(t, [bytes(m.get_msgbuf()[10:-2]) for m in msgs])
    return got


def assembled(run):
    fa = FrameAssembler()
    frames = [f for f in (fa.feed(m) for m in run.fsw.all) if f is not None]
    return np.array(frames), fa


def in_process_frames(seed=0, n=STEPS, **suite_kw):
    """The same run in one process: the stand-in's commands through the codec, the suite's frames."""
    suite = SensorSuite(T.P, seed, **suite_kw)
    ls = Lockstep(T.VP, period_us=T.PERIOD_US, p=T.P, sensors=suite)
    fsw = mv.MAVLink(None, srcSystem=1, srcComponent=1)
    frames = []
    for _ in range(n):
        frames.append(ls.frame.copy())
        c = T.controls(ls.t_us, T.reference_frac(ls.t_us))
        ls.handle(fsw.decode(bytearray(c.pack(fsw))))
        ls.step()
    return np.array(frames), ls


def assert_wire_equal(got, want):
    """Equal to the wire's rounding: float32 values (pressure in hPa), whole cm, whole us."""
    assert got.shape == want.shape
    assert np.array_equal(np.isnan(got), np.isnan(want))
    ok = ~np.isnan(want)
    np.testing.assert_allclose(got[ok], want[ok], rtol=2 ** -23, atol=1e-12)


@pytest.fixture(scope="module")
def reference(tmp_path_factory):
    run = fly(tmp_path_factory.mktemp("sensors"), T.answer_with(T.reference_frac))
    assert run.rc == 0, run.stderr
    return run


def test_each_step_sends_its_sensor_messages_first_in_the_closing_order(reference):
    steps = sends(reference)
    assert [t for t, _ in steps] == list(range(0, STEPS * T.PERIOD_US, T.PERIOD_US))
    counts = dict.fromkeys(ORDER, 0)
    for t, msgs in steps:
        kinds = [m.get_type() for m in msgs]
        assert kinds == [k for k in ORDER if k in kinds], (t, kinds)     # closing order, each once
        assert all(stamp(m) == t for m in msgs), t
        if t > 0:
            assert kinds[0] == "HIL_SENSOR" and msgs[0].fields_updated & codec.HIL_SENSOR_ACCEL_BITS
        for k in kinds:
            counts[k] += 1
    # every state is followed by its ROPE_STATE in the same send
    kinds = [m.get_type() for m in reference.fsw.all]
    assert all(kinds[i + 1] == "ROPE_STATE" for i, k in enumerate(kinds) if k == "HIL_STATE_QUATERNION")
    # own rates (the files'): one sample per period from t = 0 (the camera's from one period),
    # at the first step that ends at or after it; the altimeter sends only valid ranges
    suite = SensorSuite(T.P)
    period = dict(zip(("imu", "baro", "alt", "flow", "beacons", "rope"), suite.state[SU.T_CTL][SU.C_PERIOD:SU.C_PERIOD + 6]))
    last = (STEPS - 1) * T.PERIOD_US
    assert counts["ROPE_SENSOR"] == last // period["rope"] + 1
    assert counts["BEACON_RANGES"] == last // period["beacons"] + 1
    assert counts["HIL_OPTICAL_FLOW"] == last // period["flow"]
    assert counts["HIL_SENSOR"] == STEPS and 0 < counts["DISTANCE_SENSOR"] <= last // period["alt"] + 1
    baro = [t for t, msgs in steps if msgs and msgs[0].fields_updated & codec.HIL_SENSOR_PRESSURE_BIT]
    assert len(baro) == last // period["baro"] + 1 and baro[:3] == [0, 52000, 100000]
    s = reference.summary["sensors"]
    assert s["seed"] == 0 and all(s["enabled"].values()) and s["messages"] >= sum(counts.values())


def test_sensor_step_closes_the_sensor_messages_of_each_step_and_lists_them(reference):
    """SENSOR_STEP (61003) comes directly before each HIL_STATE_QUATERNION, with its time, and its
    bits and count are exactly the sensor messages sent for that step."""
    msgs = reference.fsw.all
    pending, n = 0, 0
    for i, m in enumerate(msgs):
        kind = m.get_type()
        if kind in SENSOR_TYPES:
            pending |= MESSAGE_BITS[m.get_msgId()]
        elif kind == "SENSOR_STEP":
            assert msgs[i + 1].get_type() == "HIL_STATE_QUATERNION" and msgs[i + 1].time_usec == m.time_usec
            assert (m.messages, m.count) == (pending, bin(pending).count("1")), m.time_usec
            pending, n = 0, n + 1
        elif kind == "HIL_STATE_QUATERNION":
            assert msgs[i - 1].get_type() == "SENSOR_STEP"
    assert n >= STEPS


def test_frame_assembler_rebuilds_the_in_process_frames_and_trajectory(reference):
    want, ls = in_process_frames()
    got, fa = assembled(reference)
    assert fa.counters.frames == STEPS and fa.counters.malformed == fa.counters.stale == 0
    assert_wire_equal(got, want)
    assert (got[1:, F.F_IMU_VALID] == 1).all() and (got[1:, F.F_IMU_DT] == 0.004).all()
    truth = ls.truth()
    np.testing.assert_array_equal(reference.truth["x"], truth["x"])


def test_resend_repeats_identical_sensor_messages_and_draws_nothing_new(tmp_path, reference):
    def answer(fsw, msg):
        if fsw.index(msg) in (0, 25, 50, 75) and fsw.first_sight(msg):
            return []                                          # lost: the simulator re-sends
        return [[T.controls(msg.time_usec, T.reference_frac(msg.time_usec))]]

    run = fly(tmp_path, answer)
    assert run.rc == 0, run.stderr
    # the four lost answers cost one re-send each; a loaded machine can delay another answer past
    # --resend 0.05 s too (clean-clone CI saw it): every re-send reached us, every copy identical
    steps = sends(run)
    assert run.summary["resends"] >= 4 and run.summary["resends"] == len(steps) - len({t for t, _ in steps})
    for k in (0, 25, 50, 75):
        copies = [msgs for t, msgs in steps if t == k * T.PERIOD_US]
        assert len(copies) >= 2 and len(copies[0]) >= 2
    for t in {t for t, _ in steps}:
        copies = [[bytes(m.get_msgbuf()[10:-2]) for m in msgs] for tt, msgs in steps if tt == t]
        assert all(c == copies[0] for c in copies)
    assert payloads(run) == payloads(reference)               # and every later step unchanged
    got, fa = assembled(run)
    assert fa.counters.duplicates > 0 and fa.counters.frames == STEPS
    assert np.array_equal(got, assembled(reference)[0], equal_nan=True)
    T.assert_same_trajectory(run.truth, reference.truth)


def test_bit_identical_across_runs_links_and_speeds(tmp_path, reference):
    again = fly(tmp_path, T.answer_with(T.reference_frac), "--sensor-seed", "0")
    paced = fly(tmp_path, T.answer_with(T.reference_frac), "--speed", "2", transport="zenoh")
    for run in (again, paced):
        assert run.rc == 0, run.stderr
        assert payloads(run) == payloads(reference)
        T.assert_same_trajectory(run.truth, reference.truth)
    assert paced.summary["speed_target"] == 2.0


def test_sensors_off_seed_and_directory(tmp_path, reference):
    off = fly(tmp_path, T.answer_with(T.reference_frac), "--sensors", "off")
    assert off.rc == 0, off.stderr
    assert not [m for m in off.fsw.all if m.get_type() in SENSOR_TYPES] and off.summary["sensors"] is None
    assert "sensors             off" in off.stdout
    T.assert_same_trajectory(off.truth, reference.truth)          # the plant does not see its sensors
    # another seed: other numbers, same trajectory
    seeded = fly(tmp_path, T.answer_with(T.reference_frac), "--sensor-seed", "42")
    assert seeded.rc == 0 and seeded.summary["sensors"]["seed"] == 42
    a, b = payloads(seeded), payloads(reference)
    assert a.keys() == b.keys() and a != b
    want, _ = in_process_frames(seed=42)
    assert_wire_equal(assembled(seeded)[0], want)
    T.assert_same_trajectory(seeded.truth, reference.truth)
    # a directory whose beacon file is switched off: no BEACON_RANGES, the rest unchanged
    d = tmp_path / "sensors"
    shutil.copytree(DEFAULT_DIR, d)
    text = (d / "beacons.toml").read_text()
    (d / "beacons.toml").write_text(text.replace("enabled = true", "enabled = false", 1))
    nob = fly(tmp_path, T.answer_with(T.reference_frac), "--sensor-dir", str(d))
    assert nob.rc == 0 and not nob.summary["sensors"]["enabled"]["beacons"]
    kinds = {m.get_type() for m in nob.fsw.all}
    assert "BEACON_RANGES" not in kinds and {"HIL_SENSOR", "ROPE_SENSOR", "HIL_OPTICAL_FLOW"} <= kinds
    got, ref = assembled(nob)[0], assembled(reference)[0]
    assert np.array_equal(got[:, :F.F_BEACON_COUNT], ref[:, :F.F_BEACON_COUNT], equal_nan=True)


def test_bad_sensor_options_are_usage_errors(tmp_path):
    bad_imu = tmp_path / "bad"
    shutil.copytree(DEFAULT_DIR, bad_imu)
    text = (bad_imu / "imu.toml").read_text()
    (bad_imu / "imu.toml").write_text(text.replace("rate_Hz = 1000.0", "rate_Hz = 500.0", 1))
    (tmp_path / "empty").mkdir()
    for args, text in ((["--sensor-dir", str(tmp_path / "nowhere")], "not a directory"),
                       (["--sensor-dir", str(tmp_path / "empty")], "file not found"),
                       (["--sensor-seed", "-3"], "--sensor-seed"),
                       (["--sensors", "maybe"], "invalid choice"),
                       (["--sensor-dir", str(bad_imu), "--rate", "1000"], "IMU periods")):
        proc = subprocess.run([sys.executable, "-m", "simulator.process", "--wait", "1", *args], cwd=T.ROOT,
                              capture_output=True, text=True, timeout=60)
        assert proc.returncode == 2 and text in proc.stderr, (args, proc.stderr)
