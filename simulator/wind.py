"""Wind of the command-line options (vamex-sim --wind/--turbulence, RunConfig.wind): a steady
NED wind plus optional Dryden turbulence (MIL-F-8785C forms). The scenario files (scenarios/,
simulator/scenario.py, docs/wind.md) are the richer way: profiles, von Karman, gusts, slope winds.

The plant stays a pure function of (x, u_c, wind, p): the wind here is computed once per physics
step and held over it like the actuator command. The turbulence is a seeded, discrete-time
linear filter driven by white noise, so a run is reproducible bit for bit. Off by default.
Dryden's spatial scales are turned into time with a fixed reference airspeed (a slow multicopter
has no meaningful airspeed to use; the choice is documented in docs/errata.md).
"""
from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np

from .turbulence import discretise, dryden_channel


@dataclass(frozen=True)
class WindConfig:
    steady_ned_m_s: tuple[float, float, float] = (0.0, 0.0, 0.0)
    turbulence: bool = False
    sigma_m_s: tuple[float, float, float] = (0.5, 0.5, 0.25)   # intensities u, v, w
    length_m: tuple[float, float, float] = (50.0, 50.0, 10.0)   # scale lengths L_u, L_v, L_w
    reference_airspeed_m_s: float = 3.0
    seed: int = 0

    def __post_init__(self):
        for name in ("steady_ned_m_s", "sigma_m_s", "length_m"):
            v = getattr(self, name)
            if len(v) != 3 or not all(math.isfinite(float(c)) for c in v):
                raise ValueError(f"wind {name}: expected 3 finite numbers, got {v!r}")
        if any(s < 0 for s in self.sigma_m_s):
            raise ValueError("wind sigma_m_s: intensities must be >= 0")
        if any(length <= 0 for length in self.length_m) or self.reference_airspeed_m_s <= 0:
            raise ValueError("wind length_m and reference_airspeed_m_s must be > 0")


class DrydenTurbulence:
    """Three independent Dryden gust channels (u: first order, v and w: second order)."""

    def __init__(self, cfg: WindConfig, dt: float):
        self.rng = np.random.default_rng(cfg.seed)
        self.dt = dt
        V = cfg.reference_airspeed_m_s
        self.channels = []
        for axis in range(3):
            a, b, c = dryden_channel(axis, cfg.sigma_m_s[axis], cfg.length_m[axis] / V)
            ad, bd = discretise(a, b, dt)
            self.channels.append([ad, bd, c, np.zeros(a.shape[0])])

    def sample(self) -> np.ndarray:
        """Gust velocity (3) for the next step; unit-PSD white noise has variance 1/dt."""
        out = np.empty(3)
        for i, ch in enumerate(self.channels):
            ad, bd, c, s = ch
            w = self.rng.standard_normal() / math.sqrt(self.dt)
            out[i] = c @ s
            ch[3] = ad @ s + bd * w
        return out


class Wind:
    """Steady wind plus optional turbulence, sampled once per physics step."""

    def __init__(self, cfg: WindConfig | None, dt: float):
        self.cfg = cfg or WindConfig()
        self.steady = np.array(self.cfg.steady_ned_m_s, dtype=float)
        self.turb = DrydenTurbulence(self.cfg, dt) if self.cfg.turbulence else None

    @property
    def constant(self) -> bool:
        return self.turb is None

    def sample(self) -> np.ndarray:
        if self.turb is None:
            return self.steady
        return self.steady + self.turb.sample()
