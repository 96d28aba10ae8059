# Two commands do all set-up on a fresh machine: `make demo` and `make test`.
PYTHON ?= python3
VENV := .venv
PY := $(VENV)/bin/python
STAMP := $(VENV)/.installed

.PHONY: demo test lint bench figures docs notebooks clean

# the install builds the C++ control core (coopctrl._core); an edit of cpp/ rebuilds it
$(STAMP): pyproject.toml CMakeLists.txt $(wildcard cpp/*)
	@command -v c++ >/dev/null 2>&1 || { echo "coopctrl builds a C++17 core: install a C++ compiler (Debian: apt-get install g++)" >&2; exit 2; }
	test -x $(PY) || $(PYTHON) -m venv $(VENV)
	$(PY) -m pip install --quiet --upgrade pip
	$(PY) -m pip install --quiet -e '.[dev,mujoco,processes]'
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

docs: $(STAMP)  # the site in build/site: API page, generated pages, MkDocs (warnings are errors)
	$(PY) docs/make_api.py
	$(PY) docs/make_pages.py
	$(VENV)/bin/mkdocs build --strict

bench: $(STAMP)
	$(PY) benchmarks/bench_control.py --json results/bench_control.json

lint: $(STAMP)
	$(VENV)/bin/ruff check . && $(VENV)/bin/ruff format --check .

clean:  # results and build files (the C++ core's build folder)
	rm -rf results build *.egg-info
