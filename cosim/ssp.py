"""Systems in and out: SSP 1.0 archives and OSP system structures.

``export_ssp(scenario, path)`` writes a scenario as an SSP 1.0 archive (System
Structure and Parameterization) that OMSimulator, OSP libcosim
(``CosimExecution.from_ssp_file``) and ``fmpy.ssp`` load:

- ``SystemStructure.ssd``: one component per FMU instance with its connectors (the
  variables the system uses: connected, driven by a signal, recorded, and the
  parameters the scenario sets; each of its own type, ``ssc:Enumeration`` naming its
  type in ``ssd:Enumerations``, with units), the
  connections (an ``ssc:LinearTransformation`` where the scenario gives ``factor`` or
  ``offset``; ``suppressUnitConversion`` for ``convert = false``: unit conversion
  between connectors of different units is the importing tool's job, as in SSP), the
  unit definitions, the DefaultExperiment (start and stop time; the communication step
  in OSP's ``FixedStepAlgorithm`` annotation, a component's own step in an OSP
  ``StepSizeHint``; OMSimulator's ``FixedStepMaster`` annotation on the system);
- ``resources/<file>.fmu``: the FMUs; built-in ones native by default where a C compiler
  is found (they run in any tool without Python), else as the scenario selects;
- ``resources/<component>.ssv``: the parameter and start values, bound to their
  component, each set named ``PARAMETER_SET`` (ecos applies the sets of the name its
  ``--parameterSet`` gives); the same values in ``SYSTEM_SSV``, bound to the system and
  named "component.variable" (the set ``fmpy.ssp.simulate_ssp`` takes);
- SSP has no signal generators, so the scenario's generated signals go into a signal
  table FMU (``fmu_build.builtin.build_signal_table``), component ``signals``, whose outputs feed the inputs
  the signals drive: with the native backend a C FMU, where a table signal keeps its rows
  and interpolation, a ramp its corners and the other signals are held at their samples
  at the communication points; else a pythonfmu FMU holding those samples.

What an SSP cannot hold (events, checks, signals exported as their samples, a
Gauss-Seidel stepping order, iterated loops: ``ssp_limits``) gets a ``warning:`` line on
stderr each, or refuses the export with ``strict`` (``--strict``).

``load_system(path)`` reads an ``.ssp`` archive, an ``.ssd`` file or an
``OspSystemStructure.xml`` into a ``cosim.scenario.Scenario``, so ``cosim.run`` runs
them directly. A TOML file beside it with the same stem (``system.toml`` beside
``system.ssp``) adds signals, events, checks and output, and may override the
experiment and the FMUs' parameters. Honoured: components and their sources,
parameter bindings (``.ssv`` files or inline values), connections with linear
transformations, the default experiment, per-component step sizes (OSP's
``stepSize`` or ``StepSizeHint``, as a whole multiple of the base step). From an OSP
structure also ``StartTime``/``EndTime``, variable group connections (resolved through
the OspModelDescription files, as libcosim does) and signal connections through
``LinearTransformation`` functions; ``Sum``/``VectorSum`` functions and an algorithm
other than fixedStep are refused in one line. A signal table
component written by ``export_ssp`` turns back into ``table`` signals, so a scenario
exported and imported again runs as before.

The scenario's algorithm is kept (Gauss-Seidel by default); other tools' fixed-step
masters (libcosim, ``fmpy.ssp``) step Jacobi, which delays every connection by one
communication step.
"""
from __future__ import annotations

import atexit
import re
import shutil
import tempfile
import zipfile
from pathlib import Path
from xml.etree import ElementTree as ET

from .scenario import SSP_SUFFIXES, Scenario, ScenarioError, apply_override, from_dict, load, read_toml

__all__ = ["export_ssp", "identifier", "load_system", "read_system", "ssd_xml", "ssv_xml", "system_ssv_xml",
           "ssp_limits", "SSP_SUFFIXES", "NS", "PARAMETER_SET", "SYSTEM_SSV", "main"]

NS = {
    "ssd": "http://ssp-standard.org/SSP1/SystemStructureDescription",
    "ssc": "http://ssp-standard.org/SSP1/SystemStructureCommon",
    "ssv": "http://ssp-standard.org/SSP1/SystemStructureParameterValues",
    "osp": "http://opensimulationplatform.com/SSP/OSPAnnotations",
    "oms": "https://raw.githubusercontent.com/OpenModelica/OMSimulator/master/schema/oms.xsd",
}
OSP_NS = "http://opensimulationplatform.com/MSMI/OSPSystemStructure"

_TABLE_MODEL = "SignalTable"  # modelName of fmu_build.table's FMUs
_TABLE_COMPONENT = "signals"
#: Name of every parameter set of an exported archive: each component's ``.ssv`` and the
#: system's ``SYSTEM_SSV`` (ecos applies one set, chosen by this name).
PARAMETER_SET = "scenario"
#: The system-level parameter set: every component's values under "component.variable".
SYSTEM_SSV = "resources/system.parameters.ssv"
_BASE_UNITS = ("kg", "m", "s", "A", "K", "mol", "cd", "rad")

for _prefix, _uri in NS.items():
    ET.register_namespace(_prefix, _uri)


def _q(prefix: str, tag: str) -> str:
    return f"{{{NS[prefix]}}}{tag}"


def _num(x: float) -> str:
    return repr(float(x))


# --- export ------------------------------------------------------------------------------


def _type_element(parent, prefix: str, typ: str, unit: str | None = None, value=None):
    tag = {"Real": "Real", "Integer": "Integer", "Boolean": "Boolean", "Enumeration": "Integer"}.get(typ, "String")
    el = ET.SubElement(parent, _q(prefix, tag))
    if unit and tag == "Real" and prefix == "ssc":
        el.set("unit", unit)
    if value is not None:
        el.set("value", _value_text(tag, value))
    return el


def _value_text(tag: str, value) -> str:
    if tag == "Real":
        return _num(value)
    if tag == "Boolean":
        return "true" if value else "false"
    if tag == "Integer":
        return str(int(value))
    return str(value)


def _units(sc: Scenario) -> dict:
    """unit name -> fmpy Unit of every unit the scenario's FMUs define."""
    out = {}
    for cfg in sc.fmus.values():
        for u in getattr(cfg.model_description, "unitDefinitions", None) or []:
            out.setdefault(u.name, u)
    return out


def _breakpoints(signal) -> dict:
    """The table a signal is, for a native signal table column: a table signal's own
    rows and interpolation, a ramp's two corners (linear); empty for the other kinds,
    which the table holds at their samples."""
    from .signals import Ramp, TableSignal

    if isinstance(signal, TableSignal):
        time, value = signal.breakpoints
        return {"time": time.tolist(), "value": value.tolist(), "interpolation": signal.interpolation}
    if isinstance(signal, Ramp):
        return {"time": [signal.t_start, signal.t_end], "value": [signal.start_value, signal.end_value],
                "interpolation": "linear"}
    return {}


def _signal_table(sc: Scenario):
    """(columns, times, rows, targets) of the scenario's signals sampled at the
    communication points, or None without signals."""
    import numpy as np

    if not sc.signals:
        return None
    ex = sc.experiment
    times = ex.start_time + ex.step_size * np.arange(ex.n_steps + 1)
    columns, data, targets = [], [], []
    for name, s in sc.signals.items():
        unit = next((v.unit for v in s.to if v.unit), None)
        columns.append({"name": name, "unit": unit, "description": f"scenario signal {name} ({s.kind})",
                        **_breakpoints(s.signal)})
        values = np.asarray(s.signal.values(times), dtype=float)
        if not np.all(np.isfinite(values)):
            raise ScenarioError(f"[signal.{name}]: not finite at every communication point; it cannot be exported")
        data.append(values)
        targets += [(name, v) for v in s.to]
    rows = np.column_stack(data).tolist()
    return columns, times.tolist(), rows, targets


def _connector_names(sc: Scenario, table: dict | None) -> dict[str, set[str]]:
    """FMU instance -> the variables that get a connector: both ends of every
    connection, the inputs the signal table drives, the recorded variables and the
    parameters the scenario sets (their ``.ssv`` values bind to them)."""
    out = {name: set(cfg.parameters) for name, cfg in sc.fmus.items()}
    ends = [v for c in sc.connections for v in (c.src, c.dst)]
    ends += [v for _, v in table["targets"]] if table is not None else []
    for v in ends:
        out[v.fmu].add(v.name)
    for key in sc.output.variables:
        fmu, _, var = key.partition(".")
        if fmu in sc.fmus and var in sc.fmus[fmu].variables:
            out[fmu].add(var)
    return out


def _enumeration(cfg, name: str, enums: dict) -> str:
    """The SSD name of a variable's enumeration type, entered into ``enums`` (SSD name
    -> items): the type's own name, or "instance.type" where another FMU defines a
    different type of that name."""
    var = next(v for v in cfg.model_description.modelVariables if v.name == name)
    dt = var.declaredType
    items = tuple((it.name, int(it.value)) for it in dt.items)
    key = dt.name if enums.get(dt.name, items) == items else f"{cfg.name}.{dt.name}"
    enums[key] = items
    return key


def _connector(conns, cfg, v, enums: dict) -> None:
    """One ``ssd:Connector`` of its variable's own type (``ssc:Enumeration`` naming its
    type, ``ssc:String``); a variable of another causality (local) gets none."""
    if v.causality not in ("input", "output", "parameter", "calculatedParameter"):
        return
    c = ET.SubElement(conns, _q("ssd", "Connector"), name=v.name, kind=v.causality)
    if v.type == "Enumeration":
        ET.SubElement(c, _q("ssc", "Enumeration"), name=_enumeration(cfg, v.name, enums))
    else:
        _type_element(c, "ssc", v.type, v.unit)


def _component(elements, name: str, cfg, source: str, wanted: set[str], step: float, enums: dict) -> None:
    """The ``ssd:Component`` of one FMU instance: its connectors (none: no element),
    its parameter binding, an OSP ``StepSizeHint`` for a step multiple."""
    comp = ET.SubElement(elements, _q("ssd", "Component"), name=name, source=source,
                         type="application/x-fmu-sharedlibrary")
    conns = ET.Element(_q("ssd", "Connectors"))
    for v in cfg.variables.values():
        if v.name in wanted:
            _connector(conns, cfg, v, enums)
    if len(conns):
        comp.append(conns)
    if cfg.parameters or cfg.start:
        binds = ET.SubElement(comp, _q("ssd", "ParameterBindings"))
        ET.SubElement(binds, _q("ssd", "ParameterBinding"), source=f"resources/{name}.ssv",
                      type="application/x-ssp-parameter-set")
    if cfg.step_multiple != 1:
        ann = ET.SubElement(ET.SubElement(comp, _q("ssd", "Annotations")), _q("ssc", "Annotation"),
                            type="com.opensimulationplatform")
        ET.SubElement(ann, _q("osp", "StepSizeHint"), value=_num(step * cfg.step_multiple))


def _table_component(elements, table: dict) -> None:
    comp = ET.SubElement(elements, _q("ssd", "Component"), name=table["name"], source=table["source"],
                         type="application/x-fmu-sharedlibrary")
    conns = ET.SubElement(comp, _q("ssd", "Connectors"))
    for col in table["columns"]:
        c = ET.SubElement(conns, _q("ssd", "Connector"), name=col["name"], kind="output")
        _type_element(c, "ssc", "Real", col["unit"])


def _links(sc: Scenario, table: dict | None) -> list[tuple]:
    """(start, connector, end, connector, factor, offset, convert) of every connection:
    the scenario's with the transformation it wrote (SSP applies unit conversion between
    connectors of different units by itself), then the signal table's."""
    explicit = {(r.get("from"), r.get("to")): r for r in sc.raw.get("connection", []) if isinstance(r, dict)}
    links = []
    for c in sc.connections:
        r = explicit.get((c.src.key, c.dst.key), {})
        links.append((c.src.fmu, c.src.name, c.dst.fmu, c.dst.name, float(r.get("factor", 1.0)),
                      float(r.get("offset", 0.0)), bool(r.get("convert", True))))
    if table is not None:
        links += [(table["name"], s, v.fmu, v.name, 1.0, 0.0, True) for s, v in table["targets"]]
    return links


def _connections(system, links: list[tuple]) -> None:
    """``ssd:Connections`` (no element without a connection: the schema forbids it empty)."""
    if not links:
        return
    connections = ET.SubElement(system, _q("ssd", "Connections"))
    for a, av, b, bv, factor, offset, convert in links:
        c = ET.SubElement(connections, _q("ssd", "Connection"), startElement=a, startConnector=av,
                          endElement=b, endConnector=bv)
        if not convert:
            c.set("suppressUnitConversion", "true")
        if factor != 1.0 or offset != 0.0:
            ET.SubElement(c, _q("ssc", "LinearTransformation"), factor=_num(factor), offset=_num(offset))


def _enumerations(root, enums: dict) -> None:
    if not enums:
        return
    node = ET.SubElement(root, _q("ssd", "Enumerations"))
    for name, items in enums.items():
        el = ET.SubElement(node, _q("ssc", "Enumeration"), name=name)
        for item, value in items:
            ET.SubElement(el, _q("ssc", "Item"), name=item, value=str(value))


def _unit_definitions(root, sc: Scenario) -> None:
    used = {v.unit for cfg in sc.fmus.values() for v in cfg.variables.values() if v.unit}
    units = {n: u for n, u in _units(sc).items() if n in used}
    if not units:
        return
    unode = ET.SubElement(root, _q("ssd", "Units"))
    for uname, u in sorted(units.items()):
        el = ET.SubElement(unode, _q("ssc", "Unit"), name=uname)
        bu = u.baseUnit
        attrib = {k: str(getattr(bu, k)) for k in _BASE_UNITS if bu is not None and getattr(bu, k, 0)}
        if bu is not None and float(bu.factor) != 1.0:
            attrib["factor"] = _num(bu.factor)
        if bu is not None and float(bu.offset) != 0.0:
            attrib["offset"] = _num(bu.offset)
        ET.SubElement(el, _q("ssc", "BaseUnit"), attrib)


def _default_experiment(root, ex) -> None:
    """Start and stop time; the communication step in OSP's ``FixedStepAlgorithm``."""
    de = ET.SubElement(root, _q("ssd", "DefaultExperiment"), startTime=_num(ex.start_time),
                       stopTime=_num(ex.stop_time))
    ann = ET.SubElement(ET.SubElement(de, _q("ssd", "Annotations")), _q("ssc", "Annotation"),
                        type="com.opensimulationplatform")
    alg = ET.SubElement(ann, _q("osp", "Algorithm"))
    ET.SubElement(alg, _q("osp", "FixedStepAlgorithm"), baseStepSize=_num(ex.step_size))


def ssd_xml(sc: Scenario, sources: dict[str, str], table: dict | None = None) -> str:
    """The ``SystemStructure.ssd`` text of a scenario.

    A component's connectors are the variables the system uses: both ends of every
    connection, the inputs the signal table drives, the recorded variables and the
    parameters the scenario sets, each of its own type (``ssc:Enumeration`` naming its
    type in ``ssd:Enumerations``, ``ssc:String``). Elements the SSP schema forbids empty
    (``Connectors``, ``Connections``) are left out.

    Parameters
    ----------
    sc : cosim.scenario.Scenario
        The validated scenario.
    sources : dict of str to str
        FMU instance name -> its path inside the archive (``resources/X.fmu``).
    table : dict, optional
        The signal table component: ``{"name": str, "source": str, "columns": list,
        "targets": [(signal, Variable), ...]}``.

    Returns
    -------
    str
        The XML text.
    """
    ex = sc.experiment
    root = ET.Element(_q("ssd", "SystemStructureDescription"), version="1.0", name=sc.path.stem)
    system = ET.SubElement(root, _q("ssd", "System"), name=sc.path.stem)
    if any(cfg.parameters or cfg.start for cfg in sc.fmus.values()):
        ET.SubElement(ET.SubElement(system, _q("ssd", "ParameterBindings")), _q("ssd", "ParameterBinding"),
                      source=SYSTEM_SSV, type="application/x-ssp-parameter-set")
    elements = ET.SubElement(system, _q("ssd", "Elements"))
    wanted, enums = _connector_names(sc, table), {}
    for name, cfg in sc.fmus.items():
        _component(elements, name, cfg, sources[name], wanted[name], ex.step_size, enums)
    if table is not None:
        _table_component(elements, table)
    _connections(system, _links(sc, table))
    _oms_annotation(system, ex.step_size)
    _enumerations(root, enums)
    _unit_definitions(root, sc)
    _default_experiment(root, ex)
    ET.indent(root)
    return ET.tostring(root, encoding="unicode", xml_declaration=True)


def _oms_annotation(system, step: float) -> None:
    """OMSimulator's fixed-step master at the communication step (it refuses a system
    without its SimulationInformation)."""
    ann = ET.SubElement(ET.SubElement(system, _q("ssd", "Annotations")), _q("ssc", "Annotation"),
                        type="org.openmodelica")
    info = ET.SubElement(ET.SubElement(ann, _q("oms", "Annotations")), _q("oms", "SimulationInformation"))
    ET.SubElement(info, _q("oms", "FixedStepMaster"), description="oms-ma", stepSize=_num(step))


def _ssv(entries) -> str:
    root = ET.Element(_q("ssv", "ParameterSet"), version="1.0", name=PARAMETER_SET)
    params = ET.SubElement(root, _q("ssv", "Parameters"))
    for name, typ, value in entries:
        p = ET.SubElement(params, _q("ssv", "Parameter"), name=name)
        _type_element(p, "ssv", typ, value=value)
    ET.indent(root)
    return ET.tostring(root, encoding="unicode", xml_declaration=True)


def system_ssv_xml(sc: Scenario) -> str:
    """The system's parameter set: every FMU instance's parameters and start values,
    named "instance.variable" (the form ``fmpy.ssp.simulate_ssp`` takes as its
    ``parameter_set``: ``fmpy.ssp.ssd.read_ssv(archive, SYSTEM_SSV)``).

    Parameters
    ----------
    sc : cosim.scenario.Scenario
        The validated scenario.

    Returns
    -------
    str
        The XML text.
    """
    return _ssv((f"{name}.{vname}", cfg.variables[vname].type, value)
                for name, cfg in sc.fmus.items() for vname, value in {**cfg.parameters, **cfg.start}.items())


def ssv_xml(name: str, cfg) -> str:
    """The ``.ssv`` parameter set of one FMU instance (parameters and start values).

    Parameters
    ----------
    name : str
        The component name (the set itself is named ``PARAMETER_SET``, as every set of
        the archive: ecos applies the sets of that name of all components at once).
    cfg : cosim.scenario.FMUConfig
        The FMU instance.

    Returns
    -------
    str
        The XML text.
    """
    return _ssv((vname, cfg.variables[vname].type, value) for vname, value in {**cfg.parameters, **cfg.start}.items())


def _held_signals(sc: Scenario, table_backend: str) -> list[str]:
    """The signals the table holds as samples at the communication points (a native
    table keeps a table signal's rows and a ramp's corners; a constant is exact held)."""
    return [name for name, s in sc.signals.items()
            if s.kind != "constant" and (table_backend != "native" or not _breakpoints(s.signal))]


def ssp_limits(sc: Scenario, table_backend: str = "native") -> list[str]:
    """One line for each part of a scenario an SSP 1.0 archive cannot hold.

    Parameters
    ----------
    sc : cosim.scenario.Scenario
        The validated scenario.
    table_backend : str
        "native" or "python": the backend of the signal table FMU.

    Returns
    -------
    list of str
        Events, checks, signals exported only as their samples at the communication
        points, a stepping order other than Jacobi, iterated loops; empty: the archive
        holds the whole scenario.
    """
    out = []
    ex = sc.experiment
    if sc.events:
        times = ", ".join(f"{e.time:g}" for e in sc.events)
        out.append(f"[[event]]: {len(sc.events)} event(s) at t = {times} s not exported (an SSP has no events)")
    if sc.checks:
        names = ", ".join(c.name for c in sc.checks)
        out.append(f"[[check]]: {len(sc.checks)} check(s) ({names}) not exported (an SSP has no checks)")
    held = _held_signals(sc, table_backend)
    if held:
        out.append(f"[signal.{', signal.'.join(held)}]: exported as samples at the communication points "
                   f"(the signal table holds them between points), not as the signal itself")
    if ex.algorithm != "jacobi" and len(sc.fmus) > 1:
        out.append(f"[experiment] algorithm = {ex.algorithm!r}: an SSP holds no stepping order (fixed-step "
                   "tools step Jacobi, each connection one step late)")
    if ex.loops == "iterate":
        out.append("[experiment] loops = 'iterate': an SSP holds no loop iteration")
    return out


def _limits(sc: Scenario, table_backend: str, strict: bool, path: Path) -> None:
    """Print ``ssp_limits`` to stderr, one ``warning:`` line each; under ``strict`` refuse
    the export instead (ScenarioError, one line)."""
    import sys

    lines = ssp_limits(sc, table_backend)
    if lines and strict:
        raise ScenarioError(f"{path.name}: --strict: the SSP cannot hold {len(lines)} part(s) of the scenario: "
                            + "; ".join(lines))
    for line in lines:
        print(f"warning: {path.name}: {line}", file=sys.stderr)


def _export_backend(backend: str | None) -> str | None:
    """"auto": the native backend where a C compiler is found, else the scenario's own."""
    if backend != "auto":
        return backend
    from fmu_build.builtin import native_compiler_found

    return "native" if native_compiler_found() else None


def export_ssp(scenario, path, overrides: dict | None = None, backend: str | None = "auto",
               strict: bool = False) -> Path:
    """Write a scenario as an SSP 1.0 archive.

    Parameters
    ----------
    scenario : path-like or cosim.scenario.Scenario
        A scenario file (loaded with ``overrides`` and ``backend``) or a loaded scenario.
    path : path-like
        The ``.ssp`` file to write (replaced atomically).
    overrides : dict, optional
        Dotted-key overrides of the scenario file (``cosim.scenario.apply_override``).
    backend : str or None, optional
        Backend of the scenario's built-in FMUs: "native" (self-contained C FMUs any
        tool runs without Python), "python", None (as the scenario says) or "auto"
        (the default: native where a C compiler is found, else as the scenario says).
    strict : bool, optional
        Refuse a scenario with parts the archive cannot hold (``ssp_limits``) instead
        of writing a ``warning:`` line on stderr for each.

    Returns
    -------
    pathlib.Path
        The archive's path.

    Raises
    ------
    cosim.scenario.ScenarioError
        For a bad scenario, a refusal under ``strict`` or an archive that cannot be
        written (one line).
    """
    backend = _export_backend(backend)
    sc = scenario if isinstance(scenario, Scenario) else load(Path(scenario), overrides, backend=backend)
    table_backend = "native" if backend == "native" else "python"
    path = Path(path)
    _limits(sc, table_backend, strict, path)
    sources, files = {}, {}
    for name, cfg in sc.fmus.items():
        arc = f"resources/{cfg.path.name}"
        if files.get(arc, cfg.path) != cfg.path:  # two different FMUs with one file name
            arc = f"resources/{name}_{cfg.path.name}"
        files[arc] = cfg.path
        sources[name] = arc
    with tempfile.TemporaryDirectory(prefix="eha_ssp_") as tmp:
        table = _table_fmu(sc, tmp, table_backend, files)
        texts = {"SystemStructure.ssd": ssd_xml(sc, sources, table)}
        for name, cfg in sc.fmus.items():
            if cfg.parameters or cfg.start:
                texts[f"resources/{name}.ssv"] = ssv_xml(name, cfg)
        if any(cfg.parameters or cfg.start for cfg in sc.fmus.values()):
            texts[SYSTEM_SSV] = system_ssv_xml(sc)
        _write_archive(path, texts, files)
    return path


def _table_fmu(sc: Scenario, tmp: str, table_backend: str, files: dict) -> dict | None:
    """Build the signal table FMU of the scenario's signals into ``tmp``, enter it into
    ``files`` (archive name -> file) and return its component (see ``ssd_xml``); None
    without signals."""
    sampled = _signal_table(sc)
    if sampled is None:
        return None
    from fmu_build.builtin import build_signal_table  # a built-in FMU kind, built on demand

    from .signals import EPS

    columns, times, rows, targets = sampled
    name = _TABLE_COMPONENT
    while name in sc.fmus:
        name += "_"
    fmu = build_signal_table(tmp, columns, times, rows, model=_TABLE_MODEL, backend=table_backend, time_slack=EPS)
    arc = f"resources/{name}.fmu"
    files[arc] = fmu
    return {"name": name, "source": arc, "columns": columns, "targets": targets}


def _write_archive(path: Path, texts: dict, files: dict) -> None:
    """Write the archive atomically: ``texts`` (name -> text) and ``files`` (name -> file)."""
    tmp_path = path.with_name(f".{path.name}.tmp")
    try:
        path.parent.mkdir(parents=True, exist_ok=True)
        with zipfile.ZipFile(tmp_path, "w", zipfile.ZIP_DEFLATED) as z:
            for arc, text in texts.items():
                z.writestr(arc, text)
            for arc, src in files.items():
                z.write(src, arc)
        tmp_path.replace(path)
    except OSError as e:
        tmp_path.unlink(missing_ok=True)
        raise ScenarioError(f"{path}: cannot write the SSP archive ({e.strerror or e})") from None


# --- import ------------------------------------------------------------------------------

_EXTRACTED: list[str] = []


def _cleanup() -> None:
    for d in _EXTRACTED:
        shutil.rmtree(d, ignore_errors=True)
    _EXTRACTED.clear()


atexit.register(_cleanup)


def _parse(path: Path, what: str) -> ET.Element:
    try:
        return ET.parse(path).getroot()
    except FileNotFoundError:
        raise ScenarioError(f"{path}: no such {what}") from None
    except (ET.ParseError, OSError) as e:
        raise ScenarioError(f"{path.name}: cannot read the {what} ({e})") from None


def _typed_value(el: ET.Element, prefix: str, where: str):
    for tag, conv in (("Real", float), ("Integer", int), ("Boolean", None), ("String", str)):
        node = el.find(f"{prefix}:{tag}", NS) if prefix != "osp" else el.find(f"{{{OSP_NS}}}{tag}")
        if node is not None:
            text = node.get("value")
            if text is None:
                raise ScenarioError(f"{where}: {tag} without a value")
            if conv is None:
                return text.strip().lower() in ("true", "1")
            try:
                return conv(text)
            except ValueError:
                raise ScenarioError(f"{where}: {tag} value {text!r} is not a {tag}") from None
    raise ScenarioError(f"{where}: no Real, Integer, Boolean or String value")


def _ssv_values(root: ET.Element, where: str) -> dict:
    out = {}
    for p in root.findall("ssv:Parameters/ssv:Parameter", NS):
        name = p.get("name")
        out[name] = _typed_value(p, "ssv", f"{where}: parameter {name}")
    return out


def _causalities(fmu: Path) -> tuple[dict[str, str], str]:
    from fmpy import read_model_description

    try:
        md = read_model_description(str(fmu), validate=False)
    except Exception as e:
        raise ScenarioError(f"{fmu.name}: cannot read its model description ({e})") from None
    return {v.name: v.causality for v in md.modelVariables}, md.modelName


def _bind(fmu_table: dict, fmu: Path, values: dict, where: str) -> None:
    """Sort bound values into parameters and start values by the FMU's causalities."""
    caus, _ = _causalities(fmu)
    for name, value in values.items():
        if name not in caus:
            raise ScenarioError(f"{where}: parameter binding {name}: no such variable in {fmu.name}")
        table = "start" if caus[name] == "input" else "parameters"
        fmu_table.setdefault(table, {})[name] = value


def _step_multiple(step: float, base: float, where: str) -> int:
    k = step / base
    if round(k) < 1 or abs(k - round(k)) > 1e-9 * max(1.0, k):
        raise ScenarioError(f"{where}: step size {step!r} is not a whole multiple of the base step {base!r}")
    return int(round(k))


def identifier(name: str, taken) -> str:
    """The FMU name the scenario layer uses for a component name SSP or OSP allows
    (spaces, dots, ...): every character that is not a letter, digit or _ becomes _,
    a leading digit gets a _ before it, and a name already taken gets _2, _3, ...

    Parameters
    ----------
    name : str
        The component (or simulator) name.
    taken : collection of str
        The names given so far.

    Returns
    -------
    str
        ``name`` itself when it is an identifier other than "signal".
    """
    base = re.sub(r"\W", "_", name, flags=re.ASCII) or "_"
    if base[0].isdigit() or base == "signal":
        base = "_" + base
    out, k = base, 2
    while out in taken:
        out, k = f"{base}_{k}", k + 1
    return out


def _ssd_raw(ssd: Path, base: Path, names: dict | None = None) -> dict:
    """The raw scenario dict of an SSD whose resources resolve against ``base``;
    ``names`` receives {component name: FMU name} (``identifier``)."""
    names = {} if names is None else names
    root = _parse(ssd, "system structure description")
    if root.tag != _q("ssd", "SystemStructureDescription"):
        raise ScenarioError(f"{ssd.name}: not an SSP 1.0 system structure description")
    where = ssd.name
    system = root.find("ssd:System", NS)
    if system is None:
        raise ScenarioError(f"{where}: no System")
    raw: dict = {"experiment": {}, "fmu": {}, "connection": []}
    step = _ssd_experiment(root.find("ssd:DefaultExperiment", NS), raw["experiment"])
    for tag in ("System", "SignalDictionaryReference"):
        nested = system.find(f"ssd:Elements/ssd:{tag}", NS)
        if nested is not None:
            raise ScenarioError(f"{where}: element {nested.get('name')!r} is an ssd:{tag}; only FMU "
                                "components at the top level are supported")
    signals: dict = {}
    for comp in system.findall("ssd:Elements/ssd:Component", NS):
        original = comp.get("name") or ""
        name = names[original] = identifier(original, names.values())
        table = _ssd_component(comp, base, step, f"{where}: component {original}", name, signals)
        if table is not None:
            raw["fmu"][name] = table
    for c in system.findall("ssd:Connections/ssd:Connection", NS):
        a, av, b, bv = (c.get(k) for k in ("startElement", "startConnector", "endElement", "endConnector"))
        a, b = names.get(a, a), names.get(b, b)
        if a in signals:
            signals[a][av].setdefault("to", []).append(f"{b}.{bv}")
        else:
            raw["connection"].append(_ssd_connection(c, f"{a}.{av}", f"{b}.{bv}"))
    raw["signal"] = {s: spec for comp in signals.values() for s, spec in comp.items() if spec.get("to")}
    return raw


def _ssd_experiment(de: ET.Element | None, experiment: dict) -> float | None:
    """Start and stop time of a DefaultExperiment into ``experiment``, and the base step
    of its OSP ``FixedStepAlgorithm`` (returned; None without one)."""
    if de is None:
        return None
    for attr, key in (("startTime", "start_time"), ("stopTime", "stop_time")):
        if de.get(attr) is not None:
            experiment[key] = float(de.get(attr))
    alg = de.find("ssd:Annotations/ssc:Annotation/osp:Algorithm/osp:FixedStepAlgorithm", NS)
    if alg is None:
        return None
    experiment["step_size"] = step = float(alg.get("baseStepSize"))
    return step


def _ssd_component(comp: ET.Element, base: Path, step: float | None, w: str, name: str,
                   signals: dict) -> dict | None:
    """The ``[fmu]`` table of one SSD component: its source, bound values, step multiple
    (from an OSP ``StepSizeHint``). A signal table component goes into ``signals``
    instead (None)."""
    source = comp.get("source")
    if comp.get("type", "application/x-fmu-sharedlibrary") != "application/x-fmu-sharedlibrary":
        raise ScenarioError(f"{w}: type {comp.get('type')!r} is not supported (FMUs only)")
    fmu = (base / source).resolve()
    if not fmu.is_file():
        raise ScenarioError(f"{w}: source {source!r}: no such file in the archive")
    if _causalities(fmu)[1] == _TABLE_MODEL:
        signals.update(_table_signals(name, fmu))
        return None
    table = {"source": str(fmu)}
    for b in comp.findall("ssd:ParameterBindings/ssd:ParameterBinding", NS):
        if b.get("source"):
            values = _ssv_values(_parse(base / b.get("source"), "parameter values file"), f"{w}: {b.get('source')}")
        else:
            inline = b.find("ssd:ParameterValues/ssv:ParameterSet", NS)
            values = _ssv_values(inline, w) if inline is not None else {}
        prefix = b.get("prefix") or ""
        values = {k[len(prefix):] if prefix and k.startswith(prefix) else k: v for k, v in values.items()}
        _bind(table, fmu, values, w)
    hint = comp.find("ssd:Annotations/ssc:Annotation/osp:StepSizeHint", NS)
    if hint is not None:
        if step is None:
            raise ScenarioError(f"{w} has a step size hint but the system no base step")
        table["step_multiple"] = _step_multiple(float(hint.get("value")), step, w)
    return table


def _ssd_connection(c: ET.Element, src: str, dst: str) -> dict:
    """A ``[[connection]]`` of an ``ssd:Connection``: its linear transformation and
    ``suppressUnitConversion``."""
    conn = {"from": src, "to": dst}
    lt = c.find("ssc:LinearTransformation", NS)
    if lt is not None:
        conn["factor"] = float(lt.get("factor", 1.0))
        conn["offset"] = float(lt.get("offset", 0.0))
    if c.get("suppressUnitConversion", "false").strip().lower() in ("true", "1"):
        conn["convert"] = False
    return conn


def _table_signals(component: str, fmu: Path) -> dict:
    """Signals of a signal table FMU: {component: {column: signal table}}."""
    import csv

    folder = Path(tempfile.mkdtemp(prefix="eha_ssp_table_"))
    _EXTRACTED.append(str(folder))
    with zipfile.ZipFile(fmu) as z:
        z.extract("resources/table.csv", folder)
    table = folder / "resources" / "table.csv"
    with open(table, newline="") as fh:
        header = next(csv.reader(fh))
    return {component: {col: {"kind": "table", "file": str(table), "column": col, "interpolation": "previous"}
                        for col in header[1:]}}


def _osp_raw(xml: Path, names: dict | None = None) -> dict:
    """The raw scenario dict of an OSP system structure; ``names`` receives
    {simulator name: FMU name} (``identifier``)."""
    names = {} if names is None else names
    root = _parse(xml, "OSP system structure")
    q = f"{{{OSP_NS}}}"
    if root.tag != f"{q}OspSystemStructure":
        raise ScenarioError(f"{xml.name}: not an OspSystemStructure (namespace {OSP_NS})")
    base = xml.resolve().parent
    raw: dict = {"experiment": {}, "fmu": {}, "connection": []}
    _osp_supported(root, q, xml.name)
    for tag, key in (("StartTime", "start_time"), ("EndTime", "stop_time")):
        text = root.findtext(f"{q}{tag}")
        if text is not None:
            try:
                raw["experiment"][key] = float(text)
            except ValueError:
                raise ScenarioError(f"{xml.name}: <{tag}> {text.strip()!r} is not a number") from None
    step_text = root.findtext(f"{q}BaseStepSize")
    step = float(step_text) if step_text is not None else None
    if step is not None:
        raw["experiment"]["step_size"] = step
    fmus: dict[str, Path] = {}
    for sim in root.findall(f"{q}Simulators/{q}Simulator"):
        original, source = sim.get("name") or "", sim.get("source")
        w = f"{xml.name}: simulator {original}"
        name = names[original] = identifier(original, names.values())
        fmu = fmus[name] = (base / source).resolve()
        if not fmu.is_file():
            raise ScenarioError(f"{w}: source {source!r}: no such file")
        table = {"source": str(fmu)}
        values = {iv.get("variable"): _typed_value(iv, "osp", f"{w}: initial value {iv.get('variable')}")
                  for iv in sim.findall(f"{q}InitialValues/{q}InitialValue")}
        _bind(table, fmu, values, w)
        if sim.get("stepSize") is not None and step is not None:
            k = _step_multiple(float(sim.get("stepSize")), step, w)
            if k != 1:
                table["step_multiple"] = k
        raw["fmu"][name] = table
    raw["connection"] = _OspConnections(root, xml, names, fmus).resolve()
    return raw


#: The namespace of OspModelDescription files (an FMU's variable groups).
OSP_MD_NS = "http://opensimulationplatform.com/MSMI/OSPModelDescription"


class _OspConnections:
    """The connections of an OSP system structure, each as ``[[connection]]``:
    ``VariableConnection`` as it is, ``VariableGroupConnection`` resolved through the
    simulators' OspModelDescription files (``<model name>_OspModelDescription.xml``
    beside the structure or the FMU, as libcosim reads them) into its variables pair by
    pair in document order (nested groups depth first), ``SignalConnection`` through a
    ``LinearTransformation`` function into one connection with its factor and offset.
    Each pair runs from the output to the input, whichever end OSP names first."""

    def __init__(self, root: ET.Element, xml: Path, names: dict, fmus: dict[str, Path]):
        self.root, self.xml, self.names, self.fmus = root, xml, names, fmus
        self.q = f"{{{OSP_NS}}}"
        self.causality = {name: _causalities(fmu)[0] for name, fmu in fmus.items()}
        self.groups: dict[str, dict] = {}

    def resolve(self) -> list[dict]:
        q, out = self.q, []
        for vc in self.root.findall(f"{q}Connections/{q}VariableConnection"):
            ends = [self._end(v) for v in vc.findall(f"{q}Variable")]
            if len(ends) != 2:
                raise ScenarioError(f"{self.xml.name}: a VariableConnection needs two Variable elements")
            out.append(self._pair(*ends))
        for gc in self.root.findall(f"{q}Connections/{q}VariableGroupConnection"):
            out += self._group_pairs(gc)
        out += self._signals()
        return out

    def _end(self, v: ET.Element) -> tuple[str, str]:
        sim = v.get("simulator")
        return self.names.get(sim, sim), v.get("name")

    def _pair(self, a: tuple[str, str], b: tuple[str, str]) -> dict:
        if self.causality.get(a[0], {}).get(a[1]) == "input":  # OSP does not fix the order of the two ends
            a, b = b, a
        return {"from": f"{a[0]}.{a[1]}", "to": f"{b[0]}.{b[1]}"}

    def _group(self, el: ET.Element) -> tuple[str, list[str]]:
        """(type, variables) of the variable group a ``VariableGroup`` element names."""
        fmu, name = self._end(el)
        if fmu not in self.fmus:
            raise ScenarioError(f"{self.xml.name}: VariableGroup {name!r}: no simulator {el.get('simulator')!r}")
        groups = self.groups.get(fmu)
        if groups is None:
            groups = self.groups[fmu] = self._model_groups(fmu)
        if name not in groups:
            raise ScenarioError(f"{self.xml.name}: simulator {el.get('simulator')}: no variable group {name!r} "
                                f"in its OspModelDescription (groups: {', '.join(sorted(groups)) or 'none'})")
        group = groups[name]
        refs = [v.get("ref") or v.get("name") for v in group.iter(f"{{{OSP_MD_NS}}}Variable")]
        return _local(group.tag), refs

    def _model_groups(self, fmu: str) -> dict[str, ET.Element]:
        """Group name -> element of an FMU's OspModelDescription file."""
        path = self.fmus[fmu]
        model = _causalities(path)[1]
        for folder in (self.xml.resolve().parent, path.parent):
            for stem in dict.fromkeys((model, path.stem)):
                candidate = folder / f"{stem}_OspModelDescription.xml"
                if candidate.is_file():
                    top = _parse(candidate, "OspModelDescription").find(f"{{{OSP_MD_NS}}}VariableGroups")
                    return {el.get("name"): el for el in (top.iter() if top is not None else ())
                            if el is not top and el.get("name") and _local(el.tag) != "Variable"}
        raise ScenarioError(f"{self.xml.name}: simulator {fmu}: a VariableGroupConnection needs its "
                            f"{model}_OspModelDescription.xml beside the structure or {path.name}; none found")

    def _group_pairs(self, gc: ET.Element) -> list[dict]:
        ends = gc.findall(f"{self.q}VariableGroup")
        if len(ends) != 2:
            raise ScenarioError(f"{self.xml.name}: a VariableGroupConnection needs two VariableGroup elements")
        (ta, va), (tb, vb) = (self._group(e) for e in ends)
        label = " - ".join(f"{e.get('simulator')}.{e.get('name')}" for e in ends)
        if ta != tb or len(va) != len(vb):
            raise ScenarioError(f"{self.xml.name}: VariableGroupConnection {label}: groups of different kinds "
                                f"({ta} of {len(va)} variables, {tb} of {len(vb)})")
        (a, _), (b, _) = (self._end(e) for e in ends)
        return [self._pair((a, x), (b, y)) for x, y in zip(va, vb)]

    def _signals(self) -> list[dict]:
        """Each ``LinearTransformation`` function's input source to its output's targets."""
        q, src, dst = self.q, {}, {}
        for sc in self.root.findall(f"{q}Connections/{q}SignalConnection"):
            var, sig = sc.find(f"{q}Variable"), sc.find(f"{q}Signal")
            if var is None or sig is None:
                raise ScenarioError(f"{self.xml.name}: a SignalConnection needs a Variable and a Signal")
            end, fn = self._end(var), sig.get("function")
            if sig.get("name") == "in":
                src[fn] = end
            else:
                dst.setdefault(fn, []).append(end)
        out, functions = [], self.root.findall(f"{q}Functions/{q}LinearTransformation")
        unknown = sorted((set(src) | set(dst)) - {lt.get("name") for lt in functions}, key=str)
        if unknown:
            raise ScenarioError(f"{self.xml.name}: SignalConnection to function {unknown[0]!r}: no such function "
                                "in <Functions>")
        for lt in functions:
            fn = lt.get("name")
            if fn in dst and fn not in src:
                raise ScenarioError(f"{self.xml.name}: function {fn!r}: its output is connected, its input 'in' not")
            for a, av in dst.get(fn, []):
                s, sv = src[fn]
                out.append({"from": f"{s}.{sv}", "to": f"{a}.{av}", "factor": float(lt.get("factor", 1.0)),
                            "offset": float(lt.get("offset", 0.0))})
        return out


#: OSP functions the master does not run (an input fed by several outputs).
OSP_UNSUPPORTED = ("Sum", "VectorSum")


def _osp_supported(root: ET.Element, q: str, name: str) -> None:
    """Refuse, in one line, an OSP structure with parts the master would drop: an
    algorithm other than fixedStep, a Sum or VectorSum function (and the signal group
    connections only a VectorSum has)."""
    algorithm = (root.findtext(f"{q}Algorithm") or "fixedStep").strip()
    if algorithm != "fixedStep":
        raise ScenarioError(f"{name}: <Algorithm>{algorithm}</Algorithm> is not supported (this master runs "
                            "fixedStep only)")
    functions = root.find(f"{q}Functions")
    found = [f"function {f.get('name')!r} ({_local(f.tag)})" for f in (functions if functions is not None else ())
             if _local(f.tag) != "LinearTransformation"]
    groups = root.findall(f"{q}Connections/{q}SignalGroupConnection")
    if groups:
        found.append(f"{len(groups)} SignalGroupConnection")
    if found:
        raise ScenarioError(f"{name}: {', '.join(found)} not supported (the master feeds each input from one "
                            "output; a sum of outputs has no such connection): use LinearTransformation functions, "
                            "VariableConnection or VariableGroupConnection")


def _local(tag: str) -> str:
    return tag.rpartition("}")[2]


def _merge(raw: dict, extra: dict) -> None:
    """Merge the TOML beside a system into its raw dict (the TOML wins)."""
    for key, value in extra.items():
        if key == "fmu" and isinstance(value, dict):
            for name, spec in value.items():
                target = raw["fmu"].setdefault(name, {})
                for k, v in spec.items():
                    if k in ("parameters", "start") and isinstance(v, dict):
                        target.setdefault(k, {}).update(v)
                    else:
                        target[k] = v
        elif key == "experiment" and isinstance(value, dict):
            raw["experiment"].update(value)
        elif key == "connection" and isinstance(value, list):
            # a connection between the same two ends replaces the system's (the TOML
            # the system was exported from may stand beside it)
            ends = {(c.get("from"), c.get("to")) for c in value if isinstance(c, dict)}
            raw["connection"] = [c for c in raw["connection"] if (c["from"], c["to"]) not in ends] + value
        elif key == "signal" and isinstance(value, dict):
            raw.setdefault("signal", {}).update(value)
        else:
            raw[key] = value
    # A start value of an input that a signal now drives would be overwritten at t0 anyway.
    driven = {t for s in raw.get("signal", {}).values() if isinstance(s, dict) for t in s.get("to", [])}
    for name, spec in raw["fmu"].items():
        for var in list(spec.get("start", {})):
            if f"{name}.{var}" in driven:
                del spec["start"][var]


def _default_stop(raw: dict) -> None:
    """Stop time from the first FMU's DefaultExperiment when the system gives none."""
    from fmpy import read_model_description

    if "stop_time" in raw["experiment"]:
        return
    for spec in raw["fmu"].values():
        de = read_model_description(spec["source"], validate=False).defaultExperiment
        if de is not None and de.stopTime is not None:
            raw["experiment"]["stop_time"] = float(de.stopTime)
            return


def load_system(path, overrides: dict | None = None, backend: str | None = None) -> Scenario:
    """Load an SSP archive, an SSD or an OSP system structure as a scenario.

    Parameters
    ----------
    path : path-like
        ``.ssp``, ``.ssd`` or ``OspSystemStructure.xml`` (any ``.xml`` in the OSP
        namespace). A ``.toml`` with the same stem beside it is merged in.
    overrides : dict, optional
        Dotted-key overrides applied last (``cosim.scenario.apply_override``).
    backend : str, optional
        "python" or "native": the backend of built-in sources the TOML beside names.

    Returns
    -------
    cosim.scenario.Scenario
        The validated scenario; relative paths of the TOML resolve against its folder.

    Raises
    ------
    cosim.scenario.ScenarioError
        One line naming the file and what is wrong.
    """
    raw, named = read_system(path)
    for key, value in (overrides or {}).items():
        apply_override(raw, str(key), value, label=f"{Path(path).name}: override")
    return from_dict(raw, named, backend=backend)


def read_system(path, names: dict | None = None) -> tuple[dict, Path]:
    """The raw scenario of a system file, before validation (see ``load_system``).

    Parameters
    ----------
    path : path-like
        ``.ssp``, ``.ssd`` or OSP ``.xml``.
    names : dict, optional
        Receives {component name: FMU name}: the names a scenario uses for the
        components (``identifier``: ``DP Controller`` becomes ``DP_Controller``).

    Returns
    -------
    (dict, Path)
        The raw scenario tables (``fmu`` sources are paths of the FMU files), with
        the ``.toml`` beside merged in; and the file that names it in messages (that
        ``.toml``, or the system file).

    Raises
    ------
    cosim.scenario.ScenarioError
        One line naming the file and what is wrong.
    """
    path = Path(path)
    if not path.is_file():
        raise ScenarioError(f"{path}: no such file")
    suffix = path.suffix.lower()
    if suffix == ".ssp":
        folder = tempfile.mkdtemp(prefix="eha_ssp_")
        _EXTRACTED.append(folder)
        try:
            with zipfile.ZipFile(path) as z:
                z.extractall(folder)
        except (zipfile.BadZipFile, OSError) as e:
            raise ScenarioError(f"{path.name}: not a readable SSP archive ({e})") from None
        ssd = Path(folder) / "SystemStructure.ssd"
        if not ssd.is_file():
            raise ScenarioError(f"{path.name}: the archive has no SystemStructure.ssd")
        raw = _ssd_raw(ssd, Path(folder), names)
    elif suffix == ".ssd":
        raw = _ssd_raw(path, path.resolve().parent, names)
    elif suffix == ".xml":
        raw = _osp_raw(path, names)
    else:
        raise ScenarioError(f"{path.name}: not an .ssp, .ssd or OSP .xml system")
    beside = path.with_suffix(".toml")
    if beside.is_file():
        _merge(raw, read_toml(beside))
    if not raw.get("signal"):
        raw.pop("signal", None)
    _default_stop(raw)
    return raw, (beside if beside.is_file() else path)


def main(argv: list[str] | None = None) -> int:
    """``python -m cosim.ssp export SCENARIO.toml SYSTEM.ssp [--set KEY=VALUE ...]``.

    Parameters
    ----------
    argv : list of str, optional
        The arguments (default ``sys.argv[1:]``).

    Returns
    -------
    int
        The exit code: 0 written, 2 a bad scenario or an unwritable archive.
    """
    import argparse
    import sys

    from model.cli import CommandParser

    from .scenario import parse_override

    ap = CommandParser(
        prog="python -m cosim.ssp",
        description="Export a scenario as an SSP 1.0 archive (SystemStructure.ssd, the FMUs, .ssv "
                    "parameter sets, the generated signals as a signal table FMU).",
        epilog="example: python -m cosim.ssp export scenarios/fig10_ftc_leak.toml build/fig10.ssp\n"
               "run it again with: python -m cosim.run build/fig10.ssp",
        formatter_class=argparse.RawDescriptionHelpFormatter)
    ap.add_argument("command", choices=["export"], help="what to do")
    ap.add_argument("scenario", help="scenario file (.toml)")
    ap.add_argument("ssp", help="the .ssp archive to write")
    ap.add_argument("--set", dest="sets", metavar="KEY=VALUE", action="append", default=[],
                    help="override a dotted key of the scenario (TOML syntax)")
    ap.add_argument("--strict", action="store_true",
                    help="refuse a scenario with parts an SSP cannot hold (events, checks, signals other than "
                         "tables, a stepping order) instead of a warning line for each")
    ap.add_argument("--backend", choices=["auto", "native", "python"], default="auto",
                    help="backend of the built-in FMUs in the archive (default auto: native where a C "
                         "compiler is found, so the archive runs in tools without Python)")
    args = ap.parse_args(argv)
    try:
        overrides = dict(parse_override(s) for s in args.sets)
        out = export_ssp(args.scenario, args.ssp, overrides, backend=args.backend, strict=args.strict)
    except ScenarioError as e:
        print(f"error: {e}", file=sys.stderr)
        return 2
    print(out)
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
