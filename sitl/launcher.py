"""vamex-sitl: fly a mission with separate processes, as a user would.

For each configuration: start vamex-sim and vamex-fsw (their lockstep link on UDP over loopback
by default, the fastest local link: issue 12; --sim-link zenoh puts it on the zenoh bus), with
the flight software's ground-station side on a private zenoh bus, fly the mission
with `vamex-gcs fly` (upload over the mission protocol, arm, start, follow to the end), record a
tlog, stop every process cleanly whatever happens, plot the tlog and print the claim figures
read from the tlog alone.
"""
from __future__ import annotations

import argparse
import json
import math
import signal
import sys
import time
from pathlib import Path

from protocol.fast_exit import run_and_exit

from .closed_loop import DIGITAL8
from .processes import Bus, ProcessGroup, console, free_udp_port, wait_for
from .results import CONFIGS, LABEL, PAPER
from .tlog_results import claim_figures_from_tlog

# on SIGINT/SIGTERM the launcher stops its children (SIGTERM, then SIGKILL) within this, so that
# it ends within 2 s itself
CHILD_GRACE_S = 1.5


def _interrupt(_signum, _frame) -> None:
    raise KeyboardInterrupt


def fly_one(mode: str, mission: Path, out: Path, rate: float, speed: float, vehicle_id: int,
            timeout_s: float, extra_fsw: list[str] | None = None, sim_link: str = "udp",
            extra_sim: list[str] | None = None) -> dict:
    """One flight of separate processes; returns the claim figures and the process summaries.
    extra_sim / extra_fsw: more flags for vamex-sim / vamex-fsw (vamex-campaign replay --processes)."""
    run_dir = out / mode
    run_dir.mkdir(parents=True, exist_ok=True)
    bus = Bus.new(vehicle_id)
    if sim_link == "udp":       # the simulator listens, the flight software sends to it first
        port = free_udp_port()
        sim_url, fsw_sim_url = f"udpin:127.0.0.1:{port}", f"udpout:127.0.0.1:{port}"
    else:
        sim_url, fsw_sim_url = bus.sim, bus.fsw_sim
    tlog = run_dir / "flight.tlog"
    result = {"mode": mode, "tlog": str(tlog), "sim_link": sim_link}
    with ProcessGroup(run_dir, CHILD_GRACE_S) as procs:
        procs.start("sim", console("vamex-sim") + [
            "--vehicle-id", str(vehicle_id), "--connect", sim_url, "--rate", str(rate),
            "--speed", str(speed), "--truth-log", str(run_dir / "truth.npz"),
            "--summary-json", str(run_dir / "sim_summary.json"), "--progress", "0", "--wait", "60"]
            + (extra_sim or []))
        procs.start("fsw", console("vamex-fsw") + [
            "--vehicle-id", str(vehicle_id), "--sim", fsw_sim_url, "--gcs", bus.fsw_gcs,
            "--rate", str(rate), "--augmentation", mode, "--quiet"] + (extra_fsw or []))
        # a real autopilot refuses to arm before its sensors run: start the ground station once the
        # simulator has found the flight software and the lockstep is running
        if not wait_for(lambda: "lockstep running" in procs.log("sim") or procs.procs["sim"].poll() is not None,
                        120.0):
            raise RuntimeError(f"{mode}: the simulator did not start its lockstep; logs in {run_dir}")
        t0 = time.perf_counter()
        procs.start("gcs", console("vamex-gcs") + [
            "--connect", bus.gcs, "--vehicle", str(vehicle_id), "--timeout", "30", "--tlog", str(tlog),
            "fly", str(mission), "--no-progress", "--max-time", str(timeout_s)])
        code = procs.wait("gcs", timeout_s + 60.0)
        result["wall_s"] = time.perf_counter() - t0
        result["gcs_exit"] = code
        codes = procs.stop_all()
        result["exit_codes"] = codes
    if code != 0:
        raise RuntimeError(f"{mode}: vamex-gcs fly failed (exit {code}); logs in {run_dir}:\n"
                           + (run_dir / "gcs.log").read_text(errors="replace")[-2000:])
    try:
        result["sim_summary"] = json.loads((run_dir / "sim_summary.json").read_text())
    except (OSError, ValueError):
        result["sim_summary"] = None
    result["figures"] = claim_figures_from_tlog(tlog, vehicle_id)
    return result


def plot(tlog: Path, out_dir: Path) -> None:
    import subprocess
    subprocess.run(console("vamex-gcs") + ["plot", str(tlog), "-o", str(out_dir / "flight.png")], check=False,
                   stdout=subprocess.DEVNULL, stderr=subprocess.DEVNULL, timeout=300)


def table(results: list[dict]) -> str:
    rows = ["| configuration | min gamma [deg] paper / ours | max abs e_x [m] paper / ours | "
            "max abs e_y [m] paper / ours | abs e_p at end [m] | gamma at end [deg] | "
            "gamma span last 10 s [deg] | navigation | position estimate error RMS / max [m] | wall [s] |",
            "|---|---|---|---|---|---|---|---|---|---|"]
    for r in results:
        f, p = r["figures"], PAPER[r["mode"]]
        est = ("-" if f.get("position_estimate_error_rms_m") is None else
               f"{f['position_estimate_error_rms_m']:.3f} / {f['position_estimate_error_max_m']:.3f}")
        rows.append(f"| {LABEL[r['mode']]} | ~{p['min_gamma_deg']:.0f} / {f['min_gamma_deg']:.1f} | "
                    f"~{p['max_ex_m']} / {f['max_abs_ex_m']:.2f} | ~{p['max_ey_m']} / {f['max_abs_ey_m']:.2f} | "
                    f"{f['end_abs_ep_m']:.3f} | {f['end_gamma_deg']:.1f} | "
                    f"{f['last10s_gamma_span_deg']:.2f} | {r.get('navigation', '-')} | {est} | {r['wall_s']:.1f} |")
    return "\n".join(rows)


def main(argv=None) -> int:
    ap = argparse.ArgumentParser(prog="vamex-sitl", description=__doc__,
                                 formatter_class=argparse.RawDescriptionHelpFormatter)
    ap.add_argument("--mission", default=str(DIGITAL8), help="mission file (default the digital-8)")
    ap.add_argument("--augmentation", choices=CONFIGS + ("all",), default="all",
                    help="the configuration to fly, or all three one after the other (default all)")
    ap.add_argument("--rate", type=float, default=250.0,
                    help="lockstep exchange and control rate [Hz], 100..1000, a whole number of 1 ms "
                         "physics steps (default 250)")
    ap.add_argument("--speed", type=float, default=0.0,
                    help="0 = as fast as possible, S = S x real time (default 0)")
    ap.add_argument("--vehicle-id", type=int, default=1, help="MAVLink system id of the vehicle (default 1)")
    ap.add_argument("--out", default="out/sitl",
                    help="directory for tlogs, logs, plots, one folder per configuration, and "
                         "results.json (default out/sitl)")
    ap.add_argument("--timeout", type=float, default=900.0,
                    help="give up a flight after this many wall s (vamex-gcs fly --max-time; default 900)")
    ap.add_argument("--no-plots", action="store_true", help="do not plot the tlogs (flight.png)")
    ap.add_argument("--navigation", choices=("truth", "estimator"), default="estimator",
                    help="what vamex-fsw's controller flies on: its own estimator on the simulator's "
                         "sensors, or the simulator's truth (vamex-fsw --navigation; default estimator)")
    ap.add_argument("--sim-link", choices=("udp", "zenoh"), default="udp",
                    help="the simulator <-> flight-software lockstep link: UDP on loopback, the fastest "
                         "local link, or the zenoh bus (default udp); ground stations stay on zenoh")
    args = ap.parse_args(argv)
    if not (100.0 <= args.rate <= 1000.0 and round(1e6 / args.rate) % 1000 == 0):
        ap.error(f"--rate {args.rate:g}: must be 100..1000 Hz with a period of whole milliseconds")
    if not (math.isfinite(args.speed) and args.speed >= 0.0):
        ap.error(f"--speed must be a finite number >= 0, got {args.speed}")
    if not (math.isfinite(args.timeout) and args.timeout > 0.0):
        ap.error(f"--timeout must be a finite number > 0, got {args.timeout}")
    if not 1 <= args.vehicle_id <= 255:
        ap.error(f"--vehicle-id {args.vehicle_id}: a MAVLink system id is 1..255")
    signal.signal(signal.SIGTERM, _interrupt)  # a process manager's stop cleans up as Ctrl-C does
    signal.signal(signal.SIGINT, _interrupt)
    out = Path(args.out)
    modes = CONFIGS if args.augmentation == "all" else (args.augmentation,)
    results = []
    try:
        for mode in modes:
            print(f"flying {Path(args.mission).name} with {LABEL[mode]} as separate processes ...", flush=True)
            r = fly_one(mode, Path(args.mission), out, args.rate, args.speed, args.vehicle_id, args.timeout,
                        extra_fsw=["--navigation", args.navigation], sim_link=args.sim_link)
            r["navigation"] = args.navigation
            if not args.no_plots:
                plot(Path(r["tlog"]), out / mode)
            results.append(r)
            print(f"  done in {r['wall_s']:.1f} s wall; tlog {r['tlog']}", flush=True)
    except KeyboardInterrupt:
        print("interrupted: all processes stopped", file=sys.stderr)
        return 130
    except (RuntimeError, ValueError) as e:
        print(f"vamex-sitl: {e}", file=sys.stderr)
        return 1
    print()
    print(table(results))
    (out / "results.json").write_text(json.dumps(results, indent=2, default=str) + "\n")
    return 0


def run() -> None:
    """Console-script entry: main(), then an immediate process exit (protocol/fast_exit.py)."""
    run_and_exit(main)


if __name__ == "__main__":
    run()
