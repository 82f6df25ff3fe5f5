"""Turbulence filters: Dryden and von Karman forms as seeded, discrete-time linear filters.

One job: turn unit white noise into a gust velocity with a given spectrum. Each channel (u along
the mean wind, v across it, w vertical) is a rational transfer function H(s) of the time constant
tau = L / V (scale length over the reference airspeed, Taylor's frozen-turbulence hypothesis),
realised in state space, discretised with a zero-order hold and driven by white noise of unit
two-sided PSD (variance 1/dt per sample), so that the output variance is sigma^2.

Forms (MIL-F-8785C length convention, L_w = h at low altitude; docs/wind.md):
  Dryden u:      H = sigma sqrt(2 tau) / (1 + tau s)
  Dryden v, w:   H = sigma sqrt(tau) (1 + sqrt(3) tau s) / (1 + tau s)^2
  von Karman u:  H = sigma sqrt(2 tau) (1 + 0.25 tau s) / (1 + 1.357 tau s + 0.1987 tau^2 s^2)
  von Karman v, w: H = sigma sqrt(tau) (1 + 2.7478 tau s + 0.3398 tau^2 s^2)
                       / (1 + 2.9958 tau s + 1.9754 tau^2 s^2 + 0.1539 tau^3 s^3)
The von Karman ones are the rational approximations of MIL-HDBK-1797 (1997), written there
with 2 L_v / V, 2 L_w / V in its half-length convention, which is L / V in ours. They follow the
exact spectra Phi_u ~ (1 + (1.339 L Omega)^2)^(-5/6), Phi_v,w ~ (1 + 8/3 (1.339 L Omega)^2) /
(1 + (1.339 L Omega)^2)^(11/6) within a few percent up to 10 / tau (tests/test_sim_scenario.py).

Low-altitude scales and intensities (MIL-F-8785C, h in ft, below 1000 ft): L_w = h,
L_u = L_v = h / (0.177 + 0.000823 h)^1.2, sigma_w / sigma_u = (0.177 + 0.000823 h)^0.4.
"""
from __future__ import annotations

import math

import numpy as np
from numba import njit

FT = 0.3048
KINDS = ("dryden", "von_karman")


def discretise(a: np.ndarray, b: np.ndarray, dt: float) -> tuple[np.ndarray, np.ndarray]:
    """Exact zero-order-hold discretisation of x' = a x + b w (matrix exponential by series)."""
    n = a.shape[0]
    m = np.zeros((n + 1, n + 1))
    m[:n, :n] = a * dt
    m[:n, n:] = b.reshape(n, 1) * dt
    e = np.eye(n + 1)
    term = np.eye(n + 1)
    for k in range(1, 30):
        term = term @ m / k
        e = e + term
    return e[:n, :n], e[:n, n]


def dryden_channel(axis: int, sigma: float, tau: float) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """(a, b, c) of the Dryden channel: axis 0 = u (first order), 1, 2 = v, w (second order)."""
    if axis == 0:
        # H(s) = sigma sqrt(2 tau) / (1 + tau s)  (white noise of unit PSD)
        a = np.array([[-1.0 / tau]])
        b = np.array([1.0 / tau])
        c = np.array([sigma * math.sqrt(2.0 * tau)])
    else:
        # H(s) = sigma sqrt(tau) (1 + sqrt(3) tau s) / (1 + tau s)^2
        a = np.array([[0.0, 1.0], [-1.0 / tau**2, -2.0 / tau]])
        b = np.array([0.0, 1.0 / tau**2])
        k = sigma * math.sqrt(tau)
        c = np.array([k, k * math.sqrt(3.0) * tau])
    return a, b, c


def rational_channel(gain: float, num: tuple, den: tuple) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """(a, b, c) of gain * sum(num[i] s^i) / sum(den[i] s^i), strictly proper, in controllable
    canonical form (the denominator made monic)."""
    n = len(den) - 1
    if len(num) > n:
        raise ValueError("rational_channel: the transfer function must be strictly proper")
    lead = den[n]
    a = np.zeros((n, n))
    a[:-1, 1:] = np.eye(n - 1)
    a[-1, :] = [-d / lead for d in den[:n]]
    b = np.zeros(n)
    b[-1] = 1.0
    c = np.zeros(n)
    c[:len(num)] = [gain * v / lead for v in num]
    return a, b, c


def von_karman_channel(axis: int, sigma: float, tau: float) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    if axis == 0:
        return rational_channel(sigma * math.sqrt(2.0 * tau), (1.0, 0.25 * tau),
                                (1.0, 1.357 * tau, 0.1987 * tau**2))
    return rational_channel(sigma * math.sqrt(tau), (1.0, 2.7478 * tau, 0.3398 * tau**2),
                            (1.0, 2.9958 * tau, 1.9754 * tau**2, 0.1539 * tau**3))


def low_altitude_scales(height_m: float) -> tuple[tuple[float, float, float], float]:
    """MIL-F-8785C low altitude: ((L_u, L_v, L_w) in m, sigma_w / sigma_u) at height_m."""
    h_ft = height_m / FT
    base = 0.177 + 0.000823 * h_ft
    l_uv = h_ft / base**1.2 * FT
    return (l_uv, l_uv, height_m), base**0.4


def stationary_covariance(ad: np.ndarray, bd: np.ndarray, dt: float) -> np.ndarray:
    """P = Ad P Ad^T + Bd Bd^T / dt: the filter's state covariance in steady state."""
    n = ad.shape[0]
    q = np.outer(bd, bd) / dt
    p = np.linalg.solve(np.eye(n * n) - np.kron(ad, ad), q.reshape(-1))
    p = p.reshape(n, n)
    return 0.5 * (p + p.T)


@njit(cache=True, error_model="numpy")
def filter_block(ad, bd, c, s, noise, col, scale, out):
    """out[k, col] = c . s_k, s_(k+1) = ad s_k + bd scale noise[k, col]; s is carried in place
    between blocks (noise and out are (n, 3), one column per channel)."""
    n = s.shape[0]
    tmp = np.empty(n)
    for k in range(noise.shape[0]):
        y = 0.0
        for i in range(n):
            y += c[i] * s[i]
        out[k, col] = y
        w = scale * noise[k, col]
        for i in range(n):
            acc = bd[i] * w
            for j in range(n):
                acc += ad[i, j] * s[j]
            tmp[i] = acc
        for i in range(n):
            s[i] = tmp[i]


class TurbulenceFilter:
    """Three channels (u, v, w) of one kind, seeded; block(n) gives the next n samples (n, 3).

    The filter starts in its stationary distribution (drawn first from the seed), so that a
    flight has turbulence from its first step; successive blocks continue one stream, so
    block(a) then block(b) equals block(a + b)."""

    def __init__(self, kind: str, sigma: tuple, length_m: tuple, airspeed_m_s: float, dt: float, seed: int):
        if kind not in KINDS:
            raise ValueError(f"turbulence kind {kind!r}: expected one of {', '.join(KINDS)}")
        channel = dryden_channel if kind == "dryden" else von_karman_channel
        self.rng = np.random.default_rng(seed)
        self.dt = dt
        self.channels = []
        for axis in range(3):
            a, b, c = channel(axis, float(sigma[axis]), float(length_m[axis]) / airspeed_m_s)
            ad, bd = discretise(a, b, dt)
            p = stationary_covariance(ad, bd, dt)
            jitter = 1e-12 * np.trace(p) * np.eye(len(bd))      # keeps Cholesky defined at rounding level
            s = np.linalg.cholesky(p + jitter) @ self.rng.standard_normal(len(bd))
            self.channels.append((ad, bd, c, s))

    def block(self, n: int) -> np.ndarray:
        # drawn step-major, (n, 3): the stream does not depend on how it is cut into blocks
        noise = self.rng.standard_normal((n, 3))
        out = np.empty((n, 3))
        for axis, (ad, bd, c, s) in enumerate(self.channels):
            filter_block(ad, bd, c, s, noise, axis, 1.0 / math.sqrt(self.dt), out)
        return out
