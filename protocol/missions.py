"""Mission items and mission files, shared by the ground station and the flight software.

One loader for both sides: a mission file is parsed, checked completely and returned as a
`Mission` (home point plus a tuple of `MissionItem`), or a `MissionFileError` is raised whose
message names the file, the item (and line) and the fault. Nothing is half-returned.

Formats
-------
* QGroundControl ``.plan`` (JSON): ``fileType "Plan"``, ``version 1``, ``mission.version 2``,
  ``SimpleItem`` entries with 7 ``params`` (``null`` for NaN), ``plannedHomePosition``
  ``[lat, lon, alt AMSL]``, ``geoFence`` and ``rallyPoints`` (version 2, kept verbatim).
* ``QGC WPL 110`` text: one tab-separated line per item,
  ``seq current frame command p1 p2 p3 p4 x y z autocontinue``; line 0 is home (absolute
  altitude), the mission items follow with WPL seq = item seq + 1 (ArduPilot/QGC convention).

The home row over MAVLink (ArduPilot's item 0): a ground station that uploads a WPL file as it is
(MAVProxy's ``wp load``) sends line 0 as mission item 0. `is_home_row` recognises it (NAV_WAYPOINT
in an absolute-altitude frame with params 1..4 zero, as QGC, Mission Planner and MAVProxy write
it); `mission_from_items` then keeps it as item 0 of a Mission with ``home_row=True``: it is
checked as a home position, not as a waypoint, it is not flown (`flown_items`, `to_local`), and it
is sent back as item 0 on download so that the file round-trips. A list without such a row (PX4,
MAVSDK, QGC for PX4) is flown from item 0. docs/missions.md, "The home row".

`MissionItem` mirrors MAVLink MISSION_ITEM_INT: x, y are integers (degE7 for global frames,
metres * 1e4 for local frames), params and z are stored as float32 values as on the wire, so a
mission survives file -> items -> MAVLink -> items -> file without change.

Positions are latitude/longitude on Mars (ellipsoid of the paper, Sect. 2.1, protocol/geodesy.py);
absolute altitudes are geodetic heights on that ellipsoid. `to_local` turns a mission into NED
coordinates relative to its home point (the take-off point = the I-frame origin) for the
trajectory generator (flightsw/control/trajectory.py).

Run ``python -m protocol.missions FILE [OUT]`` to check a file and print its items in local NED,
or to convert between .plan and .waypoints (the output format follows OUT's suffix).
"""
from __future__ import annotations

import json
import math
import struct
import sys
from dataclasses import dataclass, field, replace
from functools import lru_cache
from pathlib import Path
from typing import Any, Iterable, Sequence

from protocol import geodesy as _geodesy

# ---------------------------------------------------------------------------------------------
# MAVLink numbers (common.xml). Kept here so that this module needs no generated dialect.

MAV_CMD_NAV_WAYPOINT = 16
MAV_CMD_NAV_LOITER_UNLIM = 17
MAV_CMD_NAV_LOITER_TIME = 19
MAV_CMD_NAV_LAND = 21
MAV_CMD_NAV_TAKEOFF = 22
MAV_CMD_DO_CHANGE_SPEED = 178

COMMAND_NAMES = {
    MAV_CMD_NAV_WAYPOINT: "NAV_WAYPOINT",
    MAV_CMD_NAV_LOITER_UNLIM: "NAV_LOITER_UNLIM",
    MAV_CMD_NAV_LOITER_TIME: "NAV_LOITER_TIME",
    MAV_CMD_NAV_LAND: "NAV_LAND",
    MAV_CMD_NAV_TAKEOFF: "NAV_TAKEOFF",
    MAV_CMD_DO_CHANGE_SPEED: "DO_CHANGE_SPEED",
}
NAV_COMMANDS = frozenset({MAV_CMD_NAV_WAYPOINT, MAV_CMD_NAV_LOITER_UNLIM, MAV_CMD_NAV_LOITER_TIME,
                          MAV_CMD_NAV_LAND, MAV_CMD_NAV_TAKEOFF})

MAV_FRAME_GLOBAL = 0                    # absolute altitude ("MSL"; here geodetic height)
MAV_FRAME_LOCAL_NED = 1                 # x north, y east, z down, metres, from home
MAV_FRAME_MISSION = 2                   # no position (DO_ commands)
MAV_FRAME_GLOBAL_RELATIVE_ALT = 3       # altitude above home: the main form
MAV_FRAME_GLOBAL_INT = 5
MAV_FRAME_GLOBAL_RELATIVE_ALT_INT = 6

FRAME_NAMES = {
    MAV_FRAME_GLOBAL: "GLOBAL",
    MAV_FRAME_LOCAL_NED: "LOCAL_NED",
    MAV_FRAME_MISSION: "MISSION",
    MAV_FRAME_GLOBAL_RELATIVE_ALT: "GLOBAL_RELATIVE_ALT",
    MAV_FRAME_GLOBAL_INT: "GLOBAL_INT",
    MAV_FRAME_GLOBAL_RELATIVE_ALT_INT: "GLOBAL_RELATIVE_ALT_INT",
}
GLOBAL_FRAMES = frozenset({MAV_FRAME_GLOBAL, MAV_FRAME_GLOBAL_INT,
                           MAV_FRAME_GLOBAL_RELATIVE_ALT, MAV_FRAME_GLOBAL_RELATIVE_ALT_INT})
RELATIVE_ALT_FRAMES = frozenset({MAV_FRAME_GLOBAL_RELATIVE_ALT, MAV_FRAME_GLOBAL_RELATIVE_ALT_INT})
ABSOLUTE_ALT_FRAMES = frozenset({MAV_FRAME_GLOBAL, MAV_FRAME_GLOBAL_INT})

MAV_MISSION_TYPE_MISSION = 0

# DO_CHANGE_SPEED param1 (SPEED_TYPE): 0 airspeed, 1 ground speed (both taken as horizontal
# speed here, there is no airspeed sensor), 2 climb speed, 3 descent speed.
SPEED_TYPE_AIRSPEED = 0
SPEED_TYPE_GROUND = 1
SPEED_TYPE_CLIMB = 2
SPEED_TYPE_DESCENT = 3

# QGC plan header numbers
PLAN_FILE_TYPE = "Plan"
PLAN_VERSION = 1
PLAN_MISSION_VERSION = 2
PLAN_FENCE_VERSION = 2
PLAN_RALLY_VERSION = 2
MAV_AUTOPILOT_GENERIC = 0
MAV_AUTOPILOT_PX4 = 12
MAV_TYPE_HEXAROTOR = 13
WPL_HEADER = "QGC WPL 110"

# Mars ellipsoid and take-off site (paper Sect. 2.1 and 5; vehicles/vamex_hexrotor.toml [site]).
MARS_SEMI_MAJOR_AXIS_M = 3396200.0
MARS_ECCENTRICITY_SQ = 0.0117
SITE_LATITUDE_DEG = -14.035
SITE_LONGITUDE_DEG = -58.5
SITE_HEIGHT_M = -4906.0

_NAN = float("nan")
_INT32_MIN, _INT32_MAX = -(2 ** 31), 2 ** 31 - 1


class MissionFileError(ValueError):
    """A mission file or item list is malformed or outside the vehicle's limits.

    ``str(err)`` reads ``"<source>: item <i> (line <n>): <fault>"``; the parts are also
    available as attributes ``source``, ``item``, ``line`` and ``fault`` (None when n/a).
    """

    def __init__(self, source: str, fault: str, *, item: int | None = None,
                 line: int | None = None):
        self.source = str(source)
        self.fault = fault
        self.item = item
        self.line = line
        where = []
        if item is not None:
            where.append(f"item {item}")
        if line is not None:
            where.append(f"line {line}" if not where else f"(line {line})")
        loc = (" " + " ".join(where)) if where else ""
        super().__init__(f"{self.source}:{loc}: {fault}" if loc else f"{self.source}: {fault}")


# ---------------------------------------------------------------------------------------------
# float32 storage (MISSION_ITEM_INT params and z are float32 on the wire)

def _f32(v: float) -> float:
    """The float32 value nearest to v, as a Python float (NaN and inf pass)."""
    v = float(v)
    if math.isnan(v):
        return _NAN
    try:
        return struct.unpack("<f", struct.pack("<f", v))[0]
    except OverflowError:
        raise ValueError(f"{v!r} is outside the float32 range") from None


def _f32_short(v: float) -> float:
    """The float64 whose shortest decimal form names the float32 value v (0.1, not
    0.10000000149011612), so that files stay readable and read back to the same float32."""
    if math.isnan(v) or math.isinf(v):
        return v
    for digits in range(6, 10):
        c = float(f"{v:.{digits}g}")
        if _f32(c) == v:
            return c
    return v


def _nan_eq(a: float, b: float) -> bool:
    return a == b or (a != a and b != b)


def _num_text(v: float) -> str:
    """Float text for files: integral values without a fraction, NaN as 'nan'."""
    if math.isnan(v):
        return "nan"
    s = _f32_short(v)
    if s == int(s) and abs(s) < 1e15:
        return str(int(s))
    return repr(s)


def _json_num(v: float) -> Any:
    if math.isnan(v):
        return None
    if v == int(v) and abs(v) < 1e15:
        return int(v)
    return v


# ---------------------------------------------------------------------------------------------
# Mars geodesy (protocol/geodesy.py: exact ellipsoidal NED <-> geodetic through ECEF).
#
# Horizontal: north/east of the point in the tangent plane at home (exact). Vertical: the
# altitude frames mean height above home along the vertical, so down = -(alt - home alt) exactly;
# the curvature drop of the tangent plane, d^2 / (2 R) (0.13 mm at 30 m, 3.7 cm at 500 m), is
# left out on purpose so that "15 m above home" is z = -15 m over the plant's flat ground.

@lru_cache(maxsize=64)
def _origin(lat_deg: float, lon_deg: float, alt_m: float) -> _geodesy.GeodeticOrigin:
    return _geodesy.GeodeticOrigin(lat_deg, lon_deg, alt_m, MARS_SEMI_MAJOR_AXIS_M,
                                   MARS_ECCENTRICITY_SQ)


def geodetic_to_ned(lat_deg: float, lon_deg: float, alt_m: float,
                    home: "Home") -> tuple[float, float, float]:
    """NED metres of a geodetic point relative to `home` (alt_m absolute, like home.alt_m)."""
    o = _origin(home.lat_deg, home.lon_deg, home.alt_m)
    n, e, _ = _geodesy.geodetic_to_ned(lat_deg, lon_deg, home.alt_m, o)
    return float(n), float(e), float(home.alt_m - alt_m)


def ned_to_geodetic(north_m: float, east_m: float, down_m: float,
                    home: "Home") -> tuple[float, float, float]:
    """(lat deg, lon deg, absolute alt m) of a NED point relative to `home` (inverse of
    geodetic_to_ned to nanometres)."""
    o = _origin(home.lat_deg, home.lon_deg, home.alt_m)
    drop = (north_m * north_m + east_m * east_m) / (2.0 * (MARS_SEMI_MAJOR_AXIS_M + home.alt_m))
    lat, lon, _ = _geodesy.ned_to_geodetic((north_m, east_m, drop), o)
    return float(lat), float(lon), float(home.alt_m - down_m)


# ---------------------------------------------------------------------------------------------
# Items

def _deg_to_e7(deg: float) -> int:
    return int(round(float(deg) * 1e7))


@dataclass(frozen=True, eq=False)
class MissionItem:
    """One mission item, field for field MAVLink MISSION_ITEM_INT.

    x, y: global frames latitude/longitude in degE7; local frame metres * 1e4. For NAV items
    in a global frame x = y = 0 means "no position given: use the current one" (ArduPilot's
    convention; the .plan form writes null). z: altitude in metres (relative to home in the
    relative frames, geodetic height in the absolute ones, down in LOCAL_NED).
    param1..param4 and z are rounded to float32 on construction, as they are on the wire.
    """

    seq: int
    frame: int
    command: int
    current: int = 0
    autocontinue: int = 1
    param1: float = 0.0
    param2: float = 0.0
    param3: float = 0.0
    param4: float = 0.0
    x: int = 0
    y: int = 0
    z: float = 0.0
    mission_type: int = MAV_MISSION_TYPE_MISSION

    def __post_init__(self):
        for name in ("seq", "frame", "command", "current", "autocontinue", "x", "y",
                     "mission_type"):
            v = getattr(self, name)
            if isinstance(v, bool) or not isinstance(v, int):
                if isinstance(v, float) and v.is_integer():
                    object.__setattr__(self, name, int(v))
                else:
                    raise TypeError(f"MissionItem.{name} must be an integer, got {v!r}")
        if not (_INT32_MIN <= self.x <= _INT32_MAX and _INT32_MIN <= self.y <= _INT32_MAX):
            raise ValueError(f"MissionItem x/y outside int32: {self.x}, {self.y}")
        for name in ("param1", "param2", "param3", "param4", "z"):
            object.__setattr__(self, name, _f32(getattr(self, name)))

    # equality with NaN == NaN (a NaN param means "unset" and must survive round trips)
    def _key(self):
        return (self.seq, self.frame, self.command, self.current, self.autocontinue,
                self.x, self.y, self.mission_type)

    def __eq__(self, other):
        if not isinstance(other, MissionItem):
            return NotImplemented
        return self._key() == other._key() and all(
            _nan_eq(a, b) for a, b in zip(self.params4 + (self.z,), other.params4 + (other.z,)))

    def __hash__(self):
        return hash(self._key())

    # --- helpers
    @property
    def name(self) -> str:
        return COMMAND_NAMES.get(self.command, f"CMD_{self.command}")

    @property
    def params4(self) -> tuple[float, float, float, float]:
        return (self.param1, self.param2, self.param3, self.param4)

    @property
    def is_nav(self) -> bool:
        return self.command in NAV_COMMANDS

    @property
    def is_global(self) -> bool:
        return self.frame in GLOBAL_FRAMES

    @property
    def has_position(self) -> bool:
        """False for DO_ items and for global NAV items without lat/lon (x = y = 0)."""
        if not self.is_nav:
            return False
        if self.is_global:
            return not (self.x == 0 and self.y == 0)
        return self.frame == MAV_FRAME_LOCAL_NED

    @property
    def lat_deg(self) -> float:
        return self.x * 1e-7

    @property
    def lon_deg(self) -> float:
        return self.y * 1e-7

    @property
    def x_value(self) -> float:
        """param5 as a float: latitude in degrees or local north in metres."""
        return self.x / 1e7 if self.frame in GLOBAL_FRAMES else self.x / 1e4

    @property
    def y_value(self) -> float:
        return self.y / 1e7 if self.frame in GLOBAL_FRAMES else self.y / 1e4

    def params7(self) -> tuple[float, ...]:
        """(param1..param4, x, y, z) as in a .plan file / COMMAND_LONG (NaN for "no position")."""
        if self.is_nav and self.is_global and self.x == 0 and self.y == 0:
            xv, yv = _NAN, _NAN
        else:
            xv, yv = self.x_value, self.y_value
        return self.params4 + (xv, yv, self.z)

    @classmethod
    def from_params7(cls, seq: int, frame: int, command: int, params: Sequence[float], *,
                     current: int = 0, autocontinue: int = 1,
                     mission_type: int = MAV_MISSION_TYPE_MISSION) -> "MissionItem":
        """Build from the 7-param float form (lat/lon in degrees, NaN lat/lon -> 0)."""
        p = [float(v) for v in params]
        if len(p) != 7:
            raise ValueError(f"expected 7 params, got {len(p)}")
        scale = 1e7 if frame in GLOBAL_FRAMES else 1e4
        xi = 0 if math.isnan(p[4]) else int(round(p[4] * scale))
        yi = 0 if math.isnan(p[5]) else int(round(p[5] * scale))
        return cls(seq=seq, frame=frame, command=command, current=current,
                   autocontinue=autocontinue, param1=p[0], param2=p[1], param3=p[2],
                   param4=p[3], x=xi, y=yi, z=p[6], mission_type=mission_type)

    def with_seq(self, seq: int) -> "MissionItem":
        return replace(self, seq=seq)

    def to_mavlink_fields(self) -> dict[str, Any]:
        """Keyword arguments for ``mav.mission_item_int_send(target_system, target_component,
        **fields)`` (or MAVLink_mission_item_int_message)."""
        return dict(seq=self.seq, frame=self.frame, command=self.command, current=self.current,
                    autocontinue=self.autocontinue, param1=self.param1, param2=self.param2,
                    param3=self.param3, param4=self.param4, x=self.x, y=self.y, z=self.z,
                    mission_type=self.mission_type)

    @classmethod
    def from_mavlink(cls, msg: Any) -> "MissionItem":
        """From a received MISSION_ITEM_INT message (any object with its field attributes)."""
        return cls(seq=int(msg.seq), frame=int(msg.frame), command=int(msg.command),
                   current=int(msg.current), autocontinue=int(msg.autocontinue),
                   param1=msg.param1, param2=msg.param2, param3=msg.param3, param4=msg.param4,
                   x=int(msg.x), y=int(msg.y), z=msg.z,
                   mission_type=int(getattr(msg, "mission_type", MAV_MISSION_TYPE_MISSION)))

    def describe(self) -> str:
        p = ", ".join(_num_text(v) for v in self.params4)
        return (f"#{self.seq} {self.name} frame={FRAME_NAMES.get(self.frame, self.frame)} "
                f"params=[{p}] x={self.x} y={self.y} z={_num_text(self.z)}")


@dataclass(frozen=True)
class Home:
    """Planned home = take-off point = I-frame origin. alt_m is absolute (geodetic height);
    lat/lon are kept on the degE7 grid and alt on millimetres like HOME_POSITION."""

    lat_deg: float = SITE_LATITUDE_DEG
    lon_deg: float = SITE_LONGITUDE_DEG
    alt_m: float = SITE_HEIGHT_M

    def __post_init__(self):
        for name in ("lat_deg", "lon_deg", "alt_m"):
            v = float(getattr(self, name))
            if not math.isfinite(v):
                raise ValueError(f"home {name} must be a finite number, got {v!r}")
        if not (-90.0 <= self.lat_deg <= 90.0 and -180.0 <= self.lon_deg <= 180.0):
            raise ValueError(f"home lat/lon out of range: {self.lat_deg}, {self.lon_deg}")
        object.__setattr__(self, "lat_deg", _deg_to_e7(self.lat_deg) / 1e7)
        object.__setattr__(self, "lon_deg", _deg_to_e7(self.lon_deg) / 1e7)
        object.__setattr__(self, "alt_m", round(float(self.alt_m) * 1000.0) / 1000.0)


@dataclass(frozen=True)
class ValidationLimits:
    """What the vehicle can fly; a mission outside is rejected on load."""

    min_rel_alt_m: float = 0.0        # lowest NAV altitude above home
    max_rel_alt_m: float = 100.0      # highest NAV altitude above home
    max_radius_m: float = 500.0       # horizontal distance of any point from home
    max_speed_m_s: float = 10.0       # DO_CHANGE_SPEED upper bound


DEFAULT_LIMITS = ValidationLimits()


def _empty_fence() -> dict:
    return {"circles": [], "polygons": [], "version": PLAN_FENCE_VERSION}


def _empty_rally() -> dict:
    return {"points": [], "version": PLAN_RALLY_VERSION}


@dataclass(frozen=True)
class Mission:
    """A validated mission: home and items (seq 0..n-1), plus the .plan extras kept verbatim.

    home_row: items[0] is a home row uploaded with the mission (ArduPilot's convention, see the
    module text): not flown; `flown_items` are items[1:], still numbered by their seq."""

    items: tuple[MissionItem, ...]
    home: Home = field(default_factory=Home)
    cruise_speed: float = 3.0
    hover_speed: float = 3.0
    firmware_type: int = MAV_AUTOPILOT_PX4
    vehicle_type: int = MAV_TYPE_HEXAROTOR
    ground_station: str = "vamex-gcs"
    geofence: dict = field(default_factory=_empty_fence, compare=True)
    rally_points: dict = field(default_factory=_empty_rally, compare=True)
    home_row: bool = False

    def __post_init__(self):
        object.__setattr__(self, "items", tuple(self.items))

    @property
    def first_seq(self) -> int:
        """seq of the first item flown: 1 after a home row, else 0."""
        return 1 if self.home_row else 0

    @property
    def flown_items(self) -> tuple[MissionItem, ...]:
        return self.items[self.first_seq:]


# ---------------------------------------------------------------------------------------------
# Validation

_REQUIRED = {  # params (1-based, 5..7 = x, y, z) that must be numbers, with their meaning
    MAV_CMD_NAV_WAYPOINT: {1: "hold time", 7: "altitude"},
    MAV_CMD_NAV_LOITER_UNLIM: {7: "altitude"},
    MAV_CMD_NAV_LOITER_TIME: {1: "loiter time", 7: "altitude"},
    MAV_CMD_NAV_LAND: {},
    MAV_CMD_NAV_TAKEOFF: {7: "altitude"},
    MAV_CMD_DO_CHANGE_SPEED: {1: "speed type", 2: "speed"},
}


def relative_altitude(item: MissionItem, home: Home) -> float:
    """Height of a NAV item above home in metres."""
    if item.frame in RELATIVE_ALT_FRAMES:
        return item.z
    if item.frame in ABSOLUTE_ALT_FRAMES:
        return item.z - home.alt_m
    if item.frame == MAV_FRAME_LOCAL_NED:
        return -item.z
    return _NAN


def horizontal_ned(item: MissionItem, home: Home) -> tuple[float, float] | None:
    """(north, east) metres from home, or None when the item has no position."""
    if not item.has_position:
        return None
    if item.frame == MAV_FRAME_LOCAL_NED:
        return item.x / 1e4, item.y / 1e4
    n, e, _ = geodetic_to_ned(item.lat_deg, item.lon_deg, home.alt_m, home)
    return n, e


def check_item(item: MissionItem, home: Home, limits: ValidationLimits = DEFAULT_LIMITS) -> None:
    """Raise ValueError(fault) if the item is not flyable; the caller adds file and index."""
    if item.command not in COMMAND_NAMES:
        known = ", ".join(f"{c} {n}" for c, n in sorted(COMMAND_NAMES.items()))
        raise ValueError(f"unknown or unsupported command {item.command} (supported: {known})")
    if item.frame not in FRAME_NAMES:
        raise ValueError(f"unsupported frame {item.frame} (supported: "
                         + ", ".join(f"{f} {n}" for f, n in sorted(FRAME_NAMES.items())) + ")")
    if item.is_nav and item.frame == MAV_FRAME_MISSION:
        raise ValueError(f"{item.name} needs a position frame, not MAV_FRAME_MISSION (2)")
    if item.mission_type != MAV_MISSION_TYPE_MISSION:
        raise ValueError(f"mission_type {item.mission_type} is not a mission (0)")
    if item.autocontinue not in (0, 1) or item.current not in (0, 1):
        raise ValueError("current and autocontinue must be 0 or 1")
    values = item.params7()
    for idx, meaning in _REQUIRED[item.command].items():
        v = values[idx - 1]
        if math.isnan(v):
            raise ValueError(f"param {idx} ({meaning}) is NaN/null but {item.name} requires a "
                             f"number")
    for idx, v in enumerate(values, start=1):
        if math.isinf(v):
            raise ValueError(f"param {idx} is infinite")
    c = item.command
    if c in (MAV_CMD_NAV_WAYPOINT, MAV_CMD_NAV_LOITER_TIME) and item.param1 < 0:
        raise ValueError(f"param 1 ({_REQUIRED[c][1]}) is {item.param1:g} s, must be >= 0")
    if c == MAV_CMD_DO_CHANGE_SPEED:
        if item.param1 not in (0.0, 1.0, 2.0, 3.0):
            raise ValueError(f"param 1 (speed type) is {item.param1:g}, expected 0, 1 (ground),"
                             f" 2 (climb) or 3 (descent)")
        sp = item.param2
        if sp != -1.0 and not (0.0 < sp <= limits.max_speed_m_s):
            raise ValueError(f"param 2 (speed) is {sp:g} m/s, outside 0..{limits.max_speed_m_s:g}"
                             f" m/s (-1 = no change)")
    if item.is_nav and c != MAV_CMD_NAV_LAND:
        h = relative_altitude(item, home)
        if not (limits.min_rel_alt_m <= h <= limits.max_rel_alt_m):
            raise ValueError(f"altitude {h:g} m above home is outside the vehicle's range "
                             f"{limits.min_rel_alt_m:g}..{limits.max_rel_alt_m:g} m")
        if c == MAV_CMD_NAV_TAKEOFF and h <= 0.0:
            raise ValueError(f"take-off altitude {h:g} m above home must be positive")
    if item.is_nav and item.is_global and item.has_position:
        if not (-90e7 <= item.x <= 90e7 and -180e7 <= item.y <= 180e7):
            raise ValueError(f"latitude/longitude out of range: {item.lat_deg}, {item.lon_deg}")
    ne = horizontal_ned(item, home)
    if ne is not None:
        dist = math.hypot(*ne)
        if dist > limits.max_radius_m:
            raise ValueError(f"point is {dist:.1f} m from home, beyond the "
                             f"{limits.max_radius_m:g} m limit")


def is_home_row(item: MissionItem) -> bool:
    """Item 0 as QGC, Mission Planner and MAVProxy write home into a WPL file (and MAVProxy's
    `wp load` uploads it): NAV_WAYPOINT in an absolute-altitude frame (GLOBAL, GLOBAL_INT) with
    params 1..4 zero. A PX4-style first waypoint in AMSL with no hold, radius, pass or yaw would
    look the same; the vehicle says in a STATUSTEXT when it takes item 0 as home."""
    return (item.seq == 0 and item.command == MAV_CMD_NAV_WAYPOINT
            and item.frame in ABSOLUTE_ALT_FRAMES and item.params4 == (0.0, 0.0, 0.0, 0.0))


def check_home_row(item: MissionItem) -> None:
    """Raise ValueError(fault) if a home row is not a usable position (it is not flown, so the
    altitude and radius limits of waypoints do not apply; its altitude only has to be a number)."""
    if item.mission_type != MAV_MISSION_TYPE_MISSION:
        raise ValueError(f"mission_type {item.mission_type} is not a mission (0)")
    if item.autocontinue not in (0, 1) or item.current not in (0, 1):
        raise ValueError("current and autocontinue must be 0 or 1")
    if not math.isfinite(item.z):
        raise ValueError("param 7 (home altitude) is not a finite number")
    if not (-90e7 <= item.x <= 90e7 and -180e7 <= item.y <= 180e7):
        raise ValueError(f"home latitude/longitude out of range: {item.lat_deg}, {item.lon_deg}")


def validate_mission(mission: Mission, limits: ValidationLimits = DEFAULT_LIMITS,
                     source: str = "<mission>", lines: Sequence[int] | None = None) -> Mission:
    """Check every item; raise MissionFileError naming source, item (and line) and fault."""
    if not mission.flown_items:
        raise MissionFileError(source, "mission is empty (no items)" if not mission.items
                               else "mission has only a home row (no items to fly)")
    for i, item in enumerate(mission.items):
        line = lines[i] if lines is not None else None
        if item.seq != i:
            raise MissionFileError(source, f"seq {item.seq} out of order (expected {i})",
                                   item=i, line=line)
        try:
            if i == 0 and mission.home_row:
                check_home_row(item)
                continue
            check_item(item, mission.home, limits)
        except ValueError as e:
            raise MissionFileError(source, str(e), item=i, line=line) from None
    return mission


# ---------------------------------------------------------------------------------------------
# QGroundControl .plan

def _expect_version(obj: dict, key: str, want: int, what: str, source: str) -> None:
    if key not in obj:
        raise MissionFileError(source, f"{what}: missing '{key}'")
    if obj[key] != want or isinstance(obj[key], bool):
        raise MissionFileError(source, f"{what}: unsupported {key} {obj[key]!r} (expected {want})")


def _as_number(v: Any, what: str) -> float:
    if v is None:
        return _NAN
    if isinstance(v, bool) or not isinstance(v, (int, float)):
        raise ValueError(f"{what} is {v!r}, not a number")
    return float(v)


def _as_int(v: Any, what: str) -> int:
    if isinstance(v, bool) or not isinstance(v, (int, float)) or not float(v).is_integer():
        raise ValueError(f"{what} is {v!r}, not an integer")
    return int(v)


def parse_plan(text: str, source: str = "<plan>",
               limits: ValidationLimits = DEFAULT_LIMITS) -> Mission:
    """Parse and validate the JSON text of a QGC .plan file."""
    try:
        doc = json.loads(text)
    except json.JSONDecodeError as e:
        raise MissionFileError(source, f"not JSON: {e.msg} at line {e.lineno} column {e.colno}",
                               line=e.lineno) from None
    if not isinstance(doc, dict):
        raise MissionFileError(source, "not a QGC plan: top level is not a JSON object")
    if doc.get("fileType") != PLAN_FILE_TYPE:
        raise MissionFileError(source, f"wrong fileType {doc.get('fileType')!r} "
                                       f"(expected {PLAN_FILE_TYPE!r})")
    _expect_version(doc, "version", PLAN_VERSION, "plan", source)
    mis = doc.get("mission")
    if not isinstance(mis, dict):
        raise MissionFileError(source, "missing 'mission' object")
    _expect_version(mis, "version", PLAN_MISSION_VERSION, "mission", source)
    home_raw = mis.get("plannedHomePosition")
    try:
        if not isinstance(home_raw, list) or len(home_raw) != 3:
            raise ValueError(f"plannedHomePosition must be [lat, lon, alt], got {home_raw!r}")
        home = Home(*(_as_number(v, "plannedHomePosition value") for v in home_raw))
    except (ValueError, TypeError) as e:
        raise MissionFileError(source, str(e)) from None
    try:
        firmware = _as_int(mis.get("firmwareType", MAV_AUTOPILOT_PX4), "firmwareType")
        vehicle = _as_int(mis.get("vehicleType", MAV_TYPE_HEXAROTOR), "vehicleType")
        cruise = _as_number(mis.get("cruiseSpeed", 3.0), "cruiseSpeed")
        hover = _as_number(mis.get("hoverSpeed", 3.0), "hoverSpeed")
    except ValueError as e:
        raise MissionFileError(source, str(e)) from None
    raw_items = mis.get("items")
    if not isinstance(raw_items, list):
        raise MissionFileError(source, "mission 'items' is missing or not a list")
    if not raw_items:
        raise MissionFileError(source, "mission is empty (no items)")
    items = []
    for i, raw in enumerate(raw_items):
        try:
            if not isinstance(raw, dict):
                raise ValueError("is not a JSON object")
            typ = raw.get("type")
            if typ != "SimpleItem":
                raise ValueError(f"unsupported item type {typ!r} (only 'SimpleItem')")
            if "command" not in raw:
                raise ValueError("has no 'command'")
            command = _as_int(raw["command"], "command")
            if command not in COMMAND_NAMES:
                known = ", ".join(f"{c} {n}" for c, n in sorted(COMMAND_NAMES.items()))
                raise ValueError(f"unknown or unsupported command {command} (supported: {known})")
            frame = _as_int(raw.get("frame", MAV_FRAME_GLOBAL_RELATIVE_ALT), "frame")
            params = raw.get("params")
            if not isinstance(params, list):
                raise ValueError("'params' is missing or not a list")
            if len(params) != 7:
                raise ValueError(f"has {len(params)} params, expected 7")
            p = [_as_number(v, f"param {k + 1}") for k, v in enumerate(params)]
            auto = raw.get("autoContinue", True)
            if not isinstance(auto, bool):
                raise ValueError(f"autoContinue is {auto!r}, not true/false")
            items.append(MissionItem.from_params7(i, frame, command, p, autocontinue=int(auto)))
        except (ValueError, TypeError) as e:
            raise MissionFileError(source, str(e), item=i) from None
    fence = doc.get("geoFence", _empty_fence())
    rally = doc.get("rallyPoints", _empty_rally())
    for obj, key, want, what in ((fence, "version", PLAN_FENCE_VERSION, "geoFence"),
                                 (rally, "version", PLAN_RALLY_VERSION, "rallyPoints")):
        if not isinstance(obj, dict):
            raise MissionFileError(source, f"{what} is not a JSON object")
        _expect_version(obj, key, want, what, source)
    if not isinstance(fence.get("circles", []), list) or not isinstance(fence.get("polygons", []),
                                                                          list):
        raise MissionFileError(source, "geoFence circles/polygons must be lists")
    if not isinstance(rally.get("points", []), list):
        raise MissionFileError(source, "rallyPoints points must be a list")
    mission = Mission(items=tuple(items), home=home, cruise_speed=cruise, hover_speed=hover,
                      firmware_type=firmware, vehicle_type=vehicle,
                      ground_station=str(doc.get("groundStation", "vamex-gcs")),
                      geofence=json.loads(json.dumps(fence)),
                      rally_points=json.loads(json.dumps(rally)))
    return validate_mission(mission, limits, source)


def _plan_item(item: MissionItem) -> dict:
    d = {
        "autoContinue": bool(item.autocontinue),
        "command": item.command,
        "doJumpId": item.seq + 1,
        "frame": item.frame,
        "params": [_json_num(_f32_short(v)) for v in item.params4]
        + [_json_num(v) for v in item.params7()[4:6]] + [_json_num(_f32_short(item.z))],
        "type": "SimpleItem",
    }
    if item.is_nav and item.frame in RELATIVE_ALT_FRAMES | ABSOLUTE_ALT_FRAMES:
        d["AMSLAltAboveTerrain"] = None
        d["Altitude"] = _json_num(_f32_short(item.z))
        d["AltitudeMode"] = 1 if item.frame in RELATIVE_ALT_FRAMES else 2
    return d


def _renumbered(mission: Mission) -> tuple[MissionItem, ...]:
    """The flown items from seq 0: files carry home in their own place (plannedHomePosition,
    WPL line 0), never a home row among the items."""
    return tuple(it.with_seq(i) for i, it in enumerate(mission.flown_items))


def plan_text(mission: Mission) -> str:
    """The .plan JSON text of a mission (QGC's layout: sorted keys, 4-space indent)."""
    h = mission.home
    doc = {
        "fileType": PLAN_FILE_TYPE,
        "geoFence": mission.geofence,
        "groundStation": mission.ground_station,
        "mission": {
            "cruiseSpeed": _json_num(mission.cruise_speed),
            "firmwareType": mission.firmware_type,
            "hoverSpeed": _json_num(mission.hover_speed),
            "items": [_plan_item(it) for it in _renumbered(mission)],
            "plannedHomePosition": [_json_num(h.lat_deg), _json_num(h.lon_deg),
                                    _json_num(h.alt_m)],
            "vehicleType": mission.vehicle_type,
            "version": PLAN_MISSION_VERSION,
        },
        "rallyPoints": mission.rally_points,
        "version": PLAN_VERSION,
    }
    return json.dumps(doc, indent=4, sort_keys=True) + "\n"


# ---------------------------------------------------------------------------------------------
# QGC WPL 110

def _wpl_coord(v: float, frame: int, is_xy: bool) -> str:
    if not is_xy:
        return _num_text(v)
    if frame in GLOBAL_FRAMES:
        return f"{v:.7f}"
    return f"{v:.4f}"


def wpl_text(mission: Mission) -> str:
    """The 'QGC WPL 110' text: line 0 home (frame 0, absolute altitude), then the items."""
    h = mission.home
    lines = [WPL_HEADER,
             "\t".join(["0", "1", str(MAV_FRAME_GLOBAL), str(MAV_CMD_NAV_WAYPOINT),
                        "0", "0", "0", "0", f"{h.lat_deg:.7f}", f"{h.lon_deg:.7f}",
                        f"{h.alt_m:.3f}", "1"])]
    for it in _renumbered(mission):
        xv = it.x / 1e7 if it.frame in GLOBAL_FRAMES else it.x / 1e4
        yv = it.y / 1e7 if it.frame in GLOBAL_FRAMES else it.y / 1e4
        fields = [str(it.seq + 1), str(it.current), str(it.frame), str(it.command)]
        fields += [_num_text(v) for v in it.params4]
        fields += [_wpl_coord(xv, it.frame, True), _wpl_coord(yv, it.frame, True),
                   _num_text(it.z), str(it.autocontinue)]
        lines.append("\t".join(fields))
    return "\n".join(lines) + "\n"


def parse_wpl(text: str, source: str = "<wpl>",
              limits: ValidationLimits = DEFAULT_LIMITS) -> Mission:
    """Parse and validate 'QGC WPL 110' text (tabs or blanks between fields; '#' comments)."""
    rows = text.splitlines()
    if not rows or rows[0].strip() != WPL_HEADER:
        first = rows[0].strip() if rows else ""
        raise MissionFileError(source, f"not a {WPL_HEADER} file: first line is {first[:40]!r}",
                               line=1)
    home = None
    items: list[MissionItem] = []
    lines: list[int] = []
    for lineno, row in enumerate(rows[1:], start=2):
        row = row.strip()
        if not row or row.startswith("#"):
            continue
        f = row.split()
        index = len(items)
        where = dict(line=lineno) if home is None else dict(item=index, line=lineno)
        if len(f) != 12:
            raise MissionFileError(source, f"has {len(f)} fields, expected 12 (seq current frame "
                                           f"command p1 p2 p3 p4 x y z autocontinue)", **where)
        try:
            seq, current, frame, command = (int(v) for v in f[0:4])
            autocontinue = int(f[11])
        except ValueError:
            raise MissionFileError(source, "seq, current, frame, command and autocontinue must be"
                                           " integers", **where) from None
        try:
            p = [float(v) for v in f[4:11]]
        except ValueError as e:
            raise MissionFileError(source, f"not a number: {e}", **where) from None
        if home is None:
            if seq != 0:
                raise MissionFileError(source, f"line 0 (home) must have seq 0, not {seq}",
                                       line=lineno)
            try:
                home = Home(p[4], p[5], p[6])   # home altitude is absolute (geodetic height)
            except ValueError as e:
                raise MissionFileError(source, f"home: {e}", line=lineno) from None
            continue
        if seq != index + 1:
            raise MissionFileError(source, f"seq {seq} out of order (expected {index + 1})",
                                   **where)
        if command not in COMMAND_NAMES:
            known = ", ".join(f"{c} {n}" for c, n in sorted(COMMAND_NAMES.items()))
            raise MissionFileError(source, f"unknown or unsupported command {command} "
                                           f"(supported: {known})", **where)
        try:
            items.append(MissionItem.from_params7(index, frame, command, p, current=current,
                                                  autocontinue=autocontinue))
        except (ValueError, TypeError) as e:
            raise MissionFileError(source, str(e), **where) from None
        lines.append(lineno)
    if home is None:
        raise MissionFileError(source, "no home line (line 0) and no items")
    mission = Mission(items=tuple(items), home=home)
    return validate_mission(mission, limits, source, lines)


# ---------------------------------------------------------------------------------------------
# Files

def load_mission(path: str | Path, limits: ValidationLimits = DEFAULT_LIMITS) -> Mission:
    """Read a .plan or a QGC WPL 110 file (recognised by content) into a validated Mission."""
    path = Path(path)
    try:
        text = path.read_text(encoding="utf-8")
    except OSError as e:
        raise MissionFileError(str(path), f"cannot read: {e.strerror or e}") from None
    except UnicodeDecodeError:
        raise MissionFileError(str(path), "not a text file (not UTF-8)") from None
    if text.lstrip().startswith("QGC WPL"):
        return parse_wpl(text, str(path), limits)
    return parse_plan(text, str(path), limits)


def load_plan(path: str | Path, limits: ValidationLimits = DEFAULT_LIMITS) -> Mission:
    path = Path(path)
    try:
        text = path.read_text(encoding="utf-8")
    except (OSError, UnicodeDecodeError) as e:
        raise MissionFileError(str(path), f"cannot read: {e}") from None
    return parse_plan(text, str(path), limits)


def load_wpl(path: str | Path, limits: ValidationLimits = DEFAULT_LIMITS) -> Mission:
    path = Path(path)
    try:
        text = path.read_text(encoding="utf-8")
    except (OSError, UnicodeDecodeError) as e:
        raise MissionFileError(str(path), f"cannot read: {e}") from None
    return parse_wpl(text, str(path), limits)


def save_plan(mission: Mission, path: str | Path) -> None:
    Path(path).write_text(plan_text(mission), encoding="utf-8")


def save_wpl(mission: Mission, path: str | Path) -> None:
    Path(path).write_text(wpl_text(mission), encoding="utf-8")


def save_mission(mission: Mission, path: str | Path) -> None:
    """Write by suffix: .plan -> QGC plan JSON, anything else (.waypoints, .txt) -> WPL 110."""
    if Path(path).suffix.lower() == ".plan":
        save_plan(mission, path)
    else:
        save_wpl(mission, path)


def mission_from_items(items: Iterable[MissionItem], home: Home | None = None,
                       limits: ValidationLimits = DEFAULT_LIMITS, source: str = "<items>",
                       **extra) -> Mission:
    """Validated Mission from items (e.g. downloaded over MAVLink); seq is renumbered 0..n-1.
    An item 0 that `is_home_row` makes it a Mission with home_row=True (ArduPilot's item 0)."""
    its = tuple(it.with_seq(i) for i, it in enumerate(items))
    extra.setdefault("home_row", bool(its) and is_home_row(its[0]))
    return validate_mission(Mission(items=its, home=home or Home(), **extra), limits, source)


# ---------------------------------------------------------------------------------------------
# Local NED form for the trajectory generator

@dataclass(frozen=True)
class LocalItem:
    """A mission item in the I-frame (NED metres from home, z = 0 the ground at home).

    position: target (north, east, down); NaN components mean "keep the current one"
    (take-off uses only the down component). hold_s: waypoint hold / loiter time (inf for
    LOITER_UNLIM). speed_type/speed: DO_CHANGE_SPEED (speed -1 = no change).
    """

    seq: int
    command: int
    position: tuple[float, float, float] = (_NAN, _NAN, _NAN)
    hold_s: float = 0.0
    speed_type: int = -1
    speed: float = -1.0
    autocontinue: bool = True

    @property
    def name(self) -> str:
        return COMMAND_NAMES.get(self.command, f"CMD_{self.command}")


def to_local(mission: Mission) -> tuple[LocalItem, ...]:
    """The mission's flown items (not a home row) in local NED relative to its home point (the
    take-off point); seq stays the item's own."""
    out = []
    home = mission.home
    for it in mission.flown_items:
        c = it.command
        if c == MAV_CMD_DO_CHANGE_SPEED:
            out.append(LocalItem(it.seq, c, speed_type=int(it.param1), speed=float(it.param2),
                                 autocontinue=bool(it.autocontinue)))
            continue
        ne = horizontal_ned(it, home)
        n, e = ne if ne is not None else (_NAN, _NAN)
        d = -relative_altitude(it, home)
        if c == MAV_CMD_NAV_LAND:
            d = _NAN                       # land descends to the ground, whatever z says
        if c == MAV_CMD_NAV_TAKEOFF:
            n, e = _NAN, _NAN              # take-off climbs vertically (ArduPilot semantics)
        hold = 0.0
        if c in (MAV_CMD_NAV_WAYPOINT, MAV_CMD_NAV_LOITER_TIME):
            hold = float(it.param1)
        elif c == MAV_CMD_NAV_LOITER_UNLIM:
            hold = math.inf
        out.append(LocalItem(it.seq, c, (float(n), float(e), float(d)), hold_s=hold,
                             autocontinue=bool(it.autocontinue)))
    return tuple(out)


def local_to_item(seq: int, command: int, ned: Sequence[float], home: Home, *,
                  params4: Sequence[float] = (0.0, 0.0, 0.0, 0.0),
                  frame: int = MAV_FRAME_GLOBAL_RELATIVE_ALT) -> MissionItem:
    """A global-relative NAV item at the NED point `ned` from home (for building missions)."""
    lat, lon, alt = ned_to_geodetic(ned[0], ned[1], ned[2], home)
    return MissionItem(seq=seq, frame=frame, command=command, param1=params4[0],
                       param2=params4[1], param3=params4[2], param4=params4[3],
                       x=_deg_to_e7(lat), y=_deg_to_e7(lon), z=alt - home.alt_m)


# ---------------------------------------------------------------------------------------------

def _main(argv: Sequence[str]) -> int:
    if not argv or argv[0] in ("-h", "--help"):
        print("usage: python -m protocol.missions FILE [OUT]   check FILE (print items in local "
              "NED) or convert it to OUT (.plan or .waypoints)")
        return 0 if argv else 2
    try:
        mission = load_mission(argv[0])
    except MissionFileError as e:
        print(f"error: {e}", file=sys.stderr)
        return 1
    if len(argv) > 1:
        save_mission(mission, argv[1])
        print(f"wrote {argv[1]} ({len(mission.items)} items)")
        return 0
    h = mission.home
    print(f"{argv[0]}: {len(mission.items)} items, home {h.lat_deg:.7f} {h.lon_deg:.7f} "
          f"{h.alt_m:.3f} m")
    for it, loc in zip(mission.flown_items, to_local(mission)):
        pos = " ".join("   -   " if math.isnan(v) else f"{round(v, 2) + 0.0:7.2f}"
                       for v in loc.position)
        extra = f" hold {loc.hold_s:g} s" if loc.hold_s else ""
        if it.command == MAV_CMD_DO_CHANGE_SPEED:
            pos, extra = " " * 23, f" speed type {loc.speed_type} -> {loc.speed:g} m/s"
        print(f"  {it.seq:3d} {it.name:17s} NED {pos}{extra}")
    return 0


if __name__ == "__main__":
    raise SystemExit(_main(sys.argv[1:]))
