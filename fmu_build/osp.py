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

from controllers.interface import controller_interface
from model.interface import EHA

from . import builtin

__all__ = ["NS", "osp_structure_xml", "write_osp_structure"]

NS = "http://opensimulationplatform.com/MSMI/OSPSystemStructure"

#: The loop: (simulator, output) -> (simulator, input).
CONNECTIONS = ((("ctrl", "u"), ("plant", "u")), (("plant", "x_p"), ("ctrl", "y")))


def _variable(interface, name: str, causalities):
    v = interface.variable(name)
    if v.causality not in causalities:
        raise ValueError(f"{interface.model_name}: {name} is a {v.causality}, not "
                         f"{' or '.join(causalities)}")
    return v


def osp_structure_xml(plant_fmu="EHA.fmu", ctrl_fmu="QFT_FTC.fmu", r_step=0.1, step=1e-3,
                      plant_values=None, ctrl_values=None, ctrl_model="QFT_FTC") -> str:
    """The system structure of the closed loop.

    Parameters
    ----------
    plant_fmu, ctrl_fmu : str or Path
        ``source`` of the plant and controller simulators.
    r_step : float
        Constant reference r [m] (the controller's unconnected input).
    step : float
        Base and simulator step size [s].
    plant_values, ctrl_values : dict, optional
        Extra initial values {variable name: value}; names and types are checked
        against the FMUs' interface tables (ValueError naming the variable).
    ctrl_model : str
        Built-in controller whose interface ``ctrl_fmu`` has.

    Returns
    -------
    str
        The XML text.
    """
    interfaces = {"plant": EHA,
                  "ctrl": controller_interface(ctrl_model, builtin.design_config(ctrl_model))}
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
                spec = _variable(interfaces[name], var, ("parameter", "input"))
                v = SubElement(iv, "InitialValue", variable=var)
                text = {"Real": lambda x: repr(float(x)), "Integer": lambda x: str(int(x)),
                        "Boolean": lambda x: str(bool(x)).lower()}[spec.type](value)
                SubElement(v, spec.type, value=text)
    conns = SubElement(root, "Connections")
    for (s1, v1), (s2, v2) in CONNECTIONS:
        _variable(interfaces[s1], v1, ("output",))
        _variable(interfaces[s2], v2, ("input",))
        c = SubElement(conns, "VariableConnection")
        SubElement(c, "Variable", simulator=s1, name=v1)
        SubElement(c, "Variable", simulator=s2, name=v2)
    return parseString(tostring(root, "unicode")).toprettyxml(indent="  ")


def write_osp_structure(folder, **kwargs) -> Path:
    """Write ``OspSystemStructure.xml`` into ``folder``.

    Parameters
    ----------
    folder : str or Path
        Existing folder (next to the FMUs).
    **kwargs
        Passed to ``osp_structure_xml``.

    Returns
    -------
    Path
        The file written.
    """
    path = Path(folder) / "OspSystemStructure.xml"
    path.write_text(osp_structure_xml(**kwargs))
    return path
