"""Four file-system rules the package keeps wherever it writes: a file is written whole or not at all, a path
that cannot be a folder is named before anything is written, and so is a folder that takes no new file; and
one run at a time writes to an output folder, its worker processes included (they end with the run)."""

from __future__ import annotations

import os
import pathlib
import signal
import tempfile
import threading
import time
from collections.abc import Callable, Iterator
from contextlib import contextmanager

try:
    import fcntl
except ImportError:  # pragma: no cover - exercised on Windows only
    fcntl = None

#: The file in an output folder whose lock says that a run is writing there (it stays, empty, when the run ends).
LOCK_FILE = ".handover_tutorial.lock"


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


def os_error_text(error: OSError) -> str:
    """What went wrong and with which file, in one line: "No space left on device: runs/paper/summary.json"."""
    text = error.strerror or str(error)
    return f"{text}: {error.filename}" if error.filename else text


def write_whole(path: str | os.PathLike, write: Callable[[pathlib.Path], object]) -> None:
    """Write ``path`` whole or not at all: ``write(part)`` writes the content to a part file beside it
    (``<path>.<process>-<thread>.part``), which then replaces ``path`` in one step (``os.replace``). Each writer
    has a part of its own, so of two writers of one file the last wins, whole. A ``write`` that raises (a Ctrl-C
    included) leaves the earlier ``path`` as it was and removes the part; a process killed half-way can leave
    the part."""
    path = pathlib.Path(path)
    # A part of its own for every writer (process and thread): two writers of one file cannot take each other's.
    part = path.with_name(f"{path.name}.{os.getpid()}-{threading.get_ident()}.part")
    try:
        write(part)
        os.replace(part, path)
    except BaseException:
        part.unlink(missing_ok=True)
        raise


class FolderInUse(RuntimeError):
    """Another process is running with the same output folder (:func:`only_writer`)."""


_held: dict[str, int] = {}
_held_guard = threading.Lock()


@contextmanager
def only_writer(folder: str | os.PathLike) -> Iterator[None]:
    """Hold the existing ``folder`` for this process while the block runs: another process that asks for it
    meanwhile gets :class:`FolderInUse` at once. Two runs writing to one folder would take each other's feedback
    logs and kept trials; this makes the second stop before it writes anything.

    The hold is an advisory lock (``fcntl.flock``) on :data:`LOCK_FILE` in the folder, released when the block
    ends or the process dies. Within one process it nests (the command line holds the folder and the experiment
    it runs asks again). Where ``fcntl`` does not exist (Windows) nothing is held.
    """
    key = os.path.realpath(folder)
    with _held_guard:
        if key in _held:
            _held[key] += 1
            nested = True
        else:
            nested = False
    if nested:
        try:
            yield
        finally:
            with _held_guard:
                _held[key] -= 1
        return
    if fcntl is None:  # pragma: no cover - Windows
        yield
        return
    fd = os.open(pathlib.Path(folder) / LOCK_FILE, os.O_RDWR | os.O_CREAT, 0o644)
    try:
        try:
            fcntl.flock(fd, fcntl.LOCK_EX | fcntl.LOCK_NB)
        except BlockingIOError:
            raise FolderInUse(f"another run is writing to {folder}: wait until it has finished, or choose another "
                              "output folder") from None
        with _held_guard:
            _held[key] = 1
        try:
            yield
        finally:
            with _held_guard:
                del _held[key]
    finally:
        os.close(fd)  # releases the lock


def end_with_parent(parent: int, period: float = 0.5) -> None:
    """Make this process end itself once its parent process ``parent`` (a pid) is gone.

    A run's worker processes (and the manager of its progress queue) outlive a run that is killed outright
    (``kill -9``, the kernel's out-of-memory killer), which can release neither the folder it holds
    (:func:`only_writer`) nor its workers: they would go on writing trials to a folder that a new run may
    already hold. A daemon thread looks every ``period`` seconds whether the process has another parent (on
    POSIX an orphan is adopted by another process; Windows keeps the dead parent's pid, so there it never
    fires) and then ends it at once, as a kill would: each kept file is written whole, so nothing half-written
    stays behind. Call it first thing in the child (a pool's initializer).
    """

    def watch() -> None:
        while os.getppid() == parent:
            time.sleep(period)
        os._exit(1)

    threading.Thread(target=watch, name="end-with-parent", daemon=True).start()


def start_worker(sigint_handler, parent: int) -> None:
    """A run's worker process starts with SIGINT set to ``sigint_handler`` and ends with its ``parent``
    (:func:`end_with_parent`). Kept in this small module so that a worker sets both before it imports numpy or
    PyBullet (a spawned worker imports the module of its initializer first)."""
    signal.signal(signal.SIGINT, sigint_handler)
    end_with_parent(parent)


#: The signals a run holds back while it starts the manager of its progress queue (see :func:`start_queue_manager`).
HELD_SIGNALS = frozenset({signal.SIGINT, signal.SIGTERM})


def start_queue_manager(parent: int) -> None:
    """The initializer of the process that manages a run's progress queue: it ends with its ``parent``
    (:func:`end_with_parent`) and takes the signals that the parent held back while it started this process (a
    spawned process inherits the blocked signals). The parent holds them back because a stop that came half-way
    through the start left a manager that nothing would shut down, and the run waiting for it."""
    if hasattr(signal, "pthread_sigmask"):
        signal.pthread_sigmask(signal.SIG_UNBLOCK, HELD_SIGNALS)
    end_with_parent(parent)

