"""The Python API of the co-simulation master, as complete as the command lines.

``simulate`` runs a scenario (a file or a ``Scenario``) and returns a ``Run``: its
trajectories as a numpy structured array (and a pandas DataFrame), its checks and
metrics (the records of summary.json), its figures, and ``Run.save``, which writes
what ``eha-run`` writes. ``eha-run`` is this same code path (``cosim.run.prepare``,
``compute``, ``save``), so both give bit-identical results.

``sweep`` runs a sweep file through ``cosim.sweep.run_sweep`` and returns a
``SweepRun`` with the table of runs as a DataFrame. ``load`` reads a scenario from a
file or builds one from a dict, and ``Scenario.replace`` changes it; both validate
exactly as a file is validated.

Every user mistake raises ``ScenarioError`` with the one-line message the command
line prints (sweep files included); a result file that cannot be written raises
``cosim.output.OutputError``.
"""
from __future__ import annotations

import dataclasses
import math
import shutil
import tempfile
import time
from pathlib import Path

import numpy as np

from . import output as _output
from . import run as _run
from .scenario import Scenario, ScenarioError, flatten_overrides, from_dict, suggest

__all__ = ["Run", "SweepRun", "simulate", "sweep", "load"]

#: numpy dtype of a recorded column by its FMI type (as fmpy.simulate_fmu gives them).
_DTYPES = {"Real": np.float64, "Integer": np.int32, "Boolean": np.bool_}


def _positive(name: str, value) -> float | None:
    """The command line's check of ``--step-size`` and ``--output-interval``."""
    if value is None:
        return None
    try:
        v = float(value)
    except (TypeError, ValueError):
        raise ScenarioError(f"--{name}: expected a number, got {value!r}") from None
    if not (math.isfinite(v) and v > 0):
        raise ScenarioError(f"--{name}: must be a finite number > 0, got {value!r}")
    return v


def _options(set, stop_time, step_size) -> dict:
    overrides = flatten_overrides(set)
    if stop_time is not None:
        try:
            overrides["experiment.stop_time"] = float(stop_time)
        except (TypeError, ValueError):
            raise ScenarioError(f"--stop-time: expected a number, got {stop_time!r}") from None
    step = _positive("step-size", step_size)
    if step is not None:
        overrides["experiment.step_size"] = step
    return overrides


def load(source, *, set: dict | None = None, backend: str | None = None, name: str = "scenario") -> Scenario:
    """Read a scenario file, or build a scenario from a dict of its tables.

    Parameters
    ----------
    source : str, Path or dict
        A scenario TOML, an SSP archive, an SSD or an OSP system structure; or the
        tables of a scenario file as a dict (``{"experiment": {...}, "fmu": {...}, ...}``,
        relative paths resolved against the working directory).
    set : dict, optional
        Overrides: dotted keys as ``--set`` takes them, or nested tables.
    backend : {"python", "native"}, optional
        Backend of every built-in FMU.
    name : str
        The name a dict scenario goes by in messages and the default output directory.

    Returns
    -------
    Scenario
        The validated scenario.

    Raises
    ------
    ScenarioError
        A malformed scenario (the one-line message of the command line).

    Examples
    --------
    >>> import cosim
    >>> sc = cosim.load("scenarios/fig10_ftc_leak.toml", set={"fmu.plant.parameters.m_L": 150.0})
    >>> sc.fmus["plant"].parameters
    {'m_L': 150.0, 'k': 130000.0}
    >>> cosim.load({"experiment": {"stop_time": 1.0, "step_size": 1e-3},
    ...             "fmu": {"plant": {"source": "EHA", "parameters": {"m_l": 1.0}}}})
    Traceback (most recent call last):
    ...
    cosim.scenario.ScenarioError: scenario: [fmu.plant] parameters.m_l: no such variable in EHA.fmu (did you mean m_L?)
    """
    if isinstance(source, dict):
        from .scenario import _plain, apply_override

        raw = _plain(source)
        for key, value in flatten_overrides(set).items():
            apply_override(raw, key, value, label=f"{name}: override")
        return from_dict(raw, Path.cwd() / name, backend=backend)
    return _run.prepare(Path(source), flatten_overrides(set), backend)


def simulate(scenario, *, set: dict | None = None, backend: str | None = None, stop_time: float | None = None,
             step_size: float | None = None, output_interval: float | None = None) -> Run:
    """Run a scenario; nothing is written until ``Run.save``.

    Parameters
    ----------
    scenario : str, Path or Scenario
        A scenario file (TOML, SSP, SSD, OSP XML) or a loaded ``Scenario``.
    set : dict, optional
        Overrides: dotted keys as ``--set`` takes them
        (``{"fmu.plant.parameters.m_L": 150}``), or nested tables.
    backend : {"python", "native"}, optional
        Backend of every built-in FMU (``--backend``).
    stop_time, step_size : float, optional
        The experiment's stop time and communication step [s] (``--stop-time``,
        ``--step-size``).
    output_interval : float, optional
        Record every ``output_interval`` s, a whole multiple of the step
        (``--output-interval``); the checks use every step all the same.

    Returns
    -------
    Run
        The finished run (also one that failed its checks, that an FMU ended early,
        or that Ctrl-C stopped: see ``Run.status``).

    Raises
    ------
    ScenarioError
        A malformed scenario or option, before anything runs: the one-line message
        ``eha-run`` prints.

    Examples
    --------
    >>> import cosim
    >>> run = cosim.simulate("scenarios/fig8_ftc_step.toml", stop_time=2.0, set={"fmu.plant.parameters.m_L": 150.0})
    >>> run.status, run.passed
    ('ok', True)
    >>> run.result.dtype.names[:3]
    ('time', 'plant.x_p', 'ctrl.u')
    >>> round(float(run.result["plant.x_p"][-1]), 4)
    0.0482
    >>> cosim.simulate("scenarios/fig8_ftc_step.toml", step_size=-1)
    Traceback (most recent call last):
    ...
    cosim.scenario.ScenarioError: --step-size: must be a finite number > 0, got -1
    """
    t_begin = time.perf_counter()
    overrides = _options(set, stop_time, step_size)
    interval = _positive("output-interval", output_interval)
    phases = _run._Phases(False)
    if isinstance(scenario, Scenario):
        if interval is not None:
            overrides["output.interval"] = interval
        sc = scenario.replace(set=overrides, backend=backend) if overrides or backend else scenario
        name = Path(sc.path).name
    else:
        path = Path(scenario)
        sc = _run.prepare(path, overrides, backend, interval, phases)
        name = path.name
    return Run(_run.compute(sc, name=name, phases=phases, t_begin=t_begin))


class Run:
    """A finished run (``simulate``): trajectories, checks, metrics, figures.

    Parameters
    ----------
    outcome : cosim.run.Outcome
        What ``cosim.run.compute`` returns.

    Examples
    --------
    >>> import tempfile, cosim
    >>> run = cosim.simulate("scenarios/fig8_ftc_step.toml", stop_time=1.0)
    >>> run
    <Run fig8_ftc_step.toml: ok, 1001 rows, 1 checks>
    >>> [(c["name"], c["status"]) for c in run.checks]
    [('tracking', 'passed')]
    >>> df = run.to_pandas()
    >>> list(df.columns[:3]), len(df)
    (['time', 'plant.x_p', 'ctrl.u'], 1001)
    >>> [ax.get_ylabel() for ax in run.plot(["plant.x_p", "ctrl.u"]).axes]
    ['plant.x_p [mm]', 'ctrl.u [V]']
    >>> with tempfile.TemporaryDirectory() as d:
    ...     sorted(p.name for p in run.save(d).iterdir())
    ['check_1_envelope.png', 'report.html', 'results.csv', 'signals.png', 'summary.json']
    """

    def __init__(self, outcome):
        self._outcome = outcome
        self._array = None

    @property
    def scenario(self) -> Scenario:
        """The scenario that ran.

        Returns
        -------
        Scenario
            It, validated.
        """
        return self._outcome.scenario

    @property
    def summary(self) -> dict:
        """The summary, as summary.json holds it (``files`` empty until saved).

        Returns
        -------
        dict
            status, error, experiment, fmus, checks, metrics, display_units.
        """
        return self._outcome.summary

    @property
    def status(self) -> str:
        """"ok", "check_failed", "fmu_error", "interrupted" (exit codes 0, 1, 3, 130) or
        "terminated" (an FMU ended the run early: exit 0, or 1 with checks).

        Returns
        -------
        str
            The run's status.
        """
        return self.summary["status"]

    @property
    def error(self) -> str | None:
        """Why the run ended early: the failed FMU call, or the interruption.

        Returns
        -------
        str or None
            One line; None for a run that reached its stop time.
        """
        return self.summary["error"]

    @property
    def passed(self) -> bool:
        """The run reached its stop time and every check passed.

        Returns
        -------
        bool
            True only then (a run without checks that completes also passes).
        """
        return self.status == "ok"

    @property
    def checks(self) -> list[dict]:
        """The evaluated checks, the records of summary.json.

        Returns
        -------
        list of dict
            One per ``[[check]]``: status, max_violation and its time, step metrics.
        """
        return self.summary["checks"]

    @property
    def metrics(self) -> dict:
        """The metrics, the record of summary.json.

        Returns
        -------
        dict
            Per column final/min/max/max_abs; loop and wall times, real-time factor.
        """
        return self.summary["metrics"]

    @property
    def result(self) -> np.ndarray:
        """The recorded trajectories as a numpy structured array, as ``fmpy.simulate_fmu``
        returns: ``time`` first, then one field per column named ``fmu.variable`` or
        ``signal.name`` (float64, int32 for Integer, bool for Boolean).

        Returns
        -------
        numpy.ndarray
            Shape (rows,), read-only.
        """
        if self._array is None:
            res = self._outcome.result
            dtype = [("time", np.float64)] + [(n, _DTYPES.get(t, np.float64)) for n, t in zip(res.names, res.types)]
            arr = np.empty(len(res.time), dtype=dtype)
            arr["time"] = res.time
            for j, n in enumerate(res.names):
                arr[n] = res.values[:, j]
            arr.flags.writeable = False
            self._array = arr
        return self._array

    def to_pandas(self):
        """The trajectories as a pandas DataFrame (the optional extra ``pandas``).

        Returns
        -------
        pandas.DataFrame
            Columns ``time`` and the recorded columns, one row per recorded point.

        Raises
        ------
        ImportError
            pandas is not installed (``pip install 'eha-cosim[pandas]'``).
        """
        pd = _pandas()
        return pd.DataFrame(self.result.copy())

    def plot(self, variables=None):
        """A figure of recorded columns against time, as ``signals.png`` draws them.

        Parameters
        ----------
        variables : sequence of str, optional
            Columns to draw (default: every recorded numeric column).

        Returns
        -------
        matplotlib.figure.Figure
            One subplot per column, units on the axes (the scenario's display units).

        Raises
        ------
        ScenarioError
            A name that is not a recorded numeric column.
        """
        res = self._outcome.result
        numeric = [n for n, typ in zip(res.names, res.types) if typ != "String"]
        names = numeric if variables is None else [variables] if isinstance(variables, str) \
            else list(variables)
        for n in names:
            if n not in numeric:
                what = "a String column (not drawn)" if n in res.names else "not a recorded column"
                raise ScenarioError(f"plot: {n!r} is {what}{suggest(n, numeric)}")
        if not names:
            raise ScenarioError("plot: no variables to draw")
        return _output.signals_figure(res, names, units=_run.column_units(self.scenario, res),
                                      display_units=self.summary["display_units"])

    def save(self, directory=None, *, report: bool = True) -> Path:
        """Write what ``eha-run`` writes: results.csv, summary.json, the PNG plots and
        report.html.

        Parameters
        ----------
        directory : str or Path, optional
            The output directory (default: the scenario's ``[output] directory``, else
            ``results/<scenario stem>``).
        report : bool
            Write report.html (``--no-report`` turns it off in ``eha-run``).

        Returns
        -------
        Path
            The directory.

        Raises
        ------
        cosim.output.OutputError
            A file could not be written (one line naming it).
        """
        outdir = _run.output_directory(self.scenario, directory, Path(self.summary["scenario"]).stem)
        _run.save(self._outcome, outdir, report=report)
        return outdir

    def __repr__(self) -> str:
        return (f"<Run {self.summary['scenario']}: {self.status}, {len(self._outcome.result.time)} rows, "
                f"{len(self.checks)} checks>")


def _pandas():
    try:
        import pandas
    except ImportError:
        raise ImportError("pandas is needed for DataFrames: pip install 'eha-cosim[pandas]'") from None
    return pandas


def sweep(sweep, *, set: dict | None = None, workers: int | None = None, scheduler: str | None = None,
          output=None, keep_runs: bool = False) -> SweepRun:
    """Run a sweep (``cosim.sweep.run_sweep``, as ``eha-sweep``) and return its table.

    Local runs go to worker processes started by Python's forkserver, which imports the
    calling script again in each worker (as every Python process pool does outside
    ``fork``): a script calls ``sweep`` under ``if __name__ == "__main__":``.

    Parameters
    ----------
    sweep : str, Path, dict or cosim.sweep.spec.SweepSpec
        A sweep file, its parsed form, or the tables of a sweep file as a dict (its
        ``base`` relative to the working directory).
    set : dict, optional
        Scenario overrides for every run (dotted keys as ``--set``, or nested tables),
        added to the sweep's ``[set]``.
    workers : int, optional
        Local processes (default: all cores).
    scheduler : str, optional
        Address of a dask.distributed scheduler (``--scheduler``).
    output : str or Path, optional
        Results directory; an existing one resumes as ``eha-sweep`` does. Default: a
        temporary directory removed with the ``SweepRun`` (``SweepRun.save`` keeps it).
    keep_runs : bool
        Keep each run's folder with the master's full-resolution outputs and report
        (``--keep-runs``); by default the traces are in the sweep's trace dataset only.

    Returns
    -------
    SweepRun
        The table, summary and figures.

    Raises
    ------
    ScenarioError
        A malformed sweep file or base scenario (the one-line message of ``eha-sweep``).

    Examples
    --------
    >>> import cosim
    >>> sw = cosim.sweep({"base": "scenarios/fig8_ftc_step.toml", "name": "mass",
    ...                   "dimension": {"m_L": {"target": "fmu.plant.parameters.m_L", "values": [0.0, 300.0]}}},
    ...                  set={"experiment.stop_time": 1.0, "output.plot": False}, workers=1)
    >>> sw.table[["m_L", "status"]].to_dict("records")
    [{'m_L': 0.0, 'status': 'ok'}, {'m_L': 300.0, 'status': 'ok'}]
    """
    from .sweep.cli import run_sweep
    from .sweep.spec import SweepError

    try:
        spec = _sweep_spec(sweep, flatten_overrides(set))
        tmp = None if output is not None else tempfile.TemporaryDirectory(prefix=f"eha-sweep-{spec.name}-")
        out = Path(output) if output is not None else Path(tmp.name)
        summary = run_sweep(spec, output=out, workers=workers, scheduler=scheduler, progress=False,
                            keep_runs=keep_runs)
    except SweepError as e:
        raise ScenarioError(str(e)) from None
    return SweepRun(spec, summary, out, tmp)


def _sweep_spec(sweep, overrides: dict):
    """The parsed sweep with ``overrides`` added to its ``[set]`` (validated as if the
    sweep file had them there)."""
    from .scenario import _plain, read_toml
    from .sweep.spec import SweepError, SweepSpec, parse_sweep

    if isinstance(sweep, SweepSpec):
        for d in sweep.dimensions:
            for t in d.targets:
                if t in overrides:
                    raise SweepError(f"{sweep.path.name}: [dimension.{d.name}]: target {t!r} is also fixed in [set]")
        return dataclasses.replace(sweep, constants={**sweep.constants, **overrides}) if overrides else sweep
    if isinstance(sweep, dict):
        data, path = _plain(sweep), Path.cwd() / "sweep.toml"
    else:
        path = Path(sweep)
        data = read_toml(path, "sweep file", SweepError)
    if overrides:
        table = data.get("set") or {}
        if not isinstance(table, dict):
            raise SweepError(f"{path.name}: set: expected a table")
        data["set"] = {**table, **overrides}
    return parse_sweep(data, path)


class SweepRun:
    """A finished sweep (``sweep``): its table, summary and figures (the example of
    ``sweep`` shows one).

    Parameters
    ----------
    spec : cosim.sweep.spec.SweepSpec
        The sweep.
    summary : dict
        What ``run_sweep`` returned.
    directory : Path
        Its results directory.
    tmp : tempfile.TemporaryDirectory or None
        The temporary directory holding them, removed with this object.
    """

    def __init__(self, spec, summary: dict, directory: Path, tmp=None):
        self.spec, self._summary, self.directory, self._tmp = spec, summary, Path(directory), tmp
        self._table = None

    @property
    def summary(self) -> dict:
        """The sweep's summary (its summary.json).

        Returns
        -------
        dict
            Counts passed/failed/errored, column extremes, the worst runs.
        """
        return self._summary

    @property
    def table(self):
        """One row per run: index, run_id, status, error, the dimensions' values,
        passed, each check, the named columns and the metrics (``runs.csv``).

        Returns
        -------
        pandas.DataFrame
            The table, in run order.
        """
        if self._table is None:
            pd = _pandas()
            parquet = self.directory / "runs.parquet"
            self._table = pd.read_parquet(parquet) if parquet.is_file() else pd.read_csv(self.directory / "runs.csv")
        return self._table

    def failed(self):
        """The runs that did not pass: failed checks, errors, interrupted or missing.

        Returns
        -------
        pandas.DataFrame
            Those rows of ``table``.
        """
        t = self.table
        return t[t["passed"] != 1]

    def plot(self) -> list:
        """The figures ``eha-sweep`` draws: all responses over their envelopes, the worst
        column against each dimension, the further scatter plots.

        Returns
        -------
        list of matplotlib.figure.Figure
            Drawn again from the sweep's run ledger and trace dataset (open pyplot
            figures: close them when done).
        """
        from .sweep.dataset import TraceReader
        from .sweep.ledger import LEDGER, Ledger
        from .sweep.report import collect, plot_responses, plot_scatters

        ledger = Ledger(self.directory / LEDGER)
        try:
            rows = collect(self.spec, self._runs(), ledger)
            traces = TraceReader(self.directory, ledger.places())
        finally:
            ledger.close()
        figs: list = []
        with tempfile.TemporaryDirectory() as scratch:
            plot_responses(self.spec, rows, traces, scratch, keep=figs)
            plot_scatters(self.spec, rows, scratch, keep=figs)
        return figs

    def traces(self, run_id: str) -> dict:
        """One run's traces from the sweep's trace dataset (at its ``trace_interval``).

        Parameters
        ----------
        run_id : str
            The run's id (a ``run_id`` of ``table``) or index.

        Returns
        -------
        dict
            ``{"time": t, name: values}`` (numpy arrays), empty for a run without traces.
        """
        from .sweep.show import load_run

        return load_run(self.directory, str(run_id))[1] or {}

    def _runs(self):
        ids = set(self.table["run_id"])
        return [r for r in self.spec.runs() if r.run_id in ids]

    def save(self, directory) -> Path:
        """Copy the sweep's results (what ``eha-sweep`` writes, report.html included).

        Parameters
        ----------
        directory : str or Path
            Where to; created, and files already there are overwritten.

        Returns
        -------
        Path
            The directory.

        Raises
        ------
        cosim.output.OutputError
            It cannot be written (one line naming it).
        """
        directory = Path(directory)
        if directory.resolve() == self.directory.resolve():
            return directory
        try:
            shutil.copytree(self.directory, directory, dirs_exist_ok=True)
        except (OSError, shutil.Error) as e:
            raise _output.OutputError(f"cannot copy the sweep's results to {directory} ({e})") from None
        return directory

    def __repr__(self) -> str:
        s = self._summary
        return f"<SweepRun {s['sweep']}: {s['runs']} runs, {s['passed']} passed, {s['failed']} failed>"
