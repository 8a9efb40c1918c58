# Everything runs inside .venv, created on first use from pyproject.toml.
PYTHON ?= python3
VENV   := .venv
BIN    := $(VENV)/bin
STAMP  := $(VENV)/.installed
export OMP_NUM_THREADS ?= 1

.PHONY: demo test lint bench full clean

$(STAMP): pyproject.toml setup.py fix_selfprop/*.cpp fix_selfprop/*.h
	test -x $(BIN)/python || $(PYTHON) -m venv $(VENV)
	$(BIN)/pip install --quiet --upgrade pip "setuptools>=69" wheel
	# the plugin is compiled against the pinned lammps wheel: install it first, then build
	# without isolation so the build sees exactly that wheel
	$(BIN)/pip install --quiet "lammps[mpi]==2025.7.22.4.0"
	$(BIN)/pip install --quiet --no-build-isolation -e ".[test]"
	touch $(STAMP)

demo: $(STAMP)
	$(BIN)/selfprop reproduce --quick -o reproduction

test: $(STAMP)
	$(BIN)/pytest -q

lint: $(STAMP)
	$(BIN)/ruff check .
	$(BIN)/python .ci/typecheck.py

bench: $(STAMP)
	$(BIN)/selfprop bench

full: $(STAMP)
	$(BIN)/selfprop reproduce --full -o reproduction-full

clean:
	rm -rf $(VENV) build *.egg-info fix_selfprop/*.so
