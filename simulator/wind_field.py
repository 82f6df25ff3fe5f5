"""A scenario's wind as the compiled loops take it (one job: scenario -> per-step arrays + profile).

The wind that depends on the state (the mean wind's height profile at each body) cannot be
sampled ahead of the flight; everything that depends on time only can. So the loops get
  rows: float64[n, 6] per physics step: the mean wind at the reference height (NED, 3: steady +
        slope wind of the local time) and the part that is the same at both bodies (3:
        turbulence + gusts); one row if nothing varies in time;
  prof: float64[N_PROF], the packed profile (simulator/wind_profile.py);
and per physics step, at the state of the step's start, body_winds_into() writes the wind of the
vehicle and of the balloon (6) that the plant takes (simulator/plant.py): f(h) mean + uniform
for each body at its own height h. Held over the RK4 step like the actuator command. An empty
prof means "no scenario": the rows are the legacy (n, 3) winds for both bodies, bit for bit the
loops of before.

The turbulence is evaluated at one reference height (turbulence.height_m), not at each body's:
its scales would otherwise change along the flight and break the pre-sampled stream
(docs/wind.md).
"""
from __future__ import annotations

import math

import numpy as np
from numba import njit

from . import plant
from . import state_layout as S
from .gusts import gust_velocity, unit_vector
from .scenario import Scenario
from .slope_wind import local_time_h, slope_strength
from .turbulence import TurbulenceFilter, low_altitude_scales
from .wind_profile import pack_profile, profile_factor

MANEUVER_SPEED_M_S = 3.0          # the paper's digital-8 speed (Sect. 5; docs/missions.md)
NO_PROFILE = np.zeros(0)          # "no scenario" to the loops: legacy (n, 3) winds
REFILL_STEPS = 4000               # physics steps sampled at once when streaming (vamex-sim)


@njit(cache=True, error_model="numpy")
def body_winds_into(x, row, prof, w6):
    """w6 = the vehicle's wind (0:3) and the balloon's (3:6) at their heights in state x."""
    fr = profile_factor(-x[S.R + 2], prof)
    fq = profile_factor(-x[S.RB + 2], prof)
    for i in range(3):
        w6[i] = fr * row[i] + row[3 + i]
        w6[3 + i] = fq * row[i] + row[3 + i]


@njit(cache=True, error_model="numpy")
def step_wind(x, winds, i, prof, w6):
    """The wind the plant takes on physics step i of winds (row 0 if winds has one row)."""
    row = winds[0] if winds.shape[0] == 1 else winds[i]
    if prof.shape[0] == 0:
        return row
    body_winds_into(x, row, prof, w6)
    return w6


@njit(cache=True, error_model="numpy")
def hold_into(x, u_plant, winds, i0, n_sub, prof, p, dt, work, w6):
    """n_sub RK4 steps of dt with u_plant held, the wind of steps i0 .. i0 + n_sub - 1."""
    if prof.shape[0] == 0 and winds.shape[0] == 1:
        plant.rk4_steps_into(x, u_plant, winds[0], p, dt, n_sub, work)
        return
    for s in range(n_sub):
        plant.rk4_steps_into(x, u_plant, step_wind(x, winds, i0 + s, prof, w6), p, dt, 1, work)


class ScenarioWind:
    """A Scenario sampled on the physics grid dt: block(n) gives the rows of the next n steps."""

    def __init__(self, sc: Scenario, dt: float):
        self.scenario = sc
        self.dt = dt
        st = sc.steady
        self.prof = pack_profile(st.profile, st.reference_height_m, st.roughness_length_m, st.exponent)
        self.steady_ned = st.speed_m_s * unit_vector(st.direction_deg)
        self.slope_dir = None if sc.slope is None else unit_vector(sc.slope.upslope_direction_deg)
        mean0 = self._mean(np.zeros(1))[0]
        u_ref = float(np.hypot(mean0[0], mean0[1]))
        self.airspeed_m_s = (sc.reference_airspeed_m_s if sc.reference_airspeed_m_s is not None
                             else math.hypot(u_ref, MANEUVER_SPEED_M_S))
        self.turb = None
        if sc.turbulence is not None:
            tb = sc.turbulence
            lengths, w_over_u = low_altitude_scales(tb.height_m)
            u_t = u_ref * float(profile_factor(tb.height_m, self.prof))
            sigma_u = tb.intensity_scale * math.hypot(tb.intensity * u_t, tb.convective_sigma_m_s)
            self.sigma_m_s = (sigma_u, sigma_u, sigma_u * w_over_u)
            self.length_m = lengths
            psi = math.atan2(mean0[1], mean0[0]) if u_ref > 0.0 else math.radians(st.direction_deg)
            # u along the mean wind, v to its right, w up (MIL-F-8785C axes) -> NED
            self.turb_axes = np.array([[math.cos(psi), math.sin(psi), 0.0],
                                       [-math.sin(psi), math.cos(psi), 0.0],
                                       [0.0, 0.0, -1.0]])
            self.turb = TurbulenceFilter(tb.kind, self.sigma_m_s, lengths, self.airspeed_m_s, dt, tb.seed)
        self.constant = self.turb is None and not sc.gusts and sc.slope is None
        self.i = 0                     # physics steps sampled so far

    def _mean(self, t_s: np.ndarray) -> np.ndarray:
        mean = np.tile(self.steady_ned, (t_s.shape[0], 1))
        if self.slope_dir is not None:
            sl = self.scenario.slope
            s = slope_strength(local_time_h(sl.local_time_h, t_s), sl.upslope_m_s, sl.downslope_m_s,
                               sl.peak_time_h)
            mean += s[:, None] * self.slope_dir
        return mean

    def block(self, n: int) -> np.ndarray:
        """Rows (n, 6) of physics steps i .. i + n - 1 (time at each step's start)."""
        t = (self.i + np.arange(n)) * self.dt
        rows = np.zeros((n, 6))
        rows[:, 0:3] = self._mean(t)
        if self.turb is not None:
            uvw = self.turb.block(n)
            for j in range(3):             # uvw @ turb_axes by columns (a BLAS call costs more here)
                a = self.turb_axes[:, j]
                rows[:, 3 + j] = uvw[:, 0] * a[0] + uvw[:, 1] * a[1] + uvw[:, 2] * a[2]
        if self.scenario.gusts:
            rows[:, 3:6] += gust_velocity(t, self.scenario.gusts, self.airspeed_m_s)
        self.i += n
        return rows

    def rows(self, n: int) -> np.ndarray:
        """The rows of a whole flight of n physics steps: one row if nothing varies in time."""
        return self.block(1) if self.constant else self.block(n)


class StreamedWind:
    """ScenarioWind handed out n_sub steps at a time (vamex-sim), sampled REFILL_STEPS at once."""

    def __init__(self, sc: Scenario, dt: float):
        self.field = ScenarioWind(sc, dt)
        self.prof = self.field.prof
        self.constant = self.field.constant
        self._buf = self.field.block(REFILL_STEPS if not self.constant else 1)
        self._at = 0

    def take_into(self, out: np.ndarray) -> None:
        n = out.shape[0]
        if self.constant:
            out[:] = self._buf[0]
            return
        if self._at + n > self._buf.shape[0]:
            self._buf = np.concatenate([self._buf[self._at:], self.field.block(max(REFILL_STEPS, n))])
            self._at = 0
        out[:] = self._buf[self._at:self._at + n]
        self._at += n
