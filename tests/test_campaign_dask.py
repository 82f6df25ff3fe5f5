"""vamex-campaign on real Dask: a LocalCluster of processes started by the CLI, and a separately
started `dask scheduler` + `dask worker` on 127.0.0.1 that the CLI joins with --scheduler.
Interruptions: SIGTERM of the CLI (stops within 2 s, its local workers with it), a killed worker,
a SIGKILLed client; each finished with --resume to exactly one row per flight."""
import os
import signal
import subprocess
import sys
import time
from pathlib import Path

import psutil
import pyarrow.parquet as pq
import pytest

from campaign.report import write_report
from campaign.store import read_results
from sitl.processes import free_port

ROOT = Path(__file__).resolve().parent.parent
ENV = dict(os.environ, PYTHONPATH=str(ROOT), PYTHONUNBUFFERED="1")


def campaign_file(tmp_path, name, samples, t_end_s=30.0, extra=""):
    p = tmp_path / f"{name}.toml"
    p.write_text(f"""
[campaign]
name = "{name}"
configurations = ["none", "pca"]
samples = {samples}
seed = 5
t_end_s = {t_end_s}
batch_size = 1

[dispersion]
"vehicle.multicopter.mass_kg" = {{ dist = "normal", sd_rel = 0.02 }}
"wind.speed_m_s" = {{ dist = "uniform", low = 0.0, high = 2.0 }}
"wind.toward_deg" = {{ dist = "uniform", low = 0.0, high = 360.0 }}
{extra}
""")
    return p


class Procs:
    """Every process a test starts, killed with its whole session at the end whatever happened."""

    def __init__(self, log_dir: Path):
        self.log_dir = log_dir
        self.procs = []

    def start(self, name, argv):
        log = open(self.log_dir / f"{name}.log", "wb")
        p = subprocess.Popen(argv, cwd=ROOT, env=ENV, stdout=log, stderr=subprocess.STDOUT,
                             stdin=subprocess.DEVNULL, start_new_session=True)
        p.log_path = self.log_dir / f"{name}.log"
        self.procs.append(p)
        return p

    def cleanup(self):
        for p in self.procs:
            try:
                tree = [p.pid] + [c.pid for c in psutil.Process(p.pid).children(recursive=True)]
            except psutil.NoSuchProcess:
                tree = []
            try:
                os.killpg(p.pid, signal.SIGKILL)
            except ProcessLookupError:
                pass
            for pid in tree:
                try:
                    os.kill(pid, signal.SIGKILL)
                except ProcessLookupError:
                    pass
            p.wait(timeout=10)


@pytest.fixture
def procs(tmp_path):
    ps = Procs(tmp_path)
    yield ps
    ps.cleanup()


def cli(*args):
    return [sys.executable, "-m", "campaign.cli", *map(str, args)]


def run_cli(*args, timeout=120):
    return subprocess.run(cli(*args), cwd=ROOT, env=ENV, capture_output=True, text=True, timeout=timeout)


def wait_parts(out: Path, n: int, timeout=90.0, proc=None):
    parts = out.with_name(out.name + ".parts")
    deadline = time.monotonic() + timeout
    while time.monotonic() < deadline:
        if len(list(parts.glob("part-*.parquet"))) >= n:
            return
        if proc is not None and proc.poll() is not None:
            raise AssertionError(f"the CLI ended early: {proc.log_path.read_text()[-3000:]}")
        time.sleep(0.05)
    raise AssertionError(f"no {n} parts in {parts} after {timeout} s")


def assert_complete(out: Path, n_flights: int):
    t = pq.read_table(out)
    ids = t.column("id").to_pylist()
    assert len(ids) == n_flights and len(set(ids)) == n_flights
    assert not out.with_name(out.name + ".parts").exists()
    return t


def test_local_cluster_sigterm_resume_error_row_and_replay(tmp_path, procs):
    # one flight per sample gets a non-physical rope (stiffness < 0): those flights are error rows
    c = campaign_file(tmp_path, "local", samples=6, extra='"vehicle.rope.stiffness_N_m" = '
                      '{ dist = "choice", values = [0.5, 0.45, -1.0], weights = [2, 1, 1] }')
    out = tmp_path / "local.parquet"
    p = procs.start("run1", cli("run", c, "--out", out, "--workers", "2", "--no-progress"))
    wait_parts(out, 2, proc=p)
    workers = [ch for ch in psutil.Process(p.pid).children(recursive=True)]
    assert len(workers) >= 2                       # the LocalCluster's worker processes
    t0 = time.monotonic()
    p.send_signal(signal.SIGTERM)
    assert p.wait(timeout=5) == 130
    assert time.monotonic() - t0 < 2.0
    assert "--resume" in p.log_path.read_text()
    gone, alive = psutil.wait_procs(workers, timeout=5)
    assert not alive, f"workers left running after the CLI stopped: {alive}"
    partial = read_results(out)                    # the parts are whole Parquet files
    assert 2 <= partial.num_rows < 12
    r = run_cli("run", c, "--out", out, "--workers", "2", "--resume", "--no-progress")
    assert r.returncode == 0, r.stderr
    t = assert_complete(out, 12)
    rows = t.to_pylist()
    errors = [x for x in rows if x["status"] == "error"]
    assert errors and all(x["vehicle.rope.stiffness_N_m"] == -1.0 for x in errors)
    assert all("rope.stiffness_N_m" in x["error"] for x in errors)
    assert all(x["status"] == "ok" for x in rows if x["vehicle.rope.stiffness_N_m"] > 0)
    # the row alone flies the flight again, to the same figures
    ok = next(x for x in rows if x["status"] == "ok" and x["mode"] == "pca")
    r = run_cli("replay", ok["id"], "--results", out)
    assert r.returncode == 0 and "identical to the stored row" in r.stdout, r.stdout + r.stderr
    assert f"min_gamma_deg                {ok['min_gamma_deg']}" in r.stdout
    # the report reads it
    md = write_report(out, tmp_path / "report").read_text()
    assert "## Success per configuration" in md and "Flights that raised" in md
    assert (tmp_path / "report" / "gamma_envelope.png").stat().st_size > 1000


@pytest.fixture
def dask_cluster(procs):
    """A scheduler and two single-threaded workers (one `dask worker` with two nannies) on 127.0.0.1."""
    port = free_port()
    procs.start("scheduler", [sys.executable, "-m", "distributed.cli.dask_scheduler", "--host", "127.0.0.1",
                              "--port", str(port), "--no-dashboard"])
    worker = procs.start("worker", [sys.executable, "-m", "distributed.cli.dask_worker", f"tcp://127.0.0.1:{port}",
                                    "--nworkers", "2", "--nthreads", "1", "--no-dashboard", "--host", "127.0.0.1"])
    from distributed import Client
    deadline = time.monotonic() + 60
    while True:
        try:
            with Client(f"tcp://127.0.0.1:{port}", timeout=5) as cl:
                cl.wait_for_workers(2, timeout=60)
            break
        except OSError:
            if time.monotonic() > deadline:
                raise
            time.sleep(0.3)
    return f"tcp://127.0.0.1:{port}", worker


def worker_processes(worker):
    """The worker processes of the `dask worker` command (its nannies' children)."""
    return [c for c in psutil.Process(worker.pid).children(recursive=True)
            if "spawn_main" in " ".join(c.cmdline())]


def test_existing_cluster_killed_worker_and_killed_client(tmp_path, procs, dask_cluster):
    address, worker = dask_cluster
    # 1. a worker is killed mid-run: its task runs again elsewhere, the campaign ends whole
    c = campaign_file(tmp_path, "remote", samples=8)
    out = tmp_path / "remote.parquet"
    p = procs.start("run1", cli("run", c, "--out", out, "--scheduler", address, "--no-progress"))
    wait_parts(out, 2, proc=p)
    victims = worker_processes(worker)
    assert len(victims) == 2
    victims[0].kill()
    assert p.wait(timeout=120) == 0, p.log_path.read_text()[-3000:]
    assert_complete(out, 16)
    # 2. the client is killed (SIGKILL) mid-run; --resume finishes it
    c2 = campaign_file(tmp_path, "killed", samples=8)
    out2 = tmp_path / "killed.parquet"
    p2 = procs.start("run2", cli("run", c2, "--out", out2, "--scheduler", address, "--no-progress"))
    wait_parts(out2, 3, proc=p2)
    os.killpg(p2.pid, signal.SIGKILL)
    p2.wait(timeout=10)
    n_before = read_results(out2).num_rows
    assert 3 <= n_before < 16
    r = run_cli("run", c2, "--out", out2, "--scheduler", address, "--resume", "--no-progress")
    assert r.returncode == 0, r.stderr
    assert f"{16 - n_before} flights" in r.stdout
    t = assert_complete(out2, 16)
    # the same flights as in one go: the resumed rows equal the first campaign's of the same draws
    first = {x["id"]: x["min_gamma_deg"] for x in pq.read_table(out).to_pylist()}
    assert {x["id"]: x["min_gamma_deg"] for x in t.to_pylist()} == first
