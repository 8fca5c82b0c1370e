"""Sweeps under signals, bad runners, hostile names and a full disk.

The runner (``tests/sweep_runner.py``) is the fake master of ``tests/test_sweep_exec.py``
with a run that ignores SIGTERM and one that finds the disk full.
"""
from __future__ import annotations

import importlib
import json
import os
import signal
import subprocess
import sys
import textwrap
import time
from pathlib import Path

import pytest

from cosim.sweep import main, run_sweep
from cosim.sweep import report as sweep_report
from cosim.sweep.spec import SweepError, load_sweep

from .sweep_runner import DISK_FULL_FLAG, RUNNER
from .test_sweep_exec import TAG, processes_tagged, read_csv, recorded, write_sweep


def mode_sweep(tmp_path, modes=("ok", "stubborn")):
    """Four runs: the first two of mode ``modes[0]``, the last two of ``modes[1]``."""
    extra = f"""
    [dimension.mode]
    target = "fake.mode"
    values = {list(modes)}
    """
    text = write_sweep(tmp_path, gains=(1.0,)).read_text()
    body = text.replace("[dimension.amp]", extra.strip() + "\n[dimension.amp]", 1)
    path = tmp_path / "modes.toml"
    path.write_text(textwrap.dedent(body), encoding="utf-8")
    return path


def start(cmd, tag: str = ""):
    """The sweep as a foreground command: SIGINT not ignored (as it is in a background
    job's children, which this suite may be); its processes tagged ``tag``
    (``processes_tagged``)."""
    inherited = signal.signal(signal.SIGINT, signal.default_int_handler)
    try:
        return subprocess.Popen(cmd, start_new_session=True, stdout=subprocess.PIPE, stderr=subprocess.PIPE,
                                text=True, env=dict(os.environ, **{TAG: tag}))
    finally:
        signal.signal(signal.SIGINT, inherited)


def processes_naming(text: str) -> list[int]:
    """Processes whose command line holds ``text``."""
    found = []
    for p in Path("/proc").iterdir():
        if p.name.isdigit():
            try:
                if text.encode() in (p / "cmdline").read_bytes():
                    found.append(int(p.name))
            except OSError:
                continue
    return found


def wait_for(predicate, timeout=60.0):
    deadline = time.monotonic() + timeout
    while not predicate():
        assert time.monotonic() < deadline, "timed out"
        time.sleep(0.02)


@pytest.mark.parametrize("signals", [("SIGTERM", "SIGTERM"), ("SIGINT", "SIGTERM", "SIGINT")])
def test_repeated_signals_keep_the_table_and_summary(tmp_path, signals):
    """The first signal stops the runs; those that follow come while the sweep waits
    for a run that ignores SIGTERM (its grace period): recorded, ignored, and the
    table and summary are written; exit 130."""
    path = mode_sweep(tmp_path)
    out = tmp_path / "res"
    proc = start([sys.executable, "-m", "cosim.sweep", str(path), "-o", str(out), "-j", "2", "--runner", RUNNER,
                  "-q", "--no-figures"], tag=str(tmp_path))
    wait_for(lambda: len(list((out / "runs").glob("*/summary.json"))) >= 2)
    wait_for(lambda: len(list((out / "runs").glob("*/stubborn"))) >= 2)  # the stubborn runs ignore SIGTERM
    for i, name in enumerate(signals):
        os.kill(proc.pid, getattr(signal, name))
        time.sleep(0.2 if i == 0 else 0.05)
    _, err = proc.communicate(timeout=60)
    assert proc.returncode == 130, err
    lines = err.strip().splitlines()
    assert lines[-1] == "interrupted: finished runs are kept; rerun the same command to resume"
    assert lines[:-1] == [f"{s}: ignored until the table and summary are written" for s in signals[1:]], err
    rows = read_csv(out / "runs.csv")
    assert [r["status"] for r in rows] == ["ok", "ok", "interrupted", "interrupted"]
    s = json.loads((out / "summary.json").read_text())
    assert s["signals"] == list(signals) and s["interrupted"] is True
    assert s["stopped"] == s["interrupted_runs"] == 2 and s["executed"] == 4 and s["errored"] == 0
    assert not processes_naming(str(out)) and not processes_tagged(str(tmp_path))  # no worker left behind


@pytest.fixture
def sigint_handled():
    """SIGINT raising KeyboardInterrupt in this process (not ignored, as it is when the
    suite runs as a background job), restored afterwards."""
    inherited = signal.signal(signal.SIGINT, signal.default_int_handler)
    yield
    signal.signal(signal.SIGINT, inherited)


@pytest.mark.parametrize("where", ["write_table", "plot_responses", "write_summary"])
def test_a_signal_while_writing_lets_the_writing_finish_and_the_summary_say_so(tmp_path, monkeypatch,
                                                                               sigint_handled, where):
    """Ctrl-C while the table, the figures or the summary are written: they are all
    written, the summary says interrupted, then KeyboardInterrupt (exit 130)."""
    sweep_module = importlib.import_module("cosim.sweep.cli")  # the module, not cosim.sweep()

    real = getattr(sweep_module, where)
    calls = []

    def interrupted_during(*args, **kwargs):
        calls.append(where)
        if len(calls) == 1:
            os.kill(os.getpid(), signal.SIGINT)
            time.sleep(0.05)  # the handler runs here, in the middle of the writing
        return real(*args, **kwargs)

    monkeypatch.setattr(sweep_module, where, interrupted_during)
    out = tmp_path / "res"
    with pytest.raises(KeyboardInterrupt):
        run_sweep(write_sweep(tmp_path), output=out, workers=2, runner=RUNNER, progress=False)
    assert calls and len(read_csv(out / "runs.csv")) == 6
    s = json.loads((out / "summary.json").read_text())
    assert s["interrupted"] is True and s["signals"] == ["SIGINT"] and s["executed"] == 6
    assert (out / "responses.png").is_file()
    assert signal.getsignal(signal.SIGINT) is signal.default_int_handler  # restored


def _handles_sigterm(pid: int) -> bool:
    try:
        status = Path(f"/proc/{pid}/status").read_text()
    except OSError:
        return False
    caught = int(next(x for x in status.splitlines() if x.startswith("SigCgt:")).split()[1], 16)
    return bool(caught & (1 << (signal.SIGTERM - 1)))


CONSOLE_SCRIPT = Path(sys.executable).with_name("eha-sweep")


@pytest.mark.skipif(not Path("/proc/self/status").is_file(), reason="reads /proc")
@pytest.mark.parametrize("command", ["python -m cosim.sweep", "eha-sweep"])
@pytest.mark.parametrize("sig", ["SIGINT", "SIGTERM"])
def test_a_signal_while_the_command_starts_is_exit_130_and_one_line(tmp_path, sig, command):
    """Caught from the moment the command's module begins to import (it handles
    SIGTERM from then on): the rest of the imports are cut short with one line."""
    if command == "eha-sweep" and not CONSOLE_SCRIPT.is_file():
        pytest.skip("the console script is not installed beside this interpreter")
    head = [sys.executable, "-m", "cosim.sweep"] if command != "eha-sweep" else [str(CONSOLE_SCRIPT)]
    path = write_sweep(tmp_path)
    out = tmp_path / "res"
    proc = start([*head, str(path), "-o", str(out), "--runner", RUNNER, "-q"])
    wait_for(lambda: _handles_sigterm(proc.pid) or proc.poll() is not None, timeout=30)
    os.kill(proc.pid, getattr(signal, sig))
    _, err = proc.communicate(timeout=60)
    assert proc.returncode == 130
    assert err == f"interrupted ({sig}) while starting: nothing was run\n"
    assert not out.exists()


@pytest.mark.parametrize("runner, words", [
    ("nosuch:fn", "no module named 'nosuch'"),
    ("cosim.sweep.spec:no_function", "cosim.sweep.spec has no function 'no_function'"),
    ("cosim.sweep.execute:MARKER", "'MARKER' in cosim.sweep.execute is not a function"),
    ("missing_runner.py:run", "no such file missing_runner.py"),
    ("broken.py:run", "importing broken.py raised ZeroDivisionError: division by zero"),
    ("no_colon", "expected 'module:function' or 'file.py:function'"),
])
def test_a_bad_runner_is_exit_2_up_front_and_nothing_is_recorded(tmp_path, capsys, monkeypatch, runner, words):
    monkeypatch.chdir(tmp_path)
    Path("broken.py").write_text("1 / 0\n")
    out = tmp_path / "res"
    assert main([str(write_sweep(tmp_path)), "-o", str(out), "--runner", runner, "-q"]) == 2
    err = capsys.readouterr().err
    assert err == f"error: --runner {runner}: {words}\n"
    assert not out.exists()
    with pytest.raises(SweepError, match=r"^--runner "):
        run_sweep(write_sweep(tmp_path), output=out, runner=runner, progress=False)
    assert not out.exists()


@pytest.mark.parametrize("name", ["../../x", "ABSOLUTE", "a/b", "..", ".", "a\\\\b"])
def test_a_sweep_name_that_is_a_path_is_refused(tmp_path, capsys, monkeypatch, name):
    monkeypatch.chdir(tmp_path)
    if name == "ABSOLUTE":
        name = str(tmp_path / "elsewhere")
    path = write_sweep(tmp_path)
    path.write_text(path.read_text().replace('name = "fake"', f'name = "{name}"'))
    shown = name.replace("\\\\", "\\")
    with pytest.raises(SweepError) as err:
        load_sweep(path)
    assert str(err.value).startswith("sweep.toml: name: expected a folder name") and repr(shown) in str(err.value)
    assert main([str(path), "--runner", RUNNER, "-q"]) == 2
    lines = capsys.readouterr().err.splitlines()
    assert len(lines) == 1 and lines[0].startswith("error: sweep.toml: name: expected a folder name")
    assert sorted(p.name for p in tmp_path.iterdir()) == ["base.toml", "sweep.toml"]


def test_a_full_disk_is_exit_4_and_the_runs_stay_unfinished(tmp_path, capsys, monkeypatch):
    flag = tmp_path / "disk-is-full"
    flag.write_text("")
    monkeypatch.setenv(DISK_FULL_FLAG, str(flag))
    path = write_sweep(tmp_path)
    out = tmp_path / "res"
    args = [str(path), "-o", str(out), "--runner", RUNNER, "-q", "-j", "2", "--no-figures"]
    assert main(args) == 4
    err = capsys.readouterr().err.splitlines()
    assert len(err) == 1 and err[0].startswith(f"error: cannot write {out / 'runs'}/"), err
    assert err[0].endswith("/results.csv (No space left on device)"), err
    rows = read_csv(out / "runs.csv")
    assert {r["status"] for r in rows} <= {"missing", "interrupted"}, rows  # never "error"
    s = json.loads((out / "summary.json").read_text())
    assert s["errored"] == 0 and s["output_error"] == err[0].removeprefix("error: ")
    assert not [p for p in out.rglob("*") if p.name.endswith(".tmp")]
    flag.unlink()  # space again: the rerun runs every run
    again = run_sweep(path, output=out, workers=2, runner=RUNNER, progress=False, figures=False)
    assert again["executed"] == 6 and again["errored"] == 0 and again["passed"] + again["failed"] == 6


def test_a_full_disk_when_the_table_is_written_is_exit_4(tmp_path, capsys, monkeypatch):
    """The sweep's own files: the table (and so the summary) cannot be written."""
    def no_space(*args, **kwargs):
        raise sweep_report.OutputError(f"cannot write {tmp_path / 'res' / 'runs.csv'} (No space left on device)")

    monkeypatch.setattr(importlib.import_module("cosim.sweep.cli"), "write_table", no_space)
    code = main([str(write_sweep(tmp_path)), "-o", str(tmp_path / "res"), "--runner", RUNNER, "-q", "-j", "2"])
    assert code == 4
    assert capsys.readouterr().err == f"error: cannot write {tmp_path / 'res' / 'runs.csv'} (No space left on device)\n"


@pytest.mark.slow
def test_dask_counts_after_an_interruption_are_what_ran(tmp_path):
    """On a LocalCluster of 2 workers at most 2 runs are in flight: ``stopped`` counts
    them only (not the tasks queued on the workers), ``executed`` the finished plus the
    stopped ones; the resume runs the rest."""
    extra = """
    [set]
    "fake.mode" = "sleep"
    """
    path = write_sweep(tmp_path, extra)
    out = tmp_path / "res"
    proc = start([sys.executable, "-m", "cosim.sweep", str(path), "-o", str(out), "--dask-local", "-j", "2",
                  "--runner", RUNNER, "-q", "--no-figures"])
    wait_for(lambda: recorded(out) >= 2, timeout=120)
    time.sleep(0.3)
    os.kill(proc.pid, signal.SIGINT)
    _, err = proc.communicate(timeout=120)
    assert proc.returncode == 130, err
    rows = read_csv(out / "runs.csv")
    done = sum(r["status"] in ("ok", "check_failed") for r in rows)
    cut = sum(r["status"] == "interrupted" for r in rows)
    s = json.loads((out / "summary.json").read_text())
    assert s["stopped"] == s["interrupted_runs"] == cut <= 2, s
    assert s["executed"] == done + cut and s["not_started"] == 6 - s["executed"]
    again = run_sweep(path, output=out, dask_local=True, workers=2, runner=RUNNER, progress=False, figures=False)
    assert again["executed"] == 6 - done and again["stopped"] == 0 and again["runs"] == 6
    assert again["passed"] + again["failed"] == 6


HANGING_RUNNER = """import os, time
from pathlib import Path


def run(path, output=None, quiet=True, overrides=None):
    Path(output, "pid.tmp").write_text(str(os.getpid()))
    os.replace(Path(output, "pid.tmp"), Path(output, "pid"))
    time.sleep(120)
"""


@pytest.mark.skipif(not sys.platform.startswith("linux"), reason="reads the processes in /proc (Linux)")
def test_a_hanging_run_does_not_outlive_a_sweep_killed_outright(tmp_path):
    """The sweep's process killed outright (SIGKILL) while its run hangs, so that it
    can stop nothing: the run's worker and the pool's server end within seconds."""
    hang = tmp_path / "hang.py"
    hang.write_text(HANGING_RUNNER, encoding="utf-8")
    tag = str(tmp_path)
    cmd = [sys.executable, "-m", "cosim.sweep", str(write_sweep(tmp_path, gains=(1.0,))), "-o", str(tmp_path / "out"),
           "-j", "1", "--runner", f"{hang}:run", "-q", "--no-figures"]
    sweep = subprocess.Popen(cmd, env={**os.environ, TAG: tag}, stdout=subprocess.DEVNULL, stderr=subprocess.DEVNULL)
    try:
        deadline = time.monotonic() + 60
        started = []
        while not started and time.monotonic() < deadline and sweep.poll() is None:
            time.sleep(0.05)
            started = list((tmp_path / "out" / "runs").glob("*/pid"))
        assert started, "no run started"
        worker = int(started[0].read_text())
        assert worker in processes_tagged(tag, wait=0.0)  # the run hangs in its worker
        sweep.kill()
        sweep.wait()
        assert not processes_tagged(tag, wait=5.0)
    finally:
        if sweep.poll() is None:
            sweep.kill()
            sweep.wait()
        for pid in processes_tagged(tag, wait=0.0):
            os.kill(pid, signal.SIGKILL)
