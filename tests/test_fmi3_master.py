"""The master on FMI 3.0 co-simulation units and on Model Exchange units.

- fig8 and fig10 with the FMI 3.0 native FMUs give results bit-identical to the FMI 2.0
  ones (the same C code), through the API and through ``eha-run --fmi-version 3``;
- the plant as a Model Exchange unit (FMI 2.0 and 3.0; fixed-step RK4 and CVode)
  reproduces fig8 and fig10 within a stated tolerance of the co-simulation plant, and
  the article's outcomes (the checks pass);
- bad keys (an unknown ``fmi_version``, ``solver`` on a co-simulation-only unit, a
  setting of the other solver method, FMI 3.0 from the pythonfmu backend) are one-line
  errors naming the key, before anything runs; a failed integration ends the run as an
  FMU error naming the unit and the time.
"""
from __future__ import annotations

import json
import subprocess
import sys
from pathlib import Path

import numpy as np
import pytest

import cosim
from cosim.scenario import ScenarioError

ROOT = Path(__file__).resolve().parents[1]
SC = ROOT / "scenarios"
FIGS = {"fig8": SC / "fig8_ftc_step.toml", "fig10": SC / "fig10_ftc_leak.toml"}
BOTH = {"fmu.plant.fmi_version": 3, "fmu.ctrl.fmi_version": 3}
#: x_p of the Model Exchange plant against the co-simulation plant [m] over fig8 and
#: fig10: RK4 on sub-steps of at most 1e-4 s (measured 1.9e-10 / 2.0e-10 m), CVode at
#: rtol 1e-9, atol 1e-12 (measured 6.6e-9 / 2.4e-8 m)
RK4_TOLERANCE, CVODE_TOLERANCE = 1e-9, 1e-7
RK4 = {"method": "rk4", "step": 1e-4}
CVODE = {"method": "cvode", "rtol": 1e-9, "atol": 1e-12}


def _run(fig: str, stop: float | None = None, **overrides):
    return cosim.simulate(FIGS[fig], backend="native", stop_time=stop, set=overrides or None)


@pytest.mark.parametrize("fig", sorted(FIGS))
def test_fmi3_cosimulation_bit_identical(fig):
    r2, r3 = _run(fig), _run(fig, **BOTH)
    assert r2.status == r3.status == "ok" and r2.passed == r3.passed
    assert r2.result.dtype == r3.result.dtype and r2.result.tobytes() == r3.result.tobytes()


def test_fmi3_mixed_versions_bit_identical():
    """An FMI 3.0 controller beside an FMI 2.0 plant (one kernel, two call tables)."""
    r2, r3 = _run("fig10", 10.0), _run("fig10", 10.0, **{"fmu.ctrl.fmi_version": 3})
    assert r2.result.tobytes() == r3.result.tobytes()


def test_eha_run_fmi_version_results_csv(tmp_path):
    out = {}
    for v in (2, 3):
        out[v] = tmp_path / f"fmi{v}"
        cmd = [sys.executable, "-m", "cosim.run", str(FIGS["fig8"]), "--backend", "native", "--fmi-version", str(v),
               "--stop-time", "5", "-o", str(out[v]), "-q", "--no-report", "--set", "output.plot=false"]
        proc = subprocess.run(cmd, capture_output=True, text=True, cwd=ROOT)
        assert proc.returncode == 0, proc.stderr
        fmus = json.loads((out[v] / "summary.json").read_text())["fmus"]
        assert {f["fmi_version"] for f in fmus.values()} == {v}
    assert (out[2] / "results.csv").read_bytes() == (out[3] / "results.csv").read_bytes()


@pytest.mark.parametrize(("fig", "solver", "tolerance"), [
    pytest.param("fig8", RK4, RK4_TOLERANCE, id="fig8-rk4"),
    pytest.param("fig8", CVODE, CVODE_TOLERANCE, id="fig8-cvode"),
    pytest.param("fig10", RK4, RK4_TOLERANCE, marks=pytest.mark.slow, id="fig10-rk4"),
    pytest.param("fig10", CVODE, CVODE_TOLERANCE, marks=pytest.mark.slow, id="fig10-cvode"),
])
def test_model_exchange_plant(fig, solver, tolerance):
    """The ME plant in the master: the article's outcome (the checks pass, as with the
    CS plant), x_p within the tolerance of the CS plant at every recorded point."""
    cs = _run(fig)
    me = _run(fig, **{"fmu.plant.solver": solver})
    assert me.status == "ok", me.error
    assert me.passed and cs.passed
    dx = np.max(np.abs(me.result["plant.x_p"] - cs.result["plant.x_p"]))
    assert dx <= tolerance, dx


@pytest.mark.parametrize("version", [2, 3])
def test_model_exchange_rk4_reproducible(version):
    ov = {"fmu.plant.solver": RK4, "fmu.plant.fmi_version": version}
    a, b = _run("fig8", 2.0, **ov), _run("fig8", 2.0, **ov)
    assert a.result.tobytes() == b.result.tobytes()


@pytest.mark.parametrize("solver", [RK4, CVODE], ids=["rk4", "cvode"])
def test_model_exchange_versions_agree(solver):
    """FMI 2.0 and 3.0 ME plants (with FMI 2.0 and 3.0 controllers) under the same
    solver: the same numbers."""
    a = _run("fig10", 8.0, **{"fmu.plant.solver": solver})
    b = _run("fig10", 8.0, **{"fmu.plant.solver": solver, **BOTH})
    assert a.status == b.status == "ok", (a.error, b.error)
    assert a.result.tobytes() == b.result.tobytes()


def test_failed_integration_names_unit_and_time():
    """CVode held to steps of 1e-9 s gives up (mxstep) within the first communication
    step: the run ends as an FMU error naming the unit, the call, the communication point
    and CVode's reason with the time it reached."""
    r = _run("fig8", 1.0, **{"fmu.plant.solver": {"method": "cvode", "max_step": 1e-9}})
    assert r.status == "fmu_error" and len(r.result) == 1  # the initial row only
    assert r.error.startswith("plant: fmi2DoStep returned Error at t = 0 s: CVode error -1: At t = "), r.error
    assert "mxstep steps taken before reaching tout" in r.error and "\n" not in r.error


@pytest.mark.parametrize(("overrides", "key"), [
    ({"fmu.plant.fmi_version": 4}, "[fmu.plant] fmi_version"),
    ({"fmu.plant.fmi_version": 3}, "[fmu.plant] fmi_version = 3"),  # python backend
    ({"fmu.plant.solver": {"method": "rk4"}}, "[fmu.plant] solver.step"),
    ({"fmu.plant.solver": {"method": "cvode", "step": 1e-3}}, "[fmu.plant] solver.step"),
    ({"fmu.plant.solver": {"method": "rk4", "step": 1e-4, "rtol": 1e-6}}, "[fmu.plant] solver.rtol"),
    ({"fmu.plant.solver": {"method": "dopri"}}, "[fmu.plant] solver.method"),
    ({"fmu.ctrl.solver": {"method": "cvode"}}, "[fmu.ctrl] solver"),
])
def test_bad_keys(overrides, key):
    backend = None if overrides.get("fmu.plant.fmi_version") == 3 else "native"
    with pytest.raises(ScenarioError) as e:
        cosim.load(FIGS["fig8"], set=overrides, backend=backend)
    msg = str(e.value)
    assert "\n" not in msg and key in msg, msg


def test_eha_run_bad_fmi_version_is_one_line():
    proc = subprocess.run([sys.executable, "-m", "cosim.run", str(FIGS["fig8"]), "--fmi-version", "3"],
                          capture_output=True, text=True, cwd=ROOT)
    assert proc.returncode == 2
    assert proc.stderr.count("\n") == 1 and "fmi_version = 3" in proc.stderr and "native" in proc.stderr


def test_list_shows_interfaces():
    proc = subprocess.run([sys.executable, "-m", "cosim.run", "EHA", "--list", "--backend", "native",
                           "--fmi-version", "3"], capture_output=True, text=True, cwd=ROOT)
    assert proc.returncode == 0, proc.stderr
    assert "FMI 3.0 co-simulation and model exchange (5 continuous states, 4 event indicators)" in proc.stdout


def test_eha_sweep_fmi_version(tmp_path):
    """``eha-sweep --fmi-version 3`` runs the FMI 3.0 FMUs: the runs' table equals the
    FMI 2.0 sweep's (the same numbers), and the summary says the version."""
    import csv

    tables = {}
    for v in (2, 3):
        out = tmp_path / f"fmi{v}"
        cmd = [sys.executable, "-m", "cosim.sweep", str(SC / "fig11_ftc_sweep.toml"), "--backend", "native",
               "--fmi-version", str(v), "--limit", "2", "--workers", "1", "--no-figures", "-q", "-o", str(out)]
        proc = subprocess.run(cmd, capture_output=True, text=True, cwd=ROOT)
        assert proc.returncode in (0, 1), proc.stderr[-2000:]
        assert json.loads((out / "summary.json").read_text())["fmi_version"] == v
        for run in (out / "runs").iterdir():  # each run's FMUs were of that version
            fmus = json.loads((run / "summary.json").read_text())["fmus"]
            assert {f["fmi_version"] for f in fmus.values()} == {v}
        with open(out / "runs.csv", newline="") as f:
            rows = list(csv.DictReader(f))
        timings = ("time", "phases", "per_step")
        tables[v] = [{k: r[k] for k in r if not any(w in k for w in timings)} for r in rows]
        assert len(rows) == 2 and all(r["status"] == "ok" for r in rows), rows
    assert tables[2] == tables[3]


@pytest.mark.parametrize(("version", "method"), [(2, "rk4"), (3, "rk4"), (2, "euler")])
def test_model_exchange_c_stepper_bit_identical(version, method, monkeypatch):
    """The kernel's C sub-stepper of a fixed-step ME unit and the Python integrator give
    bit-identical results over fig8's first 3 s, with events (the steps the C stepper
    hands back to Python) and steps made in C both counted."""
    from cosim.me import ModelExchange

    units, stepper = [], ModelExchange.kernel_stepper

    def kept(self):
        units.append(self)
        return stepper(self)

    monkeypatch.setattr(ModelExchange, "kernel_stepper", kept)
    ov = {"fmu.plant.solver": {**RK4, "method": method}, **({"fmu.plant.fmi_version": 3} if version == 3 else {})}
    c = _run("fig8", 3.0, **ov)
    kme = units[-1]._kme
    monkeypatch.setattr(ModelExchange, "C_STEPPER", False)
    py = _run("fig8", 3.0, **ov)
    assert c.status == py.status == "ok", (c.error, py.error)
    assert units[-1]._kme is None
    assert kme.c_steps > 2900 and kme.py_steps > 0, (kme.c_steps, kme.py_steps)
    assert c.result.tobytes() == py.result.tobytes()
