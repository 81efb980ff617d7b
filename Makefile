# Each target sets up what it needs itself: a fresh machine needs only python3.
PYTHON ?= python3
VENV := .venv
BIN := $(VENV)/bin
STAMP := $(VENV)/.installed

export SDL_VIDEODRIVER ?= dummy
export PYGAME_HIDE_SUPPORT_PROMPT ?= 1

.PHONY: setup run demo test lint bench

$(STAMP): pyproject.toml constraints.txt
	$(PYTHON) -m venv $(VENV)
	$(BIN)/pip install --quiet --upgrade pip
	$(BIN)/pip install --quiet -c constraints.txt -e ".[torch,dev,ray]"
	touch $(STAMP)

setup: $(STAMP)

## The project's main job: regenerate the paper's results (runs/reproduce/REPORT.md).
run: $(STAMP)
	$(BIN)/aimem reproduce --out runs/reproduce

## A short demo episode (GIF + metrics).
demo: $(STAMP)
	$(BIN)/aimem demo --out runs/demo

## The test suite. Exit code 5 (no tests collected) counts as a failure.
test: $(STAMP)
	$(BIN)/python -m pytest tests; rc=$$?; if [ $$rc -eq 5 ]; then echo "no tests collected"; exit 1; fi; exit $$rc

lint: $(STAMP)
	$(BIN)/ruff check . && $(BIN)/ruff format --check .

bench: $(STAMP)
	$(BIN)/aimem bench env
