# Set-up and everyday commands. `make test` and `make demo` each build .venv from nothing.
PYTHON ?= python3
VENV := .venv
BIN := $(VENV)/bin
STAMP := $(VENV)/.installed
PIP_FLAGS := -c constraints.txt
EXTRAS := dev,render,progress,docs,ray

.PHONY: install lock test test-all demo lint format bench docs clean

# The Python minor version that the lock was made with (its "# Python: X.Y.Z" line).
LOCK_PYTHON := $(shell sed -n 's/^\# Python: \([0-9]*\.[0-9]*\).*/\1/p' constraints.txt)

# A changed lock or pyproject.toml rebuilds .venv from nothing: installing over an old one would keep packages
# that the lock no longer has.
$(STAMP): pyproject.toml constraints.txt
	@$(PYTHON) -c 'import sys; v = "%d.%d" % sys.version_info[:2]; sys.exit(0 if v == "$(LOCK_PYTHON)" else \
		"$(PYTHON) is Python " + v + ", but constraints.txt is the lock for Python $(LOCK_PYTHON): " \
		"run make with PYTHON=python$(LOCK_PYTHON), or regenerate the lock with make lock")'
	rm -rf $(VENV)
	$(PYTHON) -m venv $(VENV)
	$(BIN)/python -m pip install --upgrade pip setuptools wheel $(PIP_FLAGS)
	# torch first, from the pinned CPU build, so nothing resolves a CUDA build
	$(BIN)/python -m pip install $(PIP_FLAGS) torch
	# the project builds with the venv's pinned setuptools and wheel (an isolated build would take the newest)
	$(BIN)/python -m pip install $(PIP_FLAGS) --no-build-isolation -e ".[$(EXTRAS)]"
	touch $(STAMP)

install: $(STAMP)

# Regenerate the lock (constraints.txt) from pyproject.toml's ranges in a fresh venv; commit it on its own.
lock:
	PYTHON=$(PYTHON) EXTRAS=$(EXTRAS) tools/make_lock.sh

# The default selection: everything but the `expensive` and the wall-clock `timing` tests (CI runs this).
test: $(STAMP)
	OMP_NUM_THREADS=2 $(BIN)/python -m pytest -m "not expensive and not timing" -q

# Every test, the slow statistics and learning checks and the timing checks included (run it alone).
test-all: $(STAMP)
	$(BIN)/python -m pytest -q

demo: $(STAMP)
	$(BIN)/python examples/demo.py

lint: $(STAMP)
	$(BIN)/ruff check .
	$(BIN)/ruff format --check .
	$(BIN)/mypy

format: $(STAMP)
	$(BIN)/ruff format .
	$(BIN)/ruff check --fix .

bench: $(STAMP)
	mkdir -p benchmarks/results
	$(BIN)/python benchmarks/env_speed.py --out benchmarks/results/env_speed.json
	$(BIN)/python benchmarks/moment_matching.py --out benchmarks/results/moment_matching.json

docs: $(STAMP)
	$(BIN)/python docs/_scripts/gen_env_page.py
	$(BIN)/mkdocs build -f docs/mkdocs.yml

clean:
	rm -rf $(VENV) build dist *.egg-info .pytest_cache .mypy_cache .ruff_cache
