"""Compiled kernels: CPython extensions built from the project's own C on first use, cached
(docs/native.md).

:func:`extension` compiles one C source (with generated headers beside it) into
``$SHIPCOSIM_CACHE/<name>-<hash>/``, keyed by the hash of the source, the headers, the flags and
the interpreter, under the cache's file lock (concurrent first runs build once), and loads it.
It returns ``None`` when the kernels are off (``SHIPCOSIM_NATIVE=0``, :func:`use_native`) or
cannot be built here: no compiler, no Python headers, a compiler error.  A process warns once
why, and the callers run their Python methods, the reference.

The engine's own kernels (the recorder's row and the finite check) are in ``engine.c``
beside this module; the guidance slaves' are in ``guidance/native``.
"""

from __future__ import annotations

import contextlib
import functools
import hashlib
import importlib.machinery
import importlib.util
import os
import subprocess
import sys
import sysconfig
import tempfile
import warnings
from collections.abc import Iterator, Mapping
from pathlib import Path
from types import ModuleType

from cosim.errors import UserError
from cosim.files import cache_dir, locked

#: no ``-Werror`` here: a newer compiler's new warning must not cost a user the kernels (the
#: tests compile with it, tests/test_native.py); no fused multiply-add, so that the kernels
#: compute what the Python reference computes
CFLAGS = ("-std=c99", "-O2", "-fPIC", "-shared", "-Wall", "-Wextra", "-ffp-contract=off",
          "-fno-strict-aliasing")
ENGINE_SOURCE = Path(__file__).with_name("engine.c")

_switch: list[bool] = [os.environ.get("SHIPCOSIM_NATIVE", "1").strip().lower()
                       not in ("0", "off", "no", "false")]


class NativeBuildError(UserError):
    """The kernels could not be compiled here (the message has the compiler's output)."""


def enabled() -> bool:
    """Whether compiled kernels are used (``SHIPCOSIM_NATIVE``, :func:`use_native`)."""
    return _switch[0]


@contextlib.contextmanager
def use_native(on: bool) -> Iterator[None]:
    """Within the block, slaves set up and runs started use the compiled kernels (``True``)
    or their Python methods, the reference (``False``); the tests compare the two so."""
    before = _switch[0]
    _switch[0] = bool(on)
    try:
        yield
    finally:
        _switch[0] = before


def extension(name: str, source: Path, headers: Mapping[str, str] | None = None
              ) -> ModuleType | None:
    """The extension ``name`` built from ``source`` (``headers``: file name to text, written
    beside it), or ``None`` when the kernels are off or cannot be built (one warning)."""
    if not _switch[0]:
        return None
    return _loaded(name, source, tuple(sorted((headers or {}).items())))


def engine_spec() -> tuple[str, Path, dict[str, str]]:
    """The engine's kernels as :func:`extension` and :func:`built` take them: name, source
    and (no) headers."""
    return "_shipcosim_engine", ENGINE_SOURCE, {}


def engine() -> ModuleType | None:
    """The engine's kernels (``engine.c``): the recorder's row and the finite check."""
    return extension(*engine_spec())


@functools.cache
def _loaded(name: str, source: Path, headers: tuple[tuple[str, str], ...]
            ) -> ModuleType | None:
    try:
        return _load(name, built(name, source, dict(headers)))
    except (NativeBuildError, OSError, ImportError) as e:
        _warn(str(e))
        return None


@functools.cache
def _warn(reason: str) -> None:
    warnings.warn(f"shipcosim: the compiled kernels are not available ({reason}); running "
                  "the Python reference (docs/native.md)", RuntimeWarning, stacklevel=5)


def built(name: str, source: Path, headers: Mapping[str, str]) -> Path:
    """The compiled module in the cache, built when missing (under the cache's lock)."""
    text = (source.read_bytes() + "".join(f"{k}\n{v}" for k, v in sorted(headers.items()))
            .encode() + " ".join(CFLAGS).encode() + sys.version.encode())
    d = cache_dir() / f"{name.strip('_')}-{hashlib.sha256(text).hexdigest()[:16]}"
    lib = d / (name + importlib.machinery.EXTENSION_SUFFIXES[0])
    if lib.is_file():
        return lib
    try:
        d.mkdir(parents=True, exist_ok=True)
    except OSError as e:
        raise NativeBuildError(f"cache {d}: cannot create it ({e.strerror})") from None
    with locked(d):
        if not lib.is_file():
            _compile(source, headers, lib)
    return lib


def _compile(source: Path, headers: Mapping[str, str], lib: Path) -> None:
    include = sysconfig.get_paths()["include"]
    if not (Path(include) / "Python.h").is_file():
        raise NativeBuildError(f"no Python headers in {include}")
    for k, v in headers.items():
        (lib.parent / k).write_text(v)
    cc = os.environ.get("CC", "gcc")
    fd, tmp = tempfile.mkstemp(prefix=lib.stem, suffix=".so", dir=lib.parent)
    os.close(fd)
    try:
        proc = subprocess.run([cc, *CFLAGS, f"-I{include}", f"-I{lib.parent}", str(source),
                               "-o", tmp, "-lm"], capture_output=True, text=True, timeout=120)
        if proc.returncode != 0:
            raise NativeBuildError(f"{cc} failed on {source.name}: "
                                   f"{(proc.stderr or proc.stdout).strip()}")
        os.replace(tmp, lib)
    except FileNotFoundError:
        raise NativeBuildError(f"no C compiler {cc!r}") from None
    finally:
        with contextlib.suppress(FileNotFoundError):
            os.unlink(tmp)


def _load(name: str, lib: Path) -> ModuleType:
    loader = importlib.machinery.ExtensionFileLoader(name, str(lib))
    spec = importlib.util.spec_from_file_location(name, lib, loader=loader)
    assert spec is not None
    mod = importlib.util.module_from_spec(spec)
    loader.exec_module(mod)
    return mod
