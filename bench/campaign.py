"""Campaign engine speed: vamex-campaign's Dask engine on this machine.

Run: .venv/bin/python bench/campaign.py [--quick] [--doc docs/campaign_figures.md] [--keep R.parquet]

1. The campaign of campaigns/digital8_dispersed.toml: 1,002 dispersed digital-8 flights (180 s
   each, 250 Hz control, 334 draws x baseline, PCA, TVA) on a LocalCluster with one worker per
   core, wall time from nothing (cluster start and warm-up included) to the final Parquet file.
   Target: at most 5 min.
2. The same first flights on one worker and on two: flights per second from the first task to
   the last row (cluster start apart). Target: two give at least 1.8 x one.
3. The engine's overhead per flight in run 1: worker time not spent flying (scheduling, transfer,
   the client's part files, the idle tail) as a percentage of the flights' own time. Target: at
   most 10 %.
Last line: campaign_flights_per_s=<flights per second of run 1, cluster start included>.
--quick: 60 flights in run 1, 30 in each of run 2's, 60 s flights.
"""
import argparse
import dataclasses
import os
import shutil
import sys
import tempfile
import time
from pathlib import Path

sys.path.insert(0, str(Path(__file__).resolve().parent.parent))

from campaign.engine import run_campaign  # noqa: E402
from campaign.spec import load_campaign  # noqa: E402

ROOT = Path(__file__).resolve().parent.parent
CAMPAIGN = ROOT / "campaigns" / "digital8_dispersed.toml"
TARGET_WALL_S = 300.0
TARGET_SCALING = 1.8
TARGET_OVERHEAD_PCT = 10.0


def load_avg() -> str:
    try:
        return " ".join(Path("/proc/loadavg").read_text().split()[:3])
    except OSError:
        return "n/a"


def core_share(s) -> float:
    """The share of a core a worker's flights got: their CPU time over their wall time."""
    return 100.0 * s.cpu_s / s.busy_s if s.busy_s > 0 else float("nan")


def fly(spec, workers, out_dir, tag):
    out = Path(out_dir) / f"{tag}.parquet"
    t0 = time.perf_counter()
    s = run_campaign(spec, out, workers=workers, progress=False)
    return s, time.perf_counter() - t0


def main(argv=None) -> int:
    ap = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    ap.add_argument("--quick", action="store_true", help="a few flights, to check that it runs")
    ap.add_argument("--doc", default=None, help="also write the figures as a markdown page")
    ap.add_argument("--keep", default=None, metavar="RESULTS.parquet",
                    help="keep run 1's results file here (vamex-campaign report / envelope --thrust-margin)")
    args = ap.parse_args(argv)
    spec = load_campaign(CAMPAIGN)
    n_main = 20 if args.quick else spec.samples            # draws; x 3 configurations
    n_scale = 10 if args.quick else 40
    t_end = 60.0 if args.quick else spec.t_end_s
    cores = os.cpu_count() or 1
    print(f"bench/campaign.py: {CAMPAIGN.name}, {n_main * 3} flights of {t_end:g} s on {cores} cores; "
          f"load average at start {load_avg()}", flush=True)
    with tempfile.TemporaryDirectory(prefix="vamex-bench-campaign-") as tmp:
        main_spec = dataclasses.replace(spec, samples=n_main, t_end_s=t_end)
        s, wall = fly(main_spec, cores, tmp, "main")
        if args.keep:
            Path(args.keep).parent.mkdir(parents=True, exist_ok=True)
            shutil.copyfile(Path(tmp) / "main.parquet", args.keep)
        per_flight = s.busy_s / s.flown
        print(f"1. {s.flown} flights ({s.errors} errors) on {s.workers} workers: {wall:.1f} s wall, cluster start "
              f"and warm-up included ({s.cluster_start_s:.1f} s of it; target <= {TARGET_WALL_S:.0f} s); "
              f"{per_flight:.3f} s per flight on a worker ({s.cpu_s / s.flown:.3f} s of CPU); batch {s.batch_size}",
              flush=True)
        scale_spec = dataclasses.replace(spec, samples=n_scale, t_end_s=t_end)
        s1, _ = fly(scale_spec, 1, tmp, "one")
        s2, _ = fly(scale_spec, 2, tmp, "two")
        ratio = s2.flights_per_s / s1.flights_per_s
        print(f"2. {s1.flown} flights: one worker {s1.flights_per_s:.2f} flights/s, two workers "
              f"{s2.flights_per_s:.2f} flights/s: {ratio:.2f} x (target >= {TARGET_SCALING}); a worker's flights got "
              f"{core_share(s1):.0f} % of a core alone, {core_share(s2):.0f} % with two (CPU / wall time: other "
              "work on the machine takes the rest)", flush=True)
        print(f"3. engine overhead per flight in run 1: {s.overhead_pct:.1f} % of the flight's "
              f"{per_flight:.3f} s (target <= {TARGET_OVERHEAD_PCT:.0f} %)", flush=True)
    rate = s.flown / wall
    end_load = load_avg()
    print(f"load average at the end {end_load}")
    if args.doc:
        write_doc(Path(args.doc), s, wall, s1, s2, ratio, per_flight, t_end, cores, end_load)
    print(f"campaign_flights_per_s={rate:.3f}")
    return 0


def write_doc(path, s, wall, s1, s2, ratio, per_flight, t_end, cores, end_load):
    def verdict(ok):
        return "meets" if ok else "misses"
    lines = [
        "# Campaign engine figures", "",
        f"Written by `bench/campaign.py --doc` ({time.strftime('%Y-%m-%d %H:%M UTC', time.gmtime())}, {cores} cores, "
        f"load average at the end {end_load}: other work shared the machine). The campaign: "
        f"`campaigns/{CAMPAIGN.name}`, digital-8 flights of {t_end:g} s at 250 Hz control.", "",
        "| figure | value | target | verdict |", "|---|---|---|---|",
        f"| {s.flown} dispersed flights, cluster start included | {wall:.1f} s | <= {TARGET_WALL_S:.0f} s | "
        f"{verdict(wall <= TARGET_WALL_S)} |",
        f"| of it: cluster start and warm-up | {s.cluster_start_s:.1f} s | | |",
        f"| one worker / two workers | {s1.flights_per_s:.2f} / {s2.flights_per_s:.2f} flights/s: {ratio:.2f} x | "
        f">= {TARGET_SCALING} x | {verdict(ratio >= TARGET_SCALING)} |",
        f"| of a core, a worker's flights got (CPU / wall) | {core_share(s1):.0f} % alone, {core_share(s2):.0f} % "
        f"with two; {core_share(s):.0f} % in the 1,002 flights | | |",
        f"| engine overhead per flight | {s.overhead_pct:.1f} % of {per_flight:.3f} s | <= {TARGET_OVERHEAD_PCT:.0f} % | "
        f"{verdict(s.overhead_pct <= TARGET_OVERHEAD_PCT)} |",
        f"| campaign_flights_per_s | {s.flown / wall:.3f} | | |", "",
    ]
    path.write_text("\n".join(lines))


if __name__ == "__main__":
    sys.exit(main())
