# Two commands do all the set-up on a fresh machine: `make mission` and `make test`.
PY ?= python3
VENV := .venv
BIN := $(VENV)/bin
STAMP := $(VENV)/.installed

.PHONY: mission test bench clean venv

$(BIN)/python:
	$(PY) -m venv $(VENV)
	$(BIN)/python -m pip install -q --upgrade pip

$(STAMP): $(BIN)/python pyproject.toml
	$(BIN)/python -m pip install -q -e '.[test]'
	touch $(STAMP)

venv: $(STAMP)

mission: $(STAMP)
	$(BIN)/fleetctl simulate configs/paper/exp2_path_following.yaml --out runs/paper-exp2
	@echo "report: runs/paper-exp2/summary.json, runs/paper-exp2/trajectory.png, runs/paper-exp2/profiles.png"

test: $(STAMP)
	$(BIN)/python -m pytest -q

bench: $(STAMP)
	$(BIN)/python bench/run_all.py

clean:
	rm -rf $(VENV) runs .pytest_cache
