"""Native FMUs in hosts without Python, each in an empty environment (no LD_PRELOAD, no
PYTHONHOME, not even PATH): the project's C host (fmi2_host.c), the ecos co-simulation
engine (C++ on fmi4c, the command-line program shipped in the ecospy wheel; its TBB
runtime from the tbb wheel, found through LD_LIBRARY_PATH, the one variable its process
gets), and the Windows DLL in the C host built for Windows by zig's cc, under wine.

Every host runs one reference case per FMU (hosts.CASES) and must reproduce the
output of the same FMU run through fmpy in this process. The plant's other forms run in
a C host of their own (me_fmi3_host.c): the FMI 3.0 co-simulation FMU, and the FMI 2.0
plant as Model Exchange integrated by the host's RK4 with event handling.
"""
from __future__ import annotations

import csv
import importlib.metadata
import importlib.util
import shutil
import subprocess
from pathlib import Path

import pytest

from fmu_build.builtin import NAMES
from tests.system import MISSING, require

from .fmi_host import unpack
from .hosts import case, compile_host, compile_me_host, extract, parse_output, reference, trajectory


@pytest.fixture(scope="module")
def c_host(tmp_path_factory) -> Path:
    return compile_host(tmp_path_factory.mktemp("c_host"))


def _run(cmd, cwd, env=None, timeout=120):
    return subprocess.run([str(a) for a in cmd], cwd=cwd, env=env or {}, capture_output=True,
                          text=True, timeout=timeout)


@pytest.mark.parametrize("name", NAMES)
def test_c_host_empty_environment(native_fmus, c_host, tmp_path, name):
    """The C host loads the .so with env -i and reproduces fmpy's run bit for bit; with
    --state also through get/set/serialize/deserialize state, a second instance and reset."""
    fmu = native_fmus[name]
    c = case(name, fmu)
    folder = extract(fmu, tmp_path / name)
    args = c.host_args(folder / "binaries" / "linux64" / f"{name}.so", (folder / "resources").as_uri())
    expected = reference(c, fmu)
    for extra in ([], ["--state"]):
        proc = _run([c_host, *args, *extra], cwd=tmp_path)
        assert proc.returncode == 0, (extra, proc.stderr[-2000:])
        assert parse_output(proc.stdout) == expected, extra
    assert expected != 0.0  # the case moved the output


def test_c_host_sees_a_bad_parameter_at_initialization(native_fmus, c_host, tmp_path):
    """A parameter the FMU cannot run with (C = 0) stops a plain C host at
    fmi2ExitInitializationMode with fmi2Error and a log line naming it, before any step."""
    fmu = native_fmus["EHA"]
    c = case("EHA", fmu)
    vr_c = next(v.valueReference for v in unpack(fmu)[0].modelVariables if v.name == "C")
    folder = extract(fmu, tmp_path / "EHA")
    args = c.host_args(folder / "binaries" / "linux64" / "EHA.so", (folder / "resources").as_uri())
    args[3:5] = [str(vr_c), "0.0"]  # the host sets VR_IN = VALUE in initialization mode
    proc = _run([c_host, *args], cwd=tmp_path)
    assert proc.returncode == 4 and proc.stdout == "", proc.stderr
    assert "fmi2ExitInitializationMode" in proc.stderr and "parameter C" in proc.stderr, proc.stderr


# -- ecos ----------------------------------------------------------------------------------

SCENARIO = """<?xml version="1.0" encoding="UTF-8"?>
<ecos:Scenario xmlns:ecos="http://github.com/Ecos-platform/libecos/resources/schema/ScenarioConfig" eps="1e-9">
  <ecos:action t="0">
    <ecos:variable id="instance::{input}"><ecos:real value="{value!r}"/></ecos:variable>
  </ecos:action>
</ecos:Scenario>
"""


def tbb_library_dir() -> Path:
    """The folder of libtbb.so.12 from the tbb wheel (a test extra), which ecos links."""
    try:
        files = importlib.metadata.files("tbb") or []
    except importlib.metadata.PackageNotFoundError:
        pytest.fail("the tbb wheel is not installed (a test extra: pip install -e '.[test]')")
    libs = [Path(f.locate()).resolve() for f in files if f.name == "libtbb.so.12"]
    if not libs:
        pytest.fail("the tbb wheel has no libtbb.so.12")
    return libs[0].parent


@pytest.fixture(scope="module")
def ecos(tmp_path_factory) -> tuple[Path, dict]:
    """The ecos executable of the ecospy wheel (which ships it without the executable bit,
    so it is copied and made executable) and its environment: LD_LIBRARY_PATH naming the
    tbb wheel's folder, nothing else."""
    spec = importlib.util.find_spec("ecospy")
    if spec is None:
        pytest.fail("ecospy is not installed (a test extra: pip install -e '.[test]')")
    src = Path(next(iter(spec.submodule_search_locations))) / "binaries" / "ecos"
    exe = tmp_path_factory.mktemp("ecos") / "ecos"
    shutil.copyfile(src, exe)
    exe.chmod(0o755)
    env = {"LD_LIBRARY_PATH": str(tbb_library_dir())}
    proc = _run([exe, "--version"], cwd=exe.parent, env=env)
    if proc.returncode != 0:
        pytest.fail(f"ecos does not start with {env}: {proc.stderr.strip()[-500:]}")
    return exe, env


@pytest.mark.slow
@pytest.mark.parametrize("name", NAMES)
def test_ecos_empty_environment(native_fmus, ecos, tmp_path, name):
    """ecos simulates each native FMU alone (its input set by a scenario at t = 0) in an
    environment holding only LD_LIBRARY_PATH for its TBB runtime (the FMU gets no
    LD_PRELOAD, PYTHONHOME or PATH); its CSV (6 decimals) matches fmpy's run of the same
    FMU at every step."""
    exe, env = ecos
    assert set(env) == {"LD_LIBRARY_PATH"}
    fmu = native_fmus[name]
    c = case(name, fmu)
    scenario = tmp_path / "scenario.xml"
    scenario.write_text(SCENARIO.format(input=c.input, value=c.value))
    # ecos steps while t + h <= stopTime (t accumulated): half a step more gives exactly n steps.
    proc = _run([exe, "simulate", "--path", fmu, "--stepSize", repr(c.step),
                 "--stopTime", repr(c.step * (c.n + 0.5)), "--scenarioConfig", scenario,
                 "--noParallel", "--logLevel", "warn"], cwd=tmp_path, env=env)
    assert proc.returncode == 0, (proc.stdout + proc.stderr)[-2000:]
    assert "error" not in (proc.stdout + proc.stderr).lower(), proc.stdout + proc.stderr
    with open(tmp_path / f"{name}.csv", newline="") as f:
        rows = list(csv.reader(f, skipinitialspace=True))
    header, rows = rows[0], rows[1:]
    col = header.index(f"instance::{c.output}[REAL]")
    assert [int(r[0]) for r in rows] == list(range(c.n + 1))  # after init, then every step
    got = [float(r[col]) for r in rows[1:]]
    expected = trajectory(c, fmu)
    worst = max(abs(a - b) for a, b in zip(got, expected))
    assert worst <= 0.501e-6, worst  # the CSV rounds to 6 decimals
    assert abs(expected[-1]) > 1e-3  # the case moved the output well above the resolution


@pytest.mark.slow
@pytest.mark.parametrize("name", NAMES)
def test_ecos_fmi3_empty_environment(native_fmus, ecos, fmu_cache, tmp_path, name):
    """ecos (fmi4c) loads the FMI 3.0 native FMUs too: each alone, the same scenario and
    environment as above, its CSV within its 6 decimals of fmpy's run of the FMI 2.0 FMU
    (the same C code) at every step."""
    from fmu_build.builtin import fmu_path

    exe, env = ecos
    fmu2 = native_fmus[name]
    fmu = fmu_path(name, cache_dir=fmu_cache / "native", backend="native", fmi_version=3)
    c = case(name, fmu2)
    (tmp_path / "scenario.xml").write_text(SCENARIO.format(input=c.input, value=c.value))
    proc = _run([exe, "simulate", "--path", fmu, "--stepSize", repr(c.step),
                 "--stopTime", repr(c.step * (c.n + 0.5)), "--scenarioConfig", tmp_path / "scenario.xml",
                 "--noParallel", "--logLevel", "warn"], cwd=tmp_path, env=env)
    assert proc.returncode == 0, (proc.stdout + proc.stderr)[-2000:]
    assert "Loading FMI version 3" in proc.stdout + proc.stderr
    with open(tmp_path / f"{name}.csv", newline="") as f:
        rows = list(csv.reader(f, skipinitialspace=True))
    col = rows[0].index(f"instance::{c.output}[REAL]")
    got = [float(r[col]) for r in rows[2:]]
    expected = trajectory(c, fmu2)
    assert len(got) == c.n and max(abs(a - b) for a, b in zip(got, expected)) <= 0.501e-6
    assert abs(expected[-1]) > 1e-3


# -- Windows -------------------------------------------------------------------------------



def _win_path(p: Path) -> str:
    return "Z:" + str(p).replace("/", "\\")


@pytest.mark.slow
def test_windows_dll_under_wine(native_fmus, tmp_path):
    """binaries/win64/<id>.dll, loaded by the C host built for Windows by zig's cc
    (LoadLibrary, GetProcAddress) under wine: each FMU reproduces the Linux run to 1e-12
    relative (another C library's libm), also through the --state life cycle."""
    folders = {n: extract(native_fmus[n], tmp_path / n) for n in NAMES}
    for n, folder in folders.items():
        assert (folder / "binaries" / "win64" / f"{n}.dll").is_file(), f"{n}.fmu has no win64 DLL"
    wine = require("wine", "wine64", "runs the win64 C host")
    exe = compile_host(tmp_path, platform="win64")
    # A prefix of its own; no Mono/Gecko (never asked for: no dialog, a faster first start).
    env = {"PATH": "/usr/bin:/bin", "HOME": str(tmp_path), "WINEPREFIX": str(tmp_path / "wine"),
           "WINEDEBUG": "-all", "WINEDLLOVERRIDES": "mscoree,mshtml="}
    probe = _run([wine, exe], cwd=tmp_path, env=env, timeout=300)  # creates the prefix
    if probe.returncode != 2 or "usage:" not in probe.stderr:
        pytest.skip(f"{MISSING} a wine that runs Windows programs (wine64; exit {probe.returncode}): "
                    f"{probe.stderr.strip()[-300:]}")
    for n, folder in folders.items():
        c = case(n, native_fmus[n])
        expected = reference(c, native_fmus[n])
        args = c.host_args(_win_path(folder / "binaries" / "win64" / f"{n}.dll"),
                           (folder / "resources").as_uri())
        for extra in ([], ["--state"]):
            proc = _run([wine, exe, *args, *extra], cwd=tmp_path, env=env, timeout=300)
            assert proc.returncode == 0, (n, extra, proc.stderr[-2000:])
            assert parse_output(proc.stdout) == pytest.approx(expected, rel=1e-12, abs=1e-15), (n, extra)


@pytest.fixture(scope="module")
def native_cache_fmi3(fmu_cache) -> Path:
    """The FMI 3.0 native EHA.fmu."""
    from fmu_build.builtin import fmu_path

    return fmu_path("EHA", cache_dir=fmu_cache / "native", backend="native", fmi_version=3)


@pytest.fixture(scope="module")
def me_fmi3_host(tmp_path_factory) -> Path:
    """tests/compliance/me_fmi3_host.c, built against fmpy's FMI headers."""
    return compile_me_host(tmp_path_factory.mktemp("me_fmi3_host"))


def _fmpy_x_p(fmu, u, steps):
    from fmpy import simulate_fmu

    res = simulate_fmu(str(fmu), stop_time=steps * 1e-3, output_interval=1e-3,
                       start_values={"u": u}, output=["x_p"])
    return float(res["x_p"][-1])


def test_fmi3_co_simulation_in_a_c_host_empty_environment(native_cache_fmi3, me_fmi3_host, tmp_path):
    """FMI 3.0: the C host (env -i) reproduces fmpy's FMU3Slave run bit for bit, and a
    state serialized at half time and deserialized into a second instance ends the same."""
    fmu = native_cache_fmi3
    md = unpack(fmu)[0]
    vr = {v.name: v.valueReference for v in md.modelVariables}
    folder = extract(fmu, tmp_path / "EHA3")
    proc = _run([me_fmi3_host, "fmi3", folder / "binaries" / "x86_64-linux" / "EHA.so", md.guid, vr["u"], 1.0,
                 vr["x_p"], 1e-3, 1000], cwd=tmp_path)
    assert proc.returncode == 0, proc.stderr[-2000:]
    from tests.native.test_fmi3 import _open_loop  # fmpy's FMU3Slave, 1 ms steps, u = 1 V

    rows, names = _open_loop(fmu)
    assert parse_output(proc.stdout) == rows[-1][names.index("x_p")]


@pytest.mark.parametrize("u, events, tol", [(1.0, 0, 1e-9), (3.0, 21, 2e-6)])
def test_model_exchange_in_a_c_host_with_its_own_rk4(native_fmus, me_fmi3_host, tmp_path, u, events, tol):
    """FMI 2.0 Model Exchange in the C host (env -i, RK4 at 10 us, the FMU's event
    iteration at each sign change of an indicator) follows the co-simulation plant over
    1 s: to 1e-9 m without events; at 3 V the V2 side switches (21 events, taken at the
    end of the 10 us step that finds them, not located): measured 1.1e-6 m."""
    fmu = native_fmus["EHA"]
    md = unpack(fmu)[0]
    vr = {v.name: v.valueReference for v in md.modelVariables}
    folder = extract(fmu, tmp_path / "EHA")
    proc = _run([me_fmi3_host, "me", folder / "binaries" / "linux64" / "EHA.so", md.guid, vr["u"], u, vr["x_p"],
                 1e-3, 1000], cwd=tmp_path)
    assert proc.returncode == 0, proc.stderr[-2000:]
    assert f"events={events}" in proc.stdout
    assert abs(parse_output(proc.stdout) - _fmpy_x_p(fmu, u, 1000)) < tol
