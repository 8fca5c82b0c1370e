"""The FMI 3.0 native FMUs against the FMI 2.0 ones: same interface, bit-identical runs.

Both come from the same core and model files (``fmu_build/native/c``) and the same
model description writer; only the adapter differs. fmpy drives them (``FMU2Slave``,
``FMU3Slave``), so these are also the checks an outside FMI 3.0 importer would make.
"""
from __future__ import annotations

import subprocess
import sys
import zipfile

import numpy as np
import pytest
from fmpy import extract, read_model_description
from fmpy.fmi2 import FMU2Slave
from fmpy.fmi3 import FMU3Slave
from fmpy.validation import validate_fmu

from fmu_build.builtin import NAMES, fmu_path

pytestmark = pytest.mark.filterwarnings("ignore::DeprecationWarning")

#: x_p(1 s) for u = 1 V from rest (the value every outside host reproduced).
X_P_REFERENCE = 0.0123126288


@pytest.fixture(scope="module")
def fmi3_fmus(native_cache) -> dict:
    return {name: fmu_path(name, cache_dir=native_cache, backend="native", fmi_version=3) for name in NAMES}


def test_fmi3_fmus_validate_with_fmpy(fmi3_fmus):
    for name, fmu in fmi3_fmus.items():
        assert validate_fmu(str(fmu)) == [], name
        with zipfile.ZipFile(fmu) as zf:
            files = set(zf.namelist())
        kind = "eha_plant.c" if name == "EHA" else "qft_controller.c"
        assert {f"binaries/x86_64-linux/{name}.so", "sources/buildDescription.xml", "sources/fmi3_layer.c",
                "sources/fmu_core.c", f"sources/{kind}", "sources/fmi3Functions.h"} <= files
        assert not any(f.startswith("binaries/linux64") for f in files)
        md = read_model_description(str(fmu))
        assert md.fmiVersion == "3.0"
        listed = md.buildConfigurations[0].sourceFileSets[0].sourceFiles
        assert sorted(listed) == sorted(["fmi3_layer.c", "fmu_core.c", kind])


def _table(md):
    kinds = {"Float64": "Real", "Int32": "Integer", "Real": "Real", "Integer": "Integer", "Boolean": "Boolean"}
    return [(v.name, v.valueReference, kinds[v.type], v.causality, v.variability, v.initial, v.unit,
             None if v.start is None else float(v.start), v.min, v.max, v.nominal)
            for v in md.modelVariables if v.causality != "independent"]


def test_fmi3_interface_is_the_fmi2_one(fmi3_fmus, native_fmus):
    for name in NAMES:
        md2 = read_model_description(str(native_fmus[name]))
        md3 = read_model_description(str(fmi3_fmus[name]))
        assert _table(md3) == _table(md2), name
        time = [v for v in md3.modelVariables if v.causality == "independent"]
        assert [(v.name, v.valueReference, v.unit) for v in time] == [("time", len(md2.modelVariables), "s")]
        assert [u.variable.name for u in md3.outputs] == [u.variable.name for u in md2.outputs]
        assert ([sorted(d.name for d in u.dependencies) for u in md3.outputs]
                == [sorted(d.name for d in u.dependencies) for u in md2.outputs])
        assert [u.variable.name for u in md3.initialUnknowns] == [u.variable.name for u in md2.initialUnknowns]
        assert md3.coSimulation.canGetAndSetFMUstate and md3.coSimulation.canSerializeFMUstate
        de2, de3 = md2.defaultExperiment, md3.defaultExperiment
        assert (de3.startTime, de3.stopTime, de3.stepSize, de3.tolerance) == (
            de2.startTime, de2.stopTime, de2.stepSize, de2.tolerance)


class _Unit:
    """One FMU instance through fmpy, FMI 2.0 or 3.0, with the same calls."""

    def __init__(self, fmu, name):
        self.md = read_model_description(str(fmu))
        self.v3 = self.md.fmiVersion == "3.0"
        self.vr = {v.name: v.valueReference for v in self.md.modelVariables}
        cls = FMU3Slave if self.v3 else FMU2Slave
        self.s = cls(guid=self.md.guid, unzipDirectory=extract(str(fmu)),
                     modelIdentifier=self.md.coSimulation.modelIdentifier, instanceName=name)
        self.s.instantiate()
        if self.v3:
            self.s.enterInitializationMode(startTime=0.0)
        else:
            self.s.setupExperiment(startTime=0.0)
            self.s.enterInitializationMode()

    def set(self, **values):
        vrs, xs = [self.vr[k] for k in values], list(values.values())
        (self.s.setFloat64 if self.v3 else self.s.setReal)(vrs, xs)

    def get(self, *names):
        vrs = [self.vr[k] for k in names]
        return (self.s.getFloat64 if self.v3 else self.s.getReal)(vrs)

    def step(self, t, h):
        self.s.doStep(t, h)

    def close(self):
        self.s.terminate()
        self.s.freeInstance()


def _reals(md):
    return [v.name for v in md.modelVariables if v.type in ("Real", "Float64") and v.causality == "output"]


def _open_loop(fmu):
    p = _Unit(fmu, "plant")
    p.set(u=1.0)
    p.s.exitInitializationMode()
    names = _reals(p.md)
    rows = [p.get(*names)]
    for i in range(1000):
        p.step(i * 1e-3, 1e-3)
        rows.append(p.get(*names))
    p.close()
    return np.array(rows), names


def test_reference_case_bit_identical_to_fmi2(fmi3_fmus, native_fmus):
    r2, names = _open_loop(native_fmus["EHA"])
    r3, names3 = _open_loop(fmi3_fmus["EHA"])
    assert names3 == names
    assert r3.tobytes() == r2.tobytes()
    assert r3[-1][names.index("x_p")] == pytest.approx(X_P_REFERENCE, abs=1e-10)


def _fig10_loop(ctrl_fmu, plant_fmu, t_end=25.0, h=1e-3):
    """The Fig 10 loop: QFT_FTC on the EHA, 300 kg against 130 kN/m, 100 mm square wave
    (period 40 s), K_i ramped from 0 to 2.4e-11 over 60 s; Gauss-Seidel, controller first."""
    c, p = _Unit(ctrl_fmu, "ctrl"), _Unit(plant_fmu, "plant")
    p.set(m_L=300.0, k=130e3)
    c.set(Ts=h)
    c.s.exitInitializationMode()
    p.s.exitInitializationMode()
    out = []
    for i in range(int(round(t_end / h))):
        t = i * h
        r = 0.10 if (t % 40.0) < 20.0 else 0.0
        (x_p,) = p.get("x_p")
        c.set(r=r, y=x_p)
        c.step(t, h)
        (u,) = c.get("u")
        p.set(u=u, K_i=2.4e-11 * min(t / 60.0, 1.0))
        p.step(t, h)
        out.append(p.get("x_p", "p_a", "p_b", "Q_l") + [u])
    c.close()
    p.close()
    return np.array(out)


def test_fig10_loop_bit_identical_to_fmi2(fmi3_fmus, native_fmus):
    a = _fig10_loop(native_fmus["QFT_FTC"], native_fmus["EHA"])
    b = _fig10_loop(fmi3_fmus["QFT_FTC"], fmi3_fmus["EHA"])
    assert b.tobytes() == a.tobytes()
    assert abs(a[19998, 0] - 0.10) < 1e-3  # x_p(20 s): at the 100 mm step, under the ramping leak


def test_fmi3_state_serialized_into_a_fresh_instance(fmi3_fmus):
    a = _Unit(fmi3_fmus["EHA"], "a")
    a.set(u=2.0)
    a.s.exitInitializationMode()
    for i in range(200):
        a.step(i * 1e-3, 1e-3)
    blob = a.s.serializeFMUState(a.s.getFMUState())
    b = _Unit(fmi3_fmus["EHA"], "b")
    b.s.exitInitializationMode()
    b.s.setFMUState(b.s.deserializeFMUState(blob))
    assert b.get("x_p", "p_a", "time") == a.get("x_p", "p_a", "time")
    for i in range(200, 400):
        a.step(i * 1e-3, 1e-3)
        b.step(i * 1e-3, 1e-3)
    assert b.get("x_p", "v_p", "p_a", "p_b", "time") == a.get("x_p", "v_p", "p_a", "p_b", "time")
    assert a.get("time") == [pytest.approx(0.4, abs=1e-12)]
    corrupt = bytearray(blob)
    corrupt[len(corrupt) // 2] ^= 0x55
    with pytest.raises(Exception, match="3|Error"):
        b.s.deserializeFMUState(bytes(corrupt))
    a.close()
    b.close()


def _cli(*args):
    return subprocess.run([sys.executable, "-m", "fmu_build", *args], capture_output=True, text=True, timeout=600)


DESIGN = """
name = "MyP3"
description = "P test design"
Ts = 2e-3
u_max = 5.0

[G]
gain = 5000.0
zeros = []
poles = [-50.0]

[F]
num = [1.0]
den = [0.5, 1.0]
"""


def test_cli_builds_fmi3_all_and_a_user_design(tmp_path, native_fmus):
    out3, out2 = tmp_path / "fmi3", tmp_path / "fmi2"
    proc = _cli("--backend", "native", "--fmi-version", "3", "--out", str(out3))
    assert proc.returncode == 0, proc.stderr
    for name in NAMES:
        assert validate_fmu(str(out3 / f"{name}.fmu")) == [], name
        assert read_model_description(str(out3 / f"{name}.fmu")).fmiVersion == "3.0"
    assert not (out3 / "OspSystemStructure.xml").exists()  # libcosim imports FMI 2.0 only
    design = tmp_path / "design.toml"
    design.write_text(DESIGN)
    for version, out in (("3", out3), ("2", out2)):
        proc = _cli("controller", str(design), "--backend", "native", "--fmi-version", version, "--out", str(out))
        assert proc.returncode == 0, proc.stderr
    assert validate_fmu(str(out3 / "MyP3.fmu")) == []
    loops = [_fig10_loop(out / "MyP3.fmu", native_fmus["EHA"], t_end=0.5, h=2e-3) for out in (out2, out3)]
    assert loops[0].tobytes() == loops[1].tobytes()


def test_cli_fmi3_needs_the_native_backend(tmp_path):
    proc = _cli("--fmi-version", "3", "--out", str(tmp_path))
    assert proc.returncode == 2
    assert proc.stderr.count("\n") == 1 and "--backend native" in proc.stderr
