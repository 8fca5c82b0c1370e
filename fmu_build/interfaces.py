"""The interface tables of the built-in FMUs by name, and the README's variable list.

    python -m fmu_build.interfaces      # print the list for README section "FMUs"
"""
from __future__ import annotations

from controllers.interface import controller_interface
from model.interface import EHA

from . import builtin
from .model_description import variable_list_markdown

__all__ = ["interface_of", "readme_variable_list"]


def interface_of(model: str):
    """The interface table of the built-in FMU ``model``.

    Parameters
    ----------
    model : str
        "EHA", "QFT_N" or "QFT_FTC".

    Returns
    -------
    model.interface.FMUInterface
        ``model.interface.EHA`` or the controller's ``controller_interface``.
    """
    if model == "EHA":
        return EHA
    if model not in builtin.NAMES:
        raise ValueError(f"unknown built-in FMU {model!r}; valid names: {', '.join(builtin.NAMES)}")
    return controller_interface(model, builtin.design_config(model))


def readme_variable_list() -> str:
    """The variable list of README section "FMUs" (between its variables markers).

    Returns
    -------
    str
        Markdown lines for every built-in FMU.
    """
    return variable_list_markdown([interface_of(n) for n in builtin.NAMES])


if __name__ == "__main__":
    print(readme_variable_list(), end="")
