"""The stepping loop: a fixed-step FMI 2.0 co-simulation master on fmpy's FMU2Slave.

``simulate(scenario, progress)`` instantiates every FMU of a validated
``cosim.scenario.Scenario`` (one extraction per .fmu file, shared by its instances
and cached for the process), applies parameters and start values, initializes
with connected values propagated, then steps with the fixed communication step
``h`` in Gauss-Seidel order (``graph.gauss_seidel_order``) or Jacobi. An FMU with
``step_multiple = M`` steps every M communication steps with step size M h (a
shorter last step if M does not divide the run); its outputs are held in between.

Hot path: per FMU and step one batched fmi2SetReal (fmi2SetInteger/Boolean only
when such inputs are connected), one fmi2DoStep and one batched fmi2GetReal (and
Integer/Boolean) into preallocated ctypes arrays. The FMI functions are called
directly (not through fmpy's wrappers, which raise on Discard) so that the status
is seen. Every FMU's get writes into one shared value vector; a row of it is
recorded per communication point.

A failing call (status Discard, Error or Fatal) ends the run: the result keeps the
rows up to the last communication point every FMU reached, and the error names the
FMU, the call, the time and the FMU's last log message.
"""
from __future__ import annotations

import atexit
import ctypes
import math
import shutil
import time as _time
from collections import deque
from dataclasses import dataclass, field
from pathlib import Path

import numpy as np

from .graph import gauss_seidel_order
from .scenario import Scenario, Variable

STATUS = ("OK", "Warning", "Discard", "Error", "Fatal", "Pending")

_c_double = ctypes.c_double
_c_int = ctypes.c_int
_c_uint = ctypes.c_uint


class FMUError(RuntimeError):
    """An FMU call failed; ``fmu``, ``function``, ``status`` (name), ``time`` [s]."""

    def __init__(self, fmu: str, function: str, status: int | None, time: float, detail: str = ""):
        self.fmu, self.function, self.time = fmu, function, time
        self.status = STATUS[status] if status is not None and 0 <= status < len(STATUS) else str(status)
        msg = f"{fmu}: {function} returned {self.status} at t = {time:.9g} s"
        super().__init__(msg + (f": {detail}" if detail else ""))


@dataclass
class Result:
    """Recorded trajectories: ``values[i, j]`` is column ``names[j]`` at ``time[i]``."""

    time: np.ndarray  # (n_rows,) [s]
    names: list[str]
    values: np.ndarray  # (n_rows, n_cols) float64; Integer/Boolean columns hold whole numbers
    types: list[str]  # Real | Integer | Boolean per column
    units: list[str | None]
    status: str  # "ok" | "fmu_error"
    error: str | None
    steps: int  # communication steps completed
    order: list[str]  # stepping order of the FMU instances
    init_time: float = 0.0  # wall time [s] of loading and initialization
    loop_time: float = 0.0  # wall time [s] of the stepping loop
    messages: list[str] = field(default_factory=list)  # FMU log messages (last 100)

    def __getitem__(self, name: str) -> np.ndarray:
        return self.values[:, self.names.index(name)]


# --- extraction cache ------------------------------------------------------------------

_EXTRACTED: dict[tuple, str] = {}


def _unzip(path: Path) -> str:
    """Extract an .fmu once per process (keyed by path, size and mtime)."""
    from fmpy import extract

    st = path.stat()
    key = (str(path), st.st_size, st.st_mtime_ns)
    d = _EXTRACTED.get(key)
    if d is None or not Path(d).is_dir():
        d = extract(str(path))
        _EXTRACTED[key] = d
    return d


@atexit.register
def _cleanup():
    for d in _EXTRACTED.values():
        shutil.rmtree(d, ignore_errors=True)


# --- FMU logger --------------------------------------------------------------------------


class _Log:
    """fmi2CallbackFunctions whose logger keeps the last messages per instance."""

    def __init__(self):
        from fmpy import calloc, free
        from fmpy.fmi2 import (
            fmi2CallbackAllocateMemoryTYPE,
            fmi2CallbackFreeMemoryTYPE,
            fmi2CallbackFunctions,
            fmi2CallbackLoggerTYPE,
        )

        self.messages: deque = deque(maxlen=100)
        self.callbacks = fmi2CallbackFunctions()
        self._logger = fmi2CallbackLoggerTYPE(self._log)
        self.callbacks.logger = self._logger
        self.callbacks.allocateMemory = fmi2CallbackAllocateMemoryTYPE(calloc)
        self.callbacks.freeMemory = fmi2CallbackFreeMemoryTYPE(free)
        self.install()

    def install(self) -> None:
        """Make this the process's FMU logger.

        fmpy's native logger proxy (it formats the variadic message in C) forwards
        to one Python logger per process, the last one installed, so every run
        installs ours again in case another fmpy user in the process took it.
        """
        try:
            from fmpy.logging import addLoggerProxy
        except Exception:  # pragma: no cover - platform without the proxy
            return
        # addLoggerProxy stores callbacks.logger and puts the proxy in its place:
        # restore the Python logger first, or the proxy would forward to itself.
        self.callbacks.logger = self._logger
        addLoggerProxy(ctypes.byref(self.callbacks))

    def _log(self, env, instance, status, category, message):
        inst = instance.decode("utf-8", "replace") if instance else "?"
        text = message.decode("utf-8", "replace") if message else ""
        label = STATUS[status] if 0 <= status < len(STATUS) else str(status)
        self.messages.append((inst, label, text.strip()))

    def last(self, instance: str) -> str:
        for inst, label, text in reversed(self.messages):
            if inst == instance and text:
                line = [ln for ln in text.splitlines() if ln.strip()]
                return line[-1].strip() if line else ""
        return ""


_LOG: _Log | None = None


def _shared_log() -> _Log:
    """One callbacks struct for the process: FMUs may keep its pointer (and log
    through it) after fmi2FreeInstance, so it must never be freed."""
    global _LOG
    if _LOG is None:
        _LOG = _Log()
    else:
        _LOG.install()
    _LOG.messages.clear()
    return _LOG


# --- the master ------------------------------------------------------------------------


class _Unit:
    """One FMU instance with its value references and buffers."""

    def __init__(self, name, cfg, slave, comp):
        self.name, self.cfg, self.slave, self.comp = name, cfg, slave, comp
        f = slave._functions
        self.fn = {k: f[k] for k in (
            "fmi2SetReal", "fmi2SetInteger", "fmi2SetBoolean", "fmi2SetString",
            "fmi2GetReal", "fmi2GetInteger", "fmi2GetBoolean", "fmi2DoStep",
        )}
        self.M = cfg.step_multiple
        self.out = {"Real": [], "Integer": [], "Boolean": []}  # variables fetched each step
        self.inp = {"Real": [], "Integer": [], "Boolean": []}  # (variable, source) set each step


def _kind(t: str) -> str:
    return "Integer" if t == "Enumeration" else t


def _set_values(unit: _Unit, items, t: float, label: str):
    """Set (Variable, value) pairs, batched by type; raises FMUError."""
    by_type: dict[str, list] = {}
    for var, value in items:
        by_type.setdefault(_kind(var.type), []).append((var.vr, value))
    for typ, pairs in by_type.items():
        n = len(pairs)
        vr = (_c_uint * n)(*[p[0] for p in pairs])
        if typ == "Real":
            buf = (_c_double * n)(*[p[1] for p in pairs])
        elif typ in ("Integer", "Boolean"):
            buf = (_c_int * n)(*[int(p[1]) for p in pairs])
        else:
            buf = (ctypes.c_char_p * n)(*[p[1].encode("utf-8") for p in pairs])
        st = unit.fn[f"fmi2Set{typ}"](unit.comp, vr, n, buf)
        if st > 1:
            raise FMUError(unit.name, f"fmi2Set{typ} ({label})", st, t)


def simulate(sc: Scenario, progress=None) -> Result:
    """Run the scenario; ``progress(n_done, n_total)`` is called about 200 times.

    Never raises for FMU failures: they end up in ``Result.status``/``error``.
    """
    from fmpy.fmi2 import FMU2Slave

    t_wall = _time.perf_counter()
    ex = sc.experiment
    N, h, t0 = ex.n_steps, ex.step_size, ex.start_time
    log = _shared_log()
    names = list(sc.fmus)
    units: dict[str, _Unit] = {}
    dead: set[Path] = set()  # FMU files with a Fatal instance: no further calls
    error: str | None = None
    steps_done = 0

    # Inputs driven each step: connections and signals
    sig_values = {s: sc.signals[s].signal.values(t0 + h * np.arange(N + 1)).tolist() for s in sc.signals}
    edges, discrete = set(), {}
    for c in sc.connections:
        e = (c.src.fmu, c.dst.fmu)
        edges.add(e)
        discrete[e] = discrete.get(e, True) and c.src.variability == "discrete"
    if ex.order:
        order = list(ex.order)
    else:
        order = gauss_seidel_order(names, edges, {e for e, d in discrete.items() if d})

    # Which variables each FMU hands back each step
    fetch: dict[str, dict[str, list[Variable]]] = {n: {"Real": [], "Integer": [], "Boolean": []} for n in names}

    def want(var: Variable):
        lst = fetch[var.fmu][_kind(var.type)]
        if var not in lst:
            lst.append(var)

    for c in sc.connections:
        want(c.src)
    for key in sc.output.variables:
        if not key.startswith("signal."):
            want(sc.variable(key))

    # Shared value vectors (real, and int for Integer+Boolean), one slice per FMU
    pos: dict[str, tuple[str, int]] = {}
    n_real = n_int = 0
    for n in order:
        for var in fetch[n]["Real"]:
            pos[var.key] = ("r", n_real)
            n_real += 1
        for typ in ("Integer", "Boolean"):
            for var in fetch[n][typ]:
                pos[var.key] = ("i", n_int)
                n_int += 1
    cur_r = np.zeros(max(n_real, 1))
    cur_i = np.zeros(max(n_int, 1), dtype=np.int32)
    CUR_R = (_c_double * len(cur_r)).from_buffer(cur_r)
    CUR_I = (_c_int * len(cur_i)).from_buffer(cur_i)
    rec_r = np.zeros((N + 1, n_real))
    rec_i = np.zeros((N + 1, n_int), dtype=np.int32)

    rows = 0  # rows of valid results
    init_time = loop_time = 0.0
    try:
        # load, instantiate, parameters
        for n in names:
            cfg = sc.fmus[n]
            md = cfg.model_description
            try:
                slave = FMU2Slave(guid=md.guid, unzipDirectory=_unzip(cfg.path),
                                  modelIdentifier=md.coSimulation.modelIdentifier, instanceName=n)
            except Exception as e:
                raise FMUError(n, "loading the FMU", None, t0, str(e).splitlines()[0] if str(e) else type(e).__name__)
            comp = slave.fmi2Instantiate(n.encode(), 1, md.guid.encode(),
                                         Path(slave.unzipDirectory, "resources").as_uri().encode(),
                                         ctypes.byref(log.callbacks), 0, 1)
            if not comp:
                slave.freeLibrary()
                raise FMUError(n, "fmi2Instantiate", None, t0, log.last(n) or "returned NULL")
            slave.component = comp
            u = _Unit(n, cfg, slave, comp)
            units[n] = u
            st = slave._functions["fmi2SetupExperiment"](comp, 0, 0.0, t0, 1, ex.stop_time)
            if st > 1:
                raise FMUError(n, "fmi2SetupExperiment", st, t0, log.last(n))
            items = [(cfg.variables[k], v) for k, v in cfg.parameters.items()]
            items += [(cfg.variables[k], v) for k, v in cfg.start.items()]
            _set_values(u, items, t0, "parameters")

        # per-step buffers
        for n in order:
            u = units[n]
            for typ in ("Real", "Integer", "Boolean"):
                vars_ = fetch[n][typ]
                k = len(vars_)
                u.out[typ] = (k, (_c_uint * k)(*[v.vr for v in vars_]),
                              None if k == 0 else
                              (_c_double if typ == "Real" else _c_int) * k)
                if k:
                    base = pos[vars_[0].key][1]
                    arr = cur_r if typ == "Real" else cur_i
                    u.out[typ] = (k, u.out[typ][1], (u.out[typ][2]).from_buffer(arr, base * arr.itemsize))
                else:
                    u.out[typ] = (0, None, None)
            ins = {"Real": [], "Integer": [], "Boolean": []}
            for c in sc.connections:
                if c.dst.fmu == n:
                    ins[_kind(c.dst.type)].append((c.dst, ("conn", pos[c.src.key][1])))
            for s, scfg in sc.signals.items():
                for var in scfg.to:
                    if var.fmu == n:
                        ins["Real"].append((var, ("sig", sig_values[s])))
            for typ, lst in ins.items():
                k = len(lst)
                buf = ((_c_double if typ == "Real" else _c_int) * k)() if k else None
                copies = tuple((i, src[1]) for i, (_, src) in enumerate(lst) if src[0] == "conn")
                sigs = tuple((i, src[1]) for i, (_, src) in enumerate(lst) if src[0] == "sig")
                u.inp[typ] = (k, (_c_uint * k)(*[v.vr for v, _ in lst]) if k else None, buf, copies, sigs)

        # events by communication step index: applied before the FMUs step at t_n
        ev_at: dict[int, list] = {}
        for ev in sc.events:
            idx = max(0, math.ceil((ev.time - t0) / h - 1e-9))
            ev_at.setdefault(idx, []).extend(ev.set.values())

        def apply_events(idx, t):
            by_unit: dict[str, list] = {}
            for var, value in ev_at.get(idx, ()):
                by_unit.setdefault(var.fmu, []).append((var, value))
            for n, items in by_unit.items():
                _set_values(units[n], items, t, "event")

        def get_all(t):
            for n in order:
                u = units[n]
                for typ in ("Real", "Integer", "Boolean"):
                    k, vr, buf = u.out[typ]
                    if k:
                        st = u.fn[f"fmi2Get{typ}"](u.comp, vr, k, buf)
                        if st > 1:
                            raise FMUError(n, f"fmi2Get{typ}", st, t, log.last(n))

        def set_inputs(u, idx, t):
            for typ in ("Real", "Integer", "Boolean"):
                k, vr, buf, copies, sigs = u.inp[typ]
                if k:
                    src = CUR_R if typ == "Real" else CUR_I
                    for i, j in copies:
                        buf[i] = src[j]
                    for i, vals in sigs:
                        buf[i] = vals[idx]
                    st = u.fn[f"fmi2Set{typ}"](u.comp, vr, k, buf)
                    if st > 1:
                        raise FMUError(u.name, f"fmi2Set{typ}", st, t, log.last(u.name))

        # initialization: propagate connected values through the graph
        for n in names:
            st = units[n].slave._functions["fmi2EnterInitializationMode"](units[n].comp)
            if st > 1:
                raise FMUError(n, "fmi2EnterInitializationMode", st, t0, log.last(n))
        apply_events(0, t0)
        ev_at.pop(0, None)
        prev = None
        for _ in range(len(names) + 1):
            get_all(t0)
            snapshot = (cur_r.tobytes(), cur_i.tobytes())
            if snapshot == prev:
                break
            prev = snapshot
            for n in order:
                set_inputs(units[n], 0, t0)
        for n in names:
            st = units[n].slave._functions["fmi2ExitInitializationMode"](units[n].comp)
            if st > 1:
                raise FMUError(n, "fmi2ExitInitializationMode", st, t0, log.last(n))
        get_all(t0)
        if n_real:
            rec_r[0] = cur_r[:n_real]
        if n_int:
            rec_i[0] = cur_i[:n_int]
        rows = 1
        init_time = _time.perf_counter() - t_wall

        # --- the stepping loop -------------------------------------------------------
        t_loop = _time.perf_counter()
        plan = []
        for n in order:
            u = units[n]
            kR, vR, bR, cR, sR = u.inp["Real"]
            kI, vI, bI, cI, _ = u.inp["Integer"]
            kB, vB, bB, cB, _ = u.inp["Boolean"]
            f = u.fn
            plan.append((
                n, u.M, u.comp, f["fmi2DoStep"],
                f["fmi2SetReal"], kR, vR, bR, cR, sR,
                f["fmi2SetInteger"], kI, vI, bI, cI,
                f["fmi2SetBoolean"], kB, vB, bB, cB,
                f["fmi2GetReal"], *u.out["Real"],
                f["fmi2GetInteger"], *u.out["Integer"],
                f["fmi2GetBoolean"], *u.out["Boolean"],
            ))
        jacobi = ex.algorithm == "jacobi"
        ev_steps = sorted(ev_at)
        next_ev = ev_steps.pop(0) if ev_steps else -1
        chunk = max(1, N // 200)
        next_prog = chunk if progress else -1
        view_r = cur_r[:n_real]
        view_i = cur_i[:n_int]
        stop = ex.stop_time

        def push_inputs(entry, n):
            """Set one FMU's inputs at step n; (unit, function, status) on failure."""
            (name, _, comp, _, setR, kR, vR, bR, cR, sR,
             setI, kI, vI, bI, cI, setB, kB, vB, bB, cB, *_) = entry
            if kR:
                for i, j in cR:
                    bR[i] = CUR_R[j]
                for i, vals in sR:
                    bR[i] = vals[n]
                st = setR(comp, vR, kR, bR)
                if st > 1:
                    return name, "fmi2SetReal", st
            if kI:
                for i, j in cI:
                    bI[i] = CUR_I[j]
                st = setI(comp, vI, kI, bI)
                if st > 1:
                    return name, "fmi2SetInteger", st
            if kB:
                for i, j in cB:
                    bB[i] = CUR_I[j]
                st = setB(comp, vB, kB, bB)
                if st > 1:
                    return name, "fmi2SetBoolean", st
            return None

        def pull_outputs(entry):
            """Get one FMU's recorded outputs; (unit, function, status) on failure."""
            (name, _, comp, *_, getR, gkR, gvR, gbR, getI, gkI, gvI, gbI,
             getB, gkB, gvB, gbB) = entry
            if gkR:
                st = getR(comp, gvR, gkR, gbR)
                if st > 1:
                    return name, "fmi2GetReal", st
            if gkI:
                st = getI(comp, gvI, gkI, gbI)
                if st > 1:
                    return name, "fmi2GetInteger", st
            if gkB:
                st = getB(comp, gvB, gkB, gbB)
                if st > 1:
                    return name, "fmi2GetBoolean", st
            return None

        failed = None  # (unit name, function, status)
        n = 0
        for n in range(N):
            t = t0 + n * h
            if n == next_ev:
                apply_events(n, t)
                next_ev = ev_steps.pop(0) if ev_steps else -1
            # phase 1 (Jacobi only): every FMU due takes its inputs from the last point
            if jacobi:
                for entry in plan:
                    if entry[1] > 1 and n % entry[1]:
                        continue
                    failed = push_inputs(entry, n)
                    if failed:
                        break
                if failed:
                    break
            # phase 2: step (Gauss-Seidel: set inputs, step, get outputs, FMU by FMU)
            for entry in plan:
                name, M, comp, do_step = entry[:4]
                if M > 1:
                    if n % M:
                        continue
                    hM = min(M, N - n) * h
                else:
                    hM = h
                if not jacobi:
                    failed = push_inputs(entry, n)
                    if failed:
                        break
                st = do_step(comp, t, hM, 1)
                if st > 1:
                    failed = (name, "fmi2DoStep", st)
                    break
                if jacobi:
                    continue
                failed = pull_outputs(entry)
                if failed:
                    break
            if failed:
                break
            # phase 3 (Jacobi only): outputs at t + h
            if jacobi:
                for entry in plan:
                    if entry[1] > 1 and n % entry[1]:
                        continue
                    failed = pull_outputs(entry)
                    if failed:
                        break
                if failed:
                    break
            rec_r[n + 1] = view_r
            if n_int:
                rec_i[n + 1] = view_i
            rows = n + 2
            if n == next_prog:
                progress(n + 1, N)
                next_prog += chunk
        else:
            n = N
        steps_done = n
        loop_time = _time.perf_counter() - t_loop
        if failed:
            raise FMUError(failed[0], failed[1], failed[2], t0 + n * h, log.last(failed[0]))
        if progress:
            progress(N, N)
    except FMUError as e:
        error = str(e)
        if e.status == "Fatal" and e.fmu in units:
            dead.add(units[e.fmu].cfg.path)
        if not init_time:
            init_time = _time.perf_counter() - t_wall
    finally:
        for n, u in units.items():
            if u.cfg.path in dead:
                continue  # after fmi2Fatal no call to that FMU is allowed
            try:
                if error is None:
                    u.slave._functions["fmi2Terminate"](u.comp)
                u.slave._functions["fmi2FreeInstance"](u.comp)
                # no dlclose: pythonfmu keeps Python objects whose code lives in the
                # library, and unloading it has been seen to abort the process at exit
            except Exception:  # pragma: no cover - cleanup must not mask the result
                pass

    # assemble the columns in the order of [output] variables
    time_col = t0 + h * np.arange(rows)
    if rows == N + 1:
        time_col[-1] = stop if N else t0
    cols, types, units_ = [], [], []
    for key in sc.output.variables:
        if key.startswith("signal."):
            cols.append(np.asarray(sig_values[key[7:]][:rows]))
            types.append("Real")
            units_.append(None)
            continue
        var = sc.variable(key)
        kind, j = pos[key]
        cols.append(rec_r[:rows, j] if kind == "r" else rec_i[:rows, j].astype(float))
        types.append(_kind(var.type))
        units_.append(var.unit)
    values = np.column_stack(cols) if cols else np.zeros((rows, 0))
    return Result(
        time=time_col, names=list(sc.output.variables), values=values, types=types, units=units_,
        status="ok" if error is None else "fmu_error", error=error, steps=steps_done, order=order,
        init_time=init_time, loop_time=loop_time,
        messages=[f"[{lab}] {inst}: {txt}" for inst, lab, txt in log.messages],
    )
