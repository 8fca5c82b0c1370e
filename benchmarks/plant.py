"""Cost of simulating 1 s of plant time at 1 ms outer steps (target: >= 100x real time
at the nominal plant).

    python benchmarks/plant.py [--repeat 5]

Prints, per configuration, the median CPU time (``time.process_time``) of
``--repeat`` runs, the ratio of plant time to that time, the RK4 sub-steps per outer
step and, for the nominal configurations (one sub-step per outer step), the verdict
against the target. The stiffest corner of Table 1 takes several sub-steps per outer
step and is shown for its cost only. Inputs change every outer step (a sine
voltage), as they do in a closed loop. Exit status 1 when a target is missed.
"""
from __future__ import annotations

import argparse
import math
import statistics
import sys
import time

from model.params import NOMINAL
from model.plant import EHAPlant

#: least plant time per CPU time [s/s] of the nominal configurations
TARGET_X_REAL_TIME = 100.0

#: name -> (parameters, K_i, whether the target applies)
CASES = {
    "nominal, charge, no leak": (NOMINAL, 0.0, True),
    "nominal, charge, K_i 2.4e-11": (NOMINAL, 2.4e-11, True),
    "nominal, ratio, K_i 2.4e-11": (NOMINAL.replace(makeup="ratio"), 2.4e-11, True),
    "stiffest: m_L 0, C 2.2e-12": (NOMINAL.replace(m_L=0.0, C=2.2e-12), 2.4e-11, False),
}


def one_second(params, K_i: float, dt: float = 1e-3) -> float:
    """CPU time [s] of 1 s of plant time at outer steps ``dt``."""
    plant = EHAPlant(params, K_i=K_i)
    n = int(round(1.0 / dt))
    t0 = time.process_time()
    for i in range(n):
        plant.set_inputs(u=2.0 * math.sin(2 * math.pi * 0.5 * i * dt))
        plant.advance(dt)
    return time.process_time() - t0


def main(argv=None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--repeat", type=int, default=5)
    args = ap.parse_args(argv)
    print(f"{'case':34s} {'CPU [s]':>10s} {'x real time':>12s} {'sub-steps/ms':>13s}  verdict")
    missed = []
    for name, (p, K_i, targeted) in CASES.items():
        cpu = statistics.median(one_second(p, K_i) for _ in range(args.repeat))
        ratio = 1.0 / cpu
        sub = math.ceil(1e-3 / EHAPlant(p, K_i=K_i).substep() - 1e-9)
        verdict = "(no target)"
        if targeted:
            verdict = f"target >= {TARGET_X_REAL_TIME:g}x: " + ("met" if ratio >= TARGET_X_REAL_TIME else "NOT met")
            if ratio < TARGET_X_REAL_TIME:
                missed.append(name)
        print(f"{name:34s} {cpu:10.4f} {ratio:12.1f} {sub:13d}  {verdict}")
    if missed:
        print(f"target NOT met: {', '.join(missed)}")
    return 1 if missed else 0


if __name__ == "__main__":
    sys.exit(main())
