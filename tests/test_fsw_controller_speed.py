"""180,000 controller steps inside one compiled loop must stay well under 0.5 s."""
import time

import numpy as np
from numba import njit

from flightsw import controller as C
from flightsw.controller_params import load_controller_params


@njit(cache=True)
def _loop(x, p, meas, n, dt):
    r_c = np.zeros(3)
    u_c = np.empty(6)
    sig = np.empty(C.N_SIGNAL)
    acc = 0.0
    for k in range(n):
        t = k * dt
        r_c[0] = 3.0 * np.sin(0.05 * t)
        r_c[1] = 2.0 * np.cos(0.05 * t)
        r_c[2] = -10.0
        meas[0] = 0.9 * r_c[0]
        meas[1] = 0.9 * r_c[1]
        C.controller_step_into(x, p, meas, r_c, 0.01, dt, u_c, sig)
        acc += u_c[0]
    return acc


def test_180k_steps_in_a_compiled_loop():
    for mode in ("none", "tva", "pca"):
        p = C.pack(load_controller_params().with_options(augmentation=mode))
        meas = C.make_meas(r=(0.0, 0.0, -10.0), r_rq=(0.5, -0.3, -5.3), v_rq=(0.1, 0.05, 0.0))
        _loop(C.init_state(p, meas, thrust=8.6), p, meas.copy(), 10, 0.001)
        best = np.inf
        for _ in range(3):
            x = C.init_state(p, meas, thrust=8.6)
            t0 = time.perf_counter()
            acc = _loop(x, p, meas.copy(), 180_000, 0.001)
            best = min(best, time.perf_counter() - t0)
            assert np.isfinite(acc)
        print(f"{mode}: 180k steps {best:.3f} s = {best / 180_000 * 1e6:.2f} us/step")
        assert best < 0.5
