"""Public functions and classes carry numpydoc docstrings with Parameters and Returns
sections (numpydoc's own validator), and every public module declares ``__all__``.

``MODULES`` is the list checked: every public module of ``model``, ``controllers``,
``cosim`` and ``fmu_build`` (the FMU runtime and the native generator included; not the
slave scripts ``fmu_build.assemble`` generates at build time). A new module goes here.

``test_functions_are_at_most_60_lines`` holds every function of those packages to 60 lines
(its docstring aside), but for the ``LONG_FUNCTIONS`` listed.
"""
import ast
import importlib
import inspect
from pathlib import Path

import pytest

numpydoc_validate = pytest.importorskip("numpydoc.validate")

MODULES = (
    "model.params", "model.plant", "model.linear", "model.interface", "model.tf_forms",
    "model.validation",
    "controllers.batchlti", "controllers.bounds", "controllers.closed_loop",
    "controllers.designs", "controllers.discrete", "controllers.interface",
    "controllers.loopshape", "controllers.plots", "controllers.specs",
    "controllers.templates", "controllers.uncertainty", "controllers.verify",
    "cosim", "cosim.api", "cosim.checks", "cosim.fmi", "cosim.graph", "cosim.html_report", "cosim.kernel",
    "cosim.master", "cosim.output", "cosim.plan",
    "cosim.presets", "cosim.run", "cosim.scenario", "cosim.signals", "cosim.ssp", "cosim.systems",
    "cosim.sweep", "cosim.sweep.cli", "cosim.sweep.execute", "cosim.sweep.pool", "cosim.sweep.ranking",
    "cosim.sweep.report", "cosim.sweep.spec",
    "cosim.sweep.signals",
    "fmu_build.__main__", "fmu_build.assemble", "fmu_build.builtin", "fmu_build.crosscheck",
    "fmu_build.design_file", "fmu_build.env", "fmu_build.guard", "fmu_build.interfaces",
    "fmu_build.model_description", "fmu_build.osp", "fmu_build.table",
    "fmu_build.native", "fmu_build.native.builder", "fmu_build.native.generate",
    "fmu_build.runtime.fmi_base", "fmu_build.runtime.plant_slave",
    "fmu_build.runtime.controller_slave", "fmu_build.runtime.table_slave",
)
#: numpydoc validation codes enforced: a docstring exists (GL08), every parameter is
#: documented (PR01) and none that does not exist (PR02), each has a description (PR07),
#: and whatever returns a value has a Returns section (RT01).
CHECKS = ("GL08", "PR01", "PR02", "PR07", "RT01")


def _public_objects(modname):
    """Import paths of the public functions, classes and their public methods.

    Methods a library adds to a class (pydantic's ``model_post_init``, say) are not the
    module's own and are skipped.
    """
    mod = importlib.import_module(modname)
    for name in mod.__all__:
        obj = getattr(mod, name)
        if inspect.isfunction(obj) and obj.__module__ == modname:
            yield f"{modname}.{name}"
        elif inspect.isclass(obj) and obj.__module__ == modname:
            yield f"{modname}.{name}"
            for attr, member in vars(obj).items():
                if attr.startswith("_") or not inspect.isfunction(member) or member.__module__ != modname:
                    continue
                yield f"{modname}.{name}.{attr}"


@pytest.mark.parametrize("modname", MODULES)
def test_module_declares_all(modname):
    mod = importlib.import_module(modname)
    assert isinstance(getattr(mod, "__all__", None), (list, tuple)), f"{modname} has no __all__"
    missing = [n for n in mod.__all__ if not hasattr(mod, n)]
    assert not missing, f"{modname}.__all__ names what it lacks: {missing}"


@pytest.mark.parametrize("modname", MODULES)
def test_public_docstrings_have_numpydoc_sections(modname):
    problems = []
    for path in _public_objects(modname):
        res = numpydoc_validate.validate(path)
        problems += [f"{path}: {code} {msg}" for code, msg in res["errors"] if code in CHECKS]
    assert not problems, "\n".join(problems)


#: The longest a function may be: lines from its ``def`` to its last line, without its docstring.
MAX_FUNCTION_LINES = 60
#: Functions allowed to be longer than that (each entry must still be too long).
LONG_FUNCTIONS: dict[str, set[str]] = {}
ROOT = Path(__file__).resolve().parents[1]


def function_lengths(path: Path) -> dict[str, int]:
    """Lines of each function (and method, and nested function) of a module, its
    docstring left out; by qualified name."""
    lengths = {}

    def visit(node, prefix):
        for child in ast.iter_child_nodes(node):
            if isinstance(child, (ast.FunctionDef, ast.AsyncFunctionDef)):
                n = child.end_lineno - child.lineno + 1
                first = child.body[0]
                if isinstance(first, ast.Expr) and isinstance(first.value, ast.Constant) \
                        and isinstance(first.value.value, str):
                    n -= first.end_lineno - first.lineno + 1
                lengths[prefix + child.name] = n
                visit(child, f"{prefix}{child.name}.")
            elif isinstance(child, ast.ClassDef):
                visit(child, f"{prefix}{child.name}.")
            else:
                visit(child, prefix)

    visit(ast.parse(path.read_text(encoding="utf-8")), "")
    return lengths


def test_functions_are_at_most_60_lines():
    too_long, stale = [], []
    for package in ("cosim", "fmu_build", "model", "controllers"):
        for path in sorted((ROOT / package).rglob("*.py")):
            rel = path.relative_to(ROOT).as_posix()
            allowed = LONG_FUNCTIONS.get(rel, set())
            lengths = function_lengths(path)
            long = {name for name, n in lengths.items() if n > MAX_FUNCTION_LINES}
            too_long += [f"{rel}: {name} has {lengths[name]} lines" for name in sorted(long - allowed)]
            stale += [f"{rel}: {name}" for name in sorted(allowed - long)]
    assert not too_long, f"functions over {MAX_FUNCTION_LINES} lines (docstrings aside):\n" + "\n".join(too_long)
    assert not stale, "LONG_FUNCTIONS lists functions that are no longer too long (remove them):\n" + "\n".join(stale)
