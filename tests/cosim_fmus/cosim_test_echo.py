"""Test FMU: echoes its Integer and Boolean inputs to outputs in each step.

Standard library only. ``n_out = n_in`` and ``flag_out = flag_in`` after every step (and
at the end of initialization): a host's Integer and Boolean connections become visible.
"""
from pythonfmu import Boolean, Fmi2Causality, Fmi2Slave, Fmi2Variability, Integer


class CosimTestEcho(Fmi2Slave):
    author = "eha-cosim tests"
    description = "Integer and Boolean echo"

    def __init__(self, **kwargs):
        super().__init__(**kwargs)
        D = Fmi2Variability.discrete
        self.n_in = 0
        self.n_out = 0
        self.flag_in = False
        self.flag_out = False
        self.register_variable(Integer("n_in", causality=Fmi2Causality.input, variability=D))
        self.register_variable(Boolean("flag_in", causality=Fmi2Causality.input, variability=D))
        self.register_variable(Integer("n_out", causality=Fmi2Causality.output, variability=D))
        self.register_variable(Boolean("flag_out", causality=Fmi2Causality.output, variability=D))

    def exit_initialization_mode(self):
        self.n_out, self.flag_out = self.n_in, self.flag_in

    def do_step(self, current_time, step_size):
        self.n_out, self.flag_out = self.n_in, self.flag_in
        return True
