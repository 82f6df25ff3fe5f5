"""groundstation.command_client: COMMAND_LONG retries with the confirmation count, results in words."""

import contextlib
import math
import time
import uuid

import pytest

from protocol import mavlink_vamex as mv
from protocol.missions import load_mission
from protocol.tlog import read_tlog

from groundstation import modes
from groundstation.command_client import CommandClient
from groundstation.connection import Connection
from groundstation.errors import NoAnswer, Rejected
from groundstation.mission_client import MissionClient
from gcs_mock_vehicle import Faults, MockVehicle
from groundstation.results import mission_result_words, result_words
from test_gcs_support import ROOT


@contextlib.contextmanager
def vehicle_and_gcs(faults=None, tlog=None, timeout_s=5.0, speed=1.0):
    name = f"loopback:cmd-{uuid.uuid4().hex}"
    veh = MockVehicle(name, 1, faults=faults, speed=speed)
    # no discovery request (ask_heartbeat): only the commands under test reach the vehicle
    conn = Connection(name, 1, timeout_s=timeout_s, tlog_path=tlog, statustext_out=None, ask_heartbeat=False)
    veh.start()
    try:
        conn.wait_vehicle()
        yield veh, conn
    finally:
        conn.close()
        veh.stop()


def test_accepted_first_time_is_sent_once_with_confirmation_0():
    with vehicle_and_gcs() as (veh, conn):
        ack = CommandClient(conn).arm()
        assert ack.ok and ack.transmissions == 1
        assert veh.commands == [(400, 0)]
        assert veh.armed


def test_lost_commands_are_resent_with_incremented_confirmation():
    with vehicle_and_gcs(Faults(drop_in={"COMMAND_LONG": 2})) as (veh, conn):
        t0 = time.monotonic()
        ack = CommandClient(conn, timeout_s=0.2).arm()
        assert ack.ok and ack.transmissions == 3
        assert veh.commands == [(400, 2)]  # the third transmission got through
        assert time.monotonic() - t0 < 1.5


def test_no_ack_gives_up_after_the_retries(tmp_path):
    with vehicle_and_gcs(Faults(drop_in={"COMMAND_LONG": 100}), tlog=tmp_path / "c.tlog") as (veh, conn):
        t0 = time.monotonic()
        with pytest.raises(NoAnswer, match="no COMMAND_ACK for COMPONENT_ARM_DISARM from vehicle 1 after 5 transmission"):
            CommandClient(conn, timeout_s=0.2, retries=4).arm()
        assert 0.9 < time.monotonic() - t0 < 2.0
    sent = [m.confirmation for _, m in read_tlog(tmp_path / "c.tlog") if m.get_type() == "COMMAND_LONG"]
    assert sent == [0, 1, 2, 3, 4]


def test_overall_timeout_bounds_the_retries():
    with vehicle_and_gcs(Faults(drop_in={"COMMAND_LONG": 100}), timeout_s=0.5) as (veh, conn):
        t0 = time.monotonic()
        with pytest.raises(NoAnswer):
            CommandClient(conn, timeout_s=0.2, retries=20).arm()
        assert time.monotonic() - t0 < 1.0


def test_in_progress_then_accepted():
    progress = []
    with vehicle_and_gcs(Faults(in_progress={mv.MAV_CMD_COMPONENT_ARM_DISARM})) as (veh, conn):
        cc = CommandClient(conn)
        cc.progress_out = progress.append
        ack = cc.arm()
        assert ack.ok and ack.transmissions == 1
        assert [p.progress for p in progress] == [50]


def test_denied_is_final_and_in_words():
    faults = Faults(command_results={mv.MAV_CMD_COMPONENT_ARM_DISARM: mv.MAV_RESULT_DENIED})
    with vehicle_and_gcs(faults) as (veh, conn):
        with pytest.raises(Rejected) as err:
            CommandClient(conn).arm()
        assert "COMPONENT_ARM_DISARM: DENIED - denied (supported, but a parameter value is invalid" in str(err.value)
        assert veh.commands == [(400, 0)]  # no retry of a final answer
        assert not veh.armed


def test_temporarily_rejected_and_unsupported():
    with vehicle_and_gcs() as (veh, conn):
        cc = CommandClient(conn)
        with pytest.raises(Rejected, match="NAV_TAKEOFF: TEMPORARILY_REJECTED - temporarily rejected"):
            cc.takeoff(veh.home.alt_m + 3.0)  # not armed
        ack = cc.long(31010, check=False)  # MAV_CMD_USER_1: not implemented
        assert not ack.ok and ack.result == mv.MAV_RESULT_UNSUPPORTED
        assert "unsupported" in ack.describe()


def test_takeoff_sends_amsl_altitude_and_nan_position():
    with vehicle_and_gcs(speed=20.0) as (veh, conn):
        cc = CommandClient(conn)
        cc.arm()
        cc.takeoff(veh.home.alt_m + 4.0)
        cmd = [m for m in veh.received if m.get_type() == "COMMAND_LONG" and m.command == 22][-1]
        assert cmd.param7 == pytest.approx(veh.home.alt_m + 4.0)
        assert math.isnan(cmd.param5) and math.isnan(cmd.param6) and math.isnan(cmd.param4)
        conn.wait_for(lambda m: m.get_type() == "LOCAL_POSITION_NED" and m.z < -3.99, 5.0)
        assert veh.pos[2] == pytest.approx(-4.0)


def test_set_mode_and_fetch_messages():
    with vehicle_and_gcs() as (veh, conn):
        cc = CommandClient(conn)
        MissionClient(conn).upload(load_mission(ROOT / "missions" / "short_hop.plan").items)
        cc.set_mode("Mission")  # QGC's name
        hb = conn.wait_for(lambda m: m.get_type() == "HEARTBEAT" and modes.mode_name(m) == "MISSION", 3.0)
        assert hb is not None
        cc.set_mode("HOLD")
        assert (veh.main_mode, veh.sub_mode) == (4, 3)
        with pytest.raises(Rejected, match="DO_SET_MODE: DENIED"):
            cc.set_mode("OFFBOARD")
        home = cc.fetch("HOME_POSITION")
        assert home.altitude == round(veh.home.alt_m * 1000)
        av = cc.fetch("AUTOPILOT_VERSION")
        assert av.capabilities & mv.MAV_PROTOCOL_CAPABILITY_MISSION_INT


def test_result_words_cover_every_enum_value():
    for value in mv.enums["MAV_RESULT"]:
        if value != mv.MAV_RESULT_ENUM_END:
            assert not result_words(value).startswith("unknown")
    for value in mv.enums["MAV_MISSION_RESULT"]:
        if value != mv.MAV_MISSION_RESULT_ENUM_END:
            assert not mission_result_words(value).startswith("unknown")


def test_mode_names_round_trip():
    for name, (main, sub, dotted) in modes.MODES.items():
        hb = mv.MAVLink_heartbeat_message(13, 12, mv.MAV_MODE_FLAG_CUSTOM_MODE_ENABLED, modes.custom_mode(main, sub), 3, 3)
        assert modes.mode_name(hb) == name
        assert modes.lookup(dotted)[0] == name
    assert modes.lookup("hold")[0] == "LOITER" and modes.lookup("Return")[0] == "RTL"
    with pytest.raises(ValueError, match="unknown flight mode 'FLY'"):
        modes.lookup("FLY")


def test_temporarily_rejected_is_asked_again_when_patient():
    faults = Faults(command_results={mv.MAV_CMD_COMPONENT_ARM_DISARM: mv.MAV_RESULT_TEMPORARILY_REJECTED})
    with vehicle_and_gcs(faults) as (veh, conn):
        cc = CommandClient(conn)
        with pytest.raises(Rejected, match="TEMPORARILY_REJECTED"):
            cc.arm()  # not patient: the answer stands
        assert len(veh.commands) == 1
        t0 = time.monotonic()
        with pytest.raises(Rejected, match="TEMPORARILY_REJECTED"):
            cc.arm(patience_s=1.2)
        assert 0.9 < time.monotonic() - t0 < 2.0 and len(veh.commands) == 1 + 3
        # the reason goes away (simulator connected): the next try is accepted
        seen = []
        cc.progress_out = seen.append

        def cured(_ack):
            seen.append(_ack)
            veh.faults.command_results.clear()

        cc.progress_out = cured
        assert cc.arm(patience_s=3.0).ok and veh.armed and len(seen) == 1
