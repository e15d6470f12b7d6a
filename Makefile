# Two commands for a new user: `make demo` and `make test`. Each sets itself up.
# For development: `make lint` (ruff + mypy) and `make test-fast` (the unit tier, no OS processes).
PYTHON ?= python3
VENV   := .venv
BIN    := $(VENV)/bin
STAMP  := $(VENV)/.installed

.PHONY: demo test test-fast lint install clean

$(STAMP): pyproject.toml
	$(PYTHON) -m venv $(VENV)
	$(BIN)/pip install --quiet --upgrade pip
	$(BIN)/pip install --quiet -e '.[test,lint]'
	touch $(STAMP)

install: $(STAMP)

demo: $(STAMP)
	$(BIN)/scaffold demo

test: $(STAMP)
	$(BIN)/python -m pytest -q

# The unit tier: tests marked `process` (OS processes, zenoh sessions) or `slow` (over 5 s) are left out.
test-fast: $(STAMP)
	$(BIN)/python -m pytest -q -m "not process and not slow"

lint: $(STAMP)
	$(BIN)/ruff check scaffold_agents
	$(BIN)/mypy

clean:
	rm -rf $(VENV) build *.egg-info
