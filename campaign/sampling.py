"""Distributions and the draw of every flight's inputs, reproducible from the campaign's seed.

Every distribution maps a uniform u in (0, 1) to a value by its inverse CDF, so plain random
sampling and Latin hypercube sampling share one code path. The uniforms come from numpy's
generator seeded per (campaign seed, sample, input name): a flight's inputs do not depend on how
many flights the campaign has (random sampling), nor on which other inputs it disperses.
Latin hypercube: per input, the n samples fall one in each of n equal strata of u, in a seeded
random order (McKay, Beckman, Conover 1979).
"""
from __future__ import annotations

import math
import zlib
from dataclasses import dataclass
from statistics import NormalDist

import numpy as np

SAMPLINGS = ("random", "lhs")
_SEED_TAG = 0x5EED          # the stream of the flights' own seeds (turbulence, sensors)


@dataclass(frozen=True)
class Distribution:
    kind: str                       # normal | uniform | choice
    mean: float = 0.0               # normal
    sd: float = 0.0
    low: float = -math.inf          # uniform bounds; normal truncation
    high: float = math.inf
    values: tuple = ()              # choice
    weights: tuple = ()             # choice (empty: equal)

    def value(self, u: float):
        """The value at the quantile u in (0, 1)."""
        if self.kind == "uniform":
            return self.low + u * (self.high - self.low)
        if self.kind == "normal":
            if self.sd == 0.0:
                return self.mean
            nd = NormalDist(self.mean, self.sd)
            lo = nd.cdf(self.low) if math.isfinite(self.low) else 0.0
            hi = nd.cdf(self.high) if math.isfinite(self.high) else 1.0
            q = lo + u * (hi - lo)               # truncated: only the quantiles inside [low, high]
            return min(max(nd.inv_cdf(min(max(q, 1e-15), 1.0 - 1e-15)), self.low), self.high)
        if self.kind == "choice":
            w = np.asarray(self.weights or [1.0] * len(self.values), dtype=float)
            edges = np.cumsum(w) / w.sum()
            return self.values[min(int(np.searchsorted(edges, u, side="right")), len(self.values) - 1)]
        raise ValueError(f"unknown distribution {self.kind!r}")


def _name_key(name: str) -> int:
    return zlib.crc32(name.encode())


def uniforms(names: list[str], n: int, seed: int, sampling: str = "random") -> np.ndarray:
    """u[sample, input] in (0, 1)."""
    u = np.empty((n, len(names)))
    for j, name in enumerate(names):
        if sampling == "random":
            for i in range(n):
                u[i, j] = np.random.default_rng([seed, i, _name_key(name)]).random()
        elif sampling == "lhs":
            rng = np.random.default_rng([seed, _name_key(name), 1])
            u[:, j] = (rng.permutation(n) + rng.random(n)) / n
        else:
            raise ValueError(f"sampling must be one of {SAMPLINGS}, got {sampling!r}")
    return np.clip(u, 1e-12, 1.0 - 1e-12)


def flight_seed(seed: int, sample: int) -> int:
    """The seed of sample i's own random processes (turbulence, sensor noise): the same in every
    configuration, so that configurations are compared on the same draws."""
    return int(np.random.default_rng([seed, sample, _SEED_TAG]).integers(0, 2**31 - 1))


def draw(dispersions: dict[str, Distribution], n: int, seed: int, sampling: str = "random") -> list[dict]:
    """n input sets {name: value}, in the order of the dispersions."""
    names = list(dispersions)
    u = uniforms(names, n, seed, sampling)
    out = []
    for i in range(n):
        row = {}
        for j, name in enumerate(names):
            v = dispersions[name].value(float(u[i, j]))
            row[name] = v.item() if isinstance(v, np.generic) else v
        out.append(row)
    return out
