"""Robustness sweeps: many runs of one scenario over grids and samples of its inputs.

    python -m cosim.sweep scenarios/fig11_ftc_sweep.toml [--output DIR] [--workers N]
        [--scheduler ADDRESS | --dask-local] [--limit N] [--timeout S] [--list] [--quiet]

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
    fig11_responses.png        all runs overlaid, one panel per [[figure.panel]]
    worst_vs_parameters.png    the worst-metric column against each dimension
    scatter_<column>.png       further columns against each dimension ([figure] scatter)

Rerunning the same command skips finished runs (resume after an interruption; a run
that raised is retried). A changed dimension value or base scenario makes new runs;
directories of runs no longer in the sweep are left alone and are not in the table. Exit status: 0 when every run passed its checks, 1 when some
run failed or errored, 2 on bad input.
"""
from __future__ import annotations

import argparse
import json
import sys
import time
from pathlib import Path

from .sweep_exec import DEFAULT_RUNNER, Launchers, default_workers, is_done, make_task, run_tasks
from .sweep_report import collect, plot_responses, plot_scatters, summarize, write_table
from .sweep_spec import SweepError, SweepSpec, load_sweep

__all__ = ["run_sweep", "main", "SweepError"]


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


def _validate_base(spec: SweepSpec, run) -> None:
    """Load the base scenario with the first run's overrides in this process.

    Every run sets the same keys, so a bad target fails here, once, with the master's
    one-line message, rather than in every run; it also builds the built-in FMUs once
    before parallel runs would race to build them.
    """
    from .scenario import ScenarioError, load

    try:
        load(spec.base, overrides=dict(run.overrides))
    except ScenarioError as exc:
        raise SweepError(f"{spec.path.name}: run {run.run_id}: {exc}") from None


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
) -> dict:
    """Run (or resume) the sweep ``sweep`` (a path or a ``SweepSpec``); return its summary.

    ``output``: results directory (default ``results/<name>`` under the working
    directory). ``runner``: ``"module:function"`` or ``"file.py:function"`` with the
    signature of ``cosim.run.run_file`` (tests inject one). ``limit``: only the first
    ``limit`` runs (in index order). The table, summary and figures are written even
    when interrupted (Ctrl-C), covering the runs finished so far.
    """
    spec = sweep if isinstance(sweep, SweepSpec) else load_sweep(sweep)
    local = not (scheduler or dask_local)
    n_launch = min(workers or default_workers(), limit or spec.n_runs()) if local else 0
    # started first: their preloading overlaps sampling and validating the base here
    launchers = Launchers(runner, n_launch) if local else None
    try:
        out = Path(output) if output is not None else Path("results") / spec.name
        runs = spec.runs()
        if limit is not None:
            runs = runs[:limit]
        runs_dir = out / "runs"
        runs_dir.mkdir(parents=True, exist_ok=True)
        (out / "sweep.json").write_text(json.dumps(_plan(spec, runs), indent=1), encoding="utf-8")

        if runner == DEFAULT_RUNNER and runs:
            _validate_base(spec, runs[0])
        tasks = [make_task(r, spec.base, runs_dir / r.run_id, runner, timeout) for r in runs]
        todo = [t for t in tasks if not is_done(t)]
        t0 = time.perf_counter()
        interrupted = False
        try:
            for _ in run_tasks(todo, workers=workers, scheduler=scheduler, dask_local=dask_local, progress=progress,
                               launchers=launchers):
                pass
        except KeyboardInterrupt:
            interrupted = True
        wall = time.perf_counter() - t0
    finally:
        if launchers is not None:
            launchers.close()

    rows = collect(spec, runs, runs_dir)
    write_table(rows, out)
    extra = {
        "executed": len(todo),
        "skipped_finished": len(tasks) - len(todo),
        "wall_time_s": round(wall, 3),
        "workers": "dask:" + scheduler if scheduler else (workers or default_workers()),
        "interrupted": interrupted,
    }
    summary = summarize(spec, rows, extra=extra)
    if figures:
        figs = [plot_responses(spec, rows, runs_dir, out)] + plot_scatters(spec, rows, out)
        summary["figures"] = [p.name for p in figs if p is not None]
    (out / "summary.json").write_text(json.dumps(summary, indent=1), encoding="utf-8")
    summary["output"] = str(out)
    if interrupted:
        raise KeyboardInterrupt
    return summary


def _print_summary(s: dict) -> None:
    print(
        f"{s['sweep']}: {s['runs']} runs, {s['passed']} passed, {s['failed']} failed, "
        f"{s['errored']} errored, {s['missing']} missing "
        f"({s['executed']} executed, {s['skipped_finished']} already done, {s['wall_time_s']:.1f} s)"
    )
    for name, value in s["max"].items():
        print(f"  {name}: min {s['min'][name]:.6g}, max {value:.6g}")
    if s["worst"]:
        key = s["worst_by"]
        w = s["worst"][0]
        params = ", ".join(f"{k}={v:.4g}" if isinstance(v, float) else f"{k}={v}" for k, v in w.items() if k not in ("run_id", "status", key))
        print(f"  worst {key}: {w[key]:.6g} in run {w['run_id']} ({w['status']}; {params})")
    for e in s["errors"][:5]:
        print(f"  {e['status']} {e['run_id']}: {e['error']}")
    print(f"  results in {s['output']}")


def main(argv: list[str] | None = None) -> int:
    ap = argparse.ArgumentParser(prog="python -m cosim.sweep", description=__doc__.split("\n\n")[0])
    ap.add_argument("sweep", help="sweep file (TOML)")
    ap.add_argument("--output", "-o", help="results directory (default results/<sweep name>)")
    ap.add_argument("--workers", "-j", type=int, help="parallel processes (default: all cores)")
    ap.add_argument("--scheduler", metavar="ADDRESS", help="dask.distributed scheduler, e.g. tcp://host:8786")
    ap.add_argument("--dask-local", action="store_true", help="run on a dask LocalCluster (--workers processes)")
    ap.add_argument("--limit", type=int, help="only the first N runs")
    ap.add_argument("--timeout", type=float, help="seconds after which a run is killed and recorded as an error")
    ap.add_argument("--runner", default=DEFAULT_RUNNER, metavar="MODULE:FUNCTION",
                    help="function called per run with run_file's signature (default %(default)s)")
    ap.add_argument("--list", action="store_true", help="print the runs and exit")
    ap.add_argument("--no-figures", action="store_true", help="skip the figures")
    ap.add_argument("--quiet", "-q", action="store_true", help="no progress bar")
    args = ap.parse_args(argv)
    for name in ("workers", "limit"):
        v = getattr(args, name)
        if v is not None and v < 1:
            print(f"error: --{name} must be >= 1, got {v}", file=sys.stderr)
            return 2
    if args.scheduler and args.dask_local:
        print("error: give --scheduler or --dask-local, not both", file=sys.stderr)
        return 2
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
        )
    except SweepError as exc:
        print(f"error: {exc}", file=sys.stderr)
        return 2
    except KeyboardInterrupt:
        print("interrupted: finished runs are kept; rerun the same command to resume", file=sys.stderr)
        return 130
    _print_summary(summary)
    return 0 if summary["passed"] == summary["runs"] else 1


if __name__ == "__main__":
    sys.exit(main())
