"""The built-in FMUs as data: their names, the backends that build them, their kind and
design config, and the folder their builds are cached in.

``fmu_build.builtin`` (the cached builds by name) and the backends
(``fmu_build.native``, ``fmu_build.table``) read these; this module imports neither.
"""
from __future__ import annotations

import os
from pathlib import Path

from controllers.designs import DESIGNS
from model.params import NOMINAL

__all__ = ["BACKENDS", "NAMES", "TABLE_MODEL", "TS_DEFAULT", "U_MAX_DEFAULT", "cache_root", "check_backend",
           "design_config", "spec"]

NAMES = ("EHA", "QFT_N", "QFT_FTC")

#: The ways to build an FMU: pythonfmu, or native C (no Python on the target).
BACKENDS = ("python", "native")

#: modelName of the signal table FMUs (``fmu_build.table``): how a system file's table
#: component is recognized when it is read back.
TABLE_MODEL = "SignalTable"

#: Default controller parameters of the built-in designs.
TS_DEFAULT = 1e-3  # [s]
U_MAX_DEFAULT = NOMINAL.u_max  # [V], the motor's saturation


def design_config(name: str) -> dict:
    """Design config of a built-in controller (continuous G and F of the article).

    Parameters
    ----------
    name : str
        "QFT_N" or "QFT_FTC".

    Returns
    -------
    dict
        G, F (num/den in s), Ts [s], u_max [V], Ts_fixed, units, description: the
        format ``fmu_build.design_file.load_design`` returns.
    """
    key = name.split("_", 1)[1]
    G, F = DESIGNS[key]
    label = {"N": "normal-operation design G_N, F_N (Eqs 28, 31)",
             "FTC": "fault-tolerant integrating design G_FTC, F_FTC (Eqs 29, 32)"}[key]
    return {
        "G": {"num": G.num(), "den": G.den(), "discrete": False},
        "F": {"num": F.num(), "den": F.den(), "discrete": False},
        "Ts": TS_DEFAULT, "u_max": U_MAX_DEFAULT, "Ts_fixed": False,
        "units": {"r": "m", "y": "m", "u": "V"},
        "description": f"QFT two-degree-of-freedom controller u = sat(G (F r - y)), {label}, "
                       "Tustin at Ts",
    }


def spec(name: str) -> tuple[str, dict | None]:
    """Kind and design config of the built-in FMU ``name``.

    Parameters
    ----------
    name : str
        "EHA", "QFT_N" or "QFT_FTC".

    Returns
    -------
    tuple
        ("plant", None) or ("controller", design config); ValueError naming the
        valid names for any other.
    """
    if name not in NAMES:
        raise ValueError(f"unknown built-in FMU {name!r}; valid names: {', '.join(NAMES)}")
    if name == "EHA":
        return "plant", None
    return "controller", design_config(name)



def check_backend(backend: str) -> None:
    """ValueError naming the valid backends unless ``backend`` is one of ``BACKENDS``."""
    if backend not in BACKENDS:
        raise ValueError(f"unknown FMU backend {backend!r}; valid backends: {', '.join(BACKENDS)}")


def cache_root(cache_dir=None) -> Path:
    """The FMU cache folder.

    Parameters
    ----------
    cache_dir : path-like, optional
        Explicit folder; default ``$EHA_FMU_CACHE`` or ``~/.cache/eha-cosim/fmus``.

    Returns
    -------
    Path
        The folder (not created here).
    """
    if cache_dir is not None:
        return Path(cache_dir)
    env = os.environ.get("EHA_FMU_CACHE")
    if env:
        return Path(env)
    return Path.home() / ".cache" / "eha-cosim" / "fmus"
