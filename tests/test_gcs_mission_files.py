"""Bad mission files through vamex-gcs: every case in both formats gives exit 3 and a message that
names the file, the item (and line) and the fault, before anything is sent; a vehicle holding a
mission keeps it (nothing half-uploaded)."""

import json

import pytest

from protocol.missions import load_mission, wpl_text

from test_gcs_support import ROOT, mock_vehicle_process, new_bus, run_gcs

SHORT_HOP = ROOT / "missions" / "short_hop.plan"
PLAN = json.loads(SHORT_HOP.read_text())
WPL_LINES = wpl_text(load_mission(SHORT_HOP)).splitlines()
FAR_LON = -58.48955470  # 600 m east of home at the site (beyond the 500 m radius)


def plan_with(edit) -> str:
    doc = json.loads(json.dumps(PLAN))
    edit(doc["mission"]["items"])
    return json.dumps(doc, indent=4)


def wpl_with(line_index: int, field: int | None = None, value: str | None = None, drop_field: bool = False) -> str:
    """The short hop's WPL text with one field changed; line_index 0 is the header, 1 home,
    2 + k mission item k (file line 3 + k)."""
    lines = list(WPL_LINES)
    f = lines[line_index].split("\t")
    if drop_field:
        del f[field]
    else:
        f[field] = value
    lines[line_index] = "\t".join(f)
    return "\n".join(lines) + "\n"


def _set(i, key, value):
    def edit(items):
        items[i][key] = value
    return edit


def _param(i, k, value):
    def edit(items):
        items[i]["params"][k] = value
    return edit


# (name, file text, expected fragment: location, fault)
CASES = [
    ("unknown_command", "plan", plan_with(_set(2, "command", 999)),
     "item 2: unknown or unsupported command 999"),
    ("unknown_command", "waypoints", wpl_with(4, 3, "999"),
     "item 2 (line 5): unknown or unsupported command 999"),
    ("wrong_param_count", "plan", plan_with(lambda items: items[2]["params"].pop()),
     "item 2: has 6 params, expected 7"),
    ("wrong_param_count", "waypoints", wpl_with(4, 7, drop_field=True),
     "item 2 (line 5): has 11 fields, expected 12"),
    ("nan", "plan", plan_with(_param(2, 0, None)),
     "item 2: param 1 (hold time) is NaN/null but NAV_WAYPOINT requires a number"),
    ("nan", "waypoints", wpl_with(4, 10, "nan"),
     "item 2 (line 5): param 7 (altitude) is NaN/null but NAV_WAYPOINT requires a number"),
    ("height_out_of_range", "plan", plan_with(_param(2, 6, 150)),
     "item 2: altitude 150 m above home is outside the vehicle's range 0..100 m"),
    ("height_out_of_range", "waypoints", wpl_with(3, 10, "-3"),
     "item 1 (line 4): altitude -3 m above home is outside the vehicle's range 0..100 m"),
    ("beyond_radius", "plan", plan_with(_param(2, 5, FAR_LON)),
     "item 2: point is 600.0 m from home, beyond the 500 m limit"),
    ("beyond_radius", "waypoints", wpl_with(4, 9, f"{FAR_LON:.7f}"),
     "item 2 (line 5): point is 600.0 m from home, beyond the 500 m limit"),
    ("empty", "plan", plan_with(lambda items: items.clear()), "mission is empty (no items)"),
    ("empty", "waypoints", "\n".join(WPL_LINES[:2]) + "\n", "mission is empty (no items)"),
]
IDS = [f"{c[0]}-{c[1]}" for c in CASES]


@pytest.mark.parametrize("name,suffix,text,fault", CASES, ids=IDS)
def test_bad_file_is_exit_3_naming_file_item_and_fault(tmp_path, name, suffix, text, fault):
    path = tmp_path / f"{name}.{suffix}"
    path.write_text(text)
    r = run_gcs("check", path)
    assert r.returncode == 3, r.output
    assert f"{path}: {fault}" in r.stderr, r.stderr


def test_configured_limits_apply(tmp_path):
    r = run_gcs("check", SHORT_HOP, "--max-radius", "2")
    assert r.returncode == 3 and "item 2: point is 5.0 m from home, beyond the 2 m limit" in r.stderr
    r = run_gcs("check", SHORT_HOP, "--max-alt", "2.5")
    assert r.returncode == 3 and "item 1: altitude 3 m above home is outside the vehicle's range 0..2.5 m" in r.stderr
    r = run_gcs("check", tmp_path / "missing.plan")
    assert r.returncode == 3 and "missing.plan: cannot read" in r.stderr


def test_nothing_is_sent_and_the_vehicle_keeps_its_mission(tmp_path):
    bus = new_bus()
    with mock_vehicle_process(bus.vehicle_url, speed=10.0):
        gcs = ("--connect", bus.gcs_url, "--timeout", "5")
        assert run_gcs(*gcs, "upload", SHORT_HOP).returncode == 0
        for k, (name, suffix, text, fault) in enumerate(CASES):
            path = tmp_path / f"{k}-{name}.{suffix}"
            path.write_text(text)
            tlog = tmp_path / f"{k}.tlog"
            command = "upload" if k % 2 else "fly"
            r = run_gcs(*gcs, "--tlog", tlog, command, path)
            assert r.returncode == 3 and fault in r.stderr, r.output
            assert not tlog.exists()  # refused before the link was even opened
        r = run_gcs(*gcs, "download", tmp_path / "after.plan")
        assert r.returncode == 0, r.output
        assert load_mission(tmp_path / "after.plan").items == load_mission(SHORT_HOP).items
