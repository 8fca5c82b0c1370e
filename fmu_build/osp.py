"""OSP system structure of the closed loop, for OSP libcosim (``cosim run``, libcosimpy).

``write_osp_structure(folder)`` writes ``OspSystemStructure.xml`` next to
``EHA.fmu`` and ``QFT_FTC.fmu``: the controller ``ctrl`` feeds ``u`` to the plant
``plant``, whose ``x_p`` is the controller's ``y``. The reference is the
controller's input ``r``, left unconnected and given a constant through an
``InitialValue`` (an unconnected input keeps the value set at initialization), so
the run is a step of ``r_step`` at t = 0 from rest at x_p0 = 0.

libcosim's fixed-step master is Jacobi: both FMUs step from the values of the last
communication point, so the loop carries one communication step (``step``) more
delay than the Gauss-Seidel controller-then-plant loop.
"""
from __future__ import annotations

from pathlib import Path
from xml.dom.minidom import parseString
from xml.etree.ElementTree import Element, SubElement, tostring

NS = "http://opensimulationplatform.com/MSMI/OSPSystemStructure"


def osp_structure_xml(plant_fmu="EHA.fmu", ctrl_fmu="QFT_FTC.fmu", r_step=0.1, step=1e-3,
                      plant_values=None, ctrl_values=None) -> str:
    """The XML text; ``*_values`` are extra {name: float} initial values."""
    root = Element("OspSystemStructure", xmlns=NS, version="0.1")
    SubElement(root, "StartTime").text = "0.0"
    SubElement(root, "BaseStepSize").text = repr(float(step))
    SubElement(root, "Algorithm").text = "fixedStep"
    sims = SubElement(root, "Simulators")
    for name, source, values in (("plant", plant_fmu, plant_values or {}),
                                 ("ctrl", ctrl_fmu, {"r": r_step, **(ctrl_values or {})})):
        sim = SubElement(sims, "Simulator", name=name, source=str(source), stepSize=repr(float(step)))
        if values:
            iv = SubElement(sim, "InitialValues")
            for var, value in values.items():
                v = SubElement(iv, "InitialValue", variable=var)
                SubElement(v, "Real", value=repr(float(value)))
    conns = SubElement(root, "Connections")
    for (s1, v1), (s2, v2) in ((("ctrl", "u"), ("plant", "u")), (("plant", "x_p"), ("ctrl", "y"))):
        c = SubElement(conns, "VariableConnection")
        SubElement(c, "Variable", simulator=s1, name=v1)
        SubElement(c, "Variable", simulator=s2, name=v2)
    return parseString(tostring(root, "unicode")).toprettyxml(indent="  ")


def write_osp_structure(folder, **kwargs) -> Path:
    path = Path(folder) / "OspSystemStructure.xml"
    path.write_text(osp_structure_xml(**kwargs))
    return path
