"""The engine: a campaign's flights in batches on Dask distributed, rows into the store.

Default: a LocalCluster of worker processes, one single-threaded worker per core (the flights are
compiled numba code: one flight per core at a time), started here and stopped at the end.
scheduler="tcp://HOST:8786": the same on an existing cluster. Each task flies a batch of flights
(campaign.flight.fly_batch), so that the per-task cost of Dask (scheduling, transfer, the part
file) is shared by several flights. A batch whose worker died (Dask retries it elsewhere, and
after distributed's allowed-failures gives up with KilledWorker) is split into single flights; a
single flight that still kills its worker becomes an error row. Only this client writes parts,
and it drops ids it has stored already, so a task that ran twice cannot double a row.
"""
from __future__ import annotations

import json
import logging
import math
import os
import time
from dataclasses import dataclass

from .flight import fly_batch, warm_once
from .spec import CampaignSpec
from .store import FILE_KEYS, Store

# a batch of flights per task: enough to make the engine's share small, few enough that the
# last tasks do not leave workers idle (a batch is ~2-5 s of flying at 250 Hz)
MAX_BATCH = 10
TASKS_PER_WORKER = 4


@dataclass
class Summary:
    flights: int                # in the campaign
    flown: int                  # in this run
    errors: int                 # error rows among them
    workers: int
    cluster_start_s: float      # cluster started (or joined) and warmed
    wall_s: float               # from the first task submitted to the last row stored
    busy_s: float               # sum of the flights' own wall time on the workers
    warm_s: float               # sum of the workers' warm-up (compile or cache load), at the
                                # cluster's start or in a late worker's first task
    batch_size: int
    cpu_s: float = 0.0          # the CPU time of those flights (less than busy_s: the core was shared)

    @property
    def flights_per_s(self) -> float:
        return self.flown / self.wall_s if self.wall_s > 0 else math.nan

    @property
    def overhead_pct(self) -> float:
        """The engine's share per flight: worker time from the first task to the last row not
        spent flying (scheduling, transfer, waiting for the client, the idle tail; a late
        worker's warm-up) as a percentage of the flights' own time."""
        if self.busy_s <= 0:
            return math.nan
        return 100.0 * (self.workers * self.wall_s - self.busy_s) / self.busy_s


def run_meta(spec: CampaignSpec) -> dict:
    """What every flight of the campaign shares (campaign.flight's run dict)."""
    return {"digest": spec.digest(), "campaign": spec.name, "files": spec.files(),
            "mission_name": spec.mission.name, "control_rate_hz": spec.control_rate_hz,
            "t_end_s": spec.t_end_s, "navigation": spec.navigation, "log_rate_hz": spec.log_rate_hz,
            "gamma_record_hz": spec.gamma_record_hz, "wind": spec.wind, "scenario": spec.scenario_dict}


def make_row(run_: dict, flight: dict, result: dict, input_types: dict) -> dict:
    """The stored row: the flight (id, configuration, inputs, seed), its results, and everything
    that replays it (flight_json, run_json, the files' texts)."""
    row = {k: flight[k] for k in ("id", "index", "mode", "point", "sweep", "sample", "seed")}
    row["campaign"], row["digest"] = run_["campaign"], run_["digest"]
    for n, t in input_types.items():
        v = flight["inputs"].get(n)
        row[n] = None if v is None else t(v)
    row.update(result)
    row["gamma_dt_s"] = 1.0 / run_["gamma_record_hz"]
    row["flight_json"] = json.dumps(flight)
    row["run_json"] = json.dumps({k: v for k, v in run_.items() if k != "files"})
    for k in FILE_KEYS:
        row[f"file_{k}"] = run_["files"].get(k)
    return row


def error_result(flight: dict, why: str) -> dict:
    return {"id": flight["id"], "status": "error", "error": why, "gamma_t": [], "wall_s": 0.0, "worker": ""}


def start_cluster(scheduler: str | None, workers: int | None):
    """(client, cluster or None, number of workers)."""
    from distributed import Client, LocalCluster
    if scheduler:
        client = Client(scheduler, timeout=30)
        n = len(client.scheduler_info()["workers"])
        if n == 0:
            client.wait_for_workers(1, timeout=60)
            n = len(client.scheduler_info()["workers"])
        return client, None, n
    # the workers load the numba cache; fill it first, once, so that they do not all compile
    from sitl import warm_cache
    warm_cache.main([])
    n = workers or os.cpu_count() or 1
    cluster = LocalCluster(n_workers=n, threads_per_worker=1, processes=True, dashboard_address=None,
                           silence_logs=logging.ERROR, scheduler_port=0, host="127.0.0.1")
    return Client(cluster), cluster, n


def batches(flights: list[dict], size: int) -> list[list[dict]]:
    return [flights[i:i + size] for i in range(0, len(flights), size)]


def auto_batch(n_flights: int, n_workers: int) -> int:
    return max(1, min(MAX_BATCH, math.ceil(n_flights / (n_workers * TASKS_PER_WORKER))))


def run_campaign(spec: CampaignSpec, out, scheduler: str | None = None, workers: int | None = None,
                 resume: bool = False, batch_size: int | None = None, progress: bool = True) -> Summary:
    """Fly every flight of spec that out does not hold yet; return the run's figures.
    KeyboardInterrupt (Ctrl-C, SIGTERM by the CLI) propagates at once: every part written is whole."""
    from distributed import as_completed
    from tqdm import tqdm

    flights = spec.flights()
    run_ = run_meta(spec)
    input_types = Store.input_types(flights)
    store = Store(out, run_["digest"], len(flights), input_types)
    done = store.open(resume)
    todo = [f for f in flights if f["id"] not in done]
    by_id = {f["id"]: f for f in flights}
    stored = set(done)
    t0 = time.perf_counter()
    summary = Summary(len(flights), 0, 0, 0, 0.0, 0.0, 0.0, 0.0, 0)
    if not todo:
        store.consolidate()
        return summary
    client, cluster, n_workers = start_cluster(scheduler, workers)
    summary.workers = n_workers
    interrupted = False
    try:
        size = batch_size or spec.batch_size or auto_batch(len(todo), n_workers)
        summary.batch_size = size
        # every worker there now loads (or compiles, one at a time) the numba code before the
        # clock of the flights starts; a worker that joins later does it in its first task
        summary.warm_s = sum(client.run(warm_once).values())
        summary.cluster_start_s = time.perf_counter() - t0
        bar = tqdm(total=len(flights), initial=len(done), unit="flight", desc=spec.name, disable=not progress,
                   smoothing=0.1, dynamic_ncols=True)
        t1 = time.perf_counter()
        batch_of = {}

        def submit(b):
            fut = client.submit(fly_batch, run_, b, pure=False, key=f"flights-{b[0]['id']}-{os.urandom(4).hex()}")
            batch_of[fut.key] = b
            return fut

        ac = as_completed([submit(b) for b in batches(todo, size)])
        for fut in ac:
            b = batch_of.pop(fut.key)
            try:
                res = fut.result()
                results = res["rows"]
                summary.warm_s += res["warm_s"]
                summary.cpu_s += res.get("cpu_s", 0.0)
            except Exception as e:  # noqa: BLE001 - the task's worker died, or the task could not run
                if len(b) > 1:       # split: find the flight that kills its worker, fly the others
                    for f in b:
                        ac.add(submit([f]))
                    continue
                results = [error_result(b[0], f"the task failed: {type(e).__name__}: {e}")]
            rows = []
            for r in results:
                if r["id"] in stored:        # a task that ran twice: its rows are stored already
                    continue
                stored.add(r["id"])
                rows.append(make_row(run_, by_id[r["id"]], r, input_types))
                summary.busy_s += r.get("wall_s", 0.0)
                summary.errors += r["status"] != "ok"
            if rows:
                store.write_part(rows)
                summary.flown += len(rows)
                bar.update(len(rows))
            fut.release()
        summary.wall_s = time.perf_counter() - t1
        bar.close()
        store.consolidate()
        return summary
    except KeyboardInterrupt:
        # no graceful cluster shutdown on an interrupt: the CLI exits at once and the local
        # workers end with this process (distributed's nannies watch their parent); every part
        # written is whole
        interrupted = True
        raise
    finally:
        if not interrupted:
            client.close(timeout=5)
            if cluster is not None:
                cluster.close(timeout=10)
