"""A sweep defined in Python, its table analysed with pandas.

    python examples/custom_sweep.py [OUTPUT_DIR]

The normal (not fault-tolerant) loop of scenarios/fig7_normal_step.toml, shortened to
10 s, over two load masses and two leakage coefficients, none and 2.4e-11 m3/(s.Pa)
from the start: four runs. The table has one row per run (the dimensions,
status, the named columns and every metric); pandas ranks the runs, averages over the
leakage and picks the runs that left the envelope. As with any Python process pool, the
sweep is started under ``if __name__ == "__main__":``.
"""
import sys
from pathlib import Path

import cosim

ROOT = Path(__file__).resolve().parent.parent

sweep = {
    "name": "load_and_spring",
    "base": str(ROOT / "scenarios" / "fig7_normal_step.toml"),
    "set": {"experiment.stop_time": 10.0, "output.plot": False,
            "output.variables": ["plant.x_p", "plant.Q_l_lpm", "signal.ref"],
            "signal.leak": {"kind": "constant", "to": ["plant.K_i"]}},  # its value: dimension K_i
    "dimension": {
        "m_L": {"target": "fmu.plant.parameters.m_L", "values": [0.0, 300.0], "unit": "kg"},
        "K_i": {"target": "signal.leak.value", "values": [0.0, 2.4e-11], "unit": "m3/(s.Pa)"},
    },
    "columns": {"max_violation_mm": "checks/kind=envelope/max_violation_mm",
                "max_leak_lpm": "metrics/plant.Q_l_lpm/max_abs"},
    "figure": {"worst": "max_violation_mm"},
}


def main() -> None:
    sw = cosim.sweep(sweep, workers=2)
    table = sw.table
    print(table[["m_L", "K_i", "status", "max_violation_mm", "max_leak_lpm"]].to_string(index=False))
    print()
    print("mean max violation by leakage [mm]:")
    print(table.groupby("K_i")["max_violation_mm"].mean().to_string())
    worst = table.sort_values("max_violation_mm", ascending=False).iloc[0]
    print(f"worst run {worst['run_id']}: m_L = {worst['m_L']:g} kg, K_i = {worst['K_i']:g} m3/(s.Pa), "
          f"{worst['max_violation_mm']:.3f} mm outside")
    failed = sw.failed()
    print(f"{len(failed)} of {len(table)} runs did not pass: leakage {sorted(set(failed['K_i']))}")
    print("results in", sw.save(sys.argv[1] if len(sys.argv) > 1 else "results/load_and_spring"))


# The sweep's workers start from a fresh interpreter that imports this file again
# (Python's forkserver), so the sweep runs only under the main guard.
if __name__ == "__main__":
    main()
