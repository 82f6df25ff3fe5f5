"""One flight of a campaign in the in-process loop (sitl.closed_loop.run) -> one result row.

A flight is (run, flight): run holds what all flights of the campaign share (the files' texts,
rates, t_end_s, navigation, base wind), flight its id, configuration, inputs and seed. Both are
plain JSON, stored with the row, so that the row alone flies it again (campaign.replay). A flight
that raises becomes a row with status "error" and the error's text: it never ends the campaign.
"""
from __future__ import annotations

import hashlib
import math
import os
import socket
import tempfile
import time
import traceback
from pathlib import Path

import numpy as np

from protocol.tomlfile import read_toml
from simulator.params import ParameterError, load_vehicle
from simulator.scenario import Scenario
from sitl.closed_loop import RunConfig, run
from sitl.results import NEVER_EXCEED_GAMMA_DEG, SETTLED_EP_M, SETTLED_GAMMA_SPAN_DEG, claim_figures
from flightsw.control.controller_params import load_controller_params

from . import inputs as I
from .tomlwrite import dumps

# the figures of a row (sitl.results.claim_figures and what follows from them), with their types
FIGURES = {
    "min_gamma_deg": float, "max_abs_ex_m": float, "max_abs_ey_m": float, "max_abs_ez_m": float,
    "end_abs_ep_m": float, "end_gamma_deg": float, "last10s_gamma_span_deg": float,
    "max_rotors_clipped": int, "max_thrust_integrator_N": float, "saturation_limited_steps": int,
    "settled": bool, "lost": bool, "success": bool, "flight_s": float,
}


def success(fig: dict) -> bool:
    """The campaign's success: gamma never below gamma_ne = 20 deg (Sect. 5) and not lost."""
    return bool(math.isfinite(fig["min_gamma_deg"]) and fig["min_gamma_deg"] >= NEVER_EXCEED_GAMMA_DEG
                and not fig["lost"])


def figures(log: dict) -> dict:
    f = claim_figures(log)
    out = {k: f[k] for k in FIGURES if k in f}
    # "settles" as docs/results.md reads it (sitl/results.py SETTLED_*)
    out["settled"] = bool(f["last10s_gamma_span_deg"] < SETTLED_GAMMA_SPAN_DEG and f["end_abs_ep_m"] < SETTLED_EP_M)
    out["success"] = success(f)
    return out


def gamma_record(t: np.ndarray, gamma_rad: np.ndarray, hz: float) -> list[float]:
    """gamma(t) in deg, one value per 1/hz s: the lowest in each interval (an envelope of these is
    conservative: it never hides a dip between two samples)."""
    bins = np.floor(t * hz + 1e-9).astype(np.int64)
    starts = np.flatnonzero(np.r_[True, bins[1:] != bins[:-1]])
    return np.degrees(np.minimum.reduceat(gamma_rad, starts)).astype(np.float32).tolist()


class Files:
    """The run's files written once per process into a private folder (the loaders read paths)."""

    _cache: dict[str, "Files"] = {}

    def __init__(self, files: dict[str, str], mission_name: str):
        key = hashlib.sha256(repr(sorted(files.items())).encode() + mission_name.encode()).hexdigest()[:16]
        self.dir = Path(tempfile.mkdtemp(prefix=f"vamex-campaign-{key}-"))
        self.paths = {}
        for name, text in files.items():
            fname = mission_name if name == "mission" else f"{name}.toml"
            p = self.dir / fname
            p.write_text(text)
            self.paths[name] = p
        self.vehicle_tree = read_toml(self.paths["vehicle"], ParameterError)
        self.controller = load_controller_params(self.paths["controller"])

    @classmethod
    def get(cls, files: dict[str, str], mission_name: str) -> "Files":
        key = hashlib.sha256(repr(sorted(files.items())).encode() + mission_name.encode()).hexdigest()
        if key not in cls._cache:
            cls._cache[key] = cls(files, mission_name)
        return cls._cache[key]


def resolve(run_: dict, flight: dict, files: Files) -> tuple[RunConfig, dict, Path]:
    """The flight's RunConfig, its dispersed vehicle tree and the path of its vehicle file."""
    inputs = dict(flight["inputs"])
    tree, wind, opts, scen = I.apply(inputs, files.vehicle_tree, run_["wind"])
    scenario = None
    if run_.get("scenario") is not None:     # a wind scenario replaces the WindConfig wind
        base = Scenario.from_dict(run_["scenario"])
        if base.turbulence is not None and "turbulence.seed" not in scen:
            scen["turbulence.seed"] = int(flight["seed"])      # the flight's own seed drives its turbulence ...
        scenario = base.with_overrides(scen)
    elif scen:
        raise I.InputError(f"scenario inputs {sorted(scen)}: the campaign flies no scenario")
    if "wind.seed" not in inputs:            # ... (also the WindConfig's Dryden) ...
        wind["seed"] = int(flight["seed"])
    vehicle = files.dir / f"vehicle-{os.getpid()}.toml"
    vehicle.write_text(dumps(tree))
    cfg = RunConfig(mode=flight["mode"], control_rate_hz=run_["control_rate_hz"], t_end_s=run_["t_end_s"],
                    log_rate_hz=run_["log_rate_hz"], mission=files.paths["mission"], vehicle=vehicle,
                    autopilot=files.paths["autopilot"], wind=None if scenario else I.wind_config(wind),
                    scenario=scenario, navigation=run_["navigation"],
                    sensor_seed=int(opts.get("sensor_seed", flight["seed"])))   # ... and its sensors
    return cfg, tree, vehicle


def fly(run_: dict, flight: dict) -> dict:
    """Fly one flight; the row of its results (status "ok" or "error" with the error's text)."""
    t0 = time.perf_counter()
    row = {"id": flight["id"], "status": "ok", "error": "", "gamma_t": []}
    try:
        files = Files.get(run_["files"], run_["mission_name"])
        cfg, _, vehicle = resolve(run_, flight, files)
        try:
            vp = load_vehicle(vehicle)
        except ParameterError as e:          # name the dispersed file as the inputs made it
            raise ParameterError(str(e).replace(str(vehicle), "the dispersed vehicle file")) from None
        log = run(cfg, vp=vp, cp=files.controller)
        row.update(figures(log))
        row["gamma_t"] = gamma_record(log["t"], log["gamma"], run_["gamma_record_hz"])
    except Exception as e:  # noqa: BLE001 - a flight that raises is a result, not a crash
        row["status"] = "error"
        row["error"] = f"{type(e).__name__}: {e}\n" + "".join(traceback.format_exc(limit=-3))[-1500:]
    row["wall_s"] = time.perf_counter() - t0
    row["worker"] = f"{socket.gethostname()}:{os.getpid()}"
    return row


_warm = False


def warm_once() -> float:
    """Load the numba code once per worker process. With a cold cache (no stamp of
    sitl.warm_cache or of an earlier worker in the cache directory, which protocol/jitcache.py
    keys on the checkout and the sources) the first worker of a machine compiles under a file
    lock while the others wait, then load what it wrote; with a warm one all load at once."""
    global _warm
    if _warm:
        return 0.0
    import fcntl
    t0 = time.perf_counter()
    cache = Path(os.environ.get("NUMBA_CACHE_DIR") or tempfile.gettempdir())
    cache.mkdir(parents=True, exist_ok=True)
    stamps = (cache / "warm.ok", cache / "campaign-warm.ok")
    if any(s.exists() for s in stamps):
        run(RunConfig(t_end_s=0.05, control_rate_hz=250.0))
    else:
        with open(cache / "campaign-warm.lock", "w") as lock:
            fcntl.flock(lock, fcntl.LOCK_EX)
            try:
                run(RunConfig(t_end_s=0.05, control_rate_hz=250.0))
                stamps[1].write_text("compiled by a campaign worker\n")
            finally:
                fcntl.flock(lock, fcntl.LOCK_UN)
    _warm = True
    return time.perf_counter() - t0


def fly_batch(run_: dict, flights: list[dict]) -> dict:
    """A Dask task: several flights in a row on one worker (the engine's overhead per flight
    shrinks with the batch). Returns the rows and the worker's own timing."""
    t0 = time.perf_counter()
    warm_s = warm_once()
    c0 = time.process_time()
    rows = [fly(run_, f) for f in flights]
    return {"rows": rows, "warm_s": warm_s, "task_s": time.perf_counter() - t0,
            "cpu_s": time.process_time() - c0,       # the flights' CPU time: wall / CPU shows a shared core
            "worker": f"{socket.gethostname()}:{os.getpid()}"}
