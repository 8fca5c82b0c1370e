"""Controller design files: TOML in, DESIGN dict of a generic controller FMU out.

``python -m fmu_build controller my_design.toml [--out DIR]`` builds
``<name>.fmu``, a discrete two-degree-of-freedom controller u = sat(G (F r - y))
with the same interface as ``QFT_N.fmu``/``QFT_FTC.fmu`` (inputs ``r``, ``y``;
outputs ``u``, ``r_f``, ``e``; parameters ``Ts``, ``u_max``). Format::

    name = "MyDesign"          # FMU name = modelIdentifier: letters, digits, _
    description = "PI test"    # optional
    Ts = 1e-3                  # [s] default of the parameter Ts (default 1e-3)
    u_max = 10.0               # [V] default of the parameter u_max (default: the motor's, model.params)
    discrete = false           # true: G and F are given in z at Ts (default false)

    [G]                        # required; polynomials highest power first
    num = [80.0, 120.0, 40.0]  #   numerator / denominator coefficients ...
    den = [0.005, 0.15, 1.0, 0.0]

    [F]                        # optional (default F = 1); or in roots:
    form = "zpk"               #   K prod(s - z_i) / prod(s - p_j), roots in rad/s
    gain = 2.0                 #   (z-plane roots when discrete); complex roots as
    zeros = [-5.0]             #   strings "a+bj", in conjugate pairs
    poles = [-0.5, "-1+2j", "-1-2j"]

    [units]                    # optional FMI units of r/y and u (defaults m, V)
    y = "m"
    u = "V"

A transfer function may also take ``form = "corner"`` (corner frequencies, continuous
designs only); the forms are those of ``model.tf_forms``. A table with gain/zeros/poles
and no ``form`` is read as roots (the ``zpk`` form), and the build says so
on stderr; unless, in a continuous design, a root lies in the right half plane, which suggests corner
frequencies copied from an envelope bound: that is an error asking for the form.

Continuous G and F are Tustin-mapped inside the FMU at initialization, at the value
of the parameter ``Ts`` then set (so one FMU serves any sample time); with
``discrete = true`` the coefficients hold for their own ``Ts`` only and the FMU
pins ``Ts`` to it. Each transfer function must be proper. Integrators in G (poles at
s = 0 or z = 1) get the anti-windup of ``controllers.discrete.TwoDofController``.

Errors in the file are reported as one line naming the key, e.g.
``my_design.toml: [G] den: expected a non-empty array``.
"""
from __future__ import annotations

import sys
from pathlib import Path
from typing import Literal

from pydantic import model_validator

from model.params import NOMINAL
from model.tf_forms import TF, Corner, NumDen, Zpk
from model.validation import Positive, Table, fail, read_toml, validate

from .runtime.fmi_base import UNIT_TABLE

__all__ = ["DesignError", "load_design"]

Unit = Literal[tuple(sorted(UNIT_TABLE))]


class DesignError(ValueError):
    """A design file problem; the message is one line naming the key."""


class _Units(Table):
    y: Unit = "m"
    u: Unit = "V"


class _Design(Table):
    name: str
    description: str | None = None
    Ts: Positive = 1e-3
    u_max: Positive = NOMINAL.u_max
    discrete: bool = False
    G: TF
    F: TF = NumDen(num=[1.0], den=[1.0])
    units: _Units = _Units()

    @model_validator(mode="after")
    def _check(self):
        if not (self.name.isidentifier() and self.name.isascii()):
            fail(f"must be an identifier (letters, digits, _), got {self.name!r}", "name")
        for key in ("G", "F"):
            if self.discrete and isinstance(getattr(self, key), Corner):
                fail('corner frequencies are continuous; a discrete design takes num/den or form = "zpk"',
                     (key, "form"))
        return self


def _legacy(data: dict, discrete: bool) -> list[str]:
    """Read gain/zeros/poles without a form as roots (what design files always meant),
    unless a continuous design has a right-half-plane root; returns the notes to print."""
    notes = []
    for key in ("G", "F"):
        table = data.get(key)
        if not isinstance(table, dict) or "form" in table or not {"gain", "zeros", "poles"} & set(table):
            continue
        try:
            roots = Zpk.model_validate({**table, "form": "zpk"})
        except Exception:  # the validation proper reports it
            data[key] = {**table, "form": "zpk"}
            continue
        if not discrete and any(c.real > 0 for c in (*roots.zeros, *roots.poles)):
            raise DesignError(f"[{key}] form: missing, and a root lies in the right half plane; corner "
                              'frequencies? state form = "corner" (K prod(s/z + 1) / prod(s/p + 1)) or '
                              'form = "zpk" (roots: K prod(s - z) / prod(s - p))')
        data[key] = {**table, "form": "zpk"}
        notes.append(f'[{key}]: gain/zeros/poles read as roots (form = "zpk"); state the form to silence this')
    return notes


def load_design(path) -> tuple[str, dict]:
    """Read and validate a controller design file.

    Parameters
    ----------
    path : str or pathlib.Path
        The TOML design file.

    Returns
    -------
    tuple
        (name, DESIGN dict for ``fmu_build.assemble``: G and F as num/den with a
        ``discrete`` flag, Ts [s], u_max [V], Ts_fixed, units, description).
        Raises DesignError with one line naming the file and the key.
    """
    path = Path(path)
    data = read_toml(path, "file", DesignError)
    try:
        notes = _legacy(data, data.get("discrete") is True)
    except DesignError as exc:
        raise DesignError(f"{path}: {exc}") from None
    d = validate(_Design, data, str(path), DesignError)
    for note in notes:
        print(f"{path}: {note}", file=sys.stderr)
    G, F = ({"num": n, "den": dd, "discrete": d.discrete} for n, dd in (d.G.num_den(), d.F.num_den()))
    desc = d.description if d.description is not None else f"user controller {d.name} from a design file"
    return d.name, {
        "G": G, "F": F, "Ts": float(d.Ts), "u_max": float(d.u_max), "Ts_fixed": d.discrete,
        "units": {"r": d.units.y, "y": d.units.y, "u": d.units.u},
        "description": desc + (" (discrete at Ts)" if d.discrete else " (Tustin at Ts)"),
    }
