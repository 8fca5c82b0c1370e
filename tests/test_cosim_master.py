"""The generic master on small pythonfmu FMUs (a gain and an exact first-order lag):
stepping order, Jacobi, multi-rate, events, instances, failures, outputs."""
import csv
import json
import math

import numpy as np
import pytest

from cosim.run import main, run_file
from tests.cosim_fmus.build import cached, write_scenario

H = 0.01
N = 100


def scenario(lag_first=False, extra="", signal='kind = "ramp"\nt_end = 1.0\nend_value = 1.0', lag_params="T = 0.5"):
    g = """
[fmu.g]
source = {gain}
parameters = { k = 2.0 }
"""
    lag = f"""
[fmu.lag]
source = {{lag}}
parameters = {{ {lag_params} }}
"""
    fmus = lag + g if lag_first else g + lag
    return f"""
[experiment]
stop_time = 1.0
step_size = {H}
{fmus}
[[connection]]
from = "g.y"
to = "lag.u"

[signal.ref]
{signal}
to = ["g.u"]

[output]
plot = false
{extra}"""


@pytest.fixture(scope="module")
def fmus(tmp_path_factory):
    return cached(tmp_path_factory)


def lag_recurrence(u, T, h, y0=0.0):
    """y_{n+1} = a y_n + (1 - a) u_n, the lag FMU's exact step (u held over the step)."""
    a = math.exp(-h / T)
    y = [y0]
    for un in u:
        y.append(a * y[-1] + (1.0 - a) * un)
    return np.array(y)


def read_csv(path):
    with open(path) as fh:
        rows = list(csv.reader(fh))
    return rows[0], np.array(rows[1:], dtype=float)


def run(tmp_path, fmus, text, **kw):
    path = write_scenario(tmp_path, text, **fmus)
    s = run_file(path, output=tmp_path / "out", **kw)
    header, data = read_csv(tmp_path / "out" / "results.csv")
    return s, header, data


@pytest.mark.parametrize("lag_first", [False, True])
def test_gauss_seidel_feeds_the_current_step(tmp_path, fmus, lag_first):
    s, header, data = run(tmp_path, fmus, scenario(lag_first))
    assert s["status"] == "ok"
    assert s["experiment"]["order"] == ["g", "lag"]  # from the graph, not the declaration
    assert sorted(header) == sorted(["time", "g.y", "lag.y", "lag.n_steps", "lag.positive", "signal.ref"])
    data = data[:, [header.index(k) for k in ("time", "g.y", "lag.y", "lag.n_steps", "lag.positive", "signal.ref")]]
    t = data[:, 0]
    assert len(t) == N + 1 and t[-1] == 1.0
    r = np.minimum(t, 1.0)
    assert np.array_equal(data[:, 5], r)
    # lag steps with g's output of the same communication point: u_n = 2 r(t_n)
    want = lag_recurrence(2.0 * r[:-1], 0.5, H)
    assert np.max(np.abs(data[:, 2] - want)) < 1e-14
    assert data[-1, 3] == N and data[0, 4] == 0 and data[-1, 4] == 1


def test_jacobi_uses_the_previous_point(tmp_path, fmus):
    s, _, data = run(tmp_path, fmus, scenario(extra="", signal='kind = "ramp"\nt_end = 1.0\nend_value = 1.0')
                     .replace("step_size = 0.01", 'step_size = 0.01\nalgorithm = "jacobi"'))
    t = data[:, 0]
    r = np.minimum(t, 1.0)
    # u_0 = 2 r(0) from the initialization, then u_n = 2 r(t_{n-1}): one step late
    u = np.concatenate([[0.0], 2.0 * r[:-2]])
    want = lag_recurrence(u, 0.5, H)
    assert np.max(np.abs(data[:, 2] - want)) < 1e-14
    assert s["experiment"]["algorithm"] == "jacobi"


def test_step_multiple_holds_outputs_between_steps(tmp_path, fmus):
    text = scenario(signal='kind = "step"\namplitude = 1.0').replace("parameters = { T = 0.5 }",
                                                                       "parameters = { T = 0.5 }\nstep_multiple = 3")
    _, _, data = run(tmp_path, fmus, text)
    n_steps = data[:, 3]
    assert n_steps[-1] == math.ceil(N / 3)  # 34 steps: 33 of 3 h and a last one of h
    y = data[:, 2]
    want = lag_recurrence([2.0] * 33, 0.5, 3 * H)
    # the lag steps at n = 0, 3, 6, ... over 3 h; rows n..n+2 hold its value at t_n (causal)
    held = np.array([want[i // 3] for i in range(N)])
    assert np.max(np.abs(y[:N] - held)) < 1e-14
    a = math.exp(-H / 0.5)
    assert abs(y[-1] - (a * want[33] + (1 - a) * 2.0)) < 1e-14  # the shorter last step


def test_two_instances_of_one_fmu_and_start_values(tmp_path, fmus):
    text = f"""
[experiment]
stop_time = 1.0
step_size = {H}

[fmu.a]
source = {{lag}}
parameters = {{ T = 0.2, K = 1.0 }}

[fmu.b]
source = {{lag}}
parameters = {{ T = 0.5, K = 3.0, y0 = 0.25, label = "second" }}

[fmu.g]
source = {{gain}}
parameters = {{ k = 1.0 }}
start = {{ offset = 0.5 }}

[[connection]]
from = "a.y"
to = "b.u"

[[connection]]
from = "b.y"
to = "g.u"

[signal.ref]
kind = "constant"
value = 1.0
to = ["a.u"]

[output]
variables = ["a.y", "b.y", "g.y"]
plot = false
"""
    s, header, data = run(tmp_path, fmus, text)
    assert s["experiment"]["order"] == ["a", "b", "g"]
    ya = lag_recurrence([1.0] * N, 0.2, H)
    # Gauss-Seidel: b steps with a's output after a's step, g with b's after b's
    yb = lag_recurrence(3.0 * ya[1:], 0.5, H, y0=0.25)
    assert np.max(np.abs(data[:, 1] - ya)) < 1e-14
    assert np.max(np.abs(data[:, 2] - yb)) < 1e-14
    assert np.max(np.abs(data[1:, 3] - (yb[1:] + 0.5))) < 1e-14
    # at t = 0 g saw b's value in initialization mode, before b applied y0 on exit
    assert data[0, 3] == 0.5


def test_events_set_tunable_parameters_and_inputs(tmp_path, fmus):
    extra = """
[[event]]
time = 0.5
set = { "g.k" = 1.0 }

[[event]]
time = 0.7049
set = { "g.offset" = -1.0 }
"""
    _, _, data = run(tmp_path, fmus, scenario(signal='kind = "step"\namplitude = 1.0', extra=extra))
    t, gy = data[:, 0], data[:, 1]
    assert np.all(gy[t < 0.5 - 1e-9] == 2.0)
    assert np.all(gy[(t > 0.5 + 1e-9) & (t < 0.71 - 1e-9)] == 1.0)  # applied before the step at 0.5
    assert np.all(gy[t > 0.71 + 1e-9] == 0.0)  # at the first point >= 0.7049


@pytest.mark.parametrize("fatal", [False, True])
def test_fmu_failure_keeps_results_and_exits_3(tmp_path, fmus, fatal, capsys):
    lag_params = "T = 0.5, fail_time = 0.5" + (", fail_fatal = true" if fatal else "")
    path = write_scenario(tmp_path, scenario(lag_params=lag_params), **fmus)
    code = main([str(path), "-q", "-o", str(tmp_path / "out")])
    assert code == 3
    err = capsys.readouterr().err.strip().splitlines()  # said even under --quiet
    assert len(err) == 1 and err[0].startswith("FMU error: lag: fmi2DoStep returned")
    summary = json.loads((tmp_path / "out" / "summary.json").read_text())
    assert summary["status"] == "fmu_error"
    status = "Fatal" if fatal else "Discard"
    assert summary["error"].startswith(f"lag: fmi2DoStep returned {status} at t = 0.5 s")
    if fatal:
        assert "RuntimeError('lag failed at t = 0.5')" in summary["error"]
    _, data = read_csv(tmp_path / "out" / "results.csv")
    assert data[-1, 0] == pytest.approx(0.5) and len(data) == 51
    assert summary["experiment"]["steps_done"] == 50


def test_python_error_left_by_an_fmu_ends_the_run_in_one_line(tmp_path, fmus, capsys):
    """A pythonfmu slave returning None from get_real leaves a TypeError set in this
    interpreter; the call that left it ends the run (exit 3, rows kept), not a later line."""
    text = scenario().replace("parameters = { k = 2.0 }", "parameters = { k = 2.0, garbage_time = 0.5 }")
    path = write_scenario(tmp_path, text, **fmus)
    code = main([str(path), "-q", "-o", str(tmp_path / "out")])
    assert code == 3
    err = capsys.readouterr().err.strip().splitlines()
    assert len(err) == 1 and "g: fmi2GetReal left a Python error set at t = 0.49 s: TypeError" in err[0], err
    summary = json.loads((tmp_path / "out" / "summary.json").read_text())
    assert summary["status"] == "fmu_error" and summary["experiment"]["steps_done"] == 49
    _, data = read_csv(tmp_path / "out" / "results.csv")
    assert len(data) == 50 and data[-1, 0] == pytest.approx(0.49)


def test_check_failure_exits_1_and_bounds_metrics(tmp_path, fmus):
    extra = """
[[check]]
kind = "bounds"
variable = "lag.y"
max = 1.0
"""
    path = write_scenario(tmp_path, scenario(signal='kind = "step"\namplitude = 1.0', extra=extra), **fmus)
    assert main([str(path), "-q", "-o", str(tmp_path / "out")]) == 1
    s = json.loads((tmp_path / "out" / "summary.json").read_text())
    want_final = 2.0 * (1.0 - math.exp(-1.0 / 0.5))
    assert s["status"] == "check_failed"
    (chk,) = s["checks"]
    assert not chk["passed"] and chk["max_violation"] == pytest.approx(want_final - 1.0, abs=1e-12)
    assert s["metrics"]["lag.y"]["final"] == pytest.approx(want_final, abs=1e-12)
    assert s["metrics"]["lag.y"]["max_abs"] == pytest.approx(want_final, abs=1e-12)
    assert s["metrics"]["g.y"]["max_abs"] == 2.0
    assert s["metrics"]["wall_time_s"] > 0 and s["metrics"]["real_time_factor"] > 0


def test_results_are_bit_identical_and_plots_written(tmp_path, fmus):
    text = scenario(signal='kind = "sine"\namplitude = 1.0\nfrequency = 2.0').replace("plot = false", "plot = true")
    extra = ('\n[[check]]\nkind = "envelope"\nvariable = "lag.y"\nsignal = "ref"\ntolerance = 10.0\n'
             'preset = "qft_eq25"\n')
    path = write_scenario(tmp_path, text + extra, **fmus)
    s1 = run_file(path, output=tmp_path / "o1")
    s2 = run_file(path, output=tmp_path / "o2")
    assert (tmp_path / "o1" / "results.csv").read_bytes() == (tmp_path / "o2" / "results.csv").read_bytes()
    assert s1["checks"][0]["max_violation"] == s2["checks"][0]["max_violation"]
    assert (tmp_path / "o1" / "signals.png").stat().st_size > 1000
    assert (tmp_path / "o1" / "check_1_envelope.png").stat().st_size > 1000
    assert s1["files"] == ["results.csv", "signals.png", "check_1_envelope.png", "report.html", "summary.json"]


def test_table_signal_relative_to_the_scenario(tmp_path, fmus):
    (tmp_path / "ref.csv").write_text("time,value\n0.0,0.0\n0.5,1.0\n1.0,1.0\n")
    sig = 'kind = "table"\nfile = "ref.csv"\ncolumn = "value"'
    _, _, data = run(tmp_path, fmus, scenario(signal=sig))
    t = data[:, 0]
    assert np.max(np.abs(data[:, 5] - np.interp(t, [0, 0.5, 1.0], [0, 1, 1]))) < 1e-15


# --- the stepping core ------------------------------------------------


def load(tmp_path, fmus, text, overrides=None):
    from cosim.scenario import load as load_scenario

    return load_scenario(write_scenario(tmp_path, text, **fmus), overrides)


def full_and(tmp_path, fmus, text, interval=None, **kw):
    """A plain run of ``text`` (every step recorded) and one with ``[output] interval``
    and ``simulate`` keywords ``kw``."""
    from cosim.master import simulate

    with_interval = text + (f"interval = {interval!r}\n" if interval else "")
    return simulate(load(tmp_path, fmus, text)), simulate(load(tmp_path, fmus, with_interval), **kw)


@pytest.fixture
def one_step_chunks(monkeypatch):
    """Chunks of one step: should_stop and progress are then asked before every step."""
    import cosim.master

    monkeypatch.setattr(cosim.master, "CHUNK_MAX", 1)


@pytest.mark.parametrize("algorithm", ["gauss-seidel", "jacobi"])
def test_should_stop_ends_with_the_rows_up_to_there(tmp_path, fmus, algorithm, one_step_chunks):
    polls = []

    def should_stop():
        polls.append(1)
        return len(polls) > 37  # asked before each step: stop before step 37

    text = scenario().replace("step_size = 0.01", f'step_size = 0.01\nalgorithm = "{algorithm}"')
    full, res = full_and(tmp_path, fmus, text, should_stop=should_stop)
    assert full.status == "ok" and full.steps == N
    assert res.status == "interrupted" and res.error is None and res.steps == 37 and len(polls) == 38
    assert len(res.time) == 38 and res.time[-1] == full.time[37]
    assert np.array_equal(res.values, full.values[:38])


def test_should_stop_is_polled_once_per_chunk(tmp_path, fmus, one_step_chunks):
    from cosim.master import simulate

    polls = []
    res = simulate(load(tmp_path, fmus, scenario()), should_stop=lambda: polls.append(1))
    assert res.status == "ok" and len(polls) == N


def test_chunks_poll_and_report_between_them(tmp_path, fmus, monkeypatch):
    """Chunks of at most 8 steps, cut at the events: should_stop before each, progress
    after each with the steps done; an interrupt keeps the rows up to the point reached."""
    import cosim.master
    from cosim.master import simulate

    monkeypatch.setattr(cosim.master, "CHUNK_MAX", 8)
    text = scenario().replace("[fmu.lag]", '[[event]]\ntime = 0.3\nset = { "g.k" = 1.5 }\n\n[fmu.lag]')
    full = simulate(load(tmp_path, fmus, text))
    done, polls = [], []
    res = simulate(load(tmp_path, fmus, text), progress=lambda n, total: done.append((n, total)),
                   should_stop=lambda: polls.append(1) or len(polls) > 6)
    assert [n for n, _ in done] == [8, 16, 24, 30, 38, 46] and {t for _, t in done} == {N}
    assert res.status == "interrupted" and res.steps == 46 and len(polls) == 7
    assert np.array_equal(res.values, full.values[:47]) and np.array_equal(res.time, full.time[:47])


@pytest.mark.parametrize("every", [1, 5, 7, 100, 250])
def test_output_interval_records_every_kth_point_and_the_last(tmp_path, fmus, every):
    full, res = full_and(tmp_path, fmus, scenario(), interval=every * H)
    assert full.status == res.status == "ok"
    points = sorted(set(range(0, N + 1, every)) | {N})
    assert np.array_equal(res.time, full.time[points]) and res.time[-1] == 1.0
    assert np.array_equal(res.values, full.values[points])


@pytest.mark.parametrize("every", [5, 7])
@pytest.mark.parametrize("failing", ["lag", "g"])
def test_output_interval_keeps_the_last_good_point_on_failure(tmp_path, fmus, every, failing):
    """lag fails stepping from t = 0.5 s: g (first in the order) has already stepped to
    point 51, yet the last row is point 50, the last every FMU reached."""
    text = scenario(lag_params="T = 0.5, fail_time = 0.5", extra=f"interval = {every * H!r}")
    if failing == "g":  # g steps first, so the run stops before anything of point 51 exists
        text = scenario(extra=f"interval = {every * H!r}").replace(
            "[fmu.lag]", '[[event]]\ntime = 0.5\nset = { "g.k" = 1e308 }\n\n[fmu.lag]')
    full = simulate_text(tmp_path, fmus, text.replace(f"interval = {every * H!r}", ""))
    res = simulate_text(tmp_path, fmus, text)
    assert full.status == res.status
    assert res.steps == full.steps
    last = full.steps
    points = sorted(set(range(0, last + 1, every)) | {last})
    assert np.array_equal(res.time, full.time[points])
    assert np.array_equal(res.values, full.values[points])


def simulate_text(tmp_path, fmus, text):
    from cosim.master import simulate

    return simulate(load(tmp_path, fmus, text))


def test_output_interval_with_should_stop(tmp_path, fmus, one_step_chunks):
    polls = []
    full, res = full_and(tmp_path, fmus, scenario(), interval=4 * H,
                         should_stop=lambda: polls.append(1) or len(polls) > 23)
    assert res.status == "interrupted" and res.steps == 23
    points = [0, 4, 8, 12, 16, 20, 23]
    assert np.array_equal(res.time, full.time[points])
    assert np.array_equal(res.values, full.values[points])


def test_connection_factor_and_offset(tmp_path, fmus):
    """value at lag.u = 3 g.y - 0.25, in initialization and every step (the inputs are
    recorded: fmi2GetReal of an input returns what was set)."""
    text = scenario(extra='variables = ["g.y", "lag.u", "lag.y", "signal.ref"]')
    text = text.replace('to = "lag.u"\n', 'to = "lag.u"\nfactor = 3.0\noffset = -0.25\n')
    sc = load(tmp_path, fmus, text)
    assert [(c.factor, c.offset) for c in sc.connections] == [(3.0, -0.25)]
    res = simulate_text(tmp_path, fmus, text)
    assert res.status == "ok"
    gy, lu, ly = res["g.y"], res["lag.u"], res["lag.y"]
    assert np.array_equal(lu[1:], 3.0 * gy[1:] - 0.25)  # the exact arithmetic, per row
    assert np.max(np.abs(ly - lag_recurrence(lu[1:], 0.5, H))) < 1e-14


@pytest.mark.parametrize("tags", [("lpm", "m3s"), ("degC", "K")])
def test_connection_converts_units(tmp_path, fmus, tags):
    """L/min into an m3/s input (a factor), degC into K (an offset): the master applies
    what the scenario composed from the two ends' unit definitions."""
    from tests.test_cosim_scenario import DEGC, KELVIN, LPM, M3S, _with_units

    src, dst = tags
    defs = {"L/min": LPM, "degC": DEGC}
    gain = _with_units(fmus["gain"], tmp_path / f"gain_{src}.fmu", {"y": {"lpm": "L/min", "degC": "degC"}[src]}, defs)
    lag = _with_units(fmus["lag"], tmp_path / f"lag_{dst}.fmu", {"u": {"m3s": "m3/s", "K": "K"}[dst]},
                      {"m3/s": M3S, "K": KELVIN})
    text = scenario(extra='variables = ["g.y", "lag.u"]')
    sc = load(tmp_path, {"gain": gain, "lag": lag}, text)
    ((factor, offset),) = [(c.factor, c.offset) for c in sc.connections]
    assert (factor, offset) == ((1e-3 / 60.0, 0.0) if src == "lpm" else (1.0, 273.15))
    from cosim.master import simulate

    res = simulate(sc)
    assert res.status == "ok"
    assert np.array_equal(res["lag.u"][1:], factor * res["g.y"][1:] + offset)


def test_identity_connection_copies_the_bits(tmp_path, fmus):
    """factor 1 and offset 0 is a copy: -0.0 arrives as -0.0 (1 * x + 0 would give +0.0)."""
    text = scenario(signal='kind = "constant"\nvalue = 0.0', extra='variables = ["g.y", "lag.u"]')
    text = text.replace("parameters = { k = 2.0 }", "parameters = { k = -1.0 }\nstart = { offset = -0.0 }")
    res = simulate_text(tmp_path, fmus, text)
    assert res.status == "ok"
    assert all(math.copysign(1.0, v) == -1.0 for v in res["g.y"])  # -1 * 0.0 + -0.0
    # row 0 holds lag.u from initialization mode, where g.y was still its start value 0.0
    assert all(math.copysign(1.0, v) == -1.0 for v in res["lag.u"][1:])


def test_no_function_of_the_master_over_60_lines():
    import ast
    from pathlib import Path

    import cosim.fmi
    import cosim.master

    for mod in (cosim.master, cosim.fmi):
        tree = ast.parse(Path(mod.__file__).read_text())
        long = [(f.name, f.end_lineno - f.lineno + 1) for f in ast.walk(tree)
                if isinstance(f, (ast.FunctionDef, ast.AsyncFunctionDef)) and f.end_lineno - f.lineno >= 60]
        assert not long, f"{mod.__name__}: {long}"


def test_fmi_adapter_uses_no_private_fmpy_names():
    """The raw functions come from the library handle without argtypes (not fmpy's
    ``_functions``, which fmpy < 0.3.26 lacks, with argtypes set)."""
    from pathlib import Path

    import cosim.fmi
    import cosim.master

    for mod in (cosim.master, cosim.fmi):
        assert "_functions" not in Path(mod.__file__).read_text()
