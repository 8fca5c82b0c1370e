"""modelDescription.xml of every built-in FMU: fmpy's validator and the gaps pythonfmu leaves."""
from __future__ import annotations

import zipfile
from xml.etree import ElementTree as ET

import pytest
from fmpy.validation import validate_fmu

from fmu_build.builtin import NAMES
from model.params import UNITS

from .conftest import is_native


def _xml(path):
    with zipfile.ZipFile(path) as z:
        return ET.fromstring(z.read("modelDescription.xml")), z.namelist()


@pytest.mark.parametrize("name", NAMES)
def test_validate_fmu_clean(fmus, name):
    assert validate_fmu(str(fmus[name])) == []


@pytest.mark.parametrize("name", NAMES)
def test_description_complete(fmus, backend, name):
    root, files = _xml(fmus[name])
    cs = root.find("CoSimulation").attrib
    assert cs["modelIdentifier"] == name
    assert cs["needsExecutionTool"] == "false"
    assert cs["canGetAndSetFMUstate"] == cs["canSerializeFMUstate"] == "true"
    assert cs["canHandleVariableCommunicationStepSize"] == "true"
    de = root.find("DefaultExperiment").attrib
    assert float(de["startTime"]) == 0.0 and float(de["stopTime"]) > 0 and float(de["stepSize"]) > 0
    units = {u.get("name") for u in root.find("UnitDefinitions")}
    variables = list(root.find("ModelVariables"))
    outputs, derivatives = [], []
    for i, sv in enumerate(variables, start=1):
        typ = sv[0]
        assert sv.get("description"), sv.get("name")
        assert sv.get("variability"), sv.get("name")
        if typ.tag == "Real":
            assert typ.get("unit") in units, sv.get("name")
        else:
            assert sv.get("variability") != "continuous", sv.get("name")
        if sv.get("causality") == "parameter":
            assert sv.get("variability") == "fixed" and sv.get("initial") == "exact"
        if sv.get("causality") == "output":
            outputs.append(i)
        if typ.get("derivative") is not None:
            derivatives.append(i)
    st = root.find("ModelStructure")
    assert [int(u.get("index")) for u in st.find("Outputs")] == outputs
    assert all(u.get("dependencies") is not None for u in st.find("Outputs"))
    # Model Exchange (the native plant): the derivatives are initial unknowns too.
    assert [int(u.get("index")) for u in st.find("InitialUnknowns")] == sorted(outputs + derivatives)
    if derivatives:
        assert [int(u.get("index")) for u in st.find("Derivatives")] == derivatives
        me = root.find("ModelExchange").attrib
        assert me["modelIdentifier"] == name and int(root.get("numberOfEventIndicators")) > 0
    if is_native(backend):
        # C sources for other platforms: <SourceFiles> lists exactly the .c files shipped.
        listed = {f.get("name") for f in root.find("CoSimulation").find("SourceFiles")}
        shipped = {f[len("sources/"):] for f in files if f.startswith("sources/")}
        assert listed == {f for f in shipped if f.endswith(".c")} and listed
        assert f"binaries/linux64/{name}.so" in files
        assert not [f for f in files if f.startswith("resources/")]  # no Python runtime
        categories = {c.get("name") for c in root.find("LogCategories")}
        assert {"logStatusError", "logStatusDiscard", "logStatusWarning", "logAll"} <= categories
    else:
        # The runtime rides in a package of its own, never as model/ or controllers/.
        tops = {f.split("/")[1] for f in files if f.startswith("resources/") and f.count("/") >= 2}
        assert not tops & {"model", "controllers"}
        assert any(t.startswith("eha_fmu_rt_") for t in tops)


def test_unique_identifiers_and_modules(fmus, backend):
    """Each FMU has its own GUID (and, pythonfmu, its own slave module name)."""
    guids, modules = set(), set()
    for name in NAMES:
        root, _ = _xml(fmus[name])
        guids.add(root.get("guid"))
        if not is_native(backend):
            with zipfile.ZipFile(fmus[name]) as z:
                modules.add(z.read("resources/slavemodule.txt").decode().strip())
    assert len(guids) == len(NAMES)
    assert is_native(backend) or len(modules) == len(NAMES)


def test_plant_interface(fmus):
    root, _ = _xml(fmus["EHA"])
    vs = {sv.get("name"): sv for sv in root.find("ModelVariables")}
    assert {n for n, v in vs.items() if v.get("causality") == "input"} == {"u", "K_i", "F_ext"}
    assert {n for n, v in vs.items() if v.get("causality") == "output"} == {
        "x_p", "v_p", "p_a", "p_b", "p_L", "omega_m", "Q_l", "Q_l_lpm", "quadrant", "cavitation"}
    params = {n for n, v in vs.items() if v.get("causality") == "parameter"}
    assert params == (set(UNITS) - {"K_i"}) | {"h_max"}
    for n in params - {"makeup", "h_max"}:
        assert vs[n][0].get("unit") == (UNITS[n] or "1")
    assert vs["makeup"][0].tag == "Integer" and vs["makeup"][0].get("max") == "1"
    assert vs["quadrant"][0].get("min") == "1" and vs["quadrant"][0].get("max") == "4"
    assert vs["Q_l_lpm"][0].get("unit") == "L/min"
    # Outputs are the state after the step; only the leakage flow passes K_i through.
    index = {sv.get("name"): i for i, sv in enumerate(root.find("ModelVariables"), start=1)}
    deps = {int(u.get("index")): u.get("dependencies")
            for u in root.find("ModelStructure").find("Outputs")}
    for n in ("x_p", "v_p", "p_a", "quadrant", "cavitation"):
        assert deps[index[n]] == ""
    assert deps[index["Q_l"]] == str(index["K_i"])


@pytest.mark.parametrize("name", ["QFT_N", "QFT_FTC"])
def test_controller_interface(fmus, name):
    root, _ = _xml(fmus[name])
    vs = {sv.get("name"): sv for sv in root.find("ModelVariables")}
    by = lambda c: {n for n, v in vs.items() if v.get("causality") == c}  # noqa: E731
    assert by("input") == {"r", "y"} and by("output") == {"u", "r_f", "e"}
    assert by("parameter") == {"Ts", "u_max", "r_init", "u_init"}
    assert float(vs["Ts"][0].get("start")) == 1e-3 and float(vs["u_max"][0].get("start")) == 10.0
    assert float(vs["r_init"][0].get("start")) == 0.0 and float(vs["u_init"][0].get("start")) == 0.0
    assert vs["u"][0].get("unit") == "V" and vs["r_f"][0].get("unit") == "m"
    assert all(vs[n].get("variability") == "discrete" for n in ("u", "r_f", "e"))
