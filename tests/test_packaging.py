"""The package's promises about itself: versions, dependencies in step, layout rules of DESIGN."""

import ast
import json
import os
import pathlib
import re
import subprocess
import sys
import tomllib

import pytest

import handover_tutorial
from handover_tutorial import arithmetic

ROOT = pathlib.Path(__file__).resolve().parents[1]


def _requirement_name(spec: str) -> str:
    return re.split(r"[<>=!~\[ ;]", spec, maxsplit=1)[0].strip().lower()


def _pyproject():
    return tomllib.loads((ROOT / "pyproject.toml").read_text(encoding="utf-8"))


def test_version_matches_pyproject():
    assert handover_tutorial.__version__ == _pyproject()["project"]["version"]


def test_a_chapter_refuses_an_older_install_comparing_versions_as_numbers(monkeypatch):
    handover_tutorial.require_version("0.1")
    handover_tutorial.require_version(handover_tutorial.__version__)
    monkeypatch.setattr(handover_tutorial, "__version__", "0.9.2")
    handover_tutorial.require_version("0.9")
    with pytest.raises(RuntimeError, match=r"needs handover_tutorial >= 0\.10, but 0\.9\.2 is installed"):
        handover_tutorial.require_version("0.10")  # as text, "0.9.2" >= "0.10" would pass
    with pytest.raises(ValueError, match="version 'one' must be numbers"):
        handover_tutorial.require_version("one")


def test_environment_yml_lists_the_same_packages_as_pyproject():
    project = _pyproject()["project"]
    wanted = {_requirement_name(s): s for s in project["dependencies"]}
    for extra in project["optional-dependencies"].values():
        wanted.update({_requirement_name(s): s for s in extra})
    listed = {}
    for line in (ROOT / "environment.yml").read_text(encoding="utf-8").splitlines():
        item = line.strip()
        if item.startswith("- ") and not item.startswith("- pip") and not item.startswith("- -e"):
            spec = item[2:].split("#")[0].strip()
            name = _requirement_name(spec)
            if name not in {"python", "conda-forge"}:
                listed[name] = spec
    assert set(listed) == set(wanted), f"only in pyproject: {set(wanted) - set(listed)}; " \
        f"only in environment.yml: {set(listed) - set(wanted)}"
    for name, spec in wanted.items():
        assert listed[name].replace(" ", "") == spec.replace(" ", ""), f"{name}: {listed[name]} vs {spec}"
    # conda-forge's pybullet (3.25) predates the fix of the reaction forces the wrist sensor reads: from PyPI.
    pip_section = (ROOT / "environment.yml").read_text(encoding="utf-8").split("- pip:", 1)[1]
    assert f"- {wanted['pybullet']}" in pip_section


def _imports(path: pathlib.Path) -> set[str]:
    tree = ast.parse(path.read_text(encoding="utf-8"))
    names = set()
    for node in ast.walk(tree):
        if isinstance(node, ast.Import):
            names.update(a.name for a in node.names)
        elif isinstance(node, ast.ImportFrom) and node.module:
            names.add(node.module)
    return names


def test_learn_works_on_arrays_without_simulator_or_widgets():
    for path in (ROOT / "handover_tutorial" / "learn").glob("*.py"):
        for name in _imports(path):
            assert not name.startswith(("pybullet", "handover_tutorial.sim", "ipywidgets", "IPython")), \
                f"{path.name} imports {name}"
            assert name != "handover_tutorial.feedback.widgets", f"{path.name} imports the widgets"


def test_sim_does_not_import_feedback_or_learn():
    for path in (ROOT / "handover_tutorial" / "sim").glob("*.py"):
        for name in _imports(path):
            assert not name.startswith(("handover_tutorial.feedback", "handover_tutorial.learn", "ipywidgets")), \
                f"{path.name} imports {name}"


def test_package_imports_without_jupyter():
    code = (
        "import sys, importlib, pkgutil, handover_tutorial\n"
        "for m in pkgutil.walk_packages(handover_tutorial.__path__, 'handover_tutorial.'):\n"
        "    if m.name.endswith(('.widgets', '.human_loop', '.book', '__main__')) or '.exercises' in m.name:\n"
        "        continue\n"
        "    importlib.import_module(m.name)\n"
        "bad = [m for m in ('ipywidgets', 'IPython', 'jupyterlab', 'nbgrader') if m in sys.modules]\n"
        "assert not bad, bad\n"
    )
    result = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True)
    assert result.returncode == 0, result.stderr


def test_ci_runs_the_readme_test_command():
    readme = (ROOT / "README.md").read_text(encoding="utf-8")
    assert "make test" in readme
    ci = (ROOT / ".ci" / "run").read_text(encoding="utf-8")
    assert re.search(r"^make test$", ci, re.MULTILINE), ".ci/run must call `make test`, the README's command"


def test_the_constraints_pin_versions_the_package_accepts():
    from packaging.requirements import Requirement

    project = _pyproject()["project"]
    declared = [*project["dependencies"], *(d for extra in project["optional-dependencies"].values() for d in extra)]
    accepted = {Requirement(s).name.lower(): Requirement(s) for s in declared}
    pins = [line.split("#")[0].strip() for line in (ROOT / "constraints.txt").read_text(encoding="utf-8").splitlines()]
    pins = [Requirement(p) for p in pins if p]
    # Every dependency that `make` installs has one exact version, so the test environment cannot drift.
    pinned = {p.name.lower() for p in pins}
    assert pinned == set(accepted), (f"pinned but no dependency: {sorted(pinned - set(accepted))}; "
                                     f"a dependency without a pin: {sorted(set(accepted) - pinned)}")
    for pin in pins:
        (version,) = [s.version for s in pin.specifier if s.operator == "=="]
        range_ = accepted[pin.name.lower()]
        assert range_.specifier.contains(version), f"{pin} lies outside {range_}"
    assert "-c constraints.txt" in (ROOT / "Makefile").read_text(encoding="utf-8")


def test_the_lowest_constraints_pin_every_lower_bound_of_pyproject():
    from packaging.requirements import Requirement
    from packaging.version import Version

    project = _pyproject()["project"]
    declared = [*project["dependencies"], *(d for extra in project["optional-dependencies"].values() for d in extra)]
    lowest = {}
    for spec in declared:
        requirement = Requirement(spec)
        (bound,) = [s.version for s in requirement.specifier if s.operator == ">="]
        lowest[requirement.name.lower()] = bound
    text = (ROOT / "constraints-lowest.txt").read_text(encoding="utf-8")
    pins = [Requirement(line.split("#")[0].strip()) for line in text.splitlines() if line.split("#")[0].strip()]
    pinned = {p.name.lower(): next(s.version for s in p.specifier if s.operator == "==") for p in pins}
    assert set(pinned) == set(lowest), f"differ: {sorted(set(pinned) ^ set(lowest))}"
    for name, bound in lowest.items():
        # 1.26 and 1.26.0 name the same release.
        assert Version(pinned[name]) == Version(bound), f"{name}: pinned {pinned[name]}, pyproject's bound {bound}"
    assert "-c constraints-lowest.txt" in (ROOT / "Makefile").read_text(encoding="utf-8")


def _arithmetic_in_a_fresh_process(code: str, **env) -> dict:
    # The process starts from this one's environment without the variables the pinning reads or sets.
    unset = {"OPENBLAS_CORETYPE", "NPY_DISABLE_CPU_FEATURES", arithmetic.OPT_OUT}
    environment = {k: v for k, v in os.environ.items() if k not in unset}
    environment.update(env)
    result = subprocess.run([sys.executable, "-c", code + "\nimport json, scipy.linalg\n"
                             "from handover_tutorial.arithmetic import describe\nprint(json.dumps(describe()))"],
                            capture_output=True, text=True, env=environment)
    assert result.returncode == 0, result.stderr
    return {**json.loads(result.stdout.strip().splitlines()[-1]), "stderr": result.stderr}


def test_importing_the_package_first_pins_the_blas_kernel_on_x86_64_with_avx2():
    first = _arithmetic_in_a_fresh_process("import handover_tutorial")
    if first["status"] != "pinned" and "CPU" in first["status"]:
        pytest.skip(first["status"])  # another kind of CPU: nothing to pin
    assert first["status"] == "pinned" and first["stderr"] == ""
    assert first["openblas_kernel"] == arithmetic.OPENBLAS_KERNEL
    names_known = arithmetic._numpy_version() >= arithmetic.NUMPY_NAMES_SINCE
    assert first["numpy_disabled_features"] == (arithmetic.NUMPY_DISABLED if names_known else "")
    # Too late after numpy, and never against the user's own choice or the opt-out.
    late = _arithmetic_in_a_fresh_process("import numpy, handover_tutorial")
    assert late["status"] == "not pinned: numpy was imported before handover_tutorial"
    assert late["numpy_disabled_features"] == ""
    assert "RuntimeWarning: numpy was imported before handover_tutorial" in late["stderr"]  # said, not silent
    quiet = _arithmetic_in_a_fresh_process("import numpy, handover_tutorial", HANDOVER_TUTORIAL_NATIVE_ARITHMETIC="1")
    assert quiet["stderr"] == ""
    mine = _arithmetic_in_a_fresh_process("import handover_tutorial", OPENBLAS_CORETYPE="Sandybridge")
    assert mine["openblas_kernel"] == "Sandybridge"
    native = _arithmetic_in_a_fresh_process("import handover_tutorial", HANDOVER_TUTORIAL_NATIVE_ARITHMETIC="1")
    assert native["status"].startswith("not pinned") and native["numpy_disabled_features"] == ""


def test_without_cpu_flags_to_read_the_status_says_so_rather_than_blame_the_cpu(monkeypatch):
    # Windows and macOS have no /proc/cpuinfo: nothing is pinned there, and the status must not say the CPU
    # lacks AVX2 (a summary.json recorded that for CPUs that have it).
    monkeypatch.setattr(arithmetic.platform, "machine", lambda: "x86_64")
    monkeypatch.setattr(arithmetic, "_cpu_flags", set)
    monkeypatch.delenv(arithmetic.OPT_OUT, raising=False)
    assert arithmetic._pin() == "not pinned: no /proc/cpuinfo lists the CPU's flags (the pinning is made on Linux only)"
    monkeypatch.setattr(arithmetic, "_cpu_flags", lambda: {"sse2", "avx"})
    assert arithmetic._pin() == "not pinned: the CPU lacks AVX2 or FMA"


def _first_module_level_import(tree: ast.Module, names: set[str]) -> int | None:
    """Line of the first module-level import of one of ``names`` (top-level package names), or None."""
    for node in tree.body:
        if isinstance(node, ast.Import):
            found = {alias.name.split(".")[0] for alias in node.names}
        elif isinstance(node, ast.ImportFrom) and node.level == 0 and node.module:
            found = {node.module.split(".")[0]}
        else:
            continue
        if found & names:
            return node.lineno
    return None


#: The benchmarks that import numpy or scipy at module level (results_file.py, their JSON writer, does not).
NUMERIC_BENCHMARKS = sorted(p.name for p in (ROOT / "bench").glob("*.py")
                            if _first_module_level_import(ast.parse(p.read_text(encoding="utf-8")), {"numpy", "scipy"}))


def test_the_benchmarks_are_found():
    assert {"episode.py", "failures.py", "length_scales.py"} <= set(NUMERIC_BENCHMARKS)


@pytest.mark.parametrize("script", NUMERIC_BENCHMARKS)
def test_every_benchmark_imports_the_package_before_numpy(script):
    # Otherwise the arithmetic is not pinned, and a benchmark that re-runs episodes (bench/failures.py) would
    # not give the trial's episodes back bit for bit on another CPU.
    tree = ast.parse((ROOT / "bench" / script).read_text(encoding="utf-8"))
    numerics = _first_module_level_import(tree, {"numpy", "scipy"})
    package = _first_module_level_import(tree, {"handover_tutorial"})
    assert package is not None and package < numerics, (
        f"bench/{script} imports numpy or scipy (line {numerics}) before handover_tutorial")


def test_both_switches_in_the_environment_read_yes_the_same_way(monkeypatch):
    # HANDOVER_TUTORIAL_TEST (short chapters) and the arithmetic opt-out share one reader of "yes".
    for value in ("1", "true", " Yes ", "ON"):
        monkeypatch.setenv("SOME_SWITCH", value)
        assert arithmetic.env_flag("SOME_SWITCH"), value
    for value in ("", "0", "no", "off", "2", "yes please"):
        monkeypatch.setenv("SOME_SWITCH", value)
        assert not arithmetic.env_flag("SOME_SWITCH"), value
    monkeypatch.delenv("SOME_SWITCH")
    assert not arithmetic.env_flag("SOME_SWITCH")
    code = "import handover_tutorial; print(handover_tutorial.TEST_MODE)"
    for value, expected in (("On", "True"), ("off", "False")):
        env = {**os.environ, "HANDOVER_TUTORIAL_TEST": value}
        out = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True, env=env, check=True)
        assert out.stdout.strip() == expected


def _heading_anchor(title: str) -> str:
    """The anchor GitHub gives a markdown heading: lower case, punctuation dropped, spaces as hyphens."""
    return re.sub(r"[^\w\- ]", "", title.strip().lower()).replace(" ", "-")


def test_every_link_within_the_readme_leads_to_a_heading():
    text = (ROOT / "README.md").read_text(encoding="utf-8")
    anchors = {_heading_anchor(line.lstrip("#")) for line in text.splitlines() if line.startswith("#")}
    links = re.findall(r"\]\(#([^)]+)\)", text)
    assert links, "the README's contents line links to its sections"
    broken = [link for link in links if link not in anchors]
    assert not broken, f"#{', #'.join(broken)} lead to no heading; the headings' anchors: {sorted(anchors)}"


def test_the_readmes_layout_names_every_part_of_the_package():
    text = (ROOT / "README.md").read_text(encoding="utf-8")
    layout = text.split("## Layout", 1)[1].split("```")[1]
    package = ROOT / "handover_tutorial"
    parts = [p.name for p in package.iterdir() if p.suffix == ".py" and not p.name.startswith("_")]
    parts += [f"{p.name}/" for p in package.iterdir() if (p / "__init__.py").exists()]
    missing = sorted(part for part in parts if not re.search(rf"(?<![\w/]){re.escape(part)}", layout))
    assert not missing, f"the README's Layout does not name {', '.join(missing)}"


@pytest.mark.slow
def test_the_readmes_python_example_runs_as_a_script(tmp_path):
    text = (ROOT / "README.md").read_text(encoding="utf-8")
    blocks = re.findall(r"```python\n(.*?)```", text, flags=re.S)
    assert len(blocks) == 1, "the README shows one Python example"
    script = tmp_path / "example.py"
    script.write_text(blocks[0], encoding="utf-8")
    ran = subprocess.run([sys.executable, str(script)], cwd=tmp_path, capture_output=True, text=True, timeout=900)
    assert ran.returncode == 0, ran.stderr[-3000:]
    assert "expected latent reward" in ran.stdout and "trials that reached about 8" in ran.stdout
    summary = json.loads((tmp_path / "runs" / "quick" / "trial_seed1.json").read_text(encoding="utf-8"))
    assert len(summary["result"]["updates"]) == 2


def _make_recipe(target: str) -> str:
    """The recipe lines of one Makefile target, as ``make -n`` would print them before expansion."""
    lines = (ROOT / "Makefile").read_text(encoding="utf-8").splitlines()
    start = next(i for i, line in enumerate(lines) if line.startswith(f"{target}:"))
    recipe = []
    for line in lines[start + 1:]:
        if not line.startswith("\t"):
            break
        recipe.append(line.strip())
    return "\n".join(recipe)


def test_make_figures_runs_every_benchmark_and_run_folder_that_the_readme_quotes():
    readme = (ROOT / "README.md").read_text(encoding="utf-8")
    figures, bench = _make_recipe("figures"), _make_recipe("bench")
    assert "$(MAKE) bench" in figures
    scripts = set(re.findall(r"bench/(\w+)\.py", readme)) - {"results_file"}
    missing = sorted(s for s in scripts if f"bench/{s}.py" not in bench + figures)
    assert not missing, f"the README quotes bench scripts that neither `make bench` nor `make figures` runs: {missing}"
    # runs/paper is also `make run`'s; runs/quick is the "From Python" example's folder, not a source of figures.
    folders = set(re.findall(r"runs/(\w+)", readme)) - {"paper", "quick"}
    produced = set(re.findall(r"--out runs/([\w.]+)", figures))
    assert folders <= produced, f"the README reads runs/{sorted(folders - produced)}, which `make figures` never writes"
    assert len(re.findall(r"^\$\(LEARN\)", figures, flags=re.MULTILINE)) == len(produced)  # one folder per run
