# Two commands do all set-up on a fresh machine (only Python and make needed):
#   make demo   - the whole calibration, simulated (creates .venv when missing)
#   make test   - the test suite (creates .venv when missing)
PYTHON ?= python3
VENV := .venv
BIN := $(VENV)/bin

.PHONY: demo test lint typecheck format benchmark urdf clean

$(BIN)/python:
	$(PYTHON) -m venv $(VENV)
	$(BIN)/python -m pip install --quiet --upgrade pip

# one stamp per extra: `make demo` installs what the demo needs, `make test` the test tools too
$(VENV)/.installed-%: pyproject.toml | $(BIN)/python
	$(BIN)/python -m pip install --quiet -e ".[$*]"
	touch $@

demo: $(VENV)/.installed-demo
	$(BIN)/prru-pin demo --out demo_out --force

test: $(VENV)/.installed-test
	$(BIN)/python -m pytest

lint: $(VENV)/.installed-test
	$(BIN)/ruff check prru_pin tests scripts
	$(BIN)/ruff format --check prru_pin tests scripts

typecheck: $(VENV)/.installed-test
	$(BIN)/mypy

format: $(VENV)/.installed-test
	$(BIN)/ruff format prru_pin tests scripts
	$(BIN)/ruff check --fix prru_pin tests scripts

benchmark: $(VENV)/.installed-test
	OPENBLAS_NUM_THREADS=1 $(BIN)/python scripts/benchmark.py

# regenerate the committed URDF from its xacro source (tests check they agree)
urdf: $(VENV)/.installed-test
	cd urdf && ../$(BIN)/xacro prru.urdf.xacro -o prru.urdf

clean:
	rm -rf $(VENV) demo_out .pytest_cache .ruff_cache .mypy_cache *.egg-info
