"""Wind and atmosphere scenarios: TOML files in scenarios/, loaded and validated (one job).

The API the campaigns build on (issue 14; formulas and cited numbers in docs/wind.md):

    sc = load_scenario("scenarios/melas_gusty.toml")   # -> Scenario (frozen, validated)
    sc2 = sc.with_overrides({"steady.speed_m_s": 12.0, "gusts.0.amplitude_m_s": 4.0,
                             "turbulence.intensity_scale": 1.5, "slope.local_time_h": 15.0})
    row = sc2.to_dict()                 # plain dict (str, float, int, lists): a result row's copy
    assert Scenario.from_dict(row) == sc2   # ... from which the flight is flown again
    RunConfig(scenario=sc2)             # sitl.closed_loop.run / run_sensed fly it
    vamex-sim --scenario FILE           # the lockstep process flies it

* load_scenario(path) and Scenario.from_dict(d) raise ScenarioError (a ValueError) naming the
  file and the dotted key: "scenarios/x.toml: gusts.0.length_m = -3.0 must be > 0".
  Unknown keys are refused (a typo must not fly a calm scenario).
* with_overrides(overrides): keys are dotted paths into the TOML ("section.key", or
  "gusts.<index>.key"); values are numbers (an integer field such as turbulence.seed takes an
  integral float). A key the schema does not know, or one in a section the scenario lacks
  ("slope.local_time_h" without [slope], "gusts.3..." with three gusts), raises a ValueError
  naming it. The result is validated as a file would be.
* to_dict() holds every field, defaults filled in, so that it round-trips through from_dict.

Sections (all optional; a scenario without any is calm):
  [steady]      speed_m_s at reference_height_m, direction_deg (heading the air moves TOWARDS:
                0 north, 90 east; the meteorological "from" direction is this + 180), profile =
                uniform | log (roughness_length_m) | power (exponent)
  [turbulence]  kind = dryden | von_karman, intensity (sigma_u / U at height_m),
                convective_sigma_m_s, intensity_scale, height_m, seed
  [[gusts]]     amplitude_m_s, length_m (d_m), start_s, direction_deg, elevation_deg, hold_m
  [slope]       upslope_m_s, downslope_m_s, upslope_direction_deg, local_time_h, peak_time_h
  [dust]        what dust does to the sensors: altimeter_dropout_probability,
                altimeter_max_range_m, flow_texture_loss_probability, flow_full_quality_height_m
  reference_airspeed_m_s (top level): the speed that turns gust and turbulence lengths into
                time; default hypot(mean wind at the reference height, 3 m/s maneuver speed).
"""
from __future__ import annotations

import math
import numbers
import tomllib
from dataclasses import MISSING, dataclass, field, fields, replace
from pathlib import Path

from .turbulence import KINDS as TURBULENCE_KINDS
from .wind_profile import KINDS as PROFILE_KINDS

ROOT = Path(__file__).resolve().parent.parent
SCENARIO_DIR = ROOT / "scenarios"


class ScenarioError(ValueError):
    pass


def _num(default=MISSING, lo=-math.inf, hi=math.inf, strict_lo=False, allow_inf=False):
    return field(default=default, metadata={"type": float, "lo": lo, "hi": hi, "strict_lo": strict_lo,
                                            "allow_inf": allow_inf})


def _int(default=0, lo=0, hi=2 ** 63 - 1):
    return field(default=default, metadata={"type": int, "lo": lo, "hi": hi})


def _choice(default, choices):
    return field(default=default, metadata={"type": str, "choices": tuple(choices)})


def _opt(lo=0.0, hi=math.inf, strict_lo=False):
    return field(default=None, metadata={"type": float, "lo": lo, "hi": hi, "strict_lo": strict_lo,
                                         "optional": True, "allow_inf": False})


@dataclass(frozen=True)
class Steady:
    speed_m_s: float = _num(0.0, lo=0.0)
    direction_deg: float = _num(0.0)
    reference_height_m: float = _num(10.0, lo=0.0, strict_lo=True)
    profile: str = _choice("uniform", PROFILE_KINDS)
    roughness_length_m: float = _num(0.01, lo=0.0, strict_lo=True)
    exponent: float = _num(0.14, lo=0.0, hi=1.0)

    def check(self, where):
        if self.profile == "log" and self.roughness_length_m >= self.reference_height_m:
            raise ScenarioError(f"{where}steady.roughness_length_m = {self.roughness_length_m} must be below "
                                f"steady.reference_height_m = {self.reference_height_m}")


@dataclass(frozen=True)
class Turbulence:
    kind: str = _choice("dryden", TURBULENCE_KINDS)
    intensity: float = _num(0.2, lo=0.0, hi=2.0)
    convective_sigma_m_s: float = _num(0.0, lo=0.0)
    intensity_scale: float = _num(1.0, lo=0.0)
    height_m: float = _num(10.0, lo=1.0, hi=300.0)      # MIL-F-8785C low-altitude forms: below 1000 ft
    seed: int = _int(0)


@dataclass(frozen=True)
class Gust:
    amplitude_m_s: float = _num()
    length_m: float = _num(lo=0.0, strict_lo=True)
    start_s: float = _num(lo=0.0)
    direction_deg: float = _num(0.0)
    elevation_deg: float = _num(0.0, lo=-90.0, hi=90.0)
    hold_m: float = _num(0.0, lo=0.0, allow_inf=True)


@dataclass(frozen=True)
class Slope:
    upslope_m_s: float = _num(lo=0.0)
    downslope_m_s: float = _num(lo=0.0)
    upslope_direction_deg: float = _num(270.0)
    local_time_h: float = _num(12.0, lo=0.0, hi=24.0)
    peak_time_h: float = _num(14.0, lo=0.0, hi=24.0)


@dataclass(frozen=True)
class Dust:
    altimeter_dropout_probability: float | None = _opt(hi=1.0)
    altimeter_max_range_m: float | None = _opt(strict_lo=True)
    flow_texture_loss_probability: float | None = _opt(hi=1.0)
    flow_full_quality_height_m: float | None = _opt(strict_lo=True)

    def sensor_overrides(self) -> dict:
        """{sensor name: {parameter field: value}} for simulator.sensors.suite.SensorSuite."""
        out: dict = {}
        for f in fields(self):
            v = getattr(self, f.name)
            if v is not None:
                sensor, key = DUST_FIELDS[f.name]
                out.setdefault(sensor, {})[key] = v
        return out


# dust key -> (sensor, field of its parameter dataclass in simulator/sensors/)
DUST_FIELDS = {
    "altimeter_dropout_probability": ("altimeter", "dropout_probability"),
    "altimeter_max_range_m": ("altimeter", "max_range_m"),
    "flow_texture_loss_probability": ("flow_camera", "texture_loss_probability"),
    "flow_full_quality_height_m": ("flow_camera", "full_quality_height_m"),
}
SECTIONS = {"steady": Steady, "turbulence": Turbulence, "slope": Slope, "dust": Dust}
TOP_KEYS = ("name", "description", "reference_airspeed_m_s", "gusts", *SECTIONS)


@dataclass(frozen=True)
class Scenario:
    name: str = "calm"
    description: str = ""
    steady: Steady = field(default_factory=Steady)
    turbulence: Turbulence | None = None
    gusts: tuple[Gust, ...] = ()
    slope: Slope | None = None
    dust: Dust | None = None
    reference_airspeed_m_s: float | None = None
    source: str = field(default="<dict>", compare=False)

    # --- the contract ----------------------------------------------------------------------
    @classmethod
    def from_dict(cls, d: dict, source: str = "<dict>") -> "Scenario":
        return _build(d, source)

    def to_dict(self) -> dict:
        out: dict = {"name": self.name, "description": self.description}
        if self.reference_airspeed_m_s is not None:
            out["reference_airspeed_m_s"] = self.reference_airspeed_m_s
        for name in SECTIONS:
            sec = getattr(self, name)
            if sec is not None:
                out[name] = {f.name: getattr(sec, f.name) for f in fields(sec) if getattr(sec, f.name) is not None}
        if self.gusts:
            out["gusts"] = [{f.name: getattr(g, f.name) for f in fields(g)} for g in self.gusts]
        return out

    def with_overrides(self, overrides: dict) -> "Scenario":
        d = self.to_dict()
        for key, value in overrides.items():
            _set_dotted(d, key, value, self)
        return _build(d, f"{self.source} (with overrides)")

    @property
    def calm(self) -> bool:
        return self.steady.speed_m_s == 0.0 and self.turbulence is None and not self.gusts and self.slope is None


# --- validation ------------------------------------------------------------------------------
def _value(raw, f, key: str, where: str):
    meta = f.metadata
    typ = meta["type"]
    if typ is str:
        if raw not in meta["choices"]:
            raise ScenarioError(f"{where}{key} = {raw!r} must be one of {', '.join(meta['choices'])}")
        return raw
    if isinstance(raw, bool) or not isinstance(raw, numbers.Real):
        raise ScenarioError(f"{where}{key} = {raw!r} must be a number")
    if typ is int:
        if not isinstance(raw, numbers.Integral) and not (math.isfinite(raw) and float(raw).is_integer()):
            raise ScenarioError(f"{where}{key} = {raw!r} must be an integer")
        v = int(raw)
        if not meta["lo"] <= v <= meta["hi"]:
            raise ScenarioError(f"{where}{key} = {v} must be in {meta['lo']}..{meta['hi']}")
        return v
    v = float(raw)
    if math.isnan(v) or (math.isinf(v) and not meta["allow_inf"]):
        raise ScenarioError(f"{where}{key} = {raw!r} must be a finite number")
    lo, hi = meta["lo"], meta["hi"]
    if (v <= lo if meta["strict_lo"] else v < lo) or v > hi:
        bound = (f"> {lo:g}" if meta["strict_lo"] else f">= {lo:g}") if v <= lo else f"<= {hi:g}"
        raise ScenarioError(f"{where}{key} = {v:g} must be {bound}")
    return v


def _section(cls, raw, prefix: str, where: str):
    if not isinstance(raw, dict):
        raise ScenarioError(f"{where}{prefix.rstrip('.')} must be a table")
    known = {f.name for f in fields(cls)}
    for k in raw:
        if k not in known:
            raise ScenarioError(f"{where}{prefix}{k}: unknown key (known: {', '.join(sorted(known))})")
    kw = {}
    for f in fields(cls):
        key = prefix + f.name
        if f.name in raw and not (f.metadata.get("optional") and raw[f.name] is None):
            kw[f.name] = _value(raw[f.name], f, key, where)
        elif f.default is MISSING:
            raise ScenarioError(f"{where}{key}: missing")
    obj = cls(**kw)
    if hasattr(obj, "check"):
        obj.check(where)
    return obj


def _build(d: dict, source: str) -> Scenario:
    where = f"{source}: "
    if not isinstance(d, dict):
        raise ScenarioError(f"{where}a scenario is a table of sections")
    for k in d:
        if k not in TOP_KEYS:
            raise ScenarioError(f"{where}{k}: unknown key (known: {', '.join(TOP_KEYS)})")
    kw = {}
    for k in ("name", "description"):
        if k in d:
            if not isinstance(d[k], str):
                raise ScenarioError(f"{where}{k} = {d[k]!r} must be a string")
            kw[k] = d[k]
    if d.get("reference_airspeed_m_s") is not None:
        f = field(metadata={"type": float, "lo": 0.0, "hi": math.inf, "strict_lo": True, "allow_inf": False})
        kw["reference_airspeed_m_s"] = _value(d["reference_airspeed_m_s"], f, "reference_airspeed_m_s", where)
    for name, cls in SECTIONS.items():
        if name in d:
            kw[name] = _section(cls, d[name], f"{name}.", where)
    gusts = d.get("gusts", [])
    if not isinstance(gusts, list):
        raise ScenarioError(f"{where}gusts must be an array of tables ([[gusts]])")
    kw["gusts"] = tuple(_section(Gust, g, f"gusts.{i}.", where) for i, g in enumerate(gusts))
    return Scenario(source=source, **kw)


def _set_dotted(d: dict, key: str, value, sc: Scenario) -> None:
    parts = key.split(".")
    err = f"override {key!r}"
    if len(parts) == 1:
        if key != "reference_airspeed_m_s":
            raise ValueError(f"{err}: unknown key (known at the top level: reference_airspeed_m_s)")
        d[key] = value
        return
    if parts[0] == "gusts":
        if len(parts) != 3 or not parts[1].isdigit():
            raise ValueError(f"{err}: unknown key (gusts take gusts.<index>.<key>)")
        i = int(parts[1])
        if i >= len(sc.gusts):
            raise ValueError(f"{err}: unknown key (the scenario has {len(sc.gusts)} gusts)")
        _check_field(Gust, parts[2], err)
        d["gusts"][i][parts[2]] = value
        return
    cls = SECTIONS.get(parts[0])
    if cls is None or len(parts) != 2:
        raise ValueError(f"{err}: unknown key (sections: gusts, {', '.join(SECTIONS)})")
    _check_field(cls, parts[1], err)
    if parts[0] not in d:
        if parts[0] != "steady":
            raise ValueError(f"{err}: unknown key (the scenario has no [{parts[0]}] section)")
        d["steady"] = {}
    d[parts[0]][parts[1]] = value


def _check_field(cls, name: str, err: str) -> None:
    known = [f.name for f in fields(cls)]
    if name not in known:
        raise ValueError(f"{err}: unknown key (known: {', '.join(known)})")


def load_scenario(path: str | Path) -> Scenario:
    """Read and validate a scenario file; a bare name is looked up in scenarios/ (NAME.toml)."""
    p = Path(path)
    if not p.exists() and not p.suffix and (SCENARIO_DIR / f"{p}.toml").exists():
        p = SCENARIO_DIR / f"{p}.toml"
    try:
        with open(p, "rb") as f:
            raw = tomllib.load(f)
    except FileNotFoundError:
        raise ScenarioError(f"{path}: no such scenario file") from None
    except OSError as exc:
        raise ScenarioError(f"{path}: {exc.strerror or exc}") from None
    except tomllib.TOMLDecodeError as exc:
        raise ScenarioError(f"{path}: not valid TOML: {exc}") from None
    sc = _build(raw, str(path))
    return sc if "name" in raw else replace(sc, name=p.stem)
