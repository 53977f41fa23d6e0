"""``shipcosim scorecard DIR... [--out FILE]``: one row per finished run folder (per design),
printed and, with ``--out``, written as CSV (docs/plugins.md, the scorecard).

Each ``DIR`` is the ``--out`` of a ``shipcosim run``: its ``summary.csv`` (required) and
``encounters.csv`` (read when present).  The row's columns are :data:`COLUMNS`; the
``colreg_ok_<class>`` cells are ``ok / targets`` of that class.  ``--out`` writes the table as
CSV; without it, it is printed only.
"""

from __future__ import annotations

import math
from collections.abc import Sequence
from pathlib import Path

import pandas as pd

from cosim.errors import UserError
from guidance.colreg import ENCOUNTERS

#: the columns of a scorecard row, in order (the colreg_ok_<class> columns follow them)
COLUMNS = ("run", "design", "cases", "collisions_vs", "collisions_os", "infeasible_cases",
           "infeasible_steps", "least_certified_clearance", "escorts_over_60s",
           "time_lost_mean", "time_lost_worst", "worst_case", "not_at_end",
           "final_offset_over_100m")
#: an escort longer than this counts [s]
ESCORT_LIMIT = 60.0
#: a final offset from the path larger than this counts [m]
OFFSET_LIMIT = 100.0


class ScorecardError(UserError):
    """A run folder cannot be scored: the message names it and what is missing."""


def _read(d: Path, name: str, required: bool) -> pd.DataFrame | None:
    f = d / name
    if not f.is_file():
        if required:
            raise ScorecardError(f"{d}: no {name} (not the folder of a finished "
                                 "'shipcosim run')")
        return None
    try:
        df = pd.read_csv(f)
    except (pd.errors.ParserError, pd.errors.EmptyDataError, UnicodeDecodeError) as e:
        raise ScorecardError(f"{f}: not a readable CSV: {' '.join(str(e).split())}") from None
    return df


def _need(f: Path, df: pd.DataFrame, cols: Sequence[str]) -> None:
    for c in cols:
        if c not in df.columns:
            raise ScorecardError(f"{f}: column {c}: missing (written by an older shipcosim? "
                                 "rerun the cases)")


def score(d: str | Path) -> dict[str, object]:
    """The scorecard row of one run folder."""
    root = Path(d)
    s = _read(root, "summary.csv", True)
    assert s is not None
    _need(root / "summary.csv", s, ("id", "stop_reason", "min_clearance_vs", "min_clearance_os",
                                    "infeasible_steps", "min_clearance_vs_certified",
                                    "escort_s", "final_offset", "time_lost"))
    lost = s["time_lost"].astype(float)
    worst = int(lost.idxmax()) if lost.notna().any() else None
    designs = sorted({str(x) for x in s.get("design", pd.Series(dtype=str)).dropna()})
    row: dict[str, object] = {
        "run": str(d), "design": ", ".join(designs), "cases": len(s),
        "collisions_vs": int((s["min_clearance_vs"] < 0).sum()),
        "collisions_os": int((s["min_clearance_os"] < 0).sum()),
        "infeasible_cases": int((s["infeasible_steps"] > 0).sum()),
        "infeasible_steps": int(s["infeasible_steps"].sum()),
        "least_certified_clearance": float(s["min_clearance_vs_certified"].min()),
        "escorts_over_60s": int((s["escort_s"] > ESCORT_LIMIT).sum()),
        "time_lost_mean": float(lost.mean()) if lost.notna().any() else math.nan,
        "time_lost_worst": float(lost.max()) if worst is not None else math.nan,
        "worst_case": str(s.loc[worst, "id"]) if worst is not None else "",
        "not_at_end": int((s["stop_reason"] != "end_of_path").sum()),
        "final_offset_over_100m": int((s["final_offset"].abs() > OFFSET_LIMIT).sum()),
    }
    e = _read(root, "encounters.csv", False)
    if e is not None and len(e):
        _need(root / "encounters.csv", e, ("encounter", "colreg_ok"))
        ok = e["colreg_ok"].astype(str).str.lower() == "true"
        for cls in ENCOUNTERS:
            sel = e["encounter"] == cls
            if sel.any():
                row[f"colreg_ok_{cls}"] = f"{int(ok[sel].sum())} / {int(sel.sum())}"
    return row


def scorecard(dirs: Sequence[str | Path]) -> pd.DataFrame:
    """One row per run folder (:func:`score`), the ``colreg_ok_<class>`` columns in the
    order of :data:`guidance.colreg.ENCOUNTERS`."""
    rows = [score(d) for d in dirs]
    extra = [f"colreg_ok_{c}" for c in ENCOUNTERS if any(f"colreg_ok_{c}" in r for r in rows)]
    return pd.DataFrame(rows, columns=[*COLUMNS, *extra])


def format_scorecard(table: pd.DataFrame, markdown: bool = False) -> str:
    """The table as printed: one row per run folder, in the order given (``--markdown``: as
    a Markdown table)."""
    if not markdown:
        return table.to_string(index=False, float_format=lambda v: f"{v:.4g}", na_rep="")

    def cell(v: object) -> str:
        if isinstance(v, float):
            return "" if math.isnan(v) else f"{v:.4g}"
        return str(v)

    lines = ["| " + " | ".join(f"`{c}`" for c in table.columns) + " |",
             "|" + "---|" * len(table.columns)]
    lines += ["| " + " | ".join(cell(v) for v in row) + " |"
              for row in table.itertuples(index=False)]
    return "\n".join(lines)
