# The two set-up commands of the README: `make run` and `make test`.
# Each creates or refreshes the local virtual environment (.venv) first.
PYTHON ?= python3
VENV   ?= .venv
PY     := $(VENV)/bin/python
STAMP  := $(VENV)/.installed

.PHONY: run test bench venv clean

$(STAMP): pyproject.toml
	@echo "make: installing pedsafe and its dependencies into $(VENV) (about 1.5 min the first time) ..."
	$(PYTHON) -m venv $(VENV)
	$(PY) -m pip install -q --upgrade pip
	$(PY) -m pip install -q -e '.[dev]'
	touch $(STAMP)

venv: $(STAMP)

run: $(STAMP)
	$(VENV)/bin/pedsafe serve

# Lint and types first (config in pyproject.toml): a style or type error fails fast.
test: $(STAMP)
	$(VENV)/bin/ruff check .
	$(VENV)/bin/mypy app
	$(PY) -m pytest

bench: $(STAMP)
	$(PY) -m pip install -q pysocialforce
	$(PY) bench/run_all.py

clean:
	rm -rf $(VENV) runs .pytest_cache
