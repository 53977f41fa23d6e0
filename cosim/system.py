"""A system of slaves and connections, checked when built (after Drake's DiagramBuilder).

``SystemBuilder.connect("a.y", "b.u")`` records a connection; :meth:`SystemBuilder.build`
rejects unknown names, wrong causalities, an input driven twice, an unconnected input without
a start value, unit mismatches and algebraic loops, each with a message naming the variables,
and derives the Gauss–Seidel order from the slaves' direct feedthrough.
"""

from __future__ import annotations

import math
from dataclasses import dataclass, field
from typing import TYPE_CHECKING

from cosim.errors import UnknownNameError, UserError
from cosim.slave import Slave

if TYPE_CHECKING:
    from cosim.algorithms import Algorithm


class WiringError(UserError):
    """A connection or the wiring as a whole is invalid (a user error: a ``ValueError``)."""


class AlgebraicLoopError(WiringError):
    """Connections between direct-feedthrough ports form a cycle."""


@dataclass(frozen=True)
class Connection:
    """``src`` output of one slave drives ``dst`` input of another."""

    src_slave: str
    src: str
    dst_slave: str
    dst: str

    def __str__(self) -> str:
        return f"{self.src_slave}.{self.src} -> {self.dst_slave}.{self.dst}"


def split_signal(signal: str) -> tuple[str, str]:
    """``"slave.variable"`` -> ``("slave", "variable")``; the variable may contain dots."""
    if not isinstance(signal, str) or "." not in signal:
        raise WiringError(f"signal {signal!r} must be written 'slave.variable'")
    slave, var = signal.split(".", 1)
    return slave, var


def _kind(slave: Slave, name: str) -> str:
    """What ``name`` is to ``slave``, for error messages."""
    if name in slave.output_index:
        return "an output"
    if name in slave.input_index:
        return "an input"
    return "a parameter" if name in slave.parameters else "not a variable"


class SystemBuilder:
    """Collects slaves, subsystems, connections and exported ports; :meth:`build` checks
    them.

    A built :class:`System` is a block: :meth:`add` takes it under a name, and its exported
    ports are then addressed as ``"name.port"`` like a slave's (Drake's ``ExportInput`` /
    ``ExportOutput``).  The subsystem is flattened: its slaves and connections join this
    system (slave names stay unique across the whole system)."""

    def __init__(self) -> None:
        self._slaves: dict[str, Slave] = {}
        self._connections: list[Connection] = []
        self._blocks: dict[str, System] = {}
        self._exports: dict[str, dict[str, tuple[str, str]]] = {"input": {}, "output": {}}

    def add(self, item: Slave | System, name: str | None = None) -> Slave | System:
        """Add a slave, or a built system as a block named ``name``; names are unique."""
        if isinstance(item, System):
            return self._add_block(item, name)
        if item.name in self._slaves or item.name in self._blocks:
            raise WiringError(f"a slave named {item.name!r} was already added")
        self._slaves[item.name] = item
        return item

    def _add_block(self, block: System, name: str | None) -> System:
        if not name or "." in name:
            raise WiringError(f"a subsystem needs a name without '.', not {name!r}")
        if name in self._slaves or name in self._blocks:
            raise WiringError(f"a slave or subsystem named {name!r} was already added")
        for s in block.slaves.values():
            if s.name in self._slaves or s.name in self._blocks:
                raise WiringError(f"subsystem {name!r}: its slave {s.name!r} has the name "
                                      "of one already in this system (slave names are unique "
                                      "across subsystems)")
        self._blocks[name] = block
        self._slaves.update(block.slaves)
        self._connections.extend(block.connections)
        return block

    def _resolve(self, signal: str, kind: str) -> tuple[str, str]:
        s, v = split_signal(signal)
        if s in self._blocks:
            ports = self._blocks[s].exports[kind]
            if v not in ports:
                raise WiringError(f"subsystem {s!r} exports no {kind} {v!r} (exported "
                                      f"{kind}s: {', '.join(ports) or 'none'})")
            return ports[v]
        return s, v

    def connect(self, src: str, dst: str) -> None:
        """Connect output ``"slave.output"`` to input ``"slave.input"`` (either may be a
        subsystem's exported port)."""
        s, y = self._resolve(src, "output")
        d, u = self._resolve(dst, "input")
        self._connections.append(Connection(s, y, d, u))

    def export_input(self, name: str, dst: str) -> None:
        """Make ``"slave.input"`` an input ``name`` of the built system."""
        self._export("input", name, dst)

    def export_output(self, name: str, src: str) -> None:
        """Make ``"slave.output"`` an output ``name`` of the built system."""
        self._export("output", name, src)

    def _export(self, kind: str, name: str, signal: str) -> None:
        if name in self._exports[kind]:
            raise WiringError(f"{kind} {name!r} is exported twice")
        self._exports[kind][name] = self._resolve(signal, kind)

    def _slave(self, name: str, conn: Connection) -> Slave:
        if name not in self._slaves:
            raise WiringError(f"connection {conn}: unknown slave {name!r} (slaves: "
                                  f"{', '.join(self._slaves) or 'none'})")
        return self._slaves[name]

    def build(self) -> System:
        """Check the wiring and return the :class:`System`."""
        driven: dict[tuple[str, str], Connection] = {}
        for c in self._connections:
            self._check_connection(c, driven)
            driven[(c.dst_slave, c.dst)] = c
        exported = set(self._exports["input"].values())  # driven from outside, as a block
        for s in self._slaves.values():
            for i, v in enumerate(s.inputs):
                if (s.name, v.name) not in driven and (s.name, v.name) not in exported \
                        and v.start is None and math.isnan(s.u[i]):
                    raise WiringError(f"input {s.name}.{v.name} is not connected and has "
                                          "no start value")
        self._check_exports()
        order = self._order()
        aliases = {f"{n}.{a}": t for n, blk in self._blocks.items()
                   for a, t in blk.aliases.items()}
        aliases |= {f"{n}.{p}": t for n, blk in self._blocks.items()
                    for ports in blk.exports.values() for p, t in ports.items()}
        return System(dict(self._slaves), list(self._connections), order,
                      {k: dict(v) for k, v in self._exports.items()}, aliases)

    def _check_connection(self, c: Connection, driven: dict[tuple[str, str], Connection]
                          ) -> None:
        src, dst = self._slave(c.src_slave, c), self._slave(c.dst_slave, c)
        if c.src not in src.output_index:
            raise WiringError(f"connection {c}: {c.src_slave}.{c.src} is "
                                  f"{_kind(src, c.src)} of {c.src_slave}; outputs: "
                                  f"{', '.join(src.output_index) or 'none'}")
        if c.dst not in dst.input_index:
            raise WiringError(f"connection {c}: {c.dst_slave}.{c.dst} is "
                                  f"{_kind(dst, c.dst)} of {c.dst_slave}; inputs: "
                                  f"{', '.join(dst.input_index) or 'none'}")
        key = (c.dst_slave, c.dst)
        if key in driven:
            raise WiringError(f"input {c.dst_slave}.{c.dst} is driven twice: by "
                                  f"{driven[key].src_slave}.{driven[key].src} and by "
                                  f"{c.src_slave}.{c.src}")
        us, ud = src.variable(c.src).unit, dst.variable(c.dst).unit
        if us and ud and us != ud:
            raise WiringError(f"connection {c}: unit mismatch, {c.src_slave}.{c.src} "
                                  f"is in {us!r} but {c.dst_slave}.{c.dst} expects {ud!r}")

    def _check_exports(self) -> None:
        for kind, ports in self._exports.items():
            for name, (sl, var) in ports.items():
                if sl not in self._slaves:
                    raise WiringError(f"exported {kind} {name!r}: unknown slave {sl!r}")
                index = (self._slaves[sl].input_index if kind == "input"
                         else self._slaves[sl].output_index)
                if var not in index:
                    raise WiringError(f"exported {kind} {name!r}: {sl}.{var} is "
                                          f"{_kind(self._slaves[sl], var)} of {sl}")

    def _order(self) -> list[str]:
        """Topological order over the feedthrough graph; a cycle is an algebraic loop.

        Slave B must publish after slave A when an output of A with direct feedthrough drives
        an input of B with direct feedthrough.
        """
        edges: dict[str, list[Connection]] = {n: [] for n in self._slaves}
        # each slave's sets once, not once per connection: a ship with many targets has
        # hundreds of connections, and a slave that declares pairs makes its sets from them
        sets = {n: (s.feedthrough_inputs, s.feedthrough_outputs)
                for n, s in self._slaves.items()}
        for c in self._connections:
            if c.src in sets[c.src_slave][1] and c.dst in sets[c.dst_slave][0]:
                edges[c.src_slave].append(c)
        order: list[str] = []
        mark: dict[str, int] = {}
        path: list[Connection] = []

        def visit(n: str) -> None:
            mark[n] = 1
            for c in edges[n]:
                m = c.dst_slave
                if mark.get(m) == 1:
                    i = next((k for k, p in enumerate(path) if p.src_slave == m), len(path))
                    cyc = [*path[i:], c]
                    text = " -> ".join(f"{p.src_slave}.{p.src} -> {p.dst_slave}.{p.dst}"
                                       for p in cyc)
                    raise AlgebraicLoopError(
                        f"algebraic loop: {text} (every link has direct feedthrough; break it "
                        "with a slave without feedthrough, or declare an FMU's outputs free "
                        "of feedthrough with feedthrough=False if it has none)")
                if m not in mark:
                    path.append(c)
                    visit(m)
                    path.pop()
            mark[n] = 2
            order.append(n)

        for n in self._slaves:
            if n not in mark:
                visit(n)
        return order[::-1]


@dataclass
class System:
    """A checked system: slaves, connections, the Gauss–Seidel publish order and the ports
    it exports as a block (``exports["input"|"output"][name] = (slave, variable)``)."""

    slaves: dict[str, Slave]
    connections: list[Connection]
    order: list[str]
    exports: dict[str, dict[str, tuple[str, str]]] = field(
        default_factory=lambda: {"input": {}, "output": {}})
    #: ``"block.port"`` of the subsystems it holds -> ``(slave, variable)``
    aliases: dict[str, tuple[str, str]] = field(default_factory=dict)

    def as_slave(self, name: str, stepping: str | Algorithm = "gauss-seidel") -> Slave:
        """This system as one slave ``name`` (a :class:`~cosim.block.Block`): its exported
        ports are the slave's variables, stepped by ``stepping`` inside (docs/master.md)."""
        from cosim.block import Block

        return Block(self, name, stepping)

    def signal(self, signal: str) -> tuple[Slave, str, int]:
        """Resolve ``"slave.variable"`` (or ``"port"``, an exported port) to
        ``(slave, "u"|"y", index)``."""
        if signal in self.aliases:
            signal = ".".join(self.aliases[signal])
        for kind in ("output", "input"):
            if signal in self.exports[kind]:
                signal = ".".join(self.exports[kind][signal])
                break
        s, v = split_signal(signal)
        if s not in self.slaves:
            raise UnknownNameError(f"signal {signal!r}: unknown slave {s!r}")
        sl = self.slaves[s]
        if v in sl.output_index:
            return sl, "y", sl.output_index[v]
        if v in sl.input_index:
            return sl, "u", sl.input_index[v]
        raise UnknownNameError(f"signal {signal!r}: slave {s!r} has no input or output {v!r}")
