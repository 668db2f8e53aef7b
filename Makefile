# Entry points (see README): `make demo` (the shipped policy), `make demo-train` and `make test`.
# Both create .venv on first use and reinstall only when setup.cfg changes.
PYTHON ?= python3
VENV := .venv
PY := $(VENV)/bin/python
STAMP := $(VENV)/.installed
# The official Go2 model for the comparison tests; they skip when it is absent.
MENAGERIE_ROOT ?= $(abspath ../shared/menagerie)
export MENAGERIE_ROOT
export MUJOCO_GL ?= egl

# The shipped policy that `make demo` evaluates and films.
DEMO_MODEL ?= models/dppo_adaptive
# The demo's evaluation: 48 episodes per velocity and randomization condition (a comparison's default is 1000).
# `make tables`: Tables II-IV with a row for every method shipped in models/ (PPO, DPPO_neutral, DPPO_averse,
# DPPO_adaptive, as far as they ship), 48 episodes per velocity unless TABLES_ARGS says otherwise.
SHIPPED_METHODS := PPO=models/ppo DPPO_neutral=models/dppo_neutral DPPO_averse=models/dppo_averse \
	DPPO_adaptive=models/dppo_adaptive
TABLES_ARGS ?=
# Options passed on to the demos' scripts, e.g. `make demo-train DEMO_TRAIN_ARGS="--timesteps 500000"`.
DEMO_EVALUATE_ARGS ?=
DEMO_VIDEO_ARGS ?=
DEMO_TRAIN_ARGS ?=

.PHONY: demo demo-train tables test lint install clean

$(STAMP): setup.cfg pyproject.toml
	test -x $(PY) || $(PYTHON) -m venv $(VENV)
	$(PY) -m pip install --quiet --upgrade pip
	# torch first: 2.13.0 is the CPU build on this disk; any other request pulls CUDA.
	$(PY) -m pip install --quiet torch==2.13.0
	# cluster (Ray) too: the tests run scripts/grid.py's default path, the grid as Ray tasks, on a local Ray;
	# rsl_rl: the peer trainer's adapter is tested; gpu: the MuJoCo Warp backend is tested on Warp's CPU device
	# (its kernels compile in under a minute on 2 cores, then come from ~/.cache/warp).
	$(PY) -m pip install --quiet -e ".[dev,experiments,video,menagerie,rsl_rl,cluster,gpu]"
	touch $(STAMP)

install: $(STAMP)

demo: $(STAMP)
	$(PY) scripts/evaluate.py --model DPPO_adaptive=$(DEMO_MODEL) --n-envs 48 --out results/demo $(DEMO_EVALUATE_ARGS)
	$(PY) scripts/record_video.py --model $(DEMO_MODEL) --out videos/demo.mp4 $(DEMO_VIDEO_ARGS)

tables: $(STAMP)
	$(PY) scripts/evaluate.py --n-envs 48 --out results/shipped $(TABLES_ARGS) \
		$(foreach method,$(SHIPPED_METHODS),$(if $(wildcard $(lastword $(subst =, ,$(method)))),--model $(method)))

demo-train: $(STAMP)
	$(PY) scripts/demo.py $(DEMO_TRAIN_ARGS)

# Two pytest-xdist workers, one test file each at a time (--dist loadfile: a file's module fixtures are built once,
# and the README workflow's steps run in order); conftest.py starts the longest files first. TEST_WORKERS=0 runs
# the suite in one process.
TEST_WORKERS ?= 2
test: $(STAMP)
	$(PY) -m pytest -q -n $(TEST_WORKERS) --dist loadfile tests

# ruff, configured in pyproject.toml (SB3's line length); CI runs it before the tests.
lint: $(STAMP)
	$(PY) -m ruff check .
	$(PY) -m ruff format --check .

clean:
	rm -rf $(VENV) runs logs videos results
