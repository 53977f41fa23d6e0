"""Fixed-step co-simulation algorithms (after libcosim's ``algorithm``): how the slaves of a
:class:`~cosim.system.System` exchange values and advance within one communication step.

An :class:`Algorithm` turns a system into two straight-line callables at set-up, ``publish(t)``
and ``step(t, h)``; the run loop calls them once per step (``docs/master.md``).

* :class:`GaussSeidel` (default): slave by slave in the order derived from feedthrough, each
  slave's inputs are set just before it publishes, so a chain of feedthrough links is resolved
  within the instant; after the last publish every input is set once more, so that each holds
  its source's value at ``t_k`` whatever the order (no delay anywhere).
* :class:`Jacobi`: every input is set first, from the outputs as they stand, then every slave
  publishes.  Outputs without feedthrough are already those at ``t_k``; an output with
  feedthrough still holds its value from ``t_{k-1}``: a one-step delay on every link that
  leaves a feedthrough output.

A multi-rate algorithm (slaves stepping at integer multiples of the base step) is a third
implementation of the same interface.
"""

from __future__ import annotations

from abc import ABC, abstractmethod
from collections.abc import Callable

from cosim.errors import UserError
from cosim.system import System

Transfer = tuple[list[float], int, list[float], int]


class Where:
    """Which phase the loop is in, for error messages (the failing slave is found from the
    traceback, so the hot path stores nothing per slave)."""

    __slots__ = ("phase",)

    def __init__(self) -> None:
        self.phase = "setup"


def straight_line(params: str, phase: str, where: Where,
                  calls: list[tuple[Callable[..., object], str]]) -> Callable[..., None]:
    """One generated function ``f(params)`` that records ``phase`` in ``where`` and then makes
    each call ``c(args)`` in order: no Python loop and no lookup in the inner loop."""
    env: dict[str, object] = {f"c{i}": c for i, (c, _) in enumerate(calls)} | {"W": where}
    body = "".join(f"    c{i}({args})\n" for i, (_, args) in enumerate(calls))
    exec(f"def run({params}):\n    W.phase = {phase!r}\n{body}", env)
    return env["run"]  # type: ignore[return-value]


class Algorithm(ABC):
    """Plans one communication step of a system."""

    name = "algorithm"

    @abstractmethod
    def plan(self, system: System, where: Where
             ) -> tuple[Callable[[float], None], Callable[[float, float], None]]:
        """``(publish, step)`` for ``system``, whose slaves are all set up (ready)."""

    @staticmethod
    def transfers(system: System) -> dict[str, list[Transfer]]:
        """Per slave, the value moves ``dst.u[i] = src.y[j]`` that feed its inputs, in the
        order of the connections: one pass over them, so that planning stays linear in the
        connections however many slaves there are."""
        out: dict[str, list[Transfer]] = {name: [] for name in system.slaves}
        for c in system.connections:
            dst, src = system.slaves[c.dst_slave], system.slaves[c.src_slave]
            out[c.dst_slave].append((dst.u, dst.input_index[c.dst], src.y,
                                     src.output_index[c.src]))
        return out

    @staticmethod
    def stepper(system: System, where: Where) -> Callable[[float, float], None]:
        """Every slave advances from ``t`` to ``t + h`` with its inputs held (one generated
        straight-line function)."""
        return straight_line("t, h", "do_step", where,
                             [(s.hot_calls()[1], "t, h") for s in system.slaves.values()])


class GaussSeidel(Algorithm):
    """Sequential publishes in feedthrough order, inputs set just before each (no delay)."""

    name = "gauss-seidel"

    def plan(self, system: System, where: Where
             ) -> tuple[Callable[[float], None], Callable[[float, float], None]]:
        order = [system.slaves[n] for n in system.order]
        into = self.transfers(system)
        calls: list[tuple[Callable[..., object], str]] = []
        for s in order:  # straight line: the transfers into s, then s publishes
            if into[s.name]:
                calls.append((compile_transfers(into[s.name]), ""))
            if (pub := s.hot_calls()[0]) is not None:
                calls.append((pub, "t"))
        # then every input once more: each holds its source's value at t_k
        calls.append((compile_transfers([tr for s in order for tr in into[s.name]]), ""))
        return straight_line("t", "publish", where, calls), self.stepper(system, where)


class Jacobi(Algorithm):
    """All inputs first, from the outputs as they stand, then every publish."""

    name = "jacobi"

    def plan(self, system: System, where: Where
             ) -> tuple[Callable[[float], None], Callable[[float, float], None]]:
        order = [system.slaves[n] for n in system.order]
        into = self.transfers(system)
        transfer = compile_transfers([tr for s in order for tr in into[s.name]])
        calls: list[tuple[Callable[..., object], str]] = [(transfer, "")]
        calls += [(p, "t") for s in order if (p := s.hot_calls()[0]) is not None]
        return straight_line("t", "publish", where, calls), self.stepper(system, where)


ALGORITHMS: dict[str, type[Algorithm]] = {"gauss-seidel": GaussSeidel, "jacobi": Jacobi}


def algorithm(spec: str | Algorithm) -> Algorithm:
    """An :class:`Algorithm` from its name (``"gauss-seidel"``, ``"jacobi"``) or itself."""
    if isinstance(spec, Algorithm):
        return spec
    if spec not in ALGORITHMS:
        raise UserError(f"algorithm {spec!r}: choose one of {', '.join(ALGORITHMS)}")
    return ALGORITHMS[spec]()


def compile_transfers(transfers: list[Transfer]) -> Callable[[], None]:
    """Straight-line code for a list of value transfers ``dst[i] = src[j]`` (names at the
    edge, indices inside: the loop runs no Python loop over connections)."""
    env: dict[str, object] = {}
    ids: dict[int, str] = {}

    def name(lst: list[float]) -> str:
        if id(lst) not in ids:
            ids[id(lst)] = f"b{len(ids)}"
            env[ids[id(lst)]] = lst
        return ids[id(lst)]

    body = [f"    {name(du)}[{di}] = {name(sy)}[{si}]" for du, di, sy, si in transfers]
    src = "def transfer():\n" + ("\n".join(body) if body else "    pass") + "\n"
    exec(src, env)
    return env["transfer"]  # type: ignore[return-value]
