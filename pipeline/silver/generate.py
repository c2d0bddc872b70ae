"""One synthetic video end to end, as the assets run it: recipe -> frames + depth + camera
-> hypothetical-object XML -> per-pair ground-truth motion.

Files of one video (under its own folder; names from :class:`pipeline.core.layout.SyntheticVideo`):

- ``recipe.json``: the :class:`~pipeline.silver.recipe.SceneRecipe`.
- ``frames.mp4``: the rendered, weather-processed frames (H.264, 24 fps).
- ``depth.npz``: ``depth`` (N, H, W) float16 metres along the optical axis (0 = sky).
- ``camera.npz``: ``poses`` (N, 4, 4) camera-to-world (OpenGL), ``smooth_poses`` (shake-free),
  ``K`` (3, 3), ``times`` (N,).
- ``static_mesh.npz``: ``vertices`` (V, 3) float64, ``faces`` (F, 3),
  ``recipe`` (its JSON): the static geometry that was rendered, for Algorithm 1 (which
  otherwise rebuilds the world, textures included, to get it).
- ``xml/frame_000000.xml`` ...: Algorithm 1's per-frame hypothetical objects.
- ``gt_motion.npz``: ``params`` (N-1, 4) in :mod:`pipeline.core.motion`'s convention,
  ``rms_px``, ``n_points``; ``exact_params`` from the exact static flow for comparison.

:func:`render_flow_truth` reads a rendered video back with the exact, visible flow of its
pairs (the flow network's data).
"""

from __future__ import annotations

import os
import shutil
import time
import zipfile
from pathlib import Path
from typing import Callable

import numpy as np

from pipeline.core.atomic import atomic_save_npz, atomic_write_text
from pipeline.core.layout import SyntheticVideo
from pipeline.core.video_io import VideoWriter, iter_frames
from pipeline.silver.recipe import SceneRecipe

#: libx264 settings of ``frames.mp4``, which only the pipeline reads (flow caches, previews,
#: evaluation inputs). At CRF 14 "ultrafast" measured 2.5-3 ms a frame at 456x256 against
#: 8-9 ms for "veryfast", at a slightly higher PSNR (36.3 against 35.8 dB on a normal-weather
#: clip) and about twice the bytes (27 KiB a frame).
FRAMES_CRF, FRAMES_PRESET = 14, "ultrafast"


def render_video(recipe: SceneRecipe, out_dir: str | os.PathLike, *,
                 on_frame: Callable[[int], None] | None = None) -> dict:
    """Build the world, walk the camera, render, apply weather; write frames, depth, camera."""
    from pipeline.silver.camera import camera_trajectory
    from pipeline.silver.scene import build_world
    from pipeline.silver.weather import make_weather

    out = Path(out_dir)
    out.mkdir(parents=True, exist_ok=True)
    files = SyntheticVideo(out)
    t0 = time.perf_counter()
    world = build_world(recipe)
    track = camera_trajectory(recipe, world.route)
    weather = make_weather(recipe, track.K)
    t_build = time.perf_counter() - t0

    def frame(renderer, i: int):
        return (*renderer.render(track.poses[i], float(track.times[i])), track.poses[i], float(track.times[i]))

    t0 = time.perf_counter()
    depth = write_rendered_frames(recipe, world, track.K, weather, files, frame, len(track.poses), on_frame=on_frame)
    t_render = time.perf_counter() - t0
    atomic_save_npz(files.camera, poses=track.poses, smooth_poses=track.smooth_poses, K=track.K, times=track.times)
    save_world_files(recipe, world, files, depth)
    return render_summary(recipe, world, len(track.poses), t_build, t_render)


def write_rendered_frames(recipe: SceneRecipe, world, K: np.ndarray, weather, files: SyntheticVideo,
                          frame: Callable, n_frames: int, *, on_frame: Callable[[int], None] | None = None
                          ) -> np.ndarray:
    """Render ``n_frames`` frames and write ``frames.mp4``, each with ``weather`` applied.

    ``frame(renderer, i) -> (bgr, depth, pose, t)``: frame ``i`` rendered (one render, or a
    rolling shutter's bands: :mod:`.rolling_shutter`) and the camera and time its weather
    follows. Returns the (N, H, W) float16 depth stack.
    """
    from pipeline.silver.city.sky import sun_shadows
    from pipeline.silver.render import Renderer

    w, h = recipe.width, recipe.height
    depth = np.zeros((n_frames, h, w), np.float16)
    with Renderer(world, K, w, h, shadows=sun_shadows(recipe)) as renderer, \
            VideoWriter(files.frames, fps=recipe.fps, width=w, height=h, crf=FRAMES_CRF,
                        preset=FRAMES_PRESET) as writer:
        for i in range(n_frames):
            bgr, d, pose, t = frame(renderer, i)
            writer.write(weather.apply(bgr, d, pose, t))
            depth[i] = d
            if on_frame:
                on_frame(i)
    return depth


def save_world_files(recipe: SceneRecipe, world, files: SyntheticVideo, depth: np.ndarray) -> None:
    """``depth.npz``, ``static_mesh.npz`` (the geometry rendered, for Algorithm 1) and ``recipe.json``."""
    atomic_save_npz(files.depth, depth=depth)
    mesh = world.static_mesh()
    atomic_save_npz(files.static_mesh, compressed=False, vertices=mesh.vertices, faces=mesh.faces,
                    recipe=np.array(recipe.to_json()))
    atomic_write_text(files.recipe, recipe.to_json())


def render_summary(recipe: SceneRecipe, world, n_frames: int, build_s: float, render_s: float) -> dict:
    """The counts and timings a render reports."""
    return {"frames": n_frames, "width": recipe.width, "height": recipe.height, "build_s": round(build_s, 2),
            "render_s": round(render_s, 2), "render_fps": round(n_frames / max(render_s, 1e-9), 2),
            **{f"world_{k}": v for k, v in world.info.items() if isinstance(v, (int, float, str))}}


def load_camera(render_dir: str | os.PathLike) -> dict[str, np.ndarray]:
    with np.load(SyntheticVideo(Path(render_dir)).camera) as data:
        return {k: data[k] for k in data.files}


#: The last depth stack read: ``((path, mtime_ns, size), array)``. gt_xml, gt_motion and the
#: flow cache's EPE check each need it, one after the other in one batch worker, and each
#: decompression costs ~0.6 s of CPU per paper-profile video.
_last_depth: tuple[tuple, np.ndarray] | None = None


def load_depth(render_dir: str | os.PathLike) -> np.ndarray:
    """(N, H, W) float32 metric depth of a rendered video, read-only (shared by the calls
    that read the same unchanged file in a row)."""
    global _last_depth
    path = Path(SyntheticVideo(Path(render_dir)).depth).resolve()
    stat = path.stat()
    key = (str(path), stat.st_mtime_ns, stat.st_size)
    if _last_depth is not None and _last_depth[0] == key:
        return _last_depth[1]
    with np.load(path) as data:
        depth = data["depth"].astype(np.float32)
    depth.setflags(write=False)
    _last_depth = (key, depth)
    return depth


def load_static_mesh(recipe: SceneRecipe, render_dir: str | os.PathLike):
    """The static geometry rendered for ``recipe``: from the render folder's
    ``static_mesh.npz`` when it is one of this recipe, else rebuilt (``build_world`` is
    deterministic)."""
    import trimesh

    path = SyntheticVideo(Path(render_dir)).static_mesh
    if path.is_file():
        try:
            with np.load(path) as data:
                if str(data["recipe"]) == recipe.to_json():
                    return trimesh.Trimesh(vertices=data["vertices"], faces=data["faces"], process=False)
        except (OSError, KeyError, ValueError, zipfile.BadZipFile):
            pass  # unreadable: rebuilt below
    from pipeline.silver.scene import build_world
    return build_world(recipe).static_mesh()


def write_gt_xml(recipe: SceneRecipe, render_dir: str | os.PathLike, xml_dir: str | os.PathLike) -> dict:
    """Algorithm 1 over a rendered video: hypothetical objects on static geometry -> XML per frame."""
    from pipeline.silver import ground_truth

    mesh = load_static_mesh(recipe, render_dir)  # the same static geometry that was rendered
    cam = load_camera(render_dir)
    depth = load_depth(render_dir)
    records = ground_truth.track_hypothetical_objects(
        mesh, cam["poses"], cam["K"], recipe.width, recipe.height, depth, fps=recipe.fps,
        seed=recipe.seed)
    # Write the whole set into a sibling folder, then swap it in: a crash never leaves a
    # partial or mixed set under xml_dir (at worst no set, which gt_xml's check reports).
    xml_dir = Path(xml_dir)
    xml_dir.parent.mkdir(parents=True, exist_ok=True)
    staging = xml_dir.with_name(f".{xml_dir.name}.partial-{os.getpid()}")
    shutil.rmtree(staging, ignore_errors=True)
    staging.mkdir()
    try:
        for i, record in enumerate(records):
            ground_truth.write_frame_xml(record, staging / ground_truth.FRAME_FILE_PATTERN.format(i))
        retired = xml_dir.with_name(f".{xml_dir.name}.old-{os.getpid()}")
        if xml_dir.exists():
            os.replace(xml_dir, retired)
        os.replace(staging, xml_dir)
        shutil.rmtree(retired, ignore_errors=True)
    finally:
        shutil.rmtree(staging, ignore_errors=True)
    counts = [len(r.uids) for r in records]
    return {"xml_files": len(records), "objects_per_frame_mean": float(np.mean(counts)),
            "objects_per_frame_min": int(np.min(counts))}


def compute_gt_motion(recipe: SceneRecipe, render_dir: str | os.PathLike, xml_dir: str | os.PathLike) -> dict:
    """Per-pair 4-DoF fit from shared UIDs (and the exact-flow reference); returns arrays."""
    from pipeline.silver import ground_truth

    files = sorted(Path(xml_dir).glob(ground_truth.FRAME_FILE_GLOB))
    records = [ground_truth.read_frame_xml(f) for f in files]
    params, rms, n_points = ground_truth.fit_pair_motions(records, recipe.width, recipe.height)
    cam = load_camera(render_dir)
    exact, exact_rms, _ = ground_truth.exact_pair_motions(cam["poses"], cam["K"], recipe.width, recipe.height,
                                                          load_depth(render_dir))
    return {"params": params, "rms_px": rms, "n_points": n_points, "exact_params": exact,
            "exact_rms_px": exact_rms, "n_xml": len(files)}


def first_frames(path: str | os.PathLike, n: int) -> list[np.ndarray]:
    """The first ``n`` frames of a rendered video (BGR), for previews."""
    return [f for f, _ in zip(iter_frames(path), range(n))]


def render_flow_truth(render_dir, *, strides=(1, 2)) -> dict:
    """A rendered video's frames and the :func:`visible_static_flow` of its pairs.

    Parameters
    ----------
    render_dir : a folder :func:`pipeline.silver.generate.render_video` wrote.
    strides : frame gaps of the pairs (1: consecutive frames; 2 doubles the motion).

    Returns
    -------
    dict with ``frames`` (N, H, W, 3) uint8 BGR (decoded as the pipeline reads them),
    ``flows`` (P, 2, H, W) float16, ``pairs`` (P, 2), ``name``, ``condition``, ``fps`` and
    ``info`` (valid share, flow magnitudes).
    """
    from pipeline.silver.exact_flow import visible_static_flow

    folder = Path(render_dir)
    files = SyntheticVideo(folder)
    recipe = SceneRecipe.from_json(files.recipe.read_text())
    cam = load_camera(folder)
    depth = load_depth(folder)
    n = len(depth)
    frames = np.stack(first_frames(files.frames, n))
    if len(frames) != n:
        raise ValueError(f"{folder}: {len(frames)} frames decoded for {n} depth maps")
    pairs = np.array([(i, i + s) for s in strides for i in range(n - s)], dtype=np.int64).reshape(-1, 2)
    flows = np.empty((len(pairs), 2, *depth.shape[1:]), np.float16)
    for k, (i, j) in enumerate(pairs):
        flows[k] = visible_static_flow(depth[i], depth[j], cam["poses"][i], cam["poses"][j], cam["K"])
    valid = np.isfinite(flows[:, 0])
    mag = np.hypot(flows[:, 0].astype(np.float32), flows[:, 1].astype(np.float32))[valid]
    info = {"frames": n, "pairs": len(pairs), "valid_fraction": round(float(valid.mean()), 4),
            "mean_flow_px": round(float(mag.mean()), 3) if mag.size else 0.0,
            "p95_flow_px": round(float(np.percentile(mag, 95)), 3) if mag.size else 0.0}
    return {"frames": frames, "flows": flows, "pairs": pairs, "name": folder.name, "condition": recipe.condition,
            "fps": recipe.fps, "info": info}
