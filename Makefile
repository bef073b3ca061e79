# The README's two commands: `make demo` and `make test`. Both set up .venv first.
PY      := .venv/bin/python
STAMP   := .venv/.soaprl-installed
export OMP_NUM_THREADS ?= 1
export OPENBLAS_NUM_THREADS ?= 1
export MKL_NUM_THREADS ?= 1
export NUMBA_CACHE_DIR ?= $(CURDIR)/.venv/numba-cache

.PHONY: setup demo test bench lint docs clean ci-services

setup: $(STAMP)

# torch comes first and pinned to the CPU build on this machine's disk; stable-baselines3
# (the sb3 extra) would otherwise pull a multi-GB CUDA build.
$(STAMP): pyproject.toml
	test -x $(PY) || python3 -m venv .venv
	$(PY) -m pip install -q --upgrade pip
	$(PY) -m pip install -q "torch==2.13.0"
	$(PY) -m pip install -q -e ".[dev,ray,sb3,minari,docs,server]"
	touch $(STAMP)

demo: setup
	$(PY) -m soaprl demo --out runs/demo

test: setup
	$(PY) -m pytest -q --durations=15 tests; rc=$$?; if [ $$rc -eq 5 ]; then echo "no tests collected"; exit 0; fi; exit $$rc

# Chromium, chromium-driver and PostgreSQL for the study-server tests (apt; only what is missing).
ci-services:
	bash scripts/ci_services.sh

bench: setup
	$(PY) benchmarks/rollout_throughput.py

lint: setup
	.venv/bin/ruff check src tests benchmarks examples scripts

# The documentation site, into site/; --strict: a broken link or reference fails the build.
docs: setup
	NO_MKDOCS_2_WARNING=1 $(PY) -m mkdocs build --strict -d site

clean:
	rm -rf .venv runs site dist
