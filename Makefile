# The README's two commands: `make demo` and `make test`. Both set up .venv on first use.
VENV ?= .venv
BIN := $(VENV)/bin

.PHONY: demo test lint setup clean

$(VENV)/.installed: pyproject.toml scripts/setup.sh
	VENV=$(VENV) bash scripts/setup.sh

setup: $(VENV)/.installed

demo: $(VENV)/.installed
	$(BIN)/bagreg demo

lint: $(VENV)/.installed
	$(BIN)/ruff check src tests $(wildcard benchmarks)
	$(BIN)/ruff format --check src tests $(wildcard benchmarks)

test: $(VENV)/.installed lint
	$(BIN)/python -m pytest -q

clean:
	rm -rf $(VENV) .pytest_cache .ruff_cache
