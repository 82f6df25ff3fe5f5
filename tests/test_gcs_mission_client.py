"""groundstation.mission_client against the PX4-like stand-in, with lost messages and refusals."""

import contextlib
import time
import uuid

import pytest

from protocol import mavlink_vamex as mv
from protocol.missions import MissionItem, load_mission
from protocol.tlog import read_tlog

from groundstation.connection import Connection
from groundstation.errors import NoAnswer, Rejected
from groundstation.mission_client import MISSION_ITEM_TIMEOUT_S, MISSION_RETRIES, MISSION_TIMEOUT_S, MissionClient
from gcs_mock_vehicle import Faults, MockVehicle
from test_gcs_support import ROOT

SHORT_HOP = load_mission(ROOT / "missions" / "short_hop.plan")
DIGITAL8 = load_mission(ROOT / "missions" / "digital8.plan")


@contextlib.contextmanager
def vehicle_and_gcs(faults=None, tlog=None, timeout_s=5.0):
    name = f"loopback:mission-{uuid.uuid4().hex}"
    veh = MockVehicle(name, 1, faults=faults, speed=1.0)
    conn = Connection(name, 1, timeout_s=timeout_s, tlog_path=tlog, statustext_out=None)
    veh.start()
    try:
        conn.wait_vehicle()
        yield veh, conn
    finally:
        conn.close()
        veh.stop()


def sent_by_gcs(path, typ):
    return [m for _, m in read_tlog(path) if m.get_srcSystem() == 255 and m.get_type() == typ]


def test_spec_timeouts_and_retries():
    # mavlink.io mission protocol: 1500 ms default, 250 ms for items, 5 retries
    assert (MISSION_TIMEOUT_S, MISSION_ITEM_TIMEOUT_S, MISSION_RETRIES) == (1.5, 0.25, 5)


@pytest.mark.parametrize("mission", [SHORT_HOP, DIGITAL8], ids=["short_hop", "digital8"])
def test_upload_then_download_gives_the_same_items(mission):
    with vehicle_and_gcs() as (veh, conn):
        mc = MissionClient(conn)
        assert mc.upload(mission.items) == 0
        assert veh.mission is not None and list(veh.mission.items) == list(mission.items)
        assert mc.download() == list(mission.items)


def test_lost_mission_count_is_resent(tmp_path):
    with vehicle_and_gcs(Faults(drop_in={"MISSION_COUNT": 2}), tlog=tmp_path / "c.tlog") as (veh, conn):
        mc = MissionClient(conn, timeout_s=0.3)
        assert mc.upload(SHORT_HOP.items) == 2
        assert list(veh.mission.items) == list(SHORT_HOP.items)
    assert len(sent_by_gcs(tmp_path / "c.tlog", "MISSION_COUNT")) == 3


def test_lost_items_are_asked_for_again_by_the_vehicle_and_answered():
    with vehicle_and_gcs(Faults(drop_in={"MISSION_ITEM_INT": 3})) as (veh, conn):
        mc = MissionClient(conn, timeout_s=0.5)
        mc.upload(DIGITAL8.items)
        assert list(veh.mission.items) == list(DIGITAL8.items)
        requests = [m.seq for m in veh.received if m.get_type() == "MISSION_ITEM_INT"]
        assert requests == list(range(len(DIGITAL8.items)))  # each one once it got through


def test_lost_request_makes_the_gcs_resend_its_last_item(tmp_path):
    # the vehicle never re-requests by itself here: only the GCS's timeout can save the upload
    faults = Faults(drop_out={"MISSION_REQUEST_INT": 2}, rerequest_s=None)
    with vehicle_and_gcs(faults, tlog=tmp_path / "r.tlog") as (veh, conn):
        mc = MissionClient(conn, timeout_s=0.3)
        assert mc.upload(SHORT_HOP.items) == 2
        assert list(veh.mission.items) == list(SHORT_HOP.items)


def test_silent_vehicle_upload_gives_up_after_the_retries_and_cancels(tmp_path):
    with vehicle_and_gcs(Faults(drop_in={"MISSION_COUNT": 100}), tlog=tmp_path / "s.tlog") as (veh, conn):
        mc = MissionClient(conn, timeout_s=0.2)
        t0 = time.monotonic()
        with pytest.raises(NoAnswer, match="no answer to MISSION_COUNT after 5 resends"):
            mc.upload(SHORT_HOP.items)
        took = time.monotonic() - t0
        assert 1.1 < took < 2.5  # 6 waits of 0.2 s
        conn.pump(0.1)
        acks = [m.type for m in veh.received if m.get_type() == "MISSION_ACK"]
        assert acks == [mv.MAV_MISSION_OPERATION_CANCELLED]
        assert veh.mission is None
    assert len(sent_by_gcs(tmp_path / "s.tlog", "MISSION_COUNT")) == 6


def test_refused_upload_is_reported_in_words_and_the_old_mission_stays():
    with vehicle_and_gcs() as (veh, conn):
        MissionClient(conn).upload(SHORT_HOP.items)
        veh.faults.upload_result = mv.MAV_MISSION_NO_SPACE
        with pytest.raises(Rejected) as err:
            MissionClient(conn).upload(DIGITAL8.items)
        assert "NO_SPACE - no space (mission items exceed storage space)" in str(err.value)
        assert list(veh.mission.items) == list(SHORT_HOP.items)  # nothing half-uploaded
        assert MissionClient(conn).download() == list(SHORT_HOP.items)


def test_too_many_items_refused_at_count():
    with vehicle_and_gcs(Faults(max_items=5)) as (veh, conn):
        with pytest.raises(Rejected, match="NO_SPACE"):
            MissionClient(conn).upload(DIGITAL8.items)
        assert veh.mission is None


def test_unsupported_command_refused_by_the_vehicle():
    items = list(SHORT_HOP.items)
    items[2] = MissionItem(seq=2, frame=3, command=31337, x=items[2].x, y=items[2].y, z=3.0)
    with vehicle_and_gcs() as (veh, conn):
        with pytest.raises(Rejected, match=r"at item 2: UNSUPPORTED - unsupported \(a mission command is not supported\)"):
            MissionClient(conn).upload(items)
        assert veh.mission is None


def test_legacy_mission_request_is_answered_with_mission_item():
    with vehicle_and_gcs(Faults(legacy_requests=True)) as (veh, conn):
        MissionClient(conn).upload(DIGITAL8.items)
        got = veh.mission.items
        assert [m.get_type() for m in veh.received if m.get_type().startswith("MISSION_ITEM")] == \
            ["MISSION_ITEM"] * len(DIGITAL8.items)
        for a, b in zip(got, DIGITAL8.items):
            assert (a.command, a.frame, a.seq) == (b.command, b.frame, b.seq)
            assert abs(a.x - b.x) <= 10 and abs(a.y - b.y) <= 10  # float32 degrees: ~1e-6 deg


def test_download_resends_lost_requests():
    with vehicle_and_gcs() as (veh, conn):
        MissionClient(conn).upload(DIGITAL8.items)
        veh._drop_in["MISSION_REQUEST_INT"] = 2
        mc = MissionClient(conn)
        t0 = time.monotonic()
        assert mc.download() == list(DIGITAL8.items)
        assert mc.resends == 2
        assert time.monotonic() - t0 < 2.0  # two 250 ms item timeouts
        conn.pump(0.2)
        acks = [m.type for m in veh.received if m.get_type() == "MISSION_ACK"]
        assert acks[-1] == mv.MAV_MISSION_ACCEPTED  # the GCS closes the download


def test_download_of_no_mission_and_clear():
    with vehicle_and_gcs() as (veh, conn):
        mc = MissionClient(conn)
        assert mc.download() == []
        mc.upload(SHORT_HOP.items)
        mc.clear()
        assert veh.mission is None
        assert mc.download() == []


def test_download_from_silent_vehicle_times_out():
    with vehicle_and_gcs(Faults(drop_in={"MISSION_REQUEST_LIST": 100})) as (veh, conn):
        t0 = time.monotonic()
        with pytest.raises(NoAnswer, match="no MISSION_COUNT after 5 resends of MISSION_REQUEST_LIST"):
            MissionClient(conn, timeout_s=0.1).download()
        assert time.monotonic() - t0 < 1.5
