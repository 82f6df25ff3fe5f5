"""Why a rotor stream "broke the telemetry tests once" (issue 13, item 3): which rotor message comes
first in a tlog recorded with --hil-tap.

Run: .venv/bin/python bench/hil_tap_race.py [N]
Starts vamex-sim + vamex-fsw in lockstep (wall-clock speed, tests/test_gcs_support.sim_fsw_stack),
then records N tlogs with `vamex-gcs --hil-tap SIM_BUS record FILE --duration 1.5`, as
tests/test_gcs_e2e.py's test_monitor_and_record_with_the_hil_tap does. Such a tlog holds the 250 Hz
HIL_ACTUATOR_CONTROLS of the tap and, since the vehicle streams them, the 10 Hz
ACTUATOR_OUTPUT_STATUS of the same commands. Prints, per recording, the first of the two in the
file (what the plot took as its only rotor source before it preferred HIL_ACTUATOR_CONTROLS) and
what `vamex-gcs plot` reports now.
"""
import sys
import tempfile
from collections import Counter
from pathlib import Path

ROOT = Path(__file__).resolve().parent.parent
sys.path[:0] = [str(ROOT), str(ROOT / "tests")]

from protocol.tlog import read_tlog  # noqa: E402
from test_gcs_support import run_gcs, sim_fsw_stack  # noqa: E402

ROTOR = ("HIL_ACTUATOR_CONTROLS", "ACTUATOR_OUTPUT_STATUS")


def main(n: int) -> None:
    first = Counter()
    with tempfile.TemporaryDirectory(prefix="hil-tap-race-") as d:
        d = Path(d)
        with sim_fsw_stack(d / "logs", speed=1.0) as stack:
            r = run_gcs("--connect", stack.gcs_url, "--timeout", "90", "mode", timeout=120)
            assert r.returncode == 0, r.output + stack.log_tail()
            stack.wait_hil()
            for k in range(n):
                tlog = d / f"rec{k}.tlog"
                r = run_gcs("--connect", stack.gcs_url, "--timeout", "10", "--hil-tap", stack.sim_bus_url,
                            "record", tlog, "--duration", "1.5")
                assert r.returncode == 0, r.output
                kinds = [m.get_type() for _, m in read_tlog(tlog) if m.get_type() in ROTOR]
                plot = run_gcs("plot", tlog, "-o", d / f"rec{k}.png")
                source = [ln.split(": ", 1)[1] for ln in plot.stdout.splitlines() if "rotor_source" in ln]
                print(f"recording {k}: first {kinds[0] if kinds else None}, {dict(Counter(kinds))}, "
                      f"plot takes {source[0] if source else None}", flush=True)
                first[kinds[0] if kinds else None] += 1
    print(f"first rotor message in {n} recordings: {dict(first)}")


if __name__ == "__main__":
    main(int(sys.argv[1]) if len(sys.argv) > 1 else 8)
