"""Robustness sweeps: many runs of one scenario over grids and samples of its inputs.

    python -m cosim.sweep scenarios/fig11_ftc_sweep.toml [--output DIR] [--workers N]
        [--scheduler ADDRESS | --dask-local] [--limit N] [--timeout S] [--retries N]
        [--rerun-failed] [--backend native|python] [--keep-runs] [--list] [--quiet]
    python -m cosim.sweep show DIR RUN_ID [--plot [PNG]] [--csv CSV]

The sweep file format (base scenario, ``[set]``, ``[dimension.NAME]`` grids, ranges
with levels, seeded ``lhs``/``random`` samples, and how they combine) is documented in
``cosim.sweep.spec``; the table, summary and figure options in ``cosim.sweep.report``;
execution in ``cosim.sweep.execute`` (a run, resuming), ``cosim.sweep.pool`` (the local
process pool) and ``cosim.sweep.dask_exec`` (dask.distributed).

Results directory (default ``results/<sweep name>``)::

    sweep.json                 the expanded sweep: base, dimensions, every run's values
    runs.sqlite                the run ledger: every run's parameters, status, attempts,
                               error, timings and the master's summary (cosim.sweep.ledger)
    traces/part-<n>.parquet    every run's traces at the sweep's trace_interval, one row
                               group per run, zstd (cosim.sweep.dataset)
    runs/<run_id>/             a run's own folder while it runs and until its traces are
                               in the dataset (its rows at the trace interval in
                               results.arrow, read back; its report.html only where it
                               may rank among the worst runs, cosim.sweep.ranking);
                               kept for runs that errored, its report and summary for the
                               worst runs the summary lists, and whole for every run with
                               --keep-runs (the full-resolution outputs, results.csv)
    runs.csv, runs.parquet     one row per run (parameters, status, checks, metrics),
                               exported from the ledger
    summary.json               counts passed/failed/errored, maxima, the worst runs
    report.html                the summary, worst runs (linked to their reports), figures
                               and the sortable table of runs, in one self-contained page
    responses.png              all runs overlaid, one panel per [[figure.panel]]
                               (named by the sweep file's figure_name)
    worst_vs_parameters.png    the worst-metric column against each dimension
    scatter_<column>.png       further columns against each dimension ([figure] scatter)

Every table and summary file is written to a temporary file and renamed into place.
Rerunning the same command resumes (from the ledger): finished runs are kept, runs that were
interrupted or never started run; ``--rerun-failed`` also runs again those that failed
their checks or errored. A changed dimension value or base scenario makes new runs;
runs no longer in the sweep stay in the ledger and are not in the table. A results
directory of an earlier eha-sweep (a ``sweep_run.json`` per run folder, no ledger) is
taken over: its finished runs go into the ledger and the dataset (and their folders,
unless ``--keep-runs``) and the sweep resumes.
Ctrl-C (or SIGTERM) stops the running runs, records them as interrupted and writes
the table and summary of what is there; further signals are recorded (``signals`` in
the summary) and ignored until they are written (``cosim.sweep.signals``). A full
disk stops the sweep the same way, with the run that found it left unfinished, so
that the rerun runs it again. Exit status: 0 when every run passed its checks, 1
when some run failed or errored, 2 on bad input, 4 when a result file cannot be
written (one line naming it), 130 when interrupted.
"""
from __future__ import annotations

import sys
from pathlib import Path

from . import signals as sweep_signals

if __name__ == "__main__" or Path(sys.argv[0] if sys.argv else "").name == "eha-sweep":
    sweep_signals.guard_start()  # the command: a signal while the modules below import ends it at once

import argparse  # noqa: E402 - after the guard
import array  # noqa: E402
import contextlib  # noqa: E402
import json  # noqa: E402
import os  # noqa: E402
import shutil  # noqa: E402
import signal  # noqa: E402
import time  # noqa: E402

from model.cli import CommandParser  # noqa: E402
from model.sampling import unit_design  # noqa: E402

from ..output import RESULTS_ARROW, RESULTS_CSV  # noqa: E402
from .dask_exec import FILES_KEY, TRACES_KEY, write_files  # noqa: E402
from .dispatch import run_tasks  # noqa: E402
from .execute import (  # noqa: E402
    DEFAULT_RUNNER,
    MARKER,
    StorageFull,
    Tally,
    Tasks,
    check_runner,
    default_workers,
    file_digest,
    make_task,
)
from .ledger import TRACED  # noqa: E402
from .pool import check_base, early_pool, in_server, start_server  # noqa: E402
from .ranking import WorstRuns  # noqa: E402
from .report import (  # noqa: E402
    OutputError,
    atomic_write,
    collect,
    load_series,
    load_summary,
    plot_responses,
    plot_scatters,
    summarize,
    write_summary,
    write_table,
)
from .signals import EXIT_INTERRUPTED, Interruption  # noqa: E402
from .spec import SweepError, SweepSpec, canonical_json, load_sweep  # noqa: E402

#: The sweep's HTML report (``cosim.html_report``), beside summary.json.
REPORT = "report.html"

__all__ = ["REPORT", "run_sweep", "backend_overrides", "main", "SweepError", "OutputError"]


def _plan(spec: SweepSpec) -> dict:
    """sweep.json's fields but its runs."""
    return {
        "name": spec.name,
        "sweep_file": spec.path.name,
        "base": spec.base.name,
        "set": spec.constants,
        "dimensions": [
            {
                "name": d.name,
                "targets": list(d.targets),
                "values": None if d.values is None else list(d.values),
                "range": None if d.bounds is None else list(d.bounds),
                "sampled": d.sampled,
            }
            for d in spec.dimensions
        ],
        "sample": {"method": spec.method, "n": spec.n_samples, "seed": spec.seed, "pairing": spec.pairing}
        if spec.sampled_dimensions
        else None,
    }


def _write_plan(fh, spec: SweepSpec, runs) -> None:
    """sweep.json: the plan indented, one line per run, written run by run (json's
    indenting encoder is pure Python: some 100 us a run, a second at 1e4 runs)."""
    head = json.dumps(_plan(spec), indent=1)
    if not len(runs):
        fh.write(head[:-2] + ',\n "runs": []\n}')
        return
    fh.write(f'{head[:-2]},\n "runs": [\n  ')
    for i, r in enumerate(runs):
        fh.write((",\n  " if i else "") + json.dumps({"index": r.index, "run_id": r.run_id, "values": r.values}))
    fh.write("\n ]\n}")


def _validate_base(spec: SweepSpec, task: dict, local: bool):
    """Load the base scenario with one run's overrides (every run sets the same keys),
    so that a bad target fails once, with the master's one-line message naming the run;
    it also builds the built-in FMUs once before parallel runs would race to build them.
    A ``local`` sweep loads it in a process forked from its pool's forkserver
    (``cosim.sweep.pool.check_base``: what the pool needs of it, its FMU files), else
    here (the scenario, which the Dask workers' warm children read)."""
    if local:
        checked = in_server(DEFAULT_RUNNER, check_base, str(spec.base), dict(task["overrides"]))
        if checked.error is not None:
            raise SweepError(f"{spec.path.name}: run {task['run_id']}: {checked.error}")
        return checked
    from ..scenario import ScenarioError, load

    try:
        return load(spec.base, overrides=dict(task["overrides"]))
    except ScenarioError as exc:
        raise SweepError(f"{spec.path.name}: run {task['run_id']}: {exc}") from None


def backend_overrides(spec: SweepSpec, backend: str | None, fmi_version: int | None = None) -> dict:
    """The overrides that make every built-in FMU of the base scenario use ``backend``
    (and ``fmi_version``).

    Parameters
    ----------
    spec : SweepSpec
        The sweep.
    backend : str or None
        "python" or "native"; None: no overrides.
    fmi_version : int or None
        2 or 3; None: no overrides.

    Returns
    -------
    dict
        ``{"fmu.<name>.backend": backend, "fmu.<name>.fmi_version": fmi_version}`` (those
        given) for each ``[fmu.<name>]`` whose ``source`` (after the sweep's ``[set]``)
        names a built-in FMU rather than a file.
    """
    keys = {k: v for k, v in (("backend", backend), ("fmi_version", fmi_version)) if v is not None}
    if not keys:
        return {}
    from fmu_build.catalog import BACKENDS

    from ..scenario import FMI_VERSIONS

    if fmi_version is not None and fmi_version not in FMI_VERSIONS:
        raise SweepError(f"--fmi-version {fmi_version!r}: expected one of {', '.join(map(str, FMI_VERSIONS))}")
    if backend is not None and backend not in BACKENDS:
        raise SweepError(f"--backend {backend!r}: expected one of {', '.join(BACKENDS)}")
    from ..scenario import read_toml

    raw = read_toml(spec.base, error=SweepError)
    out = {}
    for name, table in (raw.get("fmu") or {}).items():
        source = spec.constants.get(f"fmu.{name}.source", (table or {}).get("source"))
        if not isinstance(source, str):
            continue
        builtin = not source.endswith(".fmu") and "/" not in source and "\\" not in source and not (
            spec.base.parent / source).exists()
        if builtin:
            out.update({f"fmu.{name}.{k}": v for k, v in keys.items()})
    return out


def run_sweep(
    sweep,
    output=None,
    workers: int | None = None,
    scheduler: str | None = None,
    dask_local: bool = False,
    runner: str = DEFAULT_RUNNER,
    limit: int | None = None,
    timeout: float | None = None,
    progress: bool | None = None,
    figures: bool = True,
    rerun_failed: bool = False,
    retries: int = 0,
    backend: str | None = None,
    keep_runs: bool = False,
    fmi_version: int | None = None,
) -> dict:
    """Run (or resume) a sweep and write its table, summary and figures.

    Parameters
    ----------
    sweep : str, Path or SweepSpec
        The sweep file or its parsed form.
    output : str or Path, optional
        Results directory (default ``results/<name>`` under the working directory).
    workers : int, optional
        Local processes (default all cores); with ``dask_local`` the cluster's workers.
    scheduler : str, optional
        Address of a running dask.distributed scheduler.
    dask_local : bool
        Run on a dask LocalCluster.
    runner : str
        ``"module:function"`` or ``"file.py:function"`` with the signature of
        ``cosim.run.run_file`` (tests inject one); imported here first (but for the
        default), so that a bad one is one error before any run.
    limit : int, optional
        Only the first ``limit`` runs (in index order).
    timeout : float, optional
        Seconds [s] after which a run is killed and recorded as an error.
    progress : bool, optional
        Progress bar (default: when stderr is a terminal).
    figures : bool
        Draw the figures.
    rerun_failed : bool
        Run again the runs that failed their checks or errored in an earlier
        invocation (by default every finished run is kept; interrupted runs always
        run again).
    retries : int
        Further attempts of a run whose process dies without a result, after which it
        is recorded as an error (and kept, so that a poison run cannot loop).
    backend : str, optional
        "python" or "native": the backend of every built-in FMU of the base scenario.
    keep_runs : bool
        Keep every run's folder with the master's full-resolution outputs (by default
        a run's folder goes once its traces are in the trace dataset; the folders of
        runs that errored or were interrupted stay).
    fmi_version : int, optional
        2 or 3: the FMI version of every built-in FMU of the base scenario.

    Returns
    -------
    dict
        The summary (also in ``summary.json``) and ``output``, the results directory.
        Its counts say what this invocation did: ``executed`` (runs started),
        ``attempts`` (processes started, retries included), ``retried``,
        ``stopped`` (runs stopped by Ctrl-C), ``not_started``, ``rerun`` (runs that
        had a result before), ``skipped_finished``; ``run_wall_s`` is the mean wall time
        [s] of a run as the local pool sees it (launch to collected result);
        ``interrupted`` and ``signals`` (the names of the signals received, in order)
        say whether the sweep was told to stop, ``output_error`` why it stopped on a
        full disk. The table, summary and figures are written even when interrupted
        (SIGINT, and SIGTERM under the command line), after which KeyboardInterrupt is
        raised again. Raises SweepError on bad input (a runner that cannot be resolved
        among it, before anything is written) and OutputError when a result file
        cannot be written (StorageFull when a run found the disk full: the table and
        summary are written where space is left, the run stays unfinished).

    Examples
    --------
    Two loads on a short Fig 8 step, one worker:

    >>> import tempfile
    >>> from pathlib import Path
    >>> from cosim.sweep.cli import run_sweep
    >>> base = Path("scenarios/fig8_ftc_step.toml").resolve().as_posix()
    >>> with tempfile.TemporaryDirectory() as d:
    ...     sweep = Path(d) / "loads.toml"
    ...     _ = sweep.write_text(f'''name = "loads"
    ... base = "{base}"
    ... [set]
    ... "experiment.stop_time" = 0.5
    ... "output.plot" = false
    ... [dimension.m_L]
    ... target = "fmu.plant.parameters.m_L"
    ... values = [0.0, 300.0]
    ... unit = "kg"
    ... ''')
    ...     summary = run_sweep(sweep, Path(d) / "out", workers=1, figures=False)
    ...     "runs.csv" in {p.name for p in (Path(d) / "out").iterdir()}
    True
    >>> summary["runs"], summary["passed"], summary["errored"]
    (2, 2, 0)
    """
    spec = sweep if isinstance(sweep, SweepSpec) else load_sweep(sweep)
    if retries < 0:
        raise SweepError(f"--retries must be >= 0, got {retries}")
    try:
        check_runner(runner)
    except ValueError as exc:
        raise SweepError(str(exc)) from None
    current = Interruption.current()  # the command's, when it runs this sweep
    with contextlib.nullcontext(current) if current is not None else Interruption() as stop:
        return _sweep(spec, stop, output, workers=workers, scheduler=scheduler, dask_local=dask_local,
                      runner=runner, limit=limit, timeout=timeout, progress=progress, figures=figures,
                      rerun_failed=rerun_failed, retries=retries, backend=backend, keep_runs=keep_runs,
                      fmi_version=fmi_version)


class _Store:
    """The sweep's run ledger and trace dataset in results directory ``out``: the
    tasks' bookkeeping, and each finished run's traces collected as it arrives (the
    folders of runs whose traces are written go, but for the worst runs')."""

    def __init__(self, spec, out: Path, keep_runs: bool):
        from .dataset import TraceWriter
        from .ledger import LEDGER, Ledger, LedgerError

        self.out, self.runs_dir, self.keep_runs = out, out / "runs", keep_runs
        try:
            self.runs_dir.mkdir(parents=True, exist_ok=True)
            fresh = not (out / LEDGER).exists()
            self.ledger = Ledger(out / LEDGER)
        except OSError as e:
            what = e if isinstance(e, LedgerError) else f"cannot create {self.runs_dir} ({e.strerror or e})"
            raise OutputError(str(what)) from None
        self.adopt = fresh and any(True for _ in self.runs_dir.glob(f"*/{MARKER}"))
        self.invocation = f"{os.getpid()}-{time.time_ns()}"
        self.writer = TraceWriter(out, self.ledger, spec.trace_interval)
        self.worst, self.held = WorstRuns(spec), set()

    def todo(self, tasks: Tasks, rerun_failed: bool) -> tuple[Tasks, int]:
        """Enter ``tasks`` in the ledger; (the tasks to run, how many of them had a result)."""
        from .ledger import kept

        self.ledger.plan(tasks)
        if self.adopt:
            self._adopt(tasks)
        lost = self._recover()
        results = self.ledger.outcomes()
        picks, previous = array.array("q"), 0
        for k, t in enumerate(tasks):
            rid = t["run_id"]
            if rid in lost or not kept(results.get(rid), t, rerun_failed):
                picks.append(k)
                previous += rid in results
        return tasks.subset(picks), previous

    def _adopt(self, tasks: Tasks) -> None:
        """Record the runs of a results directory of an earlier eha-sweep (a marker file
        per run folder, no ledger) whose markers match their task."""
        for t in tasks:
            try:
                marker = json.loads((Path(t["out_dir"]) / MARKER).read_text(encoding="utf-8"))
            except (OSError, ValueError):
                continue
            if canonical_json(marker.get("overrides")) == canonical_json(t["overrides"]) and marker.get(
                    "base_sha256") == t["base_sha256"] and marker.get("status"):
                self.ledger.record({**t, **marker, "index": t["index"], "values": t["values"]},
                                   load_summary(t["out_dir"]))

    def _recover(self) -> set[str]:
        """Collect the traces of finished runs that have none in the dataset yet (a
        sweep that stopped before writing them); the ids of those whose folder is gone."""
        lost = set()
        for rid in self.ledger.untraced():
            run_dir = self.runs_dir / rid
            series = load_series(run_dir)
            if series is None and not (run_dir / "summary.json").is_file():
                lost.add(rid)
            else:
                self._drop(self.writer.add(rid, run_dir, series))
        return lost

    def add(self, marker: dict) -> None:
        """Collect one finished run's traces (runs of other statuses keep their folder):
        those its marker carries (a Dask worker's, at the trace interval already, which
        ``decimate`` leaves as they are), else those of its results file. The files of a
        Dask run that come with its marker are written to its folder only where they
        stay: with keep_runs, and while it ranks among the worst runs (one that does not
        when it arrives never will)."""
        if marker["status"] in TRACED:
            rid = marker["run_id"]
            run_dir = self.runs_dir / rid
            self.worst.offer(marker, self.ledger.summary(rid))
            if FILES_KEY in marker and (self.keep_runs or rid in self.worst):
                write_files(run_dir, marker[FILES_KEY])
            series = marker[TRACES_KEY] if TRACES_KEY in marker else load_series(run_dir)
            self._drop(self.writer.add(rid, run_dir, series))

    def flush(self) -> None:
        """Write the collected traces and remove their runs' folders (unless keep_runs)."""
        self._drop(self.writer.flush())

    def _drop(self, dirs: list[Path]) -> None:
        """Remove the folders ``dirs`` of runs whose traces are written, and those held
        before for runs no longer among the worst; hold the worst runs' folders, their
        report and summary (the results file goes: its traces are in the dataset)."""
        if self.keep_runs:
            return
        self.held.update(dirs)
        for d in list(self.held):
            if d.name in self.worst:  # its report stays; its results are in the dataset
                for name in (RESULTS_CSV, RESULTS_ARROW):
                    (d / name).unlink(missing_ok=True)
            else:
                shutil.rmtree(d, ignore_errors=True)
                self.held.discard(d)

    def keep_only(self, worst: set[str]) -> None:
        """Remove the folders held for runs that the summary does not list as worst
        (its ranking covers the runs of earlier invocations too)."""
        for d in [d for d in self.held if d.name not in worst]:
            shutil.rmtree(d, ignore_errors=True)
            self.held.discard(d)

    def close(self) -> None:
        self.ledger.close()


def _tasks(spec, runs, store: _Store, runner, timeout, retries, backend, rerun_failed, fmi_version=None):
    """Write sweep.json, make the tasks and enter them in the ledger; (tasks, those to
    run, how many of those had a result before)."""
    out = store.out
    extra_ov = backend_overrides(spec, backend, fmi_version)
    atomic_write(out / "sweep.json", lambda fh: _write_plan(fh, spec, runs))
    digest, runs_dir, base, ledger = file_digest(spec.base), str(store.runs_dir), str(spec.base), str(store.ledger.path)
    results = "csv" if store.keep_runs else "arrow"

    def make(r) -> dict:
        # a task is made as it is handed to a worker (``Tasks``): the worst runs' bound
        # is the one of that moment; a scratch run writes its report only within it
        t = make_task(r, base, os.path.join(runs_dir, r.run_id), runner, timeout, retries, ledger=ledger,
                      invocation=store.invocation, base_sha256=digest, results=results,
                      trace_interval=spec.trace_interval, rank=store.worst.bound() if results == "arrow" else None)
        if extra_ov:
            t["overrides"] = {**t["overrides"], **extra_ov}
        return t

    tasks = Tasks(runs, make)
    todo, previous = store.todo(tasks, rerun_failed)
    return tasks, todo, previous


def _sampler(runner: str):
    """The design sampler of a local sweep of ``runner`` (``SweepSpec.runs``): a Latin
    hypercube of the default runner's sweep is drawn in a process forked from the
    pool's forkserver (``cosim.sweep.pool.in_server``), which has scipy imported;
    everything else here (numpy's draws, another runner's sweep: its server has no
    scipy) with ``model.sampling.unit_design``."""
    if runner != DEFAULT_RUNNER:
        return unit_design

    def sample(method: str, n: int, d: int, seed):
        if method != "lhs":
            return unit_design(method, n, d, seed)
        return in_server(runner, unit_design, method, n, d, seed)

    return sample


def _prepare(spec, todo, runner, local: bool):
    """Validate the base scenario once with the first run's overrides (SweepError on a
    bad one); what the runs' driver needs of it (``_validate_base``; None for another
    runner than the default)."""
    if runner != DEFAULT_RUNNER or not todo:
        return None
    return _validate_base(spec, todo[0], local)


def _sweep(spec, stop: Interruption, output, *, workers, scheduler, dask_local, runner, limit, timeout, progress,
           figures, rerun_failed, retries, backend, keep_runs, fmi_version=None) -> dict:
    """``run_sweep`` with the signals in ``stop``'s hands: the runs, then the results."""
    if not (scheduler or dask_local):
        # the pool's preloading and preparing run beside the sampling below
        start_server(runner, spec.base, {**spec.constants, **backend_overrides(spec, backend, fmi_version)})
    tally = Tally()
    interrupted, storage, wall = False, None, 0.0
    out = Path(output) if output is not None else Path("results") / spec.name
    runs = spec.run_sequence(_sampler(runner) if not (scheduler or dask_local) else unit_design)
    if limit is not None:
        runs = runs[:limit]
    store = _Store(spec, out, keep_runs)
    pool = None
    try:  # the early pool's workers start while _tasks reads the ledger
        pool = None if scheduler or dask_local else early_pool(runner, workers, len(runs))
        tasks, todo, previous = _tasks(spec, runs, store, runner, timeout, retries, backend, rerun_failed,
                                       fmi_version)
        t0 = time.perf_counter()
        try:
            with stop.armed():  # the first signal stops the runs at once (or starts none)
                scenario = _prepare(spec, todo, runner, not (scheduler or dask_local))
                gen = run_tasks(todo, workers=workers, scheduler=scheduler, dask_local=dask_local,
                                progress=progress, tally=tally, scenario=scenario, pool=pool,
                                traces=(spec.trace_interval, keep_runs))
                try:
                    for marker in gen:
                        with stop.disarmed():  # its traces are collected whole
                            store.add(marker)
                finally:
                    gen.close()
        except KeyboardInterrupt:
            interrupted = True
        except StorageFull as exc:  # a run found the disk full: it stays unfinished
            storage = exc
        wall = time.perf_counter() - t0
    except BaseException:
        store.close()
        if pool is not None:  # run_tasks closes it once it runs
            pool.close()
        raise
    extra = {
        "executed": len(tally.started),
        "attempts": tally.attempts,
        "retried": len(tally.retried),
        "stopped": len(tally.interrupted),
        "not_started": len(todo) - len(tally.started),
        "rerun": previous,
        "skipped_finished": len(tasks) - len(todo),
        "wall_time_s": round(wall, 3),
        "run_wall_s": sum(tally.walls.values()) / len(tally.walls) if tally.walls else None,
        "workers": "dask:" + scheduler if scheduler else (workers or default_workers()),
        "backend": backend,
        "fmi_version": fmi_version,
        "interrupted": interrupted,
    }
    try:
        return _results(spec, stop, runs, store, extra, figures, storage)
    finally:
        store.close()


def _results(spec, stop: Interruption, runs, store: _Store, extra: dict, figures: bool, storage) -> dict:
    """Write the traces collected, the table, figures and summary; then raise what
    ended the sweep early.

    Signals that come meanwhile are recorded only (the writing finishes); the summary
    says whether any came (``interrupted``, ``signals``), written again when one came
    while it was written. Raises ``storage`` (the StorageFull of a run) when given,
    else KeyboardInterrupt when interrupted."""
    from .dataset import TraceReader

    out = store.out
    try:
        store.flush()
        rows = collect(spec, runs, store.ledger)
        write_table(rows, out)
        n_signals = len(stop.received)
        extra.update(interrupted=extra["interrupted"] or bool(n_signals), signals=list(stop.received),
                     output_error=None if storage is None else str(storage))
        summary = summarize(spec, rows, extra=extra)
        store.keep_only({w["run_id"] for w in summary["worst"]})
        if figures and storage is None:
            traces = TraceReader(out, store.ledger.places())
            figs = [plot_responses(spec, rows, traces, out)] + plot_scatters(spec, rows, out)
            summary["figures"] = [p.name for p in figs if p is not None]
        write_summary(out / "summary.json", summary)
        if storage is None:
            from ..html_report import write_sweep_report

            write_sweep_report(out / REPORT, spec, summary, rows, out)
        if len(stop.received) != n_signals:  # a signal while writing: the summary says so
            summary.update(interrupted=True, signals=list(stop.received))
            write_summary(out / "summary.json", summary)
    except OutputError:
        if storage is None:
            raise
        raise storage from None  # the run's full disk is the cause to report
    summary["output"] = str(out)
    if storage is not None:
        raise storage
    if summary["interrupted"]:
        raise KeyboardInterrupt
    return summary


def _print_summary(s: dict) -> None:
    print(
        f"{s['sweep']}: {s['runs']} runs, {s['passed']} passed, {s['failed']} failed, "
        f"{s['errored']} errored, {s['interrupted_runs']} interrupted, {s['missing']} missing "
        f"({s['executed']} executed, {s['skipped_finished']} already done, {s['wall_time_s']:.1f} s)"
    )
    for name, value in s["max"].items():
        print(f"  {name}: min {s['min'][name]:.6g}, max {value:.6g}")
    if s["worst"]:
        key = s["worst_by"]
        w = s["worst"][0]
        params = ", ".join(f"{k}={v:.4g}" if isinstance(v, float) else f"{k}={v}" for k, v in w.items()
                           if k not in ("run_id", "status", key))
        print(f"  worst {key}: {w[key]:.6g} in run {w['run_id']} ({w['status']}; {params})")
    for e in s["errors"][:5]:
        print(f"  {e['status']} {e['run_id']}: {e['error']}")
    print(f"  results in {s['output']}")

def main(argv: list[str] | None = None) -> int:
    """The command line ``python -m cosim.sweep``.

    Parameters
    ----------
    argv : list of str, optional
        The arguments (default ``sys.argv[1:]``); ``show DIR RUN_ID [--plot]``
        prints one run of a results directory (``show``).

    Returns
    -------
    int
        0 every run passed, 1 some run failed or errored, 2 bad input, 4 a result
        file could not be written, 130 interrupted.
    """
    argv = sys.argv[1:] if argv is None else argv
    if argv[:1] == ["show"]:
        return show(argv[1:])
    try:
        args = build_parser().parse_args(argv)
    except SystemExit as e:
        return int(e.code or 0)
    problem = _argument_problem(args)
    if problem:
        print(f"error: {problem}", file=sys.stderr)
        return 2
    # SIGTERM ends a sweep as Ctrl-C does; from the first signal on, the others are
    # recorded and ignored until the table and summary are written
    with Interruption((signal.SIGINT, signal.SIGTERM), notify=True) as stop:
        return _command(args, stop)


class _Choices:
    """The allowed values of an option, read from the module that defines them (``name``
    in ``module``) when argparse first asks for them (the option given, ``--help``, a
    usage error; the options name a ``metavar``, else argparse lists the values as each
    option is added): the command parses its arguments without importing the scenario
    machinery, some 0.4 s of the time before a sweep's first run."""

    def __init__(self, module: str, name: str):
        self.module, self.name = module, name

    def _values(self) -> tuple:
        import importlib

        return tuple(getattr(importlib.import_module(self.module), self.name))

    def __contains__(self, value) -> bool:
        return value in self._values()

    def __iter__(self):
        return iter(self._values())


def build_parser() -> argparse.ArgumentParser:
    """The argument parser of ``eha-sweep``.

    Returns
    -------
    argparse.ArgumentParser
        Its ``--help`` lists every option with examples and the exit codes.
    """
    ap = CommandParser(
        prog="python -m cosim.sweep", description=__doc__.split("\n\n")[0],
        formatter_class=argparse.RawDescriptionHelpFormatter,
        epilog="""examples:
  eha-sweep scenarios/fig11_ftc_sweep.toml
      the article's Fig 11 sweep of G_FTC (243 runs) on all cores; rerunning resumes
  eha-sweep scenarios/fig11_ftc_sweep.toml --backend native -j 2
      the same on native FMUs, two worker processes
  eha-sweep scenarios/fig11_normal_sweep.toml --rerun-failed --retries 2
      run again what failed or errored; a run whose process dies is tried twice more
  eha-sweep scenarios/fig11_ftc_sweep.toml --scheduler tcp://127.0.0.1:8786 --timeout 60
      on a Dask cluster, each run killed after 60 s
  eha-sweep scenarios/fig11_ftc_sweep.toml --list
      print the runs and exit

exit codes: 0 every run passed, 1 some run failed or errored, 2 bad input,
4 a result file could not be written, 130 interrupted (SIGINT/SIGTERM)
""")
    ap.add_argument("sweep", help="sweep file (TOML)")
    ap.add_argument("--output", "-o", help="results directory (default results/<sweep name>)")
    ap.add_argument("--workers", "-j", type=int, help="parallel processes (default: all cores)")
    ap.add_argument("--scheduler", metavar="ADDRESS", help="dask.distributed scheduler, e.g. tcp://host:8786")
    ap.add_argument("--dask-local", action="store_true", help="run on a dask LocalCluster (--workers processes)")
    ap.add_argument("--limit", type=int, help="only the first N runs")
    ap.add_argument("--timeout", type=float, help="seconds after which a run is killed and recorded as an error")
    ap.add_argument("--rerun-failed", action="store_true",
                    help="run again the runs that failed or errored before (default: keep every finished run)")
    ap.add_argument("--retries", type=int, default=0, metavar="N",
                    help="run again a run whose process dies up to N times, then record it as an error "
                         "(default %(default)s)")
    ap.add_argument("--backend", choices=_Choices("fmu_build.catalog", "BACKENDS"), metavar="BACKEND",
                    help="backend of every built-in FMU: %(choices)s (default: the scenario's)")
    ap.add_argument("--fmi-version", type=int, choices=_Choices("cosim.scenario", "FMI_VERSIONS"), metavar="N",
                    help="FMI version of every built-in FMU: %(choices)s (3 from the native backend; default: the "
                         "scenario's)")
    ap.add_argument("--runner", default=DEFAULT_RUNNER, metavar="MODULE:FUNCTION",
                    help="function called per run with run_file's signature (default %(default)s)")
    ap.add_argument("--keep-runs", action="store_true",
                    help="keep every run's folder with its full-resolution outputs (default: the trace dataset only)")
    ap.add_argument("--list", action="store_true", help="print the runs and exit")
    ap.add_argument("--no-figures", action="store_true", help="skip the figures")
    ap.add_argument("--quiet", "-q", action="store_true", help="no progress bar")
    return ap


def _argument_problem(args) -> str | None:
    """What is wrong with the parsed arguments' values, in one line; None if nothing."""
    for name in ("workers", "limit"):
        v = getattr(args, name)
        if v is not None and v < 1:
            return f"--{name} must be >= 1, got {v}"
    if args.retries < 0:
        return f"--retries must be >= 0, got {args.retries}"
    if args.scheduler and args.dask_local:
        return "give --scheduler or --dask-local, not both"
    return None


def _command(args, stop: Interruption) -> int:
    """``main`` after the arguments are checked; the exit status."""
    try:
        spec = load_sweep(args.sweep)
        if args.list:
            runs = spec.runs()[: args.limit]
            for r in runs:
                vals = ", ".join(f"{k}={v:.6g}" if isinstance(v, float) else f"{k}={v}" for k, v in r.values.items())
                print(f"{r.run_id}  {vals}")
            print(f"{len(runs)} runs (of {spec.n_runs()})")
            return 0
        if stop.received:  # while the sweep file was read: nothing has run or been written
            raise KeyboardInterrupt
        summary = run_sweep(
            spec,
            output=args.output,
            workers=args.workers,
            scheduler=args.scheduler,
            dask_local=args.dask_local,
            runner=args.runner,
            limit=args.limit,
            timeout=args.timeout,
            progress=False if args.quiet else None,
            figures=not args.no_figures,
            rerun_failed=args.rerun_failed,
            retries=args.retries,
            backend=args.backend,
            keep_runs=args.keep_runs,
            fmi_version=args.fmi_version,
        )
    except SweepError as exc:
        print(f"error: {exc}", file=sys.stderr)
        return 2
    except OutputError as exc:
        print(f"error: {exc}", file=sys.stderr)
        return 4
    except KeyboardInterrupt:
        print("interrupted: finished runs are kept; rerun the same command to resume", file=sys.stderr)
        return EXIT_INTERRUPTED
    _print_summary(summary)
    return 0 if summary["passed"] == summary["runs"] else 1


def show(argv: list[str]) -> int:
    """``eha-sweep show DIR RUN_ID [--plot [PNG]] [--csv CSV]``: one run of a sweep's
    results directory, read back from its ledger and trace dataset.

    Prints the run's status, error, parameters and its traces' extent; ``--plot``
    draws each traced variable against time (to PNG, default ``DIR/<RUN_ID>.png``),
    ``--csv`` writes the traces.

    Parameters
    ----------
    argv : list of str
        The arguments after ``show``.

    Returns
    -------
    int
        0 shown, 2 no such directory or run (one line), 4 a file could not be written.
    """
    ap = CommandParser(prog="eha-sweep show", description=show.__doc__.split("\n\n")[0])
    ap.add_argument("directory", help="a sweep's results directory")
    ap.add_argument("run_id", help="the run (its id, or its index)")
    ap.add_argument("--plot", nargs="?", const="", metavar="PNG", help="draw the traces (default DIR/RUN_ID.png)")
    ap.add_argument("--csv", metavar="CSV", help="write the traces as CSV")
    try:
        args = ap.parse_args(argv)
    except SystemExit as e:
        return int(e.code or 0)
    from .show import ShowError, show_run

    try:
        for line in show_run(args.directory, args.run_id, plot=args.plot, csv=args.csv):
            print(line)
    except ShowError as exc:
        print(f"error: {exc}", file=sys.stderr)
        return 2
    except OutputError as exc:
        print(f"error: {exc}", file=sys.stderr)
        return 4
    return 0


def cli() -> None:
    """The console script (``eha-sweep``, ``python -m cosim.sweep``): ``main``, then the
    process ends at once (``cosim.process.finish``)."""
    from ..process import finish

    code = main()
    sweep_signals.release_start()  # ending: a late signal has nothing left to stop
    finish(code)


if __name__ == "__main__":
    cli()
