"""The main job: run a scenario file and write its results (``shipcosim run``)."""

from __future__ import annotations

import sys
from collections.abc import Iterable
from pathlib import Path

from cosim.ports import PortMap
from cosim.report import format_summary, write_case, write_summary
from cosim.scenario import Result, ScenarioError, build, load, run_scenario, select, t_end_of

__all__ = ["run_file", "run_scenario", "Result", "ScenarioError"]


def run_file(path: str | Path, cases: Iterable[str] | None = None,
             out: str | Path | None = None, ship: str | Path | None = None,
             ports: str | Path | None = None, figures: bool = True,
             progress: bool = False) -> list[Result]:
    """Run the cases of a scenario CSV; with ``out``, write every case and ``summary.csv``.

    The file, the case selection, ``ship`` and ``ports`` are all checked before anything is
    run or written: invalid input raises :class:`ScenarioError` (or the port-map/FMU error)
    and leaves no output behind."""
    scenarios = select(load(path), cases, str(path))
    if ports is not None and ship is None:
        raise ScenarioError("--ports needs --ship (the project's plant has its own map)")
    if ship is not None and not Path(ship).is_file():
        raise ScenarioError(f"--ship {ship}: no such FMU file")
    pm = PortMap.load(ports) if ports is not None else None
    # wiring, FMU variables, port maps, gains: all checked before anything runs
    systems = [build(sc, ship, pm) for sc in scenarios]
    results = []
    for sc, built in zip(scenarios, systems):
        bar = None
        cb = None
        if progress:
            from tqdm import tqdm

            bar = tqdm(total=round(t_end_of(sc)), desc=f"case {sc.id}", unit="s sim",
                       file=sys.stderr, leave=True, dynamic_ncols=True)

            def cb(t: float, bar=bar) -> None:  # noqa: ANN001
                bar.n = min(round(t), bar.total)
                bar.refresh()

        res = run_scenario(sc, ship, pm, cb, built)
        if bar is not None:
            bar.n = round(float(res.df.index[-1])) if len(res.df) else 0
            bar.set_postfix_str(res.stop_reason)
            bar.close()
        if out is not None:
            write_case(res, Path(out), figures)
        results.append(res)
    if out is not None:
        write_summary(results, Path(out))
    return results


def print_summary(results: list[Result]) -> None:
    """Print the summary table."""
    print(format_summary(results))
