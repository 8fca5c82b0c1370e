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

Speed (pythonfmu calls a Python method for every FMI call): each batch of value
references gets a plan made once (its getters, or its setters as one call), and in
step mode with nothing pending the per-step methods are closures on the instance
(``_rearm``) that check only what can still fail. Any other case, and any failure,
takes the checked path, which alone logs and records: statuses and messages are its own.
"""
from __future__ import annotations

import atexit
import ctypes
import json
import math
import signal
import sys
import threading
from contextlib import contextmanager
from pathlib import Path

from pythonfmu import Boolean, Fmi2Causality, Fmi2Initial, Fmi2Slave, Fmi2Variability, Integer, Real
from pythonfmu.default_experiment import DefaultExperiment
from pythonfmu.enums import Fmi2Status

from model.interface import UNIT_DEFINITIONS

__all__ = ["RobustSlave", "UNIT_TABLE", "guard_interpreter_exit", "signal_watch"]

#: Unit definitions (name -> kg, m, s, A, rad exponents, factor); the table lives in
#: ``model.interface``.
UNIT_TABLE = UNIT_DEFINITIONS

_CAUS = {c.name: c for c in Fmi2Causality}
_VAR = {v.name: v for v in Fmi2Variability}
_INIT = {i.name: i for i in Fmi2Initial}
_KINDS = {"Real": Real, "Integer": Integer, "Boolean": Boolean}
_CONVERT = {"Real": float, "Integer": int, "Boolean": bool}
_INF = math.inf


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

    Parameters
    ----------
    resources : str
        The FMU's ``resources/`` folder (its binary is next to it).
    model_identifier : str
        File name of the binary without extension.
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


def _armed_get(last, method):
    """An armed get: the plan of the batch ``last`` = [vrs, plan] if this is it, else
    ``method`` (the class's, which serves it and may make it the new ``last``)."""
    def get(vrs):
        if vrs == last[0]:
            try:
                return last[1]()
            except Exception:
                pass
        return method(vrs)
    return get


def _armed_set(last, method):
    """An armed set: the plan of the batch ``last`` = [vrs, plan] if this is it and no
    setter refuses, else ``method`` (the class's, which logs and records)."""
    def set_(vrs, values):
        if vrs == last[0]:
            try:
                if last[1](values):
                    return None
            except Exception:
                pass
        return method(vrs, values)
    return set_


def _batch(setters):
    """``plan(values)``: the setters applied in turn, True when none refused; it stops
    at the first refusal (a setter returning anything but None) and returns False."""
    if len(setters) == 1:
        s0, = setters
        return lambda v: s0(v[0]) is None
    if len(setters) == 2:
        s0, s1 = setters
        return lambda v: s0(v[0]) is None and s1(v[1]) is None
    if len(setters) == 3:
        s0, s1, s2 = setters
        return lambda v: s0(v[0]) is None and s1(v[1]) is None and s2(v[2]) is None

    def plan(values):
        for setter, value in zip(setters, values):
            if setter(value) is not None:
                return False
        return True
    return plan


@contextmanager
def signal_watch():
    """While a long step runs: SIGINT and SIGTERM are seen by the step as well as by the
    host. Yields ``stopped()``: the name of the first such signal since entering, or None.

    The host's handlers stay in charge: a Python handler it installed is called as
    before (``signal.default_int_handler``, which would raise KeyboardInterrupt inside
    the FMU, is not: the step is refused instead, which the host sees as fmi2Discard);
    a signal the host ignores or leaves at its default is not watched. Off the main
    thread (where Python cannot handle signals) nothing is watched.
    """
    got = []
    old = {}
    if threading.current_thread() is threading.main_thread():
        for s in (signal.SIGINT, signal.SIGTERM):
            prev = signal.getsignal(s)
            if callable(prev):
                old[s] = prev

    def handler(signum, frame):
        got.append(signal.Signals(signum).name)
        prev = old.get(signum)
        if prev is not signal.default_int_handler:
            prev(signum, frame)

    for s in old:
        signal.signal(s, handler)
    try:
        yield lambda: got[0] if got else None
    finally:
        for s, prev in old.items():
            signal.signal(s, prev)


class RobustSlave(Fmi2Slave):
    """Common part of our slaves. Subclasses declare variables with ``declare`` and
    implement ``_apply_parameters()`` (exitInitializationMode), ``_advance(t, h)`` (one
    accepted communication step), ``_state()`` / ``_restore(s)`` (their whole state,
    plain JSON types).

    Parameters
    ----------
    interface : model.interface.FMUInterface, optional
        The FMU's variable table; default the class's ``INTERFACE``.
    **kwargs
        pythonfmu's ``instance_name``, ``resources``, ``visible``.
    """

    #: The FMU's interface (``model.interface.FMUInterface``); set by subclasses.
    INTERFACE = None
    #: Fast paths for get/set and the controller's overflow guard; False selects the
    #: checked paths only (same results, statuses and messages; for benchmarks).
    FAST_PATHS = True
    #: Tolerance on "doStep starts at the last communication point" [s], relative to
    #: max(1, |t|): masters counting integer nanoseconds (libcosim) round to ~1e-16.
    TIME_TOL = 1e-9

    #: The methods pythonfmu's C++ layer calls on every step.
    _PER_STEP = ("do_step", "get_real", "get_integer", "get_boolean", "set_real",
                 "set_integer", "set_boolean")

    def __init_subclass__(cls, **kwargs):
        """Put the per-step methods in each subclass's own dict: pythonfmu looks them
        up by a freshly made name string on every call, which misses CPython's type
        attribute cache, so each lookup walks the MRO (~45 ns per class level)."""
        super().__init_subclass__(**kwargs)
        for name in cls._PER_STEP:
            if name not in cls.__dict__:
                setattr(cls, name, getattr(cls, name))

    def __init__(self, interface=None, **kwargs):
        """Instantiate (pythonfmu calls this at fmi2Instantiate).

        Parameters
        ----------
        interface : model.interface.FMUInterface, optional
            The FMU's variable table; default the class's ``INTERFACE``.
        **kwargs
            pythonfmu's ``instance_name``, ``resources``, ``visible``.
        """
        super().__init__(**kwargs)
        self.interface = interface if interface is not None else self.INTERFACE
        self.modelName = self.interface.model_name
        self.description = self.interface.description
        self.author = self.interface.author
        de = self.interface.default_experiment
        self.default_experiment = DefaultExperiment(start_time=de.start_time,
                                                    stop_time=de.stop_time,
                                                    step_size=de.step_size,
                                                    tolerance=de.tolerance)
        self._meta: dict[int, object] = {}  # value reference -> model.interface.Variable
        self._getters: dict[str, dict[int, object]] = {"Real": {}, "Integer": {}, "Boolean": {}}
        self._setters: dict[str, dict[int, object]] = {"Real": {}, "Integer": {}, "Boolean": {}}
        self._bad: dict[str, str] = {}
        self._mode = "instantiated"  # -> "initialization" -> "step" -> "terminated"
        self._t_last = None
        self._t_start = 0.0
        self.last_message = ""
        self._fast = bool(self.FAST_PATHS)
        self._get_plans: dict[str, dict] = {"Real": {}, "Integer": {}, "Boolean": {}}
        self._set_plans: dict[str, dict] = {"Real": {}, "Integer": {}, "Boolean": {}}
        # The batch each per-step call of the armed instance serves first: [vrs, plan].
        self._last = {name: [None, None] for name in self._PER_STEP if name != "do_step"}
        try:
            guard_interpreter_exit(self.resources, self.interface.model_name)
        except Exception:  # never fatal: the guard only protects process exit
            pass

    # -- declaration ----------------------------------------------------------------
    def bind(self, bindings: dict) -> None:
        """Register every variable of ``self.interface``, in value-reference order.

        Parameters
        ----------
        bindings : dict
            Variable name -> ``(getter, setter)``; ``getter()`` returns the value,
            ``setter(value)`` (None for outputs) returns an error text or None.
            Every variable of the interface needs one, and nothing else may be named.
        """
        names = set(self.interface.names())
        extra = set(bindings) - names
        missing = names - set(bindings)
        if extra or missing:
            raise ValueError(f"{self.interface.model_name}: bindings do not match the interface "
                             f"(missing {sorted(missing)}, unknown {sorted(extra)})")
        for v in self.interface.by_reference:
            getter, setter = bindings[v.name]
            var = _KINDS[v.type](v.name, causality=_CAUS[v.causality],
                                 variability=_VAR[v.variability],
                                 initial=_INIT[v.initial] if v.initial else None,
                                 description=v.description, getter=getter,
                                 setter=lambda value: None)
            self.register_variable(var)
            vr = var.value_reference
            if vr != v.value_reference:  # pythonfmu numbers in registration order
                raise ValueError(f"{v.name}: pythonfmu gave value reference {vr}, the "
                                 f"interface {v.value_reference}")
            self._meta[vr] = v
            self._getters[v.type][vr] = getter
            if setter is not None:
                self._setters[v.type][vr] = (v.name, setter)

    # -- error bookkeeping ----------------------------------------------------------
    def _record(self, key: str, text: str) -> None:
        self._bad[key] = text
        self._rearm()
        self._say(text, Fmi2Status.error)

    # -- the armed instance -------------------------------------------------------------
    # pythonfmu looks each FMI method up on the instance by name, so an instance
    # attribute of that name answers instead of the class's method. While the instance
    # is in step mode with nothing pending (and FAST_PATHS), ``_rearm`` puts closures
    # there: ``do_step`` checks only the step size and time, each get/set serves the
    # batch it last served (``_last``, a list compare instead of a tuple and a dict
    # lookup) and hands anything else to the class's method. Every change of mode or of
    # the pending record calls ``_rearm``, which removes the closures when the
    # conditions no longer hold, so the checked paths see every call they must.
    def _rearm(self) -> None:
        d = self.__dict__
        if not (self._fast and self._mode == "step" and not self._bad):
            for name in self._PER_STEP:
                d.pop(name, None)
            return
        if "do_step" in d:
            return
        cls = type(self)
        d["do_step"] = self._armed_do_step(self._step_call())
        for name in ("get_real", "get_integer", "get_boolean"):
            d[name] = _armed_get(self._last[name], getattr(cls, name).__get__(self))
        for name in ("set_real", "set_integer", "set_boolean"):
            d[name] = _armed_set(self._last[name], getattr(cls, name).__get__(self))

    def _step_call(self):
        """``advance(t, h)`` of the armed ``do_step``: returns an error text or None.
        Subclasses whose ``_advance`` only calls their physics may return that call."""
        return self._advance

    def _armed_do_step(self, advance):
        me, tol, checked = self, self.TIME_TOL, type(self).do_step.__get__(self)

        def do_step(current_time, step_size):
            # the class's do_step where it would pass: its mode and record checks are
            # _rearm's, and this time test accepts a subset of what its test accepts
            t_last = me._t_last
            if 0.0 < step_size < _INF and -tol <= current_time - t_last <= tol:
                try:
                    err = advance(current_time, step_size)
                except Exception as exc:  # as in the checked path
                    return me._refuse(f"internal error: {exc!r}")
                if err:
                    return me._refuse(err)
                me._t_last = current_time + step_size
                return True
            return checked(current_time, step_size)
        return do_step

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
                what = (f"{meta.name} ({meta.causality}) cannot be set" if meta and
                        meta.type == kind else f"valueReference {vr} is not a settable {kind}")
                self._record(f"vr{vr}", f"set{kind}: {what}")
                continue
            name, setter = entry
            try:
                err = setter(value)
            except Exception as exc:
                err = f"{name} = {value!r}: {exc}"
            if err:
                self._record(name, err)
            elif self._bad.pop(name, None) is not None and not self._bad:
                self._rearm()

    # Fast paths: per batch of value references (the tuple a master passes every
    # step), a plan made once: the getters or setters of that batch, bound. On any
    # failure (unknown value reference, a getter raising, a setter refusing, a pending
    # error) the checked path runs from the start, which alone logs and records,
    # so statuses and messages are its own. Getters have no side effects and setters
    # store only accepted values, so the rerun is harmless.
    _PLANS_MAX = 256  # batches remembered per kind (a master uses a handful)

    def _get_plan(self, kind, vrs):
        """A callable returning the values of ``vrs`` (KeyError for an unknown one)."""
        table, conv = self._getters[kind], _CONVERT[kind]
        gs = tuple(table[vr] for vr in vrs)
        if len(gs) == 1:
            g, = gs
            return lambda: [conv(g())]
        return lambda: [conv(g()) for g in gs]

    def _get_planned(self, kind, name, vrs):
        """``get_<kind>`` (method ``name``): the plan of this batch, remembered in
        ``_last`` for the armed method; a batch without a working plan takes
        ``_get_miss``."""
        try:  # KeyError: no plan yet
            plan = self._get_plans[kind][tuple(vrs)]
            out = plan()
        except Exception:
            return self._get_miss(kind, vrs)
        self._last[name][:] = list(vrs), plan
        return out

    def _set_planned(self, kind, name, vrs, values):
        """``set_<kind>`` (method ``name``): the plan of this batch while nothing is
        pending, remembered in ``_last`` for the armed method; anything else (no plan
        yet, a refusal) takes ``_set_miss``."""
        if not self._bad:
            try:  # KeyError: no plan yet; False at a refusal
                plan = self._set_plans[kind][tuple(vrs)]
                if plan(values):
                    self._last[name][:] = list(vrs), plan
                    return
            except Exception:
                pass
        self._set_miss(kind, vrs, values)

    def _get_miss(self, kind, vrs):
        """``get_<kind>`` without a working plan: make one, else the checked path."""
        if self._fast:
            try:
                plans = self._get_plans[kind]
                if len(plans) >= self._PLANS_MAX:
                    plans.clear()
                key = tuple(vrs)
                plan = plans[key] = self._get_plan(kind, key)
                return plan()
            except Exception:
                pass
        return self._get(kind, vrs)

    def _set_miss(self, kind, vrs, values):
        """``set_<kind>`` without a plan, or after its plan failed: make one (first
        time only), else the checked path."""
        plans, key = self._set_plans[kind], tuple(vrs)
        if self._fast and not self._bad and key not in plans:
            try:
                if len(plans) >= self._PLANS_MAX:
                    plans.clear()
                table = self._setters[kind]
                plan = plans[key] = _batch([table[vr][1] for vr in key])
                if plan(values):
                    return
            except Exception:
                pass
        self._set(kind, vrs, values)

    def get_real(self, vrs):
        """fmi2GetReal: the values of ``vrs``.

        Parameters
        ----------
        vrs : sequence of int
            Value references.

        Returns
        -------
        list
            Values in the variables' units; 0 (and a logged error) for a value
            reference that is not a Real variable.
        """
        return self._get_planned("Real", "get_real", vrs)

    def get_integer(self, vrs):
        """fmi2GetInteger: the values of ``vrs``.

        Parameters
        ----------
        vrs : sequence of int
            Value references.

        Returns
        -------
        list
            Values in the variables' units; 0 (and a logged error) for a value
            reference that is not a Integer variable.
        """
        return self._get_planned("Integer", "get_integer", vrs)

    def get_boolean(self, vrs):
        """fmi2GetBoolean: the values of ``vrs``.

        Parameters
        ----------
        vrs : sequence of int
            Value references.

        Returns
        -------
        list
            Values in the variables' units; 0 (and a logged error) for a value
            reference that is not a Boolean variable.
        """
        return self._get_planned("Boolean", "get_boolean", vrs)

    def get_string(self, vrs):
        """fmi2GetString: there are no String variables; logs an error.

        Parameters
        ----------
        vrs : sequence of int
            Value references.

        Returns
        -------
        list of str
            Empty strings.
        """
        self._say(f"getString: this FMU has no String variables (vr {list(vrs)})", Fmi2Status.error)
        return ["" for _ in vrs]

    def set_real(self, vrs, values):
        """fmi2SetReal: set ``vrs`` to ``values``; a refused value is recorded (doStep
        then refuses and names it) and the old value kept.

        Parameters
        ----------
        vrs : sequence of int
            Value references.
        values : sequence
            Values in the variables' units.
        """
        self._set_planned("Real", "set_real", vrs, values)

    def set_integer(self, vrs, values):
        """fmi2SetInteger: set ``vrs`` to ``values``; a refused value is recorded (doStep
        then refuses and names it) and the old value kept.

        Parameters
        ----------
        vrs : sequence of int
            Value references.
        values : sequence
            Values in the variables' units.
        """
        self._set_planned("Integer", "set_integer", vrs, values)

    def set_boolean(self, vrs, values):
        """fmi2SetBoolean: set ``vrs`` to ``values``; a refused value is recorded (doStep
        then refuses and names it) and the old value kept.

        Parameters
        ----------
        vrs : sequence of int
            Value references.
        values : sequence
            Values in the variables' units.
        """
        self._set_planned("Boolean", "set_boolean", vrs, values)

    def set_string(self, vrs, values):
        """fmi2SetString: there are no String variables; each is recorded as an error.

        Parameters
        ----------
        vrs : sequence of int
            Value references.
        values : sequence of str
            Ignored.
        """
        for vr in vrs:
            self._record(f"vr{vr}", f"setString: valueReference {vr} is not a String variable")

    # -- helpers for setters --------------------------------------------------------
    @staticmethod
    def finite(name, value, minimum=None, maximum=None, strict_min=False):
        """Error text for a non-finite or out-of-range Real, else None.

        Parameters
        ----------
        name : str
            What the message calls the value (e.g. "parameter Ts").
        value : float
            The value, in the variable's unit.
        minimum, maximum : float, optional
            Bounds (inclusive, or exclusive below with ``strict_min``).
        strict_min : bool
            The minimum itself is refused.

        Returns
        -------
        str or None
            "<name> = <value> is not finite" / "must be >= ..." etc., or None.
        """
        if not math.isfinite(value):
            return f"{name} = {value!r} is not finite"
        if minimum is not None and (value <= minimum if strict_min else value < minimum):
            return f"{name} = {value!r} must be {'>' if strict_min else '>='} {minimum!r}"
        if maximum is not None and value > maximum:
            return f"{name} = {value!r} must be <= {maximum!r}"
        return None

    def fixed_guard(self, name):
        """Error text when a fixed parameter is written after initialization.

        Parameters
        ----------
        name : str
            Parameter name.

        Returns
        -------
        str or None
            The message in step mode or after terminate, else None.
        """
        if self._mode in ("step", "terminated"):
            return f"parameter {name} is fixed: it cannot change after initialization"
        return None

    # -- life cycle -----------------------------------------------------------------
    def setup_experiment(self, start_time, stop_time=None, tolerance=None):
        """fmi2SetupExperiment: remember the start time.

        Parameters
        ----------
        start_time : float
            Start of the run [s] (the first communication point).
        stop_time, tolerance : float, optional
            Ignored (fixed-step models).
        """
        try:
            self._t_start = float(start_time)
        except Exception:
            self._t_start = 0.0

    def enter_initialization_mode(self):
        """fmi2EnterInitializationMode."""
        if self._mode == "instantiated":
            self._mode = "initialization"
            self._rearm()

    def exit_initialization_mode(self):
        """fmi2ExitInitializationMode: apply the parameters; a refusal is recorded
        (doStep then refuses with its message)."""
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
        self._rearm()

    def terminate(self):
        """fmi2Terminate."""
        self._mode = "terminated"
        self._rearm()

    def do_step(self, current_time, step_size):
        """fmi2DoStep: advance one communication step, or refuse (state kept).

        Step mode with nothing pending (and ``FAST_PATHS``) is served by the armed
        closure (``_rearm``), which hands this method every call it does not take.

        Parameters
        ----------
        current_time : float
            Communication point the step starts at [s]; must be the last one.
        step_size : float
            Communication step [s], > 0.

        Returns
        -------
        bool
            True for fmi2OK, False for fmi2Discard (logged with the reason).
        """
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
            # from the master's t: t0 + n h and a running sum are both followed exactly
            err = self._advance(t, h)
            if err:
                return self._refuse(err)
            self._t_last = t + h
            return True
        except Exception as exc:  # a bug must not kill the host: Discard, state kept
            return self._refuse(f"internal error: {exc!r}")

    # -- FMU state (whole state, plain JSON types) ----------------------------------
    def _get_fmu_state(self):
        try:
            s = {"model": self.interface.model_name, "mode": self._mode, "t_last": self._t_last,
                 "t_start": self._t_start, "bad": dict(self._bad), "own": self._state()}
            # A fresh, deep, JSON-clean copy: the C layer keeps this object as the state.
            return json.loads(json.dumps(s))
        except Exception as exc:
            self._say(f"fmi2GetFMUstate failed: {exc!r}", Fmi2Status.error)
            return {"model": self.interface.model_name, "invalid": True}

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
            if not isinstance(state, dict) or state.get("model") != self.interface.model_name or "own" not in state:
                raise ValueError(f"not a {self.interface.model_name} FMU state")
            s = json.loads(json.dumps(state))
            self._restore(s["own"])
            self._mode = s["mode"]
            self._t_last = s["t_last"]
            self._t_start = s["t_start"]
            self._bad = dict(s["bad"])
        except Exception as exc:
            self._record("__state__", f"fmi2SetFMUstate: {exc}")
        for name in self._PER_STEP:  # closures of the old state (its plant, say) go
            self.__dict__.pop(name, None)
        self._rearm()

    def _apply_parameters(self):  # pragma: no cover - subclasses
        return None

    def _advance(self, t, h):  # pragma: no cover - subclasses
        return None

    def _state(self):  # pragma: no cover
        return {}

    def _restore(self, s):  # pragma: no cover
        pass
