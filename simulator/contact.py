"""Ground contact of the landing legs: viscous friction (30)-(33) and a normal force.

Eq. (32) has no normal force (erratum 6); each leg below the ground z = 0 gets a one-sided
spring-damper normal force F_n = max(0, k_n d + c_n d_dot) (d the penetration), so the vehicle
rests on the ground (static sink about 0.1 mm) and lifts off as soon as thrust exceeds weight.
The paper's viscous friction -mu_fr v_leg acts in the ground plane on each leg in contact.
"""
from numba import njit

from . import param_layout as P


@njit(cache=True, error_model="numpy")
def contact_forces(rx, ry, rz, vx, vy, vz, wx, wy, wz, R, p):
    """Sum of leg forces in I and their moment about R in B (R: row-major 9-tuple B -> I)."""
    fx = fy = fz = 0.0
    mx = my = mz = 0.0
    if p[P.CONTACT_ON] == 0.0 or rz + p[P.LEG_REACH] < 0.0:   # off, or every leg in the air
        return fx, fy, fz, mx, my, mz
    for i in range(int(p[P.N_LEGS])):
        lx = p[P.LEGS + 3 * i]
        ly = p[P.LEGS + 3 * i + 1]
        lz = p[P.LEGS + 3 * i + 2]
        depth = rz + R[6] * lx + R[7] * ly + R[8] * lz
        if depth <= 0.0:
            continue
        # leg velocity in B: omega x l, eq. (33)
        cx = wy * lz - wz * ly
        cy = wz * lx - wx * lz
        cz = wx * ly - wy * lx
        lvx = vx + R[0] * cx + R[1] * cy + R[2] * cz
        lvy = vy + R[3] * cx + R[4] * cy + R[5] * cz
        lvz = vz + R[6] * cx + R[7] * cy + R[8] * cz
        normal = p[P.K_N] * depth + p[P.C_N] * lvz
        if normal < 0.0:
            normal = 0.0
        gx = -p[P.MU_FR] * lvx
        gy = -p[P.MU_FR] * lvy
        gz = -normal
        fx += gx
        fy += gy
        fz += gz
        # moment l x (R^T F), eq. (31)
        bx = R[0] * gx + R[3] * gy + R[6] * gz
        by = R[1] * gx + R[4] * gy + R[7] * gz
        bz = R[2] * gx + R[5] * gy + R[8] * gz
        mx += ly * bz - lz * by
        my += lz * bx - lx * bz
        mz += lx * by - ly * bx
    return fx, fy, fz, mx, my, mz
