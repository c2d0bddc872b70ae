"""Motion ground truth from hypothetical objects (paper, "Ground-truth Generation", Alg. 1).

Algorithm
---------
:func:`track_hypothetical_objects` follows Algorithm 1. Every ``period_frames`` (T) frames,
``points_per_sample`` (K) screen points are drawn uniformly over the frame; a ray is cast
from each through the *static* scene (trimesh, embree when installed) and an invisible,
stationary hypothetical object with a new UID is created at the first hit (rays into the
sky create nothing). In every frame each live object is projected into the camera and
recorded while it is

- inside the frame (``-0.5 <= u < W - 0.5``, same for ``v``) and in front of the camera,
- not occluded: its projected depth is not behind the frame's depth map (which includes
  moving people and cars) by more than a relative ``occlusion_tol``. The depth map is
  compared at the 2x2 pixel centres around the projection and the *largest* of those depths
  is used: on a plane ``1/depth`` is affine in pixel coordinates, so the object's exact
  depth lies between those four values and slanted ground at grazing angles is not
  mistaken for an occluder, while an occluder covering the pixel neighbourhood hides it;
  sky (depth 0) occludes nothing;
- younger than the lifetime ``beta`` (``lifetime_s``): an object born at frame ``b`` may be
  recorded in frames ``b .. b + floor(beta * fps) - 1`` only.

An object that fails any test is destroyed and never recorded again, even if it would
become visible later (as in the paper). Objects created behind a moving occluder are
therefore destroyed at once. Objects live on static geometry only: pass only the static
mesh as ``world_mesh`` (``World.static_mesh()``); the camera's motion is the ground truth.

Post-processing: :func:`fit_pair_motions` fits the 4-DoF similarity of
:mod:`pipeline.core.motion` from the UIDs seen in both frames of each consecutive pair;
:func:`exact_pair_motions` fits the same model to the exact static flow
(:func:`pipeline.silver.exact_flow.exact_static_flow`) on a dense grid, a reference for validation.

XML schema ``synthstab-gt/1`` (one file per frame, UTF-8)
---------------------------------------------------------
::

    <frame schema="synthstab-gt/1" index="12" time="0.5" fps="24.0" width="640" height="360">
      <camera fx="..." fy="..." cx="..." cy="...">
        <pose>16 numbers, row-major 4x4 camera-to-world, OpenGL camera convention</pose>
      </camera>
      <object uid="17" born="8" u="..." v="..." depth="..." x="..." y="..." z="..."/>
      ...
    </frame>

- ``index``: frame number (0-based), ``time = index / fps`` seconds, ``width``/``height``
  in pixels.
- ``camera``: pinhole intrinsics without skew (``u = fx * x / z + cx`` in OpenCV camera
  coordinates) and the camera pose, as in :mod:`pipeline.silver.world`.
- ``object`` (zero or more): ``uid`` unique over the video, ``born`` the frame it was
  created in; ``u, v`` its screen position in OpenCV pixel coordinates (pixel centres at
  integers, x right, y down); ``depth`` its distance along the optical axis in metres;
  ``x, y, z`` its (constant) world position in metres.
- Numbers are written with ``repr`` so a round trip is exact. Readers must reject any other
  ``schema`` value; a new version is introduced whenever a field changes meaning.

Reading refuses files above :data:`MAX_XML_BYTES` (a frame is ~15 KB; parsing costs ~20x
the file in memory) and uses ``defusedxml`` with DTDs forbidden (entity expansion, external entities and
DTD tricks are refused; the writer never emits a DTD). Values are checked: numbers finite,
integers within int64, focal lengths and depths positive, ``born <= index``. Every problem
raises :class:`GroundTruthError` (a ``ValueError``) with a one-line message.
"""

from __future__ import annotations

import os
import tempfile
import xml.etree.ElementTree as ET
from dataclasses import dataclass
from pathlib import Path
from typing import Callable, Sequence

import defusedxml
import defusedxml.ElementTree as DET
import numpy as np
import trimesh

from pipeline.core import motion
from pipeline.core.errors import SynthstabError
from pipeline.silver.exact_flow import exact_static_flow, exact_static_flow_at  # noqa: F401
from pipeline.silver.world import pixel_rays, project

SCHEMA = "synthstab-gt/1"
FRAME_FILE_PATTERN = "frame_{:06d}.xml"
FRAME_FILE_GLOB = "frame_*.xml"

__all__ = [
    "SCHEMA",
    "FRAME_FILE_PATTERN",
    "FRAME_FILE_GLOB",
    "GroundTruthError",
    "FrameRecord",
    "track_hypothetical_objects",
    "write_frame_xml",
    "read_frame_xml",
    "frame_to_xml",
    "frame_from_xml",
    "write_frames_xml",
    "read_frames_xml",
    "fit_pair_motions",
    "exact_pair_motions",
]


#: Largest ground-truth XML file read (1 MiB; a generated frame is ~15 KB).
MAX_XML_BYTES = 1 << 20


class GroundTruthError(SynthstabError, ValueError):
    """A ground-truth file or input that cannot be used (malformed, unsafe, wrong version)."""


@dataclass
class FrameRecord:
    """The hypothetical objects recorded in one frame (M objects)."""

    index: int
    time: float
    fps: float
    width: int
    height: int
    K: np.ndarray        # (3, 3) intrinsics of this frame
    pose: np.ndarray     # (4, 4) camera-to-world, OpenGL convention
    uids: np.ndarray     # (M,) int64, unique over the video
    born: np.ndarray     # (M,) int64, frame each object was created in
    uv: np.ndarray       # (M, 2) float64 screen positions, OpenCV pixels
    depth: np.ndarray    # (M,) float64 depth along the optical axis, metres
    xyz: np.ndarray      # (M, 3) float64 world positions, metres

    def __len__(self) -> int:
        return int(len(self.uids))


# ----------------------------------------------------------------------------- inputs

def _per_frame_K(K: np.ndarray, n: int) -> np.ndarray:
    K = np.asarray(K, dtype=np.float64)
    if K.shape == (3, 3):
        K = np.broadcast_to(K, (n, 3, 3))
    if K.shape != (n, 3, 3):
        raise ValueError(f"intrinsics must be (3, 3) or ({n}, 3, 3), got {K.shape}")
    if not np.all(np.isfinite(K)) or np.any(K[:, 0, 0] <= 0) or np.any(K[:, 1, 1] <= 0):
        raise ValueError("intrinsics must be finite with positive focal lengths")
    if np.any(K[:, 0, 1] != 0) or np.any(K[:, 2] != [0.0, 0.0, 1.0]):
        raise ValueError("intrinsics must be [[fx, 0, cx], [0, fy, cy], [0, 0, 1]] (no skew)")
    return K


def _check_poses(poses: np.ndarray) -> np.ndarray:
    poses = np.asarray(poses, dtype=np.float64)
    if poses.ndim != 3 or poses.shape[1:] != (4, 4):
        raise ValueError(f"poses must be (N, 4, 4) camera-to-world matrices, got {poses.shape}")
    if not np.all(np.isfinite(poses)):
        raise ValueError("poses contain non-finite values")
    return poses


def _depth_getter(depths, n: int, height: int, width: int) -> Callable[[int], np.ndarray]:
    if not callable(depths) and len(depths) < n:
        raise ValueError(f"got {len(depths)} depth maps for {n} frames")

    def get(i: int) -> np.ndarray:
        d = depths(i) if callable(depths) else depths[i]
        d = np.asarray(d)
        if d.shape != (height, width):
            raise ValueError(f"depth map of frame {i} has shape {d.shape}, expected ({height}, {width})")
        return d

    return get


# ----------------------------------------------------------------------------- Algorithm 1

def _visible(uv: np.ndarray, z: np.ndarray, depth_map: np.ndarray, width: int, height: int,
             tol: float) -> np.ndarray:
    """Inside the frame, in front of the camera and not occluded (see module docstring)."""
    with np.errstate(invalid="ignore"):
        inside = ((z > 0) & (uv[:, 0] >= -0.5) & (uv[:, 0] < width - 0.5)
                  & (uv[:, 1] >= -0.5) & (uv[:, 1] < height - 0.5))
    ok = inside.copy()
    if not inside.any():
        return ok
    p = uv[inside]
    x0 = np.clip(np.floor(p[:, 0]).astype(np.int64), 0, width - 1)
    y0 = np.clip(np.floor(p[:, 1]).astype(np.int64), 0, height - 1)
    x1 = np.minimum(x0 + 1, width - 1)
    y1 = np.minimum(y0 + 1, height - 1)
    d = depth_map.astype(np.float64)
    d = np.where(np.isfinite(d) & (d > 0), d, np.inf)  # sky occludes nothing
    far = np.maximum.reduce([d[y0, x0], d[y0, x1], d[y1, x0], d[y1, x1]])
    ok[inside] = z[inside] <= far * (1.0 + tol)
    return ok


def track_hypothetical_objects(
    world_mesh: trimesh.Trimesh,
    poses: np.ndarray,
    K: np.ndarray,
    width: int,
    height: int,
    depths: Callable[[int], np.ndarray] | Sequence[np.ndarray],
    *,
    fps: float = 24.0,
    period_frames: int = 4,
    points_per_sample: int = 32,
    lifetime_s: float = 1.0,
    seed: int = 0,
    occlusion_tol: float = 0.01,
) -> list[FrameRecord]:
    """Algorithm 1: per-frame screen positions of stationary hypothetical objects.

    Parameters
    ----------
    world_mesh : the *static* scene geometry (``World.static_mesh()``).
    poses : (N, 4, 4) camera-to-world poses (OpenGL convention), one per frame.
    K : (3, 3) intrinsics, or (N, 3, 3) per-frame intrinsics (zoom).
    width, height : frame size in pixels.
    depths : the rendered depth maps, ``depths[i]`` or ``depths(i)`` -> (H, W) metres along
        the optical axis, 0 = sky; they include moving objects (occluders).
    fps : frame rate (frame ``i`` is at ``i / fps`` s).
    period_frames : T, new objects are sampled in frames ``i % T == 0``.
    points_per_sample : K, screen points sampled each time.
    lifetime_s : beta, the maximum age of an object in seconds.
    seed : seeds the screen-point sampler.
    occlusion_tol : relative depth tolerance of the occlusion test.

    Returns
    -------
    N :class:`FrameRecord` objects, one per frame.
    """
    poses = _check_poses(poses)
    n = len(poses)
    Ks = _per_frame_K(K, n)
    if period_frames < 1 or points_per_sample < 0 or lifetime_s <= 0 or fps <= 0:
        raise ValueError("need period_frames >= 1, points_per_sample >= 0, lifetime_s > 0, fps > 0")
    get_depth = _depth_getter(depths, n, height, width)
    max_age = int(np.floor(lifetime_s * fps + 1e-9))  # frames an object may be recorded in
    rng = np.random.default_rng(seed)

    live_uid = np.zeros(0, np.int64)
    live_born = np.zeros(0, np.int64)
    live_xyz = np.zeros((0, 3))
    next_uid = 0
    records: list[FrameRecord] = []
    for i in range(n):
        if i % period_frames == 0 and points_per_sample > 0:
            pix = rng.uniform([-0.5, -0.5], [width - 0.5, height - 0.5], size=(points_per_sample, 2))
            origins, dirs = pixel_rays(pix, poses[i], Ks[i])
            loc, ray_idx, _ = world_mesh.ray.intersects_location(origins, dirs, multiple_hits=False)
            order = np.argsort(ray_idx, kind="stable")
            loc = np.asarray(loc, dtype=np.float64)[order].reshape(-1, 3)
            m = len(loc)
            live_uid = np.concatenate([live_uid, np.arange(next_uid, next_uid + m, dtype=np.int64)])
            live_born = np.concatenate([live_born, np.full(m, i, np.int64)])
            live_xyz = np.vstack([live_xyz, loc])
            next_uid += m

        uv, z = project(live_xyz, poses[i], Ks[i])
        keep = (i - live_born) < max_age
        if keep.any():
            keep &= _visible(uv, z, get_depth(i), width, height, occlusion_tol)
        live_uid, live_born, live_xyz, uv, z = live_uid[keep], live_born[keep], live_xyz[keep], uv[keep], z[keep]
        records.append(FrameRecord(index=i, time=i / fps, fps=float(fps), width=int(width), height=int(height),
                                   K=Ks[i].copy(), pose=poses[i].copy(), uids=live_uid.copy(),
                                   born=live_born.copy(), uv=uv.copy(), depth=z.copy(), xyz=live_xyz.copy()))
    return records


# ----------------------------------------------------------------------------- XML

def _num(x: float) -> str:
    return repr(float(x))


def frame_to_xml(record: FrameRecord) -> bytes:
    """Serialise one frame in schema ``synthstab-gt/1`` (see the module docstring).

    Written as text directly (ElementTree's tree and serialiser took most of the XML step's
    time); the bytes are those of ``ElementTree.tostring`` of the same tree after
    ``ElementTree.indent``, with the XML declaration and a final newline. No value needs
    escaping: attributes are the schema name, integers and ``repr`` of floats."""
    K = np.asarray(record.K, dtype=np.float64)
    pose = np.asarray(record.pose, dtype=np.float64)
    if K.shape != (3, 3) or pose.shape != (4, 4):
        raise ValueError(f"record needs K (3, 3) and pose (4, 4), got {K.shape} and {pose.shape}")
    n = len(record.uids)
    uids = np.asarray(record.uids).reshape(-1).astype(np.int64).tolist()
    born = np.asarray(record.born).reshape(-1).astype(np.int64).tolist()
    vals = np.column_stack([np.asarray(record.uv, np.float64).reshape(n, 2), np.asarray(record.depth, np.float64),
                            np.asarray(record.xyz, np.float64).reshape(n, 3)]).tolist() if n else []
    lines = [
        "<?xml version='1.0' encoding='utf-8'?>",
        f'<frame schema="{SCHEMA}" index="{int(record.index)}" time="{_num(record.time)}" '
        f'fps="{_num(record.fps)}" width="{int(record.width)}" height="{int(record.height)}">',
        f'  <camera fx="{_num(K[0, 0])}" fy="{_num(K[1, 1])}" cx="{_num(K[0, 2])}" cy="{_num(K[1, 2])}">',
        f'    <pose>{" ".join(map(repr, pose.reshape(-1).tolist()))}</pose>',
        "  </camera>",
    ]
    lines += [f'  <object uid="{uid}" born="{b}" u="{u!r}" v="{v!r}" depth="{d!r}" x="{x!r}" y="{y!r}" z="{z!r}" />'
              for uid, b, (u, v, d, x, y, z) in zip(uids, born, vals)]
    lines.append("</frame>\n")
    return "\n".join(lines).encode("utf-8")


def write_frame_xml(record: FrameRecord, path: str | os.PathLike) -> Path:
    """Write one frame atomically (temporary file in the same folder + ``os.replace``)."""
    path = Path(path)
    data = frame_to_xml(record)
    fd, tmp = tempfile.mkstemp(prefix=f".{path.name}.", suffix=".tmp", dir=path.parent)
    try:
        with os.fdopen(fd, "wb") as fh:
            fh.write(data)
        os.replace(tmp, path)
    except BaseException:
        try:
            os.unlink(tmp)
        except FileNotFoundError:
            pass
        raise
    return path


def write_frames_xml(records: Sequence[FrameRecord], folder: str | os.PathLike) -> list[Path]:
    """Write every frame to ``folder/frame_000000.xml`` ... (creating the folder)."""
    folder = Path(folder)
    folder.mkdir(parents=True, exist_ok=True)
    return [write_frame_xml(r, folder / FRAME_FILE_PATTERN.format(r.index)) for r in records]


_INT64 = (-(2**63), 2**63 - 1)


def _shown(raw: str, limit: int = 40) -> str:
    """``repr`` of an attribute value, cut short (a hostile file may hold megabytes in one)."""
    return repr(raw) if len(raw) <= limit else repr(raw[:limit]) + f"... ({len(raw)} chars)"


def _attr(el, name: str, kind, where: str):
    raw = el.get(name)
    if raw is None:
        raise GroundTruthError(f"{where}: <{el.tag}> lacks the required attribute '{name}'")
    try:
        val = kind(raw)
    except ValueError:  # also int() of more than 4300 digits
        raise GroundTruthError(f"{where}: <{el.tag}> attribute {name}={_shown(raw)} is not a valid {kind.__name__}"
                               ) from None
    if kind is float and not np.isfinite(val):
        raise GroundTruthError(f"{where}: <{el.tag}> attribute {name}={_shown(raw)} is not finite")
    if kind is int and not _INT64[0] <= val <= _INT64[1]:  # stored as int64
        raise GroundTruthError(f"{where}: <{el.tag}> attribute {name}={_shown(raw)} is out of range")
    return val


def frame_from_xml(data: bytes | str, where: str = "<ground-truth xml>") -> FrameRecord:
    """Parse and validate one frame in schema ``synthstab-gt/1``.

    Raises :class:`GroundTruthError` (one line, naming ``where``) for unsafe XML (entity
    declarations, external references), malformed XML, another schema version, or missing /
    invalid attributes.
    """
    if len(data) > MAX_XML_BYTES:
        raise GroundTruthError(f"{where}: larger than {MAX_XML_BYTES:,} bytes; refused")
    try:  # the writer never emits a DTD: refuse any, not only entity declarations
        root = DET.fromstring(data, forbid_dtd=True)
    except defusedxml.DefusedXmlException as err:
        raise GroundTruthError(f"{where}: refused unsafe XML ({type(err).__name__}: entities/DTD tricks are not allowed)") from None
    except ET.ParseError as err:
        raise GroundTruthError(f"{where}: malformed XML ({err})") from None
    if root.tag != "frame":
        raise GroundTruthError(f"{where}: root element is <{root.tag}>, expected <frame>")
    schema = root.get("schema")
    if schema != SCHEMA:
        raise GroundTruthError(f"{where}: schema {schema!r} is not supported (expected {SCHEMA!r})")
    index = _attr(root, "index", int, where)
    time = _attr(root, "time", float, where)
    fps = _attr(root, "fps", float, where)
    width = _attr(root, "width", int, where)
    height = _attr(root, "height", int, where)
    if index < 0 or width <= 0 or height <= 0 or fps <= 0:
        raise GroundTruthError(f"{where}: needs index >= 0, width, height, fps > 0")
    cams = root.findall("camera")
    if len(cams) != 1:
        raise GroundTruthError(f"{where}: expected exactly one <camera>, found {len(cams)}")
    cam = cams[0]
    fx, fy, cx, cy = (_attr(cam, k, float, where) for k in ("fx", "fy", "cx", "cy"))
    if fx <= 0 or fy <= 0:
        raise GroundTruthError(f"{where}: <camera> needs positive focal lengths, got fx={fx}, fy={fy}")
    pose_el = cam.find("pose")
    if pose_el is None or not (pose_el.text or "").strip():
        raise GroundTruthError(f"{where}: <camera> lacks its <pose>")
    try:
        pose = np.array([float(t) for t in pose_el.text.split()], dtype=np.float64)
    except ValueError:
        raise GroundTruthError(f"{where}: <pose> must hold 16 numbers") from None
    if pose.size != 16 or not np.all(np.isfinite(pose)):
        raise GroundTruthError(f"{where}: <pose> must hold 16 finite numbers, found {pose.size}")
    objs = root.findall("object")
    try:  # fast path; any problem is found again, and named, by the checked path below
        attrs = [o.attrib for o in objs]
        uids = np.array([int(a["uid"]) for a in attrs], dtype=np.int64)
        born = np.array([int(a["born"]) for a in attrs], dtype=np.int64)
        vals = np.array([[float(a["u"]), float(a["v"]), float(a["depth"]), float(a["x"]), float(a["y"]),
                          float(a["z"])] for a in attrs], dtype=np.float64).reshape(-1, 6)
        if not np.all(np.isfinite(vals)):
            raise ValueError("not finite")
    except (KeyError, ValueError, OverflowError):
        uids = np.array([_attr(o, "uid", int, where) for o in objs], dtype=np.int64)
        born = np.array([_attr(o, "born", int, where) for o in objs], dtype=np.int64)
        vals = np.array([[_attr(o, k, float, where) for k in ("u", "v", "depth", "x", "y", "z")] for o in objs],
                        dtype=np.float64).reshape(-1, 6)
    if len(np.unique(uids)) != len(uids):
        raise GroundTruthError(f"{where}: duplicate object uid")
    if np.any(born > index) or np.any(born < 0):
        raise GroundTruthError(f"{where}: an <object> is born outside frames 0..{index}")
    if np.any(vals[:, 2] <= 0):  # recorded objects are in front of the camera
        raise GroundTruthError(f"{where}: an <object> has depth <= 0")
    K = np.array([[fx, 0.0, cx], [0.0, fy, cy], [0.0, 0.0, 1.0]])
    return FrameRecord(index=index, time=time, fps=fps, width=width, height=height, K=K,
                       pose=pose.reshape(4, 4), uids=uids, born=born, uv=vals[:, :2].copy(),
                       depth=vals[:, 2].copy(), xyz=vals[:, 3:].copy())


def read_frame_xml(path: str | os.PathLike) -> FrameRecord:
    """Read one frame file; see :func:`frame_from_xml` for the errors."""
    path = Path(path)
    try:
        if path.exists() and not path.is_file():  # a FIFO would block
            raise GroundTruthError(f"ground-truth file '{path}' is not a regular file")
        with path.open("rb") as fh:
            data = fh.read(MAX_XML_BYTES + 1)  # never more than the cap in memory
    except OSError as err:
        raise GroundTruthError(f"cannot read ground-truth file '{path}': {err.strerror or err}") from None
    if len(data) > MAX_XML_BYTES:
        raise GroundTruthError(f"ground-truth file '{path}' is larger than {MAX_XML_BYTES:,} bytes; refused")
    return frame_from_xml(data, where=f"'{path}'")


def read_frames_xml(folder: str | os.PathLike) -> list[FrameRecord]:
    """Read every ``frame_*.xml`` of a folder, sorted by frame index."""
    files = sorted(Path(folder).glob(FRAME_FILE_GLOB))
    if not files:
        raise GroundTruthError(f"no frame_*.xml files in '{folder}'")
    return sorted((read_frame_xml(f) for f in files), key=lambda r: r.index)


# ----------------------------------------------------------------------------- post-processing

def fit_pair_motions(records: Sequence[FrameRecord], width: int, height: int, *,
                     min_points: int = 3) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """Per-pair similarity (paper: the 4-DoF affine) from objects seen in both frames.

    Parameters
    ----------
    records : N consecutive frames (``records[k + 1].index == records[k].index + 1``).
    width, height : frame size (must match the records).
    min_points : pairs sharing fewer objects are not fitted.

    Returns
    -------
    params : (N-1, 4) motions ``(tx, ty, theta, s)`` (:mod:`pipeline.core.motion`), NaN rows for
        pairs with fewer than ``min_points`` shared objects (the caller bridges or flags them).
    rms_px : (N-1,) RMS residual of the fit in pixels (NaN where not fitted).
    n_points : (N-1,) int, shared objects used (0 where not fitted).
    """
    if min_points < 2:
        raise ValueError("min_points must be >= 2 (a similarity needs two points)")
    for r in records:
        if (r.width, r.height) != (width, height):
            raise ValueError(f"frame {r.index} is {r.width}x{r.height}, expected {width}x{height}")
    for a, b in zip(records[:-1], records[1:]):
        if b.index != a.index + 1:
            raise ValueError(f"records must be consecutive frames, got {a.index} then {b.index}")
    m = max(len(records) - 1, 0)
    params = np.full((m, 4), np.nan)
    rms = np.full(m, np.nan)
    counts = np.zeros(m, np.int64)
    for k in range(m):
        a, b = records[k], records[k + 1]
        _, ia, ib = np.intersect1d(a.uids, b.uids, assume_unique=True, return_indices=True)
        if len(ia) < min_points:
            continue
        params[k], rms[k] = motion.fit_similarity(a.uv[ia], b.uv[ib], width, height)
        counts[k] = len(ia)
    return params, rms, counts


def exact_pair_motions(poses: np.ndarray, K: np.ndarray, width: int, height: int,
                       depths: Callable[[int], np.ndarray] | Sequence[np.ndarray], *,
                       grid_step: int = 4, static_masks=None,
                       min_points: int = 3) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """Reference pair motions: the similarity fit to the exact static flow on a dense grid.

    For each pair, :func:`pipeline.silver.exact_flow.exact_static_flow` of frame i is sampled every
    ``grid_step`` pixels; pixels with undefined flow (sky), pixels whose flow leaves frame
    i+1, and pixels outside ``static_masks[i]`` (optional, True = static; like ``depths`` a
    sequence or a callable) are dropped.

    Returns ``(params (N-1, 4), rms_px (N-1,), n_points (N-1,))`` like :func:`fit_pair_motions`.
    """
    poses = _check_poses(poses)
    n = len(poses)
    Ks = _per_frame_K(K, n)
    get_depth = _depth_getter(depths, n, height, width)
    m = max(n - 1, 0)
    params = np.full((m, 4), np.nan)
    rms = np.full(m, np.nan)
    counts = np.zeros(m, np.int64)
    ys, xs = np.mgrid[0:height:grid_step, 0:width:grid_step]
    src = np.column_stack([xs.ravel(), ys.ravel()]).astype(np.float64)
    gx, gy = xs.astype(np.float64), ys.astype(np.float64)
    for k in range(m):
        # the exact flow at the grid pixels only (the same values as the full-frame flow there)
        flow = exact_static_flow_at(np.asarray(get_depth(k))[ys, xs], gx, gy, poses[k], poses[k + 1], Ks[k],
                                    Ks[k + 1])
        d = flow.reshape(2, -1).T.astype(np.float64)
        dst = src + d
        ok = np.all(np.isfinite(dst), axis=1)
        ok &= (dst[:, 0] >= -0.5) & (dst[:, 0] < width - 0.5) & (dst[:, 1] >= -0.5) & (dst[:, 1] < height - 0.5)
        if static_masks is not None:
            mask = np.asarray(static_masks(k) if callable(static_masks) else static_masks[k], dtype=bool)
            if mask.shape != (height, width):
                raise ValueError(f"static mask of frame {k} has shape {mask.shape}, expected ({height}, {width})")
            ok &= mask[ys, xs].ravel()
        if ok.sum() < min_points:
            continue
        params[k], rms[k] = motion.fit_similarity(src[ok], dst[ok], width, height)
        counts[k] = int(ok.sum())
    return params, rms, counts
