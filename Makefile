# Two commands do all set-up on a fresh machine: `make demo` and `make test`.
PYTHON ?= python3.11
VENV := .venv
PY := $(VENV)/bin/python
STAMP := $(VENV)/.installed

.PHONY: install test demo bench soak lint format clean

$(PY):
	$(PYTHON) -m venv $(VENV) || python3 -m venv $(VENV)
	$(PY) -m pip install --quiet --upgrade pip

$(STAMP): pyproject.toml | $(PY)
	$(PY) -m pip install --quiet -e '.[test]'
	touch $(STAMP)

install: $(STAMP)

lint: install
	$(VENV)/bin/ruff check .
	$(VENV)/bin/ruff format --check .
	$(VENV)/bin/mypy

format: install
	$(VENV)/bin/ruff format .
	$(VENV)/bin/ruff check --fix .

test: install
	$(VENV)/bin/ruff check .
	$(VENV)/bin/ruff format --check .
	$(VENV)/bin/mypy
	$(PY) -m pytest

demo: install
	$(PY) -m station.demo

bench: install
	$(PY) -m bench.run_all

# 1000 cycles back to back, no robot calibrated (docs/RELIABILITY.md, "Soak"): about 3 min
soak: install
	$(PY) -m bench.soak --cycles 1000 --warmup 100 --sample 20 --time-scale 0.002

clean:
	rm -rf $(VENV) .pytest_cache .ruff_cache build *.egg-info
