"""The one modelDescription.xml writer: FMI 2.0 and 3.0 co-simulation, from an ``FMUInterface``.

Standard library only (the pythonfmu backend carries a copy inside each FMU). Both
backends write their model description here: the pythonfmu slaves return
``model_description_element`` from ``to_xml`` (pythonfmu's builder serializes it),
the native backend writes ``model_description_xml``. So names, value references,
units, bounds, starts, dependencies and the DefaultExperiment cannot differ
between them. The FMI 3.0 document (``fmi_version=3``, native backend) is written from
the same table: Real, Integer and Boolean become Float64, Int32 and Boolean elements,
dependencies are value references, and the independent variable ``time`` that FMI 3.0
requires is added after the interface's variables (its value reference is the number
of variables).
"""
from __future__ import annotations

import datetime
from xml.dom.minidom import parseString
from xml.etree.ElementTree import Element, SubElement, tostring

__all__ = ["CO_SIMULATION_FLAGS", "FMI3_TYPES", "LOG_CATEGORIES", "TIME_NAME", "build_description_xml",
           "model_description_element", "model_description_xml", "variable_list_markdown"]

#: The <CoSimulation> capability flags of the FMI 2.0 FMUs of both backends (pythonfmu's
#: builder options; the native model descriptions add the flags only they set).
#: needsExecutionTool=false: the model runs inside the FMU's own binary; the Python
#: runtime a pythonfmu FMU needs is a shared library (see ``python -m fmu_build env``),
#: not a tool the FMU talks to.
CO_SIMULATION_FLAGS = dict(
    needsExecutionTool=False,
    canHandleVariableCommunicationStepSize=True,
    canInterpolateInputs=False,
    canBeInstantiatedOnlyOncePerProcess=False,
    canGetAndSetFMUstate=True,
    canSerializeFMUstate=True,
)

#: Log categories of pythonfmu 0.7's binary (name -> description).
LOG_CATEGORIES = {
    "logStatusWarning": "Log messages with fmi2Warning status.",
    "logStatusDiscard": "Log messages with fmi2Discard status.",
    "logStatusError": "Log messages with fmi2Error status.",
    "logStatusFatal": "Log messages with fmi2Fatal status.",
    "logAll": "Log all messages.",
}


#: FMI 3.0 element of each interface type.
FMI3_TYPES = {"Real": "Float64", "Integer": "Int32", "Boolean": "Boolean"}

#: The independent variable of an FMI 3.0 model description (value reference: the
#: number of the interface's variables).
TIME_NAME = "time"


def _num(x) -> str:
    # pythonfmu's 16 significant digits where they round-trip, else the exact repr.
    text = f"{x:.16g}"
    return text if float(text) == x else repr(float(x))


def _value(kind: str, x) -> str:
    if kind == "Real":
        return _num(float(x))
    if kind == "Boolean":
        return str(bool(x)).lower()
    return str(int(x))


def _flag(x) -> str:
    return str(x).lower() if isinstance(x, bool) else str(x)


def model_description_element(interface, model_identifier: str, *, guid: str,
                              generation_tool: str, capabilities: dict,
                              source_files=(), log_categories=None,
                              generation_date: str | None = None, fmi_version: int = 2,
                              model_exchange: dict | None = None) -> Element:
    """The model description as an ElementTree element.

    Parameters
    ----------
    interface : model.interface.FMUInterface
        Variables, units, DefaultExperiment, model name and description.
    model_identifier : str
        ``modelIdentifier`` of <CoSimulation> (the binaries' file name).
    guid : str
        The FMU's GUID (FMI 3.0: its ``instantiationToken``).
    generation_tool : str
        ``generationTool``, e.g. "PythonFMU 0.7.0".
    capabilities : dict
        <CoSimulation> flags (name -> bool or str), written in the given order.
    source_files : sequence of str, optional
        Names under ``sources/`` for <SourceFiles>; () writes none. FMI 3.0 lists them in
        ``sources/buildDescription.xml`` instead (``build_description_xml``).
    log_categories : dict, optional
        name -> description; default ``LOG_CATEGORIES``.
    generation_date : str, optional
        ``generationDateAndTime``; default now (UTC, ISO 8601, seconds).
    fmi_version : int
        2 (default) or 3.
    model_exchange : dict, optional
        <ModelExchange> flags (same modelIdentifier): the FMU offers Model Exchange
        too, with the interface's ``states`` (their ``der()`` variables under
        <Derivatives>) and ``event_indicators``. None: co-simulation only.

    Returns
    -------
    xml.etree.ElementTree.Element
        The <fmiModelDescription> root.
    """
    if fmi_version not in (2, 3):
        raise ValueError(f"FMI version {fmi_version!r} is not 2 or 3")
    if generation_date is None:
        generation_date = datetime.datetime.now(datetime.timezone.utc).isoformat(
            timespec="seconds")
    token = ("fmiVersion", "2.0", "guid") if fmi_version == 2 else ("fmiVersion", "3.0", "instantiationToken")
    attrib = {token[0]: token[1], "modelName": interface.model_name, token[2]: str(guid),
              "generationTool": generation_tool, "generationDateAndTime": generation_date,
              "variableNamingConvention": "structured"}
    if interface.description:
        attrib["description"] = interface.description
    if interface.author:
        attrib["author"] = interface.author
    if model_exchange is not None and fmi_version == 2:
        attrib["numberOfEventIndicators"] = str(len(interface.event_indicators))
    root = Element("fmiModelDescription", attrib)

    # FMI 2.0 (pythonfmu's order): the identifier last; FMI 3.0: first, as the schema lists it.
    ident = {"modelIdentifier": model_identifier}
    if model_exchange is not None:
        me = {k: _flag(v) for k, v in model_exchange.items() if k != "modelIdentifier"}
        me_node = SubElement(root, "ModelExchange", {**ident, **me} if fmi_version == 3 else {**me, **ident})
        if source_files and fmi_version == 2:
            files = SubElement(me_node, "SourceFiles")
            for name in source_files:
                SubElement(files, "File", name=str(name))
    cs = {k: _flag(v) for k, v in capabilities.items() if k != "modelIdentifier"}
    cs = {**ident, **cs} if fmi_version == 3 else {**cs, **ident}
    cosim = SubElement(root, "CoSimulation", cs)
    if source_files and fmi_version == 2:
        files = SubElement(cosim, "SourceFiles")
        for name in source_files:
            SubElement(files, "File", name=str(name))

    # Schema order: CoSimulation, UnitDefinitions, TypeDefinitions, LogCategories,
    # DefaultExperiment, VendorAnnotations, ModelVariables, ModelStructure.
    _unit_definitions(root, interface)
    cats = LOG_CATEGORIES if log_categories is None else log_categories
    if cats:
        node = SubElement(root, "LogCategories")
        for name, desc in cats.items():
            SubElement(node, "Category", name=name, description=desc)
    _default_experiment(root, interface)
    me = model_exchange is not None
    if fmi_version == 2:
        _variables2(SubElement(root, "ModelVariables"), interface)
        _structure2(SubElement(root, "ModelStructure"), interface, me)
    else:
        _variables3(SubElement(root, "ModelVariables"), interface)
        _structure3(SubElement(root, "ModelStructure"), interface, me)
    return root


def _unit_definitions(root: Element, interface) -> None:
    if not interface.unit_definitions:
        return
    units = SubElement(root, "UnitDefinitions")
    for name, (kg, m, s, A, rad, factor) in interface.unit_definitions.items():
        base = {k: str(v) for k, v in (("kg", kg), ("m", m), ("s", s), ("A", A), ("rad", rad)) if v}
        if factor != 1.0:
            base["factor"] = _num(factor)
        SubElement(SubElement(units, "Unit", name=name), "BaseUnit", base)


def _default_experiment(root: Element, interface) -> None:
    de = interface.default_experiment
    ex = {}
    for key, value in (("startTime", de.start_time), ("stopTime", de.stop_time),
                       ("stepSize", de.step_size), ("tolerance", de.tolerance)):
        if value is not None:
            ex[key] = str(float(value))
    SubElement(root, "DefaultExperiment", ex)


def _type_attributes(v, reference=None) -> dict:
    typ = {}
    if v.derivative is not None:  # FMI 2.0: the state's index; FMI 3.0: its value reference
        typ["derivative"] = str(reference[v.derivative])
    if v.start is not None:
        typ["start"] = _value(v.type, v.start)
    if v.unit is not None:
        typ["unit"] = v.unit
    for key in ("min", "max", "nominal"):
        value = getattr(v, key)
        if value is not None:
            typ[key] = _value(v.type, value)
    return typ


def _common_attributes(v) -> dict:
    sv = {"name": v.name, "valueReference": str(v.value_reference)}
    if v.description:
        sv["description"] = v.description
    sv["causality"] = v.causality
    sv["variability"] = v.variability
    if v.initial is not None:
        sv["initial"] = v.initial
    return sv


def _indices(interface) -> dict[str, int]:
    """FMI 2.0 index (1-based position in ModelVariables, written in value-reference order) by name."""
    return {v.name: i + 1 for i, v in enumerate(interface.by_reference)}


def _variables2(variables: Element, interface) -> None:
    index = _indices(interface)
    for v in interface.by_reference:
        node = SubElement(variables, "ScalarVariable", _common_attributes(v))
        SubElement(node, v.type, _type_attributes(v, index))


def _variables3(variables: Element, interface) -> None:
    names = {v.name for v in interface.variables}
    if TIME_NAME in names:
        raise ValueError(f"{interface.model_name}: a variable named {TIME_NAME!r} clashes with the FMI 3.0 "
                         "independent variable")
    vr = {v.name: v.value_reference for v in interface.variables}
    for v in interface.by_reference:
        typ = _type_attributes(v, vr)
        order = ("name", "valueReference", "description", "causality", "variability", "initial")
        attrib = {**_common_attributes(v), **typ}
        attrib = {k: attrib[k] for k in (*order, "unit", "min", "max", "nominal", "start", "derivative")
                  if k in attrib}
        SubElement(variables, FMI3_TYPES[v.type], attrib)
    SubElement(variables, "Float64", name=TIME_NAME, valueReference=str(len(interface.variables)),
               description="Simulation time", causality="independent", variability="continuous",
               unit="s")


def _initial_unknowns(interface, me: bool) -> list:
    """Outputs that are not exact, then (Model Exchange) the derivatives, by value reference."""
    out = [v for v in interface.variables if v.causality == "output" and v.effective_initial != "exact"]
    if me:
        out += [v for v in interface.variables if v.derivative is not None]
    return sorted(out, key=lambda v: v.value_reference)


def _structure2(structure: Element, interface, me: bool = False) -> None:
    index = _indices(interface)
    outputs = [v for v in interface.by_reference if v.causality == "output"]
    if outputs:
        node = SubElement(structure, "Outputs")
        for v in outputs:
            SubElement(node, "Unknown", index=str(index[v.name]),
                       dependencies=" ".join(str(index[n]) for n in v.dependencies))
    derivatives = [v for v in interface.by_reference if v.derivative is not None] if me else []
    if derivatives:
        node = SubElement(structure, "Derivatives")
        for v in derivatives:
            SubElement(node, "Unknown", index=str(index[v.name]))
    initial = _initial_unknowns(interface, me)
    if initial:
        node = SubElement(structure, "InitialUnknowns")
        for v in initial:
            attrib = {"index": str(index[v.name])}
            if v.initial_dependencies is not None:
                attrib["dependencies"] = " ".join(str(index[n]) for n in v.initial_dependencies)
            SubElement(node, "Unknown", attrib)


def _structure3(structure: Element, interface, me: bool = False) -> None:
    vr = {v.name: v.value_reference for v in interface.variables}
    outputs = [v for v in interface.by_reference if v.causality == "output"]
    for v in outputs:
        SubElement(structure, "Output", valueReference=str(vr[v.name]),
                   dependencies=" ".join(str(vr[n]) for n in v.dependencies))
    if me:
        for v in interface.by_reference:
            if v.derivative is not None:
                SubElement(structure, "ContinuousStateDerivative", valueReference=str(vr[v.name]))
    for v in _initial_unknowns(interface, me):
        attrib = {"valueReference": str(vr[v.name])}
        if v.initial_dependencies is not None:
            attrib["dependencies"] = " ".join(str(vr[n]) for n in v.initial_dependencies)
        SubElement(structure, "InitialUnknown", attrib)
    if me:
        for name in interface.event_indicators:
            SubElement(structure, "EventIndicator", valueReference=str(vr[name]))


def build_description_xml(model_identifier: str, source_files) -> str:
    """``sources/buildDescription.xml`` of an FMI 3.0 source FMU (FMI 3.0 section 2.5.1).

    Parameters
    ----------
    model_identifier : str
        The model identifier the sources build.
    source_files : sequence of str
        The C files to compile, relative to ``sources/`` (C99, headers beside them).

    Returns
    -------
    str
        The document, starting with the XML declaration.
    """
    root = Element("fmiBuildDescription", fmiVersion="3.0")
    config = SubElement(root, "BuildConfiguration", modelIdentifier=model_identifier)
    files = SubElement(config, "SourceFileSet", language="C99")
    for name in source_files:
        SubElement(files, "SourceFile", name=str(name))
    return parseString(tostring(root, "UTF-8")).toprettyxml(encoding="UTF-8").decode("utf-8")


def model_description_xml(interface, model_identifier: str, *, guid: str, generation_tool: str,
                          capabilities: dict, source_files=(), log_categories=None,
                          generation_date: str | None = None, fmi_version: int = 2,
                          model_exchange: dict | None = None) -> str:
    """The model description as text (UTF-8 XML, tab-indented as pythonfmu writes it).

    Parameters
    ----------
    interface, model_identifier, guid, generation_tool, capabilities, source_files, \
log_categories, generation_date, fmi_version, model_exchange
        As for ``model_description_element``.

    Returns
    -------
    str
        The document, starting with the XML declaration.
    """
    root = model_description_element(
        interface, model_identifier, guid=guid, generation_tool=generation_tool,
        capabilities=capabilities, source_files=source_files, log_categories=log_categories,
        generation_date=generation_date, fmi_version=fmi_version, model_exchange=model_exchange)
    return parseString(tostring(root, "UTF-8")).toprettyxml(encoding="UTF-8").decode("utf-8")


def _entry(v) -> str:
    if v.type == "Real":
        return f"`{v.name}` [{v.unit}]" if v.unit else f"`{v.name}`"
    if v.type == "Integer" and v.min is not None and v.max is not None:
        return f"`{v.name}` ({v.type} {int(v.min)}-{int(v.max)})"
    return f"`{v.name}` ({v.type})"


def variable_list_markdown(interfaces) -> str:
    """The README's variable list of some FMUs: one line per FMU and causality.

    FMUs whose variable lists read the same share their lines.

    Parameters
    ----------
    interfaces : sequence of model.interface.FMUInterface
        In the order to list them.

    Returns
    -------
    str
        Markdown bullet lines, e.g. "- `EHA.fmu` inputs: `u` [V], ...".
    """
    groups: dict[tuple, list[str]] = {}
    for itf in interfaces:
        lines = []
        for causality, label in (("input", "inputs"), ("output", "outputs"),
                                 ("parameter", "parameters")):
            names = [_entry(v) for v in itf.variables if v.causality == causality]
            if names:
                lines.append((label, ", ".join(names)))
        groups.setdefault(tuple(lines), []).append(itf.model_name)
    out = []
    for lines, models in groups.items():
        who = ", ".join(f"`{m}.fmu`" for m in models)
        out += [f"- {who} {label}: {text}" for label, text in lines]
    return "\n".join(out) + "\n"
