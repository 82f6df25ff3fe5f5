"""Mission files (protocol/missions.py): round trips, equivalence of the formats, and one test
per bad-file case checking that the message names the file, the item/line and the fault."""
from __future__ import annotations

import json
import math
from pathlib import Path

import pytest

from protocol import missions as pm
from protocol.missions import (
    MAV_CMD_DO_CHANGE_SPEED, MAV_CMD_NAV_LAND, MAV_CMD_NAV_LOITER_TIME, MAV_CMD_NAV_TAKEOFF,
    MAV_CMD_NAV_WAYPOINT, MAV_FRAME_GLOBAL_RELATIVE_ALT, MAV_FRAME_GLOBAL_RELATIVE_ALT_INT,
    MAV_FRAME_LOCAL_NED, Home, MissionFileError, MissionItem, ValidationLimits,
)

ROOT = Path(__file__).resolve().parent.parent
DIGITAL8 = ROOT / "missions" / "digital8.plan"
SHORT_HOP = ROOT / "missions" / "short_hop.plan"
MISSION_FILES = [DIGITAL8, SHORT_HOP]


def _plan_doc(items=None, **over):
    """A small valid .plan document as a dict (take-off, waypoint 20 m north, land)."""
    home = [-14.035, -58.5, -4906]
    if items is None:
        items = [
            {"type": "SimpleItem", "command": 22, "frame": 3, "autoContinue": True,
             "doJumpId": 1, "params": [0, 0, 0, None, -14.035, -58.5, 10]},
            {"type": "SimpleItem", "command": 16, "frame": 3, "autoContinue": True,
             "doJumpId": 2, "params": [0, 0, 0, None, -14.0346626, -58.5, 10]},
            {"type": "SimpleItem", "command": 21, "frame": 3, "autoContinue": True,
             "doJumpId": 3, "params": [0, 0, 0, None, -14.0346626, -58.5, 0]},
        ]
    doc = {"fileType": "Plan", "version": 1, "groundStation": "QGroundControl",
           "geoFence": {"version": 2, "circles": [], "polygons": []},
           "rallyPoints": {"version": 2, "points": []},
           "mission": {"version": 2, "firmwareType": 12, "vehicleType": 13, "cruiseSpeed": 3,
                       "hoverSpeed": 3, "plannedHomePosition": home, "items": items}}
    for k, v in over.items():
        doc[k] = v
    return doc


def _write(tmp_path: Path, name: str, text: str) -> Path:
    p = tmp_path / name
    p.write_text(text)
    return p


def _expect_error(path: Path, *fragments: str, **kw) -> MissionFileError:
    with pytest.raises(MissionFileError) as ei:
        pm.load_mission(path, **kw)
    msg = str(ei.value)
    assert str(path) in msg, msg
    for f in fragments:
        assert f in msg, f"{f!r} not in {msg!r}"
    return ei.value


# ------------------------------------------------------------------ round trips

@pytest.mark.parametrize("path", MISSION_FILES, ids=lambda p: p.name)
def test_plan_round_trip_is_exact(path):
    text = path.read_text()
    mission = pm.parse_plan(text, str(path))
    assert pm.plan_text(mission) == text
    again = pm.parse_plan(pm.plan_text(mission), "again")
    assert again == mission


@pytest.mark.parametrize("path", MISSION_FILES, ids=lambda p: p.name)
def test_wpl_round_trip_is_exact(path, tmp_path):
    mission = pm.load_mission(path)
    wpl = tmp_path / "m.waypoints"
    pm.save_wpl(mission, wpl)
    text = wpl.read_text()
    assert text.startswith("QGC WPL 110\n")
    back = pm.load_mission(wpl)
    assert back.items == mission.items and back.home == mission.home
    assert pm.wpl_text(back) == text


@pytest.mark.parametrize("path", MISSION_FILES, ids=lambda p: p.name)
def test_plan_and_wpl_are_equivalent(path, tmp_path):
    mission = pm.load_mission(path)
    wpl_text = pm.wpl_text(mission)
    lines = wpl_text.splitlines()
    assert len(lines) == 2 + len(mission.items)           # header, home, items
    home_fields = lines[1].split("\t")
    assert home_fields[0] == "0" and float(home_fields[10]) == mission.home.alt_m
    for it, line in zip(mission.items, lines[2:]):
        f = line.split("\t")
        assert len(f) == 12
        assert int(f[0]) == it.seq + 1 and int(f[2]) == it.frame and int(f[3]) == it.command
    from_wpl = pm.parse_wpl(wpl_text, "w")
    # .plan -> WPL -> .plan gives the same .plan text (extras are the defaults in our files)
    plan2 = pm.plan_text(pm.Mission(items=from_wpl.items, home=from_wpl.home,
                                    ground_station=mission.ground_station))
    assert plan2 == path.read_text()
    assert to_local_equal(pm.to_local(from_wpl), pm.to_local(mission))


def to_local_equal(a, b):
    if len(a) != len(b):
        return False
    for x, y in zip(a, b):
        if (x.seq, x.command, x.speed_type, x.autocontinue) != (y.seq, y.command, y.speed_type,
                                                               y.autocontinue):
            return False
        vals = list(x.position) + [x.hold_s, x.speed]
        wals = list(y.position) + [y.hold_s, y.speed]
        if not all(p == q or (p != p and q != q) for p, q in zip(vals, wals)):
            return False
    return True


def test_foreign_plan_with_long_decimals_becomes_stable(tmp_path):
    """A QGC-written plan (long decimals, extra keys) reads; after one pass it is a fixpoint."""
    items = [
        {"AMSLAltAboveTerrain": None, "Altitude": 12.3, "AltitudeMode": 1, "type": "SimpleItem",
         "command": 22, "frame": 3, "autoContinue": True, "doJumpId": 1,
         "params": [0, 0, 0, None, -14.035000123456789, -58.50000098765432, 12.3]},
        {"type": "SimpleItem", "command": 178, "frame": 2, "autoContinue": True, "doJumpId": 2,
         "params": [1, 2.2, -1, 0, 0, 0, 0]},
        {"type": "SimpleItem", "command": 19, "frame": 6, "autoContinue": True, "doJumpId": 3,
         "params": [7.5, 0, 0, None, -14.03476543210987, -58.49987654321, 12.3]},
    ]
    p = _write(tmp_path, "qgc.plan", json.dumps(_plan_doc(items), indent=2))
    m1 = pm.load_mission(p)
    assert m1.items[0].z == pm._f32(12.3) and m1.items[1].param2 == pm._f32(2.2)
    assert m1.items[2].frame == MAV_FRAME_GLOBAL_RELATIVE_ALT_INT
    assert m1.items[0].x == -140350001 and m1.items[0].y == -585000010
    t1 = pm.plan_text(m1)
    assert '"Altitude": 12.3,' in t1 and "2.2," in t1         # float32 written short
    m2 = pm.parse_plan(t1, "t1")
    assert m2 == m1 and pm.plan_text(m2) == t1
    assert pm.parse_wpl(pm.wpl_text(m2), "w").items == m2.items


def test_mavlink_round_trip_through_pymavlink():
    from pymavlink.dialects.v20 import common as mavlink

    mission = pm.load_mission(DIGITAL8)
    mav = mavlink.MAVLink(None, srcSystem=255, srcComponent=190)
    for it in mission.items:
        msg = mavlink.MAVLink_mission_item_int_message(1, 1, **it.to_mavlink_fields())
        buf = msg.pack(mav)
        decoded = mav.parse_char(bytearray(buf))
        assert decoded is not None and decoded.get_type() == "MISSION_ITEM_INT"
        assert MissionItem.from_mavlink(decoded) == it


def test_items_are_float32_and_nan_compares_equal():
    a = MissionItem(0, 3, MAV_CMD_NAV_WAYPOINT, param1=0.1, param4=math.nan, x=1, y=2, z=10.1)
    b = MissionItem(0, 3, MAV_CMD_NAV_WAYPOINT, param1=0.1, param4=math.nan, x=1, y=2, z=10.1)
    assert a == b and hash(a) == hash(b)
    assert a.param1 == 0.10000000149011612 and a.z == pm._f32(10.1)
    assert a != MissionItem(0, 3, MAV_CMD_NAV_WAYPOINT, param1=0.1, param4=0.0, x=1, y=2, z=10.1)
    with pytest.raises(TypeError):
        MissionItem(0, 3, MAV_CMD_NAV_WAYPOINT, x=1.5)


def test_local_frame_items_and_local_conversion():
    home = Home()
    it = MissionItem.from_params7(0, MAV_FRAME_LOCAL_NED, MAV_CMD_NAV_WAYPOINT,
                                  [0, 0, 0, math.nan, 12.5, -7.25, -9.0])
    assert it.x == 125000 and it.y == -72500 and it.has_position
    m = pm.mission_from_items([it], home)
    (loc,) = pm.to_local(m)
    assert loc.position == (12.5, -7.25, -9.0)
    # global <-> NED helpers invert each other to well below the degE7 grid
    lat, lon, alt = pm.ned_to_geodetic(30.0, 25.0, -15.0, home)
    n, e, d = pm.geodetic_to_ned(lat, lon, alt, home)
    assert abs(n - 30.0) < 1e-6 and abs(e - 25.0) < 1e-6 and abs(d + 15.0) < 1e-9


def test_digital8_geometry_is_the_documented_eight():
    """Home at the middle-left corner; corners E, N, W, S (two segments), E, N; 15 m up."""
    mission = pm.load_mission(DIGITAL8)
    assert mission.home == Home(-14.035, -58.5, -4906.0)
    loc = pm.to_local(mission)
    cmds = [it.command for it in loc]
    assert cmds == [MAV_CMD_DO_CHANGE_SPEED] * 3 + [MAV_CMD_NAV_TAKEOFF] + \
        [MAV_CMD_NAV_WAYPOINT] * 5 + [MAV_CMD_NAV_LOITER_TIME]
    assert [(it.speed_type, it.speed) for it in loc[:3]] == [(2, 1.0), (3, 1.0), (1, 3.0)]
    assert loc[3].position[2] == -15.0
    want = [(0, 25), (30, 25), (30, 0), (-30, 0), (-30, 25), (0, 25)]
    for it, (n, e) in zip(loc[4:], want):
        assert abs(it.position[0] - n) < 0.01 and abs(it.position[1] - e) < 0.01
        assert it.position[2] == -15.0
    assert loc[-1].hold_s == 60.0
    # leg directions: E N W S E N; the S leg passes through home (middle-left corner)
    pts = [(0.0, 0.0)] + [it.position[:2] for it in loc[4:]]
    dirs = []
    for (n0, e0), (n1, e1) in zip(pts, pts[1:]):
        dn, de = n1 - n0, e1 - e0
        dirs.append("N" if dn > 1 else "S" if dn < -1 else "E" if de > 1 else "W")
    assert dirs == ["E", "N", "W", "S", "E", "N"]
    assert abs(pts[3][1]) < 1e-9 and abs(pts[4][1]) < 1e-9 and pts[3][0] > 0 > pts[4][0]


def test_short_hop_file():
    loc = pm.to_local(pm.load_mission(SHORT_HOP))
    assert [it.command for it in loc] == [MAV_CMD_DO_CHANGE_SPEED, MAV_CMD_NAV_TAKEOFF,
                                          MAV_CMD_NAV_WAYPOINT, MAV_CMD_NAV_LAND]
    assert loc[1].position[2] == -3.0
    assert abs(loc[2].position[1] - 5.0) < 0.01 and abs(loc[2].position[0]) < 0.01


# ------------------------------------------------------------------ bad files: .plan

def test_plan_not_json(tmp_path):
    p = _write(tmp_path, "bad.plan", '{"fileType": "Plan",\n  "version": 1,,\n}')
    e = _expect_error(p, "not JSON", "line 2")
    assert e.line == 2


def test_plan_wrong_file_type(tmp_path):
    p = _write(tmp_path, "bad.plan", json.dumps(_plan_doc(fileType="GeoFence")))
    _expect_error(p, "wrong fileType 'GeoFence'")


def test_plan_wrong_version(tmp_path):
    p = _write(tmp_path, "bad.plan", json.dumps(_plan_doc(version=3)))
    _expect_error(p, "plan: unsupported version 3 (expected 1)")


def test_plan_wrong_mission_version(tmp_path):
    doc = _plan_doc()
    doc["mission"]["version"] = 1
    p = _write(tmp_path, "bad.plan", json.dumps(doc))
    _expect_error(p, "mission: unsupported version 1 (expected 2)")


def test_plan_unknown_command(tmp_path):
    doc = _plan_doc()
    doc["mission"]["items"][1]["command"] = 999
    p = _write(tmp_path, "bad.plan", json.dumps(doc))
    e = _expect_error(p, "item 1", "unknown or unsupported command 999")
    assert e.item == 1


def test_plan_wrong_number_of_params(tmp_path):
    doc = _plan_doc()
    doc["mission"]["items"][2]["params"] = [0, 0, 0, None, -14.0346626, -58.5]
    p = _write(tmp_path, "bad.plan", json.dumps(doc))
    _expect_error(p, "item 2", "has 6 params, expected 7")


def test_plan_param_not_a_number(tmp_path):
    doc = _plan_doc()
    doc["mission"]["items"][0]["params"][6] = "ten"
    p = _write(tmp_path, "bad.plan", json.dumps(doc))
    _expect_error(p, "item 0", "param 7 is 'ten', not a number")


def test_plan_nan_altitude(tmp_path):
    doc = _plan_doc()
    doc["mission"]["items"][1]["params"][6] = None
    p = _write(tmp_path, "bad.plan", json.dumps(doc))
    _expect_error(p, "item 1", "param 7 (altitude) is NaN/null but NAV_WAYPOINT requires a number")


def test_plan_nan_loiter_time(tmp_path):
    doc = _plan_doc()
    doc["mission"]["items"][1]["command"] = MAV_CMD_NAV_LOITER_TIME
    doc["mission"]["items"][1]["params"][0] = None
    p = _write(tmp_path, "bad.plan", json.dumps(doc))
    _expect_error(p, "item 1", "param 1 (loiter time) is NaN/null")


def test_plan_height_above_range_and_configurable(tmp_path):
    doc = _plan_doc()
    doc["mission"]["items"][1]["params"][6] = 150
    p = _write(tmp_path, "bad.plan", json.dumps(doc))
    _expect_error(p, "item 1", "altitude 150 m above home is outside the vehicle's range 0..100 m")
    m = pm.load_mission(p, ValidationLimits(max_rel_alt_m=200.0))
    assert m.items[1].z == 150.0


def test_plan_height_below_range(tmp_path):
    doc = _plan_doc()
    doc["mission"]["items"][1]["params"][6] = -5
    p = _write(tmp_path, "bad.plan", json.dumps(doc))
    _expect_error(p, "item 1", "altitude -5 m above home is outside")


def test_plan_point_beyond_radius(tmp_path):
    doc = _plan_doc()
    doc["mission"]["items"][1]["params"][4] = -14.035 + 0.0135     # about 800 m north
    p = _write(tmp_path, "bad.plan", json.dumps(doc))
    _expect_error(p, "item 1", "m from home, beyond the 500 m limit")
    pm.load_mission(p, ValidationLimits(max_radius_m=1000.0))


def test_plan_empty_mission(tmp_path):
    p = _write(tmp_path, "bad.plan", json.dumps(_plan_doc(items=[])))
    _expect_error(p, "mission is empty")


def test_plan_bad_change_speed(tmp_path):
    doc = _plan_doc()
    doc["mission"]["items"].insert(1, {"type": "SimpleItem", "command": 178, "frame": 2,
                                       "autoContinue": True, "doJumpId": 2,
                                       "params": [1, 25, -1, 0, 0, 0, 0]})
    p = _write(tmp_path, "bad.plan", json.dumps(doc))
    _expect_error(p, "item 1", "param 2 (speed) is 25 m/s, outside 0..10 m/s")


def test_plan_complex_item_rejected(tmp_path):
    doc = _plan_doc()
    doc["mission"]["items"][1] = {"type": "ComplexItem", "complexItemType": "survey"}
    p = _write(tmp_path, "bad.plan", json.dumps(doc))
    _expect_error(p, "item 1", "unsupported item type 'ComplexItem'")


def test_plan_missing_home(tmp_path):
    doc = _plan_doc()
    del doc["mission"]["plannedHomePosition"]
    p = _write(tmp_path, "bad.plan", json.dumps(doc))
    _expect_error(p, "plannedHomePosition must be [lat, lon, alt]")


def test_missing_file(tmp_path):
    _expect_error(tmp_path / "nope.plan", "cannot read")


# ------------------------------------------------------------------ bad files: WPL

WPL_OK = ("QGC WPL 110\n"
          "0\t1\t0\t16\t0\t0\t0\t0\t-14.0350000\t-58.5000000\t-4906.000\t1\n"
          "1\t0\t3\t22\t0\t0\t0\tnan\t-14.0350000\t-58.5000000\t10\t1\n"
          "2\t0\t3\t16\t0\t0\t0\tnan\t-14.0346626\t-58.5000000\t10\t1\n"
          "3\t0\t3\t21\t0\t0\t0\tnan\t-14.0346626\t-58.5000000\t0\t1\n")


def _wpl_lines():
    return WPL_OK.splitlines()


def test_wpl_ok_reference_reads():
    m = pm.parse_wpl(WPL_OK, "ok.waypoints")
    assert [it.command for it in m.items] == [22, 16, 21]
    assert m.home == Home()
    assert pm.wpl_text(m) == WPL_OK


def test_wpl_bad_header(tmp_path):
    p = _write(tmp_path, "bad.waypoints", "QGC WPL 120\n" + "\n".join(_wpl_lines()[1:]))
    # the 'QGC WPL' prefix routes the file to the WPL reader, which checks the version
    _expect_error(p, "line 1", "not a QGC WPL 110 file")


def test_wpl_wrong_field_count(tmp_path):
    lines = _wpl_lines()
    lines[3] = "\t".join(lines[3].split("\t")[:11])
    p = _write(tmp_path, "bad.waypoints", "\n".join(lines) + "\n")
    e = _expect_error(p, "item 1 (line 4)", "has 11 fields, expected 12")
    assert e.item == 1 and e.line == 4


def test_wpl_unknown_command(tmp_path):
    lines = _wpl_lines()
    f = lines[2].split("\t")
    f[3] = "31000"
    lines[2] = "\t".join(f)
    p = _write(tmp_path, "bad.waypoints", "\n".join(lines) + "\n")
    _expect_error(p, "item 0 (line 3)", "unknown or unsupported command 31000")


def test_wpl_nan_altitude(tmp_path):
    lines = _wpl_lines()
    f = lines[3].split("\t")
    f[10] = "nan"
    lines[3] = "\t".join(f)
    p = _write(tmp_path, "bad.waypoints", "\n".join(lines) + "\n")
    _expect_error(p, "item 1 (line 4)", "param 7 (altitude) is NaN/null")


def test_wpl_not_a_number(tmp_path):
    lines = _wpl_lines()
    f = lines[3].split("\t")
    f[8] = "north"
    lines[3] = "\t".join(f)
    p = _write(tmp_path, "bad.waypoints", "\n".join(lines) + "\n")
    _expect_error(p, "item 1 (line 4)", "not a number")


def test_wpl_seq_out_of_order(tmp_path):
    lines = _wpl_lines()
    lines[3] = "5" + lines[3][1:]
    p = _write(tmp_path, "bad.waypoints", "\n".join(lines) + "\n")
    _expect_error(p, "item 1 (line 4)", "seq 5 out of order (expected 2)")


def test_wpl_beyond_radius_and_height(tmp_path):
    lines = _wpl_lines()
    f = lines[3].split("\t")
    f[9] = "-58.4900000"                      # about 1 km east
    lines[3] = "\t".join(f)
    p = _write(tmp_path, "bad.waypoints", "\n".join(lines) + "\n")
    _expect_error(p, "item 1 (line 4)", "beyond the 500 m limit")
    f[9], f[10] = "-58.5000000", "101"
    lines[3] = "\t".join(f)
    p = _write(tmp_path, "bad2.waypoints", "\n".join(lines) + "\n")
    _expect_error(p, "item 1 (line 4)", "altitude 101 m above home is outside")


def test_wpl_empty_mission(tmp_path):
    p = _write(tmp_path, "bad.waypoints", "\n".join(_wpl_lines()[:2]) + "\n")
    _expect_error(p, "mission is empty")


def test_wpl_comments_and_blank_lines_keep_line_numbers(tmp_path):
    lines = _wpl_lines()
    lines.insert(2, "# take-off next")
    lines.insert(3, "")
    f = lines[5].split("\t")
    f[10] = "500"
    lines[5] = "\t".join(f)
    p = _write(tmp_path, "bad.waypoints", "\n".join(lines) + "\n")
    _expect_error(p, "item 1 (line 6)", "altitude 500 m")


def test_validate_items_built_in_code():
    """The same checks guard missions that come from code or MAVLink, not from a file."""
    home = Home()
    bad = MissionItem(0, MAV_FRAME_GLOBAL_RELATIVE_ALT, MAV_CMD_NAV_TAKEOFF, z=0.0,
                      x=-140350000, y=-585000000)
    with pytest.raises(MissionFileError, match=r"<items>: item 0: take-off altitude 0 m"):
        pm.mission_from_items([bad], home)
    with pytest.raises(MissionFileError, match="mission is empty"):
        pm.mission_from_items([], home)
    ok = pm.local_to_item(0, MAV_CMD_NAV_WAYPOINT, (10.0, 0.0, -5.0), home)
    assert pm.mission_from_items([ok], home).items[0].seq == 0
    land = MissionItem(0, 3, MAV_CMD_NAV_LAND)
    assert pm.to_local(pm.mission_from_items([land], home))[0].position[2] != 0.0  # NaN
