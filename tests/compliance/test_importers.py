"""External importers: OSP libcosim (closed loop from OspSystemStructure.xml), a C host
through the FMI 2.0 C API, and the FMI cross-check layout."""
from __future__ import annotations

import shutil
import subprocess
import zipfile
from pathlib import Path

import pytest

from fmu_build.env import host_environment, host_requirements

from .fmi_host import OK, Slave, uniform
from .subproc import run_child

HERE = Path(__file__).resolve().parent

OSP_CHILD = r'''
import json, sys
from pathlib import Path
from libcosimpy.CosimLogging import CosimLogLevel, log_output_level
from libcosimpy.CosimExecution import CosimExecution
from libcosimpy.CosimObserver import CosimObserver
from fmu_build.__main__ import main

out = Path(sys.argv[1])
assert main(["--out", str(out)]) == 0  # python -m fmu_build --out DIR
log_output_level(CosimLogLevel.WARNING)
ex = CosimExecution.from_osp_config_file(str(out / "OspSystemStructure.xml"))
obs = CosimObserver.create_time_series()
ex.add_observer(obs)
plant = ex.slave_index_from_instance_name("plant")
vr = {v.name.decode(): v.reference for v in ex.slave_variables(plant)}
from libcosimpy.CosimEnums import CosimVariableType
obs.start_time_series(plant, vr["x_p"], CosimVariableType.REAL)
ex.simulate_until(15 * 10**9)
times, steps, xs = obs.time_series_real_samples(plant, vr["x_p"], 1, 15001)
print(json.dumps({"t": list(times), "x": list(xs)}))
'''


@pytest.mark.slow
def test_libcosim_closed_loop(tmp_path):
    """EHA + QFT_FTC in libcosim (Jacobi, 1 ms): x_p within 100 mm +- 0.5 mm at 15 s."""
    rc, res, err = run_child(f"import sys; sys.argv = ['x', {str(tmp_path)!r}]\n" + OSP_CHILD,
                             timeout=300)
    assert rc == 0 and res is not None, err[-3000:]
    t, x = res["t"], res["x"]
    assert abs(t[-1] * 1e-9 - 15.0) < 2e-3
    assert abs(x[-1] - 0.100) < 0.5e-3
    assert max(x) < 0.1 + 0.02  # a step response, not an oscillation that ends near 0.1
    assert x[len(x) // 15] > 0.02  # and it moved within the first second


def _c_host(tmp_path) -> Path:
    cc = shutil.which("cc") or shutil.which("gcc")
    if cc is None:
        pytest.fail("no system C compiler (cc) found")
    exe = tmp_path / "fmi2_host"
    subprocess.run([cc, "-O1", "-o", str(exe), str(HERE / "fmi2_host.c"), "-ldl"], check=True)
    return exe


@pytest.mark.slow
def test_c_host_matches_python(fmus, tmp_path):
    """A C program (dlopen, FMI 2.0 C API) steps EHA 1 s at u = 2 V: x_p equals the fmpy run."""
    req = host_requirements()
    assert req["shared"], "this Python has no shared libpython; see python -m fmu_build env"
    exe = _c_host(tmp_path)
    folder = tmp_path / "EHA"
    with zipfile.ZipFile(fmus["EHA"]) as z:
        z.extractall(folder)
    s = Slave(fmus["EHA"])
    vr = {n: v.valueReference for n, v in s.vars.items()}
    assert s.init(u=2.0) == OK
    for t, h in uniform(1.0, 1e-3):
        assert s.step(t, h) == OK
    x_py = s.get("x_p")
    s.free()
    env = dict(host_environment(), PATH="/usr/bin:/bin")
    proc = subprocess.run([str(exe), str(folder / "binaries" / "linux64" / "EHA.so"),
                           (folder / "resources").as_uri(), s.md.guid, str(vr["u"]), "2.0",
                           str(vr["x_p"]), "0.001", "1000"],
                          env=env, cwd=tmp_path, capture_output=True, text=True, timeout=120)
    assert proc.returncode == 0, proc.stderr[-2000:]
    x_c = float(proc.stdout.strip().split("=")[1])
    assert x_c == x_py  # same code, same floating point: bit-identical
    assert x_c > 0.01


@pytest.mark.slow
def test_cross_check_layout(tmp_path):
    from fmpy.cross_check.validate_vendor_repo import validate_test_fmu

    from fmu_build.crosscheck import write_cross_check

    folders = write_cross_check(tmp_path)
    assert [f.name for f in folders] == ["EHA", "QFT_N", "QFT_FTC"]
    for f in folders:
        for suffix in (".fmu", "_in.csv", "_ref.csv", "_ref.opt"):
            assert (f / f"{f.name}{suffix}").is_file()
        assert (f / "ReadMe.md").is_file()
        assert validate_test_fmu(str(f)) == []
    ref = (folders[0] / "EHA_ref.csv").read_text().splitlines()
    assert len(ref) == 1002 and ref[0].startswith("time,")
