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
- ``ME rk4 C``: the plant's Model Exchange interface integrated by the master
  (``[fmu.plant] solver``) with the kernel's C sub-stepper (``cosim.me.ModelExchange.
  C_STEPPER``, the default: steps without events never leave C), FMI 2.0;
- ``ME rk4 Python``: the same, every step handed to the Python integrator of
  ``cosim.me`` by a ctypes callback (``C_STEPPER = False``);
- ``ME cvode``: CVode (always through the Python callback);
- ``ME rk4 C, FMI 3.0``, ``ME rk4 Python, FMI 3.0``: the same with the FMI 3.0 FMUs.

Target: the C sub-stepper at least 10x faster than the Python callback (FMI 2.0 and
3.0), the reason it is the default; the exit status is 1 when it is missed.
"""
from __future__ import annotations

import argparse
import statistics
import time
from pathlib import Path

import cosim
from cosim.me import ModelExchange

SCENARIO = Path(__file__).resolve().parents[1] / "scenarios" / "fig10_ftc_leak.toml"
RK4 = {"fmu.plant.solver": {"method": "rk4", "step": 1e-4}}
FMI3 = {"fmu.plant.fmi_version": 3, "fmu.ctrl.fmi_version": 3}
#: name -> (scenario overrides, ModelExchange.C_STEPPER)
VARIANTS = {
    "CS (plant RK4)": ({}, True),
    "ME rk4 C": (RK4, True),
    "ME rk4 Python": (RK4, False),
    "ME cvode": ({"fmu.plant.solver": {"method": "cvode", "rtol": 1e-9, "atol": 1e-12}}, True),
    "ME rk4 C, FMI 3.0": ({**RK4, **FMI3}, True),
    "ME rk4 Python, FMI 3.0": ({**RK4, **FMI3}, False),
}
#: The C sub-stepper against the Python callback: at least this speed-up.
TARGET = 10.0


def _once(stop: float, variant: tuple) -> float:
    overrides, ModelExchange.C_STEPPER = variant
    t = time.process_time()
    run = cosim.simulate(SCENARIO, backend="native", stop_time=stop, output_interval=0.1,
                         set={"output.plot": False, **overrides})
    cpu = time.process_time() - t
    if run.status != "ok":
        raise SystemExit(f"{overrides}: {run.status}: {run.error}")
    return cpu / round(stop / 1e-3) * 1e6


def main() -> int:
    """Print the table and the C sub-stepper's speed-ups; the exit status.

    Returns
    -------
    int
        0, or 1 when a speed-up is below ``TARGET``.
    """
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--stop-time", type=float, default=10.0)
    ap.add_argument("--repeat", type=int, default=3)
    args = ap.parse_args()
    for variant in VARIANTS.values():  # builds and warms every FMU once
        _once(0.01, variant)
    times: dict[str, list[float]] = {k: [] for k in VARIANTS}
    for _ in range(args.repeat):
        for name, variant in VARIANTS.items():
            times[name].append(_once(args.stop_time, variant))
    base = statistics.median(times["CS (plant RK4)"])
    print(f"Fig 10 loop, native FMUs, {args.stop_time:g} s at 1 ms, CPU time of simulate() per step "
          f"(median of {args.repeat})")
    print(f"{'variant':<24} {'us/step':>10} {'x CS':>8}")
    med = {name: statistics.median(ts) for name, ts in times.items()}
    for name, m in med.items():
        print(f"{name:<24} {m:>10.2f} {m / base:>8.1f}")
    missed = False
    for version in ("", ", FMI 3.0"):
        ratio = med[f"ME rk4 Python{version}"] / med[f"ME rk4 C{version}"]
        missed |= ratio < TARGET
        print(f"C sub-stepper{version or ', FMI 2.0'}: {ratio:.1f}x faster than the Python callback "
              f"(target >= {TARGET:g}x)")
    return 1 if missed else 0


if __name__ == "__main__":
    raise SystemExit(main())
