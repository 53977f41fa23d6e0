"""Writing a study: per case ``<out>/<id>/timeseries.{parquet,csv}`` and ``figures/*.png``
(after the thesis' Ch. 7 figures), then ``<out>/summary.csv`` — each written aside and moved
into place, so an interrupted run never leaves a half-written case behind."""

from __future__ import annotations

import math
import os
import shutil
import textwrap
from collections.abc import Callable, Collection, Sequence
from dataclasses import replace as _replace
from pathlib import Path
from typing import Any

import numpy as np
import pandas as pd

from cosim.files import atomic_write
from cosim.interrupt import deferred
from scenarios.encounters import ENCOUNTER_COLUMNS
from scenarios.outputs import (
    FIGURE_NAMES,
    REPLAY,
    SUMMARY,
    case_geometry,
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
TIME_MARK = 100.0  #: s: a dot on every track every this often ...
TIME_LABEL = 500.0  #: ... and a label every this often
_TARGET_COLOURS = ("tab:green", "tab:purple", "tab:brown", "tab:pink", "tab:olive", "tab:cyan")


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
    markers = read_markers(root)  # one read of every marker for both files
    path = write_summary_file(root, cols, order, markers)
    write_encounters_file(root, ENCOUNTER_COLUMNS, order, markers)
    jobs: list[tuple[Callable[[Path], object], Any]] = []
    if report if comparison is None else comparison:
        jobs.append((write_comparison, pool))
    if report:
        jobs.append((write_report_file, report_pool or pool))
    # each job in its worker when it has one (side by side), else here
    futures = [(job, where.submit(job, root) if where is not None else None)
               for job, where in jobs]
    for job, fut in futures:
        if fut is None:
            job(root)
        else:
            fut.result()
    return path


def _plain_log_ticks(axis: Any, fmt: str = ".0e") -> None:
    """Log-axis labels as plain text (``1e+05``; ``fmt`` another format) and no minor labels:
    matplotlib's default typesets each as mathtext, which took a third of the figures'
    time."""
    from matplotlib.ticker import FuncFormatter, NullFormatter

    axis.set_major_formatter(FuncFormatter(lambda v, _: format(v, fmt)))
    axis.set_minor_formatter(NullFormatter())


#: the order of the forces of plain transit for the thesis ship (Ch. 8: 1e5 N, 1e7 N.m);
#: "feasible for the ship" is drawn up to ten times it where no actuator limit is set
PLAIN_TRANSIT = {"X": 1e5, "Y": 1e5, "N": 1e7}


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
        _plain_log_ticks(ax.xaxis)
        ax.set_yscale("symlog", linthresh=1.0)
        _plain_log_ticks(ax.yaxis, "g")
        ax.set_xlabel(f"largest |tau_{k}| [{unit}]")
        ax.grid(alpha=0.3, which="major")
        ax.set_title(f"{k}: feasible for the ship = green band, above the red line")
    axs[0].set_ylabel("least clearance [m] (symlog: negative is inside)")
    axs[0].legend(fontsize=8, loc="lower right")
    fig.suptitle(f"{root.name}: clearance against force, every case")
    fig.subplots_adjust(left=0.06, bottom=0.11, right=0.99, top=0.87, wspace=0.06)
    path = root / f"comparison.{fmt}"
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


# ================================================================================ figures
def _ship(ax, x: float, y: float, psi: float, L: float, color: str, b: float | None = None,
          label: str | None = None) -> None:
    """A ship outline (bow at +L/2, beam ``b``, default L/10) at north ``x``, east ``y``;
    plotted east right, north up."""
    b = L / 10.0 if b is None else b
    body = np.array([[L / 2, 0], [L / 4, b / 2], [-L / 2, b / 2], [-L / 2, -b / 2],
                     [L / 4, -b / 2], [L / 2, 0]])
    c, s = math.cos(psi), math.sin(psi)
    n = x + c * body[:, 0] - s * body[:, 1]
    e = y + s * body[:, 0] + c * body[:, 1]
    ax.fill(e, n, facecolor="none", edgecolor=color, linewidth=0.8, label=label)


def _obstacles(ax, res: Result) -> None:
    from matplotlib.patches import Circle

    sc = res.scenario
    if sc.obstacle is not None:
        ox, oy, r = sc.obstacle
        ax.add_patch(Circle((oy, ox), r, facecolor="0.85", edgecolor="k", label="obstacle r_s"))
    for x, y, rm, l in res.circles:  # the VS's own geometry, not re-derived here
        ax.add_patch(Circle((y, x), rm, facecolor="none", edgecolor="tab:red",
                            linestyle="--" if l > 0 else ":",
                            label=f"modified obstacle l = {l:+d}"))


#: the figures' resolution (an 8 x 5 in panel is then 640 x 400 pixels: more than the report
#: shows, at most 600 pixels wide)
DPI = 80
#: a figure's line holds at most about this many points (with every column's extremes): two
#: per pixel of the widest panel, more than a page resolves
FIGURE_POINTS = 1500


def thin(df: pd.DataFrame) -> pd.DataFrame:
    """Every k-th row so that about :data:`FIGURE_POINTS` remain, plus the first and last
    rows and the rows of every column's least and largest value (no extreme is lost)."""
    n = len(df)
    if n <= FIGURE_POINTS:
        return df
    keep = np.zeros(n, dtype=bool)
    keep[:: max(1, n // FIGURE_POINTS)] = True
    keep[-1] = True
    num = df.select_dtypes("number").to_numpy()
    with np.errstate(invalid="ignore"):
        finite = np.where(np.isfinite(num), num, np.nan)
        ok = ~np.all(np.isnan(finite), axis=0)
        if ok.any():
            keep[np.nanargmin(finite[:, ok], axis=0)] = True
            keep[np.nanargmax(finite[:, ok], axis=0)] = True
    return df.iloc[np.nonzero(keep)[0]]


#: the figures made in this process, reused case after case (:meth:`_Figures.subplots`)
_DRAWN: dict[tuple[object, ...], tuple[Any, Any]] = {}


def _clear(ax: Any) -> None:
    """``ax`` as :func:`matplotlib.pyplot.subplots` made it: no artists, legend, titles or
    labels; linear scales with their default ticks; automatic limits; the colour cycle from
    its start."""
    for a in [*ax.lines, *ax.collections, *ax.patches, *ax.texts, *ax.images]:
        a.remove()
    if ax.get_legend() is not None:
        ax.get_legend().remove()
    for loc in ("left", "center", "right"):
        ax.set_title("", loc=loc)
    ax.set_xlabel("")
    ax.set_ylabel("")
    ax.set_xscale("linear")
    ax.set_yscale("linear")
    ax.set_aspect("auto", adjustable="box")
    ax.set_prop_cycle(None)
    ax.relim()
    ax.set_autoscale_on(True)
    ax.grid(False)


class _Figures:
    """Saves one case's figures into a folder, in order."""

    def __init__(self, res: Result, folder: Path, fmt: str = "png") -> None:
        self.res, self.folder = res, folder
        self.full, self.sc = res.df, res.scenario
        self.df = thin(res.df)  # what a line of a figure shows (the extremes kept)
        self.t = self.df.index.to_numpy()
        self.paths: list[Path] = []
        self.length, self.beam = res.ship_dimensions or (100.0, 10.0)
        self.fmt = fmt

    def save(self, fig, name: str, margins: tuple[float, float, float, float] | None = None
             ) -> None:
        """Save and close ``fig``.  Fixed margins (left, bottom, right, top) instead of
        ``tight_layout``, which draws every figure twice; PNGs with light compression: the two
        took two thirds of the writing time."""
        left, bottom, right, top = margins or (0.13, 0.08, 0.97, 0.93)
        fig.subplots_adjust(left=left, bottom=bottom, right=right, top=top, hspace=0.28)
        p = self.folder / f"{name}.{self.fmt}"
        kw = {"pil_kwargs": {"compress_level": 1}} if self.fmt == "png" else {}
        fig.savefig(p, dpi=DPI, format=self.fmt, **kw)
        self.paths.append(p)

    def subplots(self, name: str, rows: int, size: tuple[float, float]) -> tuple[Any, Any]:
        """The figure ``name`` with ``rows`` panels sharing the time axis (0: one plot, its
        axes returned alone), made once per process and cleared for each case: a figure
        reused costs a third less to draw than a new one (its ticks and text exist)."""
        key = (name, rows, size, self.fmt)
        hit = _DRAWN.get(key)
        if hit is None:
            from matplotlib.figure import Figure  # not pyplot's: kept, never closed

            fig = Figure(figsize=size)
            axs = fig.subplots(max(rows, 1), 1, sharex=rows > 0)
            _DRAWN[key] = hit = (fig, axs)
            return hit
        for ax in hit[0].axes:
            _clear(ax)
        return hit

    def finish(self, fig, axs, name: str, title: str, xlabel: str = "t [s]",
               legend: bool = True, legend_on: tuple[int, ...] | None = None) -> None:
        """Legends (on the panels ``legend_on``, default all: once where the panels repeat
        their entries), grids, labels and the title; then save."""
        for j, a in enumerate(axs):
            if legend and (legend_on is None or j in legend_on or j - len(axs) in legend_on):
                a.legend(fontsize=8, loc="upper right")  # "best" searches: a tenth of the time
            a.grid(alpha=0.3)
        axs[-1].set_xlabel(xlabel)
        axs[0].set_title(f"{self.sc.id}: {title}")
        self.save(fig, name)

    def _marks(self, ax, x: str, y: str, colour: str, label: bool) -> None:
        """A dot every 100 s on a track (a label every 500 s): who was where when."""
        t = self.t
        every = np.nonzero(np.diff(np.floor(t / TIME_MARK + 1e-9), prepend=-1.0) > 0)[0]
        ax.plot(self.df[y].to_numpy()[every], self.df[x].to_numpy()[every], ".",
                color=colour, ms=3)
        if label:
            for k in every:
                tk = t[k]
                if abs(tk / TIME_LABEL - round(tk / TIME_LABEL)) < 1e-6:
                    ax.annotate(f"{tk:.0f}", (self.df[y].iloc[k], self.df[x].iloc[k]),
                                fontsize=6, color=colour, xytext=(3, 3),
                                textcoords="offset points")

    def targets(self, ax) -> None:
        """Every target's track with its circle at the own ship's CPA, and the CPA line."""
        from matplotlib.patches import Circle

        df = self.df
        cpa = {e["target"]: e for e in self.res.encounters}
        for i, tg in enumerate(self.sc.targets):
            c = _TARGET_COLOURS[i % len(_TARGET_COLOURS)]
            x, y = f"tgt_{tg.name}_x", f"tgt_{tg.name}_y"
            ax.plot(df[y], df[x], color=c, lw=1.0, label=f"target {tg.name}")
            self._marks(ax, x, y, c, True)
            e = cpa.get(tg.name)
            if e is None:
                continue
            k = min(int(np.searchsorted(self.t, float(e["tcpa_os"]))), len(df) - 1)  # type: ignore[arg-type]
            tx, ty = df[x].iloc[k], df[y].iloc[k]
            ax.add_patch(Circle((ty, tx), tg.r, facecolor="none", edgecolor=c, lw=0.8))
            ax.plot([ty, df["os_y"].iloc[k]], [tx, df["os_x"].iloc[k]], color=c, lw=0.8,
                    ls=":", marker="x", ms=5)

    def trajectory(self, ax, zoom: bool) -> None:
        df, sc = self.df, self.sc
        _obstacles(ax, self.res)
        ax.plot(df["vs_y"], df["vs_x"], "tab:blue", lw=1.2, label="VS q")
        ax.plot(df["os_y"], df["os_x"], "tab:orange", lw=1.0, ls="--", label="OS p")
        outlines = np.linspace(0, len(df) - 1, 12 if not zoom else 10).astype(int)
        for j, k in enumerate(outlines):
            _ship(ax, df["os_x"].iloc[k], df["os_y"].iloc[k], df["os_psi"].iloc[k],
                  self.length, "tab:orange", self.beam,
                  f"ship {self.length:g} x {self.beam:g} m" if j == 0 else None)
        # where the VS and the ship were at the same instants, and which way they went
        self._marks(ax, "os_x", "os_y", "tab:orange", True)
        self._marks(ax, "vs_x", "vs_y", "tab:blue", False)
        self._travel(ax)
        if sc.targets:
            self.targets(ax)
        if zoom:
            self._least(ax)
        ax.set_xlabel("East y [m]")
        ax.set_ylabel("North x [m]")
        ax.set_aspect("equal", adjustable="box" if zoom else "datalim")
        if zoom:
            cx, cy, r = self._focus()
            ax.set_xlim(cy - 3 * r, cy + 3 * r)
            ax.set_ylim(cx - 3 * r, cx + 3 * r)
        ax.legend(loc="best", fontsize=8)
        ax.grid(alpha=0.3)

    def _travel(self, ax) -> None:
        """Start and goal, the direction of travel, and the current."""
        sc, df = self.sc, self.df
        ax.plot([sc.start[1]], [sc.start[0]], "k^", ms=7, label="start")
        ax.plot([sc.end[1]], [sc.end[0]], "k*", ms=10, label="goal")
        for k in np.linspace(0, len(df) - 1, 6).astype(int)[1:-1]:
            x, y = df["vs_x"].iloc[k], df["vs_y"].iloc[k]
            dx, dy = df["vs_x_dot"].iloc[k], df["vs_y_dot"].iloc[k]
            sp = math.hypot(dx, dy)
            if sp > 0:
                ax.annotate("", (y + 60 * dy / sp, x + 60 * dx / sp), (y, x),
                            arrowprops={"arrowstyle": "->", "color": "tab:blue"})
        pl = sc.config.plant
        if "ship_fmu" not in sc.opts and pl.current_speed > 0:
            b = pl.current_direction
            ax.annotate(f"current {pl.current_speed:g} m/s", xy=(0.93, 0.06),
                        xytext=(0.93 - 0.08 * math.sin(b), 0.06 - 0.08 * math.cos(b)),
                        xycoords="axes fraction", textcoords="axes fraction", fontsize=7,
                        ha="right", arrowprops={"arrowstyle": "->", "color": "tab:cyan"})

    def _least(self, ax) -> None:
        """The least clearance of the VS and of the ship, written where it happened."""
        df = self.full
        for who, c in (("vs", "tab:blue"), ("os", "tab:orange")):
            k = int(np.argmin(df[f"{who}_clearance"].to_numpy()))
            v = float(df[f"{who}_clearance"].iloc[k])
            x, y = df[f"{who}_x"].iloc[k], df[f"{who}_y"].iloc[k]
            ax.plot([y], [x], "o", color=c, ms=5)
            ax.annotate(f"least {'VS' if who == 'vs' else 'ship'} clearance {v:.2f} m\n"
                        f"at t = {df.index[k]:.0f} s", (y, x), fontsize=8, color=c,
                        xytext=(8, -14 if who == "vs" else 8), textcoords="offset points")

    def _focus(self) -> tuple[float, float, float]:
        """Where the close-up looks: the static obstacle, else the own ship at its closest
        approach to any target."""
        if self.sc.obstacle is not None:
            return self.sc.obstacle
        e = min(self.res.encounters, key=lambda e: float(e["cpa_os"]))  # type: ignore[arg-type]
        k = min(int(np.searchsorted(self.t, float(e["tcpa_os"]))), len(self.df) - 1)  # type: ignore[arg-type]
        r = max(t.r for t in self.sc.targets)
        return float(self.df["os_x"].iloc[k]), float(self.df["os_y"].iloc[k]), 1.5 * r

    def clearance(self) -> None:
        """The clearance of the VS and of the own ship to each obstacle and target over time;
        the QP's infeasible steps shaded."""
        t, df, sc = self.t, self.df, self.sc
        fig, axs = self.subplots("clearance", 2, (8, 5.5))
        for a, who in zip(axs, ("vs", "os")):
            if sc.obstacle is not None:
                ox, oy, r = sc.obstacle
                a.plot(t, np.hypot(df[f"{who}_x"] - ox, df[f"{who}_y"] - oy) - r, color="k",
                       label="obstacle")
            for i, tg in enumerate(sc.targets):
                a.plot(t, df[f"clearance_{who}_{tg.name}"],
                       color=_TARGET_COLOURS[i % len(_TARGET_COLOURS)], label=tg.name)
            a.axhline(0.0, color="tab:red", lw=0.8)
            a.set_ylabel(f"{who.upper()} clearance [m]")
            bad = df["qp_infeasible"].to_numpy() != 0
            if bad.any():
                a.fill_between(t, 0, 1, where=bad, transform=a.get_xaxis_transform(),
                               color="tab:red", alpha=0.15, step="post", lw=0)
        self.finish(fig, axs, "clearance", "clearance to each obstacle and target",
                    "t [s]  (red band: QP infeasible)", legend_on=(0,))

    def panels(self, name: str, title: str, cols: tuple[str, ...],
               labels: tuple[str, ...]) -> None:
        fig, axs = self.subplots(name, len(cols), (8, 2.4 * len(cols) + 0.5))
        for a, c, lab in zip(axs, cols, labels):
            a.plot(self.t, self.df[c])
            a.set_ylabel(lab)
        self.finish(fig, axs, name, title, legend=False)

    def forces(self) -> None:
        """|tau| per axis on a log scale, with the order of plain transit and any actuator
        limit drawn: whether the ship can deliver it reads off the plot (Ch. 8)."""
        t, df, pl = self.t, self.df, self.sc.config.plant
        fig, axs = self.subplots("forces", 3, (8, 7.7))
        for a, k, unit in zip(axs, ("X", "Y", "N"), ("N", "N", "N·m")):
            a.semilogy(t, np.maximum(df[f"tau_{k}"].abs(), 1e-3), label=f"|{k}| requested")
            if f"tau_{k}_applied" in df and getattr(pl, f"{k}_max") > 0:
                a.semilogy(t, np.maximum(df[f"tau_{k}_applied"].abs(), 1e-3), ls="--",
                           label=f"|{k}| applied")
                a.axhline(getattr(pl, f"{k}_max"), color="k", ls=":", label="actuator limit")
            a.axhline(PLAIN_TRANSIT[k], color="tab:green", ls="--", lw=0.8,
                      label="plain transit")
            a.set_ylabel(f"|{k}| [{unit}]")
            _plain_log_ticks(a.yaxis)
        self.finish(fig, axs, "forces", "OS control forces (log scale)")

    def velocities(self) -> None:
        t, df = self.t, self.df
        fig, axs = self.subplots("velocities", 2, (8, 5))
        axs[0].plot(t, df["os_u"], label="u")
        axs[0].axhline(self.sc.config.vs.u_d, color="k", ls=":", label="u_d")
        axs[0].set_ylabel("surge u [m/s]")
        axs[1].plot(t, df["os_v"], label="v")
        axs[1].set_ylabel("sway v [m/s]")
        self.finish(fig, axs, "velocities", "OS velocities")

    def yaw_course(self) -> None:
        t, df = self.t, self.df
        fig, axs = self.subplots("yaw_course", 2, (8, 5))
        axs[0].plot(t, np.degrees(np.unwrap(df["os_psi"])), label="heading psi")
        c, s_ = np.cos(df["os_psi"]), np.sin(df["os_psi"])
        chi = np.arctan2(s_ * df["os_u"] + c * df["os_v"], c * df["os_u"] - s_ * df["os_v"])
        axs[0].plot(t, np.degrees(np.unwrap(chi)), label="course chi (over ground)")
        axs[0].plot(t, np.degrees(np.unwrap(df["chi_d"])), ls="--", label="desired course chi_d")
        axs[0].set_ylabel("[deg]")
        axs[1].plot(t, np.degrees(df["os_r"]), label="r")
        axs[1].plot(t, np.degrees(df["chi_d_dot"]), ls="--", label="chi_d_dot")
        axs[1].set_ylabel("[deg/s]")
        self.finish(fig, axs, "yaw_course", "heading, course (the gap is the crab angle) and "
                    "desired course")

    def vs_inputs(self) -> None:
        t, df, sc = self.t, self.df, self.sc
        units = {"particle": ("U1 = xi1_dot [m/s]", "U2 = xi2_dot [m/s]"),
                 "unicycle": ("omega [rad/s]", ""),
                 "variable_speed_unicycle": ("omega [rad/s]", "u_dot [m/s2]"),
                 "potential": ("x_dot [m/s]", "y_dot [m/s]")}[sc.vessel]
        two = bool(units[1]) and (df["vs_U2"].abs().max() > 0 or df["vs_V2"].abs().max() > 0)
        fig, axs = self.subplots("vs_inputs", 3 if two else 2, (8, 7 if two else 5))
        axs[0].plot(t, df["vs_U1"], label="applied")
        axs[0].plot(t, df["vs_V1"], ls="--", label="nominal")
        axs[0].set_ylabel(units[0])
        if two:
            axs[1].plot(t, df["vs_U2"], label="applied")
            axs[1].plot(t, df["vs_V2"], ls="--", label="nominal")
            axs[1].set_ylabel(units[1])
        axs[-1].step(t, df["vs_l0"], where="post", label="l0")
        axs[-1].step(t, df["vs_l1"], where="post", label="l1 / l")
        axs[-1].set_ylabel("logic")
        for tj in self.res.jump_times:
            for a in axs:
                a.axvline(tj, color="tab:red", lw=0.8, alpha=0.6)
        self.finish(fig, axs, "vs_inputs", "VS inputs", "t [s]  (red: logic jumps)",
                    legend_on=(0, -1))


def replace_df(res: Result, df: pd.DataFrame) -> Result:
    """``res`` with another time series (the rows a figure can draw)."""
    return _replace(res, df=df)


def plot_case(res: Result, folder: Path, fmt: str = "png",
              only: Collection[str] | None = None) -> list[Path]:
    """The thesis-style figures of one case into ``folder`` (``fmt``: png, pdf or svg), those
    of :data:`FIGURES` named in ``only`` (default all); returns their paths.  A case that
    stopped on an error draws what it recorded up to the last finite row and writes the
    error on the trajectory."""
    folder.mkdir(parents=True, exist_ok=True)
    if len(res.df) == 0:  # a case that failed before its first row: nothing to draw
        return []
    if res.error:
        finite = np.isfinite(res.df.select_dtypes("number").to_numpy()).all(axis=1)
        far = (res.df[["vs_x", "vs_y", "os_x", "os_y"]].abs() > 1e7).any(axis=1).to_numpy()
        keep = finite & ~far
        if not keep.any():
            return []
        res = replace_df(res, res.df[keep])
    f = _Figures(res, folder, fmt)
    sc = res.scenario
    want = set(FIGURES if only is None else only)
    if "trajectory" in want:
        fig, ax = f.subplots("trajectory", 0, (6, 8))
        f.trajectory(ax, False)
        ax.set_title(f"{sc.id}: {sc.vessel} + {sc.barrier} ({sc.nominal})\n"
                     f"stop: {res.stop_reason}", fontsize=10)
        if res.error:
            ax.text(0.02, 0.02, "\n".join(textwrap.wrap(f"error: {res.error}", 70)),
                    transform=ax.transAxes, fontsize=7, color="tab:red", va="bottom")
        f.save(fig, "trajectory", (0.16, 0.07, 0.97, 0.92))
    if "closeup" in want:
        fig, ax = f.subplots("closeup", 0, (7, 7))
        f.trajectory(ax, True)
        ax.set_title(f"{sc.id}: close-up")
        f.save(fig, "closeup", (0.13, 0.08, 0.97, 0.94))
    if "tracking_errors" in want:
        f.panels("tracking_errors", "tracking errors", ("x_e", "y_e"),
                 ("along-track x_e [m]", "cross-track y_e [m]"))
    for name in ("forces", "velocities", "yaw_course", "vs_inputs", "clearance"):
        if name in want:
            getattr(f, name)()
    return f.paths
