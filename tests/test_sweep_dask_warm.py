"""Dask workers run their tasks on warm children (``cosim.sweep.dask_exec``): runs that
may share a process share one, a run that kills its child costs that run only, a full
disk there stops the sweep (StorageFull), and a child ends with its worker.

The tasks go straight to ``dask_task`` on a LocalCluster of one worker (made as the
sweep makes it, ``dask_exec._client``), with the fake runner of
``tests/test_sweep_exec.py``, which records its process id in its summary.
"""
from __future__ import annotations

import json
import os
import signal
import sys
import time
from pathlib import Path

import pytest

from cosim.sweep import dask_exec
from cosim.sweep.execute import MARKER, SUMMARY, StorageFull, make_task
from cosim.sweep.spec import load_sweep

from .test_sweep_exec import RUNNER, write_sweep


def _tasks(tmp_path, modes: list[str], retries: int = 0) -> list[dict]:
    """One task of the fake sweep per entry of ``modes`` (its ``fake.mode``)."""
    tmp_path.mkdir()
    spec = load_sweep(write_sweep(tmp_path, gains=(1.0, 1.05, 1.5)))
    runs = spec.runs()
    tasks = [make_task(runs[i % len(runs)], spec.base, tmp_path / "runs" / str(i), runner=RUNNER, retries=retries)
             for i in range(len(modes))]
    for i, (task, mode) in enumerate(zip(tasks, modes)):
        task["overrides"] = {**task["overrides"], "fake.mode": mode}
        task["run_id"] = f"{i:03d}-{mode}"
    return tasks


def _run(client, tasks: list[dict], warm: tuple) -> list[dict]:
    """The results of ``tasks`` run one after another on the cluster's worker."""
    out = []
    for task in tasks:
        out.append(client.submit(dask_exec.dask_task, task, None, warm, pure=False).result())
    return out


def _pid(files: dict) -> int:
    return json.loads(files[SUMMARY])["metrics"]["pid"]


@pytest.fixture
def one_worker():
    client, cluster = dask_exec._client(1, None)
    try:
        yield client
    finally:
        client.close()
        cluster.close()


@pytest.mark.slow
def test_dask_runs_share_a_warm_child_where_sharing_is_allowed(tmp_path, one_worker):
    """Runs that may share a process (``warm`` (0, ()): no limit) run in one child of
    the worker, not in the worker itself nor in a fresh interpreter each; runs that may
    not ((1, ())) get a child each."""
    worker_pid = next(iter(one_worker.run(os.getpid).values()))
    shared = _run(one_worker, _tasks(tmp_path / "a", ["ok"] * 4), (0, ()))
    assert all(json.loads(f[MARKER])["status"] in ("ok", "check_failed") for f in shared)
    pids = {_pid(f) for f in shared}
    assert len(pids) == 1 and worker_pid not in pids, pids
    own = _run(one_worker, _tasks(tmp_path / "b", ["ok"] * 3), (1, ()))
    assert len({_pid(f) for f in own}) == 3 and not pids & {_pid(f) for f in own}


@pytest.mark.slow
def test_a_run_crashing_its_warm_child_costs_that_run_only(tmp_path, one_worker):
    """A run whose child dies (exit code 3) is recorded with the exit code; the runs
    before and after it on the same worker succeed (on a new child after it), the
    worker survives, and with ``retries`` a run that crashes once succeeds."""
    worker_pid = next(iter(one_worker.run(os.getpid).values()))
    got = _run(one_worker, _tasks(tmp_path / "a", ["ok", "ok", "crash", "ok", "ok"]), (0, ()))
    markers = [json.loads(f[MARKER]) for f in got]
    assert [m["status"] == "error" for m in markers] == [False, False, True, False, False], markers
    assert markers[2]["error"].startswith("worker process died with exit code 3"), markers[2]
    before, after = {_pid(got[0]), _pid(got[1])}, {_pid(got[3]), _pid(got[4])}
    assert len(before) == len(after) == 1 and before != after
    assert next(iter(one_worker.run(os.getpid).values())) == worker_pid
    again = _run(one_worker, _tasks(tmp_path / "b", ["crash_once"], retries=1), (0, ()))
    marker = json.loads(again[0][MARKER])
    assert marker["status"] in ("ok", "check_failed"), marker


#: a runner whose results file finds the disk full (a file runner: imported by path)
FULL_DISK_RUNNER = """
import errno
from pathlib import Path


def run(path, output=None, quiet=True, overrides=None):
    raise OSError(errno.ENOSPC, "No space left on device", str(Path(output) / "results.csv"))
"""


@pytest.mark.slow
def test_a_full_disk_on_a_warm_child_is_storage_full(tmp_path):
    """A run that finds the worker's disk full records nothing and raises StorageFull
    (which stops the sweep), naming the worker and the file."""
    task = _tasks(tmp_path / "a", ["ok"])[0]
    (tmp_path / "full_disk.py").write_text(FULL_DISK_RUNNER, encoding="utf-8")
    task["runner"] = f"{tmp_path / 'full_disk.py'}:run"
    with pytest.raises(StorageFull, match=r"^on dask worker .+: cannot write .+results\.csv \(No space left"):
        dask_exec.dask_task(task, None, (0, ()))


def _children() -> list[int]:
    """On a dask worker: the pids of its warm children."""
    import multiprocessing

    return [p.pid for p in multiprocessing.active_children()]


def _alive(pid: int) -> bool:
    try:
        status = Path(f"/proc/{pid}/status").read_text()
    except FileNotFoundError:
        return False
    return "\nState:\tZ" not in status  # a zombie has ended


@pytest.mark.slow
@pytest.mark.skipif(not sys.platform.startswith("linux"), reason="reads the processes in /proc (Linux)")
def test_a_warm_child_does_not_outlive_its_dask_worker(tmp_path, one_worker):
    """A worker killed outright (SIGKILL) while its child runs a hanging run: the child
    ends too."""
    task = _tasks(tmp_path / "a", ["hang"])[0]
    fut = one_worker.submit(dask_exec.dask_task, task, None, (0, ()), pure=False)
    deadline = time.monotonic() + 60
    children = []
    while not children and time.monotonic() < deadline:
        time.sleep(0.2)
        children = next(iter(one_worker.run(_children).values()))
    assert children, "no warm child started"
    time.sleep(0.5)  # the run is under way in its child
    worker_pid = next(iter(one_worker.run(os.getpid).values()))
    os.kill(worker_pid, signal.SIGKILL)
    deadline = time.monotonic() + 20
    while any(map(_alive, children)) and time.monotonic() < deadline:
        time.sleep(0.1)
    assert not any(map(_alive, children)), children
    fut.cancel()
