"""Canyon slope winds (one job: the along-floor slope flow at a local solar time).

Daytime heating of the canyon walls and floor drives upslope (anabatic) flow, night cooling
downslope (katabatic) flow (Rafkin & Michaels 2003, JGR 108(E12) 8091; Spiga & Forget 2009,
JGR 114 E02009; docs/wind.md). We keep the first diurnal harmonic, a smooth form:
  s(LT) = (U_up - U_down) / 2 + (U_up + U_down) / 2 cos(2 pi (LT - LT_peak) / 24 h)
positive = upslope (towards upslope_direction_deg), +U_up at LT_peak, -U_down twelve hours
later; LT in Mars hours (1/24 sol). Local time advances with simulated time.
"""
from __future__ import annotations

import math

import numpy as np

SOL_S = 88775.244                  # one mean solar day on Mars [s]
MARS_HOUR_S = SOL_S / 24.0


def slope_strength(local_time_h, upslope_m_s: float, downslope_m_s: float, peak_time_h: float):
    """Signed along-slope speed [m/s] at local solar time(s) local_time_h (positive upslope)."""
    lt = np.asarray(local_time_h, dtype=float)
    phase = 2.0 * math.pi * (lt - peak_time_h) / 24.0
    return 0.5 * (upslope_m_s - downslope_m_s) + 0.5 * (upslope_m_s + downslope_m_s) * np.cos(phase)


def local_time_h(start_h: float, t_s) -> np.ndarray:
    """Local solar time [h, 0..24) t_s seconds after start_h."""
    return np.mod(start_h + np.asarray(t_s, dtype=float) / MARS_HOUR_S, 24.0)
