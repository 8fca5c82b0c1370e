"""The FMI interface of a controller FMU, from its design config.

Standard library only: this module also runs inside the controller FMUs. A design
config is the plain-JSON dict ``fmu_build.builtin.design_config`` and
``fmu_build.design_file.load_design`` return (G, F, Ts, u_max, Ts_fixed, units,
description); ``controller_interface(model_name, config)`` turns it into the
variable table the pythonfmu slave, the native generator and the model description
writer read.
"""
from __future__ import annotations

from model.interface import DefaultExperiment, FMUInterface, Variable

__all__ = ["REFERENCES", "TS_MIN", "controller_interface"]

#: Smallest sample time [s] a controller FMU with continuous G, F accepts: the
#: declared (inclusive) ``min`` of ``Ts``, and what its setter enforces. FMI's min
#: is inclusive, so "> 0" cannot be declared; 1 ns is far below any sample time a
#: host steps an EHA controller at, and Tustin's 2/Ts stays well inside float range.
TS_MIN = 1e-9

#: Value reference of each variable of every controller FMU (QFT_N, QFT_FTC and design
#: files alike): the rows below name theirs from here, so their order may change and a
#: new variable takes the next free number.
REFERENCES = {"r": 0, "y": 1, "u": 2, "r_f": 3, "e": 4, "Ts": 5, "u_max": 6, "r_init": 7, "u_init": 8}


def controller_interface(model_name: str, config: dict) -> FMUInterface:
    """The interface of the controller FMU ``model_name`` built from ``config``.

    Parameters
    ----------
    model_name : str
        modelName of the FMU (e.g. "QFT_FTC").
    config : dict
        Design config: "Ts" [s], "u_max" [unit of u], "Ts_fixed" (bool; a discrete
        design pins Ts), optional "units" {"r", "y", "u"} (defaults m, m, V) and
        "description".

    Returns
    -------
    FMUInterface
        Inputs r, y; outputs u, r_f, e (discrete, held between samples; until the
        first doStep the steady values preset by r_init, u_init, 0 by default);
        parameters Ts [s], u_max, r_init [unit of r], u_init [unit of u].
    """
    units = config.get("units", {})
    ur, uy, uu = units.get("r", "m"), units.get("y", "m"), units.get("u", "V")
    Ts = float(config["Ts"])
    fixed = bool(config.get("Ts_fixed"))
    if not fixed and not Ts >= TS_MIN:
        raise ValueError(f"{model_name}: Ts = {Ts!r} is below the smallest sample time "
                         f"{TS_MIN!r} s a controller FMU accepts")
    v: list[Variable] = []

    def add(**kw):
        v.append(Variable(value_reference=REFERENCES[kw["name"]], type="Real", **kw))

    add(name="r", causality="input", variability="continuous", unit=ur, start=0.0,
        description="reference")
    add(name="y", causality="input", variability="continuous", unit=uy, start=0.0,
        description="measurement (plant output)")
    for name, unit, desc in (("u", uu, "control signal, saturated at +-u_max"),
                             ("r_f", ur, "prefiltered reference F r"),
                             ("e", uy, "error F r - y fed to G")):
        # Outputs change only in doStep: no direct feedthrough, 0 until the first step.
        add(name=name, causality="output", variability="discrete", initial="calculated",
            unit=unit, description=desc + " (held between samples)", dependencies=(),
            initial_dependencies=("r_init", "u_init"))
    add(name="Ts", causality="parameter", variability="fixed", initial="exact", unit="s",
        start=Ts, min=Ts if fixed else TS_MIN, max=Ts if fixed else None,
        description="sample time" + (" (fixed by the discrete design)" if fixed else
                                     "; continuous G, F are Tustin-mapped at it"))
    add(name="u_max", causality="parameter", variability="fixed", initial="exact", unit=uu,
        start=float(config["u_max"]), min=0.0,
        description="saturation of u, with anti-windup of G (> 0)")
    add(name="r_init", causality="parameter", variability="fixed", initial="exact", unit=ur,
        start=0.0, description="reference = measurement the controller starts in steady "
                               "state at (with u_init)")
    add(name="u_init", causality="parameter", variability="fixed", initial="exact", unit=uu,
        start=0.0, description="output the controller starts in steady state with, at r = y = "
                               "r_init (|u_init| <= u_max; 0 for G without integrator)")
    return FMUInterface(model_name=model_name, description=config.get("description", ""),
                        variables=tuple(v),
                        default_experiment=DefaultExperiment(0.0, 15.0, 1e-3, 1e-6))
