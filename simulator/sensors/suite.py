"""The simulator's sensor suite (issue 11): the six sensor models of one run, sampled in the
lockstep and written into one sensor frame per control step (protocol/sensor_frame.py).

``SensorSuite`` loads the six parameter files (default vehicles/sensors/), seeds every sensor's
own stream from one run seed, and packs everything the compiled cores need into ``state``, a
tuple of arrays. Two compiled functions do the work and can be called from any njit loop (the
in-process closed loop, the lockstep's compiled step):

    for s in range(n_sub):                                  # the physics steps of control step k
        plant.rk4_steps_into(x, u_c, winds[s], p, 1e-3, 1, work)
        t_us += 1000
        sensors_physics_step(x, u_c, winds[s], p, t_us, state)    # IMU at 1 kHz, flow integral
    sensors_close_step(x, p, t_us, state, frame)            # frame of step k at t_k, accumulators reset

Rules (docs/processes.md, "Sensor messages", says what of this depends on the control rate):
* The IMU samples on the physics grid, at the end of a 1 ms step when its own clock is due (its
  period a whole number of physics steps), with the truth of that instant: specific force at the
  CG from the plant derivative for the held command and that step's wind (as
  plant.specific_force_body), body rates, and angular acceleration for the lever arm. The frame
  of step k holds the mean of the samples in (t_{k-1}, t_k], F_IMU_DT = their count x the IMU
  period. The first frame (t_0) has no interval, so no IMU.
* Barometer, altimeter, rope sensors and beacons sample at the end of a control step t_k when
  their clock (ClockedSensor semantics: due at 0, then every period, skipping missed periods) is
  due, with the state at t_k. The camera's first frame closes at one period (flow_camera.py); its
  flow is integrated on every physics step (rectangle rule at the step's end) and handed the last
  altimeter range (NaN if the last altimeter sample was invalid or there is none).
* A value goes into the frame as valid only if it is finite and the wire can carry it: an
  altimeter reading outside the sensor's [min, max] after its noise is invalid (out of range), a
  beacon range below 0 is not received, a barometer reading <= 0 is invalid.
* Each sensor draws from its own stream only when it samples, a fixed count per sample, so a
  sensor switched off leaves the others' numbers unchanged, and the same seed gives the same
  frames bit for bit.
"""
from __future__ import annotations

import math
from dataclasses import dataclass, fields, replace
from pathlib import Path

import numpy as np
from numba import njit

from protocol import sensor_frame as F
from protocol.rotation import body_from_ned, dcm_normalised

from .. import param_layout as P
from .. import plant
from .. import state_layout as S
from ..atmosphere import gravity
from . import altimeter as ALT
from . import barometer as BARO
from . import beacons as BCN
from . import flow_camera as FLOW
from . import imu as IMU
from . import rope_sensors as ROPE

DEFAULT_DIR = Path(__file__).resolve().parents[2] / "vehicles" / "sensors"
DEFAULT_SEED = 0                  # vamex-sim --sensor-seed default (docs/processes.md)
PHYSICS_DT_US = 1000              # the plant's RK4 step (simulator/lockstep.py)
SENSORS = ("imu", "barometer", "altimeter", "flow_camera", "beacons", "rope_sensors")
FILES = {name: f"{name}.toml" for name in SENSORS}

# sensor index (enable flags, clocks, streams)
K_IMU, K_BARO, K_ALT, K_FLOW, K_BCN, K_ROPE = range(6)

# --- layout of the state tuple ------------------------------------------------------------
T_CTL = 0          # int64: control words below
T_RNG = 1          # uint64 (6, 4): one xoshiro stream per sensor, rows K_*
T_ACC = 2          # float64: accumulators and scratch below
T_IMU_P, T_IMU_BIAS = 3, 4
T_BARO_Q, T_BARO_STATE = 5, 6
T_ALT_P = 7
T_FLOW_P, T_FLOW_REGIONS = 8, 9
T_BCN_POS, T_BCN_WIN, T_BCN_BIAS, T_BCN_P, T_BCN_IDS = 10, 11, 12, 13, 14
T_ROPE_P = 15
N_TUPLE = 16

# control words (int64)
C_EN = 0           # 6 enable flags (0/1), index K_*
C_NEXT = 6         # 6 next sample times [us]
C_PERIOD = 12      # 6 sample periods [us]
C_IMU_N = 18       # IMU samples accumulated since the last close
C_FLOW_US = 19     # flow integration time accumulated since the last camera frame [us]
C_LAST_US = 20     # time of the last physics step seen [us]
C_N_BCN = 21       # number of beacons
N_CTL = 22

# accumulators and scratch (float64)
A_IMU_SUM = 0      # sum of the IMU samples, 6
A_FLOW = 6         # flow_camera accumulator (A_FX, A_FY, A_DT), 3
A_LAST_RANGE = 9   # last altimeter range [m], NaN if none / invalid
A_F = 10           # specific force at the CG (scratch), 3
A_OUT = 13         # sensor outputs (scratch), 16
A_XD = 29          # plant derivative (scratch), N_STATE
A_DSCR = A_XD + S.N_STATE   # derivative scratch, N_STATE (w_cmd at [15:21])
N_ACC = A_DSCR + S.N_STATE


class SensorSuiteError(ValueError):
    """A sensor file is missing or wrong, or the suite cannot run with these settings."""


# --- compiled API -------------------------------------------------------------------------
@njit(cache=True, error_model="numpy")
def sensors_physics_step(x, u_c, wind, p, t_us, st):
    """After one physics step ending at t_us [us] with the command u_c (omega_c^2, rad^2/s^2) and
    the wind held over it: the IMU sample when due (accumulated for the mean) and the camera's
    flow integral. x is the state at t_us; nothing of it is changed."""
    ctl = st[T_CTL]
    acc = st[T_ACC]
    dt_us = t_us - ctl[C_LAST_US]
    ctl[C_LAST_US] = t_us
    if ctl[C_EN + K_FLOW] != 0 and dt_us > 0:
        FLOW.flow_accumulate(x, dt_us * 1e-6, acc[A_FLOW:A_FLOW + 3])
        ctl[C_FLOW_US] += dt_us
    if ctl[C_EN + K_IMU] == 0 or t_us < ctl[C_NEXT + K_IMU]:
        return
    while ctl[C_NEXT + K_IMU] <= t_us:
        ctl[C_NEXT + K_IMU] += ctl[C_PERIOD + K_IMU]
    # truth at the CG: specific force R^T (a - g), omega, omega_dot (outputs_into's formula)
    xd = acc[A_XD:A_XD + S.N_STATE]
    scratch = acc[A_DSCR:A_DSCR + S.N_STATE]
    w_cmd = scratch[15:21]
    plant.rotor_commands_into(u_c, p, w_cmd)
    plant.derivative_into(x, w_cmd, wind, p, xd, scratch)
    g = gravity(p[P.H0] - x[S.R + 2], p)
    R = dcm_normalised(x[S.Q], x[S.Q + 1], x[S.Q + 2], x[S.Q + 3])
    f = acc[A_F:A_F + 3]
    f[0], f[1], f[2] = body_from_ned(R, xd[S.V], xd[S.V + 1], xd[S.V + 2] - g)
    out = acc[A_OUT:A_OUT + IMU.N_OUT]
    IMU.imu_sample_into(f, x[S.W:S.W + 3], xd[S.W:S.W + 3], st[T_IMU_P], st[T_IMU_BIAS], st[T_RNG][K_IMU], out,
                        t_us)
    for j in range(6):
        acc[A_IMU_SUM + j] += out[j]
    ctl[C_IMU_N] += 1


@njit(cache=True, error_model="numpy")
def _due(ctl, k, t_us):
    """ClockedSensor.tick: True (and the clock moved past t_us) if sensor k is due at t_us."""
    if ctl[C_EN + k] == 0 or t_us < ctl[C_NEXT + k]:
        return False
    while ctl[C_NEXT + k] <= t_us:
        ctl[C_NEXT + k] += ctl[C_PERIOD + k]
    return True


@njit(cache=True, error_model="numpy")
def _clear(frame, t_us):
    for i in range(frame.shape[0]):
        frame[i] = np.nan
    frame[F.F_TIME] = float(t_us)
    frame[F.F_IMU_VALID] = 0.0
    frame[F.F_IMU_DT] = 0.0
    frame[F.F_BARO_VALID] = 0.0
    frame[F.F_ALT_VALID] = 0.0
    frame[F.F_FLOW_VALID] = 0.0
    frame[F.F_ROPE_FLAGS] = 0.0
    frame[F.F_BEACON_COUNT] = 0.0


@njit(cache=True, error_model="numpy")
def sensors_close_step(x, p, t_us, st, frame):
    """End of control step k at t_us = t_k, state x(t_k): write the frame of step k (every
    field, protocol/sensor_frame.py) from the IMU mean over (t_{k-1}, t_k] and the sensors that
    fall due now, and reset the accumulators. Returns nothing; the frame is the output."""
    ctl = st[T_CTL]
    acc = st[T_ACC]
    rng = st[T_RNG]
    out = acc[A_OUT:A_OUT + 16]
    _clear(frame, t_us)
    # IMU: the mean of the step's samples
    n = ctl[C_IMU_N]
    if n > 0:
        ok = True
        for j in range(6):
            m = acc[A_IMU_SUM + j] / n
            ok = ok and m == m and abs(m) < np.inf
            frame[F.F_ACC + j] = m            # F_GYR = F_ACC + 3
        if ok:
            frame[F.F_IMU_VALID] = 1.0
            frame[F.F_IMU_DT] = n * ctl[C_PERIOD + K_IMU] * 1e-6
        else:
            for j in range(6):
                frame[F.F_ACC + j] = np.nan
    for j in range(6):
        acc[A_IMU_SUM + j] = 0.0
    ctl[C_IMU_N] = 0
    # barometer at the vehicle's geodetic height
    if _due(ctl, K_BARO, t_us):
        BARO.baro_sample_into(p[P.H0] - x[S.R + 2], p, st[T_BARO_Q], st[T_BARO_STATE], rng[K_BARO], out)
        if out[0] > 0.0 and out[0] < np.inf:
            frame[F.F_BARO_VALID] = 1.0
            frame[F.F_BARO_P] = out[0]
    # altimeter before the camera, which is handed its range
    if _due(ctl, K_ALT, t_us):
        ALT.altimeter_sample(x, t_us, st[T_ALT_P], rng[K_ALT], out)
        r = out[ALT.O_RANGE]
        ap = st[T_ALT_P]
        if out[ALT.O_VALID] == 1.0 and ap[ALT.P_MIN] <= r <= ap[ALT.P_MAX]:
            frame[F.F_ALT_VALID] = 1.0
            frame[F.F_ALT_RANGE] = r
            acc[A_LAST_RANGE] = r
        else:
            acc[A_LAST_RANGE] = np.nan
    # camera frame
    if ctl[C_EN + K_FLOW] != 0 and t_us >= ctl[C_NEXT + K_FLOW]:
        while ctl[C_NEXT + K_FLOW] <= t_us:
            ctl[C_NEXT + K_FLOW] += ctl[C_PERIOD + K_FLOW]
        fa = acc[A_FLOW:A_FLOW + 3]
        fa[FLOW.A_DT] = ctl[C_FLOW_US] * 1e-6     # exact in us, as the wire carries it
        FLOW.flow_sample(x, fa, st[T_FLOW_P], st[T_FLOW_REGIONS], acc[A_LAST_RANGE], rng[K_FLOW], out)
        ctl[C_FLOW_US] = 0
        fx, fy, q = out[FLOW.O_FLOW_X], out[FLOW.O_FLOW_Y], out[FLOW.O_QUALITY]
        frame[F.F_FLOW_DT] = out[FLOW.O_DT]
        frame[F.F_FLOW_DIST] = out[FLOW.O_DISTANCE]
        if q > 0.0 and abs(fx) < np.inf and abs(fy) < np.inf:
            frame[F.F_FLOW_VALID] = 1.0
            frame[F.F_FLOW_X] = fx
            frame[F.F_FLOW_Y] = fy
            frame[F.F_FLOW_QUALITY] = q
        else:
            frame[F.F_FLOW_QUALITY] = 0.0          # a frame closed, lost: quality 0, NaN flow
    # rope encoder + load cell
    if _due(ctl, K_ROPE, t_us):
        ROPE.rope_sensors_sample(x, p, st[T_ROPE_P], rng[K_ROPE], out)
        flags = int(out[ROPE.O_FLAGS])
        g, c, tt = out[ROPE.O_GAMMA], out[ROPE.O_CHI], out[ROPE.O_TENSION]
        if not (abs(g) < np.inf and abs(c) < np.inf):
            flags &= ~ROPE.FLAG_ANGLES_VALID
        if not abs(tt) < np.inf:
            flags &= ~(ROPE.FLAG_TENSION_VALID | ROPE.FLAG_TENSION_SATURATED)
        frame[F.F_ROPE_FLAGS] = float(flags)
        if flags & ROPE.FLAG_ANGLES_VALID:
            frame[F.F_ROPE_GAMMA] = g
            frame[F.F_ROPE_CHI] = c
        if flags & ROPE.FLAG_TENSION_VALID:
            frame[F.F_ROPE_TENSION] = tt
    # beacon ranging round
    if _due(ctl, K_BCN, t_us):
        nb = ctl[C_N_BCN]
        BCN.beacons_sample(x, t_us, st[T_BCN_POS], st[T_BCN_WIN], st[T_BCN_BIAS], st[T_BCN_P], rng[K_BCN],
                           out[0:nb])
        ids = st[T_BCN_IDS]
        frame[F.F_BEACON_COUNT] = float(nb)
        for i in range(nb):
            frame[F.F_BEACON + 2 * i] = ids[i]
            r = out[i]
            if r >= 0.0 and r < np.inf:
                frame[F.F_BEACON + 2 * i + 1] = r


# --- Python shell -------------------------------------------------------------------------
@dataclass(frozen=True)
class AltimeterWire:
    """What DISTANCE_SENSOR announces besides the reading: the limits and the 1-sigma bands."""
    min_m: float
    max_m: float
    band_m: float
    sigma_near_m: float
    sigma_far_m: float


def _load(name: str, path: Path):
    loaders = {"imu": IMU.load_imu_params, "barometer": BARO.load_barometer_params,
               "altimeter": ALT.load_altimeter, "flow_camera": FLOW.load_flow_camera,
               "beacons": BCN.load_beacons, "rope_sensors": ROPE.load_rope_sensors}
    try:
        return loaders[name](path)
    except ValueError as exc:          # every model's parameter error is a ValueError
        raise SensorSuiteError(str(exc)) from None


class SensorSuite:
    """The six sensors of one run (see module docstring).

    SensorSuite(p_plant, seed=0, directory=None, paths=None, enabled=True, disable=())
      p_plant: plant.pack() vector (the barometer's atmosphere, the rope law, gravity).
      directory: where the six files are (default vehicles/sensors/); paths: {name: file} overrides.
      enabled=False: the whole suite off (frames with nothing valid, no random number drawn);
      disable: names of SENSORS switched off on top of the files' own `enabled`.
      overrides: {name: {parameter field: value}} on top of the files (a wind scenario's dust,
      simulator/scenario.py): the loaded parameters with those fields replaced.
    Attributes: state (tuple for the compiled functions), frame (float64[N_FRAME] work frame),
    enabled ({name: bool}), beacon_ids, altimeter_wire, imu_period_us, seed, files.
    """

    def __init__(self, p_plant: np.ndarray, seed: int = DEFAULT_SEED, directory: str | Path | None = None,
                 paths: dict | None = None, enabled: bool = True, disable=(), overrides: dict | None = None) -> None:
        if isinstance(seed, bool) or not isinstance(seed, int) or not 0 <= seed < 2 ** 63:
            raise SensorSuiteError(f"sensor seed {seed!r} must be an integer in 0..2^63-1")
        unknown = set(disable) - set(SENSORS) | set(paths or {}) - set(SENSORS) | set(overrides or {}) - set(SENSORS)
        if unknown:
            raise SensorSuiteError(f"unknown sensors {sorted(unknown)}; known: {', '.join(SENSORS)}")
        base = Path(directory) if directory is not None else DEFAULT_DIR
        self.files = {n: Path((paths or {}).get(n, base / FILES[n])) for n in SENSORS}
        self.seed = seed
        self.p_plant = p_plant
        prm = {n: _load(n, self.files[n]) for n in SENSORS}
        for n, changes in (overrides or {}).items():
            known = {f.name for f in fields(prm[n])}
            bad = set(changes) - known
            if bad:
                raise SensorSuiteError(f"{n} overrides: unknown parameters {sorted(bad)}")
            prm[n] = replace(prm[n], **changes)
        on = {n: bool(enabled) and prm[n].enabled and n not in disable for n in SENSORS}
        self.enabled = on

        imu = IMU.Imu(prm["imu"], seed)
        if imu.period_us % PHYSICS_DT_US:
            raise SensorSuiteError(f"{self.files['imu']}: imu.rate_Hz {prm['imu'].rate_hz:g} Hz: the IMU samples "
                                   f"on the {PHYSICS_DT_US} us physics grid, its period must be a whole number "
                                   f"of physics steps (1000, 500, 333.33.., 250 Hz ...)")
        baro = BARO.Barometer(prm["barometer"], p_plant, seed)
        alt = ALT.Altimeter(prm["altimeter"], seed)
        flow = FLOW.FlowCamera(prm["flow_camera"], seed)
        bcn = BCN.Beacons(prm["beacons"], seed)
        if len(bcn.ids) > F.MAX_BEACONS:
            raise SensorSuiteError(f"{self.files['beacons']}: {len(bcn.ids)} beacons, the frame and "
                                   f"BEACON_RANGES carry at most {F.MAX_BEACONS}")
        rope = ROPE.RopeSensors(prm["rope_sensors"], seed)
        self.beacon_ids = bcn.ids
        self.imu_period_us = imu.period_us
        a = prm["altimeter"]
        self.altimeter_wire = AltimeterWire(a.min_range_m, a.max_range_m, a.noise_band_m, a.noise_near_m,
                                            a.noise_far_m)

        ctl = np.zeros(N_CTL, dtype=np.int64)
        for k, n in enumerate(SENSORS):
            ctl[C_EN + k] = 1 if on[n] else 0
        periods = (imu.period_us, baro.period_us, alt.period_us, flow.period_us, bcn.period_us, rope.period_us)
        ctl[C_PERIOD:C_PERIOD + 6] = periods
        ctl[C_NEXT:C_NEXT + 6] = (imu.period_us, 0, 0, flow.period_us, 0, 0)   # IMU: first sample ends a step
        ctl[C_N_BCN] = len(bcn.ids)
        rng = np.empty((6, 4), dtype=np.uint64)
        for k, s in enumerate((imu.rng, baro.rng, alt.stream, flow.stream, bcn.stream, rope.stream)):
            rng[k] = s            # each stream after its per-run constants were drawn
        acc = np.zeros(N_ACC)
        acc[A_LAST_RANGE] = np.nan
        self.state = (ctl, rng, acc, imu.p, imu.bias.copy(), baro.q, baro.state.copy(), alt.packed,
                      flow.packed, np.ascontiguousarray(flow.regions, dtype=np.float64), bcn.pos,
                      np.ascontiguousarray(bcn.win, dtype=np.float64), bcn.bias, bcn.packed,
                      np.array(bcn.ids, dtype=np.float64), rope.packed)
        self.frame = F.new_frame()

    @property
    def any_enabled(self) -> bool:
        return any(self.enabled.values())

    def describe(self) -> str:
        on = [n for n in SENSORS if self.enabled[n]]
        return f"seed {self.seed}, on: {', '.join(on) or 'none'}"

    # thin Python wrappers (tests, scripts); loops call the compiled functions directly
    def physics_step(self, x, u_c, wind, t_us: int) -> None:
        sensors_physics_step(x, u_c, wind, self.p_plant, int(t_us), self.state)

    def close_step(self, x, t_us: int) -> np.ndarray:
        """The frame of the step ending at t_us (the suite's work frame, overwritten next call)."""
        sensors_close_step(x, self.p_plant, int(t_us), self.state, self.frame)
        return self.frame


def warm_up(p_plant: np.ndarray, x: np.ndarray) -> None:
    """Load (or compile) the compiled functions on a throw-away suite at state x."""
    s = SensorSuite(p_plant)
    s.physics_step(x.copy(), np.zeros(6), np.zeros(3), PHYSICS_DT_US)
    s.close_step(x.copy(), PHYSICS_DT_US)
