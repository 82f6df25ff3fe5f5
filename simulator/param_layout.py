"""Packs VehicleParams into one float vector for the compiled plant; names each slot once."""
import math

import numpy as np

from .params import VehicleParams

# Indices into the packed parameter vector (module-level ints are constants for numba).
G0, R_M, H0, R_GAS = 0, 1, 2, 3
# atmosphere: lower layer (Table 2), upper layer (Table 1)
LO_T, LO_P, LO_H, LO_GAMMA, LO_EXP = 4, 5, 6, 7, 8
UP_T, UP_P, UP_H, UP_GAMMA, UP_EXP = 9, 10, 11, 12, 13
H_BOUNDARY = 14
MASS, JX, JY, JZ = 15, 16, 17, 18
CDX, CDY, CDZ, S_REF = 19, 20, 21, 22
K_T_SHAPE, K_M_SHAPE = 23, 24          # pi r^4 C_T / 2 and pi r^5 C_n / 2 (times rho gives k_T, k_M)
J_ROTOR, T_PT1, W_MIN, W_MAX = 25, 26, 27, 28
ROTOR_X, ROTOR_Y, ROTOR_SPIN = 29, 35, 41   # 6 each
B_MASS, B_VOL, B_SURF, B_RHO_ENV, R_HE, B_CD, B_SREF = 47, 48, 49, 50, 51, 52, 53
L0, K_SP, D_DP = 54, 55, 56
MU_FR, K_N, C_N, N_LEGS, LEGS = 57, 58, 59, 60, 61   # legs: up to 8 x (x, y, z)
# switches (1 on, 0 off) used by tests that isolate effects
DRAG_ON, ROPE_DAMP_ON, CONTACT_ON, ROPE_ON = 85, 86, 87, 88
QUAT_GAIN = 89                          # norm-keeping gain of the quaternion kinematics [1/s]
LEG_REACH = 90                          # largest |leg| [m]: no leg can touch while z < -LEG_REACH
N_PARAMS = 91
MAX_LEGS = 8


def pack(vp: VehicleParams, *, drag=True, rope_damping=True, contact=True, rope=True,
         quat_gain=1.0) -> np.ndarray:
    p = np.zeros(N_PARAMS)
    p[G0], p[R_M] = vp.mars.g0_m_s2, vp.mars.r_mars_m
    p[H0], p[R_GAS] = vp.site.takeoff_height_m, vp.mars.gas_constant_J_kgK
    lo, up = vp.atmosphere_lower, vp.atmosphere_upper
    p[LO_T], p[LO_P], p[LO_H], p[LO_GAMMA] = lo.T_ref_K, lo.p_ref_Pa, lo.H_ref_m, lo.lapse_K_m
    p[LO_EXP] = lo.eta / (lo.eta - 1.0)
    p[UP_T], p[UP_P], p[UP_H], p[UP_GAMMA] = up.T_ref_K, up.p_ref_Pa, up.H_ref_m, up.lapse_K_m
    p[UP_EXP] = up.eta / (up.eta - 1.0)
    p[H_BOUNDARY] = lo.H_ref_m
    mc, pr = vp.multicopter, vp.propulsion
    p[MASS] = mc.mass_kg
    p[JX], p[JY], p[JZ] = mc.inertia_kg_m2
    p[CDX], p[CDY], p[CDZ] = mc.drag_coefficients
    p[S_REF] = mc.drag_area_m2
    p[K_T_SHAPE] = math.pi * pr.blade_radius_m ** 4 * pr.thrust_coefficient / 2.0   # eq. (36)
    p[K_M_SHAPE] = math.pi * pr.blade_radius_m ** 5 * pr.torque_coefficient / 2.0   # eq. (37)
    p[J_ROTOR], p[T_PT1] = pr.rotor_inertia_kg_m2, pr.pt1_time_constant_s
    p[W_MIN], p[W_MAX] = pr.rpm_min * math.pi / 30.0, pr.rpm_max * math.pi / 30.0
    for i, (az, spin) in enumerate(zip(mc.rotor_azimuth_deg, mc.rotor_spin)):
        # azimuth from x_B towards y_B (erratum 5: agrees with B_M of eq. 49)
        p[ROTOR_X + i] = mc.arm_length_m * math.cos(math.radians(az))
        p[ROTOR_Y + i] = mc.arm_length_m * math.sin(math.radians(az))
        p[ROTOR_SPIN + i] = spin
    b = vp.balloon
    p[B_MASS], p[B_VOL], p[B_SURF] = b.mass_kg, b.volume_m3, b.surface_m2
    p[B_RHO_ENV], p[R_HE] = b.envelope_areal_density_kg_m2, b.helium_gas_constant_J_kgK
    p[B_CD], p[B_SREF] = b.drag_coefficient, b.drag_area_m2
    p[L0], p[K_SP], p[D_DP] = vp.rope.rest_length_m, vp.rope.stiffness_N_m, vp.rope.damping_N_s_m
    c = vp.contact
    if len(c.legs_body_m) > MAX_LEGS:
        raise ValueError(f"at most {MAX_LEGS} landing legs supported")
    p[MU_FR], p[K_N], p[C_N], p[N_LEGS] = c.friction_N_s_m, c.normal_stiffness_N_m, c.normal_damping_N_s_m, len(c.legs_body_m)
    for i, leg in enumerate(c.legs_body_m):
        p[LEGS + 3 * i: LEGS + 3 * i + 3] = leg
    p[LEG_REACH] = max(math.sqrt(sum(v * v for v in leg)) for leg in c.legs_body_m)
    p[DRAG_ON], p[ROPE_DAMP_ON] = float(drag), float(rope_damping)
    p[CONTACT_ON], p[ROPE_ON] = float(contact), float(rope)
    p[QUAT_GAIN] = quat_gain
    return p
