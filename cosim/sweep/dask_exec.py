"""Sweep runs on a dask.distributed cluster (``--scheduler`` or ``--dask-local``).

Each run is one task; the task starts ``python -m cosim.sweep.execute TASK.json`` as a
subprocess (dask worker processes are daemonic and may not fork children of their own)
in a scratch directory on the worker and returns the files of the run directory as
bytes, so the cluster needs the project installed and the scenario files at the same
paths, but no shared result filesystem. A worker lost mid-run is dask's to handle: the
scheduler hands its tasks to another worker. The run directory and its marker are
those of ``cosim.sweep.execute``.
"""
from __future__ import annotations

import contextlib
import json
import os
import shutil
import socket
import subprocess
import sys
import tempfile
import time
from collections.abc import Iterator
from pathlib import Path

from .execute import (
    ERROR_STATUS,
    EXIT_STORAGE,
    MARKER,
    StorageFull,
    Tally,
    _hold_signals,
    _interrupted,
    _one_line,
    _storage,
    _write_json_atomic,
    default_workers,
    read_marker,
    write_marker,
)

__all__ = ["dask_task", "run_dask"]


def _pack_dir(path: Path) -> dict[str, bytes]:
    return {str(p.relative_to(path)): p.read_bytes() for p in sorted(path.rglob("*")) if p.is_file()}


def dask_task(task: dict) -> dict[str, bytes]:
    """Run ``task`` on a dask worker in a subprocess; return the run directory's files.

    Parameters
    ----------
    task : dict
        The task; its ``out_dir`` is replaced by a scratch folder on the worker.

    Returns
    -------
    dict
        ``{relative path: bytes}`` of the run directory, ``sweep_run.json`` among them.
        Raises StorageFull when the worker's disk is full.
    """
    scratch = Path(tempfile.mkdtemp(prefix=f"sweep-{task['run_id']}-"))
    try:
        remote = dict(task, out_dir=str(scratch / "run"))
        spec = scratch / "task.json"
        spec.write_text(json.dumps(remote), encoding="utf-8")
        t0 = time.perf_counter()
        attempt = 0
        while True:
            attempt += 1
            try:
                # the run dies with this worker (SWEEP_DIE_WITH_PARENT) rather than run on as an orphan
                proc = subprocess.run(
                    [sys.executable, "-m", "cosim.sweep.execute", str(spec)],
                    capture_output=True,
                    text=True,
                    timeout=task.get("timeout"),
                    env=dict(os.environ, TMPDIR=str(scratch), SWEEP_DIE_WITH_PARENT="1"),
                )
            except subprocess.TimeoutExpired:
                write_marker(remote, ERROR_STATUS, f"timeout after {task['timeout']} s", time.perf_counter() - t0)
                break
            if proc.returncode == EXIT_STORAGE and read_marker(remote["out_dir"]) is None and proc.stderr.strip():
                raise StorageFull(f"on dask worker {socket.gethostname()}: {proc.stderr.strip().splitlines()[-1]}")
            if read_marker(remote["out_dir"]) is not None:
                break
            if attempt > task.get("retries", 0):
                extra = f" (attempt {attempt} of {task.get('retries', 0) + 1})" if task.get("retries") else ""
                write_marker(remote, ERROR_STATUS, f"worker process died with exit code {proc.returncode}{extra}: "
                             f"{_one_line(proc.stderr[-300:])}".rstrip(": "), time.perf_counter() - t0,
                             attempts=attempt)
                break
        return _pack_dir(Path(remote["out_dir"]))
    finally:
        shutil.rmtree(scratch, ignore_errors=True)


def _unpack(task: dict, files: dict[str, bytes]) -> dict:
    out = Path(task["out_dir"])
    with _storage():
        out.mkdir(parents=True, exist_ok=True)
        (out / MARKER).unlink(missing_ok=True)
        for name, data in files.items():
            if name == MARKER:
                continue
            target = out / name
            target.parent.mkdir(parents=True, exist_ok=True)
            target.write_bytes(data)
    marker = json.loads(files[MARKER])
    marker["base"] = task["base"]
    _write_json_atomic(out / MARKER, marker)  # last: the completion marker
    return marker


def run_dask(tasks: list[dict], workers: int | None, scheduler: str | None, tally: Tally) -> Iterator[dict]:
    """The markers of ``tasks`` (``make_task``) run on the dask scheduler at ``scheduler``
    or on a LocalCluster of ``workers`` processes, in completion order, counted in
    ``tally``; on an interruption the tasks executing on a worker are recorded as
    "interrupted" before it propagates."""
    from distributed import Client, LocalCluster, as_completed

    cluster = None
    if scheduler:
        try:
            client = Client(scheduler)  # timeout: dask config distributed.comm.timeouts.connect
        except (OSError, TimeoutError, ValueError) as exc:
            from .spec import SweepError

            raise SweepError(f"--scheduler {scheduler}: cannot connect ({_one_line(exc, 200)})") from None
    else:
        cluster = LocalCluster(
            n_workers=workers or default_workers(), threads_per_worker=1, processes=True, dashboard_address=None
        )
        client = Client(cluster)
    futures = {}
    try:
        for t in tasks:
            fut = client.submit(dask_task, t, key=f"sweep-{t['run_id']}-{t['base_sha256'][:8]}", pure=False)
            futures[fut] = t
        for fut in as_completed(list(futures)):
            task = futures.pop(fut)
            tally.start(task["run_id"])
            try:
                marker = _unpack(task, fut.result())
            except StorageFull:
                raise  # stops the sweep: the run stays unfinished
            except Exception as exc:  # noqa: BLE001 - a task that killed its workers fails one run only
                marker = write_marker(task, ERROR_STATUS, _one_line(f"dask: {type(exc).__name__}: {exc}"))
            fut.release()
            yield marker
    except BaseException:
        # the tasks executing on a worker now were started: record them as interrupted
        # (the scheduler's "processing" also lists the tasks queued on each worker)
        _hold_signals()
        try:
            running = {k for keys in client.run(_executing_keys, on_error="ignore").values() for k in keys}
        except Exception:  # noqa: BLE001 - a lost cluster: nothing is known to run
            running = set()
        for fut, task in futures.items():
            if fut.key in running:
                tally.start(task["run_id"])
                with contextlib.suppress(StorageFull):  # no marker: unfinished all the same
                    _interrupted(task, time.perf_counter(), tally)
        client.cancel(list(futures))
        raise
    finally:
        client.close()
        if cluster is not None:
            cluster.close()


def _executing_keys(dask_worker) -> list:
    """The keys of the tasks a dask worker is executing (run on the worker by
    ``Client.run``, which passes the worker as ``dask_worker``)."""
    return [ts.key for ts in dask_worker.state.executing | dask_worker.state.long_running]
