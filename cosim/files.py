"""Small file-system helpers shared by the layers (the FMU build and the study's outputs)."""

from __future__ import annotations

import os
from pathlib import Path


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
