"""Sweep files: parse, validate and expand into a deterministic list of runs.

A sweep file is TOML. It names a base scenario and the dimensions to vary; every run
is the base scenario with a set of *overrides* (dotted keys of the base scenario's raw
TOML, exactly as ``cosim.run.run_file(..., overrides=...)`` and ``--set KEY=VALUE``
take them: ``fmu.plant.parameters.m_L``, ``signal.ref.amplitude``,
``signal.leak.end_value``, ``event.0.set.plant.F_ext``)::

    base = "fig11_base_ftc.toml"      # scenario path, relative to this file
    name = "fig11_ftc"                # optional, default: the file's stem

    [set]                             # optional: overrides applied to every run
    "check.0.tolerance" = 1e-3

    [dimension.step]                  # a grid dimension from a list
    target = "signal.ref.amplitude"   # or targets = [...]: one value set on every key
    values = [0.05, 0.10, 0.15]

    [dimension.k]                     # a grid dimension from a range with levels
    target = "fmu.plant.parameters.k"
    range = [0.0, 130e3]
    levels = 3                        # linspace(lo, hi, levels), endpoints included;
                                      # spacing = "log" for geomspace (lo > 0)

    [dimension.tau_m]                 # a sampled dimension
    target = "fmu.plant.parameters.tau_m"
    range = [2.3, 4.0]
    sample = true                     # uniform over the range (spacing = "log": log-uniform)

    [sample]                          # required when a dimension has sample = true
    method = "lhs"                    # "lhs" (scipy.stats.qmc.LatinHypercube) or "random"
    n = 3                             # sample points per grid combination
    seed = 11                         # integer, required: sweeps are reproducible
    pairing = "spread"                # "spread" (default) or "cross", see below

How dimensions combine. Let G be the full factorial of the grid dimensions, taken in
file order with the first dimension varying slowest (``itertools.product``); |G| = 1
when there is none. Let S be the sampled dimensions (file order), each drawn in the
unit interval and scaled to its range.

* ``pairing = "cross"``: one design of ``n`` points over S; every grid combination runs
  with every design point: ``|G| x n`` runs, only ``n`` distinct sampled points.
* ``pairing = "spread"``: one design of ``|G| x n`` points over S; grid combination ``i``
  (in product order) takes points ``i*n .. i*n + n - 1``: also ``|G| x n`` runs, but every
  run has its own sampled point, so a Latin hypercube stratifies each sampled dimension
  into ``|G| x n`` bins over the whole sweep.

Without sampled dimensions there are ``|G|`` runs. Run ``index`` counts in the order
above (grid combination major, sample point minor). The run id is
``f"{index:05d}-{digest}"``, ``digest`` the first 8 hex digits of the SHA-256 of the
run's overrides as canonical JSON: deterministic from the index and the parameters,
so a changed sweep never reuses a stale result.

Values: numbers, strings and booleans are passed through; for sampled and ranged
dimensions the values are floats. ``[set]`` keys may not also be dimension targets.
``label`` and ``unit`` (strings) of a dimension name it in figures.

Two more optional tables shape the results, documented in ``cosim.sweep_report``:
``[columns]`` (named table columns picked from each run's summary) and ``[figure]``
(the Fig 11 panels and the scatter plots).
"""
from __future__ import annotations

import hashlib
import itertools
import json
import math
from dataclasses import dataclass, field
from pathlib import Path

import numpy as np

__all__ = ["SweepError", "Dimension", "Run", "SweepSpec", "load_sweep", "parse_sweep"]

SAMPLE_METHODS = ("lhs", "random")
PAIRINGS = ("spread", "cross")
_DIM_KEYS = {"target", "targets", "values", "range", "levels", "spacing", "sample", "label", "unit"}
_TOP_KEYS = {"base", "name", "set", "dimension", "sample", "columns", "figure", "description"}


class SweepError(ValueError):
    """A bad sweep file; the message is one line naming the offending key."""


@dataclass(frozen=True)
class Dimension:
    """One varied quantity.

    ``targets``: dotted override keys that all receive the value. ``values``: the grid
    values (grid dimensions) or ``None`` (sampled). ``bounds``: (lo, hi) of a range.
    ``label``/``unit``: for tables and figures.
    """

    name: str
    targets: tuple[str, ...]
    values: tuple | None = None
    bounds: tuple[float, float] | None = None
    spacing: str = "linear"
    label: str = ""
    unit: str = ""

    @property
    def sampled(self) -> bool:
        return self.values is None

    def scale(self, unit_values: np.ndarray) -> np.ndarray:
        """Map points in [0, 1) to the range (linear or log-uniform)."""
        lo, hi = self.bounds
        if self.spacing == "log":
            return np.exp(np.log(lo) + unit_values * (np.log(hi) - np.log(lo)))
        return lo + unit_values * (hi - lo)


@dataclass(frozen=True)
class Run:
    """One run of a sweep: its index, id, dimension values and the overrides they make."""

    index: int
    run_id: str
    values: dict  # dimension name -> value
    overrides: dict  # dotted key -> value (includes the sweep's [set] table)


@dataclass
class SweepSpec:
    """A parsed sweep file. ``runs()`` expands it; ``path`` is the sweep file."""

    path: Path
    name: str
    base: Path
    dimensions: tuple[Dimension, ...]
    constants: dict = field(default_factory=dict)
    method: str = "lhs"
    n_samples: int = 1
    seed: int | None = None
    pairing: str = "spread"
    columns: dict = field(default_factory=dict)
    figure: dict = field(default_factory=dict)
    description: str = ""

    @property
    def grid_dimensions(self) -> tuple[Dimension, ...]:
        return tuple(d for d in self.dimensions if not d.sampled)

    @property
    def sampled_dimensions(self) -> tuple[Dimension, ...]:
        return tuple(d for d in self.dimensions if d.sampled)

    def n_runs(self) -> int:
        n_grid = math.prod(len(d.values) for d in self.grid_dimensions)
        return n_grid * (self.n_samples if self.sampled_dimensions else 1)

    def design(self, n_points: int) -> np.ndarray:
        """The unit-cube design over the sampled dimensions, shape (n_points, len(S))."""
        d = len(self.sampled_dimensions)
        if self.method == "lhs":
            from scipy.stats import qmc

            try:  # scipy >= 1.15 spells the seed `rng`
                engine = qmc.LatinHypercube(d, rng=np.random.default_rng(self.seed))
            except TypeError:  # pragma: no cover
                engine = qmc.LatinHypercube(d, seed=np.random.default_rng(self.seed))
            return engine.random(n_points)
        return np.random.default_rng(self.seed).random((n_points, d))

    def runs(self) -> list[Run]:
        """All runs, in index order (grid combination major, sample point minor)."""
        grid = self.grid_dimensions
        sampled = self.sampled_dimensions
        combos = list(itertools.product(*(d.values for d in grid)))
        if sampled:
            n = self.n_samples
            n_points = n if self.pairing == "cross" else n * len(combos)
            unit = self.design(n_points)
            points = np.column_stack([d.scale(unit[:, j]) for j, d in enumerate(sampled)])
        runs: list[Run] = []
        for i, combo in enumerate(combos):
            base_values = {d.name: v for d, v in zip(grid, combo)}
            if not sampled:
                runs.append(self._make_run(len(runs), base_values))
                continue
            for j in range(self.n_samples):
                row = points[j] if self.pairing == "cross" else points[i * self.n_samples + j]
                values = dict(base_values)
                values.update({d.name: float(x) for d, x in zip(sampled, row)})
                runs.append(self._make_run(len(runs), values))
        return runs

    def _make_run(self, index: int, values: dict) -> Run:
        overrides = dict(self.constants)
        for d in self.dimensions:
            for key in d.targets:
                overrides[key] = values[d.name]
        return Run(index, run_id(index, overrides), values, overrides)


def canonical_json(obj) -> str:
    """JSON with sorted keys and repr-exact floats: the basis of ids and resume checks."""
    return json.dumps(obj, sort_keys=True, separators=(",", ":"), allow_nan=False)


def run_id(index: int, overrides: dict) -> str:
    digest = hashlib.sha256(canonical_json(overrides).encode()).hexdigest()[:8]
    return f"{index:05d}-{digest}"


def _number(where: str, value) -> float:
    if isinstance(value, bool) or not isinstance(value, (int, float)) or not math.isfinite(value):
        raise SweepError(f"{where} must be a finite number, got {value!r}")
    return float(value)


def _parse_dimension(name: str, table) -> Dimension:
    where = f"dimension.{name}"
    if not isinstance(table, dict):
        raise SweepError(f"{where} must be a table")
    unknown = sorted(set(table) - _DIM_KEYS)
    if unknown:
        raise SweepError(f"{where}.{unknown[0]}: unknown key (allowed: {', '.join(sorted(_DIM_KEYS))})")
    if ("target" in table) == ("targets" in table):
        raise SweepError(f"{where}: give exactly one of 'target' or 'targets'")
    targets = table.get("targets", [table.get("target")])
    if (
        not isinstance(targets, list)
        or not targets
        or not all(isinstance(t, str) and t.strip() and "." in t for t in targets)
    ):
        raise SweepError(f"{where}.target: expected dotted override key(s) like 'fmu.plant.parameters.m_L', got {targets!r}")
    if len(set(targets)) != len(targets):
        raise SweepError(f"{where}.targets: duplicate key")
    spacing = table.get("spacing", "linear")
    if spacing not in ("linear", "log"):
        raise SweepError(f"{where}.spacing must be 'linear' or 'log', got {spacing!r}")
    label = table.get("label", name)
    unit = table.get("unit", "")
    if not isinstance(label, str) or not isinstance(unit, str):
        raise SweepError(f"{where}: label and unit must be strings")
    sample = table.get("sample", False)
    if not isinstance(sample, bool):
        raise SweepError(f"{where}.sample must be true or false, got {sample!r}")

    if "values" in table:
        for key in ("range", "levels", "spacing"):
            if key in table:
                raise SweepError(f"{where}.{key}: not allowed with 'values'")
        if sample:
            raise SweepError(f"{where}.sample: a 'values' list is a grid; sample over a 'range'")
        values = table["values"]
        if not isinstance(values, list) or not values:
            raise SweepError(f"{where}.values must be a non-empty list")
        for v in values:
            if isinstance(v, float) and not math.isfinite(v):
                raise SweepError(f"{where}.values: {v!r} is not finite")
            if not isinstance(v, (int, float, str, bool)):
                raise SweepError(f"{where}.values: {v!r} is not a number, string or boolean")
        return Dimension(name, tuple(targets), tuple(values), None, "linear", label, unit)

    if "range" not in table:
        raise SweepError(f"{where}: give 'values' or a 'range'")
    rng = table["range"]
    if not isinstance(rng, list) or len(rng) != 2:
        raise SweepError(f"{where}.range must be [lo, hi], got {rng!r}")
    lo, hi = (_number(f"{where}.range", x) for x in rng)
    if not lo <= hi:
        raise SweepError(f"{where}.range: lo {lo!r} > hi {hi!r}")
    if spacing == "log" and lo <= 0.0:
        raise SweepError(f"{where}.range: log spacing needs lo > 0, got {lo!r}")
    if sample:
        if "levels" in table:
            raise SweepError(f"{where}.levels: not allowed with sample = true")
        return Dimension(name, tuple(targets), None, (lo, hi), spacing, label, unit)
    levels = table.get("levels")
    if isinstance(levels, bool) or not isinstance(levels, int) or levels < 1:
        raise SweepError(f"{where}.levels must be an integer >= 1 (or set sample = true), got {levels!r}")
    if levels == 1:
        values = (0.5 * (lo + hi),) if spacing == "linear" else (math.sqrt(lo * hi),)
    elif spacing == "log":
        values = tuple(float(x) for x in np.geomspace(lo, hi, levels))
    else:
        values = tuple(float(x) for x in np.linspace(lo, hi, levels))
    return Dimension(name, tuple(targets), values, (lo, hi), spacing, label, unit)


def parse_sweep(data: dict, path: Path) -> SweepSpec:
    """Validate the raw TOML of a sweep file at ``path`` (used to resolve ``base``)."""
    path = Path(path)
    unknown = sorted(set(data) - _TOP_KEYS)
    if unknown:
        raise SweepError(f"{unknown[0]}: unknown top-level key (allowed: {', '.join(sorted(_TOP_KEYS))})")
    base = data.get("base")
    if not isinstance(base, str) or not base:
        raise SweepError("base: expected the path of the base scenario (relative to the sweep file)")
    base_path = (path.parent / base).resolve()
    if not base_path.is_file():
        raise SweepError(f"base: scenario file {base!r} not found next to {path.name}")
    name = data.get("name", path.stem)
    if not isinstance(name, str) or not name:
        raise SweepError(f"name must be a non-empty string, got {name!r}")

    constants = data.get("set", {})
    if not isinstance(constants, dict):
        raise SweepError("set must be a table of dotted override keys")
    constants = _flatten(constants)

    dims_raw = data.get("dimension", {})
    if not isinstance(dims_raw, dict) or not dims_raw:
        raise SweepError("dimension: a sweep needs at least one [dimension.NAME] table")
    dimensions = tuple(_parse_dimension(n, t) for n, t in dims_raw.items())
    seen: dict[str, str] = {}
    for d in dimensions:
        for t in d.targets:
            if t in constants:
                raise SweepError(f"dimension.{d.name}: target {t!r} is also fixed in [set]")
            if t in seen:
                raise SweepError(f"dimension.{d.name}: target {t!r} is also varied by dimension.{seen[t]}")
            seen[t] = d.name

    sample = data.get("sample")
    has_sampled = any(d.sampled for d in dimensions)
    method, n_samples, seed, pairing = "lhs", 1, None, "spread"
    if has_sampled:
        if not isinstance(sample, dict):
            raise SweepError("sample: dimensions with sample = true need a [sample] table (method, n, seed)")
        bad = sorted(set(sample) - {"method", "n", "seed", "pairing"})
        if bad:
            raise SweepError(f"sample.{bad[0]}: unknown key (allowed: method, n, pairing, seed)")
        method = sample.get("method", "lhs")
        if method not in SAMPLE_METHODS:
            raise SweepError(f"sample.method must be one of {SAMPLE_METHODS}, got {method!r}")
        n_samples = sample.get("n")
        if isinstance(n_samples, bool) or not isinstance(n_samples, int) or n_samples < 1:
            raise SweepError(f"sample.n must be an integer >= 1, got {n_samples!r}")
        seed = sample.get("seed")
        if isinstance(seed, bool) or not isinstance(seed, int) or seed < 0:
            raise SweepError(f"sample.seed must be a non-negative integer (sweeps are reproducible), got {seed!r}")
        pairing = sample.get("pairing", "spread")
        if pairing not in PAIRINGS:
            raise SweepError(f"sample.pairing must be one of {PAIRINGS}, got {pairing!r}")
    elif sample is not None:
        raise SweepError("sample: no dimension has sample = true")

    columns = data.get("columns", {})
    if not isinstance(columns, dict) or not all(isinstance(v, str) for v in columns.values()):
        raise SweepError("columns must be a table of column name = summary path strings")
    figure = data.get("figure", {})
    if not isinstance(figure, dict):
        raise SweepError("figure must be a table")
    description = data.get("description", "")
    return SweepSpec(
        path=path,
        name=name,
        base=base_path,
        dimensions=dimensions,
        constants=constants,
        method=method,
        n_samples=n_samples,
        seed=seed,
        pairing=pairing,
        columns=dict(columns),
        figure=figure,
        description=str(description),
    )


def _flatten(table: dict, prefix: str = "") -> dict:
    """``{"a": {"b": 1}}`` and ``{"a.b": 1}`` both give ``{"a.b": 1}``."""
    out = {}
    for k, v in table.items():
        key = f"{prefix}{k}"
        if isinstance(v, dict):
            out.update(_flatten(v, key + "."))
        else:
            out[key] = v
    return out


def load_sweep(path) -> SweepSpec:
    """Read and validate a sweep file; raise SweepError (one line) on bad input."""
    from .scenario import read_toml

    path = Path(path)
    return parse_sweep(read_toml(path, "sweep file", SweepError), path)
