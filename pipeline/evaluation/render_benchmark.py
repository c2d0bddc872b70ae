"""Rendering benchmark: frames per second per condition and size, and the projected wall time
of the whole ``paper`` profile (VSNC35 + VSAC65 + the 40 test videos: renders, ground truth
and flow caches) with the parallelism a real run uses. Run with ``synthstab render-benchmark``.

It times Silver (:mod:`pipeline.silver`) and the flow caches of training
(:mod:`pipeline.training`), so it lives above both, with the other benchmarks.

Projection. For each condition one short video of the paper profile's size and complexity
goes through every per-partition step the assets run (``rendered_videos``: world build,
render, weather, H.264, depth and camera files; ``gt_xml``: Algorithm 1 and the XML;
``gt_motion``; ``flow_cache_synthetic``: decode and both flow caches). Each step's time is
split into a per-video part (the world build, measured on its own) and a per-frame part.
Each condition runs at ``n`` and ``2n`` frames: the difference gives the per-frame time, the
rest (world builds, shader compilation, encoder start, file writes) the per-video time. The
paper set's videos and frames per condition come from its recipes, so the single-process
total is arithmetic on measured rates. Then ``jobs`` warmed-up processes run the same videos
side by side (as the multiprocess or Dask executor runs partitions; one EGL context each)
and their measured speed-up over one process divides that total. Not included: the
executor's own per-step start-up (Dagster's multiprocess executor starts a process per
step; Dask workers persist).

CPU projection. On a machine that other jobs load, wall times (and the speed-up of
``jobs`` processes) say as much about those jobs as about the pipeline. Every step is
therefore also timed in CPU seconds of its process (all threads: llvmpipe's rasteriser
threads and x264's count), fitted the same way, and the processes side by side report
theirs too: their CPU seconds over the one-process CPU seconds of the same videos is the
overhead of running side by side (shared caches and memory). The second projection, "with
the cores free", is the one-process CPU total times that overhead over ``jobs``: the wall
time of ``jobs`` processes that each get a whole core.
"""

from __future__ import annotations

import multiprocessing as mp
import os
import shutil
import tempfile
import time
from dataclasses import replace
from pathlib import Path

from pipeline.core.conditions import CONDITIONS
from pipeline.silver.recipe import sample_recipe

SIZES = ((256, 256), (640, 360))
PAPER_DATASETS = ("vsnc35", "vsac65", "adverse_test")


def time_video(condition: str, width: int, height: int, *, n_frames: int = 24, seed: int = 7) -> dict:
    """Seconds for world build, render + weather per frame, and Algorithm 1 per frame."""
    from pipeline.silver import ground_truth
    from pipeline.silver.camera import camera_trajectory
    from pipeline.silver.city.sky import sun_shadows
    from pipeline.silver.render import Renderer
    from pipeline.silver.scene import build_world
    from pipeline.silver.weather import make_weather

    recipe = sample_recipe(seed, condition=condition, n_frames=n_frames, width=width, height=height)
    t0 = time.perf_counter()
    world = build_world(recipe)
    track = camera_trajectory(recipe, world.route)
    weather = make_weather(recipe, track.K)
    build = time.perf_counter() - t0
    shadows = sun_shadows(recipe)
    depths = []
    with Renderer(world, track.K, width, height, shadows=shadows) as renderer:
        renderer.render(track.poses[0], 0.0)  # warm-up: shader compilation
        t0, c0 = time.perf_counter(), time.process_time()
        for pose, t in zip(track.poses, track.times):
            bgr, depth = renderer.render(pose, float(t))
            weather.apply(bgr, depth, pose, float(t))
            depths.append(depth)
        render = (time.perf_counter() - t0) / n_frames
        render_cpu = (time.process_time() - c0) / n_frames
    t0 = time.perf_counter()
    ground_truth.track_hypothetical_objects(world.static_mesh(), track.poses, track.K, width, height, depths,
                                            fps=recipe.fps, seed=recipe.seed)
    gt = (time.perf_counter() - t0) / n_frames
    return {"condition": condition, "size": f"{width}x{height}", "build_s": build, "fps": 1.0 / render,
            "cpu_ms_per_frame": render_cpu * 1000, "gt_ms_per_frame": gt * 1000, "weather": recipe.weather,
            "shadows": shadows}


def paper_frames() -> dict[str, tuple[int, int]]:
    """``condition -> (videos, frames)`` of the whole ``paper`` profile, from its recipes."""
    from pipeline.silver import datasets

    profile = datasets.PROFILES["paper"]
    out: dict[str, list[int]] = {}
    for dataset in PAPER_DATASETS:
        for key in datasets.dataset_keys(dataset, profile):
            recipe = datasets.recipe_for(key, profile)
            videos, frames = out.setdefault(recipe.condition, [0, 0])
            out[recipe.condition] = [videos + 1, frames + recipe.n_frames]
    return {c: (v, f) for c, (v, f) in out.items()}


def _paper_key(condition: str) -> str:
    """A paper-profile training key of that condition (its recipe: size, complexity, seed)."""
    from pipeline.silver import datasets

    for dataset in ("vsnc35", "vsac65"):
        conditions = datasets.DATASET_CONDITIONS[dataset]
        if condition in conditions:
            return datasets.video_key(dataset, conditions.index(condition))
    raise ValueError(f"no paper dataset has condition {condition!r}")


def time_pipeline_video(condition: str, *, n_frames: int = 24, workdir: str | os.PathLike | None = None) -> dict:
    """One short paper-profile video of ``condition`` through every per-partition step.

    Returns seconds per step (``steps_s``), their sum and the world build on its own."""
    from pipeline import training
    from pipeline.core.layout import SyntheticVideo
    from pipeline.silver import datasets, generate
    from pipeline.silver.scene import build_world

    profile = replace(datasets.PROFILES["paper"], n_frames=n_frames, frame_jitter=0)
    recipe = datasets.recipe_for(_paper_key(condition), profile)
    folder = Path(tempfile.mkdtemp(prefix=f"render-benchmark-{condition}-", dir=workdir))
    files = SyntheticVideo(folder)
    steps: dict[str, float] = {}
    cpu: dict[str, float] = {}

    class step:  # wall and CPU seconds (all of the process's threads) of one step
        def __init__(self, name):
            self.name = name

        def __enter__(self):
            self.t0, self.c0 = time.perf_counter(), time.process_time()

        def __exit__(self, *exc):
            steps[self.name] = time.perf_counter() - self.t0
            cpu[self.name] = time.process_time() - self.c0

    try:
        t0 = time.perf_counter()
        build_world(recipe)
        build = time.perf_counter() - t0
        with step("render"):
            generate.render_video(recipe, folder)
        with step("ground_truth"):
            generate.write_gt_xml(recipe, folder, files.xml)
            gt = generate.compute_gt_motion(recipe, folder, files.xml)
        with step("flow_caches"):
            frames = generate.first_frames(files.frames, recipe.n_frames)
            training.build_flow_cache(frames, gt["params"], files.flow_cache())
            training.build_flow_cache(frames, gt["params"], files.flow_cache(full_frame=True), flowfit=True)
    finally:
        shutil.rmtree(folder, ignore_errors=True)
    return {"condition": condition, "frames": recipe.n_frames, "build_s": build, "steps_s": steps,
            "total_s": sum(steps.values()), "cpu_steps_s": cpu, "cpu_total_s": sum(cpu.values())}


def _warm_worker() -> None:
    """Pool initializer: import what a step imports, so the timing is the work itself."""
    from pipeline import training  # noqa: F401
    from pipeline.silver import generate, ground_truth, render, scene  # noqa: F401


def _pipeline_worker(args: tuple[str, int]) -> tuple[float, float]:
    condition, n_frames = args
    r = time_pipeline_video(condition, n_frames=n_frames)
    return r["total_s"], r["cpu_total_s"]


def parallel_speedup(work: list[tuple[str, int]], serial_s: float, *, jobs: int,
                     serial_cpu_s: float | None = None) -> dict:
    """Run the ``work`` videos ``jobs`` at a time in separate warmed-up processes (spawned:
    one EGL context each); speed-up = their one-process time / wall time; CPU overhead =
    the processes' CPU seconds / ``serial_cpu_s`` (the same videos in one process)."""
    ctx = mp.get_context("spawn")
    with ctx.Pool(processes=jobs, initializer=_warm_worker) as pool:
        pool.map(time.sleep, [0.5] * jobs, chunksize=1)  # all workers up and imported
        t0 = time.perf_counter()
        results = pool.map(_pipeline_worker, work, chunksize=1)
        wall = time.perf_counter() - t0
    cpu = sum(c for _, c in results)
    return {"jobs": jobs, "wall_s": wall, "serial_s": serial_s, "speedup": serial_s / wall if wall > 0 else 1.0,
            "cpu_s": cpu, "cpu_overhead": cpu / serial_cpu_s if serial_cpu_s else 1.0}


def fit_rates(short: dict, long: dict, *, total: str = "total_s", steps: str = "steps_s") -> dict:
    """Per-frame and per-video seconds from the same condition at two lengths (``total`` /
    ``steps``: the wall-time keys, or ``cpu_total_s`` / ``cpu_steps_s`` for CPU seconds)."""
    dn = long["frames"] - short["frames"]
    per_frame = max(long[total] - short[total], 0.0) / dn
    per_step = {k: max(long[steps][k] - short[steps][k], 0.0) / dn for k in long[steps]}
    return {"condition": long["condition"], "per_frame_s": per_frame, "step_per_frame_s": per_step,
            "per_video_s": max(short[total] - short["frames"] * per_frame, 0.0)}


def project_paper(rows: dict[str, dict], speedup: float, counts: dict[str, tuple[int, int]] | None = None) -> dict:
    """Single-process seconds and the projected wall time of the whole paper profile."""
    counts = counts or paper_frames()
    per_condition = {c: v * rows[c]["per_video_s"] + f * rows[c]["per_frame_s"] for c, (v, f) in counts.items()}
    single = sum(per_condition.values())
    return {"per_condition_s": per_condition, "single_s": single, "wall_s": single / max(speedup, 1e-9),
            "videos": sum(v for v, _ in counts.values()), "frames": sum(f for _, f in counts.values())}


def run(*, n_frames: int = 24, jobs: int = 2, sizes: bool = True) -> dict:
    rows = [time_video(c, w, h, n_frames=n_frames) for (w, h) in SIZES for c in CONDITIONS] if sizes else []
    if rows:
        print("| size | condition | weather | shadows | render fps | CPU ms/frame | GT ms/frame | world build s |")
        print("|---|---|---|---|---|---|---|---|")
        for r in rows:
            print(f"| {r['size']} | {r['condition']} | {r['weather']} | {'yes' if r['shadows'] else 'no'} | "
                  f"{r['fps']:.1f} | {r['cpu_ms_per_frame']:.0f} | {r['gt_ms_per_frame']:.1f} | {r['build_s']:.2f} |")
    counts = paper_frames()
    conditions = [c for c in CONDITIONS if c in counts]
    # once per process and condition: EGL, lazily imported modules, the shader variants of the
    # condition (sun shadows or not, lamps)... else the first video timed of each condition
    # pays them and its per-frame time comes out too low
    for c in conditions:
        time_pipeline_video(c, n_frames=2)
    short = {c: time_pipeline_video(c, n_frames=n_frames) for c in conditions}
    long = {c: time_pipeline_video(c, n_frames=2 * n_frames) for c in conditions}
    rates = {c: fit_rates(short[c], long[c]) for c in conditions}
    cpu_rates = {c: fit_rates(short[c], long[c], total="cpu_total_s", steps="cpu_steps_s") for c in conditions}
    print(f"\npaper profile at 456x256, one process, {n_frames}- and {2 * n_frames}-frame videos through every "
          "per-partition step (render = world, render, weather, H.264, depth; GT = Algorithm 1, XML, fits):")
    print("| condition | paper videos | paper frames | render ms/frame | GT ms/frame | flow caches ms/frame "
          "| end to end fps | per video s |")
    print("|---|---|---|---|---|---|---|---|")
    for c in conditions:
        r = rates[c]
        ms = {k: v * 1000 for k, v in r["step_per_frame_s"].items()}
        print(f"| {c} | {counts[c][0]} | {counts[c][1]} | {ms['render']:.0f} | {ms['ground_truth']:.0f} | "
              f"{ms['flow_caches']:.0f} | {1.0 / max(r['per_frame_s'], 1e-9):.1f} | {r['per_video_s']:.1f} |")
    print("\nthe same in CPU seconds of the process (all its threads):")
    print("| condition | render CPU ms/frame | GT CPU ms/frame | flow caches CPU ms/frame | CPU ms/frame "
          "| CPU s per video |")
    print("|---|---|---|---|---|---|")
    for c in conditions:
        r = cpu_rates[c]
        ms = {k: v * 1000 for k, v in r["step_per_frame_s"].items()}
        print(f"| {c} | {ms['render']:.0f} | {ms['ground_truth']:.0f} | {ms['flow_caches']:.0f} | "
              f"{r['per_frame_s'] * 1000:.0f} | {r['per_video_s']:.1f} |")
    work = [(c, 2 * n_frames) for c in conditions]
    serial = sum(long[c]["total_s"] for c in conditions)
    serial_cpu = sum(long[c]["cpu_total_s"] for c in conditions)
    if jobs > 1:
        par = parallel_speedup(work, serial, jobs=jobs, serial_cpu_s=serial_cpu)
    else:
        par = {"jobs": 1, "wall_s": serial, "serial_s": serial, "speedup": 1.0, "cpu_s": serial_cpu,
               "cpu_overhead": 1.0}
    proj = project_paper(rates, par["speedup"], counts)
    proj_cpu = project_paper(cpu_rates, par["jobs"] / max(par["cpu_overhead"], 1e-9), counts)
    print(f"\n{par['jobs']} processes side by side: {par['serial_s']:.0f} s of one-process work in "
          f"{par['wall_s']:.0f} s (speed-up {par['speedup']:.2f}); {par['cpu_s']:.0f} CPU s for "
          f"{serial_cpu:.0f} in one process (overhead {par['cpu_overhead']:.2f})")
    print(f"paper profile ({proj['videos']} videos, {proj['frames']} frames: renders + ground truth + flow caches): "
          f"{proj['single_s'] / 60:.0f} min in one process -> projected {proj['wall_s'] / 60:.0f} min wall "
          f"with {par['jobs']} processes")
    print(f"in CPU time: {proj_cpu['single_s'] / 60:.0f} CPU min -> projected {proj_cpu['wall_s'] / 60:.0f} min wall "
          f"with {par['jobs']} processes with the cores free")
    return {"sizes": rows, "pipeline": rates, "pipeline_cpu": cpu_rates, "parallel": par, "projection": proj,
            "projection_cpu": proj_cpu}
