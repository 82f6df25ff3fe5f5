"""The home row of a WPL file uploaded as item 0 (issue 13, item 1): ArduPilot's convention on a
PX4-style vehicle. The items are those MAVProxy sends: pymavlink's own WPL loader (mavwp, what
MAVProxy's `wp load` calls) reads the file and each row goes out as MAVProxy converts it
(MISSION_ITEM -> MISSION_ITEM_INT with int(x * 1e7)); docs/missions.md, "The home row"."""
import math

from pymavlink import mavwp

from flightsw.modes import Mode
from flightsw.services.mission_protocol import MissionProtocol
from protocol import mavlink_vamex as mav
from protocol.missions import (MissionFileError, MissionItem, is_home_row, load_mission, mission_from_items,
                               to_local, wpl_text)
from test_fsw_autopilot import SHORT_HOP, fly, make_ap
from test_fsw_mission_protocol import R, Rig, _ack, _only, item_msg
from tests.fsw_standin import PlantStandIn

# QGC/MAVProxy layout, home row as in the issue (index 0, current 1, frame 0, altitude 0)
HOP_WPL = """QGC WPL 110
0\t1\t0\t16\t0.000000\t0.000000\t0.000000\t0.000000\t-14.035000\t-58.500000\t0.000000\t1
1\t0\t3\t22\t0.000000\t0.000000\t0.000000\t0.000000\t0.000000\t0.000000\t3.000000\t1
2\t0\t3\t16\t1.000000\t0.000000\t0.000000\t0.000000\t-14.034950\t-58.500000\t3.000000\t1
3\t0\t3\t21\t0.000000\t0.000000\t0.000000\t0.000000\t0.000000\t0.000000\t0.000000\t1
"""


def mavproxy_items(tmp_path, text=HOP_WPL) -> list[MissionItem]:
    """The MISSION_ITEM_INT fields MAVProxy 1.8.75 sends for this file (mission_item_protocol.py
    wp_to_mission_item_int: int() of degrees * 1e7 for commands with a location)."""
    f = tmp_path / "hop.waypoints"
    f.write_text(text)
    loader = mavwp.MAVWPLoader(target_system=1, target_component=1)
    loader.load(str(f))
    out = []
    for w in loader.wpoints:
        out.append(MissionItem(seq=w.seq, frame=w.frame, command=w.command, current=w.current,
                               autocontinue=w.autocontinue, param1=w.param1, param2=w.param2, param3=w.param3,
                               param4=w.param4, x=int(w.x * 1.0e7), y=int(w.y * 1.0e7), z=w.z))
    return out


def download(rig) -> list:
    """`wp list`: MISSION_REQUEST_LIST, MISSION_REQUEST_INT per item, MISSION_ACK ('current' kept)."""
    count = _only(rig.send(mav.MAVLink_mission_request_list_message(1, 1, 0)), "MISSION_COUNT").count
    got = [_only(rig.send(mav.MAVLink_mission_request_int_message(1, 1, seq, 0)), "MISSION_ITEM_INT")
           for seq in range(count)]
    assert rig.send(mav.MAVLink_mission_ack_message(1, 1, 0, 0)) == []
    return got


def test_a_wpl_home_row_uploads_is_kept_for_download_and_not_flown(tmp_path):
    items = mavproxy_items(tmp_path)
    assert is_home_row(items[0]) and not any(is_home_row(it) for it in items[1:])
    rig = Rig()
    rig.ap.set_mission(None)
    _ack(rig.upload(items), R.MAV_MISSION_ACCEPTED)
    m = rig.ap.mission
    assert m.home_row and len(m.items) == 4 and rig.ap.mission_count == 3
    assert [loc.seq for loc in to_local(m)] == [1, 2, 3]
    assert any("home row" in text for _, text in rig.mp.events)
    got = download(rig)                               # `wp list`: the file's rows, item 0 current
    assert [g.seq for g in got] == [0, 1, 2, 3]
    assert [g.current for g in got] == [1, 0, 0, 0]
    for g, it in zip(got, items):
        assert (g.frame, g.command, g.x, g.y, g.z, g.param1) == (it.frame, it.command, it.x, it.y, it.z, it.param1)


def test_a_home_row_that_is_not_a_position_is_refused_as_param7(tmp_path):
    rows = HOP_WPL.replace("-58.500000\t0.000000\t1\n1", "-58.500000\tnan\t1\n1")
    items = mavproxy_items(tmp_path, rows)
    assert math.isnan(items[0].z)
    rig = Rig()
    assert _only(rig.count(len(items)), "MISSION_REQUEST_INT").seq == 0
    _ack(rig.send(item_msg(items[0])), R.MAV_MISSION_INVALID_PARAM7)
    assert not rig.ap.mission.home_row                  # the old mission stays


def test_a_px4_style_list_is_flown_from_item_0_and_a_home_row_alone_is_no_mission():
    plain = load_mission(SHORT_HOP).items
    assert not mission_from_items(plain).home_row
    home = MissionItem(seq=0, frame=0, command=16, current=1, x=-140350000, y=-585000000, z=-4906.0)
    try:
        mission_from_items([home])
        raise AssertionError("a home row alone was accepted")
    except MissionFileError as e:
        assert "only a home row" in str(e)


def test_the_mission_flown_is_rows_1_to_n_with_the_uploads_numbering(tmp_path):
    ap = make_ap()
    sim = PlantStandIn()
    sim.step_autopilot(ap)
    mp = MissionProtocol(ap, ap.home)
    rig = Rig.__new__(Rig)
    rig.ap, rig.mp, rig.now = ap, mp, 0.0
    _ack(rig.upload(mavproxy_items(tmp_path)), R.MAV_MISSION_ACCEPTED)
    assert ap.mission_current == 0                      # home, as ArduPilot reports before the start
    assert ap.set_current(0)[0] == R.MAV_RESULT_ACCEPTED and ap.mission_current == 1   # `wp set 0`
    ap.arm(hil_fresh=True)
    assert ap.start_mission(0)[0] == R.MAV_RESULT_ACCEPTED
    fly(ap, sim, 30.0)
    assert ap.reached == [1, 2, 3], ap.reached          # MISSION_ITEM_REACHED in the file's numbering
    assert ap.mode in (Mode.LANDED, Mode.DISARMED)
    assert abs(sim.x[0] - 2.96) < 0.1 and abs(sim.x[1]) < 0.1   # row 2: 5e-5 deg north of home


def test_files_written_from_a_home_row_mission_carry_home_once():
    items = [MissionItem(seq=0, frame=0, command=16, current=1, x=-140350000, y=-585000000, z=-4906.0)]
    items += [it.with_seq(i + 1) for i, it in enumerate(load_mission(SHORT_HOP).items)]
    m = mission_from_items(items)
    rows = wpl_text(m).splitlines()
    assert len(rows) == 1 + 1 + len(items) - 1          # header, home, the flown items
    assert [r.split("\t")[0] for r in rows[1:]] == [str(i) for i in range(len(items))]
