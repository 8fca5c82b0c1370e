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
``OspSystemStructure.xml`` as a scenario (``cosim.scenario.load``; what is read and
honoured is in ``cosim.systems``).

The scenario's algorithm is kept (Gauss-Seidel by default); other tools' fixed-step
masters (libcosim, ``fmpy.ssp``) step Jacobi, which delays every connection by one
communication step.
"""
from __future__ import annotations

import tempfile
import zipfile
from pathlib import Path
from xml.etree import ElementTree as ET

from fmu_build.catalog import TABLE_MODEL

from .scenario import SSP_SUFFIXES, Scenario, ScenarioError, load
from .systems import qname

__all__ = ["export_ssp", "load_system", "ssd_xml", "ssv_xml", "system_ssv_xml",
           "ssp_limits", "PARAMETER_SET", "SYSTEM_SSV", "main"]


_TABLE_COMPONENT = "signals"
#: Name of every parameter set of an exported archive: each component's ``.ssv`` and the
#: system's ``SYSTEM_SSV`` (ecos applies one set, chosen by this name).
PARAMETER_SET = "scenario"
#: The system-level parameter set: every component's values under "component.variable".
SYSTEM_SSV = "resources/system.parameters.ssv"
_BASE_UNITS = ("kg", "m", "s", "A", "K", "mol", "cd", "rad")


def _num(x: float) -> str:
    return repr(float(x))


# --- export ------------------------------------------------------------------------------


def _type_element(parent, prefix: str, typ: str, unit: str | None = None, value=None):
    tag = {"Real": "Real", "Integer": "Integer", "Boolean": "Boolean", "Enumeration": "Integer"}.get(typ, "String")
    el = ET.SubElement(parent, qname(prefix, tag))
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
    c = ET.SubElement(conns, qname("ssd", "Connector"), name=v.name, kind=v.causality)
    if v.type == "Enumeration":
        ET.SubElement(c, qname("ssc", "Enumeration"), name=_enumeration(cfg, v.name, enums))
    else:
        _type_element(c, "ssc", v.type, v.unit)


def _component(elements, name: str, cfg, source: str, wanted: set[str], step: float, enums: dict) -> None:
    """The ``ssd:Component`` of one FMU instance: its connectors (none: no element),
    its parameter binding, an OSP ``StepSizeHint`` for a step multiple."""
    comp = ET.SubElement(elements, qname("ssd", "Component"), name=name, source=source,
                         type="application/x-fmu-sharedlibrary")
    conns = ET.Element(qname("ssd", "Connectors"))
    for v in cfg.variables.values():
        if v.name in wanted:
            _connector(conns, cfg, v, enums)
    if len(conns):
        comp.append(conns)
    if cfg.parameters or cfg.start:
        binds = ET.SubElement(comp, qname("ssd", "ParameterBindings"))
        ET.SubElement(binds, qname("ssd", "ParameterBinding"), source=f"resources/{name}.ssv",
                      type="application/x-ssp-parameter-set")
    if cfg.step_multiple != 1:
        ann = ET.SubElement(ET.SubElement(comp, qname("ssd", "Annotations")), qname("ssc", "Annotation"),
                            type="com.opensimulationplatform")
        ET.SubElement(ann, qname("osp", "StepSizeHint"), value=_num(step * cfg.step_multiple))


def _table_component(elements, table: dict) -> None:
    comp = ET.SubElement(elements, qname("ssd", "Component"), name=table["name"], source=table["source"],
                         type="application/x-fmu-sharedlibrary")
    conns = ET.SubElement(comp, qname("ssd", "Connectors"))
    for col in table["columns"]:
        c = ET.SubElement(conns, qname("ssd", "Connector"), name=col["name"], kind="output")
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
    connections = ET.SubElement(system, qname("ssd", "Connections"))
    for a, av, b, bv, factor, offset, convert in links:
        c = ET.SubElement(connections, qname("ssd", "Connection"), startElement=a, startConnector=av,
                          endElement=b, endConnector=bv)
        if not convert:
            c.set("suppressUnitConversion", "true")
        if factor != 1.0 or offset != 0.0:
            ET.SubElement(c, qname("ssc", "LinearTransformation"), factor=_num(factor), offset=_num(offset))


def _enumerations(root, enums: dict) -> None:
    if not enums:
        return
    node = ET.SubElement(root, qname("ssd", "Enumerations"))
    for name, items in enums.items():
        el = ET.SubElement(node, qname("ssc", "Enumeration"), name=name)
        for item, value in items:
            ET.SubElement(el, qname("ssc", "Item"), name=item, value=str(value))


def _unit_definitions(root, sc: Scenario) -> None:
    used = {v.unit for cfg in sc.fmus.values() for v in cfg.variables.values() if v.unit}
    units = {n: u for n, u in _units(sc).items() if n in used}
    if not units:
        return
    unode = ET.SubElement(root, qname("ssd", "Units"))
    for uname, u in sorted(units.items()):
        el = ET.SubElement(unode, qname("ssc", "Unit"), name=uname)
        bu = u.baseUnit
        attrib = {k: str(getattr(bu, k)) for k in _BASE_UNITS if bu is not None and getattr(bu, k, 0)}
        if bu is not None and float(bu.factor) != 1.0:
            attrib["factor"] = _num(bu.factor)
        if bu is not None and float(bu.offset) != 0.0:
            attrib["offset"] = _num(bu.offset)
        ET.SubElement(el, qname("ssc", "BaseUnit"), attrib)


def _default_experiment(root, ex) -> None:
    """Start and stop time; the communication step in OSP's ``FixedStepAlgorithm``."""
    de = ET.SubElement(root, qname("ssd", "DefaultExperiment"), startTime=_num(ex.start_time),
                       stopTime=_num(ex.stop_time))
    ann = ET.SubElement(ET.SubElement(de, qname("ssd", "Annotations")), qname("ssc", "Annotation"),
                        type="com.opensimulationplatform")
    alg = ET.SubElement(ann, qname("osp", "Algorithm"))
    ET.SubElement(alg, qname("osp", "FixedStepAlgorithm"), baseStepSize=_num(ex.step_size))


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
    root = ET.Element(qname("ssd", "SystemStructureDescription"), version="1.0", name=sc.path.stem)
    system = ET.SubElement(root, qname("ssd", "System"), name=sc.path.stem)
    if any(cfg.parameters or cfg.start for cfg in sc.fmus.values()):
        ET.SubElement(ET.SubElement(system, qname("ssd", "ParameterBindings")), qname("ssd", "ParameterBinding"),
                      source=SYSTEM_SSV, type="application/x-ssp-parameter-set")
    elements = ET.SubElement(system, qname("ssd", "Elements"))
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
    ann = ET.SubElement(ET.SubElement(system, qname("ssd", "Annotations")), qname("ssc", "Annotation"),
                        type="org.openmodelica")
    info = ET.SubElement(ET.SubElement(ann, qname("oms", "Annotations")), qname("oms", "SimulationInformation"))
    ET.SubElement(info, qname("oms", "FixedStepMaster"), description="oms-ma", stepSize=_num(step))


def _ssv(entries) -> str:
    root = ET.Element(qname("ssv", "ParameterSet"), version="1.0", name=PARAMETER_SET)
    params = ET.SubElement(root, qname("ssv", "Parameters"))
    for name, typ, value in entries:
        p = ET.SubElement(params, qname("ssv", "Parameter"), name=name)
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
    fmu = build_signal_table(tmp, columns, times, rows, model=TABLE_MODEL, backend=table_backend, time_slack=EPS)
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


def load_system(path, overrides: dict | None = None, backend: str | None = None) -> Scenario:
    """Load an SSP archive, an SSD or an OSP system structure as a scenario
    (``cosim.scenario.load`` of a system file; ``cosim.systems.read_system`` reads it).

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
    if Path(path).suffix.lower() not in SSP_SUFFIXES:
        raise ScenarioError(f"{path}: not a system file (one of {', '.join(SSP_SUFFIXES)})")
    return load(path, overrides, backend=backend)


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
