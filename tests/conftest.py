"""Shared fixtures: the plant FMUs are built from source once per test session."""

from __future__ import annotations

import functools
import os
import shutil
import socket
import subprocess
import sys
from collections.abc import Iterator
from pathlib import Path

import pytest

# PythonFMU bound to the installed package before any test runs an FMU it made: such an FMU,
# run in-process, puts its own embedded copy of pythonfmu (in its unpacked folder, removed
# when it terminates) first on the path, and a builder imported after that finds neither its
# binaries nor its sources and makes FMUs without them ("no binary for this platform")
import pythonfmu.builder  # noqa: F401

from fmus.build import build_fmu


@pytest.fixture(autouse=True)
def _plugins_stay_in_their_test() -> Iterator[None]:
    """The nominals a test registers (``--plugin`` in-process) are gone after it, as they are
    after a command ends: a plug-in of one test is not in another's list of known names,
    whichever tests a pytest-xdist worker happens to run before it."""
    from guidance import plugin

    reg, loaded = dict(plugin._REGISTRY), dict(plugin._LOADED)
    done = plugin._builtins_done, plugin._entry_points_done
    yield
    with plugin._lock:
        plugin._REGISTRY.clear()
        plugin._REGISTRY.update(reg)
        plugin._LOADED.clear()
        plugin._LOADED.update(loaded)
        plugin._builtins_done, plugin._entry_points_done = done


@pytest.fixture(scope="session")
def fmu_dir(tmp_path_factory: pytest.TempPathFactory) -> Path:
    return tmp_path_factory.mktemp("fmu")


@pytest.fixture(scope="session")
def fmu2(fmu_dir: Path, tmp_path_factory: pytest.TempPathFactory) -> Path:
    return shared(tmp_path_factory, "fmu2", lambda: build_fmu(fmu_dir, 2))


@pytest.fixture(scope="session")
def fmu3(fmu_dir: Path, tmp_path_factory: pytest.TempPathFactory) -> Path:
    return shared(tmp_path_factory, "fmu3", lambda: build_fmu(fmu_dir, 3))


def _python_fmu(tmp_path_factory: pytest.TempPathFactory, name: str, *sources: Path
                ) -> tuple[Path, ...]:
    """FMUs built with PythonFMU from ``sources``, once for the whole test run."""
    def make() -> tuple[Path, ...]:
        import zipfile

        from pythonfmu.builder import FmuBuilder

        dest = tmp_path_factory.mktemp(name)
        made = tuple(FmuBuilder.build_FMU(src, dest=dest, needsExecutionTool="false")
                     for src in sources)
        for fmu in made:  # a broken build fails here, not as an odd error in a test
            names = zipfile.ZipFile(fmu).namelist()
            assert any(n.startswith("binaries/linux64/") for n in names), (fmu, names)
        return made

    return shared(tmp_path_factory, name, make)


@pytest.fixture(scope="session")
def other_fmu(tmp_path_factory: pytest.TempPathFactory) -> Path:
    """A ship FMU made by another exporter (PythonFMU), with its own names and units."""
    return _python_fmu(tmp_path_factory, "other",
                       Path(__file__).parent / "data" / "othership.py")[0]


@pytest.fixture(scope="session")
def noisy_fmu(tmp_path_factory: pytest.TempPathFactory) -> Path:
    """A ship FMU that reports only its pose, through a noisy sensor
    (``tests/data/noisyship.py``)."""
    return _python_fmu(tmp_path_factory, "noisy",
                       Path(__file__).parent / "data" / "noisyship.py")[0]


@pytest.fixture(scope="session")
def fmu1(fmu_dir: Path, tmp_path_factory: pytest.TempPathFactory) -> Path:
    return shared(tmp_path_factory, "fmu1", lambda: build_fmu(fmu_dir, 1))


@pytest.fixture(scope="session")
def two_fmus(tmp_path_factory: pytest.TempPathFactory) -> tuple[Path, Path]:
    """A plant of two FMUs built here (PythonFMU): a thrust allocator in front of a
    thruster-driven variant of the project's plant (``examples/two_fmu``)."""
    data = Path(__file__).parent.parent / "examples" / "two_fmu"
    a, b = _python_fmu(tmp_path_factory, "two", data / "allocator.py", data / "thrustership.py")
    return a, b


@pytest.fixture(scope="session")
def dead_fmu(tmp_path_factory: pytest.TempPathFactory) -> Path:
    """A ship FMU whose parameters default to 0: it never moves (``tests/data/deadship.py``)."""
    return _python_fmu(tmp_path_factory, "dead",
                       Path(__file__).parent / "data" / "deadship.py")[0]


def shared(tmp_path_factory: pytest.TempPathFactory, name: str, make):  # type: ignore[no-untyped-def]
    """``make()``'s value computed once for the whole test run, however many pytest-xdist
    workers ask (the first computes it under a file lock and pickles it into the run's
    common temporary folder; the others read it): the expensive end-to-end runs several
    test modules check are made once, not once per worker."""
    import fcntl
    import pickle

    base = tmp_path_factory.getbasetemp()
    common = base.parent if os.environ.get("PYTEST_XDIST_WORKER") else base
    path = common / f"shared-{name}.pickle"
    with open(common / f"shared-{name}.lock", "w") as lock:
        fcntl.flock(lock, fcntl.LOCK_EX)
        if path.is_file():
            return pickle.loads(path.read_bytes())
        value = make()
        tmp = path.with_suffix(".part")
        tmp.write_bytes(pickle.dumps(value))
        tmp.replace(path)
        return value


@pytest.fixture(scope="session")
def thesis_results(tmp_path_factory: pytest.TempPathFactory) -> dict:
    """Every case of ``scenarios/thesis.csv`` run once for the whole test run, by id (the
    fourteen ``Result`` objects, run as ``run_scenario`` runs them)."""
    from scenarios.scenario import load, run_scenario

    thesis = Path(__file__).resolve().parent.parent / "scenarios" / "thesis.csv"
    return shared(tmp_path_factory, "thesis",
                  lambda: {sc.id: run_scenario(sc) for sc in load(thesis)})


@pytest.fixture(scope="session")
def cli_study(tmp_path_factory: pytest.TempPathFactory) -> Path:
    """One folder written by two ``shipcosim run`` commands, as a user makes it (once for the
    whole test run; its tests only read it): Imazu 1 and 21 with every output, then the
    thesis cases 7.3.1 and 7.3.1-ship into the same folder (a ``--case`` rerun adds)."""
    from scenarios.cli import main

    root = Path(__file__).resolve().parent.parent / "scenarios"

    def make() -> Path:
        out = tmp_path_factory.mktemp("cli-study") / "out"
        assert main(["run", str(root / "imazu.csv"), "--case", "imazu_1", "--case",
                     "imazu_21", "--out", str(out), "--no-progress"]) == 0
        assert main(["run", str(root / "thesis.csv"), "--case", "7.3.1", "--case",
                     "7.3.1-ship", "--out", str(out), "--no-progress"]) == 0
        return out

    return shared(tmp_path_factory, "cli_study", make)


def clarabel(n: int, m: int, Q, lo=None, hi=None):  # type: ignore[no-untyped-def]
    """The cvxpy + Clarabel reference filter for ``n`` inputs and ``m`` rows, formulated once
    per shape and bounds in this process (formulating and compiling the problem is what
    costs; each solve sets all its parameters anew, so a filter has no memory of earlier
    solves)."""
    import numpy as np

    def key(a):  # type: ignore[no-untyped-def]
        return None if a is None else tuple(np.asarray(a, dtype=float).ravel().tolist())

    return _clarabel(n, m, key(Q), key(lo), key(hi))


@functools.cache
def _clarabel(n: int, m: int, Q: tuple, lo: tuple | None, hi: tuple | None):  # type: ignore[no-untyped-def]
    import numpy as np

    from guidance.qp import CvxpyFilter

    return CvxpyFilter(n, m, np.reshape(Q, (n, n)), lo, hi)


#: the ``dask`` command of this environment (the scheduler and workers are started with it)
DASK = str(Path(sys.executable).with_name("dask"))
#: the environment of the scheduler and workers the tests start: the workers' profiler off, as
#: docs/sweeps.md recommends, and the event loop's health check every second, not every 20 ms
#: (it only times how late the loop runs, for a warning): an idle scheduler and two workers
#: took 8.8 % of a core with the default, 3.0 % so, and a test process keeps its cluster the
#: whole run.  The workers' memory monitor and the scheduler's work stealing every second too,
#: not every 100 ms (no test's run comes near a memory limit, and the scheduler queues the
#: runs to the workers as they free up), and the system monitor every 5 s, not 0.5 s, as the
#: embedded cluster has them (``scenarios.sweep.WORKER_CONFIG``): an idle scheduler then took
#: 0.4 % of a core, not 2.0 %, and an idle worker 0.4 %, not 2.0 % (over 30 s, 2026-12-22)
DASK_ENV = dict(os.environ, DASK_DISTRIBUTED__WORKER__PROFILE__ENABLED="False",
                DASK_DISTRIBUTED__ADMIN__TICK__INTERVAL="1s",
                DASK_DISTRIBUTED__WORKER__MEMORY__MONITOR_INTERVAL="1s",
                DASK_DISTRIBUTED__SCHEDULER__WORK_STEALING_INTERVAL="1s",
                DASK_DISTRIBUTED__ADMIN__SYSTEM_MONITOR__INTERVAL="5s")


def free_port() -> int:
    with socket.socket() as s:
        s.bind(("127.0.0.1", 0))
        return int(s.getsockname()[1])


def wait_for_workers(address: str, n: int, timeout: float = 60.0) -> None:
    """Once the scheduler at ``address`` is up and ``n`` workers (0: none) have joined it."""
    from dask.distributed import Client

    with Client(address, timeout="20s") as c:
        if n:
            c.wait_for_workers(n, timeout=timeout)


def compiled_kernels() -> list[Path]:
    """The folders of this process's compiled kernels in its cache (docs/native.md), built
    here first if need be."""
    from cosim import native as engine
    from guidance import native

    return [engine.built(*engine.engine_spec()).parent, engine.built(*native.spec()).parent]


@pytest.fixture(scope="session")
def cluster(tmp_path_factory: pytest.TempPathFactory) -> Iterator[dict]:
    """``dask scheduler`` and two ``dask worker`` processes (no nanny: a killed worker stays
    dead) on loopback, each worker with its own FMU cache, as on other machines: one cluster
    per test process for the sweep's and the search's tests (none of them kills a worker of
    it: those that kill one start their own, ``tests.test_sweep.own_cluster``)."""
    port = free_port()
    address = f"tcp://127.0.0.1:{port}"
    logs = tmp_path_factory.mktemp("dask")
    procs = [subprocess.Popen([DASK, "scheduler", "--host", "127.0.0.1", "--port", str(port),
                               "--no-dashboard"], stdout=open(logs / "s.log", "w"),
                              stderr=subprocess.STDOUT, env=DASK_ENV)]
    workers = []
    kernels = compiled_kernels()
    for i in range(2):
        for d in kernels:  # the worker's machine has built them before (tests/test_native.py
            shutil.copytree(d, logs / f"cache{i}" / d.name)  # builds them from nothing)
        env = dict(DASK_ENV, SHIPCOSIM_CACHE=str(logs / f"cache{i}"))
        w = subprocess.Popen([DASK, "worker", address, "--nthreads", "1", "--no-nanny",
                              "--no-dashboard", "--host", "127.0.0.1", "--name", f"w{i}"],
                             env=env, stdout=open(logs / f"w{i}.log", "w"),
                             stderr=subprocess.STDOUT)
        workers.append(w)
    procs += workers
    try:
        wait_for_workers(address, 2)
        yield {"address": address, "workers": workers, "logs": logs}
    finally:
        # the workers first: a worker whose scheduler is gone waits to reconnect
        for group in (workers, procs[:1]):
            for p in group:
                p.terminate()
            for p in group:
                try:
                    p.wait(timeout=10)
                except subprocess.TimeoutExpired:
                    p.kill()
