"""Another process that holds an output folder, for the tests of one run per folder (test_files, test_experiment)."""

import importlib.util
import multiprocessing
from contextlib import contextmanager

import pytest

from handover_tutorial.files import only_writer

#: A run holds its folder with fcntl's advisory lock; Windows has none, and holds nothing (as the README says).
needs_folder_lock = pytest.mark.skipif(importlib.util.find_spec("fcntl") is None,
                                       reason="a folder is held with fcntl, which this platform does not have")


def _hold(folder, ready, release):
    with only_writer(folder):
        ready.set()
        release.wait(60)


@contextmanager
def held_by_another_process(folder):
    """While the block runs, a fresh process holds ``folder`` (files.only_writer); it lets go when the block ends."""
    context = multiprocessing.get_context("spawn")
    ready, release = context.Event(), context.Event()
    holder = context.Process(target=_hold, args=(str(folder), ready, release))
    holder.start()
    try:
        assert ready.wait(60), "the other process did not take the folder"
        yield
    finally:
        release.set()
        holder.join(60)
