"""Scenario validation (issue 4 item 3): one-line errors naming the key, exit code 2,
and the dotted-key overrides of run_file / --set."""
import subprocess
import sys

import pytest

from cosim.run import main, run_file
from cosim.scenario import ScenarioError, apply_override, load, parse_override
from tests.cosim_fmus.build import cached, write_scenario

BASE = """
[experiment]
stop_time = 1.0
step_size = 0.01

[fmu.g]
source = {gain}
parameters = { k = 2.0 }

[fmu.lag]
source = {lag}
parameters = { T = 0.5 }

[[connection]]
from = "g.y"
to = "lag.u"

[signal.ref]
kind = "step"
amplitude = 1.0
to = ["g.u"]
"""


@pytest.fixture(scope="module")
def fmus(tmp_path_factory):
    return cached(tmp_path_factory)


def _err(tmp_path, fmus, text, overrides=None):
    path = write_scenario(tmp_path, text, **fmus)
    with pytest.raises(ScenarioError) as exc:
        load(path, overrides)
    msg = str(exc.value)
    assert "\n" not in msg and msg.startswith("scenario.toml: ")
    return msg


def test_base_scenario_is_valid(tmp_path, fmus):
    sc = load(write_scenario(tmp_path, BASE, **fmus))
    assert list(sc.fmus) == ["g", "lag"]
    assert sc.fmus["g"].parameters == {"k": 2.0}
    assert sc.experiment.n_steps == 100
    # default recording: every output, then the signals
    assert sc.output.variables == ("g.y", "lag.y", "lag.n_steps", "lag.positive", "signal.ref")


@pytest.mark.parametrize("edit, expected", [
    # unknown keys, with a suggestion
    (("[experiment]", "[experiment]\nstep_sise = 1"), "[experiment] step_sise: unknown key (did you mean step_size?)"),
    (("[fmu.lag]", "[fmu.lag]\nstep_multiplier = 2"), "[fmu.lag] step_multiplier: unknown key (did you mean step_multiple?)"),
    (("parameters = { T = 0.5 }", "parameters = { Tt = 0.5 }"),
     "[fmu.lag] parameters.Tt: no such variable in CosimTestLag.fmu (did you mean T?)"),
    # unknown FMU and variable in a connection
    (('from = "g.y"', 'from = "gg.y"'), "[[connection]] #1 from = 'gg.y': no FMU named 'gg' (did you mean g?)"),
    (('to = "lag.u"', 'to = "lag.uu"'), "[[connection]] #1 to = 'lag.uu': no such variable in CosimTestLag.fmu (did you mean u?)"),
    # connecting to an output, from an input
    (('to = "lag.u"', 'to = "lag.y"'), "[[connection]] #1 to = 'lag.y': lag.y is an output, not an input"),
    (('from = "g.y"', 'from = "g.u"'), "[[connection]] #1 from = 'g.u': g.u is an input, not an output"),
    # type mismatch: Integer output into a Real input, a string for a Real parameter
    (('from = "g.y"', 'from = "lag.n_steps"'), None),
    (("parameters = { k = 2.0 }", 'parameters = { k = "two" }'),
     "[fmu.g] parameters.k: type mismatch: g.k is Real, got string 'two'"),
    (("parameters = { T = 0.5 }", "parameters = { T = 0.5, fail_fatal = 1 }"),
     "[fmu.lag] parameters.fail_fatal: type mismatch: lag.fail_fatal is Boolean, got integer 1"),
    # experiment ranges
    (("stop_time = 1.0", "stop_time = 0.0"), "[experiment] stop_time: must be > start_time (0.0), got 0.0"),
    (("step_size = 0.01", "step_size = 0.0"), "[experiment] step_size: must be > 0, got 0.0"),
    (("step_size = 0.01", "step_size = -1e-3"), "[experiment] step_size: must be > 0, got -0.001"),
    (("step_size = 0.01", "step_size = 0.3"), "[experiment] step_size: (stop_time - start_time) / step_size = 3.33333 must be a whole number >= 1"),
    (("stop_time = 1.0", 'stop_time = "1"'), "[experiment] stop_time: expected a number, got string '1'"),
    # signals
    (('kind = "step"', 'kind = "stair"'), "[signal.ref] kind: unknown signal kind 'stair' (one of constant, step, square, ramp, sine, table, sum)"),
    (("amplitude = 1.0", "amplitud = 1.0"), "[signal.ref] amplitud: unknown key for a step signal"),
    (('to = ["g.u"]', 'to = ["lag.u"]'), "[signal.ref] to[0] = 'lag.u': lag.u is already driven by the connection from g.y"),
    # missing file
    (("source = {lag}", 'source = "missing/lag.fmu"'), "[fmu.lag] source = 'missing/lag.fmu': no such file: missing/lag.fmu"),
])
def test_bad_scenarios_give_one_line_naming_the_key(tmp_path, fmus, edit, expected):
    old, new = edit
    assert old in BASE
    msg = _err(tmp_path, fmus, BASE.replace(old, new, 1))
    if expected is None:
        assert "type mismatch: lag.n_steps is Integer, lag.u is Real" in msg
    else:
        assert msg.startswith("scenario.toml: " + expected), msg


def test_two_connections_into_one_input(tmp_path, fmus):
    text = BASE.replace('to = ["g.u"]', "to = []") + '\n[[connection]]\nfrom = "lag.y"\nto = "lag.u"\n'
    msg = _err(tmp_path, fmus, text)
    assert "[[connection]] #2 to = 'lag.u': lag.u is already driven by the connection from g.y" in msg


def test_events_and_checks_are_validated(tmp_path, fmus):
    msg = _err(tmp_path, fmus, BASE + '\n[[event]]\ntime = 0.5\nset = { "lag.T" = 1.0 }\n')
    assert "[[event]] #1 set.lag.T: lag.T is a fixed parameter; only tunable parameters change during a run" in msg
    msg = _err(tmp_path, fmus, BASE + '\n[[event]]\ntime = 2.0\nset = { "lag.K" = 1.0 }\n')
    assert "[[event]] #1 time: 2.0 is outside [start_time, stop_time] = [0.0, 1.0]" in msg
    msg = _err(tmp_path, fmus, BASE + '\n[[check]]\nkind = "envelope"\nvariable = "lag.y"\nsignal = "reff"\npreset = "qft_eq25"\n')
    assert "[[check]] #1 signal = 'reff': no signal named 'reff' (did you mean ref?)" in msg
    msg = _err(tmp_path, fmus, BASE + '\n[[check]]\nkind = "envelop"\nvariable = "lag.y"\n')
    assert "[[check]] #1 kind: unknown check kind 'envelop'" in msg


def test_unknown_builtin_name_is_a_scenario_error(tmp_path, fmus):
    msg = _err(tmp_path, fmus, BASE.replace("source = {lag}", 'source = "EHAX"'))
    assert "[fmu.lag] source = 'EHAX': unknown built-in FMU 'EHAX'" in msg


def test_invalid_toml(tmp_path, fmus):
    msg = _err(tmp_path, fmus, BASE + "\n[experiment\n")
    assert msg.startswith("scenario.toml: invalid TOML:")


def test_cli_exit_code_2_one_line_no_traceback(tmp_path, fmus):
    path = write_scenario(tmp_path, BASE.replace("parameters = { T = 0.5 }", "parameters = { Tt = 0.5 }"), **fmus)
    proc = subprocess.run([sys.executable, "-m", "cosim.run", str(path), "-o", str(tmp_path / "out")],
                          capture_output=True, text=True)
    assert proc.returncode == 2
    assert proc.stderr.strip().splitlines() == [
        "error: scenario.toml: [fmu.lag] parameters.Tt: no such variable in CosimTestLag.fmu (did you mean T?)"]
    assert "Traceback" not in proc.stderr


def test_missing_scenario_file(tmp_path, capsys):
    assert main([str(tmp_path / "nope.toml"), "-q"]) == 2
    assert "no such scenario file" in capsys.readouterr().err


# --- overrides --------------------------------------------------------------------------


def test_apply_override_paths():
    raw = {"fmu": {"plant": {"parameters": {"m_L": 300.0}}}, "event": [{"time": 1.0, "set": {}}]}
    apply_override(raw, "fmu.plant.parameters.m_L", 150.0)
    apply_override(raw, "event.0.set.plant.F_ext", 10)
    apply_override(raw, "event.1.time", 2.0)  # index == length appends
    apply_override(raw, "experiment.stop_time", 20.0)
    assert raw["fmu"]["plant"]["parameters"]["m_L"] == 150.0
    assert raw["event"][0]["set"] == {"plant.F_ext": 10}
    assert raw["event"][1] == {"time": 2.0}
    assert raw["experiment"] == {"stop_time": 20.0}
    with pytest.raises(ScenarioError, match="index 5 out of range"):
        apply_override(raw, "event.5.time", 1.0)
    with pytest.raises(ScenarioError, match="expected an index"):
        apply_override(raw, "event.first.time", 1.0)


def test_parse_override_uses_toml_values():
    assert parse_override("a.b=1.5e-3") == ("a.b", 1.5e-3)
    assert parse_override("a=true") == ("a", True)
    assert parse_override('a="x"') == ("a", "x")
    assert parse_override("a=[1, 2]") == ("a", [1, 2])
    assert parse_override("fmu.p.source=EHA") == ("fmu.p.source", "EHA")  # bare word: a string
    with pytest.raises(ScenarioError):
        parse_override("novalue")


def test_overrides_are_validated_like_the_file(tmp_path, fmus):
    path = write_scenario(tmp_path, BASE, **fmus)
    sc = load(path, {"fmu.lag.parameters.T": 0.25, "signal.ref.amplitude": 0.05, "experiment.stop_time": 2.0})
    assert sc.fmus["lag"].parameters["T"] == 0.25
    assert sc.signals["ref"].signal.amplitude == 0.05
    assert sc.experiment.n_steps == 200
    with pytest.raises(ScenarioError, match=r"\[fmu.lag\] parameters.TT: no such variable"):
        load(path, {"fmu.lag.parameters.TT": 1.0})
    with pytest.raises(ScenarioError, match="must be > 0"):
        run_file(path, output=tmp_path / "o", overrides={"experiment.step_size": -1.0})
    assert main([str(path), "-q", "-o", str(tmp_path / "o2"), "--set", "experiment.step_size=0"]) == 2
