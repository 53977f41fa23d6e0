"""A thrust-allocation FMU (PythonFMU) for :mod:`thrustership`: the generalized force
``X, Y, N`` in, the three thruster forces out, the exact inverse of the ship's configuration

    T3 = Y,   d = (N - l_bow Y) / l_main,   T1 = (X + d) / 2,   T2 = (X - d) / 2

It has direct feedthrough (its outputs follow its inputs within the instant).
"""

from pythonfmu.fmi2slave import Fmi2Causality, Fmi2Slave, Fmi2Variability, Real


class Allocator(Fmi2Slave):
    author = "shipcosim tests"
    description = "X, Y, N to two main thrusters and a bow tunnel thruster"

    def __init__(self, **kwargs):
        super().__init__(**kwargs)
        self.tau = [0.0, 0.0, 0.0]
        self.l_main, self.l_bow = 2.5, 40.0
        for i, name in enumerate(("X", "Y", "N")):
            self.register_variable(Real(
                name, causality=Fmi2Causality.input, getter=lambda i=i: self.tau[i],
                setter=lambda v, i=i: self.tau.__setitem__(i, v)))
        for i in range(3):
            self.register_variable(Real(f"T[{i + 1}]", causality=Fmi2Causality.output,
                                        getter=lambda i=i: self._thrust()[i]))
        for name in ("l_main", "l_bow"):
            self.register_variable(Real(name, causality=Fmi2Causality.parameter,
                                        variability=Fmi2Variability.tunable))

    def _thrust(self):
        X, Y, N = self.tau
        d = (N - self.l_bow * Y) / self.l_main
        return ((X + d) / 2.0, (X - d) / 2.0, Y)

    def do_step(self, current_time, step_size):
        return True
