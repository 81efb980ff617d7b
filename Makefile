# Each target sets up what it needs itself: a fresh machine needs only python3.
PYTHON ?= python3
VENV := .venv
BIN := $(VENV)/bin
STAMP := $(VENV)/.installed

export SDL_VIDEODRIVER ?= dummy
export PYGAME_HIDE_SUPPORT_PROMPT ?= 1

.PHONY: setup run demo comparison test fuzz lint bench wheel-check

$(STAMP): pyproject.toml constraints.txt
	$(PYTHON) -m venv $(VENV)
	$(BIN)/pip install --quiet --upgrade pip
	$(BIN)/pip install --quiet -c constraints.txt -e ".[torch,dev,benchmarl,ray]"
	touch $(STAMP)

setup: $(STAMP)

## The project's main job: regenerate the paper's results (runs/reproduce/REPORT.md).
run: $(STAMP)
	$(BIN)/aimem reproduce --out runs/reproduce

## A short demo episode (GIF + metrics).
demo: $(STAMP)
	$(BIN)/aimem demo --out runs/demo

## Every run of the comparison, two at a time, then compared (runs/cmp/compare/REPORT.md).
comparison: $(STAMP)
	$(BIN)/python -m experiments.comparison_runs --out runs/cmp --jobs 2

## The test suite. Exit code 5 (no tests collected) counts as a failure.
test: $(STAMP)
	$(BIN)/python -m pytest tests; rc=$$?; if [ $$rc -eq 5 ]; then echo "no tests collected"; exit 1; fi; exit $$rc

## A search for new failures: the hypothesis tests with fresh random examples, 25 times as
## many (the suite draws the same ones every run). Failures are kept in .hypothesis/.
fuzz: $(STAMP)
	AIMEM_FUZZ=explore $(BIN)/python -m pytest tests/test_fuzz.py tests/test_kinematics.py

lint: $(STAMP)
	$(BIN)/ruff check . && $(BIN)/ruff format --check .

bench: $(STAMP)
	$(BIN)/aimem bench env

## The wheel is a real install: build it, install it (not editable) into a fresh venv through
## the constraints, and run the CLI from outside the source tree.
WHEEL_DIR := build/wheel-check
wheel-check: $(STAMP)
	rm -rf $(WHEEL_DIR) && mkdir -p $(WHEEL_DIR)/dist $(WHEEL_DIR)/run
	$(BIN)/pip wheel --quiet --no-deps -w $(WHEEL_DIR)/dist .
	$(PYTHON) -m venv $(WHEEL_DIR)/venv
	$(WHEEL_DIR)/venv/bin/pip install --quiet -c constraints.txt "$$(ls $(WHEEL_DIR)/dist/aimem_marl-*.whl)[torch]"
	cd $(WHEEL_DIR)/run && ../venv/bin/python -c "import aimem_marl, controllers, experiments, sys; \
		assert 'site-packages' in aimem_marl.__file__ and 'site-packages' in experiments.__file__, aimem_marl.__file__; \
		print('installed', aimem_marl.__version__, 'at', aimem_marl.__file__)"
	cd $(WHEEL_DIR)/run && ../venv/bin/aimem --version
	cd $(WHEEL_DIR)/run && ../venv/bin/aimem --help > /dev/null
	cd $(WHEEL_DIR)/run && ../venv/bin/aimem train --help > /dev/null
	cd $(WHEEL_DIR)/run && ../venv/bin/aimem demo --controller oracle --max-cycles 60 --out demo
	test -s $(WHEEL_DIR)/run/demo/oracle_episode.gif
	cd $(WHEEL_DIR)/run && ../venv/bin/aimem evaluate --controller joint-immune --episodes 2 --out eval --label wheel
