"""Martian standard atmosphere (Tables 1-2, eqs. 6-7) and gravity (eq. 29), DESIGN.md errata 1-2."""
import math

import pytest

from simulator import param_layout as P
from simulator.atmosphere import atmosphere, geopotential_height, gravity
from simulator.params import load_vehicle


@pytest.fixture(scope="module")
def vp():
    return load_vehicle()


@pytest.fixture(scope="module")
def p(vp):
    return P.pack(vp)


def test_design_point(p):
    T, pres, rho = atmosphere(-4907.0, p)
    assert T == pytest.approx(232.2, abs=0.1)
    assert pres == pytest.approx(862.0, rel=2e-3)
    assert rho == pytest.approx(0.01939, rel=2e-3)


@pytest.mark.parametrize("layer", ["lower", "upper"])
def test_lapse_rate_matches_polytropic_exponent(vp, layer):
    """Gamma = g0/R_Mars (eta-1)/eta must hold for both layers of the tables."""
    lay = getattr(vp, f"atmosphere_{layer}")
    gamma = vp.mars.g0_m_s2 / vp.mars.gas_constant_J_kgK * (lay.eta - 1.0) / lay.eta
    assert gamma == pytest.approx(lay.lapse_K_m, rel=2e-3)


def test_temperature_falls_with_height_in_both_layers(p):
    for h in (-4900.0, -3000.0, 0.0, 3000.0):
        assert atmosphere(h + 10.0, p)[0] < atmosphere(h, p)[0]


def test_barometric_equation_holds(p):
    """dp/dH_G = -g0 p / (R T), eq. (6), by central difference inside each layer (to the
    tables' own consistency of Gamma and eta, about 1e-4)."""
    r_m = p[P.R_M]
    for h in (-4900.0, 2000.0):
        dh = 0.5
        hg1, hg2 = geopotential_height(h - dh, r_m), geopotential_height(h + dh, r_m)
        p1, p2 = atmosphere(h - dh, p)[1], atmosphere(h + dh, p)[1]
        T, pres, _ = atmosphere(h, p)
        assert (p2 - p1) / (hg2 - hg1) == pytest.approx(-p[P.G0] * pres / (p[P.R_GAS] * T), rel=2e-3)


def test_layer_boundary_jump_is_small_and_kept(p):
    """The tables' reference values leave a jump at H_G = -1183 m; the model keeps it (docs/errata.md)."""
    r_m = p[P.R_M]
    hb = -1183.0
    h_below = r_m * hb / (r_m - hb)              # geodetic height of H_G = -1183 m
    T_lo, p_lo, _ = atmosphere(h_below, p)
    T_up, p_up, _ = atmosphere(h_below + 1e-6, p)
    assert T_lo == pytest.approx(221.04, abs=1e-3)   # Table 2 reference value
    assert 0.05 < abs(T_lo - T_up) < 0.25
    assert 0.002 < abs(p_lo - p_up) / p_lo < 0.01


def test_gravity_at_depth(p):
    g = gravity(-4906.0, p)
    assert g == pytest.approx(3.717 * (3394.6 / (3394.6 - 4.906)) ** 2, rel=1e-12)
    assert g > 3.717
    assert gravity(0.0, p) == 3.717            # no 0/0 at h = 0 (erratum 2)
    assert geopotential_height(0.0, p[P.R_M]) == 0.0
    assert math.isfinite(gravity(1e-9, p))
