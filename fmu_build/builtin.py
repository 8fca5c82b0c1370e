"""The built-in FMUs by name, built on demand into a cache.

``fmu_path(name)`` turns "EHA", "QFT_N" or "QFT_FTC" into the path of a built
``.fmu``. The cache lives in ``$EHA_FMU_CACHE`` or ``~/.cache/eha-cosim/fmus/``,
one folder per source key (a hash of every file that goes into the FMU and of the
controller design), so a code change rebuilds and old builds stay valid for the
code they came from. Builds write to a temporary file and rename it into place, so
two processes building at once are safe.
"""
from __future__ import annotations

import os
from pathlib import Path

from . import assemble

NAMES = ("EHA", "QFT_N", "QFT_FTC")

#: Default controller parameters of the built-in designs.
TS_DEFAULT = 1e-3  # [s]
U_MAX_DEFAULT = 10.0  # [V], the motor's saturation (model.params u_max)


def design_config(name: str) -> dict:
    """DESIGN dict of a built-in controller (continuous G and F of MODEL.md section 5)."""
    from controllers.designs import DESIGNS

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


def _spec(name: str):
    if name not in NAMES:
        raise ValueError(f"unknown built-in FMU {name!r}; valid names: {', '.join(NAMES)}")
    if name == "EHA":
        return "plant", None
    return "controller", design_config(name)


def cache_root(cache_dir=None) -> Path:
    if cache_dir is not None:
        return Path(cache_dir)
    env = os.environ.get("EHA_FMU_CACHE")
    if env:
        return Path(env)
    return Path.home() / ".cache" / "eha-cosim" / "fmus"


def fmu_path(name: str, cache_dir=None) -> Path:
    """Path of the built-in FMU ``name`` ("EHA", "QFT_N", "QFT_FTC"), building it if needed."""
    kind, config = _spec(name)
    folder = cache_root(cache_dir) / assemble.source_key(name, config)
    path = folder / f"{name}.fmu"
    if path.is_file():
        return path
    return assemble.build(name, kind, folder, config)


def build(name: str, dest) -> Path:
    """Build the built-in FMU ``name`` into the folder ``dest`` (no cache)."""
    kind, config = _spec(name)
    return assemble.build(name, kind, Path(dest), config)
