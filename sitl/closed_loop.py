"""In-process closed loop: the plant (simulator) and the flight software (flightsw) in one process.

The lockstep of vamex-sim and vamex-fsw without the wire: physics at 1 kHz (RK4, inputs held),
one exchange per control period (100 Hz .. 1 kHz). Each exchange: the measurement at t_k from
the plant state, the flight software's step (flightsw.autopilot.Autopilot: modes, take-off,
mission, trajectory generator, controller, normalised rotor commands, as vamex-fsw runs it), then
the held command over the N physics substeps. Runs of exchanges where the autopilot decides
nothing from the measurement are flown in one compiled call (Autopilot.fast_forward + fly).
Logs every signal of Figs. 8-13 at a decimated rate.
"""
from __future__ import annotations

import math
from dataclasses import dataclass, field, replace
from pathlib import Path

import numpy as np
from numba import njit

from flightsw.control import controller as C
from flightsw.autopilot import Autopilot, command_step_into
from flightsw.autopilot_config import DEFAULT_AUTOPILOT, load_autopilot_config
from flightsw.control.controller_params import ControllerParams, load_controller_params
from flightsw.control.trajectory import TrajectoryLimits
from protocol.missions import load_mission
from protocol.rotation import rope_angles_ned
from simulator import plant
from simulator import state_layout as S
from simulator.rope import rope_tension
from simulator.params import DEFAULT_VEHICLE, VehicleParams, load_vehicle
from simulator.scenario import Scenario, load_scenario
from simulator.wind import Wind, WindConfig
from simulator.wind_field import NO_PROFILE, ScenarioWind, hold_into, step_wind
from simulator.sensors.suite import SensorSuite, sensors_close_step, sensors_physics_step
from flightsw.navigation.navigator import Navigator, navigator_step_into
from flightsw.navigation import layout as NL
from dataclasses import replace as _replace  # noqa: F811 (the config copy below)

ROOT = Path(__file__).resolve().parent.parent
DIGITAL8 = ROOT / "missions" / "digital8.plan"
PHYSICS_DT_US = 1000

# plant-side log columns (the controller's own signals follow them)
L_R, L_V, L_Q, L_W, L_ROTOR, L_RB, L_VB, L_GAMMA, L_CHI, L_TENSION, L_LENGTH = (
    0, 3, 6, 10, 13, 19, 22, 25, 26, 27, 28)
N_PLANT_LOG = 29


@dataclass(frozen=True)
class RunConfig:
    mode: str = "none"                           # none | tva | pca
    control_rate_hz: float = 1000.0
    t_end_s: float = 180.0
    log_rate_hz: float = 100.0
    mission: Path = DIGITAL8
    vehicle: Path = DEFAULT_VEHICLE
    controller_overrides: dict = field(default_factory=dict)   # Options fields, e.g. thrust_saturation
    wind: WindConfig | None = None              # the command-line wind (vamex-sim --wind/--turbulence)
    scenario: Scenario | str | Path | None = None   # a wind scenario (simulator/scenario.py), or its file;
                                                 # not together with wind
    trajectory_limits: TrajectoryLimits | None = None   # None: vehicles/autopilot.toml [trajectory]
    autopilot: Path = DEFAULT_AUTOPILOT          # flight-software settings (vamex-fsw --config)
    yaw_rate_cmd_rad_s: float = 0.0              # pilot yaw-rate command omega_z,c (eq. 95)
    # issue 11: sensors and the vehicle's own estimate
    navigation: str = "truth"                    # truth | estimator: what the controller flies on
    sensors: bool | None = None                  # sample the sensor suite (None: on with the estimator)
    sensor_seed: int = 0                         # vamex-sim --sensor-seed
    sensor_paths: dict = field(default_factory=dict)   # {sensor name: parameter file} overrides
    sensor_disable: tuple = ()                   # sensor names switched off
    nav_file: Path | None = None                 # the navigator's files (None: vehicles/navigation.toml,
    balloon_estimator_file: Path | None = None   # vehicles/balloon_estimator.toml)
    max_align_wait_s: float = 30.0               # with sensors: t_end_s counts from arming, which waits
                                                 # for the navigator's alignment at most this long
    truth_groups: tuple = ()                     # diagnostic, on the estimator only: these parts of the
                                                 # controller's measurement come from the truth instead
                                                 # (TRUTH_GROUPS; docs/results_estimator.md, the swap study)

    @property
    def sensed(self) -> bool:
        return self.navigation == "estimator" if self.sensors is None else bool(self.sensors)


# the parts of the controller's measurement (controller.M_*) a swap study can take from the truth
TRUTH_GROUPS = {"position": range(C.M_R, C.M_R + 3), "velocity": range(C.M_V, C.M_V + 3),
                "attitude": range(C.M_Q, C.M_W + 3), "balloon": range(C.M_RRQ, C.M_VRQ + 3)}


def truth_mask(navigation: str, groups=()) -> np.ndarray:
    """Per element of the controller's measurement: 1 = from the truth, 0 = from the estimate."""
    if navigation == "truth":
        return np.ones(C.N_MEAS, dtype=np.int64)
    mask = np.zeros(C.N_MEAS, dtype=np.int64)
    for g in groups:
        if g not in TRUTH_GROUPS:
            raise ValueError(f"truth_groups: {g!r} is none of {', '.join(TRUTH_GROUPS)}")
        mask[list(TRUTH_GROUPS[g])] = 1
    return mask


@njit(cache=True, error_model="numpy")
def measurement_into(x, meas):
    """Navigation state + balloon relative state (docs/architecture.md) from the plant state."""
    for i in range(3):
        meas[C.M_R + i] = x[S.R + i]
        meas[C.M_V + i] = x[S.V + i]
        meas[C.M_W + i] = x[S.W + i]
        meas[C.M_RRQ + i] = x[S.RB + i] - x[S.R + i]
        meas[C.M_VRQ + i] = x[S.VB + i] - x[S.V + i]
    for i in range(4):
        meas[C.M_Q + i] = x[S.Q + i]


@njit(cache=True, error_model="numpy")
def _plant_log_into(x, p_plant, row):
    for i in range(S.N_STATE):
        row[i] = x[i]
    dx = x[S.RB] - x[S.R]
    dy = x[S.RB + 1] - x[S.R + 1]
    dz = x[S.RB + 2] - x[S.R + 2]
    row[L_GAMMA], row[L_CHI] = rope_angles_ned(dx, dy, dz, x[S.Q], x[S.Q + 1], x[S.Q + 2], x[S.Q + 3])  # eq. (15)
    t, length, _, _, _ = rope_tension(dx, dy, dz, x[S.VB] - x[S.V], x[S.VB + 1] - x[S.V + 1],
                                      x[S.VB + 2] - x[S.V + 2], p_plant)
    row[L_TENSION] = t
    row[L_LENGTH] = length


@njit(cache=True, error_model="numpy")
def fly(x, p_plant, xc, p_ctrl, meas, r_c, yaw_rate_c, winds, prof, n_sub, dt_phys, dt_ctrl, w2_ctrl, w2_plant,
        u, sig, controls, k0, log_every, plant_log, ctrl_log):
    """len(r_c) exchanges of the lockstep, in one compiled call: per exchange the measurement at
    t_k, the flight software's command step (flightsw.autopilot.command_step_into: controller,
    normalised float32 rotor commands), then those commands held over n_sub physics steps, as
    vamex-sim applies them (omega_c^2 = controls * omega_max^2 of the vehicle file). winds:
    (1, 3) constant or (len(r_c) * n_sub, 3) per substep; with a scenario (prof not empty) rows of
    (mean, uniform) winds, 6 wide, evaluated at each body's height (simulator/wind_field.py).
    Rows are logged at the exchanges k0 + k that are multiples of log_every. Returns the number of non-finite outputs (command held)."""
    u_plant = np.empty(6)
    work = np.empty((6, S.N_STATE))
    w6 = np.empty(6)
    bad = 0
    for k in range(r_c.shape[0]):
        measurement_into(x, meas)
        if not command_step_into(xc, p_ctrl, meas, r_c[k], yaw_rate_c, dt_ctrl, w2_ctrl, u, sig, controls):
            bad += 1
        kk = k0 + k
        if kk % log_every == 0:
            row = kk // log_every
            if row < plant_log.shape[0]:
                _plant_log_into(x, p_plant, plant_log[row])
                ctrl_log[row, :] = sig
        for i in range(6):
            u_plant[i] = controls[i] * w2_plant
        hold_into(x, u_plant, winds, k * n_sub, n_sub, prof, p_plant, dt_phys, work, w6)
    return bad


# navigator log columns (with sensors): the estimate, the navigation filter's p, v, dtheta
# covariance block, the balloon estimator's r^RQ, v^RQ block, the fault/flag word
N_LOG_EST = 19
N_LOG_PNAV = 9
N_LOG_PBAL = 6
LN_EST = 0
LN_PNAV = LN_EST + N_LOG_EST
LN_PBAL = LN_PNAV + N_LOG_PNAV * N_LOG_PNAV
LN_FLAGS = LN_PBAL + N_LOG_PBAL * N_LOG_PBAL
N_NAV_LOG = LN_FLAGS + 1


@njit(cache=True, error_model="numpy")
def _nav_log_into(est, P, Pb, stat, row):
    for i in range(N_LOG_EST):
        row[LN_EST + i] = est[i]
    for i in range(N_LOG_PNAV):
        for j in range(N_LOG_PNAV):
            row[LN_PNAV + i * N_LOG_PNAV + j] = P[i, j]
    for i in range(N_LOG_PBAL):
        for j in range(N_LOG_PBAL):
            row[LN_PBAL + i * N_LOG_PBAL + j] = Pb[i, j]
    row[LN_FLAGS] = stat[NL.ST_FLAGS]


@njit(cache=True, error_model="numpy")
def fly_sensed(x, p_plant, xc, p_ctrl, meas, truth, r_c, yaw_rate_c, winds, prof, n_sub, dt_phys, dt_ctrl, w2_ctrl,
               w2_plant, u, sig, controls, k0, log_every, plant_log, ctrl_log, nav_log, t0_us, sst, frame,
               xn, P, W, p_nav, xb, Pb, p_bal, var_floors, stat, stat_bal, f_body, est, from_truth, fault_seen,
               frame_log):
    """fly() with the sensors and the navigator in the loop, as vamex-sim and vamex-fsw run them:
    per exchange k (time t0_us + k * period) the sensor frame of the step (sensors_close_step),
    the navigator's step on it (navigator_step_into: est), the controller on est, or on the
    truth where from_truth[i] = 1 (all of it with navigation = truth; truth_mask), then n_sub
    physics steps each followed by the sensors' per-physics-step sample. Stops after the exchange in which the fault word changed from
    fault_seen (a fault rose or cleared). frame_log: rows k0 + k get the frames (as many as it has rows). Returns (non-finite
    outputs, exchanges flown)."""
    u_plant = np.empty(6)
    work = np.empty((6, S.N_STATE))
    w6 = np.empty(6)
    bad = 0
    per_us = int(round(dt_ctrl * 1e6))
    phys_us = int(round(dt_phys * 1e6))
    n = r_c.shape[0]
    for k in range(n):
        t_us = t0_us + k * per_us
        sensors_close_step(x, p_plant, t_us, sst, frame)
        if k0 + k < frame_log.shape[0]:
            frame_log[k0 + k, :] = frame
        fault = navigator_step_into(xn, P, W, p_nav, xb, Pb, p_bal, var_floors, stat, stat_bal, f_body, frame,
                                    False, est)
        measurement_into(x, truth)
        for i in range(19):
            meas[i] = truth[i] if from_truth[i] else est[i]
        if not command_step_into(xc, p_ctrl, meas, r_c[k], yaw_rate_c, dt_ctrl, w2_ctrl, u, sig, controls):
            bad += 1
        kk = k0 + k
        if kk % log_every == 0:
            row = kk // log_every
            if row < plant_log.shape[0]:
                _plant_log_into(x, p_plant, plant_log[row])
                ctrl_log[row, :] = sig
                _nav_log_into(est, P, Pb, stat, nav_log[row])
        for i in range(6):
            u_plant[i] = controls[i] * w2_plant
        for s in range(n_sub):
            w = step_wind(x, winds, k * n_sub + s, prof, w6)
            plant.rk4_steps_into(x, u_plant, w, p_plant, dt_phys, 1, work)
            sensors_physics_step(x, u_plant, w, p_plant, t_us + (s + 1) * phys_us, sst)
        if fault != fault_seen:              # a fault rose or cleared: the autopilot reports it
            return bad, k + 1
    return bad, n


def run_scenario(cfg: RunConfig) -> Scenario | None:
    """cfg.scenario as a Scenario (a file name is loaded); refuses it beside cfg.wind."""
    sc = cfg.scenario
    if sc is None:
        return None
    if cfg.wind is not None:
        raise ValueError("RunConfig: give either wind or scenario, not both")
    return sc if isinstance(sc, Scenario) else load_scenario(sc)


def flight_winds(cfg: RunConfig, n_phys: int) -> tuple[np.ndarray, np.ndarray]:
    """(winds, prof) of a flight of n_phys physics steps for fly / fly_sensed: cfg.wind's
    (n, 3) winds and no profile, or cfg.scenario's (n, 6) rows and its profile (one row if
    constant; simulator/wind_field.py)."""
    sc = run_scenario(cfg)
    dt = PHYSICS_DT_US * 1e-6
    if sc is not None:
        field = ScenarioWind(sc, dt)
        return field.rows(n_phys), field.prof
    wind = Wind(cfg.wind, dt)
    if wind.constant:
        return wind.sample().reshape(1, 3).copy(), NO_PROFILE
    return np.array([wind.sample() for _ in range(n_phys)]), NO_PROFILE


def sensor_overrides(cfg: RunConfig) -> dict:
    """What the scenario's dust does to the sensors: {sensor: {parameter: value}}."""
    sc = run_scenario(cfg)
    return {} if sc is None or sc.dust is None else sc.dust.sensor_overrides()


def controller_params(cfg: RunConfig, base: ControllerParams | None = None) -> ControllerParams:
    base = base or load_controller_params()
    options = replace(base.options, augmentation=cfg.mode, **cfg.controller_overrides)
    return replace(base, options=options)


def plant_omega_sq_max(vp: VehicleParams) -> float:
    """omega_max^2 with which vamex-sim turns controls[0..5] into omega_c^2 (simulator/lockstep.py)."""
    w = vp.propulsion.rpm_max * math.pi / 30.0
    return w * w


def run(cfg: RunConfig, vp: VehicleParams | None = None, cp: ControllerParams | None = None,
        progress=None, chunk_s: float = 5.0) -> dict:
    """Fly one configuration as vamex-fsw flies it under vamex-sim; returns a log dict of numpy
    arrays (see make_log).

    The flight software is a flightsw.autopilot.Autopilot with the mission loaded and --autostart
    semantics (arm and start the mission at the first state), the settings of
    vehicles/autopilot.toml (trajectory limits: cfg.trajectory_limits if given) and the control
    rate as the exchange rate. Exchanges where it has something to decide go through
    Autopilot.step_measured; the others through Autopilot.fast_forward, a compiled chunk of
    exchanges (fly). The measurement is the plant's state unquantised (the processes' wire rounds
    it: docs/results.md, "In-process and lockstep").

    progress(simulated_seconds) is called after every chunk of at most chunk_s simulated seconds.
    """
    if cfg.sensed:
        return run_sensed(cfg, vp, cp, progress, chunk_s)
    if cfg.navigation != "truth":        # the estimator needs the sensors: never a silent truth flight
        raise ValueError(f"navigation {cfg.navigation!r} without the sensors: only truth flies without them")
    vp = vp or load_vehicle(cfg.vehicle)
    cp = controller_params(cfg, cp)
    dt_ctrl_us = int(round(1e6 / cfg.control_rate_hz))
    if dt_ctrl_us % PHYSICS_DT_US:
        raise ValueError(f"control period {dt_ctrl_us} us is not a multiple of the 1 ms physics step")
    n_sub = dt_ctrl_us // PHYSICS_DT_US
    dt_ctrl = dt_ctrl_us * 1e-6
    p_plant = plant.pack(vp)
    w2_plant = plant_omega_sq_max(vp)
    x = plant.initial_state(vp)
    ap_cfg, ap_limits = load_autopilot_config(cfg.autopilot, navigation="truth")   # no sensors here
    limits = cfg.trajectory_limits or ap_limits
    ap = Autopilot(cp, ap_cfg, limits, rate_hz=cfg.control_rate_hz, autostart=True,
                   mission=load_mission(Path(cfg.mission)))
    ap.yaw_rate_c = float(cfg.yaw_rate_cmd_rad_s)
    n_steps = int(round(cfg.t_end_s * 1e6 / dt_ctrl_us)) + 1
    winds, prof = flight_winds(cfg, n_steps * n_sub)
    log_every = max(1, int(round(cfg.control_rate_hz / cfg.log_rate_hz)))
    n_rows = (n_steps + log_every - 1) // log_every
    plant_log = np.zeros((n_rows, N_PLANT_LOG))
    ctrl_log = np.zeros((n_rows, C.N_SIGNAL))
    v_c = np.zeros((n_steps, 3))
    chunk = max(1, int(round(chunk_s / dt_ctrl)))
    meas = ap.meas
    u_plant = np.empty(6)
    work = np.empty((6, S.N_STATE))
    w6 = np.empty(6)
    k = 0

    def fly_chunk(r_c, v_chunk, dt_s, controls):
        w = winds if winds.shape[0] == 1 else winds[k * n_sub:(k + r_c.shape[0]) * n_sub]
        v_c[k:k + r_c.shape[0]] = v_chunk
        return fly(x, p_plant, ap.x, ap.p, meas, r_c, ap.yaw_rate_c, w, prof, n_sub, PHYSICS_DT_US * 1e-6, dt_s,
                   ap.w2, w2_plant, ap.u, ap.sig, controls, k, log_every, plant_log, ctrl_log)

    while k < n_steps:
        n = ap.fast_forward(min(chunk, n_steps - k), fly_chunk)
        if n == 0:                       # an exchange with a decision in it: the flight software's step
            measurement_into(x, meas)
            ap.step_measured(k * dt_ctrl_us, meas.copy())
            v_c[k] = ap.v_c
            if k % log_every == 0:
                _plant_log_into(x, p_plant, plant_log[k // log_every])
                ctrl_log[k // log_every, :] = ap.sig
            c = ap.controls
            for i in range(6):
                u_plant[i] = c[i] * w2_plant
            hold_into(x, u_plant, winds, k * n_sub, n_sub, prof, p_plant, PHYSICS_DT_US * 1e-6, work, w6)
            n = 1
        k += n
        if progress is not None:
            progress(n * dt_ctrl)
    t = np.arange(0, n_steps, log_every) * dt_ctrl
    log = make_log(t, plant_log, ctrl_log, v_c, np.arange(n_steps) * dt_ctrl, cfg, x)
    log["autopilot_stats"] = ap.stats
    log["autopilot_events"] = ap.drain_events()
    return log


def make_log(t, plant_log, ctrl_log, v_c, t_ctrl, cfg, x_final) -> dict:
    sig = lambda name: C.signal(ctrl_log, name)  # noqa: E731
    t_ref = sig("t_r")
    return {
        "mode": cfg.mode,
        "t": t,
        "r": plant_log[:, L_R:L_R + 3],
        "v": plant_log[:, L_V:L_V + 3],
        "q": plant_log[:, L_Q:L_Q + 4],
        "omega": plant_log[:, L_W:L_W + 3],
        "rotor_speed": plant_log[:, L_ROTOR:L_ROTOR + 6],
        "r_balloon": plant_log[:, L_RB:L_RB + 3],
        "v_balloon": plant_log[:, L_VB:L_VB + 3],
        "gamma": plant_log[:, L_GAMMA],
        "chi": plant_log[:, L_CHI],
        "tension": plant_log[:, L_TENSION],
        "rope_length": plant_log[:, L_LENGTH],
        "r_c": sig("r_c"),
        "r_ref": sig("r_r"),
        "r_ref_nominal": sig("r_r_nominal"),
        "e_p": sig("e_p"),
        "t_cmd": sig("t_c"),
        "t_cmd_aug": sig("t_c_tilde"),
        "t_cmd_sat": sig("t_c_sat"),
        "t_ref": t_ref,
        "t_vec": sig("t"),
        "thrust_integrator": sig("T_R")[:, 0],
        "rotors_clipped": sig("rotors_clipped")[:, 0],
        "u_c": sig("u_c"),
        "maneuver_end_s": maneuver_end(t_ctrl, v_c),
        "x_final": x_final,
    }


def maneuver_end(t_s, v_c) -> float:
    """Start of the final hold: the last time the position command moved."""
    moving = np.flatnonzero(np.any(np.abs(v_c) > 1e-9, axis=1))
    return float(t_s[moving[-1]]) if moving.size else 0.0


def run_sensed(cfg: RunConfig, vp: VehicleParams | None = None, cp: ControllerParams | None = None,
               progress=None, chunk_s: float = 5.0, frame_log: np.ndarray | None = None) -> dict:
    """run() with the sensor suite and the navigator in the loop (issue 11): the simulator's
    sensors (simulator/sensors/suite.py, seed cfg.sensor_seed) write one frame per exchange; the
    flight software's Navigator (flightsw/navigation/) steps on it; the controller flies on its
    estimate (cfg.navigation = "estimator") or on the truth beside it. Autostart arms once the
    navigator is ready (alignment, a settled balloon estimate), so t_end_s counts from arming;
    a run that never arms lasts t_end_s + max_align_wait_s. The log has, besides run()'s keys,
    "est" (19: the estimate, controller.M_* layout), "P_nav" (p, v, dtheta block), "P_bal"
    (r^RQ, v^RQ block), "nav_flags", "t_armed_s" and the navigator's counters. frame_log
    (float64[n, N_FRAME]), if given, gets the sensor frames of the first n exchanges."""
    vp = vp or load_vehicle(cfg.vehicle)
    cp = controller_params(cfg, cp)
    if cfg.navigation not in ("truth", "estimator"):
        raise ValueError(f"navigation must be truth or estimator, got {cfg.navigation!r}")
    dt_ctrl_us = int(round(1e6 / cfg.control_rate_hz))
    if dt_ctrl_us % PHYSICS_DT_US:
        raise ValueError(f"control period {dt_ctrl_us} us is not a multiple of the 1 ms physics step")
    n_sub = dt_ctrl_us // PHYSICS_DT_US
    dt_ctrl = dt_ctrl_us * 1e-6
    dt_phys = PHYSICS_DT_US * 1e-6
    p_plant = plant.pack(vp)
    w2_plant = plant_omega_sq_max(vp)
    x = plant.initial_state(vp)
    ap_cfg, ap_limits = load_autopilot_config(cfg.autopilot)
    ap_cfg = _replace(ap_cfg, navigation=cfg.navigation)
    limits = cfg.trajectory_limits or ap_limits
    nav_files = {k: v for k, v in (("nav_file", cfg.nav_file), ("balloon_file", cfg.balloon_estimator_file))
                 if v is not None}
    nav = Navigator(**nav_files)
    ap = Autopilot(cp, ap_cfg, limits, rate_hz=cfg.control_rate_hz, autostart=True,
                   mission=load_mission(Path(cfg.mission)), navigator=nav)
    ap.yaw_rate_c = float(cfg.yaw_rate_cmd_rad_s)
    suite = SensorSuite(p_plant, seed=cfg.sensor_seed, paths=cfg.sensor_paths, disable=cfg.sensor_disable,
                        overrides=sensor_overrides(cfg))
    sst, frame = suite.state, suite.frame
    n_flight = int(round(cfg.t_end_s * 1e6 / dt_ctrl_us)) + 1
    n_max = n_flight + int(round(cfg.max_align_wait_s * 1e6 / dt_ctrl_us))
    winds, prof = flight_winds(cfg, n_max * n_sub)
    log_every = max(1, int(round(cfg.control_rate_hz / cfg.log_rate_hz)))
    n_rows = (n_max + log_every - 1) // log_every
    plant_log = np.zeros((n_rows, N_PLANT_LOG))
    ctrl_log = np.zeros((n_rows, C.N_SIGNAL))
    nav_log = np.zeros((n_rows, N_NAV_LOG))
    v_c = np.zeros((n_max, 3))
    chunk = max(1, int(round(chunk_s / dt_ctrl)))
    meas = ap.meas
    truth = np.zeros(C.N_MEAS)
    u_plant = np.empty(6)
    work = np.empty((6, S.N_STATE))
    w6 = np.empty(6)
    from_truth = truth_mask(cfg.navigation, cfg.truth_groups)
    if cfg.truth_groups and cfg.navigation != "estimator":
        raise ValueError("truth_groups is a study of flights on the estimator")
    if frame_log is None:
        frame_log = np.zeros((0, frame.shape[0]))
    k = 0
    k_armed = None
    decisions = 0
    n_steps = n_max                        # until it arms; then t_end_s from arming

    def fly_chunk(r_c, v_chunk, dt_s, controls):
        w = winds if winds.shape[0] == 1 else winds[k * n_sub:(k + r_c.shape[0]) * n_sub]
        v_c[k:k + r_c.shape[0]] = v_chunk
        return fly_sensed(x, p_plant, ap.x, ap.p, meas, truth, r_c, ap.yaw_rate_c, w, prof, n_sub, dt_phys, dt_s,
                          ap.w2, w2_plant, ap.u, ap.sig, controls, k, log_every, plant_log, ctrl_log, nav_log,
                          k * dt_ctrl_us, sst, frame, *nav.arrays(), nav.meas, from_truth, ap._nav_fault_seen,
                          frame_log)

    while k < n_steps:
        n = ap.fast_forward(min(chunk, n_steps - k), fly_chunk)
        if n == 0:                       # an exchange with a decision in it: the flight software's step
            decisions += 1               # (it flies on ap's own source: truth_groups do not apply)
            t_us = k * dt_ctrl_us
            sensors_close_step(x, p_plant, t_us, sst, frame)
            if k < frame_log.shape[0]:
                frame_log[k, :] = frame
            measurement_into(x, truth)
            ap.step_frame(t_us, frame, truth)
            v_c[k] = ap.v_c
            if k % log_every == 0:
                row = k // log_every
                _plant_log_into(x, p_plant, plant_log[row])
                ctrl_log[row, :] = ap.sig
                _nav_log_into(nav.meas, nav.P, nav.Pb, nav.stat, nav_log[row])
            c = ap.controls
            for i in range(6):
                u_plant[i] = c[i] * w2_plant
            for s_ in range(n_sub):
                w = step_wind(x, winds, k * n_sub + s_, prof, w6)
                plant.rk4_steps_into(x, u_plant, w, p_plant, dt_phys, 1, work)
                sensors_physics_step(x, u_plant, w, p_plant, t_us + (s_ + 1) * PHYSICS_DT_US, sst)
            n = 1
        k += n
        if k_armed is None and ap.armed:
            k_armed = k - 1
            n_steps = min(n_max, k_armed + n_flight)
        if progress is not None:
            progress(n * dt_ctrl)
    n_rows_used = (n_steps + log_every - 1) // log_every
    t = np.arange(0, n_steps, log_every) * dt_ctrl
    log = make_log(t, plant_log[:n_rows_used], ctrl_log[:n_rows_used], v_c[:n_steps],
                   np.arange(n_steps) * dt_ctrl, cfg, x)
    nl = nav_log[:n_rows_used]
    log["est"] = nl[:, LN_EST:LN_EST + N_LOG_EST]
    log["P_nav"] = nl[:, LN_PNAV:LN_PBAL].reshape(-1, N_LOG_PNAV, N_LOG_PNAV)
    log["P_bal"] = nl[:, LN_PBAL:LN_FLAGS].reshape(-1, N_LOG_PBAL, N_LOG_PBAL)
    log["nav_flags"] = nl[:, LN_FLAGS].astype(np.int64)
    log["t_armed_s"] = None if k_armed is None else k_armed * dt_ctrl
    log["navigation"] = cfg.navigation
    log["nav_stat"] = nav.stat.copy()
    log["balloon_stat"] = nav.stat_bal.copy()
    log["autopilot_stats"] = ap.stats
    log["decision_exchanges"] = decisions
    log["autopilot_events"] = ap.drain_events()
    return log
