"""Public functions and classes carry numpydoc docstrings with Parameters and Returns
sections (numpydoc's own validator), and every public module declares ``__all__``.

``MODULES`` is the list checked: every public module of ``model``, ``controllers``,
``cosim`` and ``fmu_build`` (the FMU runtime and the native generator included; not the
slave scripts ``fmu_build.assemble`` generates at build time). A new module goes here.
"""
import importlib
import inspect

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
    "cosim.presets", "cosim.run", "cosim.scenario", "cosim.signals", "cosim.ssp",
    "cosim.sweep", "cosim.sweep.cli", "cosim.sweep.execute", "cosim.sweep.report", "cosim.sweep.spec",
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
