"""The flight-software step (flightsw/autopilot.py) and its mode machine (flightsw/modes.py), pure,
driven by a lockstep stand-in of the simulator (the real plant, states through the codec)."""
import math
import struct

import numpy as np
import pytest

from flightsw.control import controller as C
from flightsw import modes as M
from flightsw.autopilot import (ACCEPTED, DENIED, TEMPORARILY_REJECTED, Autopilot)
from flightsw.autopilot_config import AutopilotConfigError, load_autopilot_config, parse_autopilot_config
from flightsw.control.controller_params import load_controller_params
from flightsw.modes import Event, Mode
from protocol import codec
from protocol import mavlink_vamex as mav
from protocol.missions import load_mission
from sitl.closed_loop import ROOT, RunConfig, run
from tests.fsw_standin import PlantStandIn

SHORT_HOP = ROOT / "missions" / "short_hop.plan"
CP = load_controller_params()
CFG, LIMITS = load_autopilot_config(navigation="truth")


def make_ap(**kw):
    kw.setdefault("rate_hz", 250.0)
    ap = Autopilot(CP, CFG, LIMITS, **kw)
    ap.drain_events()
    return ap


def fly(ap, sim, seconds):
    for _ in range(int(round(seconds * 1e6 / sim.period_us))):
        sim.step_autopilot(ap)


# --- modes -------------------------------------------------------------------------------------
def test_px4_custom_modes_are_encoded_main_16_sub_24():
    assert M.custom_mode(Mode.MISSION) == (4 << 16) | (4 << 24) == 0x04040000
    assert M.custom_mode(Mode.HOLD) == 0x03040000
    assert M.custom_mode(Mode.LAND) == 0x06040000
    assert M.custom_mode(Mode.TAKEOFF) == 0x02040000
    assert M.custom_mode(Mode.DISARMED) == M.custom_mode(Mode.ARMED) == 0x01040000
    assert M.px4_split(0x06040000) == (4, 6)
    assert M.px4_mode_name(Mode.HOLD) == "AUTO.LOITER"


def test_mode_table_refuses_what_is_not_possible_and_accepts_repeats():
    assert M.transition(Mode.DISARMED, Event.ARM) == (Mode.ARMED, "")
    for ev in (Event.TAKEOFF, Event.MISSION, Event.HOLD, Event.LAND):
        new, why = M.transition(Mode.DISARMED, ev)
        assert new is None and "arm first" in why
    assert M.transition(Mode.ARMED, Event.HOLD)[0] is None
    assert M.transition(Mode.ARMED, Event.LAND)[0] is None
    for flying in M.FLYING_MODES:
        new, why = M.transition(flying, Event.DISARM)
        assert new is None and "in flight" in why
        assert M.transition(flying, Event.FORCE_DISARM)[0] == Mode.DISARMED
        assert M.transition(flying, Event.TAKEOFF)[0] in (None, Mode.TAKEOFF)
    assert M.transition(Mode.HOLD, Event.HOLD)[0] == Mode.HOLD          # idempotent
    assert M.transition(Mode.MISSION, Event.MISSION)[0] == Mode.MISSION
    assert M.transition(Mode.MISSION, Event.TOUCHDOWN)[0] == Mode.LANDED
    assert M.transition(Mode.LANDED, Event.DISARM_TIMEOUT)[0] == Mode.DISARMED
    assert M.transition(Mode.HOLD, Event.TOUCHDOWN)[0] is None
    for m in Mode:
        assert M.transition(m, Event.RESET)[0] == Mode.DISARMED
    assert M.landed_state(Mode.LAND) == M.LANDED_STATE_LANDING
    assert M.landed_state(Mode.MISSION) == M.LANDED_STATE_IN_AIR


# --- settings file -------------------------------------------------------------------------------
def test_autopilot_file_is_checked_naming_file_and_key():
    assert LIMITS.ground_z_m == -0.2 and CFG.idle_command == 0.05
    data = {"autopilot": dict(vars(CFG)), "trajectory": {"ground_z_m": -0.2}}
    data["autopilot"]["idle_command"] = 0.9
    with pytest.raises(AutopilotConfigError, match=r"f\.toml: autopilot\.idle_command"):
        parse_autopilot_config(data, "f.toml")
    data["autopilot"]["idle_command"] = 0.05
    data["autopilot"]["colour"] = 1
    with pytest.raises(AutopilotConfigError, match="colour: unknown key"):
        parse_autopilot_config(data, "f.toml")
    del data["autopilot"]["colour"]
    data["trajectory"]["speed_climb_m_s"] = -1.0
    with pytest.raises(AutopilotConfigError, match="speed_climb_m_s"):
        parse_autopilot_config(data, "f.toml")


# --- measurement --------------------------------------------------------------------------------
def test_measurement_is_bit_identical_to_the_codec_decoders():
    rng = np.random.default_rng(3)
    ap = make_ap()
    for k in range(50):
        r = rng.normal(0, 30, 3)
        q = rng.normal(0, 1, 4)
        q /= np.linalg.norm(q)
        hil = codec.encode_hil_state(k, r, rng.normal(0, 3, 3), q, rng.normal(0, 1, 3), (0, 0, 0))
        rope = codec.encode_rope_state(k, rng.normal(0, 5, 3), rng.normal(0, 1, 3), 5.3, 0.18, 0.3, 1.0)
        ap.step(hil, rope)
        d, e = codec.decode_hil_state(hil), codec.decode_rope_state(rope)
        want = np.concatenate([d["pos_ned"], d["vel_ned"], d["quat_wxyz"], d["omega_body"],
                               e["r_rel_ned"], e["v_rel_ned"]])
        assert ap.meas.tobytes() == want.tobytes()


def _bad(hil, **changes):
    for k, v in changes.items():
        setattr(hil, k, v)
    return hil


@pytest.mark.parametrize("fault", ["nan_quat", "inf_rate", "lat", "zero_quat", "rope_nan", "rope_length", "garbage"])
def test_a_bad_state_never_reaches_the_controller(fault):
    ap = make_ap(autostart=True, mission=load_mission(SHORT_HOP))
    sim = PlantStandIn()
    fly(ap, sim, 1.0)
    steps, meas, x = ap.stats.steps, ap.meas.copy(), ap.x.copy()
    held = ap.controls
    hil, rope = sim.messages()
    if fault == "nan_quat":
        hil.attitude_quaternion = [math.nan, 0.0, 0.0, 0.0]
    elif fault == "inf_rate":
        hil.yawspeed = math.inf
    elif fault == "lat":
        hil.lat = 950_000_000
    elif fault == "zero_quat":
        hil.attitude_quaternion = [0.0, 0.0, 0.0, 0.0]
    elif fault == "rope_nan":
        rope.vx = math.nan
    elif fault == "rope_length":
        rope.length = -1.0
    else:
        hil.attitude_quaternion = None
    out = ap.step(hil, rope)
    assert out.time_usec == sim.t_us and out.flags == 1
    assert list(out.controls) == held                 # the last good command, held
    assert ap.stats.bad_states == 1 and ap.stats.steps == steps
    assert ap.meas.tobytes() == meas.tobytes() and ap.x.tobytes() == x.tobytes()
    assert any(sev == mav.MAV_SEVERITY_ERROR and "bad HIL state" in t for sev, t in ap.drain_events())
    sim.apply(out)
    fly(ap, sim, 0.2)                                  # and it goes on with good states
    assert ap.stats.steps > steps and ap.mode == Mode.MISSION


# --- lockstep ---------------------------------------------------------------------------------
def test_controls_are_what_the_codec_encodes():
    ap = make_ap(autostart=True, mission=load_mission(SHORT_HOP))
    sim = PlantStandIn()
    for _ in range(300):
        out = sim.step_autopilot(ap)
    u_c = np.array(out.controls[:6], dtype=np.float64) * CP.vehicle.omega_sq_max
    ref = codec.encode_actuator_controls(out.time_usec, ap.u, armed=True,
                                         omega_max=CP.vehicle.rpm_max * math.pi / 30.0)
    packer = mav.MAVLink(None, 1, 1)
    assert out.pack(packer)[10:] == ref.pack(mav.MAVLink(None, 1, 1))[10:]   # payload and CRC
    assert out.mode == mav.MAV_MODE_FLAG_SAFETY_ARMED
    assert list(out.controls[6:]) == [0.0] * 10
    assert np.all((u_c >= 0) & (u_c <= CP.vehicle.omega_sq_max))


def test_a_resent_state_is_answered_from_the_cache_and_never_stepped_twice():
    ap = make_ap(autostart=True, mission=load_mission(SHORT_HOP))
    sim = PlantStandIn()
    fly(ap, sim, 1.0)
    hil, rope = sim.messages()
    a = ap.step(hil, rope)
    steps, x = ap.stats.steps, ap.x.copy()
    b = ap.step(hil, rope)
    c = ap.step(*sim.messages())
    assert b is a and c is a
    assert ap.stats.steps == steps and ap.stats.resent == 2
    assert ap.x.tobytes() == x.tobytes()


def test_fixed_control_rate_with_a_faster_simulator_holds_the_command_in_between():
    ap = make_ap(autostart=True, mission=load_mission(SHORT_HOP))
    sim = PlantStandIn(period_us=1000)           # exchanges at 1 kHz, control at 250 Hz
    outs = [sim.step_autopilot(ap) for _ in range(400)]
    assert ap.stats.steps == 100 and ap.stats.exchanges == 400
    for k in range(0, 400, 4):
        assert outs[k + 1].controls == outs[k].controls == outs[k + 3].controls
    changes = sum(outs[k].controls != outs[k - 1].controls for k in range(1, 400))
    assert 90 <= changes <= 99                   # only at the control instants


def test_slower_simulator_steps_every_exchange_with_its_period():
    ap = make_ap(rate_hz=1000.0, autostart=True, mission=load_mission(SHORT_HOP))
    sim = PlantStandIn(period_us=3000)           # 3 ms exchanges against 1 ms control period
    fly(ap, sim, 3.0)
    assert ap.stats.steps == ap.stats.exchanges == 1000
    assert ap._dt_us() == 3000


def test_short_hop_with_autostart_matches_the_in_process_loop():
    """The autopilot flies missions/short_hop.plan from t = 0, lands, auto-disarms; through the
    codec's quantisation it stays within millimetres of sitl/closed_loop.py's in-process flight."""
    ap = make_ap(autostart=True, mission=load_mission(SHORT_HOP))
    sim = PlantStandIn()
    modes = []
    reached = []
    for _ in range(int(30e6 / 4000)):
        sim.step_autopilot(ap)
        modes.append(ap.mode)
        reached += ap.reached
        ap.reached.clear()
    texts = [t for _, t in ap.drain_events()]
    assert texts[:2] == ["AUTO.READY ARMED", "AUTO.MISSION MISSION: from item 0"]
    assert any(t.startswith("AUTO.LAND LANDED") for t in texts)
    assert texts[-1].startswith("AUTO.READY DISARMED: auto-disarmed")
    assert reached == [1, 2, 3]
    assert modes[0] == Mode.MISSION and modes[-1] == Mode.DISARMED
    t, r, armed, controls = sim.positions()
    ref = run(RunConfig(mission=SHORT_HOP, t_end_s=24.0, control_rate_hz=250.0, log_rate_hz=250.0))
    n = len(ref["t"])
    assert np.max(np.abs(r[:n] - ref["r"])) < 0.02
    assert abs(r[-1, 1] - 5.0) < 0.1 and abs(r[-1, 2] + 0.2) < 0.02          # landed at the waypoint
    assert np.all(controls[~armed.astype(bool)] == 0.0)                        # motors zero unless armed


def test_runs_are_bit_identical():
    logs = []
    for _ in range(2):
        ap = make_ap(autostart=True, mission=load_mission(SHORT_HOP))
        sim = PlantStandIn()
        fly(ap, sim, 6.0)
        logs.append(np.array(sim.log))
    assert logs[0].tobytes() == logs[1].tobytes()


def test_time_going_back_resets_to_disarmed_and_autostart_flies_again_identically():
    ap = make_ap(autostart=True, mission=load_mission(SHORT_HOP))
    sim = PlantStandIn()
    fly(ap, sim, 3.0)
    first = np.array(sim.log)
    ap.drain_events()
    sim.restart()
    sim.log.clear()
    fly(ap, sim, 3.0)
    assert ap.stats.time_resets == 1
    texts = [t for _, t in ap.drain_events()]
    assert "went back" in texts[0] and "DISARMED" in texts[1] and texts[2] == "AUTO.READY ARMED"
    assert np.array(sim.log).tobytes() == first.tobytes()


def test_time_going_back_without_autostart_disarms():
    ap = make_ap()
    sim = PlantStandIn()
    fly(ap, sim, 0.5)
    assert ap.arm(hil_fresh=True)[0] == ACCEPTED
    fly(ap, sim, 0.5)
    sim.restart()
    out = sim.step_autopilot(ap)
    assert ap.mode == Mode.DISARMED and out.mode == 0 and list(out.controls) == [0.0] * 16


def test_a_forward_time_jump_is_reported_and_flight_goes_on():
    ap = make_ap(autostart=True, mission=load_mission(SHORT_HOP))
    sim = PlantStandIn()
    fly(ap, sim, 2.0)
    ap.drain_events()
    sim.t_us += 5_000_000
    fly(ap, sim, 0.5)
    assert ap.stats.time_jumps == 1 and ap.mode == Mode.MISSION
    assert any("jumped" in t for _, t in ap.drain_events())


# --- ground behaviour and commands -----------------------------------------------------------
def test_motors_zero_unless_armed_and_idle_with_reinitialised_controller_on_the_ground():
    ap = make_ap()
    sim = PlantStandIn()
    out = sim.step_autopilot(ap)
    assert out.mode == 0 and list(out.controls) == [0.0] * 16
    assert ap.arm(hil_fresh=True) == (ACCEPTED, "")
    for _ in range(50):
        out = sim.step_autopilot(ap)
    idle = struct.unpack("<f", struct.pack("<f", CFG.idle_command))[0]
    assert out.mode == mav.MAV_MODE_FLAG_SAFETY_ARMED and list(out.controls[:6]) == [idle] * 6
    thrust = 6 * CP.vehicle.k_T_N_s2 * CFG.idle_command * CP.vehicle.omega_sq_max
    want = C.init_state_packed(ap.p, ap.meas, thrust)
    assert ap.x.tobytes() == want.tobytes()           # no windup on the ground
    assert ap.x[C.X_IEP:C.X_IEP + 3].tolist() == [0.0, 0.0, 0.0]


def test_arming_needs_fresh_hil_data():
    ap = make_ap()
    res, why = ap.arm(hil_fresh=True)
    assert res == TEMPORARILY_REJECTED and "HIL" in why          # nothing received yet
    PlantStandIn().step_autopilot(ap)
    assert ap.arm(hil_fresh=False)[0] == TEMPORARILY_REJECTED
    assert any("arming refused" in t for _, t in ap.drain_events())
    assert ap.mode == Mode.DISARMED
    assert ap.arm(hil_fresh=True)[0] == ACCEPTED and ap.mode == Mode.ARMED


def test_auto_disarm_when_armed_without_take_off():
    ap = make_ap()
    sim = PlantStandIn()
    sim.step_autopilot(ap)
    ap.arm(hil_fresh=True)
    fly(ap, sim, CFG.disarm_preflight_s - 0.1)
    assert ap.mode == Mode.ARMED
    fly(ap, sim, 0.2)
    assert ap.mode == Mode.DISARMED
    assert any("no take-off" in t for _, t in ap.drain_events())


def test_takeoff_hold_land_and_auto_disarm():
    ap = make_ap()
    sim = PlantStandIn()
    sim.step_autopilot(ap)
    assert ap.takeoff(2.0)[0] == TEMPORARILY_REJECTED           # not armed
    assert ap.hold()[0] == TEMPORARILY_REJECTED
    ap.arm(hil_fresh=True)
    assert ap.land()[0] == TEMPORARILY_REJECTED                 # on the ground
    assert ap.takeoff(math.nan)[0] == DENIED
    assert ap.takeoff(500.0)[0] == DENIED
    assert ap.takeoff(2.0)[0] == ACCEPTED and ap.mode == Mode.TAKEOFF
    assert ap.disarm()[0] == TEMPORARILY_REJECTED               # in flight
    fly(ap, sim, 12.0)
    assert ap.mode == Mode.HOLD                                 # take-off complete -> loiter
    assert abs(sim.x[2] + 2.0) < 0.05
    assert ap.takeoff(3.0)[0] == TEMPORARILY_REJECTED
    assert ap.land()[0] == ACCEPTED and ap.mode == Mode.LAND
    fly(ap, sim, 12.0)
    assert ap.mode in (Mode.LANDED, Mode.DISARMED)
    fly(ap, sim, CFG.disarm_after_landing_s + 0.5)
    assert ap.mode == Mode.DISARMED
    assert abs(sim.x[2] + 0.2) < 0.02


def test_hold_stops_the_mission_and_mission_start_resumes_it():
    ap = make_ap()
    sim = PlantStandIn()
    sim.step_autopilot(ap)
    assert ap.start_mission()[0] == TEMPORARILY_REJECTED        # no mission
    assert ap.set_mission(load_mission(SHORT_HOP)) == (True, "")
    assert ap.start_mission(7)[0] == DENIED
    assert ap.start_mission()[0] == TEMPORARILY_REJECTED        # disarmed
    ap.arm(hil_fresh=True)
    assert ap.start_mission()[0] == ACCEPTED
    fly(ap, sim, 9.0)                                           # on the way east
    assert ap.mission_current == 2
    assert ap.upload_allowed()[0] is False
    assert ap.set_mission(None)[0] is False                     # not while flying it
    assert ap.hold()[0] == ACCEPTED and ap.mode == Mode.HOLD
    assert ap.upload_allowed()[0] is True
    fly(ap, sim, 6.0)
    east = sim.x[1]
    assert 0.5 < east < 4.5                                     # stopped short of the waypoint
    fly(ap, sim, 2.0)
    assert abs(sim.x[1] - east) < 0.05
    assert ap.mission_state == 4                                # PAUSED
    assert ap.start_mission()[0] == ACCEPTED and ap.mode == Mode.MISSION
    fly(ap, sim, 20.0)
    assert abs(sim.x[1] - 5.0) < 0.1 and ap.mode in (Mode.LANDED, Mode.DISARMED)


def test_rtl_brakes_flies_level_back_above_home_and_lands_there():
    ap = make_ap(mission=load_mission(SHORT_HOP))
    sim = PlantStandIn()
    sim.step_autopilot(ap)
    assert ap.rtl()[0] == TEMPORARILY_REJECTED                  # disarmed / on the ground
    ap.arm(hil_fresh=True)
    assert ap.rtl()[0] == TEMPORARILY_REJECTED
    ap.start_mission()
    fly(ap, sim, 10.0)                                          # at 3 m, on the way east
    assert ap.mission_current == 2 and sim.x[1] > 0.5
    assert ap.rtl()[0] == ACCEPTED and ap.mode == Mode.RTL
    height = -sim.x[2]
    fly(ap, sim, 6.0)
    assert abs(-sim.x[2] - height) < 0.2                        # level: no climb, no descent yet
    fly(ap, sim, 20.0)
    assert ap.mode in (Mode.LANDED, Mode.DISARMED)
    assert math.hypot(sim.x[0], sim.x[1]) < 0.1 and abs(sim.x[2] + 0.2) < 0.05


def test_force_disarm_in_flight_cuts_the_motors():
    ap = make_ap(autostart=True, mission=load_mission(SHORT_HOP))
    sim = PlantStandIn()
    fly(ap, sim, 4.0)
    assert ap.disarm(force=True)[0] == ACCEPTED
    out = sim.step_autopilot(ap)
    assert ap.mode == Mode.DISARMED and list(out.controls) == [0.0] * 16
    assert any(sev == mav.MAV_SEVERITY_CRITICAL for sev, _ in ap.drain_events())


def test_gains_change_in_flight_structure_only_on_the_ground():
    ap = make_ap(autostart=True, mission=load_mission(SHORT_HOP))
    sim = PlantStandIn()
    fly(ap, sim, 2.0)
    from dataclasses import replace
    faster = replace(CP, position_loop=replace(CP.position_loop, K_v_1_s=(2.5, 2.0, 1.0)))
    assert ap.set_controller_params(faster) == (True, "")
    assert ap.p[C.P_KV] == 2.5
    assert ap.set_controller_params(CP.with_options(augmentation="pca"))[0] is False
    assert ap.p[C.P_MODE] == 0.0


# --- command service (flightsw/services/commands.py) and telemetry (flightsw/services/telemetry.py) -------------
from flightsw.services.commands import CommandHandler                     # noqa: E402
from flightsw.services.param_protocol import REPLY                        # noqa: E402
from flightsw.services.telemetry import SIM, WALL, Streams, Telemetry, euler_zyx, statustext  # noqa: E402


def _wire(msg, src=(255, 190)):
    data = msg.pack(mav.MAVLink(None, srcSystem=src[0], srcComponent=src[1]))
    return mav.MAVLink(None).parse_buffer(data)[0]


class CmdRig:
    def __init__(self, **kw):
        self.ap = make_ap(**kw)
        self.sim = PlantStandIn()
        self.streams = Streams()
        self.tm = Telemetry(self.ap, 1)
        self.ch = CommandHandler(self.ap, self.tm, self.streams, 1)
        self.now = 10.0

    def long(self, command, *p, confirmation=0, fresh=True):
        p = list(p) + [0.0] * (7 - len(p))
        out = self.ch.handle(_wire(mav.MAVLink_command_long_message(1, 1, command, confirmation, *p)), self.now, fresh)
        ack = out[0][1]
        assert out[0][0] == REPLY and ack.get_type() == "COMMAND_ACK" and ack.command == command
        assert (ack.target_system, ack.target_component) == (255, 190)
        return ack.result, [m for _, m in out[1:]]

    def int_(self, command, frame, *p, z=0.0):
        p = list(p) + [0.0] * (4 - len(p))
        msg = mav.MAVLink_command_int_message(1, 1, frame, command, 0, 0, *p, 0, 0, z)
        out = self.ch.handle(_wire(msg), self.now, True)
        return out[0][1].result

    def fly(self, s):
        fly(self.ap, self.sim, s)


def test_takeoff_altitude_is_amsl_near_home_else_relative_and_command_int_by_frame():
    for p7, want in ((-4906.0 + 2.5, 2.5), (2.0, 2.0), (math.nan, CFG.takeoff_altitude_m)):
        rig = CmdRig()
        rig.fly(0.1)
        assert rig.long(mav.MAV_CMD_COMPONENT_ARM_DISARM, 1)[0] == ACCEPTED
        assert rig.long(mav.MAV_CMD_NAV_TAKEOFF, 0, 0, 0, 0, 0, 0, p7)[0] == ACCEPTED
        rig.fly(14.0)
        assert abs(rig.sim.x[2] + want) < 0.05, (p7, rig.sim.x[2])
    rig = CmdRig()
    rig.fly(0.1)
    rig.long(mav.MAV_CMD_COMPONENT_ARM_DISARM, 1)
    assert rig.int_(mav.MAV_CMD_NAV_TAKEOFF, mav.MAV_FRAME_BODY_FRD, z=2.0) == DENIED
    assert rig.long(mav.MAV_CMD_NAV_TAKEOFF, 0, 0, 0, 0, 0, 0, math.inf)[0] == DENIED
    assert rig.int_(mav.MAV_CMD_NAV_TAKEOFF, mav.MAV_FRAME_GLOBAL_RELATIVE_ALT_INT, z=1.5) == ACCEPTED
    rig.fly(10.0)
    assert abs(rig.sim.x[2] + 1.5) < 0.05 and rig.ap.mode == Mode.HOLD


def test_do_set_mode_px4_custom_modes_and_the_legacy_set_mode():
    rig = CmdRig(mission=load_mission(SHORT_HOP))
    rig.fly(0.1)
    assert rig.long(mav.MAV_CMD_DO_SET_MODE, 1, 4, 4)[0] == TEMPORARILY_REJECTED     # disarmed
    rig.long(mav.MAV_CMD_COMPONENT_ARM_DISARM, 1)
    assert rig.long(mav.MAV_CMD_DO_SET_MODE, 1, 4, 4)[0] == ACCEPTED and rig.ap.mode == Mode.MISSION
    rig.fly(8.0)
    assert rig.long(mav.MAV_CMD_DO_SET_MODE, 1, 4, 3)[0] == ACCEPTED and rig.ap.mode == Mode.HOLD
    assert rig.long(mav.MAV_CMD_DO_SET_MODE, 1, 4, 3)[0] == ACCEPTED                  # already
    assert rig.long(mav.MAV_CMD_DO_SET_MODE, 0, 4, 4)[0] == DENIED                    # no custom bit
    assert rig.long(mav.MAV_CMD_DO_SET_MODE, 1, 3, 0)[0] == DENIED                    # POSCTL
    assert rig.long(mav.MAV_CMD_DO_SET_MODE, 1, 4, 7)[0] == DENIED                    # RTGS
    assert rig.long(mav.MAV_CMD_DO_SET_MODE, 1, 4, 5)[0] == ACCEPTED and rig.ap.mode == Mode.RTL
    assert rig.long(mav.MAV_CMD_DO_SET_MODE, 1, math.nan, 4)[0] == DENIED
    out = rig.ch.handle(_wire(mav.MAVLink_set_mode_message(1, 1, 0x04040000)), rig.now, True)
    assert out[0][1].command == mav.MAV_CMD_DO_SET_MODE and out[0][1].result == ACCEPTED
    assert rig.ap.mode == Mode.MISSION                                                 # resumed
    assert rig.long(mav.MAV_CMD_NAV_LOITER_UNLIM)[0] == ACCEPTED and rig.ap.mode == Mode.HOLD
    assert rig.long(mav.MAV_CMD_MISSION_START, 1.5)[0] == DENIED
    assert rig.long(mav.MAV_CMD_MISSION_START, math.nan)[0] == ACCEPTED and rig.ap.mode == Mode.MISSION
    assert rig.long(mav.MAV_CMD_NAV_LAND)[0] == ACCEPTED and rig.ap.mode == Mode.LAND
    assert rig.long(mav.MAV_CMD_COMPONENT_ARM_DISARM, 0)[0] == TEMPORARILY_REJECTED   # in flight
    assert rig.long(mav.MAV_CMD_COMPONENT_ARM_DISARM, 0, 21196)[0] == ACCEPTED        # forced
    assert rig.ap.mode == Mode.DISARMED
    assert all(sev <= mav.MAV_SEVERITY_WARNING for sev, t in rig.ch.events)


def test_a_repeat_with_higher_confirmation_is_answered_without_running_again():
    rig = CmdRig()
    rig.fly(0.1)
    assert rig.long(mav.MAV_CMD_COMPONENT_ARM_DISARM, 1)[0] == ACCEPTED
    rig.ap.disarm()
    assert rig.long(mav.MAV_CMD_COMPONENT_ARM_DISARM, 1, confirmation=1)[0] == ACCEPTED
    assert rig.ap.mode == Mode.DISARMED                 # answered from the last answer, not re-run
    assert rig.long(mav.MAV_CMD_COMPONENT_ARM_DISARM, 1)[0] == ACCEPTED     # confirmation 0: runs
    assert rig.ap.mode == Mode.ARMED
    rig.now += 5.0                                      # outside the window: runs again
    rig.ap.disarm()
    assert rig.long(mav.MAV_CMD_COMPONENT_ARM_DISARM, 1, confirmation=2)[0] == ACCEPTED
    assert rig.ap.mode == Mode.ARMED


def test_unknown_commands_are_unsupported_and_refusals_are_reported():
    rig = CmdRig()
    assert rig.long(mav.MAV_CMD_DO_JUMP)[0] == mav.MAV_RESULT_UNSUPPORTED
    assert rig.long(4242)[0] == mav.MAV_RESULT_UNSUPPORTED
    assert rig.long(mav.MAV_CMD_COMPONENT_ARM_DISARM, 2)[0] == DENIED
    assert rig.long(mav.MAV_CMD_COMPONENT_ARM_DISARM, 1)[0] == TEMPORARILY_REJECTED   # no HIL
    texts = [t for _, t in rig.ch.events] + [t for _, t in rig.ap.events]
    assert sum("UNSUPPORTED" in t for t in texts) == 2 and any("arming refused" in t for t in texts)


def test_message_intervals_and_one_shot_requests():
    rig = CmdRig()
    st = rig.streams
    assert rig.long(mav.MAV_CMD_REQUEST_MESSAGE, mav.MAVLINK_MSG_ID_ATTITUDE)[0] == TEMPORARILY_REJECTED
    res, out = rig.long(mav.MAV_CMD_REQUEST_MESSAGE, mav.MAVLINK_MSG_ID_AUTOPILOT_VERSION)
    assert res == ACCEPTED and out[0].get_type() == "AUTOPILOT_VERSION"
    assert rig.long(mav.MAV_CMD_SET_MESSAGE_INTERVAL, mav.MAVLINK_MSG_ID_ATTITUDE, 50_000)[0] == ACCEPTED
    res, out = rig.long(mav.MAV_CMD_GET_MESSAGE_INTERVAL, mav.MAVLINK_MSG_ID_ATTITUDE)
    assert out[0].interval_us == 50_000
    assert rig.long(mav.MAV_CMD_SET_MESSAGE_INTERVAL, mav.MAVLINK_MSG_ID_ATTITUDE, 500)[0] == DENIED
    assert rig.long(mav.MAV_CMD_SET_MESSAGE_INTERVAL, mav.MAVLINK_MSG_ID_HEARTBEAT, 50_000)[0] == DENIED
    assert rig.long(mav.MAV_CMD_SET_MESSAGE_INTERVAL, 9999, 50_000)[0] == DENIED
    assert rig.long(mav.MAV_CMD_SET_MESSAGE_INTERVAL, mav.MAVLINK_MSG_ID_ROPE_STATE, -1)[0] == ACCEPTED
    # sim-time decimation at 250 Hz exchanges: ATTITUDE at 20 Hz, ROPE_STATE off, others at 10 Hz
    counts = {}
    for k in range(250):
        t = k * 4000
        if t >= st.next_sim_due:
            for mid in st.due(SIM, t):
                counts[mid] = counts.get(mid, 0) + 1
    assert counts[mav.MAVLINK_MSG_ID_ATTITUDE] == 20 and counts[mav.MAVLINK_MSG_ID_LOCAL_POSITION_NED] == 10
    assert mav.MAVLINK_MSG_ID_ROPE_STATE not in counts
    assert rig.long(mav.MAV_CMD_SET_MESSAGE_INTERVAL, mav.MAVLINK_MSG_ID_ATTITUDE, 0)[0] == ACCEPTED
    assert st.get_interval(mav.MAVLINK_MSG_ID_ATTITUDE) == 100_000
    assert st.due(WALL, 0) and st.due(WALL, 1) == []
    ts = rig.ch.handle(_wire(mav.MAVLink_timesync_message(0, 123)), 2.5, True)
    assert ts[0][1].ts1 == 123 and ts[0][1].tc1 == 2_500_000_000


def test_message_ids_beyond_uint16_and_intervals_beyond_int32_are_denied_and_every_reply_packs():
    """Found by tests/test_fsw_fuzz.py: GET_MESSAGE_INTERVAL of a message id beyond uint16, or
    after a SET of an interval beyond int32, built a MESSAGE_INTERVAL that could not be packed,
    so the COMMAND_ACK packed with it was never sent."""
    rig = CmdRig()
    packer = mav.MAVLink(None, 1, 1)
    get, set_, req = (mav.MAV_CMD_GET_MESSAGE_INTERVAL, mav.MAV_CMD_SET_MESSAGE_INTERVAL,
                      mav.MAV_CMD_REQUEST_MESSAGE)
    for mid in (65536, 70000.0, 1e20, -1.0, -5.0):
        for command in (get, set_, req):
            assert rig.long(command, mid, 50_000)[0] == DENIED
    att = mav.MAVLINK_MSG_ID_ATTITUDE
    for iv in (2.0 ** 31, 3e9, 1e30):
        assert rig.long(set_, att, iv)[0] == DENIED
    assert rig.long(set_, att, 2.0 ** 30)[0] == ACCEPTED
    for mid in (att, 65535, mav.MAVLINK_MSG_ID_HEARTBEAT):
        res, out = rig.long(get, mid)
        assert res == ACCEPTED and out[0].message_id == mid and out[0].pack(packer)
    assert rig.long(get, att)[1][0].interval_us == 2 ** 30


def test_global_position_packs_at_the_ends_of_the_altitude_range():
    """Found by tests/test_fsw_fuzz.py: a HIL state with alt near int32's ends made
    GLOBAL_POSITION_INT.relative_alt (alt - home) overflow, so that telemetry could not be sent."""
    rig = CmdRig()
    rig.fly(0.1)
    packer = mav.MAVLink(None, 1, 1)
    for k, alt in enumerate((2 ** 31 - 1, -2 ** 31)):
        hil, rope = rig.sim.messages(rig.sim.t_us + 4000 * k)
        hil.alt = alt
        rig.ap.step(hil, rope)
        gp = rig.tm.global_position()
        assert gp.alt == alt and gp.relative_alt == min(max(alt + 4_906_000, -2 ** 31), 2 ** 31 - 1)
        assert gp.pack(packer)


def test_telemetry_reports_the_mode_the_state_and_long_texts_in_chunks():
    rig = CmdRig(autostart=True, mission=load_mission(SHORT_HOP))
    rig.fly(10.0)
    tm = rig.tm
    tm.hil_fresh = True
    hb = tm.heartbeat()
    assert hb.custom_mode == 0x04040000 and hb.base_mode & mav.MAV_MODE_FLAG_SAFETY_ARMED
    assert hb.system_status == mav.MAV_STATE_ACTIVE
    tm.hil_fresh = False
    assert tm.heartbeat().system_status == mav.MAV_STATE_CRITICAL
    gp = tm.global_position()
    assert abs(gp.relative_alt / 1000.0 + rig.ap.meas[2]) < 0.002
    lp = tm.local_position()
    assert abs(lp.y - rig.sim.x[1]) < 0.01
    pt = tm.position_target()
    # the tracked reference r_r of eq. (96) at the state's instant, not the raw command r_c
    np.testing.assert_allclose((pt.x, pt.y, pt.z), C.signal(rig.ap.sig, "r_r"), rtol=1e-6)
    assert (pt.x, pt.y, pt.z) != tuple(rig.ap.r_c.tolist())
    assert tm.extended_sys_state().landed_state == M.LANDED_STATE_IN_AIR
    mc = tm.mission_current()
    assert (mc.seq, mc.total, mc.mission_state, mc.mission_mode) == (2, 4, 3, 1)
    assert tm.rope_state().time_usec == rig.ap.t_us
    roll, pitch, yaw = euler_zyx((math.cos(0.25), 0.0, 0.0, math.sin(0.25)))
    assert abs(yaw - 0.5) < 1e-12 and roll == 0.0
    parts = statustext(mav.MAV_SEVERITY_INFO, "x" * 120)
    assert [len(_wire(p).text) for p in parts] == [50, 50, 20] and {p.id for p in parts} == {1}
    assert [p.chunk_seq for p in parts] == [0, 1, 2]
