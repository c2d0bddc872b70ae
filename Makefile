# synthstab: `make demo` runs the main job on the embedded sample; `make test` runs the tests.
SHELL := /bin/bash
VENV ?= .venv
PY := $(VENV)/bin/python
export DAGSTER_HOME ?= $(CURDIR)/.dagster_home
export SYNTHSTAB_DATA ?= $(CURDIR)/data
DAGSTER := $(VENV)/bin/dagster

.PHONY: setup demo test benchmark affine-benchmark render-benchmark synthetic train ship-weights ui clean

setup:
	@./scripts/bootstrap.sh

# The main job on the embedded default: the synthetic sample clip, every classical method,
# vid.stab, and the metric tables (materialized through Dagster, persisted in DAGSTER_HOME).
demo: setup
	SYNTHSTAB_REAL_VIDEOS=$(CURDIR)/assets/sample ./scripts/materialize_real.sh

test: setup
	$(PY) -m pytest

benchmark: setup
	$(VENV)/bin/synthstab benchmark --markdown

affine-benchmark: setup
	$(VENV)/bin/synthstab affine-benchmark

render-benchmark: setup
	$(VENV)/bin/synthstab render-benchmark

# Silver datasets of SYNTHSTAB_PROFILE (default: default) through Dagster, then f_tr and f_rs.
synthetic: setup
	./scripts/materialize_synthetic.sh vsnc35 adverse_test

train: setup
	OMP_NUM_THREADS=1 $(DAGSTER) asset materialize -m pipeline.definitions --select f_tr,f_rs

# Copy the trained default-profile checkpoints (without optimizer state) into assets/models.
ship-weights: setup
	$(PY) -c "from pipeline.training import export_weights as e; [e(f'$(SYNTHSTAB_DATA)/models/default/{h}.pt', f'assets/models/{h}.pt') for h in ('f_tr', 'f_rs')]"

ui: setup
	$(DAGSTER) dev -m pipeline.definitions -h 127.0.0.1 -p 3000

clean:
	rm -rf data .pytest_cache
