# Quickstart: `make sweep` runs the main job, `make test` passes the tests. Each installs what it needs.
# `make test-fast` is the edit-test loop: the suite without real SUMO pools, command subprocesses
# and long replays (markers tests/conftest.py applies by what a test uses).
PY ?= python3.11
VENV := .venv
BIN := $(VENV)/bin
STAMP := $(VENV)/.installed

.PHONY: install test test-fast sweep lint bench clean

install: $(STAMP)

$(STAMP): pyproject.toml
	@command -v $(PY) >/dev/null 2>&1 || { echo "error: $(PY) not found (Python 3.11 is required)"; exit 1; }
	test -x $(BIN)/python || $(PY) -m venv $(VENV)
	$(BIN)/python -m pip install -q --upgrade pip
	$(BIN)/python -m pip install -q -e '.[traffic,dev,bench,ray]'
	touch $(STAMP)

# pytest-xdist workers (0: in this process); a file's tests stay in one worker, so its module
# fixtures are built once.
TEST_WORKERS ?= 2
PYTEST := $(BIN)/python -m pytest -q -n $(TEST_WORKERS) --dist loadfile
FAST_TIER := not sumo and not subprocess and not slow

test: install
	$(BIN)/ruff check .
	$(PYTEST) --durations=25

test-fast: install
	$(PYTEST) -m "$(FAST_TIER)" --hypothesis-profile=fast

sweep: install
	$(BIN)/python -m benchmarks.sweep $(SWEEP_ARGS)

lint: install
	$(BIN)/ruff check .
	$(BIN)/ruff format --check .

bench: install
	$(BIN)/python -m benchmarks.efe_latency

clean:
	rm -rf $(VENV) .pytest_cache .hypothesis .ruff_cache build *.egg-info
