"""The compiled kernels of the guidance slaves (docs/native.md): built on first use, cached.

:func:`kernels` returns the extension module built from ``kernels.c`` beside this file, or
``None`` when native kernels are off (``SHIPCOSIM_NATIVE=0``, or :func:`use_native`) or cannot
be built here (no compiler or no Python headers: one warning says why, and the slaves run their
Python methods, the reference).  The module is compiled with the plant FMU's compiler flags
(no fused multiply-add, so that it computes what the reference computes) into the FMU cache
(``$SHIPCOSIM_CACHE``), keyed by the hash of its source, the flags and the interpreter, under
the same file lock as the FMU, so concurrent first runs build it once.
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
from collections.abc import Iterator
from pathlib import Path
from types import ModuleType

from fmus.build import BuildError, cache_dir, locked

SOURCE = Path(__file__).with_name("kernels.c")
NAME = "_shipcosim_kernels"
#: no ``-Werror`` here: a newer compiler's new warning must not cost a user the kernels (the
#: tests compile with it, tests/test_native.py)
CFLAGS = ("-std=c99", "-O2", "-fPIC", "-shared", "-Wall", "-Wextra", "-ffp-contract=off",
          "-fno-strict-aliasing")

_switch: list[bool] = [os.environ.get("SHIPCOSIM_NATIVE", "1").strip() not in ("0", "off",
                                                                               "no", "false")]


class NativeBuildError(BuildError):
    """The kernels could not be compiled here (the message has the compiler's output)."""


def enabled() -> bool:
    """Whether the slaves use the compiled kernels (``SHIPCOSIM_NATIVE``, :func:`use_native`)."""
    return _switch[0]


@contextlib.contextmanager
def use_native(on: bool) -> Iterator[None]:
    """Within the block, slaves set up use the compiled kernels (``True``) or their Python
    methods, the reference (``False``); the tests compare the two this way."""
    before = _switch[0]
    _switch[0] = bool(on)
    try:
        yield
    finally:
        _switch[0] = before


def kernels() -> ModuleType | None:
    """The kernel module when native kernels are on and can be built, else ``None``."""
    if not _switch[0]:
        return None
    return _loaded()


@functools.cache
def _loaded() -> ModuleType | None:
    try:
        return _load(built())
    except (NativeBuildError, OSError, ImportError) as e:
        warnings.warn(f"shipcosim: the compiled guidance kernels are not available ({e}); "
                      "running the Python reference (docs/native.md)", RuntimeWarning,
                      stacklevel=3)
        return None


@functools.cache
def ship_rhs_header() -> str:
    """``ship_rhs(P, S, T, DS)``: the plant's state derivatives in C, generated from the
    expression strings of :mod:`fmus.model` (those the plant FMU and :mod:`fmus.oracle`
    evaluate); ``P`` in the order of ``model.PARAMETERS``, ``S`` of ``model.STATES``, ``T`` of
    ``model.INPUTS``."""
    from fmus import model

    lines = ["/* Generated from fmus/model.py by guidance/native/__init__.py: do not edit. */",
             f"#define SHIP_NP {len(model.PARAMETERS)}",
             "static void ship_rhs(const double *P_, const double *S_, const double *T_, "
             "double *DS_)", "{"]
    lines += [f"    const double {st} = S_[{i}];" for i, st in enumerate(model.STATES)]
    lines += [f"    const double {v.name} = P_[{j}];" for j, v in enumerate(model.PARAMETERS)]
    lines += [f"    const double {v.name} = T_[{k}];" for k, v in enumerate(model.INPUTS)]
    lines += [f"    const double {name} = {expr};" for name, expr in model.EQUATIONS]
    names = [*model.STATES, *(v.name for v in model.PARAMETERS),
             *(v.name for v in model.INPUTS), *(n for n, _ in model.EQUATIONS)]
    lines += [f"    (void){n};" for n in names]
    lines += [f"    DS_[{i}] = {model.DERIVATIVES[st]};" for i, st in enumerate(model.STATES)]
    return "\n".join([*lines, "}", ""])


def _key() -> str:
    text = (SOURCE.read_bytes() + ship_rhs_header().encode() + " ".join(CFLAGS).encode()
            + sys.version.encode())
    return hashlib.sha256(text).hexdigest()[:16]


def built() -> Path:
    """The compiled module in the cache, built when missing (under the cache's lock)."""
    suffix = importlib.machinery.EXTENSION_SUFFIXES[0]
    d = cache_dir() / f"kernels-{_key()}"
    lib = d / (NAME + suffix)
    if lib.is_file():
        return lib
    d.mkdir(parents=True, exist_ok=True)
    with locked(d):
        if not lib.is_file():
            _compile(lib)
    return lib


def _compile(lib: Path) -> None:
    include = sysconfig.get_paths()["include"]
    if not (Path(include) / "Python.h").is_file():
        raise NativeBuildError(f"no Python headers in {include}")
    cc = os.environ.get("CC", "gcc")
    header = lib.parent / "ship_rhs.h"
    header.write_text(ship_rhs_header())
    fd, tmp = tempfile.mkstemp(prefix=NAME, suffix=".so", dir=lib.parent)
    os.close(fd)
    try:
        proc = subprocess.run([cc, *CFLAGS, f"-I{include}", f"-I{lib.parent}", str(SOURCE),
                               "-o", tmp, "-lm"],
                              capture_output=True, text=True, timeout=120)
        if proc.returncode != 0:
            raise NativeBuildError(f"{cc} failed on {SOURCE.name}: "
                                   f"{(proc.stderr or proc.stdout).strip()}")
        os.replace(tmp, lib)
    except FileNotFoundError:
        raise NativeBuildError(f"no C compiler {cc!r}") from None
    finally:
        with contextlib.suppress(FileNotFoundError):
            os.unlink(tmp)


def _load(lib: Path) -> ModuleType:
    loader = importlib.machinery.ExtensionFileLoader(NAME, str(lib))
    spec = importlib.util.spec_from_file_location(NAME, lib, loader=loader)
    assert spec is not None
    mod = importlib.util.module_from_spec(spec)
    loader.exec_module(mod)
    return mod
