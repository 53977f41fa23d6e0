"""The main job: run a scenario file and write its results (``shipcosim run``).

Everything is checked before the first case runs (the file, the case selection, the ship and
port map, the output folder, the memory and disk budget); then the cases run one by one and
after each one its folder and ``summary.csv`` are written atomically (``docs/outputs.md``).
"""

from __future__ import annotations

import math
import re
import shutil
import sys
from collections.abc import Callable, Iterable
from dataclasses import dataclass
from functools import partial
from pathlib import Path

from cosim.errors import BudgetError, UserError
from cosim.execution import record_width
from cosim.interrupt import check, deferred, requested
from cosim.system import System
from guidance.ports import PortMap
from guidance.vessels import VirtualVessel
from scenarios.outputs import prepare
from scenarios.report import format_summary, write_case, write_summary
from scenarios.scenario import (
    RECORD,
    Result,
    Scenario,
    ScenarioError,
    _where,
    build,
    load,
    prerun_warnings,
    run_scenario,
    select,
    t_end_of,
)

__all__ = ["run_file", "run_scenario", "Result", "ScenarioError", "RunInterrupted",
           "DEFAULT_MAX_MEMORY", "parse_size"]

#: the default memory budget of one case (``--max-memory``)
DEFAULT_MAX_MEMORY = 4 * 1024**3
#: bytes a recorded value takes in timeseries.csv (17 significant digits and a comma) and
#: in timeseries.parquet, used for the disk estimate
_CSV_BYTES, _PARQUET_BYTES = 24, 8


class RunInterrupted(KeyboardInterrupt):
    """SIGINT or SIGTERM stopped a run; ``completed`` lists the cases written before it."""

    def __init__(self, signame: str, completed: list[str], total: int,
                 out: Path | None, what: str = "cases") -> None:
        super().__init__(signame)
        self.signame, self.completed, self.total, self.out = signame, completed, total, out
        self.what = what


def parse_size(text: str) -> int:
    """``"4G"``, ``"512M"``, ``"2GiB"``, ``"1e9"`` -> bytes (powers of 1024 for K/M/G/T)."""
    m = re.fullmatch(r"\s*([0-9]*\.?[0-9]+(?:[eE][+-]?[0-9]+)?)\s*([KMGT]?)(?:i?B)?\s*",
                     text, re.IGNORECASE)
    if not m:
        raise UserError(f"--max-memory {text!r}: write a size such as 4G, 512M or 2e9")
    x = float(m.group(1)) * 1024 ** " KMGT".index(m.group(2).upper() or " ")
    if not (x > 0 and math.isfinite(x)):
        raise UserError(f"--max-memory {text!r}: must be positive")
    return int(x)


@dataclass(frozen=True)
class Budget:
    """What one case will need: communication steps, peak memory and disk [bytes]."""

    steps: int
    memory: int
    disk: int


def budget(sc: Scenario, width: int) -> Budget:
    """Estimate from ``dt``, ``t_end`` and the recorded columns (``docs/outputs.md``): the
    recorder holds ``width`` values per row, the DataFrame a copy of the recorded columns and
    the metrics about two more; the disk holds them as CSV and Parquet."""
    steps = math.ceil(t_end_of(sc) / sc.dt - 1e-9)
    rows = steps + 1
    cols = len(RECORD) + 1
    return Budget(steps, int(rows * (width + 3 * cols) * 8),
                  int(rows * cols * (_CSV_BYTES + _PARQUET_BYTES)))


def _gib(n: float) -> str:
    return f"{n / 1024**3:.3g} GiB" if n >= 1024**3 else f"{n / 1024**2:.3g} MiB"


def _check_budget(sc: Scenario, b: Budget, max_memory: int, free: int | None) -> None:
    where = _where(sc.source, sc.line, sc.id)
    if b.memory > max_memory:
        raise BudgetError(f"{where}: columns dt, t_end: {b.steps:,} steps would need about "
                          f"{_gib(b.memory)} of memory, above the limit of {_gib(max_memory)} "
                          "(raise dt, lower t_end, or raise --max-memory)")
    if free is not None and b.disk > free:
        raise BudgetError(f"{where}: columns dt, t_end: {b.steps:,} steps would write about "
                          f"{_gib(b.disk)}, but only {_gib(free)} are free in the output "
                          "directory")


def _inputs(path: str | Path, scenarios: list[Scenario], ship: str | Path | None,
            ports: str | Path | None) -> list[Path]:
    from scenarios.scenario import _resolve

    ins = [Path(path)] + [Path(p) for p in (ship, ports) if p is not None]
    for sc in scenarios:
        ins += [_resolve(sc, k) for k in ("ship_fmu", "ports") if k in sc.opts]
    return ins


def _progress_bar(sc: Scenario) -> tuple[object, Callable[[float], None]]:
    from tqdm import tqdm

    bar = tqdm(total=round(t_end_of(sc)), desc=f"case {sc.id}", unit="s sim",
               file=sys.stderr, leave=True, dynamic_ncols=True)

    def cb(t: float) -> None:
        bar.n = min(round(t), bar.total)
        bar.refresh()

    return bar, cb


def run_file(path: str | Path, cases: Iterable[str] | None = None,
             out: str | Path | None = None, ship: str | Path | None = None,
             ports: str | Path | None = None, figures: bool = True,
             progress: bool = False, max_memory: int = DEFAULT_MAX_MEMORY,
             warn: Callable[[str], None] | None = None) -> list[Result]:
    """Run the cases of a scenario CSV; with ``out``, write every case and ``summary.csv``.

    The file, the case selection, ``ship``, ``ports``, the output folder and each case's
    memory and disk budget are all checked before anything is run or written: invalid input
    raises a :class:`~cosim.errors.UserError` and leaves no output behind.  ``warn`` receives
    the pre-run warnings (the discrete-time barrier's limits).  SIGINT (and SIGTERM, where the
    caller turns it into ``KeyboardInterrupt``) raise :class:`RunInterrupted` after the
    cleanup, with ``summary.csv`` describing exactly the case folders present."""
    scenarios = select(load(path), cases, str(path))
    if ports is not None and ship is None:
        raise ScenarioError("--ports needs --ship (the project's plant has its own map)")
    pm = PortMap.load(ports) if ports is not None else None
    systems = _build_all(scenarios, ship, pm)
    root = prepare(out, [sc.id for sc in scenarios], _inputs(path, scenarios, ship, ports)) \
        if out is not None else None
    free = shutil.disk_usage(root).free if root is not None else None
    for sc, (system, _) in zip(scenarios, systems):
        _check_budget(sc, budget(sc, record_width(system, RECORD)), max_memory, free)
    for sc in scenarios:
        for w in prerun_warnings(sc):
            (warn or (lambda m: None))(w)
    results: list[Result] = []
    try:
        for sc, built in zip(scenarios, systems):
            res = _run_one(sc, ship, pm, built, progress)
            if root is None:
                results.append(res)
            else:
                write_case(res, root, figures, done=partial(results.append, res))
                write_summary(results, root)
            check()  # a signal during the writing: stop before the next case
    except KeyboardInterrupt as e:
        if root is not None:  # the last case folder may be in place, its summary row not yet
            with deferred():
                write_summary(results, root)
        raise RunInterrupted(requested() or str(e) or "SIGINT", [r.scenario.id for r in results],
                             len(scenarios), root) from None
    if root is not None:
        write_summary(results, root)
    return results


def _build_all(scenarios: list[Scenario], ship: str | Path | None, pm: PortMap | None
               ) -> list[tuple[System, VirtualVessel]]:
    """Every case's system: wiring, FMU variables, port maps, gains, all checked before
    anything runs; an error names the case's file and row."""
    systems = []
    for sc in scenarios:
        check()
        try:
            systems.append(build(sc, ship, pm))
        except ScenarioError:
            raise
        except UserError as e:
            raise ScenarioError(f"{sc.where}: {e}") from None
    return systems


def _run_one(sc: Scenario, ship: str | Path | None, pm: PortMap | None,
             built: tuple[System, VirtualVessel], progress: bool) -> Result:
    bar, cb = _progress_bar(sc) if progress else (None, None)
    try:
        res = run_scenario(sc, ship, pm, cb, built)
        if bar is not None:
            bar.n = round(float(res.df.index[-1])) if len(res.df) else 0  # type: ignore[attr-defined]
            bar.set_postfix_str(res.stop_reason)  # type: ignore[attr-defined]
    finally:
        if bar is not None:
            bar.close()  # type: ignore[attr-defined]
    return res


def print_summary(results: list[Result]) -> None:
    """Print the summary table."""
    print(format_summary(results))

