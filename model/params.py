"""Parameter set of the single-rod EHA (docs/model.md, parameters; article Table 1).

Standard library only: this module runs inside the plant FMU.

All values are SI. ``RANGES`` holds the Table 1 uncertainty ranges, ``UNITS`` the
unit of every field (FMI unit names, e.g. ``m3/(s.Pa)``), ``DESCRIPTIONS`` one line
each.
"""
from __future__ import annotations

import math
from dataclasses import dataclass, fields, replace

__all__ = ["DESCRIPTIONS", "MAKEUP_LAWS", "NOMINAL", "RANGES", "UNITS", "EHAParams", "check_value",
           "field_names", "validate"]

MAKEUP_LAWS = ("charge", "ratio")

#: Table 1 ranges (lo, hi) of the uncertain parameters, SI units.
RANGES: dict[str, tuple[float, float]] = {
    "tau_m": (2.3, 4.0),
    "K_m": (5.6, 6.0),
    "K_i": (0.0, 2.4e-11),
    "C": (2.20e-12, 7.03e-12),
    "m_rod": (9.0, 11.0),
    "m_L": (0.0, 300.0),
    "f": (600.0, 1200.0),
    "k": (0.0, 130e3),
    "K_a": (2.08e-10, 4.65e-10),
    "K_b": (2.08e-10, 4.65e-10),
}

UNITS: dict[str, str] = {
    "V_d": "m3/rad",
    "tau_m": "1/s",
    "K_m": "rad/(s.V)",
    "A_a": "m2",
    "alpha": "1",
    "K_i": "m3/(s.Pa)",
    "C": "m3/Pa",
    "m_rod": "kg",
    "m_L": "kg",
    "f": "N.s/m",
    "k": "N/m",
    "K_a": "m3/(s.Pa)",
    "K_b": "m3/(s.Pa)",
    "p_c": "Pa",
    "g": "m/s2",
    "u_max": "V",
    "p_hys": "Pa",
    "makeup": "",
    "x_p0": "m",
}

DESCRIPTIONS: dict[str, str] = {
    "V_d": "pump displacement",
    "tau_m": "motor corner frequency (1/time constant), Eq 2",
    "K_m": "motor speed gain",
    "A_a": "cap-side piston area",
    "alpha": "area ratio A_b/A_a",
    "K_i": "internal (cross-port) leakage coefficient, the fault",
    "C": "hydraulic compliance of one chamber, Eq 8",
    "m_rod": "piston and rod mass",
    "m_L": "load mass",
    "f": "viscous damping",
    "k": "environment stiffness",
    "K_a": "pressure-sensitivity gain of the auxiliary circuit, cap side",
    "K_b": "pressure-sensitivity gain of the auxiliary circuit, rod side",
    "p_c": "charge pressure (relief valve setting)",
    "g": "gravitational acceleration (acts along +x)",
    "u_max": "motor voltage saturation",
    "p_hys": "hysteresis band of the V2 switching on p_L",
    "makeup": "auxiliary makeup law: 'charge' (physical) or 'ratio' (Eq 11)",
    "x_p0": "initial piston position (static equilibrium)",
}


@dataclass(frozen=True)
class EHAParams:
    """Parameters of the single-rod EHA, SI units (see ``UNITS``).

    Defaults are the article's nominal values with its test load (300 kg against a
    130 kN/m spring) and a healthy seal (K_i = 0). ``K_i`` here is the default of the
    time-varying leakage input.
    """

    V_d: float = 8e-6
    tau_m: float = 3.0
    K_m: float = 5.8
    A_a: float = 3167e-6
    alpha: float = 0.75
    K_i: float = 0.0
    C: float = 3.46e-12
    m_rod: float = 10.0
    m_L: float = 300.0
    f: float = 900.0
    k: float = 130e3
    K_a: float = 4.65e-10
    K_b: float = 4.65e-10
    p_c: float = 5.5e5
    g: float = 9.81
    u_max: float = 10.0
    p_hys: float = 5e3
    makeup: str = "charge"
    x_p0: float = 0.0

    def __post_init__(self) -> None:
        validate(self)

    @property
    def M(self) -> float:
        """Moving mass m_rod + m_L [kg]."""
        return self.m_rod + self.m_L

    @property
    def A_b(self) -> float:
        """Rod-side piston area alpha A_a [m2]."""
        return self.alpha * self.A_a

    def replace(self, **changes) -> EHAParams:
        """A copy with some parameters changed (validated).

        Parameters
        ----------
        **changes : float or str
            New values by field name, SI units (``UNITS``).

        Returns
        -------
        EHAParams
            The changed copy; an unknown name or a bad value raises ValueError naming it.
        """
        unknown = set(changes) - set(field_names())
        if unknown:
            raise ValueError(f"unknown EHA parameter {sorted(unknown)[0]!r}")
        return replace(self, **changes)

    def as_dict(self) -> dict:
        """Every field by name.

        Returns
        -------
        dict
            Field name -> value (SI, ``UNITS``).
        """
        return {f.name: getattr(self, f.name) for f in fields(self)}


def _parameters_section() -> str:
    """The numpydoc Parameters section of EHAParams, from UNITS and DESCRIPTIONS."""
    lines = ["", "    Parameters", "    ----------"]
    for f in fields(EHAParams):
        kind = "str" if f.name == "makeup" else "float"
        unit = f" [{UNITS[f.name]}]" if UNITS[f.name] else ""
        lines += [f"    {f.name} : {kind}", f"        {DESCRIPTIONS[f.name]}{unit}."]
    return "\n".join(lines) + "\n    "


EHAParams.__doc__ = EHAParams.__doc__.rstrip() + "\n" + _parameters_section()


def field_names() -> tuple[str, ...]:
    """Names of the fields of ``EHAParams``, in order.

    Returns
    -------
    tuple of str
    """
    return tuple(f.name for f in fields(EHAParams))


# (name, predicate, what it must be)
_POSITIVE = ("V_d", "tau_m", "K_m", "A_a", "C", "m_rod", "u_max", "g")
_NON_NEGATIVE = ("K_i", "m_L", "f", "k", "K_a", "K_b", "p_c", "p_hys")


def check_value(name: str, value) -> float:
    """Check one numeric parameter.

    Parameters
    ----------
    name : str
        Field name (decides the allowed range).
    value : object
        The value, SI units (``UNITS``).

    Returns
    -------
    float
        The value as float; ValueError naming the parameter if it is not a finite
        number in its range.
    """
    if isinstance(value, bool) or not isinstance(value, (int, float)):
        raise ValueError(f"parameter {name} must be a number, got {value!r}")
    value = float(value)
    if not math.isfinite(value):
        raise ValueError(f"parameter {name} must be finite, got {value!r}")
    if name in _POSITIVE and value <= 0.0:
        raise ValueError(f"parameter {name} must be > 0, got {value!r}")
    if name in _NON_NEGATIVE and value < 0.0:
        raise ValueError(f"parameter {name} must be >= 0, got {value!r}")
    if name == "alpha" and not 0.0 < value <= 1.0:
        raise ValueError(f"parameter alpha must be in (0, 1], got {value!r}")
    return value


def validate(p: EHAParams) -> None:
    """Check every field of a parameter set.

    Parameters
    ----------
    p : EHAParams
        The set.

    Raises
    ------
    ValueError
        Naming the first non-finite or non-physical parameter.
    """
    for f in fields(p):
        value = getattr(p, f.name)
        if f.name == "makeup":
            if value not in MAKEUP_LAWS:
                raise ValueError(f"parameter makeup must be one of {MAKEUP_LAWS}, got {value!r}")
            continue
        check_value(f.name, value)


NOMINAL = EHAParams()
