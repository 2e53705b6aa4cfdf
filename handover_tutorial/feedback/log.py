"""The feedback log: an append-only JSON Lines file of a learning session's episodes and the answers to them.

Chapter 5 ("Feedback") introduces it and chapter 9 ("Rate it yourself") relies on it: every click of the
rating widget becomes one line, written with a single ``write`` call and ``fsync``-ed before the call returns,
so a crashed kernel loses at most the line being written. On reopening, a torn last line (the bytes of an
interrupted write, without its newline, or the zero bytes that some file systems leave at the end of a file after
a power cut) is cut away and everything before it is kept; a log that may only be
read is read without that line and left as it is. A damaged line anywhere else is an error that names its line
number, because silently dropping an answer would bias the learning. Blank lines carry nothing and are skipped.

One log, one writer: a log object refuses to write once the file has changed under it (another object, another
notebook or another process wrote to it), because two writers would hand out the same episode ids and pair the
answers with the wrong episodes; reopening the log reads everything both wrote. Where the platform has
``fcntl`` (Linux, macOS), each write and the repair of a torn line hold an exclusive lock on the file for the
moment they take, so the check and the write cannot be split by another process.

Lines, each a JSON object with a "kind":

- ``header`` (optional, first line only): ``{"kind": "header", "format", "version": 1, "metadata": {...}}``;
- ``episode``: ``{"kind": "episode", "episode_id", "context" (hand speed, m/s), "omega" (by name, the paper's
  units), "metrics" (SI, NaN stored as null), "extra"}``;
- ``rating`` / ``preference`` / ``same`` / ``skip``: the records of :mod:`handover_tutorial.feedback.records`.

A learning session resumes from the log alone: :attr:`FeedbackLog.episodes`, :attr:`FeedbackLog.feedback` and
:meth:`FeedbackLog.next_episode_id`.
"""

from __future__ import annotations

import contextlib
import dataclasses
import json
import math
import os
from collections.abc import Mapping, Sequence
from dataclasses import dataclass, field
from pathlib import Path

import numpy as np

from handover_tutorial import params
from handover_tutorial.feedback.records import (
    KINDS,
    Record,
    check_episode_id,
    is_record,
    record_from_dict,
    record_to_dict,
    to_gp_data,
)
from handover_tutorial.files import file_in_the_way
from handover_tutorial.sim.record import Metrics

try:  # POSIX advisory locks; without them (Windows) the size check alone guards against a second writer
    import fcntl
except ImportError:  # pragma: no cover - exercised on Windows only
    fcntl = None

FORMAT = "handover_tutorial.feedback_log"
VERSION = 1


@dataclass(frozen=True)
class LoggedEpisode:
    """One episode as the log keeps it: enough to refit the GP and the policy without the simulator.

    context: the person's hand speed s in m/s; omega: the 7 controller parameters by name, paper's units;
    metrics: the episode's metrics (SI; a missing value is None); extra: anything else worth keeping.
    """

    episode_id: int
    context: float
    omega: dict[str, float]
    metrics: dict = field(default_factory=dict)
    extra: dict = field(default_factory=dict)

    @property
    def omega_array(self) -> np.ndarray:
        """ω as a (7,) array in the paper's order and units."""
        return params.as_array(self.omega)

    def to_dict(self) -> dict:
        return {
            "kind": "episode",
            "episode_id": self.episode_id,
            "context": self.context,
            "omega": self.omega,
            "metrics": self.metrics,
            "extra": self.extra,
        }


def _json_ready(value: object, what: str) -> object:
    """A copy with NaN turned into None, checked to serialise as strict JSON (else ValueError naming it)."""

    def clean(v):
        if isinstance(v, float) and math.isnan(v):
            return None
        if isinstance(v, np.generic):
            return clean(v.item())
        if isinstance(v, np.ndarray):
            return [clean(x) for x in v.tolist()]
        if isinstance(v, Mapping):
            return {str(k): clean(x) for k, x in v.items()}
        if isinstance(v, list | tuple):
            return [clean(x) for x in v]
        return v

    cleaned = clean(value)
    try:
        json.dumps(cleaned, allow_nan=False)
    except (TypeError, ValueError) as exc:
        raise ValueError(
            f"{what} cannot be stored as JSON ({exc}); use numbers, strings, lists and dicts"
        ) from None
    return cleaned


def _encode(entry: dict) -> bytes:
    # Compact ASCII JSON: no newline can appear inside an entry, so one line is always one entry.
    return (json.dumps(entry, allow_nan=False, ensure_ascii=True, separators=(",", ":")) + "\n").encode(
        "ascii"
    )


class _Missing:
    def __repr__(self) -> str:
        return "missing"


_MISSING = _Missing()


def describe_differences(stored: Mapping, wanted: Mapping, where: str = "there") -> str:
    """What two records of settings differ in, one level of nesting deep: "seed 0 in the log, 1 now, ..."
    (``where`` names the stored one). An entry is named by its own key, or by "outer.key" where two nested
    records share that key; an entry that one of them lacks reads "missing"."""
    flat: dict[tuple[str | None, str], dict[str, object]] = {}
    for source, record in (("stored", stored), ("wanted", wanted)):
        for key, value in record.items():
            for outer, name, v in ([(key, n, x) for n, x in value.items()] if isinstance(value, dict)
                                   else [(None, key, value)]):
                flat.setdefault((outer, name), {})[source] = v
    names = [name for _, name in flat]
    parts = []
    for (outer, name), v in flat.items():
        there, now = v.get("stored", _MISSING), v.get("wanted", _MISSING)
        if there is now or (there is not _MISSING and now is not _MISSING and there == now):
            continue
        label = f"{outer}.{name}" if outer is not None and names.count(name) > 1 else name
        parts.append(f"{label} {there!r} {where}, {now!r} now")
    return ", ".join(parts)


class OtherMetadata(ValueError):
    """The log was started with other metadata (another session's seed or settings) than the ones asked for."""


class FeedbackLog:
    """An append-only JSON Lines log of episodes and feedback (see the module docstring for the format).

    path: the file; created (with its folder) when missing if ``create`` is True, else FileNotFoundError.
    metadata: for a new or empty file, written as the header line (e.g. the seed and settings of the session);
        for an existing log it must equal the stored header's metadata, or :class:`OtherMetadata` (a
        ValueError).

    After opening, ``recovered_torn_line`` is True when a torn last line was cut away; ``torn_bytes`` holds
    the bytes of the torn line. A log that cannot be mended (a read-only file) is read all the same, without
    the torn line, and ``unrepaired`` says why it was left as it is (None otherwise); such an object refuses to
    write (OSError), so the unfinished line cannot swallow a new entry. Two objects may read one file, but once
    one of them has written to it the other refuses to write (RuntimeError, the file untouched) until it is
    opened again: see the module doc.
    """

    def __init__(self, path: str | os.PathLike, *, create: bool = True, metadata: Mapping | None = None):
        self.path = Path(path)
        self._forget()
        if not str(path).strip() or self.path.is_dir():
            raise ValueError(f"feedback log path {str(path)!r} is a folder, not a file; give the log's file name, "
                             "e.g. feedback_log.jsonl")
        if not self.path.exists():
            if not create:
                raise FileNotFoundError(f"no feedback log at {self.path} (pass create=True to start one)")
            blocking = file_in_the_way(self.path.parent)
            if blocking is not None:
                raise ValueError(f"cannot create the feedback log {self.path}: {blocking} is a file, not a folder")
            self.path.parent.mkdir(parents=True, exist_ok=True)
            self.path.touch()
        self._load()
        if metadata is not None:
            wanted = _json_ready(dict(metadata), "metadata")
            if self._metadata is None:
                if self._episodes or self._feedback:
                    raise OtherMetadata(
                        f"{self.path} already has entries but no header; metadata can only be "
                        "written as the first line of a new log"
                    )
                self._metadata = wanted
                try:
                    self._write({"kind": "header", "format": FORMAT, "version": VERSION, "metadata": wanted})
                except RuntimeError:  # another process started this log at the same moment: read what it wrote
                    self._reload()
                    if self._metadata != wanted:
                        raise OtherMetadata(
                            f"{self.path} was started at the same moment by another process, with other metadata: "
                            f"{describe_differences(self._metadata or {}, wanted, 'in the log')}") from None
            elif wanted != self._metadata:
                raise OtherMetadata(f"{self.path} was started with other metadata: "
                                 f"{describe_differences(self._metadata, wanted, 'in the log')}")

    # -- reading ---------------------------------------------------------------------------------------------

    def _forget(self) -> None:
        """The state of an object that has read nothing yet."""
        self.recovered_torn_line = False
        self.torn_bytes = b""
        self.unrepaired: str | None = None
        self._metadata: dict | None = None
        self._episodes: dict[int, LoggedEpisode] = {}
        self._episode_lines: dict[int, int] = {}
        self._feedback: list[Record] = []
        self._entries: list[LoggedEpisode | Record] = []  # both, in the file's order
        self._size = 0  # the file's length as this object last read or wrote it

    def _reload(self) -> None:
        """Forget what this object read and read the file again."""
        self._forget()
        self._load()

    def _load(self) -> None:
        with open(self.path, "rb") as f, _locked(f):
            data = f.read()
            self._read(data)
            self._size = len(data)
            # Repair the file only once every complete line has been read without error.
            if self.torn_bytes or (data and not data.endswith(b"\n")):
                try:
                    self._size = self._repair(data)
                except OSError as error:
                    # A log that may only be read (a read-only file or folder, a collected class's logs) is
                    # still read in full; only writing is refused, as it would append to an unfinished line.
                    self.recovered_torn_line = False
                    self.unrepaired = (f"its last line is unfinished and could not be "
                                       f"{'cut away' if self.torn_bytes else 'ended'} "
                                       f"({error.strerror or error})")

    def _repair(self, data: bytes) -> int:
        """Cut a torn last line away, or finish a complete last entry with its newline; returns the new size."""
        with open(self.path, "r+b") as f:
            if self.torn_bytes:
                f.truncate(len(data) - len(self.torn_bytes))
                size = len(data) - len(self.torn_bytes)
            else:
                f.seek(0, os.SEEK_END)
                f.write(b"\n")
                size = len(data) + 1
            f.flush()
            os.fsync(f.fileno())
        return size

    def _read(self, data: bytes) -> None:
        lines = data.split(b"\n")
        tail = lines.pop()  # the bytes after the last newline: empty unless the last write was interrupted
        torn = False
        if tail:
            try:
                torn = not isinstance(json.loads(tail), dict)
            except ValueError:
                torn = True
            if not torn:
                # The whole entry reached the disk but its newline did not: keep it and finish the line.
                lines.append(tail)
        first = True  # the header may stand on the first line that is not blank
        for number, line in enumerate(lines, start=1):
            if not line.strip():
                continue  # a blank line carries nothing
            try:
                entry = json.loads(line)
                if not isinstance(entry, dict):
                    raise ValueError(f"expected a JSON object, got {type(entry).__name__}")
                self._ingest(entry, first=first, number=number)
                first = False
            except (ValueError, TypeError, KeyError) as exc:
                raise ValueError(
                    f"{self.path}: line {number} is corrupt ({exc}); the log was left as it is"
                ) from None
        if tail and torn:
            # Only what this log writes is cut: the start of one JSON object, or the zero bytes that a file
            # system can leave at the end of a file after a power cut (its size was written, its data not).
            # Anything else means the file is not a feedback log (notes, a list, another program's file), and it
            # is left as it is.
            if not (tail.lstrip().startswith(b"{") or not tail.strip(b"\x00")):
                shown = tail[:40].decode("utf-8", "replace")
                raise ValueError(f"{self.path} is not a feedback log: its last line {shown!r} is not an entry "
                                 "(nor the start of one); the file was left as it is")
            self.recovered_torn_line = True
            self.torn_bytes = tail

    def _ingest(self, entry: dict, *, first: bool, number: int) -> None:
        kind = entry.get("kind")
        if kind == "header":
            if not first:
                raise ValueError("a header is allowed on the first line only (blank lines before it aside)")
            if entry.get("format") != FORMAT or entry.get("version") != VERSION:
                raise ValueError(f"not a {FORMAT} version {VERSION} header: {entry!r}")
            metadata = entry.get("metadata") or {}
            if not isinstance(metadata, dict):
                raise ValueError(f"the header's metadata must be a JSON object, got {metadata!r}")
            self._metadata = dict(metadata)
        elif kind == "episode":
            episode = self._make_episode(
                entry.get("episode_id"),
                entry.get("context"),
                entry.get("omega"),
                entry.get("metrics"),
                entry.get("extra"),
            )
            if episode.episode_id in self._episodes:
                first_line = self._episode_lines[episode.episode_id]
                raise ValueError(
                    f"episode {episode.episode_id} was already logged on line {first_line}: two sessions may have "
                    "written to this log at once, so the answers to that id cannot be told apart")
            self._episodes[episode.episode_id] = episode
            self._episode_lines[episode.episode_id] = number
            self._entries.append(episode)
        elif isinstance(kind, str) and kind in KINDS:
            record = record_from_dict(entry)
            self._check_refers_to_logged(record)
            self._feedback.append(record)
            self._entries.append(record)
        else:
            raise ValueError(f"unknown kind {kind!r}; the kinds are: header, episode, {', '.join(KINDS)}")

    # -- the state -------------------------------------------------------------------------------------------

    @property
    def metadata(self) -> dict:
        """The header's metadata (empty when the log has no header)."""
        return dict(self._metadata or {})

    @property
    def episodes(self) -> tuple[LoggedEpisode, ...]:
        """The logged episodes, in the order they were added."""
        return tuple(self._episodes.values())

    @property
    def feedback(self) -> tuple[Record, ...]:
        """The feedback records, in the order they were given."""
        return tuple(self._feedback)

    @property
    def entries(self) -> tuple[LoggedEpisode | Record, ...]:
        """The episodes and the feedback records together, in the order the log holds them."""
        return tuple(self._entries)

    def episode(self, episode_id: int) -> LoggedEpisode:
        """The logged episode with this id; ValueError when there is none (or when it is no id: True, 1.0)."""
        episode_id = check_episode_id("episode_id", episode_id)
        if episode_id not in self._episodes:
            raise ValueError(f"episode {episode_id!r} is not in the log; logged ids: {self._id_summary()}")
        return self._episodes[episode_id]

    def next_episode_id(self) -> int:
        """One more than the largest logged episode id (0 for an empty log)."""
        return max(self._episodes, default=-1) + 1

    def episode_arrays(self) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
        """``ids (E,)``, ``contexts (E,)`` hand speeds in m/s, ``omegas (E, 7)`` in the paper's units."""
        eps = self.episodes
        ids = np.array([e.episode_id for e in eps], dtype=np.int64)
        contexts = np.array([e.context for e in eps], dtype=float)
        omegas = np.array([e.omega_array for e in eps], dtype=float).reshape(-1, params.DIM)
        return ids, contexts, omegas

    def gp_data(self, *, implied_preferences: bool = False):
        """The GP's data for the logged episodes in log order; see :func:`records.to_gp_data`."""
        return to_gp_data(
            self._feedback, [e.episode_id for e in self.episodes], implied_preferences=implied_preferences
        )

    def __len__(self) -> int:
        return len(self._episodes) + len(self._feedback)

    # -- writing ---------------------------------------------------------------------------------------------

    def add_episode(
        self,
        episode_id: int,
        context: float,
        omega,
        metrics: Mapping | Metrics | None = None,
        extra: Mapping | None = None,
    ) -> LoggedEpisode:
        """Log an episode before any feedback about it.

        episode_id: a new non-negative id (a repeated id raises ValueError; see :meth:`next_episode_id`);
        context: hand speed s in m/s, in [0.1, 1.0]; omega: (7,) array or mapping by name, the paper's units;
        metrics: a mapping or :class:`Metrics` (SI); extra: JSON-ready extras.
        """
        episode = self._make_episode(episode_id, context, omega, metrics, extra)
        if episode.episode_id in self._episodes:
            raise ValueError(
                f"episode {episode.episode_id} is already in the log; the next free id is "
                f"{self.next_episode_id()}"
            )
        self._write(episode.to_dict())
        self._episodes[episode.episode_id] = episode
        self._entries.append(episode)
        return episode

    def append(self, record: Record) -> None:
        """Log one feedback record; it must refer to logged episodes (else ValueError, file untouched)."""
        self.append_all([record])

    def append_all(self, records: Sequence[Record]) -> None:
        """Log the records of one answer (a rating and a preference, say) in one write call, so that a process
        that dies cannot leave one of them without the other. Each must refer to logged episodes; on a
        ValueError nothing is written."""
        checked = []
        for record in records:
            if not is_record(record):
                raise ValueError(
                    f"{record!r} is not a feedback record; expected one of Rating, Preference, Same, Skip"
                )
            # Its own checks once more (a rating in 1-10, no self-preference), for a record whose fields were
            # set around them: what the log holds must read back as valid records.
            record = dataclasses.replace(record)
            self._check_refers_to_logged(record)
            checked.append(record)
        if checked:
            self._write(*(record_to_dict(record) for record in checked))
            self._feedback.extend(checked)
            self._entries.extend(checked)

    def _make_episode(self, episode_id, context, omega, metrics, extra) -> LoggedEpisode:
        episode_id = check_episode_id("episode_id", episode_id)
        if isinstance(context, bool) or not isinstance(context, int | float | np.floating | np.integer):
            raise ValueError(
                f"context = {context!r} is not a hand speed in m/s (a number in "
                f"[{params.SPEED_MIN}, {params.SPEED_MAX}])"
            )
        context = params.validate_speed(context)
        if omega is None:
            raise ValueError("omega is required: the 7 controller parameters, by name or as an array")
        omega = params.as_dict(params.validate(omega))
        if isinstance(metrics, Metrics):
            metrics = metrics.to_dict()
        if metrics is not None and not isinstance(metrics, Mapping):
            raise ValueError(f"metrics = {metrics!r} must be a mapping (or a Metrics record)")
        if extra is not None and not isinstance(extra, Mapping):
            raise ValueError(f"extra = {extra!r} must be a mapping")
        return LoggedEpisode(
            episode_id,
            context,
            omega,
            _json_ready(dict(metrics or {}), "metrics"),
            _json_ready(dict(extra or {}), "extra"),
        )

    def _check_refers_to_logged(self, record: Record) -> None:
        missing = [i for i in record.episode_ids if i not in self._episodes]
        if missing:
            raise ValueError(
                f"{record!r} refers to episode ids {missing} that are not in the log; an answer must "
                f"refer to a logged episode (logged ids: {self._id_summary()})"
            )

    def _id_summary(self) -> str:
        ids = sorted(self._episodes)
        if not ids:
            return "none"
        return ", ".join(map(str, ids)) if len(ids) <= 10 else f"{ids[0]}..{ids[-1]} ({len(ids)} episodes)"

    def _write(self, *entries: dict) -> None:
        if self.unrepaired is not None:
            reason = f"{self.unrepaired}; make the file writable and open the log again, which mends the line"
            error = OSError(f"cannot write to {self.path}: {reason}. Nothing was written")
            error.strerror = reason  # what the rating panel shows beside the log's name
            raise error
        data = b"".join(_encode(entry) for entry in entries)  # one write for the records of one answer
        # O_APPEND makes every write land at the current end of the file, so two writers never mix their bytes;
        # the size check refuses to write after someone else did. O_BINARY (Windows only): without it each "\n"
        # would reach the file as "\r\n", and the size check would refuse the second record.
        fd = os.open(self.path, os.O_WRONLY | os.O_APPEND | getattr(os, "O_BINARY", 0))
        try:
            with _locked(fd):
                size = os.fstat(fd).st_size
                if size != self._size:
                    raise RuntimeError(
                        f"{self.path} changed on disk since this log object last read or wrote it ({size} bytes "
                        f"now, {self._size} then): another session, notebook or process writes to it. Nothing "
                        "was written; open the log again (FeedbackLog(path)) to read both and go on from there")
                written = os.write(fd, data)
                os.fsync(fd)
                # After a short write the file ends in a torn line: the size stays unmatched, so this object
                # writes nothing more until the log is opened again, which cuts the torn line away.
                self._size = size + written if written == len(data) else -1
        finally:
            os.close(fd)
        if written != len(data):
            raise OSError(
                f"only {written} of {len(data)} bytes reached {self.path}; the next open recovers it"
            )


@contextlib.contextmanager
def _locked(file):
    """Hold an exclusive advisory lock on an open file (an object with fileno() or a descriptor), if possible."""
    if fcntl is None:
        yield
        return
    fd = file if isinstance(file, int) else file.fileno()
    fcntl.flock(fd, fcntl.LOCK_EX)
    try:
        yield
    finally:
        fcntl.flock(fd, fcntl.LOCK_UN)
