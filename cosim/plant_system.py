"""A plant made of several FMUs: their instances, connections and initial values read from an
OSP ``OspSystemStructure.xml``, an SSP ``.ssd``/``.ssp`` or a port map's ``[plant]`` section,
run as one slave, :class:`cosim.fmu_system.FMUSystem` (``docs/ports.md``, "A plant of several
FMUs").  This module reads the structures: the instances, their FMUs (an ``.ssp`` unpacked
within bounds), their connections and start values.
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
from typing import Any

from cosim.errors import UserError
from cosim.interrupt import remove_tree
from cosim.lazy import moved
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


#: FMUSystem moved to cosim.fmu_system, still importable from here (PEP 562: no import cycle)
__getattr__ = moved(__name__, {"FMUSystem": "cosim.fmu_system"})

