"""Plant speed: RK4 steps per second, compiled loop vs one Python call per step vs plain numpy.

Run: .venv/bin/python bench/plant.py
The plain-numpy figure is the very same derivative and RK4 code run with NUMBA_DISABLE_JIT=1 in a
child process (so both figures come from one run and one source). Medians of repeated trials.
Last line: plant_steps_per_s=<compiled-loop figure>.
"""
import os
import statistics
import subprocess
import sys
import time
from pathlib import Path

ROOT = Path(__file__).resolve().parent.parent
sys.path.insert(0, str(ROOT))

import numpy as np  # noqa: E402

from simulator import plant  # noqa: E402
from simulator import state_layout as S  # noqa: E402
from simulator.params import load_vehicle  # noqa: E402


def flying_state():
    """In the air, rotors near hover, balloon taut above and a little aside, some motion."""
    vp = load_vehicle()
    p = plant.pack(vp)
    x = plant.initial_state(vp)
    x[S.R + 2] = -10.0
    x[S.RB:S.RB + 3] = [1.0, 0.5, -15.3]
    x[S.V:S.V + 3] = [0.5, -0.2, 0.0]
    x[S.W:S.W + 3] = [0.01, -0.02, 0.005]
    x[S.ROTOR:S.ROTOR + 6] = 590.0
    u = np.full(6, 592.0 ** 2)
    return p, x, u, np.array([0.3, 0.1, 0.0])


def measure_compiled_loop(p, x, u, wind, n=180_000, trials=5):
    plant.rk4_steps(x, u, wind, p, 1e-3, 10)
    times = []
    for _ in range(trials):
        t = time.perf_counter()
        plant.rk4_steps(x, u, wind, p, 1e-3, n)
        times.append(time.perf_counter() - t)
    return n / statistics.median(times), statistics.median(times)


def measure_per_call(p, x, u, wind, n=20_000, trials=5):
    work = np.empty((6, S.N_STATE))
    y = x.copy()
    plant.rk4_steps_into(y, u, wind, p, 1e-3, 1, work)
    rates = []
    for _ in range(trials):
        y = x.copy()
        t = time.perf_counter()
        for _ in range(n):
            plant.rk4_steps_into(y, u, wind, p, 1e-3, 1, work)
        rates.append(n / (time.perf_counter() - t))
    return statistics.median(rates)


CHILD = """
import sys, time, statistics
sys.path.insert(0, {root!r}); sys.path.insert(0, {bench!r})
from plant import flying_state
from simulator import plant
p, x, u, w = flying_state()
rates = []
for _ in range(3):
    t = time.perf_counter(); plant.rk4_steps(x, u, w, p, 1e-3, 300); rates.append(300 / (time.perf_counter() - t))
print(statistics.median(rates))
"""


def measure_plain_numpy():
    env = dict(os.environ, NUMBA_DISABLE_JIT="1")
    code = CHILD.format(root=str(ROOT), bench=str(ROOT / "bench"))
    out = subprocess.run([sys.executable, "-c", code], env=env, capture_output=True, text=True, check=True)
    return float(out.stdout.strip().splitlines()[-1])


def measure_warm_start():
    code = ("import time; t=time.perf_counter(); import sys; sys.path.insert(0, %r);"
            "import numpy as np; from simulator import plant; from simulator.params import load_vehicle;"
            "vp=load_vehicle(); p=plant.pack(vp); x=plant.initial_state(vp);"
            "plant.rk4_steps(x, np.zeros(6), np.zeros(3), p, 1e-3, 1); print(time.perf_counter()-t)") % str(ROOT)
    subprocess.run([sys.executable, "-c", code], capture_output=True, check=True)      # fills the cache
    out = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True, check=True)
    return float(out.stdout.strip())


def main():
    p, x, u, wind = flying_state()
    loop_rate, loop_time = measure_compiled_loop(p, x, u, wind)
    call_rate = measure_per_call(p, x, u, wind)
    numpy_rate = measure_plain_numpy()
    warm = measure_warm_start()
    print(f"compiled loop        : {loop_rate:12,.0f} steps/s  (180 s of flight in {loop_time:.3f} s)")
    print(f"one step per call    : {call_rate:12,.0f} steps/s")
    print(f"plain numpy (no JIT) : {numpy_rate:12,.0f} steps/s")
    print(f"ratio compiled loop / plain numpy : {loop_rate / numpy_rate:8.0f}x")
    print(f"ratio per call / plain numpy      : {call_rate / numpy_rate:8.0f}x")
    print(f"warm start (import + cached load + first step): {warm:.2f} s")
    print(f"plant_steps_per_s={loop_rate:.0f}")


if __name__ == "__main__":
    main()
