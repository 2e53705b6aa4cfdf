"""Kept files are written whole or not at all; a file where a folder must be is named; one process at a time
holds an output folder."""

import re
import threading

import pytest
from folder_support import held_by_another_process, needs_folder_lock

from handover_tutorial.files import LOCK_FILE, FolderInUse, file_in_the_way, only_writer, write_whole


def test_write_whole_replaces_the_file_in_one_step(tmp_path):
    path = tmp_path / "summary.json"
    path.write_text("old")
    write_whole(path, lambda part: part.write_text("new"))
    assert path.read_text(encoding="utf-8") == "new" and sorted(p.name for p in tmp_path.iterdir()) == ["summary.json"]


@pytest.mark.parametrize("error", [OSError("disk full"), KeyboardInterrupt()])
def test_a_write_that_fails_half_way_leaves_the_old_file_and_no_part(tmp_path, error):
    path = tmp_path / "figure.png"
    path.write_bytes(b"old figure")

    def half_then_fail(part):
        part.write_bytes(b"half a fig")
        raise error

    with pytest.raises(type(error)):
        write_whole(path, half_then_fail)
    assert path.read_bytes() == b"old figure" and sorted(p.name for p in tmp_path.iterdir()) == ["figure.png"]


def test_file_in_the_way_names_the_nearest_existing_file(tmp_path):
    blocker = tmp_path / "results"
    blocker.write_text("not a folder")
    assert file_in_the_way(blocker / "run" / "deeper") == blocker
    assert file_in_the_way(blocker) == blocker
    assert file_in_the_way(tmp_path / "new" / "run") is None
    assert file_in_the_way(tmp_path) is None


@needs_folder_lock
def test_a_folder_held_by_one_process_is_refused_to_another_until_it_is_released(tmp_path):
    with (held_by_another_process(tmp_path),
          pytest.raises(FolderInUse, match=f"another run is writing to {re.escape(str(tmp_path))}"),
          only_writer(tmp_path)):
        pass
    with only_writer(tmp_path), only_writer(tmp_path):  # free again; and within one process the hold nests
        pass
    assert sorted(p.name for p in tmp_path.iterdir()) == [LOCK_FILE]


def test_two_writers_of_one_file_each_write_whole(tmp_path):
    path = tmp_path / "summary.json"
    errors = []

    def keep(text):
        try:
            for _ in range(200):
                write_whole(path, lambda part: part.write_text(text * 1000))
        except Exception as error:  # noqa: BLE001 - collected, the test fails below
            errors.append(error)

    threads = [threading.Thread(target=keep, args=(letter,)) for letter in "ab"]
    for thread in threads:
        thread.start()
    for thread in threads:
        thread.join()
    assert errors == []  # one shared part name made one writer's replace fail
    assert path.read_text(encoding="utf-8") in ("a" * 1000, "b" * 1000)
    assert sorted(p.name for p in tmp_path.iterdir()) == ["summary.json"]
