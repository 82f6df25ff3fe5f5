"""Mission -> pilot position command r_c(t): the integrated, ramped joystick command of eq. (122).

Pure: no I/O, no clock. Time is counted in integer microseconds; the caller advances it.

The paper's pilot command is r_c = integral of v_cmd with v_cmd = [+-3 +-3 +-1] m/s (Sect. 5,
eq. 122), fed to the position reference model, the PT2 filter of eq. (96) (t_p = 0.2 s,
zeta = 1). A velocity *step* through that filter asks for a peak reference acceleration of
v / (e t_p) = 5.5 m/s^2 for 3 m/s (erratum 12), far beyond what a vehicle with a
thrust-to-weight near 1.1 can give. So the command here is ramped like a hand on a joystick:
along each leg the speed follows a rest-to-rest profile with limited acceleration (trapezoid)
and, optionally, limited jerk (S-curve). Horizontal and vertical limits are separate; a leg
that moves in both takes the tighter of the two scaled by its direction.

Each leg ends exactly at its end point with zero speed (the deceleration is planned, the
command never passes the point), then the item's hold/loiter time runs, then the next leg
starts. A phase that ends between two steps is closed at the next step and the following
phase starts there: every waypoint appears exactly (bit for bit, v = 0) in the sampled
command, at the price of at most one step of standstill per phase. r_c is evaluated in
closed form from the profile, so r_c(t_k+1) - r_c(t_k) is exactly the integral of v_c over the
step (eq. 122 holds sample by sample, not only approximately).

Two ways to use it, giving the same numbers bit for bit:
    gen = TrajectoryGenerator(items, limits)      # flight-software process, at the control rate
    r_c, v_c, item, reached = gen.step(dt)        # command at the current time, then advance
    s = sample(items, dt, t_end)                  # arrays for the compiled in-process loop

`items` is a protocol.missions.Mission or a sequence of protocol.missions.LocalItem (local NED
relative to home, which is the take-off point and the I-frame origin; z = 0 is the ground).
"""
from __future__ import annotations

import math
from collections import deque
from dataclasses import dataclass
from typing import NamedTuple, Sequence

import numpy as np

from protocol.missions import (
    MAV_CMD_DO_CHANGE_SPEED, MAV_CMD_NAV_LAND, MAV_CMD_NAV_LOITER_TIME, MAV_CMD_NAV_LOITER_UNLIM,
    MAV_CMD_NAV_TAKEOFF, MAV_CMD_NAV_WAYPOINT, SPEED_TYPE_AIRSPEED, SPEED_TYPE_CLIMB,
    SPEED_TYPE_DESCENT, SPEED_TYPE_GROUND, LocalItem, Mission, to_local,
)

_INF = math.inf
_EPS_LEN = 1e-9          # legs shorter than this are no motion (m)


@dataclass(frozen=True)
class TrajectoryLimits:
    """Joystick-like limits of the pilot command (SI units). Defaults: docs/missions.md.

    Speeds are the leg speeds of eq. (122) ([3 3 1] m/s); DO_CHANGE_SPEED overrides them in a
    mission. Accelerations keep the command feasible for a thrust-to-weight near 1.1; jerk
    None means unlimited (trapezoidal speed profile).
    """

    speed_horizontal_m_s: float = 3.0     # paper eq. (122), |v_cmd,x|, |v_cmd,y|
    speed_climb_m_s: float = 1.0          # paper eq. (122), |v_cmd,z| up
    speed_descent_m_s: float = 1.0        # paper eq. (122), |v_cmd,z| down (landing too)
    accel_horizontal_m_s2: float = 0.5    # ours (erratum 12)
    accel_vertical_m_s2: float = 0.25     # ours (erratum 12)
    jerk_horizontal_m_s3: float | None = None   # ours; None = no jerk limit
    jerk_vertical_m_s3: float | None = None
    ground_z_m: float = 0.0               # NED z of the ground where LAND ends (I-frame: 0)

    def __post_init__(self):
        for name in ("speed_horizontal_m_s", "speed_climb_m_s", "speed_descent_m_s",
                     "accel_horizontal_m_s2", "accel_vertical_m_s2"):
            v = getattr(self, name)
            if not (isinstance(v, (int, float)) and math.isfinite(v) and v > 0):
                raise ValueError(f"TrajectoryLimits.{name} must be a positive number, got {v!r}")
        for name in ("jerk_horizontal_m_s3", "jerk_vertical_m_s3"):
            v = getattr(self, name)
            if v is not None and not (isinstance(v, (int, float)) and v > 0 and v == v):
                raise ValueError(f"TrajectoryLimits.{name} must be positive or None, got {v!r}")
        if not math.isfinite(self.ground_z_m):
            raise ValueError("TrajectoryLimits.ground_z_m must be finite")

    @classmethod
    def from_table(cls, table: dict, source: str = "<table>") -> "TrajectoryLimits":
        """From a TOML table (e.g. a [trajectory] section) whose keys are the field names;
        missing keys keep their defaults, unknown keys and bad values name source and key."""
        known = set(cls.__dataclass_fields__)
        for key in table:
            if key not in known:
                raise ValueError(f"{source}: unknown key '{key}' (known: {', '.join(sorted(known))})")
        try:
            return cls(**table)
        except ValueError as e:
            raise ValueError(f"{source}: {e}") from None


class TrajectoryOutput(NamedTuple):
    r_c: np.ndarray          # position command, NED, m (3,)
    v_c: np.ndarray          # velocity command (= d r_c / dt), NED, m/s (3,)
    item_index: int          # seq of the current mission item (MISSION_CURRENT)
    reached: tuple[int, ...]  # seqs reached since the previous output (MISSION_ITEM_REACHED)


# ---------------------------------------------------------------------------------------------
# 1-D profiles along a unit direction: eval(tau) -> (s, v, a), tau in seconds from the start

class _RestToRest:
    """From s = 0, v = 0 to s = L, v = 0 with |v| <= v, |a| <= a, |jerk| <= j (j may be inf).

    The deceleration is the time mirror of the acceleration, so the end is reached exactly."""

    __slots__ = ("L", "s_end", "vp", "ap", "j", "tj", "ta", "t_acc", "d_acc", "t_cruise", "T")

    def __init__(self, L: float, v: float, a: float, j: float):
        if math.isinf(j):
            vp = v if v * v / a <= L else math.sqrt(a * L)
            tj, ta, ap = 0.0, vp / a, a
        else:
            vp = v
            if v <= a * a / j:
                tj, ta = math.sqrt(v / j), 0.0
            else:
                tj, ta = a / j, v / a - a / j
            if vp * (2.0 * tj + ta) > L:          # cannot reach v: lower the peak speed
                q = a * a / j
                va = 0.5 * (-q + math.sqrt(q * q + 4.0 * a * L))
                if va >= q:
                    vp, tj, ta = va, a / j, va / a - a / j
                else:
                    vp = (0.5 * L * math.sqrt(j)) ** (2.0 / 3.0)
                    tj, ta = math.sqrt(vp / j), 0.0
            ap = min(a, j * tj)
        self.L, self.vp, self.ap, self.j, self.tj, self.ta = L, vp, ap, j, tj, ta
        self.s_end = L
        self.t_acc = 2.0 * tj + ta
        self.d_acc = 0.5 * vp * self.t_acc
        self.t_cruise = max(0.0, (L - 2.0 * self.d_acc) / vp)
        self.T = 2.0 * self.t_acc + self.t_cruise

    def _acc(self, tau: float) -> tuple[float, float, float]:
        """Acceleration phase, 0 <= tau <= t_acc."""
        tj, ap, j = self.tj, self.ap, self.j
        if tau >= self.t_acc:
            return self.d_acc, self.vp, 0.0
        if tau < tj:
            return j * tau ** 3 / 6.0, 0.5 * j * tau * tau, j * tau
        if tau < tj + self.ta:
            t = tau - tj
            v1 = 0.5 * ap * tj
            s1 = ap * tj * tj / 6.0
            return s1 + v1 * t + 0.5 * ap * t * t, v1 + ap * t, ap
        r = self.t_acc - tau                       # jerk-down end of the acceleration
        return (self.d_acc - self.vp * r + j * r ** 3 / 6.0, self.vp - 0.5 * j * r * r, j * r)

    def eval(self, tau: float) -> tuple[float, float, float]:
        if tau <= 0.0:
            return 0.0, 0.0, (self.ap if self.tj == 0.0 else 0.0)
        if tau < self.t_acc:
            s, v, a = self._acc(tau)
        elif tau < self.t_acc + self.t_cruise:
            s, v, a = self.d_acc + self.vp * (tau - self.t_acc), self.vp, 0.0
        elif tau < self.T:
            s, v, a = self._acc(self.T - tau)
            s, a = self.L - s, -a
        else:
            return self.L, 0.0, 0.0
        return min(max(s, 0.0), self.L), min(max(v, 0.0), self.vp), a


class _Brake:
    """From s = 0, speed v0 > 0, acceleration a0 to a stop, |a| <= a, |jerk| <= j."""

    __slots__ = ("segs", "T", "s_end")

    def __init__(self, v0: float, a0: float, a: float, j: float):
        if math.isinf(j):
            plan = [(v0 / a, 0.0, -a)]
        else:
            a0 = min(max(a0, -a), a)
            t2 = (v0 + a0 * a0 / (2.0 * j) - a * a / j) / a
            if t2 >= 0.0:
                ap = a
            else:
                ap, t2 = math.sqrt(max(j * v0 + 0.5 * a0 * a0, 0.0)), 0.0
            ap = max(ap, -a0)                      # already decelerating harder: no jerk-down
            plan = [((a0 + ap) / j, -j, a0), (t2, 0.0, -ap), (ap / j, j, -ap)]
        segs, s, v, t0 = [], 0.0, v0, 0.0
        for dur, jk, a_start in plan:
            if dur <= 0.0:
                continue
            segs.append((t0, dur, s, v, a_start, jk))
            s += v * dur + 0.5 * a_start * dur * dur + jk * dur ** 3 / 6.0
            v = max(v + a_start * dur + 0.5 * jk * dur * dur, 0.0)
            t0 += dur
        self.segs, self.T, self.s_end = segs, t0, s

    def eval(self, tau: float) -> tuple[float, float, float]:
        if tau >= self.T:
            return self.s_end, 0.0, 0.0
        for t0, dur, s0, v0, a0, jk in self.segs:
            if tau < t0 + dur:
                t = max(tau - t0, 0.0)
                s = s0 + v0 * t + 0.5 * a0 * t * t + jk * t ** 3 / 6.0
                v = v0 + a0 * t + 0.5 * jk * t * t
                return min(s, self.s_end), max(v, 0.0), a0 + jk * t
        return self.s_end, 0.0, 0.0


# ---------------------------------------------------------------------------------------------
# Phases in time (integer microseconds)

def _duration_us(T: float) -> int:
    # a duration within 1 ns of a whole microsecond is taken as that microsecond
    return max(0, math.ceil(T * 1e6 - 1e-3))


class _Still:
    """Stand still at p (hold or wait). end_us None = for ever."""

    __slots__ = ("start_us", "end_us", "p1", "moving")

    def __init__(self, start_us: int, p, end_us: int | None):
        self.start_us, self.end_us, self.p1, self.moving = start_us, end_us, tuple(p), False

    def eval(self, t_us: int):
        return self.p1, (0.0, 0.0, 0.0), (0.0, 0.0, 0.0)


class _Line:
    """Straight motion p0 -> p1 along unit u with a 1-D profile."""

    __slots__ = ("start_us", "end_us", "p0", "p1", "u", "prof", "moving")

    def __init__(self, start_us: int, p0, u, p1, prof):
        self.start_us, self.p0, self.u, self.p1, self.prof = start_us, p0, u, tuple(p1), prof
        self.end_us = start_us + _duration_us(prof.T)
        self.moving = True

    def eval(self, t_us: int):
        s, v, a = self.prof.eval((t_us - self.start_us) * 1e-6)
        p0, u = self.p0, self.u
        if s >= self.prof.s_end:
            r = self.p1
        else:
            r = (p0[0] + u[0] * s, p0[1] + u[1] * s, p0[2] + u[2] * s)
        return r, (u[0] * v, u[1] * v, u[2] * v), (u[0] * a, u[1] * a, u[2] * a)


# ---------------------------------------------------------------------------------------------

class TrajectoryGenerator:
    """Stateful mission stepper: the pilot command of eq. (122) for the flight software.

    TrajectoryGenerator(items, limits=None, start_ned=(0, 0, 0), t0_us=0)
      items: Mission or sequence of LocalItem; start_ned: where the command starts (the
      vehicle's position when the mission starts); t0_us: the time of the first step.
    step(dt) -> TrajectoryOutput(r_c, v_c, item_index, reached): the command at the current
      time, then the internal time advances by dt (seconds, a whole number of microseconds).
    hold(): stop smoothly where you are (brake at the limits along the current velocity).
    land(): stop, then descend at the descent speed to the ground (limits.ground_z_m).
    return_home(): stop, fly level to (0, 0) at the height reached, then land there (RTL).
    resume(): after hold(), fly the current item again from here; after an item with
      autocontinue = 0, go on with the next item.
    Properties: time_us, item_index, complete, landed, paused, acceleration (last a_c).
    """

    def __init__(self, items: Mission | Sequence[LocalItem], limits: TrajectoryLimits | None = None,
                 start_ned: Sequence[float] = (0.0, 0.0, 0.0), t0_us: int = 0):
        self._items: tuple[LocalItem, ...] = (to_local(items) if isinstance(items, Mission)
                                              else tuple(items))
        for it in self._items:
            if not isinstance(it, LocalItem):
                raise TypeError(f"items must be LocalItem (protocol.missions.to_local), got {it!r}")
        lim = limits or TrajectoryLimits()
        self.limits = lim
        self._speed_h = float(lim.speed_horizontal_m_s)
        self._speed_up = float(lim.speed_climb_m_s)
        self._speed_down = float(lim.speed_descent_m_s)
        self._jh = _INF if lim.jerk_horizontal_m_s3 is None else float(lim.jerk_horizontal_m_s3)
        self._jv = _INF if lim.jerk_vertical_m_s3 is None else float(lim.jerk_vertical_m_s3)
        start = tuple(float(c) for c in start_ned)
        if len(start) != 3 or not all(math.isfinite(c) for c in start):
            raise ValueError(f"start_ned must be 3 finite numbers, got {start_ned!r}")
        self._t_next = int(t0_us)
        self._last: tuple | None = None        # (t_us, r, v, a) of the last output
        self._events: list[int] = []
        self._index = 0
        self._complete = False
        self._landed = False
        self._paused: str | None = None
        self._actions: deque = deque()
        self._pos = start
        self._phase = _Still(self._t_next, start, self._t_next)
        self._actions.extend(self._item_actions(0))
        self._run(self._t_next)

    # ----------------------------------------------------------------- public API
    def step(self, dt: float) -> TrajectoryOutput:
        r, v, _a, idx, ev = self._step_raw(_to_us(dt))
        return TrajectoryOutput(np.array(r), np.array(v), idx, ev)

    def step_us(self, dt_us: int) -> TrajectoryOutput:
        r, v, _a, idx, ev = self._step_raw(int(dt_us))
        return TrajectoryOutput(np.array(r), np.array(v), idx, ev)

    def peek(self):
        """What the next step will output if it is an ordinary one (the current phase goes on,
        no event pending), evaluated now: (phase, t_us, r, v, a); None otherwise. step_peeked
        takes it in place of evaluating again: vamex-fsw evaluates after it has answered."""
        t = self._t_next
        ph = self._phase
        if self._events or (ph.end_us is not None and t >= ph.end_us):
            return None
        r, v, a = ph.eval(t)
        return ph, t, r, v, a

    def peek_fits(self, peek, dt_us: int) -> bool:
        """Whether step_peeked(peek, dt_us) would take the peek: the generator has not changed
        since it was made (stepped, another phase, an event, a resume)."""
        ph, t = peek[0], peek[1]
        return not (ph is not self._phase or t != self._t_next or self._events or dt_us <= 0
                    or (ph.end_us is not None and t >= ph.end_us))

    def step_peeked(self, peek, dt_us: int):
        """_step_raw(dt_us) given a peek() made since the last step: the same output without
        evaluating again (a phase's eval is a function of time only); None, with nothing done,
        unless the peek fits (peek_fits)."""
        if not self.peek_fits(peek, dt_us):
            return None
        ph, t, r, v, a = peek
        self._last = (t, r, v, a)
        self._t_next = t + dt_us
        return r, v, a, self._current_seq(), ()

    def hold(self) -> None:
        self._stop_then([("hold",)], "hold")

    def land(self) -> None:
        g = self.limits.ground_z_m
        self._stop_then([("move", (math.nan, math.nan, g), "land"), ("landed",), ("hold",)],
                        "land")

    def return_home(self) -> None:
        g, nan = self.limits.ground_z_m, math.nan
        self._stop_then([("move", (0.0, 0.0, nan), "leg"), ("move", (nan, nan, g), "land"), ("landed",),
                         ("hold",)], "rtl")

    def resume(self) -> None:
        if self._complete or self._paused is None:
            return
        if self._paused == "stop":          # autocontinue = 0: continue with the next item
            self._index += 1
        self._paused = None
        self._landed = False
        self._actions.clear()
        self._actions.extend(self._item_actions(self._index))
        ph = self._phase
        if not ph.moving:                   # standing: end the hold at the next step
            ph.end_us = max(self._t_next, ph.start_us)

    @property
    def time_us(self) -> int:
        """Time of the next output."""
        return self._t_next

    @property
    def item_index(self) -> int:
        return self._current_seq()

    @property
    def complete(self) -> bool:
        return self._complete

    @property
    def landed(self) -> bool:
        return self._landed

    @property
    def paused(self) -> str | None:
        """None, 'hold', 'land', 'rtl' (after hold()/land()/return_home()) or 'stop' (item with
        autocontinue 0)."""
        return self._paused

    @property
    def acceleration(self) -> np.ndarray:
        return np.array(self._last[3] if self._last else (0.0, 0.0, 0.0))

    # ----------------------------------------------------------------- internals
    def _current_seq(self) -> int:
        if not self._items:
            return 0
        return self._items[min(self._index, len(self._items) - 1)].seq

    def _step_raw(self, dt_us: int):
        if dt_us <= 0:
            raise ValueError(f"dt must be positive, got {dt_us} us")
        t = self._t_next
        ph = self._phase
        while ph.end_us is not None and t >= ph.end_us:
            # The phase ended at or before this step: the next one starts now, at a step time,
            # so that the sampled command stands exactly on the waypoint (v = 0) for one step.
            self._pos = ph.p1
            self._run(t)
            ph = self._phase
        r, v, a = ph.eval(t)
        self._last = (t, r, v, a)
        self._t_next = t + dt_us
        ev = tuple(self._events)
        self._events.clear()
        return r, v, a, self._current_seq(), ev

    def _item_actions(self, index: int) -> list:
        if index >= len(self._items):
            return [("complete",)]
        it = self._items[index]
        c, nan = it.command, math.nan
        if c == MAV_CMD_DO_CHANGE_SPEED:
            return [("speed", it.speed_type, it.speed), ("next",)]
        then = ("next",) if it.autocontinue else ("stop",)
        if c == MAV_CMD_NAV_TAKEOFF:
            return [("move", (nan, nan, it.position[2]), "takeoff"), ("reached", it.seq), then]
        if c in (MAV_CMD_NAV_WAYPOINT, MAV_CMD_NAV_LOITER_TIME, MAV_CMD_NAV_LOITER_UNLIM):
            return [("move", it.position, "leg"), ("reached", it.seq),
                    ("wait", _INF if c == MAV_CMD_NAV_LOITER_UNLIM else it.hold_s), then]
        if c == MAV_CMD_NAV_LAND:
            n, e, _ = it.position
            return [("move", (n, e, nan), "leg"),
                    ("move", (nan, nan, self.limits.ground_z_m), "land"),
                    ("reached", it.seq), ("landed",), then]
        raise ValueError(f"item {it.seq}: unsupported command {c}")

    def _run(self, t_us: int) -> None:
        """Execute queued actions at time t_us until one takes time (sets self._phase)."""
        acts = self._actions
        while acts:
            act = acts.popleft()
            kind = act[0]
            if kind == "move":
                if self._start_move(t_us, act[1], act[2]):
                    return
            elif kind == "wait":
                secs = act[1]
                if secs == _INF:
                    self._phase = _Still(t_us, self._pos, None)
                    return
                if secs > 0.0:
                    self._phase = _Still(t_us, self._pos, t_us + int(round(secs * 1e6)))
                    return
            elif kind == "reached":
                self._events.append(act[1])
            elif kind == "speed":
                self._change_speed(act[1], act[2])
            elif kind == "landed":
                self._landed = True
            elif kind == "next":
                self._index += 1
                acts.extend(self._item_actions(self._index))
            elif kind == "stop":
                self._paused = "stop"
                self._phase = _Still(t_us, self._pos, None)
                return
            elif kind == "complete":
                self._complete = True
                self._phase = _Still(t_us, self._pos, None)
                return
            elif kind == "hold":
                self._phase = _Still(t_us, self._pos, None)
                return
        self._phase = _Still(t_us, self._pos, None)

    def _change_speed(self, speed_type: int, speed: float) -> None:
        if speed == -1.0 or not speed > 0.0:
            return
        if speed_type in (SPEED_TYPE_AIRSPEED, SPEED_TYPE_GROUND):
            self._speed_h = float(speed)
        elif speed_type == SPEED_TYPE_CLIMB:
            self._speed_up = float(speed)
        elif speed_type == SPEED_TYPE_DESCENT:
            self._speed_down = float(speed)

    def _direction_limits(self, u) -> tuple[float, float, float]:
        """(v, a, j) along unit u from the per-axis limits."""
        h = math.hypot(u[0], u[1])
        vz = abs(u[2])
        lim = self.limits
        v = a = j = _INF
        if h > 1e-12:
            v, a, j = self._speed_h / h, lim.accel_horizontal_m_s2 / h, self._jh / h
        if vz > 1e-12:
            sv = self._speed_up if u[2] < 0.0 else self._speed_down
            v = min(v, sv / vz)
            a = min(a, lim.accel_vertical_m_s2 / vz)
            j = min(j, self._jv / vz)
        return v, a, j

    def _start_move(self, t_us: int, target, kind: str) -> bool:
        p0 = self._pos
        p1 = tuple(p0[i] if math.isnan(target[i]) else float(target[i]) for i in range(3))
        if kind == "takeoff" and p1[2] >= p0[2]:
            return False                    # already at or above the take-off altitude
        d = (p1[0] - p0[0], p1[1] - p0[1], p1[2] - p0[2])
        L = math.sqrt(d[0] * d[0] + d[1] * d[1] + d[2] * d[2])
        if L < _EPS_LEN:
            self._pos = p1
            return False
        u = (d[0] / L, d[1] / L, d[2] / L)
        v, a, j = self._direction_limits(u)
        self._phase = _Line(t_us, p0, u, p1, _RestToRest(L, v, a, j))
        return True

    def _stop_then(self, actions: list, reason: str) -> None:
        """Brake from the last output state, then run `actions`."""
        if self._complete and reason == "hold":
            return
        self._paused = reason
        self._actions.clear()
        self._actions.extend(actions)
        if self._last is None:
            t, r, v, a = self._t_next, self._pos, (0.0, 0.0, 0.0), (0.0, 0.0, 0.0)
        else:
            t, r, v, a = self._last
        speed = math.sqrt(v[0] * v[0] + v[1] * v[1] + v[2] * v[2])
        r = tuple(r)
        self._pos = r
        if speed > 0.0 and self._phase.moving:
            u = (v[0] / speed, v[1] / speed, v[2] / speed)
            _, amax, jmax = self._direction_limits(u)
            a0 = a[0] * u[0] + a[1] * u[1] + a[2] * u[2]
            prof = _Brake(speed, a0, amax, jmax)
            p1 = (r[0] + u[0] * prof.s_end, r[1] + u[1] * prof.s_end, r[2] + u[2] * prof.s_end)
            self._phase = _Line(t, r, u, p1, prof)
        else:
            self._phase = _Still(t, r, t)       # ends at once: the actions run at t


def _to_us(dt: float) -> int:
    us = int(round(float(dt) * 1e6))
    if us <= 0 or abs(dt * 1e6 - us) > 1e-3:
        raise ValueError(f"dt must be a positive whole number of microseconds, got {dt!r} s")
    return us


# ---------------------------------------------------------------------------------------------

@dataclass(frozen=True)
class TrajectorySamples:
    """r_c for every control step t_k = t0 + k dt, k = 0..n-1 (from the same stepper)."""

    t_s: np.ndarray            # (n,) time, s
    r_c: np.ndarray            # (n, 3) position command, NED, m
    v_c: np.ndarray            # (n, 3) velocity command, m/s
    a_c: np.ndarray            # (n, 3) acceleration of the command, m/s^2
    item_index: np.ndarray     # (n,) int, current item seq
    complete: np.ndarray       # (n,) bool, mission complete
    events: tuple              # ((k, seq), ...) item seq reached, reported at sample k
    items: tuple               # the LocalItems flown
    dt_us: int

    def complete_time_s(self) -> float:
        """Time of the first sample at which the mission is complete (NaN if never)."""
        k = np.flatnonzero(self.complete)
        return float(self.t_s[k[0]]) if k.size else math.nan


def sample(items: Mission | Sequence[LocalItem], dt: float, t_end: float,
           limits: TrajectoryLimits | None = None,
           start_ned: Sequence[float] = (0.0, 0.0, 0.0)) -> TrajectorySamples:
    """Run TrajectoryGenerator for t = 0, dt, ..., t_end and return the arrays."""
    dt_us = _to_us(dt)
    n = int(round(t_end * 1e6 / dt_us)) + 1
    gen = TrajectoryGenerator(items, limits, start_ned)
    t = np.empty(n)
    r = np.empty((n, 3))
    v = np.empty((n, 3))
    a = np.empty((n, 3))
    idx = np.empty(n, dtype=np.int64)
    comp = np.empty(n, dtype=bool)
    events = []
    step = gen._step_raw
    for k in range(n):
        t[k] = gen.time_us * 1e-6
        rk, vk, ak, ik, ev = step(dt_us)
        r[k], v[k], a[k], idx[k] = rk, vk, ak, ik
        comp[k] = gen.complete
        for seq in ev:
            events.append((k, seq))
    return TrajectorySamples(t, r, v, a, idx, comp, tuple(events), gen._items, dt_us)


def timeline(s: TrajectorySamples) -> list[str]:
    """Table rows: per mission item its start, 'reached' and end time and where it ends.

    DO_ items take no time: they start and end when the next item starts."""
    order = [it.seq for it in s.items]
    names = {it.seq: it.name for it in s.items}
    first = {}
    for k, seq in enumerate(s.item_index.tolist()):
        first.setdefault(seq, k)
    k_done = int(np.flatnonzero(s.complete)[0]) if s.complete.any() else None
    start: dict[int, int | None] = {}
    nxt = k_done
    for seq in reversed(order):
        start[seq] = first.get(seq, nxt)
        nxt = start[seq]
    reached = {seq: k for k, seq in s.events}
    rows = [f"{'item':>4}  {'command':17s} {'start s':>8} {'reached s':>9} {'end s':>8} "
            f"{'dur s':>7}   end point N E D [m]"]
    for i, seq in enumerate(order):
        k0 = start[seq]
        if k0 is None:
            continue
        k1 = start[order[i + 1]] if i + 1 < len(order) else k_done
        kr = reached.get(seq)
        t0 = s.t_s[k0]
        t1 = s.t_s[k1] if k1 is not None else math.nan
        tr = f"{s.t_s[kr]:9.3f}" if kr is not None else f"{'-':>9}"
        pe = s.r_c[k1 if k1 is not None else len(s.t_s) - 1]
        pe = [round(float(c), 2) + 0.0 for c in pe]          # no "-0.00"
        rows.append(f"{seq:4d}  {names[seq]:17s} {t0:8.3f} {tr} {t1:8.3f} {t1 - t0:7.3f}   "
                    f"{pe[0]:7.2f} {pe[1]:7.2f} {pe[2]:7.2f}")
    if k_done is not None:
        rows.append(f"mission complete at {s.t_s[k_done]:.3f} s")
    return rows
