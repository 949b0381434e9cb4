# Quick start: `make run` (main job) and `make test` (whole suite). Both bootstrap .venv.
PYTHON ?= python3
VENV := .venv
BIN := $(VENV)/bin
STAMP := $(VENV)/.installed

.PHONY: run test bench bench-grad convergence calibrate design beyond clean

$(STAMP): pyproject.toml
	$(PYTHON) -m venv $(VENV)
	$(BIN)/python -m pip install --quiet --upgrade pip
	$(BIN)/python -m pip install --quiet -e ".[test]"
	touch $(STAMP)

run: $(STAMP)
	$(BIN)/python experiments/paper_robot.py

test: $(STAMP)
	$(BIN)/python -m pytest -q

bench: $(STAMP)
	$(BIN)/python benchmarks/bench_simulate.py

bench-grad: $(STAMP)
	$(BIN)/python benchmarks/bench_gradient.py

convergence: $(STAMP)
	$(BIN)/python experiments/convergence.py

calibrate: $(STAMP)
	$(BIN)/python optimize/calibrate.py

design: $(STAMP)
	$(BIN)/python optimize/design.py

beyond: $(STAMP)
	$(BIN)/python optimize/beyond.py

clean:
	rm -rf $(VENV) results
