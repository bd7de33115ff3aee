# codesign-bench: every user-facing job is a target here.
PY      ?= python3
VENV    ?= .venv
BIN     := $(VENV)/bin
BUDGET  ?= 300
SEED    ?= 0
SEEDS   ?= 3
JOBS    ?= 2
ARGS    ?=
# test processes (pytest-xdist, whole files per process): CI and this machine have 2 cores
TEST_JOBS ?= 2
TEST_ARGS ?=
export OMP_NUM_THREADS ?= 1
export OPENBLAS_NUM_THREADS ?= 1
export MKL_NUM_THREADS ?= 1
export XLA_FLAGS ?= --xla_cpu_multi_thread_eigen=false

.PHONY: install test test-slow bench bench-quick report benchmark clean

install:
	$(PY) -m venv $(VENV)
	$(BIN)/pip install -c requirements.lock -e ".[dev]"

test:
	$(BIN)/pytest -q -n $(TEST_JOBS) --dist loadfile $(TEST_ARGS)

test-slow:
	$(BIN)/pytest -q -m slow $(TEST_ARGS)

bench:
	$(BIN)/codesign bench --budget-cpu $(BUDGET) --seed $(SEED) --seeds $(SEEDS) --jobs $(JOBS) --out reports $(ARGS)

bench-quick:
	$(BIN)/codesign bench --quick --seed $(SEED) --seeds 1 --jobs $(JOBS) --out reports/quick $(ARGS)

report:
	$(BIN)/codesign report --out reports

benchmark:
	$(BIN)/python -P benchmarks/iteration_profile.py --out reports
	$(BIN)/python benchmarks/ocp_timing.py --paper --out reports
	$(BIN)/python benchmarks/surrogate_fit.py --out reports
	$(BIN)/python benchmarks/paper_gap.py --out reports

clean:
	rm -rf $(VENV) .pytest_cache build *.egg-info src/*.egg-info
