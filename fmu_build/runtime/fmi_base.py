"""Robust pythonfmu slave base: variable table, complete modelDescription, status discipline.

Runs inside the FMU (standard library and the embedded ``pythonfmu`` only). The build
copies this file, with the physics it adapts, into a package of its own
(``eha_fmu_rt_<Model>_<key>``) in the FMU's ``resources/``; the host's ``model`` and
``controllers`` packages are never imported.

Status discipline: pythonfmu turns any Python exception into fmi2Fatal and drops the
instance, and cannot return fmi2Error. So no FMI call raises for a user mistake:

- setters record an offending value (unknown value reference, NaN/inf, out of range,
  a fixed parameter changed after initialization) in ``_bad`` and keep the old value;
- ``do_step`` refuses (returns False, i.e. fmi2Discard) while anything is recorded, or
  before initialization, after terminate, for h <= 0 / non-finite, or when it does not
  start at the last communication point; it logs one line naming the variable and value
  and leaves the state as it was. Writing a valid value, restoring an FMU state or
  fmi2Reset clears the record.

Logging: pythonfmu 0.7 forwards messages only while debug logging is on (loggingOn at
instantiate or fmi2SetDebugLogging); the refusals are therefore also kept in
``last_message``.
"""
from __future__ import annotations

import atexit
import ctypes
import json
import math
import sys
from pathlib import Path
from xml.etree.ElementTree import Element, SubElement

from pythonfmu import Boolean, Fmi2Causality, Fmi2Initial, Fmi2Slave, Fmi2Variability, Integer, Real
from pythonfmu.default_experiment import DefaultExperiment
from pythonfmu.enums import Fmi2Status

# The FMU's modelDescription defines exactly these units (FMI 2.0 section 2.2.2). Each is
# (exponents of kg, m, s, A, rad, factor); unit names follow model.params.UNITS.
UNIT_TABLE: dict[str, tuple] = {
    "1": (0, 0, 0, 0, 0, 1.0),
    "s": (0, 0, 1, 0, 0, 1.0),
    "1/s": (0, 0, -1, 0, 0, 1.0),
    "m": (0, 1, 0, 0, 0, 1.0),
    "m/s": (0, 1, -1, 0, 0, 1.0),
    "m/s2": (0, 1, -2, 0, 0, 1.0),
    "m2": (0, 2, 0, 0, 0, 1.0),
    "m3/s": (0, 3, -1, 0, 0, 1.0),
    "L/min": (0, 3, -1, 0, 0, 1e-3 / 60.0),
    "m3/rad": (0, 3, 0, 0, -1, 1.0),
    "m3/Pa": (-1, 4, 2, 0, 0, 1.0),
    "m3/(s.Pa)": (-1, 4, 1, 0, 0, 1.0),
    "Pa": (1, -1, -2, 0, 0, 1.0),
    "N": (1, 1, -2, 0, 0, 1.0),
    "N/m": (1, 0, -2, 0, 0, 1.0),
    "N.s/m": (1, 0, -1, 0, 0, 1.0),
    "kg": (1, 0, 0, 0, 0, 1.0),
    "V": (1, 2, -3, -1, 0, 1.0),
    "rad/s": (0, 0, -1, 0, 1, 1.0),
    "rad/(s.V)": (-1, -2, 2, 1, 1, 1.0),
}

_CAUS = {c.name: c for c in Fmi2Causality}
_VAR = {v.name: v for v in Fmi2Variability}
_INIT = {i.name: i for i in Fmi2Initial}
_KINDS = {"Real": Real, "Integer": Integer, "Boolean": Boolean}
_CONVERT = {"Real": float, "Integer": int, "Boolean": bool}


def _num(x) -> str:
    return f"{x:.16g}"


_EXIT_GUARDED: set[str] = set()


def guard_interpreter_exit(resources: str, model_identifier: str) -> None:
    """Work around pythonfmu 0.7's crash at process exit in Python hosts.

    The FMU binary keeps a static ``std::shared_ptr`` to its interpreter state and
    a library destructor that assigns nullptr to it. When the process exits without
    unloading the FMU, the C++ static destructors run first and the library
    destructor then releases the already destroyed pointer again: a double free that
    corrupts the heap ("corrupted double-linked list", SIGABRT at exit, seen with
    numpy loaded). Releasing the pointer ourselves from a Python ``atexit`` hook,
    while the library is loaded and the interpreter alive, leaves both later
    destructors a null pointer. Only where the host started Python itself: when the
    FMU's binary started the interpreter (non-Python hosts), its own shutdown is in
    charge and the hook would run inside it.
    """
    if not getattr(sys, "orig_argv", None):
        return  # interpreter embedded by the FMU binary (argv empty)
    plat = {"linux": ("linux64", ".so"), "darwin": ("darwin64", ".dylib"),
            "win32": ("win64", ".dll")}.get(sys.platform)
    if plat is None:
        return
    lib = Path(resources).parent / "binaries" / plat[0] / (model_identifier + plat[1])
    key = str(lib)
    if key in _EXIT_GUARDED or not lib.is_file():
        return
    try:
        # dlopen of the loaded library: the same handle, and it stays mapped for the hook.
        release = ctypes.CDLL(key).finalizePythonInterpreter
    except (OSError, AttributeError):
        return
    release.restype = None
    release.argtypes = []
    atexit.register(release)
    _EXIT_GUARDED.add(key)


class RobustSlave(Fmi2Slave):
    """Common part of our slaves. Subclasses declare variables with ``declare`` and
    implement ``_apply_parameters()`` (exitInitializationMode), ``_advance(t, h)`` (one
    accepted communication step), ``_state()`` / ``_restore(s)`` (their whole state,
    plain JSON types)."""

    MODEL_NAME = "Model"
    MODEL_DESCRIPTION = ""
    #: (startTime, stopTime, stepSize) of the DefaultExperiment.
    EXPERIMENT = (0.0, 15.0, 1e-3)
    #: Tolerance on "doStep starts at the last communication point" [s], relative to
    #: max(1, |t|): masters counting integer nanoseconds (libcosim) round to ~1e-16.
    TIME_TOL = 1e-9

    def __init__(self, **kwargs):
        super().__init__(**kwargs)
        self.modelName = self.MODEL_NAME
        self.description = self.MODEL_DESCRIPTION
        self.author = "eha-cosim"
        t0, t1, h = self.EXPERIMENT
        self.default_experiment = DefaultExperiment(start_time=t0, stop_time=t1, step_size=h)
        self._meta: dict[int, dict] = {}
        self._by_name: dict[str, int] = {}
        self._getters: dict[str, dict[int, object]] = {"Real": {}, "Integer": {}, "Boolean": {}}
        self._setters: dict[str, dict[int, object]] = {"Real": {}, "Integer": {}, "Boolean": {}}
        self._bad: dict[str, str] = {}
        self._mode = "instantiated"  # -> "initialization" -> "step" -> "terminated"
        self._t_last = None
        self._t_start = 0.0
        self.last_message = ""
        try:
            guard_interpreter_exit(self.resources, self.MODEL_NAME)
        except Exception:  # never fatal: the guard only protects process exit
            pass

    # -- declaration ----------------------------------------------------------------
    def declare(self, kind, name, causality, variability, description, getter, setter=None,
                unit=None, min=None, max=None, initial=None, start=None, nominal=None):
        """Register one variable; ``setter(value)`` returns an error text or None."""
        cls = _KINDS[kind]
        var = cls(name, causality=_CAUS[causality], variability=_VAR[variability],
                  initial=_INIT[initial] if initial else None, description=description,
                  getter=getter, setter=lambda v: None)
        if start is not None:
            var.start = start
        self.register_variable(var)
        vr = var.value_reference
        self._meta[vr] = dict(kind=kind, name=name, causality=causality, unit=unit, min=min,
                              max=max, nominal=nominal)
        self._by_name[name] = vr
        self._getters[kind][vr] = getter
        if setter is not None:
            self._setters[kind][vr] = (name, setter)
        return vr

    # -- modelDescription -----------------------------------------------------------
    #: name -> list of names it depends on directly (Outputs); missing = no dependency.
    def output_dependencies(self) -> dict[str, list[str]]:
        return {}

    #: name -> list of knowns, or None for "depends on all knowns" (InitialUnknowns).
    def initial_dependencies(self) -> dict[str, list[str] | None]:
        return {}

    def to_xml(self, model_options=dict()) -> Element:
        root = super().to_xml(model_options)
        # Units, bounds and variability pythonfmu leaves out.
        used = set()
        for sv in root.find("ModelVariables"):
            vr = int(sv.get("valueReference"))
            meta = self._meta[vr]
            typ = sv[0]
            if meta["unit"] is not None:
                typ.set("unit", meta["unit"])
                used.add(meta["unit"])
            for key in ("min", "max", "nominal"):
                if meta[key] is not None:
                    typ.set(key, _num(meta[key]) if meta["kind"] == "Real" else str(int(meta[key])))
        # Schema order: CoSimulation, UnitDefinitions, TypeDefinitions, LogCategories, ...
        if used:
            units = Element("UnitDefinitions")
            for name in sorted(used):
                kg, m, s, A, rad, factor = UNIT_TABLE[name]
                attrib = {k: str(v) for k, v in
                          (("kg", kg), ("m", m), ("s", s), ("A", A), ("rad", rad)) if v}
                if factor != 1.0:
                    attrib["factor"] = _num(factor)
                u = SubElement(units, "Unit", name=name)
                SubElement(u, "BaseUnit", attrib)
            pos = list(root).index(root.find("CoSimulation")) + 1
            root.insert(pos, units)
        # ModelStructure: Outputs with dependencies, InitialUnknowns.
        structure = root.find("ModelStructure")
        for child in list(structure):
            structure.remove(child)
        index = {name: vr + 1 for name, vr in self._by_name.items()}  # vr == position
        outputs = [m["name"] for vr, m in sorted(self._meta.items()) if m["causality"] == "output"]
        deps = self.output_dependencies()
        if outputs:
            node = SubElement(structure, "Outputs")
            for name in outputs:
                d = deps.get(name, [])
                SubElement(node, "Unknown", index=str(index[name]),
                           dependencies=" ".join(str(index[n]) for n in d))
        init_deps = self.initial_dependencies()
        initial = [m["name"] for vr, m in sorted(self._meta.items())
                   if m["causality"] == "output" and self._initial_of(vr) != "exact"]
        if initial:
            node = SubElement(structure, "InitialUnknowns")
            for name in initial:
                d = init_deps.get(name)
                attrib = {"index": str(index[name])}
                if d is not None:
                    attrib["dependencies"] = " ".join(str(index[n]) for n in d)
                SubElement(node, "Unknown", attrib)
        return root

    def _initial_of(self, vr) -> str:
        var = self.vars[vr]
        return var.initial.name if var.initial is not None else "calculated"

    # -- error bookkeeping ----------------------------------------------------------
    def _record(self, key: str, text: str) -> None:
        self._bad[key] = text
        self._say(text, Fmi2Status.error)

    def _say(self, text: str, status=Fmi2Status.discard) -> None:
        self.last_message = text
        try:
            self.log(text, status)
        except Exception:  # logging must never take the instance down
            pass

    def _refuse(self, text: str) -> bool:
        self._say(f"{self.instance_name}: doStep refused: {text}", Fmi2Status.discard)
        return False

    # -- get / set --------------------------------------------------------------------
    def _get(self, kind, vrs):
        table = self._getters[kind]
        out = []
        conv = _CONVERT[kind]
        for vr in vrs:
            g = table.get(vr)
            if g is None:
                self._say(f"get{kind}: valueReference {vr} is not a {kind} variable",
                          Fmi2Status.error)
                out.append(conv(0))
                continue
            try:
                out.append(conv(g()))
            except Exception as exc:  # never raise out of an FMI call
                self._say(f"get{kind}: valueReference {vr}: {exc}", Fmi2Status.error)
                out.append(conv(0))
        return out

    def _set(self, kind, vrs, values):
        table = self._setters[kind]
        for vr, value in zip(vrs, values):
            entry = table.get(vr)
            if entry is None:
                meta = self._meta.get(vr)
                what = (f"{meta['name']} ({meta['causality']}) cannot be set" if meta and
                        meta["kind"] == kind else f"valueReference {vr} is not a settable {kind}")
                self._record(f"vr{vr}", f"set{kind}: {what}")
                continue
            name, setter = entry
            try:
                err = setter(value)
            except Exception as exc:
                err = f"{name} = {value!r}: {exc}"
            if err:
                self._record(name, err)
            else:
                self._bad.pop(name, None)

    def get_real(self, vrs):
        return self._get("Real", vrs)

    def get_integer(self, vrs):
        return self._get("Integer", vrs)

    def get_boolean(self, vrs):
        return self._get("Boolean", vrs)

    def get_string(self, vrs):
        self._say(f"getString: this FMU has no String variables (vr {list(vrs)})", Fmi2Status.error)
        return ["" for _ in vrs]

    def set_real(self, vrs, values):
        self._set("Real", vrs, values)

    def set_integer(self, vrs, values):
        self._set("Integer", vrs, values)

    def set_boolean(self, vrs, values):
        self._set("Boolean", vrs, values)

    def set_string(self, vrs, values):
        for vr in vrs:
            self._record(f"vr{vr}", f"setString: valueReference {vr} is not a String variable")

    # -- helpers for setters --------------------------------------------------------
    @staticmethod
    def finite(name, value, minimum=None, maximum=None, strict_min=False):
        """Error text for a non-finite or out-of-range Real, else None."""
        if not math.isfinite(value):
            return f"{name} = {value!r} is not finite"
        if minimum is not None and (value <= minimum if strict_min else value < minimum):
            return f"{name} = {value!r} must be {'>' if strict_min else '>='} {minimum!r}"
        if maximum is not None and value > maximum:
            return f"{name} = {value!r} must be <= {maximum!r}"
        return None

    def fixed_guard(self, name):
        """Error text when a fixed parameter is written after initialization."""
        if self._mode in ("step", "terminated"):
            return f"parameter {name} is fixed: it cannot change after initialization"
        return None

    # -- life cycle -----------------------------------------------------------------
    def setup_experiment(self, start_time, stop_time=None, tolerance=None):
        try:
            self._t_start = float(start_time)
        except Exception:
            self._t_start = 0.0

    def enter_initialization_mode(self):
        if self._mode == "instantiated":
            self._mode = "initialization"

    def exit_initialization_mode(self):
        try:
            err = self._apply_parameters()
        except Exception as exc:
            err = f"initialization failed: {exc}"
        if err:
            self._record("__init__", err)
        else:
            self._bad.pop("__init__", None)
        self._mode = "step"
        self._t_last = self._t_start

    def terminate(self):
        self._mode = "terminated"

    def do_step(self, current_time, step_size):
        try:
            if self._mode != "step":
                return self._refuse(f"not in step mode (mode: {self._mode}); call "
                                    "fmi2ExitInitializationMode first" if self._mode != "terminated"
                                    else "the instance is terminated; call fmi2Reset")
            if self._bad:
                return self._refuse("; ".join(self._bad.values()))
            h = step_size
            if not (h > 0.0 and math.isfinite(h)):
                return self._refuse(f"communication step size {h!r} must be > 0 and finite")
            t = current_time
            if not math.isfinite(t) or abs(t - self._t_last) > self.TIME_TOL * max(1.0, abs(t)):
                return self._refuse(f"currentCommunicationPoint {t!r} is not the last "
                                    f"communication point {self._t_last!r}")
            err = self._advance(self._t_last, h)
            if err:
                return self._refuse(err)
            self._t_last = self._t_last + h
            return True
        except Exception as exc:  # a bug must not kill the host: Discard, state kept
            return self._refuse(f"internal error: {exc!r}")

    # -- FMU state (whole state, plain JSON types) ----------------------------------
    def _get_fmu_state(self):
        try:
            s = {"model": self.MODEL_NAME, "mode": self._mode, "t_last": self._t_last,
                 "t_start": self._t_start, "bad": dict(self._bad), "own": self._state()}
            # A fresh, deep, JSON-clean copy: the C layer keeps this object as the state.
            return json.loads(json.dumps(s))
        except Exception as exc:
            self._say(f"fmi2GetFMUstate failed: {exc!r}", Fmi2Status.error)
            return {"model": self.MODEL_NAME, "invalid": True}

    @staticmethod
    def _fmu_state_from_bytes(state: bytes):
        # Called on the class by fmi2DeSerializeFMUstate: bad bytes must not raise
        # (fatal); the following fmi2SetFMUstate records the problem instead.
        try:
            return json.loads(bytes(state).decode("utf-8"))
        except Exception:
            return {"invalid": "bytes are not a serialized FMU state"}

    def _set_fmu_state(self, state):
        try:
            if not isinstance(state, dict) or state.get("model") != self.MODEL_NAME or "own" not in state:
                raise ValueError(f"not a {self.MODEL_NAME} FMU state")
            s = json.loads(json.dumps(state))
            self._restore(s["own"])
            self._mode = s["mode"]
            self._t_last = s["t_last"]
            self._t_start = s["t_start"]
            self._bad = dict(s["bad"])
        except Exception as exc:
            self._record("__state__", f"fmi2SetFMUstate: {exc}")

    def _apply_parameters(self):  # pragma: no cover - subclasses
        return None

    def _advance(self, t, h):  # pragma: no cover - subclasses
        return None

    def _state(self):  # pragma: no cover
        return {}

    def _restore(self, s):  # pragma: no cover
        pass
