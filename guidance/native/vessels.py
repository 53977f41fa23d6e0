"""The virtual vessels' side of the compiled kernels (docs/native.md): which VS has a kernel,
the arguments it is called with, and the fast path that calls it.

Each factory returns ``evaluate(h, flow)``: the VS's ``_evaluate(h)``, after its ``_flow(h)``
when ``flow`` is true (one kernel call for the whole step of a VS that reads no inputs), or
``None`` when the kernels are off or this VS has none (the ``cvxpy`` solver, a plug-in
nominal, ``barrier = none``, a subclass with its own evaluation or flow).  A step the kernel
declines (it returns without writing, the flow aside) runs the VS's own ``_evaluate``, the
reference.  The VS classes are passed in, never imported: this module sits below them.
"""

from __future__ import annotations

from collections.abc import Callable
from typing import Any

from guidance import native

Evaluate = Callable[[float | None, bool], None]
Hot = tuple[Callable[[float], None] | None, Callable[[float, float], None]]

#: the indices of ``omega`` and ``U2`` among the outputs every VS has (guidance.vessels.VS_OUT)
_OMEGA, _U2 = 9, 16


def hot_calls(vs: Any, publish: Callable[[float], None] | None,
              step: Callable[[float, float], None]) -> Hot:
    """The VS's ``(publish, do_step)`` with its compiled evaluation, or as given."""
    evaluate = vs._native_evaluate()
    if evaluate is None:
        return publish, step
    if not vs._reads:
        def do_step(t: float, h: float) -> None:
            vs._t = t + h
            evaluate(h, True)
        return publish, do_step
    flow = _flow(vs)

    def do_step_reading(t: float, h: float) -> None:
        flow(h)
        vs._t = t + h
        vs._h = h  # evaluated in the next publish, with the targets at t + h

    copy, u, c, v = native.kernels().targets_in, vs.u, vs._c, vs._v  # type: ignore[union-attr]
    moving = tuple(x for pair in vs._moving for x in pair)

    def publish_targets(t: float) -> None:
        copy(u, c, v, moving)  # the targets' inputs at t (VirtualVessel._publish)
        evaluate(vs._h, False)
    return publish_targets, do_step_reading


def _flow(vs: Any) -> Callable[[float], None]:
    """The VS's flow: the unicycles' through the kernel of ``_advance``, the others' own."""
    from guidance.modified import SpeedUnicycleVS
    from guidance.vessels import UnicycleVS

    k = native.kernels()
    if k is None:
        return vs._flow
    own = type(vs)._flow
    if own is not UnicycleVS._flow and own is not SpeedUnicycleVS._flow:
        return vs._flow
    advance, q, Z, y, u_d = k.unicycle_advance, vs.q, vs.Z, vs.y, vs.u_d
    if own is UnicycleVS._flow:
        return lambda h: advance(q, Z, y, u_d, h)
    u_min = vs.u_min

    def speed_flow(h: float) -> None:  # SpeedUnicycleVS._flow
        vs.speed = advance(q, Z, y, vs.speed, h, vs.a, u_min, u_d)
    return speed_flow


def _geometry(vs: Any) -> tuple[float, ...]:
    p = vs.path
    return (p.L_p, *p.T, *p.N, *p.d1, *p.d2)


def _count_jumps(vs: Any, n: int) -> None:
    """The ``n`` logic jumps a kernel took, counted as the VS's own ``_jump`` counts them
    (called only when there are some: most steps take none)."""
    for _ in range(n):
        vs._count_jump()


def _inline_unicycle(vs: Any) -> bool:
    from guidance.vessels import UnicycleVS  # (run time: the layer above, already loaded)

    return (vs._cvx is None and vs.plugin is None and vs.filtered
            and type(vs)._evaluate is UnicycleVS._evaluate
            and type(vs)._flow is UnicycleVS._flow)


def _with_jumps(vs: Any, kernel: Callable[..., int | None], head: tuple[Any, ...]
                ) -> Evaluate:
    """``evaluate(h, flow)`` for a unicycle kernel called ``kernel(*head, jumps, y, flow_h)``
    that returns the jumps it took (``None``: declined, the reference takes the step)."""
    y, reference = vs.y, vs._evaluate

    def evaluate(h: float | None, flow: bool) -> None:
        jumped = kernel(*head, vs.jumps, y, h if flow else None)
        if jumped is None:  # a step the kernel leaves to the reference
            reference(h)
            return
        vs.omega = y[_OMEGA]
        if jumped:
            _count_jumps(vs, jumped)
    return evaluate


def particle(vs: Any) -> Evaluate | None:
    """The particle VS (docs/equations.md §3a)."""
    k = native.kernels()
    if k is None or vs._cvx is not None:
        return None
    prm = (vs.u_d, vs.k, vs.Q[0][0], vs.Q[1][1], vs.gamma)
    args = (_geometry(vs), prm, vs.xi, vs._U, vs._rates, vs._c, vs._v, vs.radii, vs.y)
    kernel, reference = k.particle_eval, vs._evaluate

    def evaluate(h: float | None, flow: bool) -> None:
        if not kernel(*args, h, h if flow else None):  # a step left to the reference
            reference(h)
    return evaluate


def synergistic(vs: Any) -> Evaluate | None:
    """The unicycle with the synergistic CBF (docs/equations.md §3b)."""
    k = native.kernels()
    if k is None or not _inline_unicycle(vs):
        return None
    geom = _geometry(vs)
    prm = (vs.u_d, vs.omega_sat, vs.Delta, vs.lam, vs.gamma,
           0.0 if vs.nominal == "los" else 1.0)
    cbf = tuple(x for c in vs.cbfs for x in (c.t0, c.t1, c.k1, c.delta))
    return _with_jumps(vs, k.synergistic_eval,
                       (geom, prm, vs.q, vs.Z, vs.l, vs._c, vs._v, vs.radii, cbf))


def modified(vs: Any) -> Evaluate | None:
    """The unicycle with the modified obstacle (docs/equations.md §3c, docs/equations.md §9)."""
    k = native.kernels()
    if k is None or not _inline_unicycle(vs):
        return None
    geom = _geometry(vs)
    prm = (vs.u_d, vs.omega_sat, vs.Delta, vs.lam, vs.gamma, vs.t0,
           0.0 if vs.nominal == "los" else 1.0)
    per = (vs._c, vs._v, vs.radii, tuple(vs.sigmas), tuple(vs.deltas),
           tuple(1.0 if f else 0.0 for f in vs.fixed))
    return _with_jumps(vs, k.modified_eval, (geom, prm, vs.q, vs.Z, vs.l, *per))


def potential(vs: Any) -> Evaluate | None:
    """The potential-field VS (docs/equations.md §3d)."""
    k = native.kernels()
    if k is None or vs.targets:
        return None
    geom = _geometry(vs)
    prm = (*vs.goal, *vs.Np, vs.beta_P)
    obst = tuple(float(x) for i, o in enumerate(vs.obstacles)
                 for x in (o.x, o.y, o.r, vs.sigmas[i], vs.d_lims[i]))
    y, kernel, reference = vs.y, k.potential_eval, vs._evaluate

    def evaluate(h: float | None, flow: bool) -> None:
        jumped = kernel(geom, prm, vs.q, vs._qd, vs._rates, vs.l, obst, vs.jumps, y, h,
                        h if flow else None)
        if jumped is None:  # a step the kernel leaves to the reference
            reference(h)
            return
        if jumped:
            _count_jumps(vs, jumped)
    return evaluate


def speed(vs: Any) -> Evaluate | None:
    """The variable-speed unicycle (docs/equations.md §10): the jumps and the nominal (maybe
    a plug-in) in Python, the filter, its QP and the outputs through the kernel
    (``SpeedUnicycleVS._filter`` when it declines)."""
    from guidance.modified import SpeedUnicycleVS

    k = native.kernels()
    if (k is None or vs._cvx2 is not None or type(vs)._filter is not SpeedUnicycleVS._filter
            or type(vs)._evaluate is not SpeedUnicycleVS._evaluate):
        return None
    geom = _geometry(vs)
    prm = (vs.u_d, vs.u_min, vs.a_max, vs.T_u, vs.omega_sat, vs.gamma, vs.t0, vs.Q[0][0],
           vs.Q[1][1], 1.0 if vs.filtered else 0.0)
    y, kernel, reference = vs.y, k.speed_filter, vs._filter
    jumps, nominal = k.modified_jumps, vs._nominal
    per = (tuple(vs.sigmas), tuple(vs.deltas), tuple(1.0 if f else 0.0 for f in vs.fixed))
    sig = per[0]
    held, ws, lam = k.held_nominal, vs.omega_sat, vs.lam
    advance = _flow(vs)

    def evaluate(h: float | None, flow: bool) -> None:
        if flow:
            advance(h)  # type: ignore[arg-type]
        qx, qy = vs.q
        Zx, Zy = vs.Z
        jumped = jumps(geom, vs.q, vs.l, vs._c, *per)  # ModifiedObstacleVS._jump
        if jumped:
            _count_jumps(vs, jumped)
        vs._u_star = vs.u_d
        if vs.plugin is not None and vs._held is not None and vs._t < vs._next_call:
            # between the plug-in's calls: its held course and speed (UnicycleVS._command)
            vs._u_star = vs._held[1]
            V1 = held(vs._held[0], Zx, Zy, ws, lam)
        else:
            V1 = nominal(qx, qy, Zx, Zy)
        if kernel(geom, prm, vs.q, vs.Z, vs.l, vs._c, vs._v, vs.radii, sig, vs.jumps, y,
                  vs.speed, vs._u_star, V1, h):
            vs.omega, vs.a = y[_OMEGA], y[_U2]
        else:  # a step the kernel leaves to the reference
            reference(h, V1)
    return evaluate
