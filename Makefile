# uavfuse — run `make help` for the targets.
SHELL := /bin/bash
VENV ?= .venv
PY := $(VENV)/bin/python
# The torch build to install first (scripts/setup-venv.sh): a local wheel where pip's find-links
# provide one, else the build for this machine's accelerator; or pick a CUDA index explicitly, e.g.
#   make setup TORCH_INDEX=https://download.pytorch.org/whl/cu126
TORCH_SPEC ?= torch==2.13.0
TORCH_INDEX ?=
PYTEST_ARGS ?=
EXP ?= default
ARGS ?=
MLFLOW_DB ?= $(CURDIR)/mlflow.db
UI_PORT ?= 5000

.DEFAULT_GOAL := help

.PHONY: help
help: ## Show this help
	@awk 'BEGIN {FS = ":.*## "} /^[a-zA-Z_-]+:.*## / {printf "  \033[36m%-10s\033[0m %s\n", $$1, $$2}' $(MAKEFILE_LIST)

$(VENV)/.installed: pyproject.toml scripts/setup-venv.sh
	VENV=$(VENV) TORCH_SPEC="$(TORCH_SPEC)" TORCH_INDEX="$(TORCH_INDEX)" scripts/setup-venv.sh
	touch $@

.PHONY: setup
setup: $(VENV)/.installed ## Create .venv and install uavfuse (editable) with dev extras

# Test files spread over TEST_WORKERS processes (pytest-xdist; a file's tests share one, so its module
# fixtures are built once), one torch thread each so the workers do not oversubscribe the cores.
TEST_WORKERS ?= auto

.PHONY: test
test: $(VENV)/.installed ## Run the test suite (unit, property and smoke tests), one file per worker process
	$(PY) -m compileall -q uavfuse tests  # every worker then reads bytecode, whatever PYTHONDONTWRITEBYTECODE says
	OMP_NUM_THREADS=1 $(PY) -m pytest -q -m "not benchmark" -n $(TEST_WORKERS) --dist loadfile $(PYTEST_ARGS)

.PHONY: run
run: $(VENV)/.installed ## The main job: the CPU demo study end to end (EXP=default; extra overrides in ARGS)
	$(VENV)/bin/uavfuse run experiment=$(EXP) $(ARGS)

LAUNCHER ?=
DRY ?=
SWEEP_ARGS = experiment=$(EXP) $(if $(LAUNCHER),hydra/launcher=$(LAUNCHER)) $(ARGS)
# Phase 1 pins the evaluation axes, so the seeds are the only swept axis: one training job per seed.
PIN_EVAL = eval.methods=[dms] eval.lambdas=[1.0] eval.encodings=[vacuous] eval.theta_cls=auto
comma := ,
# The same pins as one Hydra list for the dry run: 'plan.train_pins=["eval.methods=[dms]",...]'
PLAN_PINS = 'plan.train_pins=[$(subst " ","$(comma)",$(patsubst %,"%",$(PIN_EVAL)))]'

.PHONY: sweep
sweep: $(VENV)/.installed ## Sweep an experiment (EXP=paper LAUNCHER=snellius): train phase, evaluation jobs, report; DRY=1 prints the plan and GPU-hours, launches nothing
ifeq ($(DRY),1)
	$(VENV)/bin/uavfuse plan $(SWEEP_ARGS) $(PLAN_PINS)
else
	$(VENV)/bin/uavfuse train -m phase=train $(SWEEP_ARGS) $(foreach pin,$(PIN_EVAL),'$(pin)')
	$(VENV)/bin/uavfuse run -m phase=eval $(SWEEP_ARGS)
endif

.PHONY: report
report: $(VENV)/.installed ## Rebuild reports/<EXP>/ from MLflow, listing missing or failed runs
	$(VENV)/bin/uavfuse report experiment=$(EXP) $(ARGS)

.PHONY: ui
ui: $(VENV)/.installed ## Open the MLflow UI on 127.0.0.1 (port UI_PORT=5000) against the project's tracking database
	$(VENV)/bin/mlflow ui --backend-store-uri sqlite:///$(MLFLOW_DB) --host 127.0.0.1 --port $(UI_PORT)

.PHONY: lint
lint: $(VENV)/.installed ## Lint and format-check with ruff
	$(VENV)/bin/ruff check uavfuse tests benchmarks
	$(VENV)/bin/ruff format --check uavfuse tests benchmarks

.PHONY: bench
bench: $(VENV)/.installed ## Run the speed benchmarks (numbers, not pass/fail)
	$(PY) benchmarks/bench_metrics.py
	$(PY) benchmarks/bench_fusion.py
	$(PY) benchmarks/bench_train_step.py
	$(PY) benchmarks/bench_loader.py
	$(PY) benchmarks/bench_detect.py
	$(PY) benchmarks/bench_detect_startup.py
	$(PY) benchmarks/bench_tracker.py

.PHONY: gpu-check
gpu-check: $(VENV)/.installed ## On a CUDA machine: smoke study at the paper precision, 1-GPU DDP, records, paper-size bench (fps)
	$(PY) benchmarks/gpu_check.py $(ARGS)
