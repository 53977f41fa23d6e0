"""Build the plant FMU from source: generate, compile with gcc (warnings are errors), zip.

The archive is reproducible: entries in a fixed order with a fixed timestamp, and the shared
library compiled from generated C that depends only on :mod:`fmus.model`.
"""

from __future__ import annotations

import functools
import hashlib
import os
import shutil
import subprocess
import tempfile
import zipfile
from pathlib import Path

from cosim.errors import UserError
from cosim.files import atomic_write, cache_dir, locked, writable_dir
from fmus import generate
from fmus.fmi3 import header_dir

CFLAGS = ("-std=c99", "-O2", "-fPIC", "-shared", "-pthread", "-Wall", "-Wextra", "-Werror",
          "-ffp-contract=off", "-fvisibility=default")
_EPOCH = (1980, 1, 1, 0, 0, 0)
_NAMES = {1: "ShipPlant-fmi1.fmu", 2: "ShipPlant.fmu", 3: "ShipPlant-fmi3.fmu"}


class BuildError(UserError):
    """The FMU cannot be built here: no C compiler, an output path that cannot be written, or
    the compiler rejected the generated source (its output is in the message)."""


def _platform_dir(fmi_version: int) -> str:
    import fmpy

    return fmpy.platform if fmi_version in (1, 2) else fmpy.platform_tuple


def build_fmu(out_dir: str | os.PathLike[str], fmi_version: int = 2,
              cc: str | None = None, label: str = "out_dir") -> Path:
    """Generate, compile and package the plant FMU; return the path of the ``.fmu``.

    ``fmi_version`` is 1, 2 or 3; the file is ``ShipPlant.fmu`` (FMI 2.0),
    ``ShipPlant-fmi3.fmu`` (FMI 3.0) or ``ShipPlant-fmi1.fmu`` (FMI 1.0 Co-Simulation) in
    ``out_dir``.  The archive is written next to its final
    name and renamed into place, so a failed build leaves no half-written FMU.  An
    ``out_dir`` that cannot be written is a :class:`BuildError` naming it as ``label`` (the
    command line passes its flag; docs/outputs.md).
    """
    if fmi_version not in (1, 2, 3):
        raise BuildError(f"fmi_version must be 1, 2 or 3, not {fmi_version!r}")
    cc = cc or os.environ.get("CC", "gcc")
    if shutil.which(cc) is None:
        raise BuildError(f"C compiler {cc!r} not found on PATH (set CC or install gcc)")
    out = writable_dir(out_dir, label, BuildError)
    name = _NAMES[fmi_version]
    target = out / name
    with tempfile.TemporaryDirectory(prefix="shipfmu-") as tmp:
        src = Path(tmp)
        md, c = generate.write_sources(src, fmi_version)
        lib = src / f"{generate.MODEL_IDENTIFIER}.so"
        cmd = [cc, *CFLAGS, "-I", str(header_dir()), "-o", str(lib), str(c), "-lm"]
        try:
            proc = subprocess.run(cmd, capture_output=True, text=True)
        except OSError as e:
            raise BuildError(f"C compiler {cc!r} cannot be run ({e.strerror})") from None
        if proc.returncode != 0:
            raise BuildError(f"{' '.join(cmd)} failed: {proc.stderr.strip()}")
        files = [
            ("modelDescription.xml", md),
            (f"binaries/{_platform_dir(fmi_version)}/{lib.name}", lib),
            (f"sources/{c.name}", c),
        ]
        if fmi_version == 3:
            files.append(("sources/buildDescription.xml", _build_description(src, c.name)))
        _zip_into_place(files, out, name)
    return target


def _build_description(src: Path, c_name: str) -> Path:
    """FMI 3.0's ``sources/buildDescription.xml`` for the one C file."""
    bd = src / "buildDescription.xml"
    bd.write_text(
        '<?xml version="1.0" encoding="UTF-8"?>\n'
        '<fmiBuildDescription fmiVersion="3.0">\n'
        f'  <BuildConfiguration modelIdentifier="{generate.MODEL_IDENTIFIER}">\n'
        '    <SourceFileSet language="C99">\n'
        f'      <SourceFile name="{c_name}"/>\n'
        "    </SourceFileSet>\n"
        "  </BuildConfiguration>\n"
        "</fmiBuildDescription>\n")
    return bd


def _zip_into_place(files: list[tuple[str, Path]], out: Path, name: str) -> None:
    """The reproducible archive (fixed order and timestamps), written aside and renamed to
    ``out/name`` with the permissions of the umask."""
    def write(partial: Path) -> None:
        with zipfile.ZipFile(partial, "w", zipfile.ZIP_DEFLATED) as z:
            for arc, path in files:
                info = zipfile.ZipInfo(arc, date_time=_EPOCH)
                info.compress_type = zipfile.ZIP_DEFLATED
                info.external_attr = 0o644 << 16
                z.writestr(info, path.read_bytes())

    atomic_write(out / name, write)


@functools.cache
def _source_key(fmi_version: int) -> str:
    """Hash of the generated sources and the compiler flags (fixed within a process)."""
    return hashlib.sha256((generate.model_description(fmi_version)
                           + generate.c_source(fmi_version) + " ".join(CFLAGS))
                          .encode()).hexdigest()[:16]


def _sha256(path: Path) -> str:
    h = hashlib.sha256()
    with open(path, "rb") as f:
        for block in iter(lambda: f.read(1 << 20), b""):
            h.update(block)
    return h.hexdigest()


def _valid(fmu: Path, sums: Path) -> bool:
    try:
        return fmu.is_file() and sums.read_text().split()[0] == _sha256(fmu)
    except (OSError, IndexError):
        return False


def cached_fmu(fmi_version: int = 2) -> Path:
    """The plant FMU built from the current model definition, built once and reused
    (``docs/outputs.md``, *The FMU cache*).

    The cache key hashes the generated sources and the compiler flags, so a change to
    :mod:`fmus.model` or the generator builds a fresh FMU.  Beside the FMU lies its SHA-256;
    an FMU that does not match it (truncated, edited) is rebuilt.  Building happens under a
    file lock, so concurrent first runs build once and never see a half-written file."""
    d = cache_dir() / f"fmi{fmi_version}-{_source_key(fmi_version)}"
    name = _NAMES[fmi_version]
    fmu, sums = d / name, d / (name + ".sha256")
    if _valid(fmu, sums):
        return fmu
    try:
        d.mkdir(parents=True, exist_ok=True)
    except OSError as e:
        raise BuildError(f"FMU cache {d}: cannot create it ({e.strerror}); set "
                         "SHIPCOSIM_CACHE to a writable folder") from None
    with locked(d):
        if not _valid(fmu, sums):
            build_fmu(d, fmi_version)
            digest = f"{_sha256(fmu)}  {name}\n"
            atomic_write(sums, lambda p: p.write_text(digest))
    return fmu
