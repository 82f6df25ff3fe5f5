"""Interop: MAVSDK-Python 4.1's offboard plugin flies the real flight software (issue 13, item 2),
as it would fly PX4: arm, a setpoint first (MAVSDK then streams it at 20 Hz), Offboard.start()
(DO_SET_MODE OFFBOARD), a flight to a position with a yaw, then the stream stops (the MAVSDK
process dies, so nothing switches the mode for it) and the vehicle must take the offboard-loss
failsafe (COM_OF_LOSS_T 1 s, COM_OBL_RC_ACT: hold). A second UDP ground-station link watches.
"""

import json
import math
import os
import signal
import subprocess
import sys
import time

from test_gcs_support import Watch, free_udp_port, sim_fsw_stack

PYTHON = os.environ.get("VAMEX_MAVSDK_PYTHON", sys.executable)
TARGET = (3.0, 2.0, -3.0, 90.0)        # north, east, down [m], yaw [deg]

DRIVER = r'''
import json, sys, time
from mavsdk import Configuration, ComponentType, Mavsdk
from mavsdk.plugins.action import Action
from mavsdk.plugins.offboard import Offboard, OffboardError, PositionNedYaw
url, n, e, d, yaw = sys.argv[1], *map(float, sys.argv[2:6])
m = Mavsdk(Configuration.create_with_component_type(ComponentType.GROUND_STATION))
m.add_any_connection(url)
system = m.first_autopilot(30.0)
out = {"arm": Action(system).arm().name}
off = Offboard(system)
try:
    off.start()                                  # no setpoint yet: MAVSDK refuses by itself
    out["start_without_setpoint"] = "SUCCESS"
except OffboardError as err:
    out["start_without_setpoint"] = err._result.name if hasattr(err, "_result") else str(err)
off.set_position_ned(PositionNedYaw(n, e, d, yaw))
time.sleep(0.5)                                  # the stream flows before the switch (PX4's rule)
out["start"] = off.start().name
out["active"] = off.is_active()
print(json.dumps(out), flush=True)
time.sleep(600)                                  # streams until the test kills this process
'''


def test_mavsdk_offboard_flies_to_a_setpoint_with_yaw_and_the_lost_stream_engages_the_failsafe(tmp_path):
    watch_port = free_udp_port()
    with sim_fsw_stack(tmp_path / "logs", speed=2.0, udp=True,
                       fsw_args=["--gcs", f"udpout:127.0.0.1:{watch_port}"]) as stack:
        watch = Watch(watch_port)
        stack.wait_hil()
        drv = subprocess.Popen([PYTHON, "-c", DRIVER, f"udpin://127.0.0.1:{stack.udp_port}", *map(str, TARGET)],
                               stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True, stdin=subprocess.DEVNULL)
        try:
            line = drv.stdout.readline()
            assert line.startswith("{"), (line, drv.stderr.read() if drv.poll() is not None else "")
            result = json.loads(line)

            def there(w):
                return (w.pos is not None and w.yaw is not None
                        and math.dist(w.pos, TARGET[:3]) < 0.3 and abs(math.degrees(w.yaw) - TARGET[3]) < 5.0)
            watch.until("reached the setpoint and its yaw", there, 60)
            watch.until("held the setpoint", lambda w: there(w) and w.modes[-1] == (6, 0), 5)
            at_kill = watch.pos
            drv.send_signal(signal.SIGKILL)              # the stream stops, nothing else is sent
            drv.wait(10)
            t_kill = time.monotonic()
            watch.until("took the failsafe", lambda w: w.modes[-1] == (4, 3), 10)
            t_hold = time.monotonic() - t_kill
            watch.until("stood", lambda w: w.speed is not None and w.speed < 0.05, 20)
        finally:
            if drv.poll() is None:
                drv.kill()
                drv.wait(10)
            log = (stack.logs / "fsw.err").read_text()
    assert result["arm"] == "SUCCESS", result
    assert result["start_without_setpoint"] != "SUCCESS", result
    assert result["start"] == "SUCCESS" and result["active"] is True, result
    assert "Failsafe: offboard setpoints lost" in log and "holding" in log, log[-2000:]
    assert any("offboard setpoints lost" in t for t in watch.texts), watch.texts
    # 1 s of simulated time at speed 2, plus the watch's polling; far less than the 60 s budget
    assert t_hold < 3.0, t_hold
    assert math.dist(watch.pos, at_kill) < 0.3, (watch.pos, at_kill)     # held where it was
