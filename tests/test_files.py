"""Kept files are written whole or not at all; a file where a folder must be is named."""

import pytest

from handover_tutorial.files import file_in_the_way, write_whole


def test_write_whole_replaces_the_file_in_one_step(tmp_path):
    path = tmp_path / "summary.json"
    path.write_text("old")
    write_whole(path, lambda part: part.write_text("new"))
    assert path.read_text() == "new" and sorted(p.name for p in tmp_path.iterdir()) == ["summary.json"]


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
