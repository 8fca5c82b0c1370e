"""The run plan: what the stepping kernel does for one scenario, as plain data.

``make_plan(scenario)`` turns a validated ``cosim.scenario.Scenario`` into a ``Plan``
(no FMU is loaded). The plan holds

- the value slots: every value an FMU hands back (connection sources and recorded
  outputs) has a place in one of three vectors, "real" (fmi2Real), "int"
  (fmi2Integer and fmi2Boolean, both C int) and "str" (fmi2String: copies the
  kernel keeps); the units fill them in stepping order;
- the units in stepping order (``graph.gauss_seidel_order`` or an explicit
  ``[experiment] order``; Jacobi calls them in the same order), each with its
  ``step_multiple`` M (it steps at every M-th point over M h, the last step shorter
  when M does not divide the run; its outputs are got when a step reaches one of its
  points, so in between they are those of its last point), its last step (what is left to the stop time,
  ``final_step``: the run ends at the stop time exactly) and its calls per step: one batched set per type
  with inputs (each input reads a slot, as ``factor * value + offset`` or as a plain
  copy when factor is 1 and offset 0, or a column of the signal buffer), then one
  batched get per type with outputs into a contiguous run of slots;
- the recorded slots (the ``[output] variables`` that are not signals) and every how
  many steps a row is recorded;
- the communication points where events fall, with their assignments.

``Plan.show()`` prints it readably (``eha-run scenario.toml --show-plan``);
``Plan.check(md_of)`` refuses a plan that does not match the FMUs' model
descriptions before any call is made.
"""
from __future__ import annotations

import math
from dataclasses import dataclass, field

from .graph import gauss_seidel_order

__all__ = ["TYPES", "Get", "Input", "Plan", "PlanError", "Set", "UnitPlan", "final_step", "kind_of", "make_plan"]

#: The FMI types the kernel moves, in the order of a unit's calls.
TYPES = ("Real", "Integer", "Boolean", "String")


class PlanError(ValueError):
    """A plan that does not match the FMUs it would step."""


def kind_of(fmi_type: str) -> str:
    """The FMI call type of a variable type.

    Parameters
    ----------
    fmi_type : str
        The variable's type in the model description.

    Returns
    -------
    str
        The type of its get/set calls (an Enumeration moves as Integer).
    """
    return "Integer" if fmi_type == "Enumeration" else fmi_type


def vector_of(call_type: str) -> str:
    """The value vector of a call type: "real" for Real, "int" for Integer and Boolean,
    "str" for String."""
    return {"Real": "real", "String": "str"}.get(call_type, "int")


@dataclass(frozen=True)
class Input:
    """One input set before a step.

    Parameters
    ----------
    vr : int
        Its value reference.
    source : str
        "slot" (a value slot of the vector of the call's type) or "signal" (a column
        of the signal buffer, the signal's value at the point stepped from).
    index : int
        The slot or the signal column.
    factor, offset : float
        Value set = factor * source + offset (factor 1, offset 0: a plain copy).
    name : str
        "fmu.var", for display.
    """

    vr: int
    source: str
    index: int
    factor: float = 1.0
    offset: float = 0.0
    name: str = ""

    @property
    def plain(self) -> bool:
        """True when the value is copied unchanged, no arithmetic (so -0.0 stays -0.0)."""
        return (self.factor, self.offset) == (1.0, 0.0)


@dataclass(frozen=True)
class Set:
    """One batched fmi2Set<type> call of a unit's inputs of one type.

    Parameters
    ----------
    type : str
        "Real", "Integer", "Boolean" or "String".
    inputs : tuple of Input
        The inputs, in the call's order.
    """

    type: str
    inputs: tuple[Input, ...]

    @property
    def vrs(self) -> tuple[int, ...]:
        return tuple(i.vr for i in self.inputs)


@dataclass(frozen=True)
class Get:
    """One batched fmi2Get<type> call into the slots ``first .. first + len(vrs) - 1``.

    Parameters
    ----------
    type : str
        "Real", "Integer", "Boolean" or "String".
    vrs : tuple of int
        The value references.
    first : int
        The first slot of the vector of the type.
    names : tuple of str
        "fmu.var" per value, for display.
    """

    type: str
    vrs: tuple[int, ...]
    first: int
    names: tuple[str, ...] = ()


@dataclass
class UnitPlan:
    """One FMU instance in the plan: its step multiple, its last step and its calls per step.

    Parameters
    ----------
    name : str
        Instance name.
    step_multiple : int
        M: it steps at every M-th point over M h.
    sets : list of Set
        Its input calls, before the step.
    gets : list of Get
        Its output calls, after the step.
    last_from : int
        The point its last step starts from.
    last_step : float
        That step's size [s]: what is left to the stop time (``final_step``), so that
        the step ends at the stop time exactly, never past it.
    fmi_version : int
        2 or 3: the call table the kernel uses.
    solver : dict or None
        A Model Exchange unit's solver (its step is an integration, ``cosim.me``).
    """

    name: str
    step_multiple: int
    sets: list[Set] = field(default_factory=list)
    gets: list[Get] = field(default_factory=list)
    last_from: int = 0
    last_step: float = 0.0
    fmi_version: int = 2
    solver: dict | None = None

    def function(self, call: str, typ: str = "") -> str:
        """The FMI function of a call of this unit ("DoStep", "Set", "Get" and a type).

        Parameters
        ----------
        call : str
            "DoStep", "Set" or "Get".
        typ : str
            The call type of a Set or Get.

        Returns
        -------
        str
            e.g. "fmi2SetReal", "fmi3SetFloat64".
        """
        if self.fmi_version == 3:
            typ = {"Real": "Float64", "Integer": "Int32"}.get(typ, typ)
        return f"fmi{self.fmi_version}{call}{typ}"


def final_step(start_time: float, step_size: float, n_steps: int, multiple: int,
               stop_time: float) -> tuple[int, float]:
    """The last step of a unit that steps every ``multiple`` points: where it starts, how long.

    The step from point n is ``multiple * step_size`` long (the points left, if fewer);
    for the last one that is kept when it lands on ``stop_time`` exactly in floating
    point, else the step is ``stop_time - t_n``, rounded down until ``t_n + step``
    does not pass ``stop_time``.

    Parameters
    ----------
    start_time, step_size, stop_time : float
        [s]; point n is at ``start_time + n * step_size``.
    n_steps : int
        Communication steps N.
    multiple : int
        The unit's step multiple M.

    Returns
    -------
    (int, float)
        The point the last step starts from and its size [s].
    """
    n = (n_steps - 1) // multiple * multiple
    t = start_time + n * step_size
    size = (n_steps - n) * step_size
    if t + size != stop_time:
        size = stop_time - t
        while t + size > stop_time:
            size = math.nextafter(size, 0.0)
    return n, size


@dataclass
class Plan:
    """The run plan of one scenario (see the module docstring).

    Parameters
    ----------
    units : list of UnitPlan
        In stepping order.
    algorithm : str
        "gauss-seidel" (each unit sets, steps and gets in turn) or "jacobi" (all due
        units set from the previous point, then all step, then all get).
    start_time, step_size, stop_time : float
        [s]; point n is at ``start_time + n * step_size``, the last at ``stop_time``.
    n_steps : int
        Communication steps N.
    n_real, n_int, n_str : int
        Sizes of the value vectors.
    slots : dict
        "fmu.var" -> (vector, index) of every value slot.
    signals : list of str
        Signal names, the columns of the signal buffer.
    every : int
        A row is recorded at points 0, every, 2 every, ... and at the last point reached.
    recorded : dict
        Per vector ("real", "int", "str"), the recorded slots in row order.
    events : dict
        Point index -> list of (Variable, value) set before stepping from it.
    """

    units: list[UnitPlan]
    algorithm: str
    start_time: float
    step_size: float
    stop_time: float
    n_steps: int
    n_real: int
    n_int: int
    slots: dict[str, tuple[str, int]]
    signals: list[str]
    every: int
    recorded: dict[str, list[int]]
    events: dict[int, list]
    n_str: int = 0

    @property
    def order(self) -> list[str]:
        """The units' names in stepping order."""
        return [u.name for u in self.units]

    def show(self) -> str:
        """The plan as readable text.

        Returns
        -------
        str
            Several lines, one per call and input.
        """
        slot_name = {v: k for k, v in self.slots.items()}
        sig = ", ".join(f"[{j}] {s}" for j, s in enumerate(self.signals)) or "none"
        lines = [f"run plan: {self.algorithm}, {self.n_steps} steps of {self.step_size:g} s "
                 f"from {self.start_time:g} s to {self.stop_time:g} s",
                 f"value slots: real {self.n_real}, int {self.n_int}, str {self.n_str}; signal columns: {sig}"]
        for u in self.units:
            m = u.step_multiple
            every = "every step" if m == 1 else f"every {m} steps over {m} h"
            if u.last_step != m * self.step_size:  # named only where it differs from M h
                every += f"; the last from step {u.last_from} over {u.last_step!r} s, to the stop time"
            how = u.function("DoStep") if u.solver is None else \
                f"Model Exchange ({', '.join(f'{k} = {v!r}' for k, v in u.solver.items())}) integrated"
            lines.append(f"unit {u.name}: {how} {every}")
            for s in u.sets:
                lines.append(f"  {u.function('Set', s.type)} vr {list(s.vrs)}")
                for i in s.inputs:
                    src = f"signal[{i.index}] {self.signals[i.index]}" if i.source == "signal" else \
                        f"{vector_of(s.type)}[{i.index}] {slot_name[(vector_of(s.type), i.index)]}"
                    conv = "" if i.plain else f" * {i.factor!r} + {i.offset!r}"
                    lines.append(f"    {i.name} (vr {i.vr}) <- {src}{conv}")
            for g in u.gets:
                vec = vector_of(g.type)
                lines.append(f"  {u.function('Get', g.type)} vr {list(g.vrs)} -> "
                             f"{vec}[{g.first}:{g.first + len(g.vrs)}] ({', '.join(g.names)})")
        rec = [slot_name[(vec, j)] for vec in ("real", "int", "str") for j in self.recorded.get(vec, ())]
        lines.append(f"recorded every {self.every} step(s) and at the last point: {', '.join(rec) or 'nothing'}"
                     + (f" (+ signals {', '.join(self.signals)} from their definitions)" if self.signals else ""))
        if self.events:
            for n, items in sorted(self.events.items()):
                sets = ", ".join(f"{v.key} = {val!r}" for v, val in items)
                lines.append(f"event at step {n} (t = {self.start_time + n * self.step_size:.9g} s): {sets}")
        else:
            lines.append("events: none")
        return "\n".join(lines)

    def check(self, variables_of) -> None:
        """Refuse a plan that does not match the FMUs it would step.

        Parameters
        ----------
        variables_of : callable
            ``variables_of(unit_name)`` -> {value reference: the FMI types of the
            variables with it} of that FMU's model description (value references are
            numbered per type: a Real and a Boolean may share one).

        Raises
        ------
        PlanError
            Naming the unit, the call and the value reference: one that the FMU does
            not define, of another type, a slot or signal column out of range.
        """
        size = {"real": self.n_real, "int": self.n_int, "str": self.n_str}
        for u in self.units:
            types = variables_of(u.name)
            if u.step_multiple < 1:
                raise PlanError(f"{u.name}: step_multiple {u.step_multiple} < 1")
            if not (u.last_step > 0 and 0 <= u.last_from < self.n_steps):
                raise PlanError(f"{u.name}: last step {u.last_step!r} s from point {u.last_from} is not a step "
                                f"of the run")
            calls = [(f"fmi2Set{s.type}", s.type, s.vrs) for s in u.sets] + \
                    [(f"fmi2Get{g.type}", g.type, g.vrs) for g in u.gets]
            for fn, typ, vrs in calls:
                for vr in vrs:
                    if vr not in types:
                        raise PlanError(f"{u.name}: {fn}: value reference {vr} is not defined by the FMU")
                    if typ not in {kind_of(t) for t in types[vr]}:
                        raise PlanError(f"{u.name}: {fn}: value reference {vr} is {' or '.join(types[vr])}, "
                                        f"not {typ}")
            for s in u.sets:
                for i in s.inputs:
                    limit = len(self.signals) if i.source == "signal" else size[vector_of(s.type)]
                    if not 0 <= i.index < limit:
                        raise PlanError(f"{u.name}: fmi2Set{s.type}: {i.source} {i.index} of vr {i.vr} "
                                        f"out of range (0..{limit - 1})")
            for g in u.gets:
                if g.first < 0 or g.first + len(g.vrs) > size[vector_of(g.type)]:
                    raise PlanError(f"{u.name}: fmi2Get{g.type}: slots {g.first}..{g.first + len(g.vrs) - 1} "
                                    f"out of range")
        for vec, idx in self.recorded.items():
            if any(not 0 <= j < size[vec] for j in idx):
                raise PlanError(f"a recorded {vec} slot is out of range")


# --- making the plan ----------------------------------------------------------------------


def make_plan(sc) -> Plan:
    """The run plan of a validated scenario.

    Parameters
    ----------
    sc : cosim.scenario.Scenario
        The scenario.

    Returns
    -------
    Plan
        Units in stepping order, their calls, the slots, recording and events.
    """
    ex = sc.experiment
    names = list(sc.fmus)
    order = list(ex.order) if ex.order else _graph_order(sc, names)
    fetch = _fetched(sc, names)
    slots: dict[str, tuple[str, int]] = {}
    units = {n: UnitPlan(n, sc.fmus[n].step_multiple, fmi_version=sc.fmus[n].fmi_version,
                         solver=sc.fmus[n].solver) for n in names}
    for u in units.values():
        u.last_from, u.last_step = final_step(ex.start_time, ex.step_size, ex.n_steps, u.step_multiple,
                                              ex.stop_time)
    count = {"real": 0, "int": 0, "str": 0}
    for n in order:
        for typ in TYPES:
            if fetch[n][typ]:
                vec = vector_of(typ)
                first = count[vec]
                for var in fetch[n][typ]:
                    slots[var.key] = (vec, count[vec])
                    count[vec] += 1
                units[n].gets.append(Get(typ, tuple(v.vr for v in fetch[n][typ]), first,
                                         tuple(v.key for v in fetch[n][typ])))
    inputs: dict[str, dict[str, list[Input]]] = {n: {t: [] for t in TYPES} for n in names}
    for c in sc.connections:
        typ = kind_of(c.dst.type)
        factor, offset = float(c.factor), float(c.offset)
        if typ != "Real" and (factor, offset) != (1.0, 0.0):
            raise PlanError(f"connection {c.src.key} -> {c.dst.key}: factor/offset apply to Real variables only")
        inputs[c.dst.fmu][typ].append(Input(c.dst.vr, "slot", slots[c.src.key][1], factor, offset, c.dst.key))
    signals = list(sc.signals)
    for j, (_, scfg) in enumerate(sc.signals.items()):
        for var in scfg.to:
            inputs[var.fmu]["Real"].append(Input(var.vr, "signal", j, name=var.key))
    for n in names:
        units[n].sets = [Set(t, tuple(inputs[n][t])) for t in TYPES if inputs[n][t]]
    interval = sc.output.interval
    every = 1 if interval is None else max(1, int(round(interval / ex.step_size)))
    recorded = {"real": [], "int": [], "str": []}
    for key in sc.output.variables:
        if not key.startswith("signal."):
            vec, j = slots[key]
            if j not in recorded[vec]:
                recorded[vec].append(j)
    return Plan(units=[units[n] for n in order], algorithm="jacobi" if ex.algorithm == "jacobi" else "gauss-seidel",
                start_time=ex.start_time, step_size=ex.step_size, stop_time=ex.stop_time, n_steps=ex.n_steps,
                n_real=count["real"], n_int=count["int"], n_str=count["str"], slots=slots, signals=signals, every=every,
                recorded=recorded, events=_events(sc))


def _graph_order(sc, names) -> list[str]:
    edges, discrete = set(), {}
    for c in sc.connections:
        e = (c.src.fmu, c.dst.fmu)
        edges.add(e)
        discrete[e] = discrete.get(e, True) and c.src.variability == "discrete"
    return gauss_seidel_order(names, edges, {e for e, d in discrete.items() if d})


def _fetched(sc, names) -> dict:
    """Per FMU and type, the variables it hands back: connection sources, then the
    recorded outputs, each once."""
    fetch = {n: {t: [] for t in TYPES} for n in names}
    for var in [c.src for c in sc.connections] + [sc.variable(k) for k in sc.output.variables
                                                   if not k.startswith("signal.")]:
        lst = fetch[var.fmu][kind_of(var.type)]
        if var not in lst:
            lst.append(var)
    return fetch


def _events(sc) -> dict[int, list]:
    """Event assignments by communication point: applied before the FMUs step there."""
    ex = sc.experiment
    at: dict[int, list] = {}
    for ev in sc.events:
        idx = max(0, math.ceil((ev.time - ex.start_time) / ex.step_size - 1e-9))
        at.setdefault(idx, []).extend(ev.set.values())
    return at
