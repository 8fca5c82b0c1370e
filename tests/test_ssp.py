"""Systems in and out: SSP export (schemas, libcosim, fmpy.ssp), SSP and OSP import."""
from __future__ import annotations

import json
import shutil
import subprocess
import sys
import zipfile
from pathlib import Path
from xml.etree import ElementTree as ET

import numpy as np
import pytest

from cosim.master import simulate
from cosim.run import main as run_main
from cosim.scenario import ScenarioError, load
from cosim.ssp import export_ssp, load_system
from cosim.ssp import main as ssp_main
from cosim.systems import NS

ROOT = Path(__file__).resolve().parents[1]
FIG10 = ROOT / "scenarios" / "fig10_ftc_leak.toml"
#: Fig 10 shortened, with a 4 s square wave, so the reference switches and the leak ramps.
SHORT = {"experiment.stop_time": 6.0, "signal.ref.period": 4.0, "signal.leak.t_end": 6.0}

LIBCOSIM_CHILD = r'''
import json, sys
from libcosimpy.CosimLogging import CosimLogLevel, log_output_level
from libcosimpy.CosimExecution import CosimExecution
from libcosimpy.CosimObserver import CosimObserver
from libcosimpy.CosimEnums import CosimVariableType
log_output_level(CosimLogLevel.WARNING)
ex = CosimExecution.from_ssp_file(sys.argv[1])
obs = CosimObserver.create_time_series()
ex.add_observer(obs)
plant = ex.slave_index_from_instance_name("plant")
vr = {v.name.decode(): v.reference for v in ex.slave_variables(plant)}
obs.start_time_series(plant, vr["x_p"], CosimVariableType.REAL)
stop = float(sys.argv[2])
ok = ex.simulate_until(int(round(stop * 1e9)))
times, steps, xs = obs.time_series_real_samples(plant, vr["x_p"], 1, int(round(stop * 1e3)) + 1)
print(json.dumps({"ok": bool(ok), "t": [t * 1e-9 for t in times], "x": list(xs)}))
'''


@pytest.fixture(scope="module")
def fig10_ssp(tmp_path_factory):
    """Fig 10 (short) with native FMUs: what any tool without Python can run."""
    return export_ssp(FIG10, tmp_path_factory.mktemp("ssp") / "fig10.ssp", SHORT, backend="native")


@pytest.fixture(scope="module")
def fig10_toml_run():
    return simulate(load(FIG10, SHORT, backend="native"))


def _schema(name: str):
    import fmpy
    from lxml import etree

    path = Path(fmpy.__file__).parent / "ssp" / "schema" / name
    return etree.XMLSchema(etree.parse(str(path)))


def test_export_validates_against_the_ssp_schemas(fig10_ssp):
    """SystemStructure.ssd and every .ssv validate against the SSP 1.0 XSDs fmpy ships."""
    from lxml import etree

    with zipfile.ZipFile(fig10_ssp) as z:
        names = z.namelist()
        ssd = etree.fromstring(z.read("SystemStructure.ssd"))
        ssvs = [etree.fromstring(z.read(n)) for n in names if n.endswith(".ssv")]
    assert {"resources/EHA.fmu", "resources/QFT_FTC.fmu", "resources/signals.fmu",
            "resources/plant.ssv", "resources/ctrl.ssv"} <= set(names)
    schema = _schema("SystemStructureDescription.xsd")
    assert schema.validate(ssd), schema.error_log
    ssv_schema = _schema("SystemStructureParameterValues.xsd")
    for doc in ssvs:
        assert ssv_schema.validate(doc), ssv_schema.error_log


def test_export_carries_parameters_units_connections_and_the_experiment(fig10_ssp):
    with zipfile.ZipFile(fig10_ssp) as z:
        ssd = ET.fromstring(z.read("SystemStructure.ssd"))
        plant = ET.fromstring(z.read("resources/plant.ssv"))
    values = {p.get("name"): float(p.find("ssv:Real", NS).get("value"))
              for p in plant.findall("ssv:Parameters/ssv:Parameter", NS)}
    assert values == {"m_L": 300.0, "k": 130e3}
    conns = {(c.get("startElement"), c.get("startConnector"), c.get("endElement"), c.get("endConnector"))
             for c in ssd.findall("ssd:System/ssd:Connections/ssd:Connection", NS)}
    assert conns == {("ctrl", "u", "plant", "u"), ("plant", "x_p", "ctrl", "y"),
                     ("signals", "ref", "ctrl", "r"), ("signals", "leak", "plant", "K_i")}
    units = {u.get("name"): u.find("ssc:BaseUnit", NS).attrib for u in ssd.findall("ssd:Units/ssc:Unit", NS)}
    lpm = units["L/min"]
    assert (lpm["m"], lpm["s"]) == ("3", "-1") and float(lpm["factor"]) == pytest.approx(1e-3 / 60.0, rel=1e-15)
    de = ssd.find("ssd:DefaultExperiment", NS)
    assert (float(de.get("startTime")), float(de.get("stopTime"))) == (0.0, 6.0)
    alg = de.find("ssd:Annotations/ssc:Annotation/osp:Algorithm/osp:FixedStepAlgorithm", NS)
    assert float(alg.get("baseStepSize")) == 1e-3


def test_ssp_round_trip_in_the_master_is_bit_identical(fig10_ssp, fig10_toml_run):
    """TOML -> SSP -> cosim: the signals come back as tables sampled at the
    communication points, the parameters exactly, so x_p is the same to the bit."""
    sc = load(fig10_ssp)
    assert set(sc.signals) == {"ref", "leak"} and sc.fmus["plant"].parameters == {"m_L": 300.0, "k": 130e3}
    res = simulate(sc)
    assert res.status == "ok" and res.steps == 6000
    assert np.array_equal(res["plant.x_p"], fig10_toml_run["plant.x_p"])


def test_ssp_round_trip_with_pythonfmu_fmus(tmp_path):
    ov = {**SHORT, "experiment.stop_time": 1.0}
    ssp = export_ssp(FIG10, tmp_path / "py.ssp", ov, backend="python")
    with zipfile.ZipFile(ssp) as z:
        assert "binaries/linux64/EHA.so" in zipfile.ZipFile(z.open("resources/EHA.fmu")).namelist()
    a, b = simulate(load(ssp)), simulate(load(FIG10, ov, backend="python"))
    assert a.status == b.status == "ok" and np.array_equal(a["plant.x_p"], b["plant.x_p"])


@pytest.mark.slow
def test_ssp_runs_in_libcosim_and_agrees(fig10_ssp, fig10_toml_run):
    """libcosim's from_ssp_file runs the archive (Jacobi, 1 ms). Jacobi delays u and y
    by one communication step against the master's Gauss-Seidel loop: x_p agrees to
    a few micrometres on this 100 mm square wave."""
    proc = subprocess.run([sys.executable, "-c", LIBCOSIM_CHILD, str(fig10_ssp), "6.0"],
                          capture_output=True, text=True, timeout=300)
    lines = [ln for ln in proc.stdout.splitlines() if ln.startswith("{")]
    assert proc.returncode == 0 and lines, proc.stderr[-2000:]
    out = json.loads(lines[-1])
    assert out["ok"]
    t, x = np.array(out["t"]), np.array(out["x"])
    assert abs(t[-1] - 6.0) < 1e-9 and len(t) == 6000
    ref = np.interp(t, fig10_toml_run.time, fig10_toml_run["plant.x_p"])
    dev = np.max(np.abs(x - ref))
    print(f"max |x_p - cosim| = {dev:.3g} m")
    assert dev < 5e-5, dev  # measured 2.5e-5 m
    assert np.max(x) > 0.05  # it followed the step, not a trajectory near 0


@pytest.mark.slow
def test_ssp_runs_in_fmpy_and_agrees(fig10_ssp, fig10_toml_run):
    """fmpy.ssp.simulate_ssp runs the archive (Jacobi; it takes the parameters as
    one set with component-prefixed names and ignores the components' bindings)."""
    from fmpy.ssp.simulation import simulate_ssp
    from fmpy.ssp.ssd import Parameter, ParameterSet

    ps = ParameterSet(name="scenario")
    with zipfile.ZipFile(fig10_ssp) as z:
        for comp in ("plant", "ctrl"):
            root = ET.fromstring(z.read(f"resources/{comp}.ssv"))
            for p in root.findall("ssv:Parameters/ssv:Parameter", NS):
                ps.parameters.append(Parameter(name=f"{comp}.{p.get('name')}", type="Real",
                                               value=float(p.find("ssv:Real", NS).get("value"))))
    r = simulate_ssp(str(fig10_ssp), stop_time=6.0, step_size=1e-3, parameter_set=ps)
    # a row holds the time a step started and the outputs at its end
    t_end = r["time"] + 1e-3
    ref = np.interp(t_end, fig10_toml_run.time, fig10_toml_run["plant.x_p"])
    dev = np.max(np.abs(r["plant.x_p"] - ref))
    print(f"max |x_p - cosim| = {dev:.3g} m")
    assert dev < 1e-4, dev  # measured 4.3e-5 m: also r(0) reaches ctrl one step late
    assert np.max(r["plant.x_p"]) > 0.05


def _osp_folder(tmp_path) -> Path:
    from fmu_build.builtin import fmu_path
    from fmu_build.osp import write_osp_structure

    for name in ("EHA", "QFT_FTC"):
        shutil.copy(fmu_path(name), tmp_path / f"{name}.fmu")
    return write_osp_structure(tmp_path)


def _fig10_beside(xml: Path, overrides: dict | None = None) -> Path:
    """The TOML beside an OSP structure: Fig 10's experiment, signals, output and check."""
    text = FIG10.read_text()
    keep = text[text.index("[signal.ref]"):]
    keep = keep.replace('directory = "../results/fig10_ftc_leak"', 'directory = "results"')
    head = ("[experiment]\nstop_time = 100.0\n\n"
            "[fmu.plant]\nparameters = { m_L = 300.0, k = 130e3 }\n\n"
            "[fmu.ctrl]\nparameters = { Ts = 1e-3 }\n\n")
    path = xml.with_suffix(".toml")
    path.write_text(head + keep)
    return path


@pytest.mark.slow
def test_osp_structure_with_a_toml_beside_gives_the_fig10_result(tmp_path):
    """cosim.run on the generated OspSystemStructure.xml (its InitialValue r is
    replaced by the signal the TOML drives it with) gives Fig 10 to the bit."""
    xml = _osp_folder(tmp_path)
    _fig10_beside(xml)
    sc = load(xml)
    assert sc.experiment.step_size == 1e-3 and set(sc.fmus) == {"plant", "ctrl"}
    assert "r" not in sc.fmus["ctrl"].start
    a = simulate(sc)
    b = simulate(load(FIG10))
    assert a.status == b.status == "ok"
    assert np.array_equal(a["plant.x_p"], b["plant.x_p"])
    assert run_main([str(xml), "--quiet"]) == 0
    summary = json.loads((tmp_path / "results" / "summary.json").read_text())
    assert summary["status"] == "ok" and summary["checks"][0]["passed"]


def test_osp_step_sizes_become_step_multiples(tmp_path):
    xml = _osp_folder(tmp_path)
    text = xml.read_text().replace('name="ctrl" source="QFT_FTC.fmu" stepSize="0.001"',
                                   'name="ctrl" source="QFT_FTC.fmu" stepSize="0.002"')
    xml.write_text(text)
    (tmp_path / "OspSystemStructure.toml").write_text("[experiment]\nstop_time = 0.01\n")
    sc = load(xml)
    assert sc.fmus["ctrl"].step_multiple == 2 and sc.fmus["plant"].step_multiple == 1
    assert sc.fmus["ctrl"].start == {"r": 0.1}
    xml.write_text(text.replace('stepSize="0.002"', 'stepSize="0.0015"'))
    with pytest.raises(ScenarioError, match=r"simulator ctrl: step size 0.0015 is not a whole multiple"):
        load(xml)


def test_cli_exports_and_runs_the_archive(tmp_path, capsys):
    out = tmp_path / "fig8.ssp"
    assert ssp_main(["export", str(ROOT / "scenarios" / "fig8_ftc_step.toml"), str(out),
                     "--set", "experiment.stop_time=0.5"]) == 0
    assert out.is_file()
    out2 = tmp_path / "fig8_run.ssp"
    assert run_main([str(ROOT / "scenarios" / "fig8_ftc_step.toml"), "--stop-time", "0.5",
                     "--backend", "python", "--export-ssp", str(out2)]) == 0
    with zipfile.ZipFile(out2) as z, zipfile.ZipFile(z.open("resources/EHA.fmu")) as eha:
        assert "binaries/linux64/EHA.so" in eha.namelist() and "sources/eha_plant.c" not in eha.namelist()
    with zipfile.ZipFile(out) as z, zipfile.ZipFile(z.open("resources/EHA.fmu")) as eha:
        assert any(n.startswith("sources/") for n in eha.namelist())  # auto: native where cc exists
    (tmp_path / "fig8.toml").write_text('[output]\ndirectory = "res"\nplot = false\n')
    assert run_main([str(out), "--quiet"]) == 0
    summary = json.loads((tmp_path / "res" / "summary.json").read_text())
    assert summary["status"] == "ok" and summary["experiment"]["steps_done"] == 500


@pytest.mark.parametrize("make, message", [
    (lambda d: d / "missing.ssp", r"missing.ssp: no such file"),
    (lambda d: (d / "junk.ssp").write_bytes(b"not a zip") and d / "junk.ssp",
     r"junk.ssp: not a readable SSP archive"),
    (lambda d: (d / "x.ssd").write_text("<a/>") and d / "x.ssd",
     r"x.ssd: not an SSP 1.0 system structure description"),
    (lambda d: (d / "x.xml").write_text("<a/>") and d / "x.xml", r"x.xml: not an OspSystemStructure"),
])
def test_bad_systems_give_one_line(tmp_path, make, message, capsys):
    path = make(tmp_path)
    with pytest.raises(ScenarioError, match=message):
        load_system(path)
    assert run_main([str(path), "--quiet"]) == 2
    err = capsys.readouterr().err.strip()
    assert err.startswith("error: ") and "\n" not in err


def test_nested_systems_are_refused_in_one_line(fig10_ssp, tmp_path):
    with zipfile.ZipFile(fig10_ssp) as z:
        z.extractall(tmp_path)
    ssd = tmp_path / "SystemStructure.ssd"
    text = ssd.read_text().replace("<ssd:Elements>", '<ssd:Elements><ssd:System name="inner" />', 1)
    (tmp_path / "nested.ssd").write_text(text)
    with pytest.raises(ScenarioError, match=r"nested.ssd: element 'inner' is an ssd:System; only FMU components"):
        load_system(tmp_path / "nested.ssd")


def test_missing_component_file_is_named(fig10_ssp, tmp_path):
    broken = tmp_path / "broken.ssp"
    with zipfile.ZipFile(fig10_ssp) as zin, zipfile.ZipFile(broken, "w") as zout:
        for item in zin.namelist():
            if item != "resources/EHA.fmu":
                zout.writestr(item, zin.read(item))
    with pytest.raises(ScenarioError, match=r"component plant: source 'resources/EHA.fmu': no such file"):
        load_system(broken)


def test_signal_table_fmu_is_valid_and_holds_its_samples(tmp_path):
    """The table FMU validates clean; after a step to t it holds the last sample at or before t."""
    from fmpy import simulate_fmu
    from fmpy.validation import validate_fmu

    from fmu_build.table import build_signal_table

    times = [0.0, 0.1, 0.2, 0.3]
    fmu = build_signal_table(tmp_path, [{"name": "a", "unit": "m"}, {"name": "b"}], times,
                             [[1.0, -1.0], [2.0, -2.0], [3.0, -3.0], [4.0, -4.0]])
    assert validate_fmu(str(fmu)) == []
    r = simulate_fmu(str(fmu), start_time=0.0, stop_time=0.3, step_size=0.05, output_interval=0.05)
    assert list(r["a"]) == [1.0, 1.0, 2.0, 2.0, 3.0, 3.0, 4.0]
    assert list(r["b"]) == [-1.0, -1.0, -2.0, -2.0, -3.0, -3.0, -4.0]
    with pytest.raises(ValueError, match="strictly increasing"):
        build_signal_table(tmp_path, [{"name": "a"}], [0.0, 0.0], [[1.0], [2.0]])
    with pytest.raises(ValueError, match="finite"):
        build_signal_table(tmp_path, [{"name": "a"}], [0.0, 1.0], [[1.0], [float("nan")]])


def test_unit_conversion_from_the_plant_and_back_also_through_ssp(tmp_path, tmp_path_factory):
    """plant.Q_l_lpm [L/min] into an m3/s input, and that FMU's m3/s output into an
    L/min input: the master converts both ways from the unit definitions, and the
    system exported to SSP and imported again converts the same."""
    from tests.cosim_fmus.build import cached
    from tests.test_cosim_scenario import LPM, M3S, _with_units

    gain = cached(tmp_path_factory)["gain"]
    m3s = _with_units(gain, tmp_path / "gain_m3s.fmu", {"u": "m3/s", "y": "m3/s"}, {"m3/s": M3S})
    lpm = _with_units(gain, tmp_path / "gain_lpm.fmu", {"u": "L/min"}, {"L/min": LPM})
    (tmp_path / "units.toml").write_text(f"""
[experiment]
stop_time = 2.0
step_size = 1e-3

[fmu.plant]
source = "EHA"
backend = "native"

[fmu.to_si]
source = "{m3s.name}"

[fmu.back]
source = "{lpm.name}"

[[connection]]
from = "plant.Q_l_lpm"
to = "to_si.u"

[[connection]]
from = "to_si.y"
to = "back.u"

[signal.volts]
kind = "step"
amplitude = 2.0
to = ["plant.u"]

[signal.leak]
kind = "ramp"
t_end = 2.0
end_value = 2.4e-11
to = ["plant.K_i"]

[output]
variables = ["plant.Q_l", "plant.Q_l_lpm", "to_si.u", "back.u"]
plot = false
""")
    sc = load(tmp_path / "units.toml")
    f_in, f_back = (c.factor for c in sc.connections)
    assert f_in == 1e-3 / 60.0 and f_back == 60.0 / 1e-3
    res = simulate(sc)
    assert res.status == "ok"
    q, q_lpm = res["plant.Q_l"][1:], res["plant.Q_l_lpm"][1:]
    assert np.max(q_lpm) > 1.0  # litres per minute are flowing
    assert np.array_equal(res["to_si.u"][1:], f_in * q_lpm)
    assert np.allclose(res["to_si.u"][1:], q, rtol=1e-14, atol=0.0)
    assert np.allclose(res["back.u"][1:], q_lpm, rtol=1e-14, atol=0.0)
    ssp = export_ssp(sc, tmp_path / "system.ssp")  # no TOML beside it: the SSD alone
    again = simulate(load(ssp, {"output.variables": ["to_si.u", "back.u"]}))
    for name in ("to_si.u", "back.u"):
        assert np.array_equal(again[name], res[name])
    # beside the scenario it came from, that scenario's own tables win
    twin = export_ssp(sc, tmp_path / "units.ssp")
    assert np.array_equal(simulate(load(twin))["back.u"], res["back.u"])
