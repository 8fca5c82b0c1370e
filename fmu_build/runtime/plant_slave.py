"""FMI adapter of the EHA plant (``EHA.fmu``); thin: the physics is ``.plant``.

Runs inside the FMU: ``fmu_build.assemble`` copies this file with ``model/params.py``,
``model/plant.py`` and ``model/interface.py`` into the FMU's runtime package and
points the ``model.*`` imports at those copies; in the source tree they are the
project's modules, so linters and tests follow them.

Parameters (fixed) are collected while instantiated / in initialization mode and
applied at exitInitializationMode, where the plant is reset to its static
equilibrium at ``x_p0`` with the inputs set by then. Outputs are the plant's state
after the last step; only ``Q_l``/``Q_l_lpm`` depend directly on an input (``K_i``).

Steps are bounded as in the C plant: one needing more than ``model.plant.MAX_SUBSTEPS``
RK4 sub-steps is refused (fmi2Discard, the same message), and a long one watches for
SIGINT/SIGTERM between chunks of sub-steps (``fmi_base.signal_watch``) so that the
host's handlers are answered within about 40 ms: the step is then refused, state kept.
"""
from __future__ import annotations

from math import isfinite
from operator import attrgetter

from fmu_build.runtime.fmi_base import RobustSlave, signal_watch
from model.interface import EHA
from model.params import MAKEUP_LAWS, NOMINAL, EHAParams, check_value
from model.plant import EHAPlant, StepRefused

__all__ = ["PlantSlave"]

_INPUTS = EHA.names("input")
_OUTPUTS = {v.name: v.type for v in EHA.variables if v.causality == "output"}


class PlantSlave(RobustSlave):
    """pythonfmu slave of ``EHA.fmu``; its variables are ``model.interface.EHA``.

    Parameters
    ----------
    **kwargs
        pythonfmu's ``instance_name``, ``resources``, ``visible`` (pythonfmu instantiates
        the class at fmi2Instantiate).
    """

    MODEL_NAME = "EHA"
    INTERFACE = EHA

    def __init__(self, **kwargs):
        """Instantiate; variables bound in the order of the interface table.

        Parameters
        ----------
        **kwargs
            pythonfmu's ``instance_name``, ``resources``, ``visible``.
        """
        super().__init__(**kwargs)
        self._p = NOMINAL.as_dict()  # pending parameter values (applied at exit init)
        self._p.pop("K_i")  # K_i is an input here
        self._h_max = 0.0
        self.plant = EHAPlant(NOMINAL)
        self._inputs = {name: EHA.variable(name).start for name in _INPUTS}

        bind = {}
        for name in _INPUTS:
            bind[name] = (self._input_getter(name), self._input_setter(name))
        for v in EHA.variables:
            if v.causality == "output":
                bind[v.name] = ((lambda n=v.name: getattr(self.plant, n)), None)
            elif v.causality == "parameter" and v.name not in ("makeup", "h_max"):
                bind[v.name] = ((lambda n=v.name: self._p[n]), self._param_setter(v.name))
        bind["makeup"] = (lambda: MAKEUP_LAWS.index(self._p["makeup"]), self._set_makeup)
        bind["h_max"] = (lambda: self._h_max, self._set_h_max)
        self.bind(bind)

    # -- setters ---------------------------------------------------------------------
    def _input_getter(self, name):
        return lambda: self._inputs[name]

    def _get_plan(self, kind, vrs):
        """Outputs read straight off the plant (``self.plant`` is looked up per call:
        initialization and FMU states replace it). Its Real outputs are floats, which
        pythonfmu reads as they are; Integer ones go through int()."""
        names = [self._meta[vr].name for vr in vrs]
        if kind not in ("Real", "Integer") or any(_OUTPUTS.get(n) != kind for n in names):
            return super()._get_plan(kind, vrs)
        read = attrgetter(*names)
        if kind == "Integer":
            if len(names) == 1:
                return lambda: [int(read(self.plant))]
            return lambda: [int(v) for v in read(self.plant)]
        if len(names) == 1:
            return lambda: [read(self.plant)]
        return lambda: list(read(self.plant))

    def _input_setter(self, name):
        lo = EHA.variable(name).min

        def setter(value):
            value = float(value)
            if not (isfinite(value) and (lo is None or value >= lo)):
                return f"input {self.finite(name, value, minimum=lo)}"
            self._inputs[name] = value
            if self._mode == "step":
                # The value passed the checks EHAPlant.set_inputs makes (the interface's
                # min is the plant's; test_fmu_build holds them together): store it.
                setattr(self.plant, name, value)
            return None
        return setter

    def _param_setter(self, name):
        def setter(value):
            err = self.fixed_guard(name)
            if err:
                return err
            try:
                self._p[name] = check_value(name, float(value))
            except ValueError as exc:
                return str(exc)
            return None
        return setter

    def _set_makeup(self, value):
        err = self.fixed_guard("makeup")
        if err:
            return err
        if int(value) not in (0, 1):
            return f"parameter makeup = {value!r} must be 0 (charge) or 1 (ratio)"
        self._p["makeup"] = MAKEUP_LAWS[int(value)]
        return None

    def _set_h_max(self, value):
        err = self.fixed_guard("h_max") or self.finite("parameter h_max", float(value), minimum=0.0)
        if err:
            return err
        self._h_max = float(value)
        return None

    # -- life cycle ------------------------------------------------------------------
    def _apply_parameters(self):
        p = EHAParams(K_i=self._inputs["K_i"], **self._p)  # validated
        self.plant = EHAPlant(p, h_max=self._h_max, u=self._inputs["u"], K_i=self._inputs["K_i"],
                              F_ext=self._inputs["F_ext"])
        return None

    def _advance(self, t, h):
        return self._step_call()(t, h)

    def _step_call(self):
        """A step: the plant's advance; a step it refuses (more than MAX_SUBSTEPS
        sub-steps, or a long one a SIGINT/SIGTERM stopped: ``signal_watch``) is
        refused, state kept."""
        advance = self.plant.advance  # this plant: a new one (FMU state) re-arms

        def step(t, h):
            try:
                advance(h, signal_watch)
            except StepRefused as exc:
                return str(exc)
            return None
        return step

    def _state(self):
        return {"params": dict(self._p), "h_max": self._h_max, "inputs": dict(self._inputs),
                "plant": self.plant.get_state()}

    def _restore(self, s):
        params = dict(s["params"])
        inputs = {k: float(s["inputs"][k]) for k in _INPUTS}
        plant = EHAPlant(EHAParams(K_i=inputs["K_i"], **params), h_max=float(s["h_max"]))
        plant.set_state(s["plant"])
        self._p, self._h_max, self._inputs, self.plant = params, float(s["h_max"]), inputs, plant
