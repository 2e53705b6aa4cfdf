"""Real nbgrader on a copy of the course: the instructor versions earn full marks, the released ones zero.

For every chapter with graded cells, a temporary course directory gets notebooks/nbgrader_config.py and the
chapter's folder; ``nbgrader generate_assignment`` makes the student version; both versions are then submitted
(as students "instructor" and "student") and ``nbgrader autograde`` executes them with the short settings.
Chapters are graded side by side, each in its own course directory (nbgrader's gradebook is a SQLite file).
"""

from __future__ import annotations

import csv
import json
import os
import shutil
import subprocess
import sys
from concurrent.futures import ThreadPoolExecutor
from dataclasses import dataclass
from pathlib import Path

import pytest

from handover_tutorial.book import chapter_notebooks, kernel_environment

ROOT = Path(__file__).resolve().parent.parent
NOTEBOOKS = ROOT / "notebooks"
BIN = Path(sys.executable).parent
WORKERS = 2
TIMEOUT = 900
#: What a kernel says when a port chosen for it was taken before it could bind it.
PORT_RACE = "Address already in use"


def _load(path: Path) -> dict:
    return json.loads(path.read_text(encoding="utf-8"))


def _nbgrader(cell: dict) -> dict:
    return cell.get("metadata", {}).get("nbgrader", {})


def _source(cell: dict) -> str:
    source = cell["source"]
    return source if isinstance(source, str) else "".join(source)


def _graded(path: Path) -> bool:
    return any(_nbgrader(cell).get("grade") for cell in _load(path)["cells"])


ALL = chapter_notebooks(NOTEBOOKS)
GRADED = [path for path in ALL if _graded(path)]
IDS = [path.stem for path in GRADED]


@dataclass
class Graded:
    course: Path
    log: str
    scores: dict  # student -> (score, max_score)

    def released(self, name: str) -> dict:
        return _load(self.course / "release" / name / f"{name}.ipynb")

    def autograded(self, student: str, name: str) -> dict:
        return _load(self.course / "autograded" / student / name / f"{name}.ipynb")


def _run(args: list[str], course: Path) -> str:
    env = kernel_environment(test_mode=True)
    # nbgrader calls its own helpers (alembic) by name: the virtual environment's bin must come first.
    env["PATH"] = f"{BIN}{os.pathsep}{env.get('PATH', '')}"
    run = subprocess.run([str(BIN / "nbgrader"), *args], cwd=course, env=env, capture_output=True, text=True,
                         timeout=TIMEOUT)
    log = f"$ nbgrader {' '.join(args)}\n{run.stdout}\n{run.stderr}"
    if run.returncode != 0:
        raise AssertionError(f"nbgrader failed:\n{log[-6000:]}")
    return log


def _grade(path: Path, base: Path) -> Graded:
    name = path.parent.name
    course = base / name
    course.mkdir()
    shutil.copy(NOTEBOOKS / "nbgrader_config.py", course)
    shutil.copytree(path.parent, course / name, ignore=shutil.ignore_patterns(".ipynb_checkpoints"))
    log = _run(["generate_assignment", name, "--force"], course)
    for student, version in (("instructor", course / name), ("student", course / "release" / name)):
        target = course / "submitted" / student / name
        target.mkdir(parents=True)
        shutil.copy(version / f"{name}.ipynb", target)
    log += _run(["autograde", name, "--force"], course)
    log += _run(["export", "--to", "grades.csv"], course)
    with open(course / "grades.csv", newline="", encoding="utf-8") as handle:
        scores = {row["student_id"]: (float(row["score"]), float(row["max_score"])) for row in csv.DictReader(handle)}
    return Graded(course, log, scores)


@pytest.fixture(scope="module")
def graded(tmp_path_factory):
    """Every graded chapter generated and autograded once: name -> Graded (or the exception it raised)."""
    base = tmp_path_factory.mktemp("course")

    def attempt(path):
        try:
            return _grade(path, base)
        except AssertionError as error:
            if PORT_RACE not in str(error):
                return error
        # jupyter_client picks a kernel's ports free and the kernel binds them a moment later: another process
        # can take one in between (the kernel dies with "Address already in use"). That is not the chapter's
        # doing, so the chapter is graded once more, in a fresh course directory.
        try:
            return _grade(path, tmp_path_factory.mktemp("course-again"))
        except AssertionError as error:
            return error

    with ThreadPoolExecutor(max_workers=WORKERS) as pool:
        return dict(zip(IDS, pool.map(attempt, GRADED), strict=True))


def _result(graded, name) -> Graded:
    result = graded[name]
    if isinstance(result, Exception):
        pytest.fail(str(result))
    return result


def test_the_readme_names_the_graded_chapters_and_their_points():
    """The README's chapter table lists graded exercises, with their points, for exactly the chapters that have
    graded cells: "–" for a chapter without, else "...; ... (N points)"."""
    readme = (ROOT / "README.md").read_text(encoding="utf-8")
    table = readme[readme.index("## The chapters"):]
    table = table[:table.index("\n## ")]
    rows = [line.split("|")[1:-1] for line in table.splitlines() if line.startswith("| ")
            and line.split("|")[1].strip()[:1].isdigit()]
    listed = {int(row[0].split()[0]): row[-1].strip() for row in rows}
    assert set(listed) == set(range(1, len(ALL) + 1)), f"the README's chapter table lists {sorted(listed)}"
    for path in ALL:
        number = int(path.stem[:2])
        points = sum(_nbgrader(cell).get("points", 0) for cell in _load(path)["cells"] if _nbgrader(cell).get("grade"))
        if not points:
            assert listed[number] == "–", f"chapter {number} has no graded cell, the README lists {listed[number]!r}"
        else:
            assert listed[number].endswith(f"({points} points)"), (
                f"chapter {number}'s graded cells carry {points} points, the README lists {listed[number]!r}")


def test_config_points_the_source_at_the_chapter_folders():
    text = (NOTEBOOKS / "nbgrader_config.py").read_text(encoding="utf-8")
    assert 'source_directory = "."' in text


@pytest.mark.parametrize("path", ALL, ids=[p.stem for p in ALL])
def test_graded_cells_are_well_formed(path):
    """Solution cells hold a solution region; test cells are locked, carry points and call a package check."""
    cells = _load(path)["cells"]
    ids = [_nbgrader(cell)["grade_id"] for cell in cells if _nbgrader(cell)]
    assert len(ids) == len(set(ids)), f"{path.name}: duplicate grade_id in {ids}"
    for cell in cells:
        meta, source = _nbgrader(cell), _source(cell)
        if meta.get("solution"):
            assert "### BEGIN SOLUTION" in source and "### END SOLUTION" in source, meta["grade_id"]
        if meta.get("grade"):
            assert meta.get("locked") and meta.get("points", 0) > 0, meta["grade_id"]
            assert "handover_tutorial.exercises" in source or "check_" in source, meta["grade_id"]
            assert "### BEGIN HIDDEN TESTS" in source, f"{meta['grade_id']} has no hidden tests"
        if "import pybullet" in source or "handover_tutorial.sim" in source:
            assert not meta.get("grade"), f"{meta.get('grade_id')}: a graded cell must not import pybullet"


# The package function whose code answers an exercise, where it is not the exercise's own name.
ANSWERED_BY = {
    "forward_kinematics": ("link_frames",),
    "newton_step": ("laplace_map",),
    "sensor_readings": ("resample", "_bins", "compute_metrics"),
    "peak_force_rate": ("rise_rates", "peak_rate", "compute_metrics"),
}


@pytest.mark.parametrize("path", ALL, ids=[p.stem for p in ALL])
def test_no_chapter_shows_the_packages_answer_before_the_exercise_is_checked(path):
    """A chapter shows the package's version of an exercise's function only after the exercise's graded check
    (a student who reads it first has only to copy it)."""
    cells = _load(path)["cells"]
    shown = []  # (cell index, function name) of every show(...)
    for k, cell in enumerate(cells):
        for line in _source(cell).splitlines():
            if line.startswith("show(") and line.endswith(")"):
                shown.append((k, line[len("show("):-1].rsplit(".", 1)[-1]))
    for k, cell in enumerate(cells):
        if not _nbgrader(cell).get("solution"):
            continue
        defined = [line[len("def "):].split("(")[0] for line in _source(cell).splitlines() if line.startswith("def ")]
        checked_at = next((j for j in range(k + 1, len(cells)) if _nbgrader(cells[j]).get("grade")), len(cells))
        for name in defined:
            for answer in {name, *ANSWERED_BY.get(name, ())}:
                early = [j for j, shown_name in shown if shown_name == answer and j < checked_at]
                assert not early, (f"{path.name}: cell {early[0]} shows {answer} before {name} is checked "
                                   f"(cell {checked_at})")


@pytest.mark.slow
@pytest.mark.parametrize("name", IDS)
def test_release_removes_solutions_and_hidden_tests(name, graded):
    released = _result(graded, name).released(name)
    text = "\n".join(_source(cell) for cell in released["cells"])
    assert "### BEGIN SOLUTION" not in text and "### BEGIN HIDDEN TESTS" not in text
    assert "NotImplementedError" in text
    # The visible checks stay so that a student can run them.
    assert "check_" in text


@pytest.mark.slow
@pytest.mark.parametrize("name", IDS)
def test_instructor_version_gets_full_marks(name, graded):
    result = _result(graded, name)
    score, max_score = result.scores["instructor"]
    assert max_score > 0
    assert score == max_score, f"{name}: the solutions scored {score} of {max_score}\n{result.log[-4000:]}"


@pytest.mark.slow
@pytest.mark.parametrize("name", IDS)
def test_released_version_scores_zero_and_its_setup_runs(name, graded):
    result = _result(graded, name)
    score, max_score = result.scores["student"]
    assert max_score > 0
    assert score == 0, f"{name}: the unsolved release scored {score} of {max_score}"
    notebook = result.autograded("student", name)
    crashed = [
        _source(cell)[:80]
        for cell in notebook["cells"]
        if cell["cell_type"] == "code" and not _nbgrader(cell).get("grade") and not _nbgrader(cell).get("solution")
        and any(output.get("output_type") == "error" for output in cell.get("outputs", []))
    ]
    assert not crashed, f"{name}: cells outside the exercises crashed without the solutions: {crashed}"


def test_the_release_leaves_out_what_running_a_chapter_writes_next_to_it():
    """Files that chapter 8's experiment (and chapter 9's log) write into a chapter's folder are not copied into
    the student release, whichever of them an instructor's run left behind."""
    import fnmatch
    import types

    from handover_tutorial import experiment, files

    config = types.SimpleNamespace(CourseDirectory=types.SimpleNamespace(), ExecutePreprocessor=types.SimpleNamespace())
    config_file = ROOT / "notebooks" / "nbgrader_config.py"
    exec(compile(config_file.read_text(encoding="utf-8"), str(config_file), "exec"),  # noqa: S102 - our own file
         {"get_config": lambda: config, "__file__": str(config_file)})
    written = [files.LOCK_FILE, experiment.TRIAL_FILE.format(seed=3), experiment.FEEDBACK_FILE.format(seed=3),
               experiment.FEEDBACK_FILE.format(seed=3) + experiment.RUNNING_SUFFIX, experiment.INITIAL_EVALUATION_FILE,
               "feedback_log_mine.jsonl", "learning_curve.png"]
    for name in written:
        assert any(fnmatch.fnmatch(name, pattern) for pattern in config.CourseDirectory.ignore), name
