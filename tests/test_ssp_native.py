"""Exported systems without Python: the native signal table FMU, and the Fig 10 SSP
archive (native FMUs only) in libcosim, ecos (empty environment) and ``fmpy.ssp``.

Every outside master steps Jacobi, so each run is compared with the master's Jacobi
run of the same scenario (``--set experiment.algorithm=jacobi``). The parameters are
shown to reach each tool: the archive exported with m_L = 3000 kg (default 300 kg)
gives that scenario's result, far from the default one.
"""
from __future__ import annotations

import csv
import importlib.util
import json
import shutil
import subprocess
import sys
import zipfile
from pathlib import Path

import numpy as np
import pytest

from cosim.master import simulate
from cosim.scenario import load, read_toml
from cosim.signals import EPS, make_signal
from cosim.ssp import PARAMETER_SET, SYSTEM_SSV, export_ssp
from tests.test_ssp import FIG10

#: Agreement of every outside tool with the master's Jacobi run [m].
TOL = 1e-6
#: m_L [kg] other than the plant's default (300 kg), to see the parameters applied.
HEAVY = 3000.0
#: The cases: the Fig 10 scenario as it is, and with the heavy load.
CASES = {"fig10": {}, "heavy": {"fmu.plant.parameters.m_L": HEAVY}}
_EXPERIMENT = read_toml(FIG10)["experiment"]
#: Fig 10's stop time, communication step [s] and number of steps.
STOP, STEP = float(_EXPERIMENT["stop_time"]), float(_EXPERIMENT["step_size"])
N_STEPS = int(round(STOP / STEP))


def _fmu_slave(fmu: Path, name: str = "t"):
    from fmpy import extract, read_model_description
    from fmpy.fmi2 import FMU2Slave

    md = read_model_description(str(fmu))
    slave = FMU2Slave(guid=md.guid, unzipDirectory=extract(str(fmu)),
                      modelIdentifier=md.coSimulation.modelIdentifier, instanceName=name)
    return md, slave


def _play(fmu: Path, t0: float, times) -> np.ndarray:
    """Step the table FMU from t0 to each of ``times`` (increasing) in turn; rows (t, outputs...),
    the first one after initialization."""
    md, s = _fmu_slave(fmu)
    vrs = [v.valueReference for v in md.modelVariables]
    s.instantiate()
    s.setupExperiment(startTime=t0)
    s.enterInitializationMode()
    s.exitInitializationMode()
    out, t = [(t0, *s.getReal(vrs))], t0
    for tn in times:
        s.doStep(t, tn - t)
        t = tn
        out.append((t, *s.getReal(vrs)))
    s.terminate()
    s.freeInstance()
    return np.array(out)


@pytest.fixture(scope="module")
def table_csv(tmp_path_factory) -> Path:
    path = tmp_path_factory.mktemp("table") / "table.csv"
    # uneven breakpoints, a flat piece, a jump back, negative values
    path.write_text("time,a\n-0.5,1.0\n0.0,-2.0\n0.3,0.125\n0.3125,3.75\n1.0,3.75\n2.5,-1e3\n")
    return path


def test_native_table_agrees_with_the_signals_everywhere(table_csv, tmp_path):
    """Linear and previous columns of the C table against cosim.signals' TableSignal
    (numpy.interp, searchsorted) at every breakpoint, just before and after each, between
    them and outside their range: within 1e-12 (measured: bit-identical)."""
    from fmu_build.table import build_signal_table

    sigs = {k: make_signal("table", {"file": str(table_csv), "column": "a", "interpolation": k})
            for k in ("linear", "previous")}
    cols = []
    for k, sig in sigs.items():
        time, value = sig.breakpoints
        cols.append({"name": k, "time": time.tolist(), "value": value.tolist(), "interpolation": k})
    grid = [-1.0, 0.0, 1.0]
    fmu = build_signal_table(tmp_path, cols, grid, [[0.0, 0.0]] * 3, backend="native", time_slack=EPS)
    bp = sigs["linear"].breakpoints[0]
    probes = np.concatenate([bp, bp - 1e-10, bp + 1e-10, bp - 0.5 * EPS, bp + 2 * EPS,
                             np.linspace(-0.9, 3.5, 997), [-0.6, 2.6, 3.0, 10.0]])
    times = np.unique(probes[probes > -1.0])
    rows = _play(fmu, -1.0, times)
    for j, (k, sig) in enumerate(sigs.items(), 1):
        ref = sig.values(rows[:, 0])
        worst = np.max(np.abs(rows[:, j] - ref))
        print(f"{k}: max |C - signals| = {worst:.3g} over {len(rows)} times")
        assert worst <= 1e-12, (k, worst)
    # the probes reached both sides of every breakpoint and both ends
    assert rows[0, 0] < bp[0] and rows[-1, 0] > bp[-1]


def test_native_table_holds_samples_and_validates(tmp_path):
    """Columns without a table of their own hold their samples; the FMU validates clean
    in fmpy, has a linux64 binary and sources, no Python, and carries the samples."""
    from fmpy.validation import validate_fmu

    from fmu_build.table import build_signal_table

    times = [0.0, 0.1, 0.2, 0.3]
    fmu = build_signal_table(tmp_path, [{"name": "a", "unit": "m"}, {"name": "b"}], times,
                             [[1.0, -1.0], [1.0, -2.0], [3.0, -3.0], [4.0, -3.0]], backend="native",
                             time_slack=EPS)
    assert validate_fmu(str(fmu)) == []
    with zipfile.ZipFile(fmu) as z:
        names = set(z.namelist())
        assert z.read("resources/table.csv").decode().splitlines()[:2] == ["time,a,b", "0.0,1.0,-1.0"]
    assert {"binaries/linux64/SignalTable.so", "sources/signal_table.c", "sources/fmi2_layer.c"} <= names
    assert not any(n.endswith(".py") for n in names)
    # a master's times land a few ulps off the samples (0.1 + 0.1 + 0.1 < 0.3)
    rows = _play(fmu, 0.0, np.cumsum([0.05] * 6) + np.array([0, 0, 0, 0, 0, -4e-17]))
    assert rows[:, 1].tolist() == [1.0, 1.0, 1.0, 1.0, 3.0, 3.0, 4.0]
    assert rows[:, 2].tolist() == [-1.0, -1.0, -2.0, -2.0, -3.0, -3.0, -3.0]
    with pytest.raises(ValueError, match="time_slack"):
        build_signal_table(tmp_path, [{"name": "a"}], [0.0, 1.0], [[1.0], [2.0]], backend="native")
    with pytest.raises(ValueError, match="interpolation 'cubic'"):
        build_signal_table(tmp_path, [{"name": "a", "time": [0.0], "value": [1.0], "interpolation": "cubic"}],
                           [0.0, 1.0], [[1.0], [2.0]], backend="native", time_slack=EPS)


def test_native_table_state_reset_and_bad_calls(tmp_path):
    """The table FMU on the shared FMI layer: an FMU state restored (also serialized and
    read back) and a reset replay the same outputs; a step from the wrong time is refused."""
    from fmpy.fmi1 import FMICallException

    from fmu_build.table import build_signal_table

    fmu = build_signal_table(tmp_path, [{"name": "a", "time": [0.0, 1.0], "value": [0.0, 2.0],
                                         "interpolation": "linear"}, {"name": "b"}],
                             [0.0, 0.5, 1.0], [[0.0, 1.0], [0.0, 5.0], [0.0, 7.0]], backend="native",
                             time_slack=EPS)
    md, s = _fmu_slave(fmu)
    vrs = [v.valueReference for v in md.modelVariables]

    def run(t0, n, h=0.125):
        out = []
        for k in range(n):
            s.doStep(t0 + k * h, h)
            out.append(s.getReal(vrs))
        return out

    s.instantiate()
    s.setupExperiment(startTime=0.0)
    s.enterInitializationMode()
    s.exitInitializationMode()
    first = run(0.0, 3)
    state = s.getFMUstate()
    blob = s.serializeFMUstate(state)
    after = run(0.375, 5)
    s.setFMUstate(state)
    assert run(0.375, 5) == after
    s.setFMUstate(s.deSerializeFMUstate(blob))
    assert run(0.375, 5) == after
    with pytest.raises(FMICallException):
        s.doStep(0.0, 0.125)  # not the last communication point
    s.reset()
    s.setupExperiment(startTime=0.0)
    s.enterInitializationMode()
    s.exitInitializationMode()
    assert run(0.0, 3) == first == [[0.25, 1.0], [0.5, 1.0], [0.75, 1.0]]
    s.freeFMUstate(state)
    s.terminate()
    s.freeInstance()


def test_python_backend_keeps_the_pythonfmu_table(tmp_path):
    """With the python backend the archive's table is the pythonfmu one, as before."""
    ssp = export_ssp(FIG10, tmp_path / "py.ssp", {"experiment.stop_time": 0.01}, backend="python")
    with zipfile.ZipFile(ssp) as z, zipfile.ZipFile(z.open("resources/signals.fmu")) as f:
        names = f.namelist()
    assert any(n.endswith(".py") for n in names) and not any(n.startswith("sources/") for n in names)


# -- the exported archive ------------------------------------------------------------------


def test_both_commands_export_a_python_free_archive(tmp_path, capsys):
    """``eha-run --backend native --export-ssp`` and ``python -m cosim.ssp export --backend
    native`` pack the signals as the native table (C sources, no Python)."""
    from cosim.run import main as run_main
    from cosim.ssp import main as ssp_main

    a, b = tmp_path / "a.ssp", tmp_path / "b.ssp"
    assert ssp_main(["export", str(FIG10), str(a), "--backend", "native", "--set", "experiment.stop_time=0.01"]) == 0
    assert run_main([str(FIG10), "--backend", "native", "--stop-time", "0.01", "--export-ssp", str(b)]) == 0
    for ssp in (a, b):
        with zipfile.ZipFile(ssp) as z, zipfile.ZipFile(z.open("resources/signals.fmu")) as f:
            names = f.namelist()
        assert "sources/signal_table.c" in names and not any(n.endswith(".py") for n in names), ssp


@pytest.fixture(scope="module")
def archives(tmp_path_factory):
    """case -> the Fig 10 archive of the case, exported with the native backend."""
    folder = tmp_path_factory.mktemp("ssp_native")
    return {case: export_ssp(FIG10, folder / f"{case}.ssp", extra, backend="native")
            for case, extra in CASES.items()}


@pytest.fixture(scope="module")
def jacobi():
    """case -> (time, x_p) of the master's Jacobi run of the case."""
    out = {}
    for case, extra in CASES.items():
        res = simulate(load(FIG10, {**extra, "experiment.algorithm": "jacobi"}, backend="native"))
        assert res.status == "ok"
        out[case] = (res.time, res["plant.x_p"])
    return out


def test_exported_table_plays_every_kind_of_signal(table_csv, tmp_path):
    """The archive's native table holds a table signal's rows (linear), a ramp's corners
    and a square wave's samples; stepped like an outside master it gives the scenario's
    signal values at every communication point (relative to the signal's size: the leak
    is of order 1e-11)."""
    ov = {"experiment.stop_time": 3.0, "signal.leak.t_end": 2.0, "signal.ref.period": 0.8,
          "signal.extra": {"kind": "table", "file": str(table_csv), "column": "a", "to": ["plant.F_ext"]}}
    sc = load(FIG10, ov, backend="native")
    ssp = export_ssp(sc, tmp_path / "kinds.ssp", backend="native")
    with zipfile.ZipFile(ssp) as z:
        (tmp_path / "signals.fmu").write_bytes(z.read("resources/signals.fmu"))
    with zipfile.ZipFile(tmp_path / "signals.fmu") as z:
        header = z.read("sources/model_data.h").decode()
    assert "TABLE_MODE[3] = {TABLE_PREVIOUS, TABLE_LINEAR, TABLE_LINEAR}" in header
    ex = sc.experiment
    grid = ex.start_time + ex.step_size * np.arange(ex.n_steps + 1)
    rows = _play(tmp_path / "signals.fmu", grid[0], grid[1:])
    for j, name in enumerate(("ref", "leak", "extra"), 1):
        ref = sc.signals[name].signal.values(grid)
        worst = np.max(np.abs(rows[:, j] - ref)) / np.max(np.abs(ref))
        print(f"{name}: max |table - signal| / max |signal| = {worst:.3g}")
        assert worst <= 1e-12, (name, worst)


def test_native_export_has_no_python_and_validates(archives):
    """Every FMU of the archive is native (no Python inside), the SSD and every .ssv
    validate against fmpy's SSP 1.0 schemas (``fmpy.ssp.ssd.validate_tree``, which
    raises with the schema's error log), the SSD carries OMSimulator's and OSP's
    annotations, and every parameter set has the one name ecos is given."""
    from fmpy.ssp.ssd import validate_tree
    from lxml import etree

    with zipfile.ZipFile(archives["heavy"]) as z:
        ssd = etree.fromstring(z.read("SystemStructure.ssd"))
        for name in z.namelist():
            if name.endswith(".fmu"):
                with zipfile.ZipFile(z.open(name)) as f:
                    inner = f.namelist()
                assert not any(n.endswith(".py") for n in inner), name
                assert any(n.startswith("sources/") and n.endswith(".c") for n in inner), name
            if name.endswith(".ssv"):
                doc = etree.fromstring(z.read(name))
                assert doc.get("name") == PARAMETER_SET, name
                validate_tree(doc, "SystemStructureParameterValues.xsd")
        system_ssv = etree.fromstring(z.read(SYSTEM_SSV))
    validate_tree(ssd, "SystemStructureDescription.xsd")
    ns = {"ssd": "http://ssp-standard.org/SSP1/SystemStructureDescription",
          "ssc": "http://ssp-standard.org/SSP1/SystemStructureCommon",
          "ssv": "http://ssp-standard.org/SSP1/SystemStructureParameterValues",
          "osp": "http://opensimulationplatform.com/SSP/OSPAnnotations",
          "oms": "https://raw.githubusercontent.com/OpenModelica/OMSimulator/master/schema/oms.xsd"}
    master = ssd.find("ssd:System/ssd:Annotations/ssc:Annotation[@type='org.openmodelica']/oms:Annotations/"
                      "oms:SimulationInformation/oms:FixedStepMaster", ns)
    assert master is not None and float(master.get("stepSize")) == 1e-3
    assert ssd.find("ssd:DefaultExperiment/ssd:Annotations/ssc:Annotation/osp:Algorithm/osp:FixedStepAlgorithm",
                    ns) is not None
    values = {p.get("name"): float(p.find("ssv:Real", ns).get("value"))
              for p in system_ssv.findall("ssv:Parameters/ssv:Parameter", ns)}
    assert values == {"plant.m_L": HEAVY, "plant.k": 130e3, "ctrl.Ts": 1e-3}


def _check(case: str, jacobi, t, x, who: str) -> None:
    """x_p(t) of a tool agrees with the master's Jacobi run of its case over the whole
    run and, for the heavy load, is far from the default load's."""
    tr, xr = jacobi[case]
    assert len(t) == len(tr) - 1 and abs(t[-1] - STOP) < 1e-9, (len(t), t[-1])
    dev = np.max(np.abs(x - np.interp(t, tr, xr)))
    print(f"{who} {case}: max |x_p - jacobi| = {dev:.3g} m over {len(t)} points")
    assert dev <= TOL, dev
    assert np.max(x) > 0.05  # it followed the reference
    if case == "heavy":
        t0, x0 = jacobi["fig10"]
        apart = np.max(np.abs(x - np.interp(t, t0, x0)))
        print(f"{who}: max |x_p(m_L = {HEAVY}) - x_p(default m_L)| = {apart:.3g} m")
        assert apart > 100 * TOL, apart


#: libcosim in a process of its own: x_p at every communication point (a buffer for all).
LIBCOSIM_RUN = r'''
import json, sys
from libcosimpy.CosimLogging import CosimLogLevel, log_output_level
from libcosimpy.CosimExecution import CosimExecution
from libcosimpy.CosimObserver import CosimObserver
from libcosimpy.CosimEnums import CosimVariableType
log_output_level(CosimLogLevel.WARNING)
ex = CosimExecution.from_ssp_file(sys.argv[1])
n = int(sys.argv[2])
obs = CosimObserver.create_time_series(buffer_size=n + 1)
ex.add_observer(obs)
plant = ex.slave_index_from_instance_name("plant")
vr = {v.name.decode(): v.reference for v in ex.slave_variables(plant)}
obs.start_time_series(plant, vr["x_p"], CosimVariableType.REAL)
ok = ex.simulate_until(int(round(float(sys.argv[3]) * 1e9)))
times, steps, xs = obs.time_series_real_samples(plant, vr["x_p"], 1, n)
print(json.dumps({"ok": bool(ok), "t": [t * 1e-9 for t in times], "x": list(xs)}))
'''


@pytest.mark.slow
@pytest.mark.parametrize("case", CASES)
def test_libcosim_runs_the_native_archive(archives, jacobi, case):
    proc = subprocess.run([sys.executable, "-c", LIBCOSIM_RUN, str(archives[case]), str(N_STEPS), repr(STOP)],
                          capture_output=True, text=True, timeout=600)
    lines = [ln for ln in proc.stdout.splitlines() if ln.startswith("{")]
    assert proc.returncode == 0 and lines, proc.stderr[-2000:]
    out = json.loads(lines[-1])
    assert out["ok"]
    _check(case, jacobi, np.array(out["t"]), np.array(out["x"]), "libcosim")


def _ecos_command(folder: Path) -> tuple[Path, dict]:
    """The ecos executable of the ecospy wheel (shipped without its executable bit, so
    copied) and the environment of its process: LD_LIBRARY_PATH to libtbb.so.12 of the
    tbb wheel (or nothing where the system has it), and nothing else: the FMUs it loads
    see no PATH, PYTHONHOME or LD_PRELOAD."""
    spec = importlib.util.find_spec("ecospy")
    if spec is None:
        pytest.fail("ecospy is not installed (a test extra: pip install -e '.[test]')")
    exe = folder / "ecos"
    shutil.copyfile(Path(next(iter(spec.submodule_search_locations))) / "binaries" / "ecos", exe)
    exe.chmod(0o755)
    tbb = [p.parent for p in Path(sys.prefix, "lib").glob("libtbb.so.12")]
    env = {"LD_LIBRARY_PATH": str(tbb[0])} if tbb else {}
    proc = subprocess.run([str(exe), "--version"], env=env, capture_output=True, text=True, timeout=60)
    if proc.returncode != 0:
        pytest.fail(f"ecos does not start (libtbb.so.12 comes from the tbb wheel): {proc.stderr.strip()[-300:]}")
    return exe, env


@pytest.mark.slow
@pytest.mark.parametrize("case", CASES)
def test_ecos_runs_the_native_archive_without_python(archives, jacobi, case, tmp_path):
    """ecos (``--parameterSet`` names the archive's one set) in an empty environment;
    its CSV rounds to 6 decimals (5e-7 m), inside the tolerance."""
    exe, env = _ecos_command(tmp_path)
    ssp = shutil.copy(archives[case], tmp_path / "system.ssp")
    # ecos steps while t + h <= stopTime (t accumulated): half a step more gives exactly n steps
    proc = subprocess.run([str(exe), "simulate", "--path", str(ssp), "--stepSize", repr(STEP),
                           "--stopTime", repr(STOP + 0.5 * STEP),
                           "--parameterSet", PARAMETER_SET, "--noParallel", "--logLevel", "warn"],
                          cwd=tmp_path, env=env, capture_output=True, text=True, timeout=300)
    log = proc.stdout + proc.stderr
    assert proc.returncode == 0 and "warn" not in log.lower() and "error" not in log.lower(), log[-2000:]
    with open(tmp_path / "system.csv", newline="") as f:
        rows = list(csv.reader(f, skipinitialspace=True))
    header, rows = rows[0], rows[1:]
    col, m_l = header.index("plant::x_p[REAL]"), header.index("plant::m_L[REAL]")
    assert {float(r[m_l]) for r in rows} == {HEAVY if case == "heavy" else 300.0}
    t = np.array([float(r[1]) for r in rows[1:]])
    _check(case, jacobi, t, np.array([float(r[col]) for r in rows[1:]]), "ecos")


@pytest.mark.slow
@pytest.mark.parametrize("case", CASES)
def test_fmpy_ssp_runs_the_native_archive(archives, jacobi, case):
    """fmpy.ssp.simulate_ssp with the archive's system parameter set (read_ssv). Its
    connectors start at 0, not at the outputs after initialization, so in its first step
    ctrl sees r = 0 instead of r(0) = 0.1 m: the master's run with that first step (the
    scenario's square wave plus -0.1 m over the first step) is its reference."""
    from fmpy.ssp.simulation import simulate_ssp
    from fmpy.ssp.ssd import read_ssv

    ssp = str(archives[case])
    r = simulate_ssp(ssp, stop_time=STOP, step_size=STEP, parameter_set=read_ssv(ssp, SYSTEM_SSV))
    t_end = r["time"] + STEP  # a row holds the time a step started and the outputs at its end
    square = {k: v for k, v in read_toml(FIG10)["signal"]["ref"].items() if k != "to"}
    assert square["kind"] == "square" and "t_start" not in square and "offset" not in square
    high = square["amplitude"]
    ref = {"kind": "sum", "to": ["ctrl.r"], "terms": [square, {"kind": "step", "amplitude": -high},
                                                      {"kind": "step", "amplitude": high, "t_start": STEP}]}
    late = simulate(load(FIG10, {**CASES[case], "experiment.algorithm": "jacobi", "signal.ref": ref},
                         backend="native"))
    dev = np.max(np.abs(r["plant.x_p"] - np.interp(t_end, late.time, late["plant.x_p"])))
    print(f"fmpy.ssp {case}: max |x_p - jacobi (r = 0 in the first step)| = {dev:.3g} m over {len(t_end)} points")
    assert len(t_end) == N_STEPS and dev <= TOL, dev
    tr, xr = jacobi[case]
    assert np.max(np.abs(np.interp(t_end, tr, xr) - r["plant.x_p"])) > 10 * TOL  # that first step matters
    if case == "heavy":
        t0, x0 = jacobi["fig10"]
        apart = np.max(np.abs(r["plant.x_p"] - np.interp(t_end, t0, x0)))
        print(f"fmpy.ssp: max |x_p(m_L = {HEAVY}) - x_p(default m_L)| = {apart:.3g} m")
        assert apart > 100 * TOL, apart


@pytest.mark.slow
def test_native_table_alone_in_ecos_without_python(tmp_path):
    """The table FMU on its own in ecos, empty environment: its CSV plays the table."""
    from fmu_build.table import build_signal_table

    fmu = build_signal_table(tmp_path, [{"name": "a", "time": [0.0, 1.0], "value": [0.0, 2.0],
                                         "interpolation": "linear"}, {"name": "b"}],
                             [0.0, 0.5, 1.0], [[0.0, 1.0], [0.0, 5.0], [0.0, 7.0]], backend="native",
                             time_slack=EPS)
    exe, env = _ecos_command(tmp_path)
    # at least 10 steps: ecos reports progress every tenth of them (fewer divide by zero)
    proc = subprocess.run([str(exe), "simulate", "--path", str(fmu), "--stepSize", "0.125", "--stopTime", "1.5625",
                           "--noParallel", "--logLevel", "warn"], cwd=tmp_path, env=env, capture_output=True,
                          text=True, timeout=120)
    assert proc.returncode == 0, (proc.stdout + proc.stderr)[-2000:]
    with open(tmp_path / "SignalTable.csv", newline="") as f:
        rows = list(csv.reader(f, skipinitialspace=True))
    header, rows = rows[0], rows[1:]
    a, b = header.index("instance::a[REAL]"), header.index("instance::b[REAL]")
    t = [0.125 * k for k in range(13)]
    assert [float(r[1]) for r in rows] == t
    assert [float(r[a]) for r in rows] == [min(2.0 * x, 2.0) for x in t]
    assert [float(r[b]) for r in rows] == [1.0 if x < 0.5 else 5.0 if x < 1.0 else 7.0 for x in t]
    assert set(env) <= {"LD_LIBRARY_PATH"}
