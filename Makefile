# Quick start: `make run` (main job) and `make test` (whole suite). Both bootstrap .venv.
PYTHON ?= python3
VENV := .venv
BIN := $(VENV)/bin
STAMP := $(VENV)/.installed

.PHONY: run test test-full test-portable docs docs-data bench bench-orbit bench-grad bench-baselines bench-pyelastica convergence calibrate design beyond map reproduce clean

$(STAMP): pyproject.toml
	$(PYTHON) -m venv $(VENV)
	$(BIN)/python -m pip install --quiet --upgrade pip
	$(BIN)/python -m pip install --quiet -e ".[test]"
	touch $(STAMP)

# JAX's persistent compilation cache for the targets that run the model (not the tests, which
# keep their own, nor the benchmarks, which time compiles): a later run loads the programs
# instead of compiling them (docs/performance.md). The library never configures JAX; these are
# JAX's own variables, read when it starts. Every program is written (a run compiles a hundred
# or more small ones of a few ms); least recently used ones go beyond 4 GiB (needs filelock).
# `make run JAX_CACHE=` runs without it.
JAX_CACHE ?= $(HOME)/.cache/robosperm_jax/jax
run convergence reproduce map calibrate design beyond: export JAX_COMPILATION_CACHE_DIR = $(JAX_CACHE)
run convergence reproduce map calibrate design beyond: export JAX_PERSISTENT_CACHE_MIN_COMPILE_TIME_SECS = 0
run convergence reproduce map calibrate design beyond: export JAX_COMPILATION_CACHE_MAX_SIZE = 4294967296

run: $(STAMP)
	$(BIN)/robosperm reproduce --quick

# CI's suite leaves the `nightly` tests (each with a cheaper sibling here) to `make test-full`.
test: $(STAMP)
	$(BIN)/ruff check .
	$(BIN)/python -m pytest -q -n 2 --durations=25 -m "not nightly"
	NO_MKDOCS_2_WARNING=1 $(BIN)/python -m mkdocs build --strict --quiet

# The suite as other CPUs compute it: no test may pass only on the instruction set or the thread
# count of the machine it was tuned on. Twice: XLA's CPU code limited to AVX2 (this machine may
# have AVX-512), then XLA's Eigen kernels single-threaded. Each about as long as `make test`.
# (conftest.py keeps a flag already in XLA_FLAGS and adds its own.)
test-portable: $(STAMP)
	XLA_FLAGS=--xla_cpu_max_isa=AVX2 $(BIN)/python -m pytest -q -n 2 -m "not nightly"
	XLA_FLAGS=--xla_cpu_multi_thread_eigen=false $(BIN)/python -m pytest -q -n 2 -m "not nightly"

# Everything, the nightly checks included (not timed as a whole: each nightly test takes
# seconds to minutes on 2 cores, and --durations lists the slowest). For the property tests'
# many-draw profile add `--hypothesis-profile=nightly` (hours).
test-full: $(STAMP)
	$(BIN)/python -m pytest -q -n 2 --durations=25

# The docs site (mkdocs-material + mkdocstrings) into site/; --strict: a broken link, include
# or API reference fails the build.
docs: $(STAMP)
	NO_MKDOCS_2_WARNING=1 $(BIN)/python -m mkdocs build --strict

# Regenerate the docs' measured figures and tables into docs/generated/ (long: see
# `docs/generate.py --list`). `make docs-data ONLY=convergence,weak_field QUICK=1` for a subset.
docs-data: $(STAMP)
	$(BIN)/python docs/generate.py $(if $(ONLY),--only $(ONLY)) $(if $(QUICK),--quick)

bench: $(STAMP)
	$(BIN)/python benchmarks/bench_simulate.py

bench-orbit: $(STAMP)
	$(BIN)/python benchmarks/bench_orbit.py --grid

bench-grad: $(STAMP)
	$(BIN)/python benchmarks/bench_gradient.py

bench-baselines: $(STAMP)
	$(BIN)/python benchmarks/bench_baselines.py
	$(BIN)/python benchmarks/bench_profile.py

bench-pyelastica: $(STAMP)
	$(BIN)/python -m pip install --quiet -e ".[bench]"
	$(BIN)/python benchmarks/bench_pyelastica.py

convergence: $(STAMP)
	$(BIN)/python experiments/convergence.py

reproduce: $(STAMP)
	$(BIN)/robosperm reproduce

map: $(STAMP)
	$(BIN)/robosperm map

calibrate: $(STAMP)
	$(BIN)/python optimize/calibrate.py

design: $(STAMP)
	$(BIN)/python optimize/design.py

beyond: $(STAMP)
	$(BIN)/python optimize/beyond.py

clean:
	rm -rf $(VENV) results site
