"""A built :class:`~cosim.system.System` as one slave (docs/master.md, "Blocks"): its
exported inputs and outputs are the slave's variables, and it is stepped by the same
algorithms as any system (:mod:`cosim.algorithms`), so a plant of several FMUs is a system
of FMU slaves, not a second master.

Within a communication step the block's inputs are written into the slaves they are
exported from, the inner algorithm publishes (Gauss–Seidel by default: sources first, each
slave's inputs set just before it publishes, then every input once more), and the exported
outputs are read back; ``do_step`` publishes again with the inputs as they now stand (the
outer algorithm may have set them once more since) and advances every inner slave from ``t``
to ``t + h``.  The block's direct feedthrough is the pairs of an exported input and an
exported output joined by a chain of inner feedthrough pairs and connections; an exported
output that a slave inside computes when it publishes counts among its feedthrough outputs
even when no block input reaches it (:attr:`Block.feedthrough_outputs`), so that the outer
system orders its readers after the block.
"""

from __future__ import annotations

from collections.abc import Callable

from cosim.algorithms import Algorithm, Where, algorithm, compile_transfers
from cosim.execution import terminate_all
from cosim.slave import Causality, Slave, Variable
from cosim.system import System


class Block(Slave):
    """The system ``system`` as the slave ``name`` (module docstring); ``feedthrough=False``
    declares no feedthrough whatever the slaves inside declare."""

    def __init__(self, system: System, name: str,
                 stepping: str | Algorithm = "gauss-seidel",
                 feedthrough: bool | None = None) -> None:
        self.system = system
        ex = system.exports
        ins = [(p, system.slaves[s], v) for p, (s, v) in ex["input"].items()]
        outs = [(p, system.slaves[s], v) for p, (s, v) in ex["output"].items()]

        def declared(port: str, sl: Slave, v: str, c: Causality) -> Variable:
            d = sl.variable(v)
            return Variable(port, c, d.unit, d.start, d.description)

        super().__init__(name, [declared(p, sl, v, "input") for p, sl, v in ins]
                         + [declared(p, sl, v, "output") for p, sl, v in outs])
        self._into = [(sl.u, sl.input_index[v]) for _, sl, v in ins]
        # the block's inputs to the slaves inside and their outputs back, as straight-line
        # transfers (the algorithms' own, no loop per call)
        self._scatter = compile_transfers([(u, i, self.u, j)
                                           for j, (u, i) in enumerate(self._into)])
        self._gather = compile_transfers([(self.y, j, sl.y, sl.output_index[v])
                                          for j, (_, sl, v) in enumerate(outs)])
        self._stepping = algorithm(stepping)
        self._off = feedthrough is False
        self._pairs = frozenset() if self._off else self._reach()
        self._publish_in: Callable[[float], None] | None = None
        self._step_in: Callable[[float, float], None] | None = None

    def _reach(self) -> frozenset[tuple[str, str]]:
        """The exported (input, output) pairs joined by inner feedthrough (module docstring)."""
        sysm = self.system
        pairs = {s.name: s.feedthrough_pairs for s in sysm.slaves.values()}
        links: dict[tuple[str, str], list[tuple[str, str]]] = {}
        for c in sysm.connections:
            links.setdefault((c.src_slave, c.src), []).append((c.dst_slave, c.dst))
        exported = {sv: p for p, sv in sysm.exports["output"].items()}
        out: set[tuple[str, str]] = set()
        for port, start in sysm.exports["input"].items():
            stack, seen = [start], {start}
            while stack:
                s, u = stack.pop()
                for i, o in pairs[s]:
                    if i != u:
                        continue
                    if (s, o) in exported:
                        out.add((port, exported[(s, o)]))
                    for nxt in links.get((s, o), ()):
                        if nxt not in seen:
                            seen.add(nxt)
                            stack.append(nxt)
        return frozenset(out)

    @property
    def feedthrough_pairs(self) -> frozenset[tuple[str, str]]:
        return self._pairs

    @property
    def feedthrough_outputs(self) -> frozenset[str]:
        """The exported outputs that a slave inside computes when it publishes: those of the
        pairs, and those it computes from the block's own state at ``t`` (a controller's
        force behind a plant), which no block input reaches.  The outer system publishes
        their readers after the block."""
        if self._off:
            return frozenset()
        exports = self.system.exports["output"]
        # each inner slave's set once, not once per export it has
        outs = {s: self.system.slaves[s].feedthrough_outputs
                for s in {s for s, _ in exports.values()}}
        return frozenset(p for p, (s, o) in exports.items() if o in outs[s])

    @property
    def needs_publish(self) -> bool:
        """Whenever a slave inside publishes: an output it computes there is the one at
        ``t`` only after it has (a controller's, even with no block input on its way)."""
        return any(s.needs_publish for s in self.system.slaves.values())

    @property
    def slaves(self) -> list[Slave]:
        """The slaves inside, in the order they were added."""
        return list(self.system.slaves.values())

    # ------------------------------------------------------------------ lifecycle
    def _setup(self, t0: float) -> None:
        for s in self.slaves:
            s.setup(t0)
        for j, (u, i) in enumerate(self._into):  # an input without a value starts where
            if self.u[j] != self.u[j]:            # the slave inside does
                self.u[j] = u[i]
        self._scatter()
        moves = self._stepping.transfers(self.system)
        compile_transfers([tr for n in self.system.order for tr in moves[n]])()
        self._publish_in, self._step_in = self._stepping.plan(self.system, Where())
        self._gather()

    def _publish(self, t: float) -> None:
        self._scatter()
        self._publish_in(t)  # type: ignore[misc]  # planned at set-up
        self._gather()

    def _do_step(self, t: float, h: float) -> None:
        self._scatter()
        self._publish_in(t)  # type: ignore[misc]
        self._step_in(t, h)  # type: ignore[misc]
        self._gather()

    def _terminate(self) -> None:
        terminate_all(self.slaves)
