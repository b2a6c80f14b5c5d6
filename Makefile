# Quick start: `make demo` and `make test`. Both build .venv from pyproject.toml + requirements.lock
# when it is missing or older than those files.
PYTHON ?= python3
VENV   := .venv
BIN    := $(VENV)/bin
STAMP  := $(VENV)/.installed
OUT    ?= out/demo

.PHONY: setup demo test lint typecheck unit bench lock clean

$(STAMP): pyproject.toml requirements.lock
	$(PYTHON) -c 'import sys; assert sys.version_info >= (3, 11), "Python 3.11+ is required"'
	$(PYTHON) -m venv $(VENV)
	$(BIN)/python -m pip install --quiet --disable-pip-version-check -r requirements.lock
	$(BIN)/python -m pip install --quiet --disable-pip-version-check --no-deps --no-build-isolation -e .
	touch $(STAMP)

# An editable install leaves the project's own modules uncompiled, and where the environment sets
# PYTHONDONTWRITEBYTECODE every process would compile them again (0.2-0.9 s of CPU a replay, over
# its processes). Compiled here, as pip compiles an installed package; fresh files are skipped.
setup: $(STAMP)
	$(BIN)/python -m compileall -q canopycorr recorder replay blueprints benchmarks

demo: setup
	$(BIN)/canopycorr demo --out $(OUT)

lint: setup
	$(BIN)/ruff check .
	$(BIN)/ruff format --check .

typecheck: setup
	$(BIN)/mypy

unit: setup
	$(BIN)/pytest -n 2

test: lint typecheck unit

bench: setup
	$(BIN)/python -m benchmarks

# Resolve the pinned environment (needs the package registry), the optional extras included. The
# pins already in requirements.lock hold (they are the constraints): what is new is added at the
# version pip resolves beside them. To re-resolve everything, delete requirements.lock first.
lock:
	rm -rf .lockenv && $(PYTHON) -m venv .lockenv
	.lockenv/bin/python -m pip install --quiet --disable-pip-version-check \
		$(if $(wildcard requirements.lock),-c requirements.lock) -e '.[dev,ray]' setuptools
	{ echo '# Pinned environment for make setup; regenerate with `make lock`.'; \
	  .lockenv/bin/python -m pip freeze --exclude-editable --all | grep -v -e '^canopycorr' -e '^pip=='; \
	} > requirements.lock.new && mv requirements.lock.new requirements.lock
	rm -rf .lockenv

clean:
	rm -rf $(VENV) out .mypy_cache .ruff_cache
