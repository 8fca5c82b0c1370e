"""Full calling sequence, reset and rerun, free and re-instantiate, independent instances,
variable communication steps: each FMU through fmpy's raw FMI calls."""
from __future__ import annotations

import math
import random

import pytest

from .conftest import is_native
from .fmi_host import OK, Slave, run, uniform

PLANT_OUT = ("x_p", "v_p", "p_a", "p_b", "omega_m", "quadrant", "cavitation")
CTRL_OUT = ("u", "r_f", "e")


def _plant_u(t):
    return {"u": 2.0 if t < 0.3 else -1.5}


def _ctrl_in(t):
    return {"r": 0.1, "y": 0.05 * math.sin(7.0 * t)}


def _case(name):
    return (PLANT_OUT, _plant_u) if name == "EHA" else (CTRL_OUT, _ctrl_in)


@pytest.mark.parametrize("name", ["EHA", "QFT_N", "QFT_FTC"])
def test_sequence_reset_rerun_free_reinstantiate(fmus, name):
    outputs, inputs = _case(name)
    steps = uniform(0.5, 1e-3)
    s = Slave(fmus[name], "first")
    assert s.init() == OK
    first = run(s, steps, outputs, inputs)
    assert s.status("fmi2Terminate") == OK
    assert s.status("fmi2Reset") == OK
    assert s.init() == OK
    assert run(s, steps, outputs, inputs) == first  # bit-identical after reset
    s.free()
    s2 = Slave(fmus[name], "second")
    assert s2.init() == OK
    assert run(s2, steps, outputs, inputs) == first  # and after free + re-instantiate
    s2.free()
    assert first[-1] != first[0]  # the run moved


def test_outputs_at_initialization(fmus, backend):
    """Plant outputs after exitInitializationMode are the static equilibrium at x_p0 (the
    python FMU runs model.plant itself: bit-identical; the C one to 1e-12 relative)."""
    from model.params import NOMINAL
    from model.plant import equilibrium

    s = Slave(fmus["EHA"])
    assert s.init(x_p0=0.05, K_i=1e-11) == OK
    x, v, pa, pb, w, _ = equilibrium(NOMINAL.replace(x_p0=0.05, K_i=1e-11), K_i=1e-11)
    got = s.get("x_p", "v_p", "p_a", "p_b", "omega_m")
    if is_native(backend):
        assert got == pytest.approx([x, v, pa, pb, w], rel=1e-12, abs=1e-15)
    else:
        assert got == [x, v, pa, pb, w]
    s.free()
    c = Slave(fmus["QFT_FTC"])
    assert c.init(r=0.1, y=0.02) == OK
    assert c.get(*CTRL_OUT) == [0.0, 0.0, 0.0]  # InitialUnknowns without dependencies
    c.free()


def test_controller_preset(fmus):
    """r_init, u_init: after fmi2ExitInitializationMode the integrating controller is in steady
    state at r = y = r_init with output u_init, and stays there while they are held."""
    c = Slave(fmus["QFT_FTC"])
    assert c.init(r_init=0.05, u_init=1.5, r=0.05, y=0.05) == OK
    u0, rf0, e0 = c.get(*CTRL_OUT)
    assert u0 == 1.5 and abs(rf0 - 0.05) < 1e-15 and abs(e0) < 1e-15
    us = [u for (u,) in run(c, uniform(0.2, 1e-3), ("u",), lambda t: {"r": 0.05, "y": 0.05})]
    # Rounding in the prefilter (r_f = 0.05 - 1 ulp) reaches the integrator: ~3e-9 V in 0.2 s.
    assert max(abs(u - 1.5) for u in us) < 1e-7
    c.free()


@pytest.mark.parametrize("name", ["EHA", "QFT_FTC"])
def test_two_instances_independent(fmus, name):
    """Two instances with different parameters, stepped interleaved, each equal its solo run."""
    outputs, inputs = _case(name)
    params = [{"m_L": 0.0, "k": 65e3}, {"m_L": 300.0}] if name == "EHA" else [
        {"Ts": 1e-3, "u_max": 10.0}, {"Ts": 5e-3, "u_max": 2.0}]
    steps = uniform(0.4, 1e-3)
    solo = []
    for p in params:
        s = Slave(fmus[name])
        assert s.init(**p) == OK
        solo.append(run(s, steps, outputs, inputs))
        s.free()
    a, b = Slave(fmus[name], "a"), Slave(fmus[name], "b")
    assert a.init(**params[0]) == OK and b.init(**params[1]) == OK
    ra, rb = [], []
    for t, h in steps:
        ra += run(a, [(t, h)], outputs, inputs)
        rb += run(b, [(t, h)], outputs, inputs)
    assert ra == solo[0] and rb == solo[1]
    assert solo[0] != solo[1]
    a.free(), b.free()


def test_plant_and_controllers_in_one_process(fmus):
    """All three FMUs (and the host's own model package) coexist in one process."""
    import model.plant  # noqa: F401 - the host has the project's `model` loaded

    slaves = {n: Slave(p, n) for n, p in fmus.items()}
    for s in slaves.values():
        assert s.init() == OK
    p, c = slaves["EHA"], slaves["QFT_FTC"]
    c.set(r=0.1)
    t, h = 0.0, 1e-3
    for _ in range(2000):
        c.set(y=p.get("x_p"))
        assert c.step(t, h) == OK
        p.set(u=c.get("u"))
        assert p.step(t, h) == OK
        assert slaves["QFT_N"].step(t, h) == OK
        t += h
    assert 0.02 < p.get("x_p") < 0.12
    for s in slaves.values():
        s.free()


def _random_steps(t_end, h_min, h_max, seed, grid):
    """Random communication steps ending exactly on every point of ``grid``."""
    rng = random.Random(seed)
    steps, t = [], 0.0
    for target in grid:
        while target - t > 1e-12:
            h = min(rng.uniform(h_min, h_max), target - t)
            if target - t - h < h_min / 2:
                h = target - t
            steps.append((t, h))
            t += h
        t = target
    return steps


def test_variable_steps_plant(fmus):
    """Random steps 0.2-7 ms agree with uniform 1 ms steps at common points, constant input
    per 0.1 s interval: |dx_p| < 1e-9 m (RK4 sub-steps differ), |dp| < 1 Pa."""
    grid = [round(0.1 * k, 10) for k in range(1, 11)]
    u_of = lambda t: {"u": [3.0, -2.0, 1.0, 0.0, -4.0][int(t / 0.2 + 1e-9) % 5]}  # noqa: E731
    results = []
    for steps in (uniform(1.0, 1e-3), _random_steps(1.0, 2e-4, 7e-3, 1, grid)):
        s = Slave(fmus["EHA"])
        assert s.init() == OK
        rows = {}
        for t, h in steps:
            s.set(**u_of(t))
            assert s.step(t, h) == OK
            end = round(t + h, 9)
            if any(abs(end - g) < 1e-9 for g in grid):
                rows[round(end, 6)] = s.get("x_p", "p_a", "p_b")
        s.free()
        results.append(rows)
    assert results[0].keys() == results[1].keys() and len(results[0]) == len(grid)
    for k in results[0]:
        (x0, a0, b0), (x1, a1, b1) = results[0][k], results[1][k]
        assert abs(x0 - x1) < 1e-9 and abs(a0 - a1) < 1.0 and abs(b0 - b1) < 1.0


@pytest.mark.parametrize("name", ["QFT_N", "QFT_FTC"])
def test_variable_steps_controller(fmus, name):
    """The controller samples only at n Ts: with inputs held over each 10 ms its outputs at
    common points are bit-identical whatever the communication steps (0.3-9 ms)."""
    grid = [round(0.01 * k, 10) for k in range(1, 31)]
    r_of = lambda t: {"r": 0.1, "y": 0.001 * int(t / 0.01 + 1e-9)}  # noqa: E731
    results = []
    for steps in (uniform(0.3, 1e-3), _random_steps(0.3, 3e-4, 9e-3, 2, grid)):
        s = Slave(fmus[name])
        assert s.init() == OK
        rows = {}
        for t, h in steps:
            s.set(**r_of(t))
            assert s.step(t, h) == OK
            end = t + h
            for g in grid:
                if abs(end - g) < 1e-9:
                    rows[g] = tuple(s.get(*CTRL_OUT))
        s.free()
        results.append(rows)
    assert results[0] == results[1] and len(results[0]) == len(grid)


def test_fmus_run_one_after_another_from_deleted_folders(fmus):
    # fmpy's simulate_fmu extracts each FMU into a temporary folder and deletes it
    # afterwards; the next FMU in the same process must still instantiate (each FMU
    # carries its runtime under a package name of its own).
    from tests.compliance.subproc import run_child

    paths = [str(fmus[n]) for n in ("EHA", "QFT_FTC", "QFT_N", "EHA")]
    code = f"""
        import json
        import numpy, scipy.signal  # a host with the numeric stack loaded
        from fmpy import simulate_fmu
        finals = []
        for path in {paths!r}:
            r = simulate_fmu(path, stop_time=0.05, output_interval=1e-3)
            finals.append(float(r[r.dtype.names[1]][-1]))
        print(json.dumps({{"finals": finals}}))
    """
    rc, result, err = run_child(code)
    assert rc == 0, err[-2000:]
    assert result is not None and len(result["finals"]) == 4


def test_python_host_exits_cleanly_without_unloading(tmp_path):
    # pythonfmu 0.7 double-frees a static at process exit when the host never
    # unloads the FMU library (see fmi_base.guard_interpreter_exit). The master
    # keeps its FMU libraries loaded; before the guard every run of this scenario
    # aborted at exit with "corrupted double-linked list".
    import subprocess
    import sys

    from tests.compliance.subproc import ROOT

    cmd = [sys.executable, "-m", "cosim.run", str(ROOT / "scenarios" / "fig8_ftc_step.toml"),
           "-q", "-o", str(tmp_path), "--set", "experiment.stop_time=0.5", "--set", "output.plot=false"]
    for _ in range(2):
        proc = subprocess.run(cmd, cwd=ROOT, capture_output=True, text=True, timeout=300)
        assert proc.returncode == 0, proc.stderr[-2000:]
