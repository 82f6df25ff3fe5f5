"""vamex-sim: the simulator process, time master of the lockstep with the flight software.

It announces itself with HEARTBEATs, waits for the flight software's HEARTBEAT, then for every
exchange k sends HIL_STATE_QUATERNION + ROPE_STATE for t_k in one send, waits for
HIL_ACTUATOR_CONTROLS with that time_usec (re-sending the same state on a timeout), and holds
the command over [t_k, t_k + period] in 1 ms RK4 steps. The logic lives in
simulator/lockstep.py; this is the shell: link, clocks, signals, summary, truth log.
See docs/processes.md ("vamex-sim") for the contract and the options.
"""
from __future__ import annotations

import argparse
import faulthandler
import json
import math
import os
import signal
import sys
import time
from pathlib import Path

import numpy as np

from protocol import mavlink_vamex as mv
from protocol.fast_exit import run_and_exit
from protocol.zenoh_runtime import use_single_runtime
from protocol.links import DEFAULT_SPIN_US, LinkError, open_link
from protocol.timing_stats import TimingStats
from protocol.wakeup import install_signal_wakeup

from . import plant
from . import state_layout as S
from .lockstep import (N_INTS, SIM_COMPONENT, Lockstep, advance_into, advance_sensed_into, exchange_into,
                       exchange_sensed_into, period_from_rate)
from .params import DEFAULT_VEHICLE, ParameterError, load_vehicle
from .sensors.suite import DEFAULT_DIR as DEFAULT_SENSOR_DIR
from .sensors.suite import DEFAULT_SEED as DEFAULT_SENSOR_SEED
from .sensors.suite import SensorSuite, SensorSuiteError
from .truth_log import SpoolSink
from .scenario import Scenario, load_scenario
from .wind import WindConfig

EXIT_OK = 0
EXIT_ERROR = 1          # an internal error (traceback printed)
EXIT_USAGE = 2          # bad options, vehicle file or link URL
EXIT_NO_PEER = 3        # no flight-software HEARTBEAT within --wait
EXIT_PEER_LOST = 4      # the flight software stopped answering for --peer-timeout

HEARTBEAT_PERIOD_S = 1.0
STOP_END = "end time reached"
STOP_NO_PEER = "no flight software"
STOP_PEER_LOST = "flight software stopped answering"

_perf = time.perf_counter
_perf_ns = time.perf_counter_ns


def default_url(vehicle_id: int) -> str:
    """The default link: zenoh peer, keys vamex/N/sim (out) and vamex/N/fsw (in)."""
    return f"zenoh/vamex/{vehicle_id}?role=sim"


def _prog_error(msg: str) -> None:
    print(f"vamex-sim: error: {msg}", file=sys.stderr, flush=True)


def _wind_triplet(text: str) -> tuple[float, float, float]:
    parts = text.split(",")
    try:
        vals = tuple(float(v) for v in parts)
    except ValueError:
        raise argparse.ArgumentTypeError(f"expected N,E,D in m/s, got {text!r}") from None
    if len(vals) != 3 or not all(math.isfinite(v) for v in vals):
        raise argparse.ArgumentTypeError(f"expected three finite numbers N,E,D, got {text!r}")
    return vals


def wind_options(args) -> tuple[WindConfig | None, Scenario | None]:
    """--wind/--turbulence/--seed as a WindConfig, or --scenario FILE (with --seed as its
    turbulence seed) as a Scenario; ValueError (ScenarioError) naming the file and key."""
    if args.scenario is None:
        seed = 0 if args.seed is None else args.seed
        return WindConfig(steady_ned_m_s=tuple(args.wind), turbulence=args.turbulence, seed=seed), None
    if args.turbulence or any(args.wind):
        raise ValueError("--scenario replaces --wind and --turbulence: give one or the other")
    sc = load_scenario(args.scenario)
    if args.seed is not None:
        sc = sc.with_overrides({"turbulence.seed": args.seed})
    return None, sc


def build_parser() -> argparse.ArgumentParser:
    ap = argparse.ArgumentParser(
        prog="vamex-sim",
        description="Simulator process of the VaMEx balloon-hexrotor: the 9-DoF plant at 1 kHz RK4, "
                    "lockstep time master for the flight software over MAVLink (docs/processes.md).")
    ap.add_argument("--vehicle-id", type=int, default=1, metavar="N",
                    help="MAVLink system id of the vehicle; the simulator sends as (N, 25) (default 1)")
    ap.add_argument("--connect", metavar="URL", default=None,
                    help="link URL (protocol/links.py); default zenoh/vamex/N?role=sim; e.g. udpin:0.0.0.0:4560")
    ap.add_argument("--vehicle", metavar="FILE", default=str(DEFAULT_VEHICLE),
                    help="vehicle parameter file (default vehicles/vamex_hexrotor.toml)")
    ap.add_argument("--rate", type=float, default=250.0, metavar="HZ",
                    help="lockstep exchange rate, 100..1000 Hz, a whole number of 1 ms physics steps (default 250)")
    ap.add_argument("--speed", type=float, default=1.0, metavar="S",
                    help="pace simulated time to S x wall clock; 0 = as fast as possible (default 1)")
    ap.add_argument("--end-time", type=float, default=None, metavar="T",
                    help="stop at T seconds of simulated time (default: run until stopped)")
    ap.add_argument("--wait", type=float, default=60.0, metavar="SECONDS",
                    help="wait this long for the flight software's HEARTBEAT (default 60)")
    ap.add_argument("--resend", type=float, default=0.05, metavar="SECONDS",
                    help="send the same state again after this long without an answer (default 0.05)")
    ap.add_argument("--peer-timeout", type=float, default=3.0, metavar="SECONDS",
                    help="flight software considered dead after this long without an answer (default 3)")
    ap.add_argument("--wind", type=_wind_triplet, default=(0.0, 0.0, 0.0), metavar="N,E,D",
                    help="steady wind in NED, m/s (default 0,0,0)")
    ap.add_argument("--turbulence", action="store_true", help="add Dryden turbulence (simulator/wind.py)")
    ap.add_argument("--seed", type=int, default=None,
                    help="seed of the turbulence (default 0; with --scenario: overrides turbulence.seed)")
    ap.add_argument("--scenario", metavar="FILE", default=None,
                    help="wind scenario file (scenarios/*.toml: profile, turbulence, gusts, slope winds, dust; "
                         "docs/wind.md), instead of --wind/--turbulence")
    ap.add_argument("--sensors", choices=("on", "off"), default="on",
                    help="sensor messages before every state (HIL_SENSOR, DISTANCE_SENSOR, HIL_OPTICAL_FLOW, "
                         "BEACON_RANGES, ROPE_SENSOR, then SENSOR_STEP listing them; docs/processes.md); off = none "
                         "(default on)")
    ap.add_argument("--sensor-seed", type=int, default=DEFAULT_SENSOR_SEED, metavar="N",
                    help=f"run seed of the sensors' random streams (default {DEFAULT_SENSOR_SEED})")
    ap.add_argument("--sensor-dir", metavar="DIR", default=str(DEFAULT_SENSOR_DIR),
                    help="directory of the six sensor files (imu, barometer, altimeter, flow_camera, beacons, "
                         "rope_sensors .toml; each has its own enabled switch) (default vehicles/sensors)")
    ap.add_argument("--truth-log", metavar="FILE.npz", default=None,
                    help="write the full plant state (t, x, u_c, wind) of every exchange here, at the end "
                         "and on a fatal stop")
    ap.add_argument("--summary-json", metavar="FILE", default=None,
                    help="also write the summary as JSON")
    ap.add_argument("--codec", choices=("compiled", "python"), default="compiled",
                    help="how each step's messages are made: one compiled call per datagram (protocol/hot_encode.py) "
                         "or the codec's message objects, the same bytes (default compiled)")
    ap.add_argument("--progress", type=float, default=5.0, metavar="SECONDS",
                    help="progress line on stderr every SECONDS of wall time; 0 = off (default 5)")
    ap.add_argument("--spin-us", type=float, default=DEFAULT_SPIN_US, metavar="US",
                    help="on a UDP, TCP or zenoh --connect link, poll up to US microseconds for the flight "
                         "software's answer before blocking; backs off while answers take longer; 0 = block at once "
                         "(zenoh: poll) "
                         f"(default {DEFAULT_SPIN_US:g})")
    return ap


def _check_args(ap: argparse.ArgumentParser, args) -> int:
    if not 1 <= args.vehicle_id <= 255:
        ap.error(f"--vehicle-id {args.vehicle_id}: a MAVLink system id is 1..255")
    try:
        period_us = period_from_rate(args.rate)
    except ValueError as exc:
        ap.error(f"--rate: {exc}")
    for name in ("speed", "wait", "progress", "spin_us"):
        v = getattr(args, name)
        if not (math.isfinite(v) and v >= 0):
            ap.error(f"--{name.replace('_', '-')} must be a finite number >= 0, got {v}")
    for name in ("resend", "peer_timeout"):
        v = getattr(args, name)
        if not (math.isfinite(v) and v > 0):
            ap.error(f"--{name.replace('_', '-')} must be a finite number > 0, got {v}")
    if args.end_time is not None and not (math.isfinite(args.end_time) and args.end_time >= 0):
        ap.error(f"--end-time must be a finite number >= 0, got {args.end_time}")
    if not 0 <= args.sensor_seed < 2 ** 63:
        ap.error(f"--sensor-seed must be in 0..2^63-1, got {args.sensor_seed}")
    if not Path(args.sensor_dir).is_dir():
        ap.error(f"--sensor-dir {args.sensor_dir}: not a directory")
    return period_us


def warm_up(ls: Lockstep) -> None:
    """Load (or compile) the compiled step before the handshake, so the first exchange is fast."""
    x = ls.x.copy()
    rows = np.empty((S.N_STATE,)), np.empty(6), np.empty(ls._log_w.shape[1:])
    advance_into(x, ls.u_held, ls._winds.copy(), ls._prof, ls.p, 1e-3, np.empty((6, S.N_STATE)),
                 np.empty_like(ls._out), np.empty_like(ls._aux), *rows, np.empty(6))
    if ls.sensors is not None:        # on a throw-away suite: the run's streams stay untouched
        spare = SensorSuite(ls.p, ls.sensors.seed, paths=ls.sensors.files)
        advance_sensed_into(ls.x.copy(), ls.u_held, ls._winds.copy(), ls._prof, ls.p, 1e-3,
                            np.empty((6, S.N_STATE)), np.empty_like(ls._out), np.empty_like(ls._aux), *rows,
                            np.empty(6), 0, 1000, spare.state, spare.frame)
    # and the step encoder (a scratch encode: it writes only its own buffer)
    ls._encoder.encode(ls.period_us, ls.x, ls._out, ls.frame, 0, ls.vehicle_id, 1)
    # and the whole exchange in one call (Lockstep.take_step), with and without sensors: an empty
    # datagram is declined before anything is read or written
    enc = ls._encoder
    common = (np.zeros(N_INTS, dtype=np.int64), 1.0, np.zeros(6), x, ls._winds.copy(), ls._prof, ls.p, 1e-3,
              np.empty((6, S.N_STATE)), np.empty_like(ls._out), np.empty_like(ls._aux), *rows, np.empty(6),
              np.empty(1, np.float32), enc.g, enc.w, np.empty_like(enc.buf), np.empty_like(enc.counts))
    exchange_into(b"", *common, enc.no_frame, ls.period_us)
    if ls.sensors is not None:
        exchange_sensed_into(b"", *common, spare.state, spare.frame, 1000, ls.period_us)


class Shell:
    """Drives a Lockstep over a link: handshake, pacing, re-sends, peer timeout, stop."""

    def __init__(self, ls: Lockstep, link, args, wall_start: float | None = None) -> None:
        self.ls = ls
        self.link = link
        self.args = args
        self.stop_request: str | None = None   # set by a signal
        self.stop_reason: str | None = None
        self.fatal_message: str | None = None
        self.wall_start = _perf() if wall_start is None else wall_start
        self.loop_start: float | None = None
        self.loop_end: float | None = None
        self.t_start_us = ls.t_us
        self.time_send_s = 0.0
        self.time_recv_s = 0.0
        self.answers_whole = False   # run_lockstep: answers taken from the raw datagrams (take_answer)
        self.answers_taken = 0       # ... and how many were (the rest were parsed into messages)
        self.answer_waits = TimingStats()  # per exchange: state sent -> its command received (fixed memory)
        self.time_pace_s = 0.0
        self.next_heartbeat = 0.0
        self.next_progress = 0.0

    # --- signals -------------------------------------------------------------------------
    def _on_signal(self, signum, _frame) -> None:
        self.stop_request = signal.Signals(signum).name

    def install_signals(self) -> dict:
        old = {}
        for sig in (signal.SIGINT, signal.SIGTERM):
            old[sig] = signal.signal(sig, self._on_signal)
        return old

    # --- small helpers -------------------------------------------------------------------
    def _send(self, msgs) -> None:
        t0 = _perf()
        self.link.send_messages(msgs)
        self.time_send_s += _perf() - t0

    def _send_state(self) -> None:
        """The state of t_k: one compiled datagram with the link's next sequence numbers, or the
        codec's messages where the compiled encoder leaves them to it (Lockstep.state_datagram)."""
        t0 = _perf()
        codec0 = self.ls.time_codec_s + self.ls.time_sensor_codec_s
        link = self.link
        mav = link.mav
        got = None if link.signed else self.ls.state_datagram(mav.seq, mav.srcSystem, mav.srcComponent)
        if got is None:
            link.send_messages(self.ls.state_messages())
        else:
            data, frames = got
            link.send(data, frames)
            mav.seq = (mav.seq + frames) % 256
        # the encoding is the codec's share of the time split, not the link's
        self.time_send_s += _perf() - t0 - (self.ls.time_codec_s + self.ls.time_sensor_codec_s - codec0)

    def _heartbeat_due(self, now: float, status: int) -> None:
        if now >= self.next_heartbeat:
            self._send([self.ls.heartbeat(status), self.ls.scale_message()])   # + HIL_ACTUATOR_SCALE
            self.next_heartbeat = now + HEARTBEAT_PERIOD_S

    def _progress_due(self, now: float) -> None:
        if self.args.progress > 0 and now >= self.next_progress:
            if self.loop_start is not None and now > self.loop_start:
                ls = self.ls
                sim_s = (ls.t_us - self.t_start_us) * 1e-6
                print(f"vamex-sim: t = {ls.t_us * 1e-6:.3f} s, {ls.counters.exchanges} exchanges, "
                      f"{sim_s / (now - self.loop_start):.2f}x real time, resends {ls.counters.resends}",
                      file=sys.stderr, flush=True)
            self.next_progress = now + self.args.progress

    def _stopping(self) -> bool:
        if self.stop_request is not None:
            self.stop_reason = self.stop_request
        elif self.ls.stop_reason is not None:
            self.stop_reason = self.ls.stop_reason
        return self.stop_reason is not None

    # --- phases --------------------------------------------------------------------------
    def wait_for_flight_software(self) -> bool:
        """Heartbeats at 1 Hz until the flight software's HEARTBEAT; False on timeout or stop."""
        ls, link = self.ls, self.link
        deadline = _perf() + self.args.wait
        while True:
            if self._stopping():
                return False
            now = _perf()
            self._heartbeat_due(now, mv.MAV_STATE_STANDBY)
            if now >= deadline:
                self.stop_reason = STOP_NO_PEER
                self.fatal_message = (f"no HEARTBEAT from the flight software (system {ls.vehicle_id}, a component "
                                      f"other than {SIM_COMPONENT}) within --wait {self.args.wait:g} s on "
                                      f"{link.url}; is vamex-fsw running with --vehicle-id {ls.vehicle_id}?")
                return False
            for msg in link.recv(min(self.next_heartbeat, deadline, now + 0.1) - now):
                if ls.is_flight_software_heartbeat(msg):
                    link.wait_ready(max(0.0, min(2.0, deadline - _perf())))
                    return True
                if msg.get_msgId() == mv.MAVLINK_MSG_ID_COMMAND_LONG:
                    replies = ls.handle(msg)   # a shutdown before the start is honoured too
                    if replies:
                        self._send(replies)
                else:
                    ls.counters.ignored += 1

    def _take_chunks(self, chunks) -> None:
        """Received datagrams in order: the ordinary answer taken whole, with the step it starts
        and the next state's datagram in the same compiled call (Lockstep.take_step) or alone
        (Lockstep.take_answer), anything else parsed and handled message by message, as
        _dispatch does."""
        ls, link = self.ls, self.link
        take_step, take, mav = ls.take_step, ls.take_answer, link.mav
        for chunk in chunks:
            t0 = _perf_ns()
            plant0 = ls.time_plant_s
            if take_step(chunk, mav.seq, mav.srcSystem, mav.srcComponent) or take(chunk):
                # the physics in take_step is the plant's time, not the parse's
                link.parsed(chunk, 1, _perf_ns() - t0 - int((ls.time_plant_s - plant0) * 1e9))
                self.answers_taken += 1
            else:
                msgs = link.parse(chunk)
                if msgs:
                    self._dispatch(msgs)

    def _dispatch(self, msgs) -> None:
        handle = self.ls.handle
        for msg in msgs:
            replies = handle(msg)
            if replies:
                self._send(replies)

    def _pace(self) -> None:
        """Sleep (while serving the link) until the wall time of t_k at --speed."""
        ls = self.ls
        deadline = self.loop_start + (ls.t_us - self.t_start_us) * 1e-6 / self.args.speed
        t0 = _perf()
        while True:
            remaining = deadline - _perf()
            if remaining <= 0.0 or self._stopping():
                break
            self._dispatch(self.link.recv(remaining))
        self.time_pace_s += _perf() - t0

    def run_lockstep(self) -> int:
        ls, link, args = self.ls, self.link, self.args
        send_state = self._send_state
        # raw datagrams, the ordinary answer taken whole; or the link's parsed messages
        self.answers_whole = link.light_parsing and ls.compiled_codec
        recv, dispatch = (link.recv_chunks, self._take_chunks) if self.answers_whole else (link.recv, self._dispatch)
        resend_s, peer_timeout_s = args.resend, args.peer_timeout
        pace = args.speed > 0.0
        wait_add = self.answer_waits.add
        self.loop_start = _perf()
        # progress on its own clock (--progress may be shorter than the 1 s heartbeat); off: never
        self.next_progress = self.loop_start + args.progress if args.progress > 0 else math.inf
        try:
            while True:
                if self._stopping():
                    return EXIT_OK
                if ls.end_reached:
                    self.stop_reason = STOP_END
                    return EXIT_OK
                now = _perf()
                if now >= self.next_heartbeat:
                    self._heartbeat_due(now, mv.MAV_STATE_ACTIVE)
                if now >= self.next_progress:
                    self._progress_due(now)
                if pace:
                    self._pace()
                    if self._stopping():
                        return EXIT_OK
                send_state()
                first = last = now = _perf()
                answered = ls.counters.exchanges    # changes when take_step took the answer and stepped
                while not ls.has_command and ls.counters.exchanges == answered:
                    t0 = _perf()
                    got = recv(min(last + resend_s, first + peer_timeout_s) - t0)
                    now = _perf()
                    self.time_recv_s += now - t0
                    if got:
                        dispatch(got)
                        if ls.has_command or ls.counters.exchanges != answered:
                            break
                    if self._stopping():
                        return EXIT_OK
                    if now - first >= peer_timeout_s:
                        self.stop_reason = STOP_PEER_LOST
                        self.fatal_message = (
                            f"the flight software (system {ls.vehicle_id}) stopped answering: no valid "
                            f"HIL_ACTUATOR_CONTROLS for t = {ls.t_us * 1e-6:.6f} s (time_usec {ls.t_us}) within "
                            f"--peer-timeout {peer_timeout_s:g} s; stopping the simulation")
                        return EXIT_PEER_LOST
                    if now - last >= resend_s:
                        send_state()
                        ls.counters.resends += 1
                        last = now
                wait_add(now - first)             # state out -> its command in (transport + fsw)
                if ls.has_command:                # taken, not yet stepped (take_step did both)
                    ls.step()
        finally:
            self.loop_end = _perf()

    # --- end -----------------------------------------------------------------------------
    def summary(self, exit_code: int) -> dict:
        ls = self.ls
        end = _perf()
        loop_wall = ((self.loop_end or end) - self.loop_start) if self.loop_start is not None else 0.0
        sim_s = (ls.t_us - self.t_start_us) * 1e-6
        n = ls.counters.exchanges
        st = self.link.stats
        own = loop_wall - self.time_recv_s - self.time_send_s - self.time_pace_s - ls.time_plant_s
        parse_s = self.link.parse_ns * 1e-9
        # inside the receive time (the work part of it); with answers taken whole, in the shell's own
        parse_in_recv_s = 0.0 if self.answers_whole else parse_s
        waits = self.answer_waits
        wait_median_us = waits.median() * 1e6 if waits.count else None
        wait_p99_us = waits.quantile(0.99) * 1e6 if waits.count else None
        return {
            "answer_wait_us_median": wait_median_us,
            "answer_wait_us_p99": wait_p99_us,
            "vehicle_id": ls.vehicle_id,
            "link": self.link.url,
            "stop_reason": self.stop_reason,
            "exit_code": exit_code,
            "sim_time_s": ls.t_us * 1e-6,
            "t_final_us": ls.t_us,
            "period_us": ls.period_us,
            "exchanges": n,
            "answers_taken_whole": self.answers_taken,
            "wall_time_s": end - self.wall_start,
            "lockstep_wall_s": loop_wall,
            "speed_target": self.args.speed,
            "realtime_factor": sim_s / loop_wall if loop_wall > 0 else None,
            **{k: v for k, v in ls.counters.as_dict().items() if k != "exchanges"},
            "first_refusal": ls.first_refusal,
            "link_stats": st.as_dict(),
            "bad_frames": st.rx_bad_crc + st.rx_truncated + st.rx_unknown,
            "spin": {"budget_us": round(self.link.spin_s * 1e6, 3), **self.link.spin_counts},
            "time_split_s": {
                "plant": ls.time_plant_s,
                "codec": ls.time_codec_s,
                "sensor_codec": ls.time_sensor_codec_s,
                "link_send": self.time_send_s,
                "link_recv_and_wait": self.time_recv_s,
                "link_parse": parse_s,
                "pacing": self.time_pace_s,
                "shell_other": own - ls.time_codec_s - ls.time_sensor_codec_s,
            },
            "own_us_per_exchange": (own * 1e6 / n) if n else None,
            # all the simulator's work per exchange, waiting excluded: compiled step, codecs,
            # shell, send, parse (bench/lockstep.py adds the flight software's)
            "work_us_per_exchange": ((own + ls.time_plant_s + self.time_send_s + parse_in_recv_s) * 1e6 / n)
            if n else None,
            "truth_log": self.args.truth_log,
            "sensors": None if ls.sensors is None else {
                "seed": ls.sensors.seed, "enabled": ls.sensors.enabled,
                "files": {k: str(v) for k, v in ls.sensors.files.items()},
                "messages": ls.sensor_messages,
                "codec_us_per_exchange": ls.time_sensor_codec_s * 1e6 / max(1, n + 1)},
        }

    @staticmethod
    def format_summary(s: dict) -> str:
        n = s["exchanges"]
        per = (lambda v: f"{v * 1e6 / n:8.1f} us/exchange") if n else (lambda v: "")
        st = s["link_stats"]
        rtf = s["realtime_factor"]
        target = "as fast as possible" if s["speed_target"] == 0 else f"target {s['speed_target']:g}x"
        split = s["time_split_s"]
        sp = s["spin"]
        lines = [
            f"vamex-sim summary (vehicle {s['vehicle_id']}, {s['link']})",
            f"  stop reason         {s['stop_reason']} (exit {s['exit_code']})",
            f"  simulated time      {s['sim_time_s']:.6f} s (time_usec {s['t_final_us']})",
            f"  exchanges           {n} (period {s['period_us']} us, {s['period_us'] // 1000} RK4 steps of 1 ms each)",
            f"  wall time           {s['wall_time_s']:.3f} s total, {s['lockstep_wall_s']:.3f} s in lockstep",
            f"  real-time factor    {rtf:.2f}x ({target})" if rtf else f"  real-time factor    - ({target})",
            f"  resends             {s['resends']}",
            f"  commands ignored    stale {s['stale']}, duplicate {s['duplicates']}, not lockstep "
            f"{s['not_lockstep']}, other system {s['other_system']}",
            f"  commands refused    {s['refused']}" + (f" (first: {s['first_refusal']})" if s["first_refusal"] else ""),
            f"  disarmed exchanges  {s['disarmed']} (motors off)",
            f"  COMMAND_LONG        {s['commands']} answered; other messages ignored {s['ignored']}",
            f"  bad frames          {s['bad_frames']} (bad crc {st['rx_bad_crc']}, truncated {st['rx_truncated']}, "
            f"unknown {st['rx_unknown']}; {st['rx_bad_bytes']} bytes skipped)",
            f"  link                rx {st['rx_frames']} frames, tx {st['tx_sends']} sends / {st['tx_frames']} frames, "
            f"{st['tx_dropped']} sends dropped; answers taken whole {s.get('answers_taken_whole', 0)}",
            "  wall time split     " + ", ".join(f"{k} {v:.3f} s" for k, v in split.items()),
            f"  spin before block   {sp['budget_us']:g} us: {sp['spins']} waits spun, {sp['hits']} answered within it, "
            f"{sp['backoffs']} back-offs",
        ]
        if n:
            lines.append(f"  per exchange        plant {per(split['plant']).strip()}, codec "
                         f"{per(split['codec']).strip()}, shell {per(split['shell_other']).strip()}, "
                         f"send {per(split['link_send']).strip()}, recv+wait {per(split['link_recv_and_wait']).strip()}")
        sensors = s.get("sensors")
        lines.append("  sensors             off" if sensors is None else
                     f"  sensors             seed {sensors['seed']}, on: "
                     f"{', '.join(k for k, v in sensors['enabled'].items() if v) or 'none'}; "
                     f"{sensors['messages']} messages")
        if s["truth_log"]:
            lines.append(f"  truth log           {s['truth_log']}")
        return "\n".join(lines)


def write_truth_log(path: str, ls: Lockstep, summary: dict) -> None:
    """FILE.npz: the rows still in the lockstep's block go to the spool files, from which the npz
    is assembled in chunks through a temporary file and a rename (a reader never sees half a
    file); then the spool files are removed (simulator/truth_log.py). A lockstep without a
    spool sink (its log in memory) is written with np.savez the same way."""
    sink = ls.truth_sink
    summary_json = np.array(json.dumps(summary))
    if isinstance(sink, SpoolSink) and sink.path == Path(path):
        ls.flush_truth()
        sink.finish(ls.t0_us, ls.period_us, {**ls.truth_scalars(), "summary_json": summary_json})
        return
    path = Path(path)
    tmp = path.with_name(path.name + ".tmp")
    with open(tmp, "wb") as f:
        np.savez(f, **ls.truth(), summary_json=summary_json)
    os.replace(tmp, path)


def main(argv=None) -> int:
    wall_start = _perf()
    # until the lockstep shell takes them over, SIGINT and SIGTERM end the process at once with
    # the signal's default action: start-up (loading or compiling the plant) has nothing to save
    # and can sit in one long compiled call, during which no Python handler could run
    for sig in (signal.SIGINT, signal.SIGTERM):
        signal.signal(sig, signal.SIG_DFL)
    ap = build_parser()
    args = ap.parse_args(argv)
    period_us = _check_args(ap, args)
    use_single_runtime()   # zenoh's runtimes on one thread, before any session opens (ZENOH_RUNTIME wins)
    n = args.vehicle_id
    url = args.connect or default_url(n)
    try:
        vp = load_vehicle(args.vehicle)
        wind, scenario = wind_options(args)
        p = plant.pack(vp)
        dust = {} if scenario is None or scenario.dust is None else scenario.dust.sensor_overrides()
        sensors = (SensorSuite(p, args.sensor_seed, directory=args.sensor_dir, overrides=dust)
                   if args.sensors == "on" else None)
    except (ParameterError, SensorSuiteError, ValueError) as exc:
        _prog_error(str(exc))
        return EXIT_USAGE
    end_us = None if args.end_time is None else int(round(args.end_time * 1e6))
    # the truth log streams to spool files beside FILE.npz (bounded memory, simulator/truth_log.py),
    # created before the run so that a target that cannot be written is a usage error now
    sink = SpoolSink(args.truth_log) if args.truth_log is not None else None
    try:
        ls = Lockstep(vp, vehicle_id=n, period_us=period_us, wind=wind, scenario=scenario, end_time_us=end_us,
                      log=sink is not None, sink=sink, p=p, sensors=sensors,
                      compiled_codec=args.codec == "compiled")
    except ValueError as exc:         # a sensor setting the exchange period cannot run with
        _prog_error(str(exc))
        return EXIT_USAGE
    warm_up(ls)
    if sink is not None:
        try:
            sink.open()
        except OSError as exc:
            _prog_error(f"--truth-log {args.truth_log}: {exc.strerror or exc}")
            return EXIT_USAGE
    try:
        link = open_link(url, source_system=n, source_component=SIM_COMPONENT, peer_timeout_s=args.peer_timeout)
        link.light = True      # the lockstep messages as hot_codec.LightMessage (issue 12)
        link.spin_s = args.spin_us * 1e-6
    except LinkError as exc:
        if sink is not None:
            sink.discard()
        _prog_error(str(exc))
        return EXIT_USAGE

    shell = Shell(ls, link, args, wall_start)
    old_handlers = shell.install_signals()
    install_signal_wakeup()  # a signal ends the link wait it lands in at once (protocol/wakeup.py)
    faulthandler.register(signal.SIGUSR2, all_threads=True)  # kill -USR2 PID: every thread's stack on stderr
    rc = EXIT_ERROR
    try:
        print(f"vamex-sim: vehicle {n} on {url}, {1e6 / period_us:g} Hz lockstep, waiting up to "
              f"{args.wait:g} s for the flight software", file=sys.stderr, flush=True)
        if shell.wait_for_flight_software():
            print("vamex-sim: flight software found, lockstep running", file=sys.stderr, flush=True)
            rc = shell.run_lockstep()
        else:
            rc = EXIT_NO_PEER if shell.stop_reason == STOP_NO_PEER else EXIT_OK
    finally:
        summary = shell.summary(rc)
        try:
            if args.truth_log:
                write_truth_log(args.truth_log, ls, summary)
            if args.summary_json:
                Path(args.summary_json).write_text(json.dumps(summary, indent=1))
        finally:
            if shell.fatal_message:
                _prog_error(shell.fatal_message)
            print(Shell.format_summary(summary), flush=True)
            try:
                link.send_messages([ls.heartbeat(mv.MAV_STATE_POWEROFF)])
            finally:
                link.close()
                for sig, handler in old_handlers.items():
                    signal.signal(sig, handler)
    return rc


def run() -> None:
    """Console-script entry: main(), then an immediate process exit (protocol/fast_exit.py)."""
    run_and_exit(main)


if __name__ == "__main__":
    run()
