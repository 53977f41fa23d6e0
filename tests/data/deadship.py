"""A ship FMU (PythonFMU) that never moves and logs an error at every step: its mass
defaults to 0, as a third-party model left unparameterized; with ``mass`` set it is the
thruster ship's plain cousin (body forces ``F[1..3]``, pose and velocity out), the forces
``gain`` times ``F`` plus a steady ``bias_X, bias_Y, bias_N`` (a thruster offset, wind)."""

from pythonfmu.fmi2slave import Fmi2Causality, Fmi2Slave, Fmi2Status, Fmi2Variability, Real

from fmus import oracle


class DeadShip(Fmi2Slave):
    author = "shipcosim tests"
    description = "3-DOF ship whose parameters default to 0"

    def __init__(self, **kwargs):
        super().__init__(**kwargs)
        self.F = [0.0, 0.0, 0.0]
        self.s = [0.0] * 6
        self.mass = 0.0
        self.gain = 1.0
        self.bias_X = self.bias_Y = self.bias_N = 0.0
        self.x0 = self.y0 = self.psi0 = self.u0 = 0.0
        for i in range(3):
            self.register_variable(Real(
                f"F[{i + 1}]", causality=Fmi2Causality.input, getter=lambda i=i: self.F[i],
                setter=lambda v, i=i: self.F.__setitem__(i, v)))
        for i, n in enumerate(("x", "y", "psi", "u", "v", "r")):
            self.register_variable(Real(n, causality=Fmi2Causality.output,
                                        getter=lambda i=i: self.s[i]))
        for n in ("mass", "gain", "x0", "y0", "psi0", "u0", "bias_X", "bias_Y", "bias_N"):
            self.register_variable(Real(n, causality=Fmi2Causality.parameter,
                                        variability=Fmi2Variability.tunable))

    def exit_initialization_mode(self):
        self.s = [self.x0, self.y0, self.psi0, self.u0, 0.0, 0.0]

    def do_step(self, current_time, step_size):
        if self.mass == 0.0:
            self.log("mass is 0: the ship cannot move", status=Fmi2Status.error)
            return True
        tau = tuple(self.gain * f + b for f, b in zip(self.F, (self.bias_X, self.bias_Y,
                                                                 self.bias_N)))
        self.s = list(oracle.step(self.s, tau, step_size, {"h_int": step_size}))
        return True
