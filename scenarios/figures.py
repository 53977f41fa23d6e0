"""The figures of a case (after the thesis' Ch. 7 figures), drawn with matplotlib from the
time series thinned to what a figure resolves (every column's extremes kept), and the helpers
the comparison figure shares (``docs/outputs.md``)."""

from __future__ import annotations

import math
import textwrap
from collections.abc import Collection
from dataclasses import replace as _replace
from pathlib import Path
from typing import Any

import numpy as np
import pandas as pd

from scenarios.outputs import FIGURE_NAMES
from scenarios.scenario import Result

FIGURES = FIGURE_NAMES
TIME_MARK = 100.0  #: s: a dot on every track every this often ...
TIME_LABEL = 500.0  #: ... and a label every this often
_TARGET_COLOURS = ("tab:green", "tab:purple", "tab:brown", "tab:pink", "tab:olive", "tab:cyan")


def plain_log_ticks(axis: Any, fmt: str = ".0e") -> None:
    """Log-axis labels as plain text (``1e+05``; ``fmt`` another format) and no minor labels:
    matplotlib's default typesets each as mathtext, which took a third of the figures'
    time."""
    from matplotlib.ticker import FuncFormatter, NullFormatter

    axis.set_major_formatter(FuncFormatter(lambda v, _: format(v, fmt)))
    axis.set_minor_formatter(NullFormatter())


#: the order of the forces of plain transit for the thesis ship (Ch. 8: 1e5 N, 1e7 N.m);
#: "feasible for the ship" is drawn up to ten times it where no actuator limit is set
PLAIN_TRANSIT = {"X": 1e5, "Y": 1e5, "N": 1e7}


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
        limit drawn: whether the ship can deliver it reads off the plot (Ch. 8).  Where a
        rate limit is known (the plant's columns, a port map's ``[limits]``), three more
        panels draw how fast the requested and the applied force change against it."""
        t, df, lim = self.t, self.df, self.res.ship_limits
        rates = any(f"{k}_rate_max" in lim for k in ("X", "Y", "N"))
        fig, axs = self.subplots("forces", 6 if rates else 3, (8, 13.5 if rates else 7.7))
        for a, k, unit in zip(axs, ("X", "Y", "N"), ("N", "N", "N·m")):
            a.semilogy(t, np.maximum(df[f"tau_{k}"].abs(), 1e-3), label=f"|{k}| requested")
            limit = lim.get(f"{k}_max", 0.0)
            # what the ship applied: the project's plant under a limit, or a ship whose
            # port map reports it ([applied]: an allocator's lag and limits)
            if f"tau_{k}_applied" in df and (limit > 0 or "saturated" not in df):
                a.semilogy(t, np.maximum(df[f"tau_{k}_applied"].abs(), 1e-3), ls="--",
                           label=f"|{k}| applied")
            if limit > 0:
                a.axhline(limit, color="k", ls=":", label="actuator limit")
            a.axhline(PLAIN_TRANSIT[k], color="tab:green", ls="--", lw=0.8,
                      label="plain transit")
            a.set_ylabel(f"|{k}| [{unit}]")
            plain_log_ticks(a.yaxis)
        if rates:
            self._rates(axs[3:])
        self.finish(fig, axs, "forces", "OS control forces" + (" and their rates" if rates
                                                                else "") + " (log scale)")

    def _rates(self, axs: Any) -> None:
        """|d tau / dt| requested and applied, from every row (a thinned series would
        steepen them), against each rate limit that is set."""
        full, lim = self.full, self.res.ship_limits
        dt = np.diff(full.index.to_numpy())
        for a, k, unit in zip(axs, ("X", "Y", "N"), ("N/s", "N/s", "N·m/s")):
            cols = [c for c in (f"tau_{k}", f"tau_{k}_applied") if c in full]
            rate = pd.DataFrame({c: np.abs(np.diff(full[c].to_numpy())) / dt for c in cols},
                                index=full.index[1:])
            rate = thin(rate)
            for c, ls, what in zip(cols, ("-", "--"), ("requested", "applied")):
                a.semilogy(rate.index, np.maximum(rate[c].to_numpy(), 1e-3), ls=ls,
                           label=f"|d{k}/dt| {what}")
            if f"{k}_rate_max" in lim:
                a.axhline(lim[f"{k}_rate_max"], color="k", ls=":", label="rate limit")
            a.set_ylabel(f"|d{k}/dt| [{unit}]")
            plain_log_ticks(a.yaxis)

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
