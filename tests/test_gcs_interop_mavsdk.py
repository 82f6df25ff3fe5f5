"""Interop: MAVSDK-Python (the `mavsdk` package from PyPI, 4.x native binding) flies the short hop
on the real flight software over UDP, as it would fly PX4: it reads the QGroundControl .plan
with its own importer, uploads it with the mission protocol, arms, starts the mission, and waits
until it reports the mission finished. vamex-gcs listens on the zenoh link at the same time and
must see the vehicle reach every NAV item of the mission MAVSDK uploaded.

MAVSDK runs in a subprocess of the test's interpreter (the project venv, where the test extras
install it); VAMEX_MAVSDK_PYTHON may name another interpreter that has `mavsdk`.
"""

import json
import os
import signal
import subprocess
import sys
import time

from protocol.missions import load_mission
from protocol.tlog import read_tlog

from groundstation.mission_client import plan_equal
from test_gcs_support import ENV, GCS, ROOT, run_gcs, sim_fsw_stack

SHORT_HOP = ROOT / "missions" / "short_hop.plan"
PYTHON = os.environ.get("VAMEX_MAVSDK_PYTHON", sys.executable)
MAVSDK_VERSION = "4.1.0"

DRIVER = r'''
import json, sys, time
try:
    import mavsdk
except ModuleNotFoundError:
    print(json.dumps({"error": "the mavsdk package is not installed in " + sys.executable}))
    raise SystemExit(2)
from mavsdk import Configuration, ComponentType, Mavsdk
from mavsdk.plugins.action import Action
from mavsdk.plugins.mission_raw import MissionRaw
from mavsdk.plugins.telemetry import Telemetry

url, plan, budget = sys.argv[1], sys.argv[2], float(sys.argv[3])
out = {"mavsdk": mavsdk.__version__}
t0 = time.monotonic()
m = Mavsdk(Configuration.create_with_component_type(ComponentType.GROUND_STATION))
out["connection"] = m.add_any_connection(url).name
system = m.first_autopilot(30.0)
if system is None:
    print(json.dumps({**out, "error": "no autopilot within 30 s"}))
    raise SystemExit(1)
mission = MissionRaw(system)
items = mission.import_qgroundcontrol_mission(plan).mission_items
out["items"] = len(items)
out["upload"] = mission.upload_mission(items).name
out["download"] = len(mission.download_mission())
out["arm"] = Action(system).arm().name
out["start"] = mission.start_mission().name
telemetry = Telemetry(system)
out["finished"] = False
deadline = time.monotonic() + budget
while time.monotonic() < deadline:
    if mission.is_mission_finished():
        out["finished"] = True
        break
    time.sleep(0.2)
out["wall_s"] = round(time.monotonic() - t0, 2)
print(json.dumps(out), flush=True)
m.destroy()
'''


def _stop_recorder(recorder: subprocess.Popen) -> tuple[str, str]:
    if recorder.poll() is None:
        recorder.send_signal(signal.SIGINT)  # record ends on Ctrl-C, with exit 0
    return recorder.communicate(timeout=20)


def test_mavsdk_uploads_arms_and_starts_the_mission_over_udp(tmp_path):
    with sim_fsw_stack(tmp_path / "logs", speed=0.0, udp=True) as stack:
        # vamex-gcs on the zenoh side: wait for the vehicle, then record until told to stop
        assert run_gcs("--connect", stack.gcs_url, "--timeout", "90", "mode", timeout=120).returncode == 0, \
            stack.log_tail()
        stack.wait_hil()  # MAVSDK's arm() does not ask again after TEMPORARILY_REJECTED
        tlog = tmp_path / "zenoh-side.tlog"
        recorder = subprocess.Popen(GCS + ["--connect", stack.gcs_url, "--timeout", "10", "record", str(tlog)],
                                    env=ENV, cwd=str(ROOT), stdout=subprocess.PIPE, stderr=subprocess.PIPE,
                                    stdin=subprocess.DEVNULL, text=True)
        try:
            p = subprocess.run([PYTHON, "-c", DRIVER, f"udpin://127.0.0.1:{stack.udp_port}", str(SHORT_HOP), "60"],
                               capture_output=True, text=True, timeout=120, stdin=subprocess.DEVNULL)
            # MAVSDK calls the mission finished when the autopilot does (the LAND command has reached
            # the ground); the vehicle's touchdown follows a moment later
            deadline = time.monotonic() + 20.0
            while "touchdown" not in (stack.logs / "fsw.err").read_text() and time.monotonic() < deadline:
                time.sleep(0.2)
        finally:
            rec_out, rec_err = _stop_recorder(recorder)
        fsw_log = (stack.logs / "fsw.err").read_text()
        lines = [ln for ln in p.stdout.splitlines() if ln.startswith("{")]
        assert lines, f"MAVSDK driver printed nothing (exit {p.returncode}):\n{p.stderr[-3000:]}"
        result = json.loads(lines[-1])
        assert "error" not in result, (result, f"install MAVSDK-Python: pip install 'mavsdk=={MAVSDK_VERSION}'")
        assert p.returncode == 0, p.stderr[-3000:]
        # vamex-gcs on the other link: the mission MAVSDK uploaded is the file's, and it was flown
        r = run_gcs("--connect", stack.gcs_url, "--timeout", "10", "download", tmp_path / "mavsdk.plan")
        assert r.returncode == 0, r.output
    assert result["mavsdk"].startswith("4."), result
    assert result["connection"] == "SUCCESS" and result["items"] == 4
    assert (result["upload"], result["arm"], result["start"]) == ("SUCCESS", "SUCCESS", "SUCCESS"), result
    assert result["download"] == 4 and result["finished"] is True, result
    assert "touchdown" in fsw_log, fsw_log[-2000:]
    assert plan_equal(load_mission(tmp_path / "mavsdk.plan").items, load_mission(SHORT_HOP).items)
    assert recorder.returncode == 0, rec_err
    reached = [m.seq for _, m in read_tlog(tlog) if m.get_type() == "MISSION_ITEM_REACHED"]
    assert reached == [1, 2, 3], reached
