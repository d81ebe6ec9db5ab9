# sotseq: `make demo` runs the main job, `make test` runs every check. Both set up .venv.
PYTHON ?= python3
VENV := .venv
BIN := $(VENV)/bin
STAMP := $(VENV)/.installed-stamp

.PHONY: demo test lint bench clean

$(STAMP): pyproject.toml
	$(PYTHON) -m venv $(VENV)
	$(BIN)/pip install --quiet --upgrade pip
	$(BIN)/pip install --quiet -e '.[dev]'
	touch $(STAMP)

demo: $(STAMP)
	$(BIN)/sotseq demo --out sotseq-demo

lint: $(STAMP)
	$(BIN)/ruff check sotseq tests bench examples
	$(BIN)/ruff format --check sotseq tests bench examples
	$(BIN)/mypy

test: lint
	$(BIN)/python -m pytest

bench: $(STAMP)
	$(BIN)/python bench/bench_stack.py
	$(BIN)/python bench/bench_core.py
	$(BIN)/python bench/bench_optimize.py
	$(BIN)/python bench/bench_report.py

clean:
	rm -rf $(VENV) sotseq-demo .pytest_cache .mypy_cache .ruff_cache
