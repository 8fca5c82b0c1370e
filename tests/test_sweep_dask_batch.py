"""Dask runs go to the cluster in batches (``cosim.sweep.dask_exec``): the batch size,
a sweep's stop reaching the runs of a batch under way, a batch whose Dask task kills
its workers going again one run to a task, so that the poison run fails alone, and a
worker lost mid-batch losing no run.

The cluster tests run the fake sweep of ``tests/test_sweep_exec.py`` on a LocalCluster
of 2 workers, in batches of 4 runs.
"""
from __future__ import annotations

import os
import threading
import time

import pytest

from cosim.sweep import dask_exec, run_sweep

from .test_sweep_exec import RUNNER, read_csv, write_sweep


def _schedule(n: int, threads: int, run_s: float | None) -> list[int]:
    """The batch sizes of ``n`` runs submitted one batch after another."""
    sizes = []
    while n > 0:
        sizes.append(min(n, dask_exec.batch_size(n, threads, run_s)))
        n -= sizes[-1]
    return sizes


def test_batches_hold_about_half_a_second_of_runs_and_shrink_to_single_runs_at_the_end():
    """Before any result has come back a batch is one run; short runs go up to
    ``MAX_BATCH`` a Dask task, long ones one each; the last batches are single runs,
    so that the workers finish together."""
    assert dask_exec.batch_size(10_000, 2, None) == 1
    assert dask_exec.batch_size(10_000, 2, 0.003) == dask_exec.MAX_BATCH == 16
    assert dask_exec.batch_size(10_000, 2, 0.1) == 5
    assert dask_exec.batch_size(10_000, 2, 20.0) == 1
    sizes = _schedule(10_000, 2, 0.003)
    assert sum(sizes) == 10_000 and max(sizes) == 16 and sizes[-10:] == [1] * 10
    assert sizes == sorted(sizes, reverse=True)
    assert _schedule(243, 2, 20.0) == [1] * 243  # Fig 11's runs of some seconds: one a task
    assert max(_schedule(100, 100, 0.003)) == 1  # as many threads as runs: one a task


def test_a_stopped_sweep_starts_no_further_run_of_a_batch(tmp_path):
    """While a batch's first run is under way, ``_stop_runs`` names it (the sweep records
    it as interrupted) and the batch starts none of its other runs."""
    started, release = [], threading.Event()

    def run(task, traces, warm):
        started.append(task["run_id"])
        release.wait(30)
        return {"run": task["run_id"]}

    tasks = [{"run_id": f"r{i}"} for i in range(3)]
    out = []
    worker = threading.Thread(target=lambda: out.extend(dask_exec.dask_batch(tasks, "tok-stop", run=run)))
    worker.start()
    deadline = time.monotonic() + 30
    while not started and time.monotonic() < deadline:
        time.sleep(0.01)
    assert dask_exec._stop_runs("tok-stop") == ["r0"]
    assert dask_exec._stop_runs("another sweep") == []
    release.set()
    worker.join(30)
    assert started == ["r0"] and [r for r, _ in out] == [{"run": "r0"}]
    assert dask_exec.dask_batch(tasks, "tok-stop", run=run) == []


def _deadly(task, traces, warm):
    """``dask_task``, but the run of gain 1.5 at amplitude 0.1 kills the dask worker
    process itself (not a warm child of it)."""
    if task["values"] == {"amp": 0.1, "gain": 1.5}:
        os._exit(3)
    return dask_exec.dask_task(task, traces, warm)


@pytest.mark.slow
def test_a_batch_whose_task_kills_its_workers_costs_the_poison_run_only(tmp_path, monkeypatch):
    """Batches of 4 runs; one run kills its worker. Dask gives up on that batch's task
    (no retry: ``allowed-failures`` 0); its runs go again one to a task, and only the
    poison run is an error ("dask: KilledWorker"); every other run has its result. (A
    worker holds no task beyond the one it runs, ``worker-saturation`` 1.0: with no
    retries, dask would fail a task queued on the dying worker too.)"""
    import dask
    from distributed import LocalCluster

    path = write_sweep(tmp_path, gains=(1.0, 1.02, 1.05, 1.1, 1.2, 1.5))  # 12 runs
    monkeypatch.setattr(dask_exec, "batch_size", lambda remaining, threads, run_s: 4)
    monkeypatch.setattr(dask_exec, "dask_task", _deadly)
    submitted = []
    real_submit = dask_exec._Feed.submit

    def counting(self):
        new = real_submit(self)
        submitted.extend(len(self.futures[f]) for f in new)
        return new

    monkeypatch.setattr(dask_exec._Feed, "submit", counting)
    with dask.config.set({"distributed.scheduler.allowed-failures": 0, "distributed.scheduler.worker-saturation": 1.0,
                          "distributed.worker.daemon": False}):
        with LocalCluster(n_workers=2, threads_per_worker=1, processes=True, dashboard_address=None) as cluster:
            s = run_sweep(path, output=tmp_path / "res", scheduler=cluster.scheduler_address, runner=RUNNER,
                          progress=False, figures=False)
    rows = {(r["amp"], r["gain"]): r for r in read_csv(tmp_path / "res" / "runs.csv")}
    assert len(rows) == 12 and s["runs"] == 12
    poison = rows.pop(("0.1", "1.5"))
    assert poison["status"] == "error" and poison["error"].startswith("dask: KilledWorker"), poison
    assert all(r["status"] in ("ok", "check_failed") for r in rows.values()), rows
    assert submitted == [4, 4, 4, 1, 1, 1, 1], submitted  # the poison's batch went again one run to a task


@pytest.mark.slow
def test_a_worker_lost_mid_batch_loses_no_run(tmp_path, monkeypatch):
    """Batches of 4 runs of 0.8 s on 2 workers; once the first results are in, one
    worker is killed outright (SIGKILL) while it runs a batch: dask runs that batch
    again elsewhere, and every run has its result exactly once."""
    import signal

    from distributed import Client, LocalCluster

    from .test_sweep_exec import recorded

    extra = """
    [set]
    "fake.mode" = "sleep"
    """
    path = write_sweep(tmp_path, extra, gains=(1.0, 1.02, 1.05, 1.1, 1.2, 1.5))  # 12 runs
    monkeypatch.setattr(dask_exec, "batch_size", lambda remaining, threads, run_s: 4)
    out = tmp_path / "res"
    killed = []

    def kill_one(address):
        deadline = time.monotonic() + 120
        while recorded(out) < 1 and time.monotonic() < deadline:
            time.sleep(0.05)
        with Client(address) as client:
            pid = next(iter(client.run(os.getpid).values()))
        os.kill(pid, signal.SIGKILL)
        killed.append(pid)

    with LocalCluster(n_workers=2, threads_per_worker=1, processes=True, dashboard_address=None) as cluster:
        killer = threading.Thread(target=kill_one, args=(cluster.scheduler_address,))
        killer.start()
        s = run_sweep(path, output=out, scheduler=cluster.scheduler_address, runner=RUNNER, progress=False,
                      figures=False)
        killer.join(60)
    assert killed and recorded(out) == 12 > s["passed"] >= 1  # the gain 1.5 runs fail their check
    rows = read_csv(out / "runs.csv")
    assert len(rows) == 12 and len({r["run_id"] for r in rows}) == 12
    assert all(r["status"] in ("ok", "check_failed") for r in rows), rows
