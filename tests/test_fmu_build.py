"""fmu_build: the cache of fmu_path, the command line, design files, the env text."""
from __future__ import annotations

import os
import re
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


# -- the interface tables -------------------------------------------------------------

def _interface(name):
    from fmu_build.interfaces import interface_of

    return interface_of(name)


def _start(v):
    return None if v.start is None else v.start


@pytest.mark.parametrize("name", NAMES)
def test_built_model_description_is_the_interface_table(name):
    from fmpy import read_model_description

    itf = _interface(name)
    md = read_model_description(str(fmu_path(name)))
    assert md.modelName == itf.model_name and md.description == itf.description
    de = itf.default_experiment
    assert (float(md.defaultExperiment.startTime), float(md.defaultExperiment.stopTime),
            float(md.defaultExperiment.stepSize), float(md.defaultExperiment.tolerance)) == (
        de.start_time, de.stop_time, de.step_size, de.tolerance)
    assert len(md.modelVariables) == len(itf.variables)
    for sv, v in zip(md.modelVariables, itf.by_reference):
        got = (sv.name, sv.valueReference, sv.type, sv.causality, sv.variability,
               sv.description, sv.unit)
        assert got == (v.name, v.value_reference, v.type, v.causality, v.variability,
                       v.description, v.unit)
        if v.initial is not None:  # (fmpy fills in FMI's default where none is written)
            assert sv.initial == v.initial, v.name
        conv = {"Real": float, "Integer": int, "Boolean": lambda x: x in (True, "true")}[v.type]
        assert (None if sv.start is None else conv(sv.start)) == _start(v), v.name
        for key in ("min", "max", "nominal"):
            want = getattr(v, key)
            have = getattr(sv, key)
            assert (None if have is None else float(have)) == (
                None if want is None else float(want)), (v.name, key)
    units = {u.name: u for u in md.unitDefinitions}
    assert set(units) == set(itf.unit_definitions)
    for uname, (kg, m, s_, A, rad, factor) in itf.unit_definitions.items():
        bu = units[uname].baseUnit
        assert (bu.kg, bu.m, bu.s, bu.A, bu.rad, bu.factor) == (kg, m, s_, A, rad, factor)
    index = {v.name: i for i, v in enumerate(itf.by_reference)}
    outs = [v for v in itf.by_reference if v.causality == "output"]
    assert [u.variable.name for u in md.outputs] == [v.name for v in outs]
    for u, v in zip(md.outputs, outs):
        assert [d.name for d in u.dependencies] == list(v.dependencies)
    for u in md.initialUnknowns:
        v = itf.by_reference[index[u.variable.name]]
        if v.initial_dependencies is None:
            assert u.dependencies is None or u.dependencies == []
        else:
            assert [d.name for d in u.dependencies] == list(v.initial_dependencies)


def test_litre_per_minute_factor_and_leakage_output():
    from model.interface import EHA, LPM, UNIT_DEFINITIONS

    assert UNIT_DEFINITIONS["L/min"] == (0, 3, -1, 0, 0, LPM) and LPM == 1e-3 / 60.0
    assert EHA.variable("Q_l").dependencies == ("K_i",)
    # descriptions cite no document outside the repository (the model page is docs/model.md)
    assert not re.search(r"\b[A-Z_]+\.md\b", " ".join(v.description for v in EHA.variables))


@pytest.mark.parametrize("name", NAMES)
def test_variables_keep_their_names_references_units_and_starts(name):
    """Every variable the FMUs had before the interface tables is unchanged."""
    import json

    before = json.loads((ROOT / "tests" / "data" / "fmu_variables_before.json").read_text())
    itf = _interface(name)
    for row in before[name]:
        v = itf.by_reference[row["valueReference"]]
        assert (v.name, v.type, v.causality, v.variability, v.unit) == (
            row["name"], row["type"], row["causality"], row["variability"], row["unit"])
        if row["start"] is None:
            assert v.start is None, v.name
        else:
            assert float(v.start) == float(row["start"]), v.name


def test_readme_variable_list_is_current():
    from fmu_build.interfaces import readme_variable_list

    text = (ROOT / "README.md").read_text()
    begin, end = "<!-- variables:begin -->\n", "<!-- variables:end -->"
    assert begin in text and end in text
    listed = text.split(begin, 1)[1].split(end, 1)[0]
    assert listed == readme_variable_list(), (
        "README section FMUs: put the output of python -m fmu_build.interfaces between "
        "the variables markers")


def test_runtime_modules_import_in_the_source_tree_and_start_at_the_table():
    """The slaves import as project modules; their values at instantiation are the starts."""
    from fmu_build.builtin import design_config
    from fmu_build.runtime.controller_slave import ControllerSlave
    from fmu_build.runtime.plant_slave import PlantSlave

    class QFT_N(ControllerSlave):
        MODEL_NAME = "QFT_N"
        DESIGN = design_config("QFT_N")

    for cls in (PlantSlave, QFT_N):
        slave = cls(instance_name="t")
        for v in slave.interface.variables:
            if v.start is not None:
                got = slave._get(v.type, [v.value_reference])[0]
                assert got == v.start, (cls.__name__, v.name)


_NO_COMPILE = """
import importlib._bootstrap_external as be, sys
compiled = []
real = be.SourceLoader.source_to_code
be.SourceLoader.source_to_code = lambda self, data, path, **kw: compiled.append(path) or real(self, data, path, **kw)
sys.dont_write_bytecode = True
sys.path.insert(0, sys.argv[1])
__import__(open(sys.argv[1] + "/slavemodule.txt").read().strip())
print([p for p in compiled if p.startswith(sys.argv[1])])
"""


@pytest.mark.parametrize("name", ["EHA", "QFT_FTC"])
def test_fmu_carries_checked_bytecode_of_its_python_files(tmp_path, name):
    """Beside every resources/**.py a hash-checked .pyc of this interpreter: an
    extraction imports the FMU's runtime without compiling a file; a changed source
    is compiled again (the check is by content, not file time)."""
    import importlib.util
    import zipfile

    with zipfile.ZipFile(fmu_path(name)) as z:
        names = set(z.namelist())
        sources = [n for n in names if n.startswith("resources/") and n.endswith(".py")]
        for n in sources:
            pyc = z.read(importlib.util.cache_from_source(n, optimization=""))
            assert int.from_bytes(pyc[4:8], "little") == 0b11, n  # hash-based, checked
            assert pyc[8:16] == importlib.util.source_hash(z.read(n)), n
        z.extractall(tmp_path)
    assert len(sources) >= 10
    res = str(tmp_path / "resources")
    run = lambda: subprocess.run([sys.executable, "-c", _NO_COMPILE, res], capture_output=True, text=True,  # noqa: E731
                                 check=True, cwd=tmp_path).stdout.strip()
    assert run() == "[]"
    module = tmp_path / "resources" / (tmp_path / "resources" / "slavemodule.txt").read_text().strip()
    script = module.with_suffix(".py")
    script.write_text(script.read_text() + "\n# changed\n")
    assert run() == repr([str(script)])


def test_packaging_refuses_imports_the_fmu_does_not_carry(tmp_path, monkeypatch):
    bad = tmp_path / "plant.py"
    bad.write_text("from cosim.master import simulate\n")
    monkeypatch.setitem(assemble.RUNTIME_MODULES, "model.plant", ("plant.py", bad))
    with pytest.raises(ValueError, match="cosim.master"):
        assemble.packaged_source("model.plant")
    text = assemble.packaged_source("fmu_build.runtime.plant_slave")
    assert "from .plant import EHAPlant" in text and "from model" not in text


def test_controller_Ts_minimum_is_what_the_fmu_accepts(tmp_path):
    """Ts declares min = TS_MIN (inclusive); the FMU accepts it and refuses below."""
    from fmpy import read_model_description

    from controllers.interface import TS_MIN

    path = fmu_path("QFT_FTC", tmp_path)
    ts = next(v for v in read_model_description(str(path)).modelVariables if v.name == "Ts")
    assert float(ts.min) == TS_MIN > 0.0
    for value, ok in ((TS_MIN, True), (0.0, False), (TS_MIN * 0.5, False), (-1e-3, False)):
        s = Slave(path)
        s.init(Ts=value)
        assert (s.step(0.0, 1e-8) == OK) is ok, value  # 10 samples at TS_MIN
        if not ok:
            assert f"parameter Ts = {value!r} must be >= {TS_MIN!r}" in s.messages()[-1]
        s.free()


def test_model_description_writer_declares_source_files_and_parses():
    """The native backend's call: <SourceFiles> inside <CoSimulation>, readable by fmpy."""
    import xml.etree.ElementTree as ET

    from fmu_build.model_description import model_description_xml
    from model.interface import EHA

    text = model_description_xml(EHA, "EHA", guid="{0}", generation_tool="test",
                                 capabilities={"canGetAndSetFMUstate": True},
                                 source_files=["eha.c", "fmi2.c"])
    root = ET.fromstring(text.encode())
    cs = root.find("CoSimulation")
    assert cs.get("modelIdentifier") == "EHA" and cs.get("canGetAndSetFMUstate") == "true"
    assert [f.get("name") for f in cs.find("SourceFiles")] == ["eha.c", "fmi2.c"]
    assert root.find("DefaultExperiment").get("tolerance") == str(EHA.default_experiment.tolerance)
    factor = root.find("UnitDefinitions/Unit[@name='L/min']/BaseUnit").get("factor")
    assert float(factor) == 1e-3 / 60.0


def test_plant_slave_input_checks_are_the_plants():
    """The plant slave stores an accepted input straight on the plant (its fast path):
    that is what ``EHAPlant.set_inputs`` does for exactly the values the slave accepts."""
    import math

    from fmu_build.runtime.plant_slave import PlantSlave
    from model.interface import EHA
    from model.params import NOMINAL
    from model.plant import EHAPlant

    slave = PlantSlave(instance_name="t")
    slave.setup_experiment(0.0)
    slave.enter_initialization_mode()
    slave.exit_initialization_mode()
    for name in EHA.names("input"):
        v = EHA.variable(name)
        lo = v.min
        tries = [0.0, 1.5, -1e-300, -2.0, math.inf, math.nan]
        if lo is not None:
            tries += [lo, math.nextafter(lo, -math.inf)]
        for value in tries:
            ref = EHAPlant(NOMINAL)
            try:
                ref.set_inputs(**{name: value})
                plant_ok = True
            except ValueError:
                plant_ok = False
            slave.set_real([v.value_reference], [value])
            slave_ok = name not in slave._bad
            assert slave_ok == plant_ok, (name, value)
            if plant_ok:
                got = getattr(slave.plant, name)
                assert got == getattr(ref, name) and type(got) is float, (name, value)
            slave._bad.clear()
