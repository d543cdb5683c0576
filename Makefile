# The two commands of the README: `make demo` (set up + main job) and `make test` (set up + tests).
# The first Python the project supports (pyproject: >=3.11,<3.14) found on PATH; override with PY=...
PY ?= $(shell for p in python3.11 python3.12 python3.13 python3; do \
	command -v $$p >/dev/null 2>&1 && $$p -c 'import sys; sys.exit(not ((3, 11) <= sys.version_info[:2] < (3, 14)))' \
	&& { echo $$p; break; }; done)
VENV ?= .venv
BIN := $(VENV)/bin
OUT ?= out

.PHONY: install chromium demo demo-quick test bench clean

$(BIN)/activate: pyproject.toml
	@test -n "$(PY)" || { echo "error: no Python 3.11-3.13 on PATH (set PY=/path/to/python)"; exit 1; }
	$(PY) -m venv $(VENV)
	$(BIN)/pip install -q --upgrade pip
	$(BIN)/pip install -q -e ".[test]"
	touch $(BIN)/activate

install: $(BIN)/activate

# tests/test_lab_browser.py drives a system Chromium (Playwright cannot download its own browser here):
# PADDLEBOT_CHROMIUM=/path, else chromium on PATH, else Debian's chromium installed (as root, or with
# sudo without a password); where it cannot be installed this says so in one line and the browser tests skip
chromium:
	@if [ -n "$$PADDLEBOT_CHROMIUM" ]; then \
	  test -x "$$PADDLEBOT_CHROMIUM" || { echo "error: PADDLEBOT_CHROMIUM=$$PADDLEBOT_CHROMIUM is not an executable file; set it to a Chromium binary"; exit 1; }; \
	elif command -v chromium >/dev/null 2>&1 || command -v chromium-browser >/dev/null 2>&1; then :; \
	elif [ "$$(id -u)" != 0 ] && ! sudo -n true >/dev/null 2>&1 || ! command -v apt-get >/dev/null 2>&1; then \
	  echo "note: no chromium, and it cannot be installed here (needs apt-get as root or sudo): the browser tests will be skipped; install chromium or set PADDLEBOT_CHROMIUM=/path/to/chromium"; \
	else \
	  S=$$([ "$$(id -u)" = 0 ] || echo "sudo -n"); \
	  echo "installing Debian's chromium for the dashboard's browser test"; \
	  $$S apt-get install -y -q chromium >/dev/null 2>&1 || \
	  { $$S apt-get update -q >/dev/null 2>&1 && $$S apt-get install -y -q chromium >/dev/null; } || \
	  { echo "error: cannot install chromium with apt-get; install it or set PADDLEBOT_CHROMIUM=/path/to/chromium"; exit 1; }; \
	fi

demo: install
	$(BIN)/paddlebot reproduce --out $(OUT)

demo-quick: install
	$(BIN)/paddlebot reproduce --quick --out $(OUT)

# the import contracts ([tool.importlinter] in pyproject.toml), then every test (slow ones too) on 2 processes
# (one BLAS thread each: two processes on two cores), then the numerically sensitive ones (marker `numeric`)
# again with numba compiling for a generic CPU into its own cache (docs/testing.md);
# `$(BIN)/python -m pytest -m "not slow"` is the quick local subset
THREADS := OMP_NUM_THREADS=1 OPENBLAS_NUM_THREADS=1 MKL_NUM_THREADS=1
NUMBA_GENERIC_CACHE ?= .cache/numba-generic
test: install chromium
	$(BIN)/lint-imports
	$(THREADS) $(BIN)/python -m pytest -q -n 2 --durations=25 -m "not long"
	env -u NUMBA_CPU_FEATURES NUMBA_CPU_NAME=generic NUMBA_CACHE_DIR=$(NUMBA_GENERIC_CACHE) $(THREADS) $(BIN)/python -m pytest -q -n 2 -m numeric

bench: install
	$(BIN)/python benchmarks/run.py

clean:
	rm -rf $(VENV) $(OUT) .pytest_cache .cache
