"""vamex-campaign: dispersion campaigns of in-process flights on Dask distributed.

  vamex-campaign run CAMPAIGN.toml [--out RESULTS.parquet] [--scheduler tcp://HOST:8786] [--workers N] [--resume]
  vamex-campaign report RESULTS.parquet --out DIR
  vamex-campaign envelope RESULTS.parquet --out FILE.md
  vamex-campaign replay ID --results RESULTS.parquet [--processes]

run: a LocalCluster with one worker per core by default (nothing to start), or an existing
cluster with --scheduler. One row per flight in RESULTS.parquet; an interrupted run (Ctrl-C,
SIGTERM, a killed worker or client) finishes with --resume, with exactly one row per flight.
The file format: docs/campaigns.md.
"""
from __future__ import annotations

import argparse
import signal
import sys
from pathlib import Path

from protocol.fast_exit import run_and_exit


def _interrupt(_signum, _frame) -> None:
    raise KeyboardInterrupt


def cmd_run(args) -> int:
    from .engine import run_campaign
    from .spec import load_campaign
    spec = load_campaign(args.campaign)
    out = Path(args.out or Path(args.campaign).with_suffix(".parquet").name)
    if args.workers is not None and args.scheduler:
        print("vamex-campaign: --workers is for the local cluster; an existing one has its own", file=sys.stderr)
        return 2
    try:
        s = run_campaign(spec, out, scheduler=args.scheduler, workers=args.workers, resume=args.resume,
                         batch_size=args.batch_size, progress=not args.no_progress)
    except KeyboardInterrupt:
        print(f"vamex-campaign: interrupted; every finished batch is stored in {out}.parts/: "
              f"finish with vamex-campaign run {args.campaign} --out {out} --resume", file=sys.stderr)
        return 130
    if s.flown:
        print(f"{s.flown} flights ({s.errors} errors) on {s.workers} workers in {s.wall_s:.1f} s "
              f"(+ {s.cluster_start_s:.1f} s cluster start): {s.flights_per_s:.2f} flights/s, "
              f"engine overhead {s.overhead_pct:.1f} % of the flights' time; batch {s.batch_size}")
    else:
        print(f"nothing to fly: all {s.flights} flights are in {out}")
    print(f"results: {out} ({s.flights} rows)")
    return 0


def cmd_report(args) -> int:
    from .report import write_report
    md = write_report(args.results, Path(args.out))
    print(f"report: {md}")
    return 0


def cmd_envelope(args) -> int:
    from .envelope import write_envelope
    md = write_envelope(args.results, Path(args.out), args.campaign, args.thrust_margin)
    print(f"envelope: {md}")
    return 0


def cmd_replay(args) -> int:
    from .flight import FIGURES
    from .replay import find_row, format_figures, replay_in_process, replay_processes
    row = find_row(args.results, args.id)
    print(f"flight {args.id} as stored:")
    print(format_figures(row))
    if args.processes:
        r = replay_processes(row, Path(args.out) if args.out else None)
        print(f"flown again as vamex-sim + vamex-fsw processes ({r['wall_s']:.1f} s; logs in {r['out']}):")
        print(format_figures(r["figures"]))
        return 0
    again = replay_in_process(row)
    print("flown again in-process:")
    print(format_figures(again))
    differ = [k for k in FIGURES if k in again and again[k] != row[k]]
    if again["status"] != row["status"] or differ:
        print("differs from the stored row in: " + (", ".join(
            f"{k} (by {abs(again[k] - row[k]):.3g})" if isinstance(row[k], float) else k for k in differ) or "status"))
        return 1
    print("identical to the stored row")
    return 0


def main(argv=None) -> int:
    ap = argparse.ArgumentParser(prog="vamex-campaign", description=__doc__,
                                 formatter_class=argparse.RawDescriptionHelpFormatter)
    sub = ap.add_subparsers(dest="cmd", required=True)
    r = sub.add_parser("run", help="fly a campaign")
    r.add_argument("campaign", help="campaign file (TOML)")
    r.add_argument("--out", help="results file (default: the campaign file's name, .parquet, here)")
    r.add_argument("--scheduler", metavar="tcp://HOST:8786", help="join this Dask cluster instead of a local one")
    r.add_argument("--workers", type=int, default=None, help="workers of the local cluster (default: one per core)")
    r.add_argument("--resume", action="store_true", help="fly only the flights not yet stored")
    r.add_argument("--batch-size", type=int, default=None, help="flights per task (default: automatic, at most 10)")
    r.add_argument("--no-progress", action="store_true", help="no progress bar")
    p = sub.add_parser("report", help="markdown and PNGs of a results file")
    p.add_argument("results")
    p.add_argument("--out", required=True, help="directory for report.md and the figures")
    e = sub.add_parser("envelope", help="the wind envelope of each configuration (a sweep campaign's results)")
    e.add_argument("results")
    e.add_argument("--out", required=True, help="markdown file")
    e.add_argument("--campaign", default=None, help="the campaign file, named in the page")
    e.add_argument("--thrust-margin", default=None, metavar="RESULTS.parquet",
                   help="also the thrust-margin section, from a campaign that disperses mass and thrust")
    q = sub.add_parser("replay", help="fly one stored flight again and print its figures")
    q.add_argument("id")
    q.add_argument("--results", required=True)
    q.add_argument("--processes", action="store_true", help="as vamex-sim and vamex-fsw processes")
    q.add_argument("--out", default=None, help="with --processes: directory for the tlog and logs")
    args = ap.parse_args(argv)
    if getattr(args, "workers", None) is not None and args.workers < 1:
        ap.error("--workers must be >= 1")
    if getattr(args, "batch_size", None) is not None and args.batch_size < 1:
        ap.error("--batch-size must be >= 1")
    signal.signal(signal.SIGTERM, _interrupt)
    signal.signal(signal.SIGINT, _interrupt)
    from .replay import ReplayError
    from .spec import CampaignError
    from .store import StoreError
    try:
        return {"run": cmd_run, "report": cmd_report, "envelope": cmd_envelope, "replay": cmd_replay}[args.cmd](args)
    except (CampaignError, StoreError, ReplayError) as e:
        print(f"vamex-campaign: {e}", file=sys.stderr)
        return 2
    except KeyboardInterrupt:
        print("vamex-campaign: interrupted", file=sys.stderr)
        return 130


def run() -> None:
    run_and_exit(main)


if __name__ == "__main__":
    run()
