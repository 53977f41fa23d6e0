"""The output folder of a run (``docs/outputs.md``): every write stays inside ``--out``, never
replaces a file the project did not write, never displaces an input, and is atomic.

A case folder ``<out>/<id>/`` holds a marker ``.shipcosim-case.json`` with the case's summary
row and its rows of ``encounters.csv``; ``summary.csv`` and ``encounters.csv`` are rebuilt from
the markers of the case folders present after every case, so they always describe exactly the
folders that are there, whatever interrupted the run.
"""

from __future__ import annotations

import json
import math
import os
import shutil
import tempfile
from collections.abc import Callable, Iterable, Mapping, Sequence
from pathlib import Path

import pandas as pd

from cosim.errors import OutputError
from cosim.files import atomic_write, umask, writable_dir
from cosim.interrupt import deferred, remove_tree

MARKER = ".shipcosim-case.json"
#: the run's list of the files it writes beside the case folders (``summary.csv``, ...): a
#: file of those names that it does not list is not the run's, and is never replaced
RUN_MARKER = ".shipcosim-run.json"
SUMMARY = "summary.csv"
ENCOUNTERS = "encounters.csv"
#: a case's replay for ``report.html`` (a Bokeh JSON item), beside its time series
REPLAY = "replay.json"
#: what a case folder written before the marker existed holds (recognized as ours)
_LEGACY_FILES = frozenset({"timeseries.parquet", "timeseries.csv", "figures"})
_LEGACY_FIGURES = frozenset({"trajectory", "closeup", "tracking_errors", "forces",
                             "velocities", "yaw_course", "vs_inputs"})
#: the figures a case folder holds (``scenarios.report.FIGURES``): what the report embeds of a
#: folder whose marker has no list of files (written before the marker listed them)
FIGURE_NAMES = ("trajectory", "closeup", "tracking_errors", "forces", "velocities",
                "yaw_course", "vs_inputs", "clearance")


def _mkdtemp(root: Path, prefix: str, suffix: str) -> Path:
    """A fresh hidden folder in ``root`` with the permissions a plain mkdir would give (the
    temporary-file module makes it private)."""
    d = Path(tempfile.mkdtemp(prefix=prefix, suffix=suffix, dir=root))
    os.chmod(d, 0o777 & ~umask())
    return d


def prepare(out: str | os.PathLike[str], ids: Sequence[str],
            inputs: Iterable[str | os.PathLike[str]],
            run_wide: Sequence[str] = (SUMMARY, ENCOUNTERS)) -> Path:
    """Check, before anything runs, that the cases ``ids`` and the files ``run_wide`` beside
    them (``summary.csv``, ``encounters.csv``, ``comparison.png``, ``report.html``) can be
    written into ``out``: ``out`` is (or can be made) a directory, no case folder or run-wide
    file there is something the project did not write, and no input file lies where an output
    goes.  Creates ``out``; returns it resolved."""
    root = writable_dir(out, "--out", OutputError)
    ins = [Path(p).resolve() for p in inputs]
    run_wide = tuple(dict.fromkeys((SUMMARY, ENCOUNTERS, *run_wide)))
    targets = [root / i for i in ids] + [root / n for n in run_wide]
    for t in targets:
        if t.parent != root:  # ids are checked names; this is the last line of defence
            raise OutputError(f"--out {out}: {t} would lie outside the output directory")
        for p in ins:
            if p == t or t in p.parents:
                raise OutputError(f"--out {out}: writing {t.name} there would displace the "
                                  f"input {p}; choose another --out")
    for i in ids:
        f = root / i
        if (f.exists() or f.is_symlink()) and not is_case_folder(f):
            raise OutputError(f"--out {out}: {f} exists and is not a case folder written by "
                              "shipcosim; move it away or choose another --out")
    _check_run_wide(root, out, run_wide)
    return root


def remove_stale(root: Path, ids: Iterable[str], names: Iterable[str]) -> list[str]:
    """What a run killed outright (SIGKILL, the out-of-memory killer, a power cut) left in
    ``root`` while it staged the cases ``ids`` or the files ``names`` beside them, which this
    run writes again: their hidden folders ``.<id>.XXXXXXXX.part``, ``.old`` and ``.figs`` and
    files ``.<name>.XXXXXXXX.part<suffix>``, removed; returns their names.  Called only while
    this run holds ``root`` (no other command can be writing them; docs/outputs.md, One command
    per folder).  A link of such a name is left alone, and so is what another case left."""
    import re

    tag = "[a-z0-9_]{8}"  # what the temporary-file module puts between prefix and suffix
    folders = [re.compile(rf"\.{re.escape(i)}\.{tag}\.(part|old|figs)") for i in ids]
    files = [re.compile(rf"\.{re.escape(n)}\.{tag}\.part{re.escape(Path(n).suffix)}")
             for n in names]
    gone: list[str] = []
    try:
        entries = sorted(root.iterdir())
    except OSError:  # a folder this user may write but not read: nothing to be found
        return gone
    for p in entries:
        if not p.name.startswith(".") or p.is_symlink():
            continue
        if p.is_dir() and any(r.fullmatch(p.name) for r in folders):
            remove_tree(p)
        elif p.is_file() and any(r.fullmatch(p.name) for r in files):
            p.unlink()
        else:
            continue
        gone.append(p.name)
    return gone


def say_removed(gone: Sequence[str], out: object, command: str,
                warn: Callable[[str], None] | None) -> None:
    """``warn`` told once that :func:`remove_stale` removed ``gone`` (if anything) from
    ``--out out``, left by a ``command`` (run, sweep, search) killed outright."""
    if gone and warn is not None:
        more = f" and {len(gone) - 3} more" if len(gone) > 3 else ""
        warn(f"--out {out}: removed what a {command} killed before it could clean up had left "
             f"half-written: {', '.join(gone[:3])}{more}")


def _check_run_wide(root: Path, out: object, names: Iterable[str]) -> None:
    """Each of ``names`` in ``root`` is absent, or a regular file the run wrote; the run's list
    of them is absent or a regular file."""
    m = root / RUN_MARKER
    if m.is_symlink() or (m.exists() and not m.is_file()):
        raise OutputError(f"--out {out}: {m} exists and is not a regular file")
    ours = run_files(root)
    for f in (root / n for n in names):
        if f.is_symlink() or (f.exists() and not f.is_file()):
            raise OutputError(f"--out {out}: {f} exists and is not a regular file")
        if f.exists() and f.name not in ours:
            raise OutputError(f"--out {out}: {f} exists and was not written by shipcosim run "
                              f"(not listed in {RUN_MARKER}); move it away or choose another "
                              "--out")


def run_files(root: Path) -> set[str]:
    """The files beside the case folders of ``root`` that a run wrote: those its marker
    :data:`RUN_MARKER` lists; in a folder an older version wrote (no marker), those present
    if its ``summary.csv`` is a run's (a regular file whose header starts as every version's
    does, ``id,stop_reason,``: a run rewrites it after every case), else none
    (docs/outputs.md)."""
    from cosim.files import read_regular

    try:
        d = json.loads(read_regular(root / RUN_MARKER, 1 << 16))
    except FileNotFoundError:
        d = None
    except (OSError, ValueError, RecursionError):
        return set()
    if d is not None:
        files = d.get("files") if isinstance(d, dict) else None
        return {f for f in files if isinstance(f, str)} if isinstance(files, list) else set()
    try:
        if (root / SUMMARY).is_symlink() or not read_regular(root / SUMMARY).startswith(
                b"id,stop_reason,"):
            return set()
    except OSError:
        return set()
    return {p.name for p in root.iterdir() if p.is_file() and not p.name.startswith(".")}


def claim_run_files(root: Path, names: Iterable[str]) -> None:
    """Add ``names`` to the run's list of its files in ``root`` (:data:`RUN_MARKER`), before
    they are written: a run that stops between the two leaves a name listed that it may not
    have written, never one of its files unlisted."""
    have = run_files(root)
    want = have | set(names)
    if want == have and (root / RUN_MARKER).is_file():
        return
    from scenarios import version

    atomic_write(root / RUN_MARKER, lambda p: p.write_text(json.dumps(
        {"written_by": f"shipcosim {version()}", "files": sorted(want)}) + "\n"))


def is_case_folder(f: Path) -> bool:
    """Whether ``f`` is a case folder this project wrote (a real directory, no symlink, with
    the marker, or holding only what an older version wrote)."""
    if f.is_symlink() or not f.is_dir():
        return False
    if (f / MARKER).is_file():
        return True
    names = {p.name for p in f.iterdir()}
    if not names or not names <= _LEGACY_FILES:
        return False
    fig = f / "figures"
    if fig.exists():
        if fig.is_symlink() or not fig.is_dir():
            return False
        return all(p.suffix == ".png" and p.stem in _LEGACY_FIGURES and p.is_file()
                   and not p.is_symlink() for p in fig.iterdir())
    return True


def write_case_folder(root: Path, case_id: str, summary_row: Mapping[str, object],
                      fill: Callable[[Path], object],
                      done: Callable[[], object] | None = None,
                      encounters: Sequence[Mapping[str, object]] = (),
                      geometry: Mapping[str, object] | None = None) -> Path:
    """Write ``root/<case_id>`` atomically: ``fill(folder)`` writes the files into a fresh
    hidden folder beside it, the marker goes in, then the folder replaces the old one in two
    renames with SIGINT/SIGTERM held back, and ``done()`` (if given) is called before they are
    let through, so a caller's record of what is written cannot lag behind the disk.  Nothing
    is left half-written."""
    final = root / case_id
    if final.parent != root:
        raise OutputError(f"{final}: outside the output directory {root}")
    if (final.exists() or final.is_symlink()) and not is_case_folder(final):
        raise OutputError(f"{final} exists and is not a case folder written by shipcosim")
    try:
        tmp = _mkdtemp(root, f".{case_id}.", ".part")
    except OSError as e:
        raise OutputError(f"{root}: cannot write case {case_id} ({e.strerror})") from None
    old: Path | None = None
    try:
        try:
            fill(tmp)
        except OSError as e:
            raise OutputError(f"{final}: cannot write {e.filename or 'the case'} "
                              f"({e.strerror}); the folder as it was is unchanged, the cases "
                              "before it stay written") from None
        (tmp / MARKER).write_text(json.dumps(
            {"id": case_id, "files": _listing(tmp), "summary": jsonable(summary_row),
             "encounters": [jsonable(e) for e in encounters],
             "geometry": dict(geometry or {})}, indent=1), encoding="utf-8")
        with deferred():
            if final.exists():
                old = _mkdtemp(root, f".{case_id}.", ".old")
                os.replace(final, old / "case")
            os.replace(tmp, final)
            if done is not None:
                done()
            if old is not None:
                shutil.rmtree(old, ignore_errors=True)
    finally:
        remove_tree(tmp)
        if old is not None:
            remove_tree(old)
    return final


def _listing(folder: Path) -> list[str]:
    """The regular files under ``folder`` (relative, ``/``-separated): what a case folder's
    marker records as written by this project."""
    return sorted(p.relative_to(folder).as_posix() for p in folder.rglob("*")
                  if p.is_file() and not p.is_symlink())


def written_files(folder: Path) -> list[str] | None:
    """The files this project wrote into the case folder ``folder``, as its marker lists
    them; ``None`` for a folder whose marker has no list (an older version's)."""
    try:
        data = json.loads((folder / MARKER).read_text(encoding="utf-8"))
    except (OSError, ValueError):
        return None
    files = data.get("files") if isinstance(data, dict) else None
    if not isinstance(files, list) or not all(isinstance(f, str) for f in files):
        return None
    return files


def written_figures(folder: Path) -> list[Path]:
    """The figures this project drew in ``folder/figures`` and that are still there as
    regular files: those its marker lists, or for an older folder the figure names the
    project draws (as PNG, SVG or PDF); never a file someone else left there."""
    fig = folder / "figures"
    if fig.is_symlink() or not fig.is_dir():
        return []
    listed = written_files(folder)
    if listed is None:
        names = [f"figures/{n}{ext}" for n in FIGURE_NAMES for ext in (".png", ".svg", ".pdf")]
    else:
        names = [f for f in listed if f.startswith("figures/") and f.count("/") == 1]
    out = []
    for n in names:
        p = folder / n
        if p.is_file() and not p.is_symlink():
            out.append(p)
    return out


def jsonable(row: Mapping[str, object]) -> dict[str, object]:
    out: dict[str, object] = {}
    for k, v in row.items():
        if isinstance(v, float) and not math.isfinite(v):
            v = None if math.isnan(v) else str(v)
        elif hasattr(v, "item"):
            v = v.item()  # numpy scalars
        out[k] = v
    return out


def from_json(v: object) -> object:
    if v is None:
        return math.nan
    if v in ("inf", "-inf"):
        return float(v)
    return v


Markers = list[tuple[Path, dict[str, object] | None]]


def read_markers(root: Path) -> Markers:
    """Each case folder of ``root`` with its marker's content (``None``: written before the
    marker existed); a damaged marker leaves its folder out.  Read once per rebuild and
    passed to what the markers feed (``summary.csv``, ``encounters.csv``)."""
    out: Markers = []
    for f in sorted(root.iterdir()):
        if f.name.startswith(".") or not is_case_folder(f):
            continue
        m = f / MARKER
        if not m.is_file():
            out.append((f, None))
            continue
        try:
            data = json.loads(m.read_text(encoding="utf-8"))
        except ValueError:
            continue
        if isinstance(data, dict):
            out.append((f, data))
    return out


def _ordered(have: Iterable[str], order: Sequence[str]) -> list[str]:
    """The ids of ``have``: those in ``order`` first, in its order, then the others by id."""
    have = set(have)
    return [i for i in order if i in have] + sorted(i for i in have if i not in order)


def _write_table(path: Path, df: pd.DataFrame, what: str) -> Path:
    """``df`` as CSV at ``path``, atomically and never cut in half by a signal (a few
    milliseconds); an error names the path and says ``what`` is unchanged."""
    try:
        with deferred():
            return atomic_write(path, lambda p: df.to_csv(p, index=False))
    except OSError as e:
        raise OutputError(f"{path}: cannot write ({e.strerror}); {what} as it was is "
                          "unchanged") from None


def case_geometry(root: Path) -> dict[str, dict[str, object]]:
    """Per case folder of ``root``, the geometry its marker keeps for the report (static
    obstacle, targets' radii, the ship's length and beam)."""
    out: dict[str, dict[str, object]] = {}
    for f, data in read_markers(root):
        g = data.get("geometry") if data is not None else None
        if isinstance(g, dict):
            out[f.name] = g
    return out


def write_encounters_file(root: Path, columns: Sequence[str], order: Sequence[str],
                          markers: Markers | None = None) -> Path:
    """Rewrite ``root/encounters.csv`` atomically from the case folders present (``markers``:
    their markers, if already read): one row per (case, target), the cases in ``order``
    first, then any others by id."""
    per: dict[str, list[dict[str, object]]] = {}
    for f, data in read_markers(root) if markers is None else markers:
        rows = data.get("encounters") if data is not None else None
        if isinstance(rows, list):
            per[f.name] = [{k: from_json(v) for k, v in r.items()} for r in rows
                           if isinstance(r, dict)]
    df = pd.DataFrame([{c: r.get(c) for c in columns} for i in _ordered(per, order)
                       for r in per[i]], columns=list(columns))
    return _write_table(root / ENCOUNTERS, df, "the file")


def case_rows(root: Path, markers: Markers | None = None) -> dict[str, dict[str, object]]:
    """The summary rows of the case folders in ``root``, by id: from their markers (if already
    read: ``markers``), or for a folder an older version wrote, from the ``summary.csv``
    beside it."""
    rows: dict[str, dict[str, object]] = {}
    legacy: list[str] = []
    for f, data in read_markers(root) if markers is None else markers:
        if data is None:
            legacy.append(f.name)
            continue
        try:
            rows[f.name] = {k: from_json(v) for k, v in data["summary"].items()}  # type: ignore[attr-defined]
        except (KeyError, TypeError, AttributeError):
            continue  # a damaged marker: the folder is left out of the summary
    s = root / SUMMARY
    if legacy and s.is_file():
        try:
            old = pd.read_csv(s, dtype={"id": str}, keep_default_na=True)
        except (ValueError, OSError, pd.errors.ParserError):
            old = None
        if old is not None and "id" in old:
            for rec in old.to_dict("records"):
                if str(rec["id"]) in legacy:
                    rows[str(rec["id"])] = rec
    return rows


def write_summary_file(root: Path, columns: Sequence[str], order: Sequence[str],
                       markers: Markers | None = None) -> Path:
    """Rewrite ``root/summary.csv`` atomically from the case folders present (``markers``:
    their markers, if already read): the cases in ``order`` first, then any others by id."""
    rows = case_rows(root, markers)
    df = pd.DataFrame([{c: rows[i].get(c) for c in columns} for i in _ordered(rows, order)],
                      columns=columns)
    return _write_table(root / SUMMARY, df, "the summary")


def no_links(label: str, root: Path, names: Iterable[str], folder: str | None,
             error: type[Exception], more: Iterable[Path] = ()) -> None:
    """None of the ``names`` a command writes in ``root`` (nor the paths ``more``) is a
    symbolic link, even a dangling one, and each that exists is of its kind (``folder`` the
    one that is a directory, the others regular files); else ``error`` with one line that
    names it, ``label`` first (``--out sw: …`` , docs/outputs.md)."""
    names = tuple(names)
    for f in (*(root / n for n in names), *more):
        if f.is_symlink():
            raise error(f"{label}: {f} is a symbolic link; shipcosim never writes through one "
                        "(remove it, or choose another --out)")
    for n in names:
        f = root / n
        if f.exists() and (n == folder) != f.is_dir():
            kind = "a directory" if n == folder else "a regular file"
            raise error(f"{label}: {f} exists and is not {kind}")
