"""vehicles/autopilot.toml -> (AutopilotConfig, TrajectoryLimits), frozen and validated.

The flight software's settings that are not controller gains: take-off altitude, idle command,
auto-disarm delays, land detector, HIL timeout, ground-station loss failsafe ([autopilot]), and
the limits of the pilot command ([trajectory], flightsw.control.trajectory.TrajectoryLimits). Every error
names the file and the key.
"""
from __future__ import annotations

import math
from dataclasses import dataclass, fields, replace
from pathlib import Path

from protocol.tomlfile import read_toml

from .failsafe import ACTIONS
from .control.trajectory import TrajectoryLimits

DEFAULT_AUTOPILOT = Path(__file__).resolve().parent.parent / "vehicles" / "autopilot.toml"


class AutopilotConfigError(ValueError):
    """A flight-software settings file is missing a key or has a bad value."""


# name -> (lower bound, upper bound, lower bound inclusive)
_RANGES = {
    "takeoff_altitude_m": (0.0, 100.0, False),
    "idle_command": (0.0, 0.3, True),
    "disarm_after_landing_s": (0.0, 600.0, True),
    "disarm_preflight_s": (0.0, 600.0, True),
    "land_detect_height_m": (0.0, 5.0, False),
    "land_detect_speed_m_s": (0.0, 5.0, False),
    "land_detect_time_s": (0.0, 60.0, True),
    "hil_timeout_s": (0.0, 60.0, False),
    "time_jump_s": (0.0, 3600.0, False),
    "gcs_loss_timeout_s": (1.0, 300.0, False),     # above the 1 s period of GCS heartbeats
    "offboard_loss_timeout_s": (0.0, 60.0, False),
    "yaw_p_1_s": (0.0, 10.0, False),
    "yaw_rate_max_deg_s": (0.0, 180.0, False),
}
NAVIGATION = ("truth", "estimator")       # what the controller flies on (issue 11, docs/navigation.md)
NAV_FAULT_ACTIONS = ("hold", "land")      # what an estimator fault does in flight
OFFBOARD_LOSS_ACTIONS = ("hold", "land", "rtl")   # what a lost offboard stream does (PX4 COM_OBL_RC_ACT)
_CHOICES = {"gcs_loss_action": ACTIONS, "navigation": NAVIGATION, "nav_fault_action": NAV_FAULT_ACTIONS,
            "offboard_loss_action": OFFBOARD_LOSS_ACTIONS}


@dataclass(frozen=True)
class AutopilotConfig:
    takeoff_altitude_m: float = 3.0
    idle_command: float = 0.05
    disarm_after_landing_s: float = 2.0
    disarm_preflight_s: float = 10.0
    land_detect_height_m: float = 0.15
    land_detect_speed_m_s: float = 0.3
    land_detect_time_s: float = 1.0
    hil_timeout_s: float = 0.5
    time_jump_s: float = 1.0
    gcs_loss_timeout_s: float = 5.0
    gcs_loss_action: str = "continue"
    navigation: str = "truth"
    nav_fault_action: str = "land"
    offboard_loss_timeout_s: float = 1.0
    offboard_loss_action: str = "hold"
    yaw_p_1_s: float = 0.4
    yaw_rate_max_deg_s: float = 15.0

    def __post_init__(self):
        for f in fields(self):
            v = getattr(self, f.name)
            if f.name in _CHOICES:
                if v not in _CHOICES[f.name]:
                    raise ValueError(f"{f.name}: must be one of {', '.join(_CHOICES[f.name])}, got {v!r}")
                continue
            if isinstance(v, bool) or not isinstance(v, (int, float)):
                raise ValueError(f"{f.name}: expected a number, got {v!r}")
            v = float(v)
            object.__setattr__(self, f.name, v)
            lo, hi, lo_incl = _RANGES[f.name]
            ok = (v >= lo if lo_incl else v > lo) and v <= hi and math.isfinite(v)
            if not ok:
                lo_s = "[" if lo_incl else "("
                raise ValueError(f"{f.name}: must be in {lo_s}{lo:g}, {hi:g}], got {v!r}")


def parse_autopilot_config(data: dict, source: str = "<memory>") -> tuple[AutopilotConfig, TrajectoryLimits]:
    extra = sorted(set(data) - {"autopilot", "trajectory"})
    if extra:
        raise AutopilotConfigError(f"{source}: {extra[0]}: unknown table (allowed: autopilot, trajectory)")
    for name in ("autopilot", "trajectory"):
        if name not in data:
            raise AutopilotConfigError(f"{source}: {name}: missing table")
        if not isinstance(data[name], dict):
            raise AutopilotConfigError(f"{source}: {name}: expected a table")
    ap = data["autopilot"]
    known = {f.name for f in fields(AutopilotConfig)}
    for key in ap:
        if key not in known:
            raise AutopilotConfigError(f"{source}: autopilot.{key}: unknown key (allowed: {', '.join(sorted(known))})")
    for key in known:
        if key not in ap:
            raise AutopilotConfigError(f"{source}: autopilot.{key}: missing key")
    try:
        cfg = AutopilotConfig(**ap)
    except ValueError as e:
        raise AutopilotConfigError(f"{source}: autopilot.{e}") from None
    try:
        limits = TrajectoryLimits.from_table(data["trajectory"], f"{source}: trajectory")
    except (ValueError, TypeError) as e:
        raise AutopilotConfigError(str(e)) from None
    return cfg, limits


def load_autopilot_config(path: str | Path = DEFAULT_AUTOPILOT, *, navigation: str | None = None
                          ) -> tuple[AutopilotConfig, TrajectoryLimits]:
    """The file's settings; navigation, if given, overrides its [autopilot] navigation (as
    vamex-fsw --navigation does): the in-process truth loops and the unit tests fly on truth."""
    path = Path(path)
    cfg, limits = parse_autopilot_config(read_toml(path, AutopilotConfigError), str(path))
    if navigation is not None:
        try:
            cfg = replace(cfg, navigation=navigation)
        except ValueError as e:
            raise AutopilotConfigError(f"navigation: {e}") from None
    return cfg, limits
