"""Robustness sweeps: many runs of one scenario over grids and samples of its inputs.

    python -m cosim.sweep scenarios/fig11_ftc_sweep.toml [--output DIR] [--workers N]
        [--scheduler ADDRESS | --dask-local] [--limit N] [--timeout S] [--retries N]
        [--rerun-failed] [--backend native|python] [--list] [--quiet]

The sweep file format (base scenario, ``[set]``, ``[dimension.NAME]`` grids, ranges
with levels, seeded ``lhs``/``random`` samples, and how they combine) is documented in
``cosim.sweep_spec``; the table, summary and figure options in ``cosim.sweep_report``;
execution (one process per run, local pool or dask.distributed, resuming) in
``cosim.sweep_exec``.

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
the table and summary of what is there. Exit status: 0 when every run passed its
checks, 1 when some run failed or errored, 2 on bad input, 4 when a result file cannot
be written (one line naming it), 130 when interrupted.
"""
from __future__ import annotations

import argparse
import functools
import json
import os
import signal
import sys
import threading
import time
from pathlib import Path

from .sweep_exec import DEFAULT_RUNNER, Launchers, Tally, default_workers, is_done, make_task, read_marker, run_tasks
from .sweep_report import (
    OutputError,
    atomic_write,
    collect,
    plot_responses,
    plot_scatters,
    summarize,
    write_summary,
    write_table,
)
from .sweep_spec import SweepError, SweepSpec, load_sweep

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
    from .scenario import ScenarioError, load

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
    from .scenario import read_toml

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


def _sigint_kept(func):
    """Run ``func`` with SIGINT's handler restored afterwards: an interrupted sweep ignores
    further Ctrl-C until its table and summary are written."""
    @functools.wraps(func)
    def wrapper(*args, **kwargs):
        if threading.current_thread() is not threading.main_thread():
            return func(*args, **kwargs)
        handler = signal.getsignal(signal.SIGINT)
        try:
            return func(*args, **kwargs)
        finally:
            signal.signal(signal.SIGINT, handler)

    return wrapper


@_sigint_kept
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
        ``cosim.run.run_file`` (tests inject one).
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
        [s] of a run as the local pool sees it (launch to collected result). The table, summary and figures are
        written even when interrupted (Ctrl-C), after which KeyboardInterrupt is raised
        again. Raises SweepError on bad input and OutputError when a result file
        cannot be written.
    """
    spec = sweep if isinstance(sweep, SweepSpec) else load_sweep(sweep)
    if retries < 0:
        raise SweepError(f"--retries must be >= 0, got {retries}")
    local = not (scheduler or dask_local)
    n_launch = min(workers or default_workers(), limit or spec.n_runs()) if local else 0
    # started first: their preloading overlaps sampling the sweep here
    launchers = Launchers(runner, n_launch) if local else None
    tally = Tally()
    todo: list[dict] = []
    tasks: list[dict] = []
    previous = 0
    interrupted = False
    wall = 0.0
    try:
        out = Path(output) if output is not None else Path("results") / spec.name
        runs = spec.runs()
        if limit is not None:
            runs = runs[:limit]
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
        if runner == DEFAULT_RUNNER and todo:
            first = todo[0]
            if launchers is not None and hasattr(os, "fork"):
                error = launchers.prepare(first["base"], first["overrides"])
                if error:
                    raise SweepError(f"{spec.path.name}: run {first['run_id']}: {error}")
            else:
                _validate_base(spec, first["overrides"])
        t0 = time.perf_counter()
        gen = run_tasks(todo, workers=workers, scheduler=scheduler, dask_local=dask_local, progress=progress,
                        launchers=launchers, tally=tally)
        try:
            for _ in gen:
                pass
        except KeyboardInterrupt:
            interrupted = True
            if threading.current_thread() is threading.main_thread():
                signal.signal(signal.SIGINT, signal.SIG_IGN)  # until the table and summary are written
        finally:
            gen.close()
        wall = time.perf_counter() - t0
    finally:
        if launchers is not None:
            launchers.close()

    rows = collect(spec, runs, runs_dir)
    write_table(rows, out)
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
    summary = summarize(spec, rows, extra=extra)
    if figures:
        figs = [plot_responses(spec, rows, runs_dir, out)] + plot_scatters(spec, rows, out)
        summary["figures"] = [p.name for p in figs if p is not None]
    write_summary(out / "summary.json", summary)
    from .html_report import write_sweep_report

    write_sweep_report(out / REPORT, spec, summary, rows, out)
    summary["output"] = str(out)
    if interrupted:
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


def _sigterm(signum, frame):
    raise KeyboardInterrupt  # a terminated sweep ends as an interrupted one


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
    previous = signal.signal(signal.SIGTERM, _sigterm)
    try:
        spec = load_sweep(args.sweep)
        if args.list:
            runs = spec.runs()[: args.limit]
            for r in runs:
                vals = ", ".join(f"{k}={v:.6g}" if isinstance(v, float) else f"{k}={v}" for k, v in r.values.items())
                print(f"{r.run_id}  {vals}")
            print(f"{len(runs)} runs (of {spec.n_runs()})")
            return 0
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
        return 130
    finally:
        signal.signal(signal.SIGTERM, previous)
    _print_summary(summary)
    return 0 if summary["passed"] == summary["runs"] else 1


def cli() -> None:
    """The console script (``eha-sweep``, ``python -m cosim.sweep``): ``main``, then the
    process ends at once (``cosim.process.finish``)."""
    from .process import finish

    finish(main())


if __name__ == "__main__":
    cli()
