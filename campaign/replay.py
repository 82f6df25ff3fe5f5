"""Fly one stored flight again from its row alone: in-process, or as vamex-sim + vamex-fsw processes."""
from __future__ import annotations

import json
import tempfile
from pathlib import Path

import pyarrow.compute as pc

from .flight import FIGURES, Files, fly, resolve
from .inputs import WIND_FIELDS
from .store import FILE_KEYS, StoreError, read_results
from .tomlwrite import dumps

# the inputs that vamex-sim and vamex-fsw take from files and flags (campaign.inputs names)
PROCESS_WIND = {"steady_n_m_s", "steady_e_m_s", "steady_d_m_s", "turbulence", "seed"}


class ReplayError(RuntimeError):
    """A flight that cannot be flown that way (names the input that cannot reach it)."""


def find_row(results: str | Path, flight_id: str) -> dict:
    t = read_results(results)
    hit = t.filter(pc.equal(t.column("id"), flight_id))
    if hit.num_rows == 0:
        raise StoreError(f"{results}: no flight {flight_id!r} (ids look like {t.column('id')[0].as_py()!r})")
    return hit.to_pylist()[0]


def run_and_flight(row: dict) -> tuple[dict, dict]:
    run_ = json.loads(row["run_json"])
    run_["files"] = {k: row[f"file_{k}"] for k in FILE_KEYS if row.get(f"file_{k}") is not None}
    return run_, json.loads(row["flight_json"])


def replay_in_process(row: dict) -> dict:
    run_, flight = run_and_flight(row)
    return fly(run_, flight)


def process_refusals(run_: dict, flight: dict) -> list[str]:
    """The inputs and settings of this flight that vamex-sim / vamex-fsw cannot be given."""
    bad = []
    base = run_["wind"]
    from simulator.wind import WindConfig
    from .inputs import wind_dict
    default = wind_dict(WindConfig())
    for f in ("sigma_m_s", "length_m", "reference_airspeed_m_s"):
        if run_.get("scenario") is None and base[f] != default[f]:
            bad.append(f"wind.{f} (the campaign's base wind; vamex-sim has no flag for it)")
    for name in flight["inputs"]:
        prefix, _, rest = name.partition(".")
        if prefix == "wind" and rest in WIND_FIELDS and rest not in PROCESS_WIND:
            bad.append(f"{name} (vamex-sim takes only --wind N,E,D, --turbulence and --seed)")
    return bad


def replay_processes(row: dict, out_dir: Path | None = None, timeout_s: float = 900.0) -> dict:
    """The flight with vamex-sim and vamex-fsw as separate processes (sitl.launcher.fly_one), the
    dispersed vehicle file given to vamex-sim --vehicle, the wind as --wind/--turbulence/--seed,
    the sensors' seed as --sensor-seed; the figures read from its tlog."""
    from sitl.launcher import fly_one
    run_, flight = run_and_flight(row)
    bad = process_refusals(run_, flight)
    if bad:
        raise ReplayError("cannot fly this flight as processes: " + "; ".join(bad))
    files = Files.get(run_["files"], run_["mission_name"])
    cfg, tree, vehicle = resolve(run_, flight, files)
    out = Path(out_dir or tempfile.mkdtemp(prefix=f"vamex-replay-{flight['id']}-"))
    out.mkdir(parents=True, exist_ok=True)
    veh = out / "vehicle.toml"
    veh.write_text(vehicle.read_text())
    extra_sim = ["--vehicle", str(veh), "--sensor-seed", str(cfg.sensor_seed)]
    if cfg.scenario is not None:             # the dispersed scenario as its own file
        sc_file = out / "scenario.toml"
        sc_file.write_text(dumps(cfg.scenario.to_dict()))
        extra_sim += ["--scenario", str(sc_file)]
        if cfg.scenario.turbulence is not None:     # --seed overrides turbulence.seed: give it the same
            extra_sim += ["--seed", str(cfg.scenario.turbulence.seed)]
    else:
        w = cfg.wind
        extra_sim += ["--wind=" + ",".join(repr(float(c)) for c in w.steady_ned_m_s), "--seed", str(w.seed)]
        if w.turbulence:
            extra_sim.append("--turbulence")
    extra_fsw = ["--navigation", cfg.navigation, "--controller", str(files.paths["controller"]),
                 "--config", str(files.paths["autopilot"])]
    r = fly_one(cfg.mode, files.paths["mission"], out, cfg.control_rate_hz, 0.0, 1, timeout_s,
                extra_fsw=extra_fsw, extra_sim=extra_sim)
    return {"figures": r["figures"], "out": str(out), "wall_s": r["wall_s"]}


def format_figures(fig: dict) -> str:
    keys = [k for k in FIGURES if k in fig] + [k for k in ("status", "error") if fig.get(k)]
    return "\n".join(f"  {k:28s} {fig[k]}" for k in keys)
