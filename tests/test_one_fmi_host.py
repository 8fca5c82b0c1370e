"""The project has one ctypes FMI host, ``cosim/fmi.py``; the tests drive FMUs through it
(subclasses of ``cosim.fmi.Instance``) or through fmpy, never through a host of their own.

Host code, found in a file's syntax tree:

- ``loads``: a shared library loaded with ctypes (``CDLL``, ``PyDLL``, ``WinDLL``,
  ``cdll``, ``LoadLibrary``, ...), or a foreign function's ``argtypes`` / ``restype`` /
  ``errcheck`` set;
- ``fmi calls``: an FMI function (``fmi2DoStep``, ``fmi3GetFloat64``, ...) taken as an
  attribute or an item of a library handle, or through ``getattr``;
- ``callbacks``: FMI callbacks built (fmpy's ``fmi2CallbackFunctions``, its logger and
  allocator types, ``fmi3LogMessageCallback``, ``addLoggerProxy``), or fmpy's table of
  raw functions ``_functions`` used.

Held: every Python file of ``tests/``, ``cosim/``, ``fmu_build/`` and ``examples/`` but
``cosim/fmi.py``. ``LIBRARIES`` are the files that load a library that is not an FMU's
FMI interface: they may load it and declare its functions (``loads``), never make FMI
calls or build FMI callbacks. Not held: ``benchmarks/``, whose floor variants time bare
FMI calls beside the master's on purpose, and the C hosts in ``tests/compliance`` and
``tests/native``, which stand in for outside importers (they are not ctypes).
"""
from __future__ import annotations

import ast
import re
from pathlib import Path

ROOT = Path(__file__).resolve().parents[1]
HELD = ("tests", "cosim", "fmu_build", "examples")
HOST = "cosim/fmi.py"

#: Files that load a non-FMI library with ctypes, and what it is.
LIBRARIES = {
    "cosim/kernel/__init__.py": "the project's C stepping kernel",
    "cosim/sweep/execute.py": "libc's prctl (a pool worker dies with its parent)",
    "fmu_build/runtime/fmi_base.py": "pythonfmu's finalizePythonInterpreter, from inside a pythonfmu FMU",
}

LOADERS = {"CDLL", "PyDLL", "WinDLL", "OleDLL", "LibraryLoader", "cdll", "pydll", "windll", "oledll",
           "LoadLibrary", "dlopen"}
DECLARATIONS = {"argtypes", "restype", "errcheck"}
CALLBACKS = {"fmi2CallbackFunctions", "fmi2CallbackLoggerTYPE", "fmi2CallbackAllocateMemoryTYPE",
             "fmi2CallbackFreeMemoryTYPE", "fmi2StepFinishedTYPE", "fmi3LogMessageCallback", "addLoggerProxy",
             "_functions"}
#: FMI 2.0 and 3.0 function names (the types, fmi2Real, fmi2EventInfo, ..., are not functions).
FMI_FUNCTION = re.compile(r"fmi[23](Get|Set|Do|Instantiate|Free|Enter|Exit|Terminate|Reset|Setup|Serialize"
                          r"|DeSerialize|Deserialize|Cancel|New|Update|Completed|Activate|Evaluate)\w*")


def _fmi_name(node) -> bool:
    """An FMI function name, or an expression naming one ("fmi2" + base)."""
    if isinstance(node, ast.Constant) and isinstance(node.value, str):
        return bool(FMI_FUNCTION.fullmatch(node.value)) or node.value in ("fmi", "fmi2", "fmi3")
    if isinstance(node, ast.JoinedStr):  # f"fmi{version}{base}"
        return bool(node.values) and _fmi_name(node.values[0])
    return isinstance(node, ast.BinOp) and _fmi_name(node.left)


def host_code(source: str) -> dict[str, list[int]]:
    """The host code of a Python source: kind ("loads", "fmi calls", "callbacks") -> lines.

    Parameters
    ----------
    source : str
        The file's text.

    Returns
    -------
    dict of str to list of int
        The lines of each kind found (kinds not found are absent).
    """
    found: dict[str, set[int]] = {}

    def add(kind, node):
        found.setdefault(kind, set()).add(node.lineno)

    for node in ast.walk(ast.parse(source)):
        names = []
        if isinstance(node, ast.Name):
            names = [node.id]
        elif isinstance(node, ast.Attribute):
            names = [node.attr]
        elif isinstance(node, ast.alias):
            names = [node.name.rsplit(".", 1)[-1]]
        for name in names:
            if name in LOADERS:
                add("loads", node)
            if name in CALLBACKS:
                add("callbacks", node)
        if isinstance(node, (ast.Assign, ast.AugAssign, ast.AnnAssign)):
            targets = node.targets if isinstance(node, ast.Assign) else [node.target]
            if any(isinstance(t, ast.Attribute) and t.attr in DECLARATIONS for t in targets):
                add("loads", node)
        if isinstance(node, ast.Attribute) and FMI_FUNCTION.fullmatch(node.attr):
            add("fmi calls", node)
        if isinstance(node, ast.Subscript) and _fmi_name(node.slice):
            add("fmi calls", node)
        if (isinstance(node, ast.Call) and isinstance(node.func, ast.Name) and node.func.id == "getattr"
                and len(node.args) >= 2 and _fmi_name(node.args[1])):
            add("fmi calls", node)
    return {kind: sorted(lines) for kind, lines in found.items()}


def _held_files():
    for top in HELD:
        for path in sorted((ROOT / top).rglob("*.py")):
            rel = path.relative_to(ROOT).as_posix()
            if rel != HOST and ".venv" not in path.parts:
                yield rel, path


def test_no_ctypes_fmi_host_but_cosim_fmi():
    hosts = []
    for rel, path in _held_files():
        found = host_code(path.read_text(encoding="utf-8"))
        if rel in LIBRARIES:
            found.pop("loads", None)
        hosts += [f"{rel}:{line}: {kind}" for kind, lines in found.items() for line in lines]
    assert not hosts, ("ctypes FMI host code outside cosim/fmi.py (drive FMUs through cosim.fmi.Instance, "
                       "or list a non-FMI library in LIBRARIES):\n" + "\n".join(hosts))


def test_the_host_and_the_libraries_are_seen():
    """The scan finds every kind in cosim/fmi.py, and a library load in each of LIBRARIES
    (an entry whose load is gone goes)."""
    assert set(host_code((ROOT / HOST).read_text(encoding="utf-8"))) == {"loads", "fmi calls", "callbacks"}
    for rel in LIBRARIES:
        assert "loads" in host_code((ROOT / rel).read_text(encoding="utf-8")), rel


def test_the_scan_finds_a_hand_written_host():
    source = '''
import ctypes as C
from fmpy.fmi2 import fmi2CallbackFunctions
lib = C.CDLL("x.so")
lib.fmi2Instantiate.argtypes = [C.c_char_p]
step = getattr(lib, "fmi2" + "DoStep")
get = lib["fmi3GetFloat64"]
'''
    assert host_code(source) == {"loads": [4, 5], "callbacks": [3], "fmi calls": [5, 6, 7]}
    assert host_code("from fmpy.fmi2 import fmi2Real\nx = (fmi2Real * 1)(0.0)\ns.status('fmi2Reset')\n") == {}
