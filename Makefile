# Two commands do all set-up on a fresh machine (only Python and make needed):
#   make demo   - the whole calibration, simulated (creates .venv when missing)
#   make test   - the test suite (creates .venv when missing)
PYTHON ?= python3
VENV := .venv
BIN := $(VENV)/bin
STAMP := $(VENV)/.installed

.PHONY: demo test lint format benchmark urdf clean

$(STAMP): pyproject.toml
	test -x $(BIN)/python || $(PYTHON) -m venv $(VENV)
	$(BIN)/python -m pip install --quiet --upgrade pip
	$(BIN)/python -m pip install --quiet -e ".[test]"
	touch $(STAMP)

demo: $(STAMP)
	$(BIN)/prru-pin demo --out demo_out --force

test: $(STAMP)
	$(BIN)/python -m pytest

lint: $(STAMP)
	$(BIN)/ruff check prru_pin tests scripts
	$(BIN)/ruff format --check prru_pin tests scripts

format: $(STAMP)
	$(BIN)/ruff format prru_pin tests scripts
	$(BIN)/ruff check --fix prru_pin tests scripts

benchmark: $(STAMP)
	OPENBLAS_NUM_THREADS=1 $(BIN)/python scripts/benchmark.py

# regenerate the committed URDF from its xacro source (tests check they agree)
urdf: $(STAMP)
	cd urdf && ../$(BIN)/xacro prru.urdf.xacro -o prru.urdf

clean:
	rm -rf $(VENV) demo_out .pytest_cache .ruff_cache *.egg-info
