"""Command line of the co-simulation master: run a scenario, write its results.

``python -m cosim.run scenario.toml`` (or ``eha-run``); see ``--help`` for the
options and examples. ``run_file`` is the same as a function returning the summary;
it is three steps, which ``cosim.simulate`` and ``Run.save`` share: ``prepare``
(build the FMUs, load the scenario), ``compute`` (step, checks, the summary; nothing
written) and ``save`` (results.csv, summary.json, plots, report.html).

Exit codes: 0 ok (also when an FMU ended the run early, fmi2Discard with
fmi2Terminated: status "terminated"); 1 a check failed, or is incomplete because an
FMU terminated the run early; 2 bad scenario or option (one line on stderr,
no traceback); 3 an FMU failed (results up to the last good step are written and
the error is in summary.json); 4 a result file could not be written, or another
run holds the output folder (one line naming the path); 130 interrupted by
SIGINT/SIGTERM (partial results and a valid summary are written; a signal while
the command starts: one line).

The output folder is held for the whole run (``cosim.outdir.claim``: a
``running`` summary before stepping, nothing of an earlier run left), and
SIGINT/SIGTERM are recorded from the start of the run to its last summary
(``cosim.process.deferred_signals``): the stepping loop stops at the next
communication step, a signal during checks, writing or plotting lets the files
being written complete and marks the run ``interrupted``, further signals are
ignored.

Phases, each timed in ``summary.json`` (``metrics.phases``) and shown with a
progress bar and ETA on a terminal (tqdm; nothing under ``--quiet`` or when stderr
is not a terminal): ``load`` (read and validate the scenario), ``build`` (built-in
FMUs not in the cache yet), ``step`` (the co-simulation), ``checks``, ``write``
(results.csv, summary.json), ``plot`` and ``report`` (report.html). ``wall_time_s`` covers the whole run,
from the start of the command to the summary.
"""
from __future__ import annotations

import time

_T_START = time.perf_counter()  # the command's start, before the heavy imports

import sys  # noqa: E402

if __name__ == "__main__" or sys.argv[0].rsplit("/", 1)[-1] == "eha-run":
    # the command (python -m cosim.run, or the eha-run script importing cli): a signal
    # while it imports and starts ends it at once with one line and exit status 130
    from cosim.process import starting

    starting("eha-run")

import argparse  # noqa: E402
import contextlib  # noqa: E402
import copy  # noqa: E402
import dataclasses  # noqa: E402
from contextlib import contextmanager  # noqa: E402
from dataclasses import dataclass  # noqa: E402
from pathlib import Path  # noqa: E402
from typing import Any  # noqa: E402

import numpy as np  # noqa: E402

from model.cli import CommandParser  # noqa: E402
from model.validation import decode_text, parse_toml, read_input  # noqa: E402

from . import checks as _checks  # noqa: E402
from . import outdir as _outdir  # noqa: E402
from . import output as _output  # noqa: E402
from .kernel import KernelBuildError  # noqa: E402
from .loops import delayed  # noqa: E402
from .master import simulate  # noqa: E402
from .process import deferred_signals, settle  # noqa: E402
from .recording import Recording, thin_index  # noqa: E402
from .scenario import (  # noqa: E402
    FMI_VERSIONS,
    SSP_SUFFIXES,
    ScenarioError,
    apply_override,
    builtin_overrides,
    from_dict,
    load,
    parse_override,
)

__all__ = ["EXIT", "LIST_COLUMNS", "REPORT", "Interrupted", "Outcome", "prepare", "output_directory", "compute",
           "save", "run_file", "capabilities", "column_units", "exit_code", "list_variables", "build_parser", "main"]

#: Exit code per run status (2 bad scenario and 4 write failure come from errors);
#: "terminated" (an FMU ended the run early, as FMI 2.0 allows) exits 0, or 1 when
#: the scenario has checks (they are incomplete: none passed), see ``exit_code``.
EXIT = {"ok": 0, "check_failed": 1, "terminated": 0, "fmu_error": 3, "interrupted": 130}
EXIT_BAD_SCENARIO = 2
EXIT_WRITE_FAILED = 4


# --- progress and phases -----------------------------------------------------------------


class _Phases:
    """Times the phases of a run and shows a tqdm bar with ETA for each one."""

    def __init__(self, enabled: bool):
        self.enabled = enabled
        self.times: dict[str, float] = {}

    @contextmanager
    def phase(self, name: str, total: int | None = 1, unit: str = "it"):
        t = time.perf_counter()
        if self.enabled:
            from tqdm import tqdm

            bar = tqdm(total=total, desc=f"{name:>5}", unit=unit, unit_scale=unit == "step", leave=False,
                       file=sys.stderr, dynamic_ncols=True)
        else:  # no bar: a disabled tqdm would still import tqdm and start its monitor thread
            bar = _NO_BAR
        try:
            yield bar
        finally:
            bar.close()
            self.times[name] = self.times.get(name, 0.0) + time.perf_counter() - t


class _NoBar:
    """The calls run_file makes on a progress bar, doing nothing."""

    def update(self, n=1):
        pass

    def reset(self, total=None):
        pass

    def set_postfix_str(self, s=""):
        pass

    def close(self):
        pass


_NO_BAR = _NoBar()


class _Stepper:
    """should_stop/progress callbacks of one run: the signal record (``cosim.process.Guard``)
    and the bar (the master paces to wall time itself: ``simulate(..., real_time=)``)."""

    def __init__(self, bar, sig):
        self.bar, self.sig = bar, sig
        self.done = 0  # steps reported by progress

    def should_stop(self) -> bool:
        return self.sig.first is not None

    def progress(self, done: int, _total: int) -> None:
        self.bar.update(done - self.done)
        self.done = done


# --- the run -----------------------------------------------------------------------------


#: Parsed scenario files of this process: resolved path -> (file bytes, raw table).
#: The runs a sweep's worker runs one after the other parse their base once.
_RAW: dict[Path, tuple[bytes, dict]] = {}

#: Built-in FMUs (name, backend, FMI version) this process has already had built (fmu_path).
_BUILT: set[tuple[str, str, int]] = set()


def _raw_with(path: Path, overrides: dict | None) -> dict:
    """The raw table of a scenario file with ``overrides`` applied, as ``load`` reads it
    (same messages); the file is parsed again only when its bytes changed."""
    key, data = path.resolve(), read_input(path, "scenario file", ScenarioError)
    hit = _RAW.get(key)
    if hit is not None and hit[0] == data:
        raw = copy.deepcopy(hit[1])
    else:
        parsed = parse_toml(decode_text(data, path, ScenarioError), path.name, ScenarioError)
        _RAW[key] = (data, copy.deepcopy(parsed))
        raw = parsed
    for k, v in (overrides or {}).items():
        apply_override(raw, str(k), v, label=f"{path.name}: override")
    return raw


def _raw_or_none(path: Path, overrides: dict | None) -> dict | None:
    """``_raw_with`` of a TOML scenario, None for an SSP/OSP file or where it fails (the
    loader reports why)."""
    if path.suffix.lower() in SSP_SUFFIXES:
        return None
    try:
        return _raw_with(path, overrides)
    except Exception:  # noqa: BLE001 - the loader reports it
        return None


def _load(path: Path, overrides: dict | None, backend: str | None, raw: dict | None = None):
    """``cosim.scenario.load`` of ``path``, reusing this process's parse of the file (or
    ``raw``, its ``_raw_with`` table with ``overrides`` applied)."""
    if path.suffix.lower() in SSP_SUFFIXES:
        return load(path, overrides, backend=backend)
    return from_dict(_raw_with(path, overrides) if raw is None else raw, path, backend=backend)


def _prebuild(raw: dict | None, backend: str | None, bar=None) -> None:
    """Build the built-in FMUs that ``raw``, a scenario's table (None: not known), names
    (a cached build is a no-op), so that building is its own phase; any problem is left
    for the loader to report. A name this process had built already is not looked at
    again (the loader still resolves it); fmu_build is not imported when the scenario
    names files only."""
    bar = bar or _NO_BAR
    try:
        todo = [(spec.get("source"), backend or spec.get("backend") or "python", spec.get("fmi_version") or 2)
                for spec in raw.get("fmu", {}).values() if isinstance(spec, dict)]
    except Exception:  # the loader reports it (None among them)
        return
    todo = [(n, b, v) for n, b, v in todo if isinstance(n, str) and isinstance(b, str) and (n, b, v) not in _BUILT
            and not n.lower().endswith(".fmu") and v in FMI_VERSIONS]
    if not todo:
        return
    try:
        from fmu_build import builtin
    except ImportError:
        return
    todo = [(n, b, v) for n, b, v in todo if n in builtin.NAMES and b in builtin.BACKENDS]
    bar.reset(total=max(len(todo), 1))
    for n, b, v in todo:
        bar.set_postfix_str(f"{n} ({b}{', FMI 3.0' if v == 3 else ''})")
        try:
            builtin.fmu_path(n, backend=b, fmi_version=v)
        except Exception:  # the loader reports it
            return
        _BUILT.add((n, b, v))
        bar.update(1)


def _thin_envelopes(envelopes: dict, n: int, k: int) -> dict:
    """The envelope arrays of ``n`` rows (every communication step) at the rows kept
    when every k-th and the last are (``cosim.recording.thin_index``)."""
    idx = thin_index(n, k)
    return {name: tuple(np.asarray(a)[idx[idx < len(a)]] for a in arrays) for name, arrays in envelopes.items()}


@dataclass
class Outcome:
    """A finished run in memory, before anything is written (``compute``).

    Parameters
    ----------
    scenario : cosim.scenario.Scenario
        The scenario run.
    result : cosim.master.Result
        The recorded trajectories, thinned to ``[output] interval``.
    envelopes : dict
        ``{check name: (lower, upper, reference, variable)}`` arrays on ``result.time``.
    summary : dict
        The summary as summary.json holds it (``files`` still empty).
    phases : _Phases
        The timed phases so far.
    t_begin : float
        ``time.perf_counter()`` at the start; ``wall_time_s`` counts from it.
    interrupted : bool
        Stopped by a signal (or the master's should_stop).
    stream : cosim.output.ResultsStream, optional
        results.csv as the run wrote it, to be committed by ``save``.
    """

    scenario: Any
    result: Any
    envelopes: dict
    summary: dict
    phases: _Phases
    t_begin: float
    interrupted: bool
    stream: Any = None


def prepare(path, overrides: dict | None = None, backend: str | None = None,
            output_interval: float | None = None, phases: _Phases | None = None):
    """Build the built-in FMUs a scenario file names and load it (phases ``build``, ``load``).

    Parameters
    ----------
    path : str or Path
        Scenario file (TOML, SSP, SSD or OSP XML).
    overrides : dict, optional
        Dotted keys of the raw TOML to values (``cosim.scenario.apply_override``).
    backend : {"python", "native"}, optional
        Backend of every built-in FMU source.
    output_interval : float, optional
        Overrides ``[output] interval``.
    phases : _Phases, optional
        Where the two phases are timed.

    Returns
    -------
    cosim.scenario.Scenario
        The validated scenario.

    Raises
    ------
    ScenarioError
        A malformed scenario or option (one line).
    """
    path = Path(path)
    ph = phases or _Phases(False)
    if output_interval is not None:
        overrides = {**(overrides or {}), "output.interval": output_interval}
    with ph.phase("build", unit="FMU") as bar:
        raw = _raw_or_none(path, overrides)  # read once for both phases
        _prebuild(raw, backend, bar)
    with ph.phase("load") as bar:
        sc = _load(path, overrides, backend, raw)
        bar.update(1)
    return sc


def output_directory(sc, output=None, stem: str | None = None) -> Path:
    """The output directory of a run, created.

    Parameters
    ----------
    sc : cosim.scenario.Scenario
        The scenario (its ``[output] directory``).
    output : str or Path, optional
        Given by the caller (``--output``); wins over the scenario's.
    stem : str, optional
        Name of the default ``results/<stem>`` (default: the scenario file's stem).

    Returns
    -------
    Path
        The directory.

    Raises
    ------
    cosim.output.OutputError
        It cannot be created.
    """
    outdir = _output_path(sc, output, stem)
    try:
        outdir.mkdir(parents=True, exist_ok=True)
    except OSError as e:
        raise _output.OutputError(f"cannot create the output directory {outdir} ({e.strerror})") from None
    return outdir


def _output_path(sc, output, stem: str | None) -> Path:
    """The output directory of ``output_directory``, not created."""
    return Path(output) if output is not None else (
        sc.output.directory or Path("results") / (stem or Path(sc.path).stem))


def compute(sc, *, name: str | None = None, phases: _Phases | None = None, real_time: float | None = None,
            t_begin: float | None = None, sig=None, stream=None) -> Outcome:
    """Run a loaded scenario and evaluate it: phases ``step`` and ``checks``; nothing is written.

    Parameters
    ----------
    sc : cosim.scenario.Scenario
        The validated scenario.
    name : str, optional
        The scenario's name in the summary (default: its file name).
    phases : _Phases, optional
        Times the phases and shows their bars (default: timed, no bars).
    real_time : float, optional
        Pace the stepping loop to ``real_time`` simulated seconds per wall second.
    t_begin : float, optional
        ``time.perf_counter()`` at the start (default: now).
    sig : cosim.process.Guard, optional
        The record of SIGINT/SIGTERM the stepping loop polls (default: one installed
        for the stepping loop alone, ``cosim.process.deferred_signals``).
    stream : cosim.output.ResultsStream, optional
        Receives the rows of results.csv after each chunk of steps (``save`` commits it).

    Returns
    -------
    Outcome
        The result, the checks and the summary. SIGINT and SIGTERM during the
        stepping loop end the run between two steps (status "interrupted").

    Notes
    -----
    With checks and an ``[output] interval``, the master records every step; the
    recording keeps the checked variables at every step and the rest every
    ``interval`` (``cosim.recording.Recording``).
    """
    t_begin = time.perf_counter() if t_begin is None else t_begin
    ph = phases or _Phases(False)
    display = dict(sc.output.display_units)
    ex = sc.experiment
    sc_run, recording = _recording(sc, stream)
    with ph.phase("step", total=ex.n_steps, unit="step") as bar, \
            (contextlib.nullcontext(sig) if sig is not None else deferred_signals()) as sig:
        st = _Stepper(bar, sig)
        res = simulate(sc_run, st.progress if ph.enabled else None, should_stop=st.should_stop,
                       real_time=real_time, recording=recording)
    interrupted = sig.first is not None or res.status == "interrupted"

    dense = recording.dense()
    checked = res if dense is None else _dense_result(res, recording, *dense)
    with ph.phase("checks", total=max(len(sc.checks), 1), unit="check") as bar:
        checks, envelopes = _checks.evaluate(sc, checked, display, tick=lambda: bar.update(1))
    if dense is not None:
        envelopes = _thin_envelopes(envelopes, len(dense[0]), recording.thin)  # the checks used every step
    summary = _summary(sc, res, checks, name or Path(sc.path).name, interrupted, sig.first, real_time)
    _finish(summary, ph, t_begin)
    return Outcome(sc, res, envelopes, summary, ph, t_begin, interrupted, stream)


def _recording(sc, stream):
    """The scenario the master runs and the recording of its rows: with checks and an
    ``[output] interval``, every step is recorded (checks are exact only on every
    communication step); the recording keeps the checked variables at each and the
    rest every interval."""
    interval = sc.output.interval
    if not (sc.checks and interval is not None):
        return sc, Recording(sc.output.variables, 1, (), stream)
    thin = max(1, int(round(interval / sc.experiment.step_size)))
    sc_run = dataclasses.replace(sc, output=dataclasses.replace(sc.output, interval=None))
    return sc_run, Recording(sc.output.variables, thin, [c.variable for c in sc.checks], stream)


def _dense_result(res, recording: Recording, time: np.ndarray, values: np.ndarray):
    """``res`` with the rows of every step of the checked variables (``Recording.dense``)."""
    cols = [res.names.index(n) for n in recording.dense_names]
    return dataclasses.replace(res, time=time, names=list(recording.dense_names), values=values,
                               types=[res.types[j] for j in cols], units=[res.units[j] for j in cols], text={})


def _status(res, checks: list[dict], interrupted: bool) -> str:
    if interrupted:
        for c in checks:  # the master may have reached the stop time in the same step
            c["passed"], c["status"] = False, "incomplete"
        return "interrupted"
    if res.status == "terminated":
        return "terminated"  # the checks are incomplete (cosim.checks.evaluate)
    if res.status != "ok":
        return "fmu_error"
    return "ok" if all(c["passed"] for c in checks) else "check_failed"


def _summary(sc, res, checks: list[dict], name: str, interrupted: bool, by: str | None,
             real_time: float | None) -> dict:
    """The summary of a run as summary.json holds it (without files and wall time)."""
    ex = sc.experiment
    status = _status(res, checks, interrupted)
    reached = float(res.time[-1]) if len(res.time) else None
    steps_done = res.steps
    sim_time = (reached - ex.start_time) if reached is not None else 0.0
    metrics = _output.metrics(res)
    metrics.update({
        "init_time_s": res.init_time,
        "loop_time_s": res.loop_time,
        # simulated seconds per wall second of the stepping loop
        "real_time_factor": sim_time / res.loop_time if res.loop_time > 0 else None,
        "real_time_target": real_time,
        "us_per_step": 1e6 * res.loop_time / steps_done if steps_done else None,
    })
    error = res.error
    if interrupted:
        at = f"t = {reached:.9g} s" if reached is not None else "the start"
        error = f"interrupted{f' by {by}' if by else ''} at {at} after {steps_done} steps"
    summary = {
        "scenario": name,
        "status": status,
        "error": error,
        "experiment": {
            "start_time": ex.start_time, "stop_time": ex.stop_time, "step_size": ex.step_size,
            "output_interval": sc.output.interval,
            "algorithm": ex.algorithm, "order": res.order,
            "steps": ex.n_steps, "steps_done": steps_done, "time_reached": reached,
        },
        "fmus": {n: {"source": f.source, "file": f.path.name, "step_multiple": f.step_multiple,
                     **({"backend": f.backend} if f.backend else {}), "fmi_version": f.fmi_version,
                     **({"solver": f.solver} if f.solver is not None else {})}
                 for n, f in sc.fmus.items()},
        **({"terminated": {"fmu": res.ended[0], "time": res.ended[1]}} if res.ended else {}),
        **({"loops": _loops(sc, res)} if sc.loops else {}),
        "checks": checks,
        "metrics": metrics,
        "display_units": dict(sc.output.display_units),
        "files": [],
    }
    if res.status != "ok" and res.messages:
        summary["fmu_log"] = res.messages[-20:]
    return summary


#: The run report's file name (beside summary.json).
REPORT = "report.html"


def save(outcome: Outcome, outdir, *, report=True, sig=None, results: str = "csv",
         results_interval: float | None = None) -> dict:
    """Write a computed run: results.csv, summary.json, the plots and report.html
    (phases ``write``, ``plot``, ``report``).

    Parameters
    ----------
    outcome : Outcome
        The run (``compute``).
    outdir : str or Path
        The output directory (it exists: ``output_directory``).
    report : bool or callable
        Write ``report.html``; a callable ``report(summary) -> bool`` says whether to,
        given the run's summary (checks, status, metrics but for the time of the
        writing itself).
    sig : cosim.process.Guard, optional
        The run's signal record: a signal while writing lets the results and the
        summary finish, which then say ``interrupted`` (no plots, no report).
    results : {"csv", "arrow"}
        The results file: ``results.csv``, or ``results.arrow`` (``cosim.output.write_arrow``;
        results.csv all the same for a run with String columns). The outcome's stream,
        when it has one, is results.csv.
    results_interval : float, optional
        With ``results="arrow"``: the rows every ``results_interval`` seconds only
        (``cosim.output.write_arrow``); None: every row.

    Returns
    -------
    dict
        The summary written to summary.json, plus ``output_directory``.

    Raises
    ------
    cosim.output.OutputError
        A result file could not be written (one line naming it).
    """
    outdir = Path(outdir)
    sc, res = outcome.scenario, outcome.result
    # the outcome stays as computed: what is written here changes the copies' top-level
    # keys and their metrics (``_finish``, ``_late_signal``) only
    ph = _Phases(outcome.phases.enabled)
    ph.times = dict(outcome.phases.times)
    summary = {**outcome.summary, "metrics": dict(outcome.summary["metrics"])}
    display = summary["display_units"]
    files = []
    with ph.phase("write", total=2 if sc.output.csv else 1, unit="file") as bar:
        written = _write_results(outcome, outdir, results, results_interval)
        if written:
            files.append(written)
            bar.update(1)
        summary["files"] = files + ["summary.json"]
        _finish(summary, ph, outcome.t_begin)
        # a valid summary while the plots and the report are written; in a scratch
        # folder (cosim.output.unsynced) nothing reads it before the last one below
        if _output.synced():
            _output.write_summary(outdir / "summary.json", summary)
        bar.update(1)
    if _late_signal(summary, sig, "checking and writing the results"):  # no plots then: the user asked to stop
        _finish(summary, ph, outcome.t_begin)
        _output.write_summary(outdir / "summary.json", summary)
        summary["output_directory"] = str(outdir)
        return summary
    if sc.output.plot and len(res.time) > 1 and not outcome.interrupted:
        n_figs = -(-len(res.names) // _output.PER_FIGURE) + len(summary["checks"])
        with ph.phase("plot", total=n_figs, unit="fig") as bar:
            files += _output.plot(outdir, res, summary["checks"], outcome.envelopes, units=column_units(sc, res),
                                  display_units=display, tick=lambda: bar.update(1))
        _late_signal(summary, sig, "plotting")
    if report(summary) if callable(report) else report:
        with ph.phase("report"):
            files.append(REPORT)
            summary["files"] = files + ["summary.json"]
            _finish(summary, ph, outcome.t_begin)
            from .html_report import write_run_report

            write_run_report(outdir / REPORT, sc, summary, outdir)
    summary["files"] = files + ["summary.json"]
    _finish(summary, ph, outcome.t_begin)
    _output.write_summary(outdir / "summary.json", summary)
    summary["output_directory"] = str(outdir)
    return summary


def _write_results(outcome: Outcome, outdir: Path, results: str = "csv",
                   interval: float | None = None) -> str | None:
    """The results file: the run's stream committed, or written from the result as
    ``results`` asks; its name, None when the scenario writes none."""
    if outcome.stream is not None:
        outcome.stream.commit()
        return _output.RESULTS_CSV
    if not outcome.scenario.output.csv:
        return None
    if results == "arrow" and not getattr(outcome.result, "text", None):
        _output.write_arrow(outdir / _output.RESULTS_ARROW, outcome.result, interval)
        return _output.RESULTS_ARROW
    _output.write_csv(outdir / _output.RESULTS_CSV, outcome.result)
    return _output.RESULTS_CSV


def run_file(path, output=None, quiet: bool = True, overrides: dict | None = None, *,
             backend: str | None = None, real_time: float | None = None,
             output_interval: float | None = None, t_start: float | None = None,
             report=True, results: str = "csv", results_interval: float | None = None) -> dict:
    """Run a scenario file and write its results: ``prepare``, ``compute``, ``save``.

    Parameters
    ----------
    path : str or Path
        Scenario file (TOML, SSP, SSD or OSP XML).
    output : str or Path, optional
        Output directory; overrides ``[output] directory`` (default
        ``results/<scenario stem>`` under the working directory).
    quiet : bool
        No progress bars.
    overrides : dict, optional
        Dotted keys of the raw TOML to values (``cosim.scenario.apply_override``).
    backend : {"python", "native"}, optional
        Backend of every built-in FMU source.
    real_time : float, optional
        Pace the stepping loop to ``real_time`` simulated seconds per wall second
        (1.0: real time); None runs as fast as possible.
    output_interval : float, optional
        Record every ``output_interval`` seconds (a whole multiple of the step;
        overrides ``[output] interval``). The checks use every step all the same.
    t_start : float, optional
        ``time.perf_counter()`` at the start of the command (default: now);
        ``wall_time_s`` counts from it.
    report : bool or callable
        Write ``report.html`` beside summary.json; a callable ``report(summary) -> bool``
        decides from the run's summary (``save``).
    results : {"csv", "arrow"}
        The results file: ``results.csv`` streamed as the run goes, or ``results.arrow``
        written at its end (``cosim.output.write_arrow``: the same values, for a caller
        that reads them back as arrays, as a sweep does).
    results_interval : float, optional
        With ``results="arrow"``: the file holds the rows every ``results_interval``
        seconds only (as a sweep keeps them); the checks and the summary's metrics
        still see every recorded row. None: every row.

    Returns
    -------
    dict
        The summary written to summary.json, plus ``output_directory``.

    Raises
    ------
    ScenarioError
        A malformed scenario or option (exit code 2).
    cosim.output.OutputError
        A result file or the output directory could not be written, or another run
        holds the folder (``cosim.outdir.FolderBusy``; exit code 4).
    Interrupted
        A signal arrived before the run began (exit code 130).

    Examples
    --------
    >>> import tempfile
    >>> from pathlib import Path
    >>> from cosim.run import run_file
    >>> with tempfile.TemporaryDirectory() as d:
    ...     summary = run_file("scenarios/fig8_ftc_step.toml", d, overrides={"experiment.stop_time": 0.5},
    ...                        report=False)
    ...     sorted(p.name for p in Path(d).iterdir())
    ['check_1_envelope.png', 'results.csv', 'signals.png', 'summary.json']
    >>> summary["status"], summary["experiment"]["stop_time"]
    ('ok', 0.5)
    """
    t_begin = time.perf_counter() if t_start is None else t_start
    if results not in ("csv", "arrow"):
        raise ValueError(f"results={results!r}: expected 'csv' or 'arrow'")
    path = Path(path)
    ph = _Phases(not quiet and sys.stderr.isatty())
    with deferred_signals() as sig:
        sc = prepare(path, overrides, backend, output_interval, ph)
        if sig.first:
            raise Interrupted(f"{path.name}: interrupted by {sig.first} before the run started")
        outdir = _output_path(sc, output, path.stem)
        with _outdir.claim(outdir, _running_summary(path, sc)):
            return _streamed(sc, outdir, report=report, sig=sig, results=results, name=path.name, phases=ph,
                             real_time=real_time, t_begin=t_begin, results_interval=results_interval)


def _streamed(sc, outdir: Path, *, report, sig, results: str = "csv", results_interval=None, **kw) -> dict:
    """``compute`` with results.csv streamed into ``outdir`` as the run goes (``results``
    "csv"), then ``save``; the temporary file is removed unless ``save`` committed it."""
    streamed = sc.output.csv and results == "csv"
    stream = _output.ResultsStream(outdir / _output.RESULTS_CSV, sc.output.variables) if streamed else None
    try:
        return save(compute(sc, sig=sig, stream=stream, **kw), outdir, report=report, sig=sig, results=results,
                    results_interval=results_interval)
    finally:
        if stream is not None:
            stream.abort()


class Interrupted(Exception):
    """A run stopped by a signal before it began; str(err) is one line (exit code 130)."""


def _running_summary(path: Path, sc) -> dict:
    ex = sc.experiment
    return {"scenario": path.name, "experiment": {"start_time": ex.start_time, "stop_time": ex.stop_time,
                                                  "step_size": ex.step_size, "steps": ex.n_steps},
            "files": ["summary.json"]}


def _late_signal(summary: dict, sig, phase: str) -> bool:
    """Mark a finished run ``interrupted`` when a signal arrived while ``phase`` ran;
    its checks keep their results (the run was complete). Returns whether it did."""
    if sig is None or sig.first is None or summary["status"] == "interrupted":
        return False
    summary["status"] = "interrupted"
    summary["error"] = (f"interrupted by {sig.first} while {phase}; the run had completed "
                        f"({summary['experiment']['steps_done']} steps) and was checked")
    return True


def _loops(sc, res) -> list[dict]:
    """The summary's algebraic loops: FMUs, connections, how they ran."""
    ex, out = sc.experiment, []
    for lp in sc.loops:
        d = {"fmus": list(lp.fmus), "variables": list(lp.variables),
             "connections": [f"{c.src.key} -> {c.dst.key}" for c in lp.connections], "mode": ex.loops}
        if ex.loops == "delay":
            d["delayed"] = delayed(lp, res.order, ex.algorithm)
        else:
            d.update(tolerance=ex.loop_tolerance, max_iterations=ex.loop_iterations,
                     iterations_used=res.loop_iterations)
        out.append(d)
    return out


def _finish(summary: dict, ph: _Phases, t_begin: float) -> None:
    summary["metrics"]["wall_time_s"] = time.perf_counter() - t_begin
    summary["metrics"]["phases"] = {k: round(v, 6) for k, v in ph.times.items()}


def column_units(sc, res) -> dict:
    """Units of the recorded columns; a signal takes the unit of the first input it drives.

    Parameters
    ----------
    sc : cosim.scenario.Scenario
        The scenario.
    res : cosim.master.Result
        Its result.

    Returns
    -------
    dict
        ``{column: unit}`` (None or "" without one).
    """
    units = dict(zip(res.names, res.units))
    for name in res.names:
        if name.startswith("signal.") and not units.get(name):
            to = sc.signals[name[7:]].to
            if to:
                units[name] = to[0].unit
    return units


# --- listing variables -------------------------------------------------------------------


#: The columns of ``--list``.
LIST_COLUMNS = ("name", "causality", "variability", "type", "unit", "start", "min", "max", "description")
#: The capability flags ``--list`` shows per FMU.
CAPABILITIES = ("needsExecutionTool", "canHandleVariableCommunicationStepSize", "canInterpolateInputs",
                "canBeInstantiatedOnlyOncePerProcess", "canGetAndSetFMUstate", "canSerializeFMUstate")


def _literal(value) -> str:
    """A value as the scenario file writes it (TOML: true/false, quoted strings)."""
    if isinstance(value, bool):
        return "true" if value else "false"
    if isinstance(value, str):
        return '"' + value.replace("\\", "\\\\").replace('"', '\\"') + '"'
    return repr(value)


def _fmu_rows(prefix: str, md, overrides: dict | None = None) -> list[tuple]:
    rows = []
    for v in md.modelVariables:
        dt = v.declaredType
        unit = v.unit or getattr(dt, "unit", None)
        lo = v.min if v.min is not None else getattr(dt, "min", None)
        hi = v.max if v.max is not None else getattr(dt, "max", None)
        start = v.start if v.start is not None else ""
        if overrides and v.name in overrides:
            start = f"{_literal(overrides[v.name])} (scenario; FMU: {start if start != '' else '-'})"
        rows.append((prefix + v.name, v.causality or "local", v.variability or "continuous", v.type, unit or "",
                     str(start), "" if lo in (None, "") else str(lo), "" if hi in (None, "") else str(hi),
                     (v.description or "").strip()))
    return rows


def capabilities(name: str, md) -> str:
    """One line: an FMU's FMI version, kind and capability flags.

    Parameters
    ----------
    name : str
        What to call it (instance or file).
    md : fmpy.model_description.ModelDescription
        Its model description.

    Returns
    -------
    str
        ``capabilities of NAME: FMI 2.0 co-simulation and model exchange (5 continuous
        states, 4 event indicators); needsExecutionTool=false, ...`` (the flags of
        the co-simulation interface).
    """
    cs, me = md.coSimulation, md.modelExchange
    kinds = " and ".join(k for k, i in (("co-simulation", cs), ("model exchange", me)) if i is not None) or \
        "no interface"
    if me is not None:
        kinds += f" ({md.numberOfContinuousStates} continuous states, {md.numberOfEventIndicators} event indicators)"
    if cs is None:
        return f"capabilities of {name}: FMI {md.fmiVersion} {kinds}"
    flags = ", ".join(f"{f}={'true' if getattr(cs, f, False) else 'false'}" for f in CAPABILITIES)
    return f"capabilities of {name}: FMI {md.fmiVersion} {kinds}; {flags}"


def list_variables(source: str, overrides: dict | None = None, backend: str | None = None,
                   flags: list | None = None, fmi_version: int | None = None) -> list[tuple]:
    """The variables of an FMU, a built-in FMU name, a scenario or a system file.

    Parameters
    ----------
    source : str
        An ``.fmu`` file, a built-in name (``EHA``, ``QFT_N``, ``QFT_FTC``), a
        scenario ``.toml`` or a system (``.ssp``, ``.ssd``, OSP ``.xml``).
    overrides : dict, optional
        ``--set`` overrides of a scenario.
    backend : str, optional
        Backend of built-in FMUs.
    flags : list, optional
        Receives one ``capabilities`` line per FMU.
    fmi_version : int, optional
        FMI version of a built-in FMU name, or of every built-in FMU of a scenario
        (``--fmi-version``); None: 2, or a scenario's ``fmi_version`` keys.

    Returns
    -------
    list of tuple
        ``LIST_COLUMNS`` rows; a scenario's or system's variables are named
        ``instance.variable`` and a scenario's signals ``signal.<name>`` (causality
        "signal", the unit of the first input they drive), and values the scenario
        sets are shown in the start column (``value (scenario; FMU: its start)``).

    Raises
    ------
    ScenarioError
        An unknown file or name, or a malformed scenario.
    """
    flags = [] if flags is None else flags
    p = Path(source)
    if p.suffix == ".toml":
        overrides = {**(overrides or {}), **fmi_version_overrides(p, overrides, fmi_version)}
        return _scenario_rows(load(p, overrides, backend=backend), flags)
    from fmpy import read_model_description

    from .scenario import resolve_source

    if p.suffix.lower() in SSP_SUFFIXES:
        return _system_rows(source, flags)
    try:
        fpath = resolve_source(source, Path.cwd(), backend=backend, fmi_version=fmi_version or 2)
        md = read_model_description(str(fpath), validate=False)
    except Exception as e:
        raise ScenarioError(f"--list {source}: {str(e).splitlines()[0] if str(e) else type(e).__name__}") from None
    flags.append(capabilities(fpath.name, md))
    return _fmu_rows("", md)


def fmi_version_overrides(path, overrides: dict | None, version: int | None) -> dict:
    """The overrides of ``--fmi-version``: ``fmi_version`` of every built-in FMU of a scenario.

    Parameters
    ----------
    path : str or Path
        The scenario file (TOML).
    overrides : dict or None
        Its other overrides.
    version : int or None
        2 or 3; None: no overrides.

    Returns
    -------
    dict
        ``{"fmu.NAME.fmi_version": version}`` per built-in source.

    Raises
    ------
    ScenarioError
        The file is not a TOML scenario or names no built-in FMU.
    """
    if version is None:
        return {}
    p = Path(path)
    if p.suffix.lower() != ".toml":
        raise ScenarioError(f"--fmi-version applies to the built-in FMUs of a TOML scenario; {p.name} is not one")
    out = builtin_overrides(_raw_with(p, overrides), p.resolve().parent, {"fmi_version": version})
    if not out:
        raise ScenarioError(f"{p.name}: --fmi-version {version}: the scenario names no built-in FMU")
    return out


def _scenario_rows(sc, flags: list) -> list[tuple]:
    """``list_variables`` of a loaded scenario: its FMUs' variables, then its signals."""
    rows = []
    for n, cfg in sc.fmus.items():
        rows += _fmu_rows(f"{n}.", cfg.model_description, {**cfg.parameters, **cfg.start})
        flags.append(capabilities(f"{n} ({cfg.path.name})", cfg.model_description))
    for s, scfg in sc.signals.items():
        unit = scfg.to[0].unit if scfg.to else ""
        rows.append((f"signal.{s}", "signal", "continuous", "Real", unit or "", "", "", "",
                     f"{scfg.kind} signal driving {', '.join(v.key for v in scfg.to) or 'nothing'}"))
    return rows


def _system_rows(source: str, flags: list) -> list[tuple]:
    """``list_variables`` of a system file (``.ssp``, ``.ssd``, OSP ``.xml``): each
    component's variables, with the values the system sets."""
    from fmpy import read_model_description

    from .systems import read_system

    names: dict[str, str] = {}
    raw, _ = read_system(Path(source), names)
    flags += [f"component {orig!r} is [fmu.{ident}] in scenarios (names must be identifiers)"
              for orig, ident in names.items() if orig != ident]
    rows = []
    for n, spec in raw.get("fmu", {}).items():
        fpath = Path(spec["source"])
        try:
            md = read_model_description(str(fpath), validate=False)
        except Exception as e:
            raise ScenarioError(f"--list {source}: component {n}: cannot read {fpath.name}: "
                                f"{str(e).splitlines()[0] if str(e) else type(e).__name__}") from None
        rows += _fmu_rows(f"{n}.", md, {**spec.get("parameters", {}), **spec.get("start", {})})
        flags.append(capabilities(f"{n} ({fpath.name})", md))
    return rows


def _print_table(rows: list[tuple], flags: list[str] = ()) -> None:
    head = LIST_COLUMNS
    cols = list(zip(head, *rows))
    widths = [max(len(str(c)) for c in col) for col in cols[:-1]]
    for row in (head, *rows):
        print("  ".join(str(c).ljust(w) for c, w in zip(row[:-1], widths)) + "  " + str(row[-1]))
    for line in flags:
        print(line)


# --- the command line --------------------------------------------------------------------

EXAMPLES = """\
examples:
  python -m cosim.run scenarios/fig10_ftc_leak.toml
      the article's Fig 10 run; results in results/fig10_ftc_leak/
  eha-run scenarios/fig8_ftc_step.toml --stop-time 5 --output-interval 0.01 -o /tmp/fig8
      a shorter run, 100 rows per second in results.csv
  eha-run scenarios/fig8_ftc_step.toml --set fmu.plant.parameters.m_L=150 --backend native
      another load mass, native FMUs
  eha-run scenarios/hold_150mm_leak_sine.toml --real-time
      paced to wall time (simulated s = wall s); the achieved factor is reported
  eha-run EHA --list
      the variables of the built-in plant FMU (also: a .fmu file or a scenario)
  eha-run scenarios/fig10_ftc_leak.toml --export-ssp build/fig10.ssp
      the system as an SSP archive for OMSimulator, libcosim or fmpy; eha-run build/fig10.ssp runs it

exit codes: 0 ok (also when an FMU terminated the run early), 1 a check failed (or
is incomplete: an FMU terminated early), 2 bad scenario or option, 3 FMU failure,
4 a result file could not be written, 130 interrupted (SIGINT/SIGTERM)
"""


def _positive(text: str) -> float:
    try:
        v = float(text)
    except ValueError:
        raise argparse.ArgumentTypeError(f"expected a number, got {text!r}") from None
    if not (np.isfinite(v) and v > 0):
        raise argparse.ArgumentTypeError(f"must be a finite number > 0, got {text!r}")
    return v


def build_parser() -> argparse.ArgumentParser:
    """The argument parser of ``cosim.run``.

    Returns
    -------
    argparse.ArgumentParser
        Its ``--help`` lists every option with examples and the exit codes.
    """
    parser = CommandParser(
        prog="python -m cosim.run",
        description="Run an FMI 2.0 or 3.0 co-simulation scenario (TOML) and write results.csv, summary.json,\n"
                    "PNG plots and report.html (the run on one self-contained page); or list the variables\n"
                    "of an FMU or a scenario (--list).",
        epilog=EXAMPLES, formatter_class=argparse.RawDescriptionHelpFormatter,
    )
    parser.add_argument("scenario", help="scenario file (.toml); with --list also an .fmu file or a built-in "
                                         "FMU name (EHA, QFT_N, QFT_FTC)")
    parser.add_argument("-o", "--output", metavar="DIR", help="output directory (overrides [output] directory)")
    parser.add_argument("-q", "--quiet", action="store_true",
                        help="no progress bars and no summary line (errors still go to stderr)")
    parser.add_argument("--set", dest="sets", metavar="KEY=VALUE", action="append", default=[],
                        help="override a dotted key of the scenario, VALUE in TOML syntax "
                             "(e.g. fmu.plant.parameters.m_L=150); repeatable")
    parser.add_argument("--stop-time", type=float, metavar="S", help="stop time [s] (experiment.stop_time)")
    parser.add_argument("--step-size", type=_positive, metavar="S",
                        help="communication step [s] (experiment.step_size)")
    parser.add_argument("--output-interval", type=_positive, metavar="S",
                        help="record every S seconds, a whole multiple of the step (checks use every step)")
    parser.add_argument("--real-time", nargs="?", type=_positive, const=1.0, metavar="FACTOR",
                        help="pace the stepping loop to wall time: FACTOR simulated seconds per wall second "
                             "(default 1); the achieved factor is reported")
    parser.add_argument("--backend", choices=("python", "native"),
                        help="backend of every built-in FMU source (default: the scenario's, else python)")
    parser.add_argument("--fmi-version", type=int, choices=FMI_VERSIONS,
                        help="FMI version of every built-in FMU source (3: FMI 3.0, from the native backend; "
                             "default: each [fmu.NAME] fmi_version, else 2)")
    parser.add_argument("--no-report", action="store_true",
                        help="do not write report.html (the self-contained HTML report beside summary.json)")
    parser.add_argument("--list", action="store_true",
                        help="list the variables (name, causality, variability, type, unit, start, min, max, "
                             "description) of an FMU, scenario or system, and each FMU's capability flags, and exit")
    parser.add_argument("--show-plan", action="store_true",
                        help="print the run plan (units in stepping order, their calls and inputs, value slots, "
                             "recording, events) and exit; no FMU is instantiated")
    parser.add_argument("--export-ssp", metavar="FILE.ssp",
                        help="write the scenario as an SSP 1.0 archive (FMUs, connections, parameters, the "
                             "signals as a signal table FMU; native FMUs unless --backend python) and exit")
    parser.add_argument("--strict", action="store_true",
                        help="with --export-ssp: refuse a scenario with parts an SSP cannot hold (events, checks, "
                             "signals other than tables, a stepping order) instead of a warning line for each")
    return parser


def main(argv: list[str] | None = None) -> int:
    """The command line.

    Parameters
    ----------
    argv : list of str, optional
        Arguments (default ``sys.argv[1:]``).

    Returns
    -------
    int
        The exit code (see the module docstring).
    """
    parser = build_parser()
    try:
        args = parser.parse_args(argv)
    except SystemExit as e:
        return int(e.code or 0)
    t_start = _T_START if argv is None else time.perf_counter()
    try:
        overrides = _overrides(args)
        if _inspect(args, overrides):
            return 0
        settle()  # the run handles signals from here on
        summary = run_file(args.scenario, output=args.output, quiet=args.quiet, overrides=overrides,
                           backend=args.backend, real_time=args.real_time,
                           output_interval=args.output_interval, t_start=t_start,
                           report=not args.no_report)
    except (ScenarioError, KernelBuildError) as e:
        print(f"error: {e}{_fmu_hint(args)}", file=sys.stderr)
        return EXIT_BAD_SCENARIO
    except _output.OutputError as e:
        print(f"error: {e}", file=sys.stderr)
        return EXIT_WRITE_FAILED
    except Interrupted as e:
        print(f"error: {e}", file=sys.stderr)
        return EXIT["interrupted"]
    except KeyboardInterrupt:
        print("interrupted", file=sys.stderr)
        return EXIT["interrupted"]
    _print_outcome(summary, args.quiet)
    return exit_code(summary)


def _overrides(args) -> dict:
    """The dotted overrides of ``--set``, ``--stop-time`` and ``--step-size``."""
    overrides = dict(parse_override(s) for s in args.sets)
    if args.stop_time is not None:
        overrides["experiment.stop_time"] = args.stop_time
    if args.step_size is not None:
        overrides["experiment.step_size"] = args.step_size
    return overrides


def _inspect(args, overrides: dict) -> bool:
    """Print what ``--list``, ``--show-plan`` or ``--export-ssp`` asks for; whether one did.
    Past ``--list`` (which takes the version itself), ``overrides`` gains those of
    ``--fmi-version``."""
    if args.list:
        flags: list[str] = []
        _print_table(list_variables(args.scenario, overrides, args.backend, flags, args.fmi_version), flags)
        return True
    overrides.update(fmi_version_overrides(args.scenario, overrides, args.fmi_version))
    if args.show_plan:
        from .plan import make_plan

        if args.output_interval is not None:
            overrides["output.interval"] = args.output_interval
        print(make_plan(load(args.scenario, overrides, backend=args.backend)).show())
        return True
    if args.export_ssp:
        from .ssp import export_ssp

        print(export_ssp(args.scenario, args.export_ssp, overrides, backend=args.backend or "auto",
                         strict=args.strict))
        return True
    return False


def _print_outcome(summary: dict, quiet: bool) -> None:
    """The closing lines of a run: its summary and folder (not under ``--quiet``), and
    on stderr why it stopped early or the FMU error."""
    if not quiet:
        print(_summary_line(summary))
        print(f"results in {summary['output_directory']}")
    if summary["status"] == "interrupted":
        print(f"{summary['scenario']}: {summary['error']}; partial results in {summary['output_directory']}",
              file=sys.stderr)
    elif summary["error"]:  # an error is not chatter: also under --quiet
        print(f"FMU error: {summary['error']}", file=sys.stderr)


def exit_code(summary: dict) -> int:
    """The exit code of a run's summary: ``EXIT`` of its status; 1 for a run an FMU
    terminated early that has checks (incomplete, so none passed).

    Parameters
    ----------
    summary : dict
        The summary ``run_file`` returned.

    Returns
    -------
    int
        The exit code.
    """
    if summary["status"] == "terminated" and summary["checks"]:
        return EXIT["check_failed"]
    return EXIT[summary["status"]]


def _fmu_hint(args) -> str:
    """The hint for an FMU given where a scenario is expected."""
    if args.list or not args.scenario.lower().endswith(".fmu"):
        return ""
    return f"; an FMU is not a scenario: eha-run {args.scenario} --list lists its variables"


def _summary_line(summary: dict) -> str:
    m = summary["metrics"]
    display = summary.get("display_units", {})
    ex = summary["experiment"]
    line = [f"{summary['scenario']}: {summary['status']}"]
    if summary.get("terminated"):
        line[0] += f" by {summary['terminated']['fmu']} at t = {summary['terminated']['time']:.12g} s"
    for c in summary["checks"]:
        du, f = _output.display_scale(c.get("unit") or None, display)
        v = c.get("max_violation")
        viol = f"{v * f:.3f} {du}".rstrip() if v is not None else "n/a"
        if c["status"] == "incomplete":
            reached = c.get("time_reached")
            at = f"{reached:.6g} s" if reached is not None else "the start"
            line.append(f"{c['name']} INCOMPLETE (stopped at {at} of {ex['stop_time']:.6g} s; "
                        f"max violation so far {viol})")
        else:
            line.append(f"{c['name']} {'passed' if c['passed'] else 'FAILED'} (max violation {viol})")
    rtf = m.get("real_time_factor")
    wall = f"{m['wall_time_s']:.2f} s wall"
    if rtf:
        target = m.get("real_time_target")
        wall += f", real-time factor {rtf:.3g}" + (f" (target {target:g})" if target else "")
    line.append(wall)
    return "; ".join(line)


def cli() -> None:
    """The console script (``eha-run``, ``python -m cosim.run``): ``main``, then the
    process ends at once (``cosim.process.finish``)."""
    from .process import finish

    finish(main())


if __name__ == "__main__":
    cli()
