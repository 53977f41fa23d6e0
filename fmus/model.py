"""The own-ship plant of docs/equations.md §1, defined once.

Everything about the plant lives in this module: the parameter table (name, default, unit,
meaning), the states, the inputs and outputs, and the derivative equations (thesis (6.13),
docs/equations.md §1).  The equations are written as expressions in the common subset of C
and Python (arithmetic, ``sin``, ``cos``, ``sqrt``, ``fabs``); :mod:`fmus.generate` renders
them into the FMU's C source and :mod:`fmus.oracle` compiles the very same strings into a
Python function, which is the test oracle for the FMU.  :func:`check_expressions` rejects
anything outside the common subset, so the two renderings cannot drift apart.
"""

from __future__ import annotations

import ast
import math
from dataclasses import dataclass
from typing import Literal

from cosim.errors import UserError

Causality = Literal["parameter", "input", "output"]
VarType = Literal["Real", "Integer", "Boolean"]


class ModelError(UserError):
    """The model definition breaks a rule of the generator (an expression that is not C and
    Python alike, a name used before it is defined, an output no equation computes)."""


@dataclass(frozen=True)
class Var:
    """One model variable: the single description that renders XML, C and Python."""

    name: str
    causality: Causality
    start: float
    unit: str
    description: str
    type: VarType = "Real"
    #: for parameters: the C condition that makes the value physical, and its wording
    check: str | None = None
    check_text: str | None = None


# ---------------------------------------------------------------------------------------------
# Default ship of the thesis (Table 7.6, docs/equations.md §1), derived numbers computed once.
# ---------------------------------------------------------------------------------------------
L_PP = 100.0  # length [m]
BEAM = L_PP / 10.0  # [m]
DRAFT = L_PP / 20.0  # [m]
RHO = 1000.0  # water density [kg/m^3]
C_DX, C_DY = 0.5, 1.0  # drag coefficients
U_O, V_O, R_O = 6.0, 2.0, 2.0 * math.pi / 180.0  # linearisation velocities
MASS = L_PP * BEAM * DRAFT * RHO  # 5.0e6 kg
L_R = L_PP / 4.0  # radius of gyration [m]
A11 = 0.05 * MASS
A22 = 0.3 * MASS
A33 = A22 * L_R**2
IZ = MASS * L_R**2
D11Q = 0.5 * BEAM * DRAFT * C_DX * RHO  # 1.25e4
D22Q = 0.5 * L_PP * DRAFT * C_DY * RHO  # 2.5e5
D33Q = C_DY * DRAFT * L_PP**4 / 64.0 * RHO  # 7.8125e9
D11, D22, D33 = D11Q * U_O, D22Q * V_O, D33Q * R_O

_POS = "must be positive"
_NONNEG = "must be non-negative"

#: at most this many integrator sub-steps per communication step (h / h_int); the FMU
#: refuses a doStep that would need more (docs/outputs.md, *Budgets*)
MAX_SUBSTEPS = 100_000

PARAMETERS: tuple[Var, ...] = (
    Var("m", "parameter", MASS, "kg", "rigid-body mass", check="m > 0", check_text=_POS),
    Var("Iz", "parameter", IZ, "kg.m2", "rigid-body yaw moment of inertia m l_r^2",
        check="Iz > 0", check_text=_POS),
    Var("a11", "parameter", A11, "kg", "surge added mass (0.05 m)",
        check="m + a11 > 0", check_text="makes m + a11 non-positive"),
    Var("a22", "parameter", A22, "kg", "sway added mass (0.3 m)",
        check="m + a22 > 0", check_text="makes m + a22 non-positive"),
    Var("a33", "parameter", A33, "kg.m2", "yaw added inertia a22 l_r^2",
        check="Iz + a33 > 0", check_text="makes Iz + a33 non-positive"),
    Var("d11", "parameter", D11, "kg/s", "linear surge damping d11q u_o",
        check="d11 >= 0", check_text=_NONNEG),
    Var("d22", "parameter", D22, "kg/s", "linear sway damping d22q v_o",
        check="d22 >= 0", check_text=_NONNEG),
    Var("d33", "parameter", D33, "kg.m2/s", "linear yaw damping d33q r_o",
        check="d33 >= 0", check_text=_NONNEG),
    Var("d11q", "parameter", D11Q, "kg/m", "quadratic surge damping 1/2 B T C_dx rho",
        check="d11q >= 0", check_text=_NONNEG),
    Var("d22q", "parameter", D22Q, "kg/m", "quadratic sway damping 1/2 L T C_dy rho",
        check="d22q >= 0", check_text=_NONNEG),
    Var("d33q", "parameter", D33Q, "kg.m2", "quadratic yaw damping C_dy T L^4/64 rho",
        check="d33q >= 0", check_text=_NONNEG),
    Var("U_c", "parameter", 0.0, "m/s", "current speed (thesis cases: 1)",
        check="U_c >= 0", check_text=_NONNEG),
    Var("beta_c", "parameter", 0.0, "rad",
        "current direction in {n}: the direction it flows towards, from north (thesis: pi/4)"),
    Var("x0", "parameter", 0.0, "m", "initial north position"),
    Var("y0", "parameter", 0.0, "m", "initial east position"),
    Var("psi0", "parameter", 0.0, "rad", "initial heading"),
    Var("u0", "parameter", 0.0, "m/s", "initial surge velocity"),
    Var("v0", "parameter", 0.0, "m/s", "initial sway velocity"),
    Var("r0", "parameter", 0.0, "rad/s", "initial yaw rate"),
    Var("h_int", "parameter", 0.0, "s",
        "internal integration step; 0 (default) = the communication step; otherwise a "
        "communication step h is split into ceil(h/h_int) equal sub-steps",
        check="h_int >= 0", check_text="must be non-negative (0 = the communication step)"),
    Var("integrator", "parameter", 0, "", "0: classic RK4, 1: explicit Euler", type="Integer",
        check="integrator == 0 || integrator == 1", check_text="must be 0 (RK4) or 1 (Euler)"),
    Var("coriolis", "parameter", 1, "", "include rigid-body Coriolis and Munk moment terms",
        type="Boolean"),
    Var("quadratic_damping", "parameter", 1, "", "include the quadratic damping",
        type="Boolean"),
    # actuator limits (docs/equations.md §11): 0 = no limit, the default
    *(Var(f"{k}_max", "parameter", 0.0, u, f"largest |{k}| the actuators deliver; 0: no limit",
          check=f"{k}_max >= 0", check_text="must be non-negative (0 = no limit)")
      for k, u in (("X", "N"), ("Y", "N"), ("N", "N.m"))),
    *(Var(f"{k}_rate_max", "parameter", 0.0, u, f"largest rate of the applied {k}; 0: no limit",
          check=f"{k}_rate_max >= 0", check_text="must be non-negative (0 = no limit)")
      for k, u in (("X", "N/s"), ("Y", "N/s"), ("N", "N.m/s"))),
)

STATES: tuple[str, ...] = ("x", "y", "psi", "u", "v", "r")
#: initial value parameter of each state
STATE_START: dict[str, str] = {s: s + "0" for s in STATES}

INPUTS: tuple[Var, ...] = (
    Var("tau_X", "input", 0.0, "N", "surge force in {b}"),
    Var("tau_Y", "input", 0.0, "N", "sway force in {b}"),
    Var("tau_N", "input", 0.0, "N.m", "yaw moment in {b}"),
)

_OUTPUT_UNITS = {
    "x": ("m", "north position"), "y": ("m", "east position"), "psi": ("rad", "heading"),
    "u": ("m/s", "surge velocity"), "v": ("m/s", "sway velocity"), "r": ("rad/s", "yaw rate"),
    "u_dot": ("m/s2", "surge acceleration"), "v_dot": ("m/s2", "sway acceleration"),
    "r_dot": ("rad/s2", "yaw acceleration"),
    "x_dot": ("m/s", "north velocity"), "y_dot": ("m/s", "east velocity"),
    "u_r": ("m/s", "surge velocity relative to the water"),
    "v_r": ("m/s", "sway velocity relative to the water"),
}
OUTPUTS: tuple[Var, ...] = tuple(
    Var(n, "output", 0.0, u, d) for n, (u, d) in _OUTPUT_UNITS.items()
)
#: the force the actuators applied over the last communication step, and whether a limit cut
#: it (docs/equations.md §11); no direct feedthrough: they describe the step just taken
ACTUATOR_OUTPUTS: tuple[Var, ...] = (
    Var("X_applied", "output", 0.0, "N", "surge force applied over the last step"),
    Var("Y_applied", "output", 0.0, "N", "sway force applied over the last step"),
    Var("N_applied", "output", 0.0, "N.m", "yaw moment applied over the last step"),
    Var("saturated", "output", 0.0, "", "1 when a limit cut the force of the last step"),
)
FORCE_NAMES = ("X", "Y", "N")


def limit(tau: tuple[float, float, float], prev: tuple[float, float, float] | None, h: float,
          p: dict[str, float]) -> tuple[tuple[float, float, float], bool]:
    """The force the actuators apply over a step ``h`` when ``tau`` is asked for
    (docs/equations.md §11): first within ``rate_max h`` of the force applied over the last
    step (``prev``; none before the first step), then within ``+-max``; a limit of 0 is
    none.  Returns the applied force and whether a limit cut it.  The C code does the same,
    operation for operation."""
    out = []
    cut = False
    for k, req, last in zip(FORCE_NAMES, tau, prev or (0.0, 0.0, 0.0)):
        a = req
        rate = p[f"{k}_rate_max"]
        if rate > 0.0 and prev is not None:
            a = min(max(a, last - rate * h), last + rate * h)
        mx = p[f"{k}_max"]
        if mx > 0.0:
            a = min(max(a, -mx), mx)
        cut = cut or a != req
        out.append(a)
    return (out[0], out[1], out[2]), cut

# ---------------------------------------------------------------------------------------------
# The equations (docs/equations.md §1, thesis 6.13).  Each is (name, expression); later lines
# may use earlier names, the states, the inputs and the parameters.  `coriolis` and
# `quadratic_damping` enter as 0/1 factors.  The last six names are the state derivatives, in
# STATES order.
# ---------------------------------------------------------------------------------------------
EQUATIONS: tuple[tuple[str, str], ...] = (
    ("cbp", "cos(beta_c - psi)"),
    ("sbp", "sin(beta_c - psi)"),
    # nu_c and its time derivative in {b}
    ("u_c", "U_c * cbp"),
    ("v_c", "U_c * sbp"),
    ("u_c_dot", "U_c * r * sbp"),
    ("v_c_dot", "-U_c * r * cbp"),
    # nu_r = nu - nu_c
    ("u_r", "u - u_c"),
    ("v_r", "v - v_c"),
    # D(nu_r) nu_r = (D_l + diag(d11q|u_r|, d22q|v_r|, d33q|r|)) nu_r
    ("D_X", "(d11 + quadratic_damping * d11q * fabs(u_r)) * u_r"),
    ("D_Y", "(d22 + quadratic_damping * d22q * fabs(v_r)) * v_r"),
    ("D_N", "(d33 + quadratic_damping * d33q * fabs(r)) * r"),
    # C_rb(nu) nu + C_a(nu_r) nu_r (Munk moment in the third row)
    ("C_X", "coriolis * (-m * v * r - a22 * v_r * r)"),
    ("C_Y", "coriolis * (m * u * r + a11 * u_r * r)"),
    ("C_N", "coriolis * ((a22 - a11) * u_r * v_r)"),
    # nu_dot = M^-1 (tau - D nu_r - C nu + M_a nu_c_dot)
    ("u_dot", "(tau_X - D_X - C_X + a11 * u_c_dot) / (m + a11)"),
    ("v_dot", "(tau_Y - D_Y - C_Y + a22 * v_c_dot) / (m + a22)"),
    ("r_dot", "(tau_N - D_N - C_N) / (Iz + a33)"),
    # eta_dot = R(psi) nu
    ("x_dot", "cos(psi) * u - sin(psi) * v"),
    ("y_dot", "sin(psi) * u + cos(psi) * v"),
    ("psi_dot", "r"),
)
DERIVATIVES: dict[str, str] = {
    "x": "x_dot", "y": "y_dot", "psi": "psi_dot", "u": "u_dot", "v": "v_dot", "r": "r_dot",
}

FUNCTIONS = frozenset({"sin", "cos", "sqrt", "fabs"})


def check_expressions() -> None:
    """Reject any expression outside the common subset of C and Python.

    Allowed: float constants, names defined before use, ``+ - * /``, unary minus and calls to
    :data:`FUNCTIONS`.  Raises ``ValueError`` naming the equation otherwise.
    """
    known = {v.name for v in PARAMETERS} | {v.name for v in INPUTS} | set(STATES)
    allowed = (ast.Expression, ast.BinOp, ast.UnaryOp, ast.Add, ast.Sub, ast.Mult, ast.Div,
               ast.USub, ast.Call, ast.Name, ast.Load, ast.Constant)
    for name, expr in EQUATIONS:
        tree = ast.parse(expr, mode="eval")
        for node in ast.walk(tree):
            if not isinstance(node, allowed):
                raise ModelError(f"equation {name!r}: {type(node).__name__} is not C and Python")
            if isinstance(node, ast.Call):
                if not isinstance(node.func, ast.Name) or node.func.id not in FUNCTIONS:
                    raise ModelError(f"equation {name!r}: only {sorted(FUNCTIONS)} may be called")
            elif isinstance(node, ast.Name) and node.id not in known | FUNCTIONS:
                raise ModelError(f"equation {name!r}: {node.id!r} is used before it is defined")
            elif isinstance(node, ast.Constant) and not isinstance(node.value, (int, float)):
                raise ModelError(f"equation {name!r}: constant {node.value!r} is not a number")
        known.add(name)
    outputs_known = known
    for v in OUTPUTS:
        if v.name not in outputs_known:
            raise ModelError(f"output {v.name!r} is not computed by any equation")


def defaults() -> dict[str, float]:
    """The default parameter values, by name."""
    return {v.name: float(v.start) for v in PARAMETERS}


def u_crit(p: dict[str, float] | None = None) -> float:
    """Critical speed (7.16): ``sqrt(d22 d33 / (M11 (a22 - a11)))`` [m/s]."""
    q = defaults() | (p or {})
    return math.sqrt(q["d22"] * q["d33"] / ((q["m"] + q["a11"]) * (q["a22"] - q["a11"])))


check_expressions()


def parameter_problem(values: dict[str, float]) -> tuple[str, str] | None:
    """The first parameter of ``values`` (over the defaults) that the FMU would refuse at
    ``ExitInitializationMode``, with why, or ``None``: the same checks as the C code, so that
    a scenario can be refused before anything runs."""
    import math

    v = defaults() | {k: float(x) for k, x in values.items()}
    for p in PARAMETERS:
        if not math.isfinite(v[p.name]):
            return p.name, f"{p.name} = {v[p.name]:g} is not finite"
        if p.check:
            expr = p.check.replace("||", " or ").replace("&&", " and ")
            if not eval(expr, {"__builtins__": {}}, dict(v)):
                return p.name, f"{p.name} = {v[p.name]:g} {p.check_text} ({p.check})"
    return None
