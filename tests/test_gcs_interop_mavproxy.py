"""Interop: the real MAVProxy (1.8.75 from PyPI, headless, driven on its stdin as a user types)
against the real vamex-fsw and vamex-sim over UDP (issue 13, item 1).

MAVProxy loads a QGC WPL 110 file whose line 0 is the usual home row (`wp load`), lists and saves
it back (`wp list`, `wp save`: the saved file must be the loaded one byte for byte), arms (`arm
throttle`), disarms (`disarm`) and arms again, starts the mission, holds, skips an item (`wp set
3`), goes on and returns to launch, where it lands and disarms itself. A second UDP
ground-station link of vamex-fsw lets the test watch the vehicle (HEARTBEAT modes,
MISSION_ITEM_REACHED, LOCAL_POSITION_NED).

Modes: MAVProxy 1.8.75's `mode NAME` fails inside MAVProxy against any PX4 autopilot (it hands
pymavlink's px4_map tuple to set_mode: "ERROR in command ['MISSION']: required argument is not a
float", nothing is sent). The test sends what `mode NAME` is meant to send, pymavlink's px4_map
entry as DO_SET_MODE, with MAVProxy's own `long` command (docs/groundstation.md, "MAVProxy").
"""

import queue
import subprocess
import threading
import time

from pymavlink import mavutil

from test_gcs_support import BIN, ROOT, Watch, free_udp_port, sim_fsw_stack

WPL = ROOT / "missions" / "hop_home_row.waypoints"
MAVPROXY = BIN / "mavproxy.py"


def mode_long(name: str) -> str:
    """The MAVProxy `long` line that sends what `mode NAME` should: DO_SET_MODE with px4_map[NAME]."""
    base, main, sub = mavutil.px4_map[name]
    return f"long DO_SET_MODE {base} {main} {sub}"


class MavProxy:
    def __init__(self, port: int, state_dir):
        assert MAVPROXY.exists(), f"{MAVPROXY} missing: bash scripts/setup.sh installs MAVProxy (extra 'mavproxy')"
        self.p = subprocess.Popen([str(MAVPROXY), f"--master=udpin:127.0.0.1:{port}", "--target-system=1",
                                   "--default-modules=link,wp,mode,arm,cmdlong", f"--state-basedir={state_dir}",
                                   "--nowait"], stdin=subprocess.PIPE, stdout=subprocess.PIPE,
                                  stderr=subprocess.STDOUT, text=True, bufsize=1, cwd=str(state_dir))
        self.lines: queue.Queue = queue.Queue()
        self.out: list[str] = []
        threading.Thread(target=self._read, daemon=True).start()

    def _read(self):
        for line in self.p.stdout:
            self.lines.put(line.rstrip())

    def cmd(self, line: str):
        self.out.append(f">> {line}")
        self.p.stdin.write(line + "\n")
        self.p.stdin.flush()

    def expect(self, text: str, timeout: float = 20.0) -> str:
        deadline = time.monotonic() + timeout
        while time.monotonic() < deadline:
            try:
                line = self.lines.get(timeout=0.1)
            except queue.Empty:
                continue
            self.out.append(line)
            if text in line:
                return line
        raise AssertionError(f"MAVProxy never printed {text!r}:\n" + "\n".join(self.out[-40:]))

    def close(self) -> bool:
        """Stop MAVProxy; True if it shut down cleanly (unloaded its modules)."""
        if self.p.poll() is None:
            try:
                self.p.stdin.close()           # EOF ends MAVProxy's input loop; it then unloads
                self.p.wait(10)                # its modules and exits with 1 (sys.exit(1), always)
            except (subprocess.TimeoutExpired, BrokenPipeError):
                self.p.terminate()
                self.p.wait(5)
        while not self.lines.empty():
            self.out.append(self.lines.get())
        return any("Unloading module wp" in line for line in self.out)


def test_mavproxy_loads_lists_saves_and_flies_a_wpl_file_with_a_home_row(tmp_path):
    watch_port = free_udp_port()
    with sim_fsw_stack(tmp_path / "logs", speed=4.0, udp=True,
                       fsw_args=["--gcs", f"udpout:127.0.0.1:{watch_port}"]) as stack:
        watch = Watch(watch_port)
        mp = MavProxy(stack.udp_port, tmp_path)
        try:
            mp.expect("Detected vehicle", 60)
            stack.wait_hil()
            mp.cmd(f"wp load {WPL}")
            mp.expect("Sent all 5 waypoints")
            mp.expect("MISSION_ACK: TYPE_MISSION: ACCEPTED")
            mp.cmd("wp list")
            mp.expect("Requesting 5 waypoints")
            saved = tmp_path / "saved.waypoints"
            mp.cmd(f"wp save {saved}")
            mp.expect(f"Saved 5 waypoints to {saved}")
            mp.cmd("arm throttle")
            mp.expect("COMPONENT_ARM_DISARM: ACCEPTED")
            watch.until("armed", lambda w: w.armed, 10)
            mp.cmd("disarm")                   # on the ground: before the auto-disarm (10 s)
            mp.expect("COMPONENT_ARM_DISARM: ACCEPTED")
            watch.until("disarmed", lambda w: not w.armed, 10)
            mp.cmd("arm throttle")
            mp.expect("COMPONENT_ARM_DISARM: ACCEPTED")
            mp.cmd(mode_long("MISSION"))
            watch.until("reached the take-off altitude", lambda w: 1 in w.reached)
            mp.cmd(mode_long("LOITER"))
            watch.until("held", lambda w: w.modes[-1] == (4, 3), 10)
            mp.cmd("wp set 3")                 # skip row 2: from the hold straight to row 3
            mp.expect("DO_SET_MISSION_CURRENT: ACCEPTED")
            mp.cmd(mode_long("MISSION"))
            watch.until("reached row 3", lambda w: 3 in w.reached)
            mp.cmd(mode_long("RTL"))
            watch.until("returned, landed and disarmed", lambda w: w.modes[-1] == (4, 1) and not w.armed
                        and w.pos is not None and abs(w.pos[2]) < 0.5, 60)
        finally:
            clean = mp.close()
            log = (stack.logs / "fsw.err").read_text()
    assert saved.read_text() == WPL.read_text(), (saved.read_text(), WPL.read_text())
    assert watch.reached == [1, 3], watch.reached       # the file's numbering, row 2 skipped
    flown = [m for m in watch.modes if m != (4, 1)]                       # AUTO.READY between
    assert flown[:4] == [(4, 4), (4, 3), (4, 4), (4, 5)], watch.modes    # MISSION LOITER MISSION RTL
    assert flown[4:] in ([], [(4, 6)]), watch.modes     # LANDED lasts 2 s of sim time: 0.5 s here, 1 Hz heartbeat
    assert abs(watch.pos[0]) < 0.2 and abs(watch.pos[1]) < 0.2, watch.pos      # landed at home
    assert clean, "\n".join(mp.out[-40:])
    assert "home row" in log, log
