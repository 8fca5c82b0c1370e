"""The Python API (``cosim``): one code path with ``eha-run``, validation as the command
line, the structured array, figures, scenarios built and changed in code, sweeps, and the
``Examples`` sections of the API's docstrings (run here as doctests)."""
import doctest
import importlib
import json
import sys
from pathlib import Path

import numpy as np
import pytest

import cosim
from cosim import api
from cosim import run as cosim_run
from cosim import scenario as cosim_scenario

ROOT = Path(__file__).resolve().parent.parent
FIG8 = ROOT / "scenarios" / "fig8_ftc_step.toml"
#: Entries of summary.json that are wall times (the rest is the same in every run).
TIMING = ("wall_time_s", "phases", "init_time_s", "loop_time_s", "real_time_factor", "us_per_step")


def _untimed(summary: dict) -> dict:
    s = json.loads(json.dumps(summary))
    for k in TIMING:
        s["metrics"].pop(k, None)
    s.pop("output_directory", None)
    return s


@pytest.fixture(scope="module")
def short_run():
    return cosim.simulate(FIG8, stop_time=2.0, set={"fmu": {"plant": {"parameters": {"m_L": 150.0}}}})


def test_public_names():
    assert sorted(cosim.__all__) == sorted(["simulate", "sweep", "load", "Run", "SweepRun", "Scenario",
                                            "ScenarioError", "OutputError"])
    for name in cosim.__all__:
        assert getattr(cosim, name) is not None
    assert cosim.ScenarioError is cosim_scenario.ScenarioError
    with pytest.raises(AttributeError):
        cosim.no_such_name  # noqa: B018
    # the module cosim.sweep, once imported, leaves the function in its place
    module = importlib.import_module("cosim.sweep")
    assert hasattr(module, "run_sweep") and sys.modules["cosim.sweep"] is module
    assert cosim.sweep is api.sweep


@pytest.mark.parametrize("module", [api, cosim_scenario])
def test_docstring_examples(module, monkeypatch):
    monkeypatch.chdir(ROOT)
    failed, attempted = doctest.testmod(module, optionflags=doctest.ELLIPSIS, raise_on_error=False)
    assert attempted > 0
    assert failed == 0


def test_api_and_eha_run_write_the_same_files(tmp_path, capsys):
    """One code path: Run.save writes what eha-run writes, bit for bit (timings aside)."""
    args = ["--stop-time", "3", "--output-interval", "0.01", "--set", "fmu.plant.parameters.m_L=150"]
    assert cosim_run.main([str(FIG8), "-q", "-o", str(tmp_path / "cli"), *args]) == 0
    run = cosim.simulate(FIG8, stop_time=3, output_interval=0.01, set={"fmu.plant.parameters.m_L": 150})
    out = run.save(tmp_path / "api")
    cli_files = sorted(p.name for p in (tmp_path / "cli").iterdir())
    assert cli_files == sorted(p.name for p in out.iterdir())
    assert {"results.csv", "summary.json", "report.html", "signals.png", "check_1_envelope.png"} <= set(cli_files)
    for name in cli_files:
        if name.endswith((".csv", ".png")):
            assert (out / name).read_bytes() == (tmp_path / "cli" / name).read_bytes(), name
    s_cli = json.loads((tmp_path / "cli" / "summary.json").read_text())
    s_api = json.loads((out / "summary.json").read_text())
    assert _untimed(s_cli) == _untimed(s_api)
    assert s_api["files"] == ["results.csv", "signals.png", "check_1_envelope.png", "report.html", "summary.json"]
    # the Run's records are those of summary.json
    assert json.loads(json.dumps(run.checks)) == s_api["checks"]
    assert _untimed({"metrics": run.metrics})["metrics"] == _untimed(s_api)["metrics"]
    assert set(run.metrics["phases"]) == {"build", "load", "step", "checks"}
    assert set(s_api["metrics"]["phases"]) == {"build", "load", "step", "checks", "write", "plot", "report"}


def test_no_report(tmp_path):
    assert cosim_run.main([str(FIG8), "-q", "-o", str(tmp_path), "--stop-time", "0.5", "--no-report"]) == 0
    assert not (tmp_path / "report.html").exists()
    assert "report.html" not in json.loads((tmp_path / "summary.json").read_text())["files"]


@pytest.mark.parametrize("kwargs, argv", [
    ({"set": {"fmu.plant.parameters.m_L": -1.0}}, ["--set", "fmu.plant.parameters.m_L=-1.0"]),
    ({"set": {"fmu": {"plant": {"parameters": {"m_l": 1.0}}}}}, ["--set", "fmu.plant.parameters.m_l=1.0"]),
    ({"stop_time": -1.0}, ["--stop-time", "-1"]),
    ({"set": {"check.0.signal": "reff"}}, ["--set", "check.0.signal='reff'"]),
    ({"backend": "java"}, None),
])
def test_errors_are_the_command_lines(kwargs, argv, capsys):
    with pytest.raises(cosim.ScenarioError) as err:
        cosim.simulate(FIG8, **kwargs)
    msg = str(err.value)
    assert "\n" not in msg
    if argv is not None:
        assert cosim_run.main([str(FIG8), "-q", *argv]) == 2
        assert capsys.readouterr().err.strip() == f"error: {msg}"


@pytest.mark.parametrize("kwargs, expected", [
    ({"step_size": 0}, "--step-size: must be a finite number > 0, got 0"),
    ({"output_interval": float("nan")}, "--output-interval: must be a finite number > 0, got nan"),
    ({"set": {"": 1}}, "override '': a key must be a non-empty string"),
    ({"set": ["m_L=1"]}, "overrides: expected a dict of dotted keys, got array"),
])
def test_option_errors(kwargs, expected):
    with pytest.raises(cosim.ScenarioError, match="^" + expected.replace("(", r"\(").replace(")", r"\)") + "$"):
        cosim.simulate(FIG8, **kwargs)


def test_result_is_a_structured_array(short_run):
    res = short_run._outcome.result
    arr = short_run.result
    assert arr.dtype.names == ("time", *res.names)
    assert arr.dtype["plant.quadrant"] == np.int32 and arr.dtype["plant.x_p"] == np.float64
    np.testing.assert_array_equal(arr["time"], res.time)
    for j, name in enumerate(res.names):
        np.testing.assert_array_equal(arr[name], res.values[:, j])
    assert not arr.flags.writeable
    assert short_run.passed and short_run.status == "ok" and short_run.error is None
    assert short_run.scenario.fmus["plant"].parameters["m_L"] == 150.0


def test_to_pandas(short_run):
    pd = pytest.importorskip("pandas")
    df = short_run.to_pandas()
    assert isinstance(df, pd.DataFrame)
    assert list(df.columns) == list(short_run.result.dtype.names)
    assert df["plant.x_p"].iloc[-1] == short_run.result["plant.x_p"][-1]


def test_plot(short_run):
    fig = short_run.plot(["plant.x_p", "ctrl.u"])
    axes = fig.get_axes()
    assert [a.get_ylabel() for a in axes] == ["plant.x_p [mm]", "ctrl.u [V]"]
    assert len(short_run.plot().get_axes()) == len(short_run.result.dtype.names) - 1
    with pytest.raises(cosim.ScenarioError, match="'plant.xp' is not a recorded column.*did you mean plant.x_p"):
        short_run.plot("plant.xp")


def test_simulate_a_scenario_object_with_options():
    sc = cosim.load(FIG8)
    run = cosim.simulate(sc, stop_time=1.0, output_interval=0.1)
    assert run.result["time"][-1] == pytest.approx(1.0)
    assert len(run.result) == 11
    assert sc.experiment.stop_time == 20.0  # the scenario given is unchanged


def test_scenario_built_in_code_validates_as_its_file(tmp_path):
    """A scenario built in code and changed with replace runs as the same TOML file does."""
    tables = {
        "experiment": {"stop_time": 1.0, "step_size": 1e-3},
        "fmu": {"ctrl": {"source": "QFT_FTC"}, "plant": {"source": "EHA", "parameters": {"m_L": 100.0}}},
        "connection": [{"from": "ctrl.u", "to": "plant.u"}],
        "signal": {"ref": {"kind": "step", "amplitude": 0.05, "to": ["ctrl.r"]}},
    }
    sc = cosim.load(tables, name="built")
    sc2 = sc.replace(connection={"from": "plant.x_p", "to": "ctrl.y"},
                     signal={"leak": {"kind": "constant", "value": 1e-11, "to": ["plant.K_i"]}},
                     check={"kind": "bounds", "name": "p", "variable": "plant.p_L", "max": 3e7},
                     fmu={"plant": {"parameters": {"k": 65e3}}})
    assert [c.dst.key for c in sc2.connections] == ["plant.u", "ctrl.y"]
    assert sc2.fmus["plant"].parameters == {"m_L": 100.0, "k": 65e3}
    assert len(sc.connections) == 1  # unchanged
    toml = tmp_path / "built.toml"
    toml.write_text("""
[experiment]
stop_time = 1.0
step_size = 1e-3
[fmu.ctrl]
source = "QFT_FTC"
[fmu.plant]
source = "EHA"
parameters = { m_L = 100.0, k = 65e3 }
[[connection]]
from = "ctrl.u"
to = "plant.u"
[[connection]]
from = "plant.x_p"
to = "ctrl.y"
[signal.ref]
kind = "step"
amplitude = 0.05
to = ["ctrl.r"]
[signal.leak]
kind = "constant"
value = 1e-11
to = ["plant.K_i"]
[[check]]
kind = "bounds"
name = "p"
variable = "plant.p_L"
max = 3e7
""")
    a, b = cosim.simulate(sc2), cosim.simulate(toml)
    assert a.result.tobytes() == b.result.tobytes()
    assert json.dumps(a.checks) == json.dumps(b.checks)
    # the same mistake gives the file's message, named after the scenario
    with pytest.raises(cosim.ScenarioError) as e_code:
        sc2.replace(connection={"from": "plant.x_p", "to": "ctrl.y"})
    assert str(e_code.value) == "built: [[connection]] #3 to = 'ctrl.y': ctrl.y is already driven by the " \
                                "connection from plant.x_p"
    with pytest.raises(cosim.ScenarioError, match=r"^built: \[fmu.plant\] parameters.mL: no such variable"):
        sc2.replace(fmu={"plant": {"parameters": {"mL": 1.0}}})
    # None removes an entry; the check on the removed signal's input is gone with it
    assert "leak" not in sc2.replace(signal={"leak": None}).signals


def test_replace_keeps_the_backend():
    sc = cosim.load(FIG8, backend="native")
    assert {f.backend for f in sc.replace(set={"experiment.stop_time": 1.0}).fmus.values()} == {"native"}
    assert {f.backend for f in sc.replace(backend="python").fmus.values()} == {"python"}


TINY_SWEEP = {
    "name": "tiny",
    "base": str(FIG8),
    "set": {"output.plot": False},
    "dimension": {"m_L": {"target": "fmu.plant.parameters.m_L", "values": [0.0, 300.0], "unit": "kg"}},
    "columns": {"max_violation_mm": "checks/kind=envelope/max_violation_mm"},
    "figure": {"worst": "max_violation_mm", "panel": [{"variable": "plant.x_p", "scale": 1000.0,
                                                       "envelope": "tracking"}]},
}


@pytest.fixture(scope="module")
def tiny_sweep():
    pytest.importorskip("pandas")
    return cosim.sweep(TINY_SWEEP, set={"experiment.stop_time": 1.0, "check.0.tolerance": 0.0}, workers=1)


def test_sweep_table_and_summary(tiny_sweep, tmp_path):
    t = tiny_sweep.table
    assert list(t["m_L"]) == [0.0, 300.0]
    assert {"run_id", "status", "passed", "max_violation_mm", "metric.plant.x_p.final"} <= set(t.columns)
    s = tiny_sweep.summary
    assert s["runs"] == 2 and s["passed"] + s["failed"] + s["errored"] == 2
    assert len(tiny_sweep.failed()) == s["runs"] - s["passed"]
    figs = tiny_sweep.plot()
    assert len(figs) == 2 and figs[0].axes[0].get_lines()
    out = tiny_sweep.save(tmp_path / "copy")
    assert {"runs.csv", "summary.json", "report.html", "responses.png"} <= {p.name for p in out.iterdir()}
    assert {"runs.sqlite", "traces"} <= {p.name for p in out.iterdir()}
    worst = {w["run_id"] for w in s["worst"]}
    for run_id in t["run_id"]:
        # the run's traces are in the dataset; a worst run keeps its report and summary
        kept = {p.name for p in (out / "runs" / run_id).iterdir()} if (out / "runs" / run_id).exists() else set()
        assert kept == ({"report.html", "summary.json"} if run_id in worst else set()), kept
        tr = tiny_sweep.traces(run_id)
        assert len(tr["time"]) == 101 and tr["time"][1] == pytest.approx(0.01) and len(tr["plant.x_p"]) == 101


def test_sweep_errors():
    with pytest.raises(cosim.ScenarioError, match=r"sweep.toml: \[dimension.m_L\]: target "
                                                  r"'fmu.plant.parameters.m_L' is also fixed in \[set\]"):
        cosim.sweep(TINY_SWEEP, set={"fmu.plant.parameters.m_L": 1.0})
    with pytest.raises(cosim.ScenarioError, match="base: scenario file 'nothing.toml' not found"):
        cosim.sweep({**TINY_SWEEP, "base": "nothing.toml"})


def test_bounds_check_has_its_figure_in_the_files_and_the_report(tmp_path):
    from cosim import output

    bound = {"kind": "bounds", "name": "stroke", "variable": "plant.x_p", "max": 0.02, "t_start": 1.0}
    run = cosim.simulate(cosim.load(FIG8).replace(check=bound), stop_time=2.0)
    chk = run.checks[1]
    assert chk["status"] == "failed" and chk["time_of_max_violation"] == pytest.approx(2.0)
    out = run.save(tmp_path)
    assert "check_2_bounds.png" in json.loads((out / "summary.json").read_text())["files"]
    assert 'alt="stroke: check_2_bounds.png"' in (out / "report.html").read_text()
    fig = output.bounds_figure(chk, run.result["time"], run.result["plant.x_p"], display_units={"m": ("mm", 1e3)})
    (ax,) = fig.axes
    assert "OUTSIDE" in ax.get_title() and ax.get_ylabel() == "plant.x_p [mm]"
    limit = [ln for ln in ax.lines if ln.get_label() == "max 20 mm"][0]
    assert list(limit.get_xdata()) == [1.0, 2.0] and list(limit.get_ydata()) == [20.0, 20.0]
    worst = [ln for ln in ax.lines if ln.get_label().startswith("worst violation")][0]
    assert worst.get_xdata()[0] == pytest.approx(2.0)
