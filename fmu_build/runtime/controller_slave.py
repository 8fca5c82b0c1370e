"""FMI adapter of a discrete two-degree-of-freedom controller u = sat(G (F r - y)).

Runs inside the FMU: ``fmu_build.assemble`` copies this file with
``controllers/discrete.py``, ``controllers/interface.py`` and ``model/interface.py``
into the FMU's runtime package and points the imports at those copies. Its
variables are ``controllers.interface.controller_interface(MODEL_NAME, DESIGN)``.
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
depend on the inputs set there (``dependencies=""``). They start at 0, or, with the
parameters ``r_init``/``u_init``, at the steady state ``TwoDofController.preset``
gives at exitInitializationMode (r = y = r_init held keeps u = u_init).
"""
from __future__ import annotations

import math
from math import isfinite
from operator import attrgetter

from controllers.discrete import TwoDofController
from controllers.interface import TS_MIN, controller_interface
from fmu_build.runtime.fmi_base import RobustSlave, signal_watch

__all__ = ["ControllerSlave"]


def _all_finite(obj) -> bool:
    """True when every number in a nested dict/list state is finite."""
    if isinstance(obj, dict):
        return all(_all_finite(v) for v in obj.values())
    if isinstance(obj, (list, tuple)):
        return all(_all_finite(v) for v in obj)
    return not isinstance(obj, float) or math.isfinite(obj)


_OVERFLOW = "controller state would become non-finite (unstable design?)"

#: A step of more samples than this runs in chunks of as many, watching for SIGINT and
#: SIGTERM in between (``fmi_base.signal_watch``; about 40 ms of samples).
_POLL_SAMPLES = 20000


class ControllerSlave(RobustSlave):
    """pythonfmu slave of a controller FMU; the generated subclass sets MODEL_NAME and
    DESIGN, its variables are ``controller_interface(MODEL_NAME, DESIGN)``.

    Parameters
    ----------
    **kwargs
        pythonfmu's ``instance_name``, ``resources``, ``visible`` (pythonfmu instantiates
        the class at fmi2Instantiate).
    """

    DESIGN: dict = {}
    MODEL_NAME = "Controller"

    def __init__(self, **kwargs):
        """Instantiate; variables bound in the order of the interface table.

        Parameters
        ----------
        **kwargs
            pythonfmu's ``instance_name``, ``resources``, ``visible``.
        """
        d = self.DESIGN
        super().__init__(interface=controller_interface(self.MODEL_NAME, d), **kwargs)
        self._Ts = float(d["Ts"])
        self._u_max = float(d["u_max"])
        self._in = {"r": 0.0, "y": 0.0}
        self._init = {"r_init": 0.0, "u_init": 0.0}
        self.ctrl = None
        self._out = {"u": 0.0, "r_f": 0.0, "e": 0.0}
        self.bind({
            "r": (lambda: self._in["r"], self._input_setter("r")),
            "y": (lambda: self._in["y"], self._input_setter("y")),
            **{name: (self._output_getter(name), None) for name in ("u", "r_f", "e")},
            "Ts": (lambda: self._Ts, self._set_Ts),
            "u_max": (lambda: self._u_max, self._set_u_max),
            **{name: ((lambda n=name: self._init[n]), self._init_setter(name))
               for name in ("r_init", "u_init")},
        })

    def _output_getter(self, name):
        return lambda: self._out[name] if self.ctrl is None else getattr(self.ctrl, name)

    def _get_plan(self, kind, vrs):
        """Outputs read straight off the controller (before it exists the read raises
        and the checked path answers from the bound getters)."""
        names = [self._meta[vr].name for vr in vrs] if kind == "Real" else ()
        if not names or not set(names) <= {"u", "r_f", "e"}:
            return super()._get_plan(kind, vrs)
        read = attrgetter(*names)  # floats, which pythonfmu reads as they are
        if len(names) == 1:
            return lambda: [read(self.ctrl)]
        return lambda: list(read(self.ctrl))

    def _input_setter(self, name):
        def setter(value):
            value = float(value)
            if isfinite(value):  # what ``finite`` accepts, without building its name
                self._in[name] = value
                return None
            return self.finite(f"input {name}", value)
        return setter

    def _init_setter(self, name):
        def setter(value):
            value = float(value)
            err = self.fixed_guard(name) or self.finite(f"parameter {name}", value)
            if err:
                return err
            self._init[name] = value
            return None
        return setter

    def _set_Ts(self, value):
        value = float(value)
        err = self.fixed_guard("Ts") or self.finite("parameter Ts", value, minimum=TS_MIN)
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
            ctrl = self._make()
        except (ValueError, ZeroDivisionError, OverflowError) as exc:
            return f"cannot discretize at Ts = {self._Ts!r}: {exc}"
        r0, u0 = self._init["r_init"], self._init["u_init"]
        if r0 != 0.0 or u0 != 0.0:  # (0, 0) is the fresh controller: nothing to do
            try:
                ctrl.preset(r0, u0)
            except ValueError as exc:
                self.ctrl = None
                return f"parameters r_init = {r0!r}, u_init = {u0!r}: {exc}"
        self.ctrl = ctrl
        return None

    def _advance(self, t, h):
        ctrl = self.ctrl
        if not self._fast:  # the checked path, kept for benchmarks/fmu_overhead.py
            snap = ctrl.get_state()
            ctrl.advance(t, h, self._in["r"], self._in["y"])
            if not _all_finite(ctrl.get_state()):
                ctrl.set_state(snap)
                return _OVERFLOW
            return None
        return self._step_call()(t, h)

    def _step_call(self):
        guarded, inputs = self.ctrl.advance_guarded, self._in  # a new state re-arms
        long_step = self._Ts * _POLL_SAMPLES

        def advance(t, h):
            if h > long_step:
                return self._long_step(t, h)
            # an unstable user design overflowed: the state is kept
            return None if guarded(t, h, inputs["r"], inputs["y"]) else _OVERFLOW
        return advance

    def _long_step(self, t, h):
        """A step of many samples, in chunks; a SIGINT/SIGTERM between them (or an
        overflow) refuses it with the state kept."""
        ctrl, r, y = self.ctrl, self._in["r"], self._in["y"]
        snap, chunk, end = ctrl.get_state(), self._Ts * _POLL_SAMPLES, t + h
        with signal_watch() as stopped:
            start = t
            while start < end:
                stop = min(start + chunk, end)
                ctrl.advance(start, stop - start, r, y)
                start = stop
                reason = stopped()
                if reason and start < end:
                    ctrl.set_state(snap)
                    return f"a step of {h:g} s stopped at {start - t:g} s ({reason}); the state is kept"
        if not _all_finite(ctrl.get_state()):
            ctrl.set_state(snap)
            return _OVERFLOW
        return None

    def _state(self):
        return {"Ts": self._Ts, "u_max": self._u_max, "in": dict(self._in),
                "init": dict(self._init),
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
        self._init = {k: float(v) for k, v in s.get("init", self._init).items()}
