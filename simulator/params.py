"""Vehicle parameter file (vehicles/*.toml) -> frozen, validated dataclasses.

Every error names the file and the dotted key, so a bad file is fixed in one look.
"""
from __future__ import annotations

import math
from dataclasses import dataclass
from pathlib import Path

from protocol.tomlfile import read_toml

DEFAULT_VEHICLE = Path(__file__).resolve().parent.parent / "vehicles" / "vamex_hexrotor.toml"


class ParameterError(ValueError):
    """A parameter file is missing a key, has a wrong type or a non-physical value."""


@dataclass(frozen=True)
class Site:
    latitude_deg: float
    longitude_deg: float
    takeoff_height_m: float


@dataclass(frozen=True)
class Mars:
    g0_m_s2: float
    r_mars_m: float
    semi_major_axis_m: float
    eccentricity_sq: float
    gas_constant_J_kgK: float


@dataclass(frozen=True)
class AtmosphereLayer:
    T_ref_K: float
    p_ref_Pa: float
    H_ref_m: float
    lapse_K_m: float
    eta: float
    mu_ref_Ns_m2: float
    sigma_Ns_kg3: float


@dataclass(frozen=True)
class Multicopter:
    mass_kg: float
    inertia_kg_m2: tuple[float, float, float]
    arm_length_m: float
    rotor_azimuth_deg: tuple[float, ...]
    rotor_spin: tuple[int, ...]
    drag_coefficients: tuple[float, float, float]
    drag_area_m2: float


@dataclass(frozen=True)
class Propulsion:
    thrust_coefficient: float
    torque_coefficient: float
    blade_radius_m: float
    rotor_inertia_kg_m2: float
    pt1_time_constant_s: float
    rpm_min: float
    rpm_max: float
    k_T_N_s2: float
    k_M_Nm_s2: float


@dataclass(frozen=True)
class Balloon:
    mass_kg: float
    volume_m3: float
    surface_m2: float
    envelope_areal_density_kg_m2: float
    helium_gas_constant_J_kgK: float
    drag_coefficient: float
    drag_area_m2: float


@dataclass(frozen=True)
class Rope:
    rest_length_m: float
    stiffness_N_m: float
    damping_N_s_m: float


@dataclass(frozen=True)
class Contact:
    friction_N_s_m: float
    legs_body_m: tuple[tuple[float, float, float], ...]
    normal_stiffness_N_m: float
    normal_damping_N_s_m: float


@dataclass(frozen=True)
class Initial:
    vehicle_position_m: tuple[float, float, float]
    balloon_position_m: tuple[float, float, float]


@dataclass(frozen=True)
class VehicleParams:
    source: str
    site: Site
    mars: Mars
    atmosphere_upper: AtmosphereLayer
    upper_top_m: float
    atmosphere_lower: AtmosphereLayer
    multicopter: Multicopter
    propulsion: Propulsion
    balloon: Balloon
    rope: Rope
    contact: Contact
    initial: Initial


# --- checks -------------------------------------------------------------------------------

def _positive(x):
    return x > 0.0


def _nonneg(x):
    return x >= 0.0


def _any(_x):
    return True


class _Reader:
    """Reads typed values out of the TOML tree, naming file and key in every error."""

    def __init__(self, path: str, tree: dict):
        self.path = path
        self.tree = tree

    def _fail(self, key: str, why: str):
        raise ParameterError(f"{self.path}: key '{key}': {why}")

    def _get(self, key: str):
        node = self.tree
        for part in key.split("."):
            if not isinstance(node, dict) or part not in node:
                self._fail(key, "missing")
            node = node[part]
        return node

    def number(self, key: str, check=_any, what: str = "") -> float:
        v = self._get(key)
        if isinstance(v, bool) or not isinstance(v, (int, float)):
            self._fail(key, f"expected a number, got {type(v).__name__} {v!r}")
        v = float(v)
        if not math.isfinite(v):
            self._fail(key, f"not finite: {v!r}")
        if not check(v):
            self._fail(key, f"non-physical value {v!r}" + (f" (must be {what})" if what else ""))
        return v

    def vector(self, key: str, n: int, check=_any, what: str = "") -> tuple[float, ...]:
        v = self._get(key)
        if not isinstance(v, list) or len(v) != n:
            self._fail(key, f"expected a list of {n} numbers, got {v!r}")
        out = []
        for i, x in enumerate(v):
            if isinstance(x, bool) or not isinstance(x, (int, float)) or not math.isfinite(float(x)):
                self._fail(f"{key}[{i}]", f"expected a finite number, got {x!r}")
            if not check(float(x)):
                self._fail(f"{key}[{i}]", f"non-physical value {x!r}" + (f" (must be {what})" if what else ""))
            out.append(float(x))
        return tuple(out)

    def layer(self, key: str) -> AtmosphereLayer:
        return AtmosphereLayer(
            T_ref_K=self.number(f"{key}.T_ref_K", _positive, "> 0"),
            p_ref_Pa=self.number(f"{key}.p_ref_Pa", _positive, "> 0"),
            H_ref_m=self.number(f"{key}.H_ref_m"),
            lapse_K_m=self.number(f"{key}.lapse_K_m", _nonneg, ">= 0"),
            eta=self.number(f"{key}.eta", lambda x: x > 1.0, "> 1 (polytropic)"),
            mu_ref_Ns_m2=self.number(f"{key}.mu_ref_Ns_m2", _positive, "> 0"),
            sigma_Ns_kg3=self.number(f"{key}.sigma_Ns_kg3"),
        )


def load_vehicle(path: str | Path = DEFAULT_VEHICLE) -> VehicleParams:
    """Load and validate a vehicle file; raises ParameterError naming file and key."""
    path = str(path)
    r = _Reader(path, read_toml(path, ParameterError))

    n_rotors = 6
    spin = r.vector("multicopter.rotor_spin", n_rotors, lambda x: x in (1.0, -1.0), "+1 or -1")
    legs_raw = r._get("contact.legs_body_m")
    if not isinstance(legs_raw, list) or len(legs_raw) < 3:
        r._fail("contact.legs_body_m", "expected a list of at least 3 [x, y, z] points")
    legs = tuple(_leg(r, legs_raw, i) for i in range(len(legs_raw)))

    vp = VehicleParams(
        source=path,
        site=Site(
            latitude_deg=r.number("site.latitude_deg", lambda x: -90 <= x <= 90, "in [-90, 90]"),
            longitude_deg=r.number("site.longitude_deg", lambda x: -180 <= x <= 180, "in [-180, 180]"),
            takeoff_height_m=r.number("site.takeoff_height_m"),
        ),
        mars=Mars(
            g0_m_s2=r.number("mars.g0_m_s2", _positive, "> 0"),
            r_mars_m=r.number("mars.r_mars_m", _positive, "> 0"),
            semi_major_axis_m=r.number("mars.semi_major_axis_m", _positive, "> 0"),
            eccentricity_sq=r.number("mars.eccentricity_sq", lambda x: 0 <= x < 1, "in [0, 1)"),
            gas_constant_J_kgK=r.number("mars.gas_constant_J_kgK", _positive, "> 0"),
        ),
        atmosphere_upper=r.layer("atmosphere.upper"),
        upper_top_m=r.number("atmosphere.upper.H_top_m"),
        atmosphere_lower=r.layer("atmosphere.lower"),
        multicopter=Multicopter(
            mass_kg=r.number("multicopter.mass_kg", _positive, "> 0"),
            inertia_kg_m2=r.vector("multicopter.inertia_kg_m2", 3, _positive, "> 0"),
            arm_length_m=r.number("multicopter.arm_length_m", _positive, "> 0"),
            rotor_azimuth_deg=r.vector("multicopter.rotor_azimuth_deg", n_rotors),
            rotor_spin=tuple(int(s) for s in spin),
            drag_coefficients=r.vector("multicopter.drag_coefficients", 3, lambda x: x <= 0,
                                       "<= 0 (drag opposes motion, eq. 41)"),
            drag_area_m2=r.number("multicopter.drag_area_m2", _nonneg, ">= 0"),
        ),
        propulsion=Propulsion(
            thrust_coefficient=r.number("propulsion.thrust_coefficient", _positive, "> 0"),
            torque_coefficient=r.number("propulsion.torque_coefficient", _positive, "> 0"),
            blade_radius_m=r.number("propulsion.blade_radius_m", _positive, "> 0"),
            rotor_inertia_kg_m2=r.number("propulsion.rotor_inertia_kg_m2", _nonneg, ">= 0"),
            pt1_time_constant_s=r.number("propulsion.pt1_time_constant_s", _positive, "> 0"),
            rpm_min=r.number("propulsion.rpm_min", _nonneg, ">= 0"),
            rpm_max=r.number("propulsion.rpm_max", _positive, "> 0"),
            k_T_N_s2=r.number("propulsion.k_T_N_s2", _positive, "> 0"),
            k_M_Nm_s2=r.number("propulsion.k_M_Nm_s2", _positive, "> 0"),
        ),
        balloon=Balloon(
            mass_kg=r.number("balloon.mass_kg", _positive, "> 0"),
            volume_m3=r.number("balloon.volume_m3", _positive, "> 0"),
            surface_m2=r.number("balloon.surface_m2", _positive, "> 0"),
            envelope_areal_density_kg_m2=r.number("balloon.envelope_areal_density_kg_m2", _nonneg, ">= 0"),
            helium_gas_constant_J_kgK=r.number("balloon.helium_gas_constant_J_kgK", _positive, "> 0"),
            drag_coefficient=r.number("balloon.drag_coefficient", lambda x: x <= 0, "<= 0 (eq. 45)"),
            drag_area_m2=r.number("balloon.drag_area_m2", _nonneg, ">= 0"),
        ),
        rope=Rope(
            rest_length_m=r.number("rope.rest_length_m", _positive, "> 0"),
            stiffness_N_m=r.number("rope.stiffness_N_m", _nonneg, ">= 0"),
            damping_N_s_m=r.number("rope.damping_N_s_m", _nonneg, ">= 0"),
        ),
        contact=Contact(
            friction_N_s_m=r.number("contact.friction_N_s_m", _nonneg, ">= 0"),
            legs_body_m=legs,
            normal_stiffness_N_m=r.number("contact.normal_stiffness_N_m", _positive, "> 0"),
            normal_damping_N_s_m=r.number("contact.normal_damping_N_s_m", _nonneg, ">= 0"),
        ),
        initial=Initial(
            vehicle_position_m=r.vector("initial.vehicle_position_m", 3),
            balloon_position_m=r.vector("initial.balloon_position_m", 3),
        ),
    )
    if vp.propulsion.rpm_max <= vp.propulsion.rpm_min:
        r._fail("propulsion.rpm_max", "must exceed propulsion.rpm_min")
    if vp.upper_top_m <= vp.atmosphere_lower.H_ref_m:
        r._fail("atmosphere.upper.H_top_m", "must lie above atmosphere.lower.H_ref_m")
    return vp


def _leg(r: _Reader, legs_raw: list, i: int) -> tuple[float, float, float]:
    key = f"contact.legs_body_m[{i}]"
    leg = legs_raw[i]
    if not isinstance(leg, list) or len(leg) != 3:
        r._fail(key, f"expected [x, y, z], got {leg!r}")
    for x in leg:
        if isinstance(x, bool) or not isinstance(x, (int, float)) or not math.isfinite(float(x)):
            r._fail(key, f"expected finite numbers, got {leg!r}")
    return (float(leg[0]), float(leg[1]), float(leg[2]))
