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

# The unit tier runs one worker per core (pytest-xdist); the `process` and `slow` tiers (OS
# processes, zenoh sessions, real-time loops judged on their timing) run alone after it,
# and both run even if the first fails.
test: $(STAMP)
	$(BIN)/python -m pytest -q -n auto -m "not process and not slow"; a=$$?; \
	$(BIN)/python -m pytest -q -m "process or slow"; b=$$?; test $$a -eq 0 && test $$b -eq 0

# The unit tier: tests marked `process` or `slow` (over 5 s) are left out.
test-fast: $(STAMP)
	$(BIN)/python -m pytest -q -n auto -m "not process and not slow"

lint: $(STAMP)
	$(BIN)/ruff check scaffold_agents
	$(BIN)/mypy

clean:
	rm -rf $(VENV) build *.egg-info
