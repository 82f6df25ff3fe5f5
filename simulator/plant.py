"""The 9-DoF multibody plant of paper Sect. 2 as a pure, compiled function of state, input, params.

x (25, simulator/state_layout.py), u_c (6) = commanded omega_c,i^2 [rad^2/s^2] (eq. 1), wind (3)
in NED [m/s] acting on both bodies, or (6): the vehicle's wind, then the balloon's (docs/wind.md), p = param_layout.pack(VehicleParams). The paper's EoM (8) are written in B with
Euler angles; we integrate the same Newton-Euler equations with the velocity in I and a
quaternion (no singularity, Sect. 2.2), and the heights of eqs. (10) and (12) follow from the
position: h = h_0 - z (flat, non-rotating Mars, as the paper assumes).
"""
import math

import numpy as np
from numba import njit

from protocol.rotation import dcm_normalised, dcm_tuple, rope_angles

from . import param_layout as P
from . import state_layout as S
from .atmosphere import atmosphere, gravity
from .balloon import net_lift
from .contact import contact_forces
from .params import VehicleParams
from .propulsion import forces_moments, rotor_command, rotor_speed_rate
from .rope import rope_tension


@njit(cache=True, error_model="numpy")
def rotor_commands_into(u_c, p, w_cmd):
    """omega_c,i from the squared commands u_c, eq. (40); done once per held input."""
    for i in range(6):
        w_cmd[i] = rotor_command(u_c[i], p)


@njit(cache=True, error_model="numpy")
def derivative_into(x, w_cmd, wind, p, out, scratch):
    """Write dx/dt into out for rotor speed commands w_cmd (rad/s, from rotor_commands_into).

    scratch is a float array of at least 15, so the hot path allocates nothing.
    """
    q0, q1, q2, q3 = x[S.Q], x[S.Q + 1], x[S.Q + 2], x[S.Q + 3]
    qn2 = q0 * q0 + q1 * q1 + q2 * q2 + q3 * q3
    inv = 1.0 / math.sqrt(qn2)
    R = dcm_tuple(q0 * inv, q1 * inv, q2 * inv, q3 * inv)   # rotation of the normalised q
    rx, ry, rz = x[S.R], x[S.R + 1], x[S.R + 2]
    vx, vy, vz = x[S.V], x[S.V + 1], x[S.V + 2]
    wx, wy, wz = x[S.W], x[S.W + 1], x[S.W + 2]

    # environment at the vehicle, eqs. (6)-(7), (29)
    h = p[P.H0] - rz
    _, _, rho = atmosphere(h, p)
    g = gravity(h, p)

    # actuators, eqs. (39)-(40)
    rotor_wdot = scratch[9:15]
    for i in range(6):
        rotor_wdot[i] = rotor_speed_rate(w_cmd[i], x[S.ROTOR + i], p)
        out[S.ROTOR + i] = rotor_wdot[i]
    fbz, mx, my, mz = forces_moments(x[S.ROTOR:S.ROTOR + 6], rotor_wdot, wx, wy, rho, p)

    # body drag, eq. (41), with the aerodynamic velocity v - wind
    fbx = 0.0
    fby = 0.0
    if p[P.DRAG_ON] != 0.0:
        ax, ay, az = vx - wind[0], vy - wind[1], vz - wind[2]
        abx = R[0] * ax + R[3] * ay + R[6] * az
        aby = R[1] * ax + R[4] * ay + R[7] * az
        abz = R[2] * ax + R[5] * ay + R[8] * az
        q_dyn = 0.5 * rho * p[P.S_REF] * math.sqrt(abx * abx + aby * aby + abz * abz)
        fbx += q_dyn * p[P.CDX] * abx
        fby += q_dyn * p[P.CDY] * aby
        fbz += q_dyn * p[P.CDZ] * abz

    # ground contact, eqs. (30)-(33) plus a normal force (erratum 6)
    cfx, cfy, cfz, cmx, cmy, cmz = contact_forces(rx, ry, rz, vx, vy, vz, wx, wy, wz, R, p)
    mx += cmx
    my += cmy
    mz += cmz

    # rope, eqs. (13)-(26): tension along e = (Q - R)/|Q - R| on R, opposite on Q
    dx, dy, dz = x[S.RB] - rx, x[S.RB + 1] - ry, x[S.RB + 2] - rz
    dvx, dvy, dvz = x[S.VB] - vx, x[S.VB + 1] - vy, x[S.VB + 2] - vz
    tension, _, ex, ey, ez = rope_tension(dx, dy, dz, dvx, dvy, dvz, p)

    # vehicle translation (Newton in I): gravity (29) + B forces rotated + contact + rope
    m = p[P.MASS]
    out[S.R] = vx
    out[S.R + 1] = vy
    out[S.R + 2] = vz
    out[S.V] = (R[0] * fbx + R[1] * fby + R[2] * fbz + cfx + tension * ex) / m
    out[S.V + 1] = (R[3] * fbx + R[4] * fby + R[5] * fbz + cfy + tension * ey) / m
    out[S.V + 2] = (R[6] * fbx + R[7] * fby + R[8] * fbz + cfz + tension * ez) / m + g

    # attitude kinematics: q_dot = 1/2 q (x) (0, omega), plus a norm-keeping term
    k = p[P.QUAT_GAIN] * (1.0 - qn2)
    out[S.Q] = 0.5 * (-q1 * wx - q2 * wy - q3 * wz) + k * q0
    out[S.Q + 1] = 0.5 * (q0 * wx + q2 * wz - q3 * wy) + k * q1
    out[S.Q + 2] = 0.5 * (q0 * wy - q1 * wz + q3 * wx) + k * q2
    out[S.Q + 3] = 0.5 * (q0 * wz + q1 * wy - q2 * wx) + k * q3

    # rotation, eq. (8): J w_dot = M - w x J w
    jx, jy, jz = p[P.JX], p[P.JY], p[P.JZ]
    out[S.W] = (mx - (wy * jz * wz - wz * jy * wy)) / jx
    out[S.W + 1] = (my - (wz * jx * wx - wx * jz * wz)) / jy
    out[S.W + 2] = (mz - (wx * jy * wy - wy * jx * wx)) / jz

    # balloon, eqs. (11), (42)-(45), environment at the balloon's own height (eq. 12)
    hq = p[P.H0] - x[S.RB + 2]
    tq, pq, rhoq = atmosphere(hq, p)
    gq = gravity(hq, p)
    lift = net_lift(tq, pq, rhoq, gq, p)
    bfx = -tension * ex
    bfy = -tension * ey
    bfz = -tension * ez - lift
    if p[P.DRAG_ON] != 0.0:
        # the balloon's own wind when the caller gives two (wind[3:6], a scenario's height profile
        # evaluated at the balloon: docs/wind.md); one wind (3) acts on both bodies, as before
        wb = 3 if wind.shape[0] >= 6 else 0
        ax, ay, az = x[S.VB] - wind[wb], x[S.VB + 1] - wind[wb + 1], x[S.VB + 2] - wind[wb + 2]
        q_dyn = 0.5 * rhoq * p[P.B_SREF] * p[P.B_CD] * math.sqrt(ax * ax + ay * ay + az * az)
        bfx += q_dyn * ax
        bfy += q_dyn * ay
        bfz += q_dyn * az
    mb = p[P.B_MASS]
    out[S.RB] = x[S.VB]
    out[S.RB + 1] = x[S.VB + 1]
    out[S.RB + 2] = x[S.VB + 2]
    out[S.VB] = bfx / mb
    out[S.VB + 1] = bfy / mb
    out[S.VB + 2] = bfz / mb


@njit(cache=True, error_model="numpy")
def derivative(x, u_c, wind, p):
    out = np.empty(S.N_STATE)
    w_cmd = np.empty(6)
    rotor_commands_into(u_c, p, w_cmd)
    derivative_into(x, w_cmd, wind, p, out, np.empty(S.N_STATE))
    return out


@njit(cache=True, error_model="numpy")
def rk4_steps_into(x, u_c, wind, p, dt, n, work):
    """n fixed RK4 steps (the paper's ode4) with inputs held; x is updated in place.

    work is a (6, N_STATE) scratch array so that a long run allocates nothing per step.
    """
    k1, k2, k3, k4, xt, scratch = work[0], work[1], work[2], work[3], work[4], work[5]
    w_cmd = scratch[15:21]
    rotor_commands_into(u_c, p, w_cmd)
    ns = x.shape[0]
    for _ in range(n):
        derivative_into(x, w_cmd, wind, p, k1, scratch)
        for j in range(ns):
            xt[j] = x[j] + 0.5 * dt * k1[j]
        derivative_into(xt, w_cmd, wind, p, k2, scratch)
        for j in range(ns):
            xt[j] = x[j] + 0.5 * dt * k2[j]
        derivative_into(xt, w_cmd, wind, p, k3, scratch)
        for j in range(ns):
            xt[j] = x[j] + dt * k3[j]
        derivative_into(xt, w_cmd, wind, p, k4, scratch)
        for j in range(ns):
            x[j] += dt / 6.0 * (k1[j] + 2.0 * k2[j] + 2.0 * k3[j] + k4[j])


@njit(cache=True, error_model="numpy")
def rk4_steps(x, u_c, wind, p, dt, n):
    """Return the state after n RK4 steps of dt with u_c and wind held (x is not modified)."""
    y = x.copy()
    work = np.empty((6, x.shape[0]))
    rk4_steps_into(y, u_c, wind, p, dt, n, work)
    return y


@njit(cache=True, error_model="numpy")
def rk4_step(x, u_c, wind, p, dt):
    return rk4_steps(x, u_c, wind, p, dt, 1)


# --- Python-side helpers (not on the hot path) ----------------------------------------------

def pack(vp: VehicleParams, **switches) -> np.ndarray:
    return P.pack(vp, **switches)


def initial_state(vp: VehicleParams) -> np.ndarray:
    """Both bodies at rest at the file's initial positions, level, rotors stopped."""
    x = np.zeros(S.N_STATE)
    x[S.R:S.R + 3] = vp.initial.vehicle_position_m
    x[S.Q] = 1.0
    x[S.RB:S.RB + 3] = vp.initial.balloon_position_m
    return x


def dcm(q) -> np.ndarray:
    """3x3 rotation B -> I of a (normalised) quaternion."""
    q0, q1, q2, q3 = (float(v) for v in q)
    return np.array(dcm_normalised(q0, q1, q2, q3)).reshape(3, 3)


def rope_outputs(x, p):
    """Balloon relative position and velocity (NED), rope length, tension, gamma, chi: the fields
    of ROPE_STATE. gamma, chi of eq. (15) are taken from r^RQ in the BODY frame (eq. 13), i.e.
    relative to the x_B-y_B plane (protocol.rotation.rope_angles)."""
    d = x[S.RB:S.RB + 3] - x[S.R:S.R + 3]
    dv = x[S.VB:S.VB + 3] - x[S.V:S.V + 3]
    tension, length, *_ = rope_tension(d[0], d[1], d[2], dv[0], dv[1], dv[2], p)
    gamma, chi = rope_angles(d, x[S.Q:S.Q + 4])
    return d, dv, length, tension, gamma, chi


def specific_force_body(x, u_c, wind, p):
    """What an accelerometer at R reads in B: R^T (a - g) [m/s^2] (for HIL_STATE_QUATERNION)."""
    xd = derivative(x, np.asarray(u_c, float), np.asarray(wind, float), p)
    g = float(gravity(p[P.H0] - x[S.R + 2], p))
    a = xd[S.V:S.V + 3] - np.array([0.0, 0.0, g])
    return dcm(x[S.Q:S.Q + 4]).T @ a
