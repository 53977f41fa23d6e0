"""A plant of several FMUs as one slave (``docs/ports.md``, "A plant of several FMUs"): the
instances of a :class:`~cosim.plant_system.Structure` as a :class:`~cosim.system.System` of
FMU slaves, run as a :class:`~cosim.block.Block` (stepped by the master's own algorithms).

Its variables are ``instance.variable``: the inputs no connection feeds, and every output.
Within a communication step the instances publish in the order of their connections
(sources first, Gauss–Seidel: each takes its connected inputs from its sources' outputs just
before), then every instance steps from ``t`` to ``t + h``.  The structure is checked as any
system is (``SystemBuilder``): an error names the structure file.
"""


from collections.abc import Mapping
from pathlib import Path
from types import SimpleNamespace
from typing import Any

from cosim.block import Block
from cosim.errors import UserError
from cosim.fmu import FMUSlave, read_description
from cosim.plant_system import Instance, Structure, StructureError, discard
from cosim.system import System, SystemBuilder, WiringError


class FMUSystem(Block):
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
        fed: set[tuple[str, str]] = set()
        self._links = [self._link(conn, fed) for conn in structure.connections]
        super().__init__(self._system(fed), name, feedthrough=feedthrough)
        self._scratch = structure.scratch
        self.add_start(start or {})

    def _system(self, fed: set[tuple[str, str]]) -> System:
        """The instances as a system: the connections, the inputs no connection feeds and
        every output exported as ``instance.variable``."""
        b = SystemBuilder()
        for m in self.members:
            b.add(m)
        for a, oi, k, bi in self._links:
            ma, mb = self.members[a], self.members[k]
            b.connect(f"{ma.name}.{ma.outputs[oi].name}", f"{mb.name}.{mb.inputs[bi].name}")
        for m in self.members:
            for v in m.inputs:
                if (m.name, v.name) not in fed:
                    b.export_input(f"{m.name}.{v.name}", f"{m.name}.{v.name}")
        for m in self.members:
            for v in m.outputs:
                b.export_output(f"{m.name}.{v.name}", f"{m.name}.{v.name}")
        try:
            return b.build()
        except WiringError as e:
            raise StructureError(f"{self.structure.source}: {e}") from None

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
    def _terminate(self) -> None:
        try:
            super()._terminate()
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
