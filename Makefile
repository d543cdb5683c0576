# The two commands of the README: `make demo` (set up + main job) and `make test` (set up + tests).
# The first Python the project supports (pyproject: >=3.11,<3.14) found on PATH; override with PY=...
PY ?= $(shell for p in python3.11 python3.12 python3.13 python3; do \
	command -v $$p >/dev/null 2>&1 && $$p -c 'import sys; sys.exit(not ((3, 11) <= sys.version_info[:2] < (3, 14)))' \
	&& { echo $$p; break; }; done)
VENV ?= .venv
BIN := $(VENV)/bin
OUT ?= out

.PHONY: install demo demo-quick test bench clean

$(BIN)/activate: pyproject.toml
	@test -n "$(PY)" || { echo "error: no Python 3.11-3.13 on PATH (set PY=/path/to/python)"; exit 1; }
	$(PY) -m venv $(VENV)
	$(BIN)/pip install -q --upgrade pip
	$(BIN)/pip install -q -e ".[test]"
	touch $(BIN)/activate

install: $(BIN)/activate

demo: install
	$(BIN)/paddlebot reproduce --out $(OUT)

demo-quick: install
	$(BIN)/paddlebot reproduce --quick --out $(OUT)

# the import contracts ([tool.importlinter] in pyproject.toml), then every test (slow ones too) on 2 processes
# (one BLAS thread each: two processes on two cores);
# `$(BIN)/python -m pytest -m "not slow"` is the quick local subset
test: install
	$(BIN)/lint-imports
	OMP_NUM_THREADS=1 OPENBLAS_NUM_THREADS=1 MKL_NUM_THREADS=1 $(BIN)/python -m pytest -q -n 2

bench: install
	$(BIN)/python benchmarks/run.py

clean:
	rm -rf $(VENV) $(OUT) .pytest_cache
