"""A tiny FMI 2.0 co-simulation FMU whose answers are known by hand, for the master's tests.

y integrates u_P exactly over each step (u_P is constant on a step under zero-order hold):
y(t + h) = y(t) + h * u_P. ``u_seen`` outputs the u_P that the last doStep used. Parameters make it
misbehave on purpose at a given time: ``fail_at`` (doStep fails with an FMI error), ``nan_at`` (y becomes
NaN), ``negp_at`` (p_P goes below zero).
"""

from pythonfmu import Fmi2Causality, Fmi2Slave, Fmi2Variability, Real
from pythonfmu.enums import Fmi2Status


class CosimExchangeProbe(Fmi2Slave):
    author = "pneumatic-cosim tests"
    description = "exchange-semantics probe"

    def __init__(self, **kwargs):
        super().__init__(**kwargs)
        self.u_P = 0.0
        self.u_N = 0.0
        self.y = 0.0
        self.v = 0.0
        self.a = 0.0
        self.p_P = 1e5
        self.p_N = 1e5
        self.T_P = 293.15
        self.T_N = 293.15
        self.u_seen = 0.0
        self.fail_at = 1e9
        self.nan_at = 1e9
        self.negp_at = 1e9
        for name in ("u_P", "u_N"):
            self.register_variable(Real(name, causality=Fmi2Causality.input))
        for name in ("y", "v", "a", "p_P", "p_N", "T_P", "T_N", "u_seen"):
            self.register_variable(Real(name, causality=Fmi2Causality.output))
        for name in ("fail_at", "nan_at", "negp_at"):
            self.register_variable(Real(name, causality=Fmi2Causality.parameter,
                                        variability=Fmi2Variability.tunable))

    def do_step(self, current_time, step_size):
        t_next = current_time + step_size
        if t_next > self.fail_at + 1e-12:
            # fail by returning False: a Python exception would trip pythonfmu 0.7.0's double
            # decref of the instance, which crashes the host's garbage collector later
            self.log(f"probe: failing on purpose at t={current_time}", status=Fmi2Status.error)
            return False
        self.u_seen = self.u_P
        self.y = self.y + step_size * self.u_P
        self.v = self.u_P
        if t_next > self.nan_at + 1e-12:
            self.y = float("nan")
        if t_next > self.negp_at + 1e-12:
            self.p_P = -1.0
        return True
