"""Writing a study: per case ``<out>/<id>/timeseries.{parquet,csv}`` and ``figures/*.png``
(after the thesis' Ch. 7 figures), then ``<out>/summary.csv`` — each written aside and moved
into place, so an interrupted run never leaves a half-written case behind."""

from __future__ import annotations

import os
import shutil
from collections.abc import Callable, Sequence
from concurrent.futures import BrokenExecutor
from pathlib import Path
from typing import Any

import numpy as np
import pandas as pd

from cosim.files import atomic_write
from cosim.interrupt import deferred
from scenarios.encounters import ENCOUNTER_COLUMNS
from scenarios.figures import PLAIN_TRANSIT, plain_log_ticks, plot_case
from scenarios.outputs import (
    ENCOUNTERS,
    FIGURE_NAMES,
    REPLAY,
    SUMMARY,
    case_geometry,
    claim_run_files,
    read_markers,
    write_case_folder,
    write_encounters_file,
    write_summary_file,
    written_figures,
    written_files,
)
from scenarios.scenario import SUMMARY_ALL, Result

REPORT = "report.html"
FIGURES = FIGURE_NAMES
#: timeseries.csv holds 10 significant digits, what the data resolve (the Parquet file keeps
#: every bit)
CSV_DIGITS = 10


def _significant(a: np.ndarray, n: int = CSV_DIGITS) -> np.ndarray:
    """``a`` rounded to ``n`` significant digits (zeros, NaN and infinities as they are)."""
    a = np.asarray(a, dtype=float)
    with np.errstate(divide="ignore", invalid="ignore", over="ignore"):
        e = np.floor(np.log10(np.abs(a)))
        scale = 10.0 ** (n - 1 - np.where(np.isfinite(e), e, 0.0))
        r = np.round(a * scale) / scale
    return np.where(np.isfinite(a) & (a != 0.0) & np.isfinite(r), r, a)


def write_csv(df: pd.DataFrame, path: Path) -> None:
    """The time series as CSV, ``t`` first, every number at :data:`CSV_DIGITS` significant
    digits, written by Arrow (seven times faster than pandas' formatted writer)."""
    import pyarrow as pa
    import pyarrow.csv as pacsv

    d = df.reset_index()
    cols = {}
    for c in d.columns:
        v = d[c].to_numpy()
        cols[str(c)] = _significant(v) if v.dtype.kind == "f" else v
    pacsv.write_csv(pa.table(cols), str(path),
                    write_options=pacsv.WriteOptions(quoting_style="needed"))


#: what ``--outputs`` can name; a case folder holds the first three, the run the report
OUTPUTS = ("parquet", "csv", "figures", "report")
_FILES = {"parquet": "timeseries.parquet", "csv": "timeseries.csv", "figures": "figures",
          "report": "replay.json"}


def _fill(res: Result, tmp: Path, want: set[str], fmt: str, drawn: Path | None) -> None:
    """The files of ``want`` into the fresh case folder ``tmp``; the figures and the replay
    from ``drawn`` (a worker's folder) where it holds them, else made here."""
    df = res.df
    if res.log:  # what the plant FMUs logged, capped (docs/outputs.md)
        (tmp / "fmu.log").write_text("\n".join(res.log) + "\n", encoding="utf-8")
    if "parquet" in want:
        # units etc. in df.attrs; no dictionary encoding: floats gain nothing, it triples
        # the time
        df.to_parquet(tmp / "timeseries.parquet", index=True, use_dictionary=False)
    if "csv" in want:
        write_csv(df, tmp / "timeseries.csv")
    if "figures" in want:
        if drawn is not None and (drawn / "figures").is_dir():
            os.replace(drawn / "figures", tmp / "figures")
        else:
            plot_case(res, tmp / "figures", fmt)
    if "report" in want and len(df):
        if drawn is not None and (drawn / REPLAY).is_file():
            os.replace(drawn / REPLAY, tmp / REPLAY)
        else:
            write_case_replay(res, tmp)


def write_case(res: Result, out: Path, figures: bool = True,
               done: Callable[[], object] | None = None, fmt: str = "png",
               outputs: Sequence[str] = OUTPUTS, figures_from: Path | None = None) -> Path:
    """Write one case's files into ``out/<id>`` (replacing an older run of it whole, and only
    a folder this project wrote: ``docs/outputs.md``).  Of ``outputs`` (``parquet``, ``csv``,
    ``figures``) only the ones named are written; the others an older run wrote are kept,
    never deleted.  ``figures_from`` is a folder where a worker process drew the case's
    ``figures`` and made its ``replay.json``; what it holds is moved in, the rest made here."""
    out.mkdir(parents=True, exist_ok=True)
    root = out.resolve()
    cols = list(SUMMARY_ALL)
    want = set(outputs) - ({"figures"} if not figures else set())
    old = root / res.scenario.id

    def fill(tmp: Path) -> None:
        _fill(res, tmp, want, fmt, figures_from)
        # what this run does not write stays: the files an older run of ours wrote (its
        # marker's list), nothing else that lies in the folder
        listed = written_files(old)
        kept = [f for f in (_legacy(old) if listed is None else listed)
                if (old / f).is_file() and not (old / f).is_symlink()]
        for kind, name in _FILES.items():
            if kind in want:
                continue
            for f in kept:
                if f == name or f.startswith(name + "/"):
                    (tmp / f).parent.mkdir(parents=True, exist_ok=True)
                    shutil.copy2(old / f, tmp / f)

    sc = res.scenario
    geometry = {"obstacle": list(sc.obstacle) if sc.obstacle is not None else None,
                "radii": {t.name: t.r for t in sc.targets},
                "dims": list(res.ship_dimensions or (100.0, 10.0)),
                "limits": {k: getattr(sc.config.plant, f"{k}_max") for k in ("X", "Y", "N")}}
    return write_case_folder(root, sc.id, {c: res.metrics.get(c) for c in cols}, fill,
                             done, res.encounters, geometry)


def _legacy(old: Path) -> list[str]:
    """What an older version's case folder (no list in its marker) holds of ours."""
    if not old.is_dir() or old.is_symlink():
        return []
    out = [n for n in ("timeseries.parquet", "timeseries.csv", REPLAY) if (old / n).is_file()]
    return out + [f"figures/{p.name}" for p in written_figures(old)]


def write_case_replay(res: Result, folder: Path) -> Path:
    """``folder/replay.json``: the case's replay for ``report.html``
    (:func:`scenarios.htmlreport.replay_item`)."""
    from scenarios.htmlreport import write_replay

    sc = res.scenario
    return write_replay(folder / REPLAY, sc.id, res.df, sc.obstacle,
                        {t.name: t.r for t in sc.targets}, res.ship_dimensions or (100.0, 10.0))


def summary_frame(results: Sequence[Result]) -> pd.DataFrame:
    """One row per case with :data:`SUMMARY_COLUMNS` then :data:`SUMMARY_EXTRA`."""
    cols = list(SUMMARY_ALL)
    return pd.DataFrame([{c: r.metrics.get(c) for c in cols} for r in results], columns=cols)


def write_summary(results: Sequence[Result], out: Path, report: bool = True,
                  pool: Any = None, comparison: bool | None = None,
                  report_pool: Any = None) -> Path:
    """``out/summary.csv`` and ``out/encounters.csv``, rebuilt atomically from the case
    folders present (this run's cases first, in their order), so they describe exactly what
    is on disk; then ``comparison.png`` (``comparison``, default: as ``report``) and, with
    ``report``, ``report.html`` from them (side by side in worker processes when ``pool`` is
    given: the report in ``report_pool`` if that is given too)."""
    out.mkdir(parents=True, exist_ok=True)
    cols = list(SUMMARY_ALL)
    order = [r.scenario.id for r in results]
    root = out.resolve()
    jobs: list[tuple[Callable[[Path], object], Any]] = []
    if report if comparison is None else comparison:
        jobs.append((write_comparison, pool))
    if report:
        jobs.append((write_report_file, report_pool or pool))
    claim_run_files(root, [SUMMARY, ENCOUNTERS, *(
        "comparison.png" if j is write_comparison else REPORT for j, _ in jobs)])
    markers = read_markers(root)  # one read of every marker for both files
    path = write_summary_file(root, cols, order, markers)
    write_encounters_file(root, ENCOUNTER_COLUMNS, order, markers)
    # each job in its worker when it has one (side by side), else here
    futures = [(job, where.submit(job, root) if where is not None else None)
               for job, where in jobs]
    for job, fut in futures:
        if fut is None:
            job(root)
        else:
            try:
                fut.result()
            except BrokenExecutor:  # its worker died (what it wrote is atomic): made here
                job(root)
    return path




def write_comparison(root: Path, fmt: str = "png") -> Path | None:
    """``root/comparison.<fmt>``: every case of ``summary.csv`` as the thesis' feasibility map
    (Ch. 8) in one picture, per force axis: the least clearance of the VS and of the ship
    against the largest force, log scales, with what the ship can deliver drawn (its actuator
    limit where the case sets one, else the order of plain transit)."""
    from matplotlib.figure import Figure  # not pyplot: no backend, nothing to close

    s = pd.read_csv(root / SUMMARY, dtype={"id": str})
    if not len(s):
        return None
    limits: dict[str, list[float]] = {}
    for g in case_geometry(root).values():
        for k, v in (g.get("limits") or {}).items():  # type: ignore[attr-defined]
            limits.setdefault(k, []).append(float(v))
    fig = Figure(figsize=(15, 5.2))
    axs = fig.subplots(1, 3, sharey=True)
    for ax, k, unit in zip(axs, ("X", "Y", "N"), ("N", "N", "N.m")):
        f = s[f"max_abs_tau_{k}"].to_numpy(dtype=float)
        ok = np.isfinite(f) & (f > 0)
        cap = 10.0 * PLAIN_TRANSIT[k]
        lo = PLAIN_TRANSIT[k] / 100.0
        ax.axvspan(lo, cap, color="tab:green", alpha=0.07, lw=0)
        ax.axvline(cap, color="tab:green", lw=1.0, ls="--",
                   label=f"10 x plain transit ({PLAIN_TRANSIT[k]:.0e} {unit})")
        for lim in sorted({float(v) for v in limits.get(k, []) if v > 0}):
            ax.axvline(lim, color="k", lw=1.0, ls=":", label=f"actuator limit {lim:.3g}")
        ax.axhline(0.0, color="tab:red", lw=0.8)
        for who, m, c in (("vs", "o", "tab:blue"), ("os", "^", "tab:orange")):
            y = s[f"min_clearance_{who}"].to_numpy(dtype=float)
            ax.scatter(f[ok], y[ok], marker=m, color=c, s=36, zorder=3,
                       label="VS" if who == "vs" else "ship")
        for i in np.nonzero(ok)[0]:
            ax.annotate(str(s["id"].iloc[i]), (f[i], s["min_clearance_os"].iloc[i]),
                        fontsize=7, xytext=(4, -8), textcoords="offset points")
        ax.set_xscale("log")
        ax.set_xlim(left=lo)
        plain_log_ticks(ax.xaxis)
        ax.set_yscale("symlog", linthresh=1.0)
        plain_log_ticks(ax.yaxis, "g")
        ax.set_xlabel(f"largest |tau_{k}| [{unit}]")
        ax.grid(alpha=0.3, which="major")
        ax.set_title(f"{k}: feasible for the ship = green band, above the red line")
    axs[0].set_ylabel("least clearance [m] (symlog: negative is inside)")
    axs[0].legend(fontsize=8, loc="lower right")
    fig.suptitle(f"{root.name}: clearance against force, every case")
    fig.subplots_adjust(left=0.06, bottom=0.11, right=0.99, top=0.87, wspace=0.06)
    path = root / f"comparison.{fmt}"
    claim_run_files(root, [path.name])  # (listed already when write_summary calls this)
    with deferred():
        atomic_write(path, lambda p: fig.savefig(p, dpi=110, format=fmt))
    return path


def write_report_file(root: Path) -> Path:
    """``root/report.html`` from ``summary.csv`` and the case folders present
    (:mod:`scenarios.htmlreport`), written aside and renamed."""
    from scenarios.htmlreport import write_report

    summary = pd.read_csv(root / SUMMARY, dtype={"id": str})
    geo = case_geometry(root)
    cases = [(cid, root / cid) for cid in summary["id"]]
    g: dict[str, Any] = {}
    for cid, v in geo.items():
        obs, radii, dims = v.get("obstacle"), v.get("radii"), v.get("dims")
        g[cid] = (tuple(obs) if isinstance(obs, list) else None,
                  dict(radii) if isinstance(radii, dict) else {},
                  tuple(dims) if isinstance(dims, list) else (100.0, 10.0))
    claim_run_files(root, [REPORT])  # (listed already when write_summary calls this)
    with deferred():
        return write_report(root, summary, cases, g, root / REPORT)


def format_encounters(results: Sequence[Result]) -> str:
    """The CPA and COLREG verdict of every target as a text table for the terminal."""
    rows = [e for r in results for e in r.encounters]
    df = pd.DataFrame(rows, columns=list(ENCOUNTER_COLUMNS))
    df["colreg_ok"] = df["colreg_ok"].map({True: "ok", False: "FAIL"})
    with pd.option_context("display.max_rows", None, "display.width", 250,
                           "display.float_format", lambda x: f"{x:.1f}"):
        return df[["id", "target", "encounter", "cpa_os", "tcpa_os", "cpa_vs", "side",
                   "colreg_ok"]].to_string(index=False)


def format_summary(results: Sequence[Result]) -> str:
    """The summary as a text table for the terminal."""
    df = summary_frame(results).drop(columns=["error"])
    with pd.option_context("display.max_columns", None, "display.width", 250,
                           "display.float_format", lambda x: f"{x:.4g}"):
        text = df.set_index("id").T.to_string()
    errs = [f"{r.scenario.id}: {r.error}" for r in results if r.error]
    return text + ("\n\nerrors:\n" + "\n".join(errs) if errs else "")
