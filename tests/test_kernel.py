"""The run plan and the stepping kernel: the plan as data (``cosim.plan``, ``--show-plan``),
the plan refused when it does not match the FMUs, factor/offset arithmetic as Python
rounds it, no C compiler, and the master's tests on the AddressSanitizer+UBSan build of
the kernel with zero reports."""
import os
import re
import subprocess
import sys
from pathlib import Path

import numpy as np
import pytest

from cosim.master import Master, simulate
from cosim.plan import Get, Input, PlanError, Set, make_plan
from cosim.run import main
from cosim.scenario import load
from tests.cosim_fmus.build import cached, write_scenario

ROOT = Path(__file__).resolve().parents[1]

CHAIN = """
[experiment]
stop_time = 0.2
step_size = 0.01

[fmu.a]
source = {gain}
parameters = { k = 1.0 }

[fmu.b]
source = {gain}
parameters = { k = 1.0 }

[[connection]]
from = "a.y"
to = "b.u"
factor = 0.7
offset = 0.1

[signal.ref]
kind = "sine"
amplitude = 3.0
frequency = 1.3
to = ["a.u"]

[[event]]
time = 0.1
set = { "a.k" = 2.0 }

[output]
plot = false
variables = ["a.y", "b.y", "signal.ref"]
"""


@pytest.fixture(scope="module")
def fmus(tmp_path_factory):
    return cached(tmp_path_factory)


def chain(tmp_path, fmus, text=CHAIN):
    return load(write_scenario(tmp_path, text, **fmus))


def test_plan_holds_units_calls_sources_recording_and_events(tmp_path, fmus):
    plan = make_plan(chain(tmp_path, fmus))
    assert plan.order == ["a", "b"] and plan.algorithm == "gauss-seidel" and plan.n_steps == 20
    a, b = plan.units
    (sa,), (sb,) = a.sets, b.sets
    assert sa.inputs[0].source == "signal" and sa.inputs[0].index == 0
    (inp,) = sb.inputs
    assert (inp.source, inp.index, inp.factor, inp.offset, inp.plain) == ("slot", 0, 0.7, 0.1, False)
    assert [(g.type, g.first, g.names) for g in a.gets + b.gets] == [("Real", 0, ("a.y",)), ("Real", 1, ("b.y",))]
    assert plan.recorded == {"real": [0, 1], "int": [], "str": []} and plan.every == 1
    assert list(plan.events) == [10]
    text = plan.show()
    assert "b.u (vr" in text and "<- real[0] a.y * 0.7 + 0.1" in text and "event at step 10" in text


def test_show_plan_prints_and_instantiates_nothing(tmp_path, fmus, capsys):
    path = write_scenario(tmp_path, CHAIN, **fmus)
    assert main([str(path), "--show-plan", "--output-interval", "0.05"]) == 0
    out = capsys.readouterr().out
    assert out.startswith("run plan: gauss-seidel, 20 steps") and "recorded every 5 step(s)" in out
    assert main([str(path), "--show-plan", "--set", "experiment.step_size=-1"]) == 2


def test_factor_offset_as_python_rounds_them(tmp_path, fmus):
    """b.y = 1.0 * (0.7 * a.y + 0.1) + 0.0: the kernel's input must be Python's
    0.7 * a.y + 0.1 bit for bit (no fused multiply-add)."""
    res = simulate(chain(tmp_path, fmus))
    assert res.status == "ok"
    ay, by = res["a.y"], res["b.y"]
    assert np.array_equal(by, np.array([0.7 * float(v) + 0.1 for v in ay]))
    ref = res["signal.ref"]  # a.y at point n + 1 is k times ref at point n (u held over the step)
    assert np.array_equal(ay[1:11], ref[:10]) and np.array_equal(ay[11:], 2.0 * ref[10:-1])  # the event at 10


@pytest.mark.parametrize("bad, message", [
    (lambda p: p.units[0].gets.__setitem__(0, Get("Real", (9999,), 0)), "value reference 9999 is not defined"),
    (lambda p: p.units[1].sets.__setitem__(0, Set("Integer", p.units[1].sets[0].inputs)), "not Integer"),
    (lambda p: p.units[1].sets.__setitem__(0, Set("Real", (Input(p.units[1].sets[0].inputs[0].vr, "slot", 7),))),
     "slot 7 of vr"),
    (lambda p: p.units[0].gets.__setitem__(0, Get("Real", p.units[0].gets[0].vrs, 5)), "out of range"),
])
def test_a_plan_that_does_not_match_the_fmus_is_refused_before_any_step(tmp_path, fmus, bad, message):
    m = Master(chain(tmp_path, fmus))
    bad(m.plan)
    try:
        with pytest.raises(PlanError, match=message):
            m.instantiate()
        assert m.kernel is None
    finally:
        m.free()


def test_no_compiler_stops_before_anything_is_instantiated(tmp_path, fmus, monkeypatch, capsys):
    import cosim.kernel
    import cosim.master

    monkeypatch.setenv("CC", "no-such-compiler-here")
    monkeypatch.setenv("PATH", str(tmp_path))  # nor gcc, the sanitized kernel's compiler
    made = []
    monkeypatch.setattr(cosim.master, "Instance", lambda *a, **k: made.append(a))
    path = write_scenario(tmp_path, CHAIN, **fmus)
    assert main([str(path), "-q", "-o", str(tmp_path / "out")]) == 2
    err = capsys.readouterr().err.strip().splitlines()
    assert len(err) == 1 and "needs a C compiler" in err[0] and "install" in err[0], err
    assert not made
    assert cosim.kernel  # the kernel module itself imports without a compiler


@pytest.mark.slow
def test_master_tests_on_the_sanitized_kernel(tmp_path):
    """The master's tests and reference cases (FMI 3.0 and Model Exchange units among
    them) on the ASan+UBSan build of the kernel (gcc), the ASan runtime preloaded: all
    pass, no sanitizer report. libstdc++ is preloaded too: the pythonfmu binaries are
    C++, and ASan's __cxa_throw interceptor needs the real one at start-up."""
    from fmu_build.native import NativeBuildError, sanitizer_runtime

    try:
        libasan = str(sanitizer_runtime())
    except NativeBuildError as exc:
        pytest.fail(str(exc))
    libstdcxx = subprocess.run(["gcc", "-print-file-name=libstdc++.so"], capture_output=True, text=True).stdout.strip()
    env = dict(os.environ, LD_PRELOAD=f"{libasan} {libstdcxx}", EHA_KERNEL_SANITIZE="1",
               ASAN_OPTIONS="halt_on_error=1:exitcode=86:detect_leaks=0",
               UBSAN_OPTIONS="halt_on_error=1:print_stacktrace=1:exitcode=87")
    env.pop("PYTEST_ADDOPTS", None)
    files = ["tests/test_master_reference.py", "tests/test_cosim_master.py", "tests/test_kernel.py",
             "tests/test_cosim_standard.py", "tests/test_fmi3_master.py"]
    cmd = [sys.executable, "-m", "pytest", "-q", "-s", "-p", "no:cacheprovider", "-m", "not slow",
           "--basetemp", str(tmp_path / "inner"), *files]
    proc = subprocess.run(cmd, cwd=ROOT, env=env, capture_output=True, text=True, timeout=1200)
    out = proc.stdout + proc.stderr
    reports = [ln for ln in out.splitlines()
               if re.search(r"ERROR: (AddressSanitizer|LeakSanitizer)|runtime error:|SUMMARY: \w+Sanitizer", ln)]
    assert not reports, out[-4000:]
    assert proc.returncode == 0, out[-4000:]
    assert re.search(r"\d+ passed", out) and not re.search(r"\d+ (failed|error)", out), out[-2000:]


ECHO = """
[experiment]
stop_time = 0.3
step_size = 0.01
{experiment}

[fmu.lag]
source = {lag}
parameters = { T = 0.2 }

[fmu.e]
source = {echo}

[[connection]]
from = "lag.n_steps"
to = "e.n_in"

[[connection]]
from = "lag.positive"
to = "e.flag_in"

[signal.u]
kind = "sine"
amplitude = 1.0
frequency = 4.0
to = ["lag.u"]

[output]
plot = false
variables = ["lag.n_steps", "lag.positive", "e.n_out", "e.flag_out"]
"""


@pytest.mark.parametrize("algorithm", ["gauss-seidel", "jacobi"])
def test_integer_and_boolean_inputs_are_copied(tmp_path, fmus, algorithm):
    """lag's Integer and Boolean outputs reach e's inputs: with Gauss-Seidel (lag first)
    in the same step, with Jacobi one step later."""
    res = simulate(chain(tmp_path, fmus, ECHO.replace("{experiment}", f'algorithm = "{algorithm}"')))
    assert res.status == "ok" and res.order == ["lag", "e"]
    n, flag, n_out, flag_out = (res[k] for k in ("lag.n_steps", "lag.positive", "e.n_out", "e.flag_out"))
    assert set(flag) == {0.0, 1.0} and n[-1] == 30
    if algorithm == "gauss-seidel":
        assert np.array_equal(n_out, n) and np.array_equal(flag_out, flag)
    else:
        assert np.array_equal(n_out[1:], n[:-1]) and np.array_equal(flag_out[1:], flag[:-1])


@pytest.mark.parametrize("thin", [1, 2])
def test_short_chunks_read_shared_signal_buffers_and_row_slabs(tmp_path, fmus, monkeypatch, thin):
    """Chunks of a few steps read their signals from one buffer filled for the chunks
    after them too, and write their rows into slabs shared by several chunks (and
    renewed when full): the rows equal those of the default chunks bit for bit, kept
    until the end (thin 1) and handed over after every chunk (thin 2, live)."""
    from cosim import master
    from cosim.recording import Recording

    sc = chain(tmp_path, fmus)

    def run():
        return simulate(sc, recording=Recording(sc.output.variables, thin=thin))

    default = run()
    monkeypatch.setattr(master, "CHUNK_FIRST", 3)
    monkeypatch.setattr(master, "CHUNK_MAX", 5)
    monkeypatch.setattr(master, "SLAB_BYTES", 48)  # 3 rows: a new slab for every chunk of 5 steps
    short = run()
    assert default.status == short.status == "ok" and len(short.time) == (21 if thin == 1 else 11)
    assert np.array_equal(default.time, short.time) and np.array_equal(default.values, short.values)


def test_chunk_signals_are_those_of_their_points(tmp_path, fmus, monkeypatch):
    """The signals a chunk reads from the reused buffer (at the address of its first
    point) are ``signal_chunk``'s, within the points it holds, past them and for more
    points than it holds."""
    from cosim import master

    monkeypatch.setattr(master, "CHUNK_MAX", 7)
    m = Master(chain(tmp_path, fmus))
    for n0, n1 in [(0, 3), (2, 8), (5, 9), (4, 20), (6, 7)]:
        (address, stride), sig = m._chunk_signals(n0, n1)
        buf = m._signals[0]
        assert address == buf.ctypes.data + 8 * (n0 - m._held[0]) and stride == buf.shape[1]
        assert np.array_equal(sig, m.signal_chunk(n0, n1)) and m._held[0] <= n0 and n1 <= m._held[1]


# --- the kernel's direct path ------------------------------------------------------------

LOOP = """
[experiment]
stop_time = {stop}
step_size = 1e-3
{experiment}

[fmu.ctrl]
source = "QFT_FTC"
parameters = {{ Ts = 1e-3 }}

[fmu.plant]
source = "EHA"
parameters = {{ m_L = 300.0, k = 130e3 }}

[[connection]]
from = "ctrl.u"
to = "plant.u"

[[connection]]
from = "plant.x_p"
to = "ctrl.y"
factor = {factor}
offset = {offset}

[signal.ref]
kind = "square"
amplitude = 0.1
period = 0.2
to = ["ctrl.r"]

[signal.leak]
kind = "ramp"
t_end = 0.3
end_value = {leak}
to = ["plant.K_i"]

[output]
plot = false
variables = ["plant.x_p", "ctrl.u", "ctrl.e", "plant.p_L", "plant.quadrant", "signal.ref"]
"""


def _loop(tmp_path, stop=0.5, factor=1.0, offset=0.0, leak=2.4e-11, experiment=""):
    text = LOOP.format(stop=stop, factor=factor, offset=offset, leak=leak, experiment=experiment)
    return load(write_scenario(tmp_path, text), backend="native")


def _both_paths(sc, monkeypatch):
    """The run of ``sc`` through the kernel's direct path and through its general step:
    (result, error message or None, whether the direct path stepped it) for each."""
    from cosim import kernel
    from cosim.master import FMUError

    out = []
    for direct in (True, False):
        monkeypatch.setattr(kernel.Kernel, "DIRECT", direct)
        m = Master(sc)
        try:
            m.instantiate()
            m.initialize()
            taken = m.kernel.direct
            error = None
            try:
                m.run()
            except FMUError as e:
                error = str(e)
                m.fail(e)
        finally:
            m.free()
        out.append((m.collect(), error, taken))
    return out


@pytest.mark.fmu
@pytest.mark.parametrize("case", ["plain", "factor_offset", "later_start", "set_refused"])
def test_the_direct_path_steps_as_the_general_step_does(tmp_path, monkeypatch, case):
    """Native FMI 2.0 units stepping at every point (Gauss-Seidel): the kernel's direct
    path makes the calls of its general step, to the bit: the recorded rows (the last
    step what is left to the stop time), the time reached, and a refused call (a
    negative leakage coefficient: fmi2SetReal returns Error) named alike."""
    kw = {"plain": {}, "factor_offset": {"factor": 0.7, "offset": 1e-3},
          "later_start": {"stop": 0.8, "experiment": "start_time = 0.3"}, "set_refused": {"leak": -1e-12}}[case]
    (a, err_a, taken_a), (b, err_b, taken_b) = _both_paths(_loop(tmp_path, **kw), monkeypatch)
    assert taken_a and not taken_b
    assert a.status == b.status == ("fmu_error" if case == "set_refused" else "ok")
    assert err_a == err_b and (err_a is None) == (case != "set_refused")
    if case == "set_refused":
        assert "plant: fmi2SetReal returned Error" in err_a, err_a
    assert np.array_equal(a.time, b.time) and np.array_equal(a.values, b.values, equal_nan=True)
    assert len(a.time) > 1


@pytest.mark.fmu
def test_the_direct_path_is_taken_only_where_it_applies(tmp_path, fmus):
    """Jacobi, a slow unit and FMUs that embed Python (pythonfmu) go through the
    general step."""
    def direct(sc):
        m = Master(sc)
        try:
            m.instantiate()
            return m.kernel.direct
        finally:
            m.free()

    assert direct(_loop(tmp_path / "gs"))
    assert not direct(_loop(tmp_path / "jacobi", experiment='algorithm = "jacobi"'))
    slow = load(write_scenario(tmp_path / "slow", LOOP.format(stop=0.5, factor=1.0, offset=0.0, leak=2.4e-11,
                                                                experiment="").replace(
        "parameters = { m_L", "step_multiple = 2\nparameters = { m_L")), backend="native")
    assert not direct(slow)
    assert not direct(chain(tmp_path / "python", fmus))
