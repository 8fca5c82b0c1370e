"""System files of other tools read as raw scenarios: SSP 1.0 archives, SSDs and OSP
system structures.

``read_system(path)`` reads an ``.ssp`` archive, an ``.ssd`` file or an
``OspSystemStructure.xml`` into the raw tables of a scenario, which
``cosim.scenario.load`` validates, so ``cosim.run`` runs them directly. A TOML file
beside it with the same stem (``system.toml`` beside ``system.ssp``) adds signals,
events, checks and output, and may override the experiment and the FMUs' parameters.
Honoured: components and their sources, parameter bindings (``.ssv`` files or inline values), connections with linear
transformations, the default experiment, per-component step sizes (OSP's
``stepSize`` or ``StepSizeHint``, as a whole multiple of the base step). From an OSP
structure also ``StartTime``/``EndTime``, variable group connections (resolved through
the OspModelDescription files, as libcosim does) and signal connections through
``LinearTransformation`` functions; ``Sum``/``VectorSum`` functions and an algorithm
other than fixedStep are refused in one line. A signal table
component written by ``export_ssp`` turns back into ``table`` signals, so a scenario
exported and imported again runs as before.


This module imports nothing of ``cosim.scenario``: the scenario loader reads system
files through it, and ``cosim.ssp`` (the export) builds on both.
"""
from __future__ import annotations

import atexit
import re
import shutil
import tempfile
import zipfile
from pathlib import Path
from xml.etree import ElementTree as ET

from fmu_build.catalog import TABLE_MODEL
from model.validation import read_toml

from .errors import ScenarioError

__all__ = ["NS", "OSP_NS", "SSP_SUFFIXES", "identifier", "qname", "read_system"]

#: File suffixes of system files: SSP archives, SSDs, OSP structures (any ``.xml``).
SSP_SUFFIXES = (".ssp", ".ssd", ".xml")

NS = {
    "ssd": "http://ssp-standard.org/SSP1/SystemStructureDescription",
    "ssc": "http://ssp-standard.org/SSP1/SystemStructureCommon",
    "ssv": "http://ssp-standard.org/SSP1/SystemStructureParameterValues",
    "osp": "http://opensimulationplatform.com/SSP/OSPAnnotations",
    "oms": "https://raw.githubusercontent.com/OpenModelica/OMSimulator/master/schema/oms.xsd",
}
OSP_NS = "http://opensimulationplatform.com/MSMI/OSPSystemStructure"
for _prefix, _uri in NS.items():
    ET.register_namespace(_prefix, _uri)


def qname(prefix: str, tag: str) -> str:
    """The ElementTree name of an element or attribute of one of the namespaces.

    Parameters
    ----------
    prefix : str
        A key of ``NS`` ("ssd", "ssc", "ssv", "osp", "oms").
    tag : str
        The local name.

    Returns
    -------
    str
        ``{namespace}tag``.
    """
    return f"{{{NS[prefix]}}}{tag}"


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
    if root.tag != qname("ssd", "SystemStructureDescription"):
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
    if _causalities(fmu)[1] == TABLE_MODEL:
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
        _merge(raw, read_toml(beside, "scenario file", ScenarioError))
    if not raw.get("signal"):
        raw.pop("signal", None)
    _default_stop(raw)
    return raw, (beside if beside.is_file() else path)
