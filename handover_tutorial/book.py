"""Build the book: execute every chapter notebook and render it to HTML.

``python -m handover_tutorial.book OUTDIR`` runs each chapter under ``notebooks/`` with the real settings (or the
short ones with ``--test-mode``) and writes ``OUTDIR/<NN_name>.html``, the executed notebook
``OUTDIR/<NN_name>.ipynb`` and an ``index.html`` linking them. Each chapter runs in a fresh copy of its folder
inside a temporary directory, so the files a chapter writes (figures, feedback logs) never land in the
repository, and in a kernel restricted to one BLAS thread so that two chapters can run side by side on two
cores without fighting over them. The committed notebooks are never modified.

This module is tooling around the chapters, not part of any chapter's derivation.
"""

from __future__ import annotations

import html
import math
import os
import shutil
import sys
import tempfile
import time
from collections.abc import Sequence
from concurrent.futures import ThreadPoolExecutor
from dataclasses import dataclass
from pathlib import Path

from handover_tutorial.files import cannot_write_in, file_in_the_way, write_whole

#: Environment variables that pin numpy's BLAS (and OpenMP) to one thread in the kernel.
ONE_THREAD = {name: "1" for name in ("OMP_NUM_THREADS", "OPENBLAS_NUM_THREADS", "MKL_NUM_THREADS")}

#: Seconds one cell may take before the build gives up on a chapter.
CELL_TIMEOUT = 3600


def notebooks_dir() -> Path:
    """The repository's notebooks/ folder (next to the package in a source checkout)."""
    return Path(__file__).resolve().parent.parent / "notebooks"


def chapter_notebooks(root: Path | None = None, names: Sequence[str] | None = None) -> list[Path]:
    """The chapter notebooks ``root/<NN_name>/<NN_name>.ipynb`` in chapter order.

    names: restrict to these chapter folders (e.g. ``["07_creps"]``); an unknown name raises ValueError listing
    the chapters there are.
    """
    root = notebooks_dir() if root is None else Path(root)
    if not root.is_dir():
        raise ValueError(f"no chapters: {str(root)!r} is not a folder (the book is built from the notebooks/ folder "
                         "of a source checkout; name it with --notebooks DIR)")
    found = sorted(
        folder / f"{folder.name}.ipynb"
        for folder in root.iterdir()
        if folder.is_dir() and folder.name[:2].isdigit() and (folder / f"{folder.name}.ipynb").is_file()
    )
    if names is None:
        return found
    by_name = {path.parent.name: path for path in found}
    unknown = [name for name in names if name not in by_name]
    if unknown:
        raise ValueError(f"unknown chapter(s) {unknown}; the chapters are {sorted(by_name)}")
    return [by_name[name] for name in names]


def kernel_environment(test_mode: bool) -> dict[str, str]:
    """The environment a chapter's kernel gets: one BLAS thread, and the test-mode switch set or cleared."""
    env = dict(os.environ)
    env.update(ONE_THREAD)
    if test_mode:
        env["HANDOVER_TUTORIAL_TEST"] = "1"
    else:
        env.pop("HANDOVER_TUTORIAL_TEST", None)
    # Figures go into the notebook (inline), whatever backend the caller's environment asks for; headless.
    env["MPLBACKEND"] = "module://matplotlib_inline.backend_inline"
    return env


@dataclass
class ExecutedChapter:
    """One executed chapter: its name, the executed notebook (nbformat node), the error, if any, and how long it
    took to execute (wall-clock seconds, kernel start included)."""

    name: str
    notebook: object
    error: str | None
    seconds: float = math.nan


def execute_chapter(path: Path, test_mode: bool = False, timeout: int = CELL_TIMEOUT) -> ExecutedChapter:
    """Execute one chapter notebook in a temporary copy of its folder and return the executed notebook.

    path: the chapter's .ipynb; test_mode: run the short settings (HANDOVER_TUTORIAL_TEST=1); timeout: seconds
    per cell. A failing cell, a cell that runs out of time and a kernel that dies do not raise: the error text
    comes back in ``error`` and the notebook holds the outputs up to the failure.
    """
    import nbformat
    from nbclient import NotebookClient
    from nbclient.exceptions import CellExecutionError, CellTimeoutError, DeadKernelError

    path = Path(path)
    notebook = nbformat.read(path, as_version=4)
    start = time.perf_counter()
    # A kernel that still holds its folder (Windows) must not cost the whole book when the copy is removed.
    with tempfile.TemporaryDirectory(prefix=f"book-{path.stem}-", ignore_cleanup_errors=True) as tmp:
        workdir = Path(tmp) / path.parent.name
        shutil.copytree(path.parent, workdir, ignore=shutil.ignore_patterns(".ipynb_checkpoints"))
        client = NotebookClient(
            notebook,
            timeout=timeout,
            kernel_name="python3",
            resources={"metadata": {"path": str(workdir)}},
        )
        error = None
        try:
            # Extra keywords reach the kernel manager: the kernel subprocess gets this environment.
            client.execute(env=kernel_environment(test_mode))
        except CellExecutionError as exc:
            error = str(exc)
        except CellTimeoutError as exc:
            error = f"a cell ran longer than {timeout} s: {exc}"
        except DeadKernelError as exc:
            error = f"the kernel died (out of memory, or a crash in compiled code): {exc}"
    return ExecutedChapter(path.stem, notebook, error, time.perf_counter() - start)


def render_html(notebook) -> str:
    """The executed notebook as a standalone HTML page (nbconvert's lab template)."""
    from nbconvert import HTMLExporter

    body, _ = HTMLExporter(template_name="lab").from_notebook_node(notebook)
    return body


def write_index(outdir: Path, chapters: Sequence[ExecutedChapter]) -> Path:
    """Write OUTDIR/index.html linking the rendered chapters (and marking the ones that failed)."""
    items = []
    for chapter in chapters:
        name = html.escape(chapter.name)
        status = "" if chapter.error is None else " <strong>(failed: see the page)</strong>"
        items.append(f'<li><a href="{name}.html">{name}</a>{status}</li>')
    page = (
        "<!DOCTYPE html>\n<html><head><meta charset='utf-8'><title>handover_tutorial: the book</title></head>"
        "<body><h1>Learning dynamic robot-to-human handover from human feedback</h1><ol>\n"
        + "\n".join(items)
        + "\n</ol></body></html>\n"
    )
    index = outdir / "index.html"
    write_whole(index, lambda part: part.write_text(page, encoding="utf-8"))
    return index


def build(
    outdir: Path,
    names: Sequence[str] | None = None,
    test_mode: bool = False,
    workers: int = 1,
    html_pages: bool = True,
    root: Path | None = None,
) -> list[ExecutedChapter]:
    """Execute the chapters and write the executed notebooks (and HTML pages) to ``outdir``.

    names: chapter folders to build (default: all); workers: chapters executed side by side (≥ 1).
    Returns the executed chapters in chapter order.
    """
    if not isinstance(workers, int) or workers < 1:
        raise ValueError(f"workers must be an integer >= 1, got {workers!r}")
    import nbformat

    paths = chapter_notebooks(root, names)
    if not str(outdir).strip():
        raise ValueError("outdir is empty: name the folder the book goes to, e.g. build/book")
    outdir = Path(outdir)
    # All said before the chapters run for minutes.
    blocking = file_in_the_way(outdir)
    if blocking is not None:
        raise ValueError(f"outdir = {str(outdir)!r} cannot be a folder: {str(blocking)!r} is a file")
    for path in paths:
        if (outdir / path.name).resolve() == path.resolve():
            raise ValueError(f"outdir = {str(outdir)!r} is the folder of chapter {path.parent.name}: the executed "
                             "notebook would replace the chapter itself; choose another folder, e.g. build/book")
    try:
        outdir.mkdir(parents=True, exist_ok=True)
    except OSError as error:
        raise ValueError(f"outdir = {str(outdir)!r} cannot be created: {error.strerror or error}") from None
    unwritable = cannot_write_in(outdir)
    if unwritable is not None:
        raise ValueError(f"outdir = {str(outdir)!r} takes no new file: {unwritable.strerror or unwritable}")
    with ThreadPoolExecutor(max_workers=workers) as pool:
        chapters = list(pool.map(lambda p: execute_chapter(p, test_mode=test_mode), paths))
    for chapter in chapters:
        write_whole(outdir / f"{chapter.name}.ipynb",
                    lambda part, notebook=chapter.notebook: nbformat.write(notebook, part))
        if html_pages:
            page = render_html(chapter.notebook)
            write_whole(outdir / f"{chapter.name}.html",
                        lambda part, page=page: part.write_text(page, encoding="utf-8"))
    if html_pages:
        write_index(outdir, chapters)
    return chapters


def _duration(seconds: float) -> str:
    """'40 s' or '6 min 5 s': how long a chapter took, to the second."""
    whole = round(seconds)
    return f"{whole} s" if whole < 60 else f"{whole // 60} min {whole % 60} s"


def main(argv: Sequence[str] | None = None) -> int:
    """Command line: ``python -m handover_tutorial.book OUTDIR [--chapters ...] [--test-mode] [--workers N]
    [--no-html] [--notebooks DIR]``."""
    from handover_tutorial.cli import WORKERS_MAX, OneLineErrorParser, integers_up_to

    parser = OneLineErrorParser(prog="python -m handover_tutorial.book", description=__doc__.split("\n")[0])
    parser.add_argument("outdir", help="where the HTML pages and executed notebooks go")
    parser.add_argument("--chapters", nargs="+", default=None, help="chapter folders, e.g. 07_creps")
    parser.add_argument("--test-mode", action="store_true", help="short settings (HANDOVER_TUTORIAL_TEST=1)")
    parser.add_argument("--workers", type=integers_up_to(WORKERS_MAX), default=1,
                        help=f"chapters executed side by side, 1 to {WORKERS_MAX} (1)")
    parser.add_argument("--no-html", action="store_true", help="write only the executed notebooks")
    parser.add_argument("--notebooks", default=None, metavar="DIR",
                        help="the folder of the chapter folders (default: notebooks/ beside the package)")
    args = parser.parse_args(argv)
    try:
        chapters = build(args.outdir, args.chapters, args.test_mode, args.workers, not args.no_html,
                         root=args.notebooks)
    except ValueError as error:
        parser.error(str(error))
    except OSError as error:  # the folder stopped taking files while the chapters ran (a full disk, say)
        print(f"error: cannot write the book to {args.outdir}: {error}", file=sys.stderr)
        return 1
    failed = [chapter for chapter in chapters if chapter.error is not None]
    for chapter in chapters:
        print(f"{chapter.name}: {'ok' if chapter.error is None else 'FAILED'} ({_duration(chapter.seconds)})")
    for chapter in failed:
        print(f"\n{chapter.name} failed:\n{chapter.error}", file=sys.stderr)
    return 1 if failed else 0


if __name__ == "__main__":
    sys.exit(main())
