"""The dispersable inputs of a flight, by dotted name, and how each reaches the flight.

  vehicle.<table>.<key>[.<i>]  any number of the vehicle file (vehicles/vamex_hexrotor.toml), by its
                               own TOML path, e.g. vehicle.multicopter.mass_kg,
                               vehicle.multicopter.inertia_kg_m2.2, vehicle.rope.stiffness_N_m,
                               vehicle.balloon.volume_m3, vehicle.propulsion.pt1_time_constant_s,
                               vehicle.propulsion.thrust_coefficient, vehicle.initial.balloon_position_m.1.
                               The dispersed file is written out and read by load_vehicle, so it is
                               validated as every vehicle file is, and vamex-sim --vehicle reads the same.
  wind.<field>                 the steady wind and the Dryden turbulence of simulator/wind.py:
                               steady_n_m_s, steady_e_m_s, steady_d_m_s, or speed_m_s with toward_deg
                               (the horizontal wind's speed and the direction it blows towards, deg from
                               north towards east); turbulence (bool), sigma_u/v/w_m_s, length_u/v/w_m,
                               reference_airspeed_m_s, seed.
  flight.sensor_seed           the sensor suite's seed (flights on the estimator).
  scenario.<key>               a key of the wind scenario (Scenario.with_overrides).

The controller keeps its own nominal model (vehicles/controller.toml): a dispersed plant is model
uncertainty, as in a Monte Carlo campaign. The vehicle file has no CoG offset (the plant's rotor
forces act at the centre of mass) and no helium mass of its own (the plant derives the helium's
weight from the volume, eq. 44; balloon.mass_kg is the inertia of envelope plus helium, eq. 11).
"""
from __future__ import annotations

import math
from dataclasses import fields

from simulator.wind import WindConfig

PREFIXES = ("vehicle", "wind", "flight", "scenario")

# wind.<name> -> (WindConfig field, element index or None)
WIND_FIELDS = {
    "steady_n_m_s": ("steady_ned_m_s", 0), "steady_e_m_s": ("steady_ned_m_s", 1),
    "steady_d_m_s": ("steady_ned_m_s", 2),
    "sigma_u_m_s": ("sigma_m_s", 0), "sigma_v_m_s": ("sigma_m_s", 1), "sigma_w_m_s": ("sigma_m_s", 2),
    "length_u_m": ("length_m", 0), "length_v_m": ("length_m", 1), "length_w_m": ("length_m", 2),
    "reference_airspeed_m_s": ("reference_airspeed_m_s", None),
    "turbulence": ("turbulence", None), "seed": ("seed", None),
}
WIND_POLAR = ("speed_m_s", "toward_deg")
FLIGHT_FIELDS = ("sensor_seed",)


class InputError(ValueError):
    """An input name that names nothing, or a value that does not fit it."""


def wind_dict(cfg: WindConfig | None = None) -> dict:
    cfg = cfg or WindConfig()
    return {f.name: (list(getattr(cfg, f.name)) if isinstance(getattr(cfg, f.name), tuple)
                     else getattr(cfg, f.name)) for f in fields(WindConfig)}


def wind_config(d: dict) -> WindConfig:
    return WindConfig(**{k: (tuple(v) if isinstance(v, list) else v) for k, v in d.items()})


def _vehicle_slot(tree: dict, name: str):
    """(container, key) of vehicle.<path> in the vehicle tree; InputError if it names no number."""
    parts = name.split(".")[1:]
    node, key = tree, None
    for i, part in enumerate(parts):
        if isinstance(node, list):
            if not part.isdigit() or int(part) >= len(node):
                raise InputError(f"{name}: {'.'.join(parts[:i])} has {len(node)} elements, no {part!r}")
            part = int(part)
        elif not isinstance(node, dict) or part not in node:
            raise InputError(f"{name}: the vehicle file has no {'.'.join(parts[:i + 1])!r}")
        if i == len(parts) - 1:
            key = part
        else:
            node = node[part]
    v = node[key] if parts else None
    if isinstance(v, bool) or not isinstance(v, (int, float)):
        raise InputError(f"{name}: not a number in the vehicle file ({v!r}); give an element index "
                         "for a list, e.g. vehicle.multicopter.inertia_kg_m2.0")
    return node, key


def _scenario_value(scenario: dict, name: str):
    node = scenario
    parts = name.split(".")[1:]
    for i, part in enumerate(parts):
        if isinstance(node, list) and part.isdigit() and int(part) < len(node):
            node = node[int(part)]
        elif isinstance(node, dict) and part in node:
            node = node[part]
        else:
            raise InputError(f"{name}: the scenario has no {'.'.join(parts[:i + 1])!r}")
    return node


def nominal(name: str, vehicle_tree: dict, wind: dict, scenario: dict | None):
    """The value an input has when it is not dispersed (InputError if the name names nothing)."""
    prefix, _, rest = name.partition(".")
    if prefix == "vehicle":
        node, key = _vehicle_slot(vehicle_tree, name)
        return float(node[key])
    if prefix == "wind":
        if rest in WIND_FIELDS:
            f, i = WIND_FIELDS[rest]
            return wind[f] if i is None else float(wind[f][i])
        if rest in WIND_POLAR:
            n, e = wind["steady_ned_m_s"][0], wind["steady_ned_m_s"][1]
            return math.hypot(n, e) if rest == "speed_m_s" else math.degrees(math.atan2(e, n)) % 360.0
        raise InputError(f"{name}: no such wind input; known: {', '.join(list(WIND_FIELDS) + list(WIND_POLAR))}")
    if prefix == "flight":
        if rest in FLIGHT_FIELDS:
            return 0
        raise InputError(f"{name}: no such flight input; known: {', '.join(FLIGHT_FIELDS)}")
    if prefix == "scenario":
        if scenario is None:
            raise InputError(f"{name}: the campaign flies no scenario (campaign.scenario)")
        return _scenario_value(scenario, name)
    raise InputError(f"{name}: an input name starts with one of {', '.join(p + '.' for p in PREFIXES)}")


def _number(name: str, v) -> float:
    if isinstance(v, bool) or not isinstance(v, (int, float)) or not math.isfinite(float(v)):
        raise InputError(f"{name}: expected a finite number, got {v!r}")
    return float(v)


def apply(inputs: dict, vehicle_tree: dict, wind: dict) -> tuple[dict, dict, dict, dict]:
    """The flight's (vehicle tree, wind dict, flight options, scenario overrides) with inputs applied
    to copies of the bases. wind.speed_m_s / wind.toward_deg are applied after the components."""
    import copy
    tree = copy.deepcopy(vehicle_tree)
    w = copy.deepcopy(wind)
    opts: dict = {}
    scen: dict = {}
    polar = {}
    for name, v in inputs.items():
        prefix, _, rest = name.partition(".")
        if prefix == "vehicle":
            node, key = _vehicle_slot(tree, name)
            node[key] = _number(name, v)
        elif prefix == "wind" and rest in WIND_FIELDS:
            f, i = WIND_FIELDS[rest]
            if f == "turbulence":
                if not isinstance(v, bool):
                    raise InputError(f"{name}: expected true or false, got {v!r}")
                w[f] = v
            elif f == "seed":
                if isinstance(v, bool) or not isinstance(v, int):
                    raise InputError(f"{name}: expected an integer, got {v!r}")
                w[f] = v
            elif i is None:
                w[f] = _number(name, v)
            else:
                w[f][i] = _number(name, v)
        elif prefix == "wind" and rest in WIND_POLAR:
            polar[rest] = _number(name, v)
        elif prefix == "flight" and rest in FLIGHT_FIELDS:
            if isinstance(v, bool) or not isinstance(v, int):
                raise InputError(f"{name}: expected an integer, got {v!r}")
            opts[rest] = v
        elif prefix == "scenario":
            scen[rest] = v
        else:
            nominal(name, vehicle_tree, wind, {})   # raises naming it
            raise InputError(f"{name}: cannot be applied")
    if polar:
        n, e = w["steady_ned_m_s"][0], w["steady_ned_m_s"][1]
        speed = polar.get("speed_m_s", math.hypot(n, e))
        toward = math.radians(polar.get("toward_deg", math.degrees(math.atan2(e, n))))
        if speed < 0:
            raise InputError(f"wind.speed_m_s: must be >= 0, got {speed}")
        w["steady_ned_m_s"][0] = speed * math.cos(toward)
        w["steady_ned_m_s"][1] = speed * math.sin(toward)
    return tree, w, opts, scen
