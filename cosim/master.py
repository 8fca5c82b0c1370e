"""The co-simulation master: a fixed-step FMI 2.0 / 3.0 master whose stepping loop is a C kernel.

Its units are co-simulation FMUs of either version (the kernel calls each through
the call table of its version), or Model Exchange FMUs integrated over every
communication step by ``cosim.me``.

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
    reached, evaluates the signals over the next chunks (``Signal.values``,
    vectorized, into a buffer that holds ``CHUNK_MAX`` + 1 points), polls
    ``should_stop``, reports progress, paces to wall time (``real_time``) and
    appends the recorded rows. The chunk length adapts so that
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
from .derivatives import InputDerivatives
from .fmi import STATUS, FMUError, Instance, PythonError, call_type, shared_log
from .me import instance
from .plan import Plan, kind_of, make_plan
from .recording import Recording
from .scenario import Scenario

__all__ = ["CHUNK_SECONDS", "STATUS", "FMUError", "LoopError", "Master", "Result", "Unit", "simulate"]

#: Wall time [s] a chunk of steps aims at: the latency of interrupts, progress and pacing.
CHUNK_SECONDS = 0.05
#: Bounds of the chunk length [steps]: the first chunk, and the longest. The longest
#: keeps the arrays of an evaluation of the signals (a signal's values and numpy's
#: temporaries, 8 bytes per point) below glibc's 128 kB mmap threshold: larger arrays
#: are fresh pages from the OS each time, and evaluating the signals then costs about
#: 3 times as much per step (benchmarks/cosim_speed.py, a').
CHUNK_FIRST, CHUNK_MAX = 64, 1 << 13
#: The size [bytes] of the recorded real values of a slab of rows (``cosim.kernel.RowSlab``,
#: the rows of many chunks; more when a chunk needs more): 4 MiB, numpy's threshold for
#: asking the OS for huge pages (``madvise``), so that writing the rows takes a page fault
#: per 2 MiB rather than per 4 kB (benchmarks/cosim_speed.py, a': about 5 % of its time).
SLAB_BYTES = 4 << 20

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
            st = self.inst.set_values(typ, [p[0] for p in pairs], [p[1] for p in pairs], time=t)
            if st > 1:
                raise FMUError(self.name, f"{self.inst.fn('Set' + typ)} ({label})", st, t)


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
    recording : cosim.recording.Recording, optional
        Receives the recorded rows of ``[output] variables`` after each chunk (default:
        one that keeps them all in memory).
    """

    def __init__(self, sc: Scenario, sanitize: bool | None = None, recording: Recording | None = None):
        self.sc = sc
        self.recording = recording if recording is not None else Recording(sc.output.variables)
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
        self.status, self.error, self.steps = "ok", None, 0
        self.init_time = self.loop_time = 0.0
        self.events = {n: list(items) for n, items in p.events.items()}
        self.layout = self._layout()  # where each [output] variables column comes from
        ex = sc.experiment
        self.iterate = ex.loops == "iterate" and bool(sc.loops)
        self.tol, self.max_iterations = ex.loop_tolerance, ex.loop_iterations
        # per loop, the value slots of its connections' sources (what its inputs read)
        self.watch = [sorted({p.slots[c.src.key] for c in lp.connections}) for lp in sc.loops]
        self.iterations = 0  # "iterate": the most iterations a step (or initialization) took
        self.derivatives = InputDerivatives(sc, p)  # canInterpolateInputs: stepped one point at a time
        # blocks of rows not yet final: (times, real, int, the recorded strings row after
        # row, the signals at the times (rows, signals) or None: evaluated when flushed)
        self.recorded: list[tuple] = []
        self._slab: _kernel.RowSlab | None = None  # where the kernel writes the rows
        self._signals = self._signal_buffer(CHUNK_MAX + 1)  # for the kernel's chunks
        self._held = (0, 0)  # the points whose signals it holds: n0 .. n1 - 1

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
            inst = instance(n, cfg, self.log, t0)
            unit = self.units[n] = Unit(n, cfg, inst, self.log)
            st = inst.setup_experiment(t0, self.stop)
            if st > 1:
                raise FMUError(n, inst.fn("SetupExperiment"), st, t0, self.log.last(n))
            items = [(cfg.variables[k], v) for k, v in cfg.parameters.items()]
            items += [(cfg.variables[k], v) for k, v in cfg.start.items()]
            unit.set_values(items, t0, "parameters")
        self.plan.check(self._types_of)
        self.kernel = _kernel.Kernel(self.plan, {n: u.inst for n, u in self.units.items()}, self.sanitize)

    def _types_of(self, name: str) -> dict[int, tuple[str, ...]]:
        """{value reference: the FMI types using it} of the FMU of instance ``name``
        (its model description, FMI 3.0 types as their call types; FMI 2.0 numbers value
        references per type)."""
        out: dict[int, tuple[str, ...]] = {}
        for v in self.sc.fmus[name].model_description.modelVariables:
            out[v.valueReference] = out.get(v.valueReference, ()) + (call_type(v.type),)
        return out

    def initialize(self) -> None:
        """Initialization mode: events at the start time, connected values propagated
        until they no longer change (at most one pass per FMU and one more); exit, get
        the outputs, record the first row. Raises FMUError."""
        t0, k = self.t0, self.kernel
        self._mode("EnterInitializationMode", "enter_initialization_mode")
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
        self._mode("ExitInitializationMode", "exit_initialization_mode")
        self.initialized = True
        self._check(k.get_all(0))
        self.record(k.recorded_now(), self._times([0]))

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
                raise FMUError(u.name, u.inst.fn("GetFMUstate"), st, t, self.log.last(u.name))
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
                    raise FMUError(u.name, u.inst.fn("SetFMUstate"), st, t, self.log.last(u.name))
            k.real[:], k.ints[:] = real0, ints0
            for w, values in zip(self.watch, cur):
                for (vec, j), v in zip(w, values):
                    (k.real if vec == "real" else k.ints)[j] = v
        self.steps = n
        self._no_convergence(worst, t)

    def _mode(self, function: str, method: str) -> None:
        for n in self.names:
            inst = self.units[n].inst
            st = getattr(inst, method)()
            if st > 1:
                raise FMUError(n, inst.fn(function), st, self.t0, self.log.last(n))

    def _check(self, ok: bool) -> None:
        """Raise the FMUError of the kernel's failed call unless ``ok``."""
        if ok:
            return
        index, function, status, t = self.kernel.failed_call()
        name = self.plan.units[index].name
        raise FMUError(name, function, status, t, self.log.last(name))

    def record(self, rows: tuple[np.ndarray, np.ndarray, list[str]], time: np.ndarray,
               signals: np.ndarray | None = None) -> None:
        """Append a block of recorded rows (kept until ``flush``).

        Parameters
        ----------
        rows : tuple
            (k, n recorded real) float64, (k, n recorded int) int32 and the k rows'
            recorded strings (list of str, row after row).
        time : numpy.ndarray or range
            (k,) their times [s], or their communication points (``_times``).
        signals : numpy.ndarray, optional
            (k, n signals): every signal at ``time`` (default: evaluated by ``flush``).
        """
        self.recorded.append((time, *rows, signals))

    def _times(self, points) -> np.ndarray:
        """The times [s] of communication points: t0 + n h, the stop time at point N."""
        points = np.asarray(points, dtype=np.int64)
        time = self.t0 + self.h * points
        if len(points) and points[-1] == self.N:  # only the last can be point N
            time[-1] = self.stop
        return time

    def _drop_last_row(self) -> None:
        """Remove the last recorded row (not yet flushed)."""
        time, real, ints, strs, sigs = self.recorded[-1]
        if len(real) == 1:
            self.recorded.pop()
        else:
            self.recorded[-1] = (time[:-1], real[:-1], ints[:-1], strs[:len(strs) - len(self.kernel.rec_str)],
                                 None if sigs is None else sigs[:-1])

    def flush(self, final: bool = False) -> None:
        """Hand the recorded blocks to ``recording``, as the ``[output] variables``
        columns (signals evaluated at the blocks' times).

        A recording that keeps every row and streams nothing (``Recording.live``
        false) gets them all at the end (``final``): a block's rows then stay in
        the kernel's buffers until the run ends, rather than being copied into
        columns in fresh memory after every chunk (benchmarks/cosim_speed.py, a':
        that copy costs about 0.05 us per step of 8 columns, most of it in page
        faults).

        Parameters
        ----------
        final : bool
            The run has ended: hand over every block.
        """
        if not (final or self.recording.live):
            return
        blocks, self.recorded = self.recorded, []
        for i, block in enumerate(blocks):
            blocks[i] = None  # each block's buffers freed once its columns are made
            self.recording.add(*self._columns(*block))

    def _layout(self) -> list[tuple[int, str, int]]:
        """Where each ``[output] variables`` column comes from: (column, source, index)
        with source "real" or "int" (a recorded slot, index in the recorded row),
        "signal" (index in ``plan.signals``) or "str"."""
        rec, out = self.plan.recorded, []
        for col, key in enumerate(self.sc.output.variables):
            if key.startswith("signal."):
                out.append((col, "signal", self.plan.signals.index(key[7:])))
            else:
                src, slot = self.plan.slots[key]
                out.append((col, src, rec[src].index(slot)))
        return out

    def _columns(self, time, real, ints, strs, sigs) -> tuple[np.ndarray, np.ndarray, dict]:
        """A block's (time, values, text) in the order of ``[output] variables`` (a
        block given by its points gets their times here).

        Each column is copied on its own (a strided copy, a few ns per value; a fancy
        index over all columns at once costs several times as much per value)."""
        if isinstance(time, range):
            time = self._times(np.arange(time.start, time.stop, time.step))
        values = np.empty((len(time), len(self.layout)))
        if sigs is None and any(src == "signal" for _, src, _ in self.layout):
            sigs = self._signals_at(time)
        rows, text = {"real": real, "int": ints, "signal": sigs}, {}
        m = len(self.plan.recorded["str"])
        for col, src, j in self.layout:
            if src == "str":
                values[:, col] = np.nan
                text[self.sc.output.variables[col]] = strs[j::m]
            else:
                values[:, col] = rows[src][:, j]
        return time, values, text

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
        return self._fill_signals(self._signal_buffer(n1 - n0), n0, n1)

    def _signal_buffer(self, points: int) -> tuple[np.ndarray, np.ndarray, np.ndarray, int]:
        """Room for the signals of ``points`` points: the buffer (n_signals, points), its
        address, and the step counts 0 .. points - 1 and room for the time grid."""
        buf = np.empty((max(1, len(self.plan.signals)), points))
        return buf, np.arange(points, dtype=float), np.empty(points), buf.ctypes.data

    def _fill_signals(self, room: tuple, n0: int, n1: int) -> np.ndarray:
        """The signals of points ``n0 .. n1 - 1`` into ``room`` (``_signal_buffer``):
        the buffer's first n1 - n0 columns. The time grid t0 + n h is made in place in
        the room's arrays (the same values as ``t0 + h * np.arange(n0, n1)``: its steps
        are whole numbers, exact in float64), as the signals go into a buffer reused from
        chunk to chunk: fresh arrays of a chunk's length cost more than the copies
        (benchmarks/cosim_speed.py, a')."""
        buf, steps, grid, _ = room
        m = n1 - n0  # at most the room's points
        grid = np.add(steps[:m], n0, out=grid[:m])
        grid *= self.h
        grid += self.t0
        for j, s in enumerate(self.plan.signals):
            buf[j, :m] = self.sc.signals[s].signal.values(grid)
        return buf[:, :m]

    def _chunk_signals(self, n0: int, n1: int) -> tuple[tuple[int, int], np.ndarray]:
        """The signals of points ``n0 .. n1 - 1`` in the reused buffer: (the address of
        point n0's and the buffer's row length, for ``Kernel.run``), and their columns.

        The buffer is filled for as many points from n0 on as it holds (to point N), so
        the short chunks of a run's start and those cut by events read the values of one
        evaluation: each ``Signal.values`` call costs some 10 us whatever its length
        (benchmarks/cosim_speed.py, a'). A longer buffer is made when the points do not
        fit."""
        first, end = self._held
        if not first <= n0 < n1 <= end:
            if n1 - n0 > self._signals[0].shape[1]:
                self._signals = self._signal_buffer(n1 - n0)
            first, end = n0, max(n1, min(self.N + 1, n0 + self._signals[0].shape[1]))
            self._fill_signals(self._signals, first, end)
            self._held = first, end
        buf, _, _, address = self._signals
        return (address + 8 * (n0 - first), buf.shape[1]), buf[:, n0 - first:n1 - first]

    def _room(self, n0: int, n1: int) -> tuple[_kernel.RowSlab, tuple[int, int]]:
        """The slab of recorded rows (a new one of ``SLAB_BYTES`` when the last is full)
        and the addresses of room in it for the rows of steps n0 .. n1 - 1."""
        slab, rows = self._slab, (n1 - n0) // self.every + 1
        where = None if slab is None else slab.room(rows)
        if where is None:
            k = self.kernel
            per_row = 8 * max(1, len(k.rec_real))
            slab = self._slab = _kernel.RowSlab(max(rows, -(-SLAB_BYTES // per_row)), len(k.rec_real), len(k.rec_int))
            where = slab.room(rows)
        return slab, where

    def _signals_at(self, time: np.ndarray) -> np.ndarray:
        """(len(time), n signals): every signal at ``time``."""
        return np.column_stack([self.sc.signals[s].signal.values(time) for s in self.plan.signals]
                               or [np.zeros(len(time))])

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
                if self.derivatives:
                    self.derivatives.before_step(n, self.t0 + n * self.h, k.real, self.units)
                    end = n + 1
                t_chunk, n0 = _time.perf_counter(), n
                n = self._iterated(n0) if self.iterate else self._chunk(n0, end)
                if self.status == "terminated":
                    break
                if n < N or N not in self.events:  # else the last row changes: _events_at_stop
                    self.flush()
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
            self.record(k.recorded_now(), self._times([n]))

    def _events_at_stop(self) -> None:
        """Apply the events at the stop time, get every FMU's outputs and record the
        last row with them (in place of the row the last step recorded)."""
        k = self.kernel
        self.apply_events(self.N, self.stop)
        self._check(k.get_all(self.N))
        if self.N % self.every == 0:  # the kernel recorded point N: replace it
            self._drop_last_row()
        self.record(k.recorded_now(), self._times([self.N]))

    def _chunk(self, n0: int, n1: int) -> int:
        """Run steps n0 .. n1 - 1 in the kernel, append the recorded rows; returns n1.
        At a failed call: the row of the point reached (when it is not one already),
        then FMUError."""
        k, every = self.kernel, self.every
        slab, rows = self._room(n0, n1)
        raised = None
        # the signals at points n0 .. n1 - 1 for the kernel; with a live recording up to
        # n1, so that the rows recorded in (n0, n1] take theirs from it too
        where, sig = self._chunk_signals(n0, n1 + 1 if self.recording.live else n1)
        try:
            ok = k.run(n0, n1, where, rows)
        except Exception as exc:  # a Python error a slave left set (PyDLL handle)
            ok, raised = False, exc
        c = k.chunk
        done = int(c.n_rows)
        strs = k.string_rows(done)  # frees the kernel's copies
        if done:
            first = (n0 // every + 1) * every  # the first recorded point after n0
            points = range(first, first + every * done, every)
            at = None  # the signals at the rows' points: evaluated by flush, or copied from the chunk's buffer
            if self.recording.live and points[-1] != self.N:  # (at point N the time is the stop time)
                at = sig[:len(self.plan.signals), first - n0:first - n0 + every * done:every].T.copy()
            self.record((*slab.take(done), strs), points, at)
        if ok:
            return n1
        self.steps = reached = int(c.reached)
        if reached % every:
            self.record(k.snapshot(), self._times([reached]))  # the last point every FMU reached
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
        (``Instance.terminated``), or an fmi3DoStep whose terminateSimulation was true
        (its lastSuccessfulTime kept by the kernel). The outputs of every FMU are then got once more and
        recorded as the last row, at the FMU's last successful time (the point stepped
        from, point n, when it gives none), unless that is point n itself."""
        index, function, status, t = self.kernel.failed_call()
        name = self.plan.units[index].name
        if status == _kernel.TERMINATED:
            done, when = True, self.kernel.last_successful(index)
        elif function == "fmi2DoStep" and status == 2:
            done, when = self.units[name].inst.terminated()
        else:
            return False
        if not done:
            return False
        when = t if when is None else min(max(when, t), self.stop)
        self.status, self.ended = "terminated", (name, when)
        how = "terminateSimulation" if status == _kernel.TERMINATED else "fmi2Terminated after fmi2Discard"
        self.log.messages.append((name, "OK", f"terminated at t = {when!r} s ({how})"))
        if when > t:
            self._check(self.kernel.get_all(n))
            self.record(self.kernel.recorded_now(), np.array([when]))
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

    def collect(self) -> Result:
        """The recorded rows (``recording.finish``), columns in the order of ``[output] variables``.

        Returns
        -------
        Result
            Times [s] and values of the recorded rows, with the run's status and timings.
        """
        self.flush(final=True)
        time, values, text = self.recording.finish()
        types, units, strings = [], [], {}
        for key in self.sc.output.variables:
            if key.startswith("signal."):
                types.append("Real")
                units.append(None)
                continue
            var = self.sc.variable(key)
            types.append(kind_of(var.type))
            units.append(var.unit)
            if types[-1] == "String":
                strings[key] = text.get(key, [])
        return Result(
            time=time, names=list(self.sc.output.variables), values=values, types=types, units=units,
            status=self.status, error=self.error, steps=self.steps, order=self.order,
            init_time=self.init_time, loop_time=self.loop_time, ended=self.ended, loop_iterations=self.iterations,
            text=strings,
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


def simulate(sc: Scenario, progress=None, should_stop=None, real_time: float | None = None,
             recording: Recording | None = None) -> Result:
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
    recording : cosim.recording.Recording, optional
        Receives the recorded rows after each chunk (and may stream them to the results
        file); default: every row kept in memory.

    Returns
    -------
    Result
        The rows ``recording`` kept. Never raises for FMU failures: they end up in ``Result.status`` ("fmu_error")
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
    m = Master(sc, recording=recording)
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
