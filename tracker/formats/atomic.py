"""Write a file whole or not at all.

Every writer of cine3d goes through :func:`atomic_path`: the content is
written to a temporary file in the destination's own folder, flushed to disk
(``fsync``) and then moved over the destination with :func:`os.replace`,
which is atomic on POSIX and Windows when both names are on one file system.
A reader therefore sees either the previous file or the new one, never half
a file, and a crash leaves at most a hidden ``.NAME.*.tmp`` file behind.

A folder that cannot be written raises :class:`~tracker.errors.OutputError`
naming the folder and what to do.
"""

from __future__ import annotations

import contextlib
import functools
import logging
import os
import tempfile
from collections.abc import Iterator
from pathlib import Path
from typing import IO

from tracker.errors import OutputError

__all__ = ["atomic_path", "atomic_open", "atomic_write_text", "atomic_write_bytes", "fsync_folder"]

logger = logging.getLogger(__name__)


def _output_error(path: Path, err: OSError) -> OutputError:
    reason = err.strerror or type(err).__name__
    return OutputError(
        f"cannot write {path.name} in folder {path.parent}: {reason}; "
        "choose an output folder you can write (--out) or fix its permissions"
    )


@functools.cache
def _default_mode() -> int:
    """Permission bits a plain ``open()`` would give a new file (0o666 minus umask).

    Linux reports the umask in ``/proc/self/status``; elsewhere it is read by
    setting and restoring it once (cached).
    """
    try:
        with open("/proc/self/status", encoding="ascii") as status:
            for line in status:
                if line.startswith("Umask:"):
                    return 0o666 & ~int(line.split()[1], 8)
    except (OSError, ValueError):
        logger.debug("no /proc/self/status umask; reading it with os.umask")
    mask = os.umask(0o022)
    os.umask(mask)
    return 0o666 & ~mask


def fsync_folder(folder: Path) -> None:
    """Flush the folder entry so the rename survives a power cut (POSIX only)."""
    if os.name != "posix":
        return
    try:
        fd = os.open(folder, os.O_RDONLY)
    except OSError:
        return
    try:
        os.fsync(fd)
    except OSError:
        logger.debug("fsync of folder %s not supported", folder)
    finally:
        os.close(fd)


@contextlib.contextmanager
def atomic_path(path: str | os.PathLike[str]) -> Iterator[Path]:
    """Yield a temporary path that replaces ``path`` when the block succeeds.

    Use this for libraries that insist on writing to a path themselves
    (ezc3d, matplotlib). The temporary name keeps ``path``'s suffix, so a
    library that appends or checks an extension (ezc3d appends ``.c3d``)
    writes exactly there.

    Parameters
    ----------
    path : path-like
        The final destination. Its folder must exist.

    Yields
    ------
    Path
        Where to write. After the block it is fsynced and renamed to
        ``path``; if the block raises, it is deleted and ``path`` is left as
        it was.

    Raises
    ------
    OutputError
        If the folder does not exist or cannot be written.
    """
    final = Path(path)
    folder = final.parent
    try:
        fd, tmp_name = tempfile.mkstemp(
            dir=folder, prefix=f".{final.name}.", suffix=".tmp" + final.suffix
        )
    except OSError as err:
        raise _output_error(final, err) from err
    os.close(fd)
    tmp = Path(tmp_name)
    try:
        yield tmp
        with open(tmp, "rb+") as handle:
            os.fsync(handle.fileno())
        # mkstemp makes the file private (0o600); give it the mode a plain
        # open() would, or the mode of the file it replaces.
        os.chmod(tmp, final.stat().st_mode & 0o7777 if final.exists() else _default_mode())
        os.replace(tmp, final)
    except OSError as err:
        raise _output_error(final, err) from err
    finally:
        if tmp.exists():
            tmp.unlink()
    fsync_folder(folder)
    logger.debug("wrote %s", final)


@contextlib.contextmanager
def atomic_open(
    path: str | os.PathLike[str],
    mode: str = "w",
    *,
    encoding: str | None = "utf-8",
    newline: str | None = None,
) -> Iterator[IO]:
    """Open a file for writing that appears at ``path`` only when closed cleanly.

    Parameters
    ----------
    path : path-like
        The final destination.
    mode : {"w", "wb"}
        Text or binary writing.
    encoding : str or None
        Text encoding (ignored in binary mode).
    newline : str or None
        As for :func:`open`; pass ``""`` for the :mod:`csv` module.

    Yields
    ------
    file object
        Write to it; leaving the block without an exception publishes it.
    """
    if mode not in ("w", "wb"):
        raise OutputError(f"atomic_open mode {mode!r} is not a write mode; use 'w' or 'wb'")
    with atomic_path(path) as tmp:
        if mode == "wb":
            handle = open(tmp, "wb")
        else:
            handle = open(tmp, "w", encoding=encoding, newline=newline)
        with handle:
            yield handle
            handle.flush()


def atomic_write_text(path: str | os.PathLike[str], text: str, encoding: str = "utf-8") -> None:
    """Write ``text`` to ``path`` whole or not at all (see :func:`atomic_path`)."""
    with atomic_open(path, "w", encoding=encoding, newline="") as handle:
        handle.write(text)


def atomic_write_bytes(path: str | os.PathLike[str], data: bytes) -> None:
    """Write ``data`` to ``path`` whole or not at all (see :func:`atomic_path`)."""
    with atomic_open(path, "wb") as handle:
        handle.write(data)
