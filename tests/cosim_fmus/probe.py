"""Build the "probe" test FMU (``c/probe.c``) in its capability-flag variants.

``build_probe(dest, **flags)`` compiles ``c/probe.c`` with the project's C toolchain
(``fmu_build.native.builder.compile_library``) and zips it with a model description
written here: every FMI 2.0 type (an Enumeration of the type ``Mode`` among them),
output dependencies declared (``y`` on ``u``, ``i_out`` on ``i_in``, ``b_out`` on
``b_in``, ``s_out`` on ``s_in``, ``e_out`` on ``e_in``; ``x`` and ``n`` on none), and
the capability flags given as keywords.
"""
from __future__ import annotations

import hashlib
import shutil
import tempfile
import zipfile
from pathlib import Path

HERE = Path(__file__).resolve().parent
SOURCE = HERE / "c" / "probe.c"

#: (name, type, causality, variability, start, description); value references count per type
VARIABLES = [
    ("u", "Real", "input", "continuous", "0", "input"),
    ("y", "Real", "output", "continuous", None, "k u + c"),
    ("k", "Real", "parameter", "tunable", "1", "gain"),
    ("c", "Real", "parameter", "tunable", "0", "offset"),
    ("t_end", "Real", "parameter", "fixed", "1e300", "the model ends here (fmi2Discard, terminated)"),
    ("x", "Real", "output", "continuous", None, "the time reached"),
    ("i_in", "Integer", "input", "discrete", "0", "input"),
    ("i_out", "Integer", "output", "discrete", None, "i_in"),
    ("n", "Integer", "output", "discrete", None, "steps made"),
    ("b_in", "Boolean", "input", "discrete", "false", "input"),
    ("b_out", "Boolean", "output", "discrete", None, "b_in"),
    ("strict", "Boolean", "parameter", "fixed", "true", "refuse steps past the stop time or off the grid"),
    ("terminate", "Boolean", "parameter", "fixed", "true", "at t_end: terminate (else refuse the step)"),
    ("s_in", "String", "input", "discrete", "", "input"),
    ("s_out", "String", "output", "discrete", None, "s_in"),
    ("e_in", "Enumeration", "input", "discrete", "1", "input of the enumeration type Mode"),
    ("e_out", "Enumeration", "output", "discrete", None, "e_in"),
    ("z", "Real", "output", "continuous", None, "the integral of u (extrapolated with its input derivative)"),
]
DEPENDS = {"y": "u", "i_out": "i_in", "b_out": "b_in", "s_out": "s_in", "e_out": "e_in", "x": None, "n": None,
           "z": None}
#: The enumeration type of e_in and e_out: (item, value)
MODE = (("off", 1), ("hold", 2), ("track", 3))

DEFAULT_FLAGS = {"canHandleVariableCommunicationStepSize": True, "canBeInstantiatedOnlyOncePerProcess": False,
                 "canGetAndSetFMUstate": True, "needsExecutionTool": False}


def _xml(identifier: str, guid: str, flags: dict, dependencies: bool) -> str:
    vr = {"Real": 0, "Integer": 0, "Boolean": 0, "String": 0}
    index, rows = {}, []
    for i, (name, typ, caus, var, start, desc) in enumerate(VARIABLES):
        index[name] = i + 1
        kind = "Integer" if typ == "Enumeration" else typ  # an Enumeration is an fmi2Integer
        attrs = f'name="{name}" valueReference="{vr[kind]}" causality="{caus}" variability="{var}"'
        init = ' initial="exact"' if caus == "parameter" else ""
        vr[kind] += 1
        declared = ' declaredType="Mode"' if typ == "Enumeration" else ""
        inner = f'<{typ}{declared} start="{start}"/>' if start is not None else f"<{typ}{declared}/>"
        rows.append(f'    <ScalarVariable {attrs}{init} description="{desc}">{inner}</ScalarVariable>')
    outs = []
    for name, _t, caus, *_ in VARIABLES:
        if caus == "output":
            if dependencies:
                d = DEPENDS[name]
                deps = f' dependencies="{index[d]}"' if d else ' dependencies=""'
            else:
                deps = ""
            outs.append(f'      <Unknown index="{index[name]}"{deps}/>')
    caps = " ".join(f'{k}="{str(v).lower()}"' for k, v in flags.items())
    items = "".join(f'<Item name="{n}" value="{v}"/>' for n, v in MODE)
    return f"""<?xml version="1.0" encoding="UTF-8"?>
<fmiModelDescription fmiVersion="2.0" modelName="{identifier}" guid="{guid}" generationTool="eha-cosim tests"
  variableNamingConvention="flat">
  <CoSimulation modelIdentifier="{identifier}" {caps}/>
  <TypeDefinitions><SimpleType name="Mode"><Enumeration>{items}</Enumeration></SimpleType></TypeDefinitions>
  <ModelVariables>
{chr(10).join(rows)}
  </ModelVariables>
  <ModelStructure>
    <Outputs>
{chr(10).join(outs)}
    </Outputs>
    <InitialUnknowns>
{chr(10).join(f'      <Unknown index="{index[n]}"/>' for n, _t, caus, *_ in VARIABLES if caus == "output")}
    </InitialUnknowns>
  </ModelStructure>
</fmiModelDescription>
"""


def build_probe(dest, identifier: str = "Probe", dependencies: bool = True, **flags) -> Path:
    """Build one variant of the probe FMU.

    Parameters
    ----------
    dest : path-like
        Folder of the .fmu.
    identifier : str
        Model identifier and file stem.
    dependencies : bool
        Declare the output dependencies (False: none listed, "depends on all inputs").
    **flags
        Capability flags of ``<CoSimulation>`` overriding ``DEFAULT_FLAGS``.

    Returns
    -------
    Path
        The .fmu file.
    """
    import fmpy

    from fmu_build.native import builder

    dest = Path(dest)
    dest.mkdir(parents=True, exist_ok=True)
    caps = {**DEFAULT_FLAGS, **flags}
    guid = "{" + hashlib.sha256(repr((identifier, sorted(caps.items()), dependencies)).encode()).hexdigest()[:32] + "}"
    out = dest / f"{identifier}.fmu"
    headers = Path(fmpy.__file__).resolve().parent / "c-code"
    with tempfile.TemporaryDirectory(prefix="probe_") as stage:
        stage = Path(stage)
        shutil.copyfile(SOURCE, stage / SOURCE.name)
        for h in ("fmi2Functions.h", "fmi2FunctionTypes.h", "fmi2TypesPlatform.h"):
            shutil.copyfile(headers / h, stage / h)
        lib = builder.compile_library(stage, [SOURCE.name], stage / "binaries" / "linux64" / f"{identifier}.so")
        with zipfile.ZipFile(out, "w") as z:
            z.writestr("modelDescription.xml", _xml(identifier, guid, caps, dependencies))
            z.write(lib, f"binaries/linux64/{identifier}.so")
    return out
