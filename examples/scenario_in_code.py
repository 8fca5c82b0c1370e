"""A scenario built in Python from the native (C) FMUs, then changed in code.

    python examples/scenario_in_code.py [OUTPUT_DIR]

The tables are those of a scenario file (cosim/README.md) and are validated as a file
would be: a misspelt variable or a value outside the FMU's range gives the one-line
error eha-run prints. The native FMUs are compiled on first use (a C compiler is needed).
"""
import sys

import cosim

scenario = cosim.load({
    "experiment": {"stop_time": 10.0, "step_size": 1e-3},
    "fmu": {
        "ctrl": {"source": "QFT_FTC", "backend": "native"},
        "plant": {"source": "EHA", "backend": "native", "parameters": {"m_L": 300.0, "k": 130e3}},
    },
    "connection": [{"from": "ctrl.u", "to": "plant.u"}, {"from": "plant.x_p", "to": "ctrl.y"}],
    "signal": {"ref": {"kind": "step", "amplitude": 0.1, "to": ["ctrl.r"]}},
    "output": {"display_units": {"m": "mm"}, "variables": ["plant.x_p", "ctrl.u", "plant.p_L", "signal.ref"]},
    "check": [{"kind": "envelope", "name": "tracking", "variable": "plant.x_p", "signal": "ref",
               "preset": "qft_eq25", "tolerance": 1e-3}],
}, name="step_native")

# Changed in code: a leak from t = 5 s (a signal driving the plant's K_i), an external
# force pulse (two events) and a bound on the load pressure.
leaky = scenario.replace(
    signal={"leak": {"kind": "step", "t_start": 5.0, "amplitude": 2.4e-11, "to": ["plant.K_i"]}},
    event=[{"time": 6.0, "set": {"plant.F_ext": 500.0}}, {"time": 7.0, "set": {"plant.F_ext": 0.0}}],
    check={"kind": "bounds", "name": "pressure", "variable": "plant.p_L", "min": -2e7, "max": 2e7},
)
run = cosim.simulate(leaky)
for c in run.checks:
    print(f"{c['name']}: {c['status']} (max violation {c['max_violation']:.3g} {c['unit']})")
print(f"backends: {', '.join(f'{n} {f.backend}' for n, f in leaky.fmus.items())}; {run.status}")
print("results in", run.save(sys.argv[1] if len(sys.argv) > 1 else "results/step_native"))
