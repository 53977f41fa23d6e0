"""The own-ship plant: one model definition (:mod:`fmus.model`) rendered into an FMI
Co-Simulation FMU (:mod:`fmus.generate`, :mod:`fmus.build`) and a Python oracle
(:mod:`fmus.oracle`).  Public face: ``from fmus import build_fmu, cached_fmu``; the names load on
first use."""

from typing import TYPE_CHECKING

from cosim.lazy import public

__all__, __getattr__, __dir__ = public(__name__, {
    "build_fmu": "fmus.build",
    "cached_fmu": "fmus.build",
    "BuildError": "fmus.build",
    "defaults": "fmus.model",
    "u_crit": "fmus.model",
    "ModelError": "fmus.model",
})

if TYPE_CHECKING:
    from fmus.build import BuildError as BuildError
    from fmus.build import build_fmu as build_fmu
    from fmus.build import cached_fmu as cached_fmu
    from fmus.model import ModelError as ModelError
    from fmus.model import defaults as defaults
    from fmus.model import u_crit as u_crit
