"""The configuration: every environment variable the pipeline reads, read here and nowhere else.

The command line, the Dagster code location and its resources, the batch runner and the
training assets all take their configuration from :func:`current`. Each variable is
optional:

=============================  =====================================================================
variable                       meaning (default)
=============================  =====================================================================
``SYNTHSTAB_DATA``             the storage root (``<repo>/data``; :mod:`pipeline.core.layout`)
``SYNTHSTAB_REAL_VIDEOS``      the folder of real clips (unset: the embedded sample,
                               ``assets/sample``; :func:`pipeline.core.clips.default_video_folder`)
``SYNTHSTAB_PROFILE``          Silver's size profile, ``tiny`` / ``default`` / ``paper``
                               (``default``; :func:`pipeline.silver.datasets.active_profile`)
``SYNTHSTAB_SCHEDULE``         the training schedule for the profile's data, e.g. ``paper-cpu``
                               (the profile's own; :func:`pipeline.training.config.schedule_name`)
``SYNTHSTAB_EXECUTOR``         the Dagster executor, ``multiprocess`` / ``in_process`` / ``dask``
                               (``multiprocess``; :func:`pipeline.definitions.make_executor`)
``SYNTHSTAB_DASK_SCHEDULER``   a running Dask scheduler, ``tcp://host:8786`` (a local cluster)
``SYNTHSTAB_DASK_WORKERS``     workers of that local cluster (``2``)
``JOBS``                       worker processes of :mod:`pipeline.batch` (``2``)
=============================  =====================================================================

The values are kept as given (blank counts as unset); the module that uses one checks it
and reports a bad value in one line, so a wrong ``SYNTHSTAB_DASK_WORKERS`` never stops a
``stabilize``. The Dagster partitions are fixed when the definitions load, so a worker of
a distributed run needs the same values (docs/scale-out.md).
"""

from __future__ import annotations

import os
from collections.abc import Mapping
from dataclasses import dataclass
from pathlib import Path

#: The variables :class:`Settings` reads, in its fields' order.
VARIABLES = ("SYNTHSTAB_DATA", "SYNTHSTAB_REAL_VIDEOS", "SYNTHSTAB_PROFILE", "SYNTHSTAB_SCHEDULE",
             "SYNTHSTAB_EXECUTOR", "SYNTHSTAB_DASK_SCHEDULER", "SYNTHSTAB_DASK_WORKERS", "JOBS")


@dataclass(frozen=True)
class Settings:
    """The pipeline's configuration (see the module docstring for each variable).

    Attributes
    ----------
    data_root : ``SYNTHSTAB_DATA`` resolved, or None (the layout's default root).
    real_videos : ``SYNTHSTAB_REAL_VIDEOS`` resolved, or None (the embedded sample).
    profile : the Silver profile's name.
    schedule : the training schedule's name, or None (the profile's own).
    executor : the Dagster executor's name, lower case with ``_`` for ``-``.
    dask_scheduler : a Dask scheduler address, or None.
    dask_workers : the local Dask cluster's workers, as given.
    jobs : :mod:`pipeline.batch`'s worker processes, as given.
    """

    data_root: Path | None = None
    real_videos: Path | None = None
    profile: str = "default"
    schedule: str | None = None
    executor: str = "multiprocess"
    dask_scheduler: str | None = None
    dask_workers: str = "2"
    jobs: str = "2"

    @classmethod
    def from_environment(cls, env: Mapping[str, str] | None = None) -> "Settings":
        """The settings of ``env`` (default: this process's environment)."""
        env = os.environ if env is None else env
        data, videos, profile, schedule, executor, scheduler, workers, jobs = (
            (env.get(name) or "").strip() for name in VARIABLES)
        return cls(data_root=_folder(data), real_videos=_folder(videos), profile=profile or "default",
                   schedule=schedule or None, executor=(executor or "multiprocess").lower().replace("-", "_"),
                   dask_scheduler=scheduler or None, dask_workers=workers or "2", jobs=jobs or "2")


def _folder(value: str) -> Path | None:
    return Path(value).expanduser().resolve() if value else None


_cache: tuple[tuple[str | None, ...], Settings] | None = None


def current() -> Settings:
    """This process's settings. They are parsed once per set of values: each call only looks
    :data:`VARIABLES` up, so a changed environment (a test's ``monkeypatch.setenv``, a
    launcher that sets one) is seen, and an unchanged one returns the same object."""
    global _cache
    key = tuple(os.environ.get(name) for name in VARIABLES)
    if _cache is None or _cache[0] != key:
        _cache = (key, Settings.from_environment())
    return _cache[1]
