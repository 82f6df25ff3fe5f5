"""Offboard control (flightsw/offboard.py, the autopilot's OFFBOARD mode) and the yaw commands that
feed eq. (95): type_mask and frames of SET_POSITION_TARGET_LOCAL_NED, the refusals, the shaper's
limits, PX4's stream rules (switch only while setpoints flow, failsafe when they stop), the yaw of
mission items (param4) and CONDITION_YAW (issue 13, item 2). Messages go through pymavlink's
packer and parser; the plant is the stand-in's real one."""
import math
from dataclasses import replace

import pytest

from flightsw.autopilot import ACCEPTED, DENIED, TEMPORARILY_REJECTED
from flightsw.control.trajectory import TrajectoryLimits
from flightsw.modes import Mode
from flightsw.offboard import OffboardShaper, Setpoint, parse_setpoint, wrap_pi
from protocol import mavlink_vamex as mav
from protocol.missions import load_mission
from test_fsw_autopilot import CFG, SHORT_HOP, CmdRig, _wire, fly, make_ap
from tests.fsw_standin import PlantStandIn

NAN = math.nan
# MAVSDK 4.1's masks (offboard_impl.cpp): position + yaw, velocity + yaw, position + velocity + yaw
POS_YAW = 8 | 16 | 32 | 64 | 128 | 256 | 2048
VEL_YAW = 1 | 2 | 4 | 64 | 128 | 256 | 2048
POS_VEL_YAW = 64 | 128 | 256 | 2048


def sp_msg(frame=1, mask=POS_YAW, x=0.0, y=0.0, z=0.0, vx=0.0, vy=0.0, vz=0.0, yaw=0.0, yaw_rate=0.0):
    return _wire(mav.MAVLink_set_position_target_local_ned_message(0, 1, 1, frame, mask, x, y, z, vx, vy, vz,
                                                                   0.0, 0.0, 0.0, yaw, yaw_rate))


def _same(a, b):
    return all((math.isnan(u) and math.isnan(v)) or abs(u - v) < 1e-6 for u, v in zip(a, b))


def test_type_mask_selects_position_velocity_yaw_and_yaw_rate_per_axis():
    sp = parse_setpoint(sp_msg(mask=POS_YAW, x=3, y=2, z=-3, vx=9, yaw=1.5), (0, 0, 0), 0.0)
    assert _same(sp.position, (3, 2, -3)) and _same(sp.velocity, (NAN,) * 3) and sp.yaw == 1.5
    assert math.isnan(sp.yaw_rate)
    sp = parse_setpoint(sp_msg(mask=VEL_YAW | 1024, x=9, vx=1, vy=-1, vz=0.5), (0, 0, 0), 0.0)
    assert _same(sp.position, (NAN,) * 3) and _same(sp.velocity, (1, -1, 0.5)) and math.isnan(sp.yaw)
    sp = parse_setpoint(sp_msg(mask=POS_VEL_YAW, x=1, y=2, z=-3, vx=0.5, vy=0, vz=0, yaw=0.2), (0, 0, 0), 0.0)
    assert _same(sp.position, (1, 2, -3)) and _same(sp.velocity, (0.5, 0, 0))
    # altitude hold with a horizontal velocity: z position, x/y velocity (per axis, as PX4)
    sp = parse_setpoint(sp_msg(mask=1 | 2 | 32 | 448 | 1024 | 2048, z=-4, vx=1, vy=2), (0, 0, 0), 0.0)
    assert _same(sp.position, (NAN, NAN, -4)) and _same(sp.velocity, (1, 2, NAN))
    sp = parse_setpoint(sp_msg(mask=1 | 2 | 4 | 8 | 16 | 32 | 448 | 1024, yaw_rate=0.3), (0, 0, 0), 0.0)
    assert sp.yaw_rate == pytest.approx(0.3) and math.isnan(sp.yaw)


def test_frames_as_px4_takes_them():
    here, east = (1.0, 1.0, -3.0), math.pi / 2
    off = parse_setpoint(sp_msg(frame=7, x=1, y=0, z=-1), here, east)                # LOCAL_OFFSET_NED
    assert _same(off.position, (2, 1, -4))
    body = parse_setpoint(sp_msg(frame=8, mask=VEL_YAW, vx=1, vy=0), here, east)    # BODY_NED: forward = east
    assert _same(body.velocity, (0, 1, 0))
    abs_pos = parse_setpoint(sp_msg(frame=8, x=5, y=6, z=-2), here, east)            # positions as LOCAL_NED
    assert _same(abs_pos.position, (5, 6, -2))
    boff = parse_setpoint(sp_msg(frame=9, x=1, y=0, z=0), here, east)                # BODY_OFFSET_NED
    assert _same(boff.position, (1, 2, -3))


@pytest.mark.parametrize("msg, why", [
    (sp_msg(frame=0), "frame 0 not supported"),                   # GLOBAL: not a local setpoint
    (sp_msg(frame=12), "frame 12 not supported"),                 # BODY_FRD
    (sp_msg(x=NAN), "x is nan"),
    (sp_msg(mask=VEL_YAW, vz=math.inf), "vz is inf"),
    (sp_msg(yaw=NAN, mask=POS_YAW), "yaw is nan"),
    (sp_msg(mask=POS_YAW & ~64), "acceleration/force"),
    (sp_msg(mask=4095), "ignores every field"),
    (sp_msg(frame=9, mask=POS_YAW | 2), "x and y"),
])
def test_a_bad_setpoint_is_refused_with_its_reason(msg, why):
    got = parse_setpoint(msg, (0, 0, 0), 0.0)
    assert isinstance(got, str) and why in got, got


def test_a_nan_in_an_ignored_field_is_no_fault():
    sp = parse_setpoint(sp_msg(mask=POS_YAW, x=1, y=1, z=-1, vx=NAN, yaw_rate=NAN), (0, 0, 0), 0.0)
    assert isinstance(sp, Setpoint)


def test_the_shaper_arrives_exactly_within_speed_and_acceleration_limits_and_never_passes():
    lim = TrajectoryLimits()
    dt = 0.004
    for target in ((5.0, 0.0, -3.0), (-2.0, 7.0, -1.0), (0.01, 0.0, 0.0)):
        sh = OffboardShaper(lim, (0.0, 0.0, 0.0))
        sp = Setpoint(position=target)
        v0 = (0.0, 0.0, 0.0)
        for _ in range(int(20 / dt)):
            r, v = sh.step(sp, dt)
            assert math.hypot(v[0], v[1]) <= lim.speed_horizontal_m_s + 1e-12
            assert -lim.speed_climb_m_s - 1e-12 <= v[2] <= lim.speed_descent_m_s + 1e-12
            assert math.hypot(v[0] - v0[0], v[1] - v0[1]) <= lim.accel_horizontal_m_s2 * dt + 1e-12
            assert abs(v[2] - v0[2]) <= lim.accel_vertical_m_s2 * dt + 1e-12
            for i in range(3):                        # never beyond the target (to micrometres: steps)
                assert (target[i] - r[i]) * target[i] >= -1e-5 * abs(target[i])
            v0 = v
        assert r == target and v == (0.0, 0.0, 0.0)
    sh = OffboardShaper(lim, (0.0, 0.0, -3.0))        # a velocity setpoint: eq. (122)'s integral
    r0 = sh.r[0]
    for _ in range(int(10 / dt)):
        r, v = sh.step(Setpoint(velocity=(1.0, NAN, NAN)), dt)
    assert v[0] == pytest.approx(1.0) and r[0] - r0 == pytest.approx(10.0 - 1.0 / (2 * lim.accel_horizontal_m_s2), abs=0.01)


def test_the_switch_needs_a_stream_and_a_lost_stream_holds_where_it_is():
    rig = CmdRig()
    rig.fly(0.1)
    ap = rig.ap
    assert rig.long(mav.MAV_CMD_DO_SET_MODE, 1, 6, 0)[0] == TEMPORARILY_REJECTED      # disarmed
    rig.long(mav.MAV_CMD_COMPONENT_ARM_DISARM, 1)
    assert rig.long(mav.MAV_CMD_DO_SET_MODE, 1, 6, 0)[0] == TEMPORARILY_REJECTED      # no stream
    assert any("no offboard setpoint stream" in t for _, t in ap.events)
    assert ap.offboard_setpoint(sp_msg(frame=0)) is False                             # refused: not a sign of a stream
    assert rig.long(mav.MAV_CMD_DO_SET_MODE, 1, 6, 0)[0] == TEMPORARILY_REJECTED
    target = sp_msg(x=3, y=2, z=-3, yaw=math.pi / 2)
    assert ap.offboard_setpoint(target) is True
    rig.fly(1.2)                                                                      # too old now (COM_OF_LOSS_T 1 s)
    assert rig.long(mav.MAV_CMD_DO_SET_MODE, 1, 6, 0)[0] == TEMPORARILY_REJECTED
    ap.offboard_setpoint(target)
    assert rig.long(mav.MAV_CMD_DO_SET_MODE, 1, 6, 0)[0] == ACCEPTED and ap.mode == Mode.OFFBOARD
    for _ in range(64):                                                               # 4 Hz stream, 16 s
        ap.offboard_setpoint(target)
        rig.fly(0.25)
    x = rig.sim.x
    assert math.dist(x[0:3], (3, 2, -3)) < 0.1 and abs(math.degrees(ap.yaw) - 90.0) < 2.0
    ap.drain_events()
    rig.fly(CFG.offboard_loss_timeout_s + 0.1)                                        # the stream stops
    assert ap.mode == Mode.HOLD
    assert any("Failsafe: offboard setpoints lost" in t for _, t in ap.events)
    held = rig.sim.x[0:3].copy()
    rig.fly(4.0)
    assert math.dist(rig.sim.x[0:3], held) < 0.1                                      # holds where it was


def test_a_yaw_rate_setpoint_turns_at_that_rate_and_the_failsafe_can_land():
    rig = CmdRig()
    ap = rig.ap
    ap.config = replace(CFG, offboard_loss_action="land")
    rig.fly(0.1)
    rig.long(mav.MAV_CMD_COMPONENT_ARM_DISARM, 1)
    climb = sp_msg(mask=1 | 2 | 8 | 16 | 32 | 448 | 1024 | 2048, z=-2)              # z only
    spin = sp_msg(mask=1 | 2 | 8 | 16 | 32 | 448 | 1024, z=-2, yaw_rate=0.1)         # z, yaw rate
    ap.offboard_setpoint(climb)
    assert rig.long(mav.MAV_CMD_DO_SET_MODE, 1, 6, 0)[0] == ACCEPTED
    for _ in range(40):
        ap.offboard_setpoint(climb)
        rig.fly(0.25)
    assert abs(rig.sim.x[2] + 2.0) < 0.05 and abs(rig.sim.x[0]) < 0.05 and abs(rig.sim.x[1]) < 0.05
    yaw0 = ap.yaw
    for _ in range(40):
        ap.offboard_setpoint(spin)
        rig.fly(0.25)
    # the PT1 of eq. (95) (1.25 s) lags the 0.1 rad/s command: about 10 s x 0.1 - 1.25 x 0.1
    assert wrap_pi(ap.yaw - yaw0) == pytest.approx(1.0 - 0.125, abs=0.08)
    rig.fly(CFG.offboard_loss_timeout_s + 0.1)
    assert ap.mode == Mode.LAND


def test_waypoint_yaw_and_condition_yaw_reach_the_yaw_loop():
    m = load_mission(SHORT_HOP)
    items = [replace(it, param4=90.0) if it.command == 16 else it for it in m.items]   # the waypoint: face east
    ap = make_ap(mission=replace(m, items=tuple(items)))
    sim = PlantStandIn()
    sim.step_autopilot(ap)
    ap.arm(hil_fresh=True)
    ap.start_mission()
    fly(ap, sim, 5.0)                                          # taking off: no yaw asked yet
    assert abs(math.degrees(ap.yaw)) < 0.5
    fly(ap, sim, 15.0)                                         # on to the waypoint and down
    assert abs(math.degrees(ap.yaw) - 90.0) < 3.0
    rig = CmdRig()
    rig.fly(0.1)
    rig.long(mav.MAV_CMD_COMPONENT_ARM_DISARM, 1)
    assert rig.long(mav.MAV_CMD_CONDITION_YAW, 45.0)[0] == TEMPORARILY_REJECTED        # on the ground
    rig.long(mav.MAV_CMD_NAV_TAKEOFF, 0, 0, 0, NAN, NAN, NAN, 2.0)
    rig.fly(8.0)
    assert rig.long(mav.MAV_CMD_CONDITION_YAW, NAN)[0] == DENIED
    assert rig.long(mav.MAV_CMD_CONDITION_YAW, 45.0, 0, 0, 2)[0] == DENIED            # param4 0/1 only
    assert rig.long(mav.MAV_CMD_CONDITION_YAW, -60.0, 10.0, 0, 0)[0] == ACCEPTED      # absolute, 10 deg/s
    rig.fly(3.0)
    # 10 deg/s through the PT1 of eq. (95): 10 (t - t_wz (1 - exp(-t / t_wz))) = 18.6 deg at 3 s
    assert -20.0 < math.degrees(rig.ap.yaw) < -17.0
    rig.fly(12.0)
    assert abs(math.degrees(rig.ap.yaw) + 60.0) < 2.0
    assert rig.long(mav.MAV_CMD_CONDITION_YAW, 30.0, 0, 1, 1)[0] == ACCEPTED          # relative: -30
    rig.fly(12.0)
    assert abs(math.degrees(rig.ap.yaw) + 30.0) < 2.0


def test_a_setpoint_on_the_ground_lands_and_the_vehicle_disarms_as_after_a_landing():
    rig = CmdRig()
    ap = rig.ap
    rig.fly(0.1)
    rig.long(mav.MAV_CMD_COMPONENT_ARM_DISARM, 1)
    up = sp_msg(mask=1 | 2 | 8 | 16 | 32 | 448 | 1024 | 2048, z=-2)
    down = sp_msg(mask=1 | 2 | 8 | 16 | 32 | 448 | 1024 | 2048, z=0.0)     # below the resting height
    ap.offboard_setpoint(up)
    assert rig.long(mav.MAV_CMD_DO_SET_MODE, 1, 6, 0)[0] == ACCEPTED
    for _ in range(40):
        ap.offboard_setpoint(up)
        rig.fly(0.25)
    assert ap.mode == Mode.OFFBOARD and abs(rig.sim.x[2] + 2.0) < 0.05
    for _ in range(60):
        ap.offboard_setpoint(down)
        rig.fly(0.25)
        if ap.mode != Mode.OFFBOARD:
            break
    assert ap.mode == Mode.LANDED and abs(rig.sim.x[2] + 0.2) < CFG.land_detect_height_m
    rig.fly(CFG.disarm_after_landing_s + 0.5)
    assert ap.mode == Mode.DISARMED and abs(rig.sim.x[2] + 0.2) < 0.02   # on its legs
