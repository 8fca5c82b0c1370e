"""The article's Fig 10 from Python, with half the load: 150 kg instead of 300 kg.

    python examples/fig10_changed_load.py [OUTPUT_DIR]

Runs scenarios/fig10_ftc_leak.toml with one parameter changed, prints the outcome of
its envelope check and the largest leakage, and writes what eha-run writes (results.csv,
summary.json, the plots, report.html) to OUTPUT_DIR (default results/fig10_150kg).
"""
import sys
from pathlib import Path

import cosim

SCENARIO = Path(__file__).resolve().parent.parent / "scenarios" / "fig10_ftc_leak.toml"

run = cosim.simulate(SCENARIO, set={"fmu.plant.parameters.m_L": 150.0})
tracking = run.checks[0]
print(f"{tracking['name']}: {tracking['status']}, {tracking['max_violation_mm']:.3f} mm outside the envelope")
print(f"max leakage {run.metrics['plant.Q_l_lpm']['max_abs']:.2f} L/min")
x_p = run.result["plant.x_p"]  # a numpy structured array: time first, then fmu.variable
print(f"x_p at t = {run.result['time'][-1]:g} s: {1000 * x_p[-1]:.3f} mm")
print("results in", run.save(sys.argv[1] if len(sys.argv) > 1 else "results/fig10_150kg"))
