"""SIGINT and SIGTERM, handled so that an interrupted run cleans up and says what it finished.

After :func:`install`, the first SIGINT or SIGTERM only records itself: the execution polls
:func:`requested` once per step (in ``Execution.run``) and the study
between cases, and each raises :class:`KeyboardInterrupt` at that well-defined point, so that
no cleanup is cut in half and no exception is lost in a finalizer.  A second signal raises at
once (the user insists).  :func:`deferred` holds both signals back for a few critical
instructions; :func:`remove_tree` finishes a removal even when a signal arrives during it.
"""

from __future__ import annotations

import contextlib
import shutil
import signal
from collections.abc import Callable, Iterator
from pathlib import Path
from typing import Any

_SIGNALS: dict[int, str] = {int(signal.SIGINT): "SIGINT", int(signal.SIGTERM): "SIGTERM"}
_received: list[str] = []


def _handler(signum: int, frame: Any) -> None:
    name = _SIGNALS.get(signum, str(signum))
    _received.append(name)
    if len(_received) > 1:
        raise KeyboardInterrupt(name)


def check() -> None:
    """Raise :class:`KeyboardInterrupt` (with the signal's name) if a signal came."""
    if _received:
        raise KeyboardInterrupt(_received[0])


def install() -> Callable[[], None]:
    """Install the handlers (main thread only; elsewhere nothing happens); returns a function
    that restores the previous ones."""
    _received.clear()
    old: dict[int, Any] = {}
    try:
        for s in _SIGNALS:
            old[s] = signal.signal(s, _handler)
    except ValueError:  # not the main thread
        pass

    def restore() -> None:
        for s, h in old.items():
            signal.signal(s, h)

    return restore


def requested() -> str | None:
    """The name of the first signal received since :func:`install`, or ``None``."""
    return _received[0] if _received else None


@contextlib.contextmanager
def deferred() -> Iterator[None]:
    """Hold SIGINT and SIGTERM back until the block is done."""
    sigs = set(_SIGNALS)
    try:
        old = signal.pthread_sigmask(signal.SIG_BLOCK, sigs)
    except (AttributeError, ValueError, OSError):  # no such call here
        yield
        return
    try:
        yield
    finally:
        signal.pthread_sigmask(signal.SIG_SETMASK, old)


def remove_tree(path: str | Path) -> None:
    """``rmtree`` that finishes even when SIGINT arrives during it, then re-raises."""
    try:
        shutil.rmtree(path, ignore_errors=True)
    except KeyboardInterrupt:
        shutil.rmtree(path, ignore_errors=True)
        raise
