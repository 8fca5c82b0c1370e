"""A sweep defined in Python, its table analysed with pandas.

    python examples/custom_sweep.py [OUTPUT_DIR]

The fault-tolerant loop of scenarios/fig8_ftc_step.toml (shortened to 5 s) over two
load masses and two spring stiffnesses with a leak of 2.4e-11 m3/(s.Pa) from the
start: four runs. The table has one row per run (the dimensions, status, the named
column and every metric); pandas ranks the runs and averages over the stiffness.
"""
import sys
from pathlib import Path

import cosim

ROOT = Path(__file__).resolve().parent.parent

sweep = {
    "name": "load_and_spring",
    "base": str(ROOT / "scenarios" / "fig8_ftc_step.toml"),
    "set": {"experiment.stop_time": 5.0, "output.plot": False,
            "output.variables": ["plant.x_p", "plant.Q_l_lpm", "signal.ref"],
            "signal.leak": {"kind": "constant", "value": 2.4e-11, "to": ["plant.K_i"]}},
    "dimension": {
        "m_L": {"target": "fmu.plant.parameters.m_L", "values": [0.0, 300.0], "unit": "kg"},
        "k": {"target": "fmu.plant.parameters.k", "values": [0.0, 130e3], "unit": "N/m"},
    },
    "columns": {"max_violation_mm": "checks/kind=envelope/max_violation_mm",
                "max_leak_lpm": "metrics/plant.Q_l_lpm/max_abs"},
    "figure": {"worst": "max_violation_mm"},
}

sw = cosim.sweep(sweep, workers=2)
table = sw.table
print(table[["m_L", "k", "status", "max_violation_mm", "max_leak_lpm"]].to_string(index=False))
print()
print("mean max leakage by stiffness [L/min]:")
print(table.groupby("k")["max_leak_lpm"].mean().to_string())
worst = table.sort_values("max_violation_mm", ascending=False).iloc[0]
print(f"worst run {worst['run_id']}: m_L = {worst['m_L']:g} kg, k = {worst['k']:g} N/m, "
      f"{worst['max_violation_mm']:.3f} mm outside")
print(f"{len(sw.failed())} of {len(table)} runs did not pass")
print("results in", sw.save(sys.argv[1] if len(sys.argv) > 1 else "results/load_and_spring"))
