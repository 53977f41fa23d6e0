"""A plant of several FMUs as one slave (``docs/ports.md``, "A plant of several FMUs"): the
instances of a :class:`~cosim.plant_system.Structure`.

Its variables are ``instance.variable``: the inputs no connection feeds, and every output.
Within a communication step the instances are visited in the order of their connections
(sources first): each takes its connected inputs from its sources' outputs and, where it has
direct feedthrough, publishes; then every instance steps from ``t`` to ``t + h``.  That is
the master's own scheme (Gauss–Seidel at ``t``, all states advanced with the inputs held),
inside the plant.
"""


from collections.abc import Mapping
from pathlib import Path
from types import SimpleNamespace
from typing import Any

from cosim.errors import UserError
from cosim.fmu import FMUSlave, read_description
from cosim.plant_system import Instance, Structure, StructureError, discard
from cosim.slave import Slave, Variable


class FMUSystem(Slave):
    """The instances of a :class:`Structure` as one slave (module docstring).

    ``start`` adds start values by ``instance.variable``; ``feedthrough = False`` says the
    plant has no direct feedthrough from its inputs to its outputs whatever its FMUs declare
    (the port map's ``[options] feedthrough``)."""

    def __init__(self, structure: Structure, name: str = "plant",
                 start: Mapping[str, float] | None = None,
                 feedthrough: bool | None = None) -> None:
        self.structure = structure
        src = structure.source
        names = [i.name for i in structure.instances]
        for n in names:
            if not n or "." in n or names.count(n) > 1:
                raise StructureError(f"{src}: instance name {n!r} must be unique, non-empty "
                                     "and without '.'")
        self.descriptions: dict[str, Any] = {}
        self.members = [self._member(inst) for inst in structure.instances]
        self._links: list[tuple[int, int, int, int]] = []  # (from member, out, to member, in)
        fed: set[tuple[str, str]] = set()
        for conn in structure.connections:
            self._links.append(self._link(conn, fed))
        self._order = self._visit_order()
        #: per member in visiting order: its index and its connected inputs (input index,
        #: source member's outputs, output index), resolved once for the inner loop
        self._into = [(k, [(bi, self.members[a].y, oi) for a, oi, b, bi in self._links
                           if b == k]) for k in self._order]
        self._free = [(k, m.input_index[v.name]) for k, m in enumerate(self.members)
                      for v in m.inputs if (m.name, v.name) not in fed]
        ins = [Variable(f"{self.members[k].name}.{self.members[k].inputs[i].name}", "input",
                        self.members[k].inputs[i].unit, self.members[k].inputs[i].start)
               for k, i in self._free]
        outs = [Variable(f"{m.name}.{v.name}", "output", v.unit, v.start)
                for m in self.members for v in m.outputs]
        super().__init__(name, ins + outs)
        self._outs = [(k, i) for k, m in enumerate(self.members) for i in range(len(m.outputs))]
        self._ft_override = feedthrough
        self._ft_in, self._ft_out = self._feedthrough()
        self._scratch = structure.scratch
        self.add_start(start or {})

    # -------------------------------------------------------------------- structure
    def _member(self, inst: Instance) -> FMUSlave:
        src = self.structure.source
        try:
            md = read_description(inst.source)
        except UserError as e:
            raise StructureError(f"{src}: instance {inst.name!r}: {e}") from None
        self.descriptions[inst.name] = md
        self._known(inst.name, inst.source, md, inst.start)
        return FMUSlave(inst.source, inst.name, start=inst.start, model_description=md)

    def _known(self, name: str, source: Path, md: Any, values: Mapping[str, float]) -> None:
        by = {v.name for v in md.modelVariables}
        for k in values:
            if k not in by:
                raise StructureError(f"{self.structure.source}: instance {name!r}: FMU "
                                     f"{source.name} has no variable {k!r} to start")

    def add_start(self, values: Mapping[str, float]) -> None:
        """Start values by ``instance.variable`` (the port map's and the scenario's), before
        :meth:`setup`."""
        self._require("created", "add_start")
        by = {m.name: m for m in self.members}
        per: dict[str, dict[str, float]] = {n: {} for n in by}
        for k, v in values.items():
            i, _, var = k.partition(".")
            if i not in by or not var:
                raise StructureError(f"{self.structure.source}: start value {k!r}: write "
                                     "instance.variable with an instance of the plant "
                                     f"({', '.join(by)})")
            per[i][var] = float(v)
        for i, vals in per.items():
            self._known(i, by[i].path, self.descriptions[i], vals)
            by[i].add_start(vals)

    def _link(self, conn: tuple[str, str, str, str], fed: set[tuple[str, str]]
              ) -> tuple[int, int, int, int]:
        """A connection as member and port indices; the output end first, whichever end
        the file wrote first."""
        src = self.structure.source
        a, av, b, bv = conn
        by_inst = {m.name: m for m in self.members}
        for i in (a, b):
            if i not in by_inst:
                raise StructureError(f"{src}: connection {a}.{av} -> {b}.{bv}: no instance "
                                     f"{i!r} (instances: {', '.join(by_inst)})")
        ma, mb = by_inst[a], by_inst[b]
        if av not in ma.output_index and av in ma.input_index and bv in mb.output_index:
            a, av, b, bv, ma, mb = b, bv, a, av, mb, ma
        if av not in ma.output_index:
            raise StructureError(f"{src}: connection {a}.{av} -> {b}.{bv}: {a}.{av} is not a "
                                 f"Real output of {ma.path.name}")
        if bv not in mb.input_index:
            raise StructureError(f"{src}: connection {a}.{av} -> {b}.{bv}: {b}.{bv} is not a "
                                 f"Real input of {mb.path.name}")
        if (b, bv) in fed:
            raise StructureError(f"{src}: {b}.{bv} is connected twice")
        fed.add((b, bv))
        return (self.members.index(ma), ma.output_index[av], self.members.index(mb),
                mb.input_index[bv])

    def _visit_order(self) -> list[int]:
        """Sources before the instances they feed (file order among equals; a cycle keeps
        file order, each instance then reads what its sources held)."""
        n = len(self.members)
        after: dict[int, set[int]] = {k: set() for k in range(n)}
        for a, _, b, _ in self._links:
            if a != b:
                after[b].add(a)
        order: list[int] = []
        done: set[int] = set()
        while len(order) < n:
            ready = [k for k in range(n) if k not in done and after[k] <= done]
            k = ready[0] if ready else min(k for k in range(n) if k not in done)
            order.append(k)
            done.add(k)
        return order

    def _feedthrough(self) -> tuple[frozenset[str], frozenset[str]]:
        """The plant's inputs that reach one of its outputs within the instant (through the
        instances' declared feedthrough and the connections), and those outputs."""
        if self._ft_override is False:
            return frozenset(), frozenset()
        reach_in: set[str] = set()
        reach_out: set[str] = set()
        for k, i in self._free:
            m = self.members[k]
            name = m.inputs[i].name
            if name not in m.feedthrough_inputs:
                continue
            stack, seen = [k], {k}
            while stack:
                j = stack.pop()
                mj = self.members[j]
                for o in mj.feedthrough_outputs:
                    reach_out.add(f"{mj.name}.{o}")
                for a, oi, b, bi in self._links:
                    if (a == j and mj.outputs[oi].name in mj.feedthrough_outputs
                            and self.members[b].inputs[bi].name
                            in self.members[b].feedthrough_inputs and b not in seen):
                        seen.add(b)
                        stack.append(b)
            reach_in.add(f"{m.name}.{name}")
        return frozenset(reach_in), frozenset(reach_out) if reach_in else frozenset()

    @property
    def feedthrough_inputs(self) -> frozenset[str]:
        return self._ft_in

    @property
    def feedthrough_outputs(self) -> frozenset[str]:
        return self._ft_out

    @property
    def needs_publish(self) -> bool:
        return bool(self._ft_out)

    def description(self) -> Any:
        """A model description of the plant as one FMU would have it: its variables named
        ``instance.variable`` (inputs no connection feeds, outputs, parameters), for the port
        map's checks."""
        fed = {(self.members[b].name, self.members[b].inputs[i].name)
               for _, _, b, i in self._links}
        out = []
        for m in self.members:
            md = self.descriptions[m.name]
            for v in md.modelVariables:
                if v.causality == "input" and (m.name, v.name) in fed:
                    continue
                out.append(SimpleNamespace(name=f"{m.name}.{v.name}", causality=v.causality,
                                           type=v.type, unit=v.unit,
                                           declaredType=v.declaredType))
        return SimpleNamespace(modelVariables=out, unitDefinitions=[])

    def declared_units(self) -> dict[str, Any]:
        """Each instance's declared units (its FMU, else its OSP sidecar) by
        ``instance.variable``."""
        from cosim.units import declared_units

        out: dict[str, Any] = {}
        for m in self.members:
            for k, u in declared_units(self.descriptions[m.name], m.path).items():
                out[f"{m.name}.{k}"] = u
        return out

    # -------------------------------------------------------------------- lifecycle
    def _setup(self, t0: float) -> None:
        for m in self.members:
            m.setup(t0)
        self._calls = [m.hot_calls() for m in self.members]
        for j, (k, i) in enumerate(self._free):  # the free inputs start where the FMUs do
            if self.u[j] != self.u[j]:
                self.u[j] = self.members[k].u[i]
        self._propagate(t0, publish=False)
        self._gather()

    def _propagate(self, t: float, publish: bool = True) -> None:
        mem, u = self.members, self.u
        for j, (k, i) in enumerate(self._free):
            mem[k].u[i] = u[j]
        for k, into in self._into:
            uk = mem[k].u
            for bi, ya, oi in into:
                uk[bi] = ya[oi]
            pub = self._calls[k][0]
            if publish and pub is not None:
                pub(t)

    def _gather(self) -> None:
        y, mem = self.y, self.members
        for j, (k, i) in enumerate(self._outs):
            y[j] = mem[k].y[i]

    def _publish(self, t: float) -> None:
        self._propagate(t)
        self._gather()

    def _do_step(self, t: float, h: float) -> None:
        self._propagate(t)
        for k in self._order:
            self._calls[k][1](t, h)
        self._gather()

    def _terminate(self) -> None:
        try:
            for m in self.members:
                m.terminate()
        finally:
            if self._scratch:
                discard(self.structure)
                self._scratch = None

    @property
    def messages(self) -> list[str]:
        """The instances' log messages, each prefixed with its instance."""
        return [f"{m.name}: {x}" for m in self.members for x in m.messages]

    @property
    def dropped(self) -> int:
        """How many log messages the instances did not keep."""
        return sum(m.dropped for m in self.members)
