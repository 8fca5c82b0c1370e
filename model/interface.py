"""The FMI interface of the EHA plant FMU, as data: one table every backend reads.

Standard library only: this module also runs inside the plant FMU. ``EHA`` lists
every variable of ``EHA.fmu`` (name, value reference, type, causality, variability,
initial, unit, start, bounds, description, output and initial dependencies), the
unit definitions and the DefaultExperiment. The pythonfmu slave
(``fmu_build/runtime/plant_slave.py``), the model description writer
(``fmu_build/model_description.py``), the cross-check layout and the README's
variable list all read it; nothing else spells a variable of the plant FMU.

Every row names its value reference explicitly: the rows are grouped for a reader
(inputs, outputs by kind, parameters), and their order may change without renumbering
a variable. The released numbers are data (``tests/data/released_value_references.json``)
and a test holds them. ``FMUInterface`` checks that the references of one FMU are
unique and dense (0 .. N-1: pythonfmu numbers in registration order and the native
FMUs index their variable arrays by reference); the backends read the variables in
reference order (``FMUInterface.by_reference``).
"""
from __future__ import annotations

from dataclasses import dataclass, field, replace

from .params import _NON_NEGATIVE, _POSITIVE, DESCRIPTIONS, MAKEUP_LAWS, NOMINAL, UNITS, field_names
from .plant import M3S_TO_LPM

__all__ = [
    "DefaultExperiment",
    "EHA",
    "EHA_EVENT_INDICATORS",
    "EHA_ME",
    "EHA_ME_REFERENCES",
    "EHA_STATES",
    "FMUInterface",
    "LPM",
    "UNIT_DEFINITIONS",
    "Variable",
    "unit_definitions",
]

#: One litre per minute in m3/s (the factor of the unit "L/min"); the plant's own
#: conversion of Q_l to Q_l_lpm is its inverse.
LPM = 1.0 / M3S_TO_LPM

#: FMI unit definitions (FMI 2.0 section 2.2.2) of every unit an FMU of this project
#: may declare: name -> (exponents of kg, m, s, A, rad, factor to SI). Unit names
#: follow ``model.params.UNITS``.
UNIT_DEFINITIONS: dict[str, tuple[int, int, int, int, int, float]] = {
    "1": (0, 0, 0, 0, 0, 1.0),
    "s": (0, 0, 1, 0, 0, 1.0),
    "1/s": (0, 0, -1, 0, 0, 1.0),
    "m": (0, 1, 0, 0, 0, 1.0),
    "m/s": (0, 1, -1, 0, 0, 1.0),
    "m/s2": (0, 1, -2, 0, 0, 1.0),
    "m2": (0, 2, 0, 0, 0, 1.0),
    "m3/s": (0, 3, -1, 0, 0, 1.0),
    "L/min": (0, 3, -1, 0, 0, LPM),
    "m3/rad": (0, 3, 0, 0, -1, 1.0),
    "m3/Pa": (-1, 4, 2, 0, 0, 1.0),
    "m3/(s.Pa)": (-1, 4, 1, 0, 0, 1.0),
    "Pa": (1, -1, -2, 0, 0, 1.0),
    "Pa/s": (1, -1, -3, 0, 0, 1.0),
    "N": (1, 1, -2, 0, 0, 1.0),
    "N/m": (1, 0, -2, 0, 0, 1.0),
    "N.s/m": (1, 0, -1, 0, 0, 1.0),
    "kg": (1, 0, 0, 0, 0, 1.0),
    "V": (1, 2, -3, -1, 0, 1.0),
    "rad/s": (0, 0, -1, 0, 1, 1.0),
    "rad/s2": (0, 0, -2, 0, 1, 1.0),
    "rad/(s.V)": (-1, -2, 2, 1, 1, 1.0),
}

_TYPES = ("Real", "Integer", "Boolean")
_CAUSALITIES = ("parameter", "calculatedParameter", "input", "output", "local", "independent")
_VARIABILITIES = ("constant", "fixed", "tunable", "discrete", "continuous")
_INITIALS = (None, "exact", "approx", "calculated")


@dataclass(frozen=True)
class Variable:
    """One scalar variable of an FMU.

    Parameters
    ----------
    name : str
        Variable name.
    value_reference : int
        FMI value reference.
    type : str
        "Real", "Integer" or "Boolean".
    causality, variability : str
        FMI 2.0 causality and variability.
    initial : str or None
        FMI ``initial`` attribute; None writes none (the FMI default applies:
        "calculated" for outputs).
    unit : str or None
        Unit name (a key of ``UNIT_DEFINITIONS``); None for dimensionless
        Integer/Boolean variables.
    start : float, int, bool or None
        Start value, in ``unit``; None where FMI forbids one (calculated outputs).
    min, max, nominal : float, int or None
        Bounds and nominal value, in ``unit``; None = not declared.
    description : str
        One line.
    dependencies : tuple of str
        Outputs only: the inputs an output depends on directly at a communication
        point (FMI ModelStructure/Outputs); () = none.
    initial_dependencies : tuple of str or None
        Outputs only: the knowns an initial unknown depends on; None = all of them
        (the attribute is omitted).
    derivative : str or None
        Model Exchange: the continuous state this variable is the time derivative of.
    """

    name: str
    value_reference: int
    type: str
    causality: str
    variability: str
    initial: str | None = None
    unit: str | None = None
    start: float | int | bool | None = None
    min: float | int | None = None
    max: float | int | None = None
    nominal: float | None = None
    description: str = ""
    dependencies: tuple[str, ...] = ()
    initial_dependencies: tuple[str, ...] | None = None
    derivative: str | None = None

    def __post_init__(self) -> None:
        if self.type not in _TYPES:
            raise ValueError(f"variable {self.name}: type {self.type!r} not one of {_TYPES}")
        if self.causality not in _CAUSALITIES:
            raise ValueError(f"variable {self.name}: causality {self.causality!r} unknown")
        if self.variability not in _VARIABILITIES:
            raise ValueError(f"variable {self.name}: variability {self.variability!r} unknown")
        if self.initial not in _INITIALS:
            raise ValueError(f"variable {self.name}: initial {self.initial!r} unknown")
        if self.unit is not None and self.unit not in UNIT_DEFINITIONS:
            raise ValueError(f"variable {self.name}: unit {self.unit!r} has no definition")

    @property
    def effective_initial(self) -> str | None:
        """The ``initial`` that applies (FMI 2.0 Table: outputs default to calculated).

        Returns
        -------
        str or None
            "exact", "approx", "calculated", or None where FMI defines none (inputs).
        """
        if self.initial is not None:
            return self.initial
        if self.causality == "output":
            return "calculated"
        if self.causality == "parameter":
            return "exact"
        return None


@dataclass(frozen=True)
class DefaultExperiment:
    """The DefaultExperiment of a model description.

    Parameters
    ----------
    start_time, stop_time, step_size : float
        Start and stop time and communication step [s].
    tolerance : float
        Relative tolerance (the models are fixed-step; importers want one).
    """

    start_time: float = 0.0
    stop_time: float = 15.0
    step_size: float = 1e-3
    tolerance: float = 1e-6


@dataclass(frozen=True)
class FMUInterface:
    """The whole interface of one FMU.

    Parameters
    ----------
    model_name : str
        modelName (and the pythonfmu backend's modelIdentifier).
    description : str
        The model's one-line description.
    variables : tuple of Variable
        In the table's order (grouped for a reader); their value references are
        unique and dense, 0 .. N-1, in any order.
    default_experiment : DefaultExperiment
        Start/stop time, step [s] and relative tolerance.
    unit_definitions : dict
        The units the variables use: name -> (kg, m, s, A, rad exponents, factor).
    author : str
        The model description's ``author``.
    states : tuple of str
        Model Exchange: the continuous states, in the order of the state vector; each
        has a ``der(<name>)`` variable (``with_derivatives``). () = co-simulation only.
    event_indicators : tuple of str
        Model Exchange: what each event indicator watches, in their order.
    """

    model_name: str
    description: str
    variables: tuple[Variable, ...]
    default_experiment: DefaultExperiment = field(default_factory=DefaultExperiment)
    unit_definitions: dict = field(default_factory=dict)
    author: str = "eha-cosim"
    states: tuple[str, ...] = ()
    event_indicators: tuple[str, ...] = ()

    def __post_init__(self) -> None:
        seen = set()
        for v in self.variables:
            if v.name in seen:
                raise ValueError(f"{self.model_name}: variable {v.name} declared twice")
            seen.add(v.name)
        _check_references(self.model_name, self.variables)
        for v in self.variables:
            for d in v.dependencies + (v.initial_dependencies or ()) + ((v.derivative,) if v.derivative else ()):
                if d not in seen:
                    raise ValueError(f"{self.model_name}: {v.name} depends on unknown {d!r}")
        if not self.unit_definitions:
            object.__setattr__(self, "unit_definitions", unit_definitions(self.variables))

    @property
    def by_reference(self) -> tuple[Variable, ...]:
        """The variables in value-reference order (0, 1, ...), the order every backend
        declares them in.

        Returns
        -------
        tuple of Variable
            ``by_reference[i].value_reference == i``.
        """
        return tuple(sorted(self.variables, key=lambda v: v.value_reference))

    def variable(self, name: str) -> Variable:
        """The variable called ``name``.

        Parameters
        ----------
        name : str
            Variable name.

        Returns
        -------
        Variable
            Its entry; KeyError naming it when there is none.
        """
        for v in self.variables:
            if v.name == name:
                return v
        raise KeyError(f"{self.model_name} has no variable {name!r}")

    def names(self, causality: str | None = None) -> tuple[str, ...]:
        """Names of the variables, optionally only those of one causality.

        Parameters
        ----------
        causality : str, optional
            "input", "output", "parameter", ...; None = all.

        Returns
        -------
        tuple of str
            In value-reference order.
        """
        return tuple(v.name for v in self.by_reference if causality in (None, v.causality))


def _check_references(model_name: str, variables) -> None:
    """Raise ValueError unless the value references of ``variables`` are 0 .. N-1, each once."""
    owner: dict[int, str] = {}
    for v in variables:
        if not isinstance(v.value_reference, int) or isinstance(v.value_reference, bool) \
                or v.value_reference < 0:
            raise ValueError(f"{model_name}: variable {v.name} has value reference "
                             f"{v.value_reference!r}, not an integer >= 0")
        if v.value_reference in owner:
            raise ValueError(f"{model_name}: variables {owner[v.value_reference]} and {v.name} "
                             f"share value reference {v.value_reference}")
        owner[v.value_reference] = v.name
    gaps = sorted(set(range(len(owner))) - set(owner))
    if gaps:
        raise ValueError(f"{model_name}: value references must be 0 .. {len(owner) - 1} without gaps; "
                         f"{gaps[0]} is unused (variable {owner[max(owner)]} has {max(owner)})")


def unit_definitions(variables) -> dict[str, tuple]:
    """The unit definitions the ``variables`` use, sorted by name.

    Parameters
    ----------
    variables : iterable of Variable
        Variables whose ``unit`` is set.

    Returns
    -------
    dict
        Unit name -> (kg, m, s, A, rad exponents, factor to SI).
    """
    used = sorted({v.unit for v in variables if v.unit is not None})
    return {u: UNIT_DEFINITIONS[u] for u in used}


# -- the plant ------------------------------------------------------------------------

# Each row names its value reference: released numbers never change, and a new
# variable takes the next free number wherever its row stands.

_INPUTS = (
    # value reference, name, unit, description, min
    (0, "u", "V", "motor voltage command (saturated at u_max)", None),
    (1, "K_i", UNITS["K_i"], DESCRIPTIONS["K_i"], 0.0),
    (2, "F_ext", "N", "external force along +x", None),
)

_OUTPUTS = (
    # value reference, name, unit, description, min, direct dependencies
    # the continuous states, in the order of the state vector (EHA_STATES)
    (3, "x_p", "m", "piston position", None, ()),
    (4, "v_p", "m/s", "piston velocity", None, ()),
    (5, "p_a", "Pa", "cap-side chamber pressure, absolute above tank", 0.0, ()),
    (6, "p_b", "Pa", "rod-side chamber pressure, absolute above tank", 0.0, ()),
    (8, "omega_m", "rad/s", "motor (pump) speed", None, ()),
    # derived from the states; Q_l = K_i (p_a - p_b): the leakage input passes through.
    (7, "p_L", "Pa", "load pressure p_a - alpha p_b", None, ()),
    (9, "Q_l", "m3/s", "internal leakage flow a -> b", None, ("K_i",)),
    (10, "Q_l_lpm", "L/min", "internal leakage flow a -> b", None, ("K_i",)),
)

#: Value references of the discrete outputs (the operating mode).
_MODE_REFERENCES = {"quadrant": 11, "cavitation": 12}

#: Value references of the parameters: every field of model.params.EHAParams but K_i
#: (an input), then the solver's h_max.
_PARAMETER_REFERENCES = {
    "V_d": 13, "tau_m": 14, "K_m": 15, "A_a": 16, "alpha": 17, "C": 18, "m_rod": 19, "m_L": 20,
    "f": 21, "k": 22, "K_a": 23, "K_b": 24, "p_c": 25, "g": 26, "u_max": 27, "p_hys": 28,
    "makeup": 29, "x_p0": 30, "h_max": 31,
}


def _parameter(name: str) -> Variable:
    vr = _PARAMETER_REFERENCES[name]
    if name == "makeup":
        return Variable(name="makeup", value_reference=vr, type="Integer", causality="parameter",
                        variability="fixed", initial="exact", start=MAKEUP_LAWS.index(NOMINAL.makeup),
                        min=0, max=len(MAKEUP_LAWS) - 1,
                        description="auxiliary makeup law: 0 charge (physical), 1 ratio (Eq 11)")
    if name == "h_max":
        return Variable(name="h_max", value_reference=vr, type="Real", causality="parameter",
                        variability="fixed", initial="exact", unit="s", start=0.0, min=0.0,
                        description="largest internal RK4 sub-step; 0 = automatic "
                                    "(0.3 of the fastest time scale)")
    # The bounds are model.params.check_value's: FMI's min is inclusive, so "> 0"
    # goes into the description; alpha is in (0, 1].
    desc = DESCRIPTIONS[name] + (" (> 0)" if name in _POSITIVE else "")
    return Variable(name=name, value_reference=vr, type="Real", causality="parameter",
                    variability="fixed", initial="exact", unit=UNITS[name] or "1",
                    start=float(getattr(NOMINAL, name)),
                    min=0.0 if name in _NON_NEGATIVE or name == "alpha" else None,
                    max=1.0 if name == "alpha" else None, description=desc)


def _plant_variables() -> tuple[Variable, ...]:
    params = [n for n in field_names() if n != "K_i"] + ["h_max"]
    if set(params) != set(_PARAMETER_REFERENCES):
        raise ValueError(f"EHA: parameters {sorted(set(params) ^ set(_PARAMETER_REFERENCES))} "
                         "need a value reference in _PARAMETER_REFERENCES, or have one but no field")
    out = [Variable(name=name, value_reference=vr, type="Real", causality="input", variability="continuous",
                    unit=unit, start=float(getattr(NOMINAL, name, 0.0)), min=lo, description=desc)
           for vr, name, unit, desc, lo in _INPUTS]
    out += [Variable(name=name, value_reference=vr, type="Real", causality="output", variability="continuous",
                     unit=unit, min=lo, description=desc, dependencies=deps)
            for vr, name, unit, desc, lo, deps in _OUTPUTS]
    out.append(Variable(name="quadrant", value_reference=_MODE_REFERENCES["quadrant"], type="Integer",
                        causality="output", variability="discrete", min=1, max=4,
                        description="article quadrant 1-4 (docs/model.md section 2)"))
    out.append(Variable(name="cavitation", value_reference=_MODE_REFERENCES["cavitation"], type="Boolean",
                        causality="output", variability="discrete",
                        description="a chamber pressure was clamped at 0 during the last step"))
    return tuple(out) + tuple(_parameter(name) for name in params)


#: The interface of ``EHA.fmu``.
EHA = FMUInterface(
    model_name="EHA",
    description=("Single-rod electro-hydrostatic actuator with a leaking piston seal "
                 "(Ren et al. 2022), nonlinear, RK4 with event location"),
    variables=_plant_variables(),
    default_experiment=DefaultExperiment(0.0, 15.0, 1e-3, 1e-6),
)


# -- Model Exchange ---------------------------------------------------------------------

#: The continuous states of the plant, in the order of its state vector (model.plant).
EHA_STATES = ("x_p", "v_p", "p_a", "p_b", "omega_m")

#: The nominal magnitude of each state (a stroke, a rod speed, a system pressure, a motor
#: speed, in the states' units): the ``nominal`` of its variable in the Model Exchange
#: interface, by which a host's solver scales its error control.
EHA_STATE_NOMINALS = {"x_p": 0.1, "v_p": 0.1, "p_a": 1e6, "p_b": 1e6, "omega_m": 100.0}

#: The plant's event indicators (eha_plant.c model_me_event_indicators), name ->
#: what it watches: the mode changes the co-simulation plant locates inside a sub-step,
#: and cavitation. Each is a local variable too (FMI 3.0 lists them by value reference).
EHA_EVENT_INDICATORS = {
    "z_V2_band": "V2 side: the load pressure leaving its hysteresis band",
    "z_direction": "motion direction (ratio makeup law): the sign of v_p",
    "z_cavitation_a": "cavitation of chamber a: p_a reaching 0, or, while held at 0, its rate turning positive",
    "z_cavitation_b": "cavitation of chamber b: p_b reaching 0, or, while held at 0, its rate turning positive",
}


def _derivative_unit(unit: str) -> str:
    return {"m": "m/s", "m/s": "m/s2", "Pa": "Pa/s", "rad/s": "rad/s2"}[unit]


#: Value references of the Model Exchange variables of ``EHA.fmu``: the state
#: derivatives, then the event indicators.
EHA_ME_REFERENCES = {
    "der(x_p)": 32, "der(v_p)": 33, "der(p_a)": 34, "der(p_b)": 35, "der(omega_m)": 36,
    "z_V2_band": 37, "z_direction": 38, "z_cavitation_a": 39, "z_cavitation_b": 40,
}


def with_derivatives(interface: FMUInterface, states, event_indicators, references,
                     nominals=None) -> FMUInterface:
    """The interface with Model Exchange: ``der(<state>)`` variables after the others.

    Parameters
    ----------
    interface : FMUInterface
        The co-simulation interface.
    states : sequence of str
        Its continuous states (Real outputs), in state-vector order.
    event_indicators : dict
        Event indicator name -> what it watches, in their order.
    references : dict
        Value reference of each added variable: ``der(<state>)`` and indicator name -> int.
    nominals : dict, optional
        State name -> its nominal magnitude, set as the ``nominal`` of its variable.

    Returns
    -------
    FMUInterface
        The same variables (the states with their ``nominals``), then one local
        continuous Real ``der(x)`` per state and one per event indicator (an
        indicator's unit is "1": only its sign counts), with ``states`` and
        ``event_indicators`` set.
    """
    by_name = {v.name: v for v in interface.variables}
    extra = [Variable(name=f"der({name})", value_reference=references[f"der({name})"], type="Real",
                      causality="local", variability="continuous", initial="calculated",
                      unit=_derivative_unit(by_name[name].unit),
                      description=f"time derivative of {name}", derivative=name) for name in states]
    extra += [Variable(name=name, value_reference=references[name], type="Real",
                       causality="local", variability="continuous", initial="calculated", unit="1",
                       description=f"event indicator: {what}") for name, what in event_indicators.items()]
    nominals = nominals or {}
    variables = tuple(replace(v, nominal=nominals[v.name]) if v.name in nominals else v
                      for v in interface.variables) + tuple(extra)
    return FMUInterface(model_name=interface.model_name, description=interface.description,
                        variables=variables, default_experiment=interface.default_experiment,
                        author=interface.author, states=tuple(states),
                        event_indicators=tuple(event_indicators))


#: ``EHA.fmu`` of the native backend: co-simulation and Model Exchange.
EHA_ME = with_derivatives(EHA, EHA_STATES, EHA_EVENT_INDICATORS, EHA_ME_REFERENCES, EHA_STATE_NOMINALS)
