"""The Dagster code location: ``dagster asset materialize -m pipeline.definitions ...``.

The executor is chosen by the configuration (:mod:`pipeline.core.settings`, from the
environment) when the definitions load, so the same module runs on one machine or on a
Dask cluster:

- ``SYNTHSTAB_EXECUTOR`` unset or ``multiprocess``: Dagster's default (multiprocess for
  runs launched from the CLI / UI, in-process for ``materialize`` in tests);
  ``in_process``: one process.
- ``SYNTHSTAB_EXECUTOR=dask``: Dask (:mod:`pipeline.defs.common.dask_executor`, dagster-dask
  with per-run task keys so concurrent runs of one job do not collide).
  ``SYNTHSTAB_DASK_SCHEDULER`` (e.g. ``tcp://10.0.0.5:8786``) names an existing scheduler;
  without it a local cluster of ``SYNTHSTAB_DASK_WORKERS`` (default 2) single-threaded
  worker processes is started for the run. Each step runs in a worker, which re-imports
  this module, so the workers need the same environment (``SYNTHSTAB_DATA`` on shared
  storage, ``DAGSTER_HOME``, ``SYNTHSTAB_PROFILE``, ``SYNTHSTAB_REAL_VIDEOS``).
"""

from __future__ import annotations

from collections.abc import Mapping
from pathlib import Path

import dagster as dg

from pipeline.core import settings
from pipeline.core.errors import SynthstabError
from pipeline.defs.common.resources import StorageRoot
from pipeline.defs.evaluation.assets import build_evaluation_assets
from pipeline.defs.learning.assets import build_learning_assets, build_learning_checks
from pipeline.defs.real.assets import build_real_assets
from pipeline.defs.reports.assets import build_report_assets
from pipeline.defs.synthetic.assets import build_synthetic_assets
from pipeline.defs.synthetic.rolling_shutter import build_rolling_shutter_assets
from pipeline.silver import datasets

EXECUTOR_ENV = "SYNTHSTAB_EXECUTOR"
WORKERS_ENV = "SYNTHSTAB_DASK_WORKERS"
EXECUTORS = ("multiprocess", "in_process", "dask")


def make_executor(name: str | None = None, *, scheduler: str | None = None,
                  n_workers: int | None = None, env: Mapping[str, str] | None = None) -> dg.ExecutorDefinition | None:
    """The executor named by the arguments or, where they are ``None``, the configuration.

    Parameters
    ----------
    name : ``"multiprocess"`` (default), ``"in_process"`` or ``"dask"``.
    scheduler : Dask scheduler address (``tcp://host:8786``); ``None`` starts a local cluster.
    n_workers : workers of that local cluster.
    env : environment variables to read unset arguments from (default: this process's
        settings, :func:`pipeline.core.settings.current`).

    Returns
    -------
    ExecutorDefinition, or ``None`` for Dagster's default (multiprocess / in-process).
    """
    config = settings.current() if env is None else settings.Settings.from_environment(env)
    name = (name or config.executor).strip().lower().replace("-", "_")
    if name == "multiprocess":
        return None
    if name == "in_process":
        return dg.in_process_executor
    if name != "dask":
        raise SynthstabError(f"{EXECUTOR_ENV}={name!r} is not an executor; choose one of {', '.join(EXECUTORS)}")
    try:
        import dagster_dask  # noqa: F401  (the workers run its step function)
    except ImportError:  # an optional extra on a machine that only runs locally
        raise SynthstabError("the dask executor needs dagster-dask: pip install dagster-dask") from None
    from pipeline.defs.common.dask_executor import dask_executor

    scheduler = scheduler or config.dask_scheduler
    raw = n_workers if n_workers is not None else config.dask_workers
    try:
        workers = int(raw)
    except ValueError:
        raise SynthstabError(f"{WORKERS_ENV} must be a whole number, got {raw!r}") from None
    config = {"n_workers": max(1, workers), **({"scheduler": scheduler} if scheduler else {})}
    return dask_executor.configured(config, name="dask")


def build_definitions(*, video_folder: str | Path | None = None, storage_root: str | Path | None = None,
                      profile: str | None = None, executor: str | None = None) -> dg.Definitions:
    """All assets, checks and resources; arguments override the environment (used by tests)."""
    synthetic_profile = datasets.PROFILES[profile] if profile else None
    return dg.Definitions(
        assets=[*build_real_assets(video_folder, synthetic_profile), *build_synthetic_assets(synthetic_profile),
                *build_rolling_shutter_assets(synthetic_profile),
                *build_learning_assets(synthetic_profile), *build_evaluation_assets(synthetic_profile),
                *build_report_assets(video_folder, synthetic_profile)],
        asset_checks=build_learning_checks(synthetic_profile),
        resources={"storage": StorageRoot(root=str(storage_root) if storage_root else "")},
        executor=make_executor(executor),
    )


defs = build_definitions()
