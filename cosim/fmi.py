"""The FMI calls the master and the tests make (FMI 2.0 and 3.0, co-simulation and
Model Exchange), behind one adapter.

``Instance`` loads an FMU's shared library through fmpy's public loader of its version
and interface (``FMU2Slave``, ``FMU2Model``, ``FMU3Slave``, ``FMU3Model``: they find
the platform binary and load it with ctypes; their ``dll`` handle is all this module
uses of them), once per process and extraction (``library``: fmpy builds a wrapper
for every FMI function, about 3.5 ms), and calls the library's exported functions
directly. The functions are fetched with ``dll[name]``, a function object of its own
per call, without ``argtypes``: ctypes then converts no argument (``from_param`` costs
about 1 us per call), so every argument is passed as a ctypes object built here
(``c_void_p`` component, ``c_size_t`` counts, ``c_double`` times, ``c_bool`` FMI 3.0
booleans, ctypes arrays) and every status comes back as the C int it is. fmpy's own
wrappers are not used: they raise on Discard, and the master needs the status.

The FMI version comes from the model description's ``fmiVersion``
(``fmi_version``); the method names of ``Instance`` are the same for both, each
making the call of its version (``fn`` names it: ``fn("DoStep")`` is "fmi2DoStep"
or "fmi3DoStep"). FMI 3.0 value types are moved as the master's call types
(``CALL_TYPE``: Float64 as Real, Int32 as Integer).

A pythonfmu FMU (``resources/slavemodule.txt`` beside a binary exporting
``finalizePythonInterpreter``) runs its slave in this interpreter: every call takes the
GIL. Its functions are therefore fetched through a ``ctypes.PyDLL`` handle of the
loaded library, which keeps the GIL held across the call instead of releasing it for
the FMU to take it straight back (two GIL hand-overs per call, about 0.3 us; nothing
else could run meanwhile anyway). ctypes then also raises a Python error the FMU left
set (pythonfmu does not check its conversions of the values a slave returns) at the
call that left it, instead of at some later line of the host; ``PythonError`` is
that, and ``Instance.HOLD_GIL = False`` turns the handle off (benchmarks).

Also here: ``FMUError`` (a failed call, naming the FMU, the function, the status and
the time), the process-wide FMU logger and the extraction cache.
"""
from __future__ import annotations

import atexit
import ctypes
import os
import shutil
from collections import deque
from pathlib import Path

__all__ = ["CALL_TYPE", "FMI3_CALL_TYPE", "INTERFACES", "STATUS", "FMUError", "Instance", "Log", "PythonError",
           "call_type", "fmi_version", "interface_of", "library", "shared_log", "unzip"]

STATUS = ("OK", "Warning", "Discard", "Error", "Fatal", "Pending")

c_double = ctypes.c_double
c_int = ctypes.c_int
c_uint = ctypes.c_uint
c_size_t = ctypes.c_size_t
c_void_p = ctypes.c_void_p
c_bool = ctypes.c_bool

#: fmi2StatusKind values of the status inquiries
FMI2_LAST_SUCCESSFUL_TIME, FMI2_TERMINATED = 2, 3

#: per FMI type: the C type of a value array
CTYPE = {"Real": c_double, "Integer": c_int, "Boolean": c_int, "String": ctypes.c_char_p}
#: per call type: the C type of an FMI 3.0 value array (fmi3Boolean is a C bool)
CTYPE3 = {**CTYPE, "Boolean": ctypes.c_bool}

#: The variable types of both versions -> the call type the master moves them as; an
#: FMI 3.0 type missing here (Float32, Int8, ..., Binary, Clock) is not supported.
CALL_TYPE = {"Real": "Real", "Integer": "Integer", "Boolean": "Boolean", "String": "String",
             "Enumeration": "Enumeration", "Float64": "Real", "Int32": "Integer"}
#: A call type -> the FMI 3.0 function suffix (fmi3GetFloat64, ...).
FMI3_CALL_TYPE = {"Real": "Float64", "Integer": "Int32", "Boolean": "Boolean", "String": "String"}

#: The interface types, as ``[fmu.NAME] interface`` names them, -> fmpy's attribute.
INTERFACES = {"co-simulation": "coSimulation", "model-exchange": "modelExchange"}


def fmi_version(model_description) -> int:
    """2 or 3: the major FMI version of a model description (``fmiVersion``).

    Parameters
    ----------
    model_description : fmpy.model_description.ModelDescription
        The model description.

    Returns
    -------
    int
        2 for "2.0", 3 for "3.0" (and 3.x); any other version gives its major number.
    """
    return int(str(model_description.fmiVersion).split(".")[0])


def call_type(fmi_type: str) -> str:
    """The type a variable is moved as: "Real", "Integer", "Boolean", "String" or
    "Enumeration" (FMI 3.0 Float64 is Real, Int32 Integer); another FMI 3.0 type
    comes back unchanged (the scenario refuses it where it is used).

    Parameters
    ----------
    fmi_type : str
        The variable's type in its model description.

    Returns
    -------
    str
        Its call type.
    """
    return CALL_TYPE.get(fmi_type, fmi_type)


def interface_of(model_description, model_exchange: bool) -> str:
    """The fmpy attribute of the interface a unit runs, and check the FMU offers it.

    Parameters
    ----------
    model_description : fmpy.model_description.ModelDescription
        The model description.
    model_exchange : bool
        Model Exchange (the unit has a ``solver``); else co-simulation, or Model
        Exchange for an FMU that offers only that.

    Returns
    -------
    str
        "coSimulation" or "modelExchange".

    Raises
    ------
    ValueError
        The FMU does not offer the interface (one line).
    """
    md = model_description
    if model_exchange and md.modelExchange is None:
        raise ValueError(f"{md.modelName} is not a Model Exchange FMU (it offers co-simulation only)")
    if not model_exchange and md.coSimulation is None:
        return "modelExchange"
    return "modelExchange" if model_exchange else "coSimulation"


class FMUError(RuntimeError):
    """An FMU call failed; ``fmu``, ``function``, ``status`` (name), ``time`` [s].

    Parameters
    ----------
    fmu : str
        Instance name.
    function : str
        The FMI function (or what was being done, e.g. "loading the FMU").
    status : int or None
        The fmi2Status returned (None where there is none).
    time : float
        Time of the call [s].
    detail : str, optional
        The FMU's last log line or another reason.
    """

    def __init__(self, fmu: str, function: str, status: int | None, time: float, detail: str = ""):
        self.fmu, self.function, self.time = fmu, function, time
        self.status = STATUS[status] if status is not None and 0 <= status < len(STATUS) else str(status)
        msg = f"{fmu}: {function} returned {self.status} at t = {time:.9g} s"
        super().__init__(msg + (f": {detail}" if detail else ""))


class PythonError(FMUError):
    """A call into a pythonfmu FMU returned with a Python exception set in this interpreter.

    Parameters
    ----------
    fmu : str
        Instance name.
    function : str
        The FMI function.
    exc : BaseException
        The exception ctypes raised for it.
    time : float
        Time of the call [s].
    """

    def __init__(self, fmu: str, function: str, exc: BaseException, time: float):
        RuntimeError.__init__(self, f"{fmu}: {function} left a Python error set at t = {time:.9g} s: "
                                    f"{type(exc).__name__}: {exc}")
        self.fmu, self.function, self.time, self.status = fmu, function, time, "Error"


# --- extraction cache ------------------------------------------------------------------

_EXTRACTED: dict[tuple, str] = {}


def unzip(path: Path) -> str:
    """Extract an .fmu once per process (keyed by path, size and mtime).

    Parameters
    ----------
    path : Path
        The .fmu file, or the folder of an unpacked FMU (returned as it is).

    Returns
    -------
    str
        The folder it is extracted to (removed at process exit).
    """
    from fmpy import extract

    if Path(path).is_dir():  # an FMU unpacked already
        return str(path)
    st = path.stat()
    key = (str(path), st.st_size, st.st_mtime_ns)
    d = _EXTRACTED.get(key)
    if d is None or not Path(d).is_dir():
        d = extract(str(path))
        _EXTRACTED[key] = d
    return d


def use_extraction(path: Path, folder: str) -> None:
    """Have ``unzip(path)`` answer ``folder`` in this process: an extraction of ``path``
    made by another process (a sweep extracts its FMUs once for all its workers), which
    this process leaves in place at its exit.

    Parameters
    ----------
    path : Path
        The .fmu file.
    folder : str
        The folder it is extracted to.
    """
    st = path.stat()
    _EXTRACTED[(str(path), st.st_size, st.st_mtime_ns)] = folder
    _BORROWED.add(folder)


#: extractions made by another process (``use_extraction``): not removed at exit
_BORROWED: set[str] = set()

_LIBRARIES: dict[tuple, object] = {}


def library(path: Path, model_description, interface: str = "coSimulation"):
    """fmpy's loader of an FMU's shared library, made once per process, extraction and interface.

    The library stays loaded for the process (``Instance.free`` does not unload it), so
    every instance of the FMU's extraction shares one loader.

    Parameters
    ----------
    path : Path
        The .fmu file.
    model_description : fmpy.model_description.ModelDescription
        Its model description (FMI version, GUID or instantiation token, model identifier).
    interface : str
        "coSimulation" or "modelExchange".

    Returns
    -------
    fmpy's FMU2Slave, FMU2Model, FMU3Slave or FMU3Model
        The loader; only its ``dll`` and ``unzipDirectory`` are used.
    """
    from fmpy import fmi2, fmi3

    md, version = model_description, fmi_version(model_description)
    loader = {(2, "coSimulation"): fmi2.FMU2Slave, (2, "modelExchange"): fmi2.FMU2Model,
              (3, "coSimulation"): fmi3.FMU3Slave, (3, "modelExchange"): fmi3.FMU3Model}[version, interface]
    d = unzip(path)
    ident = getattr(md, interface).modelIdentifier
    key = (d, ident, version, interface)
    slave = _LIBRARIES.get(key)
    if slave is None:
        slave = _LIBRARIES[key] = loader(guid=md.guid, unzipDirectory=d, modelIdentifier=ident)
    return slave


@atexit.register
def _cleanup():
    for d in _EXTRACTED.values():
        if d not in _BORROWED:
            shutil.rmtree(d, ignore_errors=True)


# --- FMU logger --------------------------------------------------------------------------


class Log:
    """The FMU loggers of both versions, keeping the last ``maxlen`` messages of all instances.

    ``callbacks`` is the fmi2CallbackFunctions struct; ``logger3`` the
    fmi3LogMessageCallback, which FMI 3.0 calls with the instance environment an
    instance was given (``environment(name)``) instead of its name.

    Parameters
    ----------
    maxlen : int or None
        The messages kept (None: all).
    """

    def __init__(self, maxlen: int | None = 100):
        from fmpy import calloc, free
        from fmpy.fmi2 import (
            fmi2CallbackAllocateMemoryTYPE,
            fmi2CallbackFreeMemoryTYPE,
            fmi2CallbackFunctions,
            fmi2CallbackLoggerTYPE,
        )
        from fmpy.fmi3 import fmi3LogMessageCallback

        self.messages: deque = deque(maxlen=maxlen)  # (instance, status name, text)
        self.logger3 = fmi3LogMessageCallback(self._log3)
        self._names: list[str] = []  # instance environment k + 1 -> the instance's name
        self.callbacks = fmi2CallbackFunctions()
        self._logger = fmi2CallbackLoggerTYPE(self._log)
        self.callbacks.logger = self._logger
        self.callbacks.allocateMemory = fmi2CallbackAllocateMemoryTYPE(calloc)
        self.callbacks.freeMemory = fmi2CallbackFreeMemoryTYPE(free)
        self.install()

    def install(self) -> None:
        """Make this the process's FMU logger.

        fmpy's native logger proxy (it formats the variadic message in C) forwards
        to one Python logger per process, the last one installed, so every run
        installs ours again in case another fmpy user in the process took it.
        """
        try:
            from fmpy.logging import addLoggerProxy
        except Exception:  # pragma: no cover - platform without the proxy
            return
        # addLoggerProxy stores callbacks.logger and puts the proxy in its place:
        # restore the Python logger first, or the proxy would forward to itself.
        self.callbacks.logger = self._logger
        addLoggerProxy(ctypes.byref(self.callbacks))

    def _log(self, env, instance, status, category, message):
        inst = instance.decode("utf-8", "replace") if instance else "?"
        text = message.decode("utf-8", "replace") if message else ""
        label = STATUS[status] if 0 <= status < len(STATUS) else str(status)
        self.messages.append((inst, label, text.strip()))

    def _log3(self, env, status, category, message):
        k = (env or 0) - 1
        inst = self._names[k] if 0 <= k < len(self._names) else "?"
        text = message.decode("utf-8", "replace") if message else ""
        label = STATUS[status] if 0 <= status < len(STATUS) else str(status)
        self.messages.append((inst, label, text.strip()))

    def environment(self, instance: str) -> c_void_p:
        """The FMI 3.0 instance environment that makes ``logger3`` name ``instance``.

        Parameters
        ----------
        instance : str
            The instance name.

        Returns
        -------
        ctypes.c_void_p
            A small integer key (never dereferenced).
        """
        if instance not in self._names:
            self._names.append(instance)
        return c_void_p(self._names.index(instance) + 1)

    def last(self, instance: str) -> str:
        """The last non-empty line an instance logged ("" if none).

        Parameters
        ----------
        instance : str
            The instance name.

        Returns
        -------
        str
            That line, stripped; "" when the instance logged nothing.
        """
        for inst, _label, text in reversed(self.messages):
            if inst == instance and text:
                line = [ln for ln in text.splitlines() if ln.strip()]
                return line[-1].strip() if line else ""
        return ""


_LOG: Log | None = None


def shared_log() -> Log:
    """The process's one callbacks struct, messages cleared.

    FMUs may keep its pointer (and log through it) after fmi2FreeInstance, so it
    is never freed.

    Returns
    -------
    Log
        The shared logger, installed as fmpy's logger proxy, with no messages.
    """
    global _LOG
    if _LOG is None:
        _LOG = Log()
    else:
        _LOG.install()
    _LOG.messages.clear()
    return _LOG


# --- one FMU instance --------------------------------------------------------------------


class Instance:
    """One instantiated FMU (FMI 2.0 or 3.0, co-simulation or Model Exchange): its raw
    functions and component.

    ``call(name, *args)`` calls a raw function (``dll[name]``, no argtypes) with the
    component ``self.component`` (a ``c_void_p``) first and returns the status as an
    int; counts must be ``c_size_t`` and times ``c_double`` objects, value references
    and values ctypes arrays. The methods make the calls of the FMU's version.

    Parameters
    ----------
    name : str
        The instance name.
    path : Path
        The .fmu file.
    model_description : fmpy.model_description.ModelDescription
        Its model description (version, GUID or token, model identifier).
    log : Log
        The logger whose callbacks the instance gets.
    time : float
        Start time [s], for the error messages.
    interface : str
        "coSimulation" or "modelExchange".
    logging : bool
        loggingOn of the instantiation.

    Raises
    ------
    FMUError
        If the library cannot be loaded or the instantiation returns NULL.
    """

    #: Call pythonfmu FMUs with the GIL held (see the module docstring).
    HOLD_GIL = True

    def __init__(self, name: str, path: Path, model_description, log: Log, time: float,
                 interface: str = "coSimulation", logging: bool = True):
        md = model_description
        self.name, self.md, self.log, self._time = name, md, log, time
        self.fmi_version, self.interface = fmi_version(md), interface
        self._fns: dict = {}
        self._experiment = (0.0, None)  # FMI 3.0: start and stop time, given at initialization
        self.state = None
        try:
            self._slave = library(path, md, interface)
            dll = self._slave.dll
            self.embeds_python = _embeds_python(dll, self._slave.unzipDirectory)
            if self.embeds_python and self.HOLD_GIL:
                dll = ctypes.PyDLL(dll._name, handle=dll._handle)  # the same library, loaded
            self.dll = dll
            self._free = dll[self.fn("FreeInstance")]
        except Exception as e:
            raise FMUError(name, "loading the FMU", None, time,
                           str(e).splitlines()[0] if str(e) else type(e).__name__) from None
        self._free.restype = None
        comp = self._instantiate(logging)
        if not comp:  # the library stays loaded, as after fmi2FreeInstance
            raise FMUError(name, self.fn("Instantiate"), None, time, log.last(name) or "returned NULL")
        self.component = c_void_p(comp)

    def _instantiate(self, logging: bool):
        """The raw instantiation call of the version and interface; the component or None."""
        md, log, name = self.md, self.log, self.name.encode()
        folder = Path(self._slave.unzipDirectory, "resources")
        if self.fmi_version == 2:
            fn, args = "fmi2Instantiate", (name, c_int(int(self.interface == "coSimulation")), md.guid.encode(),
                                           folder.as_uri().encode(), ctypes.byref(log.callbacks), c_int(0),
                                           c_int(int(logging)))
        elif self.interface == "coSimulation":
            fn, args = "fmi3InstantiateCoSimulation", (
                name, md.guid.encode(), (str(folder) + os.sep).encode(), c_bool(False), c_bool(logging),
                c_bool(False), c_bool(False), None, c_size_t(0), log.environment(self.name), log.logger3, None)
        else:
            fn, args = "fmi3InstantiateModelExchange", (
                name, md.guid.encode(), (str(folder) + os.sep).encode(), c_bool(False), c_bool(logging),
                log.environment(self.name), log.logger3)
        f = self.dll[fn]
        f.restype = c_void_p
        try:
            return f(*args)
        except Exception as e:  # a Python error left set (PyDLL handle)
            raise PythonError(self.name, fn, e, self._time) from None

    def fn(self, base: str) -> str:
        """The name of an FMI function in the instance's version.

        Parameters
        ----------
        base : str
            The name without its prefix, as FMI 2.0 spells it ("DoStep", "GetFMUstate",
            "SetReal", ...).

        Returns
        -------
        str
            "fmi2" + base, or the FMI 3.0 name ("fmi3GetFMUState", "fmi3SetFloat64").
        """
        if self.fmi_version == 2:
            return "fmi2" + base
        for t2, t3 in FMI3_CALL_TYPE.items():
            if base.endswith(t2) and base[:3] in ("Get", "Set"):
                base = base[:-len(t2)] + t3
        return "fmi3" + base.replace("FMUstate", "FMUState")

    def address(self, function: str) -> int:
        """The address of an exported function (the stepping kernel's call table).

        Parameters
        ----------
        function : str
            Its name.

        Returns
        -------
        int
            The address.
        """
        return ctypes.cast(self.dll[function], c_void_p).value

    def call(self, function: str, *args, time: float | None = None) -> int:
        """An FMI call outside the stepping loop.

        Parameters
        ----------
        function : str
            The function's name, e.g. "fmi2Terminate".
        *args
            Its arguments after the component, as ctypes objects.
        time : float, optional
            Time of the call [s], for the error (default the start time).

        Returns
        -------
        int
            The status.

        Raises
        ------
        PythonError
            For a Python error the FMU left set.
        AttributeError
            The library does not export the function.
        """
        f = self._fns.get(function)
        if f is None:
            f = self._fns[function] = self.dll[function]
        try:
            return f(self.component, *args)
        except Exception as e:  # a Python error left set (PyDLL handle)
            raise PythonError(self.name, function, e, self._time if time is None else time) from None

    def setup_experiment(self, start: float, stop: float | None) -> int:
        """fmi2SetupExperiment without tolerance, with a stop time; FMI 3.0 keeps both
        for ``enter_initialization_mode`` (it has no such call).

        Parameters
        ----------
        start : float
            Start time [s].
        stop : float or None
            Stop time [s] (None: not defined).

        Returns
        -------
        int
            The status.
        """
        if self.fmi_version == 3:
            self._experiment = (start, stop)
            return 0
        return self.call("fmi2SetupExperiment", c_int(0), c_double(0.0), c_double(start), c_int(stop is not None),
                         c_double(stop or 0.0))

    def enter_initialization_mode(self) -> int:
        """fmi2EnterInitializationMode, or fmi3EnterInitializationMode with the start and
        stop time of ``setup_experiment``.

        Returns
        -------
        int
            The status.
        """
        if self.fmi_version == 2:
            return self.call("fmi2EnterInitializationMode")
        start, stop = self._experiment
        return self.call("fmi3EnterInitializationMode", c_bool(False), c_double(0.0), c_double(start),
                         c_bool(stop is not None), c_double(stop or 0.0))

    def exit_initialization_mode(self) -> int:
        """fmi2ExitInitializationMode / fmi3ExitInitializationMode.

        Returns
        -------
        int
            The status.
        """
        return self.call(self.fn("ExitInitializationMode"))

    def terminate(self) -> int:
        """fmi2Terminate / fmi3Terminate.

        Returns
        -------
        int
            The status.
        """
        return self.call(self.fn("Terminate"))

    def set_values(self, typ: str, vrs, values, time: float | None = None) -> int:
        """One batched set of values of a call type.

        Parameters
        ----------
        typ : str
            "Real", "Integer", "Boolean" or "String".
        vrs : sequence of int
            Value references.
        values : sequence
            The values (str for String).
        time : float, optional
            Time [s], for an error.

        Returns
        -------
        int
            The status.
        """
        n = len(vrs)
        ctype = (CTYPE if self.fmi_version == 2 else CTYPE3)[typ]
        if typ == "String":
            buf = (ctype * n)(*[v.encode("utf-8") for v in values])
        else:
            buf = (ctype * n)(*[float(v) if typ == "Real" else int(v) for v in values])
        args = (c_size_t(n),) * (1 if self.fmi_version == 2 else 2)
        return self.call(self.fn("Set" + typ), (c_uint * n)(*vrs), args[0], buf, *args[1:], time=time)

    def get_values(self, typ: str, vrs, time: float | None = None) -> tuple[int, list]:
        """One batched get of values of a call type.

        Parameters
        ----------
        typ : str
            "Real", "Integer", "Boolean" or "String".
        vrs : sequence of int
            Value references.
        time : float, optional
            Time [s], for an error.

        Returns
        -------
        (int, list)
            The status and the values (float, int, bool or str).
        """
        n = len(vrs)
        buf = ((CTYPE if self.fmi_version == 2 else CTYPE3)[typ] * n)()
        args = (c_size_t(n),) * (1 if self.fmi_version == 2 else 2)
        st = self.call(self.fn("Get" + typ), (c_uint * n)(*vrs), args[0], buf, *args[1:], time=time)
        if typ == "Boolean":
            return st, [bool(v) for v in buf]
        if typ == "String":
            return st, [(v or b"").decode("utf-8", "replace") for v in buf]
        return st, list(buf)

    def terminated(self) -> tuple[bool, float | None]:
        """After an FMI 2.0 Discard: has the FMU terminated, and its last successful time.

        ``fmi2GetBooleanStatus(fmi2Terminated)`` and
        ``fmi2GetRealStatus(fmi2LastSuccessfulTime)``; an FMU that does not support an
        inquiry (any status other than fmi2OK, or a missing function) answers "no" and
        "unknown". A pythonfmu FMU answers "no": pythonfmu says fmi2Terminated true after
        every Discard (its ``do_step`` returned False), whether the slave finished or
        refused the step, so its answer says nothing of the model. FMI 3.0 has no
        status inquiries (fmi3DoStep's terminateSimulation says it): "no".

        Returns
        -------
        (bool, float or None)
            Terminated, and the last successful time [s] (None when not given).
        """
        if self.embeds_python or self.fmi_version != 2:
            return False, None
        flag, when = c_int(0), c_double(0.0)
        try:
            if self.call("fmi2GetBooleanStatus", c_int(FMI2_TERMINATED), ctypes.byref(flag)) != 0 or not flag.value:
                return False, None
            ok = self.call("fmi2GetRealStatus", c_int(FMI2_LAST_SUCCESSFUL_TIME), ctypes.byref(when)) == 0
        except (AttributeError, FMUError):  # not exported, or a Python error left set
            return False, None
        return True, (when.value if ok else None)

    def save_state(self, time: float) -> int:
        """fmi2GetFMUstate / fmi3GetFMUState into this instance's one state (allocated by
        the first call).

        Parameters
        ----------
        time : float
            Time [s], for an error.

        Returns
        -------
        int
            The status.
        """
        if self.state is None:
            self.state = c_void_p()
        return self.call(self.fn("GetFMUstate"), ctypes.byref(self.state), time=time)

    def restore_state(self, time: float) -> int:
        """fmi2SetFMUstate / fmi3SetFMUState of the state ``save_state`` saved.

        Parameters
        ----------
        time : float
            Time [s], for an error.

        Returns
        -------
        int
            The status.
        """
        return self.call(self.fn("SetFMUstate"), self.state, time=time)

    def free_state(self) -> None:
        """fmi2FreeFMUstate / fmi3FreeFMUState of the saved state, if there is one."""
        if self.state is not None and self.state.value:
            self.call(self.fn("FreeFMUstate"), ctypes.byref(self.state))
        self.state = None

    # --- Model Exchange ---

    def sizes(self) -> tuple[int, int]:
        """Model Exchange: the numbers of continuous states and event indicators.

        Returns
        -------
        (int, int)
            From fmi3GetNumberOfContinuousStates / EventIndicators, or the FMI 2.0
            model description.
        """
        if self.fmi_version == 2:
            return self.md.numberOfContinuousStates, self.md.numberOfEventIndicators
        nx, nz = c_size_t(0), c_size_t(0)
        self.call("fmi3GetNumberOfContinuousStates", ctypes.byref(nx))
        self.call("fmi3GetNumberOfEventIndicators", ctypes.byref(nz))
        return nx.value, nz.value

    def me_calls(self) -> dict:
        """Model Exchange: the raw functions of the integration, by role: "set_time",
        "set_x", "get_x", "get_dx", "get_z", "nominals" (each takes the component, then
        a time, or an array and its length as ``c_size_t``), "completed" (see
        ``completed_integrator_step``).

        Returns
        -------
        dict
            Role -> ctypes function object (no argtypes).
        """
        names = {"set_time": "SetTime", "set_x": "SetContinuousStates", "get_x": "GetContinuousStates",
                 "get_dx": "GetDerivatives" if self.fmi_version == 2 else "GetContinuousStateDerivatives",
                 "get_z": "GetEventIndicators", "nominals": "GetNominalsOfContinuousStates",
                 "completed": "CompletedIntegratorStep"}
        return {role: self.dll[f"fmi{self.fmi_version}{fn}"] for role, fn in names.items()}

    def completed_integrator_step(self) -> tuple[int, bool, bool]:
        """fmi2/fmi3CompletedIntegratorStep (no FMU state is set before this point).

        Returns
        -------
        (int, bool, bool)
            The status, enterEventMode and terminateSimulation.
        """
        flag = c_int if self.fmi_version == 2 else c_bool
        enter, stop = flag(0), flag(0)
        st = self.call(self.fn("CompletedIntegratorStep"), flag(1), ctypes.byref(enter), ctypes.byref(stop))
        return st, bool(enter.value), bool(stop.value)

    def enter_event_mode(self) -> int:
        """fmi2EnterEventMode / fmi3EnterEventMode.

        Returns
        -------
        int
            The status.
        """
        return self.call(self.fn("EnterEventMode"))

    def enter_continuous_time_mode(self) -> int:
        """fmi2EnterContinuousTimeMode / fmi3EnterContinuousTimeMode.

        Returns
        -------
        int
            The status.
        """
        return self.call(self.fn("EnterContinuousTimeMode"))

    def update_discrete_states(self) -> tuple[int, dict]:
        """One event iteration: fmi2NewDiscreteStates / fmi3UpdateDiscreteStates.

        Returns
        -------
        (int, dict)
            The status and the event info: "again" (new discrete states needed),
            "terminate", "nominals_changed", "values_changed", "next_time" (the next
            time event [s], or None).
        """
        if self.fmi_version == 2:
            from fmpy.fmi2 import fmi2EventInfo

            info = fmi2EventInfo()
            st = self.call("fmi2NewDiscreteStates", ctypes.byref(info))
            flags = (info.newDiscreteStatesNeeded, info.terminateSimulation, info.nominalsOfContinuousStatesChanged,
                     info.valuesOfContinuousStatesChanged, info.nextEventTimeDefined)
            next_time = info.nextEventTime
        else:
            b = [c_bool(False) for _ in range(5)]
            when = c_double(0.0)
            st = self.call("fmi3UpdateDiscreteStates", *map(ctypes.byref, b), ctypes.byref(when))
            flags, next_time = [x.value for x in b], when.value
        keys = ("again", "terminate", "nominals_changed", "values_changed")
        info = {k: bool(v) for k, v in zip(keys, flags)}
        info["next_time"] = next_time if flags[4] else None
        return st, info

    def free(self) -> None:
        """fmi2FreeInstance / fmi3FreeInstance. The library stays loaded: pythonfmu keeps
        Python objects whose code lives in it, and unloading it has been seen to abort
        the process at exit."""
        self._free(self.component)


def _embeds_python(dll, unzip_dir) -> bool:
    """True for a pythonfmu FMU: its slave runs in this process's interpreter."""
    if not Path(unzip_dir, "resources", "slavemodule.txt").is_file():
        return False
    try:
        dll["finalizePythonInterpreter"]
    except AttributeError:
        return False
    return True
