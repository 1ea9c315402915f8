# Every target installs what it needs first, so each works on a fresh machine.
PYTHON ?= python3
VENV := .venv
BIN := $(VENV)/bin
STAMP := $(VENV)/.installed
PRESET ?= cpu
EXP ?= full
# The learner's device for `make run`: cpu, cuda or cuda:N (make run DEVICE=cuda); the robots stay on CPU workers.
DEVICE ?= cpu
RESULTS ?= results
FIGURES ?= figures
# Test processes (pytest-xdist; a file's tests stay in one): the suite keeps 2 cores busy where one process leaves
# much of the second idle (imports, plotting, the learner's update between rollouts).
TEST_WORKERS ?= 2

.PHONY: install test golden run reproduce figures bench list lint clean

$(STAMP): pyproject.toml
	test -x $(BIN)/python || $(PYTHON) -m venv $(VENV)
	$(BIN)/pip install -q --upgrade pip
	# The CPU build of torch is on disk; an unpinned torch would pull a multi-GB CUDA build.
	$(BIN)/pip install -q torch==2.13.0
	$(BIN)/pip install -q -e '.[test]'
	touch $(STAMP)

install: $(STAMP)

test: $(STAMP)
	$(BIN)/python -m pytest -q -n $(TEST_WORKERS) --dist loadfile

# After a change meant to change results (a reward, a passing score, the physics), or on a CPU with no golden set: the
# smoke runs' CSVs that the training tests compare byte for byte are written from this machine's runs into this CPU's
# set (tests/experiments/golden/<capability>-<system>-<vendor>-<family>-<model>, created if new; REPRO_GOLDEN_SET=<name>
# writes another); commit them with the change. docs/testing.md.
golden: $(STAMP)
	$(BIN)/python -m pytest -q tests/experiments/test_training.py --regenerate-golden -k "trains_at_smoke or deployment"

lint: $(STAMP)
	$(BIN)/ruff check repro tests

list: $(STAMP)
	$(BIN)/repro list

run: $(STAMP)
	$(BIN)/repro run $(EXP) --preset $(PRESET) --results $(RESULTS) --device $(DEVICE)

reproduce: $(STAMP)
	$(BIN)/repro reproduce --preset $(PRESET) --results $(RESULTS)
	$(MAKE) figures

# PRESET given on the command line (make figures PRESET=cpu) or in the environment picks the preset to draw;
# otherwise `repro figures` picks the largest preset with a complete episode. REWARDS=v2 draws the runs on those
# skill rewards under their experiments' names (make figures PRESET=cpu-physicsv2 REWARDS=v2 FIGURES=figures/v2).
figures: $(STAMP)
	$(BIN)/repro figures --results $(RESULTS) --out $(FIGURES) $(if $(filter file,$(origin PRESET)),,--preset $(PRESET)) \
		$(if $(REWARDS),--rewards $(REWARDS))

bench: $(STAMP)
	$(BIN)/repro bench --json $(FIGURES)/bench.json

clean:
	rm -rf $(VENV) .pytest_cache
