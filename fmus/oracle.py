"""Python evaluation of the plant model of :mod:`fmus.model` — the test oracle for the FMU.

The derivative function is compiled from the same expression strings that
:mod:`fmus.generate` writes into C, and the integrators below repeat, operation for
operation, the C ones (classic RK4 and explicit Euler with ``ceil(h/h_int)`` equal sub-steps),
so FMU and oracle agree to rounding.
"""

from __future__ import annotations

import ast
import math
from collections.abc import Callable, Mapping, Sequence

from fmus import model


def _used_names(expr: str) -> set[str]:
    return {n.id for n in ast.walk(ast.parse(expr, mode="eval")) if isinstance(n, ast.Name)}


def _compile() -> Callable[..., tuple[tuple[float, ...], tuple[float, ...]]]:
    outs = [v.name for v in model.OUTPUTS if v.name not in model.STATES]
    lines = ["def rhs(s, tau, P):"]
    lines.append("    " + ", ".join(model.STATES) + " = s")
    lines.append("    " + ", ".join(v.name for v in model.INPUTS) + " = tau")
    used = set().union(*(_used_names(e) for _, e in model.EQUATIONS))
    for v in model.PARAMETERS:
        if v.name in used:
            lines.append(f"    {v.name} = float(P[{v.name!r}])")
    for name, expr in model.EQUATIONS:
        lines.append(f"    {name} = {expr}")
    ders = ", ".join(model.DERIVATIVES[s] for s in model.STATES)
    lines.append(f"    return ({ders},), ({', '.join(outs)},)")
    ns: dict[str, object] = {"sin": math.sin, "cos": math.cos, "sqrt": math.sqrt,
                             "fabs": math.fabs}
    exec("\n".join(lines), ns)
    return ns["rhs"]  # type: ignore[return-value]


_RHS = _compile()
#: names of the non-state outputs, in the order :func:`outputs` returns them
ALGEBRAIC_OUTPUTS: tuple[str, ...] = tuple(
    v.name for v in model.OUTPUTS if v.name not in model.STATES
)


def derivatives(s: Sequence[float], tau: Sequence[float],
                p: Mapping[str, float] | None = None) -> tuple[float, ...]:
    """``[eta_dot, nu_dot]`` (thesis (6.13), docs/equations.md §1) at the state
    ``s = [x, y, psi, u, v, r]``."""
    return _RHS(tuple(s), tuple(tau), model.defaults() | dict(p or {}))[0]


def outputs(s: Sequence[float], tau: Sequence[float],
            p: Mapping[str, float] | None = None) -> dict[str, float]:
    """All outputs of the FMU at state ``s`` with input ``tau``, by name."""
    P = model.defaults() | dict(p or {})
    alg = _RHS(tuple(s), tuple(tau), P)[1]
    return dict(zip(model.STATES, s)) | dict(zip(ALGEBRAIC_OUTPUTS, alg))


def substeps(h: float, h_int: float) -> int:
    """Number of equal internal steps for a communication step ``h`` (as in the C code):
    one when ``h_int`` is 0 (the default: the communication step)."""
    if h_int == 0.0:
        return 1
    n = math.ceil(h / h_int - 1e-9)
    return max(n, 1)


def step(s: Sequence[float], tau: Sequence[float], h: float,
         p: Mapping[str, float] | None = None) -> tuple[float, ...]:
    """Advance the state by one communication step ``h`` with ``tau`` held constant."""
    P = model.defaults() | dict(p or {})
    n = substeps(h, P["h_int"])
    dt = h / n
    tau = tuple(tau)
    x = tuple(s)
    euler = int(P["integrator"]) == 1
    for _ in range(n):
        k1 = _RHS(x, tau, P)[0]
        if euler:
            x = tuple(x[i] + dt * k1[i] for i in range(6))
            continue
        x2 = tuple(x[i] + 0.5 * dt * k1[i] for i in range(6))
        k2 = _RHS(x2, tau, P)[0]
        x3 = tuple(x[i] + 0.5 * dt * k2[i] for i in range(6))
        k3 = _RHS(x3, tau, P)[0]
        x4 = tuple(x[i] + dt * k3[i] for i in range(6))
        k4 = _RHS(x4, tau, P)[0]
        x = tuple(x[i] + dt / 6.0 * (k1[i] + 2.0 * k2[i] + 2.0 * k3[i] + k4[i])
                  for i in range(6))
    return x
