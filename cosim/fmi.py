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

The calls that take the component alone (``terminate``, ...) are made by one
method factory from their names; ``function_name`` gives a function's name in a
version. The tests drive the FMUs through subclasses of ``Instance`` (raw statuses,
``instantiate=False`` and ``instantiate``, a log of each instance's own): this is the
project's one ctypes FMI host.

Also here: ``FMUError`` (a failed call, naming the FMU, the function, the status and
the time), the FMU loggers (``Log``: any number per process, each getting its own
instances' messages; ``shared_log``, the master's) and the extraction cache.
"""
from __future__ import annotations

import atexit
import ctypes
import functools
import os
import shutil
import sys
from collections import deque
from pathlib import Path

__all__ = ["CALL_TYPE", "FMI3_CALL_TYPE", "INTERFACES", "STATUS", "FMUError", "Instance", "ListLog", "Log",
           "PythonError", "call_type", "fmi_version", "function_name", "interface_of", "library", "shared_log", "unzip"]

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

#: Every ``Log`` made in the process, in order: FMI 2.0 messages come back with the
#: componentEnvironment of the Log they were instantiated with, its position here + 1.
#: Logs are never dropped, since an FMU may keep the callbacks struct's pointer.
_LOGS: list[Log] = []
#: The fmi2CallbackLoggerTYPE that every Log's callbacks struct carries (made once), and
#: the Log installed last, which gets messages that name no Log of this process.
_FMI2 = {"logger": None, "installed": None}


def _text(s: bytes | None) -> str:
    """A C string the FMU passed, decoded ("" for NULL)."""
    return s.decode("utf-8", "replace") if s else ""


def _log2(env, instance, status, category, message):
    """The fmi2CallbackLogger of every Log (behind fmpy's proxy, which formats the
    message): hands the message to the Log that ``env`` names."""
    k = (env or 0) - 1
    log = _LOGS[k] if 0 <= k < len(_LOGS) else _FMI2["installed"]
    if log is not None:
        log.add(_text(instance) or "?", status, _text(category), _text(message))


class Log:
    """The FMU loggers of both versions, keeping the last ``maxlen`` messages of their instances.

    ``callbacks`` is the fmi2CallbackFunctions struct, whose componentEnvironment names
    this Log, so that every Log of the process gets its own instances' messages;
    ``logger3`` the fmi3LogMessageCallback, which FMI 3.0 calls with the instance
    environment an instance was given (``environment(name)``) instead of its name.
    Every message goes through ``add``; a subclass may keep more of it (the raw status,
    the category).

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

        if _FMI2["logger"] is None:
            _FMI2["logger"] = fmi2CallbackLoggerTYPE(_log2)
        self.messages: deque = deque(maxlen=maxlen)  # (instance, status name, text)
        self.logger3 = fmi3LogMessageCallback(self._log3)
        self._names: list[str] = []  # instance environment k + 1 -> the instance's name
        self.callbacks = fmi2CallbackFunctions()
        self.callbacks.allocateMemory = fmi2CallbackAllocateMemoryTYPE(calloc)
        self.callbacks.freeMemory = fmi2CallbackFreeMemoryTYPE(free)
        _LOGS.append(self)
        self.callbacks.componentEnvironment = len(_LOGS)
        self.install()

    def install(self) -> None:
        """Make the Logs' FMI 2.0 logger the process's, this Log the one that gets
        messages naming no Log.

        fmpy's native logger proxy (it formats the variadic message in C) forwards
        to one Python logger per process, the last one installed, so every run
        installs ours again in case another fmpy user in the process took it.
        """
        _FMI2["installed"] = self
        # addLoggerProxy stores callbacks.logger and puts the proxy in its place:
        # restore the Python logger first, or the proxy would forward to itself.
        self.callbacks.logger = _FMI2["logger"]
        try:
            from fmpy.logging import addLoggerProxy
        except Exception:  # pragma: no cover - platform without the proxy
            return
        addLoggerProxy(ctypes.byref(self.callbacks))

    def add(self, instance: str, status: int, category: str, text: str) -> None:
        """Keep one message an FMU logged: (instance, status name, text stripped) in ``messages``.

        Parameters
        ----------
        instance : str
            The instance name the FMU gave ("?" for none).
        status : int
            The status of the message (fmi2Status / fmi3Status).
        category : str
            Its category ("" for none).
        text : str
            The message, formatted, as the FMU gave it.
        """
        label = STATUS[status] if 0 <= status < len(STATUS) else str(status)
        self.messages.append((instance, label, text.strip()))

    def _log3(self, env, status, category, message):
        k = (env or 0) - 1
        self.add(self._names[k] if 0 <= k < len(self._names) else "?", status, _text(category), _text(message))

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


class ListLog(list, Log):
    """A ``Log`` that is also the list of every message it got, as (status, category,
    text): the status as the int the FMU gave, the text unstripped;
    ``messages`` and ``last`` as a ``Log`` keeping all. Given to one instance, it is
    that instance's log (the hosts of the tests).
    """

    def __init__(self):
        list.__init__(self)
        Log.__init__(self, maxlen=None)

    def add(self, instance: str, status: int, category: str, text: str) -> None:
        """Keep the message as ``Log.add`` does, and append (status, category, text).

        Parameters
        ----------
        instance : str
            The instance name the FMU gave (not kept).
        status : int
            The status of the message.
        category : str
            Its category ("" for none).
        text : str
            The message, formatted.
        """
        Log.add(self, instance, status, category, text)
        self.append((status, category, text))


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


@functools.cache
def function_name(version: int, base: str) -> str:
    """The name of an FMI function in a version.

    Parameters
    ----------
    version : int
        2 or 3.
    base : str
        The name without its prefix, as FMI 2.0 spells it ("DoStep", "GetFMUstate",
        "DeSerializeFMUstate", "SetReal", ...).

    Returns
    -------
    str
        "fmi2" + base, or the FMI 3.0 name ("fmi3GetFMUState", "fmi3DeserializeFMUState",
        "fmi3SetFloat64").
    """
    if version == 2:
        return "fmi2" + base
    for t2, t3 in FMI3_CALL_TYPE.items():
        if base.endswith(t2) and base[:3] in ("Get", "Set"):
            base = base[:-len(t2)] + t3
    return "fmi3" + base.replace("FMUstate", "FMUState").replace("DeSerialize", "Deserialize")


def _component_call(base: str):
    """An ``Instance`` method that makes the FMI call ``base`` (its FMI 2.0 name without
    the prefix) with the component alone and returns the status."""
    names = {2: function_name(2, base), 3: function_name(3, base)}

    def method(self) -> int:
        return self.call(names[self.fmi_version])

    method.__name__ = "".join("_" + c.lower() if c.isupper() else c for c in base)[1:]  # "Terminate" -> "terminate"
    method.__qualname__ = "Instance." + method.__name__
    method.__doc__ = f"""{names[2]} / {names[3]}.

        Returns
        -------
        int
            The status.
        """
    return method


class Instance:
    """One FMU instance (FMI 2.0 or 3.0, co-simulation or Model Exchange): its raw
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
        The .fmu file, or the folder of an unpacked FMU.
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
    instantiate : bool
        Instantiate now (default); False: only load the library, for ``instantiate``
        to make the call.

    Raises
    ------
    FMUError
        If the library cannot be loaded or the instantiation returns NULL.
    """

    #: Call pythonfmu FMUs with the GIL held (see the module docstring).
    HOLD_GIL = True

    def __init__(self, name: str, path: Path, model_description, log: Log, time: float,
                 interface: str = "coSimulation", logging: bool = True, instantiate: bool = True):
        md = model_description
        self.name, self.md, self.log, self._time = name, md, log, time
        self.fmi_version, self.interface = fmi_version(md), interface
        self._fns: dict = {}
        self._experiment = (0.0, None)  # FMI 3.0: start and stop time, given at initialization
        self.state = None
        self.component = None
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
        if instantiate and not self.instantiate(logging):  # the library stays loaded, as after FreeInstance
            raise FMUError(name, self.fn("Instantiate"), None, time, log.last(name) or "returned NULL")

    def instantiate(self, logging: bool = True, fmu_type: int | None = None) -> int | None:
        """The instantiation call of the version and interface, as ``name`` (None: a NULL
        name), the model description's GUID or token and the instance's ``log``; sets
        ``component``.

        Parameters
        ----------
        logging : bool
            loggingOn.
        fmu_type : int, optional
            FMI 2.0: the fmuType passed (default that of ``interface``: fmi2CoSimulation
            1, fmi2ModelExchange 0), any int, for the tests of the FMU's refusal.

        Returns
        -------
        int or None
            The component's address, None when the FMU returned NULL.

        Raises
        ------
        PythonError
            For a Python error the FMU left set.
        """
        md, log = self.md, self.log
        name = None if self.name is None else self.name.encode()
        folder = Path(self._slave.unzipDirectory, "resources").absolute()
        if self.fmi_version == 2:
            kind = int(self.interface == "coSimulation") if fmu_type is None else fmu_type
            fn, args = "fmi2Instantiate", (name, c_int(kind), md.guid.encode(), folder.as_uri().encode(),
                                           ctypes.byref(log.callbacks), c_int(0), c_int(int(logging)))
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
        if self.embeds_python:
            _pin_slave_module(folder)
        try:
            comp = f(*args)
        except Exception as e:  # a Python error left set (PyDLL handle)
            raise PythonError(self.name, fn, e, self._time) from None
        self.component = c_void_p(comp) if comp else None
        return comp

    def fn(self, base: str) -> str:
        """The name of an FMI function in the instance's version (``function_name``).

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
        return function_name(self.fmi_version, base)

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

    def function(self, name: str):
        """An exported function, as ``call`` calls it: fetched once per instance, without
        argtypes (every argument a ctypes object, the status a C int).

        Parameters
        ----------
        name : str
            Its name, e.g. "fmi2DoStep".

        Returns
        -------
        ctypes function object
            The function (first argument the component).

        Raises
        ------
        AttributeError
            The library does not export it.
        """
        f = self._fns.get(name)
        if f is None:
            f = self._fns[name] = self.dll[name]
        return f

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
        f = self._fns.get(function) or self.function(function)
        try:
            return f(self.component, *args)
        except ctypes.ArgumentError:  # an argument ctypes cannot pass: the caller's mistake
            raise
        except Exception as e:  # a Python error left set (PyDLL handle)
            raise PythonError(self.name, function, e, self._time if time is None else time) from None

    #: The calls that take the component alone.
    exit_initialization_mode = _component_call("ExitInitializationMode")
    terminate = _component_call("Terminate")
    enter_event_mode = _component_call("EnterEventMode")
    enter_continuous_time_mode = _component_call("EnterContinuousTimeMode")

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
        ctype = (CTYPE if self.fmi_version == 2 else CTYPE3)[typ]
        if typ == "String":
            buf = (ctype * len(vrs))(*[v.encode("utf-8") for v in values])
        else:
            buf = (ctype * len(vrs))(*[float(v) if typ == "Real" else int(v) for v in values])
        return self._array_call("Set" + typ, vrs, buf, time)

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
        buf = ((CTYPE if self.fmi_version == 2 else CTYPE3)[typ] * len(vrs))()
        st = self._array_call("Get" + typ, vrs, buf, time)
        if typ == "Boolean":
            return st, [bool(v) for v in buf]
        if typ == "String":
            return st, [(v or b"").decode("utf-8", "replace") for v in buf]
        return st, list(buf)

    def _array_call(self, function: str, vrs, buf, time: float | None) -> int:
        """fmi2Get/Set<type> (vrs, nvr, values) or fmi3Get/Set<type> (vrs, nvr, values,
        nValues) of ``function`` ("SetReal", ...) with the value array ``buf``."""
        n = c_size_t(len(vrs))
        counts = (n,) if self.fmi_version == 2 else (n, n)
        return self.call(self.fn(function), (c_uint * len(vrs))(*vrs), counts[0], buf, *counts[1:], time=time)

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

    def free_state(self, state=None) -> int:
        """fmi2FreeFMUstate / fmi3FreeFMUState of ``state``, or else of the state
        ``save_state`` saved (if there is one).

        Parameters
        ----------
        state : int or ctypes.c_void_p, optional
            An FMU state handle of a raw fmi2GetFMUstate call; a ``c_void_p`` is set to
            NULL by the call. Default: the instance's own state.

        Returns
        -------
        int
            The status (0 OK when there was no state to free).
        """
        if state is not None:
            return self.call(self.fn("FreeFMUstate"),
                             ctypes.byref(state if isinstance(state, c_void_p) else c_void_p(state)))
        st = 0
        if self.state is not None and self.state.value:
            st = self.call(self.fn("FreeFMUstate"), ctypes.byref(self.state))
        self.state = None
        return st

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
        the process at exit. Once only: the component is None after it."""
        if self.component:
            self._free(self.component)
        self.component = None


#: The ``__dict__`` of a pythonfmu FMU's slave module, once per instantiation of the FMU in
#: this process: pythonfmu 0.7's fmi2Instantiate releases a reference to it that it does
#: not own (a borrowed ``PyModule_GetDict``), so the dict of a slave script that defines no
#: function of its own is freed at its first instantiation and the second one in the
#: process crashes. Each pin makes up for one release; the list grows by one entry per
#: instantiation (a sweep's worker of pythonfmu runs is replaced after a bounded number).
_PINNED: list = []


def _pin_slave_module(resources: Path) -> None:
    """Pin the ``__dict__`` of the slave module named in ``resources/slavemodule.txt``,
    imported first where this process lacks it, as the FMU's binary imports it (from
    ``resources`` at the front of ``sys.path``); an import that fails is the
    instantiation's to report."""
    try:
        name = (resources / "slavemodule.txt").read_text(encoding="utf-8").strip()
    except OSError:
        return
    if name not in sys.modules:
        import importlib

        sys.path.insert(0, str(resources))
        try:
            importlib.import_module(name)
        except Exception:  # noqa: BLE001 - fmi2Instantiate imports it again and reports
            return
    _PINNED.append(vars(sys.modules[name]))


def _embeds_python(dll, unzip_dir) -> bool:
    """True for a pythonfmu FMU: its slave runs in this process's interpreter."""
    if not Path(unzip_dir, "resources", "slavemodule.txt").is_file():
        return False
    try:
        dll["finalizePythonInterpreter"]
    except AttributeError:
        return False
    return True
