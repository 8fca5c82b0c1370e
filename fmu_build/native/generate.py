"""Generated parts of a native FMU: ``model_data.h`` and ``modelDescription.xml``.

Both come from the one interface table (``model.interface.EHA``,
``controllers.interface.controller_interface``, ``table_slave.table_interface``), so the native FMUs have the names,
value references, types, causalities, units, bounds, starts and DefaultExperiment of
the pythonfmu ones. ``model_data.h`` adds what the C model needs: the variable table
the FMI layer checks every get/set against, ``VR_<name>`` macros, the GUID, and the
model's constants (the plant's sub-step fraction and parameter rules from
``model/``; the controller's structure and coefficients from
``controllers/discrete.py``, found here at build time; a signal table's columns).
"""
from __future__ import annotations

import hashlib
import json
import math
import uuid

from controllers.discrete import _degree, _direct_term, split_integrators, split_integrators_z
from controllers.interface import controller_interface
from model import plant as plant_module
from model.interface import EHA, EHA_ME
from model.params import MAKEUP_LAWS, check_value

from ..model_description import CO_SIMULATION_FLAGS, model_description_xml
from ..runtime.table_slave import table_interface

__all__ = ["CAPABILITIES", "CAPABILITIES_FMI3", "LOG_CATEGORIES", "ME_CAPABILITIES",
           "ME_CAPABILITIES_FMI3", "FMI3_FLAG_NAMES", "c_name", "fmi3_flags",
           "controller_structure", "guid_for", "interface_for", "model_data_header", "model_description",
           "parameter_rules", "TABLE_INTERPOLATIONS", "table_constants"]

#: <CoSimulation> capability flags of the native FMUs: those of both backends and the
#: FMI 2.0 flags only the native model descriptions write.
CAPABILITIES = dict(
    CO_SIMULATION_FLAGS,
    maxOutputDerivativeOrder=0,
    canRunAsynchronuously=False,
    canNotUseMemoryManagementFunctions=False,
    providesDirectionalDerivative=False,
)

#: <ModelExchange> capability flags of the FMI 2.0 native FMUs that offer it (the plant).
ME_CAPABILITIES = dict(
    needsExecutionTool=False,
    completedIntegratorStepNotNeeded=True,
    canBeInstantiatedOnlyOncePerProcess=False,
    canNotUseMemoryManagementFunctions=False,
    canGetAndSetFMUstate=True,
    canSerializeFMUstate=True,
    providesDirectionalDerivative=True,
)

#: FMI 2.0 capability flag -> its FMI 3.0 name, and whether FMI 3.0 states it negated
#: (``completedIntegratorStepNotNeeded`` true is ``needsCompletedIntegratorStep`` false).
FMI3_FLAG_NAMES = {
    "needsExecutionTool": ("needsExecutionTool", False),
    "canBeInstantiatedOnlyOncePerProcess": ("canBeInstantiatedOnlyOncePerProcess", False),
    "canGetAndSetFMUstate": ("canGetAndSetFMUState", False),
    "canSerializeFMUstate": ("canSerializeFMUState", False),
    "providesDirectionalDerivative": ("providesDirectionalDerivatives", False),
    "canHandleVariableCommunicationStepSize": ("canHandleVariableCommunicationStepSize", False),
    "maxOutputDerivativeOrder": ("maxOutputDerivativeOrder", False),
    "completedIntegratorStepNotNeeded": ("needsCompletedIntegratorStep", True),
}


def fmi3_flags(flags: dict, **only_fmi3) -> dict:
    """The FMI 3.0 capability flags that state what the FMI 2.0 ``flags`` state.

    Flags FMI 3.0 does not have (``canInterpolateInputs``, ``canRunAsynchronuously``,
    ``canNotUseMemoryManagementFunctions``) are left out; ``only_fmi3`` adds the flags
    FMI 2.0 does not have.

    Parameters
    ----------
    flags : dict
        FMI 2.0 flag name -> value (bool or int).
    **only_fmi3
        FMI 3.0 flags with no FMI 2.0 counterpart, name -> value.

    Returns
    -------
    dict
        FMI 3.0 flag name -> value, in the order of ``flags``, then ``only_fmi3``.
    """
    out = {}
    for name, value in flags.items():
        if name in FMI3_FLAG_NAMES:
            new, negated = FMI3_FLAG_NAMES[name]
            out[new] = (not value) if negated else value
    return {**out, **only_fmi3}


#: <CoSimulation> capability flags of the FMI 3.0 native FMUs (the flags left out are
#: false by the standard's defaults).
CAPABILITIES_FMI3 = fmi3_flags(CAPABILITIES, providesAdjointDerivatives=False, hasEventMode=False,
                               canReturnEarlyAfterIntermediateUpdate=False)

#: <ModelExchange> capability flags of the FMI 3.0 native FMUs that offer it.
ME_CAPABILITIES_FMI3 = fmi3_flags(ME_CAPABILITIES, providesAdjointDerivatives=False)

#: The log categories the C core knows (fmu_core.c, CATEGORY_NAMES).
LOG_CATEGORIES = {
    "logStatusError": "Messages with fmi2Error status (on from instantiation).",
    "logStatusDiscard": "Messages with fmi2Discard status.",
    "logStatusWarning": "Messages with fmi2Warning status.",
    "logAll": "All messages.",
}

_TYPE = {"Real": "VT_REAL", "Integer": "VT_INTEGER", "Boolean": "VT_BOOLEAN"}
_CAUSALITY = {"parameter": "CA_PARAMETER", "calculatedParameter": "CA_CALCULATED_PARAMETER",
              "input": "CA_INPUT", "output": "CA_OUTPUT", "local": "CA_LOCAL",
              "independent": "CA_INDEPENDENT"}
_VARIABILITY = {"constant": "VA_CONSTANT", "fixed": "VA_FIXED", "tunable": "VA_TUNABLE",
                "discrete": "VA_DISCRETE", "continuous": "VA_CONTINUOUS"}


def _c(x: float) -> str:
    """A C double literal that reads back as exactly x."""
    x = float(x)
    if not math.isfinite(x):
        raise ValueError(f"cannot write the non-finite value {x!r} into C")
    text = repr(x)
    return text if any(ch in text for ch in ".eE") else text + ".0"


def _c_array(name: str, values) -> str:
    values = [float(v) for v in values]
    return f"static const double {name}[{len(values)}] = {{{', '.join(_c(v) for v in values)}}};\n"


def interface_for(kind: str, name: str, config: dict | None):
    """The interface table of one FMU.

    Parameters
    ----------
    kind : str
        "plant", "controller" or "table".
    name : str
        Model name (controllers and tables; the plant is always "EHA").
    config : dict or None
        Controller design config, or a signal table's (``table_constants``).

    Returns
    -------
    FMUInterface
        ``model.interface.EHA_ME`` (``EHA`` with Model Exchange),
        ``controllers.interface.controller_interface(name, config)`` or
        ``fmu_build.runtime.table_slave.table_interface``.
    """
    if kind == "plant":
        return EHA_ME
    if kind == "table":
        return table_interface(name, config["columns"], config["experiment"])
    return controller_interface(name, config)


def guid_for(name: str, parts) -> str:
    """A GUID that is a hash of the FMU's name and everything that goes into it.

    Parameters
    ----------
    name : str
        Model identifier.
    parts : iterable of str or bytes
        The generated header, the C sources, the model description without GUID.

    Returns
    -------
    str
        A UUID string, the same for the same inputs (reproducible builds).
    """
    h = hashlib.sha256(name.encode())
    for p in parts:
        h.update(p if isinstance(p, bytes) else str(p).encode())
        h.update(b"\0")
    return str(uuid.UUID(bytes=h.digest()[:16], version=5))


# -- plant ------------------------------------------------------------------------------

#: Rule codes of the plant's parameter check (eha_plant.c bad_parameter).
RULES = ("FINITE", "POSITIVE", "NON_NEGATIVE", "UNIT_INTERVAL")


def _raises(name: str, value: float) -> bool:
    try:
        if name == "h_max":  # the plant's own parameter, checked by EHAPlant
            plant_module.EHAPlant(h_max=value)
        else:
            check_value(name, value)
    except ValueError:
        return True
    return False


def parameter_rules(interface=EHA) -> list[tuple[str, str]]:
    """The rule of every Real parameter, read off ``model.params.check_value``
    (``EHAPlant``'s check for ``h_max``).

    Parameters
    ----------
    interface : FMUInterface
        The plant's interface.

    Returns
    -------
    list of (name, rule)
        rule is one of ``RULES``: FINITE (any finite value), POSITIVE (> 0),
        NON_NEGATIVE (>= 0) or UNIT_INTERVAL (0 < x <= 1), as ``check_value`` decides
        at the probe values -1, 0, 0.5, 1 and 1.5.
    """
    out = []
    for v in interface.by_reference:
        if v.causality != "parameter" or v.type != "Real":
            continue
        probe = {x: _raises(v.name, x) for x in (-1.0, 0.0, 0.5, 1.0, 1.5)}
        if probe[0.0] and probe[1.5] and not probe[0.5] and not probe[1.0]:
            rule = "UNIT_INTERVAL"
        elif probe[0.0] and not probe[1.5]:
            rule = "POSITIVE"
        elif probe[-1.0] and not probe[0.0]:
            rule = "NON_NEGATIVE"
        elif not any(probe.values()):
            rule = "FINITE"
        else:
            raise ValueError(f"parameter {v.name}: check_value follows no rule the C plant knows")
        out.append((v.name, rule))
    return out


def _plant_constants(interface) -> str:
    lines = [
        f"#define EHA_SUBSTEP_FRACTION {_c(plant_module.SUBSTEP_FRACTION)}",
        f"#define EHA_MAX_SUBSTEPS {_c(plant_module.MAX_SUBSTEPS)}",
        f"#define EHA_SUBSTEP_LIMIT_MESSAGE {json.dumps(plant_module.SUBSTEP_LIMIT_MESSAGE)}",
        f"#define EHA_M3S_TO_LPM {_c(plant_module.M3S_TO_LPM)}",
        f"#define EHA_SIDE_A {int(plant_module.SIDE_A)}",
        f"#define EHA_SIDE_B {int(plant_module.SIDE_B)}",
        f"#define EHA_MAKEUP_RATIO {MAKEUP_LAWS.index('ratio')}",
    ]
    for i, r in enumerate(RULES):
        lines.append(f"#define EHA_RULE_{r} {i}")
    rules = parameter_rules(interface)
    lines.append(f"#define EHA_N_RULES {len(rules)}")
    lines.append("#ifdef MODEL_DATA_PLANT_RULES")
    lines.append("static const struct { int vr; int rule; } EHA_RULES[EHA_N_RULES] = {")
    for name, rule in rules:
        lines.append(f"    {{VR_{name}, EHA_RULE_{rule}}},")
    lines.append("};")
    lines.append("#endif")
    return "\n".join(lines) + "\n"


# -- controller -------------------------------------------------------------------------

def controller_structure(config: dict) -> dict:
    """The Ts-independent structure of ``TwoDofController(G, F, Ts, ...)``.

    Follows ``TwoDofController.__init__`` step by step: for continuous designs F and
    G0 stay polynomials in s (the C code Tustin-maps them at the parameter Ts), for
    discrete ones they are the difference equations' coefficients.

    Parameters
    ----------
    config : dict
        Design config (G, F with num/den/discrete, Ts, u_max, Ts_fixed).

    Returns
    -------
    dict
        discrete (bool), F_num, F_den, G0_num, G0_den (lists), n_int (int), d (float).
    """
    G = (config["G"]["num"], config["G"]["den"])
    F = (config["F"]["num"], config["F"]["den"])
    discrete = bool(config["G"].get("discrete"))
    if bool(config["F"].get("discrete")) != discrete:
        raise ValueError("G and F must both be continuous or both discrete")
    if discrete:
        d, G_sp = _direct_term(G)
        num0, den0, n_int = split_integrators_z(*G_sp)
        den0 = den0 + [0.0] * n_int
        F_num, F_den = [float(c) for c in F[0]], [float(c) for c in F[1]]
        if len(F_num) > len(F_den):
            raise ValueError("controller F must be proper")
        if len(num0) > len(den0):
            raise ValueError("controller G: improper after removing its integrators")
    else:
        num0, den0, n_int = split_integrators(*G)
        if n_int and _degree(num0) > _degree(den0):
            d, G_sp = _direct_term(G)
            num0, den0, n_int = split_integrators(*G_sp)
        else:
            d = 0.0
        F_num, F_den = [float(c) for c in F[0]], [float(c) for c in F[1]]
        if _degree(F_num) > len(F_den) - 1:
            raise ValueError("controller F must be proper")
        if _degree(num0) > _degree(den0):
            raise ValueError("controller G: improper after removing its integrators")
    return dict(discrete=discrete, F_num=F_num, F_den=F_den, G0_num=list(num0),
                G0_den=list(den0), n_int=int(n_int), d=float(d))


def _controller_constants(config: dict) -> str:
    s = controller_structure(config)
    order = max(len(s["F_den"]), len(s["G0_den"]), 2) - 1
    lines = [
        f"#define CTRL_DISCRETE {int(s['discrete'])}",
        f"#define CTRL_TS_FIXED {int(bool(config.get('Ts_fixed')))}",
        f"#define CTRL_TS {_c(config['Ts'])}",
        f"#define CTRL_N_INT {s['n_int']}",
        f"#define CTRL_D {_c(s['d'])}",
        f"#define CTRL_ORDER_MAX {order}",
    ]
    for key in ("F_num", "F_den", "G0_num", "G0_den"):
        lines.append(f"#define CTRL_{key.upper()}_LEN {len(s[key])}")
    lines.append("#ifdef MODEL_DATA_CONTROLLER")
    for key in ("F_num", "F_den", "G0_num", "G0_den"):
        lines.append(_c_array(f"CTRL_{key.upper()}", s[key]).rstrip())
    lines.append("#endif")
    return "\n".join(lines) + "\n"


# -- signal table -----------------------------------------------------------------------

#: Interpolations of a signal table column, in the order of their codes (signal_table.c).
TABLE_INTERPOLATIONS = ("linear", "previous")


def table_constants(config: dict) -> str:
    """The tables of a signal table FMU as C (``signal_table.c`` reads them).

    Parameters
    ----------
    config : dict
        ``columns``: one dict per output, in value-reference order, with "name",
        "interpolation" (one of ``TABLE_INTERPOLATIONS``), "time" (breakpoints [s],
        strictly increasing, at least one) and "value" (as many, finite);
        ``time_slack``: the tolerance [s] of "previous" columns on t (a breakpoint
        within it of t counts as reached); ``experiment``: (start, stop, step) [s].

    Returns
    -------
    str
        The ``TABLE_*`` definitions of ``model_data.h``.

    Raises
    ------
    ValueError
        For an unknown interpolation, a bad or empty time axis or non-finite values,
        naming the column.
    """
    columns = config["columns"]
    start, times, values, modes = [0], [], [], []
    for c in columns:
        t, v = [float(x) for x in c["time"]], [float(x) for x in c["value"]]
        where = f"signal table column {c['name']!r}"
        if c["interpolation"] not in TABLE_INTERPOLATIONS:
            raise ValueError(f"{where}: interpolation {c['interpolation']!r} is not one of {TABLE_INTERPOLATIONS}")
        if not t or len(t) != len(v):
            raise ValueError(f"{where}: needs as many values as times, at least one ({len(t)} times, {len(v)} values)")
        if any(b <= a for a, b in zip(t, t[1:])):
            raise ValueError(f"{where}: times must be strictly increasing")
        times += t
        values += v
        start.append(len(times))
        modes.append(f"TABLE_{c['interpolation'].upper()}")
    vrs = ", ".join(f"VR_{c['name']}" for c in columns)
    lines = [f"#define TABLE_{name.upper()} {i}" for i, name in enumerate(TABLE_INTERPOLATIONS)]
    lines += [f"#define TABLE_N_COLUMNS {len(columns)}",
              f"#define TABLE_TIME_SLACK {_c(config['time_slack'])}",
              "#ifdef MODEL_DATA_TABLE",
              f"static const int TABLE_VR[{len(columns)}] = {{{vrs}}};",
              f"static const int TABLE_MODE[{len(columns)}] = {{{', '.join(modes)}}};",
              f"static const int TABLE_START[{len(start)}] = {{{', '.join(map(str, start))}}};",
              _c_array("TABLE_TIME", times).rstrip(), _c_array("TABLE_VALUE", values).rstrip(), "#endif"]
    return "\n".join(lines) + "\n"


# -- the header and the model description ------------------------------------------------

def c_name(name: str) -> str:
    """The C identifier of a variable name: ``der(x_p)`` -> ``der_x_p``.

    Parameters
    ----------
    name : str
        Variable name.

    Returns
    -------
    str
        The identifier (ValueError when the name has none).
    """
    ident = name[4:-1] and f"der_{name[4:-1]}" if name.startswith("der(") and name.endswith(")") else name
    if not ident.isidentifier():
        raise ValueError(f"variable name {name!r} is not a C identifier")
    return ident


def _model_exchange_constants(interface) -> list[str]:
    states = interface.states
    out = [f"#define N_STATES {len(states)}", f"#define N_EVENT_INDICATORS {len(interface.event_indicators)}"]
    if states:
        nominal = {v.name: v.nominal for v in interface.variables}
        out += ["#ifdef MODEL_DATA_VARIABLES",
                _c_array("STATE_NOMINAL", [nominal[n] for n in states]).rstrip("\n"),
                f"static const int STATE_VR[N_STATES] = {{{', '.join(f'VR_{c_name(n)}' for n in states)}}};",
                f"static const int DERIVATIVE_VR[N_STATES] = "
                f"{{{', '.join(f'VR_der_{c_name(n)}' for n in states)}}};",
                f"static const int EVENT_VR[N_EVENT_INDICATORS] = "
                f"{{{', '.join(f'VR_{c_name(n)}' for n in interface.event_indicators)}}};", "#endif"]
    return out + [""]


def model_data_header(kind: str, interface, guid: str, config: dict | None = None) -> str:
    """Text of ``model_data.h`` for one FMU.

    Parameters
    ----------
    kind : str
        "plant", "controller" or "table".
    interface : FMUInterface
        The FMU's interface table.
    guid : str
        The FMU's GUID (checked by fmi2Instantiate).
    config : dict, optional
        Controller design config, or a signal table's (``table_constants``).

    Returns
    -------
    str
        C99 header text.
    """
    name = interface.model_name
    out = [f"/* Generated by fmu_build.native for {name}: do not edit. */",
           "#ifndef EHA_NATIVE_MODEL_DATA_H", "#define EHA_NATIVE_MODEL_DATA_H", "",
           f'#define MODEL_IDENTIFIER_STRING "{name}"', f'#define MODEL_GUID "{guid}"',
           f"#define N_VARS {len(interface.variables)}", ""]
    for v in interface.by_reference:
        out.append(f"#define VR_{c_name(v.name)} {v.value_reference}")
    # VARS[vr] is the variable of value reference vr (the C code indexes it, and the
    # instance's values, by reference): references are dense, so by_reference fills it.
    out += ["", "#ifdef MODEL_DATA_VARIABLES", "static const VarInfo VARS[N_VARS] = {"]
    for v in interface.by_reference:
        start = 0.0 if v.start is None else float(v.start)
        lo, hi = v.min, v.max
        out.append(f'    {{"{v.name}", {_TYPE[v.type]}, {_CAUSALITY[v.causality]}, '
                   f"{_VARIABILITY[v.variability]}, {_c(start)}, {int(lo is not None)}, "
                   f"{int(hi is not None)}, {_c(0.0 if lo is None else lo)}, "
                   f"{_c(0.0 if hi is None else hi)}}},")
    out += ["};", "#endif", "", *_model_exchange_constants(interface)]
    body = {"plant": lambda: _plant_constants(interface), "controller": lambda: _controller_constants(config),
            "table": lambda: table_constants(config)}[kind]()
    out += [body, "#endif", ""]
    return "\n".join(out)


def model_description(interface, guid: str, source_files, generation_tool: str, fmi_version: int = 2) -> str:
    """modelDescription.xml of a native FMU (the shared writer, native capabilities).

    Parameters
    ----------
    interface : FMUInterface
        The FMU's interface table.
    guid : str
        The FMU's GUID.
    source_files : sequence of str
        The C files under ``sources/`` (<SourceFiles>).
    generation_tool : str
        generationTool attribute.
    fmi_version : int
        2 (default) or 3.

    Returns
    -------
    str
        The XML text.
    """
    caps = CAPABILITIES if fmi_version == 2 else CAPABILITIES_FMI3
    me = (ME_CAPABILITIES if fmi_version == 2 else ME_CAPABILITIES_FMI3) if interface.states else None
    return model_description_xml(interface, interface.model_name, guid=guid,
                                 generation_tool=generation_tool, capabilities=caps,
                                 source_files=source_files, log_categories=LOG_CATEGORIES,
                                 fmi_version=fmi_version, model_exchange=me)
