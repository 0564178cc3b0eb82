# Two commands do all set-up on a fresh machine (only Python and make needed):
#   make demo   - the whole calibration, simulated (creates .venv when missing)
#   make test   - the test suite (creates .venv when missing)
PYTHON ?= python3
VENV := .venv
BIN := $(VENV)/bin

.PHONY: demo test test-python-solver lint typecheck format benchmark bench-peers urdf clean

$(BIN)/python:
	$(PYTHON) -m venv $(VENV)
	$(BIN)/python -m pip install --quiet --upgrade pip

# one stamp per extra: `make demo` installs what the demo needs, `make test` the test tools too
$(VENV)/.installed-%: pyproject.toml | $(BIN)/python
	$(BIN)/python -m pip install --quiet -e ".[$*]"
	touch $@

demo: $(VENV)/.installed-demo
	$(BIN)/prru-pin demo --out demo_out --force

# both cores (pytest-xdist), one BLAS thread per worker: two workers with two OpenBLAS threads
# each took 20 min here (1228 s), one thread each 6 min (373 s), both on a busy 2-core machine
test: $(VENV)/.installed-test
	OPENBLAS_NUM_THREADS=1 OMP_NUM_THREADS=1 $(BIN)/python -m pytest -n auto

# the solver-level tests again with the compiled closure solver switched off: the Python solver
# and error-model Jacobians (the reference, and the fallback for what the compiled one does not
# cover) stay tested
test-python-solver: $(VENV)/.installed-test
	OPENBLAS_NUM_THREADS=1 PRRU_PIN_COMPILED=0 $(BIN)/python -m pytest -n auto -q tests/test_kinematics.py tests/test_sdf.py \
		tests/test_library.py tests/test_onshape.py tests/test_mjcf.py tests/test_model.py \
		tests/test_error_model.py

lint: $(VENV)/.installed-test
	$(BIN)/ruff check prru_pin tests scripts examples
	$(BIN)/ruff format --check prru_pin tests scripts examples

typecheck: $(VENV)/.installed-test
	$(BIN)/mypy

format: $(VENV)/.installed-test
	$(BIN)/ruff format prru_pin tests scripts examples
	$(BIN)/ruff check --fix prru_pin tests scripts examples

# our figures, then the peers measured in the same run: FIGAROH (the [bench] extra, this venv; if it
# cannot be installed its row says why) and every peer environment that `make bench-peers` made (a
# missing one says so in its row)
benchmark: $(VENV)/.installed-test
	-$(MAKE) -s --no-print-directory $(VENV)/.installed-bench
	OPENBLAS_NUM_THREADS=1 $(BIN)/python scripts/benchmark.py

# one virtual environment per peer that cannot share ours (.venv-placo: PlaCo pins pin==3.8.0;
# .venv-mujoco), each created when missing, then their rows on this run's target file
bench-peers: $(VENV)/.installed-test
	$(BIN)/python scripts/peers/envs.py
	OPENBLAS_NUM_THREADS=1 $(BIN)/python scripts/benchmark.py --only-peers

# regenerate the committed URDF from its xacro source (tests check they agree)
urdf: $(VENV)/.installed-test
	cd urdf && ../$(BIN)/xacro prru.urdf.xacro -o prru.urdf

clean:
	rm -rf $(VENV) .venv-placo .venv-mujoco bench_out demo_out .pytest_cache .ruff_cache .mypy_cache *.egg-info

# the inner loop: everything but the slow and the browser tests (markers: tests/conftest.py), on
# two workers with one BLAS thread each: 42 s of CPU in all, 29 s in one process (each worker pays
# ~7 s to start and collect), so two nearly halve the wall time and more would not pay (measured)
.PHONY: test-fast docs
test-fast: $(VENV)/.installed-test
	OPENBLAS_NUM_THREADS=1 OMP_NUM_THREADS=1 $(BIN)/python -m pytest -q -n 2 -m "not slow and not browser"

# the documentation site (docs/_build/html), warnings as errors; --keep-going lists them all
docs: $(VENV)/.installed-docs
	$(BIN)/sphinx-build -W --keep-going -q -b html docs docs/_build/html
