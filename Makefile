# Two commands do all set-up on a fresh machine: `make demo` and `make test`.
PYTHON ?= python3
VENV := .venv
PY := $(VENV)/bin/python
STAMP := $(VENV)/.installed

.PHONY: demo test lint bench figures docs notebooks clean

$(STAMP): pyproject.toml
	test -x $(PY) || $(PYTHON) -m venv $(VENV)
	$(PY) -m pip install --quiet --upgrade pip
	$(PY) -m pip install --quiet -e '.[dev,mujoco,processes]'
	$(VENV)/bin/coopctrl warmup
	touch $(STAMP)

demo: $(STAMP)
	$(VENV)/bin/coopctrl demo --out results/demo

test: $(STAMP)
	$(PY) -m pytest

notebooks: $(STAMP)  # JupyterLab from .venv/ on the tutorials (installs the notebooks extra)
	$(PY) -m pip install --quiet -e '.[dev,mujoco,processes,notebooks]'
	$(VENV)/bin/jupyter lab notebooks/

figures: $(STAMP)
	bash docs/make_figures.sh

docs: $(STAMP)
	$(PY) docs/make_api.py

bench: $(STAMP)
	$(PY) benchmarks/bench_control.py --json results/bench_control.json

lint: $(STAMP)
	$(VENV)/bin/ruff check . && $(VENV)/bin/ruff format --check .

clean:  # results, build files, and numba's cache of compiled kernels
	rm -rf results build *.egg-info
	find coopctrl -name '*.nbi' -delete -o -name '*.nbc' -delete
