"""Two runs of an encounter side by side (``python -m scenarios.compare``): the tracks of the
VS, the own ship and every target near the encounter, and the VS's clearance to each target
over time with the QP's infeasible steps shaded, one column per run.  The README's figure of
the Imazu suite is made with it::

    python -m scenarios.compare imazu/imazu_21 imazu_colreg/imazu_colreg_21 out.png \
        --titles "thesis design" "COLREG design"
"""

from __future__ import annotations

import argparse
import sys
from collections.abc import Sequence
from pathlib import Path

import numpy as np
import pandas as pd

from cosim.errors import UserError

_COLOURS = ("tab:green", "tab:purple", "tab:brown", "tab:pink", "tab:olive", "tab:cyan")


def _read(folder: Path) -> pd.DataFrame:
    f = folder / "timeseries.parquet"
    if not f.is_file():
        raise UserError(f"{folder}: no timeseries.parquet (a case folder of shipcosim run?)")
    return pd.read_parquet(f)


def _targets(df: pd.DataFrame) -> list[str]:
    return [c[len("clearance_vs_"):] for c in df.columns if c.startswith("clearance_vs_")]


def figure(folders: Sequence[Path], out: Path, titles: Sequence[str] | None = None,
           window: float = 1500.0) -> Path:
    """Draw the runs in ``folders`` side by side into ``out`` (PNG); ``window`` [m] is the
    half-width of the track panels about the own ship's closest approach to any target."""
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    dfs = [_read(Path(f)) for f in folders]
    fig, axs = plt.subplots(2, len(dfs), figsize=(6.2 * len(dfs), 10.5),
                            gridspec_kw={"height_ratios": [2.2, 1]}, squeeze=False)
    for j, df in enumerate(dfs):
        names = _targets(df)
        if not names:
            raise UserError(f"{folders[j]}: the case has no targets")
        ax, bx = axs[0, j], axs[1, j]
        worst = min(names, key=lambda n: float(df[f"clearance_os_{n}"].min()))
        k = int(np.argmin(df[f"clearance_os_{worst}"].to_numpy()))
        cx, cy = float(df["os_x"].iloc[k]), float(df["os_y"].iloc[k])
        t = df.index.to_numpy()
        marks = np.nonzero(np.diff(np.floor(t / 100.0 + 1e-9), prepend=-1.0) > 0)[0]
        for i, n in enumerate(names):
            c = _COLOURS[i % len(_COLOURS)]
            ax.plot(df[f"tgt_{n}_y"], df[f"tgt_{n}_x"], color=c, lw=1.0, label=n)
            ax.plot(df[f"tgt_{n}_y"].to_numpy()[marks], df[f"tgt_{n}_x"].to_numpy()[marks], ".",
                    color=c, ms=3)
            bx.plot(t, df[f"clearance_vs_{n}"], color=c, label=n)
        ax.plot(df["vs_y"], df["vs_x"], "tab:blue", lw=1.3, label="VS")
        ax.plot(df["os_y"], df["os_x"], "tab:orange", lw=1.0, ls="--", label="own ship")
        ax.plot(df["os_y"].to_numpy()[marks], df["os_x"].to_numpy()[marks], ".",
                color="tab:orange", ms=3)
        ax.set_xlim(cy - window, cy + window)
        ax.set_ylim(cx - window, cx + window)
        ax.set_aspect("equal", adjustable="box")
        ax.set_xlabel("East y [m]  (dots every 100 s)")
        ax.set_ylabel("North x [m]")
        ax.set_title(titles[j] if titles else str(folders[j]))
        ax.legend(fontsize=8, loc="upper right")
        ax.grid(alpha=0.3)
        bad = df["qp_infeasible"].to_numpy() != 0
        if bad.any():
            bx.fill_between(t, 0, 1, where=bad, transform=bx.get_xaxis_transform(),
                            color="tab:red", alpha=0.15, step="post", lw=0,
                            label="QP infeasible")
        bx.axhline(0.0, color="tab:red", lw=0.8)
        bx.set_xlabel("t [s]")
        bx.set_ylabel("VS clearance to each target [m]")
        bx.set_ylim(min(-50.0, float(min(df[f"clearance_vs_{n}"].min() for n in names)) - 20),
                    1500.0)
        bx.legend(fontsize=8)
        bx.grid(alpha=0.3)
    fig.tight_layout()
    out.parent.mkdir(parents=True, exist_ok=True)
    fig.savefig(out, dpi=100)
    plt.close(fig)
    return out


def main(argv: Sequence[str] | None = None) -> int:
    """``python -m scenarios.compare CASE_DIR... OUT.png [--titles T...]``."""
    p = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    p.add_argument("folders", nargs="+", help="case folders of shipcosim run, then OUT.png")
    p.add_argument("--titles", nargs="+", help="one title per case folder")
    p.add_argument("--window", type=float, default=1500.0, help="half-width of the track "
                   "panels [m]")
    a = p.parse_args(argv)
    if len(a.folders) < 2:
        p.error("give at least one case folder and the output PNG")
    folders, out = [Path(f) for f in a.folders[:-1]], Path(a.folders[-1])
    if a.titles and len(a.titles) != len(folders):
        p.error("--titles needs one title per case folder")
    try:
        print(figure(folders, out, a.titles, a.window))
    except UserError as e:
        print(f"scenarios.compare: error: {e}", file=sys.stderr)
        return 2
    return 0


if __name__ == "__main__":
    sys.exit(main())
