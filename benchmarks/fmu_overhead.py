"""Cost of FMI: doStep and get/set through fmpy vs the same models stepped in-process.

    python benchmarks/fmu_overhead.py [--steps N]

Prints microseconds per call, measured side by side in one run, and the ratios
(FMU over in-process). Communication step 1 ms, nominal plant, automatic sub-step.
"""
from __future__ import annotations

import argparse
import time

from fmpy import extract, read_model_description
from fmpy.fmi2 import FMU2Slave

from controllers.designs import DESIGNS
from controllers.discrete import TwoDofController
from fmu_build.builtin import fmu_path
from model.params import NOMINAL
from model.plant import EHAPlant

H = 1e-3


def _slave(name):
    path = str(fmu_path(name))
    md = read_model_description(path)
    s = FMU2Slave(guid=md.guid, unzipDirectory=extract(path),
                  modelIdentifier=md.coSimulation.modelIdentifier, instanceName=name)
    s.instantiate()
    s.setupExperiment(startTime=0.0)
    s.enterInitializationMode()
    s.exitInitializationMode()
    return s, {v.name: v.valueReference for v in md.modelVariables}


def _per_call(fn, n) -> float:
    t0 = time.perf_counter()
    fn(n)
    return (time.perf_counter() - t0) / n * 1e6


def main(argv=None):
    ap = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    ap.add_argument("--steps", type=int, default=5000)
    n = ap.parse_args(argv).steps

    plant = EHAPlant(NOMINAL)

    def plant_inproc(n):
        for k in range(n):
            plant.set_inputs(u=1.0)
            plant.advance(H)

    def plant_getset_inproc(n):
        for _ in range(n):
            plant.set_inputs(u=1.0)
            (plant.x_p, plant.v_p, plant.p_a, plant.p_b, plant.p_L, plant.omega_m, plant.Q_l)

    s, vr = _slave("EHA")
    outs = [vr[v] for v in ("x_p", "v_p", "p_a", "p_b", "p_L", "omega_m", "Q_l")]
    state = {"t": 0.0}

    def plant_fmu(n):
        t = state["t"]
        for _ in range(n):
            s.setReal([vr["u"]], [1.0])
            s.doStep(t, H)
            t += H
        state["t"] = t

    def plant_fmu_get(n):
        for _ in range(n):
            s.getReal(outs)

    def plant_fmu_set(n):
        for _ in range(n):
            s.setReal([vr["u"]], [1.0])

    # The same calls on fmpy's raw ctypes functions with arrays built once.
    from fmpy.fmi2 import fmi2Real, fmi2ValueReference

    vr_u, val_u = (fmi2ValueReference * 1)(vr["u"]), (fmi2Real * 1)(1.0)
    vr_out, val_out = (fmi2ValueReference * len(outs))(*outs), (fmi2Real * len(outs))()
    raw_set, raw_get = s._functions["fmi2SetReal"], s._functions["fmi2GetReal"]
    raw_step = s._functions["fmi2DoStep"]

    def plant_raw_set(n):
        for _ in range(n):
            raw_set(s.component, vr_u, 1, val_u)

    def plant_raw_get(n):
        for _ in range(n):
            raw_get(s.component, vr_out, len(outs), val_out)

    def plant_raw_step(n):
        t = state["t"]
        for _ in range(n):
            raw_set(s.component, vr_u, 1, val_u)
            raw_step(s.component, t, H, 1)
            t += H
        state["t"] = t

    G, F = DESIGNS["FTC"]
    ctrl = TwoDofController((G.num(), G.den()), (F.num(), F.den()), 1e-3, u_max=10.0)
    cstate = {"t": 0.0}

    def ctrl_inproc(n):
        t = cstate["t"]
        for _ in range(n):
            ctrl.advance(t, H, 0.1, 0.0)
            t += H
        cstate["t"] = t

    c, cvr = _slave("QFT_FTC")
    c.setReal([cvr["r"]], [0.1])
    cs = {"t": 0.0}

    def ctrl_fmu(n):
        t = cs["t"]
        for _ in range(n):
            c.doStep(t, H)
            t += H
        cs["t"] = t

    plant_inproc(50), plant_fmu(50)  # warm up
    rows = [
        ("plant step (set u + advance 1 ms)", _per_call(plant_inproc, n), _per_call(plant_fmu, n)),
        ("plant step, raw ctypes", _per_call(plant_inproc, n), _per_call(plant_raw_step, n)),
        ("plant set u (1 Real)", None, _per_call(plant_fmu_set, 4 * n)),
        ("plant set u, raw ctypes", None, _per_call(plant_raw_set, 4 * n)),
        ("plant get 7 outputs (1 call)", _per_call(plant_getset_inproc, 4 * n),
         _per_call(plant_fmu_get, 4 * n)),
        ("plant get 7 outputs, raw ctypes", _per_call(plant_getset_inproc, 4 * n),
         _per_call(plant_raw_get, 4 * n)),
        ("QFT_FTC step (1 sample)", _per_call(ctrl_inproc, n), _per_call(ctrl_fmu, n)),
    ]
    print(f"{'':38s} {'in-process':>12s} {'FMU (fmpy)':>12s} {'ratio':>7s}   [us per call]")
    for label, a, b in rows:
        ratio = f"{b / a:7.2f}" if a else "      -"
        print(f"{label:38s} {a if a is not None else float('nan'):12.2f} {b:12.2f} {ratio}")
    overhead = rows[1][2] - rows[1][1]
    print(f"FMI overhead per plant step (raw calls): {overhead:.1f} us "
          f"({overhead / rows[0][1] * 100:.1f} % of the physics)")
    s.terminate(), s.freeInstance(), c.terminate(), c.freeInstance()


if __name__ == "__main__":
    main()
