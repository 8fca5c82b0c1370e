"""The co-simulation master: a fixed-step FMI 2.0 master whose stepping loop is a C kernel.

``simulate(scenario)`` runs a validated ``cosim.scenario.Scenario``. Its run plan
(``cosim.plan.make_plan``: units in stepping order, their calls, the value slots,
what is recorded, the events) is data, executed by the stepping kernel
(``cosim.kernel``, C) a chunk of communication steps at a time; this module
orchestrates, in four phases, the methods of ``Master``:

``instantiate``
    the kernel built (or found in the cache) first, then every FMU instance (one
    extraction per .fmu file, shared by its instances and cached for the process),
    its experiment set up, parameters and start values set, the plan checked
    against the model descriptions and laid out for the kernel;
``initialize``
    initialization mode, events at the start time, connected values propagated
    through the graph until they no longer change, then the first row recorded;
``run``
    chunks of steps: between two chunks Python applies the events of the point
    reached, evaluates the signals over the next chunk (``Signal.values``,
    vectorized), polls ``should_stop``, reports progress, paces to wall time
    (``real_time``) and appends the recorded rows. The chunk length adapts so that
    a chunk takes about ``CHUNK_SECONDS`` of wall time (of simulated time divided by
    the real-time factor when pacing), which bounds how late an interrupt, the
    progress bar and the pacing answer;
``collect``
    the recorded rows as a ``Result``, columns in the order of ``[output] variables``.

The stepping itself (``cosim/kernel/kernel.c``): from t_n = t_0 + n h to t_n + h, in
Gauss-Seidel order (``graph.gauss_seidel_order``) each FMU sets its inputs, steps and
gets its outputs in turn; with Jacobi every FMU first sets its inputs from the
previous point, then all step, then all get. An FMU with ``step_multiple = M`` steps
every M communication steps with step size M h; its outputs are got only at its own
communication points (after the step that reaches one), so between them the others
see, and the rows record, its outputs of its last point at or before t (causal).
Every FMU's last step is what is left to the stop time (``cosim.plan.final_step``),
so the run ends at the stop time exactly and an FMU told it (``stopTimeDefined``) is
never stepped past it. A row of the recorded values is
kept every ``[output] interval`` (and at the last point reached).

A failing call (status Discard, Error or Fatal, or a Python error a pythonfmu slave
left set) ends the run: the result keeps the rows up to the last communication point
every FMU reached, and the error names the FMU, the call, the time and the FMU's last
log message. ``should_stop()``, polled between chunks, ends the run the same way with
status "interrupted".
"""
from __future__ import annotations

import time as _time
from dataclasses import dataclass, field

import numpy as np

from . import kernel as _kernel
from .fmi import CTYPE, STATUS, FMUError, Instance, PythonError, c_double, c_size_t, c_uint, shared_log
from .plan import Plan, kind_of, make_plan
from .scenario import Scenario

__all__ = ["CHUNK_SECONDS", "STATUS", "FMUError", "LoopError", "Master", "Result", "Unit", "simulate"]

#: Wall time [s] a chunk of steps aims at: the latency of interrupts, progress and pacing.
CHUNK_SECONDS = 0.05
#: Bounds of the chunk length [steps]: the first chunk, and the longest. The longest
#: keeps each array of a chunk (the time grid, a signal's values and numpy's
#: temporaries, 8 bytes per step) below glibc's 128 kB mmap threshold: larger arrays
#: are fresh pages from the OS each time, and evaluating the signals then costs about
#: 3 times as much per step (benchmarks/cosim_speed.py, a').
CHUNK_FIRST, CHUNK_MAX = 64, 1 << 13
@dataclass
class Result:
    """Recorded trajectories: ``values[i, j]`` is column ``names[j]`` at ``time[i]``.

    Parameters
    ----------
    time : numpy.ndarray
        (n_rows,) communication points recorded [s].
    names : list of str
        Column names, "fmu.var" or "signal.name".
    values : numpy.ndarray
        (n_rows, n_cols) float64; Integer/Boolean columns hold whole numbers, String
        columns NaN (their values are in ``text``).
    types : list of str
        "Real", "Integer", "Boolean" or "String" per column.
    units : list of str or None
        Unit per column (None without one).
    status : str
        "ok", "terminated" (an FMU ended the run before the stop time, as FMI 2.0
        allows: fmi2Discard with fmi2Terminated), "fmu_error" or "interrupted".
    error : str or None
        The failed call (FMU, function, status, time [s], last log line).
    steps : int
        Communication steps completed.
    order : list of str
        Stepping order of the FMU instances.
    init_time : float
        Wall time [s] of loading and initialization.
    loop_time : float
        Wall time [s] of the stepping loop.
    messages : list of str
        FMU log messages (the last 100).
    ended : (str, float) or None
        Status "terminated": the FMU that terminated and its last successful time [s]
        (the time of the last row).
    loop_iterations : int
        ``[experiment] loops = "iterate"``: the most iterations a communication step
        (or initialization) took.
    text : dict of str to list of str
        The values of the String columns per row (their ``values`` column is NaN).
    """

    time: np.ndarray  # (n_rows,) [s]
    names: list[str]
    values: np.ndarray  # (n_rows, n_cols) float64; Integer/Boolean columns hold whole numbers
    types: list[str]  # Real | Integer | Boolean per column
    units: list[str | None]
    status: str  # "ok" | "terminated" | "fmu_error" | "interrupted"
    error: str | None
    steps: int  # communication steps completed
    order: list[str]  # stepping order of the FMU instances
    init_time: float = 0.0  # wall time [s] of loading and initialization
    loop_time: float = 0.0  # wall time [s] of the stepping loop
    messages: list[str] = field(default_factory=list)  # FMU log messages (last 100)
    ended: tuple[str, float] | None = None  # (FMU, time) when an FMU terminated the run
    loop_iterations: int = 0  # loops = "iterate": the most iterations a step took
    text: dict[str, list[str]] = field(default_factory=dict)  # String columns: their values per row

    def __getitem__(self, name: str) -> np.ndarray:
        return self.values[:, self.names.index(name)]


def _kind(t: str) -> str:
    return "Integer" if t == "Enumeration" else t


class LoopError(FMUError):
    """An algebraic loop whose values did not agree within the iterations allowed.

    Parameters
    ----------
    loop : cosim.loops.Loop
        The loop.
    iterations : int
        The iterations made.
    change : float
        The largest change of its values in the last one.
    time : float
        The communication point [s].
    """

    def __init__(self, loop, iterations: int, change: float, time: float):
        RuntimeError.__init__(self, f"algebraic loop {loop.describe()}: no convergence in {iterations} "
                                    f"iterations at t = {time:.9g} s (last change {change:.3g})")
        self.fmu, self.function, self.time, self.status = ", ".join(loop.fmus), "loop iteration", time, "Discard"


# --- one FMU instance --------------------------------------------------------------------


class Unit:
    """One FMU instance: its FMI adapter and the values set outside the stepping loop.

    Parameters
    ----------
    name : str
        Instance name.
    cfg : cosim.scenario.FMUConfig
        Its scenario entry.
    inst : cosim.fmi.Instance
        The instantiated FMU.
    log : cosim.fmi.Log
        The logger whose last message of this instance goes into errors.
    """

    def __init__(self, name: str, cfg, inst: Instance, log):
        self.name, self.cfg, self.inst, self.log = name, cfg, inst, log

    def set_values(self, items, t: float, label: str) -> None:
        """Set (Variable, value) pairs once (parameters, start values, events), batched by type.

        Parameters
        ----------
        items : iterable of (Variable, value)
            Variables of this instance and the values to set.
        t : float
            Time [s] for the error message.
        label : str
            What is set ("parameters", "event"), named in the error.
        """
        by_type: dict[str, list] = {}
        for var, value in items:
            by_type.setdefault(kind_of(var.type), []).append((var.vr, value))
        for typ, pairs in by_type.items():
            n = len(pairs)
            vr = (c_uint * n)(*[p[0] for p in pairs])
            if typ == "Real":
                buf = (c_double * n)(*[p[1] for p in pairs])
            elif typ in ("Integer", "Boolean"):
                buf = (CTYPE[typ] * n)(*[int(p[1]) for p in pairs])
            else:
                buf = (CTYPE[typ] * n)(*[p[1].encode("utf-8") for p in pairs])
            st = self.inst.call(f"fmi2Set{typ}", vr, c_size_t(n), buf, time=t)
            if st > 1:
                raise FMUError(self.name, f"fmi2Set{typ} ({label})", st, t)


# --- the master --------------------------------------------------------------------------


class Master:
    """The co-simulation of one scenario: ``instantiate``, ``initialize``, ``run``, ``collect``.

    Parameters
    ----------
    sc : Scenario
        A validated scenario (``cosim.scenario.load``).
    sanitize : bool, optional
        Run the AddressSanitizer+UBSan build of the kernel (the process must have the
        ASan runtime preloaded); default ``cosim.kernel.sanitize_default()``.
    """

    def __init__(self, sc: Scenario, sanitize: bool | None = None):
        self.sc = sc
        self.sanitize = _kernel.sanitize_default() if sanitize is None else sanitize
        self.plan: Plan = make_plan(sc)
        p = self.plan
        self.N, self.h, self.t0, self.stop = p.n_steps, p.step_size, p.start_time, p.stop_time
        self.names, self.order, self.every = list(sc.fmus), p.order, p.every
        self.log = shared_log()
        self.units: dict[str, Unit] = {}
        self.kernel: _kernel.Kernel | None = None
        self.dead: set = set()  # FMU files with a Fatal instance: no further calls
        self.broken: set = set()  # instances whose last call returned Error or Fatal
        self.initialized = False  # every instance left initialization mode
        self.ended: tuple[str, float] | None = None  # (FMU, time) of an FMU that terminated the run
        self.end_time: float | None = None  # time of a last row between two points
        self.status, self.error, self.steps = "ok", None, 0
        self.init_time = self.loop_time = 0.0
        self.events = {n: list(items) for n, items in p.events.items()}
        self.started = False  # the first row is recorded
        ex = sc.experiment
        self.iterate = ex.loops == "iterate" and bool(sc.loops)
        self.tol, self.max_iterations = ex.loop_tolerance, ex.loop_iterations
        # per loop, the value slots of its connections' sources (what its inputs read)
        self.watch = [sorted({p.slots[c.src.key] for c in lp.connections}) for lp in sc.loops]
        self.iterations = 0  # "iterate": the most iterations a step (or initialization) took
        # blocks of rows: (real, int, the recorded strings row after row)
        self.recorded: list[tuple[np.ndarray, np.ndarray, list[str]]] = []

    # --- the four phases ---

    def instantiate(self) -> None:
        """Build the kernel (before any FMU is loaded), then load and instantiate every
        FMU (declaration order), set up the experiment, set parameters and start
        values; check the plan against the FMUs and lay it out for the kernel.

        Raises
        ------
        cosim.kernel.KernelBuildError
            No C compiler: one line naming what to install.
        FMUError
            A failed call.
        cosim.plan.PlanError
            The plan does not match the loaded FMUs.
        """
        _kernel.library_path(self.sanitize)
        t0 = self.t0
        for n in self.names:
            cfg = self.sc.fmus[n]
            inst = Instance(n, cfg.path, cfg.model_description, self.log, t0)
            unit = self.units[n] = Unit(n, cfg, inst, self.log)
            st = inst.setup_experiment(t0, self.stop)
            if st > 1:
                raise FMUError(n, "fmi2SetupExperiment", st, t0, self.log.last(n))
            items = [(cfg.variables[k], v) for k, v in cfg.parameters.items()]
            items += [(cfg.variables[k], v) for k, v in cfg.start.items()]
            unit.set_values(items, t0, "parameters")
        self.plan.check(self._types_of)
        self.kernel = _kernel.Kernel(self.plan, {n: u.inst for n, u in self.units.items()}, self.sanitize)

    def _types_of(self, name: str) -> dict[int, tuple[str, ...]]:
        """{value reference: the FMI types using it} of the FMU of instance ``name``
        (its model description; FMI 2.0 numbers value references per type)."""
        out: dict[int, tuple[str, ...]] = {}
        for v in self.sc.fmus[name].model_description.modelVariables:
            out[v.valueReference] = out.get(v.valueReference, ()) + (v.type,)
        return out

    def initialize(self) -> None:
        """Initialization mode: events at the start time, connected values propagated
        until they no longer change (at most one pass per FMU and one more); exit, get
        the outputs, record the first row. Raises FMUError."""
        t0, k = self.t0, self.kernel
        self._mode("fmi2EnterInitializationMode", "enter_initialization_mode")
        self.apply_events(0, t0)
        self.events.pop(0, None)
        sig0 = self.signal_chunk(0, 1)
        if self.iterate:
            self._initialize_loops(sig0)
        prev = None
        for _ in range(len(self.names) + 1):
            self._check(k.get_all(0))
            values = (k.real.tobytes(), k.ints.tobytes())
            if values == prev:
                break
            prev = values
            self._check(k.set_all(0, sig0))
        self._mode("fmi2ExitInitializationMode", "exit_initialization_mode")
        self.initialized = True
        self._check(k.get_all(0))
        self.record(k.recorded_now())
        self.started = True

    def _initialize_loops(self, sig0: np.ndarray) -> None:
        """"iterate": in initialization mode, set and get every FMU's connected values
        until the loops' values agree to the tolerance. Raises LoopError."""
        k, prev, worst = self.kernel, None, None
        for it in range(1, self.max_iterations + 1):
            self._check(k.get_all(0))
            cur = self._watched()
            worst = None if prev is None else self._disagreement(prev, cur)
            if prev is not None and worst is None:
                self.iterations = max(self.iterations, it)
                return
            prev = cur
            self._check(k.set_all(0, sig0))
        self._no_convergence(worst, self.t0)

    def _watched(self) -> list[np.ndarray]:
        """Per loop, the values of its watched slots now."""
        k = self.kernel
        return [np.array([k.real[j] if vec == "real" else float(k.ints[j]) for vec, j in w]) for w in self.watch]

    def _disagreement(self, prev: list, cur: list) -> tuple[int, float] | None:
        """(loop index, largest change) of the first loop whose values changed by more
        than ``tol * max(1, |value|)``; None when every loop agrees."""
        for i, (a, b) in enumerate(zip(prev, cur)):
            change = np.abs(b - a)
            if np.any(~(change <= self.tol * np.maximum(1.0, np.abs(b)))):
                return i, float(np.max(change))
        return None

    def _no_convergence(self, worst: tuple[int, float] | None, t: float):
        i, change = worst or (0, float("nan"))
        raise LoopError(self.sc.loops[i], self.max_iterations, change, t)

    def _iterated(self, n: int) -> int:
        """"iterate": step n again and again, every FMU due rolled back to point n
        (fmi2SetFMUstate) and the value slots restored between two tries, the loops'
        inputs reading the outputs of the last try, until they agree. Returns the
        point reached (n + 1, or n when an FMU terminated). Raises FMUError, LoopError."""
        k, t = self.kernel, self.t0 + n * self.h
        units = [self.units[u.name] for u in self.plan.units if n % u.step_multiple == 0]
        for u in units:
            st = u.inst.save_state(t)
            if st > 1:
                raise FMUError(u.name, "fmi2GetFMUstate", st, t, self.log.last(u.name))
        real0, ints0 = k.real.copy(), k.ints.copy()
        mark = len(self.recorded)
        prev = self._watched()
        for it in range(1, self.max_iterations + 1):
            reached = self._chunk(n, n + 1)
            if reached != n + 1:
                return reached
            cur = self._watched()
            worst = self._disagreement(prev, cur)
            if worst is None:
                self.iterations = max(self.iterations, it)
                return reached
            prev = cur
            del self.recorded[mark:]
            for u in units:
                st = u.inst.restore_state(t)
                if st > 1:
                    raise FMUError(u.name, "fmi2SetFMUstate", st, t, self.log.last(u.name))
            k.real[:], k.ints[:] = real0, ints0
            for w, values in zip(self.watch, cur):
                for (vec, j), v in zip(w, values):
                    (k.real if vec == "real" else k.ints)[j] = v
        self.steps = n
        self._no_convergence(worst, t)

    def _mode(self, function: str, method: str) -> None:
        for n in self.names:
            st = getattr(self.units[n].inst, method)()
            if st > 1:
                raise FMUError(n, function, st, self.t0, self.log.last(n))

    def _check(self, ok: bool) -> None:
        """Raise the FMUError of the kernel's failed call unless ``ok``."""
        if ok:
            return
        index, function, status, t = self.kernel.failed_call()
        name = self.plan.units[index].name
        raise FMUError(name, function, status, t, self.log.last(name))

    def record(self, rows: tuple[np.ndarray, np.ndarray, list[str]]) -> None:
        """Append a block of recorded rows.

        Parameters
        ----------
        rows : tuple
            (k, n recorded real) float64, (k, n recorded int) int32 and the k rows'
            recorded strings (list of str, row after row).
        """
        self.recorded.append(rows)

    def _drop_last_row(self) -> None:
        """Remove the last recorded row."""
        real, ints, strs = self.recorded[-1]
        if len(real) == 1:
            self.recorded.pop()
        else:
            self.recorded[-1] = (real[:-1], ints[:-1], strs[:len(strs) - len(self.kernel.rec_str)])

    def signal_chunk(self, n0: int, n1: int) -> np.ndarray:
        """The signal buffer of points ``n0 .. n1 - 1``.

        Parameters
        ----------
        n0, n1 : int
            The first point and the end (exclusive).

        Returns
        -------
        numpy.ndarray
            (n_signals, n1 - n0) float64: row j ``Signal.values`` of signal j at ``t0 + n h``.
        """
        buf = np.empty((max(1, len(self.plan.signals)), n1 - n0))
        grid = self.t0 + self.h * np.arange(n0, n1)
        for j, s in enumerate(self.plan.signals):
            buf[j] = self.sc.signals[s].signal.values(grid)
        return buf

    def apply_events(self, n: int, t: float) -> None:
        """Set the event assignments of point n, batched per FMU. Raises FMUError.

        Parameters
        ----------
        n : int
            Communication point.
        t : float
            Its time [s].
        """
        by_unit: dict[str, list] = {}
        for var, value in self.events.get(n, ()):
            by_unit.setdefault(var.fmu, []).append((var, value))
        for name, items in by_unit.items():
            self.units[name].set_values(items, t, "event")

    def run(self, progress=None, should_stop=None, real_time: float | None = None) -> None:
        """Step to the stop time in chunks, recording every ``[output] interval``; see ``simulate``.

        Sets ``steps``, ``status`` ("interrupted" when ``should_stop()`` said so) and
        ``loop_time``. Raises FMUError (``steps`` then counts the steps completed).

        Parameters
        ----------
        progress : callable, optional
            ``progress(n_done, n_total)``, after every chunk.
        should_stop : callable, optional
            Polled before every chunk.
        real_time : float, optional
            Pace to ``real_time`` simulated seconds per wall second.
        """
        N, k, n = self.N, self.kernel, 0
        pending = sorted(e for e in self.events if 0 < e < N)
        length, cap = CHUNK_FIRST, CHUNK_MAX
        if real_time is not None:
            cap = max(1, min(cap, int(CHUNK_SECONDS * real_time / self.h)))
        t_loop = _time.perf_counter()
        try:
            while n < N:
                if should_stop is not None and should_stop():
                    self.status = "interrupted"
                    break
                if n in self.events:
                    self.apply_events(n, self.t0 + n * self.h)
                while pending and pending[0] <= n:
                    pending.pop(0)
                end = min(N, n + min(length, cap), pending[0] if pending else N)
                t_chunk, n0 = _time.perf_counter(), n
                n = self._iterated(n0) if self.iterate else self._chunk(n0, end)
                if self.status == "terminated":
                    break
                length = _adapt(length, _time.perf_counter() - t_chunk, n - n0)
                if progress is not None:
                    progress(n, N)
                if real_time is not None:
                    _pace(t_loop, n * self.h / real_time)
        except FMUError:
            n = self.steps  # the point the failed step started from
            raise
        finally:
            self.steps, self.loop_time = n, _time.perf_counter() - t_loop
        if n == N and N in self.events:
            self._events_at_stop()
        elif n % self.every and self.status != "terminated":
            self.record(k.recorded_now())

    def _events_at_stop(self) -> None:
        """Apply the events at the stop time, get every FMU's outputs and record the
        last row with them (in place of the row the last step recorded)."""
        k = self.kernel
        self.apply_events(self.N, self.stop)
        self._check(k.get_all(self.N))
        if self.N % self.every == 0:  # the kernel recorded point N: replace it
            self._drop_last_row()
        self.record(k.recorded_now())

    def _chunk(self, n0: int, n1: int) -> int:
        """Run steps n0 .. n1 - 1 in the kernel, append the recorded rows; returns n1.
        At a failed call: the row of the point reached (when it is not one already),
        then FMUError."""
        k, every = self.kernel, self.every
        rows = (n1 - n0) // every + 1
        rows_real = np.empty((rows, max(1, len(k.rec_real))))
        rows_int = np.empty((rows, max(1, len(k.rec_int))), dtype=np.int32)
        raised = None
        try:
            ok = k.run(n0, n1, self.signal_chunk(n0, n1), rows_real, rows_int)
        except Exception as exc:  # a Python error a slave left set (PyDLL handle)
            ok, raised = False, exc
        c = k.chunk
        done = int(c.n_rows)
        strs = k.string_rows(done)  # frees the kernel's copies
        if done:
            self.record((rows_real[:done, :len(k.rec_real)], rows_int[:done, :len(k.rec_int)], strs))
        if ok:
            return n1
        self.steps = reached = int(c.reached)
        if reached % every:
            self.record(k.snapshot())  # the last point every FMU reached
        if raised is None and self._terminated(reached):
            return reached
        if raised is not None:
            index, function, _, t = k.failed_call()
            raise PythonError(self.plan.units[index].name, function, raised, t) from None
        self._check(False)
        return n1  # pragma: no cover - _check raised

    def _terminated(self, n: int) -> bool:
        """After the kernel's failed call: True (status "terminated") when it was an
        fmi2DoStep that returned Discard from an FMU that says it has terminated
        (``Instance.terminated``). The outputs of every FMU are then got once more and
        recorded as the last row, at the FMU's last successful time (the point stepped
        from, point n, when it gives none), unless that is point n itself."""
        index, function, status, t = self.kernel.failed_call()
        if function != "fmi2DoStep" or status != 2:
            return False
        name = self.plan.units[index].name
        done, when = self.units[name].inst.terminated()
        if not done:
            return False
        when = t if when is None else min(max(when, t), self.stop)
        self.status, self.ended = "terminated", (name, when)
        self.log.messages.append((name, "OK", f"terminated at t = {when!r} s (fmi2Terminated after fmi2Discard)"))
        if when > t:
            self._check(self.kernel.get_all(n))
            self.record(self.kernel.recorded_now())
            self.end_time = when
        return True

    def fail(self, e: FMUError) -> None:
        """Record a failed call: status "fmu_error"; after Fatal that FMU file gets no calls.

        Parameters
        ----------
        e : FMUError
            The failure.
        """
        self.status, self.error = "fmu_error", str(e)
        if e.status in ("Error", "Fatal"):
            self.broken.add(e.fmu)
        if e.status == "Fatal" and e.fmu in self.units:
            self.dead.add(self.units[e.fmu].cfg.path)

    def free(self) -> None:
        """fmi2Terminate every instance whose state allows it (initialized, and its last
        call did not return Error or Fatal), then fmi2FreeInstance every instance (none
        of an FMU file with a Fatal instance); never raises."""
        for name, u in self.units.items():
            if u.cfg.path in self.dead:
                continue  # after fmi2Fatal no call to that FMU is allowed
            try:
                if self.initialized and name not in self.broken:
                    u.inst.terminate()
                u.inst.free_state()
                u.inst.free()
            except Exception:  # pragma: no cover - cleanup must not mask the result
                pass
        if self.kernel is not None:
            self.kernel.close()

    def rows(self) -> list[int]:
        """The communication points recorded.

        Returns
        -------
        list of int
            0, k, 2k, ... up to the last point reached, and that point (k = ``every``).
        """
        if not self.started:
            return []
        rows = list(range(0, self.steps + 1, self.every))
        return rows + [self.steps] if self.steps % self.every else rows

    def collect(self) -> Result:
        """The recorded rows, columns in the order of ``[output] variables``.

        Returns
        -------
        Result
            Times [s] and values of the recorded rows, with the run's status and timings.
        """
        rows = np.asarray(self.rows(), dtype=np.int64)
        time = self.t0 + self.h * rows
        if len(rows) and rows[-1] == self.N:
            time[-1] = self.stop
        if self.end_time is not None:
            time = np.append(time, self.end_time)
        rec = self.plan.recorded
        blocks = self.recorded or [(np.zeros((0, len(rec["real"]))), np.zeros((0, len(rec["int"])), np.int32), [])]
        real, ints = (np.concatenate([b[i] for b in blocks]) for i in (0, 1))
        strs = [s for b in blocks for s in b[2]]
        m = len(rec["str"])
        cols, types, units, text = [], [], [], {}
        for key in self.sc.output.variables:
            if key.startswith("signal."):
                cols.append(self.sc.signals[key[7:]].signal.values(time))
                types.append("Real")
                units.append(None)
                continue
            var = self.sc.variable(key)
            vec, j = self.plan.slots[key]
            if vec == "str":
                text[key] = strs[rec["str"].index(j)::m]
                cols.append(np.full(len(time), np.nan))
            else:
                cols.append(real[:, rec["real"].index(j)] if vec == "real" else
                            ints[:, rec["int"].index(j)].astype(float))
            types.append(kind_of(var.type))
            units.append(var.unit)
        return Result(
            time=time, names=list(self.sc.output.variables),
            values=np.column_stack(cols) if cols else np.zeros((len(time), 0)), types=types, units=units,
            status=self.status, error=self.error, steps=self.steps, order=self.order,
            init_time=self.init_time, loop_time=self.loop_time, ended=self.ended, loop_iterations=self.iterations,
            text=text,
            messages=[f"[{lab}] {inst}: {txt}" for inst, lab, txt in self.log.messages],
        )


def _adapt(length: int, elapsed: float, steps: int) -> int:
    """The next chunk length: about ``CHUNK_SECONDS`` at the pace of the last chunk
    (``steps`` in ``elapsed`` s), at most 4 times longer, within the bounds."""
    if steps < length:  # cut short by an event or the end: no measure of the pace
        return length
    target = int(steps * CHUNK_SECONDS / elapsed) if elapsed > 0 else 4 * length
    return max(1, min(CHUNK_MAX, 4 * length, target))


def _pace(t_start: float, wall: float) -> None:
    """Sleep until ``wall`` seconds after ``t_start`` (when more than 1 ms ahead)."""
    ahead = t_start + wall - _time.perf_counter()
    if ahead > 1e-3:
        _time.sleep(ahead)


def simulate(sc: Scenario, progress=None, should_stop=None, real_time: float | None = None) -> Result:
    """Run a scenario with the fixed-step master.

    Parameters
    ----------
    sc : Scenario
        A validated scenario (``cosim.scenario.load``).
    progress : callable, optional
        ``progress(n_done, n_total)`` [communication steps], called after every chunk
        (about every ``CHUNK_SECONDS``).
    should_stop : callable, optional
        Polled between chunks (about every ``CHUNK_SECONDS``); when it returns true the
        run ends with status "interrupted" and the rows up to the point reached.
    real_time : float, optional
        Pace the stepping to ``real_time`` simulated seconds per wall second.

    Returns
    -------
    Result
        Never raises for FMU failures: they end up in ``Result.status`` ("fmu_error")
        and ``Result.error``; the rows go up to the last point every FMU reached.

    Examples
    --------
    >>> from cosim.master import simulate
    >>> from cosim.scenario import load
    >>> res = simulate(load("scenarios/fig8_ftc_step.toml", {"experiment.stop_time": 0.5}))
    >>> res.status, res.names[:2], float(res.time[-1]), len(res.time)
    ('ok', ['plant.x_p', 'ctrl.u'], 0.5, 501)
    >>> round(float(res.values[-1, res.names.index("plant.x_p")]), 5)
    0.00429
    """
    t_wall = _time.perf_counter()
    m = Master(sc)
    try:
        m.instantiate()
        m.initialize()
        m.init_time = _time.perf_counter() - t_wall
        m.run(progress, should_stop, real_time)
    except FMUError as e:
        m.fail(e)
        if not m.init_time:
            m.init_time = _time.perf_counter() - t_wall
    finally:
        m.free()
    return m.collect()
