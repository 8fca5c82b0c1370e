"""The shipped sources/ link statically beside other FMUs through the function prefixes.

EHA's FMI 2.0 sources (``-DFMI2_FUNCTION_PREFIX=EHA_``) and QFT_N's FMI 3.0 sources
(``-DFMI3_FUNCTION_PREFIX=CTRL_``) are compiled to object files and linked into one
program (``tests/native/static_host.c``): a symbol either leaves unprefixed (the
core's, a model hook) would be defined twice and the link would fail. The program's
results equal those of the shared libraries, bit for bit.
"""
from __future__ import annotations

import subprocess
import zipfile
from pathlib import Path

import pytest
from fmpy import read_model_description

from fmu_build import native
from fmu_build.native.builder import COMMON_FLAGS, RELEASE_FLAGS

from .test_fmi3 import _open_loop, _Unit

HOST = Path(__file__).with_name("static_host.c")


@pytest.fixture(scope="module")
def fmi3_controller(native_cache):
    from fmu_build.builtin import fmu_path

    return fmu_path("QFT_N", cache_dir=native_cache, backend="native", fmi_version=3)


def _objects(fmu: Path, dest: Path, define: str) -> list[Path]:
    with zipfile.ZipFile(fmu) as zf:
        zf.extractall(dest)
    md = read_model_description(str(fmu))
    units = md.buildConfigurations[0].sourceFileSets[0].sourceFiles
    cc = native.find_compiler()
    out = []
    for name in units:
        obj = dest / (Path(name).stem + ".o")
        subprocess.run([*cc, *COMMON_FLAGS, *RELEASE_FLAGS, "-c", f"-D{define}", "-I", str(dest / "sources"),
                        str(dest / "sources" / name), "-o", str(obj)], check=True, capture_output=True)
        out.append(obj)
    return out


def test_two_fmus_link_into_one_program(native_fmus, fmi3_controller, tmp_path):
    objs = _objects(native_fmus["EHA"], tmp_path / "eha", "FMI2_FUNCTION_PREFIX=EHA_")
    objs += _objects(fmi3_controller, tmp_path / "ctrl", "FMI3_FUNCTION_PREFIX=CTRL_")
    exe = tmp_path / "static_host"
    cc = native.find_compiler()
    res = subprocess.run([*cc, *COMMON_FLAGS, "-O2", "-I", str(tmp_path / "eha" / "sources"), "-I",
                          str(tmp_path / "ctrl" / "sources"), str(HOST),
                          *map(str, objs), "-o", str(exe), "-lm"], capture_output=True, text=True)
    assert res.returncode == 0, res.stderr
    md_p = read_model_description(str(native_fmus["EHA"]))
    md_c = read_model_description(str(fmi3_controller))
    vp = {v.name: v.valueReference for v in md_p.modelVariables}
    vc = {v.name: v.valueReference for v in md_c.modelVariables}
    run = subprocess.run([str(exe), md_p.guid, str(vp["u"]), str(vp["x_p"]), md_c.guid, str(vc["r"]),
                          str(vc["y"]), str(vc["u"])], capture_output=True, text=True, env={}, timeout=60)
    assert run.returncode == 0, run.stderr
    got = dict(line.split() for line in run.stdout.splitlines())
    rows, names = _open_loop(native_fmus["EHA"])
    assert float(got["x_p"]) == rows[-1][names.index("x_p")]
    c = _Unit(fmi3_controller, "ctrl")
    c.s.exitInitializationMode()
    c.set(r=0.1, y=0.0)
    c.step(0.0, 1e-3)
    assert float(got["u"]) == c.get("u")[0]
    c.close()
