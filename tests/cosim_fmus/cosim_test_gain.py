"""Test FMU: static gain y = k u (+ offset), evaluated in each step.

Standard library only. ``k`` is tunable (events may change it).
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
        self.register_variable(Real("u", causality=Fmi2Causality.input))
        self.register_variable(Real("offset", causality=Fmi2Causality.input))
        self.register_variable(Real("y", causality=Fmi2Causality.output))
        self.register_variable(Real("k", causality=Fmi2Causality.parameter, variability=Fmi2Variability.tunable))

    def exit_initialization_mode(self):
        self.y = self.k * self.u + self.offset

    def do_step(self, current_time, step_size):
        self.y = self.k * self.u + self.offset
        return True
