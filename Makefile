# The two commands the README leads with. Each does all of its own setup on a fresh machine.
VENV   := .venv
PY     := $(VENV)/bin/python
STAMP  := $(VENV)/.installed-stamp
PYTHON ?= python3

.PHONY: demo test lint bench

demo: $(STAMP)  ## train and evaluate every model on the built-in simulated data
	$(VENV)/bin/flymimic demo

test: $(STAMP)  ## the whole test suite
	$(PY) -m pytest -q --durations=15

lint: $(STAMP)  ## ruff: the lint rules and the formatting of the whole tree
	$(VENV)/bin/ruff check src tests bench scripts
	$(VENV)/bin/ruff format --check src tests bench scripts

bench: $(STAMP)
	$(PY) bench/cells.py

# torch first and pinned: the CPU wheel lies on this machine's disk; a bare `torch`
# would pull a multi-GB CUDA build.
# scripts/system-deps.sh adds Debian's EGL/Mesa for the drone renderer; without them the
# renderer falls back to pybullet, so its failure is reported but does not stop the setup.
$(STAMP): pyproject.toml
	bash scripts/system-deps.sh || echo "warning: EGL/Mesa not installed; the drone world will use its slower fallback renderer"
	test -x $(PY) || $(PYTHON) -m venv $(VENV)
	$(PY) -m pip install -q torch==2.13.0
	$(PY) -m pip install -q -e '.[dev,export,fallback-renderer,video,cluster]'
	touch $(STAMP)
