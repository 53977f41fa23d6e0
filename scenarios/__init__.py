"""The study layer: the scenario format and its suites (``thesis.csv`` ships as package data),
the runner and its metrics, the report, the output folder and the ``shipcosim`` command line.
It is the only layer that knows the engine (``cosim``), the plant (``fmus``) and the ship's
guidance (``guidance``); see ``docs/design.md``.

Its public face, what the README's Python example uses: ``from scenarios import load,
run_scenario, run_file, sweep``; the names load on first use."""

from importlib import metadata, resources
from pathlib import Path
from typing import TYPE_CHECKING

from cosim.lazy import public

__all__, __getattr__, __dir__ = public(__name__, {
    "Scenario": "scenarios.scenario",
    "Result": "scenarios.scenario",
    "load": "scenarios.scenario",
    "run_scenario": "scenarios.scenario",
    "build": "scenarios.scenario",
    "ScenarioError": "scenarios.scenario",
    "run_file": "scenarios.study",
    "RunInterrupted": "scenarios.study",
    "sweep": "scenarios.sweep",
    "SweepError": "scenarios.sweep",
    "load_targets": "scenarios.targets",
    "write_summary": "scenarios.report",
})
__all__ += ["version", "suite"]

if TYPE_CHECKING:
    from scenarios.report import write_summary as write_summary
    from scenarios.scenario import Result as Result
    from scenarios.scenario import Scenario as Scenario
    from scenarios.scenario import ScenarioError as ScenarioError
    from scenarios.scenario import build as build
    from scenarios.scenario import load as load
    from scenarios.scenario import run_scenario as run_scenario
    from scenarios.study import RunInterrupted as RunInterrupted
    from scenarios.study import run_file as run_file
    from scenarios.sweep import SweepError as SweepError
    from scenarios.sweep import sweep as sweep
    from scenarios.targets import load_targets as load_targets


def version() -> str:
    """The installed package's version (``unknown`` when run from a bare tree)."""
    try:
        return metadata.version("shipcosim")
    except metadata.PackageNotFoundError:  # pragma: no cover - a bare tree
        return "unknown"


def suite(name: str = "thesis") -> Path:
    """The path of a scenario suite shipped with the package, e.g. ``suite("thesis")``."""
    p = Path(str(resources.files(__name__) / f"{name}.csv"))
    if not p.is_file():
        raise FileNotFoundError(f"no scenario suite {name!r} in the scenarios package")
    return p
