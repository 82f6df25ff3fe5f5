"""The campaign file (TOML) -> a validated CampaignSpec, and the list of its flights.

Every error names the file and the key. The format (docs/campaigns.md):

  [campaign]
  name = "digital8-dispersed"
  mission = "../missions/digital8.plan"       # paths relative to this file
  configurations = ["none", "pca", "tva"]
  samples = 100                               # dispersed draws, each flown in every configuration
  seed = 14                                   #   and at every sweep point
  sampling = "random"                         # or "lhs" (Latin hypercube)
  control_rate_hz = 250.0    t_end_s = 180.0    navigation = "truth"
  # optional: vehicle, controller, autopilot, scenario (files), log_rate_hz, gamma_record_hz, batch_size

  [wind]                                      # the base wind (simulator/wind.py WindConfig fields)
  steady_ned_m_s = [0.0, 0.0, 0.0]

  [dispersion]                                # input name (campaign/inputs.py) = distribution
  "vehicle.multicopter.mass_kg" = { dist = "normal", sd = 0.05 }          # mean: the nominal value
  "vehicle.rope.stiffness_N_m" = { dist = "uniform", low = 0.4, high = 0.6 }
  "wind.toward_deg" = { dist = "uniform", low = 0.0, high = 360.0 }
  "wind.turbulence" = { dist = "choice", values = [true, false], weights = [1, 3] }

  [[sweep]]                                   # optional: each sweep is a grid of its axes; the
  label = "steady"                            # campaign's points are all sweeps' points
  axes = { "wind.speed_m_s" = [0.0, 2.0, 4.0] }
"""
from __future__ import annotations

import hashlib
import itertools
import json
import math
from dataclasses import dataclass, field
from pathlib import Path

from protocol.tomlfile import read_toml
from sitl.closed_loop import DEFAULT_AUTOPILOT, DIGITAL8, ROOT
from simulator.params import DEFAULT_VEHICLE

from . import inputs as I
from .sampling import SAMPLINGS, Distribution, draw, flight_seed

CONFIGURATIONS = ("none", "pca", "tva")
NAVIGATIONS = ("truth", "estimator")
DEFAULT_CONTROLLER = ROOT / "vehicles" / "controller.toml"


class CampaignError(ValueError):
    """A campaign file that cannot be flown: names the file and the key."""


@dataclass(frozen=True)
class Sweep:
    label: str
    axes: tuple[tuple[str, tuple], ...]

    def points(self) -> list[dict]:
        names = [a for a, _ in self.axes]
        return [dict(zip(names, combo)) for combo in itertools.product(*(v for _, v in self.axes))]


@dataclass(frozen=True)
class CampaignSpec:
    path: str
    name: str
    mission: Path
    vehicle: Path
    controller: Path
    autopilot: Path
    scenario: Path | None
    configurations: tuple[str, ...]
    samples: int
    seed: int
    sampling: str
    control_rate_hz: float
    t_end_s: float
    navigation: str
    log_rate_hz: float
    gamma_record_hz: float
    batch_size: int | None
    wind: dict
    scenario_dict: dict | None = None                  # the scenario's Scenario.to_dict()
    dispersions: dict = field(default_factory=dict)    # name -> Distribution
    sweeps: tuple[Sweep, ...] = ()

    def points(self) -> list[tuple[str, dict]]:
        """(sweep label, {input: value}) of every sweep point; one unnamed point without sweeps."""
        if not self.sweeps:
            return [("", {})]
        return [(s.label, p) for s in self.sweeps for p in s.points()]

    def files(self) -> dict[str, str]:
        """The texts of the files a flight reads: stored with every row, so that the row alone
        replays the flight even after the files changed."""
        out = {"vehicle": self.vehicle.read_text(), "mission": self.mission.read_text(),
               "controller": self.controller.read_text(), "autopilot": self.autopilot.read_text()}
        if self.scenario is not None:
            out["scenario"] = self.scenario.read_text()
        return out

    def input_names(self) -> list[str]:
        names = list(self.dispersions)
        for s in self.sweeps:
            names += [a for a, _ in s.axes if a not in names]
        return names

    def digest(self) -> str:
        """Hash of everything that decides the flights (not the output options): a resume refuses
        parts written by another campaign."""
        d = {k: getattr(self, k) for k in ("name", "configurations", "samples", "seed", "sampling",
                                           "control_rate_hz", "t_end_s", "navigation", "log_rate_hz",
                                           "gamma_record_hz", "wind", "scenario_dict")}
        d["dispersions"] = {k: repr(v) for k, v in self.dispersions.items()}
        d["sweeps"] = [repr(s) for s in self.sweeps]
        d["files"] = self.files()
        return hashlib.sha256(json.dumps(d, sort_keys=True, default=str).encode()).hexdigest()[:16]

    def flights(self) -> list[dict]:
        """Every flight of the campaign, in a fixed order (point, sample, configuration), with its id,
        its inputs (dispersed and swept) and its seed."""
        draws = draw(self.dispersions, self.samples, self.seed, self.sampling)
        out = []
        for p, (label, point) in enumerate(self.points()):
            for s in range(self.samples):
                seed = flight_seed(self.seed, s)
                for mode in self.configurations:
                    out.append({"id": f"{mode}-p{p:02d}-s{s:05d}", "index": len(out), "mode": mode,
                                "point": p, "sweep": label, "swept": point, "sample": s,
                                "seed": seed, "inputs": {**draws[s], **point}})
        return out


class _Reader:
    def __init__(self, path: str, tree: dict):
        self.path, self.tree = path, tree

    def fail(self, key: str, why: str):
        raise CampaignError(f"{self.path}: key '{key}': {why}")

    def table(self, key: str, allowed: set[str], required: bool = True) -> dict:
        t = self.tree.get(key)
        if t is None:
            if required:
                self.fail(key, "missing table")
            return {}
        if not isinstance(t, dict):
            self.fail(key, f"expected a table, got {t!r}")
        for k in t:
            if k not in allowed:
                self.fail(f"{key}.{k}", f"unknown key (known: {', '.join(sorted(allowed))})")
        return t

    def number(self, t: dict, key: str, full: str, default=None, check=None, what=""):
        if key not in t:
            if default is None:
                self.fail(full, "missing")
            return default
        v = t[key]
        if isinstance(v, bool) or not isinstance(v, (int, float)) or not math.isfinite(float(v)):
            self.fail(full, f"expected a finite number, got {v!r}")
        if check is not None and not check(float(v)):
            self.fail(full, f"must be {what}, got {v!r}")
        return float(v)

    def integer(self, t: dict, key: str, full: str, default=None, minimum=0):
        if key not in t:
            if default is None:
                self.fail(full, "missing")
            return default
        v = t[key]
        if isinstance(v, bool) or not isinstance(v, int) or v < minimum:
            self.fail(full, f"expected an integer >= {minimum}, got {v!r}")
        return v

    def file(self, t: dict, key: str, full: str, default: Path | None) -> Path | None:
        if key not in t:
            return default
        v = t[key]
        if not isinstance(v, str):
            self.fail(full, f"expected a path, got {v!r}")
        p = Path(v)
        if not p.is_absolute():
            p = (Path(self.path).resolve().parent / p).resolve()
        if not p.is_file():
            self.fail(full, f"no such file: {p}")
        return p


CAMPAIGN_KEYS = {"name", "mission", "vehicle", "controller", "autopilot", "scenario", "configurations",
                 "samples", "seed", "sampling", "control_rate_hz", "t_end_s", "navigation", "log_rate_hz",
                 "gamma_record_hz", "batch_size"}
DIST_KEYS = {"normal": {"dist", "mean", "sd", "sd_rel", "low", "high"},
             "uniform": {"dist", "low", "high", "rel"},
             "choice": {"dist", "values", "weights"}}


def _distribution(r: _Reader, name: str, d, nominal) -> Distribution:
    full = f"dispersion.{json.dumps(name)}"
    if not isinstance(d, dict):
        r.fail(full, f"expected a table like {{ dist = \"normal\", sd = 0.1 }}, got {d!r}")
    kind = d.get("dist")
    if kind not in DIST_KEYS:
        r.fail(f"{full}.dist", f"expected one of {', '.join(DIST_KEYS)}, got {kind!r}")
    for k in d:
        if k not in DIST_KEYS[kind]:
            r.fail(f"{full}.{k}", f"unknown key for a {kind} distribution (known: {', '.join(sorted(DIST_KEYS[kind]))})")
    numeric = isinstance(nominal, (int, float)) and not isinstance(nominal, bool)
    if kind in ("normal", "uniform") and not numeric:
        r.fail(full, f"a {kind} distribution needs a numeric input; this one is {nominal!r} (use choice)")
    if kind == "normal":
        mean = r.number(d, "mean", f"{full}.mean", default=float(nominal))
        if ("sd" in d) == ("sd_rel" in d):
            r.fail(f"{full}.sd", "give exactly one of sd and sd_rel (a fraction of the mean)")
        sd = (r.number(d, "sd", f"{full}.sd", check=lambda x: x >= 0, what=">= 0") if "sd" in d else
              abs(mean) * r.number(d, "sd_rel", f"{full}.sd_rel", check=lambda x: x >= 0, what=">= 0"))
        low = r.number(d, "low", f"{full}.low", default=-math.inf)
        high = r.number(d, "high", f"{full}.high", default=math.inf)
        if not low < high:
            r.fail(f"{full}.high", f"must exceed low ({low})")
        return Distribution("normal", mean=mean, sd=sd, low=low, high=high)
    if kind == "uniform":
        if "rel" in d:
            if "low" in d or "high" in d:
                r.fail(f"{full}.rel", "give either rel (nominal +- rel * |nominal|) or low and high")
            rel = r.number(d, "rel", f"{full}.rel", check=lambda x: x >= 0, what=">= 0")
            low, high = float(nominal) - rel * abs(float(nominal)), float(nominal) + rel * abs(float(nominal))
        else:
            low = r.number(d, "low", f"{full}.low")
            high = r.number(d, "high", f"{full}.high")
        if not low <= high:
            r.fail(f"{full}.high", f"must be >= low ({low})")
        return Distribution("uniform", low=low, high=high)
    values = d.get("values")
    if not isinstance(values, list) or not values:
        r.fail(f"{full}.values", f"expected a non-empty list, got {values!r}")
    weights = d.get("weights", [])
    if weights:
        if (not isinstance(weights, list) or len(weights) != len(values)
                or any(isinstance(w, bool) or not isinstance(w, (int, float)) or not w >= 0 for w in weights)
                or not sum(weights) > 0):
            r.fail(f"{full}.weights", f"expected {len(values)} numbers >= 0 with a positive sum, got {weights!r}")
    return Distribution("choice", values=tuple(values), weights=tuple(float(w) for w in weights))


def load_campaign(path: str | Path) -> CampaignSpec:
    """Read and validate a campaign file; CampaignError names the file and the key."""
    path = str(path)
    r = _Reader(path, read_toml(path, CampaignError))
    for k in r.tree:
        if k not in ("campaign", "wind", "dispersion", "sweep"):
            r.fail(k, "unknown table (known: campaign, wind, dispersion, sweep)")
    c = r.table("campaign", CAMPAIGN_KEYS)
    name = c.get("name", Path(path).stem)
    if not isinstance(name, str) or not name:
        r.fail("campaign.name", f"expected a non-empty string, got {name!r}")
    configs = c.get("configurations", list(CONFIGURATIONS))
    if (not isinstance(configs, list) or not configs or any(m not in CONFIGURATIONS for m in configs)
            or len(set(configs)) != len(configs)):
        r.fail("campaign.configurations", f"expected distinct names out of {', '.join(CONFIGURATIONS)}, got {configs!r}")
    sampling = c.get("sampling", "random")
    if sampling not in SAMPLINGS:
        r.fail("campaign.sampling", f"expected one of {', '.join(SAMPLINGS)}, got {sampling!r}")
    navigation = c.get("navigation", "truth")
    if navigation not in NAVIGATIONS:
        r.fail("campaign.navigation", f"expected one of {', '.join(NAVIGATIONS)}, got {navigation!r}")
    rate = r.number(c, "control_rate_hz", "campaign.control_rate_hz", default=250.0,
                    check=lambda x: 100.0 <= x <= 1000.0 and round(1e6 / x) % 1000 == 0,
                    what="100..1000 Hz with a period of whole milliseconds")
    batch = c.get("batch_size")
    if batch is not None:
        batch = r.integer(c, "batch_size", "campaign.batch_size", minimum=1)
    scenario = r.file(c, "scenario", "campaign.scenario", None)
    scenario_dict = None
    if scenario is not None:
        from simulator.scenario import load_scenario
        try:
            scenario_dict = load_scenario(scenario).to_dict()
        except ValueError as e:
            r.fail("campaign.scenario", str(e))
        if "wind" in r.tree:
            r.fail("wind", "the campaign flies a scenario (campaign.scenario): its wind is the scenario's")
    spec = dict(
        path=path, name=name,
        mission=r.file(c, "mission", "campaign.mission", DIGITAL8),
        vehicle=r.file(c, "vehicle", "campaign.vehicle", DEFAULT_VEHICLE),
        controller=r.file(c, "controller", "campaign.controller", DEFAULT_CONTROLLER),
        autopilot=r.file(c, "autopilot", "campaign.autopilot", DEFAULT_AUTOPILOT),
        scenario=scenario,
        configurations=tuple(configs),
        samples=r.integer(c, "samples", "campaign.samples", minimum=1),
        seed=r.integer(c, "seed", "campaign.seed"),
        sampling=sampling,
        control_rate_hz=rate,
        t_end_s=r.number(c, "t_end_s", "campaign.t_end_s", default=180.0, check=lambda x: x > 0, what="> 0"),
        navigation=navigation,
        log_rate_hz=r.number(c, "log_rate_hz", "campaign.log_rate_hz", default=100.0,
                             check=lambda x: 0 < x <= rate, what=f"in (0, control_rate_hz = {rate:g}]"),
        gamma_record_hz=r.number(c, "gamma_record_hz", "campaign.gamma_record_hz", default=2.0,
                                 check=lambda x: x > 0, what="> 0"),
        batch_size=batch,
    )
    # the base wind
    w = r.table("wind", {f for f in I.wind_dict()}, required=False)
    try:
        wind = I.wind_dict(I.wind_config({**I.wind_dict(), **w}))
    except (TypeError, ValueError) as e:
        r.fail("wind", str(e))
    # the dispersed inputs, named and checked against the bases
    vehicle_tree = read_toml(spec["vehicle"], CampaignError)
    disp_raw = r.tree.get("dispersion", {})
    if not isinstance(disp_raw, dict):
        r.fail("dispersion", f"expected a table of input = distribution, got {disp_raw!r}")
    dispersions = {}
    for name, d in disp_raw.items():
        try:
            nominal = I.nominal(name, vehicle_tree, wind, scenario_dict)
        except I.InputError as e:
            r.fail(f"dispersion.{json.dumps(name)}", str(e))
        dispersions[name] = _distribution(r, name, d, nominal)
    sweeps = []
    raw = r.tree.get("sweep", [])
    if not isinstance(raw, list):
        r.fail("sweep", "expected [[sweep]] tables")
    for i, s in enumerate(raw):
        key = f"sweep[{i}]"
        if not isinstance(s, dict):
            r.fail(key, "expected a table")
        for k in s:
            if k not in ("label", "axes"):
                r.fail(f"{key}.{k}", "unknown key (known: axes, label)")
        label = s.get("label", f"sweep{i}")
        axes = s.get("axes")
        if not isinstance(axes, dict) or not axes:
            r.fail(f"{key}.axes", "expected a table of input = [values]")
        ax = []
        for name, values in axes.items():
            full = f"{key}.axes.{json.dumps(name)}"
            try:
                I.nominal(name, vehicle_tree, wind, scenario_dict)
            except I.InputError as e:
                r.fail(full, str(e))
            if name in dispersions:
                r.fail(full, "is dispersed too: an input is either dispersed or swept")
            if not isinstance(values, list) or not values:
                r.fail(full, f"expected a non-empty list of values, got {values!r}")
            ax.append((name, tuple(values)))
        sweeps.append(Sweep(str(label), tuple(ax)))
    cs = CampaignSpec(wind=wind, scenario_dict=scenario_dict, dispersions=dispersions, sweeps=tuple(sweeps), **spec)
    _check_values(r, cs, vehicle_tree)
    return cs


def _check_values(r: _Reader, cs: CampaignSpec, vehicle_tree: dict) -> None:
    """Every value a distribution or a sweep can give must fit its input (type, not physics: a
    non-physical vehicle is the flight's own error row)."""
    probes = {n: [d.value(0.5)] + list(d.values) for n, d in cs.dispersions.items()}
    for s in cs.sweeps:
        for n, vs in s.axes:
            probes[n] = list(vs)
    for n, vs in probes.items():
        where = f"dispersion.{json.dumps(n)}" if n in cs.dispersions else "sweep"
        if cs.scenario_dict is not None and n.startswith("wind."):
            r.fail(where, f"{n}: the campaign flies a scenario; disperse its wind as scenario.<key>")
        for v in vs:
            try:
                _, _, _, scen = I.apply({n: v}, vehicle_tree, cs.wind)
                if scen:
                    if cs.scenario_dict is None:
                        raise I.InputError(f"{n}: the campaign flies no scenario (campaign.scenario)")
                    from simulator.scenario import Scenario
                    Scenario.from_dict(cs.scenario_dict).with_overrides(scen)
            except ValueError as e:                # InputError, and the scenario's own refusal
                r.fail(where, str(e))
