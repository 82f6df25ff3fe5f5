"""The vamex-fsw process over real links: zenoh sessions (multicast scouting off, endpoints pinned
on 127.0.0.1 at free ports) and UDP sockets. The test is the ground station (pymavlink-built
messages) and, where a simulator is needed, a lockstep stand-in with the real plant
(tests/fsw_standin.py); one test flies with the real vamex-sim process."""
import json
import math
import os
import re
import socket
import subprocess
import sys
import tempfile
import time
import uuid
from pathlib import Path

import numpy as np
import pytest
import zenoh

from flightsw.autopilot import Autopilot
from flightsw.autopilot_config import load_autopilot_config
from flightsw.control.controller_params import load_controller_params
from flightsw.services.param_protocol import PARAMS
from protocol import mavlink_vamex as mav
from protocol.link_zenoh import session_config
from protocol.links import open_link
from protocol.missions import MissionItem, load_mission
from tests.fsw_standin import PlantStandIn
from sitl.processes import free_port

ROOT = Path(__file__).resolve().parent.parent
FSW = [str(ROOT / ".venv" / "bin" / "vamex-fsw")] if (ROOT / ".venv" / "bin" / "vamex-fsw").exists() \
    else [sys.executable, "-m", "flightsw.process"]
SIM = [str(ROOT / ".venv" / "bin" / "vamex-sim")] if (ROOT / ".venv" / "bin" / "vamex-sim").exists() \
    else [sys.executable, "-m", "simulator.process"]
SHORT_HOP = ROOT / "missions" / "short_hop.plan"
MISSION = load_mission(SHORT_HOP)
GCS_ID = (255, 190)
VID = 3
STARTUP_S = 180.0     # a cold numba cache costs vamex-fsw about a minute before its first heartbeat


def start(cmd, name):
    log = tempfile.NamedTemporaryFile("w+", prefix=f"{name}-", suffix=".log", delete=False)
    env = dict(os.environ, PYTHONPATH=str(ROOT))
    p = subprocess.Popen(cmd, stdout=log, stderr=subprocess.STDOUT, cwd=ROOT, env=env)
    p.log_path = log.name
    return p


def stop(p, timeout=10.0) -> str:
    if p.poll() is None:
        p.terminate()
        try:
            p.wait(timeout)
        except subprocess.TimeoutExpired:
            p.kill()
            p.wait(5)
    return Path(p.log_path).read_text()


class Gcs:
    """A ground station on a link: sends with (255, 190), keeps everything it receives."""

    def __init__(self, link):
        self.link = link
        self.seen: list = []

    def send(self, *msgs):
        self.link.send_messages(msgs)

    def poll(self, timeout=0.0):
        got = self.link.recv(timeout)
        self.seen.extend(got)
        return got

    def wait(self, typ, pred=lambda m: True, timeout=5.0, since=None):
        """The first message of type typ (received after index `since`) matching pred."""
        start = len(self.seen) if since is None else since
        deadline = time.monotonic() + timeout
        i = start
        while True:
            while i < len(self.seen):
                m = self.seen[i]
                i += 1
                if m.get_type() == typ and pred(m):
                    return m
            left = deadline - time.monotonic()
            if left <= 0:
                raise AssertionError(f"no {typ} within {timeout} s; got {[m.get_type() for m in self.seen[start:]][-30:]}")
            self.poll(min(left, 0.1))

    def wait_started(self, proc, pred=lambda m: True, timeout=STARTUP_S):
        """The first heartbeat of a vamex-fsw just started: it may first compile for a minute on a
        cold numba cache, so wait as long as it lives, and say so at once if it died."""
        deadline = time.monotonic() + timeout
        while proc.poll() is None and time.monotonic() < deadline:
            try:
                return self.wait("HEARTBEAT", pred, timeout=1.0)
            except AssertionError:
                pass
        raise AssertionError(f"no HEARTBEAT from vamex-fsw (exit code {proc.poll()}) within {timeout} s; "
                             f"its log: {Path(proc.log_path).read_text()[-2000:]!r}")

    def command(self, command, *params, confirmation=0, timeout=5.0):
        p = list(params) + [0.0] * (7 - len(params))
        n = len(self.seen)
        self.send(mav.MAVLink_command_long_message(VID, 1, command, confirmation, *p))
        return self.wait("COMMAND_ACK", lambda m: m.command == command, timeout, since=n)

    def texts(self, since=0):
        return [m.text for m in self.seen[since:] if m.get_type() == "STATUSTEXT"]


# --- a vehicle without a simulator, over zenoh ---------------------------------------------------------
@pytest.fixture(scope="module")
def hub():
    """One zenoh session of the test (listening on a free port) for its GCS and simulator links."""
    port = free_port()
    session = zenoh.open(session_config(multicast_scouting=False, listen=[f"tcp/127.0.0.1:{port}"]))
    prefix = f"vamex/t{uuid.uuid4().hex[:8]}/{VID}"
    yield session, port, prefix
    session.close()


@pytest.fixture(scope="module")
def vehicle(hub):
    session, port, prefix = hub
    ep = f"scouting=off&connect=tcp/127.0.0.1:{port}"
    gcs_link = open_link(f"zenoh/{prefix}?role=gcs", session=session, source_system=GCS_ID[0], source_component=GCS_ID[1])
    sim_link = open_link(f"zenoh/{prefix}?role=sim", session=session, source_system=VID, source_component=25)
    proc = start(FSW + ["--navigation", "truth", "--vehicle-id", str(VID), "--sim", f"zenoh/{prefix}?role=fsw&{ep}",
                        "--gcs", f"zenoh/{prefix}?role=fsw-gcs&{ep}"], "fsw-zenoh")
    gcs = Gcs(gcs_link)
    try:
        gcs.wait_started(proc, lambda m: m.get_srcSystem() == VID)
        yield proc, gcs, sim_link
    finally:
        out = stop(proc)
        gcs_link.close()
        sim_link.close()
        print(out[-3000:])


def test_heartbeat_is_a_px4_hexarotor_and_autopilot_version_answers(vehicle):
    proc, gcs, _ = vehicle
    hb = gcs.wait("HEARTBEAT", lambda m: m.get_srcSystem() == VID)
    assert (hb.get_srcSystem(), hb.get_srcComponent()) == (VID, 1)
    assert hb.type == mav.MAV_TYPE_HEXAROTOR and hb.autopilot == mav.MAV_AUTOPILOT_PX4
    assert hb.base_mode & mav.MAV_MODE_FLAG_CUSTOM_MODE_ENABLED
    assert not hb.base_mode & mav.MAV_MODE_FLAG_SAFETY_ARMED
    assert hb.custom_mode == (4 << 16) | (1 << 24)                      # AUTO.READY
    assert hb.system_status == mav.MAV_STATE_STANDBY
    n = len(gcs.seen)
    ack = gcs.command(mav.MAV_CMD_REQUEST_MESSAGE, mav.MAVLINK_MSG_ID_AUTOPILOT_VERSION)
    assert ack.result == mav.MAV_RESULT_ACCEPTED and (ack.target_system, ack.target_component) == GCS_ID
    av = gcs.wait("AUTOPILOT_VERSION", since=n)
    for cap in (mav.MAV_PROTOCOL_CAPABILITY_MISSION_INT, mav.MAV_PROTOCOL_CAPABILITY_MAVLINK2,
                mav.MAV_PROTOCOL_CAPABILITY_PARAM_FLOAT, mav.MAV_PROTOCOL_CAPABILITY_COMMAND_INT):
        assert av.capabilities & cap
    n = len(gcs.seen)
    assert gcs.command(mav.MAV_CMD_REQUEST_AUTOPILOT_CAPABILITIES, 1).result == mav.MAV_RESULT_ACCEPTED
    gcs.wait("AUTOPILOT_VERSION", since=n)
    gcs.wait("SYS_STATUS", timeout=3.0)
    n = len(gcs.seen)
    assert gcs.command(mav.MAV_CMD_REQUEST_MESSAGE, mav.MAVLINK_MSG_ID_HOME_POSITION).result == mav.MAV_RESULT_ACCEPTED
    gcs.wait("HOME_POSITION", lambda m: m.latitude == -140350000 and m.altitude == -4906000, since=n)


def test_arming_is_refused_without_hil_data(vehicle):
    proc, gcs, _ = vehicle
    # the module's vehicle may have flown in another test first: disarm it (forced, it may think it
    # is in the air) and wait until its HIL data is stale (FSW_HIL_TMO, 0.5 s), as when it runs
    # without a simulator
    gcs.command(mav.MAV_CMD_COMPONENT_ARM_DISARM, 0, 21196)
    gcs.wait("SYS_STATUS", lambda m: not m.onboard_control_sensors_health & mav.MAV_SYS_STATUS_SENSOR_GPS,
             timeout=5.0)
    n = len(gcs.seen)
    ack = gcs.command(mav.MAV_CMD_COMPONENT_ARM_DISARM, 1)
    assert ack.result == mav.MAV_RESULT_TEMPORARILY_REJECTED
    gcs.wait("STATUSTEXT", lambda m: "arming refused" in m.text and "HIL" in m.text, since=n)
    ss = gcs.wait("SYS_STATUS", since=n, timeout=3.0)
    assert not ss.onboard_control_sensors_health & mav.MAV_SYS_STATUS_SENSOR_GPS


def test_commands_get_the_proper_results(vehicle):
    proc, gcs, _ = vehicle
    assert gcs.command(31010).result == mav.MAV_RESULT_UNSUPPORTED                 # MAV_CMD_USER_1+
    assert gcs.command(mav.MAV_CMD_COMPONENT_ARM_DISARM, math.nan).result == mav.MAV_RESULT_DENIED
    assert gcs.command(mav.MAV_CMD_DO_SET_MODE, 1, 3, 0).result == mav.MAV_RESULT_DENIED    # POSCTL
    # OFFBOARD without a setpoint stream (and disarmed): not now, as PX4 answers (issue 13)
    assert gcs.command(mav.MAV_CMD_DO_SET_MODE, 1, 6, 0).result == mav.MAV_RESULT_TEMPORARILY_REJECTED
    assert gcs.command(mav.MAV_CMD_NAV_LAND).result == mav.MAV_RESULT_TEMPORARILY_REJECTED
    assert gcs.command(mav.MAV_CMD_REQUEST_MESSAGE, 12345).result == mav.MAV_RESULT_DENIED
    assert gcs.command(mav.MAV_CMD_COMPONENT_ARM_DISARM, 0).result == mav.MAV_RESULT_ACCEPTED  # already
    ack = gcs.command(mav.MAV_CMD_SET_MESSAGE_INTERVAL, mav.MAVLINK_MSG_ID_SYS_STATUS, 250_000)
    assert ack.result == mav.MAV_RESULT_ACCEPTED
    n = len(gcs.seen)
    gcs.wait("SYS_STATUS", since=n)
    gcs.wait("SYS_STATUS", since=len(gcs.seen))
    t0 = time.monotonic()
    for _ in range(4):
        gcs.wait("SYS_STATUS", since=len(gcs.seen))
    assert time.monotonic() - t0 < 2.0                                    # 4 Hz now, not 1 Hz
    gcs.command(mav.MAV_CMD_SET_MESSAGE_INTERVAL, mav.MAVLINK_MSG_ID_SYS_STATUS, 0)
    # a repeat with a higher confirmation is answered the same
    first = gcs.command(mav.MAV_CMD_DO_SET_MODE, 1, 4, 4)
    again = gcs.command(mav.MAV_CMD_DO_SET_MODE, 1, 4, 4, confirmation=1)
    assert first.result == again.result == mav.MAV_RESULT_TEMPORARILY_REJECTED   # not armed


def _upload(gcs, items, timeout=5.0):
    n = len(gcs.seen)
    gcs.send(mav.MAVLink_mission_count_message(VID, 1, len(items), 0))
    for it in items:
        req = gcs.wait("MISSION_REQUEST_INT", lambda m: m.seq == it.seq, timeout, since=n)
        n = len(gcs.seen)
        gcs.send(mav.MAVLink_mission_item_int_message(VID, 1, **it.to_mavlink_fields()))
    return gcs.wait("MISSION_ACK", timeout=timeout, since=n)


def _download(gcs):
    n = len(gcs.seen)
    gcs.send(mav.MAVLink_mission_request_list_message(VID, 1, 0))
    count = gcs.wait("MISSION_COUNT", since=n).count
    items = []
    for seq in range(count):
        n = len(gcs.seen)
        gcs.send(mav.MAVLink_mission_request_int_message(VID, 1, seq, 0))
        items.append(MissionItem.from_mavlink(gcs.wait("MISSION_ITEM_INT", lambda m: m.seq == seq, since=n)))
    gcs.send(mav.MAVLink_mission_ack_message(VID, 1, 0, 0))
    return items


def test_mission_upload_download_and_a_broken_upload(vehicle):
    proc, gcs, _ = vehicle
    ack = _upload(gcs, MISSION.items)
    assert ack.type == mav.MAV_MISSION_ACCEPTED and (ack.target_system, ack.target_component) == GCS_ID
    got = _download(gcs)
    assert [MissionItem(**{**vars(g), "current": 0}) for g in got] == list(MISSION.items)
    # broken: the GCS falls silent after item 0 -> re-request of item 1 after ~1.5 s
    n = len(gcs.seen)
    gcs.send(mav.MAVLink_mission_count_message(VID, 1, 3, 0))
    gcs.wait("MISSION_REQUEST_INT", lambda m: m.seq == 0, since=n)
    gcs.send(mav.MAVLink_mission_item_int_message(VID, 1, **MISSION.items[0].to_mavlink_fields()))
    gcs.wait("MISSION_REQUEST_INT", lambda m: m.seq == 1, since=n)
    t0 = time.monotonic()
    gcs.wait("MISSION_REQUEST_INT", lambda m: m.seq == 1, timeout=4.0, since=len(gcs.seen))
    assert 1.0 < time.monotonic() - t0 < 3.0
    # an unsupported command in the upload: refused with its code, old mission kept
    bad = MissionItem(seq=1, frame=2, command=mav.MAV_CMD_DO_JUMP, param1=1, param2=2)
    n = len(gcs.seen)
    gcs.send(mav.MAVLink_mission_item_int_message(VID, 1, **bad.to_mavlink_fields()))
    ack = gcs.wait("MISSION_ACK", since=n)
    assert ack.type == mav.MAV_MISSION_UNSUPPORTED
    assert len(_download(gcs)) == 4


def test_parameters_read_set_and_refused_set(vehicle):
    proc, gcs, _ = vehicle
    n = len(gcs.seen)
    gcs.send(mav.MAVLink_param_request_read_message(VID, 1, b"MPC_KV_X", -1))
    pv = gcs.wait("PARAM_VALUE", lambda m: m.param_id == "MPC_KV_X", since=n)
    assert pv.param_value == 2.0 and pv.param_type == mav.MAV_PARAM_TYPE_REAL32 and pv.param_count == len(PARAMS)
    n = len(gcs.seen)
    gcs.send(mav.MAVLink_param_set_message(VID, 1, b"MPC_KV_X", 2.5, mav.MAV_PARAM_TYPE_REAL32))
    assert gcs.wait("PARAM_VALUE", lambda m: m.param_id == "MPC_KV_X", since=n).param_value == 2.5
    n = len(gcs.seen)
    gcs.send(mav.MAVLink_param_set_message(VID, 1, b"MPC_KV_X", -3.0, mav.MAV_PARAM_TYPE_REAL32))
    assert gcs.wait("PARAM_VALUE", lambda m: m.param_id == "MPC_KV_X", since=n).param_value == 2.5
    gcs.wait("STATUSTEXT", lambda m: "MPC_KV_X" in m.text, since=n)
    n = len(gcs.seen)
    gcs.send(mav.MAVLink_param_set_message(VID, 1, b"MPC_KV_X", 2.0, mav.MAV_PARAM_TYPE_REAL32))
    gcs.wait("PARAM_VALUE", lambda m: m.param_id == "MPC_KV_X" and m.param_value == 2.0, since=n)
    n = len(gcs.seen)
    gcs.send(mav.MAVLink_param_request_list_message(VID, 1))
    deadline = time.monotonic() + 5.0
    while len({m.param_index for m in gcs.seen[n:] if m.get_type() == "PARAM_VALUE"}) < len(PARAMS):
        assert time.monotonic() < deadline, "not every PARAM_VALUE arrived"
        gcs.poll(0.1)


def test_garbage_on_both_links_is_ignored(vehicle):
    proc, gcs, sim_link = vehicle
    rng = np.random.default_rng(1)
    for _ in range(20):
        gcs.link.send(rng.integers(0, 256, 64, dtype=np.uint8).tobytes())
        sim_link.send(rng.integers(0, 256, 64, dtype=np.uint8).tobytes())
    good = mav.MAVLink_command_long_message(VID, 1, 400, 0, 1, 0, 0, 0, 0, 0, 0).pack(mav.MAVLink(None, 255, 190))
    gcs.link.send(good[:-2] + bytes([good[-2] ^ 0xFF, good[-1]]))           # bad CRC
    gcs.send(mav.MAVLink_param_set_message(VID, 1, b"MPC_KV_X\xff\xfe", 2.0, 9))
    gcs.send(mav.MAVLink_mission_item_int_message(VID, 1, 77, 0, 16, 0, 1, 0, 0, 0, 0, 0, 0, 0, 0))
    assert proc.poll() is None
    assert gcs.command(mav.MAV_CMD_REQUEST_MESSAGE, mav.MAVLINK_MSG_ID_AUTOPILOT_VERSION).result == mav.MAV_RESULT_ACCEPTED


def test_a_message_with_a_field_named_id_is_not_taken_for_a_hil_state(vehicle):
    """Found by tests/test_fsw_fuzz.py: the simulator link dispatched on m.id, which a field
    named "id" hides (HIL_GPS.id = 115 read as HIL_STATE_QUATERNION, STATUSTEXT.id = 61000 as
    ROPE_STATE): such a frame was stepped as a (bad) state and answered."""
    proc, gcs, sim_link = vehicle
    t = 987_654_321
    fake = mav.MAVLink_hil_gps_message(t, 3, 0, 0, 0, 0, 0, 0, 0, 0, 0, 0, 0, id=mav.MAVLINK_MSG_ID_HIL_STATE_QUATERNION)
    rope = mav.MAVLink_rope_state_message(t, 0, 0, -5, 0, 0, 0, 5, 0.1, 0, 0)
    text = mav.MAVLink_statustext_message(6, b"not a rope", id=mav.MAVLINK_MSG_ID_ROPE_STATE)
    sim_link.send_messages([fake, rope, text])
    deadline = time.monotonic() + 0.5
    while time.monotonic() < deadline:
        assert not [m for m in sim_link.recv(0.05) if m.get_type() == "HIL_ACTUATOR_CONTROLS" and m.time_usec == t]
    assert proc.poll() is None


def test_a_ground_station_that_falls_silent_is_reported(vehicle):
    proc, gcs, _ = vehicle
    hb = mav.MAVLink_heartbeat_message(mav.MAV_TYPE_GCS, mav.MAV_AUTOPILOT_INVALID, 0, 0, mav.MAV_STATE_ACTIVE, 3)
    n = len(gcs.seen)
    gcs.send(hb)
    t0 = time.monotonic()
    # vehicles/autopilot.toml gcs_loss_timeout_s = 5: the flight software heard this heartbeat after
    # t0, so it cannot report the loss before t0 + 5 s (a bound load cannot break). How late it
    # comes is the loaded CI's scheduling, not behaviour: the wait allows 15 s beyond the timeout.
    lost = gcs.wait("STATUSTEXT", lambda m: "ground station 255 lost" in m.text, since=n, timeout=5.0 + 15.0)
    assert time.monotonic() - t0 >= 5.0 - 0.05
    assert "no HEARTBEAT for 5 s" in lost.text
    gcs.send(hb)
    gcs.wait("STATUSTEXT", lambda m: "ground station 255 regained" in m.text, since=n, timeout=3.0)


def _fly(sim, link, seconds, gcs=None, every=250):
    for k in range(int(round(seconds * 1e6 / sim.period_us))):
        sim.exchange(link)
        if gcs is not None and k % every == 0:
            gcs.poll(0.0)


def _check_rotor_telemetry(seen, log):
    """ACTUATOR_OUTPUT_STATUS, SERVO_OUTPUT_RAW and ESC_STATUS at 10 Hz of simulated time, each the
    rotor commands the simulator flew with at its time_usec (flightsw/services/rotor_telemetry.py)."""
    flown = {int(row[0]): (bool(row[4]), row[5:11]) for row in log}      # t -> (armed, controls)
    of = lambda typ: [m for m in seen if m.get_type() == typ]             # noqa: E731
    aos, servo, esc = of("ACTUATOR_OUTPUT_STATUS"), of("SERVO_OUTPUT_RAW"), of("ESC_STATUS")
    assert 250 <= len(aos) <= 310 and len(servo) == len(aos) and len(esc) == 2 * len(aos), \
        (len(aos), len(servo), len(esc))
    times = [m.time_usec for m in aos]
    assert times == sorted(times) and all(b - a == 100_000 for a, b in zip(times, times[1:]) if b - a < 150_000)
    armed_seen = 0
    for m in aos:
        armed, c = flown[m.time_usec]
        assert m.active == 6 and list(m.actuator[:6]) == list(c) and not any(m.actuator[6:])
        armed_seen += armed
    assert armed_seen > 200
    for m in servo:
        armed, c = flown[m.time_usec]
        pwm = [m.servo1_raw, m.servo2_raw, m.servo3_raw, m.servo4_raw, m.servo5_raw, m.servo6_raw]
        assert pwm == ([round(1000 + 1000 * x) for x in c] if armed else [900] * 6), (m.time_usec, pwm, c)
        assert m.servo7_raw == m.servo8_raw == 0
    by_t = {}
    for m in esc:
        by_t.setdefault(m.time_usec, {})[m.index] = m
    assert set(by_t) == set(times)
    for t, pair in by_t.items():
        _, c = flown[t]
        assert sorted(pair) == [0, 4]
        rpm = list(pair[0].rpm) + list(pair[4].rpm[:2])
        assert rpm == [round(6000.0 * math.sqrt(x)) for x in c] and list(pair[4].rpm[2:]) == [0, 0]
    assert max(max(m.rpm) for m in esc) > 3000        # in flight: the hover needs about 4,500 rpm


def test_gcs_driven_lockstep_flight_then_simulator_loss(vehicle):
    """Arm, upload, start over the GCS link while a lockstep stand-in is the simulator; the
    commands land between two exchanges (time stands still while the test waits for the ACK),
    so the flight equals an in-process Autopilot given the same commands at the same step."""
    proc, gcs, sim_link = vehicle
    assert _upload(gcs, MISSION.items).type == mav.MAV_MISSION_ACCEPTED
    sim = PlantStandIn()
    _fly(sim, sim_link, 0.2)
    n = len(gcs.seen)
    assert gcs.command(mav.MAV_CMD_COMPONENT_ARM_DISARM, 1).result == mav.MAV_RESULT_ACCEPTED
    assert gcs.command(mav.MAV_CMD_MISSION_START, 0, 0).result == mav.MAV_RESULT_ACCEPTED
    gcs.wait("HEARTBEAT", lambda m: m.base_mode & mav.MAV_MODE_FLAG_SAFETY_ARMED and m.custom_mode == 0x04040000,
             since=n, timeout=3.0)
    _fly(sim, sim_link, 29.8, gcs)
    # the simulator stops: reported within 1 s (SYS_STATUS and STATUSTEXT), arming refused
    gcs.poll(0.0)
    stopped, n_stop = time.monotonic(), len(gcs.seen)
    gcs.wait("SYS_STATUS", lambda m: not m.onboard_control_sensors_health & mav.MAV_SYS_STATUS_SENSOR_GPS,
             since=n_stop, timeout=3.0)
    gcs.wait("STATUSTEXT", lambda m: "HIL data lost" in m.text, since=n_stop, timeout=3.0)
    assert time.monotonic() - stopped < 1.0
    assert gcs.command(mav.MAV_CMD_COMPONENT_ARM_DISARM, 1).result == mav.MAV_RESULT_TEMPORARILY_REJECTED
    seen = gcs.seen[n:]
    texts = gcs.texts(n)
    assert "AUTO.READY ARMED" in texts and "AUTO.MISSION MISSION: from item 0" in texts
    assert any(t.startswith("AUTO.LAND LANDED") for t in texts)
    assert any(t.startswith("AUTO.READY DISARMED: auto-disarmed") for t in texts)
    assert [m.seq for m in seen if m.get_type() == "MISSION_ITEM_REACHED"] == [1, 2, 3]
    # tracking: the same flight as the pure autopilot given the same commands at the same step
    cp = load_controller_params()
    cfg, limits = load_autopilot_config(navigation="truth")
    ref_ap = Autopilot(cp, cfg, limits)
    ref = PlantStandIn()
    for _ in range(50):
        ref.step_autopilot(ref_ap)
    ref_ap.set_mission(MISSION)
    ref_ap.arm(hil_fresh=True)
    ref_ap.start_mission(0)
    for _ in range(len(sim.log) - 50):
        ref.step_autopilot(ref_ap)
    assert np.array(sim.log).tobytes() == np.array(ref.log).tobytes()
    t, r, armed, _ = sim.positions()
    assert abs(r[-1, 1] - 5.0) < 0.1 and abs(r[-1, 2] + 0.2) < 0.02 and r[:, 2].min() < -2.9
    # telemetry in simulated time: ~10 Hz of each state message over 30 s, rope included
    ropes = [m for m in seen if m.get_type() == "ROPE_STATE"]
    assert 250 <= len(ropes) <= 310
    late = [m for m in ropes if m.time_usec > 10_000_000]               # the balloon has settled
    odd = [(m.time_usec, m.length, m.tension, m.z) for m in late
           if not (5.0 < m.length < 5.6 and 0.0 <= m.tension < 0.5 and m.z < -4.5)]
    assert late and not odd, odd[:10]
    assert sorted(m.time_usec for m in ropes) == [m.time_usec for m in ropes]
    lp = [m for m in seen if m.get_type() == "LOCAL_POSITION_NED"]
    assert 250 <= len(lp) <= 310 and abs(max(m.y for m in lp) - 5.0) < 0.2
    states = {m.landed_state for m in seen if m.get_type() == "EXTENDED_SYS_STATE"}
    assert mav.MAV_LANDED_STATE_IN_AIR in states
    _check_rotor_telemetry(seen, sim.log)
    # and it recovers when a simulator comes back (a new run: time starts at 0 again)
    sim.restart()
    n = len(gcs.seen)
    _fly(sim, sim_link, 0.2)
    gcs.wait("STATUSTEXT", lambda m: "simulator connected" in m.text, since=n, timeout=3.0)
    assert gcs.command(mav.MAV_CMD_COMPONENT_ARM_DISARM, 1).result == mav.MAV_RESULT_ACCEPTED
    assert gcs.command(mav.MAV_CMD_COMPONENT_ARM_DISARM, 0).result == mav.MAV_RESULT_ACCEPTED


def test_rotor_streams_follow_set_message_interval(vehicle):
    """The rotor streams are streams like the others: MAV_CMD_SET_MESSAGE_INTERVAL changes them
    in simulated time (ESC_STATUS to 20 Hz, SERVO_OUTPUT_RAW off), 0 restores the 10 Hz default;
    disarmed, the PWM is PX4's disarmed 900 us and the commands are 0."""
    proc, gcs, sim_link = vehicle
    sim = PlantStandIn()
    _fly(sim, sim_link, 0.2)
    cmd = mav.MAV_CMD_SET_MESSAGE_INTERVAL
    try:
        assert gcs.command(cmd, mav.MAVLINK_MSG_ID_ESC_STATUS, 50_000).result == mav.MAV_RESULT_ACCEPTED
        assert gcs.command(cmd, mav.MAVLINK_MSG_ID_SERVO_OUTPUT_RAW, -1).result == mav.MAV_RESULT_ACCEPTED
        n = len(gcs.seen)
        assert gcs.command(mav.MAV_CMD_GET_MESSAGE_INTERVAL, mav.MAVLINK_MSG_ID_ESC_STATUS).result == mav.MAV_RESULT_ACCEPTED
        mi = gcs.wait("MESSAGE_INTERVAL", lambda m: m.message_id == mav.MAVLINK_MSG_ID_ESC_STATUS, since=n)
        assert mi.interval_us == 50_000
        gcs.poll(0.2)
        n, t0 = len(gcs.seen), sim.t_us
        _fly(sim, sim_link, 2.0, gcs)
        gcs.poll(0.3)
        new = [m for m in gcs.seen[n:] if getattr(m, "time_usec", -1) >= t0]
        count = lambda typ: sum(m.get_type() == typ for m in new)      # noqa: E731
        assert 19 <= count("ACTUATOR_OUTPUT_STATUS") <= 21
        assert 2 * 39 <= count("ESC_STATUS") <= 2 * 41
        assert count("SERVO_OUTPUT_RAW") == 0
        assert all(not any(m.actuator) for m in new if m.get_type() == "ACTUATOR_OUTPUT_STATUS")
    finally:
        for mid in (mav.MAVLINK_MSG_ID_ESC_STATUS, mav.MAVLINK_MSG_ID_SERVO_OUTPUT_RAW):
            assert gcs.command(cmd, mid, 0).result == mav.MAV_RESULT_ACCEPTED
    n, t0 = len(gcs.seen), sim.t_us
    _fly(sim, sim_link, 1.0, gcs)
    gcs.poll(0.3)
    servo = [m for m in gcs.seen[n:] if m.get_type() == "SERVO_OUTPUT_RAW" and m.time_usec >= t0]
    assert 9 <= len(servo) <= 11 and all(m.servo1_raw == m.servo6_raw == 900 for m in servo)


# --- autostart over UDP: deterministic, re-sent states, a new simulator run -------------------------
def test_udp_autostart_is_bit_identical_to_the_pure_autopilot_and_survives_resends_and_restarts():
    sim_port, gcs_port = free_port(socket.SOCK_DGRAM), free_port(socket.SOCK_DGRAM)
    gcs_link = open_link(f"udpin:127.0.0.1:{gcs_port}", source_system=GCS_ID[0], source_component=GCS_ID[1])
    proc = start(FSW + ["--navigation", "truth", "--vehicle-id", str(VID), "--sim", f"udpin:127.0.0.1:{sim_port}",
                        "--gcs", f"udpout:127.0.0.1:{gcs_port}", "--mission", str(SHORT_HOP), "--autostart",
                        "--rate", "250", "--stats"], "fsw-udp")
    sim_link = open_link(f"udpout:127.0.0.1:{sim_port}", source_system=VID, source_component=25)
    gcs = Gcs(gcs_link)
    try:
        gcs.wait_started(proc)
        sim = PlantStandIn()
        _fly(sim, sim_link, 4.0)
        hil, rope = sim.messages()                       # the same state three times
        sim_link.send_messages([hil, rope])
        sim_link.send_messages([hil, rope])
        answers = []
        deadline = time.monotonic() + 3.0
        while len(answers) < 2 and time.monotonic() < deadline:
            answers += [m for m in sim_link.recv(0.1) if m.get_type() == "HIL_ACTUATOR_CONTROLS"]
        assert len(answers) == 2 and answers[0].get_msgbuf() == answers[1].get_msgbuf()
        _fly(sim, sim_link, 4.0)
        first = np.array(sim.log)
        # pure autopilot, same states
        cp = load_controller_params()
        cfg, limits = load_autopilot_config(navigation="truth")
        ref_ap = Autopilot(cp, cfg, limits, autostart=True, mission=MISSION)
        ref = PlantStandIn()
        for _ in range(len(sim.log)):
            ref.step_autopilot(ref_ap)
        assert first.tobytes() == np.array(ref.log).tobytes()
        # a new simulator run: time goes back to 0 -> reset, autostart again, the same flight
        sim.restart()
        sim.log.clear()
        n = len(gcs.seen)
        _fly(sim, sim_link, 3.0, gcs)
        assert np.array(sim.log).tobytes() == first[:len(sim.log)].tobytes()
        gcs.wait("STATUSTEXT", lambda m: "went back" in m.text, since=n, timeout=3.0)
        gcs.wait("STATUSTEXT", lambda m: m.text == "AUTO.MISSION MISSION: from item 0", since=n, timeout=3.0)
    finally:
        out = stop(proc)
        sim_link.close()
        gcs_link.close()
    m = re.search(r"exchanges (\d+), control steps (\d+), re-sent (\d+), bad states (\d+), time resets (\d+)", out)
    assert m is not None, out[-2000:]
    exchanges, steps, resent, bad, resets = map(int, m.groups())
    assert steps == 2750 and resent >= 2 and exchanges == steps + resent and bad == 0 and resets == 1


# --- end to end with the real simulator process ------------------------------------------------------
def test_short_hop_with_the_real_simulator_process(tmp_path):
    """vamex-sim (time master, --speed 0) and vamex-fsw (--autostart) over zenoh; the test watches as
    a ground station. Tracking from the simulator's truth log, rope telemetry from the GCS link."""
    vid = 4
    port = free_port()
    prefix = f"vamex/e{uuid.uuid4().hex[:8]}/{vid}"
    ep = f"scouting=off&connect=tcp/127.0.0.1:{port}"
    session = zenoh.open(session_config(multicast_scouting=False, listen=[f"tcp/127.0.0.1:{port}"]))
    gcs_link = open_link(f"zenoh/{prefix}?role=gcs", session=session, source_system=GCS_ID[0], source_component=GCS_ID[1])
    truth = tmp_path / "truth.npz"
    summary = tmp_path / "summary.json"
    fsw = start(FSW + ["--navigation", "truth", "--vehicle-id", str(vid), "--sim", f"zenoh/{prefix}?role=fsw&{ep}",
                       "--gcs", f"zenoh/{prefix}?role=fsw-gcs&{ep}", "--mission", str(SHORT_HOP), "--autostart"], "fsw-e2e")
    sim = start(SIM + ["--vehicle-id", str(vid), "--connect", f"zenoh/{prefix}?role=sim&{ep}", "--speed", "0",
                       "--end-time", "30", "--truth-log", str(truth), "--summary-json", str(summary),
                       "--progress", "0", "--wait", "30"], "sim-e2e")
    gcs = Gcs(gcs_link)
    try:
        deadline = time.monotonic() + 60.0
        while sim.poll() is None:
            assert time.monotonic() < deadline, "vamex-sim did not finish in 60 s"
            gcs.poll(0.05)
        gcs.poll(0.3)
        sim_out = Path(sim.log_path).read_text()
        assert sim.returncode == 0, sim_out[-3000:]
    finally:
        fsw_out = stop(fsw)
        stop(sim)
        gcs_link.close()
        session.close()
    d = np.load(truth)
    t, x = d["t_us"] / 1e6, d["x"]
    assert abs(t[-1] - 29.996) < 1e-6
    assert x[:, 2].min() < -2.9                                          # took off to 3 m
    i = np.searchsorted(t, 15.0)
    assert abs(x[i, 1] - 5.0) < 0.1 and abs(x[i, 2] + 3.0) < 0.05        # holding at the waypoint
    assert abs(x[-1, 1] - 5.0) < 0.1 and abs(x[-1, 2] + 0.2) < 0.02      # landed there
    ref = PlantStandIn()
    ref_ap = Autopilot(load_controller_params(), *load_autopilot_config(navigation="truth"), autostart=True, mission=MISSION)
    for _ in range(len(t)):
        ref.step_autopilot(ref_ap)
    _, r_ref, _, _ = ref.positions()
    assert np.max(np.abs(x[:, 0:3] - r_ref)) < 0.01                      # the same flight to < 1 cm
    ropes = [m for m in gcs.seen if m.get_type() == "ROPE_STATE"]
    assert 250 <= len(ropes) <= 310
    late = [m for m in ropes if m.time_usec > 10_000_000]
    assert late and all(5.0 < m.length < 5.6 and 0.0 <= m.tension < 0.5 and m.z < -4.5 for m in late)
    s = json.loads(summary.read_text())
    assert s["exchanges"] == 7500 and s["refused"] == s["not_lockstep"] == s["stale"] == s["other_system"] == 0
    assert 600 < s["disarmed"] < 700                  # armed from t = 0 until the auto-disarm at 27.4 s
    texts = gcs.texts()
    assert any(t.startswith("AUTO.LAND LANDED") for t in texts), fsw_out[-2000:]


def test_a_simulator_message_that_raises_does_not_cost_the_rest_of_its_batch(monkeypatch):
    """Unit test of FlightSoftware._on_sim (the step is made to raise for one state): the other
    states that came in the same receive are still answered, and the error is counted."""
    from flightsw.process import FlightSoftware

    name = f"unit-{uuid.uuid4().hex}"
    sim_end = open_link(f"loopback:{name}")
    fsw = FlightSoftware(Autopilot(load_controller_params(), *load_autopilot_config(navigation="truth")), f"loopback:{name}", [], 1,
                         verbose=False)
    try:
        stand = PlantStandIn()
        step = fsw.ap.step

        def step_or_raise(hil, rope, frame=None):
            if hil.time_usec == 4000:
                raise RuntimeError("injected")
            return step(hil, rope, frame)

        monkeypatch.setattr(fsw.ap, "step", step_or_raise)
        batch = [m for t in (0, 4000, 8000) for m in stand.messages(t)]
        for m in batch:
            m.pack(mav.MAVLink(None, 1, 25))            # as received: source system 1
        fsw._on_sim(batch, time.monotonic())
        answered = [m.time_usec for m in sim_end.recv(0.5) if m.get_type() == "HIL_ACTUATOR_CONTROLS"]
        assert answered == [0, 8000] and fsw.sim_errors == 1
    finally:
        fsw.close()
        sim_end.close()
