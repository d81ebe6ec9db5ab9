# sotseq: `make demo` runs the main job, `make test` runs every check (CI), `make test-fast`
# the quick subset, `make fuzz` the property-based tests at length. All set up .venv.
PYTHON ?= python3
VENV := .venv
BIN := $(VENV)/bin
STAMP := $(VENV)/.installed-stamp

.PHONY: demo test test-fast fuzz lint bench clean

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

# the tests a developer runs often: everything not marked slow (387 tests, 94 s of CPU on the
# 2-core development machine: 123 s wall at load average 1-3, 164 s at 4-5)
test-fast: $(STAMP)
	$(BIN)/python -m pytest -m "not slow"

# property-based tests with many more examples, a new seed each time
fuzz: $(STAMP)
	SOTSEQ_FUZZ_EXAMPLES=$${SOTSEQ_FUZZ_EXAMPLES:-400} SOTSEQ_FUZZ_SEED=$$(date +%s) \
		$(BIN)/python -m pytest tests/test_fuzz.py -p no:cacheprovider --hypothesis-show-statistics

bench: $(STAMP)
	$(BIN)/python bench/bench_stack.py
	$(BIN)/python bench/bench_core.py
	$(BIN)/python bench/bench_optimize.py
	$(BIN)/python bench/bench_report.py

clean:
	rm -rf $(VENV) sotseq-demo .pytest_cache .mypy_cache .ruff_cache
