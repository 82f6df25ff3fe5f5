"""Fill numba's on-disk cache once, ahead of use: `python -m sitl.warm_cache`.

A cold cache costs the first vamex-fsw about a minute of compiling before its first heartbeat (it
loads the controller and the navigator before it opens its links), and the first vamex-sim and
in-process flight about as much again. scripts/setup.sh runs this after the install, so that the
main job and the tests start on a warm cache (protocol/jitcache.py keys it on the sources: after
an edit it compiles again, once). The three parts run as parallel processes, one per core; each
loads exactly what its program loads at start-up, through the program's own warm-up function.
"""
from __future__ import annotations

import os
import subprocess
import sys
import time
from pathlib import Path

PARTS = ("fsw", "sim", "loop")


def warm_fsw() -> None:
    """What vamex-fsw compiles before its first heartbeat (controller step, navigator)."""
    from flightsw.autopilot import Autopilot
    from flightsw.autopilot_config import load_autopilot_config
    from flightsw.control.controller_params import load_controller_params
    from flightsw.navigation.navigator import Navigator
    from flightsw.process import _warm_up
    cfg, limits = load_autopilot_config()
    _warm_up(Autopilot(load_controller_params(), cfg, limits, navigator=Navigator()))


def warm_sim() -> None:
    """What vamex-sim compiles before its handshake (plant step, with and without the sensors)."""
    from simulator import plant
    from simulator.lockstep import Lockstep
    from simulator.params import load_vehicle
    from simulator.process import warm_up
    from simulator.sensors.suite import SensorSuite
    vp = load_vehicle()
    p = plant.pack(vp)
    warm_up(Lockstep(vp, log=False, p=p, sensors=SensorSuite(p, 0)))


def warm_loop() -> None:
    """The in-process flights (vamex-results, vamex-sitl's reference): one short one of each kind."""
    from sitl.closed_loop import RunConfig, run, run_sensed
    run(RunConfig(t_end_s=0.05, control_rate_hz=250.0))
    run(RunConfig(t_end_s=0.05, control_rate_hz=250.0, scenario="melas_gusty"))   # profile, turbulence filter
    # through alignment (5 s) and arming: a flight that never arms leaves the armed path cold
    run_sensed(RunConfig(t_end_s=0.5, control_rate_hz=250.0, navigation="estimator"))
    run_sensed(RunConfig(t_end_s=0.5, control_rate_hz=250.0, navigation="truth", sensors=True))


def main(argv: list[str] | None = None) -> int:
    argv = sys.argv[1:] if argv is None else argv
    if argv:
        if len(argv) != 1 or argv[0] not in PARTS:
            print(f"usage: python -m sitl.warm_cache [{'|'.join(PARTS)}]", file=sys.stderr)
            return 2
        {"fsw": warm_fsw, "sim": warm_sim, "loop": warm_loop}[argv[0]]()
        return 0
    t0 = time.perf_counter()
    from protocol import jitcache               # one cache directory for all three parts
    jitcache.configure()
    env = dict(os.environ)
    cache = env.get("NUMBA_CACHE_DIR")            # unset: numba's own default beside the sources
    done = Path(cache) / "warm.ok" if cache else None
    if done is not None and done.exists():                           # this source tree was compiled already
        return 0
    print("warm_cache: compiling the plant, the controller and the navigator (once per source tree, "
          "1-2 min on 2 cores) ...", flush=True)
    # all three at once: each compiles its own entry points (numba compiles each with its callees
    # inlined, so they share little), and the slowest part decides the time
    procs = {part: subprocess.Popen([sys.executable, "-m", "sitl.warm_cache", part], env=env) for part in PARTS}
    failed = [part for part, p in procs.items() if p.wait() != 0]
    if failed:
        print(f"warm_cache: the part(s) {', '.join(failed)} failed", file=sys.stderr)
        return 1
    if done is not None:
        done.write_text(f"{time.perf_counter() - t0:.0f} s\n")
    print(f"warm_cache: numba cache ready in {time.perf_counter() - t0:.0f} s ({cache or 'numba default'})")
    return 0


if __name__ == "__main__":
    sys.exit(main())
