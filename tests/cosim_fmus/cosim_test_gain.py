"""Test FMU: static gain y = k u (+ offset), evaluated in each step.

Standard library only. ``k`` is tunable (events may change it). From ``garbage_time``
on, its ``get_real`` returns None for every value (what a broken Python slave does:
pythonfmu's conversion then leaves a TypeError set in the host's interpreter).
"""
from pythonfmu import Fmi2Causality, Fmi2Slave, Fmi2Variability, Real


class CosimTestGain(Fmi2Slave):
    author = "eha-cosim tests"
    description = "static gain"

    def __init__(self, **kwargs):
        super().__init__(**kwargs)
        self.u = 0.0
        self.y = 0.0
        self.k = 1.0
        self.offset = 0.0
        self.garbage_time = 1e300
        self.garbage = False
        self.register_variable(Real("u", causality=Fmi2Causality.input))
        self.register_variable(Real("offset", causality=Fmi2Causality.input))
        self.register_variable(Real("y", causality=Fmi2Causality.output))
        self.register_variable(Real("k", causality=Fmi2Causality.parameter, variability=Fmi2Variability.tunable))
        self.register_variable(Real("garbage_time", causality=Fmi2Causality.parameter,
                                    variability=Fmi2Variability.fixed))

    def exit_initialization_mode(self):
        self.y = self.k * self.u + self.offset

    def do_step(self, current_time, step_size):
        self.y = self.k * self.u + self.offset
        self.garbage = current_time + step_size >= self.garbage_time - 1e-12
        return True

    def get_real(self, vrs):
        if self.garbage:
            return [None for _ in vrs]
        return super().get_real(vrs)
