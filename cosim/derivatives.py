"""First-order input derivatives for FMUs that declare ``canInterpolateInputs``.

An FMU instance whose model description declares ``canInterpolateInputs = true`` gets,
before each of its steps, ``fmi2SetRealInputDerivatives`` of order 1 for every Real
input a connection feeds from a Real output of an FMU that steps every communication
step (a fast neighbour): the slope of the connected value over the last communication
step, ``factor * (v(t_n) - v(t_n - h)) / h`` (``v`` read from the master's value slots,
the connection's factor with its unit conversion). The FMU can then extrapolate those
inputs linearly over its step instead of holding them, which matters most for a slow
FMU (``step_multiple`` M > 1) whose step spans M of its neighbour's. At the start
time, with no earlier point, the slope is 0. The master then runs one communication
step per kernel call (``cosim.master.Master.run``), so that every point is seen.
"""
from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from .fmi import FMUError, c_double, c_int, c_size_t, c_uint

__all__ = ["InputDerivatives"]


@dataclass
class _Target:
    """One interpolating FMU instance: its inputs' value references, the value slots
    of their sources and the connections' factors."""

    name: str
    step_multiple: int
    vr: object  # ctypes array of fmi2ValueReference
    slots: np.ndarray
    factors: np.ndarray


class InputDerivatives:
    """The input derivatives of a scenario's interpolating FMUs (see the module).

    Parameters
    ----------
    sc : cosim.scenario.Scenario
        The validated scenario.
    plan : cosim.plan.Plan
        Its run plan (the value slots of the connected outputs).
    """

    def __init__(self, sc, plan):
        self.h = plan.step_size
        fast = {name for name, cfg in sc.fmus.items() if cfg.step_multiple == 1}
        self.targets: list[_Target] = []
        for name, cfg in sc.fmus.items():
            md = cfg.model_description
            cs = md.coSimulation
            if md.fmiVersion != "2.0" or cs is None or not cs.canInterpolateInputs:  # an FMI 2.0 capability
                continue
            conns = [c for c in sc.connections if c.dst.fmu == name and c.dst.type == "Real"
                     and c.src.type == "Real" and c.src.fmu in fast]
            if conns:
                self.targets.append(_Target(name, cfg.step_multiple, (c_uint * len(conns))(*[c.dst.vr for c in conns]),
                                            np.array([plan.slots[c.src.key][1] for c in conns]),
                                            np.array([c.factor for c in conns])))
        self.previous: list[np.ndarray | None] = [None] * len(self.targets)

    def __bool__(self) -> bool:
        return bool(self.targets)

    @property
    def names(self) -> list[str]:
        """The FMU instances that get input derivatives."""
        return [t.name for t in self.targets]

    def before_step(self, n: int, t: float, real: np.ndarray, units: dict) -> None:
        """Called at every communication point n before its step: set the derivatives
        of the FMUs due to step at n and remember the values for the next point.

        Parameters
        ----------
        n : int
            The point.
        t : float
            Its time [s].
        real : numpy.ndarray
            The master's Real value slots at point n.
        units : dict of str to cosim.master.Unit
            The instantiated FMUs.

        Raises
        ------
        cosim.fmi.FMUError
            The FMU refused the derivatives.
        """
        for i, target in enumerate(self.targets):
            now, before = real[target.slots], self.previous[i]
            self.previous[i] = now
            if n % target.step_multiple:
                continue
            slope = np.zeros_like(now) if before is None else target.factors * (now - before) / self.h
            k = len(slope)
            inst = units[target.name].inst
            st = inst.call("fmi2SetRealInputDerivatives", target.vr, c_size_t(k), (c_int * k)(*([1] * k)),
                           (c_double * k)(*slope), time=t)
            if st > 1:
                raise FMUError(target.name, "fmi2SetRealInputDerivatives", st, t)
