# sfo_repro: every target installs what it needs into .venv first (idempotent).
PYTHON ?= python3.11
VENV   := .venv
PY     := $(VENV)/bin/python
STAMP  := $(VENV)/.installed
KERNEL := sfo_repro

.PHONY: install test reproduce reproduce-quick lab bench clean-cache help

help:  ## list the targets
	@grep -E '^[a-z-]+:.*##' $(MAKEFILE_LIST) | sed 's/:.*##/\t/'

$(STAMP): pyproject.toml
	@command -v $(PYTHON) >/dev/null || { echo "error: $(PYTHON) not found (set PYTHON=...)" >&2; exit 1; }
	test -x $(PY) || $(PYTHON) -m venv $(VENV)
	$(PY) -m pip install --quiet --upgrade pip
	# torch is pinned (==2.13.0) in pyproject: the CPU build that installs offline here
	$(PY) -m pip install --quiet -e '.[notebooks,learning,test]'
	$(PY) -m ipykernel install --sys-prefix --name $(KERNEL) --display-name "Python (sfo_repro)" >/dev/null
	touch $(STAMP)

install: $(STAMP)  ## create .venv and install the package with all extras, register the kernel

test: install  ## run the test suite
	$(PY) -m pytest -q -p no:cacheprovider tests

reproduce: install  ## run every notebook headless at paper scale, write paper_figures/
	$(VENV)/bin/sfo-repro reproduce --out paper_figures

reproduce-quick: install  ## the same at smoke scale, into .cache/quick_figures
	$(VENV)/bin/sfo-repro reproduce --quick --out .cache/quick_figures

lab: install  ## open JupyterLab on notebooks/ with the project's kernel
	$(VENV)/bin/jupyter lab notebooks/

bench: install  ## speed and memory benchmark
	$(VENV)/bin/sfo-repro bench

clean-cache:  ## delete generated object sets and cached simulation runs
	rm -rf .cache
