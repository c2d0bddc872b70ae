# synthstab: `make demo` runs the main job on the embedded sample; `make test` runs the tests.
SHELL := /bin/bash
VENV ?= .venv
PY := $(VENV)/bin/python
export DAGSTER_HOME ?= $(CURDIR)/.dagster_home
export SYNTHSTAB_DATA ?= $(CURDIR)/data
DAGSTER := $(VENV)/bin/dagster

.PHONY: setup demo test benchmark ui clean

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

ui: setup
	$(DAGSTER) dev -m pipeline.definitions -h 127.0.0.1 -p 3000

clean:
	rm -rf data .pytest_cache
