"""Cost of simulating 1 s of plant time at 1 ms outer steps (issue: >= 100x real time).

    python benchmarks/plant.py [--repeat 5]

Prints, per configuration, the best wall time of ``--repeat`` runs, the ratio of
plant time to wall time, and the RK4 sub-steps per outer step. Inputs change every
outer step (a sine voltage), as they do in a closed loop.
"""
from __future__ import annotations

import argparse
import math
import time

from model.params import NOMINAL
from model.plant import EHAPlant

CASES = {
    "nominal, charge, no leak": (NOMINAL, 0.0),
    "nominal, charge, K_i 2.4e-11": (NOMINAL, 2.4e-11),
    "nominal, ratio, K_i 2.4e-11": (NOMINAL.replace(makeup="ratio"), 2.4e-11),
    "stiffest: m_L 0, C 2.2e-12": (NOMINAL.replace(m_L=0.0, C=2.2e-12), 2.4e-11),
}


def one_second(params, K_i: float, dt: float = 1e-3) -> float:
    plant = EHAPlant(params, K_i=K_i)
    n = int(round(1.0 / dt))
    t0 = time.perf_counter()
    for i in range(n):
        plant.set_inputs(u=2.0 * math.sin(2 * math.pi * 0.5 * i * dt))
        plant.advance(dt)
    return time.perf_counter() - t0


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--repeat", type=int, default=5)
    args = ap.parse_args()
    print(f"{'case':34s} {'wall [s]':>10s} {'x real time':>12s} {'sub-steps/ms':>13s}")
    for name, (p, K_i) in CASES.items():
        best = min(one_second(p, K_i) for _ in range(args.repeat))
        sub = math.ceil(1e-3 / EHAPlant(p, K_i=K_i).substep() - 1e-9)
        print(f"{name:34s} {best:10.4f} {1.0 / best:12.1f} {sub:13d}")


if __name__ == "__main__":
    main()
