"""MAVLink command service of the flight software (pure: message and clock value in, replies out).

    ch = CommandHandler(autopilot, telemetry, streams, system_id)
    replies = ch.handle(msg, now_s, hil_fresh)    # COMMAND_LONG, COMMAND_INT, SET_MODE,
                                                  # MISSION_SET_CURRENT, TIMESYNC
                                                  # -> [(REPLY | BROADCAST, message)]
    ch.events                                     # (MAV_SEVERITY, text) for STATUSTEXT

Every COMMAND_LONG / COMMAND_INT gets a COMMAND_ACK:

    ACCEPTED              done (also when the vehicle already is where the command asks)
    TEMPORARILY_REJECTED  valid, but not in the current mode/state (arm without HIL data,
                          land on the ground, start a mission before arming or without one, ...)
    DENIED                a parameter is NaN where a number is needed, out of range, or names a
                          mode/message this vehicle does not have
    UNSUPPORTED           a command this vehicle does not implement
and every refusal also gets a STATUSTEXT with the reason. A COMMAND_LONG repeated with a higher
`confirmation` (the GCS did not see our ACK) is answered from the last answer to the same command
and parameters within CONFIRM_WINDOW_S, without running it again.

Commands: COMPONENT_ARM_DISARM (400; param2 = 21196 forces a disarm in flight), MISSION_START
(300; param1 = first item, NaN = go on from the current one), NAV_TAKEOFF (22; param7 altitude:
read as AMSL when within 1 km of home's altitude (PX4's meaning; home is at -4906 m, so the two
cannot be confused), else as metres above home (ArduPilot's/MAVProxy's); NaN = MIS_TAKEOFF_ALT;
COMMAND_INT: by its frame), NAV_LAND (21, here), NAV_LOITER_UNLIM (17, hold here), NAV_RETURN_TO_LAUNCH (20), DO_SET_MODE
(176: PX4 custom modes AUTO.MISSION, AUTO.LOITER, AUTO.LAND, AUTO.TAKEOFF, AUTO.RTL, OFFBOARD: the
last only while SET_POSITION_TARGET_LOCAL_NED streams, else TEMPORARILY_REJECTED as PX4),
CONDITION_YAW (115: param1 heading deg, param2 rate deg/s (0 = FSW_YAWR_MAX), param3 direction
(ignored: the shortest way), param4 0 absolute / 1 relative; in flight, not in OFFBOARD), DO_SET_MISSION_CURRENT
(224), SET_MESSAGE_INTERVAL (511), GET_MESSAGE_INTERVAL (510), REQUEST_MESSAGE (512),
REQUEST_AUTOPILOT_CAPABILITIES (520).
"""
from __future__ import annotations

import math
from typing import Any

from protocol import mavlink_vamex as mav

from .. import modes as M
from .param_protocol import BROADCAST, REPLY
from .telemetry import ID_HEARTBEAT, ONE_SHOT

ACCEPTED = mav.MAV_RESULT_ACCEPTED
TEMPORARILY_REJECTED = mav.MAV_RESULT_TEMPORARILY_REJECTED
DENIED = mav.MAV_RESULT_DENIED
UNSUPPORTED = mav.MAV_RESULT_UNSUPPORTED
FAILED = mav.MAV_RESULT_FAILED
SEV_WARNING = mav.MAV_SEVERITY_WARNING

FORCE_MAGIC = 21196.0
CONFIRM_WINDOW_S = 3.0
AMSL_WINDOW_M = 1000.0

CMD = mav
_RESULT_NAMES = {ACCEPTED: "ACCEPTED", TEMPORARILY_REJECTED: "TEMPORARILY_REJECTED", DENIED: "DENIED",
                 UNSUPPORTED: "UNSUPPORTED", FAILED: "FAILED"}


def _cmd_name(command: int) -> str:
    e = mav.enums["MAV_CMD"].get(command)
    return e.name[len("MAV_CMD_"):] if e is not None and e.name.startswith("MAV_CMD_") else str(command)


def _whole(v: float) -> bool:
    return math.isfinite(v) and v == int(v)


def _msg_id(v: float) -> bool:
    """A MAVLink message id as a command parameter (a whole number 0..65535 in MESSAGE_INTERVAL)."""
    return _whole(v) and 0 <= v <= 0xFFFF


class CommandHandler:
    def __init__(self, autopilot, telemetry, streams, system_id: int, component_id: int = 1):
        self.ap = autopilot
        self.tm = telemetry
        self.streams = streams
        self.system_id = system_id
        self.component_id = component_id
        self.events: list[tuple[int, str]] = []
        self._last: dict[tuple, tuple] = {}     # (sys, comp, command) -> (params, replies, time)
        self.refused = 0                        # commands answered other than ACCEPTED (--stats)

    def _refuse(self, result: int, command: int, why: str) -> tuple[int, list]:
        self.events.append((SEV_WARNING, f"{_cmd_name(command)}: {_RESULT_NAMES[result]}: {why}"[:150]))
        return result, []

    # --- entry ------------------------------------------------------------------------------
    def handle(self, msg, now: float, hil_fresh: bool) -> list[tuple[str, Any]]:
        t = msg.get_type()
        if t == "COMMAND_LONG":
            p = (msg.param1, msg.param2, msg.param3, msg.param4, msg.param5, msg.param6, msg.param7)
            return self._command(msg, msg.command, p, None, msg.confirmation, now, hil_fresh)
        if t == "COMMAND_INT":
            p = (msg.param1, msg.param2, msg.param3, msg.param4, float(msg.x), float(msg.y), msg.z)
            return self._command(msg, msg.command, p, msg.frame, 0, now, hil_fresh)
        if t == "SET_MODE":
            result, extra = self._set_mode(float(msg.base_mode), msg.custom_mode, hil_fresh)
            return [(REPLY, self._ack(msg, mav.MAV_CMD_DO_SET_MODE, result))] + extra
        if t == "MISSION_SET_CURRENT":
            res, why = self.ap.set_current(int(msg.seq))
            mc = self.tm.mission_current()
            return [(BROADCAST, mc)]
        if t == "TIMESYNC":
            if msg.tc1 == 0:
                return [(REPLY, mav.MAVLink_timesync_message(int(now * 1e9), msg.ts1))]
            return []
        return []

    def _ack(self, msg, command: int, result: int):
        if result != ACCEPTED:
            self.refused += 1
        return mav.MAVLink_command_ack_message(command, result, 0, 0, msg.get_srcSystem(), msg.get_srcComponent())

    def _command(self, msg, command: int, params, frame, confirmation: int, now: float, hil_fresh: bool):
        key = (msg.get_srcSystem(), msg.get_srcComponent(), command)
        pkey = tuple(repr(float(v)) for v in params) + (frame,)
        last = self._last.get(key)
        if confirmation > 0 and last is not None and last[0] == pkey and now - last[2] < CONFIRM_WINDOW_S:
            return last[1]
        try:
            result, extra = self._execute(command, [float(v) for v in params], frame, hil_fresh)
        except Exception as e:          # a handler bug must not take the vehicle down
            self.events.append((mav.MAV_SEVERITY_ERROR, f"{_cmd_name(command)} failed: {e}"[:150]))
            result, extra = FAILED, []
        replies = [(REPLY, self._ack(msg, command, result))] + extra
        self._last[key] = (pkey, replies, now)
        if len(self._last) > 256:
            self._last.pop(next(iter(self._last)))
        return replies

    # --- the commands -----------------------------------------------------------------------
    def _execute(self, command: int, p: list[float], frame, hil_fresh: bool) -> tuple[int, list]:
        ap = self.ap
        if command == CMD.MAV_CMD_COMPONENT_ARM_DISARM:
            if p[0] not in (0.0, 1.0):
                return self._refuse(DENIED, command, f"param1 {p[0]:g}: 1 arm, 0 disarm")
            force = p[1] == FORCE_MAGIC
            res, _ = ap.arm(hil_fresh, force) if p[0] == 1.0 else ap.disarm(force)
            return res, []
        if command == CMD.MAV_CMD_MISSION_START:
            first = None
            if not math.isnan(p[0]):
                if not _whole(p[0]) or p[0] < 0:
                    return self._refuse(DENIED, command, f"first item {p[0]:g}")
                first = int(p[0])
            return ap.start_mission(first)[0], []
        if command == CMD.MAV_CMD_NAV_TAKEOFF:
            alt = self._takeoff_altitude(p[6], frame)
            if alt is not None and isinstance(alt, str):
                return self._refuse(DENIED, command, alt)
            return ap.takeoff(alt)[0], []
        if command == CMD.MAV_CMD_NAV_LAND:
            return ap.land()[0], []
        if command == CMD.MAV_CMD_NAV_LOITER_UNLIM:
            return ap.hold()[0], []
        if command == CMD.MAV_CMD_NAV_RETURN_TO_LAUNCH:
            return ap.rtl()[0], []
        if command == CMD.MAV_CMD_CONDITION_YAW:
            if p[3] not in (0.0, 1.0):
                return self._refuse(DENIED, command, f"param4 {p[3]:g}: 0 absolute, 1 relative")
            return ap.condition_yaw(p[0], p[1], p[3] == 1.0)[0], []
        if command == CMD.MAV_CMD_DO_SET_MODE:
            return self._set_mode(p[0], p[1], hil_fresh, p[2])
        if command == CMD.MAV_CMD_DO_SET_MISSION_CURRENT:
            if not _whole(p[0]) or p[0] < 0:
                return self._refuse(DENIED, command, f"item {p[0]:g}")
            res, _ = ap.set_current(int(p[0]))
            return res, [(BROADCAST, self.tm.mission_current())] if res == ACCEPTED else []
        if command == CMD.MAV_CMD_SET_MESSAGE_INTERVAL:
            if not _msg_id(p[0]):
                return self._refuse(DENIED, command, f"message id {p[0]:g}")
            mid = int(p[0])
            if mid == ID_HEARTBEAT:
                return self._refuse(DENIED, command, "HEARTBEAT is fixed at 1 Hz")
            if not self.streams.set_interval(mid, p[1]):
                return self._refuse(DENIED, command, f"message {mid} interval {p[1]:g} us")
            return ACCEPTED, []
        if command == CMD.MAV_CMD_GET_MESSAGE_INTERVAL:
            if not _msg_id(p[0]):              # MESSAGE_INTERVAL.message_id is a uint16
                return self._refuse(DENIED, command, f"message id {p[0]:g}")
            mid = int(p[0])
            iv = 1_000_000 if mid == ID_HEARTBEAT else self.streams.get_interval(mid)
            return ACCEPTED, [(REPLY, mav.MAVLink_message_interval_message(mid, iv))]
        if command == CMD.MAV_CMD_REQUEST_MESSAGE:
            if not _msg_id(p[0]):
                return self._refuse(DENIED, command, f"message id {p[0]:g}")
            mid = int(p[0])
            if mid not in ONE_SHOT:
                return self._refuse(DENIED, command, f"message {mid} not available")
            m = self.tm.build(mid)
            if m is None:
                return self._refuse(TEMPORARILY_REJECTED, command, f"message {mid}: no data yet")
            return ACCEPTED, [(REPLY, x) for x in (m if isinstance(m, list) else [m])]   # ESC_STATUS: 2
        if command == CMD.MAV_CMD_REQUEST_AUTOPILOT_CAPABILITIES:
            return ACCEPTED, [(REPLY, self.tm.autopilot_version())]
        return self._refuse(UNSUPPORTED, command, "not supported")

    def _takeoff_altitude(self, z: float, frame):
        """Altitude above home [m], None for the default, or a reason string."""
        if math.isnan(z):
            return None
        if math.isinf(z):
            return "altitude is infinite"
        home = self.ap.home.alt_m
        if frame is None:
            return z - home if abs(z - home) <= AMSL_WINDOW_M else z
        if frame in (mav.MAV_FRAME_GLOBAL, mav.MAV_FRAME_GLOBAL_INT):
            return z - home
        if frame in (mav.MAV_FRAME_GLOBAL_RELATIVE_ALT, mav.MAV_FRAME_GLOBAL_RELATIVE_ALT_INT):
            return z
        if frame == mav.MAV_FRAME_LOCAL_NED:
            return -z
        return f"frame {frame} not supported"

    def _set_mode(self, base: float, main: float, hil_fresh: bool, sub: float | None = None):
        """DO_SET_MODE (param1 base mode, param2 PX4 main mode, param3 sub mode) or SET_MODE."""
        command = mav.MAV_CMD_DO_SET_MODE
        if sub is None:                    # SET_MODE message: custom_mode = main << 16 | sub << 24
            main, sub = M.px4_split(int(main))
        if not (_whole(base) and _whole(main) and _whole(sub)):
            return self._refuse(DENIED, command, "NaN or fractional mode")
        if not int(base) & mav.MAV_MODE_FLAG_CUSTOM_MODE_ENABLED:
            return self._refuse(DENIED, command, "only PX4 custom modes (base mode bit 1)")
        main, sub = int(main), int(sub)
        ap = self.ap
        if main == M.PX4_MAIN_OFFBOARD:
            return ap.offboard()[0], []
        if main != M.PX4_MAIN_AUTO:
            return self._refuse(DENIED, command, f"PX4 main mode {main} not available (AUTO and OFFBOARD only)")
        if sub == M.PX4_AUTO_MISSION:
            return ap.start_mission(None)[0], []
        if sub == M.PX4_AUTO_LOITER:
            return ap.hold()[0], []
        if sub == M.PX4_AUTO_LAND:
            return ap.land()[0], []
        if sub == M.PX4_AUTO_RTL:
            return ap.rtl()[0], []
        if sub == M.PX4_AUTO_TAKEOFF:
            return ap.takeoff(None)[0], []
        if sub == M.PX4_AUTO_READY and ap.mode in M.GROUND_MODES:
            return ACCEPTED, []
        return self._refuse(DENIED, command, f"AUTO sub mode {sub} not available")
