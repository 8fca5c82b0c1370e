"""The FMI 2.0 co-simulation calls the master makes, behind one adapter.

``Instance`` loads an FMU's shared library through fmpy's public ``FMU2Slave`` (which
finds the platform binary and loads it with ctypes; its ``dll`` handle is all this
module uses of it), once per process and extraction (``library``: fmpy builds a
wrapper for every FMI function, about 3.5 ms), and calls the library's exported
functions directly. The functions
are fetched with ``dll[name]``, a function object of its own per call, without
``argtypes``: ctypes then converts no argument (``from_param`` costs about 1 us per
call), so every argument is passed as a ctypes object built here (``c_void_p``
component, ``c_size_t`` counts, ``c_double`` times, ctypes arrays) and every status
comes back as the C int it is. fmpy's own wrappers are not used: they raise on
Discard, and the master needs the status.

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
import shutil
from collections import deque
from pathlib import Path

__all__ = ["STATUS", "FMUError", "Instance", "Log", "PythonError", "library", "shared_log", "unzip"]

STATUS = ("OK", "Warning", "Discard", "Error", "Fatal", "Pending")

c_double = ctypes.c_double
c_int = ctypes.c_int
c_uint = ctypes.c_uint
c_size_t = ctypes.c_size_t
c_void_p = ctypes.c_void_p

#: fmi2StatusKind values of the status inquiries
FMI2_LAST_SUCCESSFUL_TIME, FMI2_TERMINATED = 2, 3

#: per FMI type: the C type of a value array
CTYPE = {"Real": c_double, "Integer": c_int, "Boolean": c_int, "String": ctypes.c_char_p}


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
        The .fmu file.

    Returns
    -------
    str
        The folder it is extracted to (removed at process exit).
    """
    from fmpy import extract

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


def library(path: Path, model_description):
    """fmpy's loader of an FMU's shared library, made once per process and extraction.

    The library stays loaded for the process (``Instance.free`` does not unload it), so
    every instance of the FMU's extraction shares one loader.

    Parameters
    ----------
    path : Path
        The .fmu file.
    model_description : fmpy.model_description.ModelDescription
        Its model description (GUID, model identifier).

    Returns
    -------
    fmpy.fmi2.FMU2Slave
        The loader; only its ``dll`` and ``unzipDirectory`` are used.
    """
    from fmpy.fmi2 import FMU2Slave

    md = model_description
    d = unzip(path)
    key = (d, md.coSimulation.modelIdentifier)
    slave = _LIBRARIES.get(key)
    if slave is None:
        slave = _LIBRARIES[key] = FMU2Slave(guid=md.guid, unzipDirectory=d,
                                            modelIdentifier=md.coSimulation.modelIdentifier)
    return slave


@atexit.register
def _cleanup():
    for d in _EXTRACTED.values():
        if d not in _BORROWED:
            shutil.rmtree(d, ignore_errors=True)


# --- FMU logger --------------------------------------------------------------------------


class Log:
    """fmi2CallbackFunctions whose logger keeps the last 100 messages of all instances."""

    def __init__(self):
        from fmpy import calloc, free
        from fmpy.fmi2 import (
            fmi2CallbackAllocateMemoryTYPE,
            fmi2CallbackFreeMemoryTYPE,
            fmi2CallbackFunctions,
            fmi2CallbackLoggerTYPE,
        )

        self.messages: deque = deque(maxlen=100)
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
    """One instantiated FMI 2.0 co-simulation FMU: its raw functions and component.

    The raw functions (attributes ``fmi2DoStep``, ``fmi2SetReal``, ...) take the
    component ``self.component`` (a ``c_void_p``) first and return the fmi2Status as
    an int; counts must be ``c_size_t`` and times ``c_double`` objects, value
    references and values ctypes arrays.

    Parameters
    ----------
    name : str
        The instance name.
    path : Path
        The .fmu file.
    model_description : fmpy.model_description.ModelDescription
        Its model description (GUID, model identifier).
    log : Log
        The logger whose callbacks the instance gets.
    time : float
        Start time [s], for the error messages.

    Raises
    ------
    FMUError
        If the library cannot be loaded or fmi2Instantiate returns NULL.
    """

    #: Call pythonfmu FMUs with the GIL held (see the module docstring).
    HOLD_GIL = True

    def __init__(self, name: str, path: Path, model_description, log: Log, time: float):
        md = model_description
        self.name = name
        try:
            self._slave = library(path, md)
            dll = self._slave.dll
            self.embeds_python = _embeds_python(dll, self._slave.unzipDirectory)
            if self.embeds_python and self.HOLD_GIL:
                dll = ctypes.PyDLL(dll._name, handle=dll._handle)  # the same library, loaded
            for f in ("SetupExperiment", "EnterInitializationMode", "ExitInitializationMode", "Terminate",
                      "DoStep", "SetReal", "SetInteger", "SetBoolean", "SetString", "GetReal", "GetInteger",
                      "GetBoolean", "GetString"):
                setattr(self, "fmi2" + f, dll["fmi2" + f])  # a function object of its own: no argtypes
            for f in ("GetBooleanStatus", "GetRealStatus", "GetFMUstate", "SetFMUstate", "FreeFMUstate"):
                # optional for a master: looked up where used
                try:
                    setattr(self, "fmi2" + f, dll["fmi2" + f])
                except AttributeError:
                    pass
            self.dll = dll
            self._free, instantiate = dll["fmi2FreeInstance"], dll["fmi2Instantiate"]
        except Exception as e:
            raise FMUError(name, "loading the FMU", None, time,
                           str(e).splitlines()[0] if str(e) else type(e).__name__) from None
        self._free.restype = None
        instantiate.restype = c_void_p
        resources = Path(self._slave.unzipDirectory, "resources").as_uri().encode()
        try:
            comp = instantiate(name.encode(), c_int(1), md.guid.encode(), resources, ctypes.byref(log.callbacks),
                               c_int(0), c_int(1))
        except Exception as e:  # a Python error left set (PyDLL handle)
            raise PythonError(name, "fmi2Instantiate", e, time) from None
        if not comp:  # the library stays loaded, as after fmi2FreeInstance
            raise FMUError(name, "fmi2Instantiate", None, time, log.last(name) or "returned NULL")
        self.component = c_void_p(comp)
        self._time = time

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
            The fmi2Status.

        Raises
        ------
        PythonError
            For a Python error the FMU left set.
        """
        try:
            return getattr(self, function)(self.component, *args)
        except Exception as e:  # a Python error left set (PyDLL handle)
            raise PythonError(self.name, function, e, self._time if time is None else time) from None

    def setup_experiment(self, start: float, stop: float) -> int:
        """fmi2SetupExperiment without tolerance, with a stop time.

        Parameters
        ----------
        start : float
            Start time [s].
        stop : float
            Stop time [s].

        Returns
        -------
        int
            The fmi2Status.
        """
        return self.call("fmi2SetupExperiment", c_int(0), c_double(0.0), c_double(start), c_int(1),
                             c_double(stop))

    def enter_initialization_mode(self) -> int:
        """fmi2EnterInitializationMode.

        Returns
        -------
        int
            The fmi2Status.
        """
        return self.call("fmi2EnterInitializationMode")

    def exit_initialization_mode(self) -> int:
        """fmi2ExitInitializationMode.

        Returns
        -------
        int
            The fmi2Status.
        """
        return self.call("fmi2ExitInitializationMode")

    def terminate(self) -> int:
        """fmi2Terminate.

        Returns
        -------
        int
            The fmi2Status.
        """
        return self.call("fmi2Terminate")

    def terminated(self) -> tuple[bool, float | None]:
        """After a Discard: has the FMU terminated, and its last successful time.

        ``fmi2GetBooleanStatus(fmi2Terminated)`` and
        ``fmi2GetRealStatus(fmi2LastSuccessfulTime)``; an FMU that does not support an
        inquiry (any status other than fmi2OK, or a missing function) answers "no" and
        "unknown". A pythonfmu FMU answers "no": pythonfmu says fmi2Terminated true after
        every Discard (its ``do_step`` returned False), whether the slave finished or
        refused the step, so its answer says nothing of the model.

        Returns
        -------
        (bool, float or None)
            Terminated, and the last successful time [s] (None when not given).
        """
        if self.embeds_python:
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
        """fmi2GetFMUstate into this instance's one state (allocated by the first call).

        Parameters
        ----------
        time : float
            Time [s], for an error.

        Returns
        -------
        int
            The fmi2Status.
        """
        if not hasattr(self, "state"):
            self.state = c_void_p()
        return self.call("fmi2GetFMUstate", ctypes.byref(self.state), time=time)

    def restore_state(self, time: float) -> int:
        """fmi2SetFMUstate of the state ``save_state`` saved.

        Parameters
        ----------
        time : float
            Time [s], for an error.

        Returns
        -------
        int
            The fmi2Status.
        """
        return self.call("fmi2SetFMUstate", self.state, time=time)

    def free_state(self) -> None:
        """fmi2FreeFMUstate of the saved state, if there is one."""
        if getattr(self, "state", None) is not None and self.state.value:
            self.call("fmi2FreeFMUstate", ctypes.byref(self.state))
        self.state = None

    def free(self) -> None:
        """fmi2FreeInstance. The library stays loaded: pythonfmu keeps Python objects
        whose code lives in it, and unloading it has been seen to abort the process at exit."""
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
