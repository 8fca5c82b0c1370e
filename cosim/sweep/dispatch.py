"""The driver of a sweep's runs: the local process pool (``cosim.sweep.pool``) or a
dask cluster (``cosim.sweep.dask_exec``), one stream of markers with a progress bar.

The Dask workers' warm children are built from the local pool's parts, so
``dask_exec`` imports ``pool``; this module imports both, and neither imports it.
"""
from __future__ import annotations

import sys
from collections.abc import Iterator

from . import dask_exec
from .execute import ERROR_STATUS, Tally
from .pool import LocalPool, run_local

__all__ = ["run_tasks"]


def run_tasks(tasks: list[dict], workers: int | None = None, scheduler: str | None = None, dask_local: bool = False,
              progress: bool | None = None, tally: Tally | None = None, scenario=None, pool: LocalPool | None = None,
              traces: tuple | None = None) -> Iterator[dict]:
    """Execute ``tasks`` and yield their markers as they finish (completion order).

    Parameters
    ----------
    tasks : list of dict
        The tasks (``cosim.sweep.execute.make_task``).
    workers : int, optional
        Local processes (default all cores), or the LocalCluster's with ``dask_local``.
    scheduler : str, optional
        Address of a running dask scheduler.
    dask_local : bool
        Run on a dask LocalCluster.
    progress : bool, optional
        tqdm bar (default: when stderr is a terminal).
    tally : Tally, optional
        Counts of what happened, filled in as runs stop.
    scenario : cosim.scenario.Scenario or cosim.sweep.pool.CheckedBase, optional
        The base scenario loaded with the first task's overrides (a local sweep: what
        its pool's server made of it, ``CheckedBase``), for the local pool
        (``run_local``) or the Dask workers' warm children (``dask_exec.run_dask``).
    pool : LocalPool, optional
        The local pool to run on (``early_pool``), closed here.
    traces : tuple, optional
        ``(trace_interval, keep_runs)``, for the Dask workers (``dask_exec.pack_run``).

    Returns
    -------
    iterator of dict
        The markers; on KeyboardInterrupt the running runs are stopped and recorded
        as "interrupted" before it propagates.
    """
    if progress is None:
        progress = sys.stderr.isatty()
    tally, bar, source = tally if tally is not None else Tally(), None, None
    if progress and tasks:
        from tqdm import tqdm

        bar = tqdm(total=len(tasks), unit="run", dynamic_ncols=True)
    try:
        if scheduler or dask_local:
            source = dask_exec.run_dask(tasks, workers, scheduler, tally, traces, scenario)
        else:
            source = run_local(tasks, workers, tally, scenario, pool)
        not_ok = {"check_failed": 0, "fmu_error": 0, ERROR_STATUS: 0}
        for marker in source:
            if bar is not None:
                if marker["status"] in not_ok:
                    not_ok[marker["status"]] += 1
                    bar.set_postfix_str(", ".join(f"{n} {k}" for k, n in not_ok.items() if n), refresh=False)
                bar.update(1)
            yield marker
    finally:
        if source is not None:
            source.close()  # stops and records the running runs when we were interrupted
        if pool is not None:  # run_local closes it, but for a generator closed before it began
            pool.close()
        if bar is not None:
            bar.close()
