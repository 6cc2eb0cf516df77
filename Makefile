# sfo_repro: every target installs what it needs into .venv first (idempotent).
PYTHON ?= python3.11
VENV   := .venv
PY     := $(VENV)/bin/python
STAMP  := $(VENV)/.installed
KERNEL := sfo_repro
# extra arguments: `make lab LAB_ARGS=--no-browser`, `make bench BENCH_ARGS="--trials 1"`
LAB_ARGS   ?=
BENCH_ARGS ?=
# JupyterLab refuses to start as root (containers, CI machines) unless told
LAB_ROOT   := $(shell [ "$$(id -u)" = 0 ] && echo --allow-root)
# the tests whose results come out of the simulator or the planner kernels (test-portable)
SIM_TESTS  ?= tests/test_sim_world.py tests/test_sim_outcome.py tests/test_sim_coding.py tests/test_planner.py \
              tests/test_suction_kernel.py tests/test_jaw_kernel.py tests/test_cem_kernel.py tests/test_policies.py \
              tests/test_runner.py tests/test_cache_persistence.py tests/test_perception.py tests/test_egad.py \
              tests/test_conformance.py tests/test_jaw_sampler.py tests/test_ceiling.py tests/test_learned.py \
              tests/test_learned_runs.py

.PHONY: install test test-portable reproduce statistics reproduce-quick lab bench crosscheck clean-cache help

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

# Another CPU takes other SIMD paths in numpy and numba. This runs the simulation-dependent tests with
# every SIMD target numpy dispatches to on this CPU switched off (so numpy computes as a baseline
# x86-64-v2 CPU would) and numba compiling for a generic CPU: a test that pins a value computed on
# one CPU fails here instead of on someone else's machine.
test-portable: install  ## the simulation-dependent tests again, computing as another CPU would
	NPY_DISABLE_CPU_FEATURES="$$($(PY) -m sfo_repro.portable)" NUMBA_CPU_NAME=generic \
	NUMBA_CACHE_DIR="$(CURDIR)/.cache/numba-generic" \
	$(PY) -m pytest -q -p no:cacheprovider $(SIM_TESTS)

reproduce: install  ## run every notebook headless at paper scale, write paper_figures/
	$(VENV)/bin/sfo-repro reproduce --out paper_figures

statistics: install  ## every notebook with its runs from paper_figures/heap_results.parquet: no trial simulated
	$(VENV)/bin/sfo-repro reproduce --from-results --out paper_figures

reproduce-quick: install  ## the same at smoke scale, into .cache/quick_figures
	$(VENV)/bin/sfo-repro reproduce --quick --out .cache/quick_figures

crosscheck: install  ## a reduced Table II on this machine, compared with the committed one
	$(VENV)/bin/sfo-repro crosscheck --trials 50 --out .cache/crosscheck-$$(date +%Y%m%d-%H%M%S)

lab: install  ## open JupyterLab on notebooks/ with the project's kernel
	$(VENV)/bin/jupyter lab $(LAB_ROOT) $(LAB_ARGS) notebooks/

bench: install  ## speed and memory benchmark
	$(VENV)/bin/sfo-repro bench $(BENCH_ARGS)

clean-cache:  ## delete generated object sets and cached simulation runs
	rm -rf .cache
