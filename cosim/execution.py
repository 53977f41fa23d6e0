"""The fixed-step master: one place advances time (after libcosim's ``Execution``).

Per communication step at ``t_k = t0 + k h`` (integer step counter, never ``t += h``):

1. **Publish** (the :mod:`~cosim.algorithms` algorithm): inputs take the values on their
   connections and slaves with direct feedthrough compute their outputs at ``t_k``.
2. **Observe** (the :mod:`~cosim.observers`, in order): every output is checked to be finite,
   the recorder stores row ``k`` (all signals at ``t_k``, inputs being what is applied over the
   following step), the stop rules are evaluated, progress is reported.
3. **Step**: every slave advances from ``t_k`` to ``t_k + h``.

The run ends after the step that reaches ``t_end`` (rounded to whole steps), or when a stop
rule fires at some ``t_k`` (that row is recorded, no step follows).  ``docs/master.md``.
"""

from __future__ import annotations

import math
import os
import time
from collections.abc import Callable, Mapping, Sequence
from dataclasses import dataclass, field
from pathlib import Path

import pandas as pd

from cosim import interrupt
from cosim.algorithms import Algorithm, Where, algorithm
from cosim.errors import RunError, UserError
from cosim.files import atomic_write
from cosim.observers import (
    RECORD_CHUNK,
    FiniteCheck,
    NonFiniteError,
    Observer,
    Progress,
    Recorder,
    StopCondition,
    StopRules,
)
from cosim.slave import Slave
from cosim.system import System

__all__ = ["Execution", "RunResult", "SimulationError", "StopCondition", "RECORD_CHUNK",
           "record_width", "terminate_all"]


class SimulationError(RunError):
    """A run stopped on an error; ``result`` holds everything recorded up to it."""

    def __init__(self, message: str, result: RunResult) -> None:
        super().__init__(message)
        self.result = result


@dataclass
class RunResult:
    """What a run leaves: the recorded DataFrame and how the run ended."""

    df: pd.DataFrame
    stop_reason: str
    steps: int
    wall_s: float
    error: str | None = None
    extra: dict[str, object] = field(default_factory=dict)

    @property
    def partial(self) -> bool:
        """True when the run stopped on an error."""
        return self.error is not None

    def to_csv(self, path: str | os.PathLike[str]) -> Path:
        """Write the time series as CSV (atomically: written aside, then renamed)."""
        return _atomic(Path(path), lambda p: self.df.to_csv(p, index=True))

    def to_parquet(self, path: str | os.PathLike[str]) -> Path:
        """Write the time series as Parquet with the units in its metadata (atomically)."""
        # float series gain nothing from dictionary encoding, which triples the write time
        return _atomic(Path(path), lambda p: self.df.to_parquet(p, index=True,
                                                                  use_dictionary=False))


def _atomic(path: Path, write: Callable[[Path], object]) -> Path:
    path.parent.mkdir(parents=True, exist_ok=True)
    return atomic_write(path, write)


class Execution:
    """Runs a :class:`~cosim.system.System` with a fixed communication step.

    ``algorithm`` is ``"gauss-seidel"`` (default), ``"jacobi"`` or an
    :class:`~cosim.algorithms.Algorithm`; ``record`` maps a column name to a signal
    ``"slave.variable"`` (a sequence of signals records each under its own name); ``stop``
    holds the stop rules; ``observers`` are further :class:`~cosim.observers.Observer` s,
    called after the built-in ones.
    """

    def __init__(self, system: System, step: float, t0: float = 0.0,
                 algorithm: str | Algorithm = "gauss-seidel",
                 record: Mapping[str, str] | Sequence[str] = (),
                 stop: Sequence[StopCondition] = (),
                 observers: Sequence[Observer] = ()) -> None:
        if not (step > 0.0 and math.isfinite(step)):
            raise UserError(f"communication step {step!r} must be positive and finite")
        self.system = system
        self.h = float(step)
        self.t0 = float(t0)
        self.algorithm = _algorithm(algorithm)
        self.recorder = Recorder(record)
        self.record = self.recorder.record
        self.stop_rules = StopRules(stop)
        self.observers = tuple(observers)
        for sig in self.record.values():
            system.signal(sig)
        self.stop_rules.check(system)

    def run(self, t_end: float, progress: Callable[[float], None] | None = None,
            progress_every: int = 2000) -> RunResult:
        """Set up every slave, run to ``t_end`` (or a stop rule) and terminate them.

        ``progress(t)`` is called every ``progress_every`` steps (for a progress bar)."""
        h, t0 = self.h, self.t0
        n = max(0, math.ceil((t_end - t0) / h - 1e-9))
        observers = [FiniteCheck(), self.recorder, self.stop_rules, *self.observers]
        if progress is not None:
            observers.append(Progress(progress, progress_every))
        slaves = list(self.system.slaves.values())
        where, k, reason, error = Where(), 0, "end_time", None
        wall0 = time.perf_counter()
        try:
            self._setup(slaves, where)
            publish, step = self.algorithm.plan(self.system, where)
            observe = _first_reason([hk for o in observers
                                     if (hk := o.start(self.system, n, t0, h))])
            received = interrupt._received  # SIGINT/SIGTERM, polled once per step
            while True:
                t = t0 + k * h
                publish(t)
                if received:
                    raise KeyboardInterrupt(received[0])
                hit = observe(k, t)
                if hit is not None or k >= n:
                    reason = hit or reason
                    break
                step(t, h)
                k += 1
        except Exception as e:
            reason, error = "error", _describe(e, where, t0 + k * h, slaves)
        finally:
            terminate_all(slaves)
        return self._result(reason, error, time.perf_counter() - wall0)

    def _setup(self, slaves: list[Slave], where: Where) -> None:
        where.phase = "setup"
        for s in slaves:
            s.setup(self.t0)

    def _result(self, reason: str, error: str | None, wall: float) -> RunResult:
        df = self.recorder.frame()
        rows = self.recorder.rows
        df.attrs["stop_reason"] = reason
        df.attrs["partial"] = error is not None
        if error is not None:
            df.attrs["error"] = error
        result = RunResult(df, reason, max(rows - 1, 0), wall, error)
        if error is not None:
            raise SimulationError(f"run stopped on an error after {rows} recorded rows "
                                  f"(partial results kept in .result): {error}",
                                  result) from None
        return result


def _algorithm(spec: str | Algorithm) -> Algorithm:
    return algorithm(spec)


def _first_reason(hooks: list[Callable[[int, float], str | None]]
                  ) -> Callable[[int, float], str | None]:
    """One straight-line function calling the hooks in order; the first reason wins."""
    env: dict[str, object] = {f"h{i}": hk for i, hk in enumerate(hooks)}
    body = "".join(f"    r = h{i}(k, t)\n    if r is not None:\n        return r\n"
                   for i in range(len(hooks)))
    exec(f"def observe(k, t):\n{body}    return None\n", env)
    return env["observe"]  # type: ignore[return-value]


def _describe(e: Exception, where: Where, t: float, slaves: Sequence[Slave]) -> str:
    if isinstance(e, NonFiniteError):
        return str(e)
    who = _culprit(e, slaves)
    return f"{who}.{where.phase} at t = {t:g} s: {type(e).__name__}: {e}"


def _culprit(e: BaseException, slaves: Sequence[Slave]) -> str:
    """The slave whose method raised ``e``: the outermost frame of the traceback whose
    ``self`` is one of the slaves (an adapter slave before the FMU slave it wraps)."""
    ids = {id(s): s.name for s in slaves}
    tb = e.__traceback__
    while tb is not None:
        me = tb.tb_frame.f_locals.get("self")
        if id(me) in ids:
            return ids[id(me)]
        tb = tb.tb_next
    return "?"


def record_width(system: System, record: Mapping[str, str] | Sequence[str]) -> int:
    """How many float64 values one recorded row holds for ``record`` on ``system``."""
    return Recorder(record).width(system)


def terminate_all(slaves: Sequence[Slave]) -> None:
    """Terminate every slave, even when one of them raises (a signal during its cleanup):
    the first exception is raised after all have been terminated."""
    first: BaseException | None = None
    for s in slaves:
        try:
            s.terminate()
        except BaseException as e:
            first = first or e
    if first is not None:
        raise first
