"""A thruster-driven variant of the project's plant (PythonFMU): the ship of the two-FMU example
(docs/ports.md, "A plant of several FMUs") and its tests.

The same 3-DOF model (it integrates with :func:`fmus.oracle.step`), driven through three
thrusters instead of a generalized force: ``T[1]`` port main and ``T[2]`` starboard main
(forward, at ``-l_main`` and ``+l_main`` m to starboard of the centre line) and ``T[3]`` a bow
tunnel thruster (to starboard, ``l_bow`` m forward of the centre):

    X = T1 + T2,   Y = T3,   N = l_main (T1 - T2) + l_bow T3

Pose ``x, y, psi`` and body velocity ``u, v, r`` in SI; the initial state and the current from
parameters.
"""

from pythonfmu.fmi2slave import Fmi2Causality, Fmi2Slave, Fmi2Variability, Real

from fmus import oracle

STATE = ("x", "y", "psi", "u", "v", "r")


class ThrusterShip(Fmi2Slave):
    author = "shipcosim tests"
    description = "3-DOF ship driven by two main thrusters and a bow tunnel thruster"

    def __init__(self, **kwargs):
        super().__init__(**kwargs)
        self.T = [0.0, 0.0, 0.0]
        self.s = [0.0] * 6
        self.U_c = self.beta_c = 0.0
        self.x0 = self.y0 = self.psi0 = self.u0 = 0.0
        self.l_main, self.l_bow = 2.5, 40.0
        for i in range(3):
            self.register_variable(Real(
                f"T[{i + 1}]", causality=Fmi2Causality.input,
                getter=lambda i=i: self.T[i], setter=lambda v, i=i: self.T.__setitem__(i, v)))
        for i, name in enumerate(STATE):
            self.register_variable(Real(name, causality=Fmi2Causality.output,
                                        getter=lambda i=i: self.s[i]))
        for name in ("U_c", "beta_c", "x0", "y0", "psi0", "u0", "l_main", "l_bow"):
            self.register_variable(Real(name, causality=Fmi2Causality.parameter,
                                        variability=Fmi2Variability.tunable))

    def exit_initialization_mode(self):
        self.s = [self.x0, self.y0, self.psi0, self.u0, 0.0, 0.0]

    def do_step(self, current_time, step_size):
        t1, t2, t3 = self.T
        tau = (t1 + t2, t3, self.l_main * (t1 - t2) + self.l_bow * t3)
        self.s = list(oracle.step(self.s, tau, step_size,
                                  {"U_c": self.U_c, "beta_c": self.beta_c,
                                   "h_int": step_size}))
        return True
