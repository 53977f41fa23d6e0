"""Small file-system helpers shared by the layers (the FMU build, the engine's exports, the
study's outputs and sweeps)."""

from __future__ import annotations

import os
import tempfile
from collections.abc import Callable
from pathlib import Path

from cosim.interrupt import deferred


def writable_dir(path: str | os.PathLike[str], label: str, error: type[Exception]) -> Path:
    """``path`` as a directory that exists (created if need be) and can be written, resolved;
    else ``error`` with one line naming it (``--out x: exists and is not a directory``)."""
    o = Path(path)
    if o.exists() and not o.is_dir():
        raise error(f"{label} {path}: exists and is not a directory")
    try:
        o.mkdir(parents=True, exist_ok=True)
    except OSError as e:
        raise error(f"{label} {path}: cannot create the directory ({e.strerror})") from None
    if not os.access(o, os.W_OK | os.X_OK):
        raise error(f"{label} {path}: the directory is not writable")
    return o.resolve()


def umask() -> int:
    """The process's file-mode creation mask (read without changing it for good)."""
    m = os.umask(0o022)
    os.umask(m)
    return m


def atomic_write(path: str | os.PathLike[str], write: Callable[[Path], object]) -> Path:
    """Write ``path`` whole or not at all: ``write(tmp)`` fills a fresh hidden file beside it
    (its name ends in the target's suffix, so writers that go by the extension work), which
    gets the permissions of the umask and is renamed onto ``path`` with SIGINT and SIGTERM
    held back.  The temporary file never stays behind, whatever ``write`` raises."""
    target = Path(path)
    fd, name = tempfile.mkstemp(prefix=f".{target.name}.", suffix=".part" + target.suffix,
                                dir=target.parent)
    os.close(fd)
    tmp = Path(name)
    try:
        os.chmod(tmp, 0o666 & ~umask())
        write(tmp)
        with deferred():
            os.replace(tmp, target)
    finally:
        tmp.unlink(missing_ok=True)
    return target
