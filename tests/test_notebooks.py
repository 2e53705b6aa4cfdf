"""Every chapter notebook executes headless with the short settings, and is committed clean.

Each chapter runs once, in its own subprocess (``python -m handover_tutorial.book --test-mode``), in a temporary
copy of its folder with one BLAS thread; two chapters run side by side on the two cores.
"""

from __future__ import annotations

import json
import re
import subprocess
import sys
from concurrent.futures import ThreadPoolExecutor
from pathlib import Path

import pytest

from handover_tutorial.book import chapter_notebooks, kernel_environment

ROOT = Path(__file__).resolve().parent.parent
CHAPTERS = chapter_notebooks(ROOT / "notebooks")
IDS = [path.stem for path in CHAPTERS]
WORKERS = 2
#: Seconds one chapter may take in test mode before the run is called stuck (generous: the target is < 60 s).
CHAPTER_TIMEOUT = 600


def _load(path: Path) -> dict:
    return json.loads(path.read_text(encoding="utf-8"))


def _code_cells(notebook: dict) -> list[dict]:
    return [cell for cell in notebook["cells"] if cell["cell_type"] == "code"]


def _source(cell: dict) -> str:
    source = cell["source"]
    return source if isinstance(source, str) else "".join(source)


def test_there_are_chapters():
    names = {path.parent.name for path in CHAPTERS}
    mine = {"05_feedback", "06_gp_latent_reward", "07_creps", "08_learning_the_handover"}
    assert mine <= names, f"missing chapters: {sorted(mine - names)}"


@pytest.mark.parametrize("path", CHAPTERS, ids=IDS)
def test_committed_without_outputs(path):
    dirty = [
        index
        for index, cell in enumerate(_code_cells(_load(path)))
        if cell.get("outputs") or cell.get("execution_count") is not None
    ]
    assert not dirty, f"{path.name}: code cells {dirty} were committed with outputs or execution counts"


@pytest.mark.parametrize("path", CHAPTERS, ids=IDS)
def test_every_cell_has_its_own_id(path):
    """nbformat 4.5 cells carry an id (nbformat warns about a missing one and will refuse it), unique in the
    notebook: JupyterLab's collaboration and nbgrader's cell tracking rely on it."""
    notebook = _load(path)
    assert (notebook["nbformat"], notebook["nbformat_minor"]) >= (4, 5), path.name
    ids = [cell.get("id") for cell in notebook["cells"]]
    missing = [k for k, cell_id in enumerate(ids) if not cell_id]
    assert not missing, f"{path.name}: cells {missing} have no id"
    assert len(set(ids)) == len(ids), f"{path.name}: repeated cell ids"


@pytest.mark.parametrize("path", CHAPTERS, ids=IDS)
def test_first_code_cell_checks_the_version(path):
    first = _source(_code_cells(_load(path))[0])
    assert "handover_tutorial.__version__" in first, f"{path.name}: the first code cell does not read the version"
    assert "handover_tutorial.require_version(" in first, f"{path.name}: the first code cell does not check the version"
    assert "print" in first, f"{path.name}: the first code cell does not print the version"


@pytest.mark.parametrize("path", CHAPTERS, ids=IDS)
def test_ends_with_what_the_paper_says(path):
    markdown = [_source(cell) for cell in _load(path)["cells"] if cell["cell_type"] == "markdown"]
    assert markdown, f"{path.name} has no text"
    tail = "\n".join(markdown[-2:]).lower()
    assert "what the paper says" in tail, f"{path.name}: no closing 'What the paper says / what we see' note"
    assert "further reading" in tail, f"{path.name}: no pointers for further reading at the end"


def _nbgrader(cell: dict) -> dict:
    return cell.get("metadata", {}).get("nbgrader", {})


@pytest.mark.parametrize("path", CHAPTERS, ids=IDS)
def test_cells_outside_the_exercises_never_call_the_students_functions(path):
    """In a student release the exercise functions raise NotImplementedError: the rest of the chapter must run
    on the package's implementation (``grip.calibrate``, ``impedance.critical_damping``), never on theirs."""
    cells = _load(path)["cells"]
    names = {
        name
        for cell in cells
        if _nbgrader(cell).get("solution")
        for name in re.findall(r"^def (\w+)", _source(cell), flags=re.M)
    }
    calls = [
        (index, name)
        for index, cell in enumerate(cells)
        if cell["cell_type"] == "code" and not _nbgrader(cell).get("solution") and not _nbgrader(cell).get("grade")
        for name in sorted(names)
        if re.search(rf"(?<![.\w]){name}\s*\(", _source(cell))
    ]
    assert not calls, f"{path.name}: ungraded cells (index, function) call an exercise function: {calls}"


def _execute(path: Path, outdir: Path) -> subprocess.CompletedProcess:
    return subprocess.run(
        [sys.executable, "-m", "handover_tutorial.book", str(outdir), "--chapters", path.parent.name,
         "--test-mode", "--no-html"],
        cwd=ROOT,
        env=kernel_environment(test_mode=True),
        capture_output=True,
        text=True,
        timeout=CHAPTER_TIMEOUT,
    )


@pytest.fixture(scope="module")
def executed(tmp_path_factory):
    """Every chapter executed once: name -> (completed process, executed notebook dict or None)."""
    outdir = tmp_path_factory.mktemp("executed")
    with ThreadPoolExecutor(max_workers=WORKERS) as pool:
        runs = dict(zip(IDS, pool.map(lambda p: _execute(p, outdir / p.stem), CHAPTERS), strict=True))
    results = {}
    for name, run in runs.items():
        out = outdir / name / f"{name}.ipynb"
        results[name] = (run, _load(out) if out.is_file() else None)
    return results


@pytest.mark.slow
@pytest.mark.parametrize("path", CHAPTERS, ids=IDS)
def test_executes_in_test_mode(path, executed):
    run, notebook = executed[path.stem]
    assert run.returncode == 0, f"{path.name} failed to execute:\n{run.stdout[-3000:]}\n{run.stderr[-6000:]}"
    assert notebook is not None
    errors = [
        output
        for cell in _code_cells(notebook)
        for output in cell.get("outputs", [])
        if output.get("output_type") == "error"
    ]
    assert not errors, f"{path.name}: cells raised {[e.get('ename') for e in errors]}"
    # Every code cell ran (none skipped after an error), and the notebook said something.
    assert all(cell.get("execution_count") for cell in _code_cells(notebook) if _source(cell).strip())


@pytest.mark.slow
@pytest.mark.parametrize("path", CHAPTERS, ids=IDS)
def test_no_warnings_on_stderr(path, executed):
    _, notebook = executed[path.stem]
    if notebook is None:
        pytest.fail(f"{path.name} did not execute (see test_executes_in_test_mode)")
    warned = [
        index
        for index, cell in enumerate(_code_cells(notebook))
        for output in cell.get("outputs", [])
        if output.get("output_type") == "stream" and output.get("name") == "stderr"
        and "warning" in "".join(output.get("text", "")).lower()
    ]
    assert not warned, f"{path.name}: code cells {warned} printed warnings on stderr"


@pytest.mark.slow
@pytest.mark.parametrize("path", CHAPTERS, ids=IDS)
def test_figures_reach_the_page(path, executed):
    """A chapter that draws shows its figures in the executed notebook (the book and the students see them)."""
    _, notebook = executed[path.stem]
    if notebook is None:
        pytest.fail(f"{path.name} did not execute (see test_executes_in_test_mode)")
    draws = any("plt." in _source(cell) or "plots." in _source(cell) for cell in _code_cells(notebook))
    images = sum(
        "image/png" in output.get("data", {})
        for cell in _code_cells(notebook)
        for output in cell.get("outputs", [])
    )
    assert images > 0 or not draws, f"{path.name} draws figures but none reached the executed notebook"


def test_test_mode_reaches_the_kernel():
    """The switch the notebooks read is set in the kernel's environment by the test runner, and only then."""
    assert kernel_environment(test_mode=True)["HANDOVER_TUTORIAL_TEST"] == "1"
    assert "HANDOVER_TUTORIAL_TEST" not in kernel_environment(test_mode=False)
    assert kernel_environment(test_mode=True)["OMP_NUM_THREADS"] == "1"


@pytest.mark.slow
@pytest.mark.parametrize("path", CHAPTERS, ids=IDS)
def test_graded_cells_write_nothing_to_stderr(path, executed):
    """nbgrader gives zero points to a graded cell that writes to stderr (a PyBullet banner, a warning)."""
    _, notebook = executed[path.stem]
    if notebook is None:
        pytest.fail(f"{path.name} did not execute (see test_executes_in_test_mode)")
    noisy = [
        _nbgrader(cell)["grade_id"]
        for cell in _code_cells(notebook)
        if _nbgrader(cell).get("grade")
        for output in cell.get("outputs", [])
        if output.get("output_type") == "stream" and output.get("name") == "stderr"
    ]
    assert not noisy, f"{path.name}: graded cells {noisy} wrote to stderr"


def test_the_book_names_a_file_in_the_way_before_any_chapter_runs(tmp_path):
    (tmp_path / "taken").write_text("not a folder")
    result = subprocess.run([sys.executable, "-m", "handover_tutorial.book", str(tmp_path / "taken" / "book"),
                             "--chapters", CHAPTERS[0].parent.name], capture_output=True, text=True, timeout=120)
    assert result.returncode == 2 and "Traceback" not in result.stderr
    assert f"cannot be a folder: '{tmp_path / 'taken'}' is a file" in result.stderr
    assert (tmp_path / "taken").read_text(encoding="utf-8") == "not a folder"


def test_the_book_refuses_an_output_folder_it_cannot_use_before_any_chapter_runs(tmp_path):
    chapter = CHAPTERS[0]
    before = chapter.read_bytes()
    for outdir, words in (("", "outdir is empty"),
                          (str(chapter.parent), "is the folder of chapter " + chapter.parent.name),
                          ("/proc/book", "cannot be created")):
        result = subprocess.run([sys.executable, "-m", "handover_tutorial.book", outdir, "--chapters",
                                 chapter.parent.name], capture_output=True, text=True, timeout=120)
        assert result.returncode == 2 and "Traceback" not in result.stderr and words in result.stderr, result.stderr
        assert len(result.stderr.splitlines()) == 1, result.stderr  # one line, not argparse's usage first
    assert chapter.read_bytes() == before  # the committed chapter is never replaced
    # Installed from a wheel there is no notebooks/ beside the package: the book says so, and takes --notebooks.
    result = subprocess.run([sys.executable, "-m", "handover_tutorial.book", str(tmp_path / "book"), "--notebooks",
                             str(tmp_path / "nowhere")], capture_output=True, text=True, timeout=120)
    assert result.returncode == 2 and "Traceback" not in result.stderr
    assert f"no chapters: '{tmp_path / 'nowhere'}' is not a folder" in result.stderr
    assert not (tmp_path / "book").exists()


def test_a_chapter_whose_kernel_dies_is_marked_failed_and_the_others_are_written(tmp_path):
    import nbformat

    root = tmp_path / "notebooks"
    for name, source in (("01_fine", "print(6 * 7)"), ("02_dies", "import os\nos._exit(1)")):
        (root / name).mkdir(parents=True)
        nbformat.write(nbformat.v4.new_notebook(cells=[nbformat.v4.new_code_cell(source)]),
                       root / name / f"{name}.ipynb")
    # In a process of its own, as the book runs (the kernel client leaves its event loop to the process's end).
    script = (f"from handover_tutorial.book import build\n"
              f"chapters = build({str(tmp_path / 'book')!r}, root={str(root)!r}, html_pages=False)\n"
              f"assert all(0 < c.seconds < 300 for c in chapters), [c.seconds for c in chapters]\n"
              f"for c in chapters:\n"
              f"    print(c.name, c.error)\n")
    result = subprocess.run([sys.executable, "-c", script], capture_output=True, text=True, timeout=300)
    assert result.returncode == 0, result.stderr
    fine, dies = result.stdout.splitlines()[-2:]
    assert fine == "01_fine None" and dies.startswith("02_dies the kernel died")
    assert sorted(p.name for p in (tmp_path / "book").iterdir()) == ["01_fine.ipynb", "02_dies.ipynb"]
    outputs = nbformat.read(tmp_path / "book" / "01_fine.ipynb", as_version=4).cells[0].outputs
    assert outputs[0]["text"] == "42\n"


def test_the_book_renders_a_chapter_and_an_index_that_marks_a_failure(tmp_path):
    import nbformat

    from handover_tutorial.book import ExecutedChapter, render_html, write_index

    notebook = nbformat.v4.new_notebook(cells=[
        nbformat.v4.new_markdown_cell("# A chapter about springs"),
        nbformat.v4.new_code_cell("print(6 * 7)", outputs=[nbformat.v4.new_output("stream", text="42\n")]),
    ])
    page = render_html(notebook)
    assert "A chapter about springs" in page and "42" in page and page.lstrip().lower().startswith("<!doctype html")
    index = write_index(tmp_path, [ExecutedChapter("01_springs", notebook, None),
                                   ExecutedChapter("02_<dampers>", notebook, "a cell failed")])
    text = index.read_text(encoding="utf-8")
    assert '<a href="01_springs.html">01_springs</a></li>' in text
    assert '<a href="02_&lt;dampers&gt;.html">02_&lt;dampers&gt;</a> <strong>(failed' in text
    assert sorted(p.name for p in tmp_path.iterdir()) == ["index.html"]
