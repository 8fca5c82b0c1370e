"""Assemble one FMU with pythonfmu: stage the runtime package and the slave script, build.

The code an FMU carries is a package of its own, ``eha_fmu_rt_<Model>_<key>``: the
runtime adapters of ``fmu_build/runtime/`` plus copies of the modules ``RUNTIME_MODULES``
lists (``model/params.py``, ``model/plant.py``, ``model/interface.py``,
``controllers/discrete.py``, ``controllers/interface.py``; relative imports intact; the
model description is written at build time by ``fmu_build/model_description.py``, which the
FMU does not carry). The key covers those files, the writer, pythonfmu's version, the model
and its configuration, so a host that has ``model`` imported never shadows the FMU's
copy (pythonfmu puts the FMU's ``resources/`` on ``sys.path``). The name is per model,
not shared between FMUs that carry the same code: a package imported from one FMU's
``resources/`` would otherwise serve the next FMU's imports from that folder, which a
host may already have deleted (fmpy's ``simulate_fmu`` does; the second FMU then fails
to instantiate). The slave script, ``eha_fmu_<Model>_<hash>.py``, is unique per model
and configuration, since pythonfmu slaves share ``sys.modules`` in one process.
"""
from __future__ import annotations

import hashlib
import json
import os
import re
import sys
import tempfile
import threading
from pathlib import Path

import pythonfmu

from . import guard
from .model_description import CO_SIMULATION_FLAGS, model_description_element

__all__ = ["OPTIONS", "RUNTIME_FILES", "RUNTIME_MODULES", "add_bytecode", "build", "packaged_source",
           "runtime_hash", "runtime_package", "source_key"]

HERE = Path(__file__).resolve().parent
ROOT = HERE.parent
RUNTIME = HERE / "runtime"

#: The FMU runtime package: module of the source tree -> (file name inside the
#: package, source). The source files import each other by these absolute names
#: (so linters, IDEs and tests follow them in the source tree); ``stage_runtime``
#: points those imports at the package's copies.
RUNTIME_MODULES = {
    "fmu_build.runtime.fmi_base": ("fmi_base.py", RUNTIME / "fmi_base.py"),
    "fmu_build.runtime.plant_slave": ("plant_slave.py", RUNTIME / "plant_slave.py"),
    "fmu_build.runtime.controller_slave": ("controller_slave.py", RUNTIME / "controller_slave.py"),
    "fmu_build.runtime.table_slave": ("table_slave.py", RUNTIME / "table_slave.py"),
    "model.params": ("params.py", ROOT / "model" / "params.py"),
    "model.plant": ("plant.py", ROOT / "model" / "plant.py"),
    "model.interface": ("model_interface.py", ROOT / "model" / "interface.py"),
    "controllers.discrete": ("discrete.py", ROOT / "controllers" / "discrete.py"),
    "controllers.interface": ("controller_interface.py", ROOT / "controllers" / "interface.py"),
}

#: Files of the FMU runtime package: name inside the package -> source.
RUNTIME_FILES = {name: src for name, src in RUNTIME_MODULES.values()}

_IMPORT = re.compile(r"^(\s*)from\s+([\w.]+)\s+import\b", re.MULTILINE)
_PROJECT = ("model", "controllers", "fmu_build", "cosim")


def packaged_source(module: str) -> str:
    """The text of a runtime module as it goes into the FMU's runtime package.

    Parameters
    ----------
    module : str
        A key of ``RUNTIME_MODULES`` (e.g. "model.plant").

    Returns
    -------
    str
        The source with every ``from <project module> import`` made relative to the
        package (``from .plant import``). ValueError naming the file when it
        imports a project module the package does not carry, or a sibling that is
        not in it, so an FMU can never import the host's copy.
    """
    name, src = RUNTIME_MODULES[module]
    text = src.read_text()
    local = {fname[:-3] for fname, _ in RUNTIME_MODULES.values()}
    package = module.rsplit(".", 1)[0]

    def repl(m):
        indent, target = m.group(1), m.group(2)
        if target.startswith("."):
            absolute = package + target if not target.startswith("..") else None
            if absolute in RUNTIME_MODULES:
                return f"{indent}from .{RUNTIME_MODULES[absolute][0][:-3]} import"
            if target[1:] in local and not target.startswith(".."):
                return m.group(0)
            raise ValueError(f"{src}: relative import {target!r} is not in the FMU runtime")
        if target in RUNTIME_MODULES:
            return f"{indent}from .{RUNTIME_MODULES[target][0][:-3]} import"
        if target.split(".")[0] in _PROJECT:
            raise ValueError(f"{src}: imports {target!r}, which the FMU runtime does not carry")
        return m.group(0)

    text = _IMPORT.sub(repl, text)
    if re.search(r"^\s*import\s+(" + "|".join(_PROJECT) + r")\b", text, re.MULTILINE):
        raise ValueError(f"{src}: 'import <project package>' cannot be packaged; use 'from'")
    return text


#: Capability flags written into <CoSimulation> (pythonfmu builder options).
OPTIONS = CO_SIMULATION_FLAGS


def _digest(parts) -> str:
    h = hashlib.sha256()
    for p in parts:
        h.update(p if isinstance(p, bytes) else str(p).encode())
        h.update(b"\0")
    return h.hexdigest()[:12]


def runtime_hash() -> str:
    """Hash of the code every FMU carries.

    Returns
    -------
    str
        12 hex digits over pythonfmu's version and the packaged runtime sources.
    """
    parts = [pythonfmu.__version__]
    for module in sorted(RUNTIME_MODULES):
        parts += [RUNTIME_MODULES[module][0], packaged_source(module)]
    return _digest(parts)


def runtime_package(model: str, key: str) -> str:
    """Name of the runtime package inside the FMU ``model`` with source key ``key``.

    Parameters
    ----------
    model : str
        FMU name.
    key : str
        ``source_key`` of the FMU.

    Returns
    -------
    str
        ``eha_fmu_rt_<model>_<key>``.
    """
    return f"eha_fmu_rt_{model}_{key}"


def source_key(model: str, config: dict | None = None) -> str:
    """Cache key of one FMU: its runtime, this builder, the model name and config.

    Parameters
    ----------
    model : str
        FMU name.
    config : dict, optional
        Controller design config (None for the plant).

    Returns
    -------
    str
        12 hex digits.
    """
    parts = [runtime_hash(), Path(__file__).read_bytes(), (HERE / "model_description.py").read_bytes(), model,
             json.dumps(config, sort_keys=True)]
    return _digest(parts)


_SCRIPT = '''"""{doc} (generated by fmu_build; edit fmu_build, not this file)."""
from {pkg}.{module} import {base}

# pythonfmu 0.7's findClass Py_DECREFs this module's __dict__ (a borrowed reference)
# on every fmi2Instantiate. A slave class without methods then has its dict freed
# and the second instantiation in a process segfaults. One pin at import and
# one per instance keep the count positive whatever else findClass leaks.
_PINS = [globals()]


class {model}({base}):
    MODEL_NAME = {model!r}
{extra}
    def __init__(self, **kwargs):
        _PINS.append(globals())
        super().__init__(**kwargs)
'''


def model_description(slave):
    """The model description of a pythonfmu slave of ours (``fmu_build.model_description``).

    Parameters
    ----------
    slave : fmu_build.runtime.fmi_base.RobustSlave
        An instance (pythonfmu's builder makes one to describe the FMU).

    Returns
    -------
    xml.etree.ElementTree.Element
        The <fmiModelDescription> root pythonfmu's builder writes, with the
        <CoSimulation> flags of ``OPTIONS`` (and pythonfmu's binary's own).
    """
    from pythonfmu._version import __version__
    from pythonfmu.fmi2slave import FMI2_MODEL_OPTIONS

    caps = {o.name: o.value for o in FMI2_MODEL_OPTIONS}
    caps.update(OPTIONS)
    caps["canNotUseMemoryManagementFunctions"] = True  # pythonfmu's binary
    return model_description_element(slave.interface, slave.interface.model_name, guid=str(slave.guid),
                                     generation_tool=f"PythonFMU {__version__}", capabilities=caps)


def _describe_with_the_build_writer(stage: Path, pkg: str, module: str, base: str) -> None:
    """Import the staged runtime's slave class ``base`` and give it ``to_xml`` from
    ``model_description``: pythonfmu's builder imports the script, whose import of the
    package then finds this module object, and calls ``to_xml``. The runtime the FMU
    carries has no model description writer."""
    import importlib

    sys.path.insert(0, str(stage))
    cls = getattr(importlib.import_module(f"{pkg}.{module}"), base)
    cls.to_xml = lambda self, model_options=None: model_description(self)


def build(model: str, kind: str, dest: Path, config: dict | None = None, resources=()) -> Path:
    """Build ``<dest>/<model>.fmu`` with pythonfmu.

    Written to a temporary file next to the target and renamed into place, so
    concurrent builders and readers never see a partial FMU.

    Parameters
    ----------
    model : str
        FMU name (modelName and modelIdentifier), an identifier.
    kind : str
        "plant", "controller" or "table".
    dest : Path
        Output folder (created).
    config : dict, optional
        The controller's design config (see ``runtime/controller_slave.py``), or a
        signal table's columns and experiment (see ``runtime/table_slave.py``).
    resources : iterable of path-like, optional
        Extra files copied into the FMU's ``resources/`` folder.

    Returns
    -------
    Path
        The FMU.
    """
    from pythonfmu import FmuBuilder

    if not model.isidentifier():
        raise ValueError(f"FMU name {model!r} must be a valid identifier (letters, digits, _)")
    dest = Path(dest)
    dest.mkdir(parents=True, exist_ok=True)
    key = source_key(model, config)
    pkg = runtime_package(model, key)
    script_name = f"eha_fmu_{model}_{key}"
    if kind == "plant":
        base, module, doc, extra = "PlantSlave", "plant_slave", "EHA plant FMU slave", ""
    elif kind == "controller":
        from controllers.interface import controller_interface

        controller_interface(model, config)  # ValueError naming a bad Ts before building
        base, module, doc = "ControllerSlave", "controller_slave", f"{model} controller FMU slave"
        extra = f"    DESIGN = __import__('json').loads({json.dumps(config, sort_keys=True)!r})\n"
    elif kind == "table":
        base, module, doc = "TableSlave", "table_slave", f"{model} signal table FMU slave"
        extra = (f"    COLUMNS = __import__('json').loads({json.dumps(config['columns'])!r})\n"
                 f"    EXPERIMENT = tuple({list(config['experiment'])!r})\n")
    else:
        raise ValueError(f"unknown FMU kind {kind!r}")

    guard.check(f"building the pythonfmu FMU {model!r} (assemble.build)")
    with tempfile.TemporaryDirectory(prefix="eha_fmu_stage_") as stage:
        stage = Path(stage)
        pdir = stage / pkg
        pdir.mkdir()
        (pdir / "__init__.py").write_text(
            '"""Runtime of the eha-cosim FMUs (copies of fmu_build/runtime and the model, '
            'controller and interface modules it imports); standard library only."""\n')
        for mod, (name, _src) in RUNTIME_MODULES.items():
            (pdir / name).write_text(packaged_source(mod))
        script = stage / f"{script_name}.py"
        script.write_text(_SCRIPT.format(doc=doc, pkg=pkg, module=module, base=base,
                                         model=model, extra=extra))
        before = set(sys.modules)
        path_before = list(sys.path)
        tmp_fmu = dest / f".{model}.{os.getpid()}.{threading.get_ident()}.{key}.tmp.fmu"
        try:
            _describe_with_the_build_writer(stage, pkg, module, base)
            out = FmuBuilder.build_FMU(script, dest=tmp_fmu, project_files=[pdir, *map(Path, resources)],
                                        **OPTIONS)
        finally:
            # The builder imports the script and the runtime package from the stage
            # directory; drop them so a later fmi2Instantiate in this process loads
            # the FMU's own copy.
            for name in set(sys.modules) - before:
                if name == script_name or name.split(".")[0] in (pkg, script_name):
                    sys.modules.pop(name, None)
            sys.path[:] = path_before
        add_bytecode(Path(out))
        final = dest / f"{model}.fmu"
        os.replace(out, final)
    return final


def add_bytecode(fmu: Path) -> None:
    """Add to ``fmu`` the bytecode of its Python files for this interpreter's version.

    One ``__pycache__/<name>.<tag>.pyc`` beside each ``resources/**.py``, hash-checked
    (PEP 552: valid whatever the file times an extraction gives, recompiled when a
    source differs), with the date of its source entry, so the same sources give the
    same FMU. A host that extracts the FMU afresh (a sweep, each
    ``eha-run``, any importer) then imports its runtime without compiling it, about
    40 ms of the FMU's instantiation; other Python versions ignore them.

    Parameters
    ----------
    fmu : Path
        An FMU file built by pythonfmu (rewritten in place).
    """
    import importlib.util
    import py_compile
    import zipfile

    with tempfile.TemporaryDirectory(prefix="eha_fmu_pyc_") as tmp, zipfile.ZipFile(fmu, "a") as z:
        have = set(z.namelist())
        for info in z.infolist():
            name = info.filename
            if not (name.startswith("resources/") and name.endswith(".py")):
                continue
            target = importlib.util.cache_from_source(name, optimization="")
            if target in have:
                continue
            src = Path(tmp, name)
            src.parent.mkdir(parents=True, exist_ok=True)
            src.write_bytes(z.read(info))
            cfile = Path(tmp, target)
            py_compile.compile(str(src), cfile=str(cfile), dfile=name, doraise=True, optimize=0,
                               invalidation_mode=py_compile.PycInvalidationMode.CHECKED_HASH)
            entry = zipfile.ZipInfo(target, date_time=info.date_time)
            entry.compress_type, entry.external_attr = info.compress_type, info.external_attr
            z.writestr(entry, cfile.read_bytes())
