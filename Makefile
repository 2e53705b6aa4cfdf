# Two commands on a fresh machine: `make run` (the main job) and `make test` (the test suite).
# Both create the local virtual environment .venv first; nothing is installed outside it.
PYTHON ?= python3
VENV ?= .venv
PY := $(VENV)/bin/python
OUT ?= runs/paper

.PHONY: install run test test-lowest lint lab student book bench figures episode clean

install: $(VENV)/.installed

$(VENV)/.installed: pyproject.toml constraints.txt
	@$(PYTHON) -c 'import sys; sys.exit(sys.version_info < (3, 11))' || \
	    { echo "error: $(PYTHON) is Python $$($(PYTHON) -c 'import platform; print(platform.python_version())'); the package needs 3.11 or newer (make PYTHON=python3.11 ...)" >&2; exit 1; }
	$(PYTHON) -m venv $(VENV)
	$(PY) -m pip install --quiet --upgrade pip
	$(PY) -m pip install --quiet -c constraints.txt -e '.[notebooks,dev]'
	touch $@

# The paper's experiment: 5 learning trials of 10 policy updates each, results and figures in $(OUT).
run: install
	$(PY) -m handover_tutorial learn --trials 5 --updates 10 --workers 2 --out $(OUT)

# One handover with the paper's initial policy and its metrics (add --json to the command for JSON).
episode: install
	$(PY) -m handover_tutorial episode --speed 0.5 --seed 0

test: install
	$(PY) -m pytest

# The suite on the oldest versions pyproject.toml accepts (constraints-lowest.txt), in a venv of its own.
LOWEST ?= .venv-lowest
test-lowest: $(LOWEST)/.installed
	$(LOWEST)/bin/python -m pytest

$(LOWEST)/.installed: pyproject.toml constraints-lowest.txt
	@$(PYTHON) -c 'import sys; sys.exit(sys.version_info < (3, 11))' || \
	    { echo "error: $(PYTHON) is older than Python 3.11 (make PYTHON=python3.11 ...)" >&2; exit 1; }
	$(PYTHON) -m venv $(LOWEST)
	$(LOWEST)/bin/python -m pip install --quiet --upgrade pip
	$(LOWEST)/bin/python -m pip install --quiet -c constraints-lowest.txt -e '.[notebooks,dev]'
	touch $@

lint: install
	$(PY) -m ruff check handover_tutorial tests bench

lab: install
	$(VENV)/bin/jupyter lab --notebook-dir=notebooks

# The student release of every chapter (solutions and hidden tests removed) in notebooks/release/.
student: install
	cd notebooks && for nb in [0-9][0-9]_*/; do \
	    PATH="$(abspath $(VENV))/bin:$$PATH" nbgrader generate_assignment "$${nb%/}" --force || exit 1; \
	done

# Every chapter executed with the real settings and rendered to HTML in build/book/.
book: install
	$(PY) -m handover_tutorial.book build/book --workers 2

bench: install
	OMP_NUM_THREADS=1 $(PY) bench/episode.py
	OMP_NUM_THREADS=1 $(PY) bench/fidelity.py
	OMP_NUM_THREADS=1 $(PY) bench/rater_calibration.py
	OMP_NUM_THREADS=1 $(PY) bench/gp.py
	OMP_NUM_THREADS=1 $(PY) bench/evidence_memory.py
	OMP_NUM_THREADS=1 $(PY) bench/creps.py
	OMP_NUM_THREADS=1 $(PY) bench/trial.py
	OMP_NUM_THREADS=1 $(PY) bench/policies.py
	OMP_NUM_THREADS=1 $(PY) bench/landscape.py
	OMP_NUM_THREADS=1 $(PY) bench/feedback_value.py
	OMP_NUM_THREADS=1 $(PY) bench/person_spread.py
	OMP_NUM_THREADS=1 $(PY) bench/premature_slip.py

# Every run and benchmark whose figures the README quotes, one after another (two to three hours on two cores).
# Each run keeps its trials in runs/<name>/ as it goes: after an interruption the same command goes on from
# the trials finished there (--resume).
LEARN := $(PY) -m handover_tutorial learn --workers 2 --resume
figures: install
	$(LEARN) --out runs/paper
	$(LEARN) --seed 5 --out runs/seed5
	$(LEARN) --seed 100 --out runs/seed100
	$(LEARN) --trials 20 --out runs/trials20
	$(LEARN) --initial-std authors --trials 20 --out runs/authors20
	$(LEARN) --initial-std authors --out runs/authors
	$(LEARN) --artificial-rewards sample --trials 20 --out runs/sample20
	$(LEARN) --artificial-rewards sample --out runs/sample
	$(LEARN) --initial-std authors --artificial-rewards sample --out runs/authors_sample
	$(LEARN) --rater exact --out runs/exact
	$(LEARN) --epsilon 1.5 --out runs/epsilon1.5
	$(LEARN) --rater exact --epsilon 1.5 --out runs/exact_epsilon1.5
	$(LEARN) --person average --out runs/average
	$(LEARN) --rater exact --person average --out runs/exact_average
	$(LEARN) --rater exact --person average --seed 5 --out runs/exact_average_seed5
	$(LEARN) --rater exact --person average --trials 10 --seed 10 --out runs/exact_average_seed10
	$(LEARN) --implied-preferences --out runs/implied
	$(LEARN) --trials 10 --samples 2000 --out runs/samples2000
	$(LEARN) --trials 10 --updates 20 --out runs/updates20
	$(LEARN) --rater firm --out runs/firm
	$(LEARN) --rater firm --seed 5 --out runs/firm_seed5
	$(MAKE) bench
	$(PY) bench/length_scales.py runs/trials20/summary.json
	$(PY) bench/length_scales.py runs/authors20/summary.json --name length_scales_authors
	$(PY) bench/length_scales.py runs/sample20/summary.json --name length_scales_sample
	$(PY) bench/failures.py runs/trials20
	$(PY) bench/failures.py runs/sample20 runs/authors20 --name failures_other

clean:
	rm -rf build runs .pytest_cache
