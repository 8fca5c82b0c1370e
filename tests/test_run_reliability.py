"""eha-run under concurrency, kills, repeated signals and hostile files: one run per
output folder, a summary that is never stale, signals whatever arrives when, bounded
plant and controller steps, and one-line exit-2 errors for inputs that cannot be run."""
import json
import os
import resource
import signal
import subprocess
import sys
import time
import zipfile
from pathlib import Path

import pytest

from cosim import outdir as D
from cosim import output as O
from cosim import run as R
from cosim.scenario import ScenarioError, load, parse_override

ROOT = Path(__file__).resolve().parents[1]
FIG8 = ROOT / "scenarios" / "fig8_ftc_step.toml"
FIG10 = ROOT / "scenarios" / "fig10_ftc_leak.toml"


def _default_signals():
    """In the child: SIGINT at its default (a suite run as a background job ignores it)."""
    signal.signal(signal.SIGINT, signal.SIG_DFL)


_STARTED = []


def start(*args, preexec_fn=_default_signals, env=None, cwd=ROOT):
    p = subprocess.Popen([sys.executable, "-m", "cosim.run", *map(str, args)], cwd=cwd, text=True,
                         stdout=subprocess.PIPE, stderr=subprocess.PIPE, preexec_fn=preexec_fn,
                         env={**os.environ, **(env or {})})
    _STARTED.append(p)
    return p


@pytest.fixture(autouse=True)
def no_run_left():
    """A test that fails while its run goes on kills the run (one deaf to signals would never end)."""
    yield
    while _STARTED:
        p = _STARTED.pop()
        if p.poll() is None:
            p.kill()
            p.communicate()


def cli(*args, **kw):
    p = start(*args, **kw)
    out, err = p.communicate(timeout=300)
    return p.returncode, out, err


def summary_of(folder):
    return json.loads((Path(folder) / "summary.json").read_text())


def wait_for_status(folder, status, timeout=60.0):
    end = time.monotonic() + timeout
    while time.monotonic() < end:
        try:
            if summary_of(folder).get("status") == status:
                return
        except (OSError, ValueError):
            pass
        time.sleep(0.02)
    raise AssertionError(f"summary.json never said {status!r}")


def dead_pid():
    p = subprocess.Popen([sys.executable, "-c", "pass"])
    p.wait()
    return p.pid


def one_line(err):
    lines = err.strip().splitlines()
    assert len(lines) == 1 and "Traceback" not in err, err
    return lines[0]


@pytest.fixture(scope="module", autouse=True)
def built():
    from fmu_build.builtin import fmu_path

    for name in ("EHA", "QFT_FTC"):
        for backend in ("python", "native"):
            fmu_path(name, backend=backend)


def plant_only(tmp_path, stop, step, name="plant.toml"):
    path = tmp_path / name
    path.write_text(f'[experiment]\nstop_time = {stop!r}\nstep_size = {step!r}\n'
                    '[fmu.plant]\nsource = "EHA"\n[fmu.plant.start]\nu = 1.0\n[output]\nplot = false\n')
    return path


# --- one output folder, one run at a time --------------------------------------------


def test_a_folder_another_run_holds_is_refused_with_exit_4_naming_folder_and_pid(tmp_path):
    out = tmp_path / "out"
    out.mkdir()
    fd = D._lock(out)  # this process holds it, as a running eha-run would
    try:
        rc, _, err = cli(FIG8, "-q", "-o", out, "--stop-time", 0.01)
    finally:
        os.close(fd)
    line = one_line(err)
    assert rc == 4 and str(out) in line and f"pid {os.getpid()}" in line
    assert not (out / "results.csv").exists() and not (out / "summary.json").exists()


def test_two_runs_started_together_never_mix_their_files(tmp_path):
    out = tmp_path / "out"
    a = start(FIG8, "-q", "-o", out, "--stop-time", 2, "--set", "fmu.plant.parameters.m_L=0")
    time.sleep(0.3)
    b = start(FIG8, "-q", "-o", out, "--stop-time", 2, "--set", "fmu.plant.parameters.m_L=300")
    (_, ea), (_, eb) = a.communicate(timeout=300), b.communicate(timeout=300)
    codes = sorted((a.returncode, b.returncode))
    assert codes in ([0, 0], [0, 4]), (ea, eb)
    if codes == [0, 4]:
        assert str(out) in ea + eb and "in use by another run (pid" in ea + eb
    s = summary_of(out)
    assert s["status"] == "ok" and not (out / D.LOCK).exists()
    header = (out / "results.csv").read_text().splitlines()[0].split(",")
    assert header[0] == "time" and s["metrics"].keys() >= set(header[1:])


def test_a_dead_runs_lock_is_taken_over_with_a_warning_and_its_leftovers_removed(tmp_path):
    out = tmp_path / "out"
    out.mkdir()
    pid = dead_pid()
    (out / D.LOCK).write_text(f"{pid}\n")
    (out / "summary.json").write_text(json.dumps({"status": "ok", "files": ["results.csv", "signals_7.png"]}))
    for name in ("results.csv", "signals_7.png", "check_3_envelope.png", f".results.csv.{pid}.0123abcd.tmp"):
        (out / name).write_text("old")
    (out / "notes.txt").write_text("the user's")
    rc, _, err = cli(FIG8, "-q", "-o", out, "--stop-time", 0.05, "--set", "output.plot=false")
    assert rc == 0, err
    assert "warning" in err and f"pid {pid}" in err and str(out) in err
    assert sorted(p.name for p in out.iterdir()) == ["notes.txt", "report.html", "results.csv", "summary.json"]
    assert (out / "results.csv").read_text() != "old"


# --- the summary is never stale ------------------------------------------------------


def test_a_killed_rerun_leaves_a_running_summary_not_the_old_result(tmp_path):
    out = tmp_path / "out"
    rc, _, err = cli(FIG8, "-q", "-o", out, "--stop-time", 0.05)
    assert rc == 0 and summary_of(out)["status"] == "ok", err
    p = start(FIG10, "-q", "-o", out, "--stop-time", 1000, "--real-time", 1)
    wait_for_status(out, "running")
    s = summary_of(out)
    assert s["pid"] == p.pid and s["experiment"]["stop_time"] == 1000
    assert not (out / "results.csv").exists() and not (out / "signals.png").exists()  # the old run's
    p.kill()
    p.communicate()
    assert summary_of(out)["status"] == "running"


def _file_size_limit(limit):
    def preexec():
        _default_signals()
        signal.signal(signal.SIGXFSZ, signal.SIG_IGN)  # a write past the limit fails (EFBIG), as on a full disk
        resource.setrlimit(resource.RLIMIT_FSIZE, (limit, limit))
    return preexec


def test_a_write_that_fails_for_space_is_exit_4_with_a_summary_saying_so(tmp_path):
    out = tmp_path / "out"
    rc, _, err = cli(FIG8, "-q", "-o", out, "--stop-time", 0.05)
    assert rc == 0, err
    rc, _, err = cli(FIG8, "-q", "-o", out, "--stop-time", 20, preexec_fn=_file_size_limit(1 << 20))
    line = one_line(err)
    assert rc == 4 and "results.csv" in line
    s = summary_of(out)
    assert s["status"] == "write_failed" and "results.csv" in s["error"]
    assert s["experiment"]["stop_time"] == 20
    assert sorted(p.name for p in out.iterdir()) == ["summary.json"]  # no old results, no temporaries, no lock


# --- signals, whatever arrives when ----------------------------------------------------


@pytest.fixture
def sigint_raises(monkeypatch):
    """SIGINT as an interactive Python has it (KeyboardInterrupt), restored afterwards."""
    old = signal.signal(signal.SIGINT, signal.default_int_handler)
    yield
    signal.signal(signal.SIGINT, old)


def _with_signal(func, when):
    def wrapped(*a, **kw):
        if when == "before":
            os.kill(os.getpid(), signal.SIGINT)
        out = func(*a, **kw)
        if when == "after":
            os.kill(os.getpid(), signal.SIGINT)
        return out
    return wrapped


def test_signals_during_stepping_and_writing_give_partial_results_and_130(tmp_path, monkeypatch, sigint_raises):
    import cosim.master

    monkeypatch.setattr(cosim.master, "CHUNK_MAX", 1)  # should_stop is then asked before every step
    real = R.simulate

    def simulate(sc, progress=None, should_stop=None, real_time=None, recording=None):
        calls = {"n": 0}

        def stop():
            calls["n"] += 1
            if calls["n"] in (30, 31, 60):
                os.kill(os.getpid(), signal.SIGINT)  # the first, and more while it winds down
            return should_stop()
        return real(sc, progress, should_stop=stop, recording=recording)

    monkeypatch.setattr(R, "simulate", simulate)
    monkeypatch.setattr(O.ResultsStream, "commit", _with_signal(O.ResultsStream.commit, "before"))
    monkeypatch.setattr(O, "write_summary", _with_signal(O.write_summary, "after"))
    s = R.run_file(FIG8, output=tmp_path, overrides={"experiment.stop_time": 1.0})
    assert s["status"] == "interrupted" and R.EXIT[s["status"]] == 130
    assert s["experiment"]["steps_done"] == 29 and "SIGINT" in s["error"]
    assert summary_of(tmp_path)["status"] == "interrupted"
    assert sorted(p.name for p in tmp_path.iterdir()) == ["report.html", "results.csv", "summary.json"]


@pytest.mark.parametrize("phase", ["commit", "plot"])
def test_a_signal_while_writing_or_plotting_is_one_consistent_answer(tmp_path, monkeypatch, sigint_raises, phase):
    owner = O.ResultsStream if phase == "commit" else O  # results.csv is committed, the plots written
    monkeypatch.setattr(owner, phase, _with_signal(getattr(owner, phase), "before"))
    s = R.run_file(FIG8, output=tmp_path, overrides={"experiment.stop_time": 0.5})
    back = summary_of(tmp_path)
    assert s["status"] == back["status"] == "interrupted" and "SIGINT" in back["error"]
    assert back["experiment"]["steps_done"] == back["experiment"]["steps"]
    assert back["checks"][0]["status"] != "incomplete"  # the run was complete and checked
    assert sorted(back["files"]) == sorted(p.name for p in tmp_path.iterdir())
    assert (phase == "plot") == ("signals.png" in back["files"])


def test_a_signal_ends_its_own_run_only(tmp_path, monkeypatch, sigint_raises):
    import threading

    over = {"experiment.stop_time": 0.05, "output.plot": False}
    monkeypatch.setattr(O.ResultsStream, "commit", _with_signal(O.ResultsStream.commit, "before"))
    assert R.run_file(FIG8, output=tmp_path / "a", overrides=over)["status"] == "interrupted"
    monkeypatch.undo()
    got = {}
    worker = threading.Thread(target=lambda: got.update(R.run_file(FIG8, output=tmp_path / "c", overrides=over)))
    worker.start()
    worker.join()
    assert got["status"] == "ok"  # off the main thread: no signal reaches it
    assert R.run_file(FIG8, output=tmp_path / "b", overrides=over)["status"] == "ok"
    assert signal.getsignal(signal.SIGINT) is signal.default_int_handler  # restored


@pytest.mark.parametrize("sig", [signal.SIGINT, signal.SIGTERM])
def test_a_signal_while_the_command_starts_is_130_and_one_line(tmp_path, sig):
    p = start(FIG8, "-q", "-o", tmp_path / "out")
    time.sleep(0.25)  # importing numpy, pydantic, fmpy
    p.send_signal(sig)
    _, err = p.communicate(timeout=60)
    assert p.returncode == 130 and signal.Signals(sig).name in one_line(err)


@pytest.mark.slow
@pytest.mark.parametrize("second", [signal.SIGTERM, signal.SIGINT])
def test_a_second_signal_soon_after_the_first_loses_nothing(tmp_path, second):
    out = tmp_path / "out"
    p = start(FIG10, "-q", "-o", out, "--stop-time", 1000, "--real-time", 1)
    wait_for_status(out, "running")
    time.sleep(3.0)  # stepping (the FMUs are instantiated within about a second)
    p.send_signal(signal.SIGTERM)
    for _ in range(5):
        time.sleep(0.03)
        p.send_signal(second)
    _, err = p.communicate(timeout=60)
    # signals pending together are handled in signal-number order: SIGINT may come first
    assert p.returncode == 130 and "interrupted by SIG" in one_line(err)
    s = summary_of(out)
    assert s["status"] == "interrupted" and 0 < s["experiment"]["steps_done"]
    assert (out / "results.csv").exists()


# --- bounded steps in the Python plant and controller ----------------------------------


def test_the_python_plant_refuses_a_step_over_the_sub_step_limit_as_the_c_plant_does():
    from model.plant import MAX_SUBSTEPS, SUBSTEP_LIMIT_MESSAGE, EHAPlant, StepRefused

    plant = EHAPlant()
    before = plant.get_state()
    t0 = time.process_time()
    with pytest.raises(StepRefused) as e:
        plant.advance(1e6)
    assert time.process_time() - t0 < 0.1 and plant.get_state() == before
    assert str(e.value) == SUBSTEP_LIMIT_MESSAGE % (1e6, MAX_SUBSTEPS)
    assert str(e.value).startswith("a step of 1e+06 s would take more than 1e+08 RK4 sub-steps;")


def test_the_c_header_takes_the_sub_step_limit_and_message_from_model():
    from fmu_build.native.generate import _plant_constants
    from model.interface import EHA
    from model.plant import MAX_SUBSTEPS, SUBSTEP_LIMIT_MESSAGE

    header = _plant_constants(EHA)
    assert f"#define EHA_MAX_SUBSTEPS {MAX_SUBSTEPS!r}" in header
    assert f"#define EHA_SUBSTEP_LIMIT_MESSAGE {json.dumps(SUBSTEP_LIMIT_MESSAGE)}" in header
    c = (ROOT / "fmu_build" / "native" / "c" / "eha_plant.c").read_text()
    assert "EHA_MAX_SUBSTEPS" in c and "EHA_SUBSTEP_LIMIT_MESSAGE" in c and "1e8" not in c


@pytest.mark.parametrize("backend", ["python", "native"])
def test_both_plants_discard_a_huge_step_with_the_same_message(tmp_path, backend):
    from model.plant import MAX_SUBSTEPS, SUBSTEP_LIMIT_MESSAGE

    rc, _, err = cli(plant_only(tmp_path, 1e6, 1e6), "-q", "-o", tmp_path / "out", "--backend", backend)
    s = summary_of(tmp_path / "out")
    assert rc == 3 and s["status"] == "fmu_error", err
    assert "Discard" in s["error"] and SUBSTEP_LIMIT_MESSAGE % (1e6, MAX_SUBSTEPS) in s["error"]


def test_a_long_python_plant_step_answers_sigterm(tmp_path):
    out = tmp_path / "out"
    p = start(plant_only(tmp_path, 2000.0, 2000.0), "-q", "-o", out)  # 1.7e6 sub-steps: ~8 s of Python
    wait_for_status(out, "running")
    time.sleep(2.0)  # inside the step
    t = time.monotonic()
    p.send_signal(signal.SIGTERM)
    _, err = p.communicate(timeout=60)
    assert time.monotonic() - t < 3.0, "the step ran on"
    assert p.returncode == 130 and "SIGTERM" in one_line(err)
    s = summary_of(out)
    assert s["status"] == "interrupted" and s["experiment"]["steps_done"] == 0
    assert any("SIGTERM" in m and "the state is kept" in m for m in s["fmu_log"])


@pytest.mark.slow
def test_a_huge_step_of_the_python_controller_answers_sigint(tmp_path):
    out = tmp_path / "out"
    p = start(FIG8, "-q", "-o", out, "--stop-time", 1e6, "--step-size", 1e6)  # 1e9 controller samples
    wait_for_status(out, "running")
    time.sleep(2.0)  # inside the step
    t = time.monotonic()
    p.send_signal(signal.SIGINT)
    _, err = p.communicate(timeout=60)
    assert time.monotonic() - t < 3.0 and p.returncode == 130, err
    assert summary_of(out)["status"] == "interrupted"


# --- too large to run: refused at load ------------------------------------------------------


@pytest.mark.parametrize("stop, step, why", [
    (1e9, 1e-6, "more than the limit of 1e+09 (EHA_MAX_STEPS"),
    (20.0, 1e-300, "more than the limit of 1e+09 (EHA_MAX_STEPS"),
    (4e5, 1e-3, "GiB of memory, more than"),
])
def test_huge_step_counts_are_one_line_exit_2_at_load(tmp_path, monkeypatch, stop, step, why):
    import cosim.master

    monkeypatch.setattr(cosim.master.Master, "instantiate", lambda self: pytest.fail("instantiated"))
    monkeypatch.setattr("cosim.scenario._memory_available", lambda: 16 << 30)
    with pytest.raises(ScenarioError) as e:
        load(FIG8, {"experiment.stop_time": stop, "experiment.step_size": step})
    assert str(e.value).startswith("fig8_ftc_step.toml: [experiment]: ") and why in str(e.value)
    rc, _, err = cli(FIG8, "-q", "-o", tmp_path / "out", "--stop-time", stop, "--step-size", step,
                     env={"EHA_MAX_RESULT_MB": "16384"})  # the same verdict on a machine with more memory
    assert rc == 2 and "[experiment]" in one_line(err) and not (tmp_path / "out").exists()


def test_the_step_and_memory_limits_are_configurable(monkeypatch):
    monkeypatch.setenv("EHA_MAX_STEPS", "100")
    with pytest.raises(ScenarioError, match=r"= 1000 steps of 0.001 s, more than the limit of 100 \(EHA_MAX_STEPS"):
        load(FIG8, {"experiment.stop_time": 1.0})
    monkeypatch.delenv("EHA_MAX_STEPS")
    monkeypatch.setenv("EHA_MAX_RESULT_MB", "0.5")
    with pytest.raises(ScenarioError, match=r"MiB of memory, more than 0.5 MiB: the limit set by EHA_MAX_RESULT_MB"):
        load(FIG8, {"experiment.stop_time": 10.0})
    monkeypatch.setenv("EHA_MAX_RESULT_MB", "lots")
    with pytest.raises(ScenarioError, match="EHA_MAX_RESULT_MB='lots': expected a number > 0"):
        load(FIG8)


# --- hostile files -----------------------------------------------------------------------


def test_non_utf8_input_is_exit_2_not_utf8_text(tmp_path, capsys):
    bad = tmp_path / "bad.toml"
    bad.write_bytes(b'[experiment]\nstop_time = 1 # \xff\n')
    assert R.main([str(bad), "-q"]) == 2
    assert one_line(capsys.readouterr().err) .startswith(f"error: {bad}: not UTF-8 text")


def test_an_fmu_given_as_scenario_gets_a_hint_to_list_it(tmp_path, capsys):
    from fmu_build.builtin import fmu_path

    fmu = tmp_path / "EHA.fmu"
    fmu.write_bytes(Path(fmu_path("EHA")).read_bytes())
    assert R.main([str(fmu)]) == 2
    line = one_line(capsys.readouterr().err)
    assert "not UTF-8 text" in line and f"eha-run {fmu} --list" in line


@pytest.mark.parametrize("where", ["file", "set"])
def test_arrays_nested_5000_deep_are_one_line_exit_2(tmp_path, capsys, where):
    deep = "[" * 5000 + "]" * 5000
    if where == "file":
        path = tmp_path / "deep.toml"
        path.write_text(f"a = {deep}\n")
        assert R.main([str(path)]) == 2
    else:
        assert R.main([str(FIG8), "--set", f"output.variables={deep}"]) == 2
    assert "deeper than 64 levels" in one_line(capsys.readouterr().err)


def _table_scenario(tmp_path, table=None, fmu="EHA", column=1):
    path = tmp_path / "t.toml"
    text = f'[experiment]\nstop_time = 0.01\nstep_size = 0.001\n[fmu.plant]\nsource = "{fmu}"\n'
    if table is not None:
        text += f'[signal.r]\nkind = "table"\nfile = "{table}"\ncolumn = {json.dumps(column)}\nto = "plant.u"\n'
    path.write_text(text)
    return path


@pytest.mark.parametrize("kind", ["directory", "fifo", "/dev/zero"])
@pytest.mark.parametrize("role", ["scenario", "system", "fmu", "table"])
def test_an_input_that_is_not_a_regular_file_is_named_precisely(tmp_path, capsys, kind, role):
    if kind == "directory":
        target, what = tmp_path / "thing.fmu", "not a regular file (a directory)"
        target.mkdir()
    elif kind == "fifo":
        target, what = tmp_path / "thing.fmu", "not a regular file (a FIFO)"
        os.mkfifo(target)
    else:
        target, what = Path("/dev/zero"), "not a regular file (a character device)"
    if role == "system" and kind != "/dev/zero":
        target = target.rename(tmp_path / "thing.ssp")
    path = {"scenario": lambda: target, "system": lambda: target, "fmu": lambda: _table_scenario(tmp_path, fmu=target),
            "table": lambda: _table_scenario(tmp_path, target)}[role]()
    assert R.main([str(path), "-q", "-o", str(tmp_path / "out")]) == 2
    line = one_line(capsys.readouterr().err)
    assert what in line and str(target.name if role in ("fmu", "table") else target) in line


def test_inputs_over_the_size_limit_are_refused_and_the_limit_is_configurable(tmp_path, capsys, monkeypatch):
    table = tmp_path / "big.csv"
    table.write_text("time,u\n" + "".join(f"{i * 1e-3},0.0\n" for i in range(200)))  # ~2.5 kB
    path = _table_scenario(tmp_path, table.name)
    monkeypatch.setenv("EHA_MAX_INPUT_MB", "0.001")
    assert R.main([str(path), "-q", "-o", str(tmp_path / "out")]) == 2
    line = one_line(capsys.readouterr().err)
    assert "big.csv" in line and "exceeds the input size limit of 0.001 MiB (EHA_MAX_INPUT_MB)" in line
    monkeypatch.setenv("EHA_MAX_INPUT_MB", "1")
    assert R.main([str(path), "-q", "-o", str(tmp_path / "out"), "--set", "output.plot=false"]) == 0


@pytest.mark.parametrize("member", ["../escape.txt", "/abs/escape.txt", "resources/../../escape.txt"])
def test_an_fmu_with_a_member_outside_its_folder_is_exit_2_at_load(tmp_path, member):
    from fmu_build.builtin import fmu_path

    evil = tmp_path / "evil.fmu"
    evil.write_bytes(Path(fmu_path("EHA")).read_bytes())
    with zipfile.ZipFile(evil, "a") as z:
        z.writestr(member, "x")
    scenario = tmp_path / "evil.toml"
    scenario.write_text('[experiment]\nstop_time = 0.01\nstep_size = 0.001\n[fmu.plant]\nsource = "evil.fmu"\n')
    tmp = tmp_path / "tmp"
    tmp.mkdir()
    rc, _, err = cli(scenario, "-q", "-o", tmp_path / "out", env={"TMPDIR": str(tmp)})
    line = one_line(err)
    assert rc == 2 and "evil.fmu" in line and repr(member) in line
    assert not (tmp_path / "out").exists() and list(tmp.iterdir()) == []


def test_a_table_error_shows_nothing_of_a_file_that_is_not_a_table(tmp_path, capsys):
    private = tmp_path / "private.txt"
    private.write_text("root:SECRET-HASH:0:0\ndaemon:OTHER-SECRET:1:1\n")
    for column in ("x", 2):
        assert R.main([str(_table_scenario(tmp_path, private.name, column=column)), "-q"]) == 2
        line = one_line(capsys.readouterr().err)
        assert "private.txt is not a CSV table" in line and "SECRET" not in line, line
    table = tmp_path / "table.csv"
    table.write_text("time,u_ref\n0,0\n1,1\n")
    assert R.main([str(_table_scenario(tmp_path, table.name, column="u")), "-q"]) == 2
    assert "(columns: time, u_ref)" in one_line(capsys.readouterr().err)


def test_parse_override_keeps_bare_words_as_strings():
    assert parse_override("output.directory=out") == ("output.directory", "out")
