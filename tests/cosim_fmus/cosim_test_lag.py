"""Test FMU: first-order lag y' = (K u - y) / T, solved exactly over each step.

Standard library only. Also counts its steps (Integer ``n_steps``), flags a
positive output (Boolean ``positive``) and, for the master's failure tests,
refuses a step that starts at or after ``fail_time`` (``do_step`` returns False,
i.e. fmi2Discard) or raises there when ``fail_fatal`` is true (fmi2Fatal).
"""
import math

from pythonfmu import Boolean, Fmi2Causality, Fmi2Slave, Fmi2Variability, Integer, Real, String


class CosimTestLag(Fmi2Slave):
    author = "eha-cosim tests"
    description = "first-order lag with an exact step"

    def __init__(self, **kwargs):
        super().__init__(**kwargs)
        self.u = 0.0
        self.y = 0.0
        self.y0 = 0.0
        self.T = 1.0
        self.K = 1.0
        self.fail_time = 1e300
        self.fail_fatal = False
        self.n_steps = 0
        self.positive = False
        self.label = "lag"
        par = Fmi2Causality.parameter
        self.register_variable(Real("u", causality=Fmi2Causality.input))
        self.register_variable(Real("y", causality=Fmi2Causality.output))
        self.register_variable(Real("y0", causality=par, variability=Fmi2Variability.fixed))
        self.register_variable(Real("T", causality=par, variability=Fmi2Variability.fixed))
        self.register_variable(Real("K", causality=par, variability=Fmi2Variability.tunable))
        self.register_variable(Real("fail_time", causality=par, variability=Fmi2Variability.fixed))
        self.register_variable(Boolean("fail_fatal", causality=par, variability=Fmi2Variability.fixed))
        self.register_variable(String("label", causality=par, variability=Fmi2Variability.fixed))
        self.register_variable(Integer("n_steps", causality=Fmi2Causality.output,
                                       variability=Fmi2Variability.discrete))
        self.register_variable(Boolean("positive", causality=Fmi2Causality.output,
                                       variability=Fmi2Variability.discrete))

    def exit_initialization_mode(self):
        self.y = self.y0
        self.positive = self.y > 0.0

    def do_step(self, current_time, step_size):
        if current_time >= self.fail_time - 1e-12:
            if self.fail_fatal:
                raise RuntimeError(f"lag failed at t = {current_time}")
            return False
        a = math.exp(-step_size / self.T)
        self.y = a * self.y + (1.0 - a) * self.K * self.u
        self.n_steps += 1
        self.positive = self.y > 0.0
        return True
