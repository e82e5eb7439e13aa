# robustloc: two commands set everything up, `make demo` and `make test`.
PYTHON ?= python3
VENV ?= .venv
BIN := $(VENV)/bin
STAMP := $(VENV)/.installed
PYTEST_ARGS ?=

.PHONY: install test test-slow test-all lint bench demo reproduce-tables clean lock

install: $(STAMP)

# Re-installs only when the dependency files change; otherwise a no-op.
$(STAMP): pyproject.toml requirements.lock
	test -x $(BIN)/python || $(PYTHON) -m venv $(VENV)
	$(BIN)/python -m pip install --quiet --disable-pip-version-check -c requirements.lock -e '.[test,viz]'
	touch $(STAMP)

# The fast suite, one pytest-xdist worker per core (TEST_WORKERS=0: one process, no workers).
TEST_WORKERS ?= auto
test: install
	$(BIN)/python -m pytest -m "not slow" -n $(TEST_WORKERS) --dist worksteal $(PYTEST_ARGS)

# The long end-to-end checks alone (subprocess multiruns, DDP, the demo, the installed wheel).
test-slow: install
	$(BIN)/python -m pytest -m slow $(PYTEST_ARGS)

test-all: install
	$(BIN)/python -m pytest $(PYTEST_ARGS)

lint: install
	$(BIN)/ruff check .
	$(BIN)/lint-imports

# Speed and memory targets, reported as ratios measured in one run (not timed tests).
# BENCH_ARGS=--quick: every benchmark in its short smoke mode (what CI runs).
BENCH_ARGS ?=
bench: install
	@for b in benchmarks/bench_*.py; do echo "== $$b $(BENCH_ARGS)"; \
		$(BIN)/python $$b $(BENCH_ARGS) || exit 1; done
	@echo "== benchmarks/gpu_check.py $(BENCH_ARGS)"; $(BIN)/python benchmarks/gpu_check.py --if-gpu $(BENCH_ARGS)

# Renders synth_loop (cached), trains a small RobustLoc on the CPU, tests, prints the table.
demo: install
	$(BIN)/python -m robustloc.training.demo

# Every table of the paper: SCALE=smoke (default, synthetic) or SCALE=paper DATA_ROOT=...
reproduce-tables: install
	PYTHON=$(BIN)/python scripts/reproduce_tables.sh $(REPRODUCE_ARGS)

lock: install
	{ head -n 2 requirements.lock; $(BIN)/python -m pip freeze --exclude-editable; } > requirements.lock.new
	mv requirements.lock.new requirements.lock

clean:
	rm -rf $(VENV) build src/*.egg-info .pytest_cache .ruff_cache outputs multirun lightning_logs
