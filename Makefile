# Two commands on a fresh machine: `make run` (the main job) and `make test` (the test suite).
# Both create the local virtual environment .venv first; nothing is installed outside it.
PYTHON ?= python3
VENV ?= .venv
PY := $(VENV)/bin/python
OUT ?= runs/paper

.PHONY: install run test lint lab student book bench episode clean

install: $(VENV)/.installed

$(VENV)/.installed: pyproject.toml
	$(PYTHON) -m venv $(VENV)
	$(PY) -m pip install --quiet --upgrade pip
	$(PY) -m pip install --quiet -e '.[notebooks,dev]'
	touch $@

# The paper's experiment: 5 learning trials of 10 policy updates each, results and figures in $(OUT).
run: install
	$(PY) -m handover_tutorial learn --trials 5 --updates 10 --workers 2 --out $(OUT)

# One handover with the paper's initial policy, its metrics as JSON.
episode: install
	$(PY) -m handover_tutorial episode --speed 0.5 --seed 0

test: install
	$(PY) -m pytest

lint: install
	$(PY) -m ruff check handover_tutorial tests bench

lab: install
	$(VENV)/bin/jupyter lab --notebook-dir=notebooks

# The student release of every chapter (solutions and hidden tests removed) in notebooks/release/.
student: install
	cd notebooks && PATH=$(abspath $(VENV))/bin:$$PATH nbgrader generate_assignment --all --force
	cd notebooks && PATH=$(abspath $(VENV))/bin:$$PATH nbgrader release_assignment --all --force 2>/dev/null || true

# Every chapter executed with the real settings and rendered to HTML in build/book/.
book: install
	$(PY) -m handover_tutorial.book build/book

bench: install
	$(PY) bench/episode.py
	$(PY) bench/gp.py
	$(PY) bench/creps.py
	$(PY) bench/trial.py

clean:
	rm -rf build runs .pytest_cache
