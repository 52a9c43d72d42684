# Two-command quickstart: `make demo` and `make test` (both create .venv when missing).
PYTHON ?= $(shell command -v python3.11 || command -v python3)
VENV := .venv
BIN := $(VENV)/bin
STAMP := $(VENV)/.mpjax-installed
# pytest-xdist workers of `make test` (CI has 2 cores; the suite is compile-bound, one core per worker)
TEST_WORKERS ?= 2

.PHONY: demo test lint bench venv clean

venv: $(STAMP)

# Rebuilt only when pyproject.toml changes; otherwise this is a no-op.
$(STAMP): pyproject.toml
	@test -x $(BIN)/python || $(PYTHON) -m venv $(VENV)
	$(BIN)/python -m pip install -q --upgrade pip
	$(BIN)/python -m pip install -q -e '.[test]'
	@touch $(STAMP)

demo: $(STAMP)
	JAX_PLATFORMS=cpu $(BIN)/mpjax demo

test: $(STAMP)
	JAX_PLATFORMS=cpu $(BIN)/python -m pytest -q -n $(TEST_WORKERS) --dist loadgroup
	$(BIN)/ruff check .
	$(BIN)/mypy  # mpjax/, basic checking ([tool.mypy] in pyproject.toml)

lint: $(STAMP)
	$(BIN)/ruff check .

bench: $(STAMP)
	JAX_PLATFORMS=cpu $(BIN)/mpjax bench rollout --json results/bench/rollout-cpu.json

clean:
	rm -rf $(VENV) runs .pytest_cache .ruff_cache .mypy_cache
