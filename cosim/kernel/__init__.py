"""The stepping kernel (``kernel.c``): its build and its ctypes binding.

``library()`` compiles ``kernel.c`` with the project's C toolchain
(``fmu_build.native.builder``: ``find_compiler``, ``compile_library``, the flags of
the native FMUs, among them -ffp-contract=off) into the FMU cache
(``fmu_build.builtin.cache_root``), in a folder named by a hash of its source, the
FMI headers, the builder and the compiler command, once per machine.

``Kernel(plan, instances)`` lays a ``cosim.plan.Plan`` out as the C structs of
``kernel.c`` (value references, sources, factors, buffers; the call table of each
instance, ``CALL_TABLE`` of its FMI version: the addresses of the functions its loaded
library exports, or of the integrator standing in for fmi2DoStep/fmi3DoStep of a Model
Exchange unit, ``cosim.fmi.Instance.address``, and its component handle) and runs chunks
of steps with ``run(n0, n1, signals, rows)``; the buffers a chunk reads and writes come
as addresses (``RowSlab`` holds the recorded rows of many chunks). A plan of FMI 2.0
co-simulation units that embed no Python, all stepping at every point with
Gauss-Seidel, is stepped through the kernel's direct path (``Kernel.direct``; kernel.c
explains it); ``Kernel.DIRECT = False`` sends every plan through the general step.

The library is called through a ``ctypes.PyDLL`` handle (the GIL stays held) when an
FMU embeds Python (pythonfmu: each of its calls takes the GIL itself, and the kernel
asks ``PyErr_Occurred`` after each of its calls, so a Python error the slave left
set ends the chunk at that call and ctypes raises it), else through ``ctypes.CDLL``
(the GIL is released for the chunk). On the pythonfmu Fig 10 loop both handles step
equally fast (benchmarks/cosim_speed.py, a / a": 0.98 to 1.04), so the one that
lets a slave's Python error reach the run's error is used.
"""
from __future__ import annotations

import ctypes
import functools
import hashlib
import os
import threading
from pathlib import Path

import numpy as np

from ..fmi import FMI3_CALL_TYPE
from ..plan import TYPES, Plan

__all__ = ["CALLS", "CALL_TABLE", "KMe", "ME_AFTER", "ME_FALLBACK",
           "PYTHON_ERROR", "TERMINATED", "SANITIZE_ENV", "KernelBuildError", "Kernel", "RowSlab",
           "library", "library_path", "sanitize_default"]

SOURCE = Path(__file__).resolve().parent / "kernel.c"
FMI_HEADERS = ("fmi2Functions.h", "fmi2FunctionTypes.h", "fmi2TypesPlatform.h", "fmi3FunctionTypes.h",
               "fmi3PlatformTypes.h")

#: the kernel's call codes (``kchunk.call``)
CALLS = ("Set", "DoStep", "Get")
#: ``kchunk.status`` of a call that left a Python error set, and of an FMI 3.0 step after
#: which the unit asked to end the run (fmi3DoStep's terminateSimulation)
PYTHON_ERROR, TERMINATED = -1, -2

#: Per FMI version, the kernel's call table of a unit: ``kunit`` field -> FMI function
#: (``Instance.address`` gives its address).
CALL_TABLE = {
    2: {"do_step": "fmi2DoStep", "set_real": "fmi2SetReal", "set_integer": "fmi2SetInteger",
        "set_boolean": "fmi2SetBoolean", "set_string": "fmi2SetString", "get_real": "fmi2GetReal",
        "get_integer": "fmi2GetInteger", "get_boolean": "fmi2GetBoolean", "get_string": "fmi2GetString"},
    3: {"do_step3": "fmi3DoStep", "set_float64": "fmi3SetFloat64", "set_int32": "fmi3SetInt32",
        "set_boolean3": "fmi3SetBoolean", "set_string3": "fmi3SetString", "get_float64": "fmi3GetFloat64",
        "get_int32": "fmi3GetInt32", "get_boolean3": "fmi3GetBoolean", "get_string3": "fmi3GetString"},
}

#: Set to 1, the master runs the AddressSanitizer+UBSan build of the kernel (the
#: memory-safety tests set it, with the ASan runtime preloaded into the interpreter).
SANITIZE_ENV = "EHA_KERNEL_SANITIZE"


def sanitize_default() -> bool:
    """Whether the sanitizer build is the default.

    Returns
    -------
    bool
        True when ``$EHA_KERNEL_SANITIZE`` is 1.
    """
    return os.environ.get(SANITIZE_ENV) == "1"

c_int, c_ll, c_double, c_void_p = ctypes.c_int, ctypes.c_longlong, ctypes.c_double, ctypes.c_void_p
P_INT, P_UINT, P_DOUBLE = ctypes.POINTER(c_int), ctypes.POINTER(ctypes.c_uint), ctypes.POINTER(c_double)


class KernelBuildError(RuntimeError):
    """The kernel cannot be built here (no C compiler, a compiler error): one line."""


class KSet(ctypes.Structure):
    _fields_ = [("type", c_int), ("n", c_int), ("vr", P_UINT), ("source", P_INT), ("plain", P_INT),
                ("factor", P_DOUBLE), ("offset", P_DOUBLE), ("buf", c_void_p), ("bools", c_void_p)]


class KGet(ctypes.Structure):
    _fields_ = [("type", c_int), ("n", c_int), ("vr", P_UINT), ("first", c_int), ("scratch", c_void_p),
                ("bools", c_void_p)]


class KUnit(ctypes.Structure):
    _fields_ = [("comp", c_void_p), ("do_step", c_void_p), ("set_real", c_void_p), ("set_integer", c_void_p),
                ("set_boolean", c_void_p), ("get_real", c_void_p), ("get_integer", c_void_p),
                ("get_boolean", c_void_p), ("step_multiple", c_int), ("embeds_python", c_int),
                ("n_sets", c_int), ("n_gets", c_int), ("fmi3", c_int), ("sets", ctypes.POINTER(KSet)),
                ("gets", ctypes.POINTER(KGet)), ("last_from", c_ll), ("last_step", c_double), ("me", c_void_p),
                ("set_string", c_void_p), ("get_string", c_void_p)] + [(f, c_void_p) for f in CALL_TABLE[3]] + [
                ("last_successful", c_double)]


class KPlan(ctypes.Structure):
    _fields_ = [("n_units", c_int), ("units", ctypes.POINTER(KUnit)), ("jacobi", c_int), ("t0", c_double),
                ("h", c_double), ("n_steps", c_ll), ("real", P_DOUBLE), ("ints", P_INT), ("n_signals", c_int),
                ("every", c_ll), ("n_rec_real", c_int), ("n_rec_int", c_int), ("rec_real", P_INT),
                ("rec_int", P_INT), ("py_err_occurred", c_void_p), ("strs", c_void_p), ("n_str", c_int),
                ("n_rec_str", c_int), ("rec_str", P_INT), ("n_slow", c_int), ("direct", c_int)]


class KMe(ctypes.Structure):
    """``kme`` of kernel.c: a Model Exchange unit stepped by fixed sub-steps in C."""

    _fields_ = [("comp", c_void_p), ("fmi3", c_int), ("rk4", c_int), ("step", c_double), ("nx", c_int),
                ("nz", c_int), ("next_time", c_double), ("ended", c_double), ("work", P_DOUBLE), ("z", P_DOUBLE),
                ("set_time", c_void_p), ("set_x", c_void_p), ("get_x", c_void_p), ("get_dx", c_void_p),
                ("get_z", c_void_p), ("completed", c_void_p), ("fallback", c_void_p), ("after", c_void_p),
                ("c_steps", c_ll), ("py_steps", c_ll)]


#: ``kme``'s Python callbacks: the whole step (t, h), and what follows a completed step
#: that asked for Event Mode or the end (t, status, enterEventMode, terminateSimulation).
ME_FALLBACK = ctypes.CFUNCTYPE(c_int, c_double, c_double)
ME_AFTER = ctypes.CFUNCTYPE(c_int, c_double, c_int, c_int, c_int)


class KChunk(ctypes.Structure):
    # the buffers of a chunk as addresses (ints): set per chunk without ctypes pointer objects
    _fields_ = [("n0", c_ll), ("n1", c_ll), ("signals", c_void_p), ("signal_stride", c_ll),
                ("rows_real", c_void_p), ("rows_int", c_void_p),
                ("max_rows", c_ll), ("snap_real", P_DOUBLE), ("snap_int", P_INT), ("n_rows", c_ll),
                ("reached", c_ll), ("unit", c_int), ("call", c_int), ("type", c_int), ("status", c_int),
                ("time", c_double), ("rows_str", c_void_p), ("snap_str", c_void_p)]


# --- the build ------------------------------------------------------------------------------

_LOCK = threading.Lock()
_LOADED: dict[tuple, tuple] = {}


def _fmi_header_dir() -> Path:
    import fmpy

    return Path(fmpy.__file__).resolve().parent / "c-code"


@functools.cache
def _key(compiler: tuple[str, ...], sanitize: bool) -> str:
    """The build's cache key: a hash of the source, the FMI headers, the builder and the
    compiler command. Made once per process and compiler: reading and hashing the files
    costs some 0.5 ms, a run's share of a native sweep's run (benchmarks/sweep_scaling.py)."""
    from fmu_build.native import builder, toolchain

    h = hashlib.sha256()
    parts = [SOURCE.read_bytes(), Path(builder.__file__).read_bytes(), Path(toolchain.__file__).read_bytes(),
             " ".join(compiler), str(sanitize)]
    parts += [(_fmi_header_dir() / f).read_bytes() for f in FMI_HEADERS]
    for p in parts:
        h.update(p if isinstance(p, bytes) else p.encode())
        h.update(b"\0")
    return h.hexdigest()[:12]


def library_path(sanitize: bool = False) -> Path:
    """The compiled kernel in the cache, built if it is not there.

    Parameters
    ----------
    sanitize : bool
        The AddressSanitizer + UBSan build (a host must preload the ASan runtime).

    Returns
    -------
    Path
        The shared library.

    Raises
    ------
    KernelBuildError
        No C compiler (naming what to install) or a compiler error.
    """
    from fmu_build.builtin import cache_root
    from fmu_build.native import builder

    try:
        # the sanitizer build is gcc's, whose runtime the hosts preload
        compiler = builder.sanitizer_compiler() if sanitize else builder.find_compiler()
    except builder.NativeBuildError as e:
        raise KernelBuildError(f"the co-simulation kernel needs a C compiler: {e}") from None
    folder = cache_root() / f"kernel-{'asan-' if sanitize else ''}{_key(tuple(compiler), sanitize)}"
    out = folder / "cosim_kernel.so"
    if out.is_file():
        return out
    import shutil
    import tempfile

    folder.mkdir(parents=True, exist_ok=True)
    with tempfile.TemporaryDirectory(prefix="eha_kernel_") as stage:
        stage = Path(stage)
        shutil.copyfile(SOURCE, stage / SOURCE.name)
        for f in FMI_HEADERS:
            shutil.copyfile(_fmi_header_dir() / f, stage / f)
        tmp = folder / f".cosim_kernel.{os.getpid()}.{threading.get_ident()}.so"
        try:
            builder.compile_library(stage, [SOURCE.name], tmp, compiler, sanitize=sanitize)
        except builder.NativeBuildError as e:
            raise KernelBuildError(f"building the co-simulation kernel: {e}") from None
        os.replace(tmp, out)
    return out


def library(hold_gil: bool, sanitize: bool = False):
    """The loaded kernel, its functions' signatures set.

    Parameters
    ----------
    hold_gil : bool
        A ``ctypes.PyDLL`` handle (GIL held, Python errors raised after the call)
        rather than ``ctypes.CDLL`` (GIL released).
    sanitize : bool
        The sanitizer build.

    Returns
    -------
    ctypes.CDLL or ctypes.PyDLL
    """
    key = (hold_gil, sanitize)
    with _LOCK:
        if key not in _LOADED:
            path = str(library_path(sanitize))
            lib = (ctypes.PyDLL if hold_gil else ctypes.CDLL)(path)
            for name in ("cosim_kernel_run", "cosim_kernel_set_all", "cosim_kernel_get_all"):
                f = lib[name]
                f.argtypes, f.restype = [ctypes.POINTER(KPlan), ctypes.POINTER(KChunk)], c_int
                setattr(lib, name, f)
            f = lib["cosim_kernel_direct"]
            f.argtypes, f.restype = [ctypes.POINTER(KPlan)], c_int
            lib.cosim_kernel_direct = f
            f = lib["cosim_kernel_free_strings"]
            f.argtypes, f.restype = [c_void_p, c_ll], None
            lib.cosim_kernel_free_strings = f
            _LOADED[key] = (lib,)
        return _LOADED[key][0]


# --- a plan laid out for the kernel ---------------------------------------------------------


class _Arena:
    """The plan's small arrays (value references, sources, factors, buffers of the
    calls) side by side in 4 kB blocks, in the order they are made: the kernel reads a
    unit's at every step, after the FMU's step evicted them from L1, so the fewer cache
    lines they take the better (benchmarks/cosim_speed.py, a'/L)."""

    BLOCK = 4096

    def __init__(self):
        self.blocks: list = []
        self.used = self.BLOCK

    def array(self, ctype, values=(), n: int | None = None):
        """A ctypes array of ``ctype`` holding ``values`` (or ``n`` zeros), at least one element."""
        n = max(1, len(values) if n is None else n)
        size, at = ctypes.sizeof(ctype) * n, -(-self.used // 8) * 8
        if at + size > len(self.blocks[-1] if self.blocks else b""):
            self.blocks.append((ctypes.c_char * max(self.BLOCK, size))())
            at = 0
        arr = (ctype * n).from_buffer(self.blocks[-1], at)
        self.used = at + size
        arr[:len(values)] = values
        return arr


def _fn(dll, name: str) -> int:
    return ctypes.cast(dll[name], c_void_p).value


class Kernel:
    """A plan laid out as ``kernel.c``'s structs, over instantiated FMUs.

    Parameters
    ----------
    plan : cosim.plan.Plan
        The plan (checked against the FMUs by the caller: ``Plan.check``).
    instances : dict
        Unit name -> ``cosim.fmi.Instance``.
    sanitize : bool
        Use the sanitizer build of the kernel.

    Attributes
    ----------
    real, ints : numpy.ndarray
        The value slots (float64, int32), shared with the kernel.
    """

    #: Call the kernel with the GIL held where an FMU embeds Python (see the module
    #: docstring); False releases it for the chunk, so each pythonfmu call takes it back
    #: (benchmarks/cosim_speed.py measures both; a Python error a slave leaves set is then
    #: not seen).
    HOLD_GIL = True

    #: Step the plans ``kernel.c``'s direct path takes through it (True), or every plan
    #: through its general step (False: the tests compare the two, bit for bit).
    DIRECT = True

    def __init__(self, plan: Plan, instances: dict, sanitize: bool = False):
        self.plan = plan
        python = self.HOLD_GIL and any(instances[u.name].embeds_python for u in plan.units)
        self.lib = library(hold_gil=python, sanitize=sanitize)
        self._keep: list = []  # every ctypes object the structs point into
        # the structs, the value slots and the small arrays the kernel reads at every step,
        # in one arena (cache lines)
        a = self._arena = _Arena()
        self.versions = [instances[u.name].fmi_version for u in plan.units]
        kplan, self.chunk = a.array(KPlan)[0], a.array(KChunk)[0]
        units = a.array(KUnit, n=len(plan.units))
        for k, u in enumerate(plan.units):
            self._unit(units[k], u, instances[u.name])
        self.rec_real = np.asarray(plan.recorded["real"], dtype=np.int32)
        self.rec_int = np.asarray(plan.recorded["int"], dtype=np.int32)
        self.rec_str = np.asarray(plan.recorded["str"], dtype=np.int32)
        real, ints = a.array(c_double, n=plan.n_real), a.array(c_int, n=plan.n_int)
        self.real, self.ints = np.frombuffer(real, dtype=np.float64), np.frombuffer(ints, dtype=np.int32)
        self.strs = (c_void_p * max(1, plan.n_str))()  # the String slots: C heap copies
        err = _fn(ctypes.pythonapi, "PyErr_Occurred") if python else None
        kplan.n_units, kplan.units, kplan.jacobi = len(plan.units), units, int(plan.algorithm == "jacobi")
        kplan.t0, kplan.h, kplan.n_steps, kplan.real, kplan.ints = (plan.start_time, plan.step_size, plan.n_steps,
                                                                    real, ints)
        kplan.n_signals, kplan.every, kplan.py_err_occurred = len(plan.signals), plan.every, err
        kplan.n_rec_real, kplan.n_rec_int, kplan.n_rec_str = len(self.rec_real), len(self.rec_int), len(self.rec_str)
        kplan.rec_real, kplan.rec_int, kplan.rec_str = (a.array(c_int, self.rec_real.tolist()),
                                                        a.array(c_int, self.rec_int.tolist()),
                                                        a.array(c_int, self.rec_str.tolist()))
        kplan.strs, kplan.n_str = ctypes.addressof(self.strs), plan.n_str
        kplan.n_slow = sum(u.step_multiple > 1 for u in plan.units)
        kplan.direct = int(self.DIRECT)
        self.kplan = kplan
        self.snap_real = np.zeros(max(1, len(self.rec_real)))
        self.snap_int = np.zeros(max(1, len(self.rec_int)), dtype=np.int32)
        self.chunk = KChunk()
        self.chunk.snap_real, self.chunk.snap_int = self._ptr(self.snap_real, P_DOUBLE), self._ptr(self.snap_int, P_INT)
        self.snap_str = (c_void_p * max(1, len(self.rec_str)))()
        self.chunk.snap_str = ctypes.addressof(self.snap_str)
        self.rows_str = (c_void_p * 1)()  # a run's recorded String rows (run: room for them)
        self.chunk.rows_str = ctypes.addressof(self.rows_str)

    def _ptr(self, arr: np.ndarray, ptype):
        self._keep.append(arr)
        return arr.ctypes.data_as(ptype)

    def _unit(self, ku: KUnit, u, inst) -> None:
        ku.comp = inst.component.value
        ku.fmi3 = int(inst.fmi_version == 3)
        for fld, function in CALL_TABLE[inst.fmi_version].items():
            setattr(ku, fld, inst.address(function))
        ku.me = getattr(inst, "kernel_stepper", lambda: None)()  # cosim.me.ModelExchange: a KMe or None
        ku.step_multiple, ku.embeds_python = u.step_multiple, int(inst.embeds_python)
        ku.last_from, ku.last_step = u.last_from, u.last_step
        a = self._arena
        sets, gets = a.array(KSet, n=len(u.sets)), a.array(KGet, n=len(u.gets))
        for s, op in zip(sets, u.sets):
            ins = op.inputs
            s.type, s.n = TYPES.index(op.type), len(ins)
            s.vr = a.array(ctypes.c_uint, op.vrs)
            s.source = a.array(c_int, [i.index if i.source == "slot" else -1 - i.index for i in ins])
            s.plain = a.array(c_int, [int(i.plain) for i in ins])
            s.factor, s.offset = a.array(c_double, [i.factor for i in ins]), a.array(c_double, [i.offset for i in ins])
            buf = a.array({"Real": c_double, "String": c_void_p}.get(op.type, c_int), n=len(ins))
            bools = a.array(ctypes.c_bool, n=len(ins))  # FMI 3.0 Boolean values
            s.buf, s.bools = ctypes.addressof(buf), ctypes.addressof(bools)
        for g, op in zip(gets, u.gets):
            g.type, g.n, g.vr, g.first = TYPES.index(op.type), len(op.vrs), a.array(ctypes.c_uint, op.vrs), op.first
            if op.type == "String":
                g.scratch = ctypes.addressof(a.array(c_void_p, n=len(op.vrs)))
            elif op.type == "Boolean":
                g.bools = ctypes.addressof(a.array(ctypes.c_bool, n=len(op.vrs)))  # FMI 3.0 Boolean values
        ku.n_sets, ku.n_gets = len(u.sets), len(u.gets)
        ku.sets, ku.gets = ctypes.cast(sets, ctypes.POINTER(KSet)), ctypes.cast(gets, ctypes.POINTER(KGet))

    def run(self, n0: int, n1: int, signals: tuple[int, int], rows: tuple[int, int]) -> bool:
        """Steps ``n0 .. n1 - 1``.

        The buffers come as addresses (a numpy array's ``ctypes.data``), which the
        caller takes once per buffer it reuses (``RowSlab``): getting one from an
        array costs about 2 us.

        Parameters
        ----------
        n0, n1 : int
            The first step and the end (exclusive).
        signals : (int, int)
            The address of a C-order float64 array and its row length (the stride):
            signal j at point n0 + k in [j, k], for k < n1 - n0.
        rows : (int, int)
            The addresses where the recorded rows go: float64 (n, len(rec_real)) and
            int32 (n, len(rec_int)), C order, with n = (n1 - n0) // every + 1.

        Returns
        -------
        bool
            True when every step was made; False at a failed call (``chunk`` says
            which). A Python error a slave left set is raised (PyDLL handle).
        """
        c = self.chunk
        c.n0, c.n1, c.max_rows = n0, n1, (n1 - n0) // self.plan.every + 1
        if len(self.rec_str):
            self.rows_str = (c_void_p * (c.max_rows * len(self.rec_str)))()
            c.rows_str = ctypes.addressof(self.rows_str)
        c.signals, c.signal_stride = signals
        c.rows_real, c.rows_int = rows
        return self.lib.cosim_kernel_run(ctypes.byref(self.kplan), ctypes.byref(c)) == 0

    @property
    def direct(self) -> bool:
        """True when the plan's chunks are stepped by the kernel's direct path."""
        return bool(self.lib.cosim_kernel_direct(ctypes.byref(self.kplan)))

    def set_all(self, n: int, signals: np.ndarray) -> bool:
        """Every unit (stepping order) sets its inputs at point ``n``.

        Parameters
        ----------
        n : int
            The point.
        signals : numpy.ndarray
            (n_signals, 1) float64: the signals at point n.

        Returns
        -------
        bool
            False at a failed call (``failed_call`` says which).
        """
        c = self.chunk
        c.n0, c.signals, c.signal_stride = n, signals.ctypes.data, signals.shape[1]
        return self.lib.cosim_kernel_set_all(ctypes.byref(self.kplan), ctypes.byref(c)) == 0

    def get_all(self, n: int) -> bool:
        """Every unit (stepping order) gets its outputs at point ``n``.

        Parameters
        ----------
        n : int
            The point (its time goes into an error).

        Returns
        -------
        bool
            False at a failed call (``failed_call`` says which).
        """
        self.chunk.n0 = n
        return self.lib.cosim_kernel_get_all(ctypes.byref(self.kplan), ctypes.byref(self.chunk)) == 0

    def failed_call(self) -> tuple[int, str, int, float]:
        """The failed call of the last kernel call.

        Returns
        -------
        tuple
            (unit index in stepping order, FMI function name, status, time [s]);
            status ``PYTHON_ERROR`` for a Python error, ``TERMINATED`` for an FMI 3.0
            step after which the unit asked to end the run.
        """
        c = self.chunk
        version = self.versions[c.unit]
        typ = "" if c.call == 1 else (TYPES[c.type] if version == 2 else FMI3_CALL_TYPE[TYPES[c.type]])
        return c.unit, f"fmi{version}{CALLS[c.call]}{typ}", c.status, c.time

    def last_successful(self, index: int) -> float:
        """fmi3DoStep's lastSuccessfulTime of the unit's ``TERMINATED`` step.

        Parameters
        ----------
        index : int
            The unit's index in stepping order.

        Returns
        -------
        float
            The time [s].
        """
        return self.kplan.units[index].last_successful

    def recorded_now(self) -> tuple[np.ndarray, np.ndarray, list[str]]:
        """The recorded slots now.

        Returns
        -------
        tuple
            One row (1, n) of the recorded real and of the recorded int slots (numpy
            arrays), and the recorded strings (list of str).
        """
        return (self.real[None, self.rec_real], self.ints[None, self.rec_int],
                [_text(self.strs[j]) for j in self.rec_str])

    def snapshot(self) -> tuple[np.ndarray, np.ndarray, list[str]]:
        """The recorded slots at the point the failed step started from.

        Returns
        -------
        tuple
            One row (1, n) of each numeric vector (copies), and the recorded strings.
        """
        return (self.snap_real[None, :len(self.rec_real)].copy(), self.snap_int[None, :len(self.rec_int)].copy(),
                [_text(self.snap_str[i]) for i in range(len(self.rec_str))])

    def string_rows(self, n_rows: int) -> list[str]:
        """The recorded String values of the last run's first rows, their copies freed.

        Parameters
        ----------
        n_rows : int
            The rows the run recorded.

        Returns
        -------
        list of str
            Row after row, the recorded strings of each.
        """
        m = len(self.rec_str)
        out = [_text(self.rows_str[i]) for i in range(n_rows * m)]
        if m:
            self.lib.cosim_kernel_free_strings(ctypes.addressof(self.rows_str), len(self.rows_str))
        return out

    def close(self) -> None:
        """Free the kernel's String copies (slots and snapshot)."""
        for arr in (self.strs, self.snap_str, self.rows_str):
            self.lib.cosim_kernel_free_strings(ctypes.addressof(arr), len(arr))

    def __del__(self):
        try:
            self.close()
        except Exception:  # pragma: no cover - interpreter shutdown
            pass


class RowSlab:
    """Room for recorded rows, handed out a chunk at a time.

    One float64 and one int32 array whose addresses are taken once, each chunk's rows
    written after those of the chunks before (``room``, then ``take`` of the rows the
    chunk recorded): two fresh arrays and their addresses per chunk cost about 6 us
    (benchmarks/cosim_speed.py, a').

    Parameters
    ----------
    capacity : int
        Rows.
    n_real, n_int : int
        The recorded real and int slots of a row.
    """

    def __init__(self, capacity: int, n_real: int, n_int: int):
        self.capacity, self.used, self.n_real, self.n_int = capacity, 0, n_real, n_int
        self.real = np.empty((capacity, max(1, n_real)))
        self.ints = np.empty((capacity, max(1, n_int)), dtype=np.int32)
        self._base = (self.real.ctypes.data, self.ints.ctypes.data)
        self._row = (self.real.strides[0], self.ints.strides[0])

    def room(self, rows: int) -> tuple[int, int] | None:
        """The addresses of room for ``rows`` rows after those taken (``Kernel.run``'s
        ``rows``); None when there is not that much room.

        Parameters
        ----------
        rows : int
            The rows wanted.

        Returns
        -------
        (int, int) or None
            The float64 and int32 rows' addresses.
        """
        if self.used + rows > self.capacity:
            return None
        return self._base[0] + self.used * self._row[0], self._base[1] + self.used * self._row[1]

    def take(self, rows: int) -> tuple[np.ndarray, np.ndarray]:
        """The next ``rows`` rows (views of the recorded slots), marked as taken.

        Parameters
        ----------
        rows : int
            The rows the kernel wrote at ``room``.

        Returns
        -------
        (numpy.ndarray, numpy.ndarray)
            (rows, n_real) float64 and (rows, n_int) int32 views.
        """
        u = self.used
        self.used += rows
        return self.real[u:self.used, :self.n_real], self.ints[u:self.used, :self.n_int]


def _text(ptr) -> str:
    """The UTF-8 text at a C string pointer ("" for NULL)."""
    return ctypes.string_at(ptr).decode("utf-8", "replace") if ptr else ""
