"""A plant made of several FMUs: their instances, connections and initial values read from an
OSP ``OspSystemStructure.xml``, an SSP ``.ssd``/``.ssp`` or a port map's ``[plant]`` section,
run as one slave (``docs/ports.md``, "A plant of several FMUs").

Its variables are ``instance.variable``: the inputs no connection feeds, and every output.
Within a communication step the instances are visited in the order of their connections
(sources first): each takes its connected inputs from its sources' outputs and, where it has
direct feedthrough, publishes; then every instance steps from ``t`` to ``t + h``.  That is
the master's own scheme (Gauss–Seidel at ``t``, all states advanced with the inputs held),
inside the plant.
"""

from __future__ import annotations

import atexit
import math
import tempfile
import xml.etree.ElementTree as ET
import zipfile
from collections.abc import Mapping, Sequence
from dataclasses import dataclass, field
from pathlib import Path
from types import SimpleNamespace
from typing import Any

from cosim.errors import UserError
from cosim.fmu import FMUSlave, read_description
from cosim.interrupt import remove_tree
from cosim.slave import Slave, Variable
from cosim.units import osp_sidecar


class StructureError(UserError):
    """A system structure is malformed or does not fit its FMUs; names file and element."""


@dataclass(frozen=True)
class Instance:
    """One FMU instance of a plant: its name, FMU file and start values."""

    name: str
    source: Path
    start: dict[str, float] = field(default_factory=dict)


@dataclass(frozen=True)
class Structure:
    """A plant's instances and its connections ``(from instance, variable, to instance,
    variable)``; ``source`` names where they were read (for messages)."""

    instances: tuple[Instance, ...]
    connections: tuple[tuple[str, str, str, str], ...]
    source: str
    #: a folder the structure unpacked (an ``.ssp``), removed with the plant
    scratch: str | None = None


STRUCTURE_SUFFIXES = (".xml", ".ssd", ".ssp")
#: what an ``.ssp`` archive may unpack (docs/outputs.md, "Archives"): the members the
#: structure needs, at most this many bytes in all, each compressed at most this many times
SSP_MAX_BYTES = 1024**3
SSP_MAX_MEMBERS = 10_000
SSP_MAX_RATIO = 200
#: the largest structure or sidecar file read [bytes]
XML_MAX_BYTES = 64 * 1024**2

#: the folders unpacked .ssp archives live in until their plant is done; every one left
#: when the process ends (an error, a signal) is removed then (:func:`remove_scratch`)
_SCRATCH: set[str] = set()


def remove_scratch() -> None:
    """Remove every folder an ``.ssp`` was unpacked into and is still there (the command
    line calls it on every way out; so does the interpreter's exit)."""
    for d in sorted(_SCRATCH):
        remove_tree(d)
        _SCRATCH.discard(d)


atexit.register(remove_scratch)


def discard(structure: Structure) -> None:
    """Remove what ``structure`` unpacked (an ``.ssp``'s folder), if anything."""
    if structure.scratch:
        remove_tree(structure.scratch)
        _SCRATCH.discard(structure.scratch)


def parse_xml(p: Path, data: bytes | None = None) -> ET.Element:
    """The root element of the XML file ``p`` (or of ``data`` read from it); one
    :class:`StructureError` naming it otherwise (:func:`cosim.files.parse_xml`)."""
    from cosim.files import parse_xml as parse

    return parse(p, StructureError, data, XML_MAX_BYTES)


def is_structure(path: str | Path) -> bool:
    """Whether ``path`` names a system structure (or a folder holding one), not an FMU."""
    p = Path(path)
    if p.suffix.lower() == ".fmu":
        return False
    return p.is_dir() or p.suffix.lower() in STRUCTURE_SUFFIXES


def _tag(el: ET.Element) -> str:
    return el.tag.rsplit("}", 1)[-1]


def _children(el: ET.Element, name: str) -> list[ET.Element]:
    return [c for c in el if _tag(c) == name]


def _value(el: ET.Element, where: str) -> float:
    """The number of an ``<Real value=...>`` (``Integer``, ``Boolean``) element."""
    kind, v = _tag(el), el.get("value")
    if v is None:
        raise StructureError(f"{where}: <{kind}> has no value")
    if kind == "Boolean":
        if v.lower() not in ("true", "false", "1", "0"):
            raise StructureError(f"{where}: Boolean value {v!r} is not true or false")
        return 1.0 if v.lower() in ("true", "1") else 0.0
    if kind not in ("Real", "Integer", "Float64", "Float32", "Int32", "Enumeration"):
        raise StructureError(f"{where}: a <{kind}> initial value is not supported (numbers "
                             "and Booleans only)")
    try:
        x = float(v)
    except ValueError:
        raise StructureError(f"{where}: {kind} value {v!r} is not a number") from None
    if not math.isfinite(x):
        raise StructureError(f"{where}: {kind} value {v!r} is not a finite number")
    return x


def load_structure(path: str | Path, label: str = "system structure") -> Structure:
    """The plant of an ``OspSystemStructure.xml`` (or a folder holding one), an SSP
    ``SystemStructure.ssd`` or an ``.ssp`` archive.  ``label`` starts the messages about the
    path itself (the command line passes its flag, ``--ship``)."""
    p = Path(path)
    if p.is_dir():
        for name in ("OspSystemStructure.xml", "SystemStructure.ssd"):
            if (p / name).is_file():
                return load_structure(p / name, label)
        raise StructureError(f"{label} {p}: a folder without OspSystemStructure.xml or "
                             "SystemStructure.ssd")
    if not p.is_file():
        raise StructureError(f"{label} {p}: " + ("not a regular file" if p.exists()
                                                 else "no such file"))
    if p.suffix.lower() == ".ssp":
        return _load_ssp(p)
    root = parse_xml(p)
    if _tag(root) == "OspSystemStructure":
        return _osp(root, p)
    if _tag(root) == "SystemStructureDescription":
        return _ssd(root, p, None)
    raise StructureError(f"{p}: <{_tag(root)}> is neither an OspSystemStructure nor an SSP "
                         "SystemStructureDescription")


def _osp_simulator(sim: ET.Element, p: Path) -> Instance:
    name, src = sim.get("name"), sim.get("source")
    where = f"{p}: <Simulator name={name!r}>"
    if not name or not src:
        raise StructureError(f"{where}: needs a name and a source")
    start: dict[str, float] = {}
    for iv in (v for vs in _children(sim, "InitialValues") for v in _children(vs, "InitialValue")):
        var = iv.get("variable")
        if not var or len(list(iv)) != 1:
            raise StructureError(f"{where}: an <InitialValue> needs a variable and one value")
        start[var] = _value(list(iv)[0], f"{where} <InitialValue {var!r}>")
    return Instance(name, (p.parent / src).resolve(), start)


def variable_groups(fmu: Path) -> dict[str, list[str]]:
    """The variable groups of an FMU's OSP sidecar ``<stem>_OspModelDescription.xml``: each
    group's name and the ``ref`` of its variables in document order (nested groups
    flattened); empty without a sidecar."""
    side = osp_sidecar(fmu)
    if not side.is_file():
        return {}
    root = parse_xml(side)
    out: dict[str, list[str]] = {}
    for vg in (c for c in root if _tag(c) == "VariableGroups"):
        for el in vg.iter():
            name = el.get("name")
            if name and _tag(el) not in ("Variable", "VariableGroups"):
                out.setdefault(name, [v.get("ref", "") for v in el.iter()
                                      if _tag(v) == "Variable"])
    return out


def _osp_group_connection(c: ET.Element, p: Path, sources: dict[str, Path]
                          ) -> list[tuple[str, str, str, str]]:
    """A ``<VariableGroupConnection>``: the two groups' variables (from the simulators' OSP
    sidecars) connected pairwise, in order."""
    gs = _children(c, "VariableGroup")
    if len(gs) != 2 or any(not g.get("simulator") or not g.get("name") for g in gs):
        raise StructureError(f"{p}: a <VariableGroupConnection> needs two <VariableGroup "
                             "simulator=... name=...>")
    ends = []
    for g in gs:
        sim, name = g.get("simulator", ""), g.get("name", "")
        if sim not in sources:
            raise StructureError(f"{p}: <VariableGroup simulator={sim!r}>: no such simulator")
        groups = variable_groups(sources[sim])
        if name not in groups:
            raise StructureError(f"{p}: <VariableGroup simulator={sim!r} name={name!r}>: "
                                 f"{sources[sim].stem}_OspModelDescription.xml has no group "
                                 f"{name!r} (groups: {', '.join(groups) or 'none'})")
        ends.append((sim, groups[name]))
    (a, va), (b, vb) = ends
    if len(va) != len(vb):
        raise StructureError(f"{p}: <VariableGroupConnection> {a}.{gs[0].get('name')} has "
                             f"{len(va)} variables, {b}.{gs[1].get('name')} {len(vb)}")
    return [(a, x, b, y) for x, y in zip(va, vb)]


def _osp_connection(c: ET.Element, p: Path) -> tuple[str, str, str, str]:
    if _tag(c) != "VariableConnection":
        raise StructureError(f"{p}: <{_tag(c)}> is not supported (connect variables with "
                             "<VariableConnection> or <VariableGroupConnection>)")
    vs = _children(c, "Variable")
    if len(vs) != 2 or any(not v.get("simulator") or not v.get("name") for v in vs):
        raise StructureError(f"{p}: a <VariableConnection> needs two <Variable simulator=... "
                             "name=...>")
    return (vs[0].get("simulator", ""), vs[0].get("name", ""), vs[1].get("simulator", ""),
            vs[1].get("name", ""))


def _osp(root: ET.Element, p: Path) -> Structure:
    insts = [_osp_simulator(sim, p) for sims in _children(root, "Simulators")
             for sim in _children(sims, "Simulator")]
    names = [i.name for i in insts]
    for n in names:
        if names.count(n) > 1:
            raise StructureError(f"{p}: <Simulator name={n!r}> is given twice (simulator "
                                 "names must be unique)")
    sources = {i.name: i.source for i in insts}
    conns: list[tuple[str, str, str, str]] = []
    for c in (c for cs in _children(root, "Connections") for c in cs):
        if _tag(c) == "VariableGroupConnection":
            conns += _osp_group_connection(c, p, sources)
        else:
            conns.append(_osp_connection(c, p))
    return Structure(tuple(insts), tuple(conns), str(p))


def _ssd_component(comp: ET.Element, p: Path, base: Path) -> Instance:
    if _tag(comp) != "Component":
        raise StructureError(f"{p}: <{_tag(comp)}> is not supported (components only)")
    name, src = comp.get("name"), comp.get("source")
    where = f"{p}: <Component name={name!r}>"
    if not name or not src:
        raise StructureError(f"{where}: needs a name and a source")
    start: dict[str, float] = {}
    for pb in (b for bs in _children(comp, "ParameterBindings") for b in bs):
        if pb.get("source"):
            raise StructureError(f"{where}: parameter files (source=) are not supported; give "
                                 "the values inline")
        for par in pb.iter():
            if _tag(par) == "Parameter" and par.get("name") and len(list(par)) == 1:
                start[par.get("name", "")] = _value(list(par)[0],
                                                    f"{where} parameter {par.get('name')}")
    return Instance(name, (base / src).resolve(), start)


def _ssd_connection(c: ET.Element, p: Path) -> tuple[str, str, str, str]:
    a, b = c.get("startElement"), c.get("endElement")
    if not a or not b:
        raise StructureError(f"{p}: a <Connection> to the system's own connector "
                             f"{c.get('startConnector') or c.get('endConnector')!r} is not "
                             "supported: map it in the port map instead")
    return (a, c.get("startConnector", ""), b, c.get("endConnector", ""))


def _ssd(root: ET.Element, p: Path, scratch: str | None, base: Path | None = None
         ) -> Structure:
    """An SSP system structure ``p``; component sources relative to ``base`` (its folder)."""
    systems = _children(root, "System")
    if len(systems) != 1:
        raise StructureError(f"{p}: needs one <System>")
    insts = [_ssd_component(c, p, base or p.parent) for els in _children(systems[0], "Elements")
             for c in els]
    conns = [_ssd_connection(c, p) for cs in _children(systems[0], "Connections")
             for c in _children(cs, "Connection")]
    return Structure(tuple(insts), tuple(conns), str(p), scratch)


def _ssp_members(p: Path, z: zipfile.ZipFile) -> dict[str, zipfile.ZipInfo]:
    """The archive's members by name, within the limits (count, total size, ratio)."""
    infos = z.infolist()
    if len(infos) > SSP_MAX_MEMBERS:
        raise StructureError(f"{p}: the archive has {len(infos)} members (at most "
                             f"{SSP_MAX_MEMBERS})")
    for i in infos:
        if i.file_size > 1024**2 and i.file_size > SSP_MAX_RATIO * max(i.compress_size, 1):
            raise StructureError(f"{p}: member {i.filename!r} unpacks {i.compress_size} bytes "
                                 f"into {i.file_size} (more than {SSP_MAX_RATIO} times): "
                                 "refused as a zip bomb")
    return {i.filename: i for i in infos}


def _load_ssp(p: Path) -> Structure:
    """An ``.ssp``: its ``SystemStructure.ssd`` read from the archive, then only the FMUs its
    components name unpacked (each inside the archive, the total within
    :data:`SSP_MAX_BYTES`) into a scratch folder removed with the plant, or at the latest when
    the process ends."""
    try:
        with zipfile.ZipFile(p) as z:
            members = _ssp_members(p, z)
            if "SystemStructure.ssd" not in members:
                raise StructureError(f"{p}: the archive holds no SystemStructure.ssd")
            info = members["SystemStructure.ssd"]
            if info.file_size > XML_MAX_BYTES:
                raise StructureError(f"{p}: SystemStructure.ssd is {info.file_size} bytes (at "
                                     f"most {XML_MAX_BYTES})")
            ssd = p / "SystemStructure.ssd"
            root = parse_xml(ssd, z.read(info))
            scratch = tempfile.mkdtemp(prefix="shipcosim-ssp-")
            _SCRATCH.add(scratch)
            try:
                s = _ssd(root, ssd, scratch, Path(scratch).resolve())
                _unpack(p, z, members, s, Path(scratch).resolve())
            except BaseException:
                remove_tree(scratch)
                _SCRATCH.discard(scratch)
                raise
    except StructureError:
        raise
    except (zipfile.BadZipFile, zipfile.LargeZipFile, OSError, ValueError,
            NotImplementedError, EOFError) as e:
        raise StructureError(f"{p}: not a readable SSP archive ({e})") from None
    return Structure(s.instances, s.connections, str(p), scratch)


def _unpack(p: Path, z: zipfile.ZipFile, members: dict[str, zipfile.ZipInfo], s: Structure,
            scratch: Path) -> None:
    """Unpack the FMUs the components of ``s`` name (and their OSP sidecars), nothing else."""
    total = 0
    for inst in s.instances:
        try:
            rel = inst.source.relative_to(scratch).as_posix()
        except ValueError:
            rel = None
        if rel is None or rel not in members:
            raise StructureError(f"{p}: <Component name={inst.name!r}>: its source is not a "
                                 "file in the archive")
        side = osp_sidecar(rel).as_posix()
        for name in (rel, side):
            if name not in members or (scratch / name).exists():
                continue
            total += members[name].file_size
            if total > SSP_MAX_BYTES:
                raise StructureError(f"{p}: the components' files unpack to more than "
                                     f"{SSP_MAX_BYTES} bytes")
            z.extract(members[name], scratch)


def from_section(sec: Mapping[str, Any], base: Path, source: str) -> Structure:
    """A port map's ``[plant]`` section: ``instances = { name = "file.fmu", ... }``,
    ``connections = [["a.out", "b.in"], ...]`` and ``[plant.start]`` with ``"a.var" =
    value``; files relative to the port map."""
    known = {"instances", "connections", "start"}
    for k in sec:
        if k not in known:
            raise StructureError(f"{source}: [plant] unknown key {k!r} (keys: "
                                 f"{', '.join(sorted(known))})")
    inst = sec.get("instances")
    if not isinstance(inst, Mapping) or not inst:
        raise StructureError(f"{source}: [plant] needs instances = {{ name = \"file.fmu\", "
                             "... }")
    start = _section_start(sec.get("start") or {}, list(inst), source)
    insts = []
    for k, v in inst.items():
        if not isinstance(v, str):
            raise StructureError(f"{source}: [plant] instances.{k} must be a file name")
        insts.append(Instance(str(k), (base / v).resolve(), start[k]))
    return Structure(tuple(insts), _section_connections(sec.get("connections") or (), source),
                     source)


def _section_start(values: Mapping[str, Any], names: list[str], source: str
                   ) -> dict[str, dict[str, float]]:
    start: dict[str, dict[str, float]] = {k: {} for k in names}
    for k, v in values.items():
        i, _, var = str(k).partition(".")
        if i not in start or not var:
            raise StructureError(f"{source}: [plant.start] {k!r}: write instance.variable "
                                 f"with an instance of [plant] ({', '.join(names)})")
        if isinstance(v, bool) or not isinstance(v, int | float) or not math.isfinite(v):
            raise StructureError(f"{source}: [plant.start] {k!r} = {v!r} is not a finite "
                                 "number")
        start[i][var] = float(v)
    return start


def _section_connections(items: Any, source: str) -> tuple[tuple[str, str, str, str], ...]:
    conns = []
    for c in items:
        if (not isinstance(c, Sequence) or isinstance(c, str) or len(c) != 2
                or not all(isinstance(x, str) and "." in x for x in c)):
            raise StructureError(f"{source}: [plant] connections: {c!r} is not "
                                 "[\"instance.output\", \"instance.input\"]")
        a, _, av = c[0].partition(".")
        b, _, bv = c[1].partition(".")
        conns.append((a, av, b, bv))
    return tuple(conns)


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
                remove_tree(self._scratch)
                _SCRATCH.discard(self._scratch)
                self._scratch = None

    @property
    def messages(self) -> list[str]:
        """The instances' log messages, each prefixed with its instance."""
        return [f"{m.name}: {x}" for m in self.members for x in m.messages]

    @property
    def dropped(self) -> int:
        """How many log messages the instances did not keep."""
        return sum(m.dropped for m in self.members)
