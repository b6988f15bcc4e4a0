"""Reading a file a person wrote (structure CSV, corrections CSV, JCA TOML)."""

from __future__ import annotations

import os
from pathlib import Path

__all__ = ["read_user_text"]


def read_user_text(path: str | os.PathLike[str], *, what: str, option: str, expected: str,
                   error: type[Exception]) -> str:
    """The text of ``path`` (UTF-8, a byte-order mark allowed), or one clear error.

    Parameters
    ----------
    path : path-like
    what : str
        What the file is, for the message ("corrections file").
    option : str
        The command-line option that named it ("--corrections").
    expected : str
        What it should hold ("a CSV camera,frame,target,u,v").
    error : exception class
        Raised (from the project's family) when the file cannot be read or is not text.
    """
    path = Path(path)
    try:
        return path.read_text(encoding="utf-8-sig")
    except OSError as err:
        raise error(f"cannot read {what} {path}: {err.strerror}; check the {option} path") from err
    except UnicodeDecodeError:
        raise error(f"{path}: not a text file; {option} needs {expected}") from None
