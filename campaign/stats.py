"""The statistics of a campaign's report: pure functions of numbers."""
from __future__ import annotations

import math

import numpy as np

Z95 = 1.959963984540054        # two-sided 95 %
MIN_FLIGHTS_CORRELATION = 10


def wilson(k: int, n: int, z: float = Z95) -> tuple[float, float]:
    """Wilson score interval of a success rate k/n (Wilson 1927): unlike the normal approximation
    it stays inside [0, 1] and is honest at k = n (with 100 of 100 the lower bound is ~0.963)."""
    if n == 0:
        return (0.0, 1.0)
    p = k / n
    den = 1.0 + z * z / n
    centre = (p + z * z / (2 * n)) / den
    half = z * math.sqrt(p * (1 - p) / n + z * z / (4 * n * n)) / den
    return (max(0.0, centre - half), min(1.0, centre + half))


def flights_for_lower_bound(rate: float, z: float = Z95) -> int:
    """The fewest flights, all successful, whose Wilson lower bound reaches rate."""
    n = 1
    while wilson(n, n, z)[0] < rate:
        n += 1
    return n


def ranks(x: np.ndarray) -> np.ndarray:
    """Ranks 1..n, ties getting their average rank."""
    x = np.asarray(x, dtype=float)
    order = np.argsort(x, kind="mergesort")
    r = np.empty(len(x))
    r[order] = np.arange(1, len(x) + 1)
    xs = x[order]
    i = 0
    while i < len(xs):
        j = i
        while j + 1 < len(xs) and xs[j + 1] == xs[i]:
            j += 1
        if j > i:
            r[order[i:j + 1]] = (i + j + 2) / 2.0
        i = j + 1
    return r


def spearman(x, y) -> float:
    """Spearman's rank correlation (Pearson's on the ranks); nan if either is constant or n < 3."""
    x, y = np.asarray(x, dtype=float), np.asarray(y, dtype=float)
    ok = np.isfinite(x) & np.isfinite(y)
    x, y = x[ok], y[ok]
    if len(x) < 3 or np.all(x == x[0]) or np.all(y == y[0]):
        return math.nan
    rx, ry = ranks(x), ranks(y)
    rx -= rx.mean()
    ry -= ry.mean()
    return float((rx @ ry) / math.sqrt((rx @ rx) * (ry @ ry)))


def spearman_p(rho: float, n: int) -> float:
    """Two-sided p-value of rho under independence (t approximation, n - 2 degrees of freedom;
    a normal tail for the t: fair from about 10 flights on; below that, nan)."""
    if not math.isfinite(rho) or n < MIN_FLIGHTS_CORRELATION:
        return math.nan
    if abs(rho) >= 1.0:
        return 0.0
    t = rho * math.sqrt((n - 2) / (1 - rho * rho))
    return math.erfc(abs(t) / math.sqrt(2.0))
