"""External importers: OSP libcosim (closed loop from OspSystemStructure.xml, both
backends), the C host through the FMI 2.0 C API with the pythonfmu FMUs (the native ones:
test_native_hosts.py), and the FMI cross-check layout."""
from __future__ import annotations

import subprocess

import pytest

from fmu_build.env import host_environment, host_requirements

from .conftest import SANITIZED
from .hosts import case, compile_host, extract, parse_output, reference
from .subproc import run_child

OSP_CHILD = r'''
import json, sys
from pathlib import Path
from libcosimpy.CosimLogging import CosimLogLevel, log_output_level
from libcosimpy.CosimExecution import CosimExecution
from libcosimpy.CosimObserver import CosimObserver
from fmu_build.__main__ import main

out, backend = Path(sys.argv[1]), sys.argv[2]
assert main(["--backend", backend, "--out", str(out)]) == 0  # python -m fmu_build --backend B --out DIR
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
def test_libcosim_closed_loop(tmp_path, backend):
    """EHA + QFT_FTC in libcosim (Jacobi, 1 ms): x_p within 100 mm +- 0.5 mm at 15 s."""
    if backend == SANITIZED:
        pytest.skip("python -m fmu_build builds no sanitized FMUs")
    rc, res, err = run_child(f"import sys; sys.argv = ['x', {str(tmp_path)!r}, {backend!r}]\n" + OSP_CHILD,
                             timeout=300)
    assert rc == 0 and res is not None, err[-3000:]
    t, x = res["t"], res["x"]
    assert abs(t[-1] * 1e-9 - 15.0) < 2e-3
    assert abs(x[-1] - 0.100) < 0.5e-3
    assert max(x) < 0.1 + 0.02  # a step response, not an oscillation that ends near 0.1
    assert x[len(x) // 15] > 0.02  # and it moved within the first second


@pytest.mark.slow
def test_c_host_matches_python(python_fmus, tmp_path):
    """A C program (dlopen, FMI 2.0 C API) steps the pythonfmu EHA 1 s at u = 2 V with
    LD_PRELOAD of libpython and PYTHONHOME: x_p equals the fmpy run bit for bit."""
    req = host_requirements()
    assert req["shared"], "this Python has no shared libpython; see python -m fmu_build env"
    exe = compile_host(tmp_path)
    c = case("EHA", python_fmus["EHA"])
    folder = extract(python_fmus["EHA"], tmp_path / "EHA")
    x_py = reference(c, python_fmus["EHA"])
    env = dict(host_environment(), PATH="/usr/bin:/bin")
    proc = subprocess.run([str(exe), *c.host_args(folder / "binaries" / "linux64" / "EHA.so",
                                                  (folder / "resources").as_uri())],
                          env=env, cwd=tmp_path, capture_output=True, text=True, timeout=120)
    assert proc.returncode == 0, proc.stderr[-2000:]
    x_c = parse_output(proc.stdout)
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
