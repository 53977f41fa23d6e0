"""Writing a study: per case ``<out>/<id>/timeseries.{parquet,csv}`` and ``figures/*.png``
(after the thesis' Ch. 7 figures), then ``<out>/summary.csv`` — each written aside and moved
into place, so an interrupted run never leaves a half-written case behind."""

from __future__ import annotations

import math
from collections.abc import Callable, Sequence
from pathlib import Path
from typing import Any

import numpy as np
import pandas as pd

from cosim.files import atomic_write
from cosim.interrupt import deferred
from scenarios.encounters import ENCOUNTER_COLUMNS
from scenarios.outputs import (
    SUMMARY,
    case_geometry,
    write_case_folder,
    write_encounters_file,
    write_summary_file,
)
from scenarios.scenario import SUMMARY_ALL, Result

REPORT = "report.html"
FIGURES = ("trajectory", "closeup", "tracking_errors", "forces", "velocities", "yaw_course",
           "vs_inputs", "clearance")
#: timeseries.csv holds 10 significant digits, what the data resolve (the Parquet file keeps
#: every bit): a fifth of the size and the time of 17 digits
CSV_FORMAT = "%.10g"
TIME_MARK = 100.0  #: s: a dot on every track every this often ...
TIME_LABEL = 500.0  #: ... and a label every this often
_TARGET_COLOURS = ("tab:green", "tab:purple", "tab:brown", "tab:pink", "tab:olive", "tab:cyan")


def write_case(res: Result, out: Path, figures: bool = True,
               done: Callable[[], object] | None = None) -> Path:
    """Write one case's files into ``out/<id>`` (replacing an older run of it whole, and only
    a folder this project wrote: ``docs/outputs.md``)."""
    out.mkdir(parents=True, exist_ok=True)
    root = out.resolve()
    cols = list(SUMMARY_ALL)

    def fill(tmp: Path) -> None:
        df = res.df
        # units etc. in df.attrs; no dictionary encoding: floats gain nothing, it triples the time
        df.to_parquet(tmp / "timeseries.parquet", index=True, use_dictionary=False)
        df.to_csv(tmp / "timeseries.csv", index=True, float_format=CSV_FORMAT)
        if figures:
            plot_case(res, tmp / "figures")

    sc = res.scenario
    geometry = {"obstacle": list(sc.obstacle) if sc.obstacle is not None else None,
                "radii": {t.name: t.r for t in sc.targets},
                "dims": list(res.ship_dimensions or (100.0, 10.0)),
                "limits": {k: getattr(sc.config.plant, f"{k}_max") for k in ("X", "Y", "N")}}
    return write_case_folder(root, sc.id, {c: res.metrics.get(c) for c in cols}, fill,
                             done, res.encounters, geometry)


def summary_frame(results: Sequence[Result]) -> pd.DataFrame:
    """One row per case with :data:`SUMMARY_COLUMNS` then :data:`SUMMARY_EXTRA`."""
    cols = list(SUMMARY_ALL)
    return pd.DataFrame([{c: r.metrics.get(c) for c in cols} for r in results], columns=cols)


def write_summary(results: Sequence[Result], out: Path, report: bool = True) -> Path:
    """``out/summary.csv`` and ``out/encounters.csv``, rebuilt atomically from the case
    folders present (this run's cases first, in their order), so they describe exactly what
    is on disk."""
    out.mkdir(parents=True, exist_ok=True)
    cols = list(SUMMARY_ALL)
    order = [r.scenario.id for r in results]
    path = write_summary_file(out.resolve(), cols, order)
    write_encounters_file(out.resolve(), ENCOUNTER_COLUMNS, order)
    if report:
        write_comparison(out.resolve())
        write_report_file(out.resolve())
    return path


#: the order of the forces of plain transit for the thesis ship (Ch. 8: 1e5 N, 1e7 N.m);
#: "feasible for the ship" is drawn up to ten times it where no actuator limit is set
PLAIN_TRANSIT = {"X": 1e5, "Y": 1e5, "N": 1e7}


def write_comparison(root: Path, fmt: str = "png") -> Path | None:
    """``root/comparison.<fmt>``: every case of ``summary.csv`` as the thesis' feasibility map
    (Ch. 8) in one picture, per force axis: the least clearance of the VS and of the ship
    against the largest force, log scales, with what the ship can deliver drawn (its actuator
    limit where the case sets one, else the order of plain transit)."""
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    s = pd.read_csv(root / SUMMARY, dtype={"id": str})
    if not len(s):
        return None
    limits: dict[str, list[float]] = {}
    for g in case_geometry(root).values():
        for k, v in (g.get("limits") or {}).items():  # type: ignore[attr-defined]
            limits.setdefault(k, []).append(float(v))
    fig, axs = plt.subplots(1, 3, figsize=(15, 5.2), sharey=True)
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
        ax.set_yscale("symlog", linthresh=1.0)
        ax.set_xlabel(f"largest |tau_{k}| [{unit}]")
        ax.grid(alpha=0.3, which="major")
        ax.set_title(f"{k}: feasible for the ship = green band, above the red line")
    axs[0].set_ylabel("least clearance [m] (symlog: negative is inside)")
    axs[0].legend(fontsize=8, loc="lower right")
    fig.suptitle(f"{root.name}: clearance against force, every case")
    fig.tight_layout()
    path = root / f"comparison.{fmt}"
    with deferred():
        atomic_write(path, lambda p: fig.savefig(p, dpi=110, format=fmt))
    plt.close(fig)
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
def _ship(ax, x: float, y: float, psi: float, L: float, color: str) -> None:
    """A ship outline (bow at +L/2) at north ``x``, east ``y``; plotted east right, north up."""
    b = L / 10.0
    body = np.array([[L / 2, 0], [L / 4, b / 2], [-L / 2, b / 2], [-L / 2, -b / 2],
                     [L / 4, -b / 2], [L / 2, 0]])
    c, s = math.cos(psi), math.sin(psi)
    n = x + c * body[:, 0] - s * body[:, 1]
    e = y + s * body[:, 0] + c * body[:, 1]
    ax.fill(e, n, facecolor="none", edgecolor=color, linewidth=0.8)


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


class _Figures:
    """Saves one case's figures into a folder, in order."""

    def __init__(self, res: Result, folder: Path) -> None:
        import matplotlib

        matplotlib.use("Agg")
        import matplotlib.pyplot as plt

        self.plt, self.res, self.folder = plt, res, folder
        self.df, self.sc = res.df, res.scenario
        self.t = res.df.index.to_numpy()
        self.paths: list[Path] = []
        self.length = res.ship_dimensions[0] if res.ship_dimensions else 100.0

    def save(self, fig, name: str) -> None:
        fig.tight_layout()
        p = self.folder / f"{name}.png"
        fig.savefig(p, dpi=110)
        self.plt.close(fig)
        self.paths.append(p)

    def finish(self, fig, axs, name: str, title: str, xlabel: str = "t [s]",
               legend: bool = True) -> None:
        for a in axs:
            if legend:
                a.legend(fontsize=8)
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
        for k in np.linspace(0, len(df) - 1, 12 if not zoom else 40).astype(int):
            _ship(ax, df["os_x"].iloc[k], df["os_y"].iloc[k], df["os_psi"].iloc[k],
                  self.length, "tab:orange")
        if sc.targets:
            self._marks(ax, "os_x", "os_y", "tab:orange", True)
            self._marks(ax, "vs_x", "vs_y", "tab:blue", False)
            self.targets(ax)
        ax.set_xlabel("East y [m]")
        ax.set_ylabel("North x [m]")
        ax.set_aspect("equal", adjustable="box" if zoom else "datalim")
        if zoom:
            cx, cy, r = self._focus()
            ax.set_xlim(cy - 3 * r, cy + 3 * r)
            ax.set_ylim(cx - 3 * r, cx + 3 * r)
        ax.legend(loc="best", fontsize=8)
        ax.grid(alpha=0.3)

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
        fig, axs = self.plt.subplots(2, 1, figsize=(8, 5.5), sharex=True)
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
                    "t [s]  (red band: QP infeasible)")

    def panels(self, name: str, title: str, cols: tuple[str, ...],
               labels: tuple[str, ...]) -> None:
        fig, axs = self.plt.subplots(len(cols), 1, figsize=(8, 2.4 * len(cols) + 0.5),
                                     sharex=True)
        for a, c, lab in zip(axs, cols, labels):
            a.plot(self.t, self.df[c])
            a.set_ylabel(lab)
        self.finish(fig, axs, name, title, legend=False)

    def velocities(self) -> None:
        t, df = self.t, self.df
        fig, axs = self.plt.subplots(2, 1, figsize=(8, 5), sharex=True)
        axs[0].plot(t, df["os_u"], label="u")
        axs[0].axhline(self.sc.config.vs.u_d, color="k", ls=":", label="u_d")
        axs[0].set_ylabel("surge u [m/s]")
        axs[1].plot(t, df["os_v"], label="v")
        axs[1].set_ylabel("sway v [m/s]")
        self.finish(fig, axs, "velocities", "OS velocities")

    def yaw_course(self) -> None:
        t, df = self.t, self.df
        fig, axs = self.plt.subplots(2, 1, figsize=(8, 5), sharex=True)
        axs[0].plot(t, np.degrees(np.unwrap(df["os_psi"])), label="psi")
        axs[0].plot(t, np.degrees(np.unwrap(df["chi_d"])), ls="--", label="chi_d")
        axs[0].set_ylabel("[deg]")
        axs[1].plot(t, np.degrees(df["os_r"]), label="r")
        axs[1].plot(t, np.degrees(df["chi_d_dot"]), ls="--", label="chi_d_dot")
        axs[1].set_ylabel("[deg/s]")
        self.finish(fig, axs, "yaw_course", "yaw and course")

    def vs_inputs(self) -> None:
        t, df = self.t, self.df
        fig, axs = self.plt.subplots(3, 1, figsize=(8, 7), sharex=True)
        axs[0].plot(t, df["vs_U1"], label="U1 applied")
        axs[0].plot(t, df["vs_V1"], ls="--", label="V1 nominal")
        axs[1].plot(t, df["vs_U2"], label="U2 applied")
        axs[1].plot(t, df["vs_V2"], ls="--", label="V2 nominal")
        axs[2].step(t, df["vs_l0"], where="post", label="l0")
        axs[2].step(t, df["vs_l1"], where="post", label="l1 / l")
        axs[2].set_ylabel("logic")
        for tj in self.res.jump_times:
            for a in axs:
                a.axvline(tj, color="tab:red", lw=0.8, alpha=0.6)
        self.finish(fig, axs, "vs_inputs", "VS inputs", "t [s]  (red: logic jumps)")


def plot_case(res: Result, folder: Path) -> list[Path]:
    """The thesis-style figures of one case into ``folder``; returns their paths."""
    folder.mkdir(parents=True, exist_ok=True)
    if len(res.df) == 0:  # a case that failed before its first row: nothing to draw
        return []
    f = _Figures(res, folder)
    sc = res.scenario
    fig, ax = f.plt.subplots(figsize=(6, 8))
    f.trajectory(ax, False)
    ax.set_title(f"{sc.id}: {sc.vessel} + {sc.barrier} ({sc.nominal})\n"
                 f"stop: {res.stop_reason}", fontsize=10)
    f.save(fig, "trajectory")
    fig, ax = f.plt.subplots(figsize=(7, 7))
    f.trajectory(ax, True)
    ax.set_title(f"{sc.id}: close-up")
    f.save(fig, "closeup")
    f.panels("tracking_errors", "tracking errors", ("x_e", "y_e"),
             ("along-track x_e [m]", "cross-track y_e [m]"))
    f.panels("forces", "OS control forces", ("tau_X", "tau_Y", "tau_N"),
             ("X [N]", "Y [N]", "N [N·m]"))
    f.velocities()
    f.yaw_course()
    f.vs_inputs()
    f.clearance()
    return f.paths
