"""Observers of an execution (after libcosim's ``observer``): the finite-value check, the
recorder, the stop rules and progress.  Each observer hands the run loop one callable per
run, ``hook(k, t)``, called after the publishes of step ``k`` at ``t = t0 + k h``; a hook
returns a stop reason to end the run there (that row is recorded), or ``None``.
"""

from __future__ import annotations

import math
from collections.abc import Callable, Mapping, Sequence
from dataclasses import dataclass

import numpy as np
import pandas as pd

from cosim import native
from cosim.slave import Slave, SlaveError
from cosim.system import System

Hook = Callable[[int, float], "str | None"]

#: rows the recorder allocates at first; it doubles when full (never sized by t_end)
RECORD_CHUNK = 16_384


class Observer:
    """Base: ``start`` returns the per-step hook (or ``None`` to observe nothing)."""

    def start(self, system: System, n_steps: int, t0: float, h: float) -> Hook | None:
        raise NotImplementedError


class NonFiniteError(SlaveError):
    """An output of a slave became NaN or infinite."""


class FiniteCheck(Observer):
    """Every output of every slave must be finite; else :class:`NonFiniteError` naming the
    signal, the slave and the time."""

    def start(self, system: System, n_steps: int, t0: float, h: float) -> Hook:
        checks = [(s, s.y) for s in system.slaves.values() if s.y]
        inf = math.inf
        eng = native.engine()
        if eng is not None:  # the compiled check (docs/native.md), the same message
            lists, first = tuple(y for _, y in checks), eng.nonfinite

            def fast(k: int, t: float) -> None:
                j = first(lists)
                if j >= 0:
                    s, y = checks[j]
                    _check_finite(s, y, t)
                return None
            return fast

        def hook(k: int, t: float) -> None:
            for s, y in checks:
                tot = sum(y)
                if tot != tot or tot == inf or tot == -inf:
                    _check_finite(s, y, t)
            return None

        return hook


def _check_finite(s: Slave, y: list[float], t: float) -> None:
    """:class:`NonFiniteError` naming the first output of ``s`` that is not finite at ``t``."""
    bad = [i for i, x in enumerate(y) if not math.isfinite(x)]
    if bad:
        raise NonFiniteError(f"signal {s.name}.{s.outputs[bad[0]].name} = {y[bad[0]]} is not "
                             f"finite at t = {t:g} s (slave {s.name!r})")


class Units(dict[str, str]):
    """The units of a recorded frame's columns (``df.attrs["units"]``), shared by the frames
    pandas derives from it: pandas deep-copies ``attrs`` on every column access, which with
    thousands of columns (a thousand targets) made each access copy thousands of entries.
    It is never changed in place; a copy is ``Units(u)``."""

    def __deepcopy__(self, memo: dict[int, object]) -> Units:
        return self


class Recorder(Observer):
    """Records ``{column: "slave.variable"}`` at every step into arrays that grow in chunks
    with the steps taken; :meth:`frame` builds the DataFrame once at the end, indexed by ``t``
    with the units in ``df.attrs["units"]``."""

    def __init__(self, record: Mapping[str, str] | Sequence[str]) -> None:
        self.record = dict(record) if isinstance(record, Mapping) else {s: s for s in record}
        self.rows = 0
        self._resolved: dict[str, tuple[Slave, str, int]] = {}  # until start: nothing recorded
        self._t0 = self._h = 0.0

    def start(self, system: System, n_steps: int, t0: float, h: float) -> Hook:
        self._resolved = {col: system.signal(sig) for col, sig in self.record.items()}
        lists: dict[tuple[str, str], list[float]] = {}
        for s, kind, _ in self._resolved.values():
            lists[(s.name, kind)] = s.u if kind == "u" else s.y
        self._keys = keys = list(lists)
        #: where each list starts in a recorded row (the lists side by side)
        self._offset, at = {}, 0
        for key in keys:
            self._offset[key] = at
            at += len(lists[key])
        self._t0, self._h, self.rows = t0, h, 0
        self._last = n_steps + 1
        self.cap = min(self._last, RECORD_CHUNK)
        # rows past self.rows are never read: np.empty costs no page faults until written
        self.arr = np.empty((self.cap, at))
        self.addr = int(self.arr.ctypes.data)
        eng = native.engine()
        if eng is not None and at:  # the compiled row (docs/native.md): the lists copied in C
            rec, width, ordered = eng.record, at, tuple(lists[key] for key in keys)

            def fast(k: int, t: float) -> None:
                if k >= self.cap:
                    self.grow()
                rec(self.addr, width, k, ordered)
                self.rows = k + 1
            return fast
        # one row = the lists concatenated, stored with one numpy assignment (generated code)
        env: dict[str, object] = {f"l{i}": lists[key] for i, key in enumerate(keys)}
        env["R"] = self
        joined = " + ".join(f"l{i}" for i in range(len(keys))) or "[]"
        exec("def hook(k, t):\n    if k >= R.cap:\n        R.grow()\n"
             f"    R.arr[k] = {joined}\n    R.rows = k + 1\n", env)
        return env["hook"]  # type: ignore[return-value]

    def grow(self) -> None:
        """Double the rows (up to the run's last row), keeping what is recorded."""
        self.cap = min(self._last, 2 * self.cap)
        b = np.empty((self.cap, self.arr.shape[1]))
        b[: self.arr.shape[0]] = self.arr
        self.arr = b
        self.addr = int(b.ctypes.data)

    def width(self, system: System) -> int:
        """Values kept per row for ``system`` (the u/y lists of every slave that holds a
        recorded signal): a run's recording needs ``rows x width x 8`` bytes."""
        lists: dict[tuple[str, str], int] = {}
        for sig in self.record.values():
            s, kind, _ = system.signal(sig)
            lists[(s.name, kind)] = len(s.u if kind == "u" else s.y)
        return sum(lists.values())

    def frame(self) -> pd.DataFrame:
        """The recorded rows as a DataFrame indexed by ``t`` [s]."""
        data: dict[str, np.ndarray] = {}
        units: dict[str, str] = {}
        for col, (s, kind, i) in self._resolved.items():
            data[col] = self.arr[: self.rows, self._offset[(s.name, kind)] + i].copy()
            var = s.inputs[i] if kind == "u" else s.outputs[i]
            units[col] = var.unit
        if not self._resolved:  # the run failed before it started recording: no rows
            data = {col: np.empty(0) for col in self.record}
        t = self._t0 + np.arange(self.rows) * self._h
        df = pd.DataFrame(data, index=pd.Index(t, name="t"))
        df.attrs["units"] = Units(units | {"t": "s"})
        return df


@dataclass(frozen=True)
class StopCondition:
    """Stop the run with ``reason`` when ``predicate(*values of signals)`` is true."""

    reason: str
    signals: tuple[str, ...]
    predicate: Callable[..., bool]


class StopRules(Observer):
    """Ends the run at the first step where one of the conditions holds."""

    def __init__(self, conditions: Sequence[StopCondition]) -> None:
        self.conditions = tuple(conditions)

    def check(self, system: System) -> None:
        """Resolve every signal now (an unknown one is an error before the run)."""
        for c in self.conditions:
            for s in c.signals:
                system.signal(s)

    def start(self, system: System, n_steps: int, t0: float, h: float) -> Hook | None:
        if not self.conditions:
            return None
        # one generated function: each predicate on its signals' current values, in order
        env: dict[str, object] = {}
        lines = []
        for j, c in enumerate(self.conditions):
            args = []
            for m, sig in enumerate(c.signals):
                s, kind, i = system.signal(sig)
                env[f"l{j}_{m}"] = s.u if kind == "u" else s.y
                args.append(f"l{j}_{m}[{i}]")
            env[f"p{j}"], env[f"r{j}"] = c.predicate, c.reason
            lines.append(f"    if p{j}({', '.join(args)}):\n        return r{j}\n")
        exec("def hook(k, t):\n" + "".join(lines) + "    return None\n", env)
        return env["hook"]  # type: ignore[return-value]


class Progress(Observer):
    """Calls ``callback(t)`` every ``every`` steps (for a progress bar)."""

    def __init__(self, callback: Callable[[float], None], every: int = 2000) -> None:
        self.callback, self.every = callback, max(1, int(every))

    def start(self, system: System, n_steps: int, t0: float, h: float) -> Hook:
        cb, every = self.callback, self.every

        def hook(k: int, t: float) -> None:
            if k % every == 0:
                cb(t)
            return None

        return hook
