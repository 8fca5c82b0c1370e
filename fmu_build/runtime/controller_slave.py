"""FMI adapter of a discrete two-degree-of-freedom controller u = sat(G (F r - y)).

Runs inside the FMU: ``.discrete`` is the build's copy of ``controllers/discrete.py``.
The generated slave class sets ``DESIGN`` (plain JSON, written by ``fmu_build``):

    {"G": {"num": [...], "den": [...], "discrete": false},
     "F": {"num": [...], "den": [...], "discrete": false},
     "Ts": 0.001, "u_max": 10.0, "Ts_fixed": false,
     "units": {"r": "m", "y": "m", "u": "V"}, "description": "..."}

Continuous G and F (polynomials in s) are Tustin-discretized at initialization with
the parameter ``Ts``; discrete ones (polynomials in z) hold for their own ``Ts`` only,
so ``Ts`` is then pinned (min = max = that value). Updates happen at t = n Ts
whatever the communication step, with the inputs held at the start of the
communication interval, so controller-then-plant Gauss-Seidel is the zero-delay
sampled-data loop.

The outputs (u, r_f, e) change only in doStep: at a communication point they do not
depend on the inputs set there (``dependencies=""``), and they start at 0.
"""
from __future__ import annotations

import math

from .discrete import TwoDofController
from .fmi_base import RobustSlave


def _all_finite(obj) -> bool:
    """True when every number in a nested dict/list state is finite."""
    if isinstance(obj, dict):
        return all(_all_finite(v) for v in obj.values())
    if isinstance(obj, (list, tuple)):
        return all(_all_finite(v) for v in obj)
    return not isinstance(obj, float) or math.isfinite(obj)


class ControllerSlave(RobustSlave):
    DESIGN: dict = {}
    MODEL_NAME = "Controller"

    def __init__(self, **kwargs):
        super().__init__(**kwargs)
        d = self.DESIGN
        self.MODEL_DESCRIPTION = d.get("description", "")
        self.description = self.MODEL_DESCRIPTION
        units = d.get("units", {})
        ur, uy, uu = units.get("r", "m"), units.get("y", "m"), units.get("u", "V")
        self._Ts = float(d["Ts"])
        self._u_max = float(d["u_max"])
        self._in = {"r": 0.0, "y": 0.0}
        self.ctrl = None
        self._out = {"u": 0.0, "r_f": 0.0, "e": 0.0}

        self.declare("Real", "r", "input", "continuous", "reference",
                     getter=lambda: self._in["r"], setter=self._input_setter("r"), unit=ur)
        self.declare("Real", "y", "input", "continuous", "measurement (plant output)",
                     getter=lambda: self._in["y"], setter=self._input_setter("y"), unit=uy)
        for name, unit, desc in (("u", uu, "control signal, saturated at +-u_max"),
                                 ("r_f", ur, "prefiltered reference F r"),
                                 ("e", uy, "error F r - y fed to G")):
            self.declare("Real", name, "output", "discrete", desc + " (held between samples)",
                         getter=self._output_getter(name), unit=unit, initial="calculated")
        fixed = bool(d.get("Ts_fixed"))
        self.declare("Real", "Ts", "parameter", "fixed",
                     "sample time" + (" (fixed by the discrete design)" if fixed else
                                      "; continuous G, F are Tustin-mapped at it (> 0)"),
                     getter=lambda: self._Ts, setter=self._set_Ts, unit="s",
                     min=self._Ts if fixed else 0.0, max=self._Ts if fixed else None,
                     initial="exact")
        self.declare("Real", "u_max", "parameter", "fixed",
                     "saturation of u, with anti-windup of G (> 0)",
                     getter=lambda: self._u_max, setter=self._set_u_max, unit=uu, min=0.0,
                     initial="exact")

    def _output_getter(self, name):
        return lambda: self._out[name] if self.ctrl is None else getattr(self.ctrl, name)

    def _input_setter(self, name):
        def setter(value):
            value = float(value)
            err = self.finite(f"input {name}", value)
            if err:
                return err
            self._in[name] = value
            return None
        return setter

    def _set_Ts(self, value):
        value = float(value)
        err = self.fixed_guard("Ts") or self.finite("parameter Ts", value, minimum=0.0,
                                                     strict_min=True)
        if not err and self.DESIGN.get("Ts_fixed") and value != float(self.DESIGN["Ts"]):
            err = (f"parameter Ts = {value!r}: this discrete design holds only for "
                   f"Ts = {self.DESIGN['Ts']!r}")
        if err:
            return err
        self._Ts = value
        return None

    def _set_u_max(self, value):
        value = float(value)
        err = self.fixed_guard("u_max") or self.finite("parameter u_max", value, minimum=0.0,
                                                       strict_min=True)
        if err:
            return err
        self._u_max = value
        return None

    def output_dependencies(self):
        return {}  # outputs change only in doStep

    def initial_dependencies(self):
        return {"u": [], "r_f": [], "e": []}  # 0 until the first doStep

    # -- life cycle ------------------------------------------------------------------
    def _make(self):
        d = self.DESIGN
        G, F = d["G"], d["F"]
        discrete = bool(G.get("discrete"))
        if bool(F.get("discrete")) != discrete:
            raise ValueError("G and F must both be continuous or both discrete")
        return TwoDofController((G["num"], G["den"]), (F["num"], F["den"]), self._Ts,
                                u_max=self._u_max, discrete=discrete)

    def _apply_parameters(self):
        try:
            self.ctrl = self._make()
        except (ValueError, ZeroDivisionError, OverflowError) as exc:
            return f"cannot discretize at Ts = {self._Ts!r}: {exc}"
        return None

    def _advance(self, t, h):
        snap = self.ctrl.get_state()
        self.ctrl.advance(t, h, self._in["r"], self._in["y"])
        if not _all_finite(self.ctrl.get_state()):
            self.ctrl.set_state(snap)  # an unstable user design overflowed: keep the state
            return "controller state would become non-finite (unstable design?)"
        return None

    def _state(self):
        return {"Ts": self._Ts, "u_max": self._u_max, "in": dict(self._in),
                "ctrl": None if self.ctrl is None else self.ctrl.get_state()}

    def _restore(self, s):
        Ts, u_max, inputs = float(s["Ts"]), float(s["u_max"]), dict(s["in"])
        old = self._Ts, self._u_max
        self._Ts, self._u_max = Ts, u_max
        try:
            ctrl = None
            if s["ctrl"] is not None:
                ctrl = self._make()
                ctrl.set_state(s["ctrl"])
        except Exception:
            self._Ts, self._u_max = old
            raise
        self.ctrl, self._in = ctrl, {"r": float(inputs["r"]), "y": float(inputs["y"])}
