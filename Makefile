# The README's two commands: `make demo` and `make test`. Both set up .venv first.
PY      := .venv/bin/python
STAMP   := .venv/.soaprl-installed
export OMP_NUM_THREADS ?= 1
export OPENBLAS_NUM_THREADS ?= 1
export MKL_NUM_THREADS ?= 1
export NUMBA_CACHE_DIR ?= $(CURDIR)/.venv/numba-cache

.PHONY: setup demo test bench lint docs clean ci-services rerun

setup: $(STAMP)

# torch comes first and pinned to the CPU build on this machine's disk; stable-baselines3
# (the sb3 extra) would otherwise pull a multi-GB CUDA build.
$(STAMP): pyproject.toml
	test -x $(PY) || python3 -m venv .venv
	$(PY) -m pip install -q --upgrade pip
	$(PY) -m pip install -q "torch==2.13.0"
	$(PY) -m pip install -q -e ".[dev,ray,sb3,minari,docs,server,neural,mujoco]"
	touch $(STAMP)

demo: setup
	$(PY) -m soaprl demo --out runs/demo

# Every test has a time limit (pytest-timeout; TEST_TIMEOUT seconds, scaled by tests/conftest.py
# to the machine's load), so a hang fails naming the test. TESTS: what to run (default: all).
TEST_TIMEOUT ?= 300
TESTS ?= tests
test: setup
	$(PY) -m pytest -q -rfEs --durations=15 --timeout=$(TEST_TIMEOUT) $(TESTS); \
	  rc=$$?; if [ $$rc -eq 5 ]; then echo "no tests collected"; exit 0; fi; exit $$rc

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

# The whole set of cart-pole and visual-servo studies on the current engine, and everything the
# docs quote from them, into runs/rerun (12 min 54 s measured on 2 cores, README "Budget"):
# both paper studies with soaprl's variant curves, the fixed-budget REIRL variant, the REIRL eps sweeps and transfer, the plateau
# counts, the claims of 0.1.0, 0.2.0 and now, the cart-pole's robustness study (mistake rates,
# then B-Pref's teachers), then the 20-teacher study.
RERUN := runs/rerun
# One teaching folder per teacher seed: the figures with soaprl's variant curves and the others
# teach the very same sessions, in folders of their own.
BPREF = bpref-oracle,bpref-stochastic,bpref-myopic,bpref-skip,bpref-equal,bpref-mistake
TEACH_DIRS = $$(ls -d $(RERUN)/cartpole/teaching/cartpole-noisy-seed*-* | awk -F- '!seen[$$(NF-1)]++')
# The teacher-as-the-unit study (issue 26): 20 teachers, REIRL on the Boularias construction
# beside the paper's; its per-run data and recomputed tables go to cartpole-teachers-data
# (committed as docs/results/cartpole-teachers).
TEACHER_CONFIGS = $(sort $(wildcard src/soaprl/tasks/cartpole/configs/teachers/*.toml)) \
  src/soaprl/tasks/cartpole/configs/teachers/steady/cartpole-teachers-fig4b-steady.toml
rerun: setup
	mkdir -p $(RERUN)
	$(PY) -m soaprl reproduce cartpole --out $(RERUN)/cartpole
	$(PY) -m soaprl reproduce cartpole --out $(RERUN)/cartpole-reirl-fixed \
	  --config src/soaprl/tasks/cartpole/configs/reirl/cartpole-fig2-reirl-fixed.toml
	$(PY) -m soaprl reproduce visual-servo --out $(RERUN)/visual-servo
	$(PY) scripts/reirl_eps_sweep.py $(TEACH_DIRS) > $(RERUN)/reirl-eps-cartpole.md
	$(PY) scripts/reirl_eps_sweep.py $(TEACH_DIRS) --absorbing \
	  > $(RERUN)/reirl-eps-cartpole-absorbing.md
	$(PY) scripts/reirl_eps_sweep.py $(RERUN)/visual-servo/teaching/* > $(RERUN)/reirl-eps-visual-servo.md
	$(PY) scripts/reirl_transfer.py $(RERUN)/visual-servo/teaching/* --task-config visual-servo-paper \
	  > $(RERUN)/reirl-transfer-visual-servo.md
	$(PY) scripts/plateau_ties.py $$(ls -d $(RERUN)/cartpole/teaching/cartpole-noisy-seed0-* | head -1) \
	  > $(RERUN)/plateau-ties.md
	git show 637536f:docs/results/cartpole/summary.json > $(RERUN)/cartpole-0.1.0.json
	git show 8a11aa8:docs/results/cartpole/summary.json > $(RERUN)/cartpole-0.2.0.json
	$(PY) scripts/claims_table.py 0.1.0=$(RERUN)/cartpole-0.1.0.json 0.2.0=$(RERUN)/cartpole-0.2.0.json \
	  new=$(RERUN)/cartpole/summary.json > $(RERUN)/claims-table-cartpole.md
	$(PY) scripts/robustness_study.py --tasks cartpole --seeds 5 --episodes 1000 \
	  --conditions mistake-0,mistake-5,mistake-10,mistake-20 --out $(RERUN)/robustness
	for f in .json .md .png -rows.csv.gz -curves.npz; do \
	  cp $(RERUN)/robustness/cartpole/robustness$$f $(RERUN)/robustness/cartpole$$f; done
	$(PY) scripts/robustness_study.py --tasks cartpole --seeds 5 --episodes 1000 \
	  --conditions $(BPREF) --out $(RERUN)/robustness
	for f in .json .md .png -rows.csv.gz -curves.npz; do \
	  cp $(RERUN)/robustness/cartpole/robustness$$f $(RERUN)/robustness/cartpole-bpref$$f; done
	$(PY) -m soaprl reproduce cartpole --out $(RERUN)/cartpole-teachers $(foreach c,$(TEACHER_CONFIGS),--config $(c))
	$(PY) scripts/teacher_study.py export $(RERUN)/cartpole-teachers $(RERUN)/cartpole-teachers-data \
	  $(foreach c,$(TEACHER_CONFIGS),--config $(c))

clean:
	rm -rf .venv runs site dist
