# Two promises: `make demo` and `make test` work on a fresh machine.
# Every install goes through constraints.txt: the versions the test suite last passed with.
PY          ?= python3
VENV        ?= .venv
BIN         := $(VENV)/bin
EXTRAS      := opcua,plots,replay,recognition,api,test,lint
CONSTRAINTS := constraints.txt
STAMP       := $(VENV)/.installed-$(shell cat pyproject.toml $(CONSTRAINTS) | sha1sum | cut -c1-12)

.PHONY: demo test test-slow lint venv clean cluster figures dashboard constraints

$(BIN)/python:
	$(PY) -m venv $(VENV)
	$(BIN)/pip install -q --upgrade pip

$(STAMP): pyproject.toml $(CONSTRAINTS) | $(BIN)/python
	$(BIN)/pip install -q -c $(CONSTRAINTS) -e '.[$(EXTRAS)]'
	touch $@

venv: $(STAMP)

demo: venv
	$(BIN)/polewatch demo $(DEMO_ARGS)

# ruff (rules in pyproject [tool.ruff]), mypy on the typed scope ([tool.mypy] files), and the
# import contracts of the README's folder table ([tool.importlinter]).
lint: venv
	$(BIN)/ruff check .
	$(BIN)/mypy
	$(BIN)/lint-imports --no-cache

# A PostgreSQL answering on 127.0.0.1:5432 is used by the PostgreSQL tests (tests/conftest.py);
# POLEWATCH_TEST_PG_URL overrides it.
test: venv
	@scripts/ensure-chromium.sh
	$(BIN)/python -m pytest $(PYTEST_ARGS)

test-slow: venv
	$(BIN)/python -m pytest -m slow $(PYTEST_ARGS)

figures: venv
	$(BIN)/polewatch plot figures --out docs/figures

# Re-pin after a dependency change, once `make lint test` passed in this venv.
constraints: venv
	{ echo "# Versions the test suite passed with (make constraints); used by make, CI and docker/."; \
	  $(BIN)/pip freeze --exclude-editable --exclude polewatch | LC_ALL=C sort; } > $(CONSTRAINTS)

dashboard:  # rebuild the committed front-end bundle (needs npm)
	cd frontend && npm ci --no-audit --no-fund && npm run build

cluster: venv
	$(BIN)/polewatch cluster $(CLUSTER_ARGS)

clean:
	rm -rf var .pytest_cache .mypy_cache .ruff_cache
