"""Start the simulator, flight-software and ground-station processes and always stop them again.

One zenoh bus per vehicle, pinned to loopback endpoints (no multicast scouting), so that parallel
runs and several vehicles cannot hear each other unless they are meant to.
"""
from __future__ import annotations

import os
import random
import signal
import socket
import subprocess
import sys
import time
from dataclasses import dataclass
from pathlib import Path

# our programs end within 2 s of SIGTERM in any phase (docs/reliability.md, "Shutdown"): a child
# still running after that is hung and gets SIGKILL
STOP_GRACE_S = 2.0


# ports handed out for listeners lie below Linux's ephemeral range (32768-60999 by default): the
# kernel never gives those to an outgoing connection, so a port found free stays free until the
# listener binds it (a port from bind(0) was taken by a zenoh client's connect in between: CI)
LISTEN_PORTS = range(20000, 32768)
_pick = random.SystemRandom()


def free_port(kind: int = socket.SOCK_STREAM) -> int:
    """A free loopback port below the ephemeral range: TCP by default, UDP with kind=socket.SOCK_DGRAM."""
    for _ in range(200):
        port = _pick.choice(LISTEN_PORTS)
        with socket.socket(socket.AF_INET, kind) as s:
            try:
                s.bind(("127.0.0.1", port))
            except OSError:
                continue
            return port
    with socket.socket(socket.AF_INET, kind) as s:    # all tried were busy: any the kernel gives
        s.bind(("127.0.0.1", 0))
        return s.getsockname()[1]


def free_udp_port() -> int:
    return free_port(socket.SOCK_DGRAM)


@dataclass(frozen=True)
class Bus:
    """The zenoh URLs of one vehicle: the simulator listens, the flight software connects to it
    and listens for ground stations, which connect to the flight software. lowlatency (the
    default) puts the lockstep connection (simulator <-> flight software) on zenoh's low-latency
    transport, the fastest zenoh lockstep we measured (docs/processes.md, "Zenoh's fastest
    configuration"; docs/lockstep_figures.md beside the standard transport). The
    ground-station connection keeps the standard transport."""

    vehicle_id: int
    sim_port: int
    gcs_port: int
    lowlatency: bool = True

    @classmethod
    def new(cls, vehicle_id: int = 1, lowlatency: bool = True) -> "Bus":
        return cls(vehicle_id, free_port(), free_port(), lowlatency)

    def _lockstep_url(self, role: str, endpoint: str) -> str:
        url = self._url(role, endpoint)
        return url + "&lowlatency=on" if self.lowlatency else url

    def _url(self, role: str, *endpoints: str) -> str:
        return f"zenoh/vamex/{self.vehicle_id}?role={role}&scouting=off&" + "&".join(endpoints)

    @property
    def sim(self) -> str:
        return self._lockstep_url("sim", f"listen=tcp/127.0.0.1:{self.sim_port}")

    @property
    def fsw_sim(self) -> str:
        return self._lockstep_url("fsw", f"connect=tcp/127.0.0.1:{self.sim_port}")

    @property
    def fsw_gcs(self) -> str:
        return self._url("fsw-gcs", f"listen=tcp/127.0.0.1:{self.gcs_port}")

    @property
    def gcs(self) -> str:
        return self._url("gcs", f"connect=tcp/127.0.0.1:{self.gcs_port}")


def console(name: str) -> list[str]:
    """Command line of one of the project's console scripts, run by this interpreter."""
    modules = {"vamex-sim": "simulator.process", "vamex-fsw": "flightsw.process",
               "vamex-gcs": "groundstation.cli"}
    return [sys.executable, "-m", modules[name]]


class ProcessGroup:
    """Child processes that are stopped (SIGTERM, then SIGKILL) whatever happens.

    Use as a context manager; each child gets its own session, so a Ctrl-C of the launcher does
    not reach the children twice, and its output goes to a log file in `log_dir`.
    """

    def __init__(self, log_dir: Path, grace_s: float = STOP_GRACE_S):
        self.log_dir = Path(log_dir)
        self.grace_s = float(grace_s)
        self.log_dir.mkdir(parents=True, exist_ok=True)
        self.procs: dict[str, subprocess.Popen] = {}
        self._files = []

    def start(self, name: str, argv: list[str]) -> subprocess.Popen:
        out = open(self.log_dir / f"{name}.log", "wb")
        self._files.append(out)
        env = dict(os.environ, PYTHONUNBUFFERED="1")
        p = subprocess.Popen(argv, stdout=out, stderr=subprocess.STDOUT, stdin=subprocess.DEVNULL,
                             start_new_session=True, env=env)
        self.procs[name] = p
        return p

    def log(self, name: str) -> str:
        try:
            return (self.log_dir / f"{name}.log").read_text(errors="replace")
        except OSError:
            return ""

    def wait(self, name: str, timeout_s: float) -> int | None:
        try:
            return self.procs[name].wait(timeout=timeout_s)
        except subprocess.TimeoutExpired:
            return None

    def stop(self, name: str, grace_s: float | None = None) -> int | None:
        """SIGTERM one child; SIGKILL it if it is still running after grace_s; its exit code."""
        return self._stop_together([name], self.grace_s if grace_s is None else grace_s)[name]

    def stop_all(self, grace_s: float | None = None) -> dict[str, int | None]:
        """SIGTERM every child at once, SIGKILL those still running after grace_s (one deadline
        for all, so that the whole group is down within grace_s plus the kill)."""
        codes = self._stop_together(list(reversed(list(self.procs))), self.grace_s if grace_s is None else grace_s)
        for f in self._files:
            f.close()
        self._files.clear()
        return codes

    def _stop_together(self, names: list[str], grace_s: float) -> dict[str, int | None]:
        running = [self.procs[n] for n in names if n in self.procs and self.procs[n].poll() is None]
        for p in running:
            _killpg(p, signal.SIGTERM)
        deadline = time.monotonic() + grace_s
        for p in running:
            try:
                p.wait(timeout=max(0.0, deadline - time.monotonic()))
            except subprocess.TimeoutExpired:
                _killpg(p, signal.SIGKILL)
                p.wait(timeout=5.0)
        return {n: (self.procs[n].returncode if n in self.procs else None) for n in names}

    def __enter__(self) -> "ProcessGroup":
        return self

    def __exit__(self, *exc) -> None:
        self.stop_all()


def _killpg(p: subprocess.Popen, sig: int) -> None:
    try:
        os.killpg(p.pid, sig)
    except ProcessLookupError:
        pass


def wait_for(predicate, timeout_s: float, interval_s: float = 0.05) -> bool:
    deadline = time.monotonic() + timeout_s
    while time.monotonic() < deadline:
        if predicate():
            return True
        time.sleep(interval_s)
    return predicate()
