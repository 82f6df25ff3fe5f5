"""Rotation and rope-angle geometry shared by both ends of the wire. Pure math, no physics.

One implementation each (issue 10, item 9), compiled so that the plant's derivative, the
simulator's outputs, the controller and the in-process loop call it from their compiled loops:

* ``dcm_tuple(q0, q1, q2, q3)``: the rotation B -> I of a scalar-first unit quaternion
  (``v_I = R v_B``, docs/architecture.md) as a row-major 9-tuple kept in registers. Diagonal in
  the homogeneous form q0^2 + q1^2 - q2^2 - q3^2 (as PX4's matrix::Dcm(Quaternion)): for a
  quaternion of norm n it is n^2 times a rotation, never a shear.
* ``body_from_ned(R, x, y, z)``: R^T v, a NED vector in B (eq. 13 with R = R_IB).
* ``rope_angles_body(x, y, z)``: (gamma, chi) of eq. (15) from r^RQ in the BODY frame:
  gamma = atan2(-z_B, sqrt(x_B^2 + y_B^2)) is the elevation of the rope above the x_B-y_B
  (rotor) plane, 90 deg with the balloon straight above the rotor plane; chi = atan2(y_B, x_B)
  its azimuth from x_B towards y_B. (The paper prints arctan(y/x); atan2 gives the quadrant.)
* ``rope_angles(r_rel_ned, quat_wxyz)``: the same from the NED r^RQ and the attitude, the
  definition of ROPE_STATE.gamma/chi (protocol/dialect/vamex.xml): what the simulator sends,
  what the flight software forwards and what the ground station plots.
"""
from protocol import jitcache as _jitcache

_jitcache.configure()

import math  # noqa: E402

import numpy as np  # noqa: E402

from numba import njit  # noqa: E402


@njit(cache=True, error_model="numpy")
def dcm_tuple(q0, q1, q2, q3):
    """Rotation B -> I of a unit quaternion (scalar first) as a row-major 9-tuple."""
    return (q0 * q0 + q1 * q1 - q2 * q2 - q3 * q3, 2.0 * (q1 * q2 - q0 * q3), 2.0 * (q1 * q3 + q0 * q2),
            2.0 * (q1 * q2 + q0 * q3), q0 * q0 - q1 * q1 + q2 * q2 - q3 * q3, 2.0 * (q2 * q3 - q0 * q1),
            2.0 * (q1 * q3 - q0 * q2), 2.0 * (q2 * q3 + q0 * q1), q0 * q0 - q1 * q1 - q2 * q2 + q3 * q3)


@njit(cache=True, error_model="numpy")
def dcm_normalised(q0, q1, q2, q3):
    """dcm_tuple of q / |q| (the attitude as integrated or as received is not exactly unit)."""
    inv = 1.0 / math.sqrt(q0 * q0 + q1 * q1 + q2 * q2 + q3 * q3)
    return dcm_tuple(q0 * inv, q1 * inv, q2 * inv, q3 * inv)


@njit(cache=True, error_model="numpy")
def body_from_ned(R, x, y, z):
    """R^T (x, y, z): a NED vector in B for the row-major rotation R = R_IB (eq. 13)."""
    return (R[0] * x + R[3] * y + R[6] * z,
            R[1] * x + R[4] * y + R[7] * z,
            R[2] * x + R[5] * y + R[8] * z)


@njit(cache=True, error_model="numpy")
def rope_angles_body(x, y, z):
    """(gamma, chi) [rad] of eq. (15) from r^RQ = (x, y, z) in the body frame B."""
    return math.atan2(-z, math.sqrt(x * x + y * y)), math.atan2(y, x)


@njit(cache=True, error_model="numpy")
def rope_angles_ned(dx, dy, dz, q0, q1, q2, q3):
    """(gamma, chi) [rad] of eq. (15) from r^RQ in NED and the attitude q (B -> I, any norm)."""
    R = dcm_normalised(q0, q1, q2, q3)
    bx, by, bz = body_from_ned(R, dx, dy, dz)
    return rope_angles_body(bx, by, bz)


def rope_angles(r_rel_ned, quat_wxyz) -> tuple[float, float]:
    """(gamma, chi) [rad] of ROPE_STATE: eq. (15) of r^RQ (NED, m) seen from the vehicle's body
    frame at attitude quat_wxyz (B -> NED, scalar first). Plain floats in, plain floats out."""
    x, y, z = (float(v) for v in r_rel_ned)
    q0, q1, q2, q3 = (float(v) for v in quat_wxyz)
    return rope_angles_ned(x, y, z, q0, q1, q2, q3)


def quat_from_euler(roll, pitch, yaw):
    """Quaternion (scalar first, numpy array) of R_IB = R_z(-psi) R_y(-theta) R_x(-phi) (paper Sect. 2.2,
    ZYX convention): the simulator's initial attitude, the ground station's ATTITUDE -> quaternion."""
    cr, sr = math.cos(roll / 2), math.sin(roll / 2)
    cp, sp = math.cos(pitch / 2), math.sin(pitch / 2)
    cy, sy = math.cos(yaw / 2), math.sin(yaw / 2)
    return np.array([cr * cp * cy + sr * sp * sy,
                     sr * cp * cy - cr * sp * sy,
                     cr * sp * cy + sr * cp * sy,
                     cr * cp * sy - sr * sp * cy])
