# Two entry points for a fresh machine: `make demo` (main job on the built-in robot) and `make test`.
PYTHON ?= python3.11
VENV ?= .venv
BIN := $(VENV)/bin
STAMP := $(VENV)/.installed

.PHONY: demo test install clean test-deps

$(STAMP): pyproject.toml
	test -x $(BIN)/python || $(PYTHON) -m venv $(VENV)
	$(BIN)/python -m pip install --quiet --upgrade pip
	$(BIN)/python -m pip install --quiet -e ".[dev]"
	touch $(STAMP)

install: $(STAMP)

demo: $(STAMP)
	$(BIN)/stiffplan plan examples/paths/thesis_line.csv --out out/thesis_line.csv --plots out/plots

test: $(STAMP)
	.ci/test-deps
	$(BIN)/ruff check .
	$(BIN)/python .ci/mypy-check
	MPLBACKEND=Agg $(BIN)/python -m pytest

test-deps:  # the Debian packages of the service tests (PostgreSQL, Chromium, chromedriver)
	.ci/test-deps

clean:
	rm -rf $(VENV) out
