# ripcli: every target sets up .venv itself, so a fresh clone needs nothing but Python >= 3.11.
PYTHON ?= python3
VENV   := .venv
PY     := $(VENV)/bin/python
RIPCLI := $(VENV)/bin/ripcli
DEMO   := demo-out

.PHONY: help demo test test-slow lint bench bench-quick bench-smoke bench-hour mutation fixtures clean

help:
	@echo "make demo | test | test-slow | lint | bench | bench-quick | bench-smoke | bench-hour | mutation | fixtures | clean"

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

# the full report: every section in one run, docs/benchmarks.json and the markdown rendered from it
bench: $(VENV)/.bench
	$(PY) -m bench.run --out docs/benchmarks.md

# every command on 1-hour traces (3.6 M samples; 20-40 min): bench/memory-hour.json, which `memory` renders
bench-hour: $(VENV)/.bench
	$(PY) -m bench.bench_memory --hour

# quick runs never write docs/: bench/out/quick.md and .json
bench-quick: $(VENV)/.bench
	$(PY) -m bench.run --quick

# CI's check that the harness runs (two quick sections, < 60 s): bench/out/smoke.md and .json
bench-smoke: $(VENV)/.test
	$(PY) -m bench.run --quick --only cli rips --out bench/out/smoke.md

# mutmut on the core modules against their own unit tests (minutes, under nice; not in CI): the
# report's `mutation` section, merged into docs/benchmarks.md (scratch tree: bench/out/mutation/)
$(VENV)/.mutation: $(VENV)/.test
	$(PY) -m pip install -q -e '.[plot,test,lint,mutation]'
	@touch $@

mutation: $(VENV)/.mutation
	$(PY) -m bench.run --only mutation --out docs/benchmarks.md

fixtures: $(VENV)/.core
	$(PY) -m tests.support.make_fixtures fixtures

clean:
	rm -rf $(VENV) $(DEMO) .pytest_cache .hypothesis
