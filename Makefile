# Two promises: `make demo` and `make test` work on a fresh machine.
PY      ?= python3
VENV    ?= .venv
BIN     := $(VENV)/bin
STAMP   := $(VENV)/.installed-$(shell cat pyproject.toml | sha1sum | cut -c1-12)

.PHONY: demo test test-slow venv clean cluster figures dashboard

$(BIN)/python:
	$(PY) -m venv $(VENV)
	$(BIN)/pip install -q --upgrade pip

$(STAMP): pyproject.toml | $(BIN)/python
	$(BIN)/pip install -q -e '.[test]'
	touch $@

venv: $(STAMP)

demo: venv
	$(BIN)/polewatch demo $(DEMO_ARGS)

test: venv
	@scripts/ensure-chromium.sh
	$(BIN)/python -m pytest $(PYTEST_ARGS)

test-slow: venv
	$(BIN)/python -m pytest -m slow $(PYTEST_ARGS)

figures: venv
	$(BIN)/python -m service.plots.figures --out docs/figures

dashboard:  # rebuild the committed front-end bundle (needs npm)
	cd frontend && npm ci --no-audit --no-fund && npm run build

cluster: venv
	$(BIN)/polewatch cluster $(CLUSTER_ARGS)

clean:
	rm -rf var .pytest_cache
