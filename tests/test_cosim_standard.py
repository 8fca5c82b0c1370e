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
