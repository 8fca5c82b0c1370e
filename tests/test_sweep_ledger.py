"""The sweep's run ledger (SQLite) and trace dataset (Parquet): round trip, resume,
concurrent writers, a killed sweep, an earlier sweep's folder, bounded Dask submission.

The runner is the fake master of ``tests/test_sweep_exec.py`` (51 rows at 0.1 s).
"""
from __future__ import annotations

import json
import multiprocessing
import os
import signal
import sqlite3
import subprocess
import sys
import time
from pathlib import Path

import numpy as np
import pytest

from cosim.sweep import dask_exec, main, run_sweep
from cosim.sweep.dask_exec import write_files
from cosim.sweep.dataset import TRACES, TraceReader
from cosim.sweep.ledger import LEDGER, Ledger, record

from .test_sweep_exec import RUNNER, read_csv, recorded, write_sweep

ROOT = Path(__file__).resolve().parent.parent


def interval_sweep(tmp_path, extra=""):
    """The fake sweep (6 runs) keeping every second row (0.2 s of the runner's 0.1 s)."""
    path = write_sweep(tmp_path, extra)
    path.write_text("trace_interval = 0.2\n" + path.read_text(), encoding="utf-8")
    return path


def csv_series(path: Path) -> dict:
    header = path.read_text().splitlines()[0].split(",")
    data = np.loadtxt(path, delimiter=",", skiprows=1, ndmin=2)
    return {h: data[:, i] for i, h in enumerate(header)}


def integrity(out: Path) -> str:
    con = sqlite3.connect(out / LEDGER)
    try:
        return con.execute("PRAGMA integrity_check").fetchone()[0]
    finally:
        con.close()


def test_traces_round_trip_at_the_trace_interval(tmp_path, capsys):
    """Every run's traces come back from the dataset as the recorded rows at 0.2 s, to
    the bit; ``eha-sweep show`` reads one back, prints it, writes CSV and PNG."""
    out = tmp_path / "res"
    s = run_sweep(interval_sweep(tmp_path), output=out, workers=2, runner=RUNNER, progress=False, keep_runs=True)
    assert s["runs"] == 6 and sorted(p.name for p in (out / TRACES).iterdir()) == ["part-000000.parquet"]
    ledger = Ledger(out / LEDGER)
    places = ledger.places()
    ledger.close()
    reader = TraceReader(out, places)
    for row in read_csv(out / "runs.csv"):
        full = csv_series(out / "runs" / row["run_id"] / "results.csv")
        got = reader.series(row["run_id"])
        assert list(got) == list(full) and len(got["time"]) == 26
        for name, values in full.items():
            assert np.array_equal(got[name], values[::2]), name
    import pyarrow.parquet as pq

    pf = pq.ParquetFile(out / TRACES / "part-000000.parquet")
    assert pf.metadata.num_row_groups == 6 and pf.metadata.row_group(0).column(1).compression == "ZSTD"
    rid = read_csv(out / "runs.csv")[4]["run_id"]
    assert main(["show", str(out), rid, "--csv", str(tmp_path / "one.csv"), "--plot"]) == 0
    lines = capsys.readouterr().out.splitlines()
    assert lines[0] == f"run {rid} (index 4): ok" and "  amp = 0.1" in lines
    assert "26 rows, t = 0 .. 5 s every 0.2 s; plant.x, env.lower, env.upper" in lines[3]
    back = csv_series(tmp_path / "one.csv")
    assert np.array_equal(back["plant.x"], csv_series(out / "runs" / rid / "results.csv")["plant.x"][::2])
    assert (out / f"{rid}.png").stat().st_size > 1000
    assert main(["show", str(out), "4"]) == 0 and capsys.readouterr().out.startswith(f"run {rid} (index 4)")
    assert main(["show", str(out), "nope"]) == 2
    assert capsys.readouterr().err == f"error: {out}: no run 'nope' in runs.sqlite\n"
    assert main(["show", str(tmp_path), "1"]) == 2
    assert "no runs.sqlite (not the results directory of a sweep)" in capsys.readouterr().err


def test_run_folders_go_once_traced_and_errored_ones_stay(tmp_path, monkeypatch):
    """By default the dataset holds the traces: the folders of finished runs are
    removed but for the worst runs' (the report links their reports, ranked by the
    summaries their ledger rows hold: the sweep reads no run's summary.json), that of a
    run that raised stays (its traceback); the figure is drawn from the dataset."""
    from cosim.sweep import cli

    def no_read(run_dir):
        raise AssertionError(f"summary.json of {run_dir} read again")

    monkeypatch.setattr(cli, "load_summary", no_read)
    extra = """
    [dimension.mode]
    target = "fake.mode"
    values = ["ok", "raise"]
    """
    out = tmp_path / "res"
    s = run_sweep(interval_sweep(tmp_path, extra), output=out, workers=2, runner=RUNNER, progress=False)
    assert (s["runs"], s["errored"]) == (12, 6)
    left = sorted(p.name for p in (out / "runs").iterdir())
    errored = sorted(r["run_id"] for r in read_csv(out / "runs.csv") if r["status"] == "error")
    worst = sorted(w["run_id"] for w in s["worst"])
    assert worst and left == sorted(errored + worst)
    assert all((out / "runs" / r / "error.txt").is_file() for r in errored)
    assert s["figures"][0] == "responses.png" and (out / "responses.png").stat().st_size > 10_000


def test_resume_retries_and_rerun_failed_query_the_ledger(tmp_path):
    """A second invocation keeps what the ledger holds; --rerun-failed runs the failed
    ones again and their new results replace the old rows."""
    path = interval_sweep(tmp_path)
    out = tmp_path / "res"
    first = run_sweep(path, output=out, workers=2, runner=RUNNER, progress=False, figures=False)
    assert (first["executed"], first["failed"]) == (6, 2)
    again = run_sweep(path, output=out, workers=2, runner=RUNNER, progress=False, figures=False)
    assert (again["executed"], again["skipped_finished"]) == (0, 6)
    rerun = run_sweep(path, output=out, workers=2, runner=RUNNER, progress=False, figures=False, rerun_failed=True)
    assert (rerun["executed"], rerun["rerun"], rerun["skipped_finished"]) == (2, 2, 4)
    con = sqlite3.connect(out / LEDGER)
    rows = con.execute("SELECT status, COUNT(DISTINCT invocation), COUNT(*) FROM runs GROUP BY status").fetchall()
    con.close()
    assert sorted(rows) == [("check_failed", 1, 2), ("ok", 1, 4)]  # the failed ones: the last invocation's


def _writer(path: str, first: int, n: int) -> None:
    for i in range(first, first + n):
        marker = {"run_id": f"r{i:05d}", "index": i, "values": {"i": i}, "overrides": {"k": i},
                  "base_sha256": "0" * 64, "status": "ok", "error": "", "attempts": 1, "invocation": "x"}
        record(path, marker, {"metrics": {"i": i}})


def test_concurrent_writers_never_corrupt_the_ledger(tmp_path):
    """Four processes record 300 runs each while the sweep's own connection enters runs
    and places traces: every row is there, whole, and the file checks clean."""
    path = tmp_path / LEDGER
    ledger = Ledger(path)
    ctx = multiprocessing.get_context("spawn")
    procs = [ctx.Process(target=_writer, args=(str(path), 300 * k, 300)) for k in range(4)]
    for p in procs:
        p.start()
    tasks = [{"run_id": f"p{i:05d}", "index": i, "values": {}, "overrides": {}, "base_sha256": "0" * 64}
             for i in range(2000)]
    for k in range(0, 2000, 100):
        ledger.plan(tasks[k:k + 100])
        ledger.set_traces((t["run_id"], "part-000000.parquet", j) for j, t in enumerate(tasks[k:k + 100]))
    for p in procs:
        p.join(timeout=120)
        assert p.exitcode == 0
    rows = ledger.results()
    ledger.close()
    assert integrity(tmp_path) == "ok"
    written = {rid: r for rid, r in rows.items() if rid.startswith("r")}
    assert len(written) == 1200 and all(json.loads(r["summary"])["metrics"]["i"] == r["idx"] for r in written.values())
    assert len(Ledger(path).places()) == 2000


def test_a_killed_sweep_leaves_a_consistent_ledger_and_the_rerun_completes(tmp_path):
    """SIGKILL of the sweep (no chance to write anything) after two runs: the ledger
    checks clean, the finished runs keep their results and their traces reach the
    dataset on the rerun (from their folders), the rest run."""
    path = interval_sweep(tmp_path, '\n[set]\n"fake.mode" = "sleep"\n')
    out = tmp_path / "res"
    proc = subprocess.Popen([sys.executable, "-m", "cosim.sweep", str(path), "-o", str(out), "-j", "2", "--runner",
                             RUNNER, "-q"], stdout=subprocess.DEVNULL, stderr=subprocess.DEVNULL)
    deadline = time.monotonic() + 60
    while recorded(out) < 2:
        assert time.monotonic() < deadline and proc.poll() is None
        time.sleep(0.02)
    os.kill(proc.pid, signal.SIGKILL)
    proc.wait()
    # the runs under way (their workers have their own sessions) end and record: wait
    # until the count holds for 2 s
    done, since, deadline = recorded(out), time.monotonic(), time.monotonic() + 30
    while time.monotonic() - since < 2.0 and time.monotonic() < deadline:
        time.sleep(0.1)
        if recorded(out) != done:
            done, since = recorded(out), time.monotonic()
    assert integrity(out) == "ok"
    assert not (out / TRACES).exists() or not list((out / TRACES).glob("*.parquet"))  # nothing was flushed
    again = run_sweep(path, output=out, workers=2, runner=RUNNER, progress=False, figures=False)
    assert again["executed"] == 6 - done and again["runs"] == 6 and again["passed"] + again["failed"] == 6
    ledger = Ledger(out / LEDGER)
    assert len(ledger.places()) == 6 and not ledger.untraced()
    ledger.close()
    # the folders left are worst runs' (those of the rerun; the first invocation's went
    # when their traces were recovered)
    assert {p.name for p in (out / "runs").iterdir()} <= {w["run_id"] for w in again["worst"]}


def test_a_results_folder_of_an_earlier_sweep_is_taken_over(tmp_path):
    """A folder per run with its sweep_run.json and no ledger (what eha-sweep wrote
    before the ledger): its runs are recorded, their traces go to the dataset, nothing
    runs again; a ledger that is not one is refused with one line."""
    path = interval_sweep(tmp_path)
    out = tmp_path / "res"
    run_sweep(path, output=out, workers=2, runner=RUNNER, progress=False, figures=False, keep_runs=True)
    ledger = Ledger(out / LEDGER)
    for rid, row in ledger.results().items():
        marker = {"run_id": rid, "index": row["idx"], "values": json.loads(row["run_values"]),
                  "overrides": json.loads(row["overrides"]), "base": str(path.with_name("base.toml")),
                  "base_sha256": row["base_sha256"], "status": row["status"], "error": "",
                  "process_wall_time": 0.1}
        (out / "runs" / rid / "sweep_run.json").write_text(json.dumps(marker))
    ledger.close()
    before = read_csv(out / "runs.csv")
    for p in [*out.glob(f"{LEDGER}*"), *out.glob(f"{TRACES}/*")]:
        p.unlink()
    again = run_sweep(path, output=out, workers=2, runner=RUNNER, progress=False, figures=False)
    assert (again["executed"], again["skipped_finished"]) == (0, 6)
    assert [(r["run_id"], r["status"], r["max_x"]) for r in read_csv(out / "runs.csv")] == [
        (r["run_id"], r["status"], r["max_x"]) for r in before]
    ledger = Ledger(out / LEDGER)
    assert len(ledger.places()) == 6
    ledger.close()
    assert not list((out / "runs").iterdir())  # taken over: the dataset holds them now
    (out / LEDGER).write_bytes(b"not a database, but 32 bytes long or more......")
    assert main([str(path), "-o", str(out), "--runner", RUNNER, "-q"]) == 4


def test_a_bad_trace_interval_is_one_line(tmp_path, capsys):
    path = write_sweep(tmp_path)
    path.write_text("trace_interval = -1\n" + path.read_text(), encoding="utf-8")
    assert main([str(path), "--runner", RUNNER, "-q"]) == 2
    err = capsys.readouterr().err.splitlines()
    assert len(err) == 1 and err[0].startswith("error: sweep.toml: trace_interval:"), err


@pytest.mark.slow
def test_dask_client_memory_is_flat_in_the_run_count(tmp_path):
    """A LocalCluster of 2 workers, the sweep's client a process of its own, 1e3 and 1e4
    synthetic runs of 0.05 s (``benchmarks/sweep_scale.py``: its synthetic runner,
    executed inside the workers, so that what runs is the scheduler, the client, the
    ledger and the dataset): every run recorded; the scheduler never holds more than 4
    Dask tasks per worker thread, nor more than 64 runs per worker thread in them (the
    runs go in batches of up to 16 a task); the client's peak RSS while the runs run is
    at most ``sweep_scale.RSS_SLACK_MB`` (8 MB) higher at 1e4 runs than at 1e3: the
    sweep's plan is made run by run as it is needed, where plans made up front measured
    13.5 MB more and a client holding a future and result per run 84 MB more. About 60 s
    on 2 shared cores."""
    sys.path.insert(0, str(ROOT / "benchmarks"))
    try:
        import sweep_scale
    finally:
        sys.path.remove(str(ROOT / "benchmarks"))
    small, large = sweep_scale.dask_counts([1000, 10_000], tmp_path, kind="synthetic")
    assert small["passed"] == 1000 and large["passed"] == 10_000
    tasks, runs = sweep_scale.dask_bound(threads=2)  # 8 Dask tasks, 128 runs
    for row in (small, large):
        assert row["most_tasks_on_scheduler"] <= tasks and row["most_runs_on_scheduler"] <= runs, row
    assert large["running_rss_mb"] <= small["running_rss_mb"] + sweep_scale.RSS_SLACK_MB, (small, large)


@pytest.mark.slow
def test_dask_workers_send_the_traces_thinned_and_the_client_reads_no_results_file(tmp_path, monkeypatch):
    """On Dask the workers thin each run's traces to the trace interval and send them
    with the run's result, 4 runs to a Dask task: the sweep's process parses no results
    file, its dataset holds the traces the local pool's does, to the bit, and the only
    run folders it writes are those it keeps (the worst runs', with their summary and no
    results file)."""
    from distributed import LocalCluster

    from cosim.sweep import cli

    path = write_sweep(tmp_path, gains=(1.5, 1.2, 1.1, 1.05, 1.02, 1.0))  # 12 runs, the worst first
    path.write_text("trace_interval = 0.2\n" + path.read_text(), encoding="utf-8")
    local = run_sweep(path, output=tmp_path / "local", workers=2, runner=RUNNER, progress=False, figures=False)

    def no_parse(run_dir):
        raise AssertionError(f"the sweep's process parsed the results file of {run_dir}")

    monkeypatch.setattr(cli, "load_series", no_parse)
    monkeypatch.setattr(dask_exec, "batch_size", lambda remaining, threads, run_s: 4)  # 3 Dask tasks of 4 runs
    written = []
    monkeypatch.setattr(cli, "write_files", lambda out, files: written.append(out.name) or write_files(out, files))
    with LocalCluster(n_workers=2, threads_per_worker=1, processes=True, dashboard_address=None) as cluster:
        dask = run_sweep(path, output=tmp_path / "dask", scheduler=cluster.scheduler_address, runner=RUNNER,
                         progress=False, figures=False)
    assert dask["runs"] == local["runs"] == 12 and dask["passed"] == local["passed"]
    readers = {}
    for name in ("local", "dask"):
        ledger = Ledger(tmp_path / name / LEDGER)
        readers[name] = TraceReader(tmp_path / name, ledger.places())
        ledger.close()
    for row in read_csv(tmp_path / "dask" / "runs.csv"):
        a, b = readers["local"].series(row["run_id"]), readers["dask"].series(row["run_id"])
        assert list(a) == list(b) and len(a["time"]) == 26
        assert all(np.array_equal(a[k], b[k]) for k in a), row["run_id"]
    # written: the runs among the 5 worst so far when they arrived (in the order the ledger recorded them)
    rows = {r["run_id"]: r for r in read_csv(tmp_path / "dask" / "runs.csv")}
    con = sqlite3.connect(tmp_path / "dask" / LEDGER)
    arrived = [r[0] for r in con.execute("SELECT run_id FROM runs ORDER BY finished")]
    con.close()
    top, entered = [], []
    for rid in arrived:
        top = sorted([*top, (-float(rows[rid]["max_violation_mm"]), int(rows[rid]["index"]), rid)])[:5]
        entered += [rid] if any(t[2] == rid for t in top) else []
    worst = {w["run_id"] for w in dask["worst"]}
    assert sorted(written) == sorted(entered) and len(entered) < 12
    assert {p.name for p in (tmp_path / "dask" / "runs").iterdir()} == worst
    assert all(sorted(p.name for p in (tmp_path / "dask" / "runs" / r).iterdir()) == ["summary.json"] for r in worst)
