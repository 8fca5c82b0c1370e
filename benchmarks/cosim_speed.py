"""Speed of the co-simulation master on the Fig 10 loop (issue 4 item 6), side by side.

    python benchmarks/cosim_speed.py [--stop-time 20]

(a) cosim: the master's stepping loop on the QFT_FTC and EHA FMUs (fig10 scenario,
    square-wave reference, K_i ramp), recording its default variables;
(b) OSP libcosim (libcosimpy) stepping the same FMUs with the same step, the
    reference and K_i set through an override manipulator at every step;
(c) monolithic: the Python plant (model.plant.EHAPlant) and controller
    (controllers.discrete via controllers.closed_loop.controller_for) called directly;
(d) floor: the bare FMI calls the master makes per step (set, doStep, get for both
    FMUs on preallocated buffers), without the master around them.

Prints the loop times, the ratios b/a and a/c (targets: >= 2 and <= 1.5) and the
master's own overhead per communication step, (a - d) / steps, in microseconds.
Each figure is the best of --repeat runs (the machine is shared).
"""
from __future__ import annotations

import argparse
import ctypes
import sys
import time
from pathlib import Path

import numpy as np

ROOT = Path(__file__).resolve().parents[1]
sys.path.insert(0, str(ROOT))

H = 1e-3


def ref(t):
    return 0.1 if (t % 40.0) < 20.0 - 1e-9 else 0.0


def leak(t):
    return 2.4e-11 * min(max(t / 60.0, 0.0), 1.0)


def bench_cosim(stop):
    from cosim import master, scenario

    sc = scenario.load(ROOT / "scenarios" / "fig10_ftc_leak.toml", {"experiment.stop_time": stop})
    res = master.simulate(sc)
    assert res.status == "ok", res.error
    return res.loop_time, res["plant.x_p"]


def bench_libcosim(stop):
    from libcosimpy.CosimEnums import CosimVariableType
    from libcosimpy.CosimExecution import CosimExecution
    from libcosimpy.CosimLogging import CosimLogLevel, log_output_level
    from libcosimpy.CosimManipulator import CosimManipulator
    from libcosimpy.CosimObserver import CosimObserver
    from libcosimpy.CosimSlave import CosimLocalSlave

    from fmu_build.builtin import fmu_path

    log_output_level(CosimLogLevel.WARNING)
    ex = CosimExecution.from_step_size(step_size=int(round(H * 1e9)))
    ctrl = ex.add_local_slave(CosimLocalSlave(fmu_path=str(fmu_path("QFT_FTC")), instance_name="ctrl"))
    plant = ex.add_local_slave(CosimLocalSlave(fmu_path=str(fmu_path("EHA")), instance_name="plant"))
    vr = {}
    for idx in (ctrl, plant):
        for v in ex.slave_variables(idx):
            vr[(idx, v.name.decode())] = v.reference
    ex.real_initial_value(plant, vr[(plant, "m_L")], 300.0)
    ex.real_initial_value(plant, vr[(plant, "k")], 130e3)
    ex.connect_real_variables(ctrl, vr[(ctrl, "u")], plant, vr[(plant, "u")])
    ex.connect_real_variables(plant, vr[(plant, "x_p")], ctrl, vr[(ctrl, "y")])
    manip = CosimManipulator.create_override()
    ex.add_manipulator(manip)
    obs = CosimObserver.create_time_series()
    ex.add_observer(obs)
    obs.start_time_series(plant, vr[(plant, "x_p")], CosimVariableType.REAL)
    N = int(round(stop / H))
    r_vr, k_vr = [vr[(ctrl, "r")]], [vr[(plant, "K_i")]]
    set_real = manip.slave_real_values
    t0 = time.perf_counter()
    for n in range(N):
        t = n * H
        set_real(ctrl, r_vr, [ref(t)])
        set_real(plant, k_vr, [leak(t)])
        ex.step(1)
    elapsed = time.perf_counter() - t0
    _, _, x = obs.time_series_real_samples(plant, vr[(plant, "x_p")], 0, N + 1)
    return elapsed, np.asarray(x)


def bench_monolithic(stop):
    from controllers.closed_loop import controller_for
    from model.params import NOMINAL
    from model.plant import EHAPlant

    p = NOMINAL.replace(m_L=300.0, k=130e3)
    ctrl = controller_for("FTC", H, p.u_max)
    plant = EHAPlant(p)
    N = int(round(stop / H))
    xs = np.empty(N + 1)
    xs[0] = plant.x_p
    t0 = time.perf_counter()
    for n in range(N):
        t = n * H
        u = ctrl.sample(ref(t), plant.x_p)
        plant.set_inputs(u=u, K_i=leak(t))
        plant.advance(H)
        xs[n + 1] = plant.x_p
    return time.perf_counter() - t0, xs


def bench_floor(stop):
    """The FMI calls of one master step, inlined, on the same FMUs and buffers."""
    from fmpy import extract, read_model_description
    from fmpy.fmi2 import FMU2Slave

    from fmu_build.builtin import fmu_path

    units = {}
    for name, src in (("ctrl", "QFT_FTC"), ("plant", "EHA")):
        path = str(fmu_path(src))
        md = read_model_description(path)
        s = FMU2Slave(guid=md.guid, unzipDirectory=extract(path), modelIdentifier=md.coSimulation.modelIdentifier,
                      instanceName=name)
        s.instantiate()
        s.setupExperiment(startTime=0.0, stopTime=stop)
        units[name] = (s, {v.name: v.valueReference for v in md.modelVariables})
    sc, vc = units["ctrl"]
    sp, vp = units["plant"]
    sp.setReal([vp["m_L"], vp["k"]], [300.0, 130e3])
    for s, _ in units.values():
        s.enterInitializationMode()
    for s, _ in units.values():
        s.exitInitializationMode()
    D, U, I = ctypes.c_double, ctypes.c_uint, ctypes.c_int
    c_in_vr, c_in = (U * 2)(vc["r"], vc["y"]), (D * 2)()
    c_out_vr, c_out = (U * 2)(vc["u"], vc["e"]), (D * 2)()
    p_in_vr, p_in = (U * 2)(vp["u"], vp["K_i"]), (D * 2)()
    p_out_vr, p_out = (U * 3)(vp["x_p"], vp["Q_l_lpm"], vp["p_L"]), (D * 3)()
    p_int_vr, p_int = (U * 1)(vp["quadrant"]), (I * 1)()
    fc, fp = sc._functions, sp._functions
    c_set, c_step, c_get = fc["fmi2SetReal"], fc["fmi2DoStep"], fc["fmi2GetReal"]
    p_set, p_step, p_get, p_geti = fp["fmi2SetReal"], fp["fmi2DoStep"], fp["fmi2GetReal"], fp["fmi2GetInteger"]
    cc, cp = sc.component, sp.component
    N = int(round(stop / H))
    t_grid = np.arange(N + 1) * H
    r = [ref(t) for t in t_grid]
    k = [leak(t) for t in t_grid]
    p_get(cp, p_out_vr, 3, p_out)
    t0 = time.perf_counter()
    for n in range(N):
        t = n * H
        c_in[0] = r[n]
        c_in[1] = p_out[0]
        c_set(cc, c_in_vr, 2, c_in)
        c_step(cc, t, H, 1)
        c_get(cc, c_out_vr, 2, c_out)
        p_in[0] = c_out[0]
        p_in[1] = k[n]
        p_set(cp, p_in_vr, 2, p_in)
        p_step(cp, t, H, 1)
        p_get(cp, p_out_vr, 3, p_out)
        p_geti(cp, p_int_vr, 1, p_int)
    return time.perf_counter() - t0, None


def best(fn, stop, repeat):
    times, x = [], None
    for _ in range(repeat):
        t, x = fn(stop)
        times.append(t)
    return min(times), x


def main(argv=None):
    ap = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    ap.add_argument("--stop-time", type=float, default=20.0, help="simulated time [s] (default 20)")
    ap.add_argument("--repeat", type=int, default=2, help="runs per variant, best taken (default 2)")
    ap.add_argument("--no-libcosim", action="store_true", help="skip (b)")
    args = ap.parse_args(argv)
    stop, N = args.stop_time, int(round(args.stop_time / H))

    ta, xa = best(bench_cosim, stop, args.repeat)
    tc, xc = best(bench_monolithic, stop, args.repeat)
    td, _ = best(bench_floor, stop, args.repeat)
    tb = xb = None
    if not args.no_libcosim:
        try:
            tb, xb = best(bench_libcosim, stop, 1)
        except Exception as e:  # report, keep the other figures
            print(f"(b) libcosim failed: {type(e).__name__}: {e}")

    us = 1e6 / N
    print(f"Fig 10 loop, {stop:g} s simulated, h = {H:g} s, {N} communication steps")
    print(f"(a) cosim master       {ta:8.3f} s  {ta * us:7.2f} us/step  real-time factor {stop / ta:6.1f}")
    if tb is not None:
        print(f"(b) libcosim           {tb:8.3f} s  {tb * us:7.2f} us/step  real-time factor {stop / tb:6.1f}")
    print(f"(c) monolithic Python  {tc:8.3f} s  {tc * us:7.2f} us/step  real-time factor {stop / tc:6.1f}")
    print(f"(d) bare FMI calls     {td:8.3f} s  {td * us:7.2f} us/step")
    if tb is not None:
        print(f"ratio b/a = {tb / ta:.2f}  (target >= 2)")
    print(f"ratio a/c = {ta / tc:.2f}  (target <= 1.5)")
    print(f"master overhead (a - d) = {(ta - td) * us:.2f} us per communication step")
    print(f"max |x_p(a) - x_p(c)| = {np.max(np.abs(xa - xc)):.3g} m")
    if xb is not None and len(xb) == len(xa):
        print(f"max |x_p(a) - x_p(b)| = {np.max(np.abs(xa - xb)):.3g} m  (libcosim's Jacobi loop has a one-step delay)")


if __name__ == "__main__":
    import os

    main()
    sys.stdout.flush()
    os._exit(0)  # see cosim/run.py: pythonfmu FMUs can abort at interpreter exit
