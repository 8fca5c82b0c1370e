"""Sweeps at scale: disk, bookkeeping, resume and Dask submission, measured.

    python benchmarks/sweep_scale.py [--fig11-runs N] [--runs 10000] [--dask 1000,10000]
        [--dask-runs native|synthetic] [--dask-children warm|fresh]
        [--skip fig11,bookkeeping,resume,dask] [--keep DIR]

Sections (each prints its figures and its targets' verdicts; the exit status is 1 when
one target is missed):

* ``fig11``: ``eha-sweep scenarios/fig11_ftc_sweep.toml --backend native --keep-runs``
  (its first ``--fig11-runs`` runs, default all 243), then the bytes of the results
  directory without ``runs/`` (what a sweep leaves by default: ledger, trace dataset,
  tables, summary, report, figures) against ``runs/`` (every run's full-resolution
  folder, the per-run layout). Target: <= 20 MB for the 243 runs. The figures are
  compared with those drawn from the full-resolution folders: the response figure
  drawn both ways, metric ``pixels differing`` (fraction of pixels whose RGB differs by
  more than 0.1 of full scale) and ``max |envelope difference|`` [mm] (the dashed
  bounds from the 10 ms reference against those from the 1 ms reference, sampled at
  the same instants); the curves themselves are the recorded samples at 10 ms both
  ways (the figure draws at most 2000 points per curve). Target: < 1 % of pixels.
* ``bookkeeping``: ``--runs`` synthetic finished runs of 0.05 s at 1 ms (51 rows, 3
  traces): per run, the ledger write as a run's process does it (``ledger.record``, a
  connection of its own) plus the dataset write (``TraceWriter.add``, its flushes
  included), median CPU and wall time over 3 repetitions. Target <= 2 ms per run.
* ``resume``: a ``--runs``-run sweep with half of its runs recorded (ledger and dataset
  written as by an earlier invocation); the command is started again (2 workers) and
  the time from its start to the first new run's start is measured (that run's ledger
  record less its process wall time; then the sweep is stopped with SIGINT), median
  of 3, for the synthetic runner (target < 2 s) and, for information, for the default
  runner on native FMUs (the Fig 11 base scenario, 0.05 s a run). Beside it, what the
  time is made of: the command's imports (CPU of a fresh interpreter importing
  ``cosim.sweep.cli``), the pool's forkserver preloading for that runner
  (``cosim.sweep.pool.preload``, CPU of a fresh interpreter importing it), and the
  sweep file, ledger and choice of the runs to run (in this process; target < 1 s).
* ``dask``: a LocalCluster of 2 workers (1 thread each) here, and the sweep's client
  as a command of its own (``--scheduler``) for each run count of ``--dask``: with
  ``--dask-runs native`` (default) runs of the default runner on the Fig 11 base
  scenario, native FMUs, 0.05 s each, run by ``cosim.sweep.dask_exec.dask_task`` on
  warm children of the workers (``--dask-children warm``, default) or in a fresh
  interpreter each (``fresh``: daemonic workers); with ``--dask-runs synthetic`` runs of
  the synthetic runner executed inside the worker (``inprocess_task`` in place of
  ``dask_task``, so that what is measured is the scheduler, the client, the ledger and
  the dataset alone); the workers thin the traces
  (``cosim.sweep.dask_exec.pack_run``); per run the
  client's wall and CPU time, the scheduler's CPU time (this process's, which hosts it),
  the client's most RSS while the runs run (sampled every 10 ms) and its peak RSS with
  the table and report written after them (those hold one row per run). The runs go
  to the workers in batches of up to 16 a Dask task (``cosim.sweep.dask_exec.batch_size``).
  Targets: the RSS while running at the largest count at most ``RSS_SLACK_MB`` above the
  smallest count's; the most Dask tasks in flight on the scheduler at once at most 4 per
  worker thread, and the runs in them at most 64 per worker thread (``dask_bound``).
* projection: from the fig11 and dask figures, 1e6 Fig 11 runs on 100 workers.
"""
from __future__ import annotations

import argparse
import json
import os
import re
import shutil
import signal
import statistics
import subprocess
import sys
import tempfile
import threading
import time
from pathlib import Path

import numpy as np

ROOT = Path(__file__).resolve().parent.parent
sys.path.insert(0, str(ROOT))
RUNNER = f"{Path(__file__).resolve()}:quick_run"


def quick_run(path, output=None, quiet=True, overrides=None):
    """A synthetic master: 0.05 s at 1 ms of three traces, one envelope check; its rows
    go to ``results.arrow`` as the default runner's in a sweep (``cosim.output.write_arrow``)."""
    from types import SimpleNamespace

    from cosim.output import RESULTS_ARROW, write_arrow

    a = float((overrides or {}).get("signal.ref.amplitude", 0.1))
    t = np.round(np.arange(51) * 1e-3, 12)
    x = a * (1.0 - np.exp(-40.0 * t))
    out = Path(output)
    write_arrow(out / RESULTS_ARROW, SimpleNamespace(time=t, values=np.column_stack([x, 1.0 - x, np.full_like(t, a)]),
                                                     names=["plant.x", "ctrl.u", "signal.ref"]))
    summary = {"status": "ok", "checks": [{"kind": "envelope", "variable": "plant.x", "passed": True,
                                          "max_violation_mm": 0.0}],
               "metrics": {"plant.x": {"final": float(x[-1])}}}
    (out / "summary.json").write_text(json.dumps(summary))
    return summary


def inprocess_task(task: dict, traces: tuple | None = None, warm: tuple = ()) -> dict:
    """``dask_task`` with the run executed in the worker's own process (no child; ``warm``
    unused)."""
    from cosim.sweep.dask_exec import pack_run
    from cosim.sweep.execute import execute

    scratch = Path(tempfile.mkdtemp(prefix="sweep-scale-"))
    try:
        remote = dict(task, out_dir=str(scratch / "run"), ledger=None)
        execute(remote)
        return pack_run(Path(remote["out_dir"]), traces)
    finally:
        shutil.rmtree(scratch, ignore_errors=True)


def write_sweep(folder: Path, n: int, interval="0.01") -> Path:
    """A sweep file of ``n`` synthetic runs (one dimension of ``n`` levels)."""
    folder.mkdir(parents=True, exist_ok=True)
    (folder / "base.toml").write_text("# the synthetic runner ignores the base\n")
    path = folder / "sweep.toml"
    path.write_text(f'base = "base.toml"\nname = "scale"\ntrace_interval = {interval}\n'
                    f'[dimension.amp]\ntarget = "signal.ref.amplitude"\nrange = [0.05, 0.15]\nlevels = {n}\n')
    return path


def du(path: Path, exclude: str | None = None) -> int:
    """Bytes of the files under ``path`` (without the top-level entry ``exclude``)."""
    total = 0
    for p in path.rglob("*"):
        if p.is_file() and not (exclude and p.relative_to(path).parts[0] == exclude):
            total += p.stat().st_size
    return total


# --------------------------------------------------------------------------- dask
def dask_client(address: str, n: int, folder: Path, kind: str = "native") -> dict:
    """The sweep's client (this process): ``n`` runs on ``address``, of ``kind``: "native"
    (the default runner, the Fig 11 base scenario on native FMUs, 0.05 s a run, run by
    ``cosim.sweep.dask_exec.dask_task`` on the workers) or "synthetic" (``quick_run``
    inside the worker's own process, ``inprocess_task``: the cluster and client alone)."""
    from cosim.sweep import cli, dask_exec
    from cosim.sweep.execute import DEFAULT_RUNNER

    results, running = cli._results, [0.0]

    def after_the_runs(*args, **kwargs):  # the most RSS sampled while the runs ran, then the tables
        running[0] = sampler.most
        return results(*args, **kwargs)

    cli._results = after_the_runs
    path = write_sweep(folder, n)
    runner, backend = RUNNER, None
    if kind == "native":
        base = (ROOT / "scenarios" / "fig11_base_ftc.toml").as_posix()
        path.write_text(path.read_text().replace('"base.toml"', f'"{base}"') + NATIVE_SET)
        runner, backend = DEFAULT_RUNNER, "native"
    else:
        dask_exec.dask_task = inprocess_task  # the run inside the worker: cluster and client cost alone
    sampler = _RSS()
    c0, t0 = time.process_time(), time.perf_counter()
    s = cli.run_sweep(path, output=folder / "res", scheduler=address, runner=runner, backend=backend,
                      progress=False, figures=False)
    wall, cpu = time.perf_counter() - t0, time.process_time() - c0
    sampler.stop()  # (not ru_maxrss: Linux carries it over exec from the process that started this one)
    return {"runs": n, "passed": s["passed"], "wall_per_run_ms": 1e3 * wall / n, "cpu_per_run_ms": 1e3 * cpu / n,
            "peak_rss_mb": sampler.most / 2**20, "running_rss_mb": running[0] / 2**20}


class _RSS:
    """The most resident memory of this process, sampled every 10 ms (``most``, bytes)."""

    def __init__(self):
        self.most, self._done = 0, threading.Event()
        self._page = os.sysconf("SC_PAGE_SIZE")
        self._thread = threading.Thread(target=self._run, daemon=True)
        self._thread.start()

    def _run(self):
        while not self._done.wait(0.01):
            with open("/proc/self/statm") as fh:
                self.most = max(self.most, int(fh.read().split()[1]) * self._page)

    def stop(self):
        self._done.set()
        self._thread.join()


def _watch(scheduler, most: list, done: threading.Event) -> None:
    """The most Dask tasks in flight on ``scheduler`` (in this process) at once, into
    ``most[0]``, and the most runs they held, into ``most[1]``: tasks in any state but
    "memory" (a result the client has yet to release) and "released"/"forgotten"; a
    task's runs are read off its key (``sweep-<token>-<first run id>-x<runs>``,
    ``cosim.sweep.dask_exec._Feed.submit``)."""
    while not done.is_set():
        try:
            keys = [k for k, ts in list(scheduler.tasks.items()) if ts.state not in ("memory", "released", "forgotten")]
        except RuntimeError:  # the scheduler's thread changed the dict meanwhile
            continue
        most[0] = max(most[0], len(keys))
        most[1] = max(most[1], sum(int(m.group(1)) if (m := re.search(r"-x(\d+)$", str(k))) else 1 for k in keys))
        time.sleep(0.005)


def dask_counts(counts: list[int], keep: Path, kind: str = "native", children: str = "warm") -> list[dict]:
    """Each count's client (runs of ``kind``, ``dask_client``) as a command of its own
    against one LocalCluster of 2 workers, which run their tasks on warm children
    (``children`` "warm": the workers are not daemonic) or in a fresh interpreter each
    ("fresh": daemonic workers, which may not start children of their own)."""
    import dask
    from distributed import LocalCluster

    out = []
    with dask.config.set({"distributed.worker.daemon": children == "fresh"}):
        cluster = LocalCluster(n_workers=2, threads_per_worker=1, processes=True, dashboard_address=None)
    with cluster:
        for n in counts:
            most, done = [0, 0], threading.Event()
            watcher = threading.Thread(target=_watch, args=(cluster.scheduler, most, done), daemon=True)
            watcher.start()
            shutil.rmtree(keep / f"dask{n}", ignore_errors=True)  # a fresh sweep, not a resume of an earlier one
            cmd = [sys.executable, __file__, "--dask-client", cluster.scheduler_address, str(n), str(keep / f"dask{n}"),
                   kind]
            c0 = time.process_time()  # this process's: the scheduler's (and the watcher's, polling every 5 ms)
            proc = subprocess.run(cmd, capture_output=True, text=True, env=dict(os.environ, MPLBACKEND="Agg"))
            scheduler_cpu = time.process_time() - c0
            done.set()
            watcher.join()
            if proc.returncode:
                raise SystemExit(f"dask client for {n} runs failed: {proc.stderr[-2000:]}")
            row = json.loads(proc.stdout.strip().splitlines()[-1])
            row["most_tasks_on_scheduler"], row["most_runs_on_scheduler"] = most
            row["scheduler_cpu_per_run_ms"] = 1e3 * scheduler_cpu / n
            out.append(row)
    return out


#: the target's bound on what the sweep holds in flight on the scheduler, per worker
#: thread: Dask tasks (the issue's "a few times the worker threads") and the runs in them
#: (``cosim.sweep.dask_exec``: ``IN_FLIGHT_PER_THREAD`` tasks, each of at most ``MAX_BATCH`` runs)
BOUND_TASKS_PER_THREAD, BOUND_RUNS_PER_THREAD = 4, 64
#: how much more the client's RSS while the runs run may be at the largest count than at
#: the smallest [MB]. The sweep's plan is made run by run as it is needed
#: (``cosim.sweep.spec.Runs``, ``cosim.sweep.execute.Tasks``); what does grow with the
#: run count is the ids of the runs started (``Tally``, some 110 B a run: 1 MB at 1e4),
#: the synthetic sweep's own dimension of one level a run (0.3 MB at 1e4) and the Dask
#: client's bookkeeping: 4.3 MB from 1e3 to 1e4 runs measured; the rest is slack for the
#: allocator. Plans made up front, a run and a task dict each, measured 13.5 MB more
#: (about 1.2 kB a run), a client that holds a future and a result per run (everything
#: submitted at once) 84 MB more.
RSS_SLACK_MB = 8.0


def dask_bound(threads: int = 2) -> tuple[int, int]:
    """(Dask tasks, runs) the sweep may have in flight on ``threads`` worker threads
    (``BOUND_TASKS_PER_THREAD``, ``BOUND_RUNS_PER_THREAD``)."""
    return BOUND_TASKS_PER_THREAD * threads, BOUND_RUNS_PER_THREAD * threads


def _dask_verdicts(rows: list[dict], kind: str = "native", children: str = "warm") -> list[tuple[str, bool]]:
    what = ("synthetic runs inside the workers" if kind == "synthetic" else
            f"Fig 11 base runs of 0.05 s on native FMUs, on {children} children of the workers")
    print(f"\nDask, 2 workers x 1 thread, {what} (traces thinned there):")
    print(f"{'runs':>7} {'passed':>7} {'wall/run ms':>12} {'client CPU/run ms':>18} {'scheduler CPU/run ms':>21} "
          f"{'sched.+client ms':>17} {'client RSS MB, runs':>20} {'peak RSS MB, + tables':>22} "
          f"{'most tasks / runs in flight':>28}")
    for r in rows:
        both = r["cpu_per_run_ms"] + r["scheduler_cpu_per_run_ms"]
        flight = f"{r['most_tasks_on_scheduler']} / {r['most_runs_on_scheduler']}"
        print(f"{r['runs']:>7} {r['passed']:>7} {r['wall_per_run_ms']:>12.2f} {r['cpu_per_run_ms']:>18.2f} "
              f"{r['scheduler_cpu_per_run_ms']:>21.2f} {both:>17.2f} {r['running_rss_mb']:>20.1f} "
              f"{r['peak_rss_mb']:>22.1f} {flight:>28}")
    lo, hi = rows[0]["running_rss_mb"], rows[-1]["running_rss_mb"]
    flat = hi <= lo + RSS_SLACK_MB
    tasks, runs = dask_bound()
    bounded = all(r["most_tasks_on_scheduler"] <= tasks and r["most_runs_on_scheduler"] <= runs for r in rows)
    complete = all(r["passed"] == r["runs"] for r in rows)
    return [(f"client RSS while running {hi:.0f} MB at {rows[-1]['runs']} runs vs {lo:.0f} MB at {rows[0]['runs']}"
             f" (at most {RSS_SLACK_MB:.0f} MB more)", flat),
            (f"in flight on the scheduler <= {tasks} Dask tasks and {runs} runs (2 worker threads)", bounded),
            ("every run recorded and passed", complete)]


# --------------------------------------------------------------------------- bookkeeping
def _synthetic_task(i: int, ledger: Path, digest: str) -> dict:
    return {"run_id": f"{i:05d}-synthetic", "index": i, "values": {"amp": 0.1}, "overrides": {"a.b": i},
            "base": "base.toml", "base_sha256": digest, "out_dir": "", "ledger": str(ledger), "invocation": "bench"}


def bookkeeping_once(n: int, rows: int, folder: Path) -> tuple[float, float]:
    """(CPU, wall) [s] per run of ledger record + dataset add over ``n`` runs of ``rows`` rows."""
    from cosim.sweep.dataset import TraceWriter
    from cosim.sweep.ledger import Ledger, record

    shutil.rmtree(folder, ignore_errors=True)
    folder.mkdir(parents=True)
    ledger = Ledger(folder / "runs.sqlite")
    tasks = [_synthetic_task(i, ledger.path, "0" * 64) for i in range(n)]
    ledger.plan(tasks)
    writer = TraceWriter(folder, ledger, 0.01)
    t = np.round(np.arange(rows) * 1e-3, 12)
    series = {"time": t, "plant.x": np.sin(t), "ctrl.u": np.cos(t), "signal.ref": np.ones_like(t)}
    summary = {"status": "ok", "checks": [{"kind": "envelope", "passed": True}], "metrics": {"x": {"final": 1.0}}}
    c0, t0 = time.process_time(), time.perf_counter()
    for task in tasks:
        record(task["ledger"], {**task, "status": "ok", "error": "", "attempts": 1}, summary)
        writer.add(task["run_id"], folder / "none", series)
    writer.flush()
    cpu, wall = time.process_time() - c0, time.perf_counter() - t0
    ledger.close()
    return cpu / n, wall / n


def section_bookkeeping(n: int, keep: Path, repeat: int = 3) -> list[tuple[str, bool]]:
    print(f"\nper-run bookkeeping, {n} runs (ledger record in a connection of its own + dataset write):")
    verdicts = []
    for rows, what in ((51, "0.05 s at 1 ms"), (20001, "20 s at 1 ms (Fig 11)")):
        m = n if rows < 1000 else max(1, n // 20)
        res = [bookkeeping_once(m, rows, keep / "bookkeeping") for _ in range(repeat)]
        cpu, wall = statistics.median(r[0] for r in res), statistics.median(r[1] for r in res)
        size = du(keep / "bookkeeping") / m
        print(f"  {what:>22}, {m} runs: CPU {1e3 * cpu:.3f} ms/run, wall {1e3 * wall:.3f} ms/run, "
              f"{size / 1e3:.1f} kB/run on disk")
        if rows < 1000:
            verdicts.append((f"bookkeeping {1e3 * cpu:.2f} ms CPU per run at {n} runs (<= 2 ms)", cpu <= 2e-3))
    return verdicts


# --------------------------------------------------------------------------- resume
#: the sweep of the resume section with the default runner: the Fig 11 base scenario on
#: native FMUs, 0.05 s of simulated time a run
NATIVE_SET = '[set]\n"experiment.stop_time" = 0.05\n"output.plot" = false\n'


def _fresh_cpu(code: str) -> float:
    """CPU time [s] of ``code`` in a fresh interpreter (it prints it)."""
    out = subprocess.run([sys.executable, "-c", "import time; c = time.process_time()\n" + code +
                          "\nprint(time.process_time() - c)"], capture_output=True, text=True, check=True, cwd=ROOT)
    return float(out.stdout.split()[-1])


def _first_start(ledger: Path, setup: str, proc) -> float | None:
    """The ``time.time()`` at which the first run recorded by another invocation than
    ``setup`` started (its record's instant less its process wall time); polled until
    one is recorded or ``proc`` ends."""
    import sqlite3

    con = sqlite3.connect(f"file:{ledger}?mode=ro", uri=True, timeout=60)
    try:
        while True:
            row = con.execute("SELECT finished - process_wall_time FROM runs WHERE invocation != ? AND status IN "
                              "('ok', 'check_failed', 'fmu_error', 'error') ORDER BY finished LIMIT 1",
                              (setup,)).fetchone()
            if row is not None or proc.poll() is not None:
                return None if row is None else float(row[0])
            time.sleep(0.01)
    finally:
        con.close()


def _half_done(folder: Path, n: int, runner: str, backend: str | None) -> Path:
    """A sweep of ``n`` runs with its first half recorded as an earlier invocation leaves
    them (ledger and dataset); the sweep file."""
    from cosim.sweep.cli import _Store, _tasks
    from cosim.sweep.spec import load_sweep

    shutil.rmtree(folder, ignore_errors=True)
    path = write_sweep(folder, n)
    if runner != RUNNER:
        base = (ROOT / "scenarios" / "fig11_base_ftc.toml").as_posix()
        path.write_text(path.read_text().replace('"base.toml"', f'"{base}"') + NATIVE_SET)
    spec = load_sweep(path)
    store = _Store(spec, folder / "res", keep_runs=False)
    tasks, _, _ = _tasks(spec, spec.runs(), store, runner, None, 0, backend, False)
    t = np.round(np.arange(6) * 1e-2, 12)
    summary = {"status": "ok", "checks": [], "metrics": {}}
    for task in tasks[: n // 2]:
        store.ledger.record({**task, "status": "ok", "error": "", "attempts": 1}, summary)
        store.writer.add(task["run_id"], folder / "none", {"time": t, "plant.x": t})
    store.flush()
    store.close()
    return path


def resume_once(n: int, folder: Path, runner: str, backend: str | None) -> dict:
    """Half of an ``n``-run sweep recorded; the time from the command's start to its first
    new run's start [s], and the ledger's part of it (in this process)."""
    from cosim.sweep.cli import _Store, _tasks
    from cosim.sweep.spec import load_sweep

    path = _half_done(folder, n, runner, backend)
    setup = _Store(load_sweep(path), folder / "res", keep_runs=False)
    invocations = {r["invocation"] for r in setup.ledger.results().values()}
    setup.close()
    t0 = time.perf_counter()  # the ledger's part of a resume: open it, enter the tasks, choose those to run
    spec = load_sweep(path)
    store = _Store(spec, folder / "res", keep_runs=False)
    _, todo, _ = _tasks(spec, spec.runs(), store, runner, None, 0, backend, False)
    store.close()
    ledger_s = time.perf_counter() - t0
    cmd = [sys.executable, "-m", "cosim.sweep", str(path), "-o", str(folder / "res"), "-q", "--no-figures", "-j", "2"]
    cmd += ["--runner", runner] + (["--backend", backend] if backend else [])
    t0 = time.time()
    proc = subprocess.Popen(cmd, stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True, start_new_session=True)
    first = _first_start(folder / "res" / "runs.sqlite", invocations.pop(), proc)
    if proc.poll() is None:
        os.kill(proc.pid, signal.SIGINT)  # the first new run is recorded: stop the sweep
    _, err = proc.communicate(timeout=600)
    if first is None:
        raise SystemExit(f"resume: no new run was recorded (exit {proc.returncode}): {err[-2000:]}")
    return {"first_s": first - t0, "ledger_s": ledger_s, "todo": len(todo)}


def section_resume(n: int, keep: Path, repeat: int = 3) -> list[tuple[str, bool]]:
    """Resume of an ``n``-run sweep half done, with the synthetic runner and with the
    default one on native FMUs: the median over ``repeat`` of the time from the
    command's start to its first new run, and where it goes."""
    from cosim.sweep.pool import preload

    print(f"\nresume of a {n}-run sweep with {n // 2} recorded, 2 workers (median of {repeat}):")
    imports = statistics.median(_fresh_cpu("import cosim.sweep.cli") for _ in range(repeat))
    print(f"  the command's imports: {imports:.2f} s CPU (a fresh interpreter importing cosim.sweep.cli)")
    verdicts = []
    for what, runner, backend in (("synthetic runner", RUNNER, None), ("default runner, native FMUs",
                                                                       "cosim.run:run_file", "native")):
        code = "\n".join(f"import {m}" for m in preload(runner))
        if runner == RUNNER:
            code += f"\nfrom cosim.sweep.execute import resolve_runner; resolve_runner({runner!r})"
        server = statistics.median(_fresh_cpu(code) for _ in range(repeat))
        res = [resume_once(n, keep / "resume", runner, backend) for _ in range(repeat)]
        first = statistics.median(r["first_s"] for r in res)
        ledger_s = statistics.median(r["ledger_s"] for r in res)
        each = ", ".join(f"{r['first_s']:.2f}" for r in res)
        print(f"  {what}: first new run {first:.2f} s after the command (runs {each}); "
              f"beside it the pool's forkserver preloading {server:.2f} s CPU, the sweep file, the ledger and"
              f" choosing the {res[0]['todo']} runs to run {ledger_s:.2f} s")
        if runner == RUNNER:
            verdicts += [(f"resume: first new run {first:.2f} s after the command starts (< 2 s)", first < 2.0),
                         (f"resume: the ledger's part {ledger_s:.2f} s (< 1 s)", ledger_s < 1.0)]
    return verdicts


# --------------------------------------------------------------------------- fig11
class _Folders:
    """Traces read from the runs' full-resolution folders (the per-run layout)."""

    def __init__(self, runs_dir: Path):
        self.runs_dir = runs_dir

    def series(self, run_id: str):
        from cosim.sweep.report import load_series

        return load_series(self.runs_dir / run_id)


def _pixels_differing(a: Path, b: Path) -> float:
    import matplotlib.image as mpimg

    x, y = mpimg.imread(a)[..., :3], mpimg.imread(b)[..., :3]
    if x.shape != y.shape:
        return 1.0
    return float(np.mean(np.max(np.abs(x - y), axis=-1) > 0.1))


def _envelope_difference_mm(spec, out: Path, rows) -> float:
    """Max |bound from the 10 ms reference - bound from the 1 ms reference at the same instants| [mm]."""
    from cosim.sweep.dataset import TraceReader
    from cosim.sweep.ledger import Ledger
    from cosim.sweep.report import _Envelopes, _panels

    ledger = Ledger(out / "runs.sqlite")
    reader, folders = TraceReader(out, ledger.places()), _Folders(out / "runs")
    ledger.close()
    worst = 0.0
    for p in _panels(spec):
        if not isinstance(p.get("envelope"), str):
            continue
        env = _Envelopes(spec.base)
        for row in rows[:: max(1, len(rows) // 9)]:
            coarse, fine = reader.series(row["run_id"]), folders.series(row["run_id"])
            bc, bf = env.bounds(p["envelope"], coarse), env.bounds(p["envelope"], fine)
            if bc is None or bf is None:
                continue
            k = int(round((coarse["time"][1] - coarse["time"][0]) / (fine["time"][1] - fine["time"][0])))
            for c, f in zip(bc, bf):
                n = min(len(c), len(f[::k]))
                worst = max(worst, float(np.max(np.abs(c[:n] - f[::k][:n]))) * float(p.get("scale", 1.0)))
    return worst


def section_fig11(n_runs: int | None, keep: Path) -> tuple[list[tuple[str, bool]], dict]:
    from cosim.sweep.dataset import TraceReader
    from cosim.sweep.ledger import Ledger
    from cosim.sweep.report import collect, plot_responses
    from cosim.sweep.spec import load_sweep

    out = keep / "fig11"
    shutil.rmtree(out, ignore_errors=True)
    sweep = ROOT / "scenarios" / "fig11_ftc_sweep.toml"
    cmd = [sys.executable, "-m", "cosim.sweep", str(sweep), "--backend", "native", "--keep-runs", "-o", str(out), "-q"]
    if n_runs:
        cmd += ["--limit", str(n_runs)]
    t0 = time.perf_counter()
    proc = subprocess.run(cmd, capture_output=True, text=True)
    wall = time.perf_counter() - t0
    if proc.returncode not in (0, 1):
        raise SystemExit(f"fig11 sweep failed: {proc.stderr[-2000:]}")
    summary = json.loads((out / "summary.json").read_text())
    runs = summary["runs"]
    kept, full = du(out, exclude="runs"), du(out / "runs")
    spec = load_sweep(sweep)
    ledger = Ledger(out / "runs.sqlite")
    rows = collect(spec, spec.runs()[:runs], ledger)
    walls = [r["process_wall_time"] for r in ledger.results().values() if r["process_wall_time"]]
    ledger.close()
    from cosim.sweep.report import load_series

    c0 = time.process_time()  # what the sweep's process spends reading one run's full-resolution CSV
    for row in rows[:20]:
        load_series(out / "runs" / row["run_id"])
    parse_s = (time.process_time() - c0) / min(20, len(rows))
    scratch = keep / "fig11-figures"
    shutil.rmtree(scratch, ignore_errors=True)
    (scratch / "folders").mkdir(parents=True)
    (scratch / "dataset").mkdir()
    ledger = Ledger(out / "runs.sqlite")
    a = plot_responses(spec, rows, TraceReader(out, ledger.places()), scratch / "dataset")
    ledger.close()
    b = plot_responses(spec, rows, _Folders(out / "runs"), scratch / "folders")
    pixels = _pixels_differing(a, b)
    env_mm = _envelope_difference_mm(spec, out, rows)
    scaled = kept * 243 / runs
    print(f"\nFig 11 FTC sweep, native, {runs} runs ({wall:.0f} s wall, {summary['passed']} passed):")
    print(f"  default layout (ledger, trace dataset, tables, report, figures): {kept / 1e6:.2f} MB"
          f" ({scaled / 1e6:.2f} MB for 243 runs)")
    print(f"  per-run folders at full resolution (--keep-runs, the per-run layout): {full / 1e6:.1f} MB")
    print(f"  response figure from the dataset vs from the full-resolution folders: {100 * pixels:.3f} % of pixels"
          f" differ; max |envelope difference| {env_mm:.3g} mm")
    facts = {"bytes_per_run": kept / runs, "run_wall_s": statistics.median(walls) if walls else None,
             "parse_s": parse_s, "sweep_wall_s": wall, "runs": runs}
    return [(f"Fig 11 on disk {scaled / 1e6:.1f} MB for 243 runs (<= 20 MB)", scaled <= 20e6),
            (f"figures match: {100 * pixels:.2f} % of pixels differ (< 1 %)", pixels < 0.01)], facts


def projection(fig11: dict | None, dask_rows: list[dict] | None) -> None:
    """1e6 Fig 11 runs on 100 workers, from the measured per-run figures."""
    if not fig11 or fig11.get("run_wall_s") is None:
        return
    n, workers = 1_000_000, 100
    run_s = fig11["run_wall_s"] + fig11["parse_s"]  # the worker reads and thins the run's traces
    print(f"\nprojection, {n:.0e} Fig 11 runs on {workers} workers:")
    print(f"  runs: {n:.0e} x ({fig11['run_wall_s']:.3f} s, median wall of a run's process here, + "
          f"{1e3 * fig11['parse_s']:.1f} ms, the worker reading its 1 ms CSV) / {workers} workers ="
          f" {n * run_s / workers / 3600:.2f} h")
    if dask_rows:
        sched = dask_rows[-1]["cpu_per_run_ms"] + dask_rows[-1]["scheduler_cpu_per_run_ms"]
        client_s = sched / 1e3 + 1.0e-3
        print(f"  scheduler and client, serial: {sched:.1f} ms (Dask round trip, ledger, dataset of the synthetic"
              f" run) + 1.0 ms (the dataset write of a Fig 11 run at 10 ms) = {1e3 * client_s:.1f} ms a run:"
              f" {n * client_s / 3600:.2f} h; they keep up with the workers while that is < "
              f"{1e3 * run_s / workers:.1f} ms (a run's wall / workers)")
        print(f"  wall: about max of the two, {max(n * run_s / workers, n * client_s) / 3600:.2f} h")
    print(f"  disk: {n:.0e} x {fig11['bytes_per_run'] / 1e3:.1f} kB = {n * fig11['bytes_per_run'] / 1e9:.0f} GB"
          f" (ledger, trace dataset, tables, report), {n // 256} part files of 256 runs")


def main(argv=None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    ap.add_argument("--fig11-runs", type=int, help="only the first N runs of the Fig 11 sweep (default all 243)")
    ap.add_argument("--runs", type=int, default=10_000, help="runs of the bookkeeping and resume sections")
    ap.add_argument("--dask", default="1000,10000", help="run counts of the Dask section")
    ap.add_argument("--dask-runs", choices=("native", "synthetic"), default="native",
                    help="runs of the Dask section: the default runner on native FMUs, or synthetic runs inside "
                         "the workers (default %(default)s)")
    ap.add_argument("--dask-children", choices=("warm", "fresh"), default="warm",
                    help="the Dask workers run each task on a warm child, or in a fresh interpreter (default "
                         "%(default)s)")
    ap.add_argument("--skip", default="", help="sections to skip: fig11,bookkeeping,resume,dask")
    ap.add_argument("--keep", help="folder for the sweeps (default a temporary one, removed)")
    ap.add_argument("--dask-client", nargs=4, metavar=("ADDRESS", "N", "DIR", "KIND"), help=argparse.SUPPRESS)
    args = ap.parse_args(argv)
    if args.dask_client:
        address, n, folder, kind = args.dask_client
        print(json.dumps(dask_client(address, int(n), Path(folder), kind)))
        return 0
    skip = set(filter(None, args.skip.split(",")))
    keep = Path(args.keep) if args.keep else Path(tempfile.mkdtemp(prefix="sweep-scale-"))
    verdicts, fig11, dask_rows = [], None, None
    try:
        if "fig11" not in skip:
            v, fig11 = section_fig11(args.fig11_runs, keep)
            verdicts += v
        if "bookkeeping" not in skip:
            verdicts += section_bookkeeping(args.runs, keep)
        if "resume" not in skip:
            verdicts += section_resume(args.runs, keep)
        if "dask" not in skip:
            counts = [int(c) for c in args.dask.split(",")]
            dask_rows = dask_counts(counts, keep, args.dask_runs, args.dask_children)
            verdicts += _dask_verdicts(dask_rows, args.dask_runs, args.dask_children)
        projection(fig11, dask_rows)
    finally:
        if not args.keep:
            shutil.rmtree(keep, ignore_errors=True)
    print("\ntargets:")
    for text, ok in verdicts:
        print(f"  {'ok  ' if ok else 'MISS'} {text}")
    return 0 if all(ok for _, ok in verdicts) else 1


if __name__ == "__main__":
    sys.exit(main())
