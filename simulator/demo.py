"""A plant scenario (the main job until the processes exist): the balloon settles on its rope
above the vehicle resting on the ground, then the rotors spin up to full speed and it lifts off."""
import argparse
import math
import time

import numpy as np

from . import plant
from . import state_layout as S
from .params import DEFAULT_VEHICLE, load_vehicle


def main(argv=None) -> int:
    ap = argparse.ArgumentParser(description=__doc__)
    ap.add_argument("--vehicle", default=str(DEFAULT_VEHICLE))
    args = ap.parse_args(argv)
    vp = load_vehicle(args.vehicle)
    p = plant.pack(vp)
    x = plant.initial_state(vp)
    w_max2 = (vp.propulsion.rpm_max * math.pi / 30) ** 2
    print(f"{'t [s]':>6} {'z_R [m]':>8} {'z_Q [m]':>8} {'rope [m]':>8} {'T [N]':>6} {'gamma':>6} {'rpm':>6}")
    t0 = time.perf_counter()
    for k in range(0, 21):
        t = k * 1.0
        u = np.full(6, w_max2) if t >= 15 else np.zeros(6)
        _, _, length, tension, gamma, _ = plant.rope_outputs(x, p)
        rpm = x[S.ROTOR] * 30 / math.pi
        print(f"{t:6.1f} {x[S.R + 2]:8.3f} {x[S.RB + 2]:8.3f} {length:8.3f} {tension:6.3f} "
              f"{math.degrees(gamma):6.1f} {rpm:6.0f}")
        x = plant.rk4_steps(x, u, np.zeros(3), p, 1e-3, 1000)
    print(f"20 s of plant at 1 kHz RK4 in {time.perf_counter() - t0:.2f} s wall (incl. compile/cache load)")
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
