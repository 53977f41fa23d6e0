"""Shared fixtures: the plant FMUs are built from source once per test session."""

from __future__ import annotations

from pathlib import Path

import pytest

from fmus.build import build_fmu


@pytest.fixture(scope="session")
def fmu_dir(tmp_path_factory: pytest.TempPathFactory) -> Path:
    return tmp_path_factory.mktemp("fmu")


@pytest.fixture(scope="session")
def fmu2(fmu_dir: Path) -> Path:
    return build_fmu(fmu_dir, 2)


@pytest.fixture(scope="session")
def fmu3(fmu_dir: Path) -> Path:
    return build_fmu(fmu_dir, 3)


@pytest.fixture(scope="session")
def other_fmu(tmp_path_factory: pytest.TempPathFactory) -> Path:
    """A ship FMU made by another exporter (PythonFMU), with its own names and units."""
    from pythonfmu.builder import FmuBuilder

    dest = tmp_path_factory.mktemp("other")
    return FmuBuilder.build_FMU(Path(__file__).parent / "data" / "othership.py", dest=dest,
                                needsExecutionTool="false")


@pytest.fixture(scope="session")
def fmu1(fmu_dir: Path) -> Path:
    return build_fmu(fmu_dir, 1)


@pytest.fixture(scope="session")
def two_fmus(tmp_path_factory: pytest.TempPathFactory) -> tuple[Path, Path]:
    """A plant of two FMUs built here (PythonFMU): a thrust allocator in front of a
    thruster-driven variant of the project's plant (``examples/two_fmu``)."""
    from pythonfmu.builder import FmuBuilder

    dest = tmp_path_factory.mktemp("two")
    data = Path(__file__).parent.parent / "examples" / "two_fmu"
    return (FmuBuilder.build_FMU(data / "allocator.py", dest=dest, needsExecutionTool="false"),
            FmuBuilder.build_FMU(data / "thrustership.py", dest=dest,
                                 needsExecutionTool="false"))


@pytest.fixture(scope="session")
def dead_fmu(tmp_path_factory: pytest.TempPathFactory) -> Path:
    """A ship FMU whose parameters default to 0: it never moves (``tests/data/deadship.py``)."""
    from pythonfmu.builder import FmuBuilder

    return FmuBuilder.build_FMU(Path(__file__).parent / "data" / "deadship.py",
                                dest=tmp_path_factory.mktemp("dead"), needsExecutionTool="false")
