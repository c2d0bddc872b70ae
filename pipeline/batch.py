"""Materialize the per-video Silver assets of many partitions in a few long-lived processes.

``dagster asset materialize --partition KEY`` pays for a fresh Python process per video:
importing Dagster, torch and this code location costs about 6 CPU seconds, as much as
rendering 80 frames, and the paper profile has 140 videos. Here ``jobs`` worker processes
each import the code location once and then run one Dagster run per partition
(``execute_in_process`` of the asset job, against the same ``DagsterInstance`` as the CLI:
the runs, materializations and checks appear in the UI as usual). Workers take the next
video when they finish one, so the slow (sunny, shadowed) videos do not hold up the rest.

Usage (``scripts/materialize_synthetic.sh`` calls it)::

    python -m pipeline.batch [--jobs 2] KEY [KEY ...]
    python -m pipeline.batch --every 10   # every 10th video: a timing subset

With ``--every`` the last line projects the wall time of the whole profile from the subset's
(in proportion to frames; the subset's tail, one worker finishing alone, is counted in full).

A failed partition does not stop the others; the exit status is 1 if any failed, and each
failure is reported in one line.
"""

from __future__ import annotations

import argparse
import multiprocessing as mp
import sys
import time
from collections.abc import Sequence

from pipeline.core import settings

#: The per-video chain, in dependency order (one Dagster run per partition covers all of it).
VIDEO_ASSETS = ("scene_recipes", "rendered_videos", "gt_xml", "gt_motion", "flow_cache_synthetic")
#: Videos per worker process before it is replaced (bounds any growth of a long process).
VIDEOS_PER_WORKER = 40

_job = None
_instance = None
_selection = None


def _start_worker(asset_names: Sequence[str]) -> None:
    """Import the code location once per worker process."""
    global _job, _instance, _selection
    import dagster as dg

    from pipeline.definitions import defs

    _job = defs.resolve_implicit_global_asset_job_def()
    _instance = dg.DagsterInstance.get()
    _selection = [dg.AssetKey(name) for name in asset_names]


def _quiet_run_config() -> dict:
    # warnings and errors only: the main process prints one line per video
    return {"loggers": {"console": {"config": {"log_level": "WARNING"}}}}


def _materialize(key: str) -> tuple[str, bool, float, str]:
    """One Dagster run of :data:`VIDEO_ASSETS` for partition ``key``: (key, ok, seconds, error)."""
    t0 = time.perf_counter()
    try:
        result = _job.execute_in_process(partition_key=key, instance=_instance, asset_selection=_selection,
                                         run_config=_quiet_run_config(), raise_on_error=False,
                                         tags={"synthstab/batch": "materialize_synthetic"})
    except Exception as err:  # noqa: BLE001  (reported per video; the other videos go on)
        return key, False, time.perf_counter() - t0, f"{type(err).__name__}: {err}"
    error = ""
    if not result.success:
        failures = [e for e in result.all_events if e.is_step_failure]
        error = failures[0].message if failures else "run failed"
    return key, result.success, time.perf_counter() - t0, " ".join(str(error).split())[:300]


def materialize_videos(keys: Sequence[str], *, jobs: int = 2, asset_names: Sequence[str] = VIDEO_ASSETS,
                       out=None) -> list[str]:
    """Run the per-video assets of every key in ``jobs`` worker processes; the failed keys.
    Progress goes to ``out`` (default: standard error), one line per video."""
    out = sys.stderr if out is None else out
    keys = list(keys)
    if not keys:
        return []
    jobs = max(1, min(int(jobs), len(keys)))
    failed: list[str] = []
    t0 = time.perf_counter()
    # spawn: a worker must not inherit another process's EGL or Dagster state
    ctx = mp.get_context("spawn")
    with ctx.Pool(jobs, initializer=_start_worker, initargs=(tuple(asset_names),),
                  maxtasksperchild=VIDEOS_PER_WORKER) as pool:
        for done, (key, ok, seconds, error) in enumerate(pool.imap_unordered(_materialize, keys), 1):
            elapsed = time.perf_counter() - t0
            eta = elapsed / done * (len(keys) - done)
            status = "ok" if ok else f"FAILED: {error}"
            print(f"[{done}/{len(keys)}] {key} {seconds:.0f} s {status} "
                  f"(elapsed {elapsed / 60:.1f} min, about {eta / 60:.1f} min left)", file=out, flush=True)
            if not ok:
                failed.append(key)
        pool.close()  # let the workers exit on their own (terminate would interrupt their atexit)
        pool.join()
    return failed


def main(argv: Sequence[str] | None = None) -> int:
    parser = argparse.ArgumentParser(prog="python -m pipeline.batch", description=__doc__.split("\n")[0])
    parser.add_argument("keys", nargs="*", help="video partition keys (e.g. vsnc35-000)")
    parser.add_argument("--every", type=int, metavar="N",
                        help="instead of KEYS: every N-th video of the profile, and a projection of the whole")
    parser.add_argument("--jobs", type=int, default=None, help="worker processes (default: $JOBS or 2)")
    args = parser.parse_args(argv)
    if args.jobs is None:
        try:
            args.jobs = int(settings.current().jobs)
        except ValueError:
            parser.error(f"JOBS must be a whole number, got {settings.current().jobs!r}")
    if args.jobs < 1:
        parser.error("--jobs must be at least 1")
    from pipeline.silver import datasets

    profile_keys = datasets.all_keys()
    if args.every is not None:
        if args.every < 1 or args.keys:
            parser.error("--every takes a positive N and no KEYS")
        args.keys = profile_keys[::args.every]
    known = set(profile_keys)
    unknown = [k for k in args.keys if k not in known]
    if unknown:
        print(f"synthstab: not a video of the {datasets.active_profile().name!r} profile: {' '.join(unknown[:5])}",
              file=sys.stderr)
        return 2
    t0 = time.perf_counter()
    failed = materialize_videos(args.keys, jobs=args.jobs)
    if args.every is not None and args.keys:
        frames = lambda keys: sum(datasets.recipe_for(k).n_frames for k in keys)  # noqa: E731
        share = frames(args.keys) / frames(profile_keys)
        wall = time.perf_counter() - t0
        print(f"{len(args.keys)} of {len(profile_keys)} videos ({100 * share:.1f} % of the frames) in "
              f"{wall / 60:.1f} min with {args.jobs} workers: the whole {datasets.active_profile().name!r} "
              f"profile projects to {wall / share / 60:.0f} min")
    if failed:
        print(f"synthstab: {len(failed)} of {len(args.keys)} videos failed: {' '.join(failed)}", file=sys.stderr)
        return 1
    return 0


if __name__ == "__main__":
    sys.exit(main())
