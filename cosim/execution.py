"""The fixed-step master: one place advances time (after libcosim's ``Execution``).

Per communication step at ``t_k = t0 + k h`` (integer step counter, never ``t += h``):

1. **Publish.**  Inputs take the values on their connections and slaves with direct
   feedthrough compute their outputs at ``t_k``.

   * Gauss–Seidel (default): slave by slave in the order derived from feedthrough, each
     slave's inputs are set just before it publishes, so a chain of feedthrough links is
     resolved within the instant; after the last publish every input is set once more, so
     that each holds its source's value at ``t_k`` whatever the order (no delay anywhere).
   * Jacobi: every input is set first, from the outputs as they stand, then every slave
     publishes.  Outputs without feedthrough are already those at ``t_k``; an output with
     feedthrough still holds its value from ``t_{k-1}``: a **one-step delay on every link
     that leaves a feedthrough output** (the value at ``k = 0`` is the output's start).

2. **Observe.**  Every output is checked to be finite (else :class:`SimulationError` naming
   signal, slave and time); the recorder stores row ``k`` (all signals at ``t_k``, inputs
   being what is applied over the following step); stop conditions are evaluated.

3. **Step.**  Every slave advances from ``t_k`` to ``t_k + h``.

The run ends after the step that reaches ``t_end`` (rounded to whole steps), or when a stop
condition fires at some ``t_k`` (that row is recorded, no step follows).
"""

from __future__ import annotations

import math
import os
import time
from collections.abc import Callable, Mapping, Sequence
from dataclasses import dataclass, field
from pathlib import Path
from typing import Literal

import numpy as np
import pandas as pd

from cosim.slave import Slave, SlaveError
from cosim.system import System

Algorithm = Literal["gauss-seidel", "jacobi"]


class SimulationError(RuntimeError):
    """A run stopped on an error; ``result`` holds everything recorded up to it."""

    def __init__(self, message: str, result: RunResult) -> None:
        super().__init__(message)
        self.result = result


@dataclass(frozen=True)
class StopCondition:
    """Stop the run with ``reason`` when ``predicate(*values of signals)`` is true."""

    reason: str
    signals: tuple[str, ...]
    predicate: Callable[..., bool]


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
        return _atomic(Path(path), lambda p: self.df.to_parquet(p, index=True))


def _atomic(path: Path, write: Callable[[Path], object]) -> Path:
    path.parent.mkdir(parents=True, exist_ok=True)
    tmp = path.with_name(path.name + ".part")
    try:
        write(tmp)
        os.replace(tmp, path)
    finally:
        tmp.unlink(missing_ok=True)
    return path


class Execution:
    """Runs a :class:`~cosim.system.System` with a fixed communication step.

    ``record`` maps a column name to a signal ``"slave.variable"`` (a sequence of signals
    records each under its own name).  Recording goes into arrays preallocated for the whole
    run; the DataFrame is built once at the end.
    """

    def __init__(self, system: System, step: float, t0: float = 0.0,
                 algorithm: Algorithm = "gauss-seidel",
                 record: Mapping[str, str] | Sequence[str] = (),
                 stop: Sequence[StopCondition] = ()) -> None:
        if not (step > 0.0 and math.isfinite(step)):
            raise ValueError(f"communication step {step!r} must be positive and finite")
        if algorithm not in ("gauss-seidel", "jacobi"):
            raise ValueError(f"algorithm {algorithm!r}: choose 'gauss-seidel' or 'jacobi'")
        self.system = system
        self.h = float(step)
        self.t0 = float(t0)
        self.algorithm = algorithm
        self.record = dict(record) if isinstance(record, Mapping) else {s: s for s in record}
        self.stop = tuple(stop)
        self._resolved = {col: system.signal(sig) for col, sig in self.record.items()}
        for c in self.stop:
            for s in c.signals:
                system.signal(s)

    # ------------------------------------------------------------------ plan
    def _transfers(self, slave: Slave) -> list[tuple[list[float], int, list[float], int]]:
        out = []
        for c in self.system.connections:
            if c.dst_slave == slave.name:
                src = self.system.slaves[c.src_slave]
                out.append((slave.u, slave.input_index[c.dst], src.y, src.output_index[c.src]))
        return out

    def run(self, t_end: float, progress: Callable[[float], None] | None = None,
            progress_every: int = 2000) -> RunResult:
        """Set up every slave, run to ``t_end`` (or a stop condition) and terminate them.

        ``progress(t)`` is called every ``progress_every`` steps (for a progress bar)."""
        sys_ = self.system
        h, t0 = self.h, self.t0
        n_steps = max(0, math.ceil((t_end - t0) / h - 1e-9))
        order = [sys_.slaves[n] for n in sys_.order]
        slaves = list(sys_.slaves.values())
        gs = self.algorithm == "gauss-seidel"
        plan = [(s, _compile_transfers(self._transfers(s)),
                 s._publish if s.needs_publish else _no_publish) for s in order]
        all_transfers = _compile_transfers([tr for s in order for tr in self._transfers(s)])
        # recording: whole u / y lists of the slaves that hold a recorded signal
        lists: dict[tuple[str, str], list[float]] = {}
        for s, kind, _ in self._resolved.values():
            lists[(s.name, kind)] = s.u if kind == "u" else s.y
        keys = list(lists)
        # the recorder grows in chunks with the steps actually taken, not with t_end
        cap = min(n_steps + 1, RECORD_CHUNK)
        arrays = [np.full((cap, len(lists[k])), np.nan) for k in keys]
        rec = [(arrays[i], lists[k]) for i, k in enumerate(keys)]
        stops = [(c.reason, self._argument_list(c.signals), c.predicate) for c in self.stop]
        finite_checks = [(s, s.y) for s in slaves if s.y]
        wall0 = time.perf_counter()
        k = 0
        phase, current = "setup", slaves[0] if slaves else None
        reason = "end_time"
        error: str | None = None
        rows = 0
        inf = math.inf
        try:
            for s in slaves:
                current = s
                s.setup(t0)
            while True:
                t = t0 + k * h
                phase = "publish"
                if gs:
                    for s, transfer, pub in plan:
                        current = s
                        transfer()
                        pub(t)
                    all_transfers()  # every input now holds its source's value at t_k
                else:
                    all_transfers()
                    for s, _, pub in plan:
                        current = s
                        pub(t)
                for s, y in finite_checks:
                    tot = sum(y)
                    if tot != tot or tot == inf or tot == -inf:
                        bad = [i for i, x in enumerate(y) if not math.isfinite(x)]
                        if bad:
                            raise _NonFiniteError(
                                f"signal {s.name}.{s.outputs[bad[0]].name} = {y[bad[0]]} is "
                                f"not finite at t = {t:g} s (slave {s.name!r})")
                if k >= cap:
                    cap = min(n_steps + 1, 2 * cap)
                    arrays = [_grown(a, cap) for a in arrays]
                    rec = [(arrays[i], lists[kk]) for i, kk in enumerate(keys)]
                for arr, lst in rec:
                    arr[k] = lst
                rows = k + 1
                hit = None
                for why, args, pred in stops:
                    if pred(*args()):
                        hit = why
                        break
                if hit is not None:
                    reason = hit
                    break
                if k >= n_steps:
                    break
                if progress is not None and k % progress_every == 0:
                    progress(t)
                phase = "do_step"
                for s in slaves:
                    current = s
                    s._do_step(t, h)
                k += 1
        except Exception as e:  # noqa: BLE001 - every failure becomes a SimulationError
            t = t0 + k * h
            if isinstance(e, _NonFiniteError):
                error = str(e)
            else:
                who = current.name if current is not None else "?"
                error = f"{who}.{phase} at t = {t:g} s: {type(e).__name__}: {e}"
            reason = "error"
        finally:
            terminate_all(slaves)
        wall = time.perf_counter() - wall0
        df = self._frame(keys, arrays, rows)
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

    def _argument_list(self, signals: Sequence[str]) -> Callable[[], tuple[float, ...]]:
        """A compiled function returning the current values of ``signals`` as a tuple."""
        env: dict[str, object] = {}
        parts = []
        for j, sig in enumerate(signals):
            s, kind, i = self.system.signal(sig)
            env[f"l{j}"] = s.u if kind == "u" else s.y
            parts.append(f"l{j}[{i}]")
        src = "def args():\n    return (" + ", ".join(parts) + ("," if len(parts) == 1 else "") \
            + ")\n"
        exec(src, env)  # noqa: S102 - generated from resolved indices only
        return env["args"]  # type: ignore[return-value]

    def _frame(self, keys: list[tuple[str, str]], arrays: list[np.ndarray],
               rows: int) -> pd.DataFrame:
        pos = {k: i for i, k in enumerate(keys)}
        data: dict[str, np.ndarray] = {}
        units: dict[str, str] = {}
        for col, (s, kind, i) in self._resolved.items():
            data[col] = arrays[pos[(s.name, kind)]][:rows, i].copy()
            var = s.inputs[i] if kind == "u" else s.outputs[i]
            units[col] = var.unit
        t = self.t0 + np.arange(rows) * self.h
        df = pd.DataFrame(data, index=pd.Index(t, name="t"))
        df.attrs["units"] = units | {"t": "s"}
        return df


def terminate_all(slaves: Sequence[Slave]) -> None:
    """Terminate every slave, even when one of them raises (a signal during its cleanup):
    the first exception is raised after all have been terminated."""
    first: BaseException | None = None
    for s in slaves:
        try:
            s.terminate()
        except BaseException as e:  # noqa: BLE001 - re-raised below, after the others
            first = first or e
    if first is not None:
        raise first


class _NonFiniteError(SlaveError):
    pass


#: rows the recorder allocates at first; it doubles when full
RECORD_CHUNK = 65_536


def _grown(a: np.ndarray, rows: int) -> np.ndarray:
    b = np.full((rows, a.shape[1]), np.nan)
    b[: a.shape[0]] = a
    return b


def record_width(system: System, record: Mapping[str, str] | Sequence[str]) -> int:
    """How many float64 values one recorded row holds (the u/y lists of every slave that
    holds a recorded signal): the memory estimate of a run is ``rows x this x 8`` bytes."""
    rec = dict(record) if isinstance(record, Mapping) else {s: s for s in record}
    lists: dict[tuple[str, str], int] = {}
    for sig in rec.values():
        s, kind, _ = system.signal(sig)
        lists[(s.name, kind)] = len(s.u if kind == "u" else s.y)
    return sum(lists.values())


def _no_publish(t: float) -> None:
    """Stands in for the publish of a slave that has nothing to publish."""


def _compile_transfers(transfers: list[tuple[list[float], int, list[float], int]]
                       ) -> Callable[[], None]:
    """Straight-line code for a list of value transfers ``dst[i] = src[j]`` (names at the
    edge, indices inside: the loop runs no Python loop over connections)."""
    env: dict[str, object] = {}
    ids: dict[int, str] = {}

    def name(lst: list[float]) -> str:
        if id(lst) not in ids:
            ids[id(lst)] = f"b{len(ids)}"
            env[ids[id(lst)]] = lst
        return ids[id(lst)]

    body = [f"    {name(du)}[{di}] = {name(sy)}[{si}]" for du, di, sy, si in transfers]
    src = "def transfer():\n" + ("\n".join(body) if body else "    pass") + "\n"
    exec(src, env)  # noqa: S102 - generated from resolved indices only
    return env["transfer"]  # type: ignore[return-value]
