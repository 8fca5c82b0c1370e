"""The native FMUs as artefacts: binaries that need libc/libm only, sources that compile
elsewhere, the same interface and results as the pythonfmu FMUs, the build's CLI and
its errors."""
from __future__ import annotations

import os
import re
import shutil
import subprocess
import sys
import zipfile
from pathlib import Path

import numpy as np
import pytest
from fmpy import read_model_description, simulate_fmu
from fmpy.validation import validate_fmu

from fmu_build import builtin, native
from fmu_build.__main__ import main
from model.interface import EHA_EVENT_INDICATORS, EHA_STATES
from tests.system import require

from .host import OK, Native, unpack

ROOT = Path(__file__).resolve().parents[2]
ALLOWED_LIBS = re.compile(r"^(linux-vdso\.so|libc\.so|libm\.so|/lib.*/ld-linux.*\.so|ld-linux)")


def test_binary_links_libc_and_libm_only(unpacked):
    import lief

    for name, folder in unpacked.items():
        so = folder / "binaries" / "linux64" / f"{name}.so"
        out = subprocess.run(["ldd", str(so)], capture_output=True, text=True, check=True).stdout
        libs = [line.split()[0] for line in out.splitlines() if line.strip()]
        assert libs and all(ALLOWED_LIBS.match(lib) for lib in libs), out
        elf = lief.ELF.parse(str(so))
        undefined = [s for s in elf.dynamic_symbols if s.is_function and s.shndx == 0]
        assert undefined and not any("Py" in s.name for s in undefined), [s.name for s in undefined]
        versions = {s.name: str(s.symbol_version.symbol_version_auxiliary) for s in undefined}
        assert all(v.startswith("GLIBC_") for v in versions.values()), versions
        names = {s.name for s in elf.exported_symbols}
        assert {"fmi2Instantiate", "fmi2DoStep", "fmi2SerializeFMUstate"} <= names
        assert not any(n.startswith(("model_", "fmu_log")) for n in names), "internal symbols leak"


def test_model_description_matches_the_python_fmu(native_fmus, python_fmus):
    for name in builtin.NAMES:
        nat = read_model_description(str(native_fmus[name]))
        py = read_model_description(str(python_fmus[name]))
        assert nat.modelName == py.modelName == name
        for attr in ("startTime", "stopTime", "stepSize", "tolerance"):
            assert getattr(nat.defaultExperiment, attr) == getattr(py.defaultExperiment, attr)

        def table(md):
            return [(v.name, v.valueReference, v.type, v.causality, v.variability, v.initial, v.unit,
                     v.start, v.min, v.max) for v in md.modelVariables]

        # the native plant adds Model Exchange: der(x) of each state, then the event indicators
        extra = table(nat)[len(py.modelVariables):]
        assert table(nat)[:len(py.modelVariables)] == table(py)
        me = [f"der({s})" for s in EHA_STATES] + list(EHA_EVENT_INDICATORS)
        assert [v[0] for v in extra] == (me if name == "EHA" else [])
        assert [u.variable.name for u in nat.outputs] == [u.variable.name for u in py.outputs]
        assert nat.coSimulation.canGetAndSetFMUstate and nat.coSimulation.canSerializeFMUstate
        assert {c.name for c in nat.logCategories} == {"logStatusError", "logStatusDiscard",
                                                  "logStatusWarning", "logAll"}


def test_validate_fmu_and_archive_layout(native_fmus):
    for name, fmu in native_fmus.items():
        assert validate_fmu(str(fmu)) == [], name
        with zipfile.ZipFile(fmu) as zf:
            files = set(zf.namelist())
        kind = "eha_plant.c" if name == "EHA" else "qft_controller.c"
        assert {f"binaries/linux64/{name}.so", "sources/fmi2_layer.c", "sources/fmu_core.c",
                "sources/fmu_core.h", f"sources/{kind}", "sources/model_data.h", "sources/model.h",
                "sources/fmi2Functions.h"} <= files
        md = read_model_description(str(fmu))
        listed = md.buildConfigurations[0].sourceFileSets[0].sourceFiles
        assert sorted(listed) == sorted(["fmi2_layer.c", "fmu_core.c", kind])


def _simulate(fmu, **kw):
    return simulate_fmu(str(fmu), stop_time=kw.pop("stop_time", 3.0), step_size=1e-3,
                        output_interval=1e-3, **kw)


def _eha_input():
    t = np.arange(0.0, 3.0005, 1e-3)
    u = np.where((t % 1.0) < 0.5, 4.0, -12.0)  # square wave through saturation
    K = np.minimum(t / 2.0, 1.0) * 2.4e-11
    sig = np.zeros(len(t), dtype=[("time", float), ("u", float), ("K_i", float), ("F_ext", float)])
    sig["time"], sig["u"], sig["K_i"], sig["F_ext"] = t, u, K, np.where(t > 1.5, 2e3, 0.0)
    return sig


def test_native_fmu_in_fmpy_gives_the_python_fmus_results(native_fmus, python_fmus):
    """In fmpy the native EHA gives the pythonfmu EHA's outputs to the bit (the plant
    differential test's claim, here through a host): position, pressures, quadrant and
    cavitation flag; the second run, with the other makeup law and no load mass,
    visits all four quadrants and cavitates."""
    sig = _eha_input()
    outs = ["x_p", "p_a", "p_b", "quadrant", "cavitation"]
    for start, quadrants, cavitates in (({}, 2, False),
                                        ({"makeup": 1, "p_hys": 0.0, "m_L": 0.0, "x_p0": 0.01}, 4, True)):
        nat = _simulate(native_fmus["EHA"], input=sig, output=outs, start_values=start)
        py = _simulate(python_fmus["EHA"], input=sig, output=outs, start_values=start)
        for v in outs:
            assert np.array_equal(nat[v], py[v]), (start, v)
        assert len(set(py["quadrant"])) >= quadrants and bool(np.any(py["cavitation"])) == cavitates, start
    t = np.arange(0.0, 3.0005, 1e-3)
    ref = np.zeros(len(t), dtype=[("time", float), ("r", float), ("y", float)])
    ref["time"], ref["r"], ref["y"] = t, np.where(t > 0.2, 0.1, 0.0), 0.05 * np.sin(t)
    for name in ("QFT_N", "QFT_FTC"):
        nat = _simulate(native_fmus[name], input=ref, output=["u", "r_f", "e"])
        py = _simulate(python_fmus[name], input=ref, output=["u", "r_f", "e"])
        for v in ("u", "r_f", "e"):
            assert np.max(np.abs(nat[v] - py[v])) <= 1e-12 * np.max(np.abs(py[v]))


def test_sources_compile_again_with_fmpys_helper(native_fmus, tmp_path):
    from fmpy.build import build_platform_binary

    require("cmake", "cmake", "fmpy's build helper")
    require("cc", "gcc", "the system compiler cmake finds")
    sig = _eha_input()
    for name in ("EHA", "QFT_FTC"):
        folder = unpack(native_fmus[name], tmp_path / name)
        shutil.rmtree(folder / "binaries")
        build_dir = tmp_path / f"build_{name}"
        build_dir.mkdir()
        build_platform_binary(folder, build_dir=build_dir)
        assert (folder / "binaries" / "linux64" / f"{name}.so").is_file()
        inst = Native(folder)
        try:
            assert inst.init(u=1.0) == OK if name == "EHA" else inst.init(r=0.1) == OK
            for k in range(100):
                assert inst.step(k * 1e-3, 1e-3) == OK
        finally:
            inst.free()
    again = _simulate(tmp_path / "EHA", input=sig, output=["x_p"])
    orig = _simulate(native_fmus["EHA"], input=sig, output=["x_p"])
    assert np.max(np.abs(again["x_p"] - orig["x_p"])) <= 1e-9


def test_builtin_cache_and_backends(native_cache, native_fmus):
    assert builtin.BACKENDS == ("python", "native")
    again = builtin.fmu_path("EHA", cache_dir=native_cache, backend="native")
    assert again == native_fmus["EHA"]
    assert builtin.fmu_path("EHA", cache_dir=native_cache) != again  # the python one
    assert native.source_key("EHA", "plant") != native.source_key("EHA", "plant", sanitize=True)
    with pytest.raises(ValueError, match="unknown FMU backend 'rust'"):
        builtin.fmu_path("EHA", cache_dir=native_cache, backend="rust")


def test_no_compiler_is_one_clear_line(monkeypatch, tmp_path, capsys):
    from fmu_build.native import toolchain

    monkeypatch.setenv("PATH", str(tmp_path))
    monkeypatch.delenv("CC", raising=False)
    monkeypatch.setattr(toolchain, "zig_command", lambda: None)
    with pytest.raises(native.NativeBuildError, match="no C compiler found.*install"):
        native.find_compiler()
    assert main(["--backend", "native", "--out", str(tmp_path / "out")]) == 2
    err = capsys.readouterr().err
    assert err.count("\n") == 1 and "apt-get install gcc" in err
    monkeypatch.setenv("CC", "no-such-cc")
    with pytest.raises(native.NativeBuildError, match="CC='no-such-cc'"):
        native.find_compiler()


def _cli(*args):
    env = {**os.environ, "EHA_FMU_CACHE": os.environ.get("EHA_FMU_CACHE", "")}
    return subprocess.run([sys.executable, "-m", "fmu_build", *args], capture_output=True, text=True,
                          cwd=ROOT, env=env, timeout=300)


def test_cli_user_errors_are_one_line(tmp_path):
    bad = tmp_path / "bad.toml"
    bad.write_text("name = 'X'\n[G]\nnum = 'nope'\n")
    afile = tmp_path / "a_file"
    afile.write_text("")
    for args in (["--backend", "native", "--out", "/proc/x"],
                 ["--out", "/proc/x"],
                 ["--backend", "native", "--out", str(afile)],
                 ["cross-check", "--out", str(afile / "sub")],
                 ["controller", str(bad), "--backend", "native", "--out", str(tmp_path)],
                 ["controller", str(tmp_path / "missing.toml"), "--backend", "native"],
                 ["--backend", "fortran"],
                 ["controller"]):
        res = _cli(*args)
        assert res.returncode == 2, (args, res.stderr)
        assert res.stderr.count("\n") == 1 and "Traceback" not in res.stderr, (args, res.stderr)
    help_text = _cli("--help").stdout
    for word in ("controller", "cross-check", "env", "--backend", "native", "--out", "examples:"):
        assert word in help_text


def test_cli_builds_a_users_design_natively(tmp_path):
    design = tmp_path / "my_pi.toml"
    design.write_text('name = "MY_PI"\nTs = 0.001\nu_max = 10.0\n[G]\nnum = [40.0, 200.0]\nden = [1.0, 0.0]\n'
                      '[F]\nnum = [1.0]\nden = [0.2, 1.0]\n')
    res = _cli("controller", str(design), "--backend", "native", "--out", str(tmp_path / "out"))
    assert res.returncode == 0, res.stderr
    fmu = tmp_path / "out" / "MY_PI.fmu"
    assert validate_fmu(str(fmu)) == []
    out = _simulate(fmu, start_values={"r": 0.1}, stop_time=0.5, output=["u"])
    assert out["u"][-1] != 0.0


@pytest.mark.slow
def test_sanitizer_build_runs_clean(tmp_path):
    """The ASan+UBSan variant through the calling sequence, bad calls and FMU state,
    in a host process with the ASan runtime preloaded: no report."""
    require("gcc", "gcc", "the AddressSanitizer build and its libasan runtime")
    runtime = native.sanitizer_runtime()
    folders = {}
    for name in ("EHA", "QFT_FTC"):
        fmu = native.build_builtin(name, tmp_path / "fmus", sanitize=True)
        folders[name] = unpack(fmu, tmp_path / name)
    script = tmp_path / "drive.py"
    script.write_text(_SANITIZE_DRIVER)
    env = {**os.environ, "LD_PRELOAD": str(runtime), "ASAN_OPTIONS": "detect_leaks=0",
           "PYTHONPATH": str(ROOT)}
    res = subprocess.run([sys.executable, str(script), str(folders["EHA"]), str(folders["QFT_FTC"])],
                         capture_output=True, text=True, env=env, timeout=600, cwd=ROOT)
    assert res.returncode == 0, res.stderr[-3000:]
    assert "AddressSanitizer" not in res.stderr and "runtime error" not in res.stderr, res.stderr[-3000:]
    assert "driven" in res.stdout


_SANITIZE_DRIVER = '''
import ctypes as C, math, sys
from tests.native.host import Native, OK, ERROR
for folder in sys.argv[1:]:
    f = Native(folder)
    ins = "u" if "EHA" in folder else "r"
    f.step(0.0, 1e-3); f.get_typed("Real", [0]); f.set_typed("Real", [9999], [1.0])
    assert f.init(**{ins: 1.0}) == OK
    for k in range(200):
        assert f.step(k * 1e-3, 1e-3) == OK
    f.set_typed("Real", [0], [math.nan]); f.set_typed("Integer", [0], [1]); f.step(5.0, 1e-3)
    s, st = f.get_state(); s, data = f.serialize(st)
    for cut in (0, 7, 20, len(data) - 1):
        f.deserialize(data[:cut])
    for pos in range(0, len(data), 7):
        f.deserialize(data[:pos] + bytes([data[pos] ^ 0xFF]) + data[pos + 1:])
    s, st2 = f.deserialize(data); assert s == OK and f.set_state(st2) == OK
    f.free_state(st); f.free_state(st2)
    cats = (C.c_char_p * 2)(b"logAll", None)
    f("SetDebugLogging", 1, C.c_size_t(2), cats)
    f("Terminate"); f("Reset"); f.free()
    g = Native(folder); g.free()
print("driven")
'''
