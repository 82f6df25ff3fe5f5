"""PX4 flight modes: HEARTBEAT.custom_mode <-> names, as MAVProxy and QGroundControl show them.

PX4 packs its mode into custom_mode as ``main_mode << 16 | sub_mode << 24`` (px4_custom_mode.h);
MAV_MODE_FLAG_CUSTOM_MODE_ENABLED in base_mode says the field is valid. The names are MAVProxy's
(pymavlink's PX4 map: MISSION, LOITER, ...); QGroundControl's names (Mission, Hold, Return,
Position, ...) and the dotted form AUTO.MISSION are accepted as aliases when setting a mode.
"""

from __future__ import annotations

from protocol import mavlink_vamex as mv

# main modes
MAIN_MANUAL = 1
MAIN_ALTCTL = 2
MAIN_POSCTL = 3
MAIN_AUTO = 4
MAIN_ACRO = 5
MAIN_OFFBOARD = 6
MAIN_STABILIZED = 7
MAIN_RATTITUDE = 8

# AUTO sub modes
SUB_AUTO_READY = 1
SUB_AUTO_TAKEOFF = 2
SUB_AUTO_LOITER = 3
SUB_AUTO_MISSION = 4
SUB_AUTO_RTL = 5
SUB_AUTO_LAND = 6
SUB_AUTO_RTGS = 7
SUB_AUTO_FOLLOW_TARGET = 8
SUB_AUTO_PRECLAND = 9

# name -> (main, sub, dotted PX4 name)
MODES: dict[str, tuple[int, int, str]] = {
    "MANUAL": (MAIN_MANUAL, 0, "MANUAL"),
    "ALTCTL": (MAIN_ALTCTL, 0, "ALTCTL"),
    "POSCTL": (MAIN_POSCTL, 0, "POSCTL"),
    "READY": (MAIN_AUTO, SUB_AUTO_READY, "AUTO.READY"),
    "TAKEOFF": (MAIN_AUTO, SUB_AUTO_TAKEOFF, "AUTO.TAKEOFF"),
    "LOITER": (MAIN_AUTO, SUB_AUTO_LOITER, "AUTO.LOITER"),
    "MISSION": (MAIN_AUTO, SUB_AUTO_MISSION, "AUTO.MISSION"),
    "RTL": (MAIN_AUTO, SUB_AUTO_RTL, "AUTO.RTL"),
    "LAND": (MAIN_AUTO, SUB_AUTO_LAND, "AUTO.LAND"),
    "RTGS": (MAIN_AUTO, SUB_AUTO_RTGS, "AUTO.RTGS"),
    "FOLLOWME": (MAIN_AUTO, SUB_AUTO_FOLLOW_TARGET, "AUTO.FOLLOW_TARGET"),
    "PRECLAND": (MAIN_AUTO, SUB_AUTO_PRECLAND, "AUTO.PRECLAND"),
    "ACRO": (MAIN_ACRO, 0, "ACRO"),
    "OFFBOARD": (MAIN_OFFBOARD, 0, "OFFBOARD"),
    "STABILIZED": (MAIN_STABILIZED, 0, "STABILIZED"),
    "RATTITUDE": (MAIN_RATTITUDE, 0, "RATTITUDE"),
}

# QGroundControl's names and other spellings
ALIASES = {
    "HOLD": "LOITER",
    "RETURN": "RTL",
    "POSITION": "POSCTL",
    "ALTITUDE": "ALTCTL",
    "STABILIZE": "STABILIZED",
    "FOLLOW": "FOLLOWME",
    "AUTO": "MISSION",
}


def custom_mode(main: int, sub: int = 0) -> int:
    return (main << 16) | (sub << 24)


def split_custom_mode(value: int) -> tuple[int, int]:
    return (value >> 16) & 0xFF, (value >> 24) & 0xFF


def lookup(name: str) -> tuple[str, int, int]:
    """(canonical name, main, sub) for a mode name in any of the accepted spellings."""
    key = name.strip().upper().replace("-", "_")
    if key.startswith("AUTO.") or key.startswith("AUTO_"):
        key = key[5:]
        if key == "FOLLOW_TARGET":
            key = "FOLLOWME"
    key = ALIASES.get(key, key)
    if key not in MODES:
        names = ", ".join(sorted(MODES)) + "; aliases " + ", ".join(sorted(ALIASES))
        raise ValueError(f"unknown flight mode {name!r} (known: {names})")
    main, sub, _ = MODES[key]
    return key, main, sub


def mode_name(heartbeat) -> str:
    """Mode of a HEARTBEAT in MAVProxy's words (PX4 autopilots), e.g. 'MISSION'."""
    if heartbeat is None:
        return "-"
    if not heartbeat.base_mode & mv.MAV_MODE_FLAG_CUSTOM_MODE_ENABLED:
        return f"base_mode {heartbeat.base_mode}"
    main, sub = split_custom_mode(heartbeat.custom_mode)
    for name, (m, s, _) in MODES.items():
        if m == main and (s == sub or (main != MAIN_AUTO and sub == 0)):
            return name
    return f"custom {main}.{sub}"


def dotted_name(name: str) -> str:
    """'MISSION' -> 'AUTO.MISSION' (PX4's own spelling)."""
    return MODES[name][2] if name in MODES else name


def is_armed(heartbeat) -> bool:
    return heartbeat is not None and bool(heartbeat.base_mode & mv.MAV_MODE_FLAG_SAFETY_ARMED)
