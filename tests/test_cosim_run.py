"""cosim.run: command-line flags, interrupts, honest checks, atomic outputs, plots,
per-step metrics and progress (issues 11 items 2-4, 12 items 1, 4, 5)."""
import fcntl
import json
import math
import os
import pty
import select
import signal
import struct
import subprocess
import sys
import termios
import time
from pathlib import Path

import numpy as np
import pytest

from cosim import checks as C
from cosim import output as O
from cosim import run as R
from cosim.master import Result
from cosim.scenario import load

ROOT = Path(__file__).resolve().parents[1]
SCENARIOS = ROOT / "scenarios"
FIG8 = SCENARIOS / "fig8_ftc_step.toml"
FIG10 = SCENARIOS / "fig10_ftc_leak.toml"


def cli(*args, cwd=ROOT, **kw):
    return subprocess.run([sys.executable, "-m", "cosim.run", *map(str, args)], capture_output=True, text=True,
                          cwd=cwd, **kw)


def summary_of(out):
    return json.loads((Path(out) / "summary.json").read_text())


def read_csv(path):
    lines = Path(path).read_text().splitlines()
    return lines[0].split(","), np.array([[float(v) for v in ln.split(",")] for ln in lines[1:]])


# --- --help and flags --------------------------------------------------------------------


def test_help_lists_every_option_with_examples(capsys):
    assert R.main(["--help"]) == 0
    text = capsys.readouterr().out
    for flag in ("--output", "--quiet", "--set", "--stop-time", "--step-size", "--output-interval",
                 "--real-time", "--backend", "--list"):
        assert flag in text, flag
    assert "examples:" in text and "eha-run" in text and "exit codes:" in text and "130" in text


def test_stop_time_step_size_and_output_interval(tmp_path):
    proc = cli(FIG8, "-q", "-o", tmp_path, "--stop-time", 0.5, "--step-size", 2e-3, "--output-interval", 0.01,
               "--set", "output.plot=false", "--set", "fmu.ctrl.parameters.Ts=2e-3")
    assert proc.returncode == 0, proc.stderr
    s = summary_of(tmp_path)
    ex = s["experiment"]
    assert (ex["stop_time"], ex["step_size"], ex["output_interval"]) == (0.5, 2e-3, 0.01)
    assert ex["steps"] == ex["steps_done"] == 250 and ex["time_reached"] == 0.5
    header, data = read_csv(tmp_path / "results.csv")
    assert header[0] == "time" and len(data) == 51
    assert np.allclose(np.diff(data[:, 0]), 0.01, atol=1e-12)
    assert s["checks"][0]["status"] == "passed"


@pytest.mark.parametrize("args, key", [
    (("--output-interval", "0.0015"), "interval"),
    (("--stop-time", "nan"), "stop_time"),
    (("--step-size", "-1"), "--step-size"),
])
def test_bad_flag_values_are_one_line(tmp_path, args, key):
    proc = cli(FIG8, "-q", "-o", tmp_path, *args)
    assert proc.returncode == 2
    lines = proc.stderr.strip().splitlines()
    assert len(lines) == 1 and key in lines[0] and "Traceback" not in proc.stderr


def test_real_time_paces_the_loop_and_reports_the_factor(tmp_path):
    proc = cli(FIG8, "-o", tmp_path, "--stop-time", 0.4, "--real-time", 2, "--set", "output.plot=false")
    assert proc.returncode == 0, proc.stderr
    m = summary_of(tmp_path)["metrics"]
    assert m["real_time_target"] == 2.0
    # paced: never faster than 2 simulated s per wall s (a loaded machine may be slower)
    assert m["loop_time_s"] >= 0.4 / 2 - 0.01
    assert m["real_time_factor"] <= 2.0 * 1.05
    assert "target 2" in proc.stdout


def test_list_an_fmu_and_a_scenario():
    proc = cli("EHA", "--list")
    assert proc.returncode == 0, proc.stderr
    rows = {ln.split()[0]: ln.split() for ln in proc.stdout.splitlines()[1:]}
    assert proc.stdout.splitlines()[0].split() == ["name", "causality", "variability", "type", "unit", "start",
                                                   "min", "max", "description"]
    assert rows["x_p"][1:5] == ["output", "continuous", "Real", "m"]
    assert rows["u"][1:5] == ["input", "continuous", "Real", "V"]
    assert rows["m_L"][1:7] == ["parameter", "fixed", "Real", "kg", "300", "0"]
    assert "capabilities of EHA.fmu: FMI 2.0 co-simulation; needsExecutionTool=false" in proc.stdout
    proc = cli(FIG8, "--list")
    assert proc.returncode == 0, proc.stderr
    lines = {ln.split()[0]: ln for ln in proc.stdout.splitlines()[1:]}
    assert "300.0 (scenario; FMU: 300)" in lines["plant.m_L"]
    assert lines["signal.ref"].split()[1:5] == ["signal", "continuous", "Real", "m"]
    assert "ctrl.Ts" in lines
    proc = cli("NoSuchFMU", "--list")
    assert proc.returncode == 2 and len(proc.stderr.strip().splitlines()) == 1


def test_backend_flag(tmp_path):
    out = {}
    for b in ("python", "native"):
        proc = cli(FIG8, "-q", "-o", tmp_path / b, "--backend", b, "--stop-time", 2, "--set", "output.plot=false")
        assert proc.returncode == 0, proc.stderr
        assert summary_of(tmp_path / b)["fmus"]["plant"]["backend"] == b
        h, data = read_csv(tmp_path / b / "results.csv")
        out[b] = data[:, h.index("plant.x_p")]
    assert np.max(np.abs(out["python"] - out["native"])) <= 1e-9
    proc = cli("EHA", "--list", "--backend", "native")
    assert proc.returncode == 0 and "x_p" in proc.stdout


def test_bad_backend_is_refused_by_argparse():
    proc = cli(FIG8, "--backend", "java")
    assert proc.returncode == 2 and "invalid choice" in proc.stderr


# --- interrupts, honest checks -----------------------------------------------------------


@pytest.mark.parametrize("sig", [signal.SIGINT, signal.SIGTERM])
def test_interrupt_ends_with_130_and_a_valid_summary(tmp_path, sig):
    from fmu_build.builtin import fmu_path

    fmu_path("EHA"), fmu_path("QFT_FTC")  # built before the clock starts
    p = subprocess.Popen([sys.executable, "-m", "cosim.run", str(FIG10), "-q", "-o", str(tmp_path),
                          "--stop-time", "1000", "--real-time", "1"],
                         cwd=ROOT, stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True)
    time.sleep(8.0)
    p.send_signal(sig)
    _, err = p.communicate(timeout=60)
    assert p.returncode == 130, err
    lines = err.strip().splitlines()
    assert len(lines) == 1 and signal.Signals(sig).name in lines[0], err
    assert "KeyboardInterrupt" not in err and "FMU error" not in err
    s = summary_of(tmp_path)
    assert s["status"] == "interrupted"
    ex = s["experiment"]
    assert 0 < ex["steps_done"] < ex["steps"] and 0 < ex["time_reached"] < 1000
    (chk,) = s["checks"]
    assert chk["status"] == "incomplete" and chk["passed"] is False
    _, data = read_csv(tmp_path / "results.csv")  # the rows done
    assert len(data) == ex["steps_done"] + 1 and data[-1, 0] == pytest.approx(ex["time_reached"])


def _fig8(stop=None):
    return load(FIG8, {"experiment.stop_time": stop} if stop else None)


def _result(sc, t, x, status="ok"):
    names = list(sc.output.variables)
    values = np.zeros((len(t), len(names)))
    values[:, names.index("plant.x_p")] = x
    return Result(time=np.asarray(t, float), names=names, values=values, types=["Real"] * len(names),
                  units=[None] * len(names), status=status, error=None if status == "ok" else "boom",
                  steps=len(t) - 1, order=["ctrl", "plant"])


@pytest.mark.parametrize("status, n", [("fmu_error", 100), ("ok", 100), ("fmu_error", 1), ("fmu_error", 0)])
def test_a_run_that_stops_early_never_passes_its_check(status, n):
    sc = _fig8(stop=1.0)
    t = np.arange(n) * 1e-3
    # x exactly on the lower bound would pass a complete run
    lo, _ = C.envelope(sc.signals["ref"].signal.values(t), 1e-3, sc.checks[0].lower, sc.checks[0].upper)
    checks, _ = C.evaluate(sc, _result(sc, t, lo, status))
    (c,) = checks
    assert c["status"] == "incomplete" and c["passed"] is False
    assert c["time_reached"] == (t[-1] if n else None)


def test_a_complete_run_inside_passes():
    sc = _fig8(stop=0.1)
    t = np.arange(101) * 1e-3
    t[-1] = 0.1
    lo, _ = C.envelope(sc.signals["ref"].signal.values(t), 1e-3, sc.checks[0].lower, sc.checks[0].upper)
    (c,), env = C.evaluate(sc, _result(sc, t, lo), {"m": ("mm", 1e3)})
    assert c["status"] == "passed" and c["passed"] and c["max_violation_mm"] == 0.0
    assert "tracking" in env


def test_an_fmu_failure_at_the_start_is_incomplete_not_passed(tmp_path):
    proc = cli(FIG8, "-o", tmp_path, "--set", "fmu.plant.parameters.m_L=-300")
    assert "Traceback" not in proc.stderr
    if proc.returncode == 2:  # refused at the door against the model description
        assert "m_L" in proc.stderr and len(proc.stderr.strip().splitlines()) == 1
        return
    assert proc.returncode == 3, proc.stderr
    s = summary_of(tmp_path)
    assert s["status"] == "fmu_error"
    (c,) = s["checks"]
    assert c["status"] == "incomplete" and not c["passed"]
    assert "INCOMPLETE" in proc.stdout and "passed" not in proc.stdout


# --- atomic outputs, exit 4, non-finite values -------------------------------------------


def test_unwritable_output_directory_is_exit_4_naming_the_path(tmp_path):
    blocker = tmp_path / "file"
    blocker.write_text("")
    proc = cli(FIG8, "-q", "-o", blocker / "sub", "--stop-time", 0.01)
    assert proc.returncode == 4
    lines = proc.stderr.strip().splitlines()
    assert len(lines) == 1 and str(blocker / "sub") in lines[0] and "Traceback" not in proc.stderr


def test_a_failed_write_leaves_no_partial_file_and_is_exit_4(tmp_path):
    (tmp_path / "summary.json").mkdir()  # the rename onto it fails: already the "running" summary
    proc = cli(FIG8, "-q", "-o", tmp_path, "--stop-time", 0.01, "--set", "output.plot=false")
    assert proc.returncode == 4
    assert str(tmp_path / "summary.json") in proc.stderr and len(proc.stderr.strip().splitlines()) == 1
    assert sorted(p.name for p in tmp_path.iterdir()) == ["summary.json"]  # no temp files, no lock, no run


def test_atomic_write_keeps_the_old_file_when_writing_fails(tmp_path):
    f = tmp_path / "x.json"
    f.write_text("old")

    def boom(fh):
        fh.write("half")
        raise OSError(28, "No space left on device")

    with pytest.raises(O.OutputError, match="x.json.*No space left"):
        O.atomic_write(f, boom)
    assert f.read_text() == "old" and [p.name for p in tmp_path.iterdir()] == ["x.json"]
    # a new file gets the permissions of a plain open() (the umask), not mkstemp's 0600
    umask = os.umask(0o022)
    os.umask(umask)
    O.atomic_write(tmp_path / "y.csv", lambda fh: fh.write("a\n"))
    assert (tmp_path / "y.csv").stat().st_mode & 0o777 == 0o666 & ~umask


def test_non_finite_values_give_valid_json_csv_and_plots(tmp_path):
    sc = _fig8(stop=0.1)
    t = np.arange(101) * 1e-3
    x = np.full(101, np.nan)
    res = _result(sc, t, x)
    res.values[5, 1] = np.inf
    checks, env = C.evaluate(sc, res)
    assert checks[0]["passed"] is False and math.isnan(checks[0]["max_violation"])
    summary = {"checks": checks, "metrics": O.metrics(res), "x": [np.nan, np.float64(np.inf), np.int64(3)]}
    O.write_summary(tmp_path / "summary.json", summary)
    back = json.loads((tmp_path / "summary.json").read_text())
    assert back["checks"][0]["max_violation"] is None and back["x"] == [None, None, 3]
    assert back["metrics"]["plant.x_p"] == {"final": None, "min": None, "max": None, "max_abs": None}
    O.write_csv(tmp_path / "results.csv", res)
    assert "nan" in (tmp_path / "results.csv").read_text()
    files = O.plot(tmp_path, res, checks, env)
    assert "check_1_envelope.png" in files


def test_a_table_signal_with_nan_gives_no_traceback(tmp_path):
    (tmp_path / "leak.csv").write_text("time,K\n0,0\n0.05,nan\n1,0\n")
    scen = tmp_path / "s.toml"
    text = FIG10.read_text().replace('directory = "../results/fig10_ftc_leak"', 'directory = "out"')
    text = text.replace('kind = "ramp"\nt_start = 0.0\nt_end = 60.0\nstart_value = 0.0\nend_value = 2.4e-11',
                        'kind = "table"\nfile = "leak.csv"\ncolumn = "K"')
    scen.write_text(text)
    proc = cli(scen, "-q", "--stop-time", 0.2)
    assert "Traceback" not in proc.stderr and proc.returncode in (1, 2, 3), proc.stderr
    assert len(proc.stderr.strip().splitlines()) <= 1
    if proc.returncode != 2:
        s = summary_of(tmp_path / "out")  # valid JSON
        assert s["checks"][0]["passed"] is False


# --- plots and metrics -------------------------------------------------------------------


def test_plot_labels_units_scales_and_worst_violation(tmp_path):
    sc = _fig8(stop=1.0)
    n = 1001
    t = np.arange(n) * 1e-3
    names = ["plant.x_p", "ctrl.u", "plant.cavitation", "plant.quadrant", "signal.ref"]
    r = np.where(t < 0.9995, 0.1, 0.0)  # a square wave whose last sample drops
    x = 0.1 * (1 - np.exp(-t / 0.2))
    x[500] += 0.02  # one violation
    values = np.column_stack([x, 2 * np.ones(n), (t > 0.5).astype(float), np.where(t < 0.3, 2.0, 1.0), r])
    res = Result(time=t, names=names, values=values, types=["Real", "Real", "Boolean", "Integer", "Real"],
                 units=["m", "V", None, None, None], status="ok", error=None, steps=n - 1, order=[])
    lo, hi = C.envelope(r, 1e-3, sc.checks[0].lower, sc.checks[0].upper)
    c = C.check_envelope(t, x, r, 1e-3, sc.checks[0].lower, sc.checks[0].upper, 1e-3)
    c.pop("_bounds")
    c.update(name="tracking", variable="plant.x_p", signal="ref", tolerance=1e-3, unit="m", status="failed")
    files, figs = O.plot(tmp_path, res, [c], {"tracking": (lo, hi, r, x)}, units={"signal.ref": "m"},
                         display_units={"m": ("mm", 1e3)}, return_figures=True)
    assert files == ["signals.png", "check_1_envelope.png"]
    sig_fig, env_fig = figs
    axes = sig_fig.axes
    assert [ax.get_ylabel() for ax in axes] == ["plant.x_p [mm]", "ctrl.u [V]", "plant.cavitation [-]",
                                                "plant.quadrant [-]", "signal.ref [mm]"]
    assert axes[-1].get_xlabel() == "time [s]"
    assert np.isclose(axes[0].lines[0].get_ydata()[-1], x[-1] * 1e3)
    # Boolean and Integer columns: step plots with their own integer ticks
    assert axes[2].lines[0].get_drawstyle() == "steps-post" and axes[2].get_ylim() == (-0.2, 1.2)
    assert [tk.get_text() for tk in axes[2].get_yticklabels()] == ["false", "true"]
    assert all(float(v).is_integer() for v in axes[3].get_yticks())
    # the reference as the loop applies it: the last sample does not drop
    assert axes[4].lines[0].get_ydata()[-1] == 100.0
    (ax,) = env_fig.axes
    assert ax.get_ylabel() == "plant.x_p [mm]" and ax.get_xlabel() == "time [s]"
    assert "mm" in ax.get_title() and "OUTSIDE" in ax.get_title()
    labels = [tx.get_text() for leg in env_fig.legends for tx in leg.get_texts()]
    worst = [lab for lab in labels if lab.startswith("worst violation")]
    assert worst and "mm" in worst[0] and "0.5 s" in worst[0]
    marker = [ln for ln in ax.lines if ln.get_label().startswith("worst")][0]
    assert marker.get_xdata()[0] == pytest.approx(0.5)


def test_the_cli_writes_plots_without_warnings(tmp_path):
    proc = cli(FIG8, "-q", "-o", tmp_path, "--stop-time", 0.5)
    assert proc.returncode == 0
    assert proc.stderr == ""
    s = summary_of(tmp_path)
    assert {"signals.png", "check_1_envelope.png"} <= set(s["files"])


def test_step_metrics_of_first_and_second_order_responses():
    dt, tau = 1e-4, 0.2
    t = np.arange(0, 3.0 + dt / 2, dt)
    r = np.full_like(t, 2.0)
    x = 2.0 * (1 - np.exp(-t / tau))
    (m,) = C.step_metrics(t, x, r, r0=0.0)
    assert (m["from"], m["to"], m["time"]) == (0.0, 2.0, 0.0)
    assert m["overshoot"] == 0.0
    assert m["rise_time"] == pytest.approx(tau * math.log(9), abs=2 * dt)
    assert m["settling_time"] == pytest.approx(tau * math.log(50), abs=2 * dt)
    assert m["steady_state_error"] == pytest.approx(-2.0 * math.exp(-3.0 / tau))
    # under-damped second order, zeta = 0.5: 16.3 % overshoot; a step down at 1.5 s
    zeta, wn = 0.5, 10.0
    wd = wn * math.sqrt(1 - zeta**2)

    def resp(tt):
        return 1 - np.exp(-zeta * wn * tt) * (np.cos(wd * tt) + zeta / math.sqrt(1 - zeta**2) * np.sin(wd * tt))

    r = np.where(t < 1.5 - dt / 2, 1.0, 0.0)
    x = np.where(t < 1.5 - dt / 2, resp(t), resp(t) - resp(np.clip(t - 1.5, 0, None)))
    up, down = C.step_metrics(t, x, r, r0=0.0)
    expect = 100 * math.exp(-math.pi * zeta / math.sqrt(1 - zeta**2))
    assert up["overshoot_pct"] == pytest.approx(expect, abs=0.05)
    assert down["overshoot_pct"] == pytest.approx(expect, abs=0.05) and down["to"] == 0.0
    assert down["time"] == pytest.approx(1.5)
    # a sine has no steps; the held last sample of a square wave is not a step
    assert C.step_metrics(t, x, np.sin(t), 0.0) == []
    r = np.ones_like(t)
    r[-1] = 0.0
    assert len(C.step_metrics(t, x, r, 0.0)) == 1


def test_envelope_relative_to_the_initial_reference():
    sc = _fig8()
    lower, upper = sc.checks[0].lower, sc.checks[0].upper
    t = np.arange(2001) * 1e-3
    r = 0.1 * np.ones_like(t)
    lo0, hi0 = C.envelope(r, 1e-3, lower, upper)
    c0 = C.check_envelope(t, lo0, r, 1e-3, lower, upper, 0.0, r0=0.0)
    assert c0["max_violation"] == 0.0 and np.array_equal(c0["_bounds"][0], lo0)  # as before for r0 = 0
    # holding 0.15 with a step of 0.1 on top: the bounds are 0.15 + T (r - 0.15)
    r2 = 0.15 + r
    c = C.check_envelope(t, 0.15 + lo0, r2, 1e-3, lower, upper, 0.0, r0=0.15)
    assert np.allclose(c["_bounds"][0], 0.15 + lo0, atol=1e-15) and c["max_violation"] <= 1e-15
    # a held position is inside its own envelope from the first sample
    c = C.check_envelope(t, np.full_like(t, 0.15), np.full_like(t, 0.15), 1e-3, lower, upper, 0.0, r0=0.15)
    assert c["max_violation"] == 0.0 and c["steps"] == []


# --- progress and phases -----------------------------------------------------------------


def test_phases_and_wall_time_cover_the_whole_run(tmp_path):
    proc = cli(FIG8, "-o", tmp_path, "--stop-time", 0.5)
    assert proc.returncode == 0, proc.stderr
    assert proc.stderr == ""  # not a terminal: no progress bars
    m = summary_of(tmp_path)["metrics"]
    assert set(m["phases"]) == {"build", "load", "step", "checks", "write", "plot", "report"}
    assert sum(m["phases"].values()) <= m["wall_time_s"]
    assert m["loop_time_s"] <= m["phases"]["step"]


def test_progress_bars_on_a_terminal_and_quiet_under_quiet(tmp_path):
    def run_on_pty(*extra):
        master, slave = pty.openpty()
        fcntl.ioctl(slave, termios.TIOCSWINSZ, struct.pack("HHHH", 40, 120, 0, 0))  # a sized terminal
        p = subprocess.Popen([sys.executable, "-m", "cosim.run", str(FIG8), "-o", str(tmp_path),
                              "--stop-time", "2", *extra],
                             cwd=ROOT, stdout=subprocess.DEVNULL, stderr=slave, stdin=subprocess.DEVNULL,
                             )
        os.close(slave)
        out = b""
        while True:
            ready, _, _ = select.select([master], [], [], 60)
            if not ready:
                break
            try:
                chunk = os.read(master, 65536)
            except OSError:
                break
            if not chunk:
                break
            out += chunk
        p.wait(timeout=60)
        os.close(master)
        return p.returncode, out.decode("utf-8", "replace")

    rc, text = run_on_pty()
    assert rc == 0
    assert " step:" in text and "step/s" in text and "<" in text  # tqdm's [elapsed<remaining]
    assert "plot:" in text and "write:" in text
    rc, text = run_on_pty("--quiet")
    assert rc == 0 and text == ""


def test_entry_points_are_the_python_m_commands():
    import importlib

    import tomllib

    scripts = tomllib.loads((ROOT / "pyproject.toml").read_text())["project"]["scripts"]
    assert {"eha-run", "eha-sweep", "eha-fmu-build", "eha-qft-verify", "eha-loopshape"} <= set(scripts)
    assert scripts["eha-run"] == "cosim.run:cli" and scripts["eha-sweep"] == "cosim.sweep.cli:cli"
    for name, target in scripts.items():
        module, func = target.split(":")
        assert callable(getattr(importlib.import_module(module), func)), name
        proc = subprocess.run([sys.executable, "-m", module.removesuffix(".__main__"), "--help"],
                              capture_output=True, text=True, cwd=ROOT)
        assert proc.returncode == 0 and "usage:" in proc.stdout, (name, proc.stderr)


def test_a_command_ends_with_its_atexit_handlers_and_flushed_streams():
    """cosim.process.finish: the exit status passes through, atexit handlers run, what
    was printed is flushed; a live non-daemon thread is still joined (sys.exit)."""
    code = ("import atexit, sys, threading, time; from cosim.process import finish; "
            "atexit.register(lambda: print('handler', flush=True)); "
            "sys.stdout.write('printed;'); sys.stderr.write('said;'); {thread}finish({status})")
    proc = subprocess.run([sys.executable, "-c", code.format(thread="", status=3)], capture_output=True, text=True)
    assert (proc.returncode, proc.stdout, proc.stderr) == (3, "printed;handler\n", "said;")
    late = "threading.Thread(target=lambda: (time.sleep(0.2), print('thread', flush=True))).start(); "
    proc = subprocess.run([sys.executable, "-c", code.format(thread=late, status=None)], capture_output=True,
                          text=True)
    assert (proc.returncode, proc.stdout) == (0, "printed;thread\nhandler\n")


def test_a_master_that_polls_should_stop_gives_partial_results(tmp_path, monkeypatch):
    """Contract 5: simulate(sc, progress, should_stop) polls between steps; a signal sets
    the flag, the master stops, run_file writes the rows done and an honest summary."""
    calls = {}
    before = signal.getsignal(signal.SIGINT)  # SIG_IGN where the suite runs as a background job

    def fake_simulate(sc, progress=None, should_stop=None, real_time=None, recording=None):
        n = sc.experiment.n_steps
        for i in range(n):
            if i == 40:
                os.kill(os.getpid(), signal.SIGINT)  # handled: only sets the flag
            if should_stop():
                break
        calls["steps"] = i
        t = np.arange(i + 1) * sc.experiment.step_size
        res = _result(sc, t, np.zeros(i + 1), status="interrupted")
        recording.add(res.time, res.values, {})  # the rows go through the run's recording
        res.time, res.values, _ = recording.finish()
        res.steps = i
        return res

    monkeypatch.setattr(R, "simulate", fake_simulate)
    s = R.run_file(FIG8, output=tmp_path, overrides={"experiment.stop_time": 1.0})
    assert calls["steps"] == 40
    assert s["status"] == "interrupted" and R.EXIT[s["status"]] == 130
    assert s["experiment"]["steps_done"] == 40 and s["experiment"]["time_reached"] == pytest.approx(0.04)
    assert s["checks"][0]["status"] == "incomplete" and "SIGINT" in s["error"]
    back = summary_of(tmp_path)
    assert back["status"] == "interrupted" and back["checks"][0]["passed"] is False
    _, data = read_csv(tmp_path / "results.csv")
    assert len(data) == 41
    assert signal.getsignal(signal.SIGINT) is before  # restored
