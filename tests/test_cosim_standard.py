"""The generic master held to the FMI 2.0 standard, on the probe test FMU
(``tests/cosim_fmus/c/probe.c``): exact communication points, endings an FMU
announces (fmi2Discard with fmi2Terminated), fmi2Terminate at every ending."""
import csv
import json
import math

import numpy as np
import pytest

from cosim.plan import final_step
from cosim.run import main, run_file
from tests.cosim_fmus.build import write_scenario
from tests.cosim_fmus.probe import build_probe


@pytest.fixture(scope="module")
def probe(tmp_path_factory):
    return build_probe(tmp_path_factory.mktemp("probe"))


def read_csv(path):
    with open(path, newline="") as fh:
        rows = list(csv.reader(fh))
    return rows[0], np.array(rows[1:], dtype=float)


def one_probe(stop, step, params="", extra="", fmu_extra=""):
    return f"""
[experiment]
stop_time = {stop}
step_size = {step}
[fmu.m]
source = {{probe}}
parameters = {{ {params} }}
{fmu_extra}
[output]
variables = ["m.x", "m.n"]
plot = false
{extra}"""


def run(tmp_path, text, probe, **kw):
    path = write_scenario(tmp_path, text, probe=probe)
    s = run_file(path, output=tmp_path / "out", **kw)
    return s, *read_csv(tmp_path / "out" / "results.csv")


# --- exact communication points ------------------------------------------------------------


@pytest.mark.parametrize("t0,h,n,m", [(0.0, 1e-4, 30000, 1), (0.0, 0.1, 3, 1), (0.3, 0.1, 7, 1), (0.0, 0.2, 50, 1),
                                      (-1.0, 1e-3, 1001, 1), (0.0, 0.01, 100, 7), (1e5, 0.1, 10, 3),
                                      (0.0, 0.25, 8, 1)])
def test_final_step_ends_at_the_stop_time_exactly(t0, h, n, m):
    stop = t0 + round(n * h, 12)
    first, size = final_step(t0, h, n, m, stop)
    t = t0 + first * h
    assert first % m == 0 and first < n <= first + m
    assert t + size <= stop and math.isclose(t + size, stop, rel_tol=1e-15, abs_tol=1e-15)
    assert size > 0
    if t + (n - first) * h == stop:  # the grid lands on the stop time: the regular step is kept
        assert size == (n - first) * h


def test_an_fmu_told_the_stop_time_is_never_stepped_past_it(tmp_path, probe):
    # 30000 steps of 1e-4 s: t_n + h ends at 3.0000000000000004; the probe (strict)
    # returns fmi2Error for a step past the stop time it was given
    s, header, data = run(tmp_path, one_probe(3, 1e-4), probe)
    assert s["status"] == "ok", s["error"]
    assert data[-1, 0] == 3.0 and data[-1, 1] == 3.0  # the row's time and the FMU's own time
    assert int(data[-1, 2]) == 30000 and s["experiment"]["time_reached"] == 3.0


def test_a_slow_fmus_last_step_is_what_is_left(tmp_path, probe):
    s, header, data = run(tmp_path, one_probe(1, 0.01, fmu_extra="step_multiple = 7"), probe)
    assert s["status"] == "ok", s["error"]
    assert data[-1, 1] == 1.0 and int(data[-1, 2]) == 15  # 14 steps of 7 h, the 15th of 2 h


def test_show_plan_names_the_last_step(tmp_path, probe, capsys):
    path = write_scenario(tmp_path, one_probe(3, 1e-4), probe=probe)
    assert main([str(path), "--show-plan"]) == 0
    out = capsys.readouterr().out
    assert "the last from step 29999 over 9.999999999976694e-05 s, to the stop time" in out


# --- endings ------------------------------------------------------------------------------


def test_an_fmu_that_terminates_ends_the_run_normally_as_fmpy_does(tmp_path, probe):
    from fmpy import simulate_fmu

    s, header, data = run(tmp_path, one_probe(10, 0.25, "t_end = 8.7"), probe)
    assert s["status"] == "terminated" and s["error"] is None
    assert s["terminated"] == {"fmu": "m", "time": 8.7}
    assert data[-1, 0] == 8.7 and data[-2, 0] == 8.5 and data[-1, 1] == 8.7
    assert s["experiment"]["time_reached"] == 8.7
    ref = simulate_fmu(str(probe), stop_time=10, output_interval=0.25, start_values={"t_end": 8.7},
                       output=["x", "n"])
    assert np.array_equal(ref["time"], data[:, 0])
    assert np.array_equal(ref["x"], data[:, 1]) and np.array_equal(ref["n"], data[:, 2])
    assert any("m: fmi2Terminate" in line for line in s["fmu_log"])


def test_termination_on_a_communication_point_adds_no_row(tmp_path, probe):
    s, header, data = run(tmp_path, one_probe(10, 0.25, "t_end = 8.5"), probe)
    assert s["status"] == "terminated" and s["terminated"]["time"] == 8.5
    assert list(data[-2:, 0]) == [8.25, 8.5]


def test_every_instance_is_terminated_and_checks_are_incomplete(tmp_path, probe, capsys):
    text = """
[experiment]
stop_time = 2
step_size = 0.1
[fmu.a]
source = {probe}
parameters = { t_end = 1.05 }
[fmu.b]
source = {probe}
[[connection]]
from = "a.x"
to = "b.u"
[output]
variables = ["a.x", "b.y"]
plot = false
[[check]]
kind = "bounds"
variable = "b.y"
max = 100
"""
    path = write_scenario(tmp_path, text, probe=probe)
    assert main([str(path), "-o", str(tmp_path / "out"), "--quiet"]) == 1  # the check is incomplete
    s = json.loads((tmp_path / "out" / "summary.json").read_text())
    assert s["status"] == "terminated" and s["terminated"] == {"fmu": "a", "time": 1.05}
    assert s["checks"][0]["status"] == "incomplete" and s["checks"][0]["passed"] is False
    assert {line for line in s["fmu_log"] if line.endswith(": fmi2Terminate")} == {"[OK] a: fmi2Terminate",
                                                                          "[OK] b: fmi2Terminate"}
    header, data = read_csv(tmp_path / "out" / "results.csv")
    assert data[-1, 0] == 1.05 and data[-1, 1] == 1.05


def test_without_checks_a_terminated_run_exits_0(tmp_path, probe):
    path = write_scenario(tmp_path, one_probe(10, 0.25, "t_end = 8.7"), probe=probe)
    assert main([str(path), "-o", str(tmp_path / "out"), "--quiet"]) == 0


# --- algebraic loops ----------------------------------------------------------------------


def two_probes(loops="", k=0.5, c=1.0, out_a="y", out_b="y", probe_b="probe", extra=""):
    return f"""
[experiment]
stop_time = 1
step_size = 0.25
{loops}
{extra}
[fmu.a]
source = {{probe}}
parameters = {{ k = {k}, c = {c} }}
[fmu.b]
source = {{{probe_b}}}
parameters = {{ k = {k}, c = {c} }}
[[connection]]
from = "a.{out_a}"
to = "b.u"
[[connection]]
from = "b.{out_b}"
to = "a.u"
[output]
variables = ["a.y", "b.y"]
plot = false
"""


@pytest.fixture(scope="module")
def probe_variants(tmp_path_factory):
    d = tmp_path_factory.mktemp("probe_variants")
    return {"nodeps": build_probe(d, "ProbeNoDeps", dependencies=False),
            "nostate": build_probe(d, "ProbeNoState", canGetAndSetFMUstate=False),
            "fixedstep": build_probe(d, "ProbeFixedStep", canHandleVariableCommunicationStepSize=False),
            "once": build_probe(d, "ProbeOnce", canBeInstantiatedOnlyOncePerProcess=True)}


def test_a_loop_needs_a_declared_choice(tmp_path, probe, capsys):
    path = write_scenario(tmp_path, two_probes(), probe=probe)
    assert main([str(path), "-o", str(tmp_path / "out"), "--quiet"]) == 2
    err = capsys.readouterr().err.strip()
    assert len(err.splitlines()) == 1
    assert "[experiment] loops: algebraic loop of direct feedthrough (FMUs a, b: a.y -> b.u, b.y -> a.u)" in err


def test_outputs_without_direct_feedthrough_make_no_loop(tmp_path, probe, probe_variants):
    from cosim.scenario import load

    # x depends on no input where dependencies are declared, on every input where none are
    sc = load(write_scenario(tmp_path, two_probes(out_a="x", out_b="x"), probe=probe))
    assert sc.loops == []
    text = two_probes('loops = "delay"', out_a="x", out_b="x", probe_b="nodeps")
    text = text.replace("source = {probe}", "source = {nodeps}")
    sc = load(write_scenario(tmp_path, text, **probe_variants))
    assert [lp.fmus for lp in sc.loops] == [("a", "b")]


def test_delay_records_the_delayed_connection(tmp_path, probe):
    s, header, data = run(tmp_path, two_probes('loops = "delay"'), probe)
    assert s["status"] == "ok"
    assert s["loops"] == [{"fmus": ["a", "b"], "variables": ["a.u", "a.y", "b.u", "b.y"],
                           "connections": ["a.y -> b.u", "b.y -> a.u"], "mode": "delay",
                           "delayed": ["b.y -> a.u"]}]
    assert data[1, 1] != data[1, 2]  # a read b's value of the previous point


def test_iterate_converges_to_the_fixed_point_at_every_point(tmp_path, probe):
    s, header, data = run(tmp_path, two_probes('loops = "iterate"\nloop_tolerance = 1e-15'), probe)
    assert s["status"] == "ok", s["error"]
    assert np.all(np.abs(data[:, 1:] - 2.0) <= 1e-14)  # y = 0.5 y + 1
    assert s["loops"][0]["mode"] == "iterate" and 1 < s["loops"][0]["iterations_used"] <= 100


def test_iterate_that_does_not_converge_exits_3_naming_the_loop(tmp_path, probe, capsys):
    path = write_scenario(tmp_path, two_probes('loops = "iterate"\nloop_iterations = 20', k=1.0), probe=probe)
    assert main([str(path), "-o", str(tmp_path / "out"), "--quiet"]) == 3
    err = capsys.readouterr().err
    assert "algebraic loop FMUs a, b: a.y -> b.u, b.y -> a.u: no convergence in 20 iterations at t = 0 s" in err
    s = json.loads((tmp_path / "out" / "summary.json").read_text())
    assert s["status"] == "fmu_error"


def test_iterate_needs_fmus_that_get_and_set_their_state(tmp_path, probe, probe_variants, capsys):
    text = two_probes('loops = "iterate"', probe_b="nostate")
    path = write_scenario(tmp_path, text, probe=probe, **probe_variants)
    assert main([str(path), "-o", str(tmp_path / "out"), "--quiet"]) == 2
    assert "b (ProbeNoState.fmu) cannot get and set its state" in capsys.readouterr().err


def test_a_discard_without_termination_is_a_failure_and_healthy_fmus_are_terminated(tmp_path, probe, capsys):
    text = one_probe(10, 0.25, "t_end = 8.7, terminate = false").replace("[output]", """
[fmu.other]
source = {probe}
[output]""")
    path = write_scenario(tmp_path, text, probe=probe)
    assert main([str(path), "-o", str(tmp_path / "out"), "--quiet"]) == 3
    assert "FMU error: m: fmi2DoStep returned Discard at t = 8.5 s" in capsys.readouterr().err
    s = json.loads((tmp_path / "out" / "summary.json").read_text())
    assert s["status"] == "fmu_error" and "terminated" not in s
    # a Discard leaves m in a state where fmi2Terminate is allowed
    assert {line for line in s["fmu_log"] if line.endswith(": fmi2Terminate")} == {"[OK] m: fmi2Terminate",
                                                                                  "[OK] other: fmi2Terminate"}
    header, data = read_csv(tmp_path / "out" / "results.csv")
    assert data[-1, 0] == 8.5


# --- multi-rate -----------------------------------------------------------------------------


def test_a_slow_fmu_shows_and_passes_its_last_point_causally(tmp_path, probe):
    text = """
[experiment]
stop_time = 3
step_size = 0.25
[fmu.a]
source = {probe}
step_multiple = 4
[fmu.b]
source = {probe}
[[connection]]
from = "a.x"
to = "b.u"
[output]
variables = ["a.x", "b.y"]
plot = false
"""
    s, header, data = run(tmp_path, text, probe)
    assert s["status"] == "ok", s["error"]
    t, ax, by = data.T
    n = np.arange(len(t))
    assert np.array_equal(ax, 0.25 * (n // 4 * 4))  # a's time at its last point at or before t
    assert by[0] == 0.0 and np.array_equal(by[1:], 0.25 * ((n[1:] - 1) // 4 * 4))  # b read it over [t_n, t_n+1)


def test_a_slow_fmu_alone_agrees_with_fmpy_at_its_points(tmp_path, probe):
    from fmpy import simulate_fmu

    s, header, data = run(tmp_path, one_probe(3, 0.25, fmu_extra="step_multiple = 4"), probe)
    ref = simulate_fmu(str(probe), stop_time=3, output_interval=1.0, output=["x", "n"])
    points = data[::4]
    assert np.array_equal(ref["time"], points[:, 0]) and np.array_equal(ref["x"], points[:, 1])
    assert np.array_equal(ref["n"], points[:, 2])


# --- capability flags -------------------------------------------------------------------------


@pytest.mark.parametrize("stop,ok", [(1, False), (0.98, True)])
def test_a_variable_step_is_refused_for_an_fmu_that_cannot_take_one(tmp_path, probe_variants, stop, ok, capsys):
    text = one_probe(stop, 0.01, fmu_extra="step_multiple = 7")  # 100 steps: 14 of 7 h and one of 2 h
    path = write_scenario(tmp_path, text, probe=probe_variants["fixedstep"])
    code = main([str(path), "-o", str(tmp_path / "out"), "--quiet"])
    err = capsys.readouterr().err.strip()
    if ok:  # 98 steps: 14 of 7 h
        assert code == 0, err
        return
    assert code == 2 and len(err.splitlines()) == 1
    assert ("[fmu.m] step_multiple: ProbeFixedStep.fmu cannot take a variable communication step "
            "(canHandleVariableCommunicationStepSize false), but its steps would be 0.07 s and a last one "
            "of 0.02 s") in err


def test_the_last_step_of_an_inexact_grid_is_not_a_variable_step(tmp_path, probe_variants):
    s, header, data = run(tmp_path, one_probe(3, 1e-4), probe_variants["fixedstep"])
    assert s["status"] == "ok" and data[-1, 1] == 3.0


def test_a_second_instance_of_a_once_per_process_fmu_is_refused(tmp_path, probe_variants, capsys):
    text = one_probe(1, 0.25).replace("[output]", "[fmu.m2]\nsource = {probe}\n[output]")
    path = write_scenario(tmp_path, text, probe=probe_variants["once"])
    assert main([str(path), "-o", str(tmp_path / "out"), "--quiet"]) == 2
    err = capsys.readouterr().err.strip()
    assert err.endswith("[fmu.m2] source: ProbeOnce.fmu can be instantiated only once per process "
                        "(canBeInstantiatedOnlyOncePerProcess), and [fmu.m] is an instance already")
    s, header, data = run(tmp_path / "one", one_probe(1, 0.25), probe_variants["once"])
    assert s["status"] == "ok"


# --- events at the stop time ------------------------------------------------------------------


@pytest.mark.parametrize("interval", ["", "interval = 0.5"])
def test_an_event_at_the_stop_time_is_applied_before_the_last_row(tmp_path, probe, interval):
    text = one_probe(1, 0.25, extra=interval).replace('["m.x", "m.n"]', '["m.y", "m.x"]').replace("[output]", """
[[event]]
time = 1
set = { "m.u" = 5.0, "m.c" = 0.5 }
[output]""")
    s, header, data = run(tmp_path, text, probe)
    assert s["status"] == "ok"
    assert list(data[:, 1]) == [0.0] * (len(data) - 1) + [5.5]  # y = k u + c, the direct feedthrough
    assert data[-1, 0] == 1.0 and data[-1, 2] == 1.0 and len(data) == (5 if not interval else 3)


# --- --list ----------------------------------------------------------------------------------


def list_lines(capsys, *argv):
    assert main([*map(str, argv), "--list"]) == 0
    out = capsys.readouterr().out.splitlines()
    return out[0].split(), {ln.split()[0]: ln for ln in out[1:]}


def test_list_shows_variability_bounds_literal_starts_and_flags(tmp_path, probe_variants, capsys):
    text = one_probe(1, 0.25, "strict = false, k = 1.001").replace("[output]", '[output]\n').replace(
        "parameters = {", 'start = { s_in = "a, \\"b\\"" }\nparameters = {')
    path = write_scenario(tmp_path, text, probe=probe_variants["once"])
    head, lines = list_lines(capsys, path)
    assert head == ["name", "causality", "variability", "type", "unit", "start", "min", "max", "description"]
    assert lines["m.strict"].split()[1:6] == ["parameter", "fixed", "Boolean", "false", "(scenario;"]
    assert "false (scenario; FMU: true)" in lines["m.strict"]
    assert "1.001 (scenario; FMU: 1)" in lines["m.k"] and lines["m.k"].split()[2] == "tunable"
    assert '"a, \\"b\\"" (scenario; FMU: -)' in lines["m.s_in"]
    assert "canBeInstantiatedOnlyOncePerProcess=true" in lines["capabilities"]
    assert "needsExecutionTool=false" in lines["capabilities"]


def test_list_a_system_lists_each_component(tmp_path, probe, capsys):
    from cosim.ssp import export_ssp

    text = two_probes('loops = "delay"', out_a="x", out_b="x")
    ssp = export_ssp(write_scenario(tmp_path, text, probe=probe), tmp_path / "sys.ssp")
    head, lines = list_lines(capsys, ssp)
    assert lines["a.k"].split()[1:6] == ["parameter", "tunable", "Real", "0.5", "(scenario;"]
    assert "b.s_out" in lines and lines["capabilities"].startswith("capabilities of b (Probe.fmu)")
    import zipfile

    with zipfile.ZipFile(ssp) as z:
        z.extractall(tmp_path / "sys")
    head, lines = list_lines(capsys, tmp_path / "sys" / "SystemStructure.ssd")
    assert "a.x" in lines and "b.y" in lines


# --- String variables -------------------------------------------------------------------------

STRING_TEXT = """
[experiment]
stop_time = 1
step_size = 0.25
[fmu.a]
source = {probe}
start = { s_in = "hello, \\"world\\"\\nsecond line" }
[fmu.b]
source = {probe}
[[connection]]
from = "a.s_out"
to = "b.s_in"
[[connection]]
from = "a.b_out"
to = "b.b_in"
[[event]]
time = 0.5
set = { "a.s_in" = "é, changed" }
[output]
variables = ["a.s_out", "b.s_out", "b.x"]
plot = true
"""


def test_strings_start_values_events_connections_and_csv(tmp_path, probe):
    path = write_scenario(tmp_path, STRING_TEXT, probe=probe)
    s = run_file(path, output=tmp_path / "out")
    assert s["status"] == "ok", s["error"]
    with open(tmp_path / "out" / "results.csv", newline="", encoding="utf-8") as fh:
        rows = list(csv.reader(fh))
    assert rows[0] == ["time", "a.s_out", "b.s_out", "b.x"]
    first, second = 'hello, "world"\nsecond line', "é, changed"
    # the event applies before the step from 0.5: a's output and b's input follow at 0.75
    assert [r[1] for r in rows[1:]] == [first, first, first, second, second]
    assert [r[2] for r in rows[1:]] == [r[1] for r in rows[1:]]  # b.s_out = b.s_in, connected from a.s_out
    assert [float(r[3]) for r in rows[1:]] == [0.0, 0.25, 0.5, 0.75, 1.0]
    assert s["metrics"]["b.s_out"] == {"final": second}


def test_the_csv_header_quotes_names_as_csv_does(tmp_path):
    from cosim.master import Result
    from cosim.output import write_csv

    res = Result(time=np.array([0.0]), names=['a.x,y', 'b."q"'], values=np.array([[1.0, np.nan]]),
                 types=["Real", "String"], units=[None, None], status="ok", error=None, steps=0, order=[],
                 text={'b."q"': ["a\r\nb"]})
    write_csv(tmp_path / "r.csv", res)
    with open(tmp_path / "r.csv", newline="", encoding="utf-8") as fh:
        assert list(csv.reader(fh)) == [["time", "a.x,y", 'b."q"'], ["0", "1", "a\r\nb"]]


@pytest.mark.parametrize("change,message", [
    (('from = "a.s_out"\nto = "b.s_in"', 'from = "a.s_out"\nto = "b.u"'),
     "[[connection]] #1: type mismatch: a.s_out is String, b.u is Real"),
    (("[output]", '[signal.s]\nkind = "constant"\nvalue = 1.0\nto = ["b.s_in"]\n[output]'),
     '[signal.s] to[0] = \'b.s_in\': type mismatch: b.s_in is String; signals are Real'),
])
def test_string_signals_and_string_to_real_connections_are_refused(tmp_path, probe, capsys, change, message):
    text = STRING_TEXT.replace(*change)
    path = write_scenario(tmp_path, text, probe=probe)
    assert main([str(path), "-o", str(tmp_path / "out"), "--quiet"]) == 2
    err = capsys.readouterr().err.strip()
    assert len(err.splitlines()) == 1 and message in err, err


def test_string_columns_are_thinned_out_with_the_numbers(tmp_path, probe):
    text = STRING_TEXT.replace("plot = true", 'plot = false\ninterval = 0.5\n[[check]]\nkind = "bounds"\n'
                                              'variable = "b.x"\nmax = 10')
    s = run_file(write_scenario(tmp_path, text, probe=probe), output=tmp_path / "out")
    assert s["status"] == "ok"
    with open(tmp_path / "out" / "results.csv", newline="", encoding="utf-8") as fh:
        rows = list(csv.reader(fh))
    assert [r[0] for r in rows[1:]] == ["0", "0.5", "1"] and rows[-1][1] == "é, changed"


@pytest.mark.parametrize("interval", ["", "interval = 0.5"])
def test_an_event_at_the_stop_time_replaces_the_last_row_strings_too(tmp_path, probe, interval):
    """The event at the stop time re-records the last row: its strings with its numbers,
    the earlier rows' strings unchanged (the recorded blocks hold both)."""
    text = STRING_TEXT.replace("plot = true", f"plot = false\n{interval}").replace("[output]", """
[[event]]
time = 1
set = { "a.s_in" = "at the stop" }
[output]""")
    s = run_file(write_scenario(tmp_path, text, probe=probe), output=tmp_path / "out")
    assert s["status"] == "ok", s["error"]
    with open(tmp_path / "out" / "results.csv", newline="", encoding="utf-8") as fh:
        rows = list(csv.reader(fh))[1:]
    first, second = 'hello, "world"\nsecond line', "é, changed"
    expected = [first, first, first, second, "at the stop"]
    times = ["0", "0.25", "0.5", "0.75", "1"]
    if interval:
        expected, times = expected[::2], times[::2]
    assert [r[0] for r in rows] == times
    assert [r[1] for r in rows] == expected  # a.s_out = a.s_in (direct feedthrough, got again at the stop)
    assert [float(r[3]) for r in rows] == [float(t) for t in times]


# --- OSP system structures ----------------------------------------------------------------------

OSP = """<?xml version="1.0" encoding="UTF-8"?>
<OspSystemStructure xmlns="http://opensimulationplatform.com/MSMI/OSPSystemStructure" version="0.1">
  <StartTime>0.5</StartTime>
  <EndTime>2.0</EndTime>
  <BaseStepSize>0.25</BaseStepSize>{algorithm}
  <Simulators>
    <Simulator name="a" source="{fmu}"/>
    <Simulator name="b" source="{fmu}"/>
  </Simulators>
  <Connections>
    <VariableConnection><Variable simulator="b" name="u"/><Variable simulator="a" name="x"/></VariableConnection>{more}
  </Connections>
</OspSystemStructure>
"""


@pytest.mark.parametrize("algorithm,more,message", [
    ("", "", None),
    ("\n  <Algorithm>ecco</Algorithm>", "", "<Algorithm>ecco</Algorithm> is not supported"),
    ("", '\n    <SignalConnection><Signal function="f" name="in"/><Variable simulator="a" name="x"/>'
         "</SignalConnection>", "SignalConnection to function 'f': no such function in <Functions>"),
    ('\n  <Functions><Sum name="total" inputCount="2"/></Functions>', "",
     "function 'total' (Sum) not supported (the master feeds each input from one output"),
])
def test_osp_times_algorithm_and_connections_read_whole_or_refused(tmp_path, probe, capsys, algorithm, more, message):
    xml = tmp_path / "OspSystemStructure.xml"
    xml.write_text(OSP.format(algorithm=algorithm, more=more, fmu=probe.as_posix()))
    code = main([str(xml), "-o", str(tmp_path / "out"), "--quiet"])
    err = capsys.readouterr().err.strip()
    if message is None:
        assert code == 0, err
        s = json.loads((tmp_path / "out" / "summary.json").read_text())
        assert (s["experiment"]["start_time"], s["experiment"]["stop_time"]) == (0.5, 2.0)
        return
    assert code == 2 and len(err.splitlines()) == 1 and message in err, err


FMI1 = """<?xml version="1.0" encoding="UTF-8"?>
<fmiModelDescription fmiVersion="1.0" modelName="Old" modelIdentifier="Old"
  guid="{8c4e810f-3df3-4a00-8276-176fa3c9f000}" numberOfContinuousStates="0" numberOfEventIndicators="0">
  <ModelVariables><ScalarVariable name="y" valueReference="0" causality="output"><Real/></ScalarVariable>
  </ModelVariables>
  <Implementation><CoSimulation_StandAlone><Capabilities/></CoSimulation_StandAlone></Implementation>
</fmiModelDescription>
"""


def test_an_fmi_1_fmu_is_refused_saying_so(tmp_path, capsys):
    import zipfile

    with zipfile.ZipFile(tmp_path / "Old.fmu", "w") as z:
        z.writestr("modelDescription.xml", FMI1)
    path = write_scenario(tmp_path, "[experiment]\nstop_time = 1\nstep_size = 0.5\n[fmu.old]\nsource = {old}\n",
                          old=tmp_path / "Old.fmu")
    assert main([str(path), "-o", str(tmp_path / "out"), "--quiet"]) == 2
    assert capsys.readouterr().err.strip().endswith(
        "[fmu.old] source: Old.fmu is an FMI 1.0 co-simulation FMU; this master runs FMI 2.0 and 3.0 FMUs")


def test_component_names_with_spaces_and_dots_map_to_fmu_names(tmp_path, probe, capsys):
    from cosim.systems import identifier

    assert identifier("DP Controller", []) == "DP_Controller" and identifier("a.b", ["a_b"]) == "a_b_2"
    assert identifier("1st", []) == "_1st" and identifier("plant", []) == "plant"
    xml = tmp_path / "OspSystemStructure.xml"
    text = OSP.format(algorithm="", more="", fmu=probe.as_posix())
    xml.write_text(text.replace('"a"', '"DP Controller"').replace('"b"', '"ship.hull"'))
    (tmp_path / "OspSystemStructure.toml").write_text('[output]\nplot = false\nvariables = ["ship_hull.y"]\n')
    assert main([str(xml), "-o", str(tmp_path / "out"), "--quiet"]) == 0, capsys.readouterr().err
    header, data = read_csv(tmp_path / "out" / "results.csv")
    assert header == ["time", "ship_hull.y"] and data[-1, 1] == 2.0  # u = x of DP Controller, stepped first
    assert main([str(xml), "--list"]) == 0
    out = capsys.readouterr().out
    assert "\nDP_Controller.x " in out and "\nship_hull.u " in out
    assert "component 'DP Controller' is [fmu.DP_Controller] in scenarios" in out
    assert "component 'ship.hull' is [fmu.ship_hull] in scenarios" in out


# --- SSP export -------------------------------------------------------------------------------

SSP_NS = {"ssd": "http://ssp-standard.org/SSP1/SystemStructureDescription",
          "ssc": "http://ssp-standard.org/SSP1/SystemStructureCommon"}

TYPED = """
[experiment]
stop_time = 1
step_size = 0.25
algorithm = "jacobi"
[fmu.a]
source = {probe}
parameters = { k = 2.0, c = 1.0 }
start = { e_in = 3, s_in = "text" }
[fmu.b]
source = {probe}
[[connection]]
from = "a.y"
to = "b.u"
[[connection]]
from = "a.e_out"
to = "b.e_in"
[[connection]]
from = "a.s_out"
to = "b.s_in"
[output]
variables = ["b.y", "b.e_out", "b.s_out"]
plot = false
"""


def _ssd(ssp):
    import zipfile

    from fmpy.ssp.ssd import validate_tree
    from lxml import etree

    with zipfile.ZipFile(ssp) as z:
        tree = etree.fromstring(z.read("SystemStructure.ssd"))
    validate_tree(tree, "SystemStructureDescription.xsd")  # raises with the schema's log
    return tree


def _connectors(tree) -> dict:
    out = {}
    for comp in tree.findall("ssd:System/ssd:Elements/ssd:Component", SSP_NS):
        for c in comp.findall("ssd:Connectors/ssd:Connector", SSP_NS):
            (typ,) = list(c)
            out[f"{comp.get('name')}.{c.get('name')}"] = (c.get("kind"), typ.tag.rpartition("}")[2], typ.get("name"))
    return out


def test_ssp_connectors_are_what_the_system_uses_with_their_own_types(tmp_path, probe, capsys):
    """Connectors only for connected, recorded and set variables, Enumeration and String
    as themselves; the archive validates, runs again in the master to the same rows and
    its Jacobi run needs no warning."""
    from cosim.ssp import main as ssp_main

    path = write_scenario(tmp_path, TYPED, probe=probe)
    assert ssp_main(["export", str(path), str(tmp_path / "typed.ssp"), "--strict"]) == 0
    assert capsys.readouterr().err == ""
    tree = _ssd(tmp_path / "typed.ssp")
    assert _connectors(tree) == {
        "a.y": ("output", "Real", None), "a.k": ("parameter", "Real", None), "a.c": ("parameter", "Real", None),
        "a.e_out": ("output", "Enumeration", "Mode"), "a.s_out": ("output", "String", None),
        "b.u": ("input", "Real", None), "b.y": ("output", "Real", None),
        "b.e_in": ("input", "Enumeration", "Mode"), "b.e_out": ("output", "Enumeration", "Mode"),
        "b.s_in": ("input", "String", None), "b.s_out": ("output", "String", None)}
    (mode,) = tree.findall("ssd:Enumerations/ssc:Enumeration", SSP_NS)
    assert mode.get("name") == "Mode" and [(i.get("name"), i.get("value")) for i in mode] == [
        ("off", "1"), ("hold", "2"), ("track", "3")]
    s = run_file(path, output=tmp_path / "out")
    ov = {"output.variables": ["b.y", "b.e_out", "b.s_out"], "output.plot": False}
    again = run_file(tmp_path / "typed.ssp", output=tmp_path / "ssp_out", overrides=ov)  # the SSD alone
    assert s["status"] == again["status"] == "ok", (s["error"], again["error"])
    text = (tmp_path / "out" / "results.csv").read_text()
    assert text == (tmp_path / "ssp_out" / "results.csv").read_text()
    assert text.splitlines()[-1] == '1,1,3,"text"'  # b.y = a.y = k 0 + c, the enumeration and the string passed


ALONE = """
[experiment]
stop_time = 1
step_size = 0.25
[fmu.m]
source = {probe}
[[event]]
time = 0.5
set = { "m.c" = 2.0 }
[[check]]
kind = "bounds"
variable = "m.y"
max = 10
[signal.w]
kind = "square"
amplitude = 1.0
period = 0.5
to = ["m.u"]
[output]
variables = ["m.x", "m.e_out"]
plot = false
"""


def test_ssp_export_names_each_part_it_cannot_hold_or_refuses_under_strict(tmp_path, probe, capsys):
    """A scenario without connections: no empty Connections, a warning line each for
    the events, the checks and the signal held as samples; --strict refuses it in one
    line (exit 2) and writes nothing, through python -m cosim.ssp and eha-run."""
    from cosim.ssp import main as ssp_main

    path = write_scenario(tmp_path, ALONE.replace("[signal.w]", "[unused]").replace(
        'kind = "square"\namplitude = 1.0\nperiod = 0.5\nto = ["m.u"]\n', ""), probe=probe)
    path.write_text(path.read_text().replace("[unused]\n", ""))
    out = tmp_path / "alone.ssp"
    assert ssp_main(["export", str(path), str(out), "--backend", "native"]) == 0
    err = capsys.readouterr().err.splitlines()
    assert err == ["warning: alone.ssp: [[event]]: 1 event(s) at t = 0.5 s not exported (an SSP has no events)",
                   "warning: alone.ssp: [[check]]: 1 check(s) (bounds:m.y) not exported (an SSP has no checks)"]
    tree = _ssd(out)
    assert tree.find("ssd:System/ssd:Connections", SSP_NS) is None
    assert set(_connectors(tree)) == {"m.x", "m.e_out", "m.y"}  # recorded (m.y for its check)
    path = write_scenario(tmp_path, ALONE, probe=probe)
    strict = tmp_path / "strict.ssp"
    for argv in (["export", str(path), str(strict), "--strict"], None):
        code = ssp_main(argv) if argv else main([str(path), "--export-ssp", str(strict), "--strict"])
        err = capsys.readouterr().err.strip()
        assert code == 2 and len(err.splitlines()) == 1 and not strict.exists(), err
        assert err.startswith("error: strict.ssp: --strict: the SSP cannot hold 3 part(s) of the scenario: ")
        assert "[signal.w]: exported as samples at the communication points" in err


#: libcosim in a process of its own: the named Real variables at every point they were observed.
LIBCOSIM_SERIES = r'''
import json, sys
from libcosimpy.CosimLogging import CosimLogLevel, log_output_level
from libcosimpy.CosimExecution import CosimExecution
from libcosimpy.CosimObserver import CosimObserver
from libcosimpy.CosimEnums import CosimVariableType
log_output_level(CosimLogLevel.ERROR)
ex = CosimExecution.from_ssp_file(sys.argv[1])
n, stop = int(sys.argv[2]), float(sys.argv[3])
obs = CosimObserver.create_time_series(buffer_size=n + 1)
ex.add_observer(obs)
refs = []
for key in sys.argv[4:]:
    fmu, var = key.split(".")
    i = ex.slave_index_from_instance_name(fmu)
    refs.append((key, i, {v.name.decode(): v.reference for v in ex.slave_variables(i)}[var]))
    obs.start_time_series(i, refs[-1][2], CosimVariableType.REAL)
ok = ex.simulate_until(int(round(stop * 1e9)))
out = {}
for key, i, vr in refs:
    t, steps, x = obs.time_series_real_samples(i, vr, 0, n + 1)
    out[key] = [[v * 1e-9 for v in t], list(x)]
print(json.dumps({"ok": bool(ok), **out}))
'''

MULTI_RATE = """
[experiment]
stop_time = 3
step_size = 0.25
algorithm = "jacobi"
[fmu.a]
source = {probe}
step_multiple = 4
[fmu.b]
source = {probe}
[[connection]]
from = "a.x"
to = "b.u"
[[connection]]
from = "b.x"
to = "a.u"
[output]
variables = ["a.x", "a.y", "b.y"]
plot = false
"""


def test_multi_rate_holds_agree_point_by_point_with_libcosim(tmp_path, probe):
    """The exported multi-rate system (a steps every 4 points, StepSizeHint) in libcosim
    and in the master (Jacobi, as libcosim steps): every value libcosim observed, at
    every point it observed it, equals the master's row at that time. b reads a's x
    of a's last point at or before t; a reads b's x at its own points only."""
    import subprocess
    import sys

    from cosim.ssp import export_ssp

    path = write_scenario(tmp_path, MULTI_RATE, probe=probe)
    s, header, data = run(tmp_path, MULTI_RATE, probe)
    assert s["status"] == "ok", s["error"]
    ssp = export_ssp(path, tmp_path / "multi.ssp")
    proc = subprocess.run([sys.executable, "-c", LIBCOSIM_SERIES, str(ssp), "12", "3", "a.x", "a.y", "b.y"],
                          capture_output=True, text=True, timeout=120)
    lines = [ln for ln in proc.stdout.splitlines() if ln.startswith("{")]
    assert proc.returncode == 0 and lines, proc.stderr[-2000:]
    out = json.loads(lines[-1])
    assert out["ok"]
    rows = {t: row for t, row in zip(data[:, 0], data)}
    compared = 0
    for j, key in enumerate(("a.x", "a.y", "b.y"), 1):
        t, x = out[key]
        assert len(t) >= (3 if key.startswith("a.") else 12), (key, t)
        for ti, xi in zip(t, x):
            assert rows[round(ti, 12)][j] == xi, (key, ti, xi, rows[round(ti, 12)])
            compared += 1
    assert compared >= 18
    assert list(data[:, 3]) == [0, 0, 0, 0, 0, 1, 1, 1, 1, 2, 2, 2, 2]  # b.y: a.x of 1 s from 1.25 s on
    assert list(data[:, 2]) == [0] * 8 + [1] * 4 + [2]  # a.y at 2 s: u = b.x(1 s), read at a's point 1 s


OSP_GROUPS = """<?xml version="1.0" encoding="UTF-8"?>
<OspSystemStructure xmlns="http://opensimulationplatform.com/MSMI/OSPSystemStructure" version="0.1">
  <StartTime>0.0</StartTime>
  <BaseStepSize>0.25</BaseStepSize>
  <Algorithm>fixedStep</Algorithm>
  <Simulators>
    <Simulator name="a" source="Probe.fmu"/>
    <Simulator name="b" source="Probe.fmu"/>
  </Simulators>
  <Functions>
    <LinearTransformation name="scale" factor="2.0" offset="1.0"/>
  </Functions>
  <Connections>
    <VariableGroupConnection>
      <VariableGroup simulator="b" name="sense"/><VariableGroup simulator="a" name="drive"/>
    </VariableGroupConnection>
    <SignalConnection><Variable simulator="b" name="x"/><Signal function="scale" name="in"/></SignalConnection>
    <SignalConnection><Signal function="scale" name="out"/><Variable simulator="a" name="u"/></SignalConnection>
  </Connections>
</OspSystemStructure>
"""

#: The probe's variable groups: a nested Generic group, the Integer step count with the time reached.
OSP_MODEL = """<?xml version="1.0" encoding="utf-8" ?>
<OspModelDescription xmlns="http://opensimulationplatform.com/MSMI/OSPModelDescription">
  <VariableGroups>
    <Generic name="drive"><Generic name="drive_time"><Variable ref="x"/></Generic><Variable ref="n"/></Generic>
    <Generic name="sense"><Generic name="sense_time"><Variable ref="u"/></Generic><Variable ref="i_in"/></Generic>
    <Generic name="short"><Variable ref="u"/></Generic>
  </VariableGroups>
</OspModelDescription>
"""


def _osp_system(tmp_path, probe, text=OSP_GROUPS, model=OSP_MODEL):
    import shutil

    shutil.copy(probe, tmp_path / "Probe.fmu")
    (tmp_path / "OspSystemStructure.xml").write_text(text)
    if model is not None:
        (tmp_path / "Probe_OspModelDescription.xml").write_text(model)
    return tmp_path / "OspSystemStructure.xml"


def test_osp_variable_groups_and_linear_transformations_agree_with_libcosim(tmp_path, probe):
    """A VariableGroupConnection (nested groups, resolved through the probe's
    OspModelDescription, the ends in either order) and a SignalConnection through a
    LinearTransformation: the connections the master builds, and every value libcosim
    observes on the same structure equal to the master's row (Jacobi, as libcosim)."""
    import subprocess
    import sys

    from cosim.scenario import load

    xml = _osp_system(tmp_path, probe)
    (tmp_path / "OspSystemStructure.toml").write_text(
        '[experiment]\nstop_time = 2.0\nalgorithm = "jacobi"\n[output]\nvariables = ["a.u", "a.y", "b.u", "b.n"]\n'
        'plot = false\ndirectory = "out"\n')
    sc = load(xml)
    assert [(c.src.key, c.dst.key, c.factor, c.offset) for c in sc.connections] == [
        ("a.x", "b.u", 1.0, 0.0), ("a.n", "b.i_in", 1.0, 0.0), ("b.x", "a.u", 2.0, 1.0)]
    assert main([str(xml), "--quiet"]) == 0
    header, data = read_csv(tmp_path / "out" / "results.csv")
    # a.u = 2 b.x + 1, b.x = t of the previous point (Jacobi)
    assert list(data[:, 1]) == [1.0 + 2.0 * 0.25 * max(n - 1, 0) for n in range(9)]
    code = LIBCOSIM_SERIES.replace("from_ssp_file(sys.argv[1])", "from_osp_config_file(sys.argv[1])")
    proc = subprocess.run([sys.executable, "-c", code, str(xml), "8", "2", "a.u", "a.y", "b.u"],
                          capture_output=True, text=True, timeout=120)
    lines = [ln for ln in proc.stdout.splitlines() if ln.startswith("{")]
    assert proc.returncode == 0 and lines, proc.stderr[-2000:]
    out = json.loads(lines[-1])
    rows = {t: row for t, row in zip(data[:, 0], data)}
    for j, key in enumerate(("a.u", "a.y", "b.u"), 1):
        t, x = out[key]
        assert len(t) >= 8, (key, t)
        for ti, xi in zip(t, x):
            assert rows[round(ti, 12)][j] == xi, (key, ti, xi, rows[round(ti, 12)])


@pytest.mark.parametrize("change,model,message", [
    (("drive", "nosuch"), OSP_MODEL, "simulator a: no variable group 'nosuch' in its OspModelDescription"),
    (("", ""), None, "simulator b: a VariableGroupConnection needs its Probe_OspModelDescription.xml"),
    (('name="drive"', 'name="short"'), OSP_MODEL,
     "VariableGroupConnection b.sense - a.short: groups of different kinds (Generic of 2 variables, Generic of 1)"),
    (('<Signal function="scale" name="in"/>', '<Signal function="scale" name="other"/>'), OSP_MODEL,
     "function 'scale': its output is connected, its input 'in' not"),
])
def test_osp_groups_and_functions_that_do_not_resolve_are_refused_in_one_line(tmp_path, probe, capsys, change,
                                                                              model, message):
    xml = _osp_system(tmp_path, probe, OSP_GROUPS.replace(*change), model)
    assert main([str(xml), "-o", str(tmp_path / "out"), "--quiet"]) == 2
    err = capsys.readouterr().err.strip()
    assert len(err.splitlines()) == 1 and message in err, err


# --- input derivatives (canInterpolateInputs) ----------------------------------------------------

INTERPOLATED = """
[experiment]
stop_time = 4
step_size = 0.01
algorithm = "{algorithm}"
[fmu.a]
source = {{probe}}
[fmu.b]
source = {{slow}}
step_multiple = {m}
[signal.s]
kind = "sine"
amplitude = 1.0
frequency = 0.5
phase = 1.5707963267948966
to = ["a.u"]
[[connection]]
from = "a.y"
to = "b.u"
[output]
variables = ["b.z", "b.x"]
plot = false
"""


@pytest.fixture(scope="module")
def probe_interp(tmp_path_factory):
    return build_probe(tmp_path_factory.mktemp("probe_interp"), "ProbeInterp", canInterpolateInputs=True)


def _integral_error(tmp_path, probe, slow, algorithm, m) -> float:
    """Largest |b.z - sin(w t) / w| at b's points: b integrates a.y = cos(w t) (w = pi)."""
    from cosim.master import simulate
    from cosim.scenario import load

    path = write_scenario(tmp_path, INTERPOLATED.format(algorithm=algorithm, m=m), probe=probe, slow=slow)
    r = simulate(load(path))
    assert r.status == "ok", r.error
    points = np.arange(len(r.time)) % m == 0
    return float(np.max(np.abs(r["b.z"] - np.sin(math.pi * r.time) / math.pi)[points]))


@pytest.mark.parametrize("algorithm,m,gain", [("gauss-seidel", 1, 20), ("gauss-seidel", 10, 10),
                                              ("jacobi", 10, 4)])
def test_input_derivatives_make_a_slow_fmu_integrate_its_input_more_accurately(tmp_path, probe, probe_interp,
                                                                                algorithm, m, gain):
    """b (every m points) integrates a's output cos(pi t): held over b's step the error
    grows with m; with canInterpolateInputs the master passes the slope of a.y over the
    last point (fmi2SetRealInputDerivatives) and b extrapolates it. Measured, stop 4 s,
    h = 0.01 s (hold / derivatives): Gauss-Seidel m = 1 1.0e-2 / 2.9e-4, m = 10 1.0e-1 /
    7.7e-3; Jacobi m = 10 1.2e-1 / 2.2e-2 (its extra step of delay stays)."""
    held = _integral_error(tmp_path / "held", probe, probe, algorithm, m)
    interpolated = _integral_error(tmp_path / "interp", probe, probe_interp, algorithm, m)
    print(f"{algorithm} m = {m}: hold {held:.3g}, input derivatives {interpolated:.3g}")
    assert held > gain * interpolated, (held, interpolated)


def test_input_derivatives_go_only_to_fmus_that_declare_them_from_fast_sources(tmp_path, probe, probe_interp):
    """a (interpolating, every 4 points) reads the fast b: derivatives; c
    (interpolating) reads the slow a: none; b (not interpolating): none."""
    from cosim.master import Master
    from cosim.scenario import load

    text = """
[experiment]
stop_time = 1
step_size = 0.25
[fmu.a]
source = {slow}
step_multiple = 4
[fmu.b]
source = {probe}
[fmu.c]
source = {slow}
[[connection]]
from = "b.x"
to = "a.u"
[[connection]]
from = "a.x"
to = "b.u"
[[connection]]
from = "a.x"
to = "c.u"
"""
    assert Master(load(write_scenario(tmp_path, text, probe=probe, slow=probe_interp))).derivatives.names == ["a"]
