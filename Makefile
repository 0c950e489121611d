# Two user-facing targets, each doing all of its own set-up on a fresh machine:
#   make demo   the main job (closed loop on the virtual cell; until then: bend the paper's part)
#   make test   lint (ruff check, ruff format --check), types (mypy), then the full test suite
# Set-up: the system library Open3D needs, a virtual environment at .venv with the package
# installed editable with its extras, and the bending-machine FMU built (cached by source hash).

PYTHON ?= python3
VENV   := .venv
BIN    := $(VENV)/bin
STAMP  := $(VENV)/.installed

.PHONY: demo test lint setup fmu clean

demo: setup fmu
	$(BIN)/hairpin-watch demo

# Two pytest workers (pytest-xdist), each taking a whole test file at a time (module fixtures such
# as tests/loop/test_loop.py's 8-run loop run once), in collection order: the single-test loop files
# would otherwise come last and one worker would finish alone.
test: setup fmu lint
	$(BIN)/python -m pytest -n 2 --dist loadfile --no-loadscope-reorder

lint: setup
	$(BIN)/ruff check .
	$(BIN)/ruff format --check .
	$(BIN)/mypy

setup: $(STAMP)

$(STAMP): pyproject.toml
	@bash .ci/system-deps
	$(PYTHON) -m venv $(VENV)
	$(BIN)/pip install --quiet --upgrade pip
	$(BIN)/pip install --quiet -e '.[train,dev]'
	$(BIN)/rerun analytics disable >/dev/null 2>&1 || true
	touch $(STAMP)

fmu: setup
	$(BIN)/hairpin-watch fmu build

clean:
	rm -rf $(VENV) build .pytest_cache
