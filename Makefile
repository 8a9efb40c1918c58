# Everything runs inside .venv, built exactly from requirements/lock.txt (every package
# pinned with its hashes); pyproject.toml's ranges are for `pip install selfprop`.
PYTHON ?= python3
VENV   := .venv
BIN    := $(VENV)/bin
STAMP  := $(VENV)/.installed
LOCK   := requirements/lock.txt
export OMP_NUM_THREADS ?= 1

.PHONY: demo test lint bench full clean lock upgrade-lock check-lock

# uv, checked against the lock's hashes by the venv's own pip
$(BIN)/uv: requirements/bootstrap.txt
	test -x $(BIN)/python || $(PYTHON) -m venv $(VENV)
	$(BIN)/python -m pip install --quiet --disable-pip-version-check --require-hashes --no-deps -r requirements/bootstrap.txt
	touch $(BIN)/uv

# exactly the lock: packages it does not pin are removed, and nothing is resolved anew
$(STAMP): pyproject.toml setup.py $(LOCK) $(BIN)/uv fix_selfprop/*.cpp fix_selfprop/*.h
	@$(PYTHON) .ci/lock.py check
	$(BIN)/uv pip sync --quiet --python $(BIN)/python --require-hashes $(LOCK)
	# the plugin is compiled against the locked lammps wheel: without build isolation, so
	# the build sees exactly that wheel and the locked setuptools
	$(BIN)/uv pip install --quiet --python $(BIN)/python --no-deps --no-build-isolation -e .
	touch $(STAMP)

check-lock:
	@$(PYTHON) .ci/lock.py check

# keep every pin, add what pyproject.toml newly asks for
lock: $(BIN)/uv
	$(PYTHON) .ci/lock.py refresh

# move every pin to the newest release pyproject.toml's ranges allow
upgrade-lock: $(BIN)/uv
	$(PYTHON) .ci/lock.py refresh --upgrade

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
