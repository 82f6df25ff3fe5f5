"""Offboard control as PX4 offers it (pure: no I/O, no clock): SET_POSITION_TARGET_LOCAL_NED in,
the pilot command r_c (eq. 122) and a yaw-rate command omega_z,c (eq. 95) out.

    sp = parse_setpoint(msg, position_ned, yaw)    # Setpoint, or a str: why it is refused
    shaper = OffboardShaper(limits, r_c)           # at the switch to OFFBOARD
    r_c, v_c = shaper.step(sp, dt)                 # every control step
    rate = yaw_rate_towards(target, yaw, k, max)   # the heading loop that feeds eq. (95)

The message (PX4's mavlink_receiver, handle_message_set_position_target_local_ned):
* frames LOCAL_NED (1: positions from home, velocities in NED), LOCAL_OFFSET_NED (7: positions
  added to the current position), BODY_NED (8: positions as LOCAL_NED, velocities in the heading
  frame) and BODY_OFFSET_NED (9: positions and velocities in the heading frame, positions added
  to the current position), as PX4 accepts them; any other frame is refused. "Heading frame" =
  NED turned by the current yaw about the vertical (PX4 rotates body-frame setpoints by yaw only).
* type_mask (POSITION_TARGET_TYPEMASK) honoured per axis: a set bit means "ignore". An axis with
  a position is flown to it; with a velocity only, at that velocity; with both, to the position
  with the velocity as feed-forward; with neither, it brakes and stands. Yaw (rad, NED heading)
  wins over yaw rate when both are given (PX4 does the same). Acceleration and force setpoints
  (bits 6..9 clear) are refused: the cascade takes a position command only (eq. 96); a setpoint
  that ignores everything is refused; in the body frames x and y come together or not at all.
* a used field that is NaN or infinite refuses the whole setpoint (PX4 reads NaN as "unset"; we
  refuse it so that a sender's bug shows as a STATUSTEXT, not as a silently ignored axis).
A refused setpoint changes nothing and does not count as a setpoint of the stream.

The shaper (ours, erratum 12): a position or velocity step through the 0.2 s position reference
model would ask ~5 m/s^2 of a vehicle with a thrust-to-weight near 1.15, so the command r_c is
moved towards the setpoint with the mission's speed and acceleration limits (TrajectoryLimits,
vehicles/autopilot.toml [trajectory]): a velocity v_c limited in magnitude and in change per step,
r_c advanced by v_c dt (the integrated joystick command of eq. 122), braking on the stopping
distance sqrt(2 a d) so that r_c arrives at a position setpoint without passing it. Horizontal
speed and acceleration are limited as vectors, vertical ones apart (climb and descent speeds).
docs/groundstation.md "Offboard control", docs/controller.md "Yaw commands".
"""
from __future__ import annotations

import math
from dataclasses import dataclass

from .control.trajectory import TrajectoryLimits

# POSITION_TARGET_TYPEMASK (common.xml): a set bit = ignore that field
IGNORE_X, IGNORE_Y, IGNORE_Z = 1, 2, 4
IGNORE_VX, IGNORE_VY, IGNORE_VZ = 8, 16, 32
IGNORE_ACCEL = 64 | 128 | 256
FORCE_SET = 512
IGNORE_YAW, IGNORE_YAW_RATE = 1024, 2048

FRAME_LOCAL_NED = 1
FRAME_LOCAL_OFFSET_NED = 7
FRAME_BODY_NED = 8
FRAME_BODY_OFFSET_NED = 9
FRAMES = {FRAME_LOCAL_NED: "LOCAL_NED", FRAME_LOCAL_OFFSET_NED: "LOCAL_OFFSET_NED",
          FRAME_BODY_NED: "BODY_NED", FRAME_BODY_OFFSET_NED: "BODY_OFFSET_NED"}

_NAN = math.nan
_APPROACH = 0.8          # braking curve at 80 % of the acceleration limit: room for the step


@dataclass(frozen=True)
class Setpoint:
    """One accepted setpoint in NED (NaN where the axis has no position / velocity)."""

    position: tuple[float, float, float] = (_NAN, _NAN, _NAN)
    velocity: tuple[float, float, float] = (_NAN, _NAN, _NAN)
    yaw: float = _NAN            # rad, NED heading (0 north, pi/2 east)
    yaw_rate: float = _NAN       # rad/s about down


def wrap_pi(a: float) -> float:
    """a in (-pi, pi]."""
    a = math.fmod(a + math.pi, 2.0 * math.pi)
    if a <= 0.0:
        a += 2.0 * math.pi
    return a - math.pi


def heading(q0: float, q1: float, q2: float, q3: float) -> float:
    """Yaw of the B -> I quaternion (scalar first), ZYX Euler angles: rad, 0 = north."""
    return math.atan2(2.0 * (q0 * q3 + q1 * q2), 1.0 - 2.0 * (q2 * q2 + q3 * q3))


def yaw_rate_towards(target: float, yaw: float, k_1_s: float, max_rad_s: float) -> float:
    """The heading loop (ours): omega_z,c = k wrap(psi_target - psi), limited to +-max, the
    yaw-rate command of eq. (95) (the paper's yaw loop, eqs. 89-95, controls the rate only)."""
    r = k_1_s * wrap_pi(target - yaw)
    return min(max(r, -max_rad_s), max_rad_s)


def _turn(x: float, y: float, yaw: float) -> tuple[float, float]:
    c, s = math.cos(yaw), math.sin(yaw)
    return c * x - s * y, s * x + c * y


def parse_setpoint(msg, position_ned, yaw: float) -> Setpoint | str:
    """The Setpoint of a SET_POSITION_TARGET_LOCAL_NED, or why it is refused (module text).
    position_ned, yaw: the vehicle's now (for the offset and body frames)."""
    frame = int(msg.coordinate_frame)
    if frame not in FRAMES:
        return (f"frame {frame} not supported (LOCAL_NED 1, LOCAL_OFFSET_NED 7, BODY_NED 8, "
                f"BODY_OFFSET_NED 9)")
    mask = int(msg.type_mask)
    if (mask & IGNORE_ACCEL) != IGNORE_ACCEL:          # (FORCE_SET only says what they would mean)
        return "acceleration/force setpoints are not supported: set type_mask bits 6-9 (ignore)"
    pos_on = [not mask & b for b in (IGNORE_X, IGNORE_Y, IGNORE_Z)]
    vel_on = [not mask & b for b in (IGNORE_VX, IGNORE_VY, IGNORE_VZ)]
    yaw_on, rate_on = not mask & IGNORE_YAW, not mask & IGNORE_YAW_RATE
    if not (any(pos_on) or any(vel_on) or yaw_on or rate_on):
        return "type_mask ignores every field"
    body = frame in (FRAME_BODY_NED, FRAME_BODY_OFFSET_NED)
    if body and (pos_on[0] != pos_on[1] or vel_on[0] != vel_on[1]):
        return "body frames: x and y must be given (or ignored) together"
    values = {"x": msg.x, "y": msg.y, "z": msg.z, "vx": msg.vx, "vy": msg.vy, "vz": msg.vz,
              "yaw": msg.yaw, "yaw_rate": msg.yaw_rate}
    used = ([n for n, on in zip(("x", "y", "z"), pos_on) if on] + [n for n, on in zip(("vx", "vy", "vz"), vel_on) if on]
            + (["yaw"] if yaw_on else []) + (["yaw_rate"] if rate_on else []))
    for n in used:
        if not math.isfinite(float(values[n])):
            return f"{n} is {float(values[n])!r}"
    p = [float(v) if on else _NAN for on, v in zip(pos_on, (msg.x, msg.y, msg.z))]
    v = [float(w) if on else _NAN for on, w in zip(vel_on, (msg.vx, msg.vy, msg.vz))]
    if frame == FRAME_BODY_OFFSET_NED and pos_on[0]:
        p[0], p[1] = _turn(p[0], p[1], yaw)
    if body and vel_on[0]:
        v[0], v[1] = _turn(v[0], v[1], yaw)
    if frame in (FRAME_LOCAL_OFFSET_NED, FRAME_BODY_OFFSET_NED):
        p = [p[i] + float(position_ned[i]) if pos_on[i] else _NAN for i in range(3)]
    return Setpoint(tuple(p), tuple(v), float(msg.yaw) if yaw_on else _NAN,
                    float(msg.yaw_rate) if rate_on else _NAN)


class OffboardShaper:
    """r_c, v_c towards a Setpoint within the limits (module text). Pure; dt in seconds."""

    def __init__(self, limits: TrajectoryLimits, r0, v0=(0.0, 0.0, 0.0)):
        self.limits = limits
        self.r = [float(c) for c in r0]
        self.v = [float(c) for c in v0]

    def step(self, sp: Setpoint, dt: float) -> tuple[tuple[float, float, float], tuple[float, float, float]]:
        lim = self.limits
        r, v = self.r, self.v
        want = [0.0, 0.0, 0.0]
        for i in range(3):
            if not math.isnan(sp.velocity[i]):
                want[i] = sp.velocity[i]
        # horizontal: towards the position on the braking curve, as one vector
        ex = sp.position[0] - r[0] if not math.isnan(sp.position[0]) else 0.0
        ey = sp.position[1] - r[1] if not math.isnan(sp.position[1]) else 0.0
        d = math.hypot(ex, ey)
        if d > 0.0:
            s = min(lim.speed_horizontal_m_s, math.sqrt(2.0 * _APPROACH * lim.accel_horizontal_m_s2 * d), d / dt)
            want[0] += s * ex / d
            want[1] += s * ey / d
        h = math.hypot(want[0], want[1])
        if h > lim.speed_horizontal_m_s:
            want[0] *= lim.speed_horizontal_m_s / h
            want[1] *= lim.speed_horizontal_m_s / h
        # vertical: climb (z < 0) and descent limits apart
        if not math.isnan(sp.position[2]):
            ez = sp.position[2] - r[2]
            vmax = lim.speed_climb_m_s if ez < 0.0 else lim.speed_descent_m_s
            s = min(vmax, math.sqrt(2.0 * _APPROACH * lim.accel_vertical_m_s2 * abs(ez)), abs(ez) / dt)
            want[2] += math.copysign(s, ez)
        want[2] = min(max(want[2], -lim.speed_climb_m_s), lim.speed_descent_m_s)
        # acceleration limits on the change of v_c
        dx, dy = want[0] - v[0], want[1] - v[1]
        dh = math.hypot(dx, dy)
        amax = lim.accel_horizontal_m_s2 * dt
        if dh > amax:
            dx, dy = dx * amax / dh, dy * amax / dh
        dz = min(max(want[2] - v[2], -lim.accel_vertical_m_s2 * dt), lim.accel_vertical_m_s2 * dt)
        v[0] += dx
        v[1] += dy
        v[2] += dz
        for i in range(3):                 # eq. (122): r_c is the integral of v_c
            r[i] += v[i] * dt
        for i in range(3):                 # arrived (to rounding): stand exactly on the setpoint
            p = sp.position[i]
            if not math.isnan(p) and abs(p - r[i]) < 1e-9 and v[i] == 0.0:
                r[i] = p
        return (r[0], r[1], r[2]), (v[0], v[1], v[2])
