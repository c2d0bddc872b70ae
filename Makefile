# synthstab: `make demo` runs the main job on the embedded sample; `make test` runs the tests.
# Configuration comes from the environment (pipeline/core/settings.py): SYNTHSTAB_DATA (the storage
# root, default ./data), SYNTHSTAB_REAL_VIDEOS (a folder of real clips; unset: the embedded sample,
# assets/sample), SYNTHSTAB_PROFILE (tiny / default / paper), SYNTHSTAB_SCHEDULE (training schedule).
# The real-clip targets (benchmark, affine-benchmark, evaluate's report, scripts/materialize_real.sh)
# read SYNTHSTAB_REAL_VIDEOS, e.g. `SYNTHSTAB_REAL_VIDEOS=/path/to/clips make benchmark`.
SHELL := /bin/bash
VENV ?= .venv
PY := $(VENV)/bin/python
export DAGSTER_HOME ?= $(CURDIR)/.dagster_home
export SYNTHSTAB_DATA ?= $(CURDIR)/data
DAGSTER := $(VENV)/bin/dagster
comma := ,

.PHONY: evaluate setup demo test benchmark affine-benchmark render-benchmark synthetic train ship-weights ui report clean

setup:
	@./scripts/bootstrap.sh

# The main job on the embedded default: the sample clips stabilized by every evaluated method
# (ours, the paper's ablations, classical, L1, vid.stab) with a Rerun recording each, the metric
# tables, and the report HTML (materialized through Dagster, persisted in DAGSTER_HOME).
demo: setup
	SYNTHSTAB_REAL_VIDEOS=$(CURDIR)/assets/sample ./scripts/materialize_real.sh
	SYNTHSTAB_REAL_VIDEOS=$(CURDIR)/assets/sample $(DAGSTER) asset materialize -m pipeline.definitions --select report
	@$(PY) -c "from pipeline.core.layout import Layout; print('report:', Layout.at().report_html)"

test: setup
	$(PY) -m pytest

benchmark: setup
	$(VENV)/bin/synthstab benchmark --markdown

affine-benchmark: setup
	$(VENV)/bin/synthstab affine-benchmark

render-benchmark: setup
	$(VENV)/bin/synthstab render-benchmark

# Silver datasets of SYNTHSTAB_PROFILE (default: default) through Dagster, then the networks.
# MODELS: which checkpoints `make train` / `make ship-weights` handle (default: every checkpoint
# of the method catalogue, pipeline/core/catalogue.py; evaluated when a recipe runs, after setup).
MODELS ?= $(shell $(PY) -m pipeline.core.catalogue checkpoints)
synthetic: setup
	./scripts/materialize_synthetic.sh vsnc35 vsac65 adverse_test

train: setup
	OMP_NUM_THREADS=2 $(DAGSTER) asset materialize -m pipeline.definitions --select $(MODELS)

# Copy the trained default-profile checkpoints (without optimizer state) into assets/models,
# with FlowFitNet's numpy export (f_fit.npz: what the default estimator loads).
ship-weights: setup
	$(PY) -m pipeline.estimation.checkpoints ship default $(MODELS)

# Every evaluated method on the held-out synthetic videos, the affine accuracy (Table 5) and the report
# (after `make synthetic`, or at least scripts/materialize_synthetic.sh adverse_test).
evaluate: setup
	./scripts/materialize_evaluation.sh

ui: setup
	$(DAGSTER) dev -m pipeline.definitions -h 127.0.0.1 -p 3000

# The report (paper Tables 1-5 beside ours, the shake-vs-crop curve, trajectory plots) from
# whatever the other assets left under SYNTHSTAB_DATA: notebooks/report.py run by papermill
# -> data/reports/report.html.
# `make report AFFINE=1` first recomputes Table 5 (affine_accuracy; minutes on a CPU).
report: setup
	$(DAGSTER) asset materialize -m pipeline.definitions --select $(if $(AFFINE),affine_accuracy$(comma))report

clean:
	rm -rf data .pytest_cache
