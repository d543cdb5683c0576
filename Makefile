# The two commands of the README: `make demo` (set up + main job) and `make test` (set up + tests).
PY ?= python3.11
VENV ?= .venv
BIN := $(VENV)/bin
OUT ?= out

.PHONY: install demo demo-quick test bench clean

$(BIN)/activate: pyproject.toml
	$(PY) -m venv $(VENV)
	$(BIN)/pip install -q --upgrade pip
	$(BIN)/pip install -q -e ".[test]"
	touch $(BIN)/activate

install: $(BIN)/activate

demo: install
	$(BIN)/paddlebot reproduce --out $(OUT)

demo-quick: install
	$(BIN)/paddlebot reproduce --quick --out $(OUT)

test: install
	$(BIN)/python -m pytest -q

bench: install
	$(BIN)/python benchmarks/run.py

clean:
	rm -rf $(VENV) $(OUT) .pytest_cache
