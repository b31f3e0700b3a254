# Two commands do all the set-up on a fresh machine: `make mission` and `make test`.
PY ?= python3
VENV := .venv
BIN := $(VENV)/bin
STAMP := $(VENV)/.installed

.PHONY: mission test test-fast lint bench clean venv lock

$(BIN)/python:
	$(PY) -m venv $(VENV)
	$(BIN)/python -m pip install -q --upgrade pip

# installs from constraints.txt: the same versions on every machine (`make lock` refreshes it)
$(STAMP): $(BIN)/python pyproject.toml constraints.txt
	$(BIN)/python -m pip install -q -c constraints.txt -e '.[test]'
	touch $(STAMP)

venv: $(STAMP)

# the paper's experiment 2 flown over MAVLink and Zenoh: 4 emulator + 4 agent processes, in
# lockstep (the supervisor drives fleet time: the same flight every time, whatever the machine's
# load, as fast as it allows); SPEEDUP=1 (or 5...) flies it against the wall clock instead.
# The in-process reference is `fleetctl simulate` of the same file.
MISSION ?= configs/paper/exp2_path_following.yaml
ifdef SPEEDUP
CLOCK := --speedup $(SPEEDUP)
else
CLOCK := --lockstep
endif
mission: $(STAMP)
	$(BIN)/fleetctl mission $(MISSION) $(CLOCK) --out runs/paper-exp2-mission

# two passes side by side (tests/run_passes.py): everything whose answer does not hang on the wall
# clock (unit tests, batches, lockstep flights) two at a time under `nice`, and at once the real-time
# flights and timing tests, also two at a time but with the heavy ones (real-time flights at 2x and
# more, namespaces) one after another on one worker, so no threshold of theirs meets another heavy
# test or anything of higher priority than itself (tests/conftest.py, WALL_CLOCK_* and HEAVY_*)
XDIST ?= 2
test: $(STAMP)
	@$(BIN)/python tests/run_passes.py -n $(XDIST)

# the inner loop: everything but the real-time scenarios (@pytest.mark.slow), well under 2 minutes
test-fast: $(STAMP)
	@$(BIN)/python tests/run_passes.py --fast -n $(XDIST)

# ruff (lint, import order) and mypy, configured in pyproject.toml; .ci/run runs it first
lint: $(STAMP)
	$(BIN)/ruff check .
	$(BIN)/mypy

bench: $(STAMP)
	$(BIN)/python bench/run_all.py

# refresh constraints.txt: newest releases that pyproject.toml admits, in a throwaway venv
lock:
	rm -rf .lockenv && $(PY) -m venv .lockenv && .lockenv/bin/python -m pip install -q --upgrade pip
	.lockenv/bin/python -m pip install -q -e '.[test]'
	{ head -2 constraints.txt; .lockenv/bin/python -m pip freeze --exclude-editable | grep -v '^#'; } > constraints.new && mv constraints.new constraints.txt
	rm -rf .lockenv

clean:
	rm -rf $(VENV) runs .pytest_cache
