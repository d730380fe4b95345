# The README's two commands: `make demo` (the main job on built-in defaults) and
# `make test`. Each creates .venv with what it needs when it is missing.

PYTHON ?= python3
# `make demo SCENARIO=experiment2`: the closed loop, flown on the estimate.
SCENARIO ?= experiment1
VENV := .venv
BIN := $(VENV)/bin
STAMP := $(VENV)/.installed-$(shell cat setup.py | cksum | cut -d' ' -f1)
# One BLAS thread: the filter works on small matrices, and threads only add tail latency.
export OMP_NUM_THREADS := 1
export OPENBLAS_NUM_THREADS := 1
export MKL_NUM_THREADS := 1

.PHONY: demo test bench venv clean

venv: $(STAMP)

$(STAMP): setup.py setup.cfg package.xml
	@$(PYTHON) -c 'import sys; sys.exit("Python 3.11+ is needed, found " + sys.version.split()[0]) if sys.version_info < (3, 11) else None'
	@test -x $(BIN)/python || $(PYTHON) -m venv $(VENV)
	$(BIN)/python -m pip install --quiet --upgrade pip
	$(BIN)/python -m pip install --quiet -e '.[ros,test]'
	@rm -f $(VENV)/.installed-*
	@touch $@

demo: $(STAMP)
	$(BIN)/tethered-ukf demo --scenario $(SCENARIO)

# The suite on every core, at most four workers, a test module per worker at a time (its
# module-scoped fixtures, the live nodes, started once): `make test TEST_JOBS=0` runs it
# in one process.
TEST_JOBS ?= auto
test: $(STAMP)
	$(BIN)/python -m pytest -n $(TEST_JOBS) --maxprocesses 4 --dist loadfile --no-loadscope-reorder

bench: $(STAMP)
	$(BIN)/tethered-ukf bench

clean:
	rm -rf $(VENV) build install log .pytest_cache .hypothesis
