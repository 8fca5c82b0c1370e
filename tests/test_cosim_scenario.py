"""Scenario validation: one-line errors naming the key, exit code 2,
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
    (("[fmu.lag]", "[fmu.lag]\nstep_multiplier = 2"),
     "[fmu.lag] step_multiplier: unknown key (did you mean step_multiple?)"),
    (("parameters = { T = 0.5 }", "parameters = { Tt = 0.5 }"),
     "[fmu.lag] parameters.Tt: no such variable in CosimTestLag.fmu (did you mean T?)"),
    # unknown FMU and variable in a connection
    (('from = "g.y"', 'from = "gg.y"'), "[[connection]] #1 from = 'gg.y': no FMU named 'gg' (did you mean g?)"),
    (('to = "lag.u"', 'to = "lag.uu"'),
     "[[connection]] #1 to = 'lag.uu': no such variable in CosimTestLag.fmu (did you mean u?)"),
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
    (("step_size = 0.01", "step_size = 0.3"),
     "[experiment] step_size: (stop_time - start_time) / step_size = 3.33333 must be a whole number >= 1"),
    (("stop_time = 1.0", 'stop_time = "1"'), "[experiment] stop_time: expected a number, got string '1'"),
    # signals
    (('kind = "step"', 'kind = "stair"'),
     "[signal.ref] kind: unknown signal kind 'stair' (one of constant, step, square, ramp, sine, table, sum)"),
    (("amplitude = 1.0", "amplitud = 1.0"), "[signal.ref] amplitud: unknown key for a step signal"),
    (('to = ["g.u"]', 'to = ["lag.u"]'),
     "[signal.ref] to[0] = 'lag.u': lag.u is already driven by the connection from g.y"),
    # missing file
    (("source = {lag}", 'source = "missing/lag.fmu"'),
     "[fmu.lag] source = 'missing/lag.fmu': no such file"),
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
    msg = _err(tmp_path, fmus,
               BASE + '\n[[check]]\nkind = "envelope"\nvariable = "lag.y"\nsignal = "reff"\npreset = "qft_eq25"\n')
    assert "[[check]] #1 signal = 'reff': no signal named 'reff' (did you mean ref?)" in msg
    msg = _err(tmp_path, fmus, BASE + "\n[[event]]\ntime = 0.5\nset = {}\n")
    assert msg == "scenario.toml: [[event]] #1 set: expected a non-empty table"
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


# --- second pass against the model descriptions: units, min/max, backends ----------------


def _with_units(src, dest, units, defs):
    """A copy of the FMU ``src`` at ``dest`` whose variables get ``units`` (name -> unit)
    and whose model description defines ``defs`` (unit -> BaseUnit attributes)."""
    import xml.etree.ElementTree as ET
    import zipfile

    with zipfile.ZipFile(src) as zin, zipfile.ZipFile(dest, "w") as zout:
        for item in zin.infolist():
            data = zin.read(item.filename)
            if item.filename == "modelDescription.xml":
                root = ET.fromstring(data)
                ud = ET.Element("UnitDefinitions")
                for name, attrs in defs.items():
                    unit = ET.SubElement(ud, "Unit", name=name)
                    ET.SubElement(unit, "BaseUnit", {k: str(v) for k, v in attrs.items()})
                root.insert(list(root).index(root.find("CoSimulation")) + 1, ud)
                for sv in root.iter("ScalarVariable"):
                    if sv.get("name") in units:
                        sv.find("Real").set("unit", units[sv.get("name")])
                data = ET.tostring(root, encoding="utf-8", xml_declaration=True)
            zout.writestr(item, data)
    return dest


LPM = {"m": 3, "s": -1, "factor": 1e-3 / 60.0}
M3S = {"m": 3, "s": -1}
DEGC = {"K": 1, "offset": 273.15}
KELVIN = {"K": 1}


@pytest.fixture(scope="module")
def unit_fmus(fmus, tmp_path_factory):
    d = tmp_path_factory.mktemp("units")
    out = {}
    for tag, y_unit in (("lpm", "L/min"), ("degC", "degC"), ("m", "m"), ("furlong", "furlong")):
        defs = {"L/min": LPM, "degC": DEGC, "m": {"m": 1}}
        out[tag] = _with_units(fmus["gain"], d / f"gain_{tag}.fmu", {"y": y_unit}, defs)
    out["m3s"] = _with_units(fmus["lag"], d / "lag_m3s.fmu", {"u": "m3/s"}, {"m3/s": M3S})
    out["K"] = _with_units(fmus["lag"], d / "lag_K.fmu", {"u": "K"}, {"K": KELVIN})
    return out


def _units_scenario(tmp_path, gain, lag, extra="", validate=True):
    text = BASE.replace("source = {gain}", "source = {g2}" + ("" if validate else "\nvalidate = false"))
    text = text.replace("source = {lag}", "source = {l2}")
    text = text.replace('to = "lag.u"\n', 'to = "lag.u"\n' + extra)
    return write_scenario(tmp_path, text, g2=gain, l2=lag)


def test_connection_converts_units_with_the_same_base(tmp_path, unit_fmus):
    sc = load(_units_scenario(tmp_path, unit_fmus["lpm"], unit_fmus["m3s"]))
    (c,) = sc.connections
    assert (c.src.unit, c.dst.unit) == ("L/min", "m3/s")
    assert c.factor == 1e-3 / 60.0 and c.offset == 0.0
    # explicit keys act on the output's value, then the unit conversion
    sc = load(_units_scenario(tmp_path, unit_fmus["lpm"], unit_fmus["m3s"], "factor = 2.0\noffset = 1.0\n"))
    (c,) = sc.connections
    assert c.factor == 2.0 * 1e-3 / 60.0 and c.offset == 1e-3 / 60.0
    # an offset: degC into K
    (c,) = load(_units_scenario(tmp_path, unit_fmus["degC"], unit_fmus["K"])).connections
    assert (c.factor, c.offset) == (1.0, 273.15)
    # without units (the plain test FMUs) or with convert = false: nothing but the explicit keys
    (c,) = load(_units_scenario(tmp_path, unit_fmus["lpm"], unit_fmus["m3s"], "convert = false\n")).connections
    assert (c.factor, c.offset) == (1.0, 0.0)


def test_connection_refuses_different_base_units(tmp_path, unit_fmus):
    path = _units_scenario(tmp_path, unit_fmus["m"], unit_fmus["m3s"])
    with pytest.raises(ScenarioError) as exc:
        load(path)
    assert str(exc.value) == ("scenario.toml: [[connection]] #1: units differ: g.y [m] -> lag.u [m3/s] have different "
                              "base units (convert = false connects the values as they are)")
    (c,) = load(_units_scenario(tmp_path, unit_fmus["m"], unit_fmus["m3s"], "convert = false\n")).connections
    assert (c.factor, c.offset) == (1.0, 0.0)
    with pytest.raises(ScenarioError, match=r"cannot convert g.y \[furlong\] -> lag.u \[m3/s\]: gain_furlong.fmu "
                                            r"does not define unit 'furlong'"):
        load(_units_scenario(tmp_path, unit_fmus["furlong"], unit_fmus["m3s"], validate=False))
    with pytest.raises(ScenarioError, match=r'The unit "furlong" of variable "y" \(line 18\) is not defined'):
        load(_units_scenario(tmp_path, unit_fmus["furlong"], unit_fmus["m3s"]))  # fmpy's validation says it first


@pytest.mark.parametrize("override, expected", [
    ({"fmu.plant.parameters.m_L": -300}, "[fmu.plant] parameters.m_L = -300: below the FMU's minimum 0"),
    ({"fmu.plant.parameters.alpha": 1.5}, "[fmu.plant] parameters.alpha = 1.5: above the FMU's maximum 1"),
    ({"fmu.plant.parameters.makeup": 2}, "[fmu.plant] parameters.makeup = 2: above the FMU's maximum 1"),
    ({"fmu.plant.parameters.makeup": 1.0}, "[fmu.plant] parameters.makeup: type mismatch: plant.makeup is Integer, "
                                           "got float 1.0"),
    ({"fmu.plant.parameters.M_L": 1.0}, "[fmu.plant] parameters.M_L: no such variable in EHA.fmu (did you mean m_L?)"),
    ({"fmu.plant.backend": "rust"}, "[fmu.plant] backend: must be 'python' or 'native', got 'rust'"),
    ({"check.0.preset": "qft_eq52"}, "[[check]] #1 preset: no envelope preset 'qft_eq52' (did you mean qft_eq25?)"),
    ({"check.0.lower": {"gain": 1.0, "poles": [1.0]}}, "[[check]] #1 lower.form: missing; gain/zeros/poles need form"),
    ({"output.interval": 0.0015}, "[output] interval: 0.0015 s must be a whole multiple of step_size (0.001 s)"),
    ({"output.display_units.Pa": "bar"}, "[output] display_units.Pa: cannot tell the factor from 'Pa' to 'bar'"),
    ({"output.display_units.mm": "m"}, "[output] display_units.mm: no variable has unit 'mm' (did you mean m?)"),
    ({"signal.ref.kind": "sum", "signal.ref.terms": ["ref"]}, "[signal.ref] amplitude: unknown key for a sum signal"),
])
def test_article_scenario_refuses_values_the_fmus_refuse(override, expected):
    from pathlib import Path

    path = Path(__file__).resolve().parents[1] / "scenarios" / "fig8_ftc_step.toml"
    with pytest.raises(ScenarioError) as exc:
        load(path, override)
    assert str(exc.value).startswith("fig8_ftc_step.toml: " + expected), str(exc.value)


def test_article_scenario_presets_units_and_interval():
    from pathlib import Path

    path = Path(__file__).resolve().parents[1] / "scenarios" / "fig8_ftc_step.toml"
    sc = load(path, {"output.interval": 0.01, "output.display_units.Pa": {"unit": "bar", "factor": 1e-5}})
    assert sc.output.interval == 0.01
    assert sc.output.display_units == {"m": ("mm", 1000.0), "Pa": ("bar", 1e-5)}
    (chk,) = sc.checks
    assert chk.preset == "qft_eq25" and len(chk.lower.poles) == 6 and len(chk.upper.zeros) == 1
    assert {n: f.backend for n, f in sc.fmus.items()} == {"ctrl": "python", "plant": "python"}
    assert load(path, backend="python").fmus["plant"].backend == "python"
    with pytest.raises(ScenarioError, match="--backend 'fortran': must be one of python, native"):
        load(path, backend="fortran")


def test_envelope_bounds_in_each_form_agree(tmp_path, fmus):
    """One bound (2/(s+2) as corners, roots and polynomials) gives one envelope."""
    forms = ['{ form = "corner", gain = 1.0, poles = [2.0] }', '{ form = "zpk", gain = 2.0, poles = [-2.0] }',
             "{ num = [2.0], den = [1.0, 2.0] }"]
    ks = []
    for lower in forms:
        text = BASE + ('\n[[check]]\nkind = "envelope"\nvariable = "lag.y"\nsignal = "ref"\n'
                       f"lower = {lower}\nupper = {lower}\n")
        (chk,) = load(write_scenario(tmp_path, text, **fmus)).checks
        ks.append((chk.lower.k, tuple(chk.lower.poles), tuple(chk.lower.zeros)))
    assert ks[0] == ks[1] == ks[2] == (2.0, (-2.0,), ())
    text = BASE + '\n[[check]]\nkind = "envelope"\nvariable = "lag.y"\nsignal = "ref"\nlower = ' + forms[0] + "\n"
    msg = _err(tmp_path, fmus, text)
    assert "[[check]] #1 upper: an envelope needs lower and upper bounds, or a preset (qft_eq25)" in msg


# --- signals: table files checked at load, sums --------------------------------------------


@pytest.mark.parametrize("csv, column, expected", [
    ("time,value\n0,0\n1,nan\n", '"value"', "ref.csv row 3 column 2 ('value'): not finite: 'nan'"),
    ("time,value\n0,0\n1,1\n1,2\n", '"value"',
     "ref.csv row 4 column 1 (time): 1.0 does not increase (previous row 1.0)"),
    ("time,value\n0,0\n1\n", '"value"', "ref.csv row 3: no column 2 ('value')"),
    ("time,value\n0,0\n1,x\n", '"value"', "ref.csv row 3 column 2 ('value'): not a number: 'x'"),
    ("time,value\n0,0\n", '"speed"', "column: no column 'speed' in ref.csv (columns: time, value)"),
    ("0,0\n1,inf\n", "1", "ref.csv row 2 column 2: not finite: 'inf'"),
])
def test_table_files_are_checked_at_load(tmp_path, fmus, csv, column, expected):
    (tmp_path / "ref.csv").write_text(csv)
    sig = f'kind = "table"\nfile = "ref.csv"\ncolumn = {column}\nto = ["g.u"]\n'
    text = BASE.replace('kind = "step"\namplitude = 1.0\nto = ["g.u"]\n', sig)
    msg = _err(tmp_path, fmus, text)
    assert msg.startswith("scenario.toml: [signal.ref] ") and msg.endswith(expected), msg


def test_table_file_error_exits_2_before_running(tmp_path, fmus):
    (tmp_path / "ref.csv").write_text("time,value\n0,0\n1,nan\n")
    text = BASE.replace('kind = "step"\namplitude = 1.0', 'kind = "table"\nfile = "ref.csv"')
    path = write_scenario(tmp_path, text, **fmus)
    proc = subprocess.run([sys.executable, "-m", "cosim.run", str(path), "-o", str(tmp_path / "out")],
                          capture_output=True, text=True)
    assert proc.returncode == 2
    assert proc.stderr.strip().splitlines() == [
        "error: scenario.toml: [signal.ref] file: ref.csv row 3 column 2 ('value'): not finite: 'nan'"]
    assert not (tmp_path / "out").exists()


def test_sum_of_signals(tmp_path, fmus):
    import numpy as np

    text = BASE.replace('to = ["g.u"]', "") + """
[signal.wave]
kind = "sine"
amplitude = 0.5
frequency = 1.0

[signal.total]
kind = "sum"
terms = ["ref", "wave", { kind = "constant", value = 2.0 }]
weights = [1.0, -1.0, 0.5]
to = ["g.u"]
"""
    sc = load(write_scenario(tmp_path, text, **fmus))
    t = np.linspace(0.0, 1.0, 101)
    sig = sc.signals
    want = sig["ref"].signal.values(t) - sig["wave"].signal.values(t) + 1.0
    assert np.array_equal(sig["total"].signal.values(t), want)
    assert [v.key for v in sig["total"].to] == ["g.u"]
    msg = _err(tmp_path, fmus, text.replace('"wave", {', '"wav", {'))
    assert msg == "scenario.toml: [signal.total] terms[1] = 'wav': no signal named 'wav' (did you mean wave?)"
    cyc = text.replace('kind = "sine"\namplitude = 0.5\nfrequency = 1.0', 'kind = "sum"\nterms = ["total"]')
    assert _err(tmp_path, fmus, cyc) == "scenario.toml: [signal.total] terms: a cycle: total -> wave -> total"
    msg = _err(tmp_path, fmus, text.replace("weights = [1.0, -1.0, 0.5]", "weights = [1.0]"))
    assert msg == "scenario.toml: [signal.total] weights: expected 3 weights (one per term), got 1"
