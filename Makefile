# ripcli: every target sets up .venv itself, so a fresh clone needs nothing but Python >= 3.11.
PYTHON ?= python3
VENV   := .venv
PY     := $(VENV)/bin/python
RIPCLI := $(VENV)/bin/ripcli
DEMO   := demo-out

.PHONY: help demo test test-slow lint bench bench-quick fixtures clean

help:
	@echo "make demo | test | test-slow | lint | bench | bench-quick | fixtures | clean"

$(VENV)/.core: pyproject.toml
	$(PYTHON) -m venv $(VENV)
	$(PY) -m pip install -q -e '.[plot]'
	@touch $@

$(VENV)/.test: $(VENV)/.core
	$(PY) -m pip install -q -e '.[plot,test,lint]'
	@touch $@

$(VENV)/.bench: $(VENV)/.test
	$(PY) -m pip install -q -e '.[plot,test,lint,bench]'
	@touch $@

demo: $(VENV)/.core
	@bash scripts/demo.sh $(RIPCLI) $(DEMO)

test: $(VENV)/.test
	$(PY) -m pytest -q

test-slow: $(VENV)/.test
	$(PY) -m pytest -q -m slow

lint: $(VENV)/.test
	$(PY) -m ruff check ripcli tests bench

bench: $(VENV)/.bench
	$(PY) -m bench.run --out docs/benchmarks.md

bench-quick: $(VENV)/.bench
	$(PY) -m bench.run --quick --out docs/benchmarks.md

fixtures: $(VENV)/.core
	$(PY) -m tests.support.make_fixtures fixtures

clean:
	rm -rf $(VENV) $(DEMO) .pytest_cache .hypothesis
