"""The feedback log: round trip, torn-line recovery, rejected input leaves the file untouched, resume."""

import json
import math
import re

import numpy as np
import pytest

from handover_tutorial import params
from handover_tutorial.feedback.log import FeedbackLog, describe_differences
from handover_tutorial.feedback.records import Preference, Rating, Same, Skip
from handover_tutorial.sim.record import Metrics

METRICS = {"handover_time": 0.56, "peak_force": 39.4, "peak_torque": 5.5, "peak_force_rate": 250.0,
           "time_to_peak_force": 0.3, "outcome": "success"}


def _fill(log, n=3):
    rng = np.random.default_rng(0)
    for i in range(n):
        omega = params.clip_to_bounds(rng.normal(params.INITIAL_MEAN, params.INITIAL_STD))
        log.add_episode(log.next_episode_id(), 0.1 + 0.3 * i, omega, METRICS, {"seed": i})


def _assert_valid_jsonl(path):
    data = path.read_bytes()
    assert data.endswith(b"\n")
    return [json.loads(line) for line in data.decode("ascii").splitlines()]


def test_round_trip(tmp_path):
    path = tmp_path / "session" / "log.jsonl"
    log = FeedbackLog(path, metadata={"seed": 7, "L": 40})
    _fill(log)
    records = [Rating(0, 7), Preference(1, 0), Same(2, 1), Skip(2)]
    for r in records:
        log.append(r)
    again = FeedbackLog(path)
    assert again.metadata == {"seed": 7, "L": 40}
    assert again.episodes == log.episodes
    assert list(again.feedback) == records
    assert again.next_episode_id() == 3
    assert again.episode(1).context == pytest.approx(0.4)
    assert again.recovered_torn_line is False
    lines = _assert_valid_jsonl(path)
    assert [e["kind"] for e in lines] == ["header", "episode", "episode", "episode", "rating", "preference",
                                          "same", "skip"]


def test_the_log_writes_bytes_as_they_are_where_files_open_in_text_mode(tmp_path, monkeypatch):
    # Windows opens a descriptor in text mode unless the flags carry O_BINARY: os.write then stores each "\n" as
    # "\r\n" and reports the bytes it was given. Imitated here, the log must still take record after record.
    import os

    binary = 1 << 29
    text_mode: set[int] = set()
    real_open, real_write = os.open, os.write

    def open_(path, flags, *args):
        fd = real_open(path, flags & ~binary, *args)
        (text_mode.discard if flags & binary else text_mode.add)(fd)  # a number is reused once closed
        return fd

    def write(fd, data):
        if fd in text_mode:
            real_write(fd, bytes(data).replace(b"\n", b"\r\n"))
            return len(data)
        return real_write(fd, data)

    monkeypatch.setattr(os, "O_BINARY", binary, raising=False)
    monkeypatch.setattr(os, "open", open_)
    monkeypatch.setattr(os, "write", write)
    path = tmp_path / "log.jsonl"
    log = FeedbackLog(path, metadata={"seed": 7})
    _fill(log)
    log.append(Rating(0, 7))
    log.append(Preference(1, 0))
    monkeypatch.undo()
    assert b"\r" not in path.read_bytes()
    assert list(FeedbackLog(path).feedback) == [Rating(0, 7), Preference(1, 0)]


def test_episode_arrays_and_gp_data_for_resuming(tmp_path):
    log = FeedbackLog(tmp_path / "log.jsonl")
    _fill(log)
    log.append(Rating(2, 9))
    log.append(Preference(0, 1))
    reopened = FeedbackLog(tmp_path / "log.jsonl")
    ids, contexts, omegas = reopened.episode_arrays()
    assert ids.tolist() == [0, 1, 2]
    np.testing.assert_allclose(contexts, [0.1, 0.4, 0.7])
    assert omegas.shape == (3, params.DIM)
    np.testing.assert_allclose(omegas[1], log.episode(1).omega_array)
    prefs, (r_idx, r_val) = reopened.gp_data()
    assert prefs.tolist() == [[0, 1]] and r_idx.tolist() == [2] and r_val.tolist() == [9.0]


def test_metrics_record_and_nan_are_stored_as_json(tmp_path):
    log = FeedbackLog(tmp_path / "log.jsonl")
    failed = Metrics(math.nan, 30.0, 4.0, 100.0, math.nan, "no_release")
    log.add_episode(0, 0.5, params.INITIAL_MEAN, failed, {"note": np.float64(1.5), "series": np.arange(3)})
    text = (tmp_path / "log.jsonl").read_text(encoding="utf-8")
    assert "NaN" not in text
    ep = FeedbackLog(tmp_path / "log.jsonl").episode(0)
    assert ep.metrics["handover_time"] is None and ep.metrics["outcome"] == "no_release"
    assert ep.extra == {"note": 1.5, "series": [0, 1, 2]}


def test_torn_last_line_is_recovered_and_the_log_stays_usable(tmp_path):
    path = tmp_path / "log.jsonl"
    log = FeedbackLog(path)
    _fill(log)
    log.append(Rating(0, 5))
    log.append(Preference(2, 1))
    complete = path.read_bytes()
    torn = b'{"kind":"rating","episode_id":1,"va'
    with open(path, "ab") as f:
        f.write(torn)

    recovered = FeedbackLog(path)
    assert recovered.recovered_torn_line is True
    assert recovered.torn_bytes == torn
    assert path.read_bytes() == complete
    assert list(recovered.feedback) == [Rating(0, 5), Preference(2, 1)]
    assert len(recovered.episodes) == 3

    recovered.append(Rating(1, 8))
    lines = _assert_valid_jsonl(path)
    assert lines[-1] == {"kind": "rating", "episode_id": 1, "value": 8}
    assert list(FeedbackLog(path).feedback)[-1] == Rating(1, 8)


def test_zero_bytes_that_a_power_cut_left_at_the_end_are_cut_like_a_torn_line(tmp_path):
    path = tmp_path / "log.jsonl"
    log = FeedbackLog(path)
    _fill(log)
    log.append(Rating(0, 5))
    complete = path.read_bytes()
    with open(path, "ab") as f:
        f.write(b"\x00" * 8)  # the file's new size reached the disk, its data did not

    recovered = FeedbackLog(path)
    assert recovered.recovered_torn_line is True
    assert path.read_bytes() == complete
    assert list(recovered.feedback) == [Rating(0, 5)] and len(recovered.episodes) == 3
    # Zero bytes in the middle of the log are damage, not a torn end: named by their line, the file left alone.
    with open(path, "ab") as f:
        f.write(b"\x00" * 8 + b"\n" + json.dumps({"kind": "rating", "episode_id": 1, "value": 4}).encode() + b"\n")
    damaged = path.read_bytes()
    with pytest.raises(ValueError, match="line 5 is corrupt"):
        FeedbackLog(path)
    assert path.read_bytes() == damaged


def _files_only_open_for_reading(monkeypatch):
    """The log's module sees every file as read-only (as for a user without write permission; chmod alone does
    not stop root)."""
    import builtins

    from handover_tutorial.feedback import log as log_module

    def read_only_open(file, mode="r", *args, **kwargs):
        if any(flag in mode for flag in "wa+x"):
            raise PermissionError(13, "Permission denied", str(file))
        return builtins.open(file, mode, *args, **kwargs)

    monkeypatch.setattr(log_module, "open", read_only_open, raising=False)


@pytest.mark.parametrize("tail", [b'{"kind":"rating","episode_id":1,"va',
                                  b'{"kind":"rating","episode_id":1,"value":4}'])
def test_a_read_only_log_with_an_unfinished_last_line_is_read_and_refuses_to_write(tmp_path, monkeypatch, tail):
    path = tmp_path / "log.jsonl"
    log = FeedbackLog(path)
    _fill(log)
    log.append(Rating(0, 5))
    with open(path, "ab") as f:
        f.write(tail)
    before = path.read_bytes()
    _files_only_open_for_reading(monkeypatch)

    reader = FeedbackLog(path)
    assert len(reader.episodes) == 3
    complete = tail.endswith(b"}")
    assert list(reader.feedback) == ([Rating(0, 5), Rating(1, 4)] if complete else [Rating(0, 5)])
    assert reader.recovered_torn_line is False and "Permission denied" in reader.unrepaired
    with pytest.raises(OSError, match="cannot write to .*unfinished.*Nothing was written"):
        reader.append(Rating(2, 7))
    assert path.read_bytes() == before

    monkeypatch.undo()  # writable again: opening mends the line, and the log takes answers
    mended = FeedbackLog(path)
    assert mended.unrepaired is None
    mended.append(Rating(2, 7))
    assert list(FeedbackLog(path).feedback)[-1] == Rating(2, 7)
    _assert_valid_jsonl(path)


def test_a_complete_last_entry_missing_only_its_newline_is_kept(tmp_path):
    path = tmp_path / "log.jsonl"
    log = FeedbackLog(path)
    _fill(log, 1)
    with open(path, "ab") as f:
        f.write(b'{"kind":"rating","episode_id":0,"value":6}')
    reopened = FeedbackLog(path)
    assert reopened.recovered_torn_line is False
    assert list(reopened.feedback) == [Rating(0, 6)]
    _assert_valid_jsonl(path)


@pytest.mark.parametrize("bad_line", [b"{not json", b'{"kind":"rating","episode_id":0,"value":11}', b"[1]",
                                      b'{"kind":"rating","episode_id":42,"value":5}',
                                      b'{"kind":"episode","episode_id":5,"context":0.5,"omega":{"stiffness_x":null}}',
                                      b'{"kind":["rating"]}', b'{"kind":"rating"}'])
def test_a_corrupt_line_in_the_middle_names_its_number_and_changes_nothing(tmp_path, bad_line):
    path = tmp_path / "log.jsonl"
    log = FeedbackLog(path)
    _fill(log, 2)  # lines 1 and 2
    with open(path, "ab") as f:
        f.write(bad_line + b"\n" + b'{"kind":"rating","episode_id":0,"value":6}\n' + b'{"kind":"ski')
    before = path.read_bytes()
    with pytest.raises(ValueError, match="line 3"):
        FeedbackLog(path)
    assert path.read_bytes() == before  # not even the torn tail was cut


def _forged(kind, *values):
    """A record of ``kind`` with these field values, made without running its constructor's checks."""
    record = object.__new__(kind)
    for name, value in zip(kind.__dataclass_fields__, values, strict=True):
        object.__setattr__(record, name, value)
    return record


def test_rejected_input_leaves_the_file_byte_for_byte_unchanged(tmp_path):
    path = tmp_path / "log.jsonl"
    log = FeedbackLog(path)
    _fill(log, 2)
    log.append(Rating(0, 4))
    before = path.read_bytes()
    # Records forged around their own checks (fields set on a bare instance) must not get in either.
    attempts = [
        (lambda: log.append(_forged(Rating, 0, 0)), "rating value 0 is out of range"),
        (lambda: log.append(_forged(Rating, 0, 11)), "rating value 11 is out of range"),
        (lambda: log.append(_forged(Rating, 0, 7.5)), "rating value 7.5 is invalid"),
        (lambda: log.append(_forged(Rating, 0, math.nan)), "rating value nan is invalid"),
        (lambda: log.append(Rating(5, 7)), "episode ids [5] that are not in the log"),
        (lambda: log.append(Preference(1, 9)), "episode ids [9] that are not in the log"),
        (lambda: log.append(_forged(Preference, 1, 1)), "cannot be preferred over itself"),
        (lambda: log.append(_forged(Same, 0, 0)), "cannot be compared with itself"),
        (lambda: log.append({"kind": "rating", "episode_id": 0, "value": 5}), "is not a feedback record"),
        (lambda: log.add_episode(0, 0.5, params.INITIAL_MEAN, METRICS), "episode 0 is already in the log"),
        (lambda: log.add_episode(2, 1.5, params.INITIAL_MEAN, METRICS), "speed = 1.5 m/s is outside"),
        (lambda: log.add_episode(2, 0.5, params.as_array(d_min=700.0), METRICS), "d_min = 700 mm must be smaller"),
        (lambda: log.add_episode(2, 0.5, np.ones(3), METRICS), "has 7 values"),
        (lambda: log.add_episode(2, 0.5, params.INITIAL_MEAN, METRICS, {"f": object()}), "cannot be stored as JSON"),
        (lambda: log.add_episode(-1, 0.5, params.INITIAL_MEAN, METRICS), "episode_id = -1 is negative"),
    ]
    for attempt, words in attempts:
        with pytest.raises(ValueError, match=re.escape(words)):
            attempt()
        assert path.read_bytes() == before
    assert list(log.feedback) == [Rating(0, 4)] and len(log.episodes) == 2
    assert list(FeedbackLog(path).feedback) == [Rating(0, 4)]


def test_unknown_episode_error_says_an_answer_must_refer_to_a_logged_episode(tmp_path):
    log = FeedbackLog(tmp_path / "log.jsonl")
    with pytest.raises(ValueError, match="logged episode"):
        log.append(Rating(0, 5))


def test_resume_continues_ids_and_appends_after_the_old_entries(tmp_path):
    path = tmp_path / "log.jsonl"
    first = FeedbackLog(path, metadata={"seed": 1})
    _fill(first, 2)
    first.append(Rating(1, 3))
    resumed = FeedbackLog(path, metadata={"seed": 1})
    assert resumed.next_episode_id() == 2
    _fill(resumed, 1)
    resumed.append(Preference(2, 1))
    final = FeedbackLog(path, create=False)
    assert [e.episode_id for e in final.episodes] == [0, 1, 2]
    assert list(final.feedback) == [Rating(1, 3), Preference(2, 1)]


def test_metadata_must_match_an_existing_header(tmp_path):
    path = tmp_path / "log.jsonl"
    FeedbackLog(path, metadata={"seed": 1})
    with pytest.raises(ValueError, match="metadata"):
        FeedbackLog(path, metadata={"seed": 2})
    headerless = tmp_path / "plain.jsonl"
    _fill(FeedbackLog(headerless), 1)
    with pytest.raises(ValueError, match="header"):
        FeedbackLog(headerless, metadata={"seed": 1})
    assert FeedbackLog(headerless).metadata == {}


def test_create_false_requires_an_existing_file(tmp_path):
    with pytest.raises(FileNotFoundError):
        FeedbackLog(tmp_path / "missing.jsonl", create=False)
    assert not (tmp_path / "missing.jsonl").exists()


def test_blank_lines_carry_nothing_and_are_skipped(tmp_path):
    path = tmp_path / "log.jsonl"
    log = FeedbackLog(path)
    _fill(log, 2)
    with open(path, "ab") as f:  # e.g. an editor that added empty lines
        f.write(b"\n   \n" + b'{"kind":"rating","episode_id":0,"value":6}\n\n')
    before = path.read_bytes()
    reopened = FeedbackLog(path)
    assert len(reopened.episodes) == 2 and list(reopened.feedback) == [Rating(0, 6)]
    assert path.read_bytes() == before
    reopened.append(Rating(1, 3))
    assert list(FeedbackLog(path).feedback) == [Rating(0, 6), Rating(1, 3)]


def test_a_second_writer_is_refused_and_nothing_is_lost(tmp_path):
    """Two notebooks on one log would hand out the same episode ids: the one that writes second is stopped."""
    path = tmp_path / "log.jsonl"
    _fill(FeedbackLog(path), 3)
    a, b = FeedbackLog(path), FeedbackLog(path)
    a.add_episode(a.next_episode_id(), 0.2, params.INITIAL_MEAN, {"outcome": "drop"})
    a.append(Rating(3, 1))
    before = path.read_bytes()
    with pytest.raises(RuntimeError, match="changed on disk since this log object last read or wrote it"):
        b.add_episode(b.next_episode_id(), 0.9, params.INITIAL_MEAN, METRICS)  # the same id 3
    with pytest.raises(RuntimeError, match="open the log again"):
        b.append(Rating(2, 10))
    assert path.read_bytes() == before and len(_assert_valid_jsonl(path)) == 5
    again = FeedbackLog(path)  # reopened, it reads what a wrote and goes on from there
    assert again.next_episode_id() == 4 and list(again.feedback) == [Rating(3, 1)]
    again.append(Preference(3, 0))
    with pytest.raises(RuntimeError, match="changed on disk"):
        a.append(Rating(0, 5))


def test_the_same_episode_id_twice_in_a_log_is_an_error_naming_both_lines(tmp_path):
    path = tmp_path / "log.jsonl"
    _fill(FeedbackLog(path), 2)  # lines 1 and 2, ids 0 and 1
    lines = path.read_bytes().splitlines(keepends=True)
    with open(path, "ab") as f:
        f.write(lines[1])  # id 1 again, as a second writer of the old format could leave it
    before = path.read_bytes()
    with pytest.raises(ValueError, match=r"line 3 is corrupt \(episode 1 was already logged on line 2"):
        FeedbackLog(path)
    assert path.read_bytes() == before


def test_a_path_that_is_a_folder_or_under_a_file_is_refused_by_name(tmp_path):
    with pytest.raises(ValueError, match="is a folder, not a file"):
        FeedbackLog(tmp_path)
    with pytest.raises(ValueError, match="is a folder, not a file"):
        FeedbackLog("")
    (tmp_path / "afile").write_text("x")
    with pytest.raises(ValueError, match="afile is a file, not a folder"):
        FeedbackLog(tmp_path / "afile" / "log.jsonl")
    assert (tmp_path / "afile").read_text(encoding="utf-8") == "x"


@pytest.mark.parametrize("content", [b"my notes", b"[1, 2, 3]", b"first line\nsecond line"])
def test_a_file_that_is_not_a_log_is_refused_and_left_as_it_is(tmp_path, content):
    path = tmp_path / "notes.txt"
    path.write_bytes(content)
    with pytest.raises(ValueError, match="not a feedback log|is corrupt"):
        FeedbackLog(path)
    assert path.read_bytes() == content


def test_a_log_whose_first_write_was_torn_opens_empty(tmp_path):
    path = tmp_path / "log.jsonl"
    path.write_bytes(b'{"kind": "header", "format": "handover')  # the kernel died while writing the header
    log = FeedbackLog(path)
    assert log.recovered_torn_line and path.read_bytes() == b"" and len(log.episodes) == 0


@pytest.mark.parametrize(("theirs", "opens"), [({"seed": 4}, True), ({"seed": 5}, False)])
def test_two_sessions_that_start_one_log_at_the_same_moment(tmp_path, monkeypatch, theirs, opens):
    # Another kernel writes the header between this one's look at the new, empty file and its own header.
    path = tmp_path / "feedback.jsonl"
    write = FeedbackLog._write
    raced = []

    def other_first(self, entry):
        if not raced:
            raced.append(True)
            FeedbackLog(path, metadata=theirs)
        return write(self, entry)

    monkeypatch.setattr(FeedbackLog, "_write", other_first)
    if opens:  # the same metadata: nothing to choose between, and the log opens with the other's header
        log = FeedbackLog(path, metadata={"seed": 4})
        assert log.metadata == {"seed": 4} and path.read_text(encoding="utf-8").count('"header"') == 1
    else:
        with pytest.raises(ValueError, match="started at the same moment by another process, with other metadata"):
            FeedbackLog(path, metadata={"seed": 4})
        assert json.loads(path.read_text(encoding="utf-8"))["metadata"] == {"seed": 5}


def test_a_log_that_starts_with_a_blank_line_takes_its_header_and_reads_back(tmp_path):
    # `echo > log.jsonl` makes a file of one blank line: the header then stood on line 2 and the log could not
    # be opened again, with every answer after it.
    path = tmp_path / "log.jsonl"
    path.write_text("\n", encoding="utf-8")
    log = FeedbackLog(path, metadata={"seed": 3})
    log.add_episode(0, 0.5, params.INITIAL_MEAN)
    log.append(Rating(0, 7))
    again = FeedbackLog(path, metadata={"seed": 3})
    assert again.metadata == {"seed": 3} and again.feedback == (Rating(0, 7),)
    assert [type(e).__name__ for e in again.entries] == ["LoggedEpisode", "Rating"]
    # A header after an entry is still refused, naming the line.
    path.write_text(path.read_text(encoding="utf-8") + path.read_text(encoding="utf-8").splitlines()[1] + "\n",
                    encoding="utf-8")
    with pytest.raises(ValueError, match="line 5 is corrupt .*a header is allowed on the first line only"):
        FeedbackLog(path)


def test_metadata_that_differs_by_a_missing_entry_says_which(tmp_path):
    path = tmp_path / "log.jsonl"
    FeedbackLog(path, metadata={"seed": 3, "settings": {"batch": 2, "note": None}})
    with pytest.raises(ValueError, match=r"other metadata: note None in the log, missing now$"):
        FeedbackLog(path, metadata={"seed": 3, "settings": {"batch": 2}})
    assert describe_differences({"a": {"n": 1}, "b": {"n": 1}}, {"a": {"n": 1}, "b": {"n": 2}}) == \
        "b.n 1 there, 2 now"


@pytest.mark.parametrize("episode_id", [True, 1.0, [1], 2**63])
def test_an_id_that_is_no_episode_id_is_refused_by_name(tmp_path, episode_id):
    log = FeedbackLog(tmp_path / "log.jsonl")
    log.add_episode(1, 0.5, params.INITIAL_MEAN)
    with pytest.raises(ValueError, match="episode_id = .* (is not an episode id|is too large)"):
        log.episode(episode_id)
    with pytest.raises(ValueError, match="(is not an episode id|is too large)"):
        log.add_episode(episode_id, 0.5, params.INITIAL_MEAN)
