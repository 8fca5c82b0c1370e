"""Cost of FMI: doStep and get/set through fmpy vs the same models stepped in-process.

    python benchmarks/fmu_overhead.py [--steps N] [--repeats R]

Prints microseconds per call, measured side by side in one run, and the ratios
(FMU over in-process). Communication step 1 ms, nominal plant, automatic sub-step.

The second table compares the runtime's fast paths (per-batch plans, the armed
per-step closures, the controller's overflow guard without snapshot within its bound)
with the checked paths (``RobustSlave.FAST_PATHS = False``, the code before them, with
the guard's snapshot on every step) on two instances of the same FMU in one process: raw ctypes
calls with arrays built once, the variants alternated, R repeats, medians of CPU
time (``time.thread_time``).

The third table splits a step of the Fig 10 loop (QFT_FTC and EHA through pythonfmu)
into the physics, our Python around it (the slaves' FMI methods called in-process with
the argument lists pythonfmu builds) and pythonfmu's C++ layer plus ctypes: the bare
FMI calls, the in-process calls and the physics alone, each a whole loop without
per-call timers, alternated, medians; the three must end on the same x_p bit for bit.
"""
from __future__ import annotations

import argparse
import statistics
import sys
import time
from pathlib import Path

from fmpy import extract, read_model_description
from fmpy.fmi2 import FMU2Slave

from controllers.designs import DESIGNS
from controllers.discrete import TwoDofController
from fmu_build.builtin import fmu_path
from model.params import NOMINAL
from model.plant import EHAPlant

H = 1e-3
ROOT = Path(__file__).resolve().parents[1]


def _slave(name, fast=True):
    path = str(fmu_path(name))
    md = read_model_description(path)
    s = FMU2Slave(guid=md.guid, unzipDirectory=extract(path),
                  modelIdentifier=md.coSimulation.modelIdentifier, instanceName=name)
    _set_fast_paths(fast)
    s.instantiate()
    _set_fast_paths(True)
    s.setupExperiment(startTime=0.0)
    s.enterInitializationMode()
    s.exitInitializationMode()
    return s, {v.name: v.valueReference for v in md.modelVariables}


def _set_fast_paths(flag: bool) -> None:
    """Select the runtime paths of the FMU instances created next in this process.

    The pythonfmu FMUs run in this interpreter: their runtime packages
    (``eha_fmu_rt_*``) are in ``sys.modules`` once an FMU of them was instantiated.
    """
    for name, mod in list(sys.modules.items()):
        if name.startswith("eha_fmu_rt_") and name.endswith(".fmi_base"):
            mod.RobustSlave.FAST_PATHS = flag


def _path_calls(fast: bool):
    """(label, fn, calls per unit) of the timed FMI calls on the EHA and QFT_FTC slaves of
    the fast or the checked path; ``fn(k)`` makes ``k`` calls."""
    from fmpy.fmi2 import fmi2Real, fmi2ValueReference

    p, vr = _slave("EHA", fast)
    c, cvr = _slave("QFT_FTC", fast)
    outs = [vr[v] for v in ("x_p", "v_p", "p_a", "p_b", "p_L", "omega_m", "Q_l")]
    a = dict(vr_u=(fmi2ValueReference * 1)(vr["u"]), val_u=(fmi2Real * 1)(1.0),
             vr_out=(fmi2ValueReference * 7)(*outs), val_out=(fmi2Real * 7)(),
             vr_ry=(fmi2ValueReference * 2)(cvr["r"], cvr["y"]),
             val_ry=(fmi2Real * 2)(0.1, 0.0), vr_cu=(fmi2ValueReference * 1)(cvr["u"]),
             val_cu=(fmi2Real * 1)())
    f, g = p._functions, c._functions
    t = {"p": 0.0, "c": 0.0}

    def p_set(k, f=f, p=p, a=a):
        for _ in range(k):
            f["fmi2SetReal"](p.component, a["vr_u"], 1, a["val_u"])

    def p_get(k, f=f, p=p, a=a):
        for _ in range(k):
            f["fmi2GetReal"](p.component, a["vr_out"], 7, a["val_out"])

    def p_step(k, f=f, p=p, t=t):
        for _ in range(k):
            f["fmi2DoStep"](p.component, t["p"], H, 1)
            t["p"] += H

    def c_set(k, g=g, c=c, a=a):
        for _ in range(k):
            g["fmi2SetReal"](c.component, a["vr_ry"], 2, a["val_ry"])

    def c_get(k, g=g, c=c, a=a):
        for _ in range(k):
            g["fmi2GetReal"](c.component, a["vr_cu"], 1, a["val_cu"])

    def c_step(k, g=g, c=c, t=t):
        for _ in range(k):
            g["fmi2DoStep"](c.component, t["c"], H, 1)
            t["c"] += H

    return (("EHA setReal u (1 value)", p_set, 4),
            ("EHA getReal 7 outputs", p_get, 4),
            ("EHA doStep 1 ms", p_step, 1),
            ("QFT_FTC setReal r, y", c_set, 4),
            ("QFT_FTC getReal u", c_get, 4),
            ("QFT_FTC doStep (1 sample)", c_step, 1))


def _paths_table(n: int, repeats: int) -> None:
    """Fast against checked paths, per call [us], medians of CPU time."""
    _slave("EHA"), _slave("QFT_FTC")  # load the runtime packages
    ops = {}
    for fast in (True, False):
        for label, fn, mult in _path_calls(fast):
            ops.setdefault(label, {})[fast] = (fn, mult)
    samples = {label: {True: [], False: []} for label in ops}
    for rep in range(repeats):
        for label, variants in ops.items():
            for fast in ((True, False) if rep % 2 == 0 else (False, True)):  # alternated
                fn, mult = variants[fast]
                k = n * mult
                t0 = time.thread_time()
                fn(k)
                samples[label][fast].append((time.thread_time() - t0) / k * 1e6)
    print(f"\n{'':30s} {'checked':>9s} {'fast':>9s} {'fast/checked':>13s}   "
          f"[us per call, median of {repeats}, CPU time]")
    for label, got in samples.items():
        old, new = statistics.median(got[False]), statistics.median(got[True])
        print(f"{label:30s} {old:9.2f} {new:9.2f} {new / old:13.2f}")


def _fig10_loops(n: int):
    """The Fig 10 loop (QFT_FTC and EHA, 300 kg against 130 kN/m) three ways.

    Returns three callables, each running ``n`` steps and returning (CPU s, final x_p):
    the bare FMI calls on the pythonfmu FMUs (the master's instances, batches and call
    style), the same slave methods called in-process with the same argument lists
    (``fmu_build.runtime`` from the source tree), and the physics alone.
    """
    import ctypes

    from cosim import master, scenario
    from fmu_build.builtin import design_config
    from fmu_build.runtime.controller_slave import ControllerSlave
    from fmu_build.runtime.plant_slave import PlantSlave
    from model.interface import EHA

    scen = ROOT / "scenarios" / "fig10_ftc_leak.toml"
    vr = {v.name: v.value_reference for v in EHA.variables}
    outs = [v.value_reference for v in EHA.variables if v.causality == "output" and v.type == "Real"]
    quad = [vr["quadrant"]]
    c_in, c_out = [1, 0], [2]  # controller y, r and u (controller_interface order)

    def ref(t):
        return 0.1 if (t % 40.0) < 20.0 - 1e-9 else 0.0

    def leak(t):
        return 2.4e-11 * min(max(t / 60.0, 0.0), 1.0)

    def fmi():
        m = master.Master(scenario.load(scen, {"experiment.stop_time": n * H}, backend="python"))
        m.instantiate()
        m.initialize()
        ci, pi = m.units["ctrl"].inst, m.units["plant"].inst
        cc, pc, dbl, uint = ci.component, pi.component, ctypes.c_double, ctypes.c_uint
        cin_vr, two, cin = (uint * 2)(*c_in), ctypes.c_size_t(2), (dbl * 2)()
        cout_vr, one, cout = (uint * 1)(*c_out), ctypes.c_size_t(1), (dbl * 1)()
        pin_vr, pin = (uint * 2)(vr["u"], vr["K_i"]), (dbl * 2)()
        pout_vr, k, pout = (uint * len(outs))(*outs), ctypes.c_size_t(len(outs)), (dbl * len(outs))()
        pint_vr, pint = (uint * 1)(*quad), (ctypes.c_int * 1)()
        T, Hs = dbl(), dbl(H)
        cs, cd, cg = ci.fmi2SetReal, ci.fmi2DoStep, ci.fmi2GetReal
        ps, pd, pg, pgi = pi.fmi2SetReal, pi.fmi2DoStep, pi.fmi2GetReal, pi.fmi2GetInteger
        pout[0] = m.real[m.pos["plant.x_p"][1]]
        try:
            t0 = time.thread_time()
            for i in range(n):
                t = i * H
                T.value = t
                cin[0], cin[1] = pout[0], ref(t)
                cs(cc, cin_vr, two, cin)
                cd(cc, T, Hs, 1)
                cg(cc, cout_vr, one, cout)
                pin[0], pin[1] = cout[0], leak(t)
                ps(pc, pin_vr, two, pin)
                pd(pc, T, Hs, 1)
                pg(pc, pout_vr, k, pout)
                pgi(pc, pint_vr, one, pint)
            return time.thread_time() - t0, pout[0]
        finally:
            m.free()

    class QFT_FTC(ControllerSlave):
        MODEL_NAME = "QFT_FTC"
        DESIGN = design_config("QFT_FTC")

    def slaves():
        c, p = QFT_FTC(instance_name="ctrl"), PlantSlave(instance_name="plant")
        p.set_real([vr["m_L"], vr["k"]], [300.0, 130e3])
        for sl in (c, p):
            sl.setup_experiment(0.0)
            sl.enter_initialization_mode()
            sl.exit_initialization_mode()
        return c, p

    def python():
        c, p = slaves()
        cs, cd, cg = c.set_real, c.do_step, c.get_real
        ps, pd, pg, pgi = p.set_real, p.do_step, p.get_real, p.get_integer
        x = p.plant.x_p
        t0 = time.thread_time()
        for i in range(n):
            t = i * H
            cs(list(c_in), [x, ref(t)])
            cd(t, H)
            u = cg(list(c_out))[0]
            ps([vr["u"], vr["K_i"]], [u, leak(t)])
            pd(t, H)
            x = pg(list(outs))[0]
            pgi(list(quad))
        return time.thread_time() - t0, x

    def physics():
        c, p = slaves()
        ctrl, plant = c.ctrl, p.plant
        x = plant.x_p
        t0 = time.thread_time()
        for i in range(n):
            t = i * H
            ctrl.advance(t, H, ref(t), x)
            plant.u, plant.K_i = ctrl.u, leak(t)
            plant.advance(H)
            x = plant.x_p
        return time.thread_time() - t0, x

    return {"fmi": fmi, "python": python, "physics": physics}


def _breakdown_table(n: int, repeats: int) -> None:
    """Where a Fig 10 step goes: physics, our Python around it, pythonfmu's C++ + ctypes."""
    loops = _fig10_loops(n)
    names = list(loops)
    times, ends = {k: [] for k in names}, {}
    for r in range(repeats):
        for k in names[r % 3:] + names[:r % 3]:
            el, ends[k] = loops[k]()
            times[k].append(el / n * 1e6)
    med = {k: statistics.median(v) for k, v in times.items()}
    assert len(set(ends.values())) == 1, f"the three loops end on different x_p: {ends}"
    print(f"\nFig 10 step, {n} steps, median of {repeats} alternating rounds [us per step]")
    rows = [("physics (ctrl.advance + plant.advance)", med["physics"]),
            ("our Python around it (slave methods)", med["python"] - med["physics"]),
            ("pythonfmu C++ layer + ctypes (7 calls)", med["fmi"] - med["python"]),
            ("bare FMI calls, total", med["fmi"])]
    for label, v in rows:
        print(f"{label:40s} {v:8.2f} {v / med['fmi']:7.0%}")
    print("(the three loops end on the same x_p bit for bit)")


def _per_call(fn, n) -> float:
    t0 = time.perf_counter()
    fn(n)
    return (time.perf_counter() - t0) / n * 1e6


def _inproc_calls():
    """The in-process plant step, plant output reads and controller step; each ``fn(n)``
    makes ``n`` of them."""
    plant = EHAPlant(NOMINAL)

    def plant_inproc(n):
        for _ in range(n):
            plant.set_inputs(u=1.0)
            plant.advance(H)

    def plant_getset_inproc(n):
        for _ in range(n):
            plant.set_inputs(u=1.0)
            _ = (plant.x_p, plant.v_p, plant.p_a, plant.p_b, plant.p_L, plant.omega_m,
                 plant.Q_l)

    G, F = DESIGNS["FTC"]
    ctrl = TwoDofController((G.num(), G.den()), (F.num(), F.den()), 1e-3, u_max=10.0)
    cstate = {"t": 0.0}

    def ctrl_inproc(n):
        t = cstate["t"]
        for _ in range(n):
            ctrl.advance(t, H, 0.1, 0.0)
            t += H
        cstate["t"] = t

    return plant_inproc, plant_getset_inproc, ctrl_inproc


def _plant_fmu_calls(s, vr):
    """The plant FMU ``s`` stepped, read and set through fmpy and through its raw ctypes
    functions, by name; each ``fn(n)`` makes ``n`` of those calls."""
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

    return {"step": plant_fmu, "get": plant_fmu_get, "set": plant_fmu_set,
            "raw_set": plant_raw_set, "raw_get": plant_raw_get, "raw_step": plant_raw_step}


def _ctrl_fmu_call(c, cvr):
    """``fn(n)``: ``n`` steps of the controller FMU ``c`` at r = 0.1."""
    c.setReal([cvr["r"]], [0.1])
    cs = {"t": 0.0}

    def ctrl_fmu(n):
        t = cs["t"]
        for _ in range(n):
            c.doStep(t, H)
            t += H
        cs["t"] = t

    return ctrl_fmu


def main(argv=None):
    """Run the benchmark and print its tables.

    Parameters
    ----------
    argv : list of str, optional
        Command line (default ``sys.argv[1:]``).
    """
    ap = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    ap.add_argument("--steps", type=int, default=5000)
    ap.add_argument("--repeats", type=int, default=7)
    args = ap.parse_args(argv)
    n = args.steps

    plant_inproc, plant_getset_inproc, ctrl_inproc = _inproc_calls()
    s, vr = _slave("EHA")
    fmu = _plant_fmu_calls(s, vr)
    c, cvr = _slave("QFT_FTC")
    ctrl_fmu = _ctrl_fmu_call(c, cvr)
    plant_fmu = fmu["step"]
    plant_inproc(50), plant_fmu(50)  # warm up
    rows = [
        ("plant step (set u + advance 1 ms)", _per_call(plant_inproc, n), _per_call(plant_fmu, n)),
        ("plant step, raw ctypes", _per_call(plant_inproc, n), _per_call(fmu["raw_step"], n)),
        ("plant set u (1 Real)", None, _per_call(fmu["set"], 4 * n)),
        ("plant set u, raw ctypes", None, _per_call(fmu["raw_set"], 4 * n)),
        ("plant get 7 outputs (1 call)", _per_call(plant_getset_inproc, 4 * n),
         _per_call(fmu["get"], 4 * n)),
        ("plant get 7 outputs, raw ctypes", _per_call(plant_getset_inproc, 4 * n),
         _per_call(fmu["raw_get"], 4 * n)),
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
    _paths_table(max(1, n // 5), args.repeats)
    _breakdown_table(n, args.repeats)


if __name__ == "__main__":
    main()
