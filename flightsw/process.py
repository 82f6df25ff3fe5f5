"""vamex-fsw: the flight-software process (thin I/O shell around flightsw.autopilot).

    vamex-fsw [--vehicle-id N] [--sim URL] [--gcs URL ...] [--rate HZ] [--mission FILE --autostart]
              [--navigation truth|estimator] [--nav-config FILE] [--balloon-estimator FILE]

Links (protocol/links.py URLs): the simulator on --sim (default zenoh/vamex/N?role=fsw), the
ground stations on every --gcs (default zenoh/vamex/N?role=fsw-gcs; udpout:HOST:PORT to reach a
QGroundControl/MAVProxy listening on 14550, udpin:HOST:PORT to be reached, e.g. by MAVSDK;
--gcs none for no ground station). We send as system N, component 1 (MAV_COMP_ID_AUTOPILOT1).

The simulator's sensor messages go through a FrameAssembler (protocol/sensor_messages.py); the
state that closes a step is answered with that step's sensor frame, which steps the navigator
(flightsw/navigation/navigator.py); with navigation = estimator the controller flies on its
estimate, and a step whose announced sensor messages have not all arrived is not answered (the
simulator re-sends it), so lost packets never change a flight.

One thread, one loop: wait for the simulator (at most 5 ms), answer its state at once (the hot
path: decode, navigator and control step, encode, one send), then poll the ground-station links (every 5 ms)
and run the wall-clock work (every 20 ms: heartbeat, status streams, mission-upload timeouts,
detection of a lost simulator, the ground-station loss failsafe). Zenoh links with the same
session settings share one session. See docs/processes.md.
"""
from __future__ import annotations

import argparse
import dataclasses
import faulthandler
import math
import signal
import sys
import time
from pathlib import Path

import numpy as np

from protocol import mavlink_vamex as mav
from protocol.fast_exit import run_and_exit
from protocol.hot_codec import parse_frames
from protocol.hot_decode import whole_step_closed
from protocol.hot_encode import geodesy_constants
from protocol.link_zenoh import open_session, session_options
from protocol.zenoh_runtime import use_single_runtime
from protocol.links import DEFAULT_SPIN_US, LinkError, open_link
from protocol.missions import MissionFileError, load_mission
from protocol.sensor_frame import new_frame
from protocol.sensor_messages import CLOSED, INCOMPLETE, MESSAGE_BITS, FrameAssembler
from protocol.signing import Signer, load_key
from protocol.timing_stats import TimingStats
from protocol.wakeup import install_signal_wakeup

from .control import controller as C
from .autopilot import Autopilot, answer_values, command_from_into, command_step_into
from .autopilot_config import DEFAULT_AUTOPILOT, AutopilotConfigError, load_autopilot_config
from .services.commands import CommandHandler
from .control.controller_params import DEFAULT_CONTROLLER, ControllerParamsError, load_controller_params
from .failsafe import GcsWatch
from .quick_exchange import Q_ANSWERED, Q_COMMANDED, QuickExchange
from .services.mission_protocol import MissionProtocol
from .navigation.balloon_params import DEFAULT_BALLOON_ESTIMATOR
from .navigation.navigator import Navigator
from .navigation.params import DEFAULT_NAV
from .services.param_protocol import BROADCAST, ParamProtocol
from .services.telemetry import HEARTBEAT_INTERVAL_S, SIM, WALL, Streams, Telemetry, statustext

COMPONENT_ID = mav.MAV_COMP_ID_AUTOPILOT1
ID_HIL_STATE = mav.MAVLINK_MSG_ID_HIL_STATE_QUATERNION
ID_ROPE_STATE = mav.MAVLINK_MSG_ID_ROPE_STATE
ID_ACTUATOR_SCALE = mav.MAVLINK_MSG_ID_HIL_ACTUATOR_SCALE
ID_ACTUATOR_CONTROLS = mav.MAVLINK_MSG_ID_HIL_ACTUATOR_CONTROLS
# the messages of a step before its HIL_STATE_QUATERNION: into the FrameAssembler
SENSOR_IDS = frozenset(MESSAGE_BITS) | {mav.MAVLINK_MSG_ID_SENSOR_STEP}
SIM_WAIT_S = 0.005          # longest wait for the simulator before the ground stations are polled
GCS_POLL_S = 0.005
TICK_S = 0.02
ROPE_WAIT_S = 0.05          # a HIL state whose ROPE_STATE has not come after this is answered alone

MISSION_MSGS = frozenset({"MISSION_COUNT", "MISSION_ITEM_INT", "MISSION_ITEM", "MISSION_REQUEST_LIST",
                          "MISSION_REQUEST_INT", "MISSION_REQUEST", "MISSION_CLEAR_ALL", "MISSION_ACK"})
PARAM_MSGS = frozenset({"PARAM_REQUEST_LIST", "PARAM_REQUEST_READ", "PARAM_SET"})
COMMAND_MSGS = frozenset({"COMMAND_LONG", "COMMAND_INT", "SET_MODE", "MISSION_SET_CURRENT", "TIMESYNC"})
# with --gcs-key, the only messages taken from a ground station without a valid signature: reads
# (docs/processes.md). A GCS HEARTBEAT is not one: an unsigned station never counts as connected.
UNSIGNED_READS = frozenset({mav.MAVLINK_MSG_ID_PARAM_REQUEST_LIST, mav.MAVLINK_MSG_ID_PARAM_REQUEST_READ,
                            mav.MAVLINK_MSG_ID_MISSION_REQUEST_LIST, mav.MAVLINK_MSG_ID_MISSION_REQUEST_INT,
                            mav.MAVLINK_MSG_ID_MISSION_REQUEST, mav.MAVLINK_MSG_ID_TIMESYNC})


def _zenoh_session_key(url: str):
    """The session-level part of a zenoh URL (links with equal keys share a session)."""
    if not url.startswith("zenoh/"):
        return None
    # from the parsed options, so that scouting=off and scouting=0 share one session
    return tuple(sorted((k, repr(v)) for k, v in session_options(url).items()))


class FlightSoftware:
    def __init__(self, ap: Autopilot, sim_url: str, gcs_urls: list[str], system_id: int,
                 verbose: bool = True, keep_timings: bool = False, gcs_key: bytes | None = None,
                 compiled_step: bool = True, spin_s: float = 0.0):
        self.ap = ap
        self.system_id = system_id
        self.verbose = verbose
        self.streams = Streams()
        self.tm = Telemetry(ap, system_id)
        self.mp = MissionProtocol(ap, ap.home, ap.validation_limits)
        self.pp = ParamProtocol(ap)
        self.ch = CommandHandler(ap, self.tm, self.streams, system_id, COMPONENT_ID)
        self._sessions: dict = {}
        self.sim = None
        self.gcs: list = []
        self._stop = False
        self._pending_hil = None
        self._pending_frame = None     # the sensor frame of the pending state's step (or None)
        self.frames = FrameAssembler()   # sensor messages -> the frame of each step
        self.unannounced = 0           # states not answered: on the estimator, no SENSOR_STEP came
        self._rope_seen = False        # has this simulator ever sent ROPE_STATE?
        self._pending_rope = None
        self._pending_since = 0.0
        self._last_out = None
        self._last_bytes = b""
        self._hil_wall: float | None = None
        self._hil_fresh = False
        self._resets_seen = 0
        self.gcs_ignored = 0
        self.gcs_errors = 0
        self.sim_ignored = 0
        self.sim_errors = 0
        self.gcs_watch = GcsWatch()       # peers (link, sysid, compid): loss and its failsafe
        self.work_ns = 0
        self.work_n = 0
        self.on_sim_ns = 0        # everything done with the simulator's messages (the answer included)
        self.send_ns = 0
        self.answer_ns = 0        # compiled steps: from the datagram's decode to the answer sent
        # own work per exchange for --stats, in fixed memory (a list grew 33 bytes an exchange)
        self.timings: TimingStats | None = TimingStats() if keep_timings else None
        self.signer: Signer | None = None
        self.fast_steps = 0       # steps decoded whole by the compiled path (the rest message by message)
        self.compiled_step = False
        self._quick = QuickExchange()   # the ordinary exchange in flight in one compiled call
        try:
            self.sim = self._open(sim_url)
            self.sim.light = True      # the lockstep messages as hot_codec.LightMessage (issue 12)
            self.sim.spin_s = spin_s   # poll for the next state before blocking (--spin-us)
            # each ordinary step datagram in one compiled call (protocol/hot_decode.py)
            self.compiled_step = bool(compiled_step) and self.sim.light_parsing
            if self.compiled_step:     # ... and its truth numbers (Autopilot.step_truth)
                self.frames.truth_geodesy = geodesy_constants(ap.origin)
            for url in gcs_urls:
                self.gcs.append(self._open(url))
        except Exception:
            self.close()
            raise
        self._refused_told = [0] * len(self.gcs)
        if gcs_key is not None:
            self._sign_gcs_links(gcs_key)

    def _sign_gcs_links(self, key: bytes) -> None:
        """MAVLink 2 signing on the ground-station links (the simulator's stays unsigned). One
        Signer for all, so that a frame captured on one link is a replay on the others."""
        self.signer = Signer(key)
        for idx, link in enumerate(self.gcs):
            link.enable_signing(self.signer, link_id=idx % 256, accept_unsigned=UNSIGNED_READS.__contains__)

    def _report_refusals(self) -> None:
        """Tell when a link's refused frames reach 1, 2, 4, 8, ...: the first one at once, a
        flood in a few lines."""
        for idx, link in enumerate(self.gcs):
            n = link.stats.rx_refused
            if n > 0 and n >= 2 * self._refused_told[idx]:
                self._refused_told[idx] = n
                self.ap.events.append((mav.MAV_SEVERITY_WARNING, f"signing: refused {n} unsigned or badly "
                                       f"signed frame(s) on GCS link {idx}"))

    def signing_summary(self) -> str:
        return "; ".join(f"GCS link {i}: {s.rx_signed} signed, refused {s.rx_refused} (unsigned {s.rx_unsigned}, "
                         f"bad signature {s.rx_bad_signature}, replayed {s.rx_replayed})"
                         for i, s in enumerate(link.stats for link in self.gcs))

    # --- links ------------------------------------------------------------------------------
    def _open(self, url: str):
        kw = dict(source_system=self.system_id, source_component=COMPONENT_ID)
        key = _zenoh_session_key(url)
        if key is not None:
            if key not in self._sessions:
                self._sessions[key] = open_session(url)
            kw["session"] = self._sessions[key]
        return open_link(url, **kw)

    def close(self) -> None:
        for link in [self.sim] + self.gcs:
            if link is not None:
                try:
                    link.close()
                except Exception:
                    pass
        for s in self._sessions.values():
            try:
                s.close()
            except Exception:
                pass
        self._sessions.clear()

    def stop(self, *_args) -> None:
        self._stop = True

    def _broadcast(self, msgs: list) -> None:
        if not msgs:
            return
        for link in self.gcs:
            link.send_messages(msgs)

    def _send_replies(self, link, replies) -> None:
        direct = [m for to, m in replies if to != BROADCAST]
        if direct:
            link.send_messages(direct)
        self._broadcast([m for to, m in replies if to == BROADCAST])

    def _flush_events(self) -> None:
        ap = self.ap
        msgs = []
        for source in (ap.events, self.mp.events, self.pp.events, self.ch.events):
            if source:
                for sev, text in source:
                    msgs.extend(statustext(sev, text))
                    if self.verbose:
                        t = ap.t_us / 1e6 if ap.t_us is not None else float("nan")
                        print(f"vamex-fsw[{self.system_id}] t={t:.3f}: {text}", file=sys.stderr, flush=True)
                source.clear()
        if ap.reached:
            msgs.extend(mav.MAVLink_mission_item_reached_message(s) for s in ap.reached)
            ap.reached.clear()
        if ap.mission_changed:
            ap.mission_changed = False
            msgs.append(self.tm.mission_current())
        self._broadcast(msgs)

    # --- simulator (hot path) -------------------------------------------------------------------
    def _on_sim(self, msgs, now: float) -> None:
        for m in msgs:                         # one message that raises must not cost the rest
            try:
                self._on_sim_message(m, now)
            except Exception as e:             # nothing the simulator sends may stop the vehicle
                self.sim_errors += 1
                if self.verbose:
                    print(f"vamex-fsw[{self.system_id}]: simulator message ignored: {e!r}", file=sys.stderr, flush=True)

    def _on_sim_chunks(self, chunks, now: float) -> None:
        """The received datagrams in order: an ordinary step whole (_whole_step), the rest as messages."""
        sim = self.sim
        for chunk in chunks:
            if not self._whole_step(chunk, now):
                msgs = sim.parse(chunk)
                if msgs:
                    self._on_sim(msgs, now)

    def _whole_step(self, chunk: bytes, now: float) -> bool:
        """A step datagram decoded in one compiled call (FrameAssembler.decode_whole_step) and
        answered, with the state _on_sim_message would leave; False (nothing done) for any
        datagram that is not an ordinary new step, or while a state waits for its ROPE_STATE.
        An ordinary exchange in flight on truth navigation is answered by the same call
        (flightsw/quick_exchange.py), and sent before anything else is done."""
        if self._pending_hil is not None or self._pending_rope is not None:
            return False
        t0 = time.perf_counter_ns()
        ap, fa, sim = self.ap, self.frames, self.sim
        fa.require_announcement = ap.on_estimator
        t_quick = ap.quick_time() if self.compiled_step else None
        status = t1 = t2 = None
        if t_quick is None:
            got = fa.decode_whole_step(chunk, self.system_id)
        else:
            mav = sim.mav
            ran = self._quick.run(chunk, fa, self.system_id, ap, t_quick, ap.quick_flag(), mav.seq, mav.srcSystem,
                                  mav.srcComponent)
            if ran is None or ran[0] < 0:
                return False
            status = ran[0]
            if status == Q_ANSWERED:
                t1 = time.perf_counter_ns()
                try:
                    sim.send(self._quick.answer(), 1)
                except Exception as e:     # a link closed underneath: as a lost answer, the bookkeeping goes on
                    self.sim_errors += 1
                    if self.verbose:
                        print(f"vamex-fsw[{self.system_id}]: answer not sent: {e!r}", file=sys.stderr, flush=True)
                mav.seq = (mav.seq + 1) % 256
                t2 = time.perf_counter_ns()
                self.answer_ns += t2 - t0
            got = whole_step_closed(fa, ran[1], ran[2])   # (answered: a new step, never None)
        if got is None:
            return False
        frame, state_pos, frames = got
        self.fast_steps += 1
        self._rope_seen = True
        self._pending_since = now
        try:
            if status == Q_ANSWERED or status == Q_COMMANDED:
                sim.parsed(chunk, frames, (t1 or time.perf_counter_ns()) - t0)
                self._quick_answered(status, frame, chunk, state_pos, now, t0, t1, t2)
            elif fa.truth_ok:
                sim.parsed(chunk, frames, time.perf_counter_ns() - t0)
                self._exchange_truth(fa.truth, frame, chunk, state_pos, now, t0)
            else:                          # a truth value the autopilot refuses: it says why
                hil, rope = parse_frames(chunk[state_pos:], None, light=True)[0]
                sim.parsed(chunk, frames, time.perf_counter_ns() - t0)
                self._exchange(hil, rope, frame, now)
        except Exception as e:             # as _on_sim: nothing the simulator sends may stop the vehicle
            self.sim_errors += 1
            if self.verbose:
                print(f"vamex-fsw[{self.system_id}]: simulator step ignored: {e!r}", file=sys.stderr, flush=True)
        return True

    def _on_sim_message(self, m, now: float) -> None:
        mid = m.get_msgId()                    # not m.id: a field named "id" (HIL_GPS, STATUSTEXT) hides it
        if m.get_srcSystem() != self.system_id:
            self.sim_ignored += 1
            return
        if mid == ID_HIL_STATE:
            fa = self.frames
            # on the estimator every step must be announced (SENSOR_STEP), even the first one
            fa.require_announcement = self.ap.on_estimator
            frame = fa.feed(m)
            ph = self._pending_hil
            if fa.status is not CLOSED:
                if fa.status is INCOMPLETE:       # a sensor message lost: wait for the re-send
                    if not fa.announced:
                        self._unannounced(m.time_usec)
                    return
                if ph is None or ph.time_usec != m.time_usec:
                    # a re-sent, duplicated or late state of a step already answered: the
                    # autopilot's cache answers it (or nobody, if older); the pending state of a
                    # newer step, and its frame, stay pending
                    self._exchange(m, None, None, now)
                    return
                frame = self._pending_frame       # the re-send of a closed step not answered yet
            elif not fa.sensors_seen:
                frame = None                      # a simulator without sensors
            pr = self._pending_rope
            if pr is not None and pr.time_usec == m.time_usec:
                self._pending_rope = None
                if ph is not None and ph.time_usec == m.time_usec:
                    self._pending_hil = self._pending_frame = None
                self._exchange(m, pr, frame, now)
            else:
                if ph is not None and ph.time_usec != m.time_usec and not self._rope_seen:
                    self._exchange(ph, None, self._pending_frame, now)   # a simulator without rope telemetry
                if ph is None or ph.time_usec != m.time_usec:
                    self._pending_since = now
                self._pending_hil, self._pending_frame = m, frame
        elif mid in SENSOR_IDS:
            self.frames.feed(m)
        elif mid == ID_ROPE_STATE:
            self._rope_seen = True
            ph = self._pending_hil
            if ph is not None and ph.time_usec == m.time_usec:
                frame, self._pending_hil, self._pending_frame = self._pending_frame, None, None
                self._exchange(ph, m, frame, now)
            else:
                self._pending_rope = m
        elif mid == ID_ACTUATOR_SCALE:         # the simulator's rotor-command scaling: checked
            self.ap.check_actuator_scale(m)    # before arming (flightsw/autopilot.py)
        else:
            self.sim_ignored += 1

    def _unannounced(self, t_us: int) -> None:
        """On the estimator, a state without SENSOR_STEP is not answered; said at 1, 10, 100, ..."""
        self.unannounced += 1
        n = self.unannounced
        if n == 10 ** (len(str(n)) - 1):
            self.ap.events.append((mav.MAV_SEVERITY_ERROR, f"navigation = estimator: state t={t_us} without "
                                   f"SENSOR_STEP not answered (#{n}); is the simulator's --sensors on?"))
            self._flush_events()

    def _exchange_truth(self, truth, frame, chunk: bytes, state_pos: int, now: float, t_rx: int) -> None:
        """_exchange for a step whose truth numbers the compiled decoder gave (Autopilot.step_truth):
        the answer goes out first; the navigator's step (on truth navigation), the two truth
        messages for telemetry and the telemetry itself follow it."""
        t0 = time.perf_counter_ns()
        ap = self.ap
        t_state = self.frames.last_closed         # the step decode_whole_step closed
        try:
            key = ap.step_truth(t_state, truth, frame)
            if key is None:                   # a late copy of an older state: no answer
                return
            t1, t2 = self._send_answer(key, t_rx)
        finally:
            ap.finish_step()
        if ap.t_us == t_state:
            ap.truth_messages_from(chunk, state_pos)
        self._after_answer(t_state, now, t0, t1, t2)

    def _send_answer(self, key, t_from: int) -> tuple[int, int]:
        """Pack the answer (time_usec, controls, armed flag) and send it: the times (ns) it was
        packed and sent; the answer latency counts from t_from."""
        sim = self.sim
        data = sim.pack_values(ID_ACTUATOR_CONTROLS, answer_values(key))
        t1 = time.perf_counter_ns()
        sim.send(data, 1)
        t2 = time.perf_counter_ns()
        self.answer_ns += t2 - t_from
        return t1, t2

    def _quick_answered(self, status: int, frame, chunk: bytes, state_pos: int, now: float, t0: int, t1, t2) -> None:
        """_exchange_truth for a step whose command the compiled exchange computed: answered
        already (Q_ANSWERED), or to be answered now with the controls held (Q_COMMANDED, a command
        that is not finite); then the autopilot's bookkeeping and what follows an answer."""
        ap = self.ap
        t_state = self.frames.last_closed
        try:
            key = ap.quick_answered(t_state, frame, status == Q_ANSWERED)
            if status == Q_COMMANDED:
                t1, t2 = self._send_answer(key, t0)
        finally:
            ap.finish_step()
        ap.truth_messages_from(chunk, state_pos)
        self._after_answer(t_state, now, t0, t1, t2)

    def _exchange(self, hil, rope, frame, now: float) -> None:
        t0 = time.perf_counter_ns()
        ap = self.ap
        out = ap.step(hil, rope, frame)
        if out is None:                       # a late copy of an older state: no answer
            return
        sim = self.sim
        if out is not self._last_out:
            self._last_out, self._last_bytes = out, sim.pack((out,))
        t1 = time.perf_counter_ns()
        sim.send(self._last_bytes, 1)
        t2 = time.perf_counter_ns()
        self._after_answer(hil.time_usec, now, t0, t1, t2)

    def _after_answer(self, t_state: int, now: float, t0: int, t1: int, t2: int) -> None:
        """What follows an answer: HIL freshness, telemetry due in simulated time, events; and the
        work counters (t0 start, t1 packed, t2 sent)."""
        ap = self.ap
        t = ap.t_us
        if t is not None and t == t_state:
            self._hil_wall = now
            if not self._hil_fresh:
                self._set_fresh(True)
        if ap.stats.time_resets != self._resets_seen:
            self._resets_seen = ap.stats.time_resets
            self.streams.reset_sim()
        if t is not None and t >= self.streams.next_sim_due:
            due = self.streams.due(SIM, t)
            self._broadcast(self.tm.build_messages(due))
        if ap.events or ap.reached or ap.mission_changed:
            self._flush_events()
        t3 = time.perf_counter_ns()
        self.work_ns += (t1 - t0) + (t3 - t2)
        self.send_ns += t2 - t1
        self.work_n += 1
        if self.timings is not None:
            self.timings.add(((t1 - t0) + (t3 - t2)) * 1e-9)

    def _set_fresh(self, fresh: bool) -> None:
        self._hil_fresh = fresh
        self.tm.hil_fresh = fresh
        if fresh:
            self.ap.events.append((mav.MAV_SEVERITY_INFO, "HIL data: simulator connected"))
        else:
            self.ap.events.append((mav.MAV_SEVERITY_CRITICAL, "HIL data lost: simulator not answering"))
        self._broadcast([self.tm.sys_status()])         # the sensor health at once, not at the next 1 Hz

    # --- ground stations ------------------------------------------------------------------
    def _on_gcs(self, idx: int, link, msgs, now: float) -> None:
        sysid = self.system_id
        for m in msgs:
            try:
                src, comp = m.get_srcSystem(), m.get_srcComponent()
                if src == sysid and comp == COMPONENT_ID:
                    continue
                tgt = getattr(m, "target_system", 0)
                if tgt not in (0, sysid):
                    continue
                tcomp = getattr(m, "target_component", 0)
                if tcomp not in (0, COMPONENT_ID):
                    continue
                t = m.get_type()
                if t in MISSION_MSGS:
                    for _peer, reply in self.mp.handle(m, idx, now):
                        link.send_messages([reply])
                elif t in PARAM_MSGS:
                    self._send_replies(link, self.pp.handle(m))
                elif t in COMMAND_MSGS:
                    self._send_replies(link, self.ch.handle(m, now, self._hil_fresh))
                elif t == "SET_POSITION_TARGET_LOCAL_NED":     # offboard setpoints (flightsw/offboard.py)
                    self.ap.offboard_setpoint(m)
                elif t == "HEARTBEAT" and m.type == mav.MAV_TYPE_GCS:
                    self.ap.events.extend(self.gcs_watch.heartbeat((idx, src, comp), now))
                else:
                    self.gcs_ignored += 1      # HEARTBEAT and what this vehicle does not use
            except Exception as e:             # a malformed message must never stop the vehicle
                self.gcs_errors += 1
                if self.verbose:
                    print(f"vamex-fsw[{sysid}]: ignored {m.get_type()}: {e!r}", file=sys.stderr, flush=True)
        self._flush_events()

    def _poll_gcs(self, now: float) -> None:
        for idx, link in enumerate(self.gcs):
            msgs = link.recv(0.0)
            if msgs:
                self._on_gcs(idx, link, msgs, now)
        errs = self.gcs_errors + self.sim_errors + sum(l.stats.rx_bad_crc + l.stats.rx_unknown + l.stats.rx_truncated
                                     + l.stats.rx_refused for l in self.gcs + [self.sim])
        self.tm.errors_comm = errs
        if self.signer is not None:
            self._report_refusals()

    # --- wall clock -------------------------------------------------------------------------------
    def _tick(self, now: float) -> None:
        ap = self.ap
        # a state alone is answered only when the simulator sends no rope telemetry at all; once
        # it does, a state whose ROPE_STATE was lost waits for the re-send (lockstep stays exact)
        if self._pending_hil is not None and not self._rope_seen and now - self._pending_since > ROPE_WAIT_S:
            ph, self._pending_hil = self._pending_hil, None
            frame, self._pending_frame = self._pending_frame, None
            self._exchange(ph, None, frame, now)
        cfg = ap.config
        events, change = self.gcs_watch.check(now, cfg.gcs_loss_timeout_s, cfg.gcs_loss_action, ap.mode)
        ap.events.extend(events)
        if change == "hold":                  # the ground-station loss failsafe (flightsw/failsafe.py)
            ap.hold()
        elif change == "land":
            ap.land()
        fresh = self._hil_wall is not None and now - self._hil_wall < ap.config.hil_timeout_s
        if fresh != self._hil_fresh:
            self._set_fresh(fresh)
        for peer, reply in self.mp.tick(now):
            self.gcs[peer].send_messages([reply])
        if now >= self._next_heartbeat:
            self._next_heartbeat = max(self._next_heartbeat + HEARTBEAT_INTERVAL_S, now)
            hb = self.tm.heartbeat()
            self._broadcast([hb])
            self.sim.send_messages([hb])
        due = self.streams.due(WALL, int(now * 1e6))
        if due:
            self._broadcast(self.tm.build_messages(due))
        self._flush_events()

    # --- loop --------------------------------------------------------------------------------------
    def run(self, duration_s: float | None = None) -> None:
        sim = self.sim
        now = time.monotonic()
        end = None if duration_s is None else now + duration_s
        self._next_heartbeat = now
        next_poll = now
        next_tick = now
        # raw datagrams for the compiled step decoder, or the link's parsed messages
        receive, handle = (sim.recv_chunks, self._on_sim_chunks) if self.compiled_step else (sim.recv, self._on_sim)
        while not self._stop:
            got = receive(SIM_WAIT_S)
            now = time.monotonic()
            if got:
                t0 = time.perf_counter_ns()
                handle(got, now)
                self.on_sim_ns += time.perf_counter_ns() - t0
            if now >= next_poll:
                self._poll_gcs(now)
                next_poll = now + GCS_POLL_S
            if now >= next_tick:
                self._tick(now)
                next_tick = now + TICK_S
                if end is not None and now >= end:
                    break

    def summary(self) -> str:
        st = self.ap.stats
        n = max(self.work_n, 1)
        mean = self.work_ns / n / 1000.0
        s = (f"exchanges {st.exchanges}, control steps {st.steps}, re-sent {st.resent}, bad states "
             f"{st.bad_states}, time resets {st.time_resets}; per exchange: own work (decode, "
             f"step, encode, pack, telemetry; not the link's parse) mean {mean:.1f} us")
        ts = self.timings
        if ts is not None and ts.count:
            s += (f", median {ts.median() * 1e6:.1f} us, p99 {ts.quantile(0.99) * 1e6:.1f} us, "
                  f"max {ts.max_s * 1e6:.0f} us")
        s += f"; transport send mean {self.send_ns / n / 1000.0:.1f} us"
        # the link's parse runs inside _on_sim_chunks with the compiled step, before _on_sim without
        parse_ns = self.sim.parse_ns if self.sim is not None and not self.compiled_step else 0
        s += f"; steps decoded whole (compiled) {self.fast_steps} of {st.exchanges}"
        if self.fast_steps:       # the critical path: what the simulator waits for, the wire aside
            s += f"; answer latency (decode to sent) {self.answer_ns / self.fast_steps / 1000.0:.1f} us"
        if self.sim is not None:
            sp = self.sim.spin_counts
            s += (f"; spin before block {self.sim.spin_s * 1e6:g} us: {sp['spins']} waits spun, {sp['hits']} "
                  f"answered within it, {sp['backoffs']} back-offs")
        # the whole of it, waiting excluded (bench/lockstep.py reads this)
        return s + (f"; work per exchange (parse, sensor frames, step, send) "
                    f"{(parse_ns + self.on_sim_ns) / n / 1000.0:.1f} us")

    def rx_summary(self) -> str:
        """What came in and what was dropped, per link (--stats): the garbage is counted here."""
        parts = []
        for name, link in [(f"gcs{i}", l) for i, l in enumerate(self.gcs)] + [("sim", self.sim)]:
            c = link.stats
            parts.append(f"{name} rx {c.rx_frames} frames, {c.rx_bad_crc} bad crc, {c.rx_truncated} truncated, "
                         f"{c.rx_unknown} unknown, {c.rx_bad_bytes} bad bytes")
        fc = self.frames.counters
        return ("; ".join(parts) + f"; messages ignored gcs {self.gcs_ignored} sim {self.sim_ignored}, "
                f"handler errors gcs {self.gcs_errors} sim {self.sim_errors}, commands refused {self.ch.refused}; "
                f"sensor frames {fc.frames} ({fc.sensor_messages} messages), waited for a re-send {fc.incomplete}, "
                f"sensor duplicates {fc.duplicates}, stale {fc.stale}, malformed {fc.malformed}, "
                f"unannounced {self.unannounced}")


def _warm_up(ap: Autopilot) -> None:
    """Load (or compile) every compiled function of the exchange path before the first state
    arrives, with the argument types the autopilot passes: one left out is loaded at the first
    step that needs it, which stalled the lockstep at take-off by 0.5 s with a warm cache and by
    seconds with a cold one (and kept a signal waiting that long)."""
    meas = C.make_meas(r=(0.0, 0.0, -0.2))
    x = C.init_state_packed(ap.p, meas, float(ap._idle_thrust))
    u = np.zeros(6)
    sig = np.zeros(C.N_SIGNAL)
    command_step_into(x, ap.p, meas, np.array([0.0, 0.0, -0.2]), float(ap.yaw_rate_c), ap.period_us * 1e-6,
                      float(ap.w2), u, sig, np.zeros(6))
    command_from_into(meas.copy(), x, ap.p, meas, np.array([0.0, 0.0, -0.2]), float(ap.yaw_rate_c),
                      ap.period_us * 1e-6, float(ap.w2), u, sig, np.zeros(6))     # Autopilot._quick_step's
    FrameAssembler().decode_whole_step(bytes(32), 1)    # the compiled step decoder (declines this)
    fa = FrameAssembler()                                # ... and the whole exchange (declines it too)
    fa.truth_geodesy = geodesy_constants(ap.origin)
    QuickExchange().run(bytes(32), fa, 1, ap, None, 0, 0, 1, 1)
    nav = ap.navigator
    if nav is not None:                  # the navigator's compiled step, then a fresh start
        f = new_frame()
        f[0] = 0.0
        nav.step(f, True)
        nav.reset()


def build_parser() -> argparse.ArgumentParser:
    p = argparse.ArgumentParser(prog="vamex-fsw", description="VaMEx flight software (MAVLink, lockstep HIL).")
    p.add_argument("--vehicle-id", type=int, default=1, help="MAVLink system id N (default 1)")
    p.add_argument("--sim", default=None, help="simulator link URL (default zenoh/vamex/N?role=fsw)")
    p.add_argument("--gcs", action="append", default=None,
                   help="ground-station link URL, repeatable (default zenoh/vamex/N?role=fsw-gcs; 'none' for none)")
    p.add_argument("--rate", type=float, default=250.0, help="control rate in Hz, 100..1000 (default 250)")
    p.add_argument("--mission", type=Path, default=None, help="mission file (.plan or QGC WPL 110) to load at start")
    p.add_argument("--autostart", action="store_true",
                   help="arm and start the mission at the first simulator state (t = 0), no ground station needed")
    p.add_argument("--augmentation", choices=("none", "tva", "pca"), default=None,
                   help="override [options] augmentation of the controller file (AUG_MODE)")
    p.add_argument("--navigation", choices=("truth", "estimator"), default=None,
                   help="what the controller flies on: the simulator's truth or the navigator's estimate from "
                        "the sensor messages (overrides [autopilot] navigation of --config; NAV_MODE)")
    p.add_argument("--nav-config", type=Path, default=DEFAULT_NAV, metavar="FILE",
                   help="navigation filter file (default vehicles/navigation.toml)")
    p.add_argument("--balloon-estimator", type=Path, default=DEFAULT_BALLOON_ESTIMATOR, metavar="FILE",
                   help="balloon estimator file (default vehicles/balloon_estimator.toml)")
    p.add_argument("--controller", type=Path, default=DEFAULT_CONTROLLER, help="controller parameter file")
    p.add_argument("--config", type=Path, default=DEFAULT_AUTOPILOT, help="flight-software settings file")
    p.add_argument("--duration", type=float, default=None, help="exit after this many wall seconds")
    p.add_argument("--stats", action="store_true", help="print the own work per exchange at exit")
    p.add_argument("--codec", choices=("compiled", "python"), default="compiled",
                   help="how each simulator step is decoded: an ordinary step datagram in one compiled call "
                        "(protocol/hot_decode.py), or message by message; the same frames (default compiled)")
    p.add_argument("--spin-us", type=float, default=DEFAULT_SPIN_US, metavar="US",
                   help="on a UDP, TCP or zenoh --sim link, poll up to US microseconds for the simulator's next state "
                        "before blocking; backs off while states take longer; 0 = block at once (zenoh: poll) "
                        f"(default {DEFAULT_SPIN_US:g})")
    p.add_argument("--quiet", action="store_true", help="do not print status texts on stderr")
    p.add_argument("--gcs-key", type=Path, default=None, metavar="FILE",
                   help="MAVLink 2 signing key file (vamex-gcs keygen FILE): sign to the ground stations, "
                        "refuse their unsigned commands, mission and parameter writes")
    return p


def main(argv: list[str] | None = None) -> int:
    # until the links are open, SIGINT and SIGTERM end the process at once with the signal's
    # default action: start-up (loading or compiling the controller) has nothing to save and can
    # sit in one long compiled call, during which no Python handler could run
    for sig in (signal.SIGINT, signal.SIGTERM):
        signal.signal(sig, signal.SIG_DFL)
    args = build_parser().parse_args(argv)
    n = args.vehicle_id
    use_single_runtime()   # zenoh's runtimes on one thread, before any session opens (ZENOH_RUNTIME wins)
    if not 1 <= n <= 255:
        print(f"vamex-fsw: --vehicle-id must be 1..255, got {n}", file=sys.stderr)
        return 2
    if not (math.isfinite(args.rate) and 100.0 <= args.rate <= 1000.0):
        print(f"vamex-fsw: --rate must be 100..1000 Hz, got {args.rate}", file=sys.stderr)
        return 2
    if not (math.isfinite(args.spin_us) and args.spin_us >= 0.0):
        print(f"vamex-fsw: --spin-us must be a finite number >= 0, got {args.spin_us}", file=sys.stderr)
        return 2
    if args.autostart and args.mission is None:
        print("vamex-fsw: --autostart needs --mission FILE", file=sys.stderr)
        return 2
    try:
        cp = load_controller_params(args.controller)
        if args.augmentation is not None:
            cp = cp.with_options(augmentation=args.augmentation)
        cfg, limits = load_autopilot_config(args.config)
        if args.navigation is not None:
            cfg = dataclasses.replace(cfg, navigation=args.navigation)
        mission = load_mission(args.mission) if args.mission is not None else None
        navigator = Navigator(args.nav_config, args.balloon_estimator)
        ap = Autopilot(cp, cfg, limits, rate_hz=args.rate, autostart=args.autostart, mission=mission,
                       navigator=navigator)
        gcs_key = load_key(args.gcs_key) if args.gcs_key is not None else None
    except (ControllerParamsError, AutopilotConfigError, MissionFileError, ValueError, OSError) as e:
        print(f"vamex-fsw: {e}", file=sys.stderr)
        return 2
    ap.drain_events()
    _warm_up(ap)
    sim_url = args.sim or f"zenoh/vamex/{n}?role=fsw"
    gcs_urls = args.gcs if args.gcs is not None else [f"zenoh/vamex/{n}?role=fsw-gcs"]
    gcs_urls = [u for u in gcs_urls if u.lower() != "none"]
    try:
        fsw = FlightSoftware(ap, sim_url, gcs_urls, n, verbose=not args.quiet, keep_timings=args.stats,
                             gcs_key=gcs_key, compiled_step=args.codec == "compiled", spin_s=args.spin_us * 1e-6)
    except LinkError as e:
        print(f"vamex-fsw: {e}", file=sys.stderr)
        return 1
    signal.signal(signal.SIGTERM, fsw.stop)
    signal.signal(signal.SIGINT, fsw.stop)
    install_signal_wakeup()  # a signal ends the link wait it lands in at once (protocol/wakeup.py)
    faulthandler.register(signal.SIGUSR2, all_threads=True)  # kill -USR2 PID: every thread's stack on stderr
    if not args.quiet:
        what = f", mission {args.mission} ({ap.mission_count} items)" if mission is not None else ""
        print(f"vamex-fsw[{n}]: sim {sim_url}, gcs {', '.join(gcs_urls) or 'none'}, "
              f"{ap.rate_hz:g} Hz{what}{', autostart' if args.autostart else ''}, navigation {cfg.navigation}"
              f"{', signed (' + str(args.gcs_key) + ')' if gcs_key else ''}", file=sys.stderr, flush=True)
    try:
        fsw.run(args.duration)
    finally:
        if args.stats:
            print(f"vamex-fsw[{n}]: {fsw.summary()}", file=sys.stderr, flush=True)
            print(f"vamex-fsw[{n}]: received: {fsw.rx_summary()}", file=sys.stderr, flush=True)
        if fsw.signer is not None:
            print(f"vamex-fsw[{n}]: signing: {fsw.signing_summary()}", file=sys.stderr, flush=True)
        fsw.close()
    return 0


def run() -> None:
    """Console-script entry: main(), then an immediate process exit (protocol/fast_exit.py)."""
    run_and_exit(main)


if __name__ == "__main__":
    run()
