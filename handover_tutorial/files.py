"""Three file-system rules the package keeps wherever it writes: a file is written whole or not at all, a path
that cannot be a folder is named before anything is written, and so is a folder that takes no new file."""

from __future__ import annotations

import os
import pathlib
import tempfile
from collections.abc import Callable


def file_in_the_way(folder: str | os.PathLike) -> pathlib.Path | None:
    """The file that stops ``folder`` from being a folder: ``folder`` itself or its nearest existing ancestor,
    when that is a file. None when the nearest existing one is a folder (``folder`` can then be created)."""
    folder = pathlib.Path(folder)
    for candidate in (folder, *folder.parents):
        if candidate.exists():
            return None if candidate.is_dir() else candidate
    return None


def cannot_write_in(folder: str | os.PathLike) -> OSError | None:
    """Why no new file can be made in the existing ``folder`` (read-only, /proc, ...), found by making and
    removing an empty temporary one; None when it can be."""
    try:
        with tempfile.NamedTemporaryFile(dir=folder, prefix=".write_check_", suffix=".part"):
            return None
    except OSError as error:
        return error


def write_whole(path: str | os.PathLike, write: Callable[[pathlib.Path], object]) -> None:
    """Write ``path`` whole or not at all: ``write(part)`` writes the content to ``<path>.part`` beside it,
    which then replaces ``path`` in one step (``os.replace``). A ``write`` that raises (a Ctrl-C included)
    leaves the earlier ``path`` as it was and removes the part; a process killed half-way can leave the part."""
    path = pathlib.Path(path)
    part = path.with_name(path.name + ".part")
    try:
        write(part)
        os.replace(part, path)
    except BaseException:
        part.unlink(missing_ok=True)
        raise
