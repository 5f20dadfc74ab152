# Two entry points: `make demo` (the paper reproduction and an avatar motion, into results/)
# and `make test`. Both bootstrap a local virtualenv from pyproject.toml.
PYTHON ?= python3
VENV   := .venv
BIN    := $(VENV)/bin
STAMP  := $(VENV)/.installed
export MUJOCO_GL ?= egl

.PHONY: demo test test-slow bench install clean

# The test extras include the bench peers (OpenSim): the bench smoke test checks that they track.
$(STAMP): pyproject.toml
	$(PYTHON) -m venv $(VENV)
	$(BIN)/python -m pip install --quiet --upgrade pip
	$(BIN)/python -m pip install --quiet -e '.[test,bench]'
	touch $(STAMP)

install: $(STAMP)

# precompile first: Numba's first compile would otherwise sit inside the first run's timing
demo: $(STAMP)
	$(BIN)/limbctl precompile
	$(BIN)/limbctl reproduce --out results/elbow
	$(BIN)/limbctl reproduce --gravity vertical --out results/elbow_vertical
	$(BIN)/limbctl experiment velocity --out results/velocity
	$(BIN)/limbctl animate --motion throw --out results/throw

# precompile here too, not in the install stamp: Numba's cache goes stale whenever a kernel's source
# changes (or `find src -name '*.nb[ic]' -delete` clears it) while the stamp stays; here it recompiles
# what changed, or only loads the cache (seconds), so no test pays for a compile; the tests then run on two
# workers (pytest-xdist), a file's tests on one (its module fixtures once). The few tests marked slow
# (`@pytest.mark.slow`: long runs on MyoSuite's legs and arm, ~17 s of CPU in all) run here too: they carry
# issue 19's claims (a push while standing without residuals, the walk to its fall); `make test-slow` runs
# only them
test: $(STAMP)
	$(BIN)/limbctl precompile
	$(BIN)/python -m pytest -q -n 2 --dist loadfile

test-slow: $(STAMP)
	$(BIN)/limbctl precompile
	$(BIN)/python -m pytest -q -n 2 --dist loadfile -m slow

bench: $(STAMP)
	$(BIN)/limbctl bench --json results/bench.json

clean:
	rm -rf $(VENV) results .pytest_cache
	find src -name '*.nbi' -delete -o -name '*.nbc' -delete  # Numba caches (see README)
