# Every target CI runs is here. `make demo` and `make test` are the README's two set-up commands:
# each creates the virtual environment on first use and installs what it needs.
PYTHON ?= python3
VENV ?= .venv
# CPU build from local disk on the project machines; a user with a GPU overrides, e.g.
#   make demo TORCH="torch==2.13.0 --index-url https://download.pytorch.org/whl/cu126"
TORCH ?= torch==2.13.0
BIN := $(VENV)/bin
STAMP := $(VENV)/.cfrs-installed
export MUJOCO_GL ?= egl
export PYOPENGL_PLATFORM ?= egl

.PHONY: install demo test test-slow lint bench clean

install: $(STAMP)

$(STAMP): pyproject.toml
	@echo "cfrs install [1/4]: virtual environment $(VENV)"
	test -x $(BIN)/python || $(PYTHON) -m venv $(VENV)
	@echo "cfrs install [2/4]: pip"
	$(BIN)/python -m pip install -q --upgrade pip
	@echo "cfrs install [3/4]: $(TORCH)"
	$(BIN)/python -m pip install -q $(TORCH)
	@echo "cfrs install [4/4]: cfrs and its dependencies (about 2 minutes on a fresh machine)"
	$(BIN)/python -m pip install -q -e ".[dev]"
	touch $(STAMP)
	@echo "cfrs install: done"

demo: $(STAMP)
	$(BIN)/cfrs surfaces --out runs/surfaces
	$(BIN)/cfrs train --config configs/demo.toml

test: $(STAMP)
	$(BIN)/ruff check cfrs tests benchmarks
	$(BIN)/python -m pytest -q -m "not slow"

test-slow: $(STAMP)
	$(BIN)/python -m pytest -q -m slow

lint: $(STAMP)
	$(BIN)/ruff check cfrs tests benchmarks
	$(BIN)/ruff format --check cfrs tests benchmarks

bench: $(STAMP)
	$(BIN)/python benchmarks/fuzzy_speed.py

clean:
	rm -rf $(VENV) runs .pytest_cache
