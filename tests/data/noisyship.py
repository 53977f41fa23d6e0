"""A ship FMU (PythonFMU) whose position sensor is noisy, for the velocity-observer tests.

The project's 3-DOF model (it integrates with :func:`fmus.oracle.step`), body forces in N on
``X, Y, N``; it reports its pose only, ``x_meas, y_meas, psi_meas``: the true pose plus white
Gaussian noise of standard deviations ``pose_noise`` [m] and ``heading_noise`` [rad], drawn
from a generator seeded with ``seed`` (the same run twice is the same run); the initial pose
and surge from ``x_start``, ``y_start``, ``psi_start`` and ``u_start``.
"""

import math
import random

from pythonfmu.fmi2slave import Fmi2Causality, Fmi2Slave, Fmi2Variability, Real

from fmus import oracle


class NoisyShip(Fmi2Slave):
    author = "shipcosim tests"
    description = "3-DOF ship with a noisy position sensor, no velocity outputs"

    def __init__(self, **kwargs):
        super().__init__(**kwargs)
        self.F = [0.0, 0.0, 0.0]
        self.s = [0.0] * 6
        self.meas = [0.0, 0.0, 0.0]
        self.pose_noise, self.heading_noise, self.seed = 0.01, 1e-4, 1.0
        self.x_start = self.y_start = self.psi_start = self.u_start = 0.0
        self.rng = random.Random(1)
        for i, k in enumerate(("X", "Y", "N")):
            self.register_variable(Real(
                k, causality=Fmi2Causality.input,
                getter=lambda i=i: self.F[i], setter=lambda v, i=i: self.F.__setitem__(i, v)))
        for i, k in enumerate(("x_meas", "y_meas", "psi_meas")):
            self.register_variable(Real(k, causality=Fmi2Causality.output,
                                        getter=lambda i=i: self.meas[i]))
        for name in ("pose_noise", "heading_noise", "seed", "x_start", "y_start", "psi_start",
                     "u_start"):
            self.register_variable(Real(name, causality=Fmi2Causality.parameter,
                                        variability=Fmi2Variability.tunable))

    def _measure(self):
        g = self.rng.gauss
        self.meas = [self.s[0] + g(0.0, self.pose_noise), self.s[1] + g(0.0, self.pose_noise),
                     math.remainder(self.s[2] + g(0.0, self.heading_noise), 2 * math.pi)]

    def exit_initialization_mode(self):
        self.rng = random.Random(int(self.seed))
        self.s = [self.x_start, self.y_start, self.psi_start, self.u_start, 0.0, 0.0]
        self._measure()

    def do_step(self, current_time, step_size):
        self.s = list(oracle.step(self.s, tuple(self.F), step_size,
                                  {"U_c": 0.0, "beta_c": 0.0, "h_int": step_size}))
        self._measure()
        return True
