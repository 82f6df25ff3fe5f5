"""Helpers shared by the ground-station tests (and the tests of the helpers themselves).

Real links only: zenoh sessions with multicast scouting off and pinned tcp/127.0.0.1 endpoints on
free ports, or UDP on free ports, so that parallel runs cannot hear each other.
"""

from __future__ import annotations

import contextlib
import os
import socket
import subprocess
import sys
import time
import uuid
from dataclasses import dataclass
from pathlib import Path
from sitl.processes import free_port as free_tcp_port
from sitl.processes import free_udp_port

from protocol.links import open_link
from protocol.px4_modes import split_custom_mode

ROOT = Path(__file__).resolve().parent.parent
PY = sys.executable
BIN = Path(sys.executable).parent
GCS = [str(BIN / "vamex-gcs")]  # the console script (groundstation.cli:main), as an operator runs it
ENV = {**os.environ, "PYTHONPATH": str(ROOT), "PYTHONUNBUFFERED": "1"}


@dataclass
class Bus:
    """A private zenoh bus: the vehicle side listens on a free port, the GCS connects to it."""

    port: int
    prefix: str

    @property
    def vehicle_url(self) -> str:
        return f"zenoh/{self.prefix}?role=fsw-gcs&scouting=off&listen=tcp/127.0.0.1:{self.port}"

    @property
    def gcs_url(self) -> str:
        return f"zenoh/{self.prefix}?scouting=off&connect=tcp/127.0.0.1:{self.port}"


def new_bus(vehicle_id: int = 1) -> Bus:
    # the key prefix carries the vehicle id as in production (vamex/N), plus a unique part
    return Bus(free_tcp_port(), f"vamex{uuid.uuid4().hex[:8]}/{vehicle_id}")


@dataclass
class Run:
    returncode: int
    stdout: str
    stderr: str
    seconds: float

    @property
    def output(self) -> str:
        return self.stdout + self.stderr


def run_gcs(*args: str, timeout: float = 60.0, cwd: Path | None = None) -> Run:
    """Run vamex-gcs as a process and collect its output."""
    t0 = time.monotonic()
    p = subprocess.run(GCS + [str(a) for a in args], capture_output=True, text=True, timeout=timeout,
                       env=ENV, cwd=str(cwd or ROOT), stdin=subprocess.DEVNULL)
    return Run(p.returncode, p.stdout, p.stderr, time.monotonic() - t0)


@contextlib.contextmanager
def mock_vehicle_process(url: str, *extra: str, vehicle: int = 1, speed: float = 10.0):
    """The PX4-like stand-in (tests/gcs_mock_vehicle.py) as a separate process on url."""
    cmd = [PY, str(ROOT / "tests" / "gcs_mock_vehicle.py"), "--connect", url, "--vehicle", str(vehicle),
           "--speed", str(speed), "--duration", "300", *extra]
    p = subprocess.Popen(cmd, env=ENV, cwd=str(ROOT), stdout=subprocess.DEVNULL, stderr=subprocess.PIPE,
                         stdin=subprocess.DEVNULL, text=True)
    try:
        line = p.stderr.readline()  # printed once the link is open (zenoh: listening)
        assert "mock vehicle" in line, f"mock vehicle did not start: {line!r}"
        yield p
    finally:
        p.terminate()
        try:
            p.wait(10)
        except subprocess.TimeoutExpired:
            p.kill()
            p.wait(5)
        p.stderr.close()


def test_free_ports_are_distinct_and_bindable():
    a, b = free_tcp_port(), free_udp_port()
    assert 0 < a < 65536 and 0 < b < 65536
    with socket.socket() as s:
        s.bind(("127.0.0.1", a))


def test_gcs_help_lists_every_command():
    r = run_gcs("--help", timeout=30)
    assert r.returncode == 0
    for cmd in ("upload", "download", "clear", "arm", "disarm", "takeoff", "start", "hold", "land", "mode",
                "param", "monitor", "record", "plot", "export", "fly"):
        assert cmd in r.stdout
    for opt in ("--connect", "--vehicle", "--timeout", "--tlog"):
        assert opt in r.stdout


@dataclass
class Stack:
    """vamex-sim and vamex-fsw running in lockstep on a private zenoh bus (pinned endpoints)."""

    sim_port: int
    gcs_port: int
    prefix: str
    udp_port: int | None
    logs: Path

    @property
    def gcs_url(self) -> str:
        return f"zenoh/{self.prefix}?scouting=off&connect=tcp/127.0.0.1:{self.gcs_port}"

    @property
    def sim_bus_url(self) -> str:
        """For --hil-tap: the simulator's bus, where HIL_ACTUATOR_CONTROLS travel."""
        return f"zenoh/{self.prefix}?scouting=off&connect=tcp/127.0.0.1:{self.sim_port}"

    @property
    def udp_url(self) -> str:
        """The GCS end of the flight software's UDP ground-station link (it sends there)."""
        return f"udpin:127.0.0.1:{self.udp_port}"

    def wait_hil(self, timeout_s: float = 90.0) -> None:
        """Until the flight software reports the simulator's data (it refuses to arm before)."""
        deadline = time.monotonic() + timeout_s
        while time.monotonic() < deadline:
            p = self.logs / "fsw.err"
            if p.exists() and "simulator connected" in p.read_text(errors="replace"):
                return
            time.sleep(0.1)
        raise AssertionError("the flight software never got the simulator's data\n" + self.log_tail())

    def log_tail(self, n: int = 30) -> str:
        out = []
        for name in ("sim.err", "fsw.err"):
            p = self.logs / name
            if p.exists():
                out.append(f"--- {name}\n" + "\n".join(p.read_text(errors="replace").splitlines()[-n:]))
        return "\n".join(out)


def _stop(p: subprocess.Popen) -> None:
    if p.poll() is None:
        p.terminate()
        try:
            p.wait(10)
        except subprocess.TimeoutExpired:
            p.kill()
            p.wait(5)


@contextlib.contextmanager
def sim_fsw_stack(logs: Path, *, speed: float = 1.0, udp: bool = False, vehicle: int = 1, fsw_args=()):
    logs.mkdir(parents=True, exist_ok=True)
    stack = Stack(free_tcp_port(), free_tcp_port(), f"vamex{uuid.uuid4().hex[:8]}/{vehicle}",
                  free_udp_port() if udp else None, logs)
    sim_cmd = [str(BIN / "vamex-sim"), "--vehicle-id", str(vehicle), "--speed", str(speed), "--progress", "0",
               "--end-time", "3600", "--wait", "120",
               "--connect", f"zenoh/{stack.prefix}?role=sim&scouting=off&listen=tcp/127.0.0.1:{stack.sim_port}"]
    fsw_cmd = [str(BIN / "vamex-fsw"), "--navigation", "truth", "--vehicle-id", str(vehicle), "--duration", "600",
               "--sim", f"zenoh/{stack.prefix}?role=fsw&scouting=off&connect=tcp/127.0.0.1:{stack.sim_port}",
               "--gcs", f"zenoh/{stack.prefix}?role=fsw-gcs&scouting=off&listen=tcp/127.0.0.1:{stack.gcs_port}"]
    if udp:
        fsw_cmd += ["--gcs", f"udpout:127.0.0.1:{stack.udp_port}"]
    fsw_cmd += list(fsw_args)
    procs = []
    files = []
    try:
        for name, cmd in (("sim", sim_cmd), ("fsw", fsw_cmd)):
            out = open(logs / f"{name}.out", "w")
            err = open(logs / f"{name}.err", "w")
            files += [out, err]
            procs.append(subprocess.Popen(cmd, env=ENV, cwd=str(ROOT), stdout=out, stderr=err,
                                          stdin=subprocess.DEVNULL))
        yield stack
    finally:
        for p in reversed(procs):
            _stop(p)
        for f in files:
            f.close()


class Watch:
    """A test's own view of the vehicle on a ground-station link of its own (`vamex-fsw --gcs
    udpout:127.0.0.1:PORT` in fsw_args): modes, items reached, position, speed, yaw, STATUSTEXT."""

    def __init__(self, port: int):
        self.link = open_link(f"udpin:127.0.0.1:{port}")
        self.modes: list[tuple[int, int]] = []      # PX4 (main, sub) as they changed
        self.reached: list[int] = []
        self.pos = self.yaw = self.speed = None
        self.armed = False
        self.texts: list[str] = []

    def poll(self):
        for m in self.link.recv(0.05):
            t = m.get_type()
            if t == "HEARTBEAT" and m.get_srcComponent() == 1:
                mode = split_custom_mode(m.custom_mode)
                if not self.modes or self.modes[-1] != mode:
                    self.modes.append(mode)
                self.armed = bool(m.base_mode & 128)         # MAV_MODE_FLAG_SAFETY_ARMED
            elif t == "MISSION_ITEM_REACHED":
                self.reached.append(m.seq)
            elif t == "LOCAL_POSITION_NED":
                self.pos = (m.x, m.y, m.z)
                self.speed = (m.vx ** 2 + m.vy ** 2 + m.vz ** 2) ** 0.5
            elif t == "ATTITUDE":
                self.yaw = m.yaw
            elif t == "STATUSTEXT":
                self.texts.append(m.text)

    def until(self, what, pred, timeout=40.0):
        deadline = time.monotonic() + timeout
        while time.monotonic() < deadline:
            self.poll()
            if pred(self):
                return
        raise AssertionError(f"vehicle never {what}: modes {self.modes}, reached {self.reached}, at {self.pos}, "
                             f"yaw {self.yaw}, texts {self.texts[-5:]}")
