"""FMI adapter of the EHA plant (``EHA.fmu``); thin: the physics is ``.plant``.

Runs inside the FMU: ``.params`` and ``.plant`` are the build's copies of
``model/params.py`` and ``model/plant.py`` (same package, relative imports intact).

Parameters (fixed) are collected while instantiated / in initialization mode and
applied at exitInitializationMode, where the plant is reset to its static
equilibrium at ``x_p0`` with the inputs set by then. Outputs are the plant's state
after the last step; only ``Q_l``/``Q_l_lpm`` depend directly on an input (``K_i``).
"""
from __future__ import annotations

from .fmi_base import RobustSlave
from .params import DESCRIPTIONS, NOMINAL, UNITS, EHAParams, check_value, field_names
from .plant import EHAPlant

MAKEUP = ("charge", "ratio")  # Integer parameter makeup: 0 charge, 1 ratio

#: Parameters that physics bounds below by 0 (inclusive) or above.
_MIN0 = ("K_a", "K_b", "p_c", "p_hys", "m_L", "f", "k")

_OUTPUTS = (
    # name, unit, description, min
    ("x_p", "m", "piston position", None),
    ("v_p", "m/s", "piston velocity", None),
    ("p_a", "Pa", "cap-side chamber pressure, absolute above tank", 0.0),
    ("p_b", "Pa", "rod-side chamber pressure, absolute above tank", 0.0),
    ("p_L", "Pa", "load pressure p_a - alpha p_b", None),
    ("omega_m", "rad/s", "motor (pump) speed", None),
    ("Q_l", "m3/s", "internal leakage flow a -> b", None),
    ("Q_l_lpm", "L/min", "internal leakage flow a -> b", None),
)


class PlantSlave(RobustSlave):
    MODEL_NAME = "EHA"
    MODEL_DESCRIPTION = ("Single-rod electro-hydrostatic actuator with a leaking piston seal "
                         "(Ren et al. 2022), nonlinear, RK4 with event location")

    def __init__(self, **kwargs):
        super().__init__(**kwargs)
        self._p = NOMINAL.as_dict()  # pending parameter values (applied at exit init)
        self._p.pop("K_i")  # K_i is an input here
        self._h_max = 0.0
        self.plant = EHAPlant(NOMINAL)
        self._inputs = {"u": 0.0, "K_i": NOMINAL.K_i, "F_ext": 0.0}

        for name in ("u", "K_i", "F_ext"):
            self.declare("Real", name, "input", "continuous",
                         {"u": "motor voltage command (saturated at u_max)",
                          "K_i": DESCRIPTIONS["K_i"], "F_ext": "external force along +x"}[name],
                         getter=self._input_getter(name), setter=self._input_setter(name),
                         unit={"u": "V", "K_i": UNITS["K_i"], "F_ext": "N"}[name],
                         min=0.0 if name == "K_i" else None)
        for name, unit, desc, lo in _OUTPUTS:
            self.declare("Real", name, "output", "continuous", desc,
                         getter=(lambda n=name: getattr(self.plant, n)), unit=unit, min=lo)
        self.declare("Integer", "quadrant", "output", "discrete",
                     "article quadrant 1-4 (MODEL.md section 2)",
                     getter=lambda: self.plant.quadrant, min=1, max=4)
        self.declare("Boolean", "cavitation", "output", "discrete",
                     "a chamber pressure was clamped at 0 during the last step",
                     getter=lambda: self.plant.cavitation)

        for name in field_names():
            if name == "K_i":
                continue
            if name == "makeup":
                self.declare("Integer", "makeup", "parameter", "fixed",
                             "auxiliary makeup law: 0 charge (physical), 1 ratio (Eq 11)",
                             getter=lambda: MAKEUP.index(self._p["makeup"]),
                             setter=self._set_makeup, min=0, max=1, initial="exact")
                continue
            lo = 0.0 if name in _MIN0 or name == "alpha" else None
            hi = 1.0 if name == "alpha" else None
            desc = DESCRIPTIONS[name]
            if name not in _MIN0 and name not in ("x_p0", "alpha"):
                desc += " (> 0)"
            self.declare("Real", name, "parameter", "fixed", desc,
                         getter=(lambda n=name: self._p[n]), setter=self._param_setter(name),
                         unit=UNITS[name] or "1", min=lo, max=hi, initial="exact")
        self.declare("Real", "h_max", "parameter", "fixed",
                     "largest internal RK4 sub-step; 0 = automatic (0.3 of the fastest time scale)",
                     getter=lambda: self._h_max, setter=self._set_h_max, unit="s", min=0.0,
                     initial="exact")

    # -- setters ---------------------------------------------------------------------
    def _input_getter(self, name):
        return lambda: self._inputs[name]

    def _input_setter(self, name):
        def setter(value):
            value = float(value)
            err = self.finite(name, value, minimum=0.0 if name == "K_i" else None)
            if err:
                return f"input {err}"
            self._inputs[name] = value
            if self._mode == "step":
                self.plant.set_inputs(**{name: value})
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
        self._p["makeup"] = MAKEUP[int(value)]
        return None

    def _set_h_max(self, value):
        err = self.fixed_guard("h_max") or self.finite("parameter h_max", float(value), minimum=0.0)
        if err:
            return err
        self._h_max = float(value)
        return None

    def output_dependencies(self):
        # The state after the last step; Q_l = K_i (p_a - p_b) passes K_i through.
        return {"Q_l": ["K_i"], "Q_l_lpm": ["K_i"]}

    # initial_dependencies: none given -> every output depends on all knowns.

    # -- life cycle ------------------------------------------------------------------
    def _apply_parameters(self):
        p = EHAParams(K_i=self._inputs["K_i"], **self._p)  # validated
        self.plant = EHAPlant(p, h_max=self._h_max, u=self._inputs["u"], K_i=self._inputs["K_i"],
                              F_ext=self._inputs["F_ext"])
        return None

    def _advance(self, t, h):
        self.plant.advance(h)
        return None

    def _state(self):
        return {"params": dict(self._p), "h_max": self._h_max, "inputs": dict(self._inputs),
                "plant": self.plant.get_state()}

    def _restore(self, s):
        params = dict(s["params"])
        inputs = {k: float(s["inputs"][k]) for k in ("u", "K_i", "F_ext")}
        plant = EHAPlant(EHAParams(K_i=inputs["K_i"], **params), h_max=float(s["h_max"]))
        plant.set_state(s["plant"])
        self._p, self._h_max, self._inputs, self.plant = params, float(s["h_max"]), inputs, plant
