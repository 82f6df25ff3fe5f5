"""Trajectory generator (flightsw/control/trajectory.py): the ramped, integrated joystick command of
eq. (122) — limits respected, exact arrival, loiter times, the digital-8 timing, stepper and
sample identical, hold and land."""
from __future__ import annotations

import math
from pathlib import Path

import numpy as np
import pytest

from flightsw.control.trajectory import (
    TrajectoryGenerator, TrajectoryLimits, sample, timeline,
)
from protocol import missions as pm
from protocol.missions import (
    MAV_CMD_DO_CHANGE_SPEED, MAV_CMD_NAV_LAND, MAV_CMD_NAV_LOITER_TIME, MAV_CMD_NAV_LOITER_UNLIM,
    MAV_CMD_NAV_TAKEOFF, MAV_CMD_NAV_WAYPOINT, LocalItem,
)

ROOT = Path(__file__).resolve().parent.parent
NAN = math.nan
DT = 0.001
LIM = TrajectoryLimits()
TOL = 1e-9


@pytest.fixture(scope="module")
def d8():
    mission = pm.load_mission(ROOT / "missions" / "digital8.plan")
    return mission, sample(mission, DT, 190.0)


def _mixed_items():
    """Take-off, an oblique climbing leg, a short leg (no cruise), loiter, land."""
    return [
        LocalItem(0, MAV_CMD_NAV_TAKEOFF, (NAN, NAN, -6.0)),
        LocalItem(1, MAV_CMD_NAV_WAYPOINT, (20.0, 10.0, -12.0), hold_s=1.5),
        LocalItem(2, MAV_CMD_NAV_WAYPOINT, (21.0, 12.0, -12.0)),
        LocalItem(3, MAV_CMD_NAV_LOITER_TIME, (5.0, -3.0, -8.0), hold_s=4.0),
        LocalItem(4, MAV_CMD_NAV_LAND, (NAN, NAN, NAN)),
    ]


def _check_limits(s, lim=LIM, v_h=None, v_up=None, v_down=None):
    dt = s.dt_us * 1e-6
    vh = np.hypot(s.v_c[:, 0], s.v_c[:, 1])
    assert vh.max() <= (v_h or lim.speed_horizontal_m_s) + TOL
    assert (-s.v_c[:, 2]).max() <= (v_up or lim.speed_climb_m_s) + TOL
    assert s.v_c[:, 2].max() <= (v_down or lim.speed_descent_m_s) + TOL
    dv = np.diff(s.v_c, axis=0) / dt
    assert np.hypot(dv[:, 0], dv[:, 1]).max() <= lim.accel_horizontal_m_s2 * (1 + 1e-9) + TOL
    assert np.abs(dv[:, 2]).max() <= lim.accel_vertical_m_s2 * (1 + 1e-9) + TOL
    assert np.hypot(s.a_c[:, 0], s.a_c[:, 1]).max() <= lim.accel_horizontal_m_s2 + TOL
    assert np.abs(s.a_c[:, 2]).max() <= lim.accel_vertical_m_s2 + TOL


def _check_integrated(s, a_max=0.5):
    """r_c is the integral of v_c (eq. 122): trapezoid rule exact up to the kinks."""
    dt = s.dt_us * 1e-6
    dr = np.diff(s.r_c, axis=0)
    trap = 0.5 * (s.v_c[1:] + s.v_c[:-1]) * dt
    assert np.abs(dr - trap).max() <= a_max * dt * dt + 1e-12
    # and a_c is d v_c / dt: away from the few switching instants they agree to rounding
    dv = np.diff(s.v_c, axis=0)
    trap_a = 0.5 * (s.a_c[1:] + s.a_c[:-1]) * dt
    mismatch = np.any(np.abs(dv - trap_a) > 1e-9, axis=1)
    assert mismatch.sum() <= 8 * len(s.items) + 8


# ------------------------------------------------------------------ limits and integration

def test_speed_and_acceleration_limits_digital8(d8):
    _, s = d8
    _check_limits(s)
    vh = np.hypot(s.v_c[:, 0], s.v_c[:, 1])
    assert vh.max() == pytest.approx(3.0, abs=1e-12)         # the legs do reach 3 m/s
    assert (-s.v_c[:, 2]).max() == pytest.approx(1.0, abs=1e-12)


def test_limits_mixed_mission_and_integration():
    s = sample(_mixed_items(), DT, 80.0)
    _check_limits(s)
    _check_integrated(s)
    # the oblique leg: components stay within their own axis limits, together they are tighter
    k = np.flatnonzero((s.item_index == 1))
    assert np.abs(s.v_c[k, 2]).max() <= 1.0 + TOL


def test_integrated_digital8(d8):
    _check_integrated(d8[1])


def test_step_through_pt2_is_infeasible_ramp_is_feasible():
    """Erratum 12: a 3 m/s joystick step through the t_p = 0.2 s PT2 (eq. 96) asks 5.5 m/s^2;
    the ramped command asks no more than its acceleration limit."""
    tp, dt = 0.2, 1e-3

    def pt2_peak_accel(rc):
        r = v = 0.0
        peak = 0.0
        for k in range(len(rc) - 1):           # RK2 on (r, v), input linear within the step
            a1 = (rc[k] - r) / tp ** 2 - 2 * v / tp
            rm, vm = r + 0.5 * dt * v, v + 0.5 * dt * a1
            a2 = (0.5 * (rc[k] + rc[k + 1]) - rm) / tp ** 2 - 2 * vm / tp
            r, v = r + dt * vm, v + dt * a2
            peak = max(peak, abs(a1))
        return peak

    t = np.arange(0, 8.0, dt)
    step = pt2_peak_accel(3.0 * t)
    assert step == pytest.approx(3.0 / (math.e * tp), rel=0.01)     # 5.5 m/s^2
    s = sample([LocalItem(0, MAV_CMD_NAV_WAYPOINT, (0.0, 30.0, 0.0))], dt, 8.0)
    ramp = pt2_peak_accel(s.r_c[:, 1])
    assert ramp <= LIM.accel_horizontal_m_s2 * 1.01


# ------------------------------------------------------------------ arrival, stop, loiter

def _legs(s):
    """(k_start, k_reached, start point, end point) of each reached NAV item."""
    out = []
    first = {}
    for k, seq in enumerate(s.item_index.tolist()):
        first.setdefault(seq, k)
    for k, seq in s.events:
        out.append((seq, first[seq], k))
    return out


@pytest.mark.parametrize("which", ["digital8", "mixed"])
def test_arrives_exactly_and_stops_without_overshoot(which, d8):
    if which == "digital8":
        mission, s = d8
        items = pm.to_local(mission)
    else:
        items = _mixed_items()
        s = sample(items, DT, 80.0)
    by_seq = {it.seq: it for it in items}
    reached = [seq for _, seq in s.events]
    nav = [it.seq for it in items if it.command != MAV_CMD_DO_CHANGE_SPEED]
    assert reached == nav                                   # every NAV item reached once, in order
    for seq, k0, k1 in _legs(s):
        it = by_seq[seq]
        p0, p1 = s.r_c[k0], s.r_c[k1]
        target = [p0[i] if math.isnan(it.position[i]) else it.position[i] for i in range(3)]
        if it.command == MAV_CMD_NAV_LAND:
            target[2] = LIM.ground_z_m
        if it.command == MAV_CMD_NAV_TAKEOFF:
            target[:2] = p0[:2]
        assert tuple(p1) == tuple(target)                   # exactly, bit for bit
        assert np.all(s.v_c[k1] == 0.0)
        # the command never passes the end point: projection on the leg stays <= its length
        d = np.asarray(target) - p0
        L = np.linalg.norm(d)
        if L > 0:
            proj = (s.r_c[k0:k1 + 1] - p0) @ (d / L)
            assert proj.max() <= L + 1e-9 and proj.min() >= -1e-9
            assert np.all(np.diff(proj) >= -1e-12)            # monotone, no back and forth


def test_loiter_and_hold_times(d8):
    mission, s = d8
    items = pm.to_local(mission)
    loiter_seq = items[-1].seq
    k_reached = [k for k, seq in s.events if seq == loiter_seq][0]
    k_done = int(np.flatnonzero(s.complete)[0])
    assert (k_done - k_reached) * DT == pytest.approx(60.0, abs=DT)
    assert np.all(s.r_c[k_reached:] == s.r_c[k_reached])      # stands still while loitering
    # waypoint hold time (param1) in the mixed mission
    s2 = sample(_mixed_items(), DT, 80.0)
    k1 = [k for k, seq in s2.events if seq == 1][0]
    k2 = int(np.flatnonzero(s2.item_index == 2)[0])
    assert (k2 - k1) * DT == pytest.approx(1.5, abs=DT)
    k3 = [k for k, seq in s2.events if seq == 3][0]
    k4 = int(np.flatnonzero(s2.item_index == 4)[0])
    assert (k4 - k3) * DT == pytest.approx(4.0, abs=DT)


def test_digital8_lasts_180_s_and_starts_eastwards(d8):
    mission, s = d8
    assert s.complete_time_s() == pytest.approx(180.0, abs=1.0)
    events = {seq: s.t_s[k] for k, seq in s.events}
    loc = pm.to_local(mission)
    assert events[loc[3].seq] == pytest.approx(19.0, abs=DT)          # take-off 15 m
    assert events[loc[-1].seq] == pytest.approx(120.0, abs=0.1)       # maneuver done at 120 s
    # take-off is vertical, then the first horizontal motion is due east
    vh = np.hypot(s.v_c[:, 0], s.v_c[:, 1])
    k = int(np.flatnonzero(vh > 0)[0])
    assert s.t_s[k] == pytest.approx(19.0, abs=2 * DT)
    assert s.v_c[k, 1] > 0 and abs(s.v_c[k, 0]) < 1e-5 * s.v_c[k, 1]    # meridian convergence
    kmax = k + int(np.argmax(s.v_c[k:k + 20000, 1]))
    assert s.v_c[kmax, 1] == pytest.approx(3.0, abs=1e-6)
    assert np.all(s.r_c[:k, :2] == 0.0)
    # the whole path: seven segments of an 8, 25 m wide and 2 x 30 m tall
    assert s.r_c[:, 1].min() == pytest.approx(0.0, abs=1e-9)
    assert s.r_c[:, 1].max() == pytest.approx(25.0, abs=0.01)
    assert s.r_c[:, 0].max() == pytest.approx(30.0, abs=0.01)
    assert s.r_c[:, 0].min() == pytest.approx(-30.0, abs=0.01)
    assert s.r_c[-1] == pytest.approx([0.0, 25.0, -15.0], abs=0.01)
    rows = timeline(s)
    assert rows[-1].startswith("mission complete at 179.99")


def test_short_hop_under_30_s_and_lands():
    s = sample(pm.load_mission(ROOT / "missions" / "short_hop.plan"), DT, 40.0)
    t_done = s.complete_time_s()
    assert 10.0 < t_done < 30.0
    assert s.r_c[-1][2] == LIM.ground_z_m and abs(s.r_c[-1][1] - 5.0) < 0.01
    assert (-s.r_c[:, 2]).max() == pytest.approx(3.0, abs=1e-12)
    _check_limits(s)


# ------------------------------------------------------------------ stepper == sample

def test_stepper_and_sample_agree_bit_for_bit(d8):
    mission, s = d8
    gen = TrajectoryGenerator(mission)
    n = len(s.t_s)
    r = np.empty((n, 3))
    v = np.empty((n, 3))
    idx = np.empty(n, dtype=np.int64)
    events = []
    for k in range(n):
        out = gen.step(DT)
        r[k], v[k], idx[k] = out.r_c, out.v_c, out.item_index
        events += [(k, seq) for seq in out.reached]
    assert np.array_equal(r, s.r_c) and np.array_equal(v, s.v_c)
    assert np.array_equal(idx, s.item_index) and tuple(events) == s.events
    assert gen.complete


def test_step_unpacks_and_reports_items(d8):
    mission, _ = d8
    gen = TrajectoryGenerator(mission)
    r_c, v_c, item, reached = gen.step(0.004)
    assert r_c.shape == (3,) and v_c.shape == (3,)
    assert item == 3 and reached == ()                     # DO_ items run at once; take-off
    assert gen.time_us == 4000
    with pytest.raises(ValueError):
        gen.step(0.0)
    with pytest.raises(ValueError):
        gen.step(1.5e-7)                                   # not a whole microsecond


# ------------------------------------------------------------------ hold, land, resume

@pytest.mark.parametrize("t_hold", [25.0, 20.5, 32.0])     # cruise, accelerating, decelerating
def test_hold_stops_within_v_over_a(t_hold, d8):
    mission, _ = d8
    gen = TrajectoryGenerator(mission)
    n = int(round(t_hold / DT))
    for _ in range(n):
        out = gen.step(DT)
    v0 = np.linalg.norm(out.v_c)
    assert v0 > 0.1
    r_hold = out.r_c.copy()
    gen.hold()
    assert gen.paused == "hold"
    vs, rs = [out.v_c], [out.r_c]
    for _ in range(int(20.0 / DT)):
        o = gen.step(DT)
        vs.append(o.v_c)
        rs.append(o.r_c)
        assert o.reached == ()
    vs, rs = np.array(vs), np.array(rs)
    speed = np.linalg.norm(vs, axis=1)
    k_stop = int(np.flatnonzero(speed == 0.0)[0])
    assert k_stop * DT <= v0 / LIM.accel_horizontal_m_s2 + DT
    assert np.all(rs[k_stop:] == rs[k_stop])                   # then it stays put
    dv = np.diff(vs, axis=0) / DT
    assert np.linalg.norm(dv, axis=1).max() <= LIM.accel_horizontal_m_s2 * (1 + 1e-9)
    # it stops ahead of where hold was asked, along the way it was going, by v^2/(2a)
    travel = np.linalg.norm(rs[k_stop] - r_hold)
    assert travel == pytest.approx(v0 ** 2 / (2 * LIM.accel_horizontal_m_s2), rel=1e-3, abs=5e-3)
    # resume: the interrupted item is flown to its end and the mission completes
    gen.resume()
    assert gen.paused is None
    for _ in range(int(200.0 / DT)):
        gen.step(DT)
        if gen.complete:
            break
    assert gen.complete


def test_land_command_descends_at_descent_speed():
    items = [LocalItem(0, MAV_CMD_NAV_TAKEOFF, (NAN, NAN, -10.0)),
             LocalItem(1, MAV_CMD_NAV_WAYPOINT, (40.0, 0.0, -10.0))]
    lim = TrajectoryLimits(speed_descent_m_s=0.5)
    gen = TrajectoryGenerator(items, lim)
    for _ in range(int(24.0 / DT)):                           # on the leg, cruising north
        out = gen.step(DT)
    assert out.v_c[0] > 2.0
    gen.land()
    vz = []
    for _ in range(int(60.0 / DT)):
        out = gen.step(DT)
        vz.append(out.v_c[2])
        assert np.hypot(*out.v_c[:2]) <= 3.0
    assert gen.landed
    assert out.r_c[2] == lim.ground_z_m and np.all(out.v_c == 0.0)
    assert max(vz) == pytest.approx(0.5, abs=1e-12)


def test_autocontinue_zero_waits_for_resume():
    items = [LocalItem(0, MAV_CMD_NAV_TAKEOFF, (NAN, NAN, -3.0), autocontinue=False),
             LocalItem(1, MAV_CMD_NAV_WAYPOINT, (0.0, 5.0, -3.0))]
    gen = TrajectoryGenerator(items)
    for _ in range(int(30.0 / DT)):
        out = gen.step(DT)
    assert gen.paused == "stop" and out.item_index == 0 and not gen.complete
    assert tuple(out.r_c) == (0.0, 0.0, -3.0)
    gen.resume()
    seen = []
    for _ in range(int(30.0 / DT)):
        out = gen.step(DT)
        seen += out.reached
    assert seen == [1] and gen.complete and tuple(out.r_c) == (0.0, 5.0, -3.0)


def test_loiter_unlimited_never_completes():
    items = [LocalItem(0, MAV_CMD_NAV_TAKEOFF, (NAN, NAN, -2.0)),
             LocalItem(1, MAV_CMD_NAV_LOITER_UNLIM, (3.0, 0.0, -2.0), hold_s=math.inf),
             LocalItem(2, MAV_CMD_NAV_LAND)]
    s = sample(items, 0.01, 120.0)
    assert not s.complete.any() and s.item_index[-1] == 1
    assert tuple(s.r_c[-1]) == (3.0, 0.0, -2.0)


def test_change_speed_overrides_and_takeoff_above_altitude():
    items = [LocalItem(0, MAV_CMD_DO_CHANGE_SPEED, speed_type=1, speed=1.5),
             LocalItem(1, MAV_CMD_DO_CHANGE_SPEED, speed_type=2, speed=0.5),
             LocalItem(2, MAV_CMD_NAV_TAKEOFF, (NAN, NAN, -5.0)),
             LocalItem(3, MAV_CMD_NAV_WAYPOINT, (0.0, 20.0, -5.0)),
             LocalItem(4, MAV_CMD_NAV_TAKEOFF, (NAN, NAN, -4.0))]   # already higher: at once
    s = sample(items, DT, 40.0)
    assert np.hypot(s.v_c[:, 0], s.v_c[:, 1]).max() == pytest.approx(1.5, abs=1e-12)
    assert (-s.v_c[:, 2]).max() == pytest.approx(0.5, abs=1e-12)
    reached = {seq: k for k, seq in s.events}
    assert reached[4] == reached[3] and s.complete.any()
    _check_limits(s, v_h=1.5, v_up=0.5)


def test_start_position_is_where_the_vehicle_is():
    items = [LocalItem(0, MAV_CMD_NAV_TAKEOFF, (NAN, NAN, -3.0))]
    s = sample(items, DT, 10.0, start_ned=(1.0, 2.0, -0.2))
    assert tuple(s.r_c[0]) == (1.0, 2.0, -0.2) and tuple(s.r_c[-1]) == (1.0, 2.0, -3.0)


# ------------------------------------------------------------------ optional jerk limit

def test_jerk_limited_profiles():
    lim = TrajectoryLimits(jerk_horizontal_m_s3=0.5, jerk_vertical_m_s3=0.5)
    items = _mixed_items() + [LocalItem(5, MAV_CMD_NAV_WAYPOINT, (0.0, 40.0, -10.0))]
    items[-2], items[-1] = items[-1], items[-2]            # land last
    items = [LocalItem(i, it.command, it.position, it.hold_s) for i, it in enumerate(items)]
    s = sample(items, DT, 150.0, lim)
    assert s.complete.any()
    _check_limits(s, lim)
    _check_integrated(s)
    jerk = np.diff(s.a_c, axis=0) / DT
    assert np.abs(jerk).max() <= 0.5 * (1 + 1e-6)
    dv = np.diff(s.v_c, axis=0)
    assert np.abs(np.diff(dv, axis=0)).max() / DT ** 2 <= 0.5 * 1.01    # from v_c alone
    # arrival still exact
    reached = dict((seq, k) for k, seq in s.events)
    assert tuple(s.r_c[reached[4]]) == (0.0, 40.0, -10.0)
    # and a hold with a jerk limit stops smoothly too
    gen = TrajectoryGenerator([LocalItem(0, MAV_CMD_NAV_WAYPOINT, (60.0, 0.0, 0.0))], lim)
    for _ in range(int(9.0 / DT)):                             # still accelerating
        out = gen.step(DT)
    gen.hold()
    acc = [gen.acceleration]
    for _ in range(int(30.0 / DT)):
        out = gen.step(DT)
        acc.append(gen.acceleration)
        assert out.v_c[0] >= 0.0
    acc = np.array(acc)
    assert np.all(out.v_c == 0.0)
    assert np.abs(np.diff(acc, axis=0)).max() / DT <= 0.5 * (1 + 1e-6)
    assert np.abs(acc).max() <= 0.5 + 1e-12


def test_limits_are_checked():
    with pytest.raises(ValueError, match="accel_horizontal_m_s2"):
        TrajectoryLimits(accel_horizontal_m_s2=0.0)
    with pytest.raises(ValueError, match="jerk_vertical_m_s3"):
        TrajectoryLimits(jerk_vertical_m_s3=-1.0)
    with pytest.raises(TypeError):
        TrajectoryGenerator([("not", "an item")])
    lim = TrajectoryLimits.from_table({"accel_horizontal_m_s2": 0.4}, "v.toml [trajectory]")
    assert lim.accel_horizontal_m_s2 == 0.4 and lim.accel_vertical_m_s2 == 0.25
    with pytest.raises(ValueError, match=r"v.toml \[trajectory\]: unknown key 'accel'"):
        TrajectoryLimits.from_table({"accel": 0.4}, "v.toml [trajectory]")
    with pytest.raises(ValueError, match=r"v.toml: TrajectoryLimits.speed_climb_m_s"):
        TrajectoryLimits.from_table({"speed_climb_m_s": -1}, "v.toml")


def test_peeked_steps_are_the_steps():
    """peek() evaluated ahead and step_peeked() give _step_raw's outputs bit for bit over a whole
    mission with holds, resumes and a landing; a peek made stale by a change is refused."""
    items = _mixed_items()
    ref, gen = TrajectoryGenerator(items, LIM), TrajectoryGenerator(items, LIM)
    used = refused = 0
    for k in range(40_000):
        for g in (ref, gen):                  # commands between steps, as a ground station sends them
            if k == 3000:
                g.hold()
            elif k == 5000:
                g.resume()
            elif k == 16000:
                g.land()
        peek = gen.peek() if k % 7 else None     # sometimes none: the ordinary step
        if k in (2999, 15999) and peek is not None:
            gen2_stale = peek
        want = ref._step_raw(4000)
        got = gen.step_peeked(peek, 4000) if peek is not None else None
        if got is None:
            got = gen._step_raw(4000)
        else:
            used += 1
        assert got == want, k
        if k in (3000, 16000):               # the peek of the step before the command is stale now
            assert gen.step_peeked(gen2_stale, 4000) is None
            refused += 1
        if ref.landed and ref.paused is None and k > 20000:
            break
    assert used > 0.8 * k and refused == 2 and ref.landed
    assert gen.peek()[1:] == ref.peek()[1:] and gen.time_us == ref.time_us
