"""An earlier commit's tree for a benchmark's ``--against REV``: the benchmarks measure it
beside this checkout, each tree's code run from its own folder (docs/sweeps.md, docs/search.md
and the benchmarks' own docstrings say what each compares)."""

from __future__ import annotations

import subprocess
from pathlib import Path

ROOT = Path(__file__).resolve().parent.parent


def export(rev: str, dest: Path) -> Path:
    """The tree of ``rev`` (``git archive``, what the commit holds: no build products, no
    untracked files) extracted into ``dest``, a folder made here; returns ``dest``."""
    dest.mkdir()
    archive = subprocess.run(["git", "-C", str(ROOT), "archive", rev], check=True,
                             capture_output=True).stdout
    subprocess.run(["tar", "-x", "-C", str(dest)], input=archive, check=True)
    return dest
