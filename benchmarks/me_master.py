"""The co-simulation master's step time on the Fig 10 loop with the plant as a
co-simulation unit and as a Model Exchange unit (FMI 2.0 and 3.0).

    python benchmarks/me_master.py [--stop-time 10] [--repeat 3]

Native FMUs (QFT_FTC + EHA, 1 ms communication step), ``cosim.simulate`` of
``scenarios/fig10_ftc_leak.toml`` with output every 0.1 s; variants alternated within
every repeat, medians of the CPU time of the stepping loop (``Result.loop_time`` is wall
time; the CPU time of the whole ``simulate`` call is measured around it) per
communication step:

- ``CS (plant RK4)``: the plant's own co-simulation interface (RK4 sub-steps inside
  the FMU, the stepping loop in the compiled kernel);
- ``ME rk4``, ``ME cvode``: the plant's Model Exchange interface integrated by the
  master (``[fmu.plant] solver``; the kernel hands every step of the unit to the
  Python integrator of ``cosim.me``), FMI 2.0;
- ``ME rk4, FMI 3.0``: the same with the FMI 3.0 FMUs.

No target: the figures say what a Model Exchange unit costs against the FMU's own
integration.
"""
from __future__ import annotations

import argparse
import statistics
import time
from pathlib import Path

import cosim

SCENARIO = Path(__file__).resolve().parents[1] / "scenarios" / "fig10_ftc_leak.toml"
VARIANTS = {
    "CS (plant RK4)": {},
    "ME rk4": {"fmu.plant.solver": {"method": "rk4", "step": 1e-4}},
    "ME cvode": {"fmu.plant.solver": {"method": "cvode", "rtol": 1e-9, "atol": 1e-12}},
    "ME rk4, FMI 3.0": {"fmu.plant.solver": {"method": "rk4", "step": 1e-4}, "fmu.plant.fmi_version": 3,
                        "fmu.ctrl.fmi_version": 3},
}


def _once(stop: float, overrides: dict) -> float:
    t = time.process_time()
    run = cosim.simulate(SCENARIO, backend="native", stop_time=stop, output_interval=0.1,
                         set={"output.plot": False, **overrides})
    cpu = time.process_time() - t
    if run.status != "ok":
        raise SystemExit(f"{overrides}: {run.status}: {run.error}")
    return cpu / round(stop / 1e-3) * 1e6


def main() -> int:
    """Print the table; the exit status (0).

    Returns
    -------
    int
        0.
    """
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--stop-time", type=float, default=10.0)
    ap.add_argument("--repeat", type=int, default=3)
    args = ap.parse_args()
    for overrides in VARIANTS.values():  # builds and warms every FMU once
        _once(0.01, overrides)
    times: dict[str, list[float]] = {k: [] for k in VARIANTS}
    for _ in range(args.repeat):
        for name, overrides in VARIANTS.items():
            times[name].append(_once(args.stop_time, overrides))
    base = statistics.median(times["CS (plant RK4)"])
    print(f"Fig 10 loop, native FMUs, {args.stop_time:g} s at 1 ms, CPU time of simulate() per step "
          f"(median of {args.repeat})")
    print(f"{'variant':<18} {'us/step':>10} {'x CS':>8}")
    for name, ts in times.items():
        med = statistics.median(ts)
        print(f"{name:<18} {med:>10.2f} {med / base:>8.1f}")
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
