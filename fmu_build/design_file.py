"""Controller design files: TOML in, DESIGN dict of a generic controller FMU out.

``python -m fmu_build controller my_design.toml [--out DIR]`` builds
``<name>.fmu``, a discrete two-degree-of-freedom controller u = sat(G (F r - y))
with the same interface as ``QFT_N.fmu``/``QFT_FTC.fmu`` (inputs ``r``, ``y``;
outputs ``u``, ``r_f``, ``e``; parameters ``Ts``, ``u_max``). Format::

    name = "MyDesign"          # FMU name = modelIdentifier: letters, digits, _
    description = "PI test"    # optional
    Ts = 1e-3                  # [s] default of the parameter Ts (default 1e-3)
    u_max = 10.0               # [V] default of the parameter u_max (default 10)
    discrete = false           # true: G and F are given in z at Ts (default false)

    [G]                        # required; polynomials highest power first
    num = [80.0, 120.0, 40.0]  #   numerator / denominator coefficients ...
    den = [0.005, 0.15, 1.0, 0.0]

    [F]                        # optional (default F = 1); or as gain/zeros/poles:
    gain = 2.0                 #   K prod(s - z_i) / prod(s - p_j), roots in rad/s
    zeros = [-5.0]             #   (z-plane roots when discrete); complex roots as
    poles = [-0.5, "-1+2j", "-1-2j"]  # strings "a+bj", in conjugate pairs

    [units]                    # optional FMI units of r/y and u (defaults m, V)
    y = "m"
    u = "V"

Continuous G and F are Tustin-mapped inside the FMU at initialization, at the value
of the parameter ``Ts`` then set (so one FMU serves any sample time); with
``discrete = true`` the coefficients hold for their own ``Ts`` only and the FMU
pins ``Ts`` to it. Each transfer function must be proper. Integrators in G (poles at
s = 0 or z = 1) get the anti-windup of ``controllers.discrete.TwoDofController``.

Errors in the file are reported as one line naming the key, e.g.
``my_design.toml: [G] den must be a non-empty list of numbers``.
"""
from __future__ import annotations

import math
from pathlib import Path

try:
    import tomllib
except ModuleNotFoundError:  # Python < 3.11
    import tomli as tomllib

from .runtime.fmi_base import UNIT_TABLE

_TOP = {"name", "description", "Ts", "u_max", "discrete", "G", "F", "units"}


class DesignError(ValueError):
    """A design file problem; the message is one line naming the key."""


def _numbers(where, key, value) -> list[float]:
    if not isinstance(value, list) or not value or not all(
            isinstance(v, (int, float)) and not isinstance(v, bool) for v in value):
        raise DesignError(f"[{where}] {key} must be a non-empty list of numbers, got {value!r}")
    out = [float(v) for v in value]
    if not all(math.isfinite(v) for v in out):
        raise DesignError(f"[{where}] {key} must be finite, got {value!r}")
    return out


def _roots(where, key, value) -> list[complex]:
    if not isinstance(value, list):
        raise DesignError(f"[{where}] {key} must be a list of roots, got {value!r}")
    out = []
    for v in value:
        try:
            c = complex(v.replace(" ", "")) if isinstance(v, str) else complex(float(v))
        except (TypeError, ValueError):
            raise DesignError(f"[{where}] {key}: cannot read root {v!r}") from None
        out.append(c)
    return out


def _poly_from_roots(where, key, roots) -> list[float]:
    import numpy as np

    if not roots:
        return [1.0]
    c = np.poly(np.array(roots, dtype=complex))
    if np.max(np.abs(c.imag)) > 1e-9 * np.max(np.abs(c.real)):
        raise DesignError(f"[{where}] {key}: complex roots must come in conjugate pairs")
    return [float(x) for x in c.real]


def _tf(where, table) -> dict:
    if not isinstance(table, dict):
        raise DesignError(f"[{where}] must be a table")
    keys = set(table)
    if keys & {"num", "den"} and keys & {"gain", "zeros", "poles"}:
        raise DesignError(f"[{where}] give either num/den or gain/zeros/poles, not both")
    if keys & {"num", "den"}:
        unknown = keys - {"num", "den"}
        if unknown:
            raise DesignError(f"[{where}] unknown key {sorted(unknown)[0]!r}")
        if "den" not in table or "num" not in table:
            raise DesignError(f"[{where}] needs both num and den")
        num, den = _numbers(where, "num", table["num"]), _numbers(where, "den", table["den"])
    else:
        unknown = keys - {"gain", "zeros", "poles"}
        if unknown:
            raise DesignError(f"[{where}] unknown key {sorted(unknown)[0]!r}")
        if "gain" not in table:
            raise DesignError(f"[{where}] needs num/den or gain/zeros/poles")
        gain = table["gain"]
        if isinstance(gain, bool) or not isinstance(gain, (int, float)) or not math.isfinite(gain):
            raise DesignError(f"[{where}] gain must be a finite number, got {gain!r}")
        num = [float(gain) * c for c in
               _poly_from_roots(where, "zeros", _roots(where, "zeros", table.get("zeros", [])))]
        den = _poly_from_roots(where, "poles", _roots(where, "poles", table.get("poles", [])))
    while len(num) > 1 and num[0] == 0.0:
        num = num[1:]
    while len(den) > 1 and den[0] == 0.0:
        den = den[1:]
    if den[0] == 0.0:
        raise DesignError(f"[{where}] den must not be zero")
    if len(num) > len(den):
        raise DesignError(f"[{where}] must be proper (degree of num <= degree of den)")
    return {"num": num, "den": den}


def load_design(path) -> tuple[str, dict]:
    """Read a design file; return (name, DESIGN dict). Raises DesignError (one line)."""
    path = Path(path)
    try:
        data = tomllib.loads(path.read_text())
    except FileNotFoundError:
        raise DesignError(f"{path}: no such file") from None
    except tomllib.TOMLDecodeError as exc:
        raise DesignError(f"{path}: invalid TOML: {exc}") from None
    try:
        return _design(data)
    except DesignError as exc:
        raise DesignError(f"{path}: {exc}") from None


def _design(data: dict) -> tuple[str, dict]:
    unknown = set(data) - _TOP
    if unknown:
        raise DesignError(f"unknown key {sorted(unknown)[0]!r}")
    name = data.get("name")
    if not isinstance(name, str) or not name.isidentifier() or not name.isascii():
        raise DesignError(f"name must be an identifier (letters, digits, _), got {name!r}")
    Ts = data.get("Ts", 1e-3)
    if isinstance(Ts, bool) or not isinstance(Ts, (int, float)) or not (Ts > 0 and math.isfinite(Ts)):
        raise DesignError(f"Ts must be a number > 0 [s], got {Ts!r}")
    u_max = data.get("u_max", 10.0)
    if isinstance(u_max, bool) or not isinstance(u_max, (int, float)) or not u_max > 0:
        raise DesignError(f"u_max must be a number > 0, got {u_max!r}")
    discrete = data.get("discrete", False)
    if not isinstance(discrete, bool):
        raise DesignError(f"discrete must be true or false, got {discrete!r}")
    if "G" not in data:
        raise DesignError("missing table [G]")
    G = _tf("G", data["G"])
    F = _tf("F", data["F"]) if "F" in data else {"num": [1.0], "den": [1.0]}
    units = data.get("units", {})
    if not isinstance(units, dict) or set(units) - {"y", "u"}:
        raise DesignError("[units] may hold only y and u")
    for k, v in units.items():
        if v not in UNIT_TABLE:
            raise DesignError(f"[units] {k} = {v!r} is not one of {', '.join(sorted(UNIT_TABLE))}")
    uy, uu = units.get("y", "m"), units.get("u", "V")
    G["discrete"] = F["discrete"] = discrete
    desc = data.get("description", f"user controller {name} from a design file")
    if not isinstance(desc, str):
        raise DesignError(f"description must be a string, got {desc!r}")
    return name, {
        "G": G, "F": F, "Ts": float(Ts), "u_max": float(u_max), "Ts_fixed": discrete,
        "units": {"r": uy, "y": uy, "u": uu},
        "description": desc + (" (discrete at Ts)" if discrete else " (Tustin at Ts)"),
    }
