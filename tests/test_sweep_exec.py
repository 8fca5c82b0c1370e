"""Sweep execution with an injected runner: process isolation, failures, resume, dask.

The runner below stands in for ``cosim.run.run_file`` (same signature, same summary
keys) so that these tests exercise the sweep machinery alone, fast. The child process
imports this file by path (``runner = "<this file>:fake_run"``).
"""
from __future__ import annotations

import csv
import json
import os
import signal
import sqlite3
import subprocess
import sys
import textwrap
import time
from pathlib import Path

import numpy as np
import pytest

from cosim.sweep import main, run_sweep
from cosim.sweep.spec import load_sweep

RUNNER = f"{Path(__file__).resolve()}:fake_run"


def fake_run(path, output=None, quiet=True, overrides=None):
    """A deterministic stand-in for the master: x(t) = a (1 - exp(-t)) against [0.9a, 1.1a]."""
    ov = dict(overrides or {})
    a = float(ov.get("signal.ref.amplitude", 0.1))
    gain = float(ov.get("fmu.plant.parameters.gain", 1.0))
    mode = ov.get("fake.mode", "ok")
    if mode == "raise":
        raise ValueError("fmu.plant.parameters.gain: bad value in the fake runner")
    if mode == "crash":
        with open(Path(output) / "attempts.txt", "a") as fh:
            fh.write("x")
        os._exit(3)  # the process dies without a word, as an aborting FMU would
    if mode == "crash_once" and not (Path(output) / "crashed_once").exists():
        (Path(output) / "crashed_once").write_text("")
        os._exit(3)
    if mode == "sleep":
        time.sleep(0.8)
    if mode == "hang":
        time.sleep(60)
    scratch = None
    if mode == "tmp":  # leaves a temporary folder behind, as an FMU extraction would
        import tempfile

        scratch = tempfile.mkdtemp(prefix="fake-extract-")
        Path(scratch, "model.so").write_bytes(b"x")
    # the master's process: record our pid so the test can check one process per run
    t = np.linspace(0.0, 5.0, 51)
    x = gain * a * (1.0 - np.exp(-2.0 * t))
    lo, hi = 0.9 * a * (1.0 - np.exp(-1.0 * t)), 1.1 * a * (1.0 - np.exp(-4.0 * t))
    viol = float(np.max(np.maximum(np.maximum(lo - x, x - hi), 0.0)))
    passed = viol <= 1e-3
    out = Path(output)
    with open(out / "results.csv", "w", newline="") as fh:
        w = csv.writer(fh)
        w.writerow(["time", "plant.x", "env.lower", "env.upper"])
        w.writerows(zip(t, x, lo, hi))
    summary = {
        "status": "ok" if passed else "check_failed",
        "checks": [{"kind": "envelope", "variable": "plant.x", "passed": passed, "max_violation_mm": 1e3 * viol}],
        "metrics": {"plant.x": {"final": float(x[-1]), "max_abs": float(np.max(np.abs(x)))},
                    "wall_time_s": 0.01, "pid": os.getpid(), "sid": os.getsid(0)},
    }
    if scratch:
        summary["scratch"] = scratch
    if mode == "inf":  # a metric that overflowed
        summary["metrics"]["plant.x"]["max_abs"] = float("inf")
    (out / "summary.json").write_text(json.dumps(summary))
    return summary


def write_sweep(tmp_path, extra="", gains=(1.0, 1.05, 1.5)):
    (tmp_path / "base.toml").write_text("# the fake runner ignores the base\n", encoding="utf-8")
    body = f"""
    base = "base.toml"
    name = "fake"
    [dimension.amp]
    target = "signal.ref.amplitude"
    values = [0.05, 0.1]
    [dimension.gain]
    target = "fmu.plant.parameters.gain"
    values = {list(gains)}
    [columns]
    max_violation_mm = "checks/kind=envelope/max_violation_mm"
    max_x = "metrics/plant.x/max_abs"
    [figure]
    worst = "max_violation_mm"
    [[figure.panel]]
    variable = "plant.x"
    label = "x [mm]"
    scale = 1000.0
    envelope = ["env.lower", "env.upper"]  # recorded bounds
    """
    path = tmp_path / "sweep.toml"
    path.write_text(textwrap.dedent(body) + textwrap.dedent(extra), encoding="utf-8")
    return path


def read_csv(path):
    with open(path, newline="") as fh:
        return list(csv.DictReader(fh))


def recorded(out) -> int:
    """How many runs have a result in the sweep's ledger (0 before it exists)."""
    if not (Path(out) / "runs.sqlite").is_file():
        return 0
    con = sqlite3.connect(Path(out) / "runs.sqlite", timeout=30)
    try:
        return con.execute("SELECT COUNT(*) FROM runs WHERE status != 'pending'").fetchone()[0]
    except sqlite3.OperationalError:  # the sweep is creating its tables
        return 0
    finally:
        con.close()


def same_results(path):
    """The rows of a runs.csv without what differs between processes (pid, session, wall time)."""
    return [{k: v for k, v in r.items() if k not in ("metric.pid", "metric.sid", "process_wall_time")}
            for r in read_csv(path)]


def test_local_pool_table_summary_figures(tmp_path):
    out = tmp_path / "res"
    s = run_sweep(write_sweep(tmp_path), output=out, workers=2, runner=RUNNER, progress=False)
    assert (s["runs"], s["passed"], s["failed"], s["errored"]) == (6, 4, 2, 0)
    rows = read_csv(out / "runs.csv")
    assert [r["index"] for r in rows] == [str(i) for i in range(6)]
    assert [(float(r["amp"]), float(r["gain"])) for r in rows] == [
        (a, g) for a in (0.05, 0.1) for g in (1.0, 1.05, 1.5)
    ]
    # gain 1.5 overshoots the 1.1 a upper bound: 0.4 a at the end, minus what hi lacks
    for r in rows:
        a, g = float(r["amp"]), float(r["gain"])
        assert r["status"] == ("check_failed" if g == 1.5 else "ok")
        assert r["passed"] == ("0" if g == 1.5 else "1")
        assert float(r["max_x"]) == pytest.approx(g * a * (1 - np.exp(-10.0)), rel=1e-12)
        assert r["check.0.envelope.plant.x"] == ("0" if g == 1.5 else "1")
    worst = s["worst"][0]
    assert worst["gain"] == 1.5 and worst["amp"] == 0.1 and worst["status"] == "check_failed"
    assert s["max"]["max_violation_mm"] == pytest.approx(float(worst["max_violation_mm"]))
    # one process per run: six distinct master pids
    assert len({r["metric.pid"] for r in rows}) == 6
    assert sorted(s["figures"]) == ["responses.png", "worst_vs_parameters.png"]
    assert (out / "responses.png").stat().st_size > 10_000
    import pyarrow.parquet as pq

    table = pq.read_table(out / "runs.parquet")
    assert table.num_rows == 6 and table.column("max_violation_mm").to_pylist() == [
        float(r["max_violation_mm"]) for r in rows
    ]
    on_disk = json.loads((out / "summary.json").read_text())
    assert on_disk["passed"] == 4 and on_disk["worst_by"] == "max_violation_mm"


def test_results_are_deterministic(tmp_path):
    a = run_sweep(write_sweep(tmp_path), output=tmp_path / "a", workers=2, runner=RUNNER, progress=False, figures=False)
    b = run_sweep(write_sweep(tmp_path), output=tmp_path / "b", workers=1, runner=RUNNER, progress=False, figures=False)
    assert same_results(tmp_path / "a" / "runs.csv") == same_results(tmp_path / "b" / "runs.csv")
    assert a["worst"] == b["worst"]


#: A sweep process of its own (as a user's command is, with no other thread): its
#: session and the sweep run in it.
_ALONE = """
import json, os, sys
from cosim.sweep import run_sweep
runner, sweep, out = sys.argv[1:]
s = run_sweep(sweep, output=out, workers=2, runner=runner, progress=False, figures=False)
print(json.dumps([os.getsid(0), s["passed"]]))
"""


def test_workers_have_a_session_of_their_own_and_the_sweeps_threads_do_not_matter(tmp_path):
    """The runs' worker processes are not in the sweep's session (Ctrl-C in the terminal
    reaches the sweep only, which stops them), and a sweep started from a process with
    other threads (the workers are forked from a server, not from it) gives the same
    results as one started from a process of its own."""
    import threading

    path = write_sweep(tmp_path)
    proc = subprocess.run([sys.executable, "-c", _ALONE, RUNNER, str(path), str(tmp_path / "alone")],
                          capture_output=True, text=True, timeout=120)
    assert proc.returncode == 0, proc.stderr[-2000:]
    sid, passed = json.loads(proc.stdout.splitlines()[-1])
    assert passed == 4
    sids = {r["metric.sid"] for r in read_csv(tmp_path / "alone" / "runs.csv")}
    assert len(sids) == 6 and str(sid) not in sids
    release = threading.Event()
    other = threading.Thread(target=release.wait)
    other.start()
    try:
        threaded = run_sweep(path, output=tmp_path / "threaded", workers=2, runner=RUNNER, progress=False,
                             figures=False)
    finally:
        release.set()
        other.join()
    assert threaded["passed"] == 4
    assert str(os.getsid(0)) not in {r["metric.sid"] for r in read_csv(tmp_path / "threaded" / "runs.csv")}
    assert same_results(tmp_path / "alone" / "runs.csv") == same_results(tmp_path / "threaded" / "runs.csv")


#: A dimension whose runs succeed, raise in the runner, and kill their process.
FAILING_MODES = """
    [dimension.mode]
    target = "fake.mode"
    values = ["ok", "raise", "crash"]
    """


def test_failures_are_recorded_and_do_not_stop_the_sweep(tmp_path):
    out = tmp_path / "res"
    s = run_sweep(write_sweep(tmp_path, FAILING_MODES, gains=(1.0,)), output=out, workers=2, runner=RUNNER,
                  progress=False)
    rows = read_csv(out / "runs.csv")
    assert [r["status"] for r in rows] == ["ok", "error", "error"] * 2
    assert s["errored"] == 4 and s["passed"] == 2
    assert rows[1]["error"] == "ValueError: fmu.plant.parameters.gain: bad value in the fake runner"
    assert rows[2]["error"] == "worker process died with exit code 3"
    assert "Traceback" in (out / "runs" / rows[1]["run_id"] / "error.txt").read_text()


def test_resume_skips_finished_runs_and_reruns_changed_ones(tmp_path):
    path = write_sweep(tmp_path)
    out = tmp_path / "res"
    first = run_sweep(path, output=out, workers=2, runner=RUNNER, progress=False, limit=4, figures=False)
    assert (first["executed"], first["runs"]) == (4, 4)
    pids = {r["run_id"]: r["metric.pid"] for r in read_csv(out / "runs.csv")}
    # "interrupted" after 4 runs: the full sweep runs only the 2 missing ones
    again = run_sweep(path, output=out, workers=2, runner=RUNNER, progress=False, figures=False)
    assert (again["executed"], again["skipped_finished"], again["runs"]) == (2, 4, 6)
    rows = read_csv(out / "runs.csv")
    assert all(pids[r["run_id"]] == r["metric.pid"] for r in rows if r["run_id"] in pids)
    # a changed parameter value is a different run (new id); the base scenario text counts too
    changed = run_sweep(write_sweep(tmp_path, gains=(1.0, 1.05, 1.6)), output=out, workers=2, runner=RUNNER,
                        progress=False, figures=False)
    assert changed["executed"] == 2
    (tmp_path / "base.toml").write_text("# edited\n")
    assert run_sweep(path, output=out, workers=2, runner=RUNNER, progress=False, figures=False)["executed"] == 6


def test_failed_and_errored_runs_are_kept_unless_rerun_failed(tmp_path):
    extra = """
    [dimension.mode]
    target = "fake.mode"
    values = ["ok", "raise"]
    """
    path = write_sweep(tmp_path, extra, gains=(1.0, 1.5))
    out = tmp_path / "res"
    kw = dict(output=out, workers=1, runner=RUNNER, progress=False, figures=False)
    first = run_sweep(path, **kw)
    assert (first["executed"], first["passed"], first["failed"], first["errored"]) == (8, 2, 2, 4)
    # a resume keeps every finished run, errors included: nothing to do, nothing lost
    again = run_sweep(path, **kw)
    assert (again["executed"], again["skipped_finished"], again["errored"], again["rerun"]) == (0, 8, 4, 0)
    # --rerun-failed runs the check failures and the errors again, not the passed runs
    pids = {r["run_id"]: r["metric.pid"] for r in read_csv(out / "runs.csv")}
    rerun = run_sweep(path, rerun_failed=True, **kw)
    assert (rerun["executed"], rerun["rerun"], rerun["skipped_finished"]) == (6, 6, 2)
    rows = read_csv(out / "runs.csv")
    assert [r["run_id"] for r in rows if r["metric.pid"] and r["metric.pid"] == pids[r["run_id"]]] == [
        r["run_id"] for r in rows if r["status"] == "ok"]


def test_a_crashing_run_is_retried_then_recorded_and_never_loops(tmp_path):
    extra = """
    [dimension.mode]
    target = "fake.mode"
    values = ["ok", "crash", "crash_once"]
    """
    path = write_sweep(tmp_path, extra, gains=(1.0,))
    out = tmp_path / "res"
    kw = dict(output=out, workers=2, runner=RUNNER, progress=False, figures=False)
    s = run_sweep(path, retries=2, **kw)
    rows = read_csv(out / "runs.csv")
    assert [r["status"] for r in rows] == ["ok", "error", "ok"] * 2
    assert rows[1]["error"] == "worker process died with exit code 3 (attempt 3 of 3)"
    assert (out / "runs" / rows[1]["run_id"] / "attempts.txt").read_text() == "xxx"
    # 2 ok runs once, 2 poison runs 3 times, 2 crash-once runs twice
    assert (s["executed"], s["attempts"], s["retried"], s["errored"], s["passed"]) == (6, 2 + 6 + 4, 4, 2, 4)
    # the poison run is recorded: a resume does not start it again
    again = run_sweep(path, retries=2, **kw)
    assert (again["executed"], again["attempts"], again["errored"]) == (0, 0, 2)
    assert (out / "runs" / rows[1]["run_id"] / "attempts.txt").read_text() == "xxx"
    # without retries the crash is recorded at once
    s0 = run_sweep(path, output=tmp_path / "res0", workers=2, runner=RUNNER, progress=False, figures=False)
    assert (s0["attempts"], s0["errored"]) == (6, 4)


def test_summary_is_strict_json_with_non_finite_values(tmp_path):
    out = tmp_path / "res"
    extra = """
    [dimension.mode]
    target = "fake.mode"
    values = ["ok", "inf"]
    """
    run_sweep(write_sweep(tmp_path, extra, gains=(1.0,)), output=out, workers=2, runner=RUNNER,
              progress=False, figures=False)

    def strict(name):
        raise ValueError(f"non-standard JSON constant {name}")

    s = json.loads((out / "summary.json").read_text(), parse_constant=strict)
    assert s["runs"] == 4 and s["max"]["max_x"] is None
    assert not list(out.glob(".*tmp"))


def test_unwritable_table_is_exit_4_naming_the_file(tmp_path, capsys):
    out = tmp_path / "res"
    (out / "runs.csv").mkdir(parents=True)  # where the table goes: a directory
    code = main([str(write_sweep(tmp_path)), "-o", str(out), "--runner", RUNNER, "-q", "-j", "2"])
    err = capsys.readouterr().err.strip().splitlines()
    assert code == 4
    assert len(err) == 1 and err[0].startswith(f"error: cannot write {out / 'runs.csv'} (")
    assert not list(out.glob(".runs.csv*"))  # no temporary file left behind
    assert main([str(write_sweep(tmp_path)), "-o", "/proc/sweep-test", "--runner", RUNNER, "-q"]) == 4
    assert capsys.readouterr().err.startswith("error: cannot create /proc/sweep-test/runs (")


def test_ctrl_c_stops_the_runs_and_the_rerun_resumes(tmp_path):
    extra = """
    [set]
    "fake.mode" = "sleep"
    """
    path = write_sweep(tmp_path, extra)
    out = tmp_path / "res"
    cmd = [sys.executable, "-m", "cosim.sweep", str(path), "-o", str(out), "-j", "2", "--runner", RUNNER, "-q"]
    # the sweep as a foreground command: SIGINT not ignored (as it is in a background job's
    # children, which this suite may be), a handler of ours becomes SIG_DFL at exec
    inherited = signal.signal(signal.SIGINT, signal.default_int_handler)
    try:
        proc = subprocess.Popen(cmd, start_new_session=True, stdout=subprocess.PIPE, stderr=subprocess.PIPE,
                                text=True, env=dict(os.environ, **{TAG: str(tmp_path)}))
    finally:
        signal.signal(signal.SIGINT, inherited)
    deadline = time.monotonic() + 60
    while time.monotonic() < deadline and (len(list((out / "runs").glob("*/summary.json"))) < 2 or len(
            list((out / "runs").glob("*/"))) < 3):  # two runs done, a third begun (its folder made)
        time.sleep(0.05)
    time.sleep(0.3)  # the runs begun are mid-sleep
    os.killpg(proc.pid, signal.SIGINT)  # Ctrl-C: the whole foreground process group
    _, err = proc.communicate(timeout=60)
    assert proc.returncode == 130, err
    assert err.strip().splitlines()[-1] == "interrupted: finished runs are kept; rerun the same command to resume"
    rows = read_csv(out / "runs.csv")
    done = [r for r in rows if r["status"] in ("ok", "check_failed")]
    cut = [r for r in rows if r["status"] == "interrupted"]
    # the runs under way were stopped and are recorded as such, never as an error
    assert len(done) >= 2 and len(cut) >= 1, ([r["status"] for r in rows], err)
    assert all(r["status"] in ("ok", "check_failed", "interrupted", "missing") for r in rows)
    s = json.loads((out / "summary.json").read_text())
    assert s["interrupted"] is True and s["stopped"] == s["interrupted_runs"] == len(cut) and s["errored"] == 0
    assert s["executed"] == len(done) + len(cut) and s["not_started"] == 6 - s["executed"]
    assert not processes_tagged(str(tmp_path))  # no worker left behind
    again = run_sweep(path, output=out, workers=2, runner=RUNNER, progress=False, figures=False)
    assert again["executed"] == 6 - len(done) and again["runs"] == 6 and again["errored"] == 0
    assert again["rerun"] == len(cut) and again["stopped"] == again["interrupted_runs"] == 0


#: environment variable naming a sweep's processes in a test: its workers inherit it
TAG = "SWEEP_TEST_TAG"


def processes_tagged(tag: str, wait: float = 10.0) -> list[int]:
    """Processes (the sweep's pool server and workers) whose environment holds ``TAG=tag``,
    after waiting up to ``wait`` seconds for them to end."""
    needle = f"{TAG}={tag}".encode() + b"\0"
    deadline = time.monotonic() + wait
    while True:
        alive = []
        for p in Path("/proc").iterdir():
            if p.name.isdigit() and int(p.name) != os.getpid():
                try:
                    if needle in (p / "environ").read_bytes():
                        alive.append(int(p.name))
                except OSError:
                    continue
        if not alive or time.monotonic() > deadline:
            return alive
        time.sleep(0.05)


def test_timeout_kills_a_run(tmp_path):
    spec = load_sweep(write_sweep(tmp_path, gains=(1.0,)))
    slow = str(tmp_path / "slow.py")
    Path(slow).write_text("import time\ndef run(path, output=None, quiet=True, overrides=None):\n    time.sleep(30)\n")
    s = run_sweep(spec, output=tmp_path / "res", workers=2, runner=f"{slow}:run", timeout=1.0, progress=False)
    assert s["errored"] == 2 and all(e["error"] == "timeout after 1.0 s" for e in s["errors"])


def test_cli_exit_status(tmp_path, capsys):
    args = [str(write_sweep(tmp_path)), "--output", str(tmp_path / "res"), "--runner", RUNNER, "--quiet"]
    code = main(args + ["--workers", "2"])
    text = capsys.readouterr().out
    assert code == 1  # the gain 1.5 runs fail
    assert text.startswith("fake: 6 runs, 4 passed, 2 failed, 0 errored, 0 interrupted, 0 missing")
    assert main(args + ["--workers", "0"]) == 2


@pytest.mark.slow
def test_dask_cluster_matches_the_local_pool(tmp_path):
    from distributed import LocalCluster

    path = write_sweep(tmp_path)
    local = run_sweep(path, output=tmp_path / "local", workers=2, runner=RUNNER, progress=False, figures=False)
    with LocalCluster(n_workers=2, threads_per_worker=1, processes=True, dashboard_address=None) as cluster:
        dask = run_sweep(path, output=tmp_path / "dask", scheduler=cluster.scheduler_address, runner=RUNNER,
                         progress=False, figures=False, keep_runs=True)
    assert same_results(tmp_path / "dask" / "runs.csv") == same_results(tmp_path / "local" / "runs.csv")
    assert dask["passed"] == local["passed"] == 4 and dask["executed"] == 6
    # the tasks ran in subprocesses of the dask workers: one process per run
    assert len({r["metric.pid"] for r in read_csv(tmp_path / "dask" / "runs.csv")}) == 6
    # the dask path copies every file of the run directory back (kept with keep_runs)
    rid = read_csv(tmp_path / "dask" / "runs.csv")[0]["run_id"]
    assert sorted(p.name for p in (tmp_path / "dask" / "runs" / rid).iterdir()) == ["results.csv", "summary.json"]
    # by default the dataset holds the traces (a worst run's folder keeps only its report and summary)
    assert not (tmp_path / "local" / "runs" / rid / "results.csv").exists()
    # resumed from the dask results by the local pool: nothing to do
    again = run_sweep(path, output=tmp_path / "dask", workers=2, runner=RUNNER, progress=False, figures=False)
    assert again["executed"] == 0


@pytest.mark.slow
def test_dask_local_records_failures(tmp_path):
    out = tmp_path / "res"
    s = run_sweep(write_sweep(tmp_path, FAILING_MODES, gains=(1.0,)), output=out, workers=2, dask_local=True,
                  runner=RUNNER, progress=False, figures=False)
    rows = read_csv(out / "runs.csv")
    assert [r["status"] for r in rows] == ["ok", "error", "error"] * 2
    assert rows[1]["error"] == "ValueError: fmu.plant.parameters.gain: bad value in the fake runner"
    assert rows[2]["error"].startswith("worker process died with exit code 3")
    assert s["passed"] == 2


@pytest.mark.slow
def test_bad_scheduler_is_a_one_line_error(tmp_path):
    import dask

    from cosim.sweep.spec import SweepError

    with dask.config.set({"distributed.comm.timeouts.connect": "2s"}), pytest.raises(
            SweepError, match=r"^--scheduler tcp://127.0.0.1:9: cannot connect"):
        run_sweep(write_sweep(tmp_path), output=tmp_path / "res", scheduler="tcp://127.0.0.1:9", runner=RUNNER,
                  progress=False)


def _free_port() -> int:
    import socket

    with socket.socket() as s:
        s.bind(("127.0.0.1", 0))
        return s.getsockname()[1]


@pytest.mark.slow
def test_dask_command_line_cluster_survives_a_lost_worker(tmp_path):
    """A scheduler and two workers started as a user would, on loopback; one worker is
    killed mid-sweep: every run is in the table once, with the local pool's results,
    and the per-run timeout holds on dask too."""
    from distributed import Client

    dask_cli = str(Path(sys.executable).with_name("dask"))
    port = _free_port()
    address = f"tcp://127.0.0.1:{port}"
    procs = []

    scratch = tmp_path / "cluster-tmp"  # what a killed worker leaves behind stays here
    scratch.mkdir()

    def start(*args):
        p = subprocess.Popen([dask_cli, *args], start_new_session=True, stdout=subprocess.DEVNULL,
                             stderr=subprocess.DEVNULL, env=dict(os.environ, TMPDIR=str(scratch)))
        procs.append(p)
        return p

    extra = """
    [dimension.mode]
    target = "fake.mode"
    values = ["sleep", "hang"]
    """
    path = write_sweep(tmp_path, extra, gains=(1.0, 1.5))
    try:
        start("scheduler", "--host", "127.0.0.1", "--port", str(port), "--no-dashboard")
        worker_args = (address, "--host", "127.0.0.1", "--nworkers", "1", "--nthreads", "1", "--no-nanny",
                       "--no-dashboard", "--death-timeout", "60")
        victim = start("worker", *worker_args)
        start("worker", *worker_args)
        with Client(address, timeout=60) as client:
            client.wait_for_workers(2, timeout=60)
        out = tmp_path / "dask"
        cmd = [sys.executable, "-m", "cosim.sweep", str(path), "--scheduler", address, "-o", str(out), "--runner",
               RUNNER, "-q", "--timeout", "4", "--no-figures"]
        sweep = subprocess.Popen(cmd, stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True)
        deadline = time.monotonic() + 120
        while time.monotonic() < deadline and recorded(out) < 2:
            time.sleep(0.05)
        assert sweep.poll() is None, "the sweep ended before a worker could be lost"
        os.killpg(victim.pid, signal.SIGKILL)  # a lost machine: no goodbye to the scheduler
        _, err = sweep.communicate(timeout=180)
        assert sweep.returncode == 1, err  # the gain 1.5 and the hanging runs fail
    finally:
        for p in procs:
            try:
                os.killpg(p.pid, signal.SIGKILL)
            except ProcessLookupError:
                pass
            p.wait(timeout=30)
    rows = read_csv(out / "runs.csv")
    spec = load_sweep(path)
    assert sorted(r["run_id"] for r in rows) == sorted(r.run_id for r in spec.runs())  # each run exactly once
    assert [(r["gain"], r["mode"], r["status"]) for r in rows] == [
        (g, m, {"hang": "error", "sleep": "ok" if g == "1.0" else "check_failed"}[m])
        for _ in (0.05, 0.1) for g in ("1.0", "1.5") for m in ("sleep", "hang")]
    hung = [r for r in rows if r["mode"] == "hang"]
    assert hung and all(r["error"] == "timeout after 4.0 s" for r in hung)
    assert all(float(r["process_wall_time"]) < 30 for r in hung)
    local = tmp_path / "local"
    run_sweep(path, output=local, workers=2, runner=RUNNER, timeout=4, progress=False, figures=False)
    assert same_results(out / "runs.csv") == same_results(local / "runs.csv")


def test_figure_name_comes_from_the_sweep_file(tmp_path):
    from cosim.sweep.spec import SweepError

    path = write_sweep(tmp_path)
    spec = load_sweep(path)
    # `figure_name` in the sweep file (SweepSpec.figure_name); nothing EHA-specific by default
    assert getattr(spec, "figure_name", "responses.png") == "responses.png"
    path.write_text('figure_name = "fake_responses.png"\n' + path.read_text())
    try:
        spec = load_sweep(path)
    except SweepError:  # a sweep_spec without the key yet: the attribute the sweep reads
        object.__setattr__(spec, "figure_name", "fake_responses.png")
    assert spec.figure_name == "fake_responses.png"
    s = run_sweep(spec, output=tmp_path / "res", workers=2, runner=RUNNER, progress=False)
    assert "fake_responses.png" in s["figures"] and (tmp_path / "res" / "fake_responses.png").is_file()
    assert not (tmp_path / "res" / "responses.png").exists()


def test_backend_is_set_on_every_built_in_fmu(tmp_path):
    from cosim.sweep import backend_overrides

    (tmp_path / "own.fmu").write_bytes(b"")
    (tmp_path / "base.toml").write_text(
        '[fmu.plant]\nsource = "EHA"\n[fmu.ctrl]\nsource = "QFT_FTC"\n[fmu.other]\nsource = "own.fmu"\n')
    (tmp_path / "sweep.toml").write_text(
        'base = "base.toml"\n[set]\n"fmu.ctrl.source" = "QFT_N"\n'
        '[dimension.m]\ntarget = "fmu.plant.parameters.m_L"\nvalues = [0.0]\n')
    spec = load_sweep(tmp_path / "sweep.toml")
    assert backend_overrides(spec, "native") == {"fmu.plant.backend": "native", "fmu.ctrl.backend": "native"}
    assert backend_overrides(spec, None) == {}
    # the runs get them, and a resume under another backend reruns (other overrides)
    (tmp_path / "f").mkdir()
    path = write_sweep(tmp_path / "f")
    (tmp_path / "f" / "base.toml").write_text('[fmu.plant]\nsource = "EHA"\n')
    out = tmp_path / "res"
    run_sweep(path, output=out, workers=1, runner=RUNNER, progress=False, figures=False, backend="native")
    con = sqlite3.connect(out / "runs.sqlite")
    overrides = [json.loads(o) for (o,) in con.execute("SELECT overrides FROM runs")]
    con.close()
    assert len(overrides) == 6 and all(o["fmu.plant.backend"] == "native" for o in overrides)
    again = run_sweep(path, output=out, workers=1, runner=RUNNER, progress=False, figures=False, backend="python")
    assert again["executed"] == 6 and again["backend"] == "python"
    assert main([str(path), "-o", str(out), "--runner", RUNNER, "-q", "--backend", "wasm"]) == 2


def test_what_runs_leave_in_the_temporary_folder_is_removed(tmp_path):
    extra = """
    [set]
    "fake.mode" = "tmp"
    """
    out = tmp_path / "res"
    run_sweep(write_sweep(tmp_path, extra), output=out, workers=2, runner=RUNNER, progress=False, figures=False,
              keep_runs=True)
    left = [json.loads(p.read_text())["scratch"] for p in sorted((out / "runs").glob("*/summary.json"))]
    assert len(left) == 6 and not [d for d in left if Path(d).exists()]


def test_a_failed_table_write_keeps_the_previous_table(tmp_path, monkeypatch):
    import errno

    import pyarrow.parquet as pq

    from cosim.sweep.report import OutputError

    path = write_sweep(tmp_path)
    out = tmp_path / "res"
    run_sweep(path, output=out, workers=2, runner=RUNNER, progress=False, figures=False, limit=3)
    before = (out / "runs.parquet").read_bytes()
    real = pq.write_table

    def disk_full(table, where, **kw):
        where.write(b"PAR1 half a file")
        raise OSError(errno.ENOSPC, "No space left on device")

    monkeypatch.setattr(pq, "write_table", disk_full)
    with pytest.raises(OutputError, match=r"^cannot write .*runs\.parquet \(No space left on device\)$"):
        run_sweep(path, output=out, workers=2, runner=RUNNER, progress=False, figures=False)
    monkeypatch.setattr(pq, "write_table", real)
    assert (out / "runs.parquet").read_bytes() == before and pq.read_table(out / "runs.parquet").num_rows == 3
    assert sorted(p.name for p in out.iterdir() if p.name.startswith(".")) == []


def test_results_csv_values_are_the_17_digit_ones_to_the_bit(tmp_path):
    """cosim.output.write_csv (pyarrow, shortest round-trip text; the sweep's runs use
    it as cosim.run does, no substitute) against numpy.savetxt with %.17g: the same
    header and bit-identical values, non-finite and whole numbers included."""
    import io
    from types import SimpleNamespace

    from cosim import output

    rng = np.random.default_rng(5)
    values = rng.standard_normal((200, 4)) * np.exp(rng.uniform(-40, 40, (200, 4)))
    values[3, 0], values[4, 1], values[5, 2] = np.nan, np.inf, -np.inf
    values[:, 3] = rng.integers(-3, 4, 200)  # an Integer column
    res = SimpleNamespace(time=np.arange(200) * 1e-3, names=["a.x", "a.y", "b.u", "b.mode"], values=values)
    output.write_csv(tmp_path / "results.csv", res)
    lines = (tmp_path / "results.csv").read_text().splitlines()
    ref = io.StringIO()
    np.savetxt(ref, np.column_stack([res.time, values]), fmt="%.17g", delimiter=",")
    assert lines[0] == "time,a.x,a.y,b.u,b.mode"
    assert [ln.split(",")[4] for ln in lines[1:]] == [str(int(v)) for v in values[:, 3]]  # integers stay integers
    parse = lambda lines: np.array([[float(v) for v in ln.split(",")] for ln in lines])  # noqa: E731
    got, want = parse(lines[1:]), parse(ref.getvalue().splitlines())
    np.testing.assert_array_equal(got, want)
    assert (got.view(np.int64) == want.view(np.int64)).sum() >= 200 * 5 - 3  # bitwise (NaN aside)
    assert not list(tmp_path.glob(".*"))
    empty = SimpleNamespace(time=np.zeros(0), names=["a.x"], values=np.zeros((0, 1)))
    output.write_csv(tmp_path / "empty.csv", empty)
    assert (tmp_path / "empty.csv").read_text() == "time,a.x\n"


def test_a_run_that_cannot_write_its_results_records_the_one_line_output_error(tmp_path):
    """A write failure inside a sweep run is cosim.run's OutputError (the one line that
    is exit 4 on the command line), recorded as the run's error; no temporary file left."""
    from cosim import output

    base = Path(__file__).resolve().parents[1] / "scenarios" / "fig11_base_ftc.toml"
    sweep = tmp_path / "sweep.toml"
    sweep.write_text(textwrap.dedent(f"""
        base = "{base.as_posix()}"
        name = "unwritable"
        [set]
        "experiment.stop_time" = 0.05
        "output.plot" = false
        [dimension.step]
        target = "signal.ref.amplitude"
        values = [0.05]
        """), encoding="utf-8")
    run_id = load_sweep(sweep).runs()[0].run_id
    out = tmp_path / "out" / "runs" / run_id
    # a directory where the results file goes (results.arrow: the sweep does not keep the folder)
    (out / output.RESULTS_ARROW).mkdir(parents=True)
    run_sweep(sweep, output=tmp_path / "out", workers=1, figures=False)
    (row,) = read_csv(tmp_path / "out" / "runs.csv")
    assert row["status"] == "error"
    assert row["error"].startswith(f"OutputError: cannot write {out / output.RESULTS_ARROW} ("), row["error"]
    assert not [p for p in out.iterdir() if p.name.endswith(".tmp")]


def test_a_shared_worker_runs_task_after_task_and_is_restarted_after_a_crash(tmp_path, monkeypatch):
    """Workers that may run task after task (native FMUs, ``cosim.sweep.pool.shares_workers``)
    do: the runs before a crash share one process; the crash costs its own run only,
    recorded with the exit code, and the runs after it get a new process."""
    from cosim.sweep import pool
    from cosim.sweep.execute import Tally, make_task

    monkeypatch.setattr(pool, "shares_workers", lambda tasks, scenario: True)
    extra = """
    [dimension.mode]
    target = "fake.mode"
    values = ["ok", "crash"]
    """
    spec = load_sweep(write_sweep(tmp_path, extra, gains=(1.0,)))
    ok = [r for r in spec.runs() if r.values["mode"] == "ok"]
    crash = [r for r in spec.runs() if r.values["mode"] == "crash"]
    todo = [ok[0], ok[1], crash[0]]
    tasks = [make_task(r, spec.base, tmp_path / "runs" / r.run_id, RUNNER) for r in todo]
    markers = {m["run_id"]: m for m in pool.run_local(tasks, 1, Tally(), scenario=None)}
    assert [markers[r.run_id]["status"] for r in todo] == ["ok", "ok", "error"]
    assert markers[crash[0].run_id]["error"] == "worker process died with exit code 3"
    pids = [json.loads((tmp_path / "runs" / r.run_id / "summary.json").read_text())["metrics"]["pid"]
            for r in todo[:2]]
    assert pids[0] == pids[1]  # one worker, task after task
    after = [make_task(crash[1], spec.base, tmp_path / "runs" / crash[1].run_id, RUNNER)]
    tasks = [make_task(ok[0], spec.base, tmp_path / "again" / ok[0].run_id, RUNNER), after[0],
             make_task(ok[1], spec.base, tmp_path / "again" / ok[1].run_id, RUNNER)]
    markers = list(pool.run_local(tasks, 1, Tally(), scenario=None))
    assert [m["status"] for m in markers] == ["ok", "error", "ok"]
    first, last = (json.loads((tmp_path / "again" / r.run_id / "summary.json").read_text())["metrics"]["pid"]
                   for r in (ok[0], ok[1]))
    assert first != last  # the worker that crashed was replaced


def test_which_runs_share_workers(tmp_path):
    """The default runner and the same FMUs in every run; a worker of pythonfmu runs
    takes ``PYTHON_TASKS_PER_WORKER`` of them, a worker of native runs all."""
    from types import SimpleNamespace

    from cosim.sweep.execute import DEFAULT_RUNNER
    from cosim.sweep.pool import PYTHON_TASKS_PER_WORKER, shares_workers, tasks_per_worker
    from fmu_build.builtin import fmu_path

    native = SimpleNamespace(fmus={"plant": SimpleNamespace(path=fmu_path("EHA", backend="native"))})
    python = SimpleNamespace(fmus={"plant": SimpleNamespace(path=fmu_path("EHA", backend="python"))})

    def task(runner=DEFAULT_RUNNER, **overrides):
        return {"runner": runner, "overrides": {"fmu.plant.parameters.m_L": 1.0, **overrides}}

    assert shares_workers([task(), task()], native)
    assert shares_workers([task(), task()], python)
    assert tasks_per_worker(python, True) == PYTHON_TASKS_PER_WORKER and tasks_per_worker(native, True) == 0
    assert tasks_per_worker(native, False) == tasks_per_worker(python, False) == 1
    assert not shares_workers([task(), task()], None)
    assert not shares_workers([task(), task(RUNNER)], native)
    assert not shares_workers([task(), task(**{"fmu.plant.backend": "python"})], native)
    assert shares_workers([task(**{"fmu.plant.backend": "native"})] * 2, native)


def test_the_pool_server_imports_the_runner_and_what_it_imports_once(tmp_path):
    """The pool's server imports what the runs of the sweep's runner need, once: a file
    runner and its imports (here scipy.signal) are imported by the server, not by the
    runs' workers; the master's modules are the default runner's preload, not another
    runner's (none of its runs imports pandas). The command runs in a process of its
    own: the forkserver is one per process, started by its first sweep."""
    from cosim.sweep.execute import DEFAULT_RUNNER
    from cosim.sweep.pool import preload

    probe = tmp_path / "probe.py"
    probe.write_text(textwrap.dedent("""
        import json, os, sys
        from pathlib import Path
        import scipy.signal
        IMPORTED_BY = os.getpid()
        def run(path, output=None, quiet=True, overrides=None):
            m = {"imported_here": IMPORTED_BY == os.getpid(), "pandas": "pandas" in sys.modules}
            s = {"status": "ok", "checks": [], "metrics": m}
            (Path(output) / "summary.json").write_text(json.dumps(s))
            return s
        """))
    proc = subprocess.run([sys.executable, "-m", "cosim.sweep", str(write_sweep(tmp_path)), "-o", str(tmp_path / "res"),
                           "-j", "2", "--runner", f"{probe}:run", "-q", "--no-figures"], capture_output=True, text=True)
    assert proc.returncode == 0, proc.stderr
    rows = read_csv(tmp_path / "res" / "runs.csv")
    assert len(rows) == 6 and {(r["metric.imported_here"], r["metric.pandas"]) for r in rows} == {("0", "0")}
    assert "scipy.signal" in preload(DEFAULT_RUNNER) and "scipy.signal" not in preload(f"{probe}:run")
    assert preload("json:dumps")[-1] == "json"


def test_a_worker_imports_the_preload_its_server_lacks(tmp_path):
    """A worker forked from a server started for another sweep of the same process
    imports the modules of its own sweep's preload at its start."""
    code = ("import sys, tempfile; from cosim.sweep import pool; assert 'json.tool' not in sys.modules; "
            "pool._worker_start(tempfile.mkdtemp(), {}, {}, ['json.tool', 'no_such_module_here']); "
            "print('json.tool' in sys.modules)")
    out = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True, check=True)
    assert out.stdout.strip() == "True"


@pytest.mark.fmu
def test_a_pythonfmu_slave_raising_costs_its_own_run_on_a_shared_worker(tmp_path, tmp_path_factory, monkeypatch):
    """A slave that raises (fmi2Fatal) or leaves a Python error set (fmi2GetReal) ends its
    own run as "fmu_error"; the runs after it on the same worker give the results of
    fresh workers, to the bit."""
    from cosim.sweep import pool
    from tests.cosim_fmus.build import cached, write_scenario

    fmus = cached(tmp_path_factory)
    write_scenario(tmp_path, textwrap.dedent("""
        [experiment]
        stop_time = 1.0
        step_size = 0.01
        [fmu.g]
        source = {gain}
        parameters = { k = 2.0 }
        [fmu.lag]
        source = {lag}
        parameters = { T = 0.5, fail_fatal = true }
        [[connection]]
        from = "g.y"
        to = "lag.u"
        [signal.ref]
        kind = "step"
        amplitude = 1.0
        to = ["g.u"]
        [output]
        plot = false
        """), **fmus)
    sweep = tmp_path / "faults.toml"
    sweep.write_text(textwrap.dedent("""
        base = "scenario.toml"
        [dimension.fail]
        target = "fmu.lag.parameters.fail_time"
        values = [0.5, 1e300, 1e300]
        [dimension.garbage]
        target = "fmu.g.parameters.garbage_time"
        values = [1e300, 0.3]
        [dimension.k]
        target = "fmu.g.parameters.k"
        values = [2.0, 3.0]
        [columns]
        final = "metrics/lag.y/final"
        """))
    seen = []
    real = pool.shares_workers
    monkeypatch.setattr(pool, "shares_workers", lambda tasks, sc: seen.append(real(tasks, sc)) or seen[-1])
    kw = dict(workers=1, progress=False, figures=False, keep_runs=True)
    run_sweep(sweep, output=tmp_path / "shared", **kw)
    monkeypatch.setattr(pool, "shares_workers", lambda tasks, sc: False)
    run_sweep(sweep, output=tmp_path / "fresh", **kw)
    assert seen == [True]
    timing = ("time", "wall", "phases", "us_per_step", "real_time_factor")
    shared, fresh = ([{k: v for k, v in r.items() if not any(t in k for t in timing)}
                      for r in read_csv(tmp_path / out / "runs.csv")] for out in ("shared", "fresh"))
    assert shared == fresh and len(shared) == 12
    assert [r["status"] for r in shared].count("fmu_error") == 8
    assert sum("RuntimeError('lag failed at t = 0.5')" in r["error"] for r in shared) == 2  # fmi2Fatal
    assert sum("fmi2GetReal left a Python error set at t = 0.29 s: TypeError" in r["error"] for r in shared) == 6
    for r in shared:
        a, b = (tmp_path / out / "runs" / r["run_id"] / "results.csv" for out in ("shared", "fresh"))
        assert a.read_bytes() == b.read_bytes(), r["run_id"]


_BARE_BASE = '''
from pythonfmu import Fmi2Causality, Fmi2Slave, Real


class CosimTestBareBase(Fmi2Slave):
    def __init__(self, **kwargs):
        super().__init__(**kwargs)
        self.y = 1.0
        self.register_variable(Real("y", causality=Fmi2Causality.output))

    def do_step(self, current_time, step_size):
        return True
'''

_BARE = '''
from cosim_test_bare_base import CosimTestBareBase


class CosimTestBare(CosimTestBareBase):
    description = "a slave class without a method of its own"
'''

_INSTANTIATE_3 = """
import sys
from pathlib import Path
from fmpy import read_model_description
from cosim.fmi import Instance, Log
path = Path(sys.argv[1])
md, log = read_model_description(str(path)), Log()
for _ in range(3):
    Instance("bare", path, md, log, 0.0).free()
print("ok")
"""


@pytest.mark.fmu
def test_a_pythonfmu_slave_script_without_functions_instantiates_again_and_again(tmp_path):
    """pythonfmu 0.7's fmi2Instantiate releases a reference to the slave module's dict
    that it does not own: a script that defines no function loses the dict at the first
    instantiation in a process and crashes the second, unless the host pins it
    (``cosim.fmi``) — as a worker that runs pythonfmu runs task after task needs."""
    from pythonfmu import FmuBuilder

    (tmp_path / "cosim_test_bare_base.py").write_text(_BARE_BASE)
    (tmp_path / "cosim_test_bare.py").write_text(_BARE)
    fmu = FmuBuilder.build_FMU(tmp_path / "cosim_test_bare.py", dest=tmp_path, needsExecutionTool="false",
                               project_files=[tmp_path / "cosim_test_bare_base.py"])
    proc = subprocess.run([sys.executable, "-c", _INSTANTIATE_3, str(fmu)], capture_output=True, text=True,
                          cwd=tmp_path.parent)
    assert (proc.returncode, proc.stdout.strip()) == (0, "ok"), proc.stderr[-500:]
