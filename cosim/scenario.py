"""Scenario files: TOML loading, dotted-key overrides and strict validation.

``load(path, overrides, backend)`` reads a scenario with tomllib, applies overrides
(dotted keys of the raw TOML, see ``apply_override``) and validates it in two passes:

1. the file's structure, declared as pydantic models below (``_Scenario`` and its
   tables; signals in ``cosim.signals``, transfer functions in ``model.tf_forms``),
   through the shared layer of ``model.validation``;
2. against the FMUs: every source is resolved (a built-in name through
   ``fmu_build.builtin``, with its backend), its model description read with fmpy, and
   names, causalities, types, min/max/enumeration values, units (with the
   conversion of each connection) and the references between tables checked.

Any problem raises ``ScenarioError`` whose str is one line naming the file, the table
and the key, e.g.::

    fig8.toml: [fmu.ctrl] parameters.Tss: no such variable in QFT_FTC.fmu (did you mean Ts?)
    fig8.toml: [fmu.plant] parameters.m_L = -300: below the FMU's minimum 0

The schema (all times in s) is documented in ``cosim/README.md``.
"""
from __future__ import annotations

import math
import os
import sys
from dataclasses import dataclass, field
from pathlib import Path
from typing import Annotated, Any, Literal

from pydantic import Field, field_validator, model_validator

from fmu_build.catalog import BACKENDS
from model.tf_forms import TF
from model.validation import (
    MAX_DEPTH,
    Count,
    Finite,
    NonNegative,
    Positive,
    Table,
    fail,
    suggest,
    tagged,
    too_deep,
    type_name,
    validate,
)
from model.validation import input_problem as _input_problem
from model.validation import read_toml as _read_toml

from . import signals as _signals
from .checks import LTI
from .errors import ScenarioError
from .fmi import call_type, fmi_version, interface_of
from .loops import find_loops
from .me import SOLVERS
from .plan import final_step
from .presets import ENVELOPES
from .systems import SSP_SUFFIXES, read_system

if sys.version_info >= (3, 11):
    import tomllib
else:  # pragma: no cover
    import tomli as tomllib

__all__ = [
    "ScenarioError", "Variable", "Experiment", "FMUConfig", "Connection", "SignalConfig", "Event", "OutputConfig",
    "CheckConfig", "Scenario", "BACKENDS", "SSP_SUFFIXES", "load", "from_dict", "read_toml", "parse_override",
    "apply_override",
    "resolve_source", "flatten_overrides", "unsafe_member", "builtin_overrides", "FMI_VERSIONS", "MAX_STEPS",
    "RESULT_MEMORY_SHARE", "CHECK_FLOATS", "result_bytes",
    "size_problem",
]



#: FMI versions the master runs (the built-in FMUs in FMI 3.0 come from the native backend).
FMI_VERSIONS = (2, 3)


# --- what a loaded scenario is ---------------------------------------------------------


@dataclass(frozen=True)
class Variable:
    """One model variable of one FMU instance (from its modelDescription.xml).

    Parameters
    ----------
    fmu : str
        The instance name in the scenario.
    name : str
        The variable name in the model description.
    vr : int
        Its FMI value reference.
    type : str
        "Real", "Integer", "Boolean", "String" or "Enumeration".
    causality, variability : str
        FMI 2.0 causality and variability.
    unit : str or None
        Its declared unit (None: none declared).
    min, max : float or None
        The declared bounds, in ``unit`` (None: not declared).
    items : tuple of int or None
        The values of an Enumeration type (None for other types).
    """

    fmu: str
    name: str
    vr: int
    type: str  # Real | Integer | Boolean | String | Enumeration
    causality: str
    variability: str
    unit: str | None = None
    min: float | None = None
    max: float | None = None
    items: tuple[int, ...] | None = None

    @property
    def key(self) -> str:
        """The scenario key ``"fmu.name"``.

        Returns
        -------
        str
            ``"fmu.name"``.
        """
        return f"{self.fmu}.{self.name}"


@dataclass
class Experiment:
    """The ``[experiment]`` table.

    Parameters
    ----------
    start_time, stop_time : float
        Start and stop time [s].
    step_size : float
        Communication step [s].
    algorithm : str
        "gauss-seidel" or "jacobi".
    order : tuple of str or None
        An explicit Gauss-Seidel order of the FMU instances; None: from the connection graph.
    loops : str or None
        How algebraic loops (``cosim.loops``) are run: "delay" (a connection of each
        loop reads the previous point) or "iterate" (fixed-point iteration of each
        communication step); None: the scenario has none.
    loop_tolerance : float
        "iterate": the loop's values agree when each changes by at most
        ``loop_tolerance * max(1, |value|)`` between two iterations.
    loop_iterations : int
        "iterate": at most this many iterations per communication step (and in
        initialization).
    """

    start_time: float
    stop_time: float
    step_size: float
    algorithm: str = "gauss-seidel"  # or "jacobi"
    order: tuple[str, ...] | None = None
    loops: str | None = None  # "delay" | "iterate"
    loop_tolerance: float = 1e-10
    loop_iterations: int = 100

    @property
    def n_steps(self) -> int:
        """Number of communication steps.

        Returns
        -------
        int
            (stop_time - start_time) / step_size, rounded.
        """
        return int(round((self.stop_time - self.start_time) / self.step_size))


@dataclass
class FMUConfig:
    """One FMU instance (an ``[fmu.NAME]`` table).

    Parameters
    ----------
    name : str
        The instance name.
    source : str
        As written: an .fmu file (relative to the scenario's folder) or a built-in name
        ("EHA", "QFT_N", "QFT_FTC").
    path : pathlib.Path
        The .fmu file used.
    model_description : fmpy.model_description.ModelDescription
        Its model description as fmpy reads it.
    variables : dict of str to Variable
        Its variables by name.
    parameters, start : dict of str to value
        Values set before initialization (parameters, and start values of other variables),
        in each variable's declared unit.
    step_multiple : int
        The instance steps every ``step_multiple`` communication steps (multi-rate).
    backend : str or None
        "python" or "native" for a built-in source; None for a file.
    solver : dict or None
        A Model Exchange unit's ``solver`` table (``method`` and its settings); None
        for a co-simulation unit.
    fmi_version : int
        2 or 3, from the model description.
    """

    name: str
    source: str
    path: Path
    model_description: Any
    variables: dict[str, Variable]
    parameters: dict[str, Any] = field(default_factory=dict)
    start: dict[str, Any] = field(default_factory=dict)
    step_multiple: int = 1
    backend: str | None = None
    solver: dict | None = None
    fmi_version: int = 2

    @property
    def interface(self) -> str:
        """The interface the unit runs: "coSimulation" or "modelExchange"."""
        return "modelExchange" if self.solver is not None else "coSimulation"


@dataclass(frozen=True)
class Connection:
    """One connection: value at ``dst`` = factor * value at ``src`` + offset.

    Parameters
    ----------
    src : Variable
        The output it reads.
    dst : Variable
        The input it sets.
    factor : float
        Scale (explicit keys composed with the unit conversion) [dst unit / src unit].
    offset : float
        Offset, in the unit of ``dst``.
    """

    src: Variable
    dst: Variable
    factor: float = 1.0
    offset: float = 0.0


@dataclass
class SignalConfig:
    """A signal (a ``cosim.signals`` model) and the inputs it drives.

    Parameters
    ----------
    name : str
        The signal's name (its column is ``signal.NAME``).
    kind : str
        "constant", "step", "square", "ramp", "sine", "table" or "sum".
    signal : cosim.signals.Signal
        The validated signal model; ``signal.values(t)`` gives its values at the times t [s].
    to : tuple of Variable
        The inputs it drives.
    """

    name: str
    kind: str
    signal: Any
    to: tuple[Variable, ...]


@dataclass
class Event:
    """A timed event.

    Parameters
    ----------
    time : float
        When it applies [s].
    set : dict of str to (Variable, value)
        The values to set: key "fmu.var" -> (its variable, value in its declared unit).
    """

    time: float
    set: dict[str, tuple[Variable, Any]]


@dataclass
class OutputConfig:
    """What is recorded and written (the ``[output]`` table).

    Parameters
    ----------
    directory : pathlib.Path or None
        Where results go (a relative path resolved against the scenario file's folder);
        None: ``cosim.run`` writes to ``results/<scenario stem>`` under the working directory.
    variables : tuple of str
        The recorded columns, "fmu.var" or "signal.name".
    plot, csv : bool
        Write the PNG plots, ``results.csv``.
    interval : float or None
        Recording interval [s], a whole multiple of the step; None: every step.
    display_units : dict of str to (str, float)
        unit -> (display unit, factor); display value = factor * value (plots, console).
    """

    directory: Path | None
    variables: tuple[str, ...]  # "fmu.var" or "signal.name"
    plot: bool = True
    csv: bool = True
    interval: float | None = None
    display_units: dict[str, tuple[str, float]] = field(default_factory=dict)


@dataclass
class CheckConfig:
    """A check on the finished run: ``envelope`` (lower/upper LTI) or ``bounds``.

    Parameters
    ----------
    kind : str
        "envelope" or "bounds".
    name : str
        The check's name in the summary.
    variable : str
        The checked column, "fmu.var".
    signal : str or None
        Envelope: the reference signal's name.
    tolerance : float
        Allowed violation, in the variable's unit.
    lower, upper : cosim.checks.LTI or None
        Envelope: the bounding transfer functions.
    min, max : float or None
        Bounds: the limits, in the variable's unit (None: unbounded).
    t_start : float
        Bounds: checked from this time on [s].
    preset : str or None
        Envelope: the named preset of ``cosim.presets`` the bounds came from, if any.
    """

    kind: str  # envelope | bounds
    name: str
    variable: str
    signal: str | None = None
    tolerance: float = 0.0
    lower: LTI | None = None
    upper: LTI | None = None
    min: float | None = None
    max: float | None = None
    t_start: float = -math.inf
    preset: str | None = None


@dataclass
class Scenario:
    """A validated scenario.

    Parameters
    ----------
    path : pathlib.Path
        The scenario file.
    experiment : Experiment
        Times, step and algorithm.
    fmus : dict of str to FMUConfig
        The FMU instances in declaration order.
    connections : list of Connection
        Output to input connections.
    signals : dict of str to SignalConfig
        Generated signals.
    events : list of Event
        Timed events, in time order.
    output : OutputConfig
        What is recorded and written.
    checks : list of CheckConfig
        Checks on the finished run.
    raw : dict
        The parsed TOML after overrides.
    backend : str or None
        The backend forced on every built-in source when it was loaded (None: each
        FMU's own).
    loops : list of cosim.loops.Loop
        The algebraic loops of the connections (``[experiment] loops`` says how they run).
    """

    path: Path
    experiment: Experiment
    fmus: dict[str, FMUConfig]  # declaration order
    connections: list[Connection]
    signals: dict[str, SignalConfig]
    events: list[Event]
    output: OutputConfig
    checks: list[CheckConfig]
    raw: dict
    backend: str | None = None
    loops: list = field(default_factory=list)

    def replace(self, *, set: dict | None = None, backend: str | None = None, experiment: dict | None = None,
                fmu: dict | None = None, connection=None, signal: dict | None = None, event=None,
                output: dict | None = None, check=None) -> Scenario:
        """A changed copy of this scenario, validated as a file with those changes would be.

        Parameters
        ----------
        set : dict, optional
            Dotted keys of the scenario file to values, as ``--set`` takes them
            (``{"fmu.plant.parameters.m_L": 150}``), or nested tables of them.
        backend : {"python", "native"}, optional
            Backend of every built-in FMU (default: as this scenario was loaded).
        experiment, output : dict, optional
            Keys merged into ``[experiment]`` and ``[output]``.
        fmu, signal : dict, optional
            ``{name: table}`` merged into ``[fmu.<name>]`` and ``[signal.<name>]``: a new
            name adds an FMU instance or a signal, an existing one has the given keys
            changed (nested tables merge key by key), None removes it.
        connection, event, check : dict or list of dict, optional
            Tables appended to ``[[connection]]``, ``[[event]]`` and ``[[check]]``
            (to replace them all, ``set={"connection": [...]}``).

        Returns
        -------
        Scenario
            The new scenario; this one is unchanged.

        Raises
        ------
        ScenarioError
            The changed scenario is malformed: the one-line message a file would give.

        Examples
        --------
        >>> import cosim
        >>> sc = cosim.load("scenarios/fig8_ftc_step.toml")
        >>> heavy = sc.replace(fmu={"plant": {"parameters": {"m_L": 150.0}}},
        ...                    check={"kind": "bounds", "variable": "plant.p_L", "max": 2e7})
        >>> heavy.fmus["plant"].parameters["m_L"], [c.kind for c in heavy.checks]
        (150.0, ['envelope', 'bounds'])
        >>> sc.replace(set={"fmu.plant.parameters.m_L": -1.0})
        Traceback (most recent call last):
        ...
        cosim.scenario.ScenarioError: fig8_ftc_step.toml: [fmu.plant] parameters.m_L = -1.0: below the FMU's minimum 0
        """
        import copy

        raw = copy.deepcopy(self.raw)
        label = f"{self.path.name}: replace"
        for name, tables in (("experiment", experiment), ("output", output), ("fmu", fmu), ("signal", signal)):
            if tables is not None:
                node = raw.setdefault(name, {})
                if not isinstance(tables, dict) or not isinstance(node, dict):
                    raise ScenarioError(f"{label} {name}: expected a table (dict), got {type_name(tables)}")
                _merge(node, tables)
        for name, entries in (("connection", connection), ("event", event), ("check", check)):
            if entries is not None:
                entries = [entries] if isinstance(entries, dict) else list(entries)
                node = raw.setdefault(name, [])
                if not isinstance(node, list):
                    raise ScenarioError(f"{label} {name}: the scenario's {name} is not an array of tables")
                node.extend(_plain(e) for e in entries)
        for key, value in flatten_overrides(set).items():
            apply_override(raw, key, value, label=f"{self.path.name}: override")
        return from_dict(raw, self.path, backend=backend or self.backend)

    def variable(self, key: str) -> Variable:
        """The variable of ``"fmu.var"``.

        Parameters
        ----------
        key : str
            ``"fmu.var"``.

        Returns
        -------
        Variable
            Its description.
        """
        fmu, _, name = key.partition(".")
        return self.fmus[fmu].variables[name]


# --- the file's structure (pass 1) ------------------------------------------------------


class _Experiment(Table):
    start_time: Finite = 0.0
    stop_time: Finite
    step_size: Positive
    algorithm: Literal["gauss-seidel", "jacobi"] = "gauss-seidel"
    order: list[str] | None = None
    loops: Literal["delay", "iterate"] | None = None
    loop_tolerance: Positive = 1e-10
    loop_iterations: Count = 100

    @model_validator(mode="after")
    def _grid(self):
        if not self.stop_time > self.start_time:
            fail(f"must be > start_time ({self.start_time!r}), got {self.stop_time!r}", "stop_time")
        n = (self.stop_time - self.start_time) / self.step_size
        if abs(n - round(n)) > 1e-6 * max(1.0, n) or round(n) < 1:
            fail(f"(stop_time - start_time) / step_size = {n:.6g} must be a whole number >= 1", "step_size")
        return self


class _Solver(Table):
    method: Literal[SOLVERS] = "cvode"
    step: Positive | None = None
    rtol: Positive | None = None
    atol: Positive | None = None
    max_step: Positive | None = None

    @model_validator(mode="after")
    def _settings(self):
        fixed = self.method != "cvode"
        if fixed and self.step is None:
            fail(f"method {self.method!r} needs step = the longest sub-step [s]", "step")
        wrong = [k for k in (("step",) if not fixed else ("rtol", "atol", "max_step")) if getattr(self, k) is not None]
        if wrong:
            fail(f"does not apply to method {self.method!r}", wrong[0])
        return self


class _FMU(Table):
    source: str
    backend: Literal[BACKENDS] | None = None
    fmi_version: Literal[FMI_VERSIONS] | None = None
    solver: _Solver | None = None
    parameters: dict[str, Any] = {}
    start: dict[str, Any] = {}
    step_multiple: Count = 1
    validate_md: bool = Field(True, alias="validate")


class _Connection(Table):
    from_: str = Field(alias="from")
    to: str
    factor: Finite = 1.0
    offset: Finite = 0.0
    convert: bool = True


class _Event(Table):
    time: Finite
    set: Annotated[dict[str, Any], Field(min_length=1)]


class _DisplayUnit(Table):
    unit: str
    factor: Finite | None = None


class _Output(Table):
    directory: str | None = None
    variables: list[str] | None = None
    plot: bool = True
    csv: bool = True
    interval: Positive | None = None
    display_units: dict[str, _DisplayUnit] = {}

    @field_validator("display_units", mode="before")
    @classmethod
    def _unit_names(cls, v):
        return {k: {"unit": u} if isinstance(u, str) else u for k, u in v.items()} if isinstance(v, dict) else v


class _Envelope(Table):
    kind: Literal["envelope"]
    name: str | None = None
    variable: str
    signal: str
    tolerance: NonNegative = 0.0
    preset: str | None = None
    lower: TF | None = None
    upper: TF | None = None

    @model_validator(mode="after")
    def _bounds(self):
        if self.preset is not None and self.preset not in ENVELOPES:
            hint = suggest(self.preset, ENVELOPES) or f" (presets: {', '.join(ENVELOPES)})"
            fail(f"no envelope preset {self.preset!r}{hint}", "preset")
        if self.preset is None and (self.lower is None or self.upper is None):
            fail(f"an envelope needs lower and upper bounds, or a preset ({', '.join(ENVELOPES)})",
                 "upper" if self.lower is not None else "lower")
        return self


class _Bounds(Table):
    kind: Literal["bounds"]
    name: str | None = None
    variable: str
    min: Finite | None = None
    max: Finite | None = None
    t_start: Finite | None = None
    tolerance: NonNegative = 0.0

    @model_validator(mode="after")
    def _some(self):
        if self.min is None and self.max is None:
            fail("a bounds check needs min, max or both", "min")
        return self


class _Scenario(Table):
    experiment: _Experiment
    fmu: Annotated[dict[str, _FMU], Field(min_length=1)]
    connection: list[_Connection] = []
    signal: dict[str, _signals.SIGNAL] = {}
    event: list[_Event] = []
    output: _Output = _Output()
    check: list[tagged(_Envelope, _Bounds, noun="check kind")] = []


#: Top-level tables whose entries are named tables ([fmu.<name>], [signal.<name>]).
_COLLECTIONS = ("fmu", "signal")


# --- overrides -----------------------------------------------------------------------

#: Tables whose keys are variable names (which may contain dots themselves).
_NAME_TABLES = ("parameters", "start", "set")


def parse_override(text: str) -> tuple[str, Any]:
    """Parse a ``--set`` argument.

    Parameters
    ----------
    text : str
        ``KEY=VALUE`` with VALUE a TOML value (a bare word falls back to a string).

    Returns
    -------
    tuple
        (key, value). Raises ScenarioError without ``=``.
    """
    key, sep, value = text.partition("=")
    key = key.strip()
    if not sep or not key:
        raise ScenarioError(f"--set {text!r}: expected KEY=VALUE")
    deep = f"--set {key}: the value nests arrays or tables deeper than {MAX_DEPTH} levels"
    try:
        parsed = tomllib.loads(f"v = {value.strip()}")["v"]
    except tomllib.TOMLDecodeError:
        return key, value.strip()
    except RecursionError:
        raise ScenarioError(deep) from None
    if too_deep(parsed, MAX_DEPTH - 1):
        raise ScenarioError(deep)
    return key, parsed


def apply_override(raw: dict, key: str, value: Any, label: str = "override") -> None:
    """Set the dotted ``key`` of the raw TOML dict to ``value`` (in place).

    Array-of-tables entries take an integer index (``event.0.time``); an index equal
    to the length appends a new table. After ``parameters.``, ``start.`` or ``set.``
    the rest of the key is one name (``event.0.set.plant.F_ext``).

    Parameters
    ----------
    raw : dict
        The scenario's TOML data, changed in place.
    key : str
        The dotted key.
    value : Any
        The value to set.
    label : str
        Prefix of error messages.

    Returns
    -------
    None
        Raises ScenarioError (one line) for a key that does not fit the data.
    """
    parts = key.split(".")
    if not all(parts):
        raise ScenarioError(f"{label} {key!r}: empty part in dotted key")
    node: Any = raw
    i = 0
    while True:
        part = parts[i]
        last = i == len(parts) - 1
        if isinstance(node, list):
            try:
                idx = int(part)
            except ValueError:
                raise ScenarioError(f"{label} {key!r}: {'.'.join(parts[:i])} is an array, expected an index, "
                                    f"got {part!r}") from None
            if not 0 <= idx <= len(node):
                raise ScenarioError(f"{label} {key!r}: index {idx} out of range (array has {len(node)} entries)")
            if idx == len(node):
                node.append({})
            if last:
                node[idx] = value
                return
            node = node[idx]
            i += 1
            continue
        if not isinstance(node, dict):
            raise ScenarioError(f"{label} {key!r}: {'.'.join(parts[:i])} is not a table")
        if part in _NAME_TABLES and i > 0 and not last:
            sub = node.setdefault(part, {})
            if not isinstance(sub, dict):
                raise ScenarioError(f"{label} {key!r}: {'.'.join(parts[:i + 1])} is not a table")
            sub[".".join(parts[i + 1:])] = value
            return
        if last:
            node[part] = value
            return
        if part not in node:
            node[part] = [] if part in ("connection", "event", "check") and i == 0 else {}
        node = node[part]
        i += 1


def _plain(value):
    """``value`` with numpy scalars and arrays as Python numbers and lists, tuples as
    lists, tables copied: what tomllib would have given for it."""
    if isinstance(value, dict):
        return {str(k): _plain(v) for k, v in value.items()}
    if isinstance(value, (list, tuple)):
        return [_plain(v) for v in value]
    if hasattr(value, "tolist") and not isinstance(value, (str, bytes)):  # numpy scalar or array
        return _plain(value.tolist())
    if isinstance(value, Path):
        return str(value)
    return value


def _merge(node: dict, changes: dict) -> None:
    """Merge ``changes`` into the raw table ``node``: tables key by key, None removes."""
    for k, v in changes.items():
        if v is None:
            node.pop(k, None)
        elif isinstance(v, dict) and isinstance(node.get(k), dict):
            _merge(node[k], v)
        else:
            node[k] = _plain(v)


def flatten_overrides(overrides: dict | None) -> dict:
    """Dotted keys from ``--set``-style overrides given as dotted keys or nested tables.

    Parameters
    ----------
    overrides : dict or None
        ``{"fmu.plant.parameters.m_L": 150}``, ``{"fmu": {"plant": {"parameters":
        {"m_L": 150}}}}`` or a mix; a table is descended into, any other value is set.

    Returns
    -------
    dict
        ``{dotted key: value}`` with numpy numbers as Python numbers.

    Raises
    ------
    ScenarioError
        A key that is not a non-empty string.

    Examples
    --------
    >>> flatten_overrides({"fmu": {"plant.parameters": {"m_L": 150}}, "experiment.stop_time": 5})
    {'fmu.plant.parameters.m_L': 150, 'experiment.stop_time': 5}
    """
    out: dict = {}

    def walk(table: dict, prefix: str) -> None:
        for k, v in table.items():
            if not isinstance(k, str) or not k:
                raise ScenarioError(f"override {prefix}{k!r}: a key must be a non-empty string")
            if isinstance(v, dict) and v:
                walk(v, f"{prefix}{k}.")
            else:
                out[f"{prefix}{k}"] = _plain(v)

    if overrides is not None:
        if not isinstance(overrides, dict):
            raise ScenarioError(f"overrides: expected a dict of dotted keys, got {type_name(overrides)}")
        walk(overrides, "")
    return out


# --- FMU resolution ------------------------------------------------------------------


def resolve_source(source: str, base_dir: Path, backend: str | None = None, fmi_version: int = 2) -> Path:
    """A path (relative to ``base_dir``) to an existing .fmu, or a built-in FMU name.

    Parameters
    ----------
    source : str
        A ``.fmu`` path or a built-in name (``EHA``, ``QFT_N``, ``QFT_FTC``).
    base_dir : pathlib.Path
        Folder a relative path resolves against.
    backend : str, optional
        Backend of a built-in FMU ("python" or "native"; None: python).
    fmi_version : int
        FMI version of a built-in FMU (2 or 3; 3 from the native backend).

    Returns
    -------
    pathlib.Path
        The FMU file. Raises ValueError with a one-line reason.
    """
    p = Path(source)
    if not p.is_absolute():
        p = base_dir / p
    if source.endswith(".fmu") or p.exists():
        problem = _input_problem(p)
        if problem:
            raise ValueError(problem)
        return p
    if "/" in source or "\\" in source:
        raise ValueError(f"no such file: {source}")
    try:
        from fmu_build.builtin import fmu_path  # lazy: cosim reaches our FMUs only here
    except ImportError as e:
        raise ValueError(f"{source!r} is not a file and built-in FMUs are unavailable ({e})") from None
    try:
        return Path(fmu_path(source, backend=backend or "python", fmi_version=fmi_version))
    except ValueError as e:
        msg = str(e).splitlines()[0] if str(e) else f"unknown built-in FMU {source!r}"
        raise ValueError(msg) from None


def builtin_overrides(raw: dict, base_dir: Path, values: dict) -> dict:
    """Overrides that set keys of every ``[fmu.NAME]`` whose source is a built-in name.

    Parameters
    ----------
    raw : dict
        A scenario's raw table (overrides applied).
    base_dir : pathlib.Path
        The folder its relative sources resolve against.
    values : dict
        Key -> value for each such FMU, e.g. ``{"fmi_version": 3}``.

    Returns
    -------
    dict
        ``{"fmu.NAME.KEY": value}``.
    """
    out = {}
    for name, table in (raw.get("fmu") or {}).items():
        source = (table or {}).get("source") if isinstance(table, dict) else None
        if isinstance(source, str) and not source.endswith(".fmu") and "/" not in source and "\\" not in source \
                and not (base_dir / source).exists():
            out.update({f"fmu.{name}.{k}": v for k, v in values.items()})
    return out


_MODEL_DESCRIPTIONS: dict[tuple, object] = {}


def _read_md(path: Path, validate_md: bool):
    """fmpy's model description of an .fmu, read once per process and file version
    (path, size, mtime; about 4 ms each: the runs a sweep's worker runs one after the
    other find theirs read). Treated as read-only."""
    from fmpy import read_model_description

    try:
        st = path.stat()
        key = (str(path), st.st_size, st.st_mtime_ns, validate_md)
        md = _MODEL_DESCRIPTIONS.get(key)
        if md is not None:
            return md
        bad = unsafe_member(path)
        if bad is None:
            md = _MODEL_DESCRIPTIONS[key] = read_model_description(str(path), validate=validate_md)
            return md
    except Exception as e:  # fmpy raises ValidationError, BadZipFile, KeyError, ...
        raise ValueError(f"cannot read {path.name}: {_first_lines(e)}") from None
    raise ValueError(f"{path.name}: archive member {bad!r} would be extracted outside the FMU's folder "
                     "(an absolute path or '..')")


def _first_lines(e: Exception) -> str:
    first = [ln.strip(" -") for ln in str(e).strip().splitlines() if ln.strip()]
    return "; ".join(first[:2]) if first else type(e).__name__


def unsafe_member(archive: Path) -> str | None:
    """The first member of a zip archive that extraction would place outside its folder
    (an absolute name, a drive letter, or a ``..`` part), or None; a file that is not a
    zip archive gives None (the reader reports it).

    Parameters
    ----------
    archive : pathlib.Path
        An ``.fmu`` (or ``.ssp``) file.

    Returns
    -------
    str or None
        The member's name as stored.
    """
    import re
    import zipfile

    try:
        with zipfile.ZipFile(archive) as z:
            names = z.namelist()
    except (zipfile.BadZipFile, OSError):
        return None
    for name in names:
        parts = re.split(r"[/\\]", name)
        if name.startswith(("/", "\\")) or re.match(r"[A-Za-z]:", name) or ".." in parts:
            return name
    return None


def _float_or_none(v):
    return None if v in (None, "") else float(v)


def _variables(fmu: str, md) -> dict[str, Variable]:
    out = {}
    for v in md.modelVariables:
        dt = v.declaredType
        unit = v.unit or getattr(dt, "unit", None)
        lo = v.min if v.min is not None else getattr(dt, "min", None)
        hi = v.max if v.max is not None else getattr(dt, "max", None)
        items = tuple(int(it.value) for it in dt.items) if v.type == "Enumeration" and dt is not None else None
        out[v.name] = Variable(fmu, v.name, int(v.valueReference), call_type(v.type), v.causality or "local",
                               v.variability or "continuous", unit, _float_or_none(lo), _float_or_none(hi), items)
    return out


def _units(md) -> dict[str, tuple[tuple, float, float]]:
    """Unit name -> (base-unit exponents, factor, offset) of a model description."""
    out = {}
    for u in md.unitDefinitions or ():
        b = u.baseUnit
        if b is not None:
            exps = tuple(int(getattr(b, k) or 0) for k in ("kg", "m", "s", "A", "K", "mol", "cd", "rad"))
            out[u.name] = (exps, float(b.factor or 1.0), float(b.offset or 0.0))
    return out


_PREFIXES = {"p": 1e-12, "n": 1e-9, "u": 1e-6, "µ": 1e-6, "m": 1e-3, "c": 1e-2, "k": 1e3, "M": 1e6, "G": 1e9}


# --- the loader ----------------------------------------------------------------------


def read_toml(path: Path, what: str = "scenario file", error: type | None = None) -> dict:
    """The TOML table of ``path`` (see ``model.validation.read_toml``).

    Parameters
    ----------
    path : pathlib.Path
        The file.
    what : str
        What it is, for the message of a missing file.
    error : exception class, optional
        Raised on failure (default ScenarioError).

    Returns
    -------
    dict
        The parsed TOML.
    """
    return _read_toml(path, what, error or ScenarioError)


def load(path, overrides: dict | None = None, backend: str | None = None) -> Scenario:
    """Read, override and validate a scenario file.

    An ``.ssp`` archive, an ``.ssd`` or an OSP ``.xml`` system structure is read by
    ``cosim.systems.read_system`` (with a ``.toml`` of the same stem beside it merged in).

    Parameters
    ----------
    path : str or pathlib.Path
        The scenario TOML.
    overrides : dict, optional
        Dotted key -> value (see ``apply_override``).
    backend : str, optional
        "python" or "native": forces the backend of every built-in source.

    Returns
    -------
    Scenario
        The validated scenario.

    Raises
    ------
    ScenarioError
        A malformed scenario; the message is one line naming file, table and key.
    """
    path = named = Path(path)
    if path.suffix.lower() in SSP_SUFFIXES:  # systems from other tools: SSP archives, OSP structures
        problem = _input_problem(path)
        if problem:
            raise ScenarioError(f"{path}: {problem}")
        raw, named = read_system(path)  # named: the file relative paths resolve against
    else:
        raw = read_toml(path)
    for key, value in (overrides or {}).items():
        apply_override(raw, str(key), value, label=f"{path.name}: override")
    return from_dict(raw, named, backend=backend)


class _Ctx:
    """One-line messages '<file>: <where> <key>: <problem>', and the references of the
    second pass: variables looked up by "fmu.var" and the inputs already driven."""

    def __init__(self, filename: str, fmus: dict | None = None):
        self.filename, self.fmus, self.driven = filename, fmus if fmus is not None else {}, {}

    def error(self, where: str, key: str | None, problem: str) -> ScenarioError:
        loc = " ".join(s for s in (where, key) if s)
        return ScenarioError(f"{self.filename}: {loc}: {problem}" if loc else f"{self.filename}: {problem}")

    def var(self, where: str, key: str, ref: str, want: str | None = None, drive: str | None = None,
            types: tuple | None = None) -> Variable:
        """The variable ``ref`` ("fmu.var"), checked to have causality ``want`` and a type
        in ``types``; ``drive`` (what drives it) marks an input as driven."""
        shown = f"{key} = {ref!r}"
        fmu, dot, name = ref.partition(".")
        if not dot or not name:
            raise self.error(where, shown, "expected 'fmu.variable'")
        if fmu not in self.fmus:
            raise self.error(where, shown, f"no FMU named {fmu!r}{suggest(fmu, self.fmus)}")
        vs = self.fmus[fmu].variables
        if name not in vs:
            raise self.error(where, shown, f"no such variable in {self.fmus[fmu].path.name}{suggest(name, vs)}")
        v = vs[name]
        if v.type not in _PY_TYPES:
            raise self.error(where, shown, f"{v.key} has type {v.type}, which this master does not move "
                                           "(FMI 3.0 Float64, Int32, Boolean, String and Enumeration only)")
        if want and v.causality != want:
            raise self.error(where, shown, f"{v.key} is {_article(v.causality)}, not {_article(want)}")
        if types and v.type not in types:
            raise self.error(where, shown, f"type mismatch: {v.key} is {v.type}; " +
                             ("signals are Real" if types == ("Real",) else "checks apply to numbers"))
        if drive:
            if v.key in self.driven:
                raise self.error(where, shown, f"{v.key} is already driven by {self.driven[v.key]}")
            self.driven[v.key] = drive
        return v


def _article(causality: str) -> str:
    return f"an {causality}" if causality[:1] in "aeiou" else f"a {causality}"


_PY_TYPES = {"Real": (int, float), "Integer": int, "Enumeration": int, "Boolean": bool, "String": str}
_NUMBERS = ("Real", "Integer", "Enumeration", "Boolean")


def _value_for(ctx, where, key, var: Variable, v):
    """Check a TOML value against an FMI variable (type, min, max, items); returns the value to set."""
    if var.type not in _PY_TYPES:
        raise ctx.error(where, key, f"{var.key} has unsupported type {var.type}")
    if not isinstance(v, _PY_TYPES[var.type]) or (var.type != "Boolean" and isinstance(v, bool)):
        raise ctx.error(where, key, f"type mismatch: {var.key} is {var.type}, got {type_name(v)} {v!r}")
    shown = f"{key} = {v!r}"
    if var.type == "Real" and not math.isfinite(v):
        raise ctx.error(where, shown, "must be finite")
    if var.type in ("Integer", "Enumeration") and not -(2**31) <= v < 2**31:
        raise ctx.error(where, key, f"{v} is out of the 32-bit Integer range")
    if var.items is not None and v not in var.items:
        raise ctx.error(where, shown, f"not one of the FMU's values {', '.join(map(str, var.items))}")
    if var.min is not None and v < var.min:
        raise ctx.error(where, shown, f"below the FMU's minimum {var.min:g}")
    if var.max is not None and v > var.max:
        raise ctx.error(where, shown, f"above the FMU's maximum {var.max:g}")
    return float(v) if var.type == "Real" else v


def _fmu(ctx: _Ctx, name: str, spec: _FMU, base: Path, backend: str | None, md_cache: dict) -> FMUConfig:
    """Resolve one [fmu.<name>] table: its FMU, model description, parameters, starts."""
    w = f"[fmu.{name}]"
    if not name.isidentifier() or name == "signal":
        raise ctx.error(w, None, "an FMU name must be an identifier (letters, digits, _) other than 'signal'")
    is_file = spec.source.endswith(".fmu") or Path(spec.source).is_absolute() or (base / spec.source).exists()
    for key in ("backend", "fmi_version"):
        if getattr(spec, key) is not None and is_file:
            raise ctx.error(w, key, f"applies to built-in sources only; {spec.source!r} is a file")
    chosen = None if is_file else (backend or spec.backend or "python")
    version = spec.fmi_version or 2
    if version == 3 and chosen == "python":
        raise ctx.error(w, "fmi_version = 3", 'FMI 3.0 built-in FMUs come from the native backend: set backend = '
                                              '"native" (or --backend native)')
    try:
        fpath = resolve_source(spec.source, base, chosen, version).resolve()
        if fpath not in md_cache:
            md_cache[fpath] = _read_md(fpath, spec.validate_md)
    except ValueError as e:
        raise ctx.error(w, f"source = {spec.source!r}", str(e)) from None
    md = md_cache[fpath]
    solver = _interface(ctx, w, fpath, md, spec.solver)
    cfg = FMUConfig(name, spec.source, fpath, md, _variables(name, md), step_multiple=spec.step_multiple,
                    backend=chosen, solver=solver, fmi_version=fmi_version(md))
    for table, allowed, other in (("parameters", "parameter", "start"), ("start", "input", "parameters")):
        for vname, value in getattr(spec, table).items():
            key, var = f"{table}.{vname}", cfg.variables.get(vname)
            if var is None:
                raise ctx.error(w, key, f"no such variable in {fpath.name}{suggest(vname, cfg.variables)}")
            if var.causality != allowed:
                hint = f"use {other} = {{...}} for {var.causality}s" if var.causality in ("parameter", "input") \
                    else "it cannot be set"
                raise ctx.error(w, key, f"{var.key} has causality {var.causality}; {hint}")
            if var.variability == "constant":
                raise ctx.error(w, key, f"{var.key} is a constant")
            getattr(cfg, table)[vname] = _value_for(ctx, w, key, var, value)
    return cfg


def _interface(ctx: _Ctx, w: str, fpath: Path, md, solver: _Solver | None) -> dict | None:
    """The unit's solver settings (None: it runs co-simulation), checked against the
    FMU's FMI version and interfaces; an FMU with Model Exchange only gets CVode."""
    if fmi_version(md) not in FMI_VERSIONS:
        kind = "co-simulation" if md.coSimulation is not None else "model exchange"
        raise ctx.error(w, "source", f"{fpath.name} is an FMI {md.fmiVersion} {kind} FMU; this master runs FMI 2.0 "
                                     "and 3.0 FMUs")
    try:
        me = interface_of(md, solver is not None) == "modelExchange"
    except ValueError:
        raise ctx.error(w, "solver", f"applies to Model Exchange units; {fpath.name} offers co-simulation only") \
            from None
    if not me:
        return None
    return {k: v for k, v in (solver or _Solver()).model_dump().items() if v is not None}


def _conversion(c: _Connection, src: Variable, dst: Variable, fmus: dict) -> tuple[float, float] | str:
    """(factor, offset) from the explicit keys and the units of both ends, or the problem."""
    if not (c.convert and src.unit and dst.unit and src.unit != dst.unit):
        return c.factor, c.offset
    a, b = (_units(fmus[v.fmu].model_description).get(v.unit) for v in (src, dst))
    ends = f"{src.key} [{src.unit}] -> {dst.key} [{dst.unit}]"
    keep = "(convert = false connects the values as they are)"
    if a is None or b is None:
        missing = src if a is None else dst
        return f"cannot convert {ends}: {fmus[missing.fmu].path.name} does not define unit {missing.unit!r} {keep}"
    if a[0] != b[0]:
        return f"units differ: {ends} have different base units {keep}"
    cf, co = a[1] / b[1], (a[2] - b[2]) / b[1]  # base = f u + o at each end: y = (f_s x + o_s - o_d) / f_d
    return cf * c.factor, cf * c.offset + co


def from_dict(raw: dict, path: Path, backend: str | None = None) -> Scenario:
    """Validate a raw scenario dict.

    Parameters
    ----------
    raw : dict
        The scenario's TOML data (after overrides).
    path : pathlib.Path
        The file it came from: names it in messages; relative paths resolve against
        its folder.
    backend : str, optional
        Forces the backend of every built-in source.

    Returns
    -------
    Scenario
        The validated scenario. Raises ScenarioError (one line).
    """
    path = Path(path)
    base = path.resolve().parent
    if backend is not None and backend not in BACKENDS:
        raise ScenarioError(f"--backend {backend!r}: must be one of {', '.join(BACKENDS)}")
    doc = validate(_Scenario, raw, path.name, ScenarioError, collections=_COLLECTIONS, context={"base_dir": base})
    ex, fmus, md_cache = doc.experiment, {}, {}
    ctx = _Ctx(path.name, fmus)
    for name, spec in doc.fmu.items():
        fmus[name] = _fmu(ctx, name, spec, base, backend, md_cache)
    if ex.order is not None and sorted(ex.order) != sorted(fmus):
        raise ctx.error("[experiment]", "order", f"must list every FMU exactly once: {', '.join(fmus)}")
    experiment = Experiment(ex.start_time, ex.stop_time, ex.step_size, ex.algorithm,
                            tuple(ex.order) if ex.order is not None else None, ex.loops, ex.loop_tolerance,
                            ex.loop_iterations)
    _capabilities(ctx, experiment, fmus)

    connections = _connections(ctx, doc.connection, fmus)
    loops = _loops(ctx, experiment, fmus, connections)
    sigs = _signal_configs(ctx, doc.signal)
    events = _events(ctx, doc.event, ex)
    directory, names = _output_names(ctx, doc.output, ex, base, fmus, sigs)
    checks = _checks(ctx, doc.check, ex, sigs, names)
    out = doc.output
    output = OutputConfig(directory, tuple(names), out.plot, out.csv, out.interval,
                          _display_units(ctx, out.display_units, fmus))
    problem = size_problem(experiment, len(names), out.interval, len({c.variable for c in checks}), len(checks))
    if problem:
        raise ctx.error("[experiment]", None, problem)
    return Scenario(path, experiment, fmus, connections, sigs, events, output, checks, raw, backend, loops)


def _connections(ctx, specs, fmus: dict) -> list:
    """The ``[[connection]]`` tables as Connections: an output to an input of the same
    type (Integer and Enumeration interchangeable), scaled only between Reals."""
    connections = []
    for i, c in enumerate(specs):
        w = f"[[connection]] #{i + 1}"
        src = ctx.var(w, "from", c.from_, want="output")
        dst = ctx.var(w, "to", c.to, want="input")
        if src.type != dst.type and {src.type, dst.type} != {"Integer", "Enumeration"}:
            raise ctx.error(w, None, f"type mismatch: {src.key} is {src.type}, {dst.key} is {dst.type}")
        ctx.var(w, "to", c.to, drive=f"the connection from {src.key}")
        conv = _conversion(c, src, dst, fmus)
        if isinstance(conv, str):
            raise ctx.error(w, None, conv)
        if src.type != "Real" and conv != (1.0, 0.0):
            raise ctx.error(w, "factor", f"{src.key} is {src.type}; only Real connections scale")
        connections.append(Connection(src, dst, *conv))
    return connections


def _signal_configs(ctx, specs: dict) -> dict:
    """The ``[signal.NAME]`` tables as SignalConfigs (each drives Real inputs), with
    their sums resolved."""
    sigs = {name: SignalConfig(name, sig.kind, sig, tuple(
        ctx.var(f"[signal.{name}]", f"to[{j}]", ref, want="input", types=("Real",), drive=f"signal {name!r}")
        for j, ref in enumerate(sig.to))) for name, sig in specs.items()}
    problem = _signals.resolve_sums({n: s.signal for n, s in sigs.items()})
    if problem:
        raise ctx.error(f"[signal.{problem[0]}]", problem[1], problem[2])
    return sigs


def _events(ctx, specs, ex) -> list:
    """The ``[[event]]`` tables as Events in time order (same-time events in file
    order): each sets inputs no connection or signal drives, and tunable parameters."""
    events = []
    for i, e in enumerate(specs):
        w = f"[[event]] #{i + 1}"
        if not ex.start_time <= e.time <= ex.stop_time:
            raise ctx.error(w, "time", f"{e.time!r} is outside [start_time, stop_time] = "
                                       f"[{ex.start_time!r}, {ex.stop_time!r}]")
        sets = {}
        for ref, value in e.set.items():
            key, var = f"set.{ref}", ctx.var(w, "set", ref)
            if var.causality == "input" and var.key in ctx.driven:
                raise ctx.error(w, key, f"{var.key} is driven by {ctx.driven[var.key]}; an event cannot set it")
            if var.causality == "parameter" and var.variability != "tunable":
                raise ctx.error(w, key, f"{var.key} is a {var.variability} parameter; "
                                        "only tunable parameters change during a run")
            if var.causality not in ("input", "parameter"):
                raise ctx.error(w, key, f"{var.key} is {_article(var.causality)}; "
                                        "events set inputs and tunable parameters")
            sets[var.key] = (var, _value_for(ctx, w, key, var, value))
        events.append(Event(e.time, sets))
    events.sort(key=lambda ev: ev.time)  # stable: same-time events keep file order
    return events


def _output_names(ctx, out, ex, base: Path, fmus: dict, sigs: dict) -> tuple[Path | None, list[str]]:
    """``[output]``: its folder (resolved against ``base``) and the recorded names
    (default: every output and signal); the interval a whole number of steps."""
    w = "[output]"
    directory = None if out.directory is None else Path(os.path.normpath(base / out.directory))
    if out.interval is not None:
        n = out.interval / ex.step_size
        if abs(n - round(n)) > 1e-6 * max(1.0, n) or round(n) < 1:
            raise ctx.error(w, "interval", f"{out.interval!r} s must be a whole multiple of step_size "
                                           f"({ex.step_size!r} s)")
    if out.variables is None:
        return directory, [v.key for f in fmus.values() for v in f.variables.values()
                           if v.causality == "output"] + [f"signal.{s}" for s in sigs]
    names: list[str] = []
    for j, ref in enumerate(out.variables):
        key = f"variables[{j}] = {ref!r}"
        if ref.startswith("signal.") and ref[7:] not in sigs:
            raise ctx.error(w, key, f"no signal named {ref[7:]!r}{suggest(ref[7:], sigs)}")
        if not ref.startswith("signal."):
            ctx.var(w, f"variables[{j}]", ref)
        if ref in names:
            raise ctx.error(w, key, "listed twice")
        names.append(ref)
    return directory, names


def _checks(ctx, specs, ex, sigs: dict, names: list[str]) -> list:
    """The ``[[check]]`` tables as CheckConfigs; a checked variable is added to the
    recorded ``names``."""
    checks = []
    for i, c in enumerate(specs):
        w = f"[[check]] #{i + 1}"
        var = ctx.var(w, "variable", c.variable, types=_NUMBERS)
        chk = CheckConfig(c.kind, c.name or f"{c.kind}:{var.key}", var.key, tolerance=c.tolerance)
        if c.kind == "envelope":
            if c.signal not in sigs:
                raise ctx.error(w, f"signal = {c.signal!r}", f"no signal named {c.signal!r}{suggest(c.signal, sigs)}")
            chk.signal, chk.preset = c.signal, c.preset
            preset = validate(_Bound, ENVELOPES.get(chk.preset, {}), f"cosim.presets {chk.preset}", ScenarioError)
            chk.lower, chk.upper = (LTI.from_spec(getattr(c, s) or getattr(preset, s)) for s in ("lower", "upper"))
        else:
            chk.min, chk.max = c.min, c.max
            chk.t_start = c.t_start if c.t_start is not None else ex.start_time
        if var.key not in names:
            names.append(var.key)  # a checked variable is always recorded
        checks.append(chk)
    return checks


#: A step differing from the regular one by less than this (relative) is the same step
#: (the last step of a grid whose points are not exact binary fractions).
SAME_STEP = 1e-9


def _capabilities(ctx, ex: Experiment, fmus: dict) -> None:
    """Refuse what the FMUs' capability flags forbid: a variable communication step
    for an FMU with canHandleVariableCommunicationStepSize false (its last step,
    ``cosim.plan.final_step``, differs from its regular step), a second instance of
    an FMU with canBeInstantiatedOnlyOncePerProcess."""
    seen: dict = {}
    for name, cfg in fmus.items():
        cs, w = getattr(cfg.model_description, cfg.interface), f"[fmu.{name}]"
        regular = cfg.step_multiple * ex.step_size
        _, last = final_step(ex.start_time, ex.step_size, ex.n_steps, cfg.step_multiple, ex.stop_time)
        variable = cfg.solver is not None or cs.canHandleVariableCommunicationStepSize  # ME: any step
        if not variable and abs(last - regular) > SAME_STEP * regular:
            raise ctx.error(w, "step_multiple" if cfg.step_multiple > 1 else None,
                            f"{cfg.path.name} cannot take a variable communication step "
                            f"(canHandleVariableCommunicationStepSize false), but its steps would be {regular:.12g} s "
                            f"and a last one of {last:.12g} s: make the run a whole number of its steps")
        if cs.canBeInstantiatedOnlyOncePerProcess and cfg.path in seen:
            raise ctx.error(w, "source", f"{cfg.path.name} can be instantiated only once per process "
                                         f"(canBeInstantiatedOnlyOncePerProcess), and [fmu.{seen[cfg.path]}] "
                                         "is an instance already")
        seen.setdefault(cfg.path, name)


def _loops(ctx, ex: Experiment, fmus: dict, connections) -> list:
    """The algebraic loops (``cosim.loops.find_loops``), refused without an explicit
    ``[experiment] loops``; "iterate" needs every FMU to get and set its state."""
    loops = find_loops(fmus, connections)
    if loops and ex.loops is None:
        raise ctx.error("[experiment]", "loops", f"algebraic loop of direct feedthrough "
                                                 f"({'; '.join(lp.describe() for lp in loops)}): "
                                                 'set loops = "delay" (one connection reads the previous point) '
                                                 'or "iterate" (fixed-point iteration of each step)')
    if loops and ex.loops == "iterate":
        for name, cfg in fmus.items():
            if cfg.solver is not None:
                raise ctx.error("[experiment]", 'loops = "iterate"',
                                f"rolls every FMU back between iterations, but {name} is a Model Exchange unit "
                                "(its solver is not rolled back)")
            if not cfg.model_description.coSimulation.canGetAndSetFMUstate:
                raise ctx.error("[experiment]", 'loops = "iterate"',
                                f"rolls every FMU back between iterations, but {name} ({cfg.path.name}) "
                                "cannot get and set its state (canGetAndSetFMUstate is false)")
    return loops


#: Most communication steps a run may take; the environment variable ``EHA_MAX_STEPS``
#: sets another limit.
MAX_STEPS = 10**9

#: Share of the memory available at load (``MemAvailable``) a run's recorded results may
#: take by the estimate of ``result_bytes``; ``EHA_MAX_RESULT_MB`` sets a limit in MiB.
RESULT_MEMORY_SHARE = 0.8


#: float64 values per communication step one check holds at most while it is evaluated
#: (an envelope check over 1e6 steps: 13.6 at its peak, its reference, bounds and the FFT
#: convolution's buffers; 3 of them stay for its figure).
CHECK_FLOATS = 16


def result_bytes(n_steps: int, columns: int, every: int = 1, checked: int = 0, checks: int = 0) -> int:
    """Estimated peak memory of a run's recorded results [bytes].

    The rows recorded (``n_steps / every + 1``: time and ``columns`` float64 values),
    twice (the blocks and the result's arrays); with checks and ``every`` > 1 the
    ``checked`` variables and time at every step, twice as well; and per check
    ``CHECK_FLOATS`` float64 values per step. The steps not recorded take the memory
    of one chunk (``cosim.recording``), not counted.

    Parameters
    ----------
    n_steps : int
        Communication steps.
    columns : int
        Recorded columns besides time.
    every : int
        Steps per recorded row.
    checked : int
        Variables the checks read (recorded at every step).
    checks : int
        Checks.

    Returns
    -------
    int
        Bytes.
    """
    steps = n_steps + 2
    rows = n_steps // max(1, every) + 2
    dense = 2 * 8 * steps * (checked + 1) if checks and every > 1 else 0
    return 2 * 8 * rows * (columns + 1) + dense + 8 * steps * CHECK_FLOATS * checks


def _env_limit(name: str, default):
    text = os.environ.get(name, "").strip()
    if not text:
        return default
    try:
        v = float(text)
    except ValueError:
        v = math.nan
    if not (v > 0 and math.isfinite(v)):
        raise ScenarioError(f"{name}={text!r}: expected a number > 0")
    return v


def _memory_available() -> int | None:
    """Bytes of memory available to a new allocation (Linux ``MemAvailable``), or None."""
    try:
        with open("/proc/meminfo", encoding="ascii") as fh:
            for line in fh:
                if line.startswith("MemAvailable:"):
                    return int(line.split()[1]) * 1024
    except (OSError, ValueError, IndexError):
        pass
    try:
        return os.sysconf("SC_AVPHYS_PAGES") * os.sysconf("SC_PAGE_SIZE")
    except (ValueError, OSError, AttributeError):
        return None


def size_problem(ex: Experiment, columns: int, interval: float | None = None, checked: int = 0,
                 checks: int = 0) -> str | None:
    """Why a run of ``ex`` is too large to start, or None: more than ``MAX_STEPS``
    communication steps (``EHA_MAX_STEPS``), or recorded results whose estimate
    (``result_bytes``) exceeds ``EHA_MAX_RESULT_MB`` MiB, by default
    ``RESULT_MEMORY_SHARE`` of the memory available.

    Parameters
    ----------
    ex : Experiment
        Times and step.
    columns : int
        Recorded columns besides time.
    interval : float, optional
        Recording interval [s] (None: every step).
    checked : int
        Variables the checks read.
    checks : int
        Checks.

    Returns
    -------
    str or None
        One line naming the step count or the memory and the limit.
    """
    n = (ex.stop_time - ex.start_time) / ex.step_size
    max_steps = _env_limit("EHA_MAX_STEPS", MAX_STEPS)
    if not n <= max_steps:
        return (f"(stop_time - start_time) / step_size = {n:.4g} steps of {ex.step_size:g} s, more than the "
                f"limit of {max_steps:.4g} (EHA_MAX_STEPS sets another)")
    every = 1 if interval is None else max(1, int(round(interval / ex.step_size)))
    need = result_bytes(ex.n_steps, columns, every, checked, checks)
    mb = _env_limit("EHA_MAX_RESULT_MB", None)
    if mb is not None:
        limit, what = mb * 2**20, "the limit set by EHA_MAX_RESULT_MB"
    else:
        avail = _memory_available()
        if avail is None:
            return None
        limit = RESULT_MEMORY_SHARE * avail
        what = (f"{RESULT_MEMORY_SHARE:.0%} of the {_size(avail)} of memory available "
                "(EHA_MAX_RESULT_MB sets another limit)")
    if need > limit:
        dense = f" and {checked} checked variable(s) every step" if checks and every > 1 else ""
        return (f"{ex.n_steps} steps recording {columns + 1} columns every {every} step(s){dense} need an estimated "
                f"{_size(need)} of memory, more than {_size(limit)}: {what}; shorten the run, take longer "
                "steps or record less often ([output] interval, without checks)")
    return None


def _size(n: float) -> str:
    return f"{n / 2**30:.3g} GiB" if n >= 2**30 else f"{n / 2**20:.3g} MiB"


class _Bound(Table):
    source: str = ""
    lower: TF | None = None
    upper: TF | None = None


def _display_units(ctx, table: dict, fmus: dict) -> dict[str, tuple[str, float]]:
    """unit -> (display unit, factor) from [output] display_units."""
    used = {v.unit for f in fmus.values() for v in f.variables.values() if v.unit}
    out = {}
    for unit, d in table.items():
        key = f"display_units.{unit}"
        if unit not in used:
            raise ctx.error("[output]", key, f"no variable has unit {unit!r}{suggest(unit, used)}")
        factor = d.factor
        if factor is None:  # a DisplayUnit of the FMUs, else an SI prefix of a plain unit
            for f in fmus.values():
                for u in f.model_description.unitDefinitions or ():
                    for du in (u.displayUnits or ()) if u.name == unit else ():
                        if du.name == d.unit and factor is None:
                            factor = float(du.factor or 1.0)
            if factor is None and unit.isalpha() and d.unit[1:] == unit and d.unit[:1] in _PREFIXES:
                factor = 1.0 / _PREFIXES[d.unit[:1]]
            if factor is None:
                raise ctx.error("[output]", key, f"cannot tell the factor from {unit!r} to {d.unit!r}; "
                                                 f"give {{ unit = {d.unit!r}, factor = ... }}")
        if factor == 0.0:
            raise ctx.error("[output]", f"{key}.factor", "must not be 0")
        out[unit] = (d.unit, float(factor))
    return out
