"""Quaternion and rotation helpers (scalar-first quaternions, B -> I).

The rotation matrix itself (dcm_tuple) is protocol/rotation.py's, shared with the flight software.
"""
import math

from protocol.rotation import dcm_tuple  # noqa: F401  (re-exported: the one quaternion -> DCM)
from protocol.rotation import quat_from_euler  # noqa: F401  (re-exported; shared with the ground station)


def euler_from_quat(q):
    """Roll, pitch, yaw (rad) from a quaternion; outputs only, the state never uses them."""
    q0, q1, q2, q3 = q
    roll = math.atan2(2 * (q0 * q1 + q2 * q3), 1 - 2 * (q1 * q1 + q2 * q2))
    pitch = math.asin(max(-1.0, min(1.0, 2 * (q0 * q2 - q3 * q1))))
    yaw = math.atan2(2 * (q0 * q3 + q1 * q2), 1 - 2 * (q2 * q2 + q3 * q3))
    return roll, pitch, yaw
