"""Scenario files: TOML loading, dotted-key overrides and strict validation.

``load(path, overrides)`` reads a scenario with tomllib, applies overrides (dotted
keys of the raw TOML, see ``apply_override``), resolves every FMU source, reads the
model descriptions with fmpy and validates everything against them. Any problem
raises ``ScenarioError`` whose str is one line naming the file, the table and the
key, e.g.::

    fig8.toml: [fmu.ctrl] parameters.Tss: no such variable in QFT_FTC.fmu (did you mean Ts?)

The schema (all times in s) is documented in ``cosim/README.md``.
"""
from __future__ import annotations

import difflib
import math
import os
import sys
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

if sys.version_info >= (3, 11):
    import tomllib
else:  # pragma: no cover
    import tomli as tomllib

from . import signals as _signals
from .checks import DEFAULT_T_L, DEFAULT_T_U, LTI


class ScenarioError(ValueError):
    """A malformed scenario; str(err) is the one-line message."""


# --- dataclasses ---------------------------------------------------------------------


@dataclass(frozen=True)
class Variable:
    """One model variable of one FMU instance (from its modelDescription.xml)."""

    fmu: str
    name: str
    vr: int
    type: str  # Real | Integer | Boolean | String | Enumeration
    causality: str
    variability: str
    unit: str | None = None

    @property
    def key(self) -> str:
        return f"{self.fmu}.{self.name}"


@dataclass
class Experiment:
    start_time: float
    stop_time: float
    step_size: float
    algorithm: str = "gauss-seidel"  # or "jacobi"
    order: tuple[str, ...] | None = None

    @property
    def n_steps(self) -> int:
        return int(round((self.stop_time - self.start_time) / self.step_size))


@dataclass
class FMUConfig:
    name: str
    source: str
    path: Path
    model_description: Any
    variables: dict[str, Variable]
    parameters: dict[str, Any] = field(default_factory=dict)
    start: dict[str, Any] = field(default_factory=dict)
    step_multiple: int = 1


@dataclass(frozen=True)
class Connection:
    src: Variable
    dst: Variable
    factor: float = 1.0  # value at dst = factor * value at src + offset
    offset: float = 0.0


@dataclass
class SignalConfig:
    name: str
    kind: str
    signal: Any  # a cosim.signals dataclass
    to: tuple[Variable, ...]


@dataclass
class Event:
    time: float
    set: dict[str, tuple[Variable, Any]]  # key "fmu.var" -> (variable, value)


@dataclass
class OutputConfig:
    directory: Path | None
    variables: tuple[str, ...]  # "fmu.var" or "signal.name"
    plot: bool = True
    csv: bool = True
    interval: float | None = None  # s, a whole multiple of the step; None = every step


@dataclass
class CheckConfig:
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


@dataclass
class Scenario:
    path: Path
    experiment: Experiment
    fmus: dict[str, FMUConfig]  # declaration order
    connections: list[Connection]
    signals: dict[str, SignalConfig]
    events: list[Event]
    output: OutputConfig
    checks: list[CheckConfig]
    raw: dict

    def variable(self, key: str) -> Variable:
        fmu, _, name = key.partition(".")
        return self.fmus[fmu].variables[name]


# --- overrides -----------------------------------------------------------------------

#: Tables whose keys are variable names (which may contain dots themselves).
_NAME_TABLES = ("parameters", "start", "set")


def parse_override(text: str) -> tuple[str, Any]:
    """``KEY=VALUE`` with VALUE a TOML value (a bare word falls back to a string)."""
    key, sep, value = text.partition("=")
    key = key.strip()
    if not sep or not key:
        raise ScenarioError(f"--set {text!r}: expected KEY=VALUE")
    try:
        return key, tomllib.loads(f"v = {value.strip()}")["v"]
    except tomllib.TOMLDecodeError:
        return key, value.strip()


def apply_override(raw: dict, key: str, value: Any, label: str = "override") -> None:
    """Set the dotted ``key`` of the raw TOML dict to ``value`` (in place).

    Array-of-tables entries take an integer index (``event.0.time``); an index equal
    to the length appends a new table. After ``parameters.``, ``start.`` or ``set.``
    the rest of the key is one name (``event.0.set.plant.F_ext``).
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
                raise ScenarioError(f"{label} {key!r}: {'.'.join(parts[:i])} is an array, expected an index, got {part!r}") from None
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


# --- validation helpers --------------------------------------------------------------


class _Ctx:
    """Builds one-line messages: '<file>: <where> <key>: <problem>'."""

    def __init__(self, filename: str):
        self.filename = filename

    def error(self, where: str, key: str | None, problem: str) -> ScenarioError:
        loc = " ".join(s for s in (where, key) if s)
        return ScenarioError(f"{self.filename}: {loc}: {problem}" if loc else f"{self.filename}: {problem}")


def _suggest(name: str, choices) -> str:
    m = difflib.get_close_matches(name, list(choices), n=1)
    return f" (did you mean {m[0]}?)" if m else ""


def _type_name(v) -> str:
    return {bool: "boolean", int: "integer", float: "float", str: "string", list: "array", dict: "table"}.get(type(v), type(v).__name__)


def _check_keys(ctx, where, table, allowed, required=()):
    if not isinstance(table, dict):
        raise ctx.error(where, None, f"expected a table, got {_type_name(table)}")
    for k in table:
        if k not in allowed:
            raise ctx.error(where, k, f"unknown key{_suggest(k, allowed)}")
    for k in required:
        if k not in table:
            raise ctx.error(where, k, "missing (required)")


def _number(ctx, where, key, v, *, positive=False, nonneg=False):
    if isinstance(v, bool) or not isinstance(v, (int, float)):
        raise ctx.error(where, key, f"expected a number, got {_type_name(v)} {v!r}")
    v = float(v)
    if not math.isfinite(v):
        raise ctx.error(where, key, f"must be finite, got {v!r}")
    if positive and not v > 0.0:
        raise ctx.error(where, key, f"must be > 0, got {v!r}")
    if nonneg and v < 0.0:
        raise ctx.error(where, key, f"must be >= 0, got {v!r}")
    return v


def _string(ctx, where, key, v):
    if not isinstance(v, str):
        raise ctx.error(where, key, f"expected a string, got {_type_name(v)} {v!r}")
    return v


def _bool(ctx, where, key, v):
    if not isinstance(v, bool):
        raise ctx.error(where, key, f"expected true or false, got {_type_name(v)} {v!r}")
    return v


def _value_for(ctx, where, key, var: Variable, v):
    """Check a TOML value against an FMI variable type; returns the value to set."""
    t = var.type
    if t == "Real":
        if isinstance(v, bool) or not isinstance(v, (int, float)):
            raise ctx.error(where, key, f"type mismatch: {var.key} is Real, got {_type_name(v)} {v!r}")
        return float(v)
    if t in ("Integer", "Enumeration"):
        if isinstance(v, bool) or not isinstance(v, int):
            raise ctx.error(where, key, f"type mismatch: {var.key} is {t}, got {_type_name(v)} {v!r}")
        if not -(2**31) <= v < 2**31:
            raise ctx.error(where, key, f"{v} is out of the 32-bit Integer range")
        return int(v)
    if t == "Boolean":
        if not isinstance(v, bool):
            raise ctx.error(where, key, f"type mismatch: {var.key} is Boolean, got {_type_name(v)} {v!r}")
        return v
    if t == "String":
        if not isinstance(v, str):
            raise ctx.error(where, key, f"type mismatch: {var.key} is String, got {_type_name(v)} {v!r}")
        return v
    raise ctx.error(where, key, f"{var.key} has unsupported type {t}")


# --- FMU resolution ------------------------------------------------------------------


def resolve_source(source: str, base_dir: Path) -> Path:
    """A path (relative to ``base_dir``) to an existing .fmu, or a built-in FMU name.

    Raises ValueError with a one-line reason.
    """
    p = Path(source)
    if not p.is_absolute():
        p = base_dir / p
    if source.endswith(".fmu") or p.exists():
        if not p.is_file():
            raise ValueError(f"no such file: {source}")
        return p
    if "/" in source or "\\" in source:
        raise ValueError(f"no such file: {source}")
    try:
        from fmu_build.builtin import fmu_path  # lazy: cosim reaches our FMUs only here
    except ImportError as e:
        raise ValueError(f"{source!r} is not a file and built-in FMUs are unavailable ({e})") from None
    try:
        return Path(fmu_path(source))
    except ValueError as e:
        msg = str(e).splitlines()[0] if str(e) else f"unknown built-in FMU {source!r}"
        raise ValueError(msg) from None


def _read_md(path: Path, validate: bool):
    from fmpy import read_model_description

    try:
        return read_model_description(str(path), validate=validate)
    except Exception as e:  # fmpy raises ValidationError, BadZipFile, KeyError, ...
        first = str(e).strip().splitlines()
        first = [ln.strip(" -") for ln in first if ln.strip()]
        msg = "; ".join(first[:2]) if first else type(e).__name__
        raise ValueError(f"cannot read {path.name}: {msg}") from None


def _variables(fmu: str, md) -> dict[str, Variable]:
    out = {}
    for v in md.modelVariables:
        unit = v.unit or (v.declaredType.unit if v.declaredType is not None and hasattr(v.declaredType, "unit") else None)
        out[v.name] = Variable(fmu, v.name, int(v.valueReference), v.type, v.causality or "local", v.variability or "continuous", unit)
    return out


# --- the loader ----------------------------------------------------------------------

_TOP = ("experiment", "fmu", "connection", "signal", "event", "output", "check")
_EXPERIMENT = ("start_time", "stop_time", "step_size", "algorithm", "order")
_FMU = ("source", "parameters", "start", "step_multiple", "validate")
_OUTPUT = ("directory", "variables", "plot", "csv", "interval")
_CHECK = {
    "envelope": ("kind", "name", "variable", "signal", "tolerance", "lower", "upper"),
    "bounds": ("kind", "name", "variable", "min", "max", "t_start", "tolerance"),
}


def read_toml(path: Path, what: str = "scenario file", error: type = None) -> dict:
    """The TOML table of ``path``; a missing, unreadable or malformed file raises
    ``error`` (default ScenarioError) with one line naming it."""
    error = error or ScenarioError
    try:
        text = path.read_text(encoding="utf-8")
    except FileNotFoundError:
        raise error(f"{path}: no such {what}") from None
    except OSError as e:
        raise error(f"{path}: cannot read ({e.strerror})") from None
    try:
        return tomllib.loads(text)
    except tomllib.TOMLDecodeError as e:
        raise error(f"{path.name}: invalid TOML: {e}") from None


def load(path, overrides: dict | None = None) -> Scenario:
    """Read, override and validate a scenario file; raises ScenarioError."""
    path = Path(path)
    raw = read_toml(path)
    for key, value in (overrides or {}).items():
        apply_override(raw, str(key), value, label=f"{path.name}: override")
    return from_dict(raw, path)


def from_dict(raw: dict, path: Path) -> Scenario:
    """Validate a raw scenario dict; relative paths resolve against ``path``'s folder."""
    path = Path(path)
    base = path.resolve().parent
    ctx = _Ctx(path.name)
    _check_keys(ctx, "", raw, _TOP, required=("experiment", "fmu"))

    # [experiment]
    ex = raw["experiment"]
    w = "[experiment]"
    _check_keys(ctx, w, ex, _EXPERIMENT, required=("stop_time", "step_size"))
    start = _number(ctx, w, "start_time", ex.get("start_time", 0.0))
    stop = _number(ctx, w, "stop_time", ex["stop_time"])
    h = _number(ctx, w, "step_size", ex["step_size"], positive=True)
    if not stop > start:
        raise ctx.error(w, "stop_time", f"must be > start_time ({start!r}), got {stop!r}")
    n = (stop - start) / h
    if abs(n - round(n)) > 1e-6 * max(1.0, n) or round(n) < 1:
        raise ctx.error(w, "step_size", f"(stop_time - start_time) / step_size = {n:.6g} must be a whole number >= 1")
    algorithm = _string(ctx, w, "algorithm", ex.get("algorithm", "gauss-seidel"))
    if algorithm not in ("gauss-seidel", "jacobi"):
        raise ctx.error(w, "algorithm", f"must be 'gauss-seidel' or 'jacobi', got {algorithm!r}")
    order = ex.get("order")

    # [fmu.*]
    fmus_raw = raw["fmu"]
    if not isinstance(fmus_raw, dict) or not fmus_raw:
        raise ctx.error("[fmu]", None, "expected at least one [fmu.<name>] table")
    fmus: dict[str, FMUConfig] = {}
    md_cache: dict[Path, Any] = {}
    for name, spec in fmus_raw.items():
        w = f"[fmu.{name}]"
        if not name.isidentifier() or name == "signal":
            raise ctx.error(w, None, "an FMU name must be an identifier (letters, digits, _) other than 'signal'")
        _check_keys(ctx, w, spec, _FMU, required=("source",))
        source = _string(ctx, w, "source", spec["source"])
        validate = _bool(ctx, w, "validate", spec.get("validate", True))
        try:
            fpath = resolve_source(source, base)
        except ValueError as e:
            raise ctx.error(w, f"source = {source!r}", str(e)) from None
        fpath = fpath.resolve()
        if fpath not in md_cache:
            try:
                md_cache[fpath] = _read_md(fpath, validate)
            except ValueError as e:
                raise ctx.error(w, "source", str(e)) from None
        md = md_cache[fpath]
        if md.fmiVersion != "2.0":
            raise ctx.error(w, "source", f"{fpath.name} is FMI {md.fmiVersion}; only FMI 2.0 is supported")
        if md.coSimulation is None:
            raise ctx.error(w, "source", f"{fpath.name} is not a co-simulation FMU")
        variables = _variables(name, md)
        step_multiple = spec.get("step_multiple", 1)
        if isinstance(step_multiple, bool) or not isinstance(step_multiple, int) or step_multiple < 1:
            raise ctx.error(w, "step_multiple", f"expected an integer >= 1, got {step_multiple!r}")
        cfg = FMUConfig(name, source, fpath, md, variables, step_multiple=step_multiple)
        for table, allowed in (("parameters", ("parameter",)), ("start", ("input",))):
            values = spec.get(table, {})
            if not isinstance(values, dict):
                raise ctx.error(w, table, f"expected a table, got {_type_name(values)}")
            for vname, value in values.items():
                key = f"{table}.{vname}"
                var = variables.get(vname)
                if var is None:
                    raise ctx.error(w, key, f"no such variable in {fpath.name}{_suggest(vname, variables)}")
                if var.causality not in allowed:
                    hint = "use start = {...} for inputs" if var.causality == "input" else "it cannot be set"
                    if table == "start":
                        hint = "use parameters = {...} for parameters" if var.causality == "parameter" else "it cannot be set"
                    raise ctx.error(w, key, f"{var.key} has causality {var.causality}; {hint}")
                if var.variability == "constant":
                    raise ctx.error(w, key, f"{var.key} is a constant")
                getattr(cfg, table)[vname] = _value_for(ctx, w, key, var, value)
        fmus[name] = cfg

    if order is not None:
        w = "[experiment]"
        if not isinstance(order, list) or not all(isinstance(o, str) for o in order):
            raise ctx.error(w, "order", "expected an array of FMU names")
        if sorted(order) != sorted(fmus):
            raise ctx.error(w, "order", f"must list every FMU exactly once: {', '.join(fmus)}")
        order = tuple(order)
    experiment = Experiment(start, stop, h, algorithm, order)

    def lookup(where, key, ref):
        if not isinstance(ref, str):
            raise ctx.error(where, key, f"expected a string 'fmu.variable', got {_type_name(ref)} {ref!r}")
        fmu, dot, vname = ref.partition(".")
        if not dot or not vname:
            raise ctx.error(where, f"{key} = {ref!r}", "expected 'fmu.variable'")
        if fmu not in fmus:
            raise ctx.error(where, f"{key} = {ref!r}", f"no FMU named {fmu!r}{_suggest(fmu, fmus)}")
        vs = fmus[fmu].variables
        if vname not in vs:
            raise ctx.error(where, f"{key} = {ref!r}", f"no such variable in {fmus[fmu].path.name}{_suggest(vname, vs)}")
        return vs[vname]

    driven: dict[str, str] = {}  # input key -> what drives it

    # [[connection]]
    connections = []
    conns_raw = raw.get("connection", [])
    if not isinstance(conns_raw, list):
        raise ctx.error("[[connection]]", None, "expected an array of tables ([[connection]])")
    for i, c in enumerate(conns_raw):
        w = f"[[connection]] #{i + 1}"
        _check_keys(ctx, w, c, ("from", "to"), required=("from", "to"))
        src = lookup(w, "from", c["from"])
        dst = lookup(w, "to", c["to"])
        if src.causality != "output":
            raise ctx.error(w, f"from = {c['from']!r}", f"{src.key} is {_article(src.causality)}, not an output")
        if dst.causality != "input":
            raise ctx.error(w, f"to = {c['to']!r}", f"{dst.key} is {_article(dst.causality)}, not an input")
        if src.type != dst.type and {src.type, dst.type} != {"Integer", "Enumeration"}:
            raise ctx.error(w, None, f"type mismatch: {src.key} is {src.type}, {dst.key} is {dst.type}")
        if dst.key in driven:
            raise ctx.error(w, f"to = {c['to']!r}", f"{dst.key} is already driven by {driven[dst.key]}")
        driven[dst.key] = f"the connection from {src.key}"
        connections.append(Connection(src, dst))

    # [signal.*]
    sigs: dict[str, SignalConfig] = {}
    sigs_raw = raw.get("signal", {})
    if not isinstance(sigs_raw, dict):
        raise ctx.error("[signal]", None, "expected [signal.<name>] tables")
    for name, spec in sigs_raw.items():
        w = f"[signal.{name}]"
        if not isinstance(spec, dict):
            raise ctx.error(w, None, f"expected a table, got {_type_name(spec)}")
        if "kind" not in spec:
            raise ctx.error(w, "kind", f"missing (one of {', '.join(_signals.KINDS)})")
        kind = _string(ctx, w, "kind", spec["kind"])
        to = spec.get("to", [])
        if isinstance(to, str):
            to = [to]
        if not isinstance(to, list):
            raise ctx.error(w, "to", f"expected an array of 'fmu.variable', got {_type_name(to)}")
        targets = []
        for j, ref in enumerate(to):
            var = lookup(w, f"to[{j}]", ref)
            if var.causality != "input":
                raise ctx.error(w, f"to[{j}] = {ref!r}", f"{var.key} is {_article(var.causality)}, not an input")
            if var.type != "Real":
                raise ctx.error(w, f"to[{j}] = {ref!r}", f"type mismatch: {var.key} is {var.type}; signals are Real")
            if var.key in driven:
                raise ctx.error(w, f"to[{j}] = {ref!r}", f"{var.key} is already driven by {driven[var.key]}")
            driven[var.key] = f"signal {name!r}"
            targets.append(var)
        params = {k: v for k, v in spec.items() if k not in ("kind", "to")}
        try:
            sig = _signals.make_signal(kind, params, base)
        except _signals.SignalError as e:
            raise ctx.error(w, e.key, str(e)) from None
        sigs[name] = SignalConfig(name, kind, sig, tuple(targets))

    # [[event]]
    events = []
    evs_raw = raw.get("event", [])
    if not isinstance(evs_raw, list):
        raise ctx.error("[[event]]", None, "expected an array of tables ([[event]])")
    for i, e in enumerate(evs_raw):
        w = f"[[event]] #{i + 1}"
        _check_keys(ctx, w, e, ("time", "set"), required=("time", "set"))
        t = _number(ctx, w, "time", e["time"])
        if not start <= t <= stop:
            raise ctx.error(w, "time", f"{t!r} is outside [start_time, stop_time] = [{start!r}, {stop!r}]")
        if not isinstance(e["set"], dict) or not e["set"]:
            raise ctx.error(w, "set", "expected a non-empty table {\"fmu.variable\" = value}")
        sets = {}
        for ref, value in e["set"].items():
            key = f"set.{ref}"
            var = lookup(w, "set", ref)
            if var.causality == "input":
                if var.key in driven:
                    raise ctx.error(w, key, f"{var.key} is driven by {driven[var.key]}; an event cannot set it")
            elif var.causality == "parameter":
                if var.variability != "tunable":
                    raise ctx.error(w, key, f"{var.key} is a {var.variability} parameter; only tunable parameters change during a run")
            else:
                raise ctx.error(w, key, f"{var.key} is {_article(var.causality)}; events set inputs and tunable parameters")
            sets[var.key] = (var, _value_for(ctx, w, key, var, value))
        events.append(Event(t, sets))
    events.sort(key=lambda ev: ev.time)  # stable: same-time events keep file order

    # [output]
    out = raw.get("output", {})
    w = "[output]"
    _check_keys(ctx, w, out, _OUTPUT)
    directory = out.get("directory")
    if directory is not None:
        directory = Path(_string(ctx, w, "directory", directory))
        if not directory.is_absolute():
            directory = Path(os.path.normpath(base / directory))
    plot = _bool(ctx, w, "plot", out.get("plot", True))
    write_csv = _bool(ctx, w, "csv", out.get("csv", True))
    interval = out.get("interval")
    if interval is not None:
        interval = _number(ctx, w, "interval", interval, positive=True)
        k = interval / h
        if abs(k - round(k)) > 1e-6 * max(1.0, k) or round(k) < 1:
            raise ctx.error(w, "interval", f"must be a whole multiple of step_size ({h!r}), got {interval!r}")
    if "variables" in out:
        vs = out["variables"]
        if not isinstance(vs, list):
            raise ctx.error(w, "variables", f"expected an array of 'fmu.variable', got {_type_name(vs)}")
        names = []
        for j, ref in enumerate(vs):
            if isinstance(ref, str) and ref.startswith("signal."):
                if ref[7:] not in sigs:
                    raise ctx.error(w, f"variables[{j}] = {ref!r}", f"no signal named {ref[7:]!r}{_suggest(ref[7:], sigs)}")
            else:
                var = lookup(w, f"variables[{j}]", ref)
                if var.type == "String":
                    raise ctx.error(w, f"variables[{j}] = {ref!r}", f"{var.key} is a String; only numbers are recorded")
            if ref in names:
                raise ctx.error(w, f"variables[{j}] = {ref!r}", "listed twice")
            names.append(ref)
    else:
        names = [v.key for f in fmus.values() for v in f.variables.values()
                 if v.causality == "output" and v.type != "String"]
        names += [f"signal.{s}" for s in sigs]

    # [[check]]
    checks = []
    chk_raw = raw.get("check", [])
    if not isinstance(chk_raw, list):
        raise ctx.error("[[check]]", None, "expected an array of tables ([[check]])")
    for i, c in enumerate(chk_raw):
        w = f"[[check]] #{i + 1}"
        if not isinstance(c, dict):
            raise ctx.error(w, None, f"expected a table, got {_type_name(c)}")
        kind = c.get("kind")
        if kind not in _CHECK:
            raise ctx.error(w, "kind", f"unknown check kind {kind!r} (one of {', '.join(_CHECK)})")
        _check_keys(ctx, w, c, _CHECK[kind], required=("variable",) + (("signal",) if kind == "envelope" else ()))
        var = lookup(w, "variable", c["variable"])
        if var.type == "String":
            raise ctx.error(w, "variable", f"{var.key} is a String")
        name = _string(ctx, w, "name", c.get("name", f"{kind}:{var.key}"))
        tol = _number(ctx, w, "tolerance", c.get("tolerance", 0.0), nonneg=True)
        chk = CheckConfig(kind, name, var.key, tolerance=tol)
        if kind == "envelope":
            s = _string(ctx, w, "signal", c["signal"])
            if s not in sigs:
                raise ctx.error(w, f"signal = {s!r}", f"no signal named {s!r}{_suggest(s, sigs)}")
            chk.signal = s
            chk.lower = _lti(ctx, w, "lower", c.get("lower", DEFAULT_T_L))
            chk.upper = _lti(ctx, w, "upper", c.get("upper", DEFAULT_T_U))
        else:
            if "min" not in c and "max" not in c:
                raise ctx.error(w, "min", "a bounds check needs min, max or both")
            chk.min = _number(ctx, w, "min", c["min"]) if "min" in c else None
            chk.max = _number(ctx, w, "max", c["max"]) if "max" in c else None
            chk.t_start = _number(ctx, w, "t_start", c.get("t_start", start))
        if var.key not in names:
            names.append(var.key)  # a checked variable is always recorded
        checks.append(chk)

    output = OutputConfig(directory, tuple(names), plot, write_csv, interval)
    return Scenario(path, experiment, fmus, connections, sigs, events, output, checks, raw)


def _article(causality: str) -> str:
    return f"an {causality}" if causality[:1] in "aeiou" else f"a {causality}"


def _lti(ctx, where, key, spec) -> LTI:
    """A bound given as {num, den} (polynomials in s) or {gain, zeros, poles, n_int} (corners, rad/s)."""
    if not isinstance(spec, dict):
        raise ctx.error(where, key, "expected a table {num = [...], den = [...]} or {gain, zeros, poles}")
    if "num" in spec or "den" in spec:
        _check_keys(ctx, f"{where} {key}", spec, ("num", "den"), required=("num", "den"))
        polys = []
        for k in ("num", "den"):
            p = spec[k]
            if not isinstance(p, list) or not p:
                raise ctx.error(where, f"{key}.{k}", "expected a non-empty array of numbers")
            polys.append([_number(ctx, where, f"{key}.{k}", v) for v in p])
        num, den = polys
        while len(num) > 1 and num[0] == 0.0:
            num = num[1:]
        if all(v == 0.0 for v in den):
            raise ctx.error(where, f"{key}.den", "is zero")
        if len(num) > len(den):
            raise ctx.error(where, key, "transfer function must be proper")
        return LTI.from_tf(num, den)
    _check_keys(ctx, f"{where} {key}", spec, ("gain", "zeros", "poles", "n_int"))
    gain = _number(ctx, where, f"{key}.gain", spec.get("gain", 1.0))
    corners = {}
    for k in ("zeros", "poles"):
        v = spec.get(k, [])
        if not isinstance(v, (list, tuple)):
            raise ctx.error(where, f"{key}.{k}", "expected an array of corner frequencies [rad/s]")
        corners[k] = [_number(ctx, where, f"{key}.{k}", c, positive=True) for c in v]
    n_int = spec.get("n_int", 0)
    if isinstance(n_int, bool) or not isinstance(n_int, int) or n_int < 0:
        raise ctx.error(where, f"{key}.n_int", f"expected an integer >= 0, got {n_int!r}")
    if len(corners["zeros"]) > len(corners["poles"]) + n_int:
        raise ctx.error(where, key, "transfer function must be proper")
    return LTI.from_corners(gain, corners["zeros"], corners["poles"], n_int)
