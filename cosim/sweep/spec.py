"""Sweep files: parse, validate and expand into a deterministic list of runs.

A sweep file is TOML. It names a base scenario and the dimensions to vary; every run
is the base scenario with a set of *overrides* (dotted keys of the base scenario's raw
TOML, exactly as ``cosim.run.run_file(..., overrides=...)`` and ``--set KEY=VALUE``
take them: ``fmu.plant.parameters.m_L``, ``signal.ref.amplitude``,
``signal.leak.end_value``, ``event.0.set.plant.F_ext``)::

    base = "fig11_base_ftc.toml"      # scenario path, relative to this file
    name = "fig11_ftc"                # optional, default: the file's stem; a folder
                                      # name (results/<name>), no path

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

Two more optional tables shape the results, documented in ``cosim.sweep.report``:
``[columns]`` (named table columns picked from each run's summary) and ``[figure]``
(the Fig 11 panels and the scatter plots); ``figure_name`` (top level, default
``"responses.png"``) names the file of the overlaid responses.

``trace_interval`` (top level, seconds > 0, default 0.01, or ``"every step"``) is the
interval of the traces the sweep keeps of every run in its trace dataset
(``cosim.sweep.dataset``): every k-th recorded row, k the interval over the run's
recording step, rounded. Each run's checks see every step all the same (they are the
master's); ``--keep-runs`` keeps each run's full-resolution outputs besides.

The file's structure is declared as pydantic models (``_Sweep``, ``_Dimension``,
``_Sample``) validated through ``model.validation``: errors are one line naming the
file, the table and the key, e.g. ``sweep.toml: [dimension.k] range: lo 2.0 > hi 1.0``.
"""
from __future__ import annotations

import hashlib
import json
import math
from collections.abc import Sequence
from dataclasses import dataclass, field
from pathlib import Path
from typing import Annotated, Any, Literal

import numpy as np
from pydantic import Field, field_validator, model_validator

from model.sampling import METHODS, unit_design
from model.validation import Count, Finite, Table, fail, read_toml, shaped, validate

__all__ = ["SweepError", "Dimension", "Run", "Runs", "SweepSpec", "load_sweep", "parse_sweep",
           "canonical_json", "run_id"]

SAMPLE_METHODS = METHODS  # model.sampling
PAIRINGS = ("spread", "cross")


#: default ``trace_interval`` [s]: the figures' own resolution of the article's 20 s runs
DEFAULT_TRACE_INTERVAL = 0.01


class SweepError(ValueError):
    """A bad sweep file; the message is one line naming the offending key."""


@dataclass(frozen=True)
class Dimension:
    """One varied quantity.

    Parameters
    ----------
    name : str
        The dimension's name (its column in ``runs.csv``).
    targets : tuple of str
        Dotted override keys of the scenario that all receive the value.
    values : tuple or None
        The grid values (grid dimensions), in the targets' units; None: sampled.
    bounds : (float, float) or None
        (lo, hi) of a range, in the targets' units.
    spacing : str
        "linear" or "log" (log-uniform) sampling of ``bounds``.
    label, unit : str
        For tables and figures.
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
        """Whether the dimension is sampled (no grid values)."""
        return self.values is None

    def scale(self, unit_values: np.ndarray) -> np.ndarray:
        """Map points in [0, 1) to the range (linear or log-uniform).

        Parameters
        ----------
        unit_values : numpy.ndarray
            Points in [0, 1).

        Returns
        -------
        numpy.ndarray
            The points in the dimension's range (its unit), same shape.
        """
        lo, hi = self.bounds
        if self.spacing == "log":
            return np.exp(np.log(lo) + unit_values * (np.log(hi) - np.log(lo)))
        return lo + unit_values * (hi - lo)


@dataclass(frozen=True)
class Run:
    """One run of a sweep.

    Parameters
    ----------
    index : int
        Position in the expanded sweep, from 0.
    run_id : str
        ``f"{index:05d}-{digest}"``, digest from its overrides (resuming matches runs by it).
    values : dict
        Dimension name -> value.
    overrides : dict
        Dotted scenario key -> value, including the sweep's ``[set]`` table.
    """

    index: int
    run_id: str
    values: dict  # dimension name -> value
    overrides: dict  # dotted key -> value (includes the sweep's [set] table)


class Runs(Sequence):
    """The runs of a sweep in index order, each made when it is asked for
    (``SweepSpec.run_sequence``): a sweep holds its design, 8 bytes a sampled value,
    rather than a Run a run (some 0.6 kB each with its values and overrides). A slice is
    a ``Runs`` as well.

    Parameters
    ----------
    spec : SweepSpec
        The sweep.
    points : numpy.ndarray or None
        Its scaled design (``SweepSpec.run_at``).
    indices : range
        The runs' indices.
    """

    def __init__(self, spec: SweepSpec, points: np.ndarray | None, indices: range):
        self.spec, self.points, self.indices = spec, points, indices

    def __len__(self) -> int:
        return len(self.indices)

    def __getitem__(self, k):
        if isinstance(k, slice):
            return Runs(self.spec, self.points, self.indices[k])
        return self.spec.run_at(self.indices[k], self.points)


@dataclass
class SweepSpec:
    """A parsed sweep file; ``runs()`` expands it.

    Parameters
    ----------
    path : pathlib.Path
        The sweep file.
    name : str
        The sweep's name.
    base : pathlib.Path
        The base scenario file.
    dimensions : tuple of Dimension
        The varied quantities.
    constants : dict
        Dotted key -> value set in every run (the ``[set]`` table).
    method : str
        How sampled dimensions are sampled: "lhs" (Latin hypercube) or "random".
    n_samples : int
        Sample points per grid combination.
    seed : int or None
        Seed of the sampler (None only without sampled dimensions).
    pairing : str
        "spread" or "cross": how sampled points combine with the grid (module docstring).
    columns : dict
        Named table columns picked from each run's summary (``cosim.sweep.report``).
    figure : dict
        The Fig 11 panels and the scatter plots (``cosim.sweep.report``).
    description : str
        One line for reports.
    figure_name : str
        File name of the response figure.
    trace_interval : float or None
        Interval [s] of the traces kept in the sweep's trace dataset
        (``cosim.sweep.dataset``); None: every recorded step.
    """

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
    figure_name: str = "responses.png"
    trace_interval: float | None = DEFAULT_TRACE_INTERVAL

    @property
    def grid_dimensions(self) -> tuple[Dimension, ...]:
        return tuple(d for d in self.dimensions if not d.sampled)

    @property
    def sampled_dimensions(self) -> tuple[Dimension, ...]:
        return tuple(d for d in self.dimensions if d.sampled)

    def n_runs(self) -> int:
        """Number of runs.

        Returns
        -------
        int
            |G| x n with sampled dimensions, else |G|.
        """
        n_grid = math.prod(len(d.values) for d in self.grid_dimensions)
        return n_grid * (self.n_samples if self.sampled_dimensions else 1)

    def design(self, n_points: int, sampler=unit_design) -> np.ndarray:
        """The unit-cube design over the sampled dimensions.

        Parameters
        ----------
        n_points : int
            Number of points.
        sampler : callable
            Draws it: ``model.sampling.unit_design`` or a function of its signature
            and its results (``cosim.sweep.cli``'s, which has a process that imported
            scipy already draw a Latin hypercube).

        Returns
        -------
        numpy.ndarray
            Shape (n_points, number of sampled dimensions), values in [0, 1).
        """
        return sampler(self.method, n_points, len(self.sampled_dimensions), self.seed)

    def runs(self, sampler=unit_design) -> list[Run]:
        """All runs, in index order (grid combination major, sample point minor).

        Parameters
        ----------
        sampler : callable
            What draws the sampled dimensions' design (``design``).

        Returns
        -------
        list of Run
            The runs with their ids, values and overrides.
        """
        return list(self.run_sequence(sampler))

    def run_sequence(self, sampler=unit_design) -> Runs:
        """The runs of ``runs`` as a sequence that makes each when it is asked for.

        Parameters
        ----------
        sampler : callable
            What draws the sampled dimensions' design (``design``), drawn here.

        Returns
        -------
        Runs
            The runs in index order.
        """
        sampled, points = self.sampled_dimensions, None
        if sampled:
            n_combos = math.prod(len(d.values) for d in self.grid_dimensions)
            n_points = self.n_samples if self.pairing == "cross" else self.n_samples * n_combos
            unit = self.design(n_points, sampler)
            points = np.column_stack([d.scale(unit[:, j]) for j, d in enumerate(sampled)])
        return Runs(self, points, range(self.n_runs()))

    def run_at(self, index: int, points: np.ndarray | None) -> Run:
        """Run ``index``: its grid combination (``itertools.product`` order of the grid
        dimensions, the last varying fastest) and, with sampled dimensions, its point of
        the design ``points`` (row ``index`` when spread, row ``index % n`` when crossed).

        Parameters
        ----------
        index : int
            The run's index, from 0.
        points : numpy.ndarray or None
            The scaled design (``run_sequence``), shape (points, sampled dimensions).

        Returns
        -------
        Run
            The run.
        """
        grid, sampled = self.grid_dimensions, self.sampled_dimensions
        combo, j = divmod(index, self.n_samples if sampled else 1)
        picks = []
        for d in reversed(grid):
            combo, k = divmod(combo, len(d.values))
            picks.append(d.values[k])
        values = {d.name: v for d, v in zip(grid, reversed(picks))}
        if sampled:
            row = points[j] if self.pairing == "cross" else points[index]
            values.update({d.name: float(x) for d, x in zip(sampled, row)})
        return self._make_run(index, values)

    def _make_run(self, index: int, values: dict) -> Run:
        overrides = dict(self.constants)
        for d in self.dimensions:
            for key in d.targets:
                overrides[key] = values[d.name]
        return Run(index, run_id(index, overrides), values, overrides)


def canonical_json(obj) -> str:
    """JSON with sorted keys and repr-exact floats: the basis of ids and resume checks.

    Parameters
    ----------
    obj : Any
        JSON-serializable data (finite numbers only).

    Returns
    -------
    str
        The canonical text.
    """
    return json.dumps(obj, sort_keys=True, separators=(",", ":"), allow_nan=False)


def run_id(index: int, overrides: dict) -> str:
    """The id of a run: ``f"{index:05d}-{digest}"``.

    Parameters
    ----------
    index : int
        The run's index.
    overrides : dict
        Its overrides (the digest is the first 8 hex digits of their canonical JSON's SHA-256).

    Returns
    -------
    str
        The run id.
    """
    digest = hashlib.sha256(canonical_json(overrides).encode()).hexdigest()[:8]
    return f"{index:05d}-{digest}"


class _Dim(Table):
    """Keys of every dimension; the three shapes below add theirs."""

    target: str | None = None
    targets: list[str] | None = None
    label: str | None = None
    unit: str = ""

    @model_validator(mode="after")
    def _targets(self):
        if (self.target is None) == (self.targets is None):
            fail("give exactly one of 'target' or 'targets'")
        key, targets = ("target", [self.target]) if self.targets is None else ("targets", self.targets)
        if not targets or not all(t.strip() and "." in t for t in targets):
            fail(f"expected dotted override key(s) like 'fmu.plant.parameters.m_L', got {targets!r}", key)
        if len(set(targets)) != len(targets):
            fail("duplicate key", key)
        return self

    def dimension(self, name: str, values=None, bounds=None, spacing="linear") -> Dimension:
        targets = tuple([self.target] if self.targets is None else self.targets)
        return Dimension(name, targets, values, bounds, spacing, self.label if self.label is not None else name,
                         self.unit)


class _Values(_Dim):
    what = "a dimension with values (a grid; sample over a range)"
    values: Annotated[list[Any], Field(min_length=1)]
    sample: Literal[False] = False

    @field_validator("values")
    @classmethod
    def _plain(cls, values):
        for v in values:
            if not isinstance(v, (int, float, str, bool)) or (isinstance(v, float) and not math.isfinite(v)):
                fail(f"{v!r} is not a finite number, a string or a boolean")
        return values

    def build(self, name: str) -> Dimension:
        return self.dimension(name, tuple(self.values))


class _Range(_Dim):
    range: Annotated[list[Finite], Field(min_length=2, max_length=2)]
    spacing: Literal["linear", "log"] = "linear"

    @model_validator(mode="after")
    def _ordered(self):
        lo, hi = self.range
        if not lo <= hi:
            fail(f"lo {lo!r} > hi {hi!r}", "range")
        if self.spacing == "log" and lo <= 0.0:
            fail(f"log spacing needs lo > 0, got {lo!r}", "range")
        return self


class _Levels(_Range):
    what = "a range, unless sample = true"
    levels: Count
    sample: Literal[False] = False

    def build(self, name: str) -> Dimension:
        lo, hi = (float(x) for x in self.range)
        if self.levels == 1:
            values = (0.5 * (lo + hi),) if self.spacing == "linear" else (math.sqrt(lo * hi),)
        else:
            space = np.geomspace if self.spacing == "log" else np.linspace
            values = tuple(float(x) for x in space(lo, hi, self.levels))
        return self.dimension(name, values, (lo, hi), self.spacing)


class _Sampled(_Range):
    what = "a sampled range"
    sample: Literal[True]

    def build(self, name: str) -> Dimension:
        return self.dimension(name, None, tuple(float(x) for x in self.range), self.spacing)


def _shape(table: dict):
    if "values" in table:
        return "values"
    return ("sampled" if table.get("sample") is True else "levels") if "range" in table else None


_Dimension = shaped(_shape, "give 'values' or a 'range'", values=_Values, levels=_Levels, sampled=_Sampled)


class _Sample(Table):
    method: Literal[SAMPLE_METHODS] = "lhs"
    n: Count
    seed: Annotated[int, Field(ge=0)] | None = None
    pairing: Literal[PAIRINGS] = "spread"

    @model_validator(mode="after")
    def _seeded(self):
        if self.seed is None:
            fail("missing; an integer >= 0 is required (sweeps are reproducible)", "seed")
        return self


class _Sweep(Table):
    base: str
    name: str | None = None
    description: str = ""
    set: dict[str, Any] = {}
    dimension: Annotated[dict[str, _Dimension], Field(min_length=1)]
    sample: _Sample | None = None
    columns: dict[str, str] = {}
    figure: dict[str, Any] = {}
    figure_name: str = "responses.png"
    trace_interval: float | str = DEFAULT_TRACE_INTERVAL

    @field_validator("name")
    @classmethod
    def _folder_name(cls, v):
        # the default results folder is results/<name>: one folder there, never elsewhere
        if v and ("/" in v or "\\" in v or "\0" in v or v in (".", "..")):
            fail(f"expected a folder name (no path: the results go to results/<name>), got {v!r}")
        return v

    @field_validator("trace_interval")
    @classmethod
    def _interval(cls, v):
        if v == "every step" or (not isinstance(v, str) and math.isfinite(v) and v > 0):
            return v
        fail(f"expected seconds > 0 or \"every step\", got {v!r}")

    @field_validator("figure_name")
    @classmethod
    def _file_name(cls, v):
        if not v or "/" in v or "\\" in v or not v.endswith(".png"):
            fail(f"expected a file name ending in .png (no folder), got {v!r}")
        return v


def parse_sweep(data: dict, path: Path) -> SweepSpec:
    """Validate the raw TOML of a sweep file.

    Parameters
    ----------
    data : dict
        The sweep file's TOML.
    path : pathlib.Path
        The sweep file (names it in messages; ``base`` resolves against its folder).

    Returns
    -------
    SweepSpec
        The parsed sweep. Raises SweepError with one line naming file, table and key.
    """
    path = Path(path)
    f = path.name
    doc = validate(_Sweep, data, f, SweepError, collections=("dimension",))
    base_path = (path.parent / doc.base).resolve()
    if not doc.base or not base_path.is_file():
        raise SweepError(f"{f}: base: scenario file {doc.base!r} not found")
    if doc.name == "":
        raise SweepError(f"{f}: name: must not be empty")
    constants = _flatten(doc.set)
    dimensions = tuple(t.build(n) for n, t in doc.dimension.items())
    seen: dict[str, str] = {}
    for d in dimensions:
        for t in d.targets:
            if t in constants:
                raise SweepError(f"{f}: [dimension.{d.name}]: target {t!r} is also fixed in [set]")
            if t in seen:
                raise SweepError(f"{f}: [dimension.{d.name}]: target {t!r} is also varied by dimension.{seen[t]}")
            seen[t] = d.name
    sample = doc.sample
    if any(d.sampled for d in dimensions) and sample is None:
        raise SweepError(f"{f}: sample: missing; dimensions with sample = true need a [sample] table (method, n, seed)")
    if sample is not None and not any(d.sampled for d in dimensions):
        raise SweepError(f"{f}: [sample]: no dimension has sample = true")
    return SweepSpec(
        path=path,
        name=doc.name or path.stem,
        base=base_path,
        dimensions=dimensions,
        constants=constants,
        method=sample.method if sample else "lhs",
        n_samples=sample.n if sample else 1,
        seed=sample.seed if sample else None,
        pairing=sample.pairing if sample else "spread",
        columns=dict(doc.columns),
        figure=dict(doc.figure),
        description=doc.description,
        figure_name=doc.figure_name,
        trace_interval=None if doc.trace_interval == "every step" else float(doc.trace_interval),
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
    """Read and validate a sweep file.

    Parameters
    ----------
    path : str or pathlib.Path
        The sweep TOML.

    Returns
    -------
    SweepSpec
        The parsed sweep. Raises SweepError (one line) on bad input.
    """
    path = Path(path)
    return parse_sweep(read_toml(path, "sweep file", SweepError), path)
