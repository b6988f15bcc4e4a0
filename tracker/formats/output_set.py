"""A run's output set, switched in whole: the lock, the staging folder, the swap.

A run writes its outputs into a staging folder beside the output folder
``DIR`` (same file system), then switches it in at once:

1. the staging folder ``.DIR.cine3d-new`` is filled, ``manifest.json`` last;
2. a journal ``.DIR.cine3d-swap`` (beside ``DIR``) names the run and the
   entries of ``DIR`` that are not outputs of a run (``stages/``, a
   person's own files) and so are carried across;
3. those entries are renamed into the staging folder;
4. the two folders are exchanged in one step (Linux ``renameat2`` with
   ``RENAME_EXCHANGE``); where that is not available, ``DIR`` is renamed
   aside to ``.DIR.cine3d-old`` and the staging folder renamed to ``DIR``;
5. the folder now holding the previous outputs is deleted, then the journal.

Whatever stops a run (an error, Ctrl-C, SIGTERM, SIGKILL, a power cut),
:func:`recover` — called by the next run under the lock — puts ``DIR`` back
to one whole set: the new one if the switch happened (``DIR/manifest.json``
carries the journal's run id), the old one with its carried entries put back
otherwise. Ctrl-C and SIGTERM arriving during steps 3–5 are held until the
switch is done (a few renames), so an interrupted run cleans up after itself.

The lock (:class:`FolderLock`) is ``fcntl.flock`` on ``.DIR.cine3d-lock``
beside ``DIR``: a second run into ``DIR`` refuses with one line while the
first holds it. The kernel drops the lock when its holder dies, however it
dies.
"""

from __future__ import annotations

import contextlib
import ctypes
import ctypes.util
import errno
import functools
import json
import logging
import os
import shutil
import signal
import threading
from collections.abc import Callable, Iterable, Iterator
from pathlib import Path

from tracker.errors import OutputError
from tracker.formats.atomic import atomic_write_text, fsync_folder

__all__ = ["FolderLock", "sibling", "recover", "switch_in", "exchange_folders", "read_json", "remove_tree"]

log = logging.getLogger(__name__)

LOCK, NEW, OLD, JOURNAL = ".cine3d-lock", ".cine3d-new", ".cine3d-old", ".cine3d-swap"
_RENAME_EXCHANGE = 2  # linux/fs.h


def sibling(folder: Path, suffix: str) -> Path:
    """The hidden companion ``.NAME<suffix>`` of ``folder``, in the same parent folder."""
    return folder.parent / f".{folder.name}{suffix}"


def read_json(path: Path) -> dict | None:
    """A JSON object from ``path``; None when it is missing, unreadable or not an object."""
    try:
        value = json.loads(path.read_text(encoding="utf-8"))
    except (OSError, ValueError):
        return None
    return value if isinstance(value, dict) else None


class FolderLock:
    """An exclusive lock on an output folder for one run (``flock`` on a file beside it).

    Parameters
    ----------
    folder : Path
        The output folder (resolved).

    Raises
    ------
    OutputError
        On entering, if another run holds the lock (naming its process) or
        the lock file cannot be made.
    """

    def __init__(self, folder: Path) -> None:
        self.folder = folder
        self.path = sibling(folder, LOCK)
        self._fd: int | None = None

    def __enter__(self) -> "FolderLock":
        import fcntl

        try:
            fd = os.open(self.path, os.O_RDWR | os.O_CREAT, 0o644)
        except OSError as err:
            raise OutputError(
                f"cannot make the lock file {self.path}: {err.strerror}; "
                f"choose an --out folder whose parent folder you can write"
            ) from err
        try:
            fcntl.flock(fd, fcntl.LOCK_EX | fcntl.LOCK_NB)
        except OSError as err:
            holder = os.pread(fd, 32, 0).decode("ascii", "replace").strip() or "?"
            os.close(fd)
            if err.errno not in (errno.EAGAIN, errno.EACCES):
                raise OutputError(f"cannot lock {self.path}: {err.strerror}") from err
            raise OutputError(
                f"another cine3d run (process {holder}) is writing into {self.folder}; "
                "wait for it to finish or choose another --out folder"
            ) from None
        os.ftruncate(fd, 0)
        os.pwrite(fd, f"{os.getpid()}\n".encode("ascii"), 0)
        self._fd = fd
        return self

    def __exit__(self, *exc) -> None:
        if self._fd is not None:
            os.close(self._fd)  # closing drops the flock
            self._fd = None


@functools.cache
def _renameat2():
    """libc's ``renameat2`` (glibc ≥ 2.28), or None where there is none."""
    try:
        libc = ctypes.CDLL(ctypes.util.find_library("c") or "libc.so.6", use_errno=True)
    except OSError:
        return None
    return getattr(libc, "renameat2", None)


def exchange_folders(a: Path, b: Path) -> bool:
    """Swap the folders ``a`` and ``b`` in one step; False where the system cannot.

    Raises
    ------
    OSError
        If the system can exchange but this exchange failed (e.g. a folder
        is missing).
    """
    call = _renameat2()
    if call is None:
        return False
    at_cwd = -100  # AT_FDCWD
    if call(at_cwd, os.fsencode(a), at_cwd, os.fsencode(b), _RENAME_EXCHANGE) == 0:
        return True
    code = ctypes.get_errno()
    if code in (errno.ENOSYS, errno.EINVAL, errno.ENOTSUP):  # old kernel, or a file system without it
        return False
    raise OSError(code, os.strerror(code), str(a))


@contextlib.contextmanager
def _signals_held() -> Iterator[None]:
    """Hold SIGINT and SIGTERM until the block is done, then act on them as usual.

    Only the main thread can change signal handlers; elsewhere this does nothing.
    """
    if threading.current_thread() is not threading.main_thread():
        yield
        return
    held: list[int] = []
    kinds = (signal.SIGINT, signal.SIGTERM)
    previous = {kind: signal.signal(kind, lambda number, _frame: held.append(number)) for kind in kinds}
    try:
        yield
    finally:
        for kind, handler in previous.items():
            signal.signal(kind, handler)
        for number in held[:1]:
            signal.raise_signal(number)


def remove_tree(path: Path) -> None:
    if path.is_dir() and not path.is_symlink():
        shutil.rmtree(path, ignore_errors=True)
    elif path.exists() or path.is_symlink():
        path.unlink(missing_ok=True)


def _run_id(folder: Path, manifest: str) -> str | None:
    found = read_json(folder / manifest)
    return None if found is None else found.get("run_id")


def _remove_temporaries(folder: Path) -> None:
    """Delete the hidden ``.NAME.*.tmp`` files a killed writer left (:mod:`tracker.formats.atomic`)."""
    for sub in (folder, folder / "stages"):
        if sub.is_dir():
            for path in sub.glob(".*.tmp*"):
                path.unlink(missing_ok=True)


def recover(folder: Path, manifest: str = "manifest.json") -> None:
    """Bring ``folder`` back to one whole output set after a run that did not finish.

    Call it holding the folder's :class:`FolderLock`. Without a journal, a
    staging folder is an unfinished run's and is deleted. With one, the switch
    either happened (``folder``'s manifest has the journal's run id), or
    stopped between the two renames of the fallback (then it is finished),
    or did not happen (then the carried entries go back into ``folder``).
    """
    new, old, journal_path = sibling(folder, NEW), sibling(folder, OLD), sibling(folder, JOURNAL)
    journal = read_json(journal_path)
    if journal is not None:
        if not folder.exists() and new.is_dir():
            os.rename(new, folder)
            log.info("finished switching in the outputs of run %s in %s", journal.get("run_id"), folder)
        elif folder.is_dir() and _run_id(folder, manifest) != journal.get("run_id"):
            for name in journal.get("carried", []):
                if (new / name).exists() and not (folder / name).exists():
                    os.rename(new / name, folder / name)
            log.info("%s: the outputs of an interrupted run were not switched in; the earlier set stays", folder)
    for leftover in (new, old):
        remove_tree(leftover)
    journal_path.unlink(missing_ok=True)
    _remove_temporaries(folder)


def _carry(folder: Path, staging: Path, names: Iterable[str]) -> None:
    for name in names:
        if (folder / name).exists() or (folder / name).is_symlink():
            os.rename(folder / name, staging / name)


def switch_in(folder: Path, staging: Path, run_id: str, is_output: Callable[[str], bool]) -> None:
    """Make ``staging``'s outputs the contents of ``folder``, in one step.

    Parameters
    ----------
    folder : Path
        The output folder (it exists).
    staging : Path
        ``sibling(folder, NEW)``, holding the whole new set and its manifest.
    run_id : str
        The new manifest's run id (recorded in the journal).
    is_output : callable
        ``is_output(name)`` for an entry of ``folder``: True for an earlier
        run's output (dropped with the switch), False for what is carried
        across (``stages/``, a person's files).

    Raises
    ------
    OutputError
        If the folders cannot be renamed (the earlier set stays as it was).
    """
    journal = sibling(folder, JOURNAL)
    carried = sorted(name for name in os.listdir(folder)
                     if not is_output(name) and not (staging / name).exists() and ".tmp" not in name)
    with _signals_held():
        try:
            atomic_write_text(journal, json.dumps({"run_id": run_id, "carried": carried}) + "\n")
            _carry(folder, staging, carried)
            if not exchange_folders(staging, folder):
                os.rename(folder, sibling(folder, OLD))
                os.rename(staging, folder)
            fsync_folder(folder.parent)
        except OSError as err:
            recover(folder)
            raise OutputError(
                f"cannot switch the new outputs into {folder}: {err.strerror}; the earlier outputs stay. "
                "Choose an --out folder on a local disk whose parent folder you can write"
            ) from err
        recover(folder)
