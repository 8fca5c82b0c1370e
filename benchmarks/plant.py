"""Cost of simulating 1 s of plant time at 1 ms outer steps (target: >= 100x real time
at the nominal plant on a machine where 1e6 trivial loop iterations take 0.1 s).

    python benchmarks/plant.py [--repeat 5]

Prints, per configuration, the median CPU time (``time.process_time``) of
``--repeat`` runs, the ratio of plant time to that time, that ratio calibrated to the
reference machine, the RK4 sub-steps per outer step and, for the nominal
configurations (one sub-step per outer step), the verdict against the target.

Calibration: the CPU time of 1e6 iterations of an empty ``for`` loop is measured in
the same rounds as the plant (each round times the loop, then every configuration
once, so load changes on a shared machine hit all alike); the calibrated ratio is the
measured ratio times (median loop time / 0.1 s), the ratio the plant would reach on a
machine where that loop takes 0.1 s. The stiffest corner of Table 1 takes several
sub-steps per outer step and is shown for its cost only. Inputs change every outer
step (a sine voltage), as they do in a closed loop. Exit status 1 when a target is
missed.
"""
from __future__ import annotations

import argparse
import math
import statistics
import sys
import time

from model.params import NOMINAL
from model.plant import EHAPlant

#: least plant time per CPU time [s/s] of the nominal configurations, calibrated
TARGET_X_REAL_TIME = 100.0

#: iterations of the calibration loop and their CPU time on the reference machine [s]
CALIBRATION_LOOPS = 1_000_000
REFERENCE_LOOP_TIME = 0.1

#: name -> (parameters, K_i, whether the target applies)
CASES = {
    "nominal, charge, no leak": (NOMINAL, 0.0, True),
    "nominal, charge, K_i 2.4e-11": (NOMINAL, 2.4e-11, True),
    "nominal, ratio, K_i 2.4e-11": (NOMINAL.replace(makeup="ratio"), 2.4e-11, True),
    "stiffest: m_L 0, C 2.2e-12": (NOMINAL.replace(m_L=0.0, C=2.2e-12), 2.4e-11, False),
}


def loop_time() -> float:
    """CPU time [s] of ``CALIBRATION_LOOPS`` iterations of an empty loop."""
    t0 = time.process_time()
    for _ in range(CALIBRATION_LOOPS):
        pass
    return time.process_time() - t0


def one_second(params, K_i: float, dt: float = 1e-3) -> float:
    """CPU time [s] of 1 s of plant time at outer steps ``dt``."""
    plant = EHAPlant(params, K_i=K_i)
    n = int(round(1.0 / dt))
    t0 = time.process_time()
    for i in range(n):
        plant.set_inputs(u=2.0 * math.sin(2 * math.pi * 0.5 * i * dt))
        plant.advance(dt)
    return time.process_time() - t0


def measure(repeat: int) -> tuple[float, dict]:
    """Median loop time and median CPU time per case, over ``repeat`` interleaved rounds."""
    loops, cpu = [], {name: [] for name in CASES}
    for _ in range(repeat):
        loops.append(loop_time())
        for name, (p, K_i, _) in CASES.items():
            cpu[name].append(one_second(p, K_i))
    return statistics.median(loops), {name: statistics.median(t) for name, t in cpu.items()}


def main(argv=None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--repeat", type=int, default=5)
    args = ap.parse_args(argv)
    loop, cpu = measure(args.repeat)
    scale = loop / REFERENCE_LOOP_TIME
    print(f"calibration: {CALIBRATION_LOOPS:g} empty loop iterations take {loop:.4f} s CPU "
          f"(reference {REFERENCE_LOOP_TIME:g} s): ratios x {scale:.3f}")
    print(f"{'case':34s} {'CPU [s]':>10s} {'x real time':>12s} {'calibrated':>11s} {'sub-steps/ms':>13s}  verdict")
    missed = []
    for name, (p, K_i, targeted) in CASES.items():
        ratio = 1.0 / cpu[name]
        calibrated = ratio * scale
        sub = math.ceil(1e-3 / EHAPlant(p, K_i=K_i).substep() - 1e-9)
        verdict = "(no target)"
        if targeted:
            met = calibrated >= TARGET_X_REAL_TIME
            verdict = f"target >= {TARGET_X_REAL_TIME:g}x calibrated: " + ("met" if met else "NOT met")
            if not met:
                missed.append(name)
        print(f"{name:34s} {cpu[name]:10.4f} {ratio:12.1f} {calibrated:11.1f} {sub:13d}  {verdict}")
    if missed:
        print(f"target NOT met: {', '.join(missed)}")
    return 1 if missed else 0


if __name__ == "__main__":
    sys.exit(main())
