"""The mean wind's vertical profile above the canyon floor (one job: the factor U(h) / U(h_ref)).

Compiled, because it is evaluated at each body's own height on every physics step inside the
loops (the balloon flies above the hexrotor on its rope: ~5 m at a hover, ~20 m at take-off). Height h = -z (NED, the
floor at z = 0, as the plant's ground contact). Forms (docs/wind.md):
  uniform: f = 1
  log:     f = ln(h / z0) / ln(h_ref / z0) for h > z0, else 0   (neutral surface layer, z0 roughness)
  power:   f = (h / h_ref)^alpha for h > 0, else 0
The packed profile `prof` is float64[N_PROF]; an empty array means "no scenario" to the loops.
"""
from __future__ import annotations

import math

import numpy as np
from numba import njit

UNIFORM, LOG, POWER = 0, 1, 2
KINDS = {"uniform": UNIFORM, "log": LOG, "power": POWER}
PR_KIND, PR_HREF, PR_Z0, PR_ALPHA = range(4)
N_PROF = 4


def pack_profile(kind: str, reference_height_m: float, roughness_length_m: float, exponent: float) -> np.ndarray:
    prof = np.zeros(N_PROF)
    prof[PR_KIND] = KINDS[kind]
    prof[PR_HREF] = reference_height_m
    prof[PR_Z0] = roughness_length_m
    prof[PR_ALPHA] = exponent
    return prof


@njit(cache=True, error_model="numpy")
def profile_factor(h, prof):
    """U(h) / U(h_ref) of the packed profile."""
    kind = prof[PR_KIND]
    if kind == LOG:
        z0 = prof[PR_Z0]
        if h <= z0:
            return 0.0
        return math.log(h / z0) / math.log(prof[PR_HREF] / z0)
    if kind == POWER:
        if h <= 0.0:
            return 0.0
        return (h / prof[PR_HREF]) ** prof[PR_ALPHA]
    return 1.0
