"""Discrete gusts: the 1-cosine shape of MIL-F-8785C / MIL-HDBK-1797 (one job: gust velocity of time).

A gust of amplitude v_m and length d_m, met at distance x = V (t - t_start) into it (V the
reference airspeed that turns lengths into time, Taylor's hypothesis; docs/wind.md):
  rise:  v = v_m / 2 (1 - cos(pi x / d_m))              0 <= x <= d_m
  hold:  v = v_m                                         d_m < x <= d_m + hold_m
  decay: v = v_m / 2 (1 + cos(pi (x - d_m - hold_m) / d_m))   up to 2 d_m + hold_m, then 0.
hold_m = inf is the MIL-F-8785C discrete gust as printed (a ramp to v_m that stays); hold_m = 0
is the full 1-cosine pulse (peak v_m at x = d_m, gone at 2 d_m), the form of the "several gusts
in a row" the handbook asks for. Direction: heading the air moves towards (0 = north, 90 =
east) and an elevation above the horizon (positive: an updraft).
"""
from __future__ import annotations

import math

import numpy as np


def one_minus_cosine(x: np.ndarray, length_m: float, hold_m: float) -> np.ndarray:
    """The gust shape (0..1) at distances x [m] into the gust."""
    x = np.asarray(x, dtype=float)
    rise = 0.5 * (1.0 - np.cos(math.pi * np.clip(x, 0.0, length_m) / length_m))
    if math.isinf(hold_m):
        return np.where(x <= 0.0, 0.0, rise)
    xd = np.clip(x - length_m - hold_m, 0.0, length_m)
    decay = 0.5 * (1.0 + np.cos(math.pi * xd / length_m))
    return np.where(x <= 0.0, 0.0, np.where(x <= length_m, rise, decay))


def unit_vector(direction_deg: float, elevation_deg: float = 0.0) -> np.ndarray:
    """NED unit vector of a heading (towards) and an elevation (positive up)."""
    psi, eps = math.radians(direction_deg), math.radians(elevation_deg)
    return np.array([math.cos(eps) * math.cos(psi), math.cos(eps) * math.sin(psi), -math.sin(eps)])


def gust_velocity(t_s: np.ndarray, gusts, airspeed_m_s: float) -> np.ndarray:
    """Sum of the gusts (objects with amplitude_m_s, length_m, hold_m, start_s, direction_deg,
    elevation_deg) at the times t_s: (len(t_s), 3) NED m/s."""
    t_s = np.asarray(t_s, dtype=float)
    out = np.zeros((t_s.shape[0], 3))
    for g in gusts:
        vec = g.amplitude_m_s * unit_vector(g.direction_deg, g.elevation_deg)
        # only the samples the gust covers (t_s ascending): a flight is long, a gust short
        ramp_end = g.start_s + g.length_m / airspeed_m_s
        end = ramp_end if math.isinf(g.hold_m) else g.start_s + (2 * g.length_m + g.hold_m) / airspeed_m_s
        i0, i1 = np.searchsorted(t_s, [g.start_s, end], side="right")
        x = airspeed_m_s * (t_s[i0:i1] - g.start_s)
        out[i0:i1] += one_minus_cosine(x, g.length_m, g.hold_m)[:, None] * vec
        if math.isinf(g.hold_m):
            out[i1:] += vec                 # the step gust stays at v_m
    return out
