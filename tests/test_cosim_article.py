"""The article's scenarios through the CLI.

Each run is a separate ``python -m cosim.run`` process: that is the command users
run, and its exit code is part of what is tested.
"""
import csv
import json
import subprocess
import sys
from pathlib import Path

import numpy as np
import pytest

ROOT = Path(__file__).resolve().parents[1]
SCENARIOS = ROOT / "scenarios"


def run_cli(name, out, *sets):
    args = [sys.executable, "-m", "cosim.run", str(SCENARIOS / f"{name}.toml"), "-q", "-o", str(out)]
    for s in sets:
        args += ["--set", s]
    proc = subprocess.run(args, capture_output=True, text=True, cwd=ROOT)
    summary = json.loads((Path(out) / "summary.json").read_text())
    return proc, summary


def read_csv(path):
    with open(path) as fh:
        rows = list(csv.reader(fh))
    return rows[0], np.array(rows[1:], dtype=float)


@pytest.mark.parametrize("name", ["fig7_normal_step", "fig8_ftc_step"])
def test_steps_without_leak_stay_inside_the_envelope(tmp_path, name):
    proc, s = run_cli(name, tmp_path)
    assert proc.returncode == 0, proc.stderr
    (chk,) = s["checks"]
    assert chk["passed"] and chk["tolerance"] == 1e-3
    assert chk["max_violation"] <= 1e-3
    # docs/model.md: both designs settle within 0.1 mm of 100 mm
    assert abs(s["metrics"]["plant.x_p"]["final"] - 0.1) < 1e-4
    (step,) = chk["steps"]  # one reference step, 0 -> 100 mm at t = 0
    assert (step["time"], step["from"], step["to"]) == (0.0, 0.0, 0.1)
    assert step["overshoot_pct"] < 1.0 and 2.0 < step["rise_time"] < 6.0
    assert step["settling_time"] is not None and step["settling_time"] < 12.0
    assert abs(step["steady_state_error"]) < 1e-4
    assert chk["status"] == "passed" and chk["time_reached"] == 20.0
    assert s["experiment"]["order"] == ["ctrl", "plant"]


@pytest.mark.slow
def test_fig9_normal_design_leaves_the_envelope_under_leakage(tmp_path):
    proc, s = run_cli("fig9_normal_leak", tmp_path)
    assert proc.returncode == 1, proc.stderr
    assert s["status"] == "check_failed"
    (chk,) = s["checks"]
    assert not chk["passed"] and chk["max_violation"] > 1e-3
    # error against the 100 mm held over the last step, at t = 100 s
    assert s["experiment"]["time_reached"] == 100.0
    assert chk["final_error"] < -0.015


@pytest.mark.slow
def test_fig10_ftc_design_tolerates_the_leak(tmp_path):
    proc, s = run_cli("fig10_ftc_leak", tmp_path)
    assert proc.returncode == 0, proc.stderr
    (chk,) = s["checks"]
    assert chk["passed"]
    assert 0.0 < chk["max_violation"] <= 1e-3  # the ramp disturbance: ~0.3 mm, inside the tolerance
    assert abs(s["metrics"]["plant.Q_l_lpm"]["max_abs"] - 4.3) <= 0.2
    header, data = read_csv(tmp_path / "results.csv")
    assert header[0] == "time" and "plant.Q_l_lpm" in header and len(data) == 100001
    # five edges of the square wave (the stop-time sample is not a step), each settled
    assert [st["time"] for st in chk["steps"]] == [0.0, 20.0, 40.0, 60.0, 80.0]
    assert all(st["settling_time"] is not None and abs(st["steady_state_error"]) < 1e-3 for st in chk["steps"])


@pytest.mark.slow
def test_fig8_matches_a_monolithic_solve_ivp_reference(tmp_path):
    """The master's sampled loop against scipy solve_ivp (tight tolerances) between
    samples with the controller's own difference equations: max |x_p error| <= 1e-5 m."""
    from controllers.closed_loop import controller_for
    from model.params import NOMINAL
    from tests.reference import sampled_loop

    T, Ts = 8.0, 1e-3
    proc, s = run_cli("fig8_ftc_step", tmp_path, f"experiment.stop_time={T}", "output.plot=false")
    assert proc.returncode == 0, proc.stderr
    header, data = read_csv(tmp_path / "results.csv")
    x_cosim = data[:, header.index("plant.x_p")]
    p = NOMINAL.replace(m_L=300.0, k=130e3)
    ctrl = controller_for("FTC", Ts, p.u_max)
    x_ref = sampled_loop(p, int(round(T / Ts)), Ts, lambda i, x: ctrl.sample(0.1, x))
    assert len(x_ref) == len(x_cosim)
    err = np.max(np.abs(x_cosim - x_ref))
    print(f"max |x_p error| = {err:.3g} m")
    assert err <= 1e-5
    assert abs(x_ref[-1] - 0.1) < 5e-3  # the reference does track the step


HOLD = "hold_150mm_leak_sine"
NO_LEAK = ("signal.leak.end_value=0", "output.plot=false", "experiment.stop_time=5")


def test_a_loop_started_in_steady_state_holds_its_position(tmp_path):
    """Plant at equilibrium at x_p0, controller preset by r_init/u_init, no leak: nothing moves."""
    proc, s = run_cli(HOLD, tmp_path, *NO_LEAK)
    assert proc.returncode == 0, proc.stderr
    (chk,) = s["checks"]
    assert chk["reference_initial"] == 0.15 and chk["status"] == "passed"
    assert chk["max_violation"] < 1e-8  # m: the envelope is taken relative to r0 = 150 mm
    x = s["metrics"]["plant.x_p"]
    assert abs(x["min"] - 0.15) < 1e-8 and abs(x["max"] - 0.15) < 1e-8
    assert s["metrics"]["ctrl.u"]["max_abs"] < 1e-6  # V: the holding voltage without leakage is 0


def test_without_the_preset_the_same_hold_leaves_the_envelope(tmp_path):
    """The controller started from zero state (r_init = 0) dips and swings: the check fails."""
    proc, s = run_cli(HOLD, tmp_path, *NO_LEAK, "fmu.ctrl.parameters.r_init=0")
    assert proc.returncode == 1, proc.stderr
    (chk,) = s["checks"]
    assert chk["status"] == "failed" and chk["max_violation"] > 0.01


@pytest.mark.slow
def test_hold_150mm_while_the_leak_ramps_in_then_follow_a_sine(tmp_path):
    from cosim.checks import envelope
    from cosim.scenario import load

    proc, s = run_cli(HOLD, tmp_path, "output.plot=false")
    assert proc.returncode == 0, proc.stderr
    (chk,) = s["checks"]
    assert chk["passed"] and chk["time_reached"] == 40.0
    # the worst point is the leak's onset (about 8 mm, before the sine starts) ...
    assert 5e-3 < chk["max_violation"] < 1e-2 and chk["time_of_max_violation"] < 5.0
    # ... and the sine from t = 10 s is tracked inside the envelope to within 1 mm
    header, data = read_csv(tmp_path / "results.csv")
    t, x, r = (data[:, header.index(k)] for k in ("time", "plant.x_p", "signal.ref"))
    sc = load(SCENARIOS / f"{HOLD}.toml")
    lo, hi = envelope(r - 0.15, 1e-3, sc.checks[0].lower, sc.checks[0].upper)
    viol = np.maximum(np.maximum(lo + 0.15 - x, x - hi - 0.15), 0.0)
    assert viol[t >= 10.0].max() < 1e-3
    assert 8.0 < s["metrics"]["plant.Q_l_lpm"]["max"] < 10.5  # L/min: the full fault at this load


@pytest.mark.slow
@pytest.mark.parametrize("name", ["fig8_ftc_step", "fig10_ftc_leak"])
def test_native_and_python_backends_give_the_same_outcome(tmp_path, name):
    """--backend switches every built-in FMU; the article's outcome and x_p (to 1e-9 m) stay."""
    x, status = {}, {}
    for b in ("python", "native"):
        args = [sys.executable, "-m", "cosim.run", str(SCENARIOS / f"{name}.toml"), "-q", "-o", str(tmp_path / b),
                "--backend", b, "--set", "output.plot=false"]
        proc = subprocess.run(args, capture_output=True, text=True, cwd=ROOT)
        assert proc.returncode == 0, proc.stderr
        s = json.loads((tmp_path / b / "summary.json").read_text())
        status[b] = (s["status"], [c["status"] for c in s["checks"]])
        header, data = read_csv(tmp_path / b / "results.csv")
        x[b] = data[:, header.index("plant.x_p")]
    assert status["python"] == status["native"] == ("ok", ["passed"])
    assert len(x["python"]) == len(x["native"])
    assert np.max(np.abs(x["python"] - x["native"])) <= 1e-9
