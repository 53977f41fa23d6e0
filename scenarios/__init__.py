"""The study layer: the scenario format and its suites (``thesis.csv`` ships as package data),
the runner and its metrics, the report, the output folder and the ``shipcosim`` command line.
It is the only layer that knows the engine (``cosim``), the plant (``fmus``) and the ship's
guidance (``guidance``); see ``docs/design.md``."""

from importlib import metadata, resources
from pathlib import Path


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
