"""vamex-sim: the lockstep state machine in-process, and the real process over real links.

The process tests start `python -m simulator.process` and drive it with a scripted
flight-software stand-in written here (a mock of the peer; the real flight software is tested
end to end elsewhere). zenoh sessions have multicast scouting off and endpoints pinned on
127.0.0.1 with a free port, so parallel runs cannot hear each other.
"""

from __future__ import annotations

import json
import math
import signal
import subprocess
import sys
import time
import uuid
from dataclasses import dataclass, field
from pathlib import Path

import numpy as np
import pytest

from protocol import codec
from protocol import mavlink_vamex as mv
from protocol.links import open_link
from simulator import plant
from simulator import state_layout as S
from simulator.lockstep import (N_AUX, N_OUT, SHUTDOWN, SIM_COMPONENT, Lockstep, origin_of, outputs_into,
                                period_from_rate)
from simulator.params import load_vehicle
from simulator.process import default_url, warm_up
from simulator.wind import Wind, WindConfig
from sitl.processes import free_port as free_tcp_port

ROOT = Path(__file__).resolve().parent.parent
VP = load_vehicle()
P = plant.pack(VP)
W_MAX = VP.propulsion.rpm_max * math.pi / 30.0
W2 = W_MAX * W_MAX
PERIOD_US = 4000
RUN_TIMEOUT_S = 30.0

warm_up(Lockstep(VP))  # compile/load the compiled step once here; the children load the cache


# --- helpers -----------------------------------------------------------------------------------
def heartbeat():
    return mv.MAVLink_heartbeat_message(mv.MAV_TYPE_HEXAROTOR, mv.MAV_AUTOPILOT_GENERIC, 0, 0, mv.MAV_STATE_ACTIVE, 3)


def controls(t: int, frac, *, armed: bool = True, lockstep: bool = True):
    """HIL_ACTUATOR_CONTROLS through the codec; frac = omega_c^2 / omega_max^2 (scalar or 6)."""
    u = np.broadcast_to(np.asarray(frac, float), (6,)) * W2
    return codec.encode_actuator_controls(t, u, armed=armed, lockstep=lockstep, omega_max=W_MAX)


def raw_controls(t: int, values, flags: int = 1):
    """A controls message the codec would refuse to build (NaN, out of range)."""
    return mv.MAVLink_hil_actuator_controls_message(t, list(values) + [0.0] * (16 - len(values)),
                                                    mv.MAV_MODE_FLAG_SAFETY_ARMED, flags)


def command_long(target_system: int, target_component: int, command: int, param1: float = 0.0):
    return mv.MAVLink_command_long_message(target_system, target_component, command, 0, param1, 0, 0, 0, 0, 0, 0)


def reference_frac(t_us: int) -> np.ndarray:
    """A deterministic, time-varying command so that trajectories are not trivial."""
    t = t_us * 1e-6
    return 0.55 + 0.35 * np.sin(2 * math.pi * t / 0.8 + np.arange(6))


@dataclass
class Run:
    rc: int
    stdout: str
    stderr: str
    fsw: "StandIn"
    truth: dict | None
    summary: dict | None
    exited_at: float


class StandIn:
    """Scripted flight-software stand-in: heartbeats, and answer(self, state_msg) -> sends.

    A send is a list of messages (one send_messages) or raw bytes (one send).
    """

    def __init__(self, link, answer, *, heartbeats: bool = True):
        self.link = link
        self.answer = answer
        self.heartbeats = heartbeats
        self.states: list = []          # HIL_STATE_QUATERNION in arrival order (re-sends included)
        self.ropes: list = []
        self.other: list = []           # anything else the simulator sent
        self.seen: dict[int, int] = {}  # time_usec -> times received
        self.proc: subprocess.Popen | None = None
        self.last_answer_at: float | None = None

    def serve(self, proc: subprocess.Popen, timeout_s: float) -> None:
        self.proc = proc
        deadline = time.monotonic() + timeout_s
        next_hb = 0.0
        while proc.poll() is None and time.monotonic() < deadline:
            now = time.monotonic()
            if self.heartbeats and now >= next_hb:
                self.link.send_messages([heartbeat()])
                next_hb = now + 0.5
            for msg in self.link.recv(0.05):
                self._take(msg)
        for msg in self.link.recv(0.2):  # what came with the exit (final heartbeat, ACK)
            self._take(msg)

    def _take(self, msg) -> None:
        kind = msg.get_type()
        if kind == "HIL_STATE_QUATERNION":
            self.states.append(msg)
            self.seen[msg.time_usec] = self.seen.get(msg.time_usec, 0) + 1
            for item in self.answer(self, msg):
                if isinstance(item, (bytes, bytearray)):
                    self.link.send(item)
                else:
                    self.link.send_messages(item)
                self.last_answer_at = time.monotonic()
        elif kind == "ROPE_STATE":
            self.ropes.append(msg)
        else:
            self.other.append(msg)

    def first_sight(self, msg) -> bool:
        return self.seen[msg.time_usec] == 1

    def index(self, msg) -> int:
        return msg.time_usec // PERIOD_US


def answer_with(frac_of_t, *, armed: bool = True):
    def answer(fsw, msg):
        return [[controls(msg.time_usec, frac_of_t(msg.time_usec), armed=armed)]]
    return answer


def zenoh_urls(vehicle_id: int = 1) -> tuple[str, str]:
    """(stand-in URL that listens, simulator URL that connects) on a fresh prefix and port."""
    port = free_tcp_port()
    prefix = f"vamex/t{uuid.uuid4().hex[:8]}/{vehicle_id}"
    fsw = f"zenoh/{prefix}?role=fsw&scouting=off&listen=tcp/127.0.0.1:{port}"
    sim = f"zenoh/{prefix}?role=sim&scouting=off&connect=tcp/127.0.0.1:{port}"
    return fsw, sim


def fly(tmp_path: Path, answer, *args: str, end_time: float | None = 1.2, vehicle_id: int = 1,
        transport: str = "zenoh", heartbeats: bool = True, timeout_s: float = RUN_TIMEOUT_S,
        on_start=None) -> Run:
    """Run vamex-sim against a StandIn until it exits; returns everything it left behind."""
    tag = uuid.uuid4().hex[:6]
    truth_path = tmp_path / f"truth-{tag}.npz"
    summary_path = tmp_path / f"summary-{tag}.json"
    if transport == "zenoh":
        fsw_url, sim_url = zenoh_urls(vehicle_id)
        link = open_link(fsw_url, source_system=vehicle_id, source_component=1)
    else:  # HIL over UDP: we listen, the simulator sends to us (udpin replies to it)
        link = open_link("udpin:127.0.0.1:0", source_system=vehicle_id, source_component=1)
        sim_url = f"udpout:127.0.0.1:{link.local_address[1]}"
    cmd = [sys.executable, "-m", "simulator.process", "--connect", sim_url, "--vehicle-id", str(vehicle_id),
           "--speed", "0", "--progress", "0", "--wait", "10", "--truth-log", str(truth_path),
           "--summary-json", str(summary_path)]
    if end_time is not None:
        cmd += ["--end-time", str(end_time)]
    cmd += list(args)
    fsw = StandIn(link, answer, heartbeats=heartbeats)
    proc = subprocess.Popen(cmd, cwd=ROOT, stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True)
    try:
        if on_start is not None:
            on_start(fsw, proc)
        fsw.serve(proc, timeout_s)
        out, err = proc.communicate(timeout=10)
        exited_at = time.monotonic()
    finally:
        if proc.poll() is None:
            proc.kill()
            proc.communicate()
        link.close()
    truth = dict(np.load(truth_path)) if truth_path.exists() else None
    summary = json.loads(summary_path.read_text()) if summary_path.exists() else None
    return Run(proc.returncode, out, err, fsw, truth, summary, exited_at)


def assert_same_trajectory(a: dict, b: dict) -> None:
    for key in ("t_us", "x", "u_c", "wind", "x_final", "t_final_us"):
        assert np.array_equal(a[key], b[key]), key


def expected_hil(truth: dict, k: int):
    """HIL_STATE_QUATERNION that the contract asks for at exchange k of a truth log."""
    x = truth["x"][k]
    u_prev = truth["u_c"][k - 1] if k else np.zeros(6)
    w_prev = truth["wind"][k - 1][-1] if k else np.zeros(3)
    acc = plant.specific_force_body(x, u_prev, w_prev, P)
    return codec.encode_hil_state(int(truth["t_us"][k]), x[S.R:S.R + 3], x[S.V:S.V + 3], x[S.Q:S.Q + 4],
                                  x[S.W:S.W + 3], acc, origin_of(VP))


# --- the state machine, in-process -------------------------------------------------------------
def test_period_from_rate():
    assert [period_from_rate(r) for r in (100, 125, 200, 250, 500, 1000)] == [10000, 8000, 5000, 4000, 2000, 1000]
    for bad in (300, 2000, 50, 0, -250, float("nan"), 333.3):
        with pytest.raises(ValueError):
            period_from_rate(bad)
    assert default_url(7) == "zenoh/vamex/7?role=sim"


def test_outputs_are_the_plants_specific_force_and_rope_outputs():
    rng = np.random.default_rng(3)
    out, aux = np.empty(N_OUT), np.empty(N_AUX)
    for _ in range(20):
        x = plant.initial_state(VP) + rng.normal(size=S.N_STATE) * 0.3
        x[S.ROTOR:S.ROTOR + 6] = rng.uniform(0, W_MAX, 6)
        u, wind = rng.uniform(0, W2, 6), rng.normal(size=3)
        outputs_into(x, u, wind, P, out, aux)
        d, dv, length, tension, gamma, chi = plant.rope_outputs(x, P)
        ref = np.r_[plant.specific_force_body(x, u, wind, P), d, dv, length, tension, gamma, chi]
        np.testing.assert_allclose(out, ref, rtol=1e-12, atol=1e-12)


def test_controls_are_classified_and_only_valid_ones_reach_the_plant():
    ls = Lockstep(VP, vehicle_id=1, period_us=PERIOD_US)
    x0 = ls.x.copy()
    other = mv.MAVLink(None, srcSystem=2, srcComponent=1)
    mine = mv.MAVLink(None, srcSystem=1, srcComponent=1)
    parse = mv.MAVLink(None)

    def wire(msg, packer=mine):
        return parse.parse_buffer(msg.pack(packer))[0]

    assert ls.handle(wire(controls(0, 0.5), other)) == [] and ls.counters.other_system == 1
    ls.handle(wire(controls(4000, 0.5)))          # a time we never sent
    ls.handle(wire(controls(1, 0.5)))             # off the grid
    assert ls.counters.stale == 2
    ls.handle(wire(controls(0, 0.5, lockstep=False)))
    assert ls.counters.not_lockstep == 1
    for bad in ([math.nan] * 6, [0.5] * 5 + [1.5], [math.inf] * 6, [-0.1] * 6):
        ls.handle(wire(raw_controls(0, bad)))
    assert ls.counters.refused == 4 and "not in [0, 1]" in ls.first_refusal and not ls.has_command
    with pytest.raises(RuntimeError):
        ls.step()                                 # nothing accepted: no step
    assert np.array_equal(ls.x, x0) and ls.t_us == 0
    ls.handle(wire(controls(0, 0.5)))
    assert ls.has_command and np.array_equal(ls.u_next, np.full(6, 0.5 * W2))
    ls.handle(wire(controls(0, 0.9)))             # second answer for t_0 before the step
    assert ls.counters.duplicates == 1 and np.array_equal(ls.u_next, np.full(6, 0.5 * W2))
    ls.step()
    assert ls.t_us == PERIOD_US and ls.counters.exchanges == 1 and not ls.has_command
    ls.handle(wire(controls(0, 0.9)))             # late answer for t_0
    assert ls.counters.duplicates == 2 and not ls.has_command
    ls.handle(wire(controls(PERIOD_US, 1.0, armed=False)))
    assert ls.has_command and np.all(ls.u_next == 0.0) and ls.counters.disarmed == 1
    ls.handle(wire(heartbeat()))
    assert ls.counters.ignored == 1
    t = ls.truth()
    assert t["x"].shape == (1, S.N_STATE) and np.array_equal(t["x"][0], x0)
    assert np.array_equal(t["u_c"][0], np.full(6, 0.5 * W2))


def test_commands_to_the_simulator_component():
    ls = Lockstep(VP, vehicle_id=2, period_us=PERIOD_US)
    parse = mv.MAVLink(None)
    gcs = mv.MAVLink(None, srcSystem=255, srcComponent=190)

    def wire(msg):
        return parse.parse_buffer(msg.pack(gcs))[0]

    assert ls.handle(wire(command_long(2, 1, mv.MAV_CMD_PREFLIGHT_REBOOT_SHUTDOWN, 2.0))) == []  # not ours
    assert ls.handle(wire(command_long(1, SIM_COMPONENT, mv.MAV_CMD_PREFLIGHT_REBOOT_SHUTDOWN, 2.0))) == []
    (ack,) = ls.handle(wire(command_long(2, SIM_COMPONENT, mv.MAV_CMD_PREFLIGHT_REBOOT_SHUTDOWN, 1.0)))
    assert (ack.command, ack.result) == (246, mv.MAV_RESULT_UNSUPPORTED) and ls.stop_reason is None
    (ack,) = ls.handle(wire(command_long(2, SIM_COMPONENT, mv.MAV_CMD_REQUEST_MESSAGE, 33.0)))
    assert (ack.command, ack.result) == (512, mv.MAV_RESULT_UNSUPPORTED)
    (ack,) = ls.handle(wire(command_long(2, SIM_COMPONENT, mv.MAV_CMD_PREFLIGHT_REBOOT_SHUTDOWN, 2.0)))
    assert (ack.command, ack.result, ack.target_system, ack.target_component) == (246, mv.MAV_RESULT_ACCEPTED, 255, 190)
    assert ls.stop_reason == SHUTDOWN and ls.counters.commands == 3


def test_turbulence_is_sampled_once_per_physics_step_and_reproducible():
    cfg = WindConfig(steady_ned_m_s=(1.0, -2.0, 0.0), turbulence=True, seed=5)
    runs = []
    for _ in range(2):
        ls = Lockstep(VP, period_us=PERIOD_US, wind=cfg)
        for k in range(25):
            ls.u_next[:] = 0.3 * W2
            ls.has_command = True
            ls.step()
        runs.append(ls.truth())
    assert_same_trajectory(*runs)
    ref = Wind(cfg, 1e-3)
    expected = np.array([ref.sample().copy() for _ in range(25 * 4)]).reshape(25, 4, 3)
    assert np.array_equal(runs[0]["wind"], expected)
    assert np.ptp(expected[:, :, 0]) > 0  # it does vary


def test_truth_log_grows_without_an_end_time():
    ls = Lockstep(VP, period_us=PERIOD_US)
    ls._alloc_rows(2)  # start tiny so that the run below has to grow it
    xs = []
    for k in range(7):
        xs.append(ls.x.copy())
        ls.u_next[:] = 0.0
        ls.has_command = True
        ls.step()
    t = ls.truth()
    assert np.array_equal(t["t_us"], np.arange(7) * PERIOD_US) and np.array_equal(t["x"], np.array(xs))
    assert t["t_final_us"] == 7 * PERIOD_US


# --- the process -------------------------------------------------------------------------------
@pytest.fixture(scope="module")
def reference(tmp_path_factory):
    """The reference run: a time-varying command answered every time, 1.2 s (300 exchanges)."""
    run = fly(tmp_path_factory.mktemp("reference"), answer_with(reference_frac))
    assert run.rc == 0, run.stderr
    return run


def test_lockstep_sends_the_plants_state_and_time_advances_by_the_period(reference):
    run, truth = reference, reference.truth
    assert run.summary["exchanges"] == 300 and run.summary["resends"] == 0
    times = [m.time_usec for m in run.fsw.states]
    assert times == list(range(0, 1_200_000, PERIOD_US))          # exactly the period, none repeated
    assert [m.time_usec for m in run.fsw.ropes] == times            # ROPE_STATE with each state
    assert np.array_equal(truth["t_us"], times) and truth["t_final_us"] == 1_200_000
    for k, msg in enumerate(run.fsw.states):
        assert (msg.get_srcSystem(), msg.get_srcComponent()) == (1, SIM_COMPONENT)
        exp = expected_hil(truth, k)
        for f in ("time_usec", "lat", "lon", "alt", "vx", "vy", "vz", "attitude_quaternion",
                  "rollspeed", "pitchspeed", "yawspeed"):
            assert getattr(msg, f) == getattr(exp, f), (k, f)
        for f in ("xacc", "yacc", "zacc"):
            assert abs(getattr(msg, f) - getattr(exp, f)) <= 1, (k, f)
        rope = codec.encode_rope_state(int(truth["t_us"][k]), *plant.rope_outputs(truth["x"][k], P))
        got = [getattr(run.fsw.ropes[k], f) for f in ("x", "y", "z", "vx", "vy", "vz", "length", "tension", "gamma", "chi")]
        want = [getattr(rope, f) for f in ("x", "y", "z", "vx", "vy", "vz", "length", "tension", "gamma", "chi")]
        np.testing.assert_allclose(got, want, rtol=3e-7, atol=1e-9)
    # the command held over each step is the float32 answer for that time
    want_u = np.array([codec.decode_actuator_controls(controls(t, reference_frac(t)), W_MAX)["u_c"] for t in times])
    assert np.array_equal(truth["u_c"], want_u)
    # and the trajectory is the plant's: the same RK4 with the same inputs, bit for bit
    x, work = plant.initial_state(VP), np.empty((6, S.N_STATE))
    for k in range(len(times)):
        assert np.array_equal(truth["x"][k], x), k
        plant.rk4_steps_into(x, want_u[k], np.zeros(3), P, 1e-3, 4, work)
    assert np.array_equal(truth["x_final"], x)
    assert "stop reason         end time reached (exit 0)" in run.stdout
    assert "exchanges           300" in run.stdout and "resends             0" in run.stdout


def test_zero_commands_rest_full_commands_climb_disarmed_is_motors_off(tmp_path):
    rest = fly(tmp_path, answer_with(lambda t: 0.0), end_time=2.0)
    climb = fly(tmp_path, answer_with(lambda t: 1.0), end_time=2.0)
    off = fly(tmp_path, answer_with(lambda t: 1.0, armed=False), end_time=2.0)
    for run in (rest, climb, off):
        assert run.rc == 0, run.stderr
        assert run.summary["exchanges"] == 500
    x = rest.truth["x"]
    assert np.allclose(x[:, S.R + 2], -0.2, atol=2e-3) and np.abs(x[:, S.V:S.V + 3]).max() < 0.02
    h0_mm = round((VP.site.takeoff_height_m + 0.2) * 1e3)
    assert all(abs(m.alt - h0_mm) <= 3 for m in rest.fsw.states)   # at rest on the ground, as sent
    lengths = [m.length for m in rest.fsw.ropes]
    assert lengths[0] == pytest.approx(19.8, abs=1e-3) and lengths[-1] < 11.0   # the balloon settles in
    assert np.all(np.diff(rest.truth["x"][:, S.RB + 2]) > 0)        # balloon pulled down by the rope
    assert climb.truth["x_final"][S.R + 2] < -0.6                   # full thrust: lift-off and climb
    assert climb.fsw.states[-1].alt > climb.fsw.states[0].alt + 400
    assert np.all(climb.truth["x"][-100:, S.ROTOR:S.ROTOR + 6] > 0.99 * W_MAX)
    assert_same_trajectory(off.truth, rest.truth)                   # not armed: motors off
    assert off.summary["disarmed"] == 500 and rest.summary["disarmed"] == 0


def test_dropped_answer_is_resent_and_the_trajectory_is_unchanged(tmp_path, reference):
    def answer(fsw, msg):
        if fsw.index(msg) == 50 and fsw.first_sight(msg):
            return []                                          # lost
        return [[controls(msg.time_usec, reference_frac(msg.time_usec))]]

    run = fly(tmp_path, answer)
    assert run.rc == 0, run.stderr
    times = [m.time_usec for m in run.fsw.states]
    # the lost answer costs one re-send (--resend 0.05 s); a loaded machine can delay the answer
    # to the re-send that long too (clean-clone CI saw 4 more): every copy is the SAME state
    copies = times.count(50 * PERIOD_US)
    first = times.index(50 * PERIOD_US)
    assert copies >= 2 and len(set(times)) == 300 and times == sorted(times)
    assert all(run.fsw.states[first + k].get_msgbuf()[10:-2] == run.fsw.states[first].get_msgbuf()[10:-2]
               for k in range(copies))                          # same payload
    assert run.summary["resends"] == len(times) - 300 >= copies - 1
    assert f"resends             {run.summary['resends']}" in run.stdout
    assert_same_trajectory(run.truth, reference.truth)


def test_stale_duplicate_and_bad_commands_never_reach_the_plant(tmp_path, reference):
    gcs_like = mv.MAVLink(None, srcSystem=2, srcComponent=1)
    bad_first = {20: "nan", 40: "range", 60: "inf", 80: "negative", 100: "no-lockstep", 120: "other-system",
                 140: "corrupt"}

    def answer(fsw, msg):
        t, k = msg.time_usec, fsw.index(msg)
        wild = [0.99] * 6   # what a bad answer would command if it got through
        sends = []
        if fsw.first_sight(msg):
            sends.append([raw_controls(t + 1, wild)])                       # stale: never sent
            if k == 10:
                sends.append([mv.MAVLink_param_request_list_message(1, 25),    # unexpected type
                              command_long(1, 1, mv.MAV_CMD_PREFLIGHT_REBOOT_SHUTDOWN, 2.0)])  # not for us
                sends.append(b"\xfd\x09garbage that is not mavlink\xfe\x01\x02")
            kind = bad_first.get(k)
            if kind is not None:
                if kind == "nan":
                    sends.append([raw_controls(t, [math.nan] + wild[1:])])
                elif kind == "range":
                    sends.append([raw_controls(t, wild[:5] + [1.5])])
                elif kind == "inf":
                    sends.append([raw_controls(t, [math.inf] * 6)])
                elif kind == "negative":
                    sends.append([raw_controls(t, [-0.01] * 6)])
                elif kind == "no-lockstep":
                    sends.append([raw_controls(t, wild, flags=0)])
                elif kind == "other-system":
                    sends.append(raw_controls(t, wild).pack(gcs_like))
                else:
                    frame = bytearray(raw_controls(t, wild).pack(gcs_like))
                    frame[20] ^= 0x10
                    sends.append(bytes(frame))
                return sends                                  # the good answer comes on the re-send
        good = [controls(t, reference_frac(t))]
        return sends + [good, good]                           # and a duplicate right behind it

    run = fly(tmp_path, answer)
    assert run.rc == 0, run.stderr
    s = run.summary
    # each bad answer cost one re-send (--resend 0.05 s). A loaded machine can delay a good answer
    # that long too (clean-clone CI saw one): every re-send reached us, and such an extra one was
    # answered twice again, two more duplicates
    extra = s["resends"] - len(bad_first)
    assert extra >= 0 and s["resends"] == sum(n - 1 for n in run.fsw.seen.values())
    assert all(run.fsw.seen[k * PERIOD_US] >= 2 for k in bad_first)
    assert s["refused"] == 4 and "not in [0, 1]" in s["first_refusal"]
    assert s["not_lockstep"] == 1 and s["other_system"] == 1
    assert s["stale"] == 300
    assert 299 <= s["duplicates"] <= 300 + 2 * extra        # one per exchange (the last may come after the end)
    assert s["link_stats"]["rx_bad_crc"] >= 1 and s["link_stats"]["rx_bad_bytes"] > 0 and s["bad_frames"] >= 1
    assert s["ignored"] >= 2
    assert "commands refused    4" in run.stdout
    assert np.all(np.isfinite(run.truth["u_c"])) and run.truth["u_c"].max() <= W2
    assert_same_trajectory(run.truth, reference.truth)


def test_udp_hil_link_gives_the_same_trajectory(tmp_path, reference):
    run = fly(tmp_path, answer_with(reference_frac), transport="udp")
    assert run.rc == 0, run.stderr
    assert run.summary["link"].startswith("udpout:") and run.summary["exchanges"] == 300
    # every state once and in order, but for the simulator's own re-sends (--resend 0.05 s: a
    # loaded machine can delay an answer that long; clean-clone CI saw one)
    times = [m.time_usec for m in run.fsw.states]
    assert sorted(set(times)) == list(range(0, 1_200_000, PERIOD_US)) and times == sorted(times)
    assert len(times) - len(set(times)) == run.summary["resends"]
    assert_same_trajectory(run.truth, reference.truth)


def test_flight_software_that_stops_answering_is_detected(tmp_path):
    def answer(fsw, msg):
        if fsw.index(msg) > 100:
            fsw.heartbeats = False
            return []                                          # dead from here on
        return [[controls(msg.time_usec, 0.2)]]

    run = fly(tmp_path, answer, "--peer-timeout", "0.5", "--resend", "0.05", end_time=None)
    assert run.rc == 4, (run.stdout, run.stderr)
    assert "stopped answering" in run.stderr and "--peer-timeout 0.5 s" in run.stderr
    silent = run.exited_at - run.fsw.last_answer_at
    assert silent > 0.45                                       # not before its --peer-timeout
    # and not much after it: the state was re-sent every 0.05 s until the 0.5 s were up, about 10
    # times (a loaded machine can only make fewer); the default 3 s would have made about 60
    assert 5 <= run.fsw.seen[101 * PERIOD_US] <= 1 + 0.5 / 0.05 + 2
    assert run.summary["stop_reason"] == "flight software stopped answering"
    assert "stop reason         flight software stopped answering (exit 4)" in run.stdout
    assert run.truth is not None and run.truth["x"].shape == (101, S.N_STATE)   # nothing lost
    assert run.truth["t_final_us"] == 101 * PERIOD_US


def test_no_flight_software_is_a_clear_error(tmp_path):
    fsw_url, sim_url = zenoh_urls(3)
    link = open_link(fsw_url, source_system=4, source_component=1)
    impostor = mv.MAVLink(None, srcSystem=3, srcComponent=SIM_COMPONENT)   # the simulator's own ids
    cmd = [sys.executable, "-m", "simulator.process", "--connect", sim_url, "--vehicle-id", "3",
           "--wait", "1.5", "--progress", "0"]
    t0 = time.monotonic()
    proc = subprocess.Popen(cmd, cwd=ROOT, stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True)
    got = []
    try:
        while proc.poll() is None and time.monotonic() - t0 < 20:
            link.send_messages([heartbeat()])                  # system 4: another vehicle
            link.send(heartbeat().pack(impostor))
            got += link.recv(0.2)
        out, err = proc.communicate(timeout=10)
    finally:
        if proc.poll() is None:
            proc.kill()
            proc.communicate()
        link.close()
    assert proc.returncode == 3, (out, err)
    assert time.monotonic() - t0 < 1.5 + 8.0
    assert "no HEARTBEAT from the flight software (system 3" in err and "--wait 1.5 s" in err
    assert "stop reason         no flight software (exit 3)" in out
    beats = [m for m in got if m.get_type() == "HEARTBEAT"]
    assert len(beats) >= 2 and not any(m.get_type() == "HIL_STATE_QUATERNION" for m in got)
    assert all((m.get_srcSystem(), m.get_srcComponent(), m.type, m.autopilot)
               == (3, SIM_COMPONENT, mv.MAV_TYPE_GENERIC, mv.MAV_AUTOPILOT_INVALID) for m in beats)


@pytest.mark.parametrize("sig", [signal.SIGTERM, signal.SIGINT])
def test_signal_stops_cleanly_with_a_summary(tmp_path, sig):
    def answer(fsw, msg):
        if fsw.index(msg) == 100 and fsw.first_sight(msg):
            fsw.proc.send_signal(sig)
        return [[controls(msg.time_usec, 0.3)]]

    run = fly(tmp_path, answer, end_time=None)
    assert run.rc == 0, (run.stdout, run.stderr)
    assert f"stop reason         {sig.name} (exit 0)" in run.stdout
    n = run.summary["exchanges"]
    assert 100 <= n < 400 and run.truth["x"].shape == (n, S.N_STATE)
    assert run.truth["t_final_us"] == n * PERIOD_US
    assert run.fsw.other[-1].get_type() == "HEARTBEAT" and run.fsw.other[-1].system_status == mv.MAV_STATE_POWEROFF


def test_shutdown_command_stops_cleanly_and_other_commands_are_unsupported(tmp_path):
    def answer(fsw, msg):
        sends = [[controls(msg.time_usec, 0.3)]]
        if fsw.index(msg) == 60 and fsw.first_sight(msg):
            sends += [[command_long(2, SIM_COMPONENT, mv.MAV_CMD_REQUEST_MESSAGE, 33.0)],
                      [command_long(2, 1, mv.MAV_CMD_PREFLIGHT_REBOOT_SHUTDOWN, 2.0)],   # the autopilot's
                      [command_long(2, SIM_COMPONENT, mv.MAV_CMD_PREFLIGHT_REBOOT_SHUTDOWN, 2.0)]]
        return sends

    run = fly(tmp_path, answer, vehicle_id=2, end_time=None)
    assert run.rc == 0, (run.stdout, run.stderr)
    acks = [m for m in run.fsw.other if m.get_type() == "COMMAND_ACK"]
    assert [(a.command, a.result) for a in acks] == [(512, mv.MAV_RESULT_UNSUPPORTED), (246, mv.MAV_RESULT_ACCEPTED)]
    assert all((a.get_srcSystem(), a.get_srcComponent(), a.target_system) == (2, SIM_COMPONENT, 2) for a in acks)
    assert "stop reason         shutdown command (exit 0)" in run.stdout
    assert 60 <= run.summary["exchanges"] <= 62 and run.summary["commands"] == 2
    assert all(m.get_srcSystem() == 2 for m in run.fsw.states)


def test_speed_two_paces_simulated_time_at_twice_the_wall_clock(tmp_path):
    run = fly(tmp_path, answer_with(lambda t: 0.0), "--speed", "2", end_time=2.0)
    assert run.rc == 0, run.stderr
    s = run.summary
    # Pacing holds simulated time back to the deadline loop_start + t / 2 (simulator/process.py
    # Shell._pace): the lockstep can never take less wall time than 2 s / 2 (one period of slack),
    # whatever the load; a loaded machine can only make it slower, so no upper bound on the wall.
    paced_s, slack_s = 2.0 / 2, PERIOD_US * 1e-6
    assert s["lockstep_wall_s"] >= paced_s - slack_s
    assert s["realtime_factor"] <= 2.0 / (paced_s - slack_s) and "(target 2x)" in run.stdout
    # and it got there by sleeping, not by being slow: the deadlines are absolute, so the time
    # spent pacing adds up to at most the paced span plus the overshoot of the last sleep (a
    # scheduling delay; 0.5 s is far above it)
    assert 0.0 < s["time_split_s"]["pacing"] <= paced_s + 0.5


def test_bad_options_are_usage_errors():
    for args, text in ((["--rate", "300"], "not a multiple"), (["--wind", "1,2"], "N,E,D"),
                       (["--vehicle-id", "0"], "1..255")):
        proc = subprocess.run([sys.executable, "-m", "simulator.process", *args], cwd=ROOT,
                              capture_output=True, text=True, timeout=30)
        assert proc.returncode == 2 and text in proc.stderr, (args, proc.stderr)
