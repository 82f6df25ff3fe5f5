"""The whole flight-software step as one pure object: HIL state in, actuator command out.

    ap = Autopilot(load_controller_params(), config, limits, rate_hz=250)
    out = ap.step(hil_state_quaternion_msg, rope_state_msg)   # -> HIL_ACTUATOR_CONTROLS message
    ap.arm(hil_fresh=True); ap.start_mission(); ap.hold(); ap.land(); ap.set_mission(mission)

No I/O and no clock: time is the simulator's time_usec; whether HIL data is "fresh" (a wall-clock
notion) is told by the caller. Messages in and out are pymavlink message objects; the shell
(flightsw/process.py) packs and sends them.

Per state (lockstep, docs/processes.md):
* a state with the time_usec already answered is answered from the cache, never stepped twice;
* time going backwards means a new simulator: the autopilot resets to DISARMED (and
  --autostart arms and starts again, so every run of a scenario is the same);
* the controller of flightsw/control/controller.py is stepped when t_k reaches the next control instant
  (fixed rate); states in between get the held command;
* a state that does not decode (NaN/inf, out of range, not a unit quaternion) never reaches the
  controller: the last good command is held, the state counted and reported (STATUSTEXT);
* motors are zero unless armed; armed on the ground (before take-off, after touchdown) the
  controller state is re-initialised from the measurement every step (no windup on the ground)
  and the rotors get the idle command of vehicles/autopilot.toml;
* from take-off on, the trajectory generator (flightsw/control/trajectory.py) gives r_c, started at the
  current position (on the ground: the measured one; in the air: the last command).

Commands (arm, takeoff, mission start, hold, land) change the mode at once; what they do to the
pilot command is applied at the next control step, so the flight depends on simulated time only.
"""
from __future__ import annotations

import copy
import math
import struct
from dataclasses import dataclass

import numpy as np
from numba import njit

from protocol import codec
from protocol import mavlink_vamex as mav
from protocol.codec import LOCKSTEP_FLAG
from protocol.hot_codec import parse_frames
from protocol.geodesy import MARS_ORIGIN, GeodeticOrigin, geodetic_to_ned
from protocol.missions import (DEFAULT_LIMITS, MAV_CMD_NAV_LAND, MAV_CMD_NAV_LOITER_UNLIM, MAV_CMD_NAV_TAKEOFF,
                               MAV_CMD_NAV_WAYPOINT, Home, LocalItem, Mission, ValidationLimits, to_local)

from .control import controller as C
from .autopilot_config import AutopilotConfig
from .control.controller_params import ControllerParams
from .modes import (ARMED_MODES, FLYING_MODES, GROUND_MODES, Event, Mode, px4_mode_name,
                    transition)
from .control.trajectory import TrajectoryGenerator, TrajectoryLimits
from .offboard import OffboardShaper, Setpoint, heading, parse_setpoint, wrap_pi, yaw_rate_towards

# mission items whose param4 is a yaw angle [deg] (common.xml; NaN = keep the heading)
YAW_ITEMS = frozenset({MAV_CMD_NAV_WAYPOINT, MAV_CMD_NAV_TAKEOFF, MAV_CMD_NAV_LAND, MAV_CMD_NAV_LOITER_UNLIM})

# MAV_RESULT / MAV_SEVERITY numbers (common.xml)
ACCEPTED = mav.MAV_RESULT_ACCEPTED
TEMPORARILY_REJECTED = mav.MAV_RESULT_TEMPORARILY_REJECTED
DENIED = mav.MAV_RESULT_DENIED
SEV_CRITICAL = mav.MAV_SEVERITY_CRITICAL
SEV_ERROR = mav.MAV_SEVERITY_ERROR
SEV_WARNING = mav.MAV_SEVERITY_WARNING
SEV_NOTICE = mav.MAV_SEVERITY_NOTICE
SEV_INFO = mav.MAV_SEVERITY_INFO

# MISSION_CURRENT.mission_state (MISSION_STATE enum)
MISSION_STATE_NO_MISSION = 1
MISSION_STATE_NOT_STARTED = 2
MISSION_STATE_ACTIVE = 3
MISSION_STATE_PAUSED = 4
MISSION_STATE_COMPLETE = 5

_F6 = struct.Struct("<6f")
_ZEROS10 = [0.0] * 10
_ZERO_CONTROLS = [0.0] * 16
_ARMED_FLAG = mav.MAV_MODE_FLAG_SAFETY_ARMED
# flying on the trajectory generator: the modes Autopilot._quick_step steps
GENERATOR_MODES = frozenset({Mode.TAKEOFF, Mode.MISSION, Mode.HOLD, Mode.LAND, Mode.RTL})
_NAN = math.nan


@njit(cache=True, error_model="numpy")
def command_from_into(src, x, p, meas, r_c, yaw_rate_c, dt, w2, u, sig, controls) -> bool:
    """command_step_into on the measurement src (the 19 numbers of controller.M_*: the decoded
    truth, or the navigator's estimate), copied into meas first (Autopilot._quick_step)."""
    for i in range(C.N_MEAS):
        meas[i] = src[i]
    return command_step_into(x, p, meas, r_c, yaw_rate_c, dt, w2, u, sig, controls)


@njit(cache=True, error_model="numpy")
def command_step_into(x, p, meas, r_c, yaw_rate_c, dt, w2, u, sig, controls) -> bool:
    """The numeric part of one control step in flight: the controller step of
    flightsw/control/controller.py (u = omega_c^2, eqs. 1, 49), then the normalised rotor commands
    controls[0..5] = omega_c^2 / omega_max^2 in [0, 1], rounded to float32 as the wire carries them
    (protocol/codec.encode_actuator_controls). False (controls held) if u is not finite.
    Autopilot._control_step and the in-process loop (sitl/closed_loop.py) both run this one."""
    C.controller_step_into(x, p, meas, r_c, yaw_rate_c, dt, u, sig)
    s = 0.0
    for i in range(6):
        s += u[i]
    if not math.isfinite(s):
        return False
    for i in range(6):
        controls[i] = np.float64(np.float32(min(max(u[i] / w2, 0.0), 1.0)))
    return True


def _short_path(path) -> str:
    """A file name as the user would type it: relative to the working directory if inside it."""
    from pathlib import Path
    p = Path(str(path))
    try:
        return str(p.resolve().relative_to(Path.cwd().resolve()))
    except (ValueError, OSError):
        return str(p)


def _name_only(source: str) -> str:
    return str(source).split()[0].rsplit("/", 1)[-1] if str(source).strip() else "?"


def answer_values(key) -> tuple:
    """HIL_ACTUATOR_CONTROLS' wire values (protocol/hot_codec.LAYOUTS order: time_usec, flags,
    controls[16], mode) of an answer (time_usec, controls, armed flag) of Autopilot.step_truth."""
    t, controls, flag = key
    return (t, LOCKSTEP_FLAG, *controls, flag)


def _decimal_power(n: int) -> bool:
    """1, 10, 100, ...: report repeated faults at these counts only."""
    while n >= 10 and n % 10 == 0:
        n //= 10
    return n == 1


@dataclass
class AutopilotStats:
    exchanges: int = 0          # states answered (including re-sent and bad ones)
    steps: int = 0              # control steps
    resent: int = 0             # re-sent states answered from the cache
    bad_states: int = 0         # states that did not decode: held command
    bad_outputs: int = 0        # controller outputs that were not finite: held command
    rope_missing: int = 0       # states without a ROPE_STATE of the same time: last rope used
    time_resets: int = 0        # simulated time went backwards (new simulator)
    time_jumps: int = 0         # simulated time jumped forward by more than time_jump_s
    stale_states: int = 0       # a late copy of an older state (duplicated/reordered): not answered
    frames_missing: int = 0     # navigation = estimator, but a state came without its sensor frame
    nav_faults: int = 0         # estimator faults reported (each engages the failsafe once in flight)


class Autopilot:
    """Flight modes, mission, trajectory and controller state of one vehicle (see module doc)."""

    def __init__(self, controller_params: ControllerParams, config: AutopilotConfig | None = None,
                 limits: TrajectoryLimits | None = None, *, rate_hz: float = 250.0,
                 origin: GeodeticOrigin = MARS_ORIGIN, home: Home | None = None,
                 validation_limits: ValidationLimits = DEFAULT_LIMITS, autostart: bool = False,
                 mission: Mission | None = None, navigator=None):
        if not (isinstance(rate_hz, (int, float)) and 100.0 <= rate_hz <= 1000.0):
            raise ValueError(f"control rate must be 100..1000 Hz, got {rate_hz!r}")
        self.period_us = int(round(1e6 / rate_hz))
        self.rate_hz = 1e6 / self.period_us
        self.config = config or AutopilotConfig()
        self.limits = limits or TrajectoryLimits(ground_z_m=-0.2)
        self.origin = origin
        self.home = home or Home(origin.lat_deg, origin.lon_deg, origin.h_m)
        self.validation_limits = validation_limits
        self.autostart = bool(autostart)
        self.params = controller_params
        self.p = C.pack(controller_params)
        self.w2 = controller_params.vehicle.omega_sq_max
        # flightsw.navigation.navigator.Navigator, stepped on every new sensor frame; the controller
        # flies on its estimate when config.navigation == "estimator" (issue 11)
        self.navigator = navigator
        self._nav_fault_seen = 0               # the fault word already reported
        self.sim_scale: dict | None = None     # the simulator's HIL_ACTUATOR_SCALE, decoded
        self.scale_fault: str | None = None    # why arming is refused: scalings differ
        self._scale_warned = False
        self._set_idle()
        self.meas = np.zeros(C.N_MEAS)
        self.x = np.zeros(C.N_STATE)
        self.u = np.zeros(6)
        self.sig = np.zeros(C.N_SIGNAL)
        self._nav = (0.0,) * 13
        self._rel = (0.0,) * 6
        self._rope_ok = False
        self.r_c = np.zeros(3)
        self.v_c = np.zeros(3)
        self.yaw_rate_c = 0.0                        # pilot yaw-rate command omega_z,c [rad/s] (eq. 95)
        self._yaw_target: float | None = None       # heading to hold [rad] (mission item, CONDITION_YAW)
        self._yaw_rate_max = 0.0                     # its rate limit [rad/s] (0: the configured one)
        self._yaw_by_seq: dict[int, float] = {}     # mission seq -> yaw of its param4 [rad]
        self._shaper: OffboardShaper | None = None   # OFFBOARD: r_c towards the setpoint
        self._sp: Setpoint | None = None             # the last accepted offboard setpoint ...
        self._sp_us: int | None = None               # ... and its simulated arrival time
        self.offboard_refused = 0                    # setpoints refused (reported at 1, 10, 100, ...)
        self.quick_steps = 0                         # states answered by _quick_step
        self._c6 = np.zeros(6)
        self.stats = AutopilotStats()
        self.events: list[tuple[int, str]] = []      # (MAV_SEVERITY, text) for STATUSTEXT
        self.reached: list[int] = []                 # MISSION_ITEM_REACHED seqs not yet sent
        self.mission_changed = False                 # MISSION_CURRENT to send at once
        self.mode = Mode.DISARMED
        self.mission: Mission | None = None
        self._local: tuple[LocalItem, ...] = ()
        self.mission_current = 0
        self.gen: TrajectoryGenerator | None = None
        self._gen_is_mission = False
        self._ops: list[tuple] = []
        self._reset_run()
        if mission is not None:
            ok, reason = self.set_mission(mission)
            if not ok:
                raise ValueError(reason)

    # ------------------------------------------------------------------ run state
    def _set_idle(self) -> None:
        idle = float(self.config.idle_command)
        self._idle_controls = list(_F6.unpack(_F6.pack(*([idle] * 6)))) + _ZEROS10
        # thrust the controller's model attributes to the idle command: T^R starts there (87)
        v = self.params.vehicle
        self._idle_thrust = len(v.rotor_spin) * v.k_T_N_s2 * idle * self.w2

    def _reset_run(self) -> None:
        """State of one simulator run: nothing received yet."""
        self.t_us: int | None = None        # time of the last good state
        self._t_last: int | None = None
        self._next_ctrl: int | None = None
        self._interval = 0
        self._controls = _ZERO_CONTROLS
        self._out = None                    # the last answer's message, built when asked (_cached_answer)
        self._out_key = None                # the last answer: (time_usec, controls, armed flag)
        self._deferred = None               # (frame, at rest): the navigator's step after the answer
        self._check_deferred = False        # the navigator's fault word to check after the answer
        self._peek = None                   # the generator's next output, evaluated after the answer
        self._ground_us = 0
        self._touch_us = 0
        self._truth_src = None              # (datagram, offset) of the two below, parsed when read
        self.hil = None                     # last good HIL_STATE_QUATERNION (telemetry)
        self.rope = None                    # last good ROPE_STATE (telemetry)
        self._warned_slow = False
        self._autostart_pending = False
        self._nav_fault_seen = 0
        self._sp = self._sp_us = None
        if getattr(self, "navigator", None) is not None:
            self.navigator.reset()

    # the last good truth messages, for telemetry: after a compiled step (step_truth) they are
    # parsed only when read (Telemetry reads them at its stream rates, not every exchange)
    @property
    def hil(self):
        if self._truth_src is not None:
            self._parse_truth()
        return self._hil

    @hil.setter
    def hil(self, msg) -> None:
        if self._truth_src is not None:
            self._parse_truth()
        self._hil = msg

    @property
    def rope(self):
        if self._truth_src is not None:
            self._parse_truth()
        return self._rope

    @rope.setter
    def rope(self, msg) -> None:
        if self._truth_src is not None:
            self._parse_truth()
        self._rope = msg

    def truth_messages_from(self, datagram: bytes, offset: int) -> None:
        """hil and rope are the HIL_STATE_QUATERNION and ROPE_STATE at datagram[offset:] (the
        step step_truth just answered), as light messages, parsed when first read."""
        self._truth_src = (datagram, offset)

    def _parse_truth(self) -> None:
        data, offset = self._truth_src
        self._truth_src = None
        self._hil, self._rope = parse_frames(data[offset:], None, light=True)[0]

    @property
    def armed(self) -> bool:
        return self.mode in ARMED_MODES

    @property
    def flying(self) -> bool:
        return self.mode in FLYING_MODES

    @property
    def has_state(self) -> bool:
        return self.t_us is not None

    @property
    def on_estimator(self) -> bool:
        """The controller flies on the vehicle's own estimate (navigation = estimator)."""
        return self.config.navigation == "estimator"

    @property
    def controls(self) -> list[float]:
        """controls[0..15] of the last answer."""
        return list(self._controls)

    def _event(self, severity: int, text: str) -> None:
        self.events.append((severity, text))

    def drain_events(self) -> list[tuple[int, str]]:
        ev, self.events = self.events, []
        return ev

    # ------------------------------------------------------------------ lockstep
    def step(self, hil, rope=None, frame=None):
        """Answer one simulator state (HIL_STATE_QUATERNION + ROPE_STATE of the same time_usec).

        Returns the HIL_ACTUATOR_CONTROLS message (time_usec = the state's), or None for a late
        copy of an older state (within time_jump_s; a restart from t = 0 or a bigger step back
        resets instead). rope None: the simulator sent no rope message for this time; the last
        one is used (counted).

        frame: the sensor frame of the same step (protocol/sensor_frame.py, rebuilt from the
        sensor messages) or None. It steps the navigator; with navigation = estimator the
        controller flies on the navigator's estimate and the truth messages are only kept for
        telemetry (a truth message that does not decode is then counted, not a fault)."""
        st = self.stats
        st.exchanges += 1
        t = hil.time_usec
        if t == self._t_last and self._out_key is not None:
            st.resent += 1
            return self._cached_answer()
        if self._t_last is None and self.sim_scale is None and not self._scale_warned:
            self._warn_unscaled()
        fault = self._decode_into(hil, rope if (rope is not None and rope.time_usec == t) else None)
        if fault is not None:
            st.bad_states += 1
            if _decimal_power(st.bad_states):
                self._event(SEV_ERROR, f"bad HIL state #{st.bad_states}: {fault}"[:200])
            if not self.on_estimator:
                return self._answer(t)
        return self._step_decoded(t, hil if fault is None else None, rope if fault is None else None, frame)

    def _warn_unscaled(self) -> None:
        self._scale_warned = True        # a simulator that does not announce its scaling
        self._event(SEV_WARNING, f"no HIL_ACTUATOR_SCALE from the simulator: rotor scaling unchecked "
                                 f"(ours rpm_max {self.params.vehicle.rpm_max:g} rpm)")

    def step_truth(self, t: int, truth, frame):
        """step() for the compiled step decoder of vamex-fsw (protocol/hot_decode.py, issue 12):
        truth holds the state's 19 numbers, decoded as _decode_into decodes them from the
        HIL_STATE_QUATERNION and the ROPE_STATE of the same time, which it found good. No message
        objects: the shell gives them for telemetry after it has answered (truth_messages_from).

        Returns the answer as (time_usec, controls, armed flag) (answer_values gives its wire
        values), or None (a late copy: no answer). With navigation = truth the navigator's step
        on the frame waits for finish_step(), which the shell calls once the answer has gone:
        the controller does not read the estimate then, so nothing computed changes, and the
        estimator's 20 us leave the exchange's critical path."""
        if self._quick(t, frame):
            return self._quick_step(t, truth, frame)
        st = self.stats
        st.exchanges += 1
        if t == self._t_last and self._out_key is not None:
            st.resent += 1
            return self._out_key
        if self._t_last is None and self.sim_scale is None and not self._scale_warned:
            self._warn_unscaled()
        v = truth.tolist()
        self._nav = tuple(v[0:13])
        self._rel = tuple(v[13:19])
        self._rope_ok = True
        if self._step_decoded(t, None, None, frame, defer_nav=True) is None:
            return None
        return self._out_key

    def _quick(self, t: int, frame) -> bool:
        """Is state t an ordinary exchange of a flight on the trajectory generator, on which
        _step_decoded would do nothing but the control step and its bookkeeping? The next
        period after the last state (_quick_next), with a sensor frame."""
        return frame is not None and t == self._quick_next()

    def _quick_next(self):
        """The time of the next state if it can be an ordinary exchange (_quick), else None: the
        control step due at the next period, no command waiting, no heading to hold, the
        generator's next output already evaluated (finish_step) and still its next output."""
        last = self._t_last
        if last is None:
            return None
        per = self.period_us
        t = last + per
        if (self._peek is not None and self._interval == per and self._next_ctrl == t and not self._ops
                and self.mode in GENERATOR_MODES and self.gen is not None and self._yaw_target is None
                and self.navigator is not None and not self._autostart_pending
                and per <= self.config.time_jump_s * 1e6 and self.gen.peek_fits(self._peek, per)):
            return t
        return None

    def quick_time(self):
        """For vamex-fsw's compiled exchange (flightsw/quick_exchange.py), on truth navigation:
        the time of the next state if it can be an ordinary exchange, else None. Its command is
        then command_from_into on the decoded truth, the position command quick_position(), this
        period, and the answer's armed flag quick_flag(); quick_answered() does the rest."""
        return None if self.on_estimator else self._quick_next()

    def quick_position(self):
        """The position command of the next ordinary exchange: the generator's peeked output."""
        return self._peek[2]

    def quick_flag(self) -> int:
        """The armed flag of the answer to an ordinary exchange (the generator's modes are armed,
        and a control step in them changes the mode only to another armed one)."""
        return _ARMED_FLAG if self.mode in ARMED_MODES else 0

    def _quick_step(self, t: int, truth, frame):
        """step_truth on an ordinary exchange (_quick): what _step_decoded and _control_step do
        there, in their order, without their branches; the generator's output is the one
        evaluated after the last answer, and the fault check waits for finish_step, as on
        truth navigation the navigator's step does. tests/test_fsw_step_truth.py compares it
        with step()."""
        if self.on_estimator:
            self.navigator.step(frame, False)          # flying: not at rest (_navigate)
            src = self.navigator.meas
        else:
            src = truth
        rc = self.r_c
        rc[0], rc[1], rc[2] = self.quick_position()
        ok = command_from_into(src, self.x, self.p, self.meas, rc, self.yaw_rate_c, self.period_us * 1e-6, self.w2,
                               self.u, self.sig, self._c6)
        return self.quick_answered(t, frame, ok)

    def quick_answered(self, t: int, frame, ok: bool):
        """The bookkeeping of an ordinary exchange (_quick) whose command has been computed into
        the controls' buffer (ok: command_from_into's result): the answer's key (_answer_key)."""
        st = self.stats
        st.exchanges += 1
        self.quick_steps += 1
        per = self.period_us
        self._interval = per
        if not self.on_estimator:
            self._deferred = (frame, False)            # the navigator's step: finish_step
        self._check_deferred = True
        self._rope_ok = True                           # hil and rope: truth_messages_from
        self._t_last = self.t_us = t
        self._next_ctrl = t + per                      # _control_step from here
        st.steps += 1
        r, v, _a, idx, reached = self.gen.step_peeked(self._peek, per)    # it fits: _quick_next
        self._peek = None
        rc, vc = self.r_c, self.v_c
        rc[0], rc[1], rc[2] = r
        vc[0], vc[1], vc[2] = v
        if ok:
            self._controls = self._c6.tolist() + _ZEROS10
        else:
            self._bad_output(1)
        self._after_command(reached, idx, per)
        return self._answer_key(t)

    def finish_step(self) -> None:
        """The part of step_truth left until the answer has gone: the navigator's step on truth
        navigation (with the mode it would have seen), the check of its fault word, and the
        evaluation of the generator's next output for the next exchange."""
        d = self._deferred
        if d is not None:
            self._deferred = None
            self._check_deferred = False
            self.navigator.step(d[0], d[1])
            self._check_nav_fault()
        elif self._check_deferred:
            self._check_deferred = False
            self._check_nav_fault()
        gen = self.gen
        self._peek = gen.peek() if gen is not None and self.mode in GENERATOR_MODES else None

    def step_measured(self, t: int, meas) -> None:
        """step() for an in-process caller (sitl/closed_loop.py) that has the measurement as
        numbers (controller.M_*: navigation state 13, balloon relative state 6) instead of
        messages: the same modes, commands, trajectory and control step, no message answer.
        The command is in self.controls (and self.u, self.sig)."""
        st = self.stats
        st.exchanges += 1
        if t == self._t_last and self._out_key is not None:
            st.resent += 1
            return
        self._nav = tuple(float(v) for v in meas[0:13])
        self._rel = tuple(float(v) for v in meas[13:19])
        self._rope_ok = True
        self._step_decoded(t, None, None)

    def step_frame(self, t: int, frame, truth=None) -> None:
        """step_measured for an in-process caller with sensors: the sensor frame of step t
        (protocol/sensor_frame.py) steps the navigator; truth (the 19 numbers of step_measured,
        or None) is what the controller flies on when navigation = truth."""
        st = self.stats
        st.exchanges += 1
        if t == self._t_last and self._out_key is not None:
            st.resent += 1
            return
        if truth is not None:
            self._nav = tuple(float(v) for v in truth[0:13])
            self._rel = tuple(float(v) for v in truth[13:19])
            self._rope_ok = True
        self._step_decoded(t, None, None, frame)

    def _navigate(self, t: int, frame) -> bool:
        """Step the navigator on this step's frame; with navigation = estimator its estimate
        becomes the measurement. False: the controller has nothing to fly on (held command)."""
        nav = self.navigator
        if frame is not None and nav is not None:
            nav.step(frame, self.mode in GROUND_MODES)
        if not self.on_estimator:
            return True
        if nav is None or frame is None:
            st = self.stats
            st.frames_missing += 1
            if _decimal_power(st.frames_missing):
                why = "no navigator" if nav is None else "no sensor frame"
                self._event(SEV_ERROR, f"navigation = estimator but {why} for t={t} (#{st.frames_missing}): held")
            return False
        m = nav.meas
        self._nav = tuple(float(v) for v in m[0:13])
        self._rel = tuple(float(v) for v in m[13:19])
        self._rope_ok = True
        return True

    def _check_nav_fault(self) -> None:
        """A new estimator fault is reported once and, in flight on the estimator, engages the
        configured failsafe (nav_fault_action: hold or land), as PX4 does on position loss."""
        fault = self.navigator.fault
        if fault == self._nav_fault_seen:
            return
        new = fault & ~self._nav_fault_seen
        self._nav_fault_seen = fault
        if not new:
            self._event(SEV_INFO, "navigation: fault cleared" if not fault else
                        f"navigation: {self.navigator.fault_text(fault)}")
            return
        self.stats.nav_faults += 1
        text = self.navigator.fault_text(new)
        if not (self.on_estimator and self.mode in FLYING_MODES):
            self._event(SEV_WARNING, f"navigation fault: {text}")
            return
        action = self.config.nav_fault_action
        if action == "land" and self.mode != Mode.LAND:
            self._event(SEV_CRITICAL, f"Failsafe: navigation fault ({text}), landing")
            self.land()
        elif action == "hold" and self.mode not in (Mode.HOLD, Mode.LAND):
            self._event(SEV_CRITICAL, f"Failsafe: navigation fault ({text}), holding")
            self.hold()
        else:
            self._event(SEV_CRITICAL, f"navigation fault ({text}) in {self.mode.name}")

    def _step_decoded(self, t: int, hil, rope, frame=None, defer_nav: bool = False):
        st = self.stats
        last = self._t_last
        if last is not None and 0 < t < last and last - t <= self.config.time_jump_s * 1e6:
            # a late copy of a state already answered (the link duplicated or reordered it): the
            # simulator has moved on, so it gets no answer and changes nothing
            st.stale_states += 1
            return None
        if last is not None:
            if t < last:
                st.time_resets += 1
                self._event(SEV_WARNING, f"sim time went back {last / 1e6:.3f}->{t / 1e6:.3f} s: reset")
                self.reset()
                last = None
            elif t - last > self.config.time_jump_s * 1e6:
                st.time_jumps += 1
                self._event(SEV_WARNING, f"sim time jumped {last / 1e6:.3f}->{t / 1e6:.3f} s")
                self._next_ctrl = t
            else:
                self._interval = t - last
        deferred = defer_nav and not self.on_estimator and frame is not None and self.navigator is not None
        if deferred:
            self._deferred = (frame, self.mode in GROUND_MODES)     # finish_step: as _navigate would
        elif not self._navigate(t, frame):
            self._t_last = t
            return self._answer_key(t) if defer_nav else self._answer(t)
        meas = self.meas
        meas[0:13] = self._nav
        if self._rope_ok:
            meas[13:19] = self._rel
            self.rope = rope
        else:
            st.rope_missing += 1
            if _decimal_power(st.rope_missing):
                self._event(SEV_WARNING, f"no ROPE_STATE for t={t} (#{st.rope_missing}): last used")
        self.hil = hil
        self._t_last = t
        self.t_us = t
        if (last is None and self.autostart) or self._autostart_pending:
            self._autostart()
        if self._next_ctrl is None or t >= self._next_ctrl:
            self._control_step(t)
        if self.navigator is not None and frame is not None and not deferred:
            # after this step's command, as the in-process fast path can only do it (its
            # compiled chunk flies the row in which a fault rose): the failsafe's mode change
            # applies from the next control step in both
            self._check_nav_fault()
        return self._answer_key(t) if defer_nav else self._answer(t)

    def _decode_into(self, hil, rope) -> str | None:
        """The measurement of this state into self._nav (13) and self._rel (6), or the reason it
        cannot be used. Bit for bit what protocol.codec.decode_hil_state / decode_rope_state give
        (same geodesy call, same divisions; tests/test_fsw_autopilot.py checks it), without
        their numpy overhead; rejects what they reject, and a quaternion that is not a unit one."""
        try:
            q = hil.attitude_quaternion
            q0, q1, q2, q3 = float(q[0]), float(q[1]), float(q[2]), float(q[3])
            wx, wy, wz = float(hil.rollspeed), float(hil.pitchspeed), float(hil.yawspeed)
            lat, lon = hil.lat, hil.lon
            if not math.isfinite(q0 + q1 + q2 + q3 + wx + wy + wz):
                return "attitude or rates not finite"
            if not (-900_000_000 <= lat <= 900_000_000 and -1_800_000_000 <= lon <= 1_800_000_000):
                return f"lat/lon out of range: {lat}, {lon}"
            qn = q0 * q0 + q1 * q1 + q2 * q2 + q3 * q3
            if not 0.81 < qn < 1.21:             # |q| within 0.9..1.1
                return f"quaternion norm {math.sqrt(qn):.3g} is not 1"
            x, y, z = geodetic_to_ned(lat / 1e7, lon / 1e7, hil.alt / 1e3, self.origin).tolist()
            self._nav = (x, y, z, hil.vx / 100.0, hil.vy / 100.0, hil.vz / 100.0, q0, q1, q2, q3, wx, wy, wz)
            self._rope_ok = False
            if rope is not None:
                rel = (float(rope.x), float(rope.y), float(rope.z), float(rope.vx), float(rope.vy), float(rope.vz))
                if not math.isfinite(sum(rel) + rope.length + rope.tension + rope.gamma + rope.chi):
                    return "ROPE_STATE not finite"
                if rope.length < 0.0:
                    return f"ROPE_STATE.length is negative: {rope.length}"
                self._rel = rel
                self._rope_ok = True
        except (AttributeError, TypeError, IndexError, ValueError, OverflowError) as e:
            return f"undecodable: {e!r}"
        return None

    def _answer(self, t: int):
        """The answer as a HIL_ACTUATOR_CONTROLS message (kept for a re-send of state t)."""
        key = self._answer_key(t)
        out = mav.MAVLink_hil_actuator_controls_message(t, key[1], key[2], LOCKSTEP_FLAG)
        if t == self._t_last:
            self._out = out
        return out

    def _answer_key(self, t: int):
        """The answer as (time_usec, controls, armed flag), kept for a re-send of state t."""
        key = (t, self._controls, _ARMED_FLAG if self.mode in ARMED_MODES else 0)
        if t == self._t_last:
            self._out_key, self._out = key, None
        return key

    def _cached_answer(self):
        """The answer to state _t_last again, as a message."""
        if self._out is None:
            t, controls, flag = self._out_key
            self._out = mav.MAVLink_hil_actuator_controls_message(t, controls, flag, LOCKSTEP_FLAG)
        return self._out

    def _dt_us(self) -> int:
        iv = self._interval
        per = self.period_us
        if iv <= 0:
            return per
        n = -(-per // iv)
        dt = n * iv
        if dt > 10_000 and not self._warned_slow:
            self._warned_slow = True
            self._event(SEV_WARNING, f"sim exchanges every {iv} us: control at {1e6 / dt:.0f} Hz")
        return dt

    def _control_step(self, t: int) -> None:
        dt_us = self._dt_us()
        self._next_ctrl = t + self.period_us
        self.stats.steps += 1
        if self.mode == Mode.OFFBOARD and not self._offboard_stream(t):
            self._offboard_lost(t)
        if self._ops:
            self._apply_ops(t)
        mode = self.mode
        if mode == Mode.DISARMED:
            self._controls = _ZERO_CONTROLS
            return
        if mode == Mode.ARMED or mode == Mode.LANDED:
            self.x[:] = C.init_state_packed(self.p, self.meas, self._idle_thrust)
            self._controls = self._idle_controls
            self._ground_us += dt_us
            limit = (self.config.disarm_after_landing_s if mode == Mode.LANDED
                     else self.config.disarm_preflight_s)
            if limit > 0.0 and self._ground_us >= limit * 1e6:
                why = "landed" if mode == Mode.LANDED else "no take-off"
                self._change(Event.DISARM_TIMEOUT, f"auto-disarmed ({why} for {limit:g} s)")
                self._controls = _ZERO_CONTROLS
            return
        if mode == Mode.OFFBOARD:
            self.r_c[:], self.v_c[:] = self._shaper.step(self._sp, dt_us * 1e-6)
            self._fly(dt_us)
            if self.r_c[2] >= self.limits.ground_z_m:     # commanded onto the ground: as PX4 detects
                self._land_detector(dt_us)                  # a landing in any mode (then COM_DISARM_LAND)
            return
        gen = self.gen
        out = gen.step_us(dt_us)
        self.r_c[:] = out.r_c
        self.v_c[:] = out.v_c
        self._fly(dt_us)
        self._after_command(out.reached, out.item_index, dt_us)

    def _fly(self, dt_us: int) -> None:
        c6 = self._c6
        if command_step_into(self.x, self.p, self.meas, self.r_c, self._yaw_rate_now(), dt_us * 1e-6, self.w2,
                             self.u, self.sig, c6):
            self._controls = c6.tolist() + _ZEROS10
        else:
            self._bad_output(1)

    # ------------------------------------------------------------------ yaw (eq. 95's command)
    @property
    def yaw(self) -> float:
        """Heading of the measurement [rad] (ZYX yaw of its quaternion)."""
        m = self.meas
        return heading(m[6], m[7], m[8], m[9])

    def _yaw_rate_now(self) -> float:
        """omega_z,c of eq. (95) for this step: the offboard setpoint's yaw (heading loop) or yaw
        rate, else a heading to hold (mission item param4, CONDITION_YAW), else the pilot's
        yaw_rate_c (0: what the paper flies, bit for bit)."""
        cfg = self.config
        rmax = math.radians(cfg.yaw_rate_max_deg_s)
        if self.mode == Mode.OFFBOARD:
            sp = self._sp
            if not math.isnan(sp.yaw):
                return yaw_rate_towards(sp.yaw, self.yaw, cfg.yaw_p_1_s, rmax)
            if not math.isnan(sp.yaw_rate):
                return min(max(sp.yaw_rate, -rmax), rmax)
            return 0.0
        if self._yaw_target is not None:
            lim = self._yaw_rate_max if self._yaw_rate_max > 0.0 else rmax
            return yaw_rate_towards(self._yaw_target, self.yaw, cfg.yaw_p_1_s, min(lim, rmax))
        return self.yaw_rate_c

    def _item_yaw(self, seq: int) -> None:
        """A mission item that becomes current sets the heading its param4 asks for."""
        yaw = self._yaw_by_seq.get(seq)
        if yaw is not None:
            self._yaw_target, self._yaw_rate_max = yaw, 0.0

    def condition_yaw(self, angle_deg: float, rate_deg_s: float, relative: bool) -> tuple[int, str]:
        """MAV_CMD_CONDITION_YAW: hold heading angle_deg (relative: from the heading held, or the
        vehicle's), turning at most rate_deg_s (0: the configured limit), by the shortest way."""
        if not (math.isfinite(angle_deg) and math.isfinite(rate_deg_s)) or rate_deg_s < 0.0:
            return self._refuse(DENIED, "condition yaw", f"angle {angle_deg:g} deg, rate {rate_deg_s:g} deg/s")
        if self.mode not in FLYING_MODES or self.mode == Mode.OFFBOARD:
            why = "on the ground" if self.mode not in FLYING_MODES else "in OFFBOARD the setpoints steer the yaw"
            return self._refuse(TEMPORARILY_REJECTED, "condition yaw", why)
        base = (self._yaw_target if self._yaw_target is not None else self.yaw) if relative else 0.0
        self._yaw_target = wrap_pi(base + math.radians(angle_deg))
        self._yaw_rate_max = math.radians(rate_deg_s)
        return ACCEPTED, ""

    # ------------------------------------------------------------------ offboard (flightsw/offboard.py)
    def offboard_setpoint(self, msg) -> bool:
        """A SET_POSITION_TARGET_LOCAL_NED: kept as the setpoint (and as a sign of the stream) if
        it is valid, else refused with a STATUSTEXT (at the 1st, 10th, 100th ... refusal)."""
        if self.t_us is None:
            return False                        # no state yet: nothing to relate it to
        sp = parse_setpoint(msg, self.meas[0:3], self.yaw)
        if isinstance(sp, str):
            self.offboard_refused += 1
            if _decimal_power(self.offboard_refused):
                self._event(SEV_WARNING, f"SET_POSITION_TARGET_LOCAL_NED refused (#{self.offboard_refused}): {sp}"[:150])
            return False
        self._sp, self._sp_us = sp, self.t_us
        return True

    def _offboard_stream(self, t: int) -> bool:
        """PX4's rule (offboardCheck.cpp): a valid setpoint younger than COM_OF_LOSS_T."""
        return self._sp_us is not None and t - self._sp_us <= self.config.offboard_loss_timeout_s * 1e6

    def offboard(self) -> tuple[int, str]:
        """DO_SET_MODE OFFBOARD: only while setpoints stream (TEMPORARILY_REJECTED otherwise, as
        PX4 answers a mode switch it denies)."""
        if self.mode == Mode.OFFBOARD:
            return ACCEPTED, "already offboard"
        if self.mode in ARMED_MODES and not (self.t_us is not None and self._offboard_stream(self.t_us)):
            return self._refuse(TEMPORARILY_REJECTED, "offboard",
                                f"no offboard setpoint stream (none valid within "
                                f"{self.config.offboard_loss_timeout_s:g} s)")
        from_ground = self.mode in GROUND_MODES
        res, why = self._command(Event.OFFBOARD)
        if res == ACCEPTED:
            self._ops.append(("offboard", from_ground))
        return res, why

    def _offboard_lost(self, t: int) -> None:
        """The stream stopped for COM_OF_LOSS_T: the configured failsafe (PX4 COM_OBL_RC_ACT)."""
        action = self.config.offboard_loss_action
        age = (t - self._sp_us) / 1e6 if self._sp_us is not None else math.inf
        word = {"hold": "holding", "land": "landing", "rtl": "returning"}[action]
        self._event(SEV_CRITICAL, f"Failsafe: offboard setpoints lost ({age:.1f} s without one), {word}")
        {"hold": self.hold, "land": self.land, "rtl": self.rtl}[action]()

    def _bad_output(self, n: int) -> None:
        for _ in range(n):
            self.stats.bad_outputs += 1
            if _decimal_power(self.stats.bad_outputs):
                self._event(SEV_CRITICAL, f"controller output not finite (#{self.stats.bad_outputs}): held")

    def _after_command(self, reached, item_index: int, dt_us: int) -> None:
        """What follows a control step in flight: items reached, mode changes, land detector."""
        gen = self.gen
        if self._gen_is_mission:
            if reached:
                self.reached.extend(reached)
            if item_index != self.mission_current:
                self.mission_current = item_index
                self.mission_changed = True
                self._item_yaw(item_index)
        mode = self.mode
        if mode == Mode.TAKEOFF and gen.complete:
            self._change(Event.TAKEOFF_DONE, "take-off complete")
        elif mode == Mode.MISSION and gen.complete and not gen.landed:
            self._change(Event.MISSION_DONE, "mission complete")
            self.mission_changed = True
        elif (mode == Mode.LAND or mode == Mode.MISSION or mode == Mode.RTL) and gen.landed:
            self._land_detector(dt_us)

    def _land_detector(self, dt_us: int) -> None:
        cfg = self.config
        m = self.meas
        speed = math.sqrt(m[3] * m[3] + m[4] * m[4] + m[5] * m[5])
        if abs(m[2] - self.limits.ground_z_m) < cfg.land_detect_height_m and speed < cfg.land_detect_speed_m_s:
            self._touch_us += dt_us
        else:
            self._touch_us = 0
        if self._touch_us >= cfg.land_detect_time_s * 1e6:
            if self._gen_is_mission and self.gen.complete:
                self.mission_current = 0          # a finished mission starts again at item 0
                self.mission_changed = True
            self._change(Event.TOUCHDOWN, "touchdown")

    # ------------------------------------------------------------------ in-process fast path
    def fast_forward(self, n_max: int, fly) -> int:
        """The next up to n_max exchanges of an in-process caller (sitl/closed_loop.py), each one
        control step, in one call of `fly` (compiled), if step_measured would do nothing on them
        that reads the measurement except the controller: flying (take-off, mission, hold or land
        with the trajectory generator running), no command pending, exchanges at the control
        period, the generator not yet at the ground (the land detector reads the measurement).

        The trajectory generator is stepped here as _control_step steps it, with the same mode
        changes after each step; fly(r_c, v_c, dt_s, controls) then runs, for each row, the
        measurement into self.meas, command_step_into(self.x, self.p, self.meas, r_c[k],
        self.yaw_rate_c, dt_s, self.w2, self.u, self.sig, controls) and the plant over one period,
        and returns how many outputs were not finite (controls held), or (that count, rows flown)
        when it stopped early: a navigator fault rose in the last row flown. The generator and
        the mode changes are then wound back to that row, and the fault is handled as the
        per-exchange path handles it. Returns the number of exchanges advanced; 0: nothing done,
        step the next exchange with step_measured."""
        gen = self.gen
        per = self.period_us
        if (n_max <= 0 or self.t_us is None or self._ops or self.mode not in FLYING_MODES or gen is None
                or gen.landed or self._interval != per or self._next_ctrl != self.t_us + per
                or self._yaw_target is not None or self._yaw_by_seq):   # the heading loop reads each step
            return 0
        saved = self._plan_state() if self.navigator is not None else None
        r, v, landing = self._plan(n_max)
        n = r.shape[0]
        c6 = self._c6
        c6[:] = self._controls[:6]
        res = fly(r, v, per * 1e-6, c6)
        bad, flown = res if isinstance(res, tuple) else (res, n)
        if flown < n:                  # stopped at a navigator fault: replay the plan up to there
            self._restore_plan_state(saved)
            r, v, landing = self._plan(flown)
            n = flown
        self._controls = c6.tolist() + _ZEROS10
        self._bad_output(bad)
        self.r_c[:] = r[n - 1]
        self.v_c[:] = v[n - 1]
        st = self.stats
        st.exchanges += n
        st.steps += n
        t = self.t_us + n * per
        self.t_us = self._t_last = t
        self._next_ctrl = t + per
        self._out = self._out_key = None
        if landing is not None:
            self._after_command(*landing, per)
        if self.navigator is not None:
            self._check_nav_fault()
        return n

    def _plan(self, n_max: int):
        """Step the generator up to n_max periods (stopping where it reaches the ground), with
        the mode changes after each step: (r_c rows, v_c rows, landing or None)."""
        gen = self.gen
        per = self.period_us
        rs, vs = [], []
        landing = None
        n = 0
        step = gen._step_raw           # what gen.step_us returns, as tuples (no arrays per step)
        hold = Mode.HOLD
        while n < n_max:
            r_k, v_k, _a, idx, reached = step(per)
            rs.append(r_k)
            vs.append(v_k)
            n += 1
            if gen.landed:            # its land detector needs this step's measurement: after fly
                landing = (reached, idx)
                break
            # _after_command only where it can change something (it reads no measurement here)
            if reached or idx != self.mission_current or (gen.complete and self.mode != hold):
                self._after_command(reached, idx, per)
        return (np.array(rs, dtype=np.float64).reshape(n, 3), np.array(vs, dtype=np.float64).reshape(n, 3),
                landing)

    def _plan_state(self):
        return (copy.deepcopy(self.gen), len(self.reached), self.mission_current, self.mission_changed,
                self.mode, list(self.events))

    def _restore_plan_state(self, saved) -> None:
        self.gen, n_reached, self.mission_current, self.mission_changed, self.mode, self.events = saved
        del self.reached[n_reached:]

    # ------------------------------------------------------------------ pilot command
    def _start_position(self, from_ground: bool) -> tuple[float, float, float]:
        if from_ground or (self.gen is None and self._shaper is None):
            return (float(self.meas[0]), float(self.meas[1]), float(self.meas[2]))
        return (float(self.r_c[0]), float(self.r_c[1]), float(self.r_c[2]))

    def _apply_ops(self, t: int) -> None:
        ops, self._ops = self._ops, []
        for op in ops:
            kind = op[0]
            if kind == "offboard":
                if op[1]:                      # from the ground: as a take-off starts the controller
                    thrust = self._idle_thrust if self._controls is self._idle_controls else 0.0
                    self.x[:] = C.init_state_packed(self.p, self.meas, thrust)
                self._shaper = OffboardShaper(self.limits, self._start_position(op[1]))
                self.gen = None
                self._gen_is_mission = False
                self._yaw_target = None        # the setpoints steer the heading now
                continue
            if self._shaper is not None:       # leaving OFFBOARD: on from the command where it is
                self.gen = TrajectoryGenerator((), self.limits, tuple(self.r_c.tolist()), t)
                self._gen_is_mission = False
                self._shaper = None
            if kind in ("takeoff", "mission") and op[2]:
                # leaving the ground: the controller starts from this measurement (Sect. 3.1.4),
                # its thrust integrator at what the rotors give now (idle, or 0.1 N at rest)
                thrust = self._idle_thrust if self._controls is self._idle_controls else 0.0
                self.x[:] = C.init_state_packed(self.p, self.meas, thrust)
            if kind == "takeoff":
                items = [LocalItem(0, MAV_CMD_NAV_TAKEOFF, (_NAN, _NAN, op[1]))]
                self.gen = TrajectoryGenerator(items, self.limits, self._start_position(op[2]), t)
                self._gen_is_mission = False
            elif kind == "mission":
                first = op[1]
                items = self._local[first - self.mission.first_seq:]   # after a home row: seq 1 is _local[0]
                self.gen = TrajectoryGenerator(items, self.limits, self._start_position(op[2]), t)
                self._gen_is_mission = True
                if items and items[0].seq != self.mission_current:
                    self.mission_current = items[0].seq
                    self.mission_changed = True
                if items:
                    self._item_yaw(items[0].seq)
            elif kind == "resume":
                if self.gen is not None:
                    self.gen.resume()
            elif kind in ("hold", "land", "rtl"):
                if self.gen is None:
                    self.gen = TrajectoryGenerator((), self.limits, self._start_position(True), t)
                    self._gen_is_mission = False
                if kind == "hold":
                    self.gen.hold()
                elif kind == "land":
                    self.gen.land()
                else:
                    self.gen.return_home()
            self._touch_us = 0

    # ------------------------------------------------------------------ modes
    def _change(self, event: Event, why: str = "") -> tuple[bool, str]:
        new, reason = transition(self.mode, event)
        if new is None:
            return False, reason
        old = self.mode
        if new != old:
            self.mode = new
            if new in (Mode.ARMED, Mode.LANDED):
                self._ground_us = 0
            if new == Mode.DISARMED:
                self._controls = _ZERO_CONTROLS
                self.gen = None
                self._gen_is_mission = False
                self._ops = []
                self._shaper = None
                self._yaw_target = None
            text = f"{px4_mode_name(new)} {new.name}"
            if why:
                text += f": {why}"
            self._event(SEV_INFO, text)
        return True, ""

    def _command(self, event: Event, result_if_refused: int = TEMPORARILY_REJECTED,
                 why: str = "") -> tuple[int, str]:
        ok, reason = self._change(event, why)
        if not ok:
            self._event(SEV_WARNING, f"{event.name.lower()} refused: {reason}")
            return result_if_refused, reason
        return ACCEPTED, ""

    def _refuse(self, result: int, what: str, reason: str) -> tuple[int, str]:
        self._event(SEV_WARNING, f"{what} refused: {reason}")
        return result, reason

    def reset(self) -> None:
        """A new simulator run: disarm, forget the time base and the pilot command."""
        self._change(Event.RESET, "new simulator run")
        self.gen = None
        self._gen_is_mission = False
        self._ops = []
        self.mission_current = 0
        self.mission_changed = True
        self._reset_run()

    def _autostart(self) -> None:
        if self.on_estimator and not self._nav_ready()[0]:
            if not self._autostart_pending:        # arm once the filter has aligned
                self._event(SEV_INFO, f"autostart: waiting for navigation ({self._nav_ready()[1]})")
            self._autostart_pending = True
            return
        self._autostart_pending = False
        res, why = self.arm(hil_fresh=True)
        if res == ACCEPTED:
            res, why = self.start_mission()
        if res != ACCEPTED:
            self._event(SEV_ERROR, f"autostart failed: {why}")

    def arm(self, hil_fresh: bool, force: bool = False) -> tuple[int, str]:
        if self.mode in ARMED_MODES:
            return ACCEPTED, "already armed"
        if not hil_fresh or not self.has_state:
            return self._refuse(TEMPORARILY_REJECTED, "arming", "no HIL data (simulator not running)")
        if self.scale_fault is not None:       # a preflight check that force does not override:
            return self._refuse(DENIED, "arming", self.scale_fault)   # every command would be rescaled
        if self.on_estimator:                  # PX4: no arming without a converged estimate
            ok, why = self._nav_ready()
            if not ok:
                return self._refuse(TEMPORARILY_REJECTED, "arming", why)
        return self._command(Event.ARM, why="forced" if force else "")

    def _nav_ready(self) -> tuple[bool, str]:
        nav = self.navigator
        if nav is None:
            return False, "navigation = estimator but no navigator"
        return nav.ready()

    def disarm(self, force: bool = False) -> tuple[int, str]:
        if self.mode == Mode.DISARMED:
            return ACCEPTED, "already disarmed"
        if force and self.mode in FLYING_MODES:
            self._event(SEV_CRITICAL, "force disarm in flight: motors off")
            return self._command(Event.FORCE_DISARM, why="forced")
        return self._command(Event.DISARM)

    def takeoff(self, altitude_rel_m: float | None = None) -> tuple[int, str]:
        alt = self.config.takeoff_altitude_m if altitude_rel_m is None else float(altitude_rel_m)
        lim = self.validation_limits
        if not (math.isfinite(alt) and 0.0 < alt <= lim.max_rel_alt_m):
            return self._refuse(DENIED, "take-off", f"altitude {alt:g} m not in (0, {lim.max_rel_alt_m:g}]")
        if self.mode == Mode.TAKEOFF:
            return ACCEPTED, "already taking off"
        from_ground = self.mode in GROUND_MODES
        res, why = self._command(Event.TAKEOFF, why=f"to {alt:g} m")
        if res == ACCEPTED:
            self._ops.append(("takeoff", -alt, from_ground))
        return res, why

    def _resumable(self) -> bool:
        g = self.gen
        return (self._gen_is_mission and g is not None and not g.complete and g.paused is not None
                and self.mode in FLYING_MODES)

    def start_mission(self, first: int | None = None) -> tuple[int, str]:
        """Fly the mission: from item `first`, or (None) on from where it was paused."""
        if self.mission is None:
            return self._refuse(TEMPORARILY_REJECTED, "mission start", "no mission uploaded")
        n = len(self.mission.items)
        if first is not None and not 0 <= first < n:
            return self._refuse(DENIED, "mission start", f"item {first} not in 0..{n - 1}")
        if first is not None:
            first = max(first, self.mission.first_seq)     # a home row (item 0) is not flown
        if first is None and self._resumable():
            res, why = self._command(Event.MISSION, why="resumed")
            if res == ACCEPTED:
                self._ops.append(("resume",))
            return res, why
        if self.mode == Mode.MISSION and first is None:
            return ACCEPTED, "already flying the mission"
        from_ground = self.mode in GROUND_MODES
        start = self.mission_current if first is None else first
        if not self.mission.first_seq <= start < n:
            start = self.mission.first_seq
        res, why = self._command(Event.MISSION, why=f"from item {start}")
        if res == ACCEPTED:
            self._ops.append(("mission", start, from_ground))
        return res, why

    def _switch(self, mode: Mode, event: Event, already: str) -> tuple[int, str]:
        """A mode change whose pilot command follows at the next control step (op = the event's name)."""
        if self.mode == mode:
            return ACCEPTED, already
        res, why = self._command(event)
        if res == ACCEPTED:
            self._ops.append((event.name.lower(),))
        return res, why

    def hold(self) -> tuple[int, str]:
        return self._switch(Mode.HOLD, Event.HOLD, "already holding")

    def land(self) -> tuple[int, str]:
        return self._switch(Mode.LAND, Event.LAND, "already landing")

    def rtl(self) -> tuple[int, str]:
        """Return to launch (PX4 AUTO.RTL): brake, fly level to above home at the height it has
        (ours: no climb to a return altitude, the balloon is above), land there (docs/missions.md)."""
        return self._switch(Mode.RTL, Event.RTL, "already returning")

    def set_current(self, seq: int) -> tuple[int, str]:
        """MISSION_SET_CURRENT / DO_SET_MISSION_CURRENT: fly on from item seq."""
        n = len(self.mission.items) if self.mission is not None else 0
        if not 0 <= seq < n:
            return self._refuse(DENIED, "set current item", f"item {seq} not in 0..{n - 1}")
        seq = max(seq, self.mission.first_seq)      # `wp set 0` on a home row: its first waypoint
        self.mission_current = seq
        self.mission_changed = True
        if self.mode == Mode.MISSION:
            self._ops.append(("mission", seq, False))
        else:
            self._gen_is_mission = False       # the next start begins at seq
        return ACCEPTED, ""

    # ------------------------------------------------------------------ mission storage
    def upload_allowed(self) -> tuple[bool, str]:
        """A new mission replaces the old one except while it is being flown (MISSION mode)."""
        if self.mode == Mode.MISSION:
            return False, "flying the mission: hold or land first"
        return True, ""

    def set_mission(self, mission: Mission | None) -> tuple[bool, str]:
        """Swap in a complete, validated mission (None: clear)."""
        ok, reason = self.upload_allowed()
        if not ok:
            return False, reason
        self.mission = mission if (mission is not None and mission.items) else None
        self._local = to_local(self.mission) if self.mission is not None else ()
        self._yaw_by_seq = {it.seq: wrap_pi(math.radians(it.param4)) for it in
                            (self.mission.flown_items if self.mission is not None else ())
                            if it.command in YAW_ITEMS and math.isfinite(it.param4)}
        self.mission_current = 0
        self.mission_changed = True
        self._gen_is_mission = False
        n = len(self._local)
        self._event(SEV_INFO, f"mission: {n} items" if n else "mission cleared")
        return True, ""

    @property
    def mission_count(self) -> int:
        """Items to fly (MISSION_CURRENT.total: a home row is left out, as the message asks)."""
        return len(self.mission.flown_items) if self.mission is not None else 0

    @property
    def mission_state(self) -> int:
        if self.mission is None:
            return MISSION_STATE_NO_MISSION
        g = self.gen
        if not self._gen_is_mission or g is None:
            return MISSION_STATE_NOT_STARTED
        if g.complete:
            return MISSION_STATE_COMPLETE
        if self.mode == Mode.MISSION and g.paused is None:
            return MISSION_STATE_ACTIVE
        return MISSION_STATE_PAUSED

    # ------------------------------------------------------------------ rotor-command scaling
    def check_actuator_scale(self, msg) -> bool:
        """Take the simulator's HIL_ACTUATOR_SCALE (protocol/dialect/vamex.xml): True if it
        normalises controls[i] = (omega_c,i / omega_max)^2 with our omega_max and rotor count.
        On a mismatch a CRITICAL STATUSTEXT names both values and both files, and arming is
        refused (DENIED) until a simulator with our scaling announces itself; a vehicle already
        flying is not disarmed (reported only). A simulator that never sends the message is not
        checked (a stock one): its first state brings a warning."""
        try:
            sim = codec.decode_actuator_scale(msg)
        except codec.CodecError as e:
            self._event(SEV_ERROR, f"HIL_ACTUATOR_SCALE ignored: {e}"[:199])
            return False
        changed = self.sim_scale is None or any(
            sim[k] != self.sim_scale[k] for k in ("rpm_max", "rotor_count", "source"))
        self.sim_scale = sim
        return self._evaluate_scale(report=changed)

    def _evaluate_scale(self, report: bool) -> bool:
        sim = self.sim_scale
        if sim is None:
            return True
        v = self.params.vehicle
        own_n = len(v.rotor_spin)
        was = self.scale_fault
        if codec.scales_agree(sim["rpm_max"], v.rpm_max, sim["rotor_count"], own_n):
            self.scale_fault = None           # agreement is silent, as a passed preflight check
            if was is not None:
                self._event(SEV_INFO, f"rotor scaling agrees now: rpm_max {v.rpm_max:g} rpm, {own_n} rotors")
            return True
        self.scale_fault = (f"rotor scaling mismatch: simulator {sim['rpm_max']:g} rpm x {sim['rotor_count']}, "
                            f"ours {v.rpm_max:g} rpm x {own_n}")
        if report or was is None:
            text = (f"rotor scaling mismatch, arming refused: simulator rpm_max {sim['rpm_max']:g} rpm, "
                    f"{sim['rotor_count']} rotors ({sim['source']}); flight software rpm_max {v.rpm_max:g} rpm, "
                    f"{own_n} rotors ({_short_path(self.params.source)} vehicle.rpm_max)")
            if len(text.encode()) > 199:        # STATUSTEXT's four chunks: the file names only
                text = (f"rotor scaling mismatch, arming refused: sim {sim['rpm_max']:g} rpm x {sim['rotor_count']} "
                        f"({_name_only(sim['source'])}), fsw {v.rpm_max:g} rpm x {own_n} "
                        f"({_name_only(self.params.source)})")[:199]
            self._event(SEV_CRITICAL, text)
        return False

    # ------------------------------------------------------------------ settings
    def set_controller_params(self, cp: ControllerParams) -> tuple[bool, str]:
        """Repack the controller parameters. Gains change at any time; anything that changes the
        structure of the controller (options, saturation, reference models, vehicle model)
        only on the ground."""
        old = self.params
        structural = (cp.options != old.options or cp.thrust_saturation != old.thrust_saturation
                      or cp.reference_models != old.reference_models or cp.vehicle != old.vehicle)
        if structural and self.mode in FLYING_MODES:
            return False, "only on the ground"
        self.params = cp
        self.p[:] = C.pack(cp)
        self.w2 = cp.vehicle.omega_sq_max
        self._set_idle()
        if cp.vehicle.rpm_max != old.vehicle.rpm_max or cp.vehicle.rotor_spin != old.vehicle.rotor_spin:
            self._evaluate_scale(report=True)       # our omega_max changed: compare again
        return True, ""

    def set_config(self, config: AutopilotConfig) -> tuple[bool, str]:
        if config.navigation != self.config.navigation and self.armed:
            return False, "navigation changes only while disarmed (arming checks the estimator)"
        self.config = config
        self._set_idle()
        return True, ""

    def set_limits(self, limits: TrajectoryLimits) -> tuple[bool, str]:
        """New trajectory limits apply to the next take-off, mission start or land."""
        if limits.ground_z_m != self.limits.ground_z_m and self.mode in FLYING_MODES:
            return False, "ground height only on the ground"
        self.limits = limits
        return True, ""
