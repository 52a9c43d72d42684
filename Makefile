# Two-command quickstart: `make demo` and `make test` (both create .venv when missing).
PYTHON ?= $(shell command -v python3.11 || command -v python3)
VENV := .venv
BIN := $(VENV)/bin
STAMP := $(VENV)/.mpjax-installed
# pytest-xdist workers of `make test` (CI has 2 cores; the suite is compile-bound, one core per worker).
# Measured in a fresh clone on the 2-core host (make test, venv included): 23:37 at 9789f29; 24:03
# with 3 workers at d7d7409 (slower: three compiles share two cores); 10:42 with 2 workers once the
# suite compiles with XLA:CPU's loop emitters (tests/conftest.py; pytest 10:03).
TEST_WORKERS ?= 2

.PHONY: demo test lint bench venv clean render

venv: $(STAMP)

# Rebuilt only when pyproject.toml changes; otherwise this is a no-op. --no-compile: the packages'
# modules are byte-compiled when first imported, not all of them at install (68 -> 38 s for a
# fresh venv on the 2-core CI host).
$(STAMP): pyproject.toml
	@test -x $(BIN)/python || $(PYTHON) -m venv $(VENV)
	$(BIN)/python -m pip install -q --upgrade pip
	$(BIN)/python -m pip install -q --no-compile -e '.[test]'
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

# Optional: the system packages behind `mpjax render` -- EGL and OSMesa (MuJoCo's offscreen
# OpenGL), ffmpeg (.mp4) and Chromium (the test that screenshots the HTML view). Debian/Ubuntu
# with apt-get, as root or through sudo; elsewhere install the equivalents by hand.
RENDER_PACKAGES := libegl1 libgl1 libosmesa6 ffmpeg chromium
render: $(STAMP)
	@if command -v apt-get >/dev/null; then \
	  SUDO=$$(test "$$(id -u)" = 0 || echo sudo); \
	  $$SUDO apt-get install -y --no-install-recommends $(RENDER_PACKAGES) || \
	  { $$SUDO apt-get update && $$SUDO apt-get install -y --no-install-recommends $(RENDER_PACKAGES); }; \
	else echo "make render: no apt-get here; install EGL or OSMesa, ffmpeg and chromium yourself"; fi
	$(BIN)/python -c "from mpjax.host import render; print('offscreen OpenGL backend:', render.gl_available())"

clean:
	rm -rf $(VENV) runs .pytest_cache .ruff_cache .mypy_cache
