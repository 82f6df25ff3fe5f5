"""MAVLink parameter protocol of the flight software (pure: messages in, messages out).

    pp = ParamProtocol(autopilot)
    replies = pp.handle(msg)          # PARAM_REQUEST_LIST / PARAM_REQUEST_READ / PARAM_SET
                                      # -> [(to, PARAM_VALUE)], to = REPLY or BROADCAST
    pp.events                         # (MAV_SEVERITY, text) for STATUSTEXT

The parameters are views of the settings the autopilot runs with: the controller
(vehicles/controller.toml via flightsw.control.controller_params), the trajectory limits and the
autopilot's own settings (vehicles/autopilot.toml). One float parameter per component (names of
at most 16 characters, PX4 style). Every parameter is MAV_PARAM_TYPE_REAL32, also the switches
and modes (0/1, -1/+1, 0/1/2, NAV_DLL_ACT's PX4 numbers 0/1/3): with MAV_AUTOPILOT_PX4 in the
heartbeat, QGroundControl and MAVSDK read INT32 parameters byte-wise, and REAL32 alone reads the
same in every tool.

PARAM_SET: the value must be finite, of type REAL32, inside the parameter's range, integral
where the parameter is a switch, and the whole parameter set must pass the loader's checks
(flightsw.control.controller_params.validate: gains > 0, Routh-Hurwitz K_v K_x > K_i, ...). Then the
controller parameters are repacked (taking effect at the next control step) and the new value is
echoed to every ground station; otherwise nothing changes, the OLD value is echoed to the sender
and a STATUSTEXT says why. Parameters marked ground-only (structure of the controller:
AUG_MODE, OPT_*, SAT_*, REF_*, and the trajectory's ground height) are refused while flying;
gains change in flight. An unknown id gets no PARAM_VALUE (there is no value), only the STATUSTEXT.
"""
from __future__ import annotations

import math
import struct
from dataclasses import dataclass, replace
from typing import Any

from protocol import mavlink_vamex as mav

from ..control.controller_params import ControllerParamsError, validate
from ..autopilot_config import NAVIGATION
from ..failsafe import NAV_DLL_ACT

REPLY = "reply"
BROADCAST = "broadcast"
REAL32 = mav.MAV_PARAM_TYPE_REAL32
SEV_WARNING = mav.MAV_SEVERITY_WARNING
SEV_INFO = mav.MAV_SEVERITY_INFO


def _f32(v: float) -> float:
    return struct.unpack("<f", struct.pack("<f", v))[0]


@dataclass(frozen=True)
class ParamDef:
    name: str
    target: str                 # "c" controller params, "a" autopilot config, "t" trajectory limits
    path: tuple[str, ...]       # attribute path in the target
    index: int | None           # component of a tuple field
    kind: str                   # "float" | "bool" | "sign" | "choice"
    lo: float = -math.inf
    hi: float = math.inf
    lo_open: bool = False       # True: value must be > lo
    hi_open: bool = False       # True: value must be < hi
    ground_only: bool = False
    choices: tuple[str, ...] = ()
    doc: str = ""


def _vec(prefix, target, path, axes, lo, hi, lo_open, doc, ground_only=False):
    return [ParamDef(f"{prefix}_{a}", target, path, i, "float", lo, hi, lo_open, False, ground_only, (), f"{doc} ({a.lower()})")
            for i, a in enumerate(axes)]


def _f(name, target, path, lo, hi, lo_open=False, hi_open=False, ground_only=False, doc=""):
    return ParamDef(name, target, path, None, "float", lo, hi, lo_open, hi_open, ground_only, (), doc)


PARAMS: tuple[ParamDef, ...] = tuple(
    _vec("MPC_KV", "c", ("position_loop", "K_v_1_s"), "XYZ", 0.0, 20.0, True, "K_v of eq. (61) [1/s]")
    + _vec("MPC_KX", "c", ("position_loop", "K_x_1_s2"), "XYZ", 0.0, 20.0, True, "K_x of eq. (61) [1/s^2]")
    + _vec("MPC_KI", "c", ("position_loop", "K_i_1_s3"), "XYZ", 0.0, 10.0, False, "K_i of eq. (61) [1/s^3]")
    + _vec("ATT_KT", "c", ("attitude_loop", "K_t_1_s"), "XYZ", 0.0, 50.0, True, "K_t of eq. (69) [1/s]")
    + _vec("ATT_KW", "c", ("attitude_loop", "K_omega_xy_1_s"), "XY", 0.0, 200.0, True, "K_omega,xy of eq. (81) [1/s]")
    + [_f("ATT_T_FLOOR", "c", ("attitude_loop", "thrust_floor_N"), 0.0, 5.0, True, doc="thrust floor of eq. (70) [N]"),
       _f("YAW_KW_Z", "c", ("yaw_loop", "k_omega_z_1_s"), 0.0, 100.0, True, doc="k_omega,z of eq. (94) [1/s]"),
       _f("YAW_TW_Z", "c", ("yaw_loop", "t_omega_z_s"), 0.0, 10.0, True, doc="t_omega,z of eq. (95) [s]"),
       _f("REF_POS_TC", "c", ("reference_models", "position_time_constant_s"), 0.0, 5.0, True, ground_only=True, doc="t_p of eq. (96) [s]"),
       _f("REF_POS_ZETA", "c", ("reference_models", "position_damping"), 0.0, 5.0, True, ground_only=True, doc="zeta of eq. (96)"),
       _f("REF_THR_TC", "c", ("reference_models", "thrust_time_constant_s"), 0.0, 5.0, True, ground_only=True, doc="t_T of eq. (102) [s]"),
       _f("REF_THR_ZETA", "c", ("reference_models", "thrust_damping"), 0.0, 5.0, True, ground_only=True, doc="zeta of eq. (102)"),
       _f("REF_DIR_W0", "c", ("reference_models", "direction_omega_0_rad_s"), 0.0, 20.0, True, ground_only=True, doc="omega_0,S of eq. (103) [rad/s]"),
       _f("REF_DIR_ZETA", "c", ("reference_models", "direction_damping"), 0.0, 5.0, True, ground_only=True, doc="zeta_S of eq. (103)"),
       _f("SAT_CMD_FRAC", "c", ("thrust_saturation", "command_fraction"), 0.0, 1.0, True, ground_only=True, doc="|t_c| limit / T_max"),
       _f("SAT_MIN_FRAC", "c", ("thrust_saturation", "min_thrust_fraction"), 0.0, 1.0, hi_open=True, ground_only=True, doc="minimum upward thrust / T_max"),
       _f("SAT_TILT_DEG", "c", ("thrust_saturation", "max_tilt_deg"), 0.0, 90.0, True, True, ground_only=True, doc="maximum tilt of t_c [deg]"),
       _f("SAT_INT_FRAC", "c", ("thrust_saturation", "integrator_fraction"), 0.0, 1.0, True, ground_only=True, doc="thrust-integrator clamp / T_max"),
       _f("SAT_XY_RES", "c", ("thrust_saturation", "horizontal_reserve_fraction"), 0.0, 1.0, hi_open=True, ground_only=True, doc="horizontal reserve / |t_c| limit"),
       ParamDef("SAT_HEDGE", "c", ("thrust_saturation", "hedge_reference"), None, "bool", 0, 1, ground_only=True, doc="hedge the vertical reference (0/1)"),
       ParamDef("AUG_MODE", "c", ("options", "augmentation"), None, "choice", 0, 2, ground_only=True,
                choices=("none", "tva", "pca"), doc="augmentation: 0 none, 1 TVA (120), 2 PCA (121)")]
    + _vec("AUG_TVA_K", "c", ("augmentation", "tva", "K_Bal_N_m"), "XY", 0.0, 10.0, False, "TVA K_Bal of eq. (120) [N/m]")
    + _vec("AUG_TVA_D", "c", ("augmentation", "tva", "D_Bal_N_s_m"), "XY", 0.0, 10.0, False, "TVA D_Bal of eq. (120) [N s/m]")
    + _vec("AUG_PCA_K", "c", ("augmentation", "pca", "K_Bal"), "XY", 0.0, 10.0, False, "PCA K_Bal of eq. (121) [-]")
    + _vec("AUG_PCA_D", "c", ("augmentation", "pca", "D_Bal_s"), "XY", 0.0, 10.0, False, "PCA D_Bal of eq. (121) [s]")
    + [_f("AUG_WO_W0", "c", ("augmentation", "pca", "washout_omega_0_rad_s"), 0.0, 10.0, True, ground_only=True, doc="PCA washout omega_0 [rad/s]"),
       _f("AUG_WO_ZETA", "c", ("augmentation", "pca", "washout_damping"), 0.0, 5.0, True, ground_only=True, doc="PCA washout damping"),
       _f("AUG_WO_K", "c", ("augmentation", "pca", "washout_gain"), 0.0, 10.0, True, ground_only=True, doc="PCA washout gain"),
       ParamDef("OPT_TVA_SIGN", "c", ("options", "tva_damping_sign"), None, "sign", -1, 1, ground_only=True, doc="sign of D_Bal in (120): -1/+1"),
       ParamDef("OPT_PCA_SIGN", "c", ("options", "pca_damping_sign"), None, "sign", -1, 1, ground_only=True, doc="sign of D_Bal in (121): -1/+1"),
       ParamDef("OPT_PCA_VEL", "c", ("options", "pca_damping_velocity"), None, "choice", 0, 1, ground_only=True,
                choices=("relative", "nominal_reference"), doc="PCA velocity: 0 v^Q-v^R, 1 v^Q-v_r,nom"),
       ParamDef("OPT_DIR_MODEL", "c", ("options", "direction_model"), None, "choice", 0, 1, ground_only=True,
                choices=("literal", "natural"), doc="eq. (103): 0 literal, 1 natural"),
       ParamDef("OPT_THR_SAT", "c", ("options", "thrust_saturation"), None, "bool", 0, 1, ground_only=True, doc="thrust-vector saturation (0/1)"),
       ParamDef("OPT_YAW_COMP", "c", ("options", "yaw_reaction_compensation"), None, "bool", 0, 1, ground_only=True, doc="yaw spin-up compensation (0/1)"),
       _f("TRJ_SPD_XY", "t", ("speed_horizontal_m_s",), 0.0, 10.0, True, doc="horizontal leg speed [m/s]"),
       _f("TRJ_SPD_UP", "t", ("speed_climb_m_s",), 0.0, 5.0, True, doc="climb speed [m/s]"),
       _f("TRJ_SPD_DN", "t", ("speed_descent_m_s",), 0.0, 5.0, True, doc="descent speed [m/s]"),
       _f("TRJ_ACC_XY", "t", ("accel_horizontal_m_s2",), 0.0, 5.0, True, doc="horizontal acceleration [m/s^2]"),
       _f("TRJ_ACC_Z", "t", ("accel_vertical_m_s2",), 0.0, 5.0, True, doc="vertical acceleration [m/s^2]"),
       _f("TRJ_GROUND_Z", "t", ("ground_z_m",), -5.0, 0.0, ground_only=True, doc="NED z where LAND ends [m]"),
       _f("MIS_TAKEOFF_ALT", "a", ("takeoff_altitude_m",), 0.0, 100.0, True, doc="default take-off altitude [m]"),
       _f("COM_DISARM_LAND", "a", ("disarm_after_landing_s",), 0.0, 600.0, doc="auto-disarm after touchdown [s], 0 off"),
       _f("COM_DISARM_PRFLT", "a", ("disarm_preflight_s",), 0.0, 600.0, doc="auto-disarm without take-off [s], 0 off"),
       _f("FSW_IDLE", "a", ("idle_command",), 0.0, 0.3, doc="idle rotor command on the ground (omega^2/omega_max^2)"),
       _f("FSW_LND_HGT", "a", ("land_detect_height_m",), 0.0, 5.0, True, doc="land detector: height tolerance [m]"),
       _f("FSW_LND_SPD", "a", ("land_detect_speed_m_s",), 0.0, 5.0, True, doc="land detector: speed below [m/s]"),
       _f("FSW_LND_TIME", "a", ("land_detect_time_s",), 0.0, 60.0, doc="land detector: for this long [s]"),
       _f("FSW_HIL_TMO", "a", ("hil_timeout_s",), 0.0, 60.0, True, doc="HIL data lost after [s] (wall clock)"),
       _f("COM_DL_LOSS_T", "a", ("gcs_loss_timeout_s",), 1.0, 300.0, True, doc="ground station lost after [s] (wall clock)"),
       ParamDef("NAV_DLL_ACT", "a", ("gcs_loss_action",), None, "choice", 0, 3, choices=NAV_DLL_ACT,
                doc="GCS-loss failsafe: 0 continue, 1 hold, 3 land (PX4 numbers; 2 return refused)"),
       ParamDef("NAV_MODE", "a", ("navigation",), None, "choice", 0, 1, ground_only=True, choices=NAVIGATION,
                doc="controller input: 0 simulator truth, 1 own estimator (issue 11)"),
       ParamDef("NAV_FAULT_ACT", "a", ("nav_fault_action",), None, "choice", 1, 3, choices=("", "hold", "", "land"),
                doc="estimator-fault failsafe in flight: 1 hold, 3 land (NAV_DLL_ACT numbers)"),
       _f("COM_OF_LOSS_T", "a", ("offboard_loss_timeout_s",), 0.0, 60.0, True,
          doc="offboard setpoints lost after [s] (simulated time)"),
       ParamDef("COM_OBL_RC_ACT", "a", ("offboard_loss_action",), None, "choice", 3, 5,
                choices=("", "", "", "rtl", "land", "hold"),
                doc="offboard-loss failsafe: 3 return, 4 land, 5 hold (PX4 numbers; 0-2 need sticks)"),
       _f("FSW_YAW_P", "a", ("yaw_p_1_s",), 0.0, 10.0, True, doc="heading loop gain into eq. (95) [1/s]"),
       _f("FSW_YAWR_MAX", "a", ("yaw_rate_max_deg_s",), 0.0, 180.0, True, doc="heading loop rate limit [deg/s]")]
)
assert all(len(p.name) <= 16 for p in PARAMS)
assert len({p.name for p in PARAMS}) == len(PARAMS)
INDEX = {p.name: i for i, p in enumerate(PARAMS)}


def _get_path(obj: Any, path: tuple[str, ...]) -> Any:
    for name in path:
        obj = getattr(obj, name)
    return obj


def _replace_path(obj: Any, path: tuple[str, ...], value: Any) -> Any:
    if len(path) == 1:
        return replace(obj, **{path[0]: value})
    return replace(obj, **{path[0]: _replace_path(getattr(obj, path[0]), path[1:], value)})


class ParamProtocol:
    """PARAM_* message handling over the settings of an Autopilot (see module doc)."""

    def __init__(self, autopilot):
        self.ap = autopilot
        self.events: list[tuple[int, str]] = []

    def _target(self, d: ParamDef):
        return {"c": self.ap.params, "a": self.ap.config, "t": self.ap.limits}[d.target]

    # --- values ----------------------------------------------------------------------------
    def value(self, name: str) -> float:
        """The parameter's current value as a (float64) number."""
        d = PARAMS[INDEX[name]]
        v = _get_path(self._target(d), d.path)
        if d.index is not None:
            v = v[d.index]
        if d.kind == "choice":
            return float(d.choices.index(v))
        return float(v)

    def param_value(self, index: int):
        d = PARAMS[index]
        return mav.MAVLink_param_value_message(d.name.encode(), _f32(self.value(d.name)), REAL32,
                                               len(PARAMS), index)

    def set(self, name: str, value: float, param_type: int = REAL32) -> tuple[bool, str]:
        """Change one parameter (see the module doc for the checks). (ok, reason)."""
        if name not in INDEX:
            return False, f"unknown parameter {name!r}"
        d = PARAMS[INDEX[name]]
        if param_type != REAL32:
            return False, f"{name}: type {param_type} given, it is REAL32 ({REAL32})"
        try:
            v = float(value)
        except (TypeError, ValueError):
            return False, f"{name}: not a number"
        if not math.isfinite(v):
            return False, f"{name}: {v} is not finite"
        if _f32(self.value(name)) == _f32(v):
            return True, ""                 # no change (keeps the file's exact float64 value)
        too_low = v <= d.lo if d.lo_open else v < d.lo
        too_high = v >= d.hi if d.hi_open else v > d.hi
        if too_low or too_high:
            lo_b, hi_b = ("(" if d.lo_open else "["), (")" if d.hi_open else "]")
            return False, f"{name}: {v:g} not in {lo_b}{d.lo:g}, {d.hi:g}{hi_b}"
        if d.kind == "float":
            new: Any = v
        elif v != int(v):
            return False, f"{name}: {v:g} is not a whole number"
        elif d.kind == "bool":
            new = bool(int(v))
        elif d.kind == "sign":
            if int(v) not in (-1, 1):
                return False, f"{name}: must be -1 or +1"
            new = int(v)
        else:
            new = d.choices[int(v)]
            if not new:                     # a value of PX4's enum that this vehicle lacks
                return False, f"{name}: {v:g} is not available on this vehicle"
        if d.ground_only and self.ap.flying:
            return False, f"{name}: only on the ground"
        target = self._target(d)
        if d.index is not None:
            old = list(_get_path(target, d.path))
            old[d.index] = new
            new = tuple(old)
        try:
            updated = _replace_path(target, d.path, new)
            if d.target == "c":
                validate(updated)
        except (ControllerParamsError, ValueError, TypeError) as e:
            msg = str(e)
            if ": " in msg and d.target == "c":
                msg = msg.split(": ", 1)[1]       # drop the file name
            return False, f"{name}: {msg}"[:150]
        if d.target == "c":
            ok, why = self.ap.set_controller_params(updated)
        elif d.target == "a":
            ok, why = self.ap.set_config(updated)
        else:
            ok, why = self.ap.set_limits(updated)
        if not ok:
            return False, f"{name}: {why}"
        return True, ""

    # --- protocol ----------------------------------------------------------------------------
    def handle(self, msg) -> list[tuple[str, Any]]:
        t = msg.get_type()
        if t == "PARAM_REQUEST_LIST":
            return [(REPLY, self.param_value(i)) for i in range(len(PARAMS))]
        if t == "PARAM_REQUEST_READ":
            if msg.param_index >= 0:
                if msg.param_index >= len(PARAMS):
                    self.events.append((SEV_WARNING, f"param index {msg.param_index} out of range 0..{len(PARAMS) - 1}"))
                    return []
                return [(REPLY, self.param_value(msg.param_index))]
            name = msg.param_id
            if name not in INDEX:
                self.events.append((SEV_WARNING, f"unknown parameter {name!r}"))
                return []
            return [(REPLY, self.param_value(INDEX[name]))]
        if t == "PARAM_SET":
            name = msg.param_id
            ok, why = self.set(name, msg.param_value, msg.param_type)
            if name not in INDEX:
                self.events.append((SEV_WARNING, f"param set refused: {why}"))
                return []
            if not ok:
                self.events.append((SEV_WARNING, f"param set refused: {why}"))
                return [(REPLY, self.param_value(INDEX[name]))]
            return [(BROADCAST, self.param_value(INDEX[name]))]
        return []
