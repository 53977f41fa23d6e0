"""A sweep's output folder (``docs/sweeps.md``, ``docs/outputs.md``): each run's folder and
its ``row.json`` (trusted only when it names its run and parameters), ``sweep.parquet``, the
marker, the definition as written and the heat map; inside ``--out``, never through a
symbolic link, never over a file shipcosim did not write, never over an input."""


from __future__ import annotations

import json
import os
from collections.abc import Callable, Iterable, Sequence
from pathlib import Path
from typing import Any

import numpy as np
import pandas as pd

from cosim.errors import OutputError
from cosim.files import (
    NotRegularFileError,
    atomic_write,
    creatable_dir,
    read_regular,
)
from scenarios import version
from scenarios.config import COLUMNS
from scenarios.outputs import from_json, jsonable, no_links
from scenarios.scenario import (
    SUMMARY_ALL,
)
from scenarios.sweepplan import MAX_JSON, Run, SweepError

SWEEP_TABLE, SWEEP_DEF, RUNS, HEATMAP = "sweep.parquet", "sweep.json", "runs", "heatmap.png"


#: the marker of a folder a sweep wrote (what it wrote there, by name)
SWEEP_MARKER = ".shipcosim-sweep.json"


#: every name a sweep writes in ``--out``
OUR_NAMES = (SWEEP_TABLE, SWEEP_DEF, RUNS, HEATMAP, SWEEP_MARKER)


def _run_dir(root: Path, rid: str) -> Path:
    """``runs/<run_id>`` as a real folder inside ``root`` (never through a link)."""
    base = root / RUNS
    for p in (base, base / rid):
        if p.is_symlink():
            raise OutputError(f"--out {root}: {p} is a symbolic link; shipcosim never writes "
                              "through one (remove it)")
        if p.exists() and not p.is_dir():
            raise OutputError(f"--out {root}: {p} exists and is not a directory")
    (base / rid).mkdir(parents=True, exist_ok=True)
    return base / rid


def write_run(root: Path, run: Run, out: dict[str, Any]) -> None:
    """``runs/<run_id>/timeseries.parquet`` then ``row.json``, each written aside first; the
    row names its run and parameters, so that a resume can tell it belongs there."""
    d = _run_dir(root, run.run_id)
    for name in ("timeseries.parquet", "row.json"):
        f = d / name
        if f.is_symlink() or (f.exists() and not f.is_file()):
            raise OutputError(f"--out {root}: {f} is not a regular file; shipcosim never "
                              "writes through a link or over a folder (remove it)")
    if out["timeseries"] is not None:
        atomic_write(d / "timeseries.parquet", lambda p: p.write_bytes(out["timeseries"]))
    rec = {"run_id": run.run_id, "case": run.scenario.id, "params": dict(run.params),
           "summary": jsonable(out["row"])}
    atomic_write(d / "row.json", lambda p: p.write_text(json.dumps(rec)))


def remove_stale_writes(root: Path, todo: Sequence[Run]) -> list[str]:
    """What a sweep killed outright (SIGKILL, the out-of-memory killer) left half-written in
    ``root``: the hidden ``.<name>.XXXXXXXX.part<suffix>`` files of its own outputs, and of
    ``timeseries.parquet`` and ``row.json`` in the folders of the runs ``todo`` (those not
    written whole, computed again), removed; returns their paths inside ``root``.  Called only
    while this sweep holds ``root`` (docs/outputs.md, One command per folder)."""
    from scenarios.outputs import remove_stale

    gone = remove_stale(root, (), [n for n in OUR_NAMES if n != RUNS])
    if (root / RUNS).is_symlink():  # (refused before the sweep: never followed here either)
        return gone
    for x in todo:
        d = root / RUNS / x.run_id
        if d.is_dir() and not d.is_symlink():
            gone += [f"{RUNS}/{x.run_id}/{n}" for n in
                     remove_stale(d, (), ("timeseries.parquet", "row.json"))]
    return gone


def _row_problem(rec: object, run: Run) -> str | None:
    """Why ``rec`` (a parsed ``row.json``) is not a complete row of ``run``, or ``None``."""
    if not isinstance(rec, dict):
        return f"is a JSON {type(rec).__name__}, not an object"
    if rec.get("run_id") != run.run_id or rec.get("case") != run.scenario.id:
        return (f"names run {rec.get('run_id')!r} of case {rec.get('case')!r}, not run "
                f"{run.run_id} of case {run.scenario.id}")
    if rec.get("params") != dict(run.params):
        return f"has the parameters {rec.get('params')!r}, not {dict(run.params)!r}"
    row = rec.get("summary")
    if not isinstance(row, dict) or row.get("id") != run.scenario.id:
        return "has no summary row of the case"
    return _summary_problem(row)


def _summary_problem(row: dict[str, Any]) -> str | None:
    if not isinstance(row.get("stop_reason"), str):
        return "has no stop_reason"
    for k, v in row.items():
        if k not in SUMMARY_ALL and k != "wall_s":
            return f"has the unknown column {k!r}"
        if v is not None and not isinstance(v, str | int | float):
            return f"column {k}: {v!r} is not a number or a text"
    v = row.get("steps")
    if v is None or isinstance(v, bool) or not isinstance(v, int | float):
        return f"column steps: {v!r} is not a number"
    v = row.get("t_end")  # NaN (None in JSON) in the row of a run that failed to build
    if isinstance(v, bool) or not (v is None or isinstance(v, int | float)):
        return f"column t_end: {v!r} is not a number"
    return None


def runs_on_disk(root: Path, runs: Sequence[Run], warn: Callable[[str], None]
          ) -> dict[str, dict[str, Any]]:
    """The rows of the runs complete on disk, by run id.  A ``row.json`` is trusted only
    when it proves to be its run's complete row (its run id, case and parameters, a summary
    of the right types); anything else there (damaged, another run's, empty, a link or a
    folder) is one line naming the file, exit 2: ``--force`` reruns every run.  A row of an
    older version (a bare summary, no run id) is named in a warning and its run done again."""
    out: dict[str, dict[str, Any]] = {}
    base = root / RUNS
    if not base.is_dir():
        return out
    for r in runs:
        d = base / r.run_id
        if not (d.exists() or d.is_symlink()):
            continue
        _run_dir(root, r.run_id)  # no link, no file in its place
        f = d / "row.json"
        if not (f.exists() or f.is_symlink()):
            continue
        why, rec = read_row(f, r)
        if why == "legacy":
            warn(f"{f} is a row of an older version (no run id): run {r.run_id} of case "
                 f"{r.scenario.id} is done again")
            continue
        if why is not None:
            raise OutputError(f"--out {root}: {f} {why}; it is not the row of run {r.run_id}"
                              f" (case {r.scenario.id}): remove the run's folder, or rerun "
                              "every run with --force")
        out[r.run_id] = {k: from_json(v) for k, v in rec["summary"].items()}
    return out


def read_row(f: Path, r: Run) -> tuple[str | None, Any]:
    """Why ``f`` is not the complete row of ``r`` (``"legacy"``: an older version's), or
    ``None``, with the parsed row."""
    if f.is_symlink():
        return "is a symbolic link", None
    try:
        rec = json.loads(read_regular(f, MAX_JSON).decode("utf-8"))
    except (NotRegularFileError, IsADirectoryError):
        return "is not a regular file", None
    except OSError as e:
        return f"cannot be read ({e.strerror})", None
    except (ValueError, RecursionError) as e:
        return f"is not JSON ({' '.join(str(e).split())[:80]})", None
    if (isinstance(rec, dict) and "run_id" not in rec and rec.get("id") == r.scenario.id
            and isinstance(rec.get("stop_reason"), str)):
        return "legacy", rec
    return _row_problem(rec, r), rec


def sweep_table(runs: Sequence[Run], rows: dict[str, dict[str, Any]], meta: dict[str, str]
           ) -> pd.DataFrame:
    names = sorted({n for r in runs for n, _ in r.params})
    recs = []
    for r in runs:
        if r.run_id not in rows:
            continue
        p = dict(r.params)
        rec: dict[str, Any] = {"run_id": r.run_id, "case": r.scenario.id}
        rec |= {n: float(p[n]) if n in p and _numeric(n) else p.get(n) for n in names}
        rec |= {c: rows[r.run_id].get(c) for c in SUMMARY_ALL
                if c != "id"}
        rec |= {"version": meta["version"], "fmu_sha256": meta.get(r.run_id, "")}
        recs.append(rec)
    return pd.DataFrame(recs)


def _numeric(name: str) -> bool:
    return COLUMNS[name].spec.kind in ("float", "int")


def write_table(root: Path, df: pd.DataFrame) -> None:
    atomic_write(root / SWEEP_TABLE, lambda p: df.to_parquet(p, index=False))


def prepare_out(out: str | Path, inputs: Iterable[str | Path],
                definition: str | Path | None) -> Path:
    """Check before anything runs that the sweep can write into ``out`` (the rules of
    ``docs/outputs.md``): no name it writes there is a link, the folder is a sweep's (its
    marker, or an older version's ``sweep.json``) or holds none of those names, and no input
    lies where an output goes (the ``--from`` definition may be the folder's own
    ``sweep.json``: it is kept as written).  Creates nothing; returns ``out`` resolved."""
    root = creatable_dir(out, "--out", SweepError)
    _no_links(root, out)
    own = is_own_definition(root, definition)
    present = [n for n in OUR_NAMES if (root / n).exists() and not (own and n == SWEEP_DEF)]
    if present and not _ours(root):
        raise OutputError(f"--out {out}: {root / present[0]} exists and was not written by a "
                          "shipcosim sweep (no .shipcosim-sweep.json); move it away or choose "
                          "another --out")
    for p in inputs:
        q = Path(p).resolve()
        for n in OUR_NAMES:
            t = root / n
            if q == t or t in q.parents:
                if own and q == root / SWEEP_DEF:
                    continue
                raise OutputError(f"--out {out}: writing {n} there would displace the input "
                                  f"{q}; choose another --out")
    return root


def is_own_definition(root: Path, definition: str | Path | None) -> bool:
    """Whether the ``--from`` definition is the output folder's own ``sweep.json`` (kept as
    written, never rewritten)."""
    return definition is not None and Path(definition).resolve() == root / SWEEP_DEF


def _no_links(root: Path, out: str | Path) -> None:
    """No name a sweep writes in ``root`` (``runs/`` and each run's folder and files
    included) is a symbolic link, and each is of its kind."""
    runs: list[Path] = []
    if (root / RUNS).is_dir() and not (root / RUNS).is_symlink():
        runs = [f for d in (root / RUNS).iterdir()
                for f in (d, d / "row.json", d / "timeseries.parquet")]
    no_links(f"--out {out}", root, OUR_NAMES, RUNS, OutputError, runs)


def _ours(root: Path) -> bool:
    """Whether ``root`` holds a sweep's outputs: its marker, or (an older version's) a
    ``sweep.json`` that is a sweep definition with the version that wrote it."""
    if (root / SWEEP_MARKER).is_file():
        return True
    try:
        d = json.loads(read_regular(root / SWEEP_DEF, MAX_JSON))
    except (OSError, ValueError, RecursionError):
        return False
    return isinstance(d, dict) and "version" in d and "grid" in d and "scenarios" in d


def write_marker(root: Path) -> None:
    atomic_write(root / SWEEP_MARKER, lambda p: p.write_text(json.dumps(
        {"written_by": f"shipcosim {version()}", "files": list(OUR_NAMES[:-1])})))


def _rel(p: str | Path | None, root: Path) -> str | None:
    """``p`` as the definition stores it: relative to the folder of ``sweep.json``, so that
    the folder can be read back with ``--from`` from anywhere."""
    if p is None:
        return None
    return os.path.relpath(Path(p).resolve(), root)


def write_definition(root: Path, path: str | Path, cases: Iterable[str] | None,
                      grid: dict[str, list[str]], rand: dict[str, tuple[float, float]],
                      samples: int, seed: int, ship: str | Path | None,
                      ports: str | Path | None) -> None:
    d = {"scenarios": _rel(path, root), "cases": list(cases or []), "grid": grid,
         "random": {k: list(v) for k, v in rand.items()}, "samples": samples, "seed": seed,
         "ship": _rel(ship, root), "ports": _rel(ports, root), "version": version()}
    atomic_write(root / SWEEP_DEF, lambda p: p.write_text(json.dumps(d, indent=1)))


def write_heatmap(table: pd.DataFrame, axes: list[str], root: Path) -> None:
    """``heatmap.png``: min ship clearance and max |tau_N| over the two grid axes (first case
    of the sweep), the feasibility map of docs/equations.md §8."""
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    df = table[table["case"] == table["case"].iloc[0]]
    a, b = axes
    fig, axs = plt.subplots(1, 2, figsize=(11, 4.5))
    for ax, col, label in ((axs[0], "min_clearance_os", "min ship clearance [m]"),
                           (axs[1], "max_abs_tau_N", "max |tau_N| [N·m]")):
        piv = df.pivot_table(index=b, columns=a, values=col, aggfunc="first", dropna=False)
        vals = piv.to_numpy(dtype=float)
        im = ax.imshow(vals, origin="lower", aspect="auto",
                       cmap="RdYlGn" if col.startswith("min") else "viridis",
                       **_colour_range(vals))
        ax.set_xticks(range(len(piv.columns)), [f"{v:g}" for v in piv.columns])
        ax.set_yticks(range(len(piv.index)), [f"{v:g}" for v in piv.index])
        ax.set_xlabel(a)
        ax.set_ylabel(b)
        for (i, j), v in np.ndenumerate(vals):
            ax.text(j, i, f"{v:.3g}", ha="center", va="center", fontsize=7)
        fig.colorbar(im, ax=ax, label=label)
        ax.set_title(f"case {df['case'].iloc[0]}: {label}")
    fig.tight_layout()
    atomic_write(root / "heatmap.png", lambda p: fig.savefig(p, dpi=110))
    plt.close(fig)


def _colour_range(values: np.ndarray) -> dict[str, float]:
    """``vmin``/``vmax`` for a heat map with no finite value (every run failed) or whose
    finite values are all one number (a metric the swept parameters do not change): a range
    around it, where matplotlib would warn of a singular one; otherwise matplotlib's own
    (nothing given)."""
    finite = values[np.isfinite(values)]
    if not finite.size:
        return {"vmin": 0.0, "vmax": 1.0}
    if finite.min() != finite.max():
        return {}
    v = float(finite[0])
    half = max(abs(v) * 1e-3, 1e-9)
    return {"vmin": v - half, "vmax": v + half}
