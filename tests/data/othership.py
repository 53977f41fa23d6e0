"""A ship FMU from another exporter (PythonFMU) with another interface, for the swap test.

Same 3-DOF model as the project's plant (it integrates with :func:`fmus.oracle.step`), but:
forces in {n} and in kN / kN·m on ``Thrust_d[1..3]``, pose ``q[1..3]`` with the heading in
degrees, body velocities ``nu[1..3]`` with the yaw rate in deg/s; the initial pose from the
parameters ``x_start``, ``y_start``, ``psi_start_deg`` (degrees) and ``u_start``.
"""

import math

from pythonfmu.fmi2slave import Fmi2Causality, Fmi2Slave, Fmi2Variability, Real

from fmus import oracle


class OtherShip(Fmi2Slave):
    author = "shipcosim tests"
    description = "3-DOF ship, NED forces in kN, heading in degrees"

    def __init__(self, **kwargs):
        super().__init__(**kwargs)
        self.F = [0.0, 0.0, 0.0]
        self.s = [0.0, 0.0, 0.0, 0.0, 0.0, 0.0]
        self.U_c = 0.0
        self.beta_c = 0.0
        self.u_start = 0.0
        for i in range(3):
            self.register_variable(Real(
                f"Thrust_d[{i + 1}]", causality=Fmi2Causality.input,
                getter=lambda i=i: self.F[i], setter=lambda v, i=i: self.F.__setitem__(i, v)))
        conv = (1.0, 1.0, 180.0 / math.pi)
        for i in range(3):
            self.register_variable(Real(
                f"q[{i + 1}]", causality=Fmi2Causality.output,
                getter=lambda i=i: self.s[i] * conv[i]))
            self.register_variable(Real(
                f"nu[{i + 1}]", causality=Fmi2Causality.output,
                getter=lambda i=i: self.s[3 + i] * conv[i]))
        self.x_start = self.y_start = self.psi_start_deg = 0.0
        for name in ("U_c", "beta_c", "u_start", "x_start", "y_start", "psi_start_deg"):
            self.register_variable(Real(name, causality=Fmi2Causality.parameter,
                                        variability=Fmi2Variability.tunable))

    def exit_initialization_mode(self):
        self.s[0], self.s[1] = self.x_start, self.y_start
        self.s[2] = math.radians(self.psi_start_deg)
        self.s[3] = self.u_start

    def do_step(self, current_time, step_size):
        psi = self.s[2]
        fn, fe, n = (1e3 * f for f in self.F)
        tau = (math.cos(psi) * fn + math.sin(psi) * fe,
               -math.sin(psi) * fn + math.cos(psi) * fe, n)
        self.s = list(oracle.step(self.s, tau, step_size,
                                  {"U_c": self.U_c, "beta_c": self.beta_c,
                                   "h_int": step_size}))
        return True
