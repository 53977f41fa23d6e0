"""Small file-system helpers shared by the layers (the FMU build, the engine's exports, the
study's outputs and sweeps)."""

from __future__ import annotations

import contextlib
import fcntl
import os
import stat
import tempfile
import xml.etree.ElementTree as ET
from collections.abc import Callable, Iterator
from pathlib import Path

from cosim.errors import ShipCosimError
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
    _readable(o, label, path, error)
    return o.resolve()


def _readable(o: Path, label: str, path: object, error: type[Exception]) -> None:
    """An output folder can be listed: the commands read back what they wrote there (the
    case folders a summary is made from, a sweep's rows, a search's files)."""
    if not os.access(o, os.R_OK):
        raise error(f"{label} {path}: the directory cannot be read (it is writable, but a "
                    "command reads back what it wrote there: give it read permission)")


def existing_outputs(path: Path) -> Path:
    """``path``, or its nearest folder that exists (``--out`` is made only later)."""
    while not path.exists() and path != path.parent:
        path = path.parent
    return path


def creatable_dir(path: str | os.PathLike[str], label: str, error: type[Exception]) -> Path:
    """``path`` resolved, checked as :func:`writable_dir` checks it but creating nothing: a
    directory, or a path whose nearest existing folder can be written; else ``error`` with one
    line naming it (``--out x: exists and is not a directory``)."""
    o = Path(path)
    if o.exists() and not o.is_dir():
        raise error(f"{label} {path}: exists and is not a directory")
    root = o.resolve()
    where = existing_outputs(root)
    if not (where.is_dir() and os.access(where, os.W_OK | os.X_OK)):
        raise error(f"{label} {path}: cannot create the directory ({where} is not a "
                    "writable directory)")
    if root.is_dir():
        _readable(root, label, path, error)
    return root


#: the descriptors of the folders this process holds (:func:`lock_dir`)
_HELD: set[int] = set()


def _drop_held_in_child() -> None:
    """A forked child (a drawing worker) closes its copies of the held folders' descriptors:
    the lock stays the parent's, and dies with it, not with the last of its children."""
    for fd in list(_HELD):
        with contextlib.suppress(OSError):
            os.close(fd)
    _HELD.clear()


os.register_at_fork(after_in_child=_drop_held_in_child)


def lock_dir(path: Path) -> int | None:
    """An exclusive lock on the directory ``path`` (``flock``), held until
    :func:`unlock_dir` and dropped by the kernel when the process ends, however it ends (its
    forked children hold no copy); ``None`` on a file system without such locks, or for a
    folder this user cannot open to read.  Another
    process holding it raises :class:`BlockingIOError` at once: nothing waits for it
    (docs/outputs.md)."""
    try:
        fd = os.open(path, os.O_RDONLY | os.O_DIRECTORY | os.O_NOFOLLOW | os.O_CLOEXEC)
    except OSError:  # a folder this user may write but not read (mode -wx): not guarded
        return None
    try:
        fcntl.flock(fd, fcntl.LOCK_EX | fcntl.LOCK_NB)
    except BlockingIOError:
        os.close(fd)
        raise
    except OSError:  # no locks here (some network file systems): the folder goes unguarded
        os.close(fd)
        return None
    _HELD.add(fd)
    return fd


def lock_holder(path: Path) -> int | None:
    """The process that holds :func:`lock_dir`'s lock on ``path``, as Linux's ``/proc/locks``
    tells it; ``None`` where there is no such file or it names none (the holder in another
    process namespace, or on another machine of a network file system)."""
    try:
        st = os.stat(path)
        lines = Path("/proc/locks").read_text().splitlines()
    except OSError:
        return None
    where = f"{os.major(st.st_dev):02x}:{os.minor(st.st_dev):02x}:{st.st_ino}"
    for line in lines:  # "1: FLOCK  ADVISORY  WRITE 4242 fe:00:260072 0 EOF" (a waiter: "->")
        f = line.split()
        if len(f) >= 6 and f[1] == "FLOCK" and f[5] == where and f[4].isdigit():
            return int(f[4]) or None
    return None


def hold_dir(path: Path, label: str, shown: object, error: type[Exception],
             busy: str | None = None) -> int | None:
    """:func:`lock_dir` on the output folder ``path`` of a command that writes into it for
    a while (``run``, ``sweep``, ``search``), or ``error`` in one line naming the process that
    holds it (``label`` the flag, ``shown`` its value as the user gave it; ``busy`` the line's
    text after it, ``{pid}`` standing for ``(pid N) `` or nothing; docs/outputs.md, One
    command per folder)."""
    try:
        return lock_dir(path)
    except BlockingIOError:
        pid = lock_holder(path)
        says = busy or ("another shipcosim command {pid}is writing into it; wait for it to end "
                        f"or choose another {label}")
        raise error(f"{label} {shown}: " + says.format(pid=f"(pid {pid}) " if pid else "")
                    ) from None


class FolderHold:
    """:func:`hold_dir` as a context: the folder held on entry when it exists, or from
    :meth:`take` once the command has made it; let go on exit."""

    def __init__(self, path: Path, label: str, shown: object, error: type[Exception]
                 ) -> None:
        self.path, self.label, self.shown, self.error = path, label, shown, error
        self.fd: int | None = None
        self.held = False

    def take(self) -> None:
        """The folder held from now (once: a second call does nothing)."""
        if not self.held:
            self.fd = hold_dir(self.path, self.label, self.shown, self.error)
            self.held = True

    def __enter__(self) -> FolderHold:
        if self.path.is_dir():
            self.take()
        return self

    def __exit__(self, *exc: object) -> None:
        unlock_dir(self.fd)
        self.fd, self.held = None, False


def unlock_dir(fd: int | None) -> None:
    """The folder of :func:`lock_dir`'s ``fd`` let go (``None``: nothing was held)."""
    if fd is not None:
        _HELD.discard(fd)
        os.close(fd)


class NotRegularFileError(ShipCosimError, OSError):
    """A path names a FIFO, a socket or a device: reading it could block for ever or never
    end, so it is refused before it is opened for good (``docs/outputs.md``)."""


def read_regular(path: str | os.PathLike[str], limit: int | None = None) -> bytes:
    """The bytes of the regular file ``path``.  It is opened without blocking (a FIFO's open
    cannot hang) and refused with :class:`NotRegularFileError` unless it is a regular file;
    a directory raises :class:`IsADirectoryError`, a missing file :class:`FileNotFoundError`,
    a file larger than ``limit`` bytes :class:`NotRegularFileError` naming its size."""
    fd = os.open(path, os.O_RDONLY | os.O_NONBLOCK | getattr(os, "O_CLOEXEC", 0))
    try:
        st = os.fstat(fd)
        if stat.S_ISDIR(st.st_mode):
            raise IsADirectoryError(21, "Is a directory", str(path))
        if not stat.S_ISREG(st.st_mode):
            raise NotRegularFileError(0, "not a regular file (a FIFO, socket or device)",
                                      str(path))
        if limit is not None and st.st_size > limit:
            raise NotRegularFileError(0, f"{st.st_size} bytes, more than the {limit} a file "
                                      "of this kind may have", str(path))
        chunks = []
        while True:
            b = os.read(fd, 1 << 20)
            if not b:
                break
            chunks.append(b)
        return b"".join(chunks)
    finally:
        os.close(fd)


def read_regular_text(path: str | os.PathLike[str], encoding: str = "utf-8",
                      limit: int | None = None) -> str:
    """:func:`read_regular` decoded (a :class:`UnicodeDecodeError` names the byte)."""
    return read_regular(path, limit).decode(encoding)


def parse_xml(p: str | os.PathLike[str], error: type[Exception], data: bytes | None = None,
              limit: int = 64 * 1024**2) -> ET.Element:
    """The root element of the XML file ``p`` (or of ``data`` read from it); every way it
    can be unreadable (not well-formed, an ``encoding=`` Python does not know, nested too
    deeply, not a regular file, larger than ``limit`` bytes) is one ``error`` naming it."""
    try:
        if data is None:
            data = read_regular(p, limit)
        return ET.fromstring(data)
    except ET.ParseError as e:
        raise error(f"{p}: not well-formed XML ({e})") from None
    except LookupError as e:
        raise error(f"{p}: the XML declares an encoding Python does not know ({e})") from None
    except (RecursionError, MemoryError):
        raise error(f"{p}: the XML is nested too deeply") from None
    except (UnicodeError, ValueError) as e:
        raise error(f"{p}: not readable XML ({e})") from None
    except OSError as e:
        raise error(f"{p}: cannot be read ({e.strerror})") from None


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


def cache_dir() -> Path:
    """Where built FMUs and compiled kernels are kept between runs: ``$SHIPCOSIM_CACHE`` or
    ``~/.cache/shipcosim`` (docs/outputs.md, *The FMU cache*)."""
    env = os.environ.get("SHIPCOSIM_CACHE")
    return Path(env) if env else Path.home() / ".cache" / "shipcosim"


@contextlib.contextmanager
def locked(d: Path) -> Iterator[None]:
    """An exclusive ``flock`` on ``d/.lock``: one process builds, the others wait."""
    with open(d / ".lock", "a+") as f:
        fcntl.flock(f, fcntl.LOCK_EX)
        try:
            yield
        finally:
            fcntl.flock(f, fcntl.LOCK_UN)
