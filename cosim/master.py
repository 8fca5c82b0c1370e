"""The stepping loop: a fixed-step FMI 2.0 co-simulation master.

``simulate(scenario)`` runs a validated ``cosim.scenario.Scenario`` in four phases,
the methods of ``Master``:

``instantiate``
    every FMU instance (one extraction per .fmu file, shared by its instances and
    cached for the process), its experiment set up, parameters and start values set;
``initialize``
    initialization mode, events at the start time, connected values propagated
    through the graph until they no longer change, then the first row recorded;
``step(n)``
    one communication step from t_n = t_0 + n h to t_n + h: in Gauss-Seidel order
    (``graph.gauss_seidel_order``) each FMU sets its inputs, steps and gets its
    outputs in turn; with Jacobi every FMU first sets its inputs from the previous
    point, then all step, then all get. An FMU with ``step_multiple = M`` steps every
    M communication steps with step size M h (a shorter last step if M does not
    divide the run); its outputs are held in between;
``collect``
    the recorded rows as a ``Result``, columns in the order of ``[output] variables``.

Each FMU instance is a ``Unit`` with three bound calls, the only way values reach
and leave an FMU in all phases: ``set_inputs(n, t)`` (connections, with their
``factor``/``offset``, and signals at point n; one batched fmi2SetReal, and
fmi2SetInteger/Boolean only where such inputs are connected), ``do_step(t, h)`` and
``get_outputs(t)`` (one batched fmi2GetReal, and Integer/Boolean, into its slice of
the shared value vectors). ``Unit.bind`` writes them as straight-line Python from
the FMU's statements (one list of set statements and one of get statements, shared
by all three; ``Unit.source`` shows them): with pythonfmu FMUs a Python call or loop more per FMU and step costs a
measurable share of the step. For the same reason Gauss-Seidel's ``step(n)`` is one
function with every unit's statements in stepping order (``Master.bind_step``,
``Master.step_source``), and Jacobi calls the units' functions. The raw FMI calls go
through ``cosim.fmi.Instance``. A row is recorded by appending the bytes of the value vectors
to ``array`` buffers, every ``[output] interval`` (and at the last point reached).

A failing call (status Discard, Error or Fatal) ends the run: the result keeps the
rows up to the last communication point every FMU reached, and the error names the
FMU, the call, the time and the FMU's last log message. ``should_stop()``, polled
between communication steps, ends the run the same way with status "interrupted".
"""
from __future__ import annotations

import ctypes
import math
import time as _time
from array import array
from dataclasses import dataclass, field

import numpy as np

from .fmi import CTYPE, STATUS, FMUError, Instance, PythonError, c_double, c_size_t, c_uint, shared_log
from .graph import gauss_seidel_order
from .scenario import Scenario, Variable

__all__ = ["STATUS", "FMUError", "Master", "Result", "Unit", "simulate"]

TYPES = ("Real", "Integer", "Boolean")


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
        (n_rows, n_cols) float64; Integer/Boolean columns hold whole numbers.
    types : list of str
        "Real", "Integer" or "Boolean" per column.
    units : list of str or None
        Unit per column (None without one).
    status : str
        "ok", "fmu_error" or "interrupted".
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
    """

    time: np.ndarray  # (n_rows,) [s]
    names: list[str]
    values: np.ndarray  # (n_rows, n_cols) float64; Integer/Boolean columns hold whole numbers
    types: list[str]  # Real | Integer | Boolean per column
    units: list[str | None]
    status: str  # "ok" | "fmu_error" | "interrupted"
    error: str | None
    steps: int  # communication steps completed
    order: list[str]  # stepping order of the FMU instances
    init_time: float = 0.0  # wall time [s] of loading and initialization
    loop_time: float = 0.0  # wall time [s] of the stepping loop
    messages: list[str] = field(default_factory=list)  # FMU log messages (last 100)

    def __getitem__(self, name: str) -> np.ndarray:
        return self.values[:, self.names.index(name)]


def _kind(t: str) -> str:
    return "Integer" if t == "Enumeration" else t


def _nothing(*_):
    return None


# --- one FMU instance in the loop ----------------------------------------------------------


class Unit:
    """One FMU instance: its FMI adapter, value buffers and bound per-step calls.

    ``set_inputs(n, t)``, ``do_step(t, h)`` and ``get_outputs(t)`` (times in s, n the
    communication point whose signal values are set) work on preallocated ctypes
    arrays; ``bind`` makes them. Each raises ``FMUError`` on a status above Warning.

    Parameters
    ----------
    name : str
        Instance name.
    cfg : cosim.scenario.FMUConfig
        Its scenario entry (``step_multiple`` is read here).
    inst : cosim.fmi.Instance
        The instantiated FMU.
    log : cosim.fmi.Log
        The logger whose last message of this instance goes into errors.
    """

    def __init__(self, name: str, cfg, inst: Instance, log):
        self.name, self.cfg, self.inst, self.log = name, cfg, inst, log
        self.M = cfg.step_multiple
        self.set_inputs = self.get_outputs = self.do_step = _nothing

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
            by_type.setdefault(_kind(var.type), []).append((var.vr, value))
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

    def bind(self, outputs: dict, inputs: dict, vectors: dict, prefix: str = "") -> None:
        """Make the per-step calls (``source`` keeps their Python text).

        Their statements (``lines``: set, get, and ``step_lines(h)``) name the objects in
        ``env`` with ``prefix``, so the master can also write several units' statements
        into one function (``Master.bind_step``).

        Parameters
        ----------
        outputs : dict
            Per type, the list of (Variable, index) fetched into ``vectors``.
        inputs : dict
            Per type, the list of (Variable, source): ("conn", index, factor, offset)
            reads the value vector, ("sig", values) a signal's values per point.
        vectors : dict
            Per type, the shared ctypes value vector (Integer and Boolean share one).
        prefix : str
            Prefix of every name the statements use.
        """
        inst, p = self.inst, prefix
        env = {f"{p}comp": inst.component, f"{p}fail": self._fail, f"{p}raised": self._raised,
               f"{p}fmi2DoStep": inst.fmi2DoStep, f"{p}T": c_double(), f"{p}H": c_double()}
        set_lines, get_lines = [], []
        for typ in TYPES:
            if inputs[typ]:
                env[f"{p}set{typ}"] = getattr(inst, f"fmi2Set{typ}")
                set_lines += self._set_code(typ, inputs[typ], vectors[typ], env, p)
            if outputs[typ]:
                items = outputs[typ]
                view = (CTYPE[typ] * len(items)).from_buffer(vectors[typ], items[0][1] * ctypes.sizeof(CTYPE[typ]))
                env.update({f"{p}get{typ}": getattr(inst, f"fmi2Get{typ}"), f"{p}out{typ}": view,
                            f"{p}out_vr{typ}": self._vrs(items), f"{p}out_n{typ}": c_size_t(len(items))})
                get_lines += _call(p, f"fmi2Get{typ}",
                                   f"{p}get{typ}({p}comp, {p}out_vr{typ}, {p}out_n{typ}, {p}out{typ})")
        self.env, self.prefix, self.lines = env, p, (set_lines, get_lines)
        step_lines = self.step_lines("h")
        functions = {"set_inputs(n, t)": set_lines, "do_step(t, h)": step_lines, "get_outputs(t)": get_lines}
        self.source = "".join(f"def {sig}:\n" + "".join(f"    {ln}\n" for ln in lines or ["pass"])
                              for sig, lines in functions.items())
        exec(compile(self.source, f"<cosim.master: {self.name}>", "exec"), env)
        self.set_inputs, self.do_step, self.get_outputs = env["set_inputs"], env["do_step"], env["get_outputs"]

    def step_lines(self, h: str | None) -> list[str]:
        """Statements of fmi2DoStep from ``t`` over the step named ``h``.

        Parameters
        ----------
        h : str or None
            The expression of the step size [s] (a name in the function); None: the
            ``c_double`` objects ``T`` and ``H`` of the unit's names hold t and h already.

        Returns
        -------
        list of str
            The statements.
        """
        p = self.prefix
        times = [f"{p}T.value, {p}H.value = t, {h}"] if h else []
        return times + _call(p, "fmi2DoStep", f"{p}fmi2DoStep({p}comp, {p}T, {p}H, 1)")

    @staticmethod
    def _set_code(typ, items, vector, env, p) -> list[str]:
        """Statements setting inputs of one type at point n: copies (factor 1, offset 0:
        no arithmetic at all), factor * value + offset, signal values; one batched call."""
        env.update({f"{p}in{typ}": (CTYPE[typ] * len(items))(), f"{p}src{typ}": vector,
                    f"{p}in_vr{typ}": Unit._vrs(items), f"{p}in_n{typ}": c_size_t(len(items))})
        lines = []
        for i, (_, source) in enumerate(items):
            if source[0] == "sig":
                env[f"{p}sig{typ}{i}"] = source[1]
                lines.append(f"{p}in{typ}[{i}] = {p}sig{typ}{i}[n]")
            elif source[2:] == (1.0, 0.0):
                lines.append(f"{p}in{typ}[{i}] = {p}src{typ}[{source[1]}]")
            else:
                env[f"{p}factor{typ}{i}"], env[f"{p}offset{typ}{i}"] = source[2:]
                lines.append(f"{p}in{typ}[{i}] = {p}factor{typ}{i} * {p}src{typ}[{source[1]}] + {p}offset{typ}{i}")
        return lines + _call(p, f"fmi2Set{typ}", f"{p}set{typ}({p}comp, {p}in_vr{typ}, {p}in_n{typ}, {p}in{typ})")

    @staticmethod
    def _vrs(items):
        return (c_uint * len(items))(*[v.vr for v, _ in items])

    def _fail(self, function: str, status: int, t: float) -> FMUError:
        return FMUError(self.name, function, status, t, self.log.last(self.name))

    def _raised(self, function: str, exc: BaseException, t: float) -> FMUError:
        return PythonError(self.name, function, exc, t)


def _call(p: str, function: str, call: str) -> list[str]:
    """Statements of one FMI call in a bound function: a status above Warning, or a
    Python error the FMU left set (``cosim.fmi.PythonError``), raises; the ``try`` costs
    nothing while nothing is raised. ``p`` prefixes the unit's names."""
    return ["try:", f"    st = {call}", "except Exception as exc:",
            f"    raise {p}raised('{function}', exc, t) from None",
            f"if st > 1: raise {p}fail('{function}', st, t)"]


# --- the master --------------------------------------------------------------------------


class Master:
    """The co-simulation of one scenario: ``instantiate``, ``initialize``, ``step``, ``collect``.

    Parameters
    ----------
    sc : Scenario
        A validated scenario (``cosim.scenario.load``).
    """

    def __init__(self, sc: Scenario):
        ex = sc.experiment
        self.sc = sc
        self.N, self.h, self.t0, self.stop = ex.n_steps, ex.step_size, ex.start_time, ex.stop_time
        self.names = list(sc.fmus)
        self.order = list(ex.order) if ex.order else self._graph_order()
        interval = sc.output.interval
        self.every = 1 if interval is None else max(1, int(round(interval / self.h)))
        self.log = shared_log()
        self.units: dict[str, Unit] = {}
        self.dead: set = set()  # FMU files with a Fatal instance: no further calls
        self.status, self.error, self.steps = "ok", None, 0
        self.init_time = self.loop_time = 0.0
        grid = self.t0 + self.h * np.arange(self.N + 1)
        self.signals = {s: cfg.signal.values(grid).tolist() for s, cfg in sc.signals.items()}
        self.events = self._events()
        self._layout()
        self.jacobi = ex.algorithm == "jacobi"
        self.step = _nothing  # made by instantiate

    # --- set-up (no FMI calls) ---

    def _graph_order(self) -> list[str]:
        edges, discrete = set(), {}
        for c in self.sc.connections:
            e = (c.src.fmu, c.dst.fmu)
            edges.add(e)
            discrete[e] = discrete.get(e, True) and c.src.variability == "discrete"
        return gauss_seidel_order(self.names, edges, {e for e, d in discrete.items() if d})

    def _events(self) -> dict[int, list]:
        """Event assignments by communication point: applied before the FMUs step there."""
        at: dict[int, list] = {}
        for ev in self.sc.events:
            idx = max(0, math.ceil((ev.time - self.t0) / self.h - 1e-9))
            at.setdefault(idx, []).extend(ev.set.values())
        return at

    def _layout(self) -> None:
        """Which values each FMU hands back (connection sources, recorded outputs), their
        places in the shared value vectors, each FMU's inputs and the recording buffers."""
        sc = self.sc
        fetch: dict[str, dict[str, list[Variable]]] = {n: {t: [] for t in TYPES} for n in self.names}
        for var in [c.src for c in sc.connections] + [sc.variable(k) for k in sc.output.variables
                                                       if not k.startswith("signal.")]:
            lst = fetch[var.fmu][_kind(var.type)]
            if var not in lst:
                lst.append(var)
        self.pos: dict[str, tuple[str, int]] = {}  # "fmu.var" -> ("r" | "i", index)
        self.outputs = {n: {t: [] for t in TYPES} for n in self.names}
        n_real = n_int = 0
        for n in self.order:
            for typ in TYPES:
                for var in fetch[n][typ]:
                    j = n_real if typ == "Real" else n_int
                    self.pos[var.key] = ("r" if typ == "Real" else "i", j)
                    self.outputs[n][typ].append((var, j))
                    n_real, n_int = (n_real + 1, n_int) if typ == "Real" else (n_real, n_int + 1)
        self.n_real, self.n_int = n_real, n_int
        self.real, self.int = (c_double * n_real)(), (ctypes.c_int * n_int)()
        self.vectors = {"Real": self.real, "Integer": self.int, "Boolean": self.int}
        self.inputs = {n: {t: [] for t in TYPES} for n in self.names}
        for c in sc.connections:
            factor, offset = float(c.factor), float(c.offset)
            if _kind(c.dst.type) != "Real" and (factor, offset) != (1.0, 0.0):
                raise ValueError(f"connection {c.src.key} -> {c.dst.key}: factor/offset apply to Real variables only")
            self.inputs[c.dst.fmu][_kind(c.dst.type)].append((c.dst, ("conn", self.pos[c.src.key][1], factor, offset)))
        for s, scfg in sc.signals.items():
            for var in scfg.to:
                self.inputs[var.fmu]["Real"].append((var, ("sig", self.signals[s])))
        self.started = False  # the first row is recorded
        self.rec_real, self.rec_int = array("d"), array("i")
        self.record = self._bind_record()

    def _bind_record(self):
        """``record()`` appends the value vectors as a row; ``snapshot()`` returns their
        bytes, which ``record(snap)`` appends instead. The rows are points 0, k, 2k, ...
        (k = ``every``) and the last point reached (``rows``)."""
        self.appends = (self.rec_real.frombytes, self.rec_int.frombytes)
        self.views = (memoryview(self.real).cast("B"), memoryview(self.int).cast("B"))
        (add_real, add_int), views = self.appends, self.views

        def record(snap=None):
            real, ints = snap or views
            add_real(real)
            add_int(ints)

        def snapshot():
            return bytes(views[0]), bytes(views[1])

        self.snapshot = snapshot
        return record

    # --- the four phases ---

    def instantiate(self) -> None:
        """Load and instantiate every FMU (declaration order), set up the experiment,
        set parameters and start values; bind the per-step calls. Raises FMUError."""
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
        for i, n in enumerate(self.order):
            self.units[n].bind(self.outputs[n], self.inputs[n], self.vectors, prefix=f"u{i}_")
        units = [self.units[n] for n in self.order]
        self.plan = [(u.M, u.set_inputs, u.do_step, u.get_outputs) for u in units]
        self.step = self._step_jacobi if self.jacobi else self.bind_step(units)

    def bind_step(self, units):
        """``step(n)`` of Gauss-Seidel: the events of point n, then each FMU due (every
        ``M``-th point, a shorter last step if M does not divide the run) sets its inputs,
        steps and gets its outputs in turn. One function written from the units'
        statements (``Unit.lines``), which saves a call per FMU and step;
        ``step_source`` keeps its text.

        Parameters
        ----------
        units : list of Unit
            The bound units, in stepping order.

        Returns
        -------
        callable
            ``step(n)``; raises FMUError.
        """
        # The units stepping every time share one fmi2DoStep time, set once, and step size.
        T, H = c_double(), c_double(self.h)
        env = {"t0": self.t0, "h": self.h, "N": self.N, "events": self.events,
               "apply_events": self.apply_events, "T": T}
        body = ["t = t0 + n * h", "T.value = t", "if n in events:", "    apply_events(n, t)"]
        for u in units:
            env.update(u.env)
            set_lines, get_lines = u.lines
            if u.M == 1:
                env[f"{u.prefix}T"], env[f"{u.prefix}H"] = T, H
                body += set_lines + u.step_lines(None) + get_lines
                continue
            hM = f"{u.prefix}h"
            body += [f"if n % {u.M} == 0:", f"    {hM} = min({u.M}, N - n) * h",
                     *(f"    {ln}" for ln in set_lines + u.step_lines(hM) + get_lines)]
        self.step_source = "def step(n):\n" + "".join(f"    {ln}\n" for ln in body)
        exec(compile(self.step_source, "<cosim.master: step>", "exec"), env)
        return env["step"]

    def initialize(self) -> None:
        """Initialization mode: events at the start time, connected values propagated
        until they no longer change (at most one pass per FMU and one more); exit, get
        the outputs, record the first row. Raises FMUError."""
        t0 = self.t0
        self._mode("fmi2EnterInitializationMode", "enter_initialization_mode")
        self.apply_events(0, t0)
        self.events.pop(0, None)
        prev = None
        for _ in range(len(self.names) + 1):
            self.get_all(t0)
            values = (bytes(self.real), bytes(self.int))
            if values == prev:
                break
            prev = values
            for _, set_inputs, _, _ in self.plan:
                set_inputs(0, t0)
        self._mode("fmi2ExitInitializationMode", "exit_initialization_mode")
        self.get_all(t0)
        self.record()
        self.started = True

    def _mode(self, function: str, method: str) -> None:
        for n in self.names:
            st = getattr(self.units[n].inst, method)()
            if st > 1:
                raise FMUError(n, function, st, self.t0, self.log.last(n))

    def get_all(self, t: float) -> None:
        """Every FMU's outputs into the value vectors (stepping order).

        Parameters
        ----------
        t : float
            Time [s], for the error message.
        """
        for *_, get_outputs in self.plan:
            get_outputs(t)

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

    def _step_jacobi(self, n: int) -> None:
        """Step from point n: every FMU due takes its inputs from point n, then all step,
        then all get their outputs at point n + 1."""
        t, h, N = self.t0 + n * self.h, self.h, self.N
        if n in self.events:
            self.apply_events(n, t)
        due = [e for e in self.plan if e[0] == 1 or n % e[0] == 0]
        for _, set_inputs, _, _ in due:
            set_inputs(n, t)
        for M, _, do_step, _ in due:
            do_step(t, h if M == 1 else min(M, N - n) * h)
        for *_, get_outputs in due:
            get_outputs(t)

    def run(self, progress=None, should_stop=None) -> None:
        """Step to the stop time, recording every ``[output] interval``; see ``simulate``.

        Sets ``steps``, ``status`` ("interrupted" when ``should_stop()`` said so) and
        ``loop_time``. Raises FMUError (``steps`` then counts the steps completed).

        Parameters
        ----------
        progress : callable, optional
            ``progress(n_done, n_total)``, about 200 times.
        should_stop : callable, optional
            Polled before every communication step.
        """
        N, every, step, record, snapshot = self.N, self.every, self.step, self.record, self.snapshot
        (add_real, add_int), (real, ints) = self.appends, self.views  # record(), inlined
        chunk = max(1, N // 200)
        next_prog = chunk if progress else -1
        snap, n = None, 0
        t_loop = _time.perf_counter()
        try:
            for n in range(N):  # noqa: B007 - n is the point reached when the loop ends early
                if should_stop is not None and should_stop():
                    self.status = "interrupted"
                    break
                if every > 1 and n % every:
                    snap = snapshot()
                step(n)
                if (n + 1) % every == 0:
                    add_real(real)
                    add_int(ints)
                if n == next_prog:
                    progress(n + 1, N)
                    next_prog += chunk
            else:
                n = N
        except FMUError:
            if n % every:
                record(snap)  # the last point every FMU reached
            raise
        finally:
            self.steps, self.loop_time = n, _time.perf_counter() - t_loop
        if n % every:
            record()
        if progress and self.status == "ok":
            progress(N, N)

    def fail(self, e: FMUError) -> None:
        """Record a failed call: status "fmu_error"; after Fatal that FMU file gets no calls.

        Parameters
        ----------
        e : FMUError
            The failure.
        """
        self.status, self.error = "fmu_error", str(e)
        if e.status == "Fatal" and e.fmu in self.units:
            self.dead.add(self.units[e.fmu].cfg.path)

    def free(self) -> None:
        """Terminate (if the run did not fail) and free every instance; never raises."""
        for u in self.units.values():
            if u.cfg.path in self.dead:
                continue  # after fmi2Fatal no call to that FMU is allowed
            try:
                if self.error is None:
                    u.inst.terminate()
                u.inst.free()
            except Exception:  # pragma: no cover - cleanup must not mask the result
                pass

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
        real = np.frombuffer(self.rec_real, dtype=np.float64).reshape(len(rows), self.n_real) \
            if self.n_real else None
        ints = np.frombuffer(self.rec_int, dtype=np.int32).reshape(len(rows), self.n_int) if self.n_int else None
        cols, types, units = [], [], []
        for key in self.sc.output.variables:
            if key.startswith("signal."):
                cols.append(np.asarray(self.signals[key[7:]])[rows])
                types.append("Real")
                units.append(None)
                continue
            var = self.sc.variable(key)
            kind, j = self.pos[key]
            cols.append(real[:, j] if kind == "r" else ints[:, j].astype(float))
            types.append(_kind(var.type))
            units.append(var.unit)
        return Result(
            time=time, names=list(self.sc.output.variables),
            values=np.column_stack(cols) if cols else np.zeros((len(rows), 0)), types=types, units=units,
            status=self.status, error=self.error, steps=self.steps, order=self.order,
            init_time=self.init_time, loop_time=self.loop_time,
            messages=[f"[{lab}] {inst}: {txt}" for inst, lab, txt in self.log.messages],
        )


def simulate(sc: Scenario, progress=None, should_stop=None) -> Result:
    """Run a scenario with the fixed-step master.

    Parameters
    ----------
    sc : Scenario
        A validated scenario (``cosim.scenario.load``).
    progress : callable, optional
        ``progress(n_done, n_total)`` [communication steps], called about 200 times.
    should_stop : callable, optional
        Polled between communication steps; when it returns true the run ends with
        status "interrupted" and the rows up to the point reached.

    Returns
    -------
    Result
        Never raises for FMU failures: they end up in ``Result.status`` ("fmu_error")
        and ``Result.error``; the rows go up to the last point every FMU reached.
    """
    t_wall = _time.perf_counter()
    m = Master(sc)
    try:
        m.instantiate()
        m.initialize()
        m.init_time = _time.perf_counter() - t_wall
        m.run(progress, should_stop)
    except FMUError as e:
        m.fail(e)
        if not m.init_time:
            m.init_time = _time.perf_counter() - t_wall
    finally:
        m.free()
    return m.collect()
