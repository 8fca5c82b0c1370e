"""Robustness sweeps: many runs of one scenario over grids and samples of its inputs.

    python -m cosim.sweep scenarios/fig11_ftc_sweep.toml [--output DIR] [--workers N]
        [--scheduler ADDRESS | --dask-local] [--limit N] [--timeout S] [--retries N]
        [--rerun-failed] [--backend native|python] [--list] [--quiet]

The sweep file format (base scenario, ``[set]``, ``[dimension.NAME]`` grids, ranges
with levels, seeded ``lhs``/``random`` samples, and how they combine) is documented in
``cosim.sweep.spec``; the table, summary and figure options in ``cosim.sweep.report``;
execution (one process per run, local pool or dask.distributed, resuming) in
``cosim.sweep.execute``.

Results directory (default ``results/<sweep name>``)::

    sweep.json                 the expanded sweep: base, dimensions, every run's values
    runs/<run_id>/             the master's outputs of one run + sweep_run.json
    runs.csv, runs.parquet     one row per run (parameters, status, checks, metrics)
    summary.json               counts passed/failed/errored, maxima, the worst runs
    report.html                the summary, worst runs (linked to their reports), figures
                               and the sortable table of runs, in one self-contained page
    responses.png              all runs overlaid, one panel per [[figure.panel]]
                               (named by the sweep file's figure_name)
    worst_vs_parameters.png    the worst-metric column against each dimension
    scatter_<column>.png       further columns against each dimension ([figure] scatter)

Every table and summary file is written to a temporary file and renamed into place.
Rerunning the same command resumes: finished runs are kept, runs that were
interrupted or never started run; ``--rerun-failed`` also runs again those that failed
their checks or errored. A changed dimension value or base scenario makes new runs;
directories of runs no longer in the sweep are left alone and are not in the table.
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
import contextlib  # noqa: E402
import json  # noqa: E402
import os  # noqa: E402
import signal  # noqa: E402
import time  # noqa: E402

from .execute import (  # noqa: E402
    DEFAULT_RUNNER,
    Launchers,
    StorageFull,
    Tally,
    check_runner,
    default_workers,
    is_done,
    make_task,
    read_marker,
    run_tasks,
)
from .report import (  # noqa: E402
    OutputError,
    atomic_write,
    collect,
    plot_responses,
    plot_scatters,
    summarize,
    write_summary,
    write_table,
)
from .signals import EXIT_INTERRUPTED, Interruption  # noqa: E402
from .spec import SweepError, SweepSpec, load_sweep  # noqa: E402

try:
    from fmu_build.builtin import BACKENDS
except ImportError:  # until the native backend is merged: the contract's names
    BACKENDS = ("python", "native")

#: The sweep's HTML report (``cosim.html_report``), beside summary.json.
REPORT = "report.html"

__all__ = ["REPORT", "run_sweep", "backend_overrides", "main", "SweepError", "OutputError"]


def _plan(spec: SweepSpec, runs) -> dict:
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
        "runs": [{"index": r.index, "run_id": r.run_id, "values": r.values} for r in runs],
    }


def _validate_base(spec: SweepSpec, overrides: dict) -> None:
    """Load the base scenario with one run's overrides in this process (every run sets
    the same keys), so that a bad target fails once, with the master's one-line message;
    it also builds the built-in FMUs once before parallel runs would race to build them.
    (Local sweeps of the default runner have their launchers do this instead.)"""
    from ..scenario import ScenarioError, load

    try:
        load(spec.base, overrides=dict(overrides))
    except ScenarioError as exc:
        raise SweepError(f"{spec.path.name}: {exc}") from None


def backend_overrides(spec: SweepSpec, backend: str | None) -> dict:
    """The overrides that make every built-in FMU of the base scenario use ``backend``.

    Parameters
    ----------
    spec : SweepSpec
        The sweep.
    backend : str or None
        "python" or "native"; None: no overrides.

    Returns
    -------
    dict
        ``{"fmu.<name>.backend": backend}`` for each ``[fmu.<name>]`` whose ``source``
        (after the sweep's ``[set]``) names a built-in FMU rather than a file.
    """
    if backend is None:
        return {}
    if backend not in BACKENDS:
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
            out[f"fmu.{name}.backend"] = backend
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
                      rerun_failed=rerun_failed, retries=retries, backend=backend)


def _tasks(spec, runs, out: Path, runner, timeout, retries, backend, rerun_failed):
    """Write sweep.json and make the tasks; (tasks, those to run, how many of those had
    a result before)."""
    runs_dir = out / "runs"
    try:
        runs_dir.mkdir(parents=True, exist_ok=True)
    except OSError as e:
        raise OutputError(f"cannot create {runs_dir} ({e.strerror or e})") from None
    extra_ov = backend_overrides(spec, backend)
    plan = json.dumps(_plan(spec, runs), indent=1)
    atomic_write(out / "sweep.json", lambda fh: fh.write(plan))
    tasks = [make_task(r, spec.base, runs_dir / r.run_id, runner, timeout, retries) for r in runs]
    for t in tasks:
        t["overrides"] = {**t["overrides"], **extra_ov}
    todo = [t for t in tasks if not is_done(t, rerun_failed)]
    previous = sum(1 for t in todo if read_marker(t["out_dir"]) is not None)
    return tasks, todo, previous


def _prepare(spec, todo, runner, launchers) -> None:
    """Validate the base scenario once with the first run's overrides (and have the
    launchers of the default runner prepare it); SweepError on a bad one."""
    if runner != DEFAULT_RUNNER or not todo:
        return
    first = todo[0]
    if launchers is not None and hasattr(os, "fork"):
        error = launchers.prepare(first["base"], first["overrides"])
        if error:
            raise SweepError(f"{spec.path.name}: run {first['run_id']}: {error}")
    else:
        _validate_base(spec, first["overrides"])


def _sweep(spec, stop: Interruption, output, *, workers, scheduler, dask_local, runner, limit, timeout, progress,
           figures, rerun_failed, retries, backend) -> dict:
    """``run_sweep`` with the signals in ``stop``'s hands: the runs, then the results."""
    local = not (scheduler or dask_local)
    n_launch = min(workers or default_workers(), limit or spec.n_runs()) if local else 0
    # started first: their preloading overlaps sampling the sweep here
    launchers = Launchers(runner, n_launch) if local else None
    tally = Tally()
    interrupted, storage, wall = False, None, 0.0
    try:
        out = Path(output) if output is not None else Path("results") / spec.name
        runs = spec.runs()
        if limit is not None:
            runs = runs[:limit]
        tasks, todo, previous = _tasks(spec, runs, out, runner, timeout, retries, backend, rerun_failed)
        t0 = time.perf_counter()
        try:
            with stop.armed():  # the first signal stops the runs at once (or starts none)
                _prepare(spec, todo, runner, launchers)
                gen = run_tasks(todo, workers=workers, scheduler=scheduler, dask_local=dask_local,
                                progress=progress, launchers=launchers, tally=tally)
                try:
                    for _ in gen:
                        pass
                finally:
                    gen.close()
        except KeyboardInterrupt:
            interrupted = True
        except StorageFull as exc:  # a run found the disk full: it stays unfinished
            storage = exc
        wall = time.perf_counter() - t0
    finally:
        if launchers is not None:
            launchers.close()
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
        "interrupted": interrupted,
    }
    return _results(spec, stop, runs, out, extra, figures, storage)


def _results(spec, stop: Interruption, runs, out: Path, extra: dict, figures: bool, storage) -> dict:
    """Write the table, figures and summary; then raise what ended the sweep early.

    Signals that come meanwhile are recorded only (the writing finishes); the summary
    says whether any came (``interrupted``, ``signals``), written again when one came
    while it was written. Raises ``storage`` (the StorageFull of a run) when given,
    else KeyboardInterrupt when interrupted."""
    rows = collect(spec, runs, out / "runs")
    try:
        write_table(rows, out)
        n_signals = len(stop.received)
        extra.update(interrupted=extra["interrupted"] or bool(n_signals), signals=list(stop.received),
                     output_error=None if storage is None else str(storage))
        summary = summarize(spec, rows, extra=extra)
        if figures and storage is None:
            figs = [plot_responses(spec, rows, out / "runs", out)] + plot_scatters(spec, rows, out)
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
        The arguments (default ``sys.argv[1:]``).

    Returns
    -------
    int
        0 every run passed, 1 some run failed or errored, 2 bad input, 4 a result
        file could not be written, 130 interrupted.
    """
    ap = argparse.ArgumentParser(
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
    ap.add_argument("--backend", choices=BACKENDS, help="backend of every built-in FMU (default: the scenario's)")
    ap.add_argument("--runner", default=DEFAULT_RUNNER, metavar="MODULE:FUNCTION",
                    help="function called per run with run_file's signature (default %(default)s)")
    ap.add_argument("--list", action="store_true", help="print the runs and exit")
    ap.add_argument("--no-figures", action="store_true", help="skip the figures")
    ap.add_argument("--quiet", "-q", action="store_true", help="no progress bar")
    try:
        args = ap.parse_args(argv)
    except SystemExit as e:
        return int(e.code or 0)
    for name in ("workers", "limit"):
        v = getattr(args, name)
        if v is not None and v < 1:
            print(f"error: --{name} must be >= 1, got {v}", file=sys.stderr)
            return 2
    if args.retries < 0:
        print(f"error: --retries must be >= 0, got {args.retries}", file=sys.stderr)
        return 2
    if args.scheduler and args.dask_local:
        print("error: give --scheduler or --dask-local, not both", file=sys.stderr)
        return 2
    # SIGTERM ends a sweep as Ctrl-C does; from the first signal on, the others are
    # recorded and ignored until the table and summary are written
    with Interruption((signal.SIGINT, signal.SIGTERM), notify=True) as stop:
        return _command(args, stop)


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


def cli() -> None:
    """The console script (``eha-sweep``, ``python -m cosim.sweep``): ``main``, then the
    process ends at once (``cosim.process.finish``)."""
    from ..process import finish

    code = main()
    sweep_signals.release_start()  # ending: a late signal has nothing left to stop
    finish(code)


if __name__ == "__main__":
    cli()
