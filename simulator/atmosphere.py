"""Martian standard atmosphere (paper Sect. 2.1, Tables 1-2, eqs. 6-7) and gravity (eq. 29).

Corrected per DESIGN.md erratum 1: temperature falls with height, T = T_ref - Gamma (H_G - H_ref),
p = p_ref (T/T_ref)^(eta/(eta-1)); the lower layer is H_G <= -1183 m. Each layer uses its own
reference values from the tables, so the model keeps the paper's small jump at the boundary
(0.16 K, 0.8 % in pressure, docs/errata.md); the vehicle flies 3.7 km below it. Below -5000 m the
lower layer is extrapolated.
"""
from numba import njit

from . import param_layout as P


@njit(cache=True, error_model="numpy")
def geopotential_height(h, r_m):
    """H_G = r_M h / (r_M + h), eq. (7)."""
    return r_m * h / (r_m + h)


@njit(cache=True, error_model="numpy")
def gravity(h, p):
    """g0 (H_G/h)^2 = g0 (r_M/(r_M+h))^2, eq. (29) in the form of erratum 2 (no 0/0 at h = 0)."""
    s = p[P.R_M] / (p[P.R_M] + h)
    return p[P.G0] * s * s


@njit(cache=True, error_model="numpy")
def atmosphere(h, p):
    """Temperature [K], pressure [Pa], density [kg/m^3] at geodetic height h [m]."""
    hg = geopotential_height(h, p[P.R_M])
    if hg <= p[P.H_BOUNDARY]:
        t_ref, p_ref, h_ref, lapse, expo = p[P.LO_T], p[P.LO_P], p[P.LO_H], p[P.LO_GAMMA], p[P.LO_EXP]
    else:
        t_ref, p_ref, h_ref, lapse, expo = p[P.UP_T], p[P.UP_P], p[P.UP_H], p[P.UP_GAMMA], p[P.UP_EXP]
    temp = t_ref - lapse * (hg - h_ref)
    pres = p_ref * (temp / t_ref) ** expo
    rho = pres / (p[P.R_GAS] * temp)
    return temp, pres, rho
