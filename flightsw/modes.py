"""Flight modes of the flight software as an explicit state machine (pure: no I/O, no clock).

    mode = Mode.DISARMED
    new, reason = transition(mode, Event.ARM)      # new is None when the event is refused

Modes (PX4 custom mode shown to ground stations, MAV_LANDED_STATE):

    DISARMED   motors off                                   AUTO.READY     ON_GROUND
    ARMED      armed on the ground, waiting for take-off    AUTO.READY     ON_GROUND
    TAKEOFF    vertical climb to the take-off altitude      AUTO.TAKEOFF   TAKEOFF
    MISSION    flying the uploaded mission                  AUTO.MISSION   IN_AIR
    HOLD       braking to a stop, then holding position     AUTO.LOITER    IN_AIR
    LAND       descending to the ground where it is         AUTO.LAND      LANDING
    LANDED     touched down, still armed (auto-disarm)      AUTO.LAND      ON_GROUND
    RTL        braking, back above home at the altitude     AUTO.RTL       IN_AIR
               it has, then landing there
    OFFBOARD   following SET_POSITION_TARGET_LOCAL_NED      OFFBOARD       IN_AIR
               (flightsw/offboard.py); a setpoint on the ground ends in touchdown

Events and where they come from:

    ARM, DISARM, FORCE_DISARM      COMPONENT_ARM_DISARM (400; param2 21196 = force)
    TAKEOFF                        NAV_TAKEOFF (22), DO_SET_MODE AUTO.TAKEOFF
    MISSION                        MISSION_START (300), DO_SET_MODE AUTO.MISSION, --autostart
    HOLD                           NAV_LOITER_UNLIM (17), DO_SET_MODE AUTO.LOITER
    LAND                           NAV_LAND (21), DO_SET_MODE AUTO.LAND
    RTL                            NAV_RETURN_TO_LAUNCH (20), DO_SET_MODE AUTO.RTL
    OFFBOARD                       DO_SET_MODE OFFBOARD (PX4 main mode 6), only while setpoints
                                   stream (the autopilot checks that, PX4's rule)
    TAKEOFF_DONE, MISSION_DONE     the trajectory generator (take-off altitude reached, mission
                                   finished without landing: PX4 then loiters)
    TOUCHDOWN                      the land detector (command on the ground, vehicle on the
                                   ground and at rest for a while)
    DISARM_TIMEOUT                 on the ground too long: COM_DISARM_LAND after a landing,
                                   COM_DISARM_PRFLT after arming without take-off (as PX4)
    RESET                          a new simulator (time went backwards): back to DISARMED

Every (mode, event) pair not in the table is refused with a reason a ground station can show;
an event that asks for the mode the vehicle is already in is accepted and changes nothing
(idempotent commands).
"""
from __future__ import annotations

from enum import IntEnum

from protocol import px4_modes as px4


class Mode(IntEnum):
    DISARMED = 0
    ARMED = 1
    TAKEOFF = 2
    MISSION = 3
    HOLD = 4
    LAND = 5
    LANDED = 6
    RTL = 7
    OFFBOARD = 8


class Event(IntEnum):
    ARM = 0
    DISARM = 1
    FORCE_DISARM = 2
    TAKEOFF = 3
    MISSION = 4
    HOLD = 5
    LAND = 6
    TAKEOFF_DONE = 7
    MISSION_DONE = 8
    TOUCHDOWN = 9
    DISARM_TIMEOUT = 10
    RESET = 11
    RTL = 12
    OFFBOARD = 13


ARMED_MODES = frozenset({Mode.ARMED, Mode.TAKEOFF, Mode.MISSION, Mode.HOLD, Mode.LAND, Mode.LANDED, Mode.RTL,
                         Mode.OFFBOARD})
FLYING_MODES = frozenset({Mode.TAKEOFF, Mode.MISSION, Mode.HOLD, Mode.LAND, Mode.RTL, Mode.OFFBOARD})
GROUND_MODES = frozenset({Mode.DISARMED, Mode.ARMED, Mode.LANDED})

# --- PX4 custom modes: the one table of protocol/px4_modes.py, under the names used here --------
PX4_MAIN_AUTO = px4.MAIN_AUTO
PX4_MAIN_OFFBOARD = px4.MAIN_OFFBOARD
PX4_AUTO_READY = px4.SUB_AUTO_READY
PX4_AUTO_TAKEOFF = px4.SUB_AUTO_TAKEOFF
PX4_AUTO_LOITER = px4.SUB_AUTO_LOITER
PX4_AUTO_MISSION = px4.SUB_AUTO_MISSION
PX4_AUTO_RTL = px4.SUB_AUTO_RTL
PX4_AUTO_LAND = px4.SUB_AUTO_LAND
px4_custom_mode = px4.custom_mode
px4_split = px4.split_custom_mode


# MAV_LANDED_STATE (common.xml)
LANDED_STATE_UNDEFINED = 0
LANDED_STATE_ON_GROUND = 1
LANDED_STATE_IN_AIR = 2
LANDED_STATE_TAKEOFF = 3
LANDED_STATE_LANDING = 4

# mode -> (name, PX4 main mode, PX4 sub mode, landed state)
_A4 = PX4_MAIN_AUTO
MODE_INFO = {
    Mode.DISARMED: ("DISARMED", _A4, PX4_AUTO_READY, LANDED_STATE_ON_GROUND),
    Mode.ARMED: ("ARMED", _A4, PX4_AUTO_READY, LANDED_STATE_ON_GROUND),
    Mode.TAKEOFF: ("TAKEOFF", _A4, PX4_AUTO_TAKEOFF, LANDED_STATE_TAKEOFF),
    Mode.MISSION: ("MISSION", _A4, PX4_AUTO_MISSION, LANDED_STATE_IN_AIR),
    Mode.HOLD: ("HOLD", _A4, PX4_AUTO_LOITER, LANDED_STATE_IN_AIR),
    Mode.LAND: ("LAND", _A4, PX4_AUTO_LAND, LANDED_STATE_LANDING),
    Mode.LANDED: ("LANDED", _A4, PX4_AUTO_LAND, LANDED_STATE_ON_GROUND),
    Mode.RTL: ("RTL", _A4, PX4_AUTO_RTL, LANDED_STATE_IN_AIR),
    Mode.OFFBOARD: ("OFFBOARD", PX4_MAIN_OFFBOARD, 0, LANDED_STATE_IN_AIR),
}
del _A4


def custom_mode(mode: Mode) -> int:
    return px4_custom_mode(MODE_INFO[mode][1], MODE_INFO[mode][2])


def px4_mode_name(mode: Mode) -> str:
    return px4.dotted(MODE_INFO[mode][1], MODE_INFO[mode][2])


def landed_state(mode: Mode) -> int:
    return MODE_INFO[mode][3]


# --- the table ------------------------------------------------------------------------------
_D, _A, _T, _M, _H, _L, _G, _R, _O = (Mode.DISARMED, Mode.ARMED, Mode.TAKEOFF, Mode.MISSION, Mode.HOLD,
                                      Mode.LAND, Mode.LANDED, Mode.RTL, Mode.OFFBOARD)
E = Event
TRANSITIONS: dict[tuple[Mode, Event], Mode] = {
    (_D, E.ARM): _A,
    (_D, E.DISARM): _D, (_D, E.FORCE_DISARM): _D,

    (_A, E.ARM): _A,
    (_A, E.DISARM): _D, (_A, E.FORCE_DISARM): _D, (_A, E.DISARM_TIMEOUT): _D,
    (_A, E.TAKEOFF): _T, (_A, E.MISSION): _M,

    (_T, E.ARM): _T, (_T, E.TAKEOFF): _T,
    (_T, E.TAKEOFF_DONE): _H, (_T, E.HOLD): _H, (_T, E.LAND): _L, (_T, E.MISSION): _M,
    (_T, E.FORCE_DISARM): _D, (_T, E.RTL): _R,

    (_M, E.ARM): _M, (_M, E.MISSION): _M,
    (_M, E.HOLD): _H, (_M, E.LAND): _L, (_M, E.MISSION_DONE): _H, (_M, E.TOUCHDOWN): _G,
    (_M, E.FORCE_DISARM): _D, (_M, E.RTL): _R,

    (_H, E.ARM): _H, (_H, E.HOLD): _H,
    (_H, E.MISSION): _M, (_H, E.LAND): _L, (_H, E.FORCE_DISARM): _D, (_H, E.RTL): _R,

    (_L, E.ARM): _L, (_L, E.LAND): _L,
    (_L, E.HOLD): _H, (_L, E.MISSION): _M, (_L, E.TOUCHDOWN): _G, (_L, E.FORCE_DISARM): _D,
    (_L, E.RTL): _R,

    (_R, E.ARM): _R, (_R, E.RTL): _R,
    (_R, E.HOLD): _H, (_R, E.LAND): _L, (_R, E.MISSION): _M, (_R, E.TOUCHDOWN): _G,
    (_R, E.FORCE_DISARM): _D,

    (_O, E.ARM): _O, (_O, E.OFFBOARD): _O, (_O, E.TOUCHDOWN): _G,
    (_O, E.HOLD): _H, (_O, E.LAND): _L, (_O, E.MISSION): _M, (_O, E.RTL): _R, (_O, E.TAKEOFF): _T,
    (_O, E.FORCE_DISARM): _D,

    (_G, E.ARM): _G,
    (_G, E.DISARM): _D, (_G, E.FORCE_DISARM): _D, (_G, E.DISARM_TIMEOUT): _D,
    (_G, E.TAKEOFF): _T, (_G, E.MISSION): _M,
}
for _m in Mode:
    TRANSITIONS[(_m, E.RESET)] = _D
for _m in (_A, _T, _M, _H, _L, _G, _R):     # offboard from the ground (armed) and from any flight mode
    TRANSITIONS[(_m, E.OFFBOARD)] = _O
del _m, _D, _A, _T, _M, _H, _L, _G, _R, _O


def _refusal(mode: Mode, event: Event) -> str:
    if mode == Mode.DISARMED:
        return "disarmed: arm first"
    if event == Event.DISARM and mode in FLYING_MODES:
        return "in flight: land first (or force)"
    if event in (Event.TAKEOFF,) and mode in FLYING_MODES:
        return "already in the air"
    if event in (Event.HOLD, Event.LAND, Event.RTL) and mode in GROUND_MODES:
        return "on the ground"
    if event in (Event.TAKEOFF_DONE, Event.MISSION_DONE, Event.TOUCHDOWN, Event.DISARM_TIMEOUT):
        return f"{event.name} does not apply in {mode.name}"
    return f"{event.name} not possible in {mode.name}"


def transition(mode: Mode, event: Event) -> tuple[Mode | None, str]:
    """(new mode, '') if the event is allowed in this mode, else (None, reason)."""
    new = TRANSITIONS.get((Mode(mode), Event(event)))
    if new is None:
        return None, _refusal(Mode(mode), Event(event))
    return new, ""
