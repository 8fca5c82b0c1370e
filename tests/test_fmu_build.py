"""fmu_build: the cache of fmu_path, the command line, design files, the env text."""
from __future__ import annotations

import os
import subprocess
import sys
from pathlib import Path

import pytest
from fmpy.validation import validate_fmu

from fmu_build import assemble
from fmu_build.builtin import NAMES, fmu_path
from tests.compliance.fmi_host import OK, Slave

ROOT = Path(__file__).resolve().parents[1]


def _cli(*args, cwd=ROOT):
    env = dict(os.environ, PYTHONPATH=str(ROOT))
    return subprocess.run([sys.executable, "-m", "fmu_build", *args], cwd=cwd, env=env,
                          capture_output=True, text=True, timeout=300)


def test_fmu_path_unknown_name():
    with pytest.raises(ValueError, match=r"'PID'.*EHA, QFT_N, QFT_FTC"):
        fmu_path("PID")


def test_fmu_path_cache_and_env(tmp_path, monkeypatch):
    monkeypatch.setenv("EHA_FMU_CACHE", str(tmp_path / "env_cache"))
    p = fmu_path("QFT_N")
    assert p.is_file() and p.is_relative_to(tmp_path / "env_cache") and p.name == "QFT_N.fmu"
    mtime = p.stat().st_mtime_ns
    assert fmu_path("QFT_N") == p and p.stat().st_mtime_ns == mtime  # cached, not rebuilt
    assert fmu_path("QFT_N", cache_dir=tmp_path / "other").parent.parent == tmp_path / "other"


def test_source_change_rebuilds(tmp_path, monkeypatch):
    before = fmu_path("EHA", tmp_path)
    changed = tmp_path / "plant.py"
    name, src = assemble.RUNTIME_MODULES["model.plant"]
    changed.write_text(src.read_text() + "\n# changed\n")
    monkeypatch.setitem(assemble.RUNTIME_MODULES, "model.plant", (name, changed))
    after = fmu_path("EHA", tmp_path)
    assert after != before and after.is_file() and before.is_file()
    assert validate_fmu(str(after)) == []


def test_concurrent_builds(tmp_path):
    """Two processes building the same FMU at once: both get a valid, complete file."""
    code = ("import sys; from fmu_build.builtin import fmu_path; "
            "print(fmu_path('QFT_FTC', sys.argv[1]))")
    env = dict(os.environ, PYTHONPATH=str(ROOT))
    procs = [subprocess.Popen([sys.executable, "-c", code, str(tmp_path)], cwd=ROOT, env=env,
                              stdout=subprocess.PIPE, text=True) for _ in range(2)]
    paths = {p.communicate(timeout=300)[0].strip() for p in procs}
    assert all(p.returncode == 0 for p in procs) and len(paths) == 1
    assert validate_fmu(paths.pop()) == []
    assert not list(tmp_path.rglob("*.tmp.fmu"))  # no temporary files left behind


def test_cli_builds_all(tmp_path):
    proc = _cli("--out", str(tmp_path))
    assert proc.returncode == 0, proc.stderr
    for name in NAMES:
        assert validate_fmu(str(tmp_path / f"{name}.fmu")) == []
    xml = (tmp_path / "OspSystemStructure.xml").read_text()
    assert 'source="EHA.fmu"' in xml and 'variable="r"' in xml


PI_TOML = """
name = "MyP"
description = "P test design"
Ts = 2e-3
u_max = 5.0

[G]                 # 100 / (s/50 + 1): proportional with a roll-off
gain = 5000.0
zeros = []
poles = [-50.0]

[F]
num = [1.0]
den = [0.5, 1.0]
"""

DISCRETE_TOML = """
name = "MyLag"
discrete = true
Ts = 0.01

[G]
num = [0.5, 0.0]
den = [1.0, -0.5]
"""


def test_cli_controller_from_toml(tmp_path):
    design = tmp_path / "my_design.toml"
    design.write_text(PI_TOML)
    proc = _cli("controller", str(design), "--out", str(tmp_path))
    assert proc.returncode == 0, proc.stderr
    fmu = tmp_path / "MyP.fmu"
    assert validate_fmu(str(fmu)) == []
    # The design closes the loop around the plant FMU: type 1 at k = 0, no steady error.
    plant, ctrl = Slave(fmu_path("EHA", tmp_path / "cache")), Slave(fmu)
    assert plant.init(k=0.0) == OK and ctrl.init() == OK
    assert ctrl.get("Ts") == 2e-3 and ctrl.get("u_max") == 5.0
    ctrl.set(r=0.05)
    t, h = 0.0, 2e-3
    for _ in range(5000):
        ctrl.set(y=plant.get("x_p"))
        assert ctrl.step(t, h) == OK
        plant.set(u=ctrl.get("u"))
        assert plant.step(t, h) == OK
        t += h
    assert abs(plant.get("x_p") - 0.05) < 1e-4
    plant.free(), ctrl.free()


def test_cli_discrete_controller_pins_Ts(tmp_path):
    design = tmp_path / "lag.toml"
    design.write_text(DISCRETE_TOML)
    assert _cli("controller", str(design), "--out", str(tmp_path)).returncode == 0
    s = Slave(tmp_path / "MyLag.fmu")
    assert s.init() == OK and s.get("Ts") == 0.01
    s.set(r=1.0, y=0.0)
    us = []
    for k in range(3):
        assert s.step(0.01 * k, 0.01) == OK
        us.append(s.get("u"))
    assert us == [0.5, 0.75, 0.875]  # u_k = 0.5 u_{k-1} + 0.5 e_k with e = 1
    s.free()
    s = Slave(tmp_path / "MyLag.fmu")
    assert s.init(Ts=1e-3) == OK and s.step(0.0, 1e-3) == 2
    assert "Ts = 0.001" in s.messages()[-1]
    s.free()


@pytest.mark.parametrize("text, key", [
    ('name = "A B"\n[G]\nnum=[1.0]\nden=[1.0]\n', "name"),
    ('name = "X"\n[G]\nnum=[1.0, 2.0]\nden=[1.0]\n', "proper"),
    ('name = "X"\n[G]\nnum=[1.0]\n', "den"),
    ('name = "X"\nTs = -1\n[G]\nnum=[1.0]\nden=[1.0]\n', "Ts"),
    ('name = "X"\n[G]\ngain = 1.0\npoles = ["-1+2j"]\n', "conjugate"),
    ('name = "X"\nfoo = 1\n[G]\nnum=[1.0]\nden=[1.0]\n', "foo"),
    ('name = "EHA"\n[G]\nnum=[1.0]\nden=[1.0]\n', "built-in"),
    ('name = "X"\n[G\n', "invalid TOML"),
])
def test_cli_controller_bad_design(tmp_path, text, key):
    design = tmp_path / "bad.toml"
    design.write_text(text)
    proc = _cli("controller", str(design), "--out", str(tmp_path))
    assert proc.returncode == 2
    lines = proc.stderr.strip().splitlines()
    assert len(lines) == 1 and key in lines[0] and "Traceback" not in proc.stderr


def test_cli_env():
    proc = _cli("env")
    assert proc.returncode == 0
    assert "LD_PRELOAD=" in proc.stdout and "PYTHONHOME=" in proc.stdout
    lib = proc.stdout.split("LD_PRELOAD=")[1].split()[0]
    assert Path(lib).is_file() and "libpython" in lib
