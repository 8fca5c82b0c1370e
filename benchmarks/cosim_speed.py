"""Speed of the co-simulation master on the Fig 10 loop, variants side by side.

    python benchmarks/cosim_speed.py [--stop-time 20] [--repeat 5] [--no-libcosim] [--no-native]
                                     [--baseline CTRL_FMU PLANT_FMU]

Every variant steps the Fig 10 loop (QFT_FTC controller and EHA plant, 300 kg against
130 kN/m, h = 1 ms, the 100 mm square-wave reference, K_i ramped), and only its stepping
loop is timed, as CPU time (``time.thread_time``; libcosim steps on a thread pool, so
its variants take ``time.process_time``). Loading and initialization are not timed.

(a)  master: ``cosim.master.Master.run`` on the pythonfmu FMUs, recording the scenario's
     eight variables every step; the stepping kernel (``cosim.kernel``, C) is called
     through a ``ctypes.PyDLL`` handle, which keeps the GIL held over each chunk;
(a") (a) with ``Kernel.HOLD_GIL = False``: the kernel through ``ctypes.CDLL``, which
     releases the GIL for the chunk, so every pythonfmu call takes it back;
(b)  OSP libcosim (libcosimpy) on the same FMUs, reference and K_i set through an
     override manipulator at every step;
(c)  monolithic: the Python plant (model.plant.EHAPlant) and controller
     (controllers.closed_loop.controller_for) called directly;
(d)  floor: the bare FMI calls of (a), the same batches, arrays and call style (no
     argtypes) inlined, on (a)'s instances after its initialization, so a - d is what
     the master itself costs; its x_p must equal (a)'s bit for bit;
(d") the floor of (a"): (d) with the same exported functions through a ``ctypes.CDLL``
     handle, which releases the GIL across each call (what that costs);
(a0), (d0) with ``--baseline CTRL_FMU PLANT_FMU``: (a) and (d) on those pythonfmu FMUs
     (e.g. built from an older revision of ``fmu_build/runtime``), an FMU-side A/B in
     the same run; their x_p must equal (a)'s bit for bit;
(a') master on the native FMUs, (b') libcosim on the native FMUs, (d') the floor of (a'), and
(e)  the native plant alone: fmi2SetReal of the u and K_i that (a') recorded, then
     fmi2DoStep, through ctypes.

(L)  the limit: ``benchmarks/c/limit.c`` (built by ``fmu_build.native.builder``) steps
     the native FMUs with the connections hard-wired and the signals precomputed,
     timed in C; its x_p must equal (a')'s bit for bit.

Each round runs every variant once, in an order rotated from round to round, and (a')
and (L) back to back ``PAIR_RUNS`` times (their order alternating); the figures are
medians over ``--repeat`` rounds, a'/L the median over rounds of their ratio (``PAIRS``).
Targets: a/c <= 2.2, (a - d)/a <= 10 %, a'/c <= 0.6, a'/L <= 1.3, a' <= b'. Exits 1 when
one is missed.
"""
from __future__ import annotations

import argparse
import ctypes
import statistics
import sys
import time
from pathlib import Path

import numpy as np

ROOT = Path(__file__).resolve().parents[1]
sys.path.insert(0, str(ROOT))

H = 1e-3
SCENARIO = ROOT / "scenarios" / "fig10_ftc_leak.toml"


def ref(t):
    return 0.1 if (t % 40.0) < 20.0 - 1e-9 else 0.0


def leak(t):
    return 2.4e-11 * min(max(t / 60.0, 0.0), 1.0)


def native_path(name):
    """The native FMU of a built-in name."""
    from fmu_build.builtin import fmu_path

    return fmu_path(name, backend="native")


def _master(stop, backend, fmus=None, hold_gil=True):
    """A Master of the Fig 10 scenario on one FMU backend (or on the FMU files
    ``fmus`` = (controller, plant)), instantiated and initialized."""
    from cosim import fmi, kernel, master, scenario

    fmi.Instance.HOLD_GIL = kernel.Kernel.HOLD_GIL = hold_gil

    over = {"experiment.stop_time": stop}
    if fmus:
        over.update({"fmu.ctrl.source": str(fmus[0]), "fmu.plant.source": str(fmus[1])})
    m = master.Master(scenario.load(SCENARIO, over, backend=None if fmus else backend))
    try:
        m.instantiate()
    finally:
        fmi.Instance.HOLD_GIL = kernel.Kernel.HOLD_GIL = True
    m.initialize()
    return m


def bench_master(stop, backend="python", fmus=None, hold_gil=True):
    m = _master(stop, backend, fmus, hold_gil)
    try:
        t0 = time.thread_time()
        m.run()
        elapsed = time.thread_time() - t0
    finally:
        m.free()
    res = m.collect()
    assert res.status == "ok", res.error
    return elapsed, res


def bench_floor(stop, backend="python", release=False, fmus=None):
    """(a)'s FMI calls with nothing of the master around them, on the master's function
    objects; with ``release`` the same exported functions through a ``ctypes.CDLL``
    handle of the loaded library, which releases the GIL across each call (pythonfmu's
    PyGILState_Ensure then takes it back from the host)."""
    from cosim.fmi import c_double

    m = _master(stop, backend, fmus)
    c, p = m.units["ctrl"], m.units["plant"]
    plan = m.plan
    assert plan.order == ["ctrl", "plant"]
    uc, up = plan.units
    # the plan's batches: each FMU sets [connected input, signal input] and gets its slots
    (c_set_op,), (p_set_op,) = uc.sets, up.sets
    (y_in, r_in), (u_in, k_in) = c_set_op.inputs, p_set_op.inputs
    assert (y_in.source, r_in.source, u_in.source, k_in.source) == ("slot", "signal", "slot", "signal")
    assert y_in.plain and u_in.plain
    j_xp, j_u = y_in.index, u_in.index
    sigs = m.signal_chunk(0, m.N)
    sig_r, sig_k = sigs[r_in.index].tolist(), sigs[k_in.index].tolist()
    real, ints = (c_double * plan.n_real)(), (ctypes.c_int * max(1, plan.n_int))()
    real[:] = m.kernel.real[:plan.n_real].tolist()
    (c_get_op,), (p_get_op, p_int_op) = uc.gets, up.gets
    assert (c_get_op.type, p_get_op.type, p_int_op.type) == ("Real", "Real", "Integer")

    def vrs(values):
        return (ctypes.c_uint * len(values))(*values), ctypes.c_size_t(len(values))

    def view(vec, size, op):
        return (size * len(op.vrs)).from_buffer(vec, op.first * ctypes.sizeof(size))

    (c_in_vr, c_in_k), (p_in_vr, p_in_k) = vrs(c_set_op.vrs), vrs(p_set_op.vrs)
    c_in, p_in = (c_double * 2)(), (c_double * 2)()
    (c_out_vr, c_out_k), c_out = vrs(c_get_op.vrs), view(real, c_double, c_get_op)
    (p_out_vr, p_out_k), p_out = vrs(p_get_op.vrs), view(real, c_double, p_get_op)
    (p_int_vr, p_int_k), p_int = vrs(p_int_op.vrs), view(ints, ctypes.c_int, p_int_op)
    ci, pi = c.inst, p.inst
    cc, pc = ci.component, pi.component
    # function objects of their own (no argtypes) of the instances' handles; with release
    # the loaded libraries through ctypes.CDLL handles: the same functions
    cl, pl = ((ctypes.CDLL(i.dll._name, handle=i.dll._handle) if release else i.dll) for i in (ci, pi))
    c_set, c_step, c_get = cl["fmi2SetReal"], cl["fmi2DoStep"], cl["fmi2GetReal"]
    p_set, p_step, p_get, p_geti = pl["fmi2SetReal"], pl["fmi2DoStep"], pl["fmi2GetReal"], pl["fmi2GetInteger"]
    T, Hs = c_double(), c_double(m.h)
    t0, h, N = m.t0, m.h, m.N
    j_x = plan.slots["plant.x_p"][1]
    xs = [real[j_x]] + [0.0] * N
    try:
        start = time.thread_time()
        for n in range(N):
            T.value = t0 + n * h
            c_in[0] = real[j_xp]
            c_in[1] = sig_r[n]
            c_set(cc, c_in_vr, c_in_k, c_in)
            c_step(cc, T, Hs, 1)
            c_get(cc, c_out_vr, c_out_k, c_out)
            p_in[0] = real[j_u]
            p_in[1] = sig_k[n]
            p_set(pc, p_in_vr, p_in_k, p_in)
            p_step(pc, T, Hs, 1)
            p_get(pc, p_out_vr, p_out_k, p_out)
            p_geti(pc, p_int_vr, p_int_k, p_int)
            xs[n + 1] = real[j_x]
        elapsed = time.thread_time() - start
    finally:
        m.free()
    return elapsed, np.array(xs)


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
    t0 = time.thread_time()
    for n in range(N):
        t = n * H
        u = ctrl.sample(ref(t), plant.x_p)
        plant.set_inputs(u=u, K_i=leak(t))
        plant.advance(H)
        xs[n + 1] = plant.x_p
    return time.thread_time() - t0, xs


def bench_libcosim(stop, backend="python"):
    from libcosimpy.CosimEnums import CosimVariableType
    from libcosimpy.CosimExecution import CosimExecution
    from libcosimpy.CosimLogging import CosimLogLevel, log_output_level
    from libcosimpy.CosimManipulator import CosimManipulator
    from libcosimpy.CosimObserver import CosimObserver
    from libcosimpy.CosimSlave import CosimLocalSlave

    from fmu_build.builtin import fmu_path

    path = native_path if backend == "native" else fmu_path
    log_output_level(CosimLogLevel.WARNING)
    ex = CosimExecution.from_step_size(step_size=int(round(H * 1e9)))
    ctrl = ex.add_local_slave(CosimLocalSlave(fmu_path=str(path("QFT_FTC")), instance_name="ctrl"))
    plant = ex.add_local_slave(CosimLocalSlave(fmu_path=str(path("EHA")), instance_name="plant"))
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
    t0 = time.process_time()
    for n in range(N):
        t = n * H
        set_real(ctrl, r_vr, [ref(t)])
        set_real(plant, k_vr, [leak(t)])
        ex.step(1)
    elapsed = time.process_time() - t0
    _, _, x = obs.time_series_real_samples(plant, vr[(plant, "x_p")], 0, N + 1)
    return elapsed, np.asarray(x)


def _limit_library():
    """benchmarks/c/limit.c compiled by the project's builder, cached by a hash of its source."""
    import hashlib
    import shutil
    import tempfile

    import fmpy

    from fmu_build.builtin import cache_root
    from fmu_build.native import builder

    src = ROOT / "benchmarks" / "c" / "limit.c"
    headers = Path(fmpy.__file__).resolve().parent / "c-code"
    key = hashlib.sha256(src.read_bytes() + Path(builder.__file__).read_bytes()).hexdigest()[:12]
    out = cache_root() / f"bench-limit-{key}" / "limit.so"
    if not out.is_file():
        with tempfile.TemporaryDirectory() as stage:
            shutil.copyfile(src, Path(stage) / "limit.c")
            for h in ("fmi2Functions.h", "fmi2FunctionTypes.h", "fmi2TypesPlatform.h"):
                shutil.copyfile(headers / h, Path(stage) / h)
            builder.compile_library(Path(stage), ["limit.c"], out)
    lib = ctypes.CDLL(str(out))
    lib.limit_run.argtypes = [ctypes.c_int, ctypes.POINTER(ctypes.c_char_p), ctypes.POINTER(ctypes.c_double)]
    lib.limit_run.restype = ctypes.c_int
    return lib


def bench_limit(stop):
    """(L): the native FMUs of the Fig 10 loop stepped by benchmarks/c/limit.c with the
    FMI calls (a') makes for the scenario's variables, the connections hard-wired, the
    reference and leakage precomputed (the scenario's signals on the master's grid);
    its CPU time is measured in C."""
    import tempfile

    from fmpy import extract, read_model_description

    from cosim import scenario

    sc = scenario.load(SCENARIO, {"experiment.stop_time": stop}, backend="native")
    N = sc.experiment.n_steps
    grid = sc.experiment.start_time + sc.experiment.step_size * np.arange(N)
    sig = np.column_stack([sc.signals["ref"].signal.values(grid), sc.signals["leak"].signal.values(grid)])
    args = []
    vrs = {}
    with tempfile.TemporaryDirectory() as tmp:
        for inst, name in (("ctrl", "QFT_FTC"), ("plant", "EHA")):
            path = native_path(name)
            md = read_model_description(str(path))
            d = Path(extract(str(path), unzipdir=str(Path(tmp) / inst)))
            vrs[inst] = {v.name: v.valueReference for v in md.modelVariables}
            args += [str(d / "binaries" / "linux64" / f"{name}.so"), md.guid, (d / "resources").as_uri()]
        (Path(tmp) / "sig.bin").write_bytes(np.ascontiguousarray(sig).tobytes())
        c, p = vrs["ctrl"], vrs["plant"]
        par = {**sc.fmus["ctrl"].parameters, **sc.fmus["plant"].parameters}
        args += [str(Path(tmp) / "sig.bin"), str(N), repr(sc.experiment.step_size), repr(par["Ts"]),
                 repr(par["m_L"]), repr(par["k"]),
                 *map(str, (c["Ts"], c["y"], c["r"], c["u"], c["e"], p["m_L"], p["k"], p["u"], p["K_i"], p["x_p"],
                            p["Q_l_lpm"], p["p_L"], p["quadrant"])), str(Path(tmp) / "x.bin")]
        argv = (ctypes.c_char_p * 27)(b"limit", *[a.encode() for a in args])
        cpu = ctypes.c_double()
        rc = _limit_library().limit_run(27, argv, ctypes.byref(cpu))
        assert rc == 0, f"limit_run returned {rc}"
        xs = np.frombuffer((Path(tmp) / "x.bin").read_bytes(), dtype=np.float64)
    return cpu.value, xs


def bench_native_plant(stop, u, k_i):
    """The native EHA alone: set the recorded inputs, step."""
    from fmpy import read_model_description

    from cosim.fmi import Instance, c_double, shared_log

    path = native_path("EHA")
    md = read_model_description(str(path))
    vrs = {v.name: v.valueReference for v in md.modelVariables}
    inst = Instance("plant", path, md, shared_log(), 0.0)
    comp = inst.component
    par_vr, par = (ctypes.c_uint * 2)(vrs["m_L"], vrs["k"]), (c_double * 2)(300.0, 130e3)
    in_vr, buf, two = (ctypes.c_uint * 2)(vrs["u"], vrs["K_i"]), (c_double * 2)(), ctypes.c_size_t(2)
    assert inst.setup_experiment(0.0, stop) <= 1
    assert inst.call("fmi2SetReal", par_vr, two, par) <= 1
    assert inst.enter_initialization_mode() <= 1 and inst.exit_initialization_mode() <= 1
    set_real, do_step = inst.dll["fmi2SetReal"], inst.dll["fmi2DoStep"]
    T, Hs = c_double(), c_double(H)
    N = int(round(stop / H))
    try:
        t0 = time.thread_time()
        for n in range(N):
            T.value = n * H
            buf[0] = u[n]
            buf[1] = k_i[n]
            set_real(comp, in_vr, two, buf)
            do_step(comp, T, Hs, 1)
        elapsed = time.thread_time() - t0
    finally:
        inst.terminate()
        inst.free()
    return elapsed, None


#: Variants run back to back in every round, ``PAIR_RUNS`` times (their order alternating),
#: so that each ratio of the two sees one load of the shared machine: a'/L is the median
#: over rounds of the median of a round's ratios. (a') and (L) take about 5 ms each, and
#: over the variants of a round the load of the machine changes by more than the target's
#: margin.
PAIRS = {"an": "L"}
PAIR_RUNS = 5


def _order(names, r):
    """Round r's order: ``names`` rotated by r, each ``PAIRS`` pair as one tuple in
    the place of its first variant (reversed in odd rounds)."""
    partners = {b for a, b in PAIRS.items() if a in names and b in names}
    rest = [n for n in names if n not in partners]
    out = []
    for n in rest[r % len(rest):] + rest[:r % len(rest)]:
        pair = (n, PAIRS[n]) if PAIRS.get(n) in partners else None
        out.append(n if pair is None else pair if r % 2 == 0 else pair[::-1])
    return out


def _pair(variants, pair, last):
    """Run a pair ``PAIR_RUNS`` times, alternating which goes first: the median CPU
    time of each and the median of the ratios first / second of ``PAIRS`` order."""
    ts = {n: [] for n in pair}
    for j in range(PAIR_RUNS):
        for n in (pair if j % 2 == 0 else pair[::-1]):
            t, last[n] = variants[n]()
            ts[n].append(t)
    a, b = sorted(pair, key=lambda n: n not in PAIRS)
    return {n: statistics.median(v) for n, v in ts.items()}, statistics.median(
        [x / y for x, y in zip(ts[a], ts[b])])


def _rounds(variants, repeat):
    """Run every variant once per round (each ``PAIRS`` pair ``PAIR_RUNS`` times), the
    order rotated each round (``_order``).

    Returns the median CPU time per variant, the last output per variant and the
    median over rounds of the per-round difference a - d (and a' - d') and of each
    pair's per-round ratio ("an/L")."""
    times = {name: [] for name in variants}
    ratios = {f"{a}/{b}": [] for a, b in PAIRS.items() if a in variants and b in variants}
    last = {}
    for r in range(repeat):
        for step in _order(list(variants), r):
            if isinstance(step, tuple):
                med, ratio = _pair(variants, step, last)
                for n, t in med.items():
                    times[n].append(t)
                a = step[0] if step[0] in PAIRS else step[1]
                ratios[f"{a}/{PAIRS[a]}"].append(ratio)
            else:
                t, last[step] = variants[step]()
                times[step].append(t)
    diffs = {f"{a}-{d}": statistics.median([x - y for x, y in zip(times[a], times[d])])
             for a, d in (("a", "d"), ("ag", "dg"), ("an", "dn")) if a in times and d in times}
    diffs.update({k: statistics.median(v) for k, v in ratios.items()})
    return {name: statistics.median(ts) for name, ts in times.items()}, last, diffs


def main(argv=None):
    ap = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    ap.add_argument("--stop-time", type=float, default=20.0, help="simulated time [s] (default 20)")
    ap.add_argument("--repeat", type=int, default=5, help="rounds, medians taken (default 5)")
    ap.add_argument("--no-libcosim", action="store_true", help="skip (b) and (b')")
    ap.add_argument("--no-native", action="store_true", help="skip the native variants")
    ap.add_argument("--baseline", nargs=2, type=Path, metavar=("CTRL_FMU", "PLANT_FMU"),
                    help="also run (a0), (d0): (a), (d) on these pythonfmu FMUs (e.g. built "
                         "from an older revision), for an FMU-side A/B in the same run")
    args = ap.parse_args(argv)
    stop, N = args.stop_time, int(round(args.stop_time / H))
    native = not args.no_native

    variants = {
        "a": lambda: bench_master(stop),
        "c": lambda: bench_monolithic(stop),
        "d": lambda: bench_floor(stop),
        "ag": lambda: bench_master(stop, hold_gil=False),
        "dg": lambda: bench_floor(stop, release=True),
    }
    if args.baseline:
        variants["a0"] = lambda: bench_master(stop, fmus=args.baseline)
        variants["d0"] = lambda: bench_floor(stop, fmus=args.baseline)
    if not args.no_libcosim:
        variants["b"] = lambda: bench_libcosim(stop)
    if native:
        variants["an"] = lambda: bench_master(stop, "native")
        variants["dn"] = lambda: bench_floor(stop, "native")
        variants["L"] = lambda: bench_limit(stop)
        if not args.no_libcosim:
            variants["bn"] = lambda: bench_libcosim(stop, "native")
    med, out, diffs = _rounds(variants, args.repeat)
    if native:  # (e) replays the inputs (a') computed
        res = out["an"]
        u, k_i = res["ctrl.u"], res["signal.leak"]
        med["e"] = _rounds({"e": lambda: bench_native_plant(stop, u, k_i)}, args.repeat)[0]["e"]
    return 1 if report(med, out, diffs, stop, N, args.repeat) else 0


GIL_LABEL = 'a / a" (GIL held / released)'
LABELS = {
    "a": "(a)  master, pythonfmu FMUs",
    "ag": "(a\") (a), GIL released per call",
    "a0": "(a0) (a) on the --baseline FMUs",
    "d0": "(d0) (d) on the --baseline FMUs",
    "b": "(b)  libcosim, pythonfmu FMUs",
    "c": "(c)  monolithic Python loop",
    "d": "(d)  bare FMI calls of (a)",
    "dg": "(d\") bare FMI calls of (a\")",
    "an": "(a') master, native FMUs",
    "bn": "(b') libcosim, native FMUs",
    "dn": "(d') bare FMI calls of (a')",
    "e": "(e)  native plant alone",
    "L": "(L)  the limit: C host, native FMUs",
}


def report(med, out, diffs, stop, N, repeat) -> list[str]:
    """Print the table of medians and the ratios against their targets; the names of
    the targets missed."""
    us = 1e6 / N
    print(f"Fig 10 loop, {stop:g} s simulated, h = {H:g} s, {N} communication steps; "
          f"CPU time of the stepping loop, median of {repeat} alternating rounds")
    print(f"{'variant':32s} {'CPU s':>8s} {'us/step':>9s} {'/ (c)':>7s}")
    for key, label in LABELS.items():
        if key in med:
            print(f"{label:32s} {med[key]:8.3f} {med[key] * us:9.2f} {med[key] / med['c']:7.2f}")
    a, c, d = med["a"], med["c"], med["d"]
    misses = []

    def target(name, value, limit, fmt="{:.2f}"):
        ok = "met" if value <= limit else "NOT met"
        if value > limit:
            misses.append(name)
        print(f"{name:34s} {fmt.format(value):>8s}  (target <= {fmt.format(limit)}: {ok})")

    print()
    target("a / c", a / c, 2.2)
    own = diffs["a-d"]  # per-round differences: the load of the shared machine cancels
    target("master's own cost (a - d) / a", own / a, 0.10, "{:.1%}")
    print(f"{'master overhead (a - d)':34s} {own * us:8.2f}  us per communication step "
          f"(difference of the medians: {(a - d) * us:.2f})")
    print(f"{GIL_LABEL:34s} {a / med['ag']:8.2f}")
    if "a0" in med:
        print(f"{'a / a0 (these FMUs / baseline)':34s} {a / med['a0']:8.2f}")
        print(f"{'d / d0 (these FMUs / baseline)':34s} {d / med['d0']:8.2f}")
    if "b" in med:
        print(f"{'b / a':34s} {med['b'] / a:8.2f}")
    if "an" in med:
        target("a' / c", med["an"] / c, 0.6)
        if "L" in med:
            target("a' / L (master / the limit)", diffs["an/L"], 1.3)
            print(f"{'  (ratio of the medians)':34s} {med['an'] / med['L']:8.2f}")
        if "bn" in med:
            target("a' / b'", med["an"] / med["bn"], 1.0)
        share = "e / a' (native plant share)"
        print(f"{share:34s} {med['e'] / med['an']:8.2f}")
        if "an-dn" in diffs:
            print(f"{'master overhead, native (a - d)':34s} {diffs['an-dn'] * us:8.2f}  us per communication step "
                  f"({diffs['an-dn'] / med['an']:.0%} of a')")
    _compare_trajectories(out)
    if misses:
        print(f"\ntargets missed: {', '.join(misses)}")
    return misses


def _compare_trajectories(out) -> None:
    """Assert that the variants which make the same calls give x_p bit for bit, and print
    the distance of the others from (a)."""
    xa = out["a"]["plant.x_p"]
    assert np.array_equal(out["d"], xa), "the floor's x_p differs from the master's: not the same calls"
    assert np.array_equal(out["dg"], xa), "(d\") differs from (a)"
    assert np.array_equal(out["ag"]["plant.x_p"], xa), "(a\") differs from (a)"
    if "a0" in out:
        assert np.array_equal(out["a0"]["plant.x_p"], xa), "the baseline FMUs' x_p differs"
        assert np.array_equal(out["d0"], xa), "(d0) differs from (a)"
        print("x_p of (a0) and (d0) equals that of (a) bit for bit")
    if "dn" in out:
        assert np.array_equal(out["dn"], out["an"]["plant.x_p"]), "(d') differs from (a')"
    print("\nx_p of (d) equals that of (a) bit for bit" + (", (d') that of (a')" if "dn" in out else ""))
    print(f"max |x_p(a) - x_p(c)| = {np.max(np.abs(xa - out['c'])):.3g} m")
    if "b" in out and len(out["b"]) == len(xa):
        print(f"max |x_p(a) - x_p(b)| = {np.max(np.abs(xa - out['b'])):.3g} m "
              "(libcosim's Jacobi loop: one step of delay)")
    if "an" in out:
        print(f"max |x_p(a) - x_p(a')| = {np.max(np.abs(xa - out['an']['plant.x_p'])):.3g} m")
    if "L" in out:
        assert np.array_equal(out["L"], out["an"]["plant.x_p"]), "(L) differs from (a')"
        print("x_p of (L) equals that of (a') bit for bit")


if __name__ == "__main__":
    import os

    code = main()
    sys.stdout.flush()
    os._exit(code)  # see cosim/run.py: pythonfmu FMUs can abort at interpreter exit
