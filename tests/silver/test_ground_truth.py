"""Hypothetical-object ground truth (Algorithm 1), its XML files, and the flow convention.

Depth maps are computed here by casting a ray through every pixel centre (the geometry the
renderer's depth has), so these tests depend on neither the scene builder nor the renderer.
"""

from __future__ import annotations

import functools
import os

import cv2
import numpy as np
import pytest
import trimesh
from hypothesis import HealthCheck, given, settings
from hypothesis import strategies as st

from pipeline.core import flow as flowmod
from pipeline.core import motion
from pipeline.silver import ground_truth as gt
from pipeline.silver.exact_flow import exact_static_flow
from pipeline.silver.world import Material, MeshPart, World, intrinsics, pixel_rays, project

W, H = 160, 90
FOV_Y = 60.0
EYE = np.array([0.0, 0.0, 1.6])


# ----------------------------------------------------------------------------- helpers

def look_at(eye, target, up=(0.0, 0.0, 1.0)) -> np.ndarray:
    """Camera-to-world pose (OpenGL: camera looks down -z, +y up)."""
    eye = np.asarray(eye, float)
    f = np.asarray(target, float) - eye
    f /= np.linalg.norm(f)
    r = np.cross(f, up)
    r /= np.linalg.norm(r)
    u = np.cross(r, f)
    pose = np.eye(4)
    pose[:3, 0], pose[:3, 1], pose[:3, 2], pose[:3, 3] = r, u, -f, eye
    return pose


def cam_rotation(yaw=0.0, pitch=0.0, roll=0.0) -> np.ndarray:
    """4x4 rotation in the camera's own (OpenGL) axes: yaw about +y, pitch about +x, roll about +z."""
    def rot(axis, a):
        m = np.eye(4)
        i, j = [(1, 2), (2, 0), (0, 1)][axis]
        c, s = np.cos(a), np.sin(a)
        m[i, i], m[i, j], m[j, i], m[j, j] = c, -s, s, c
        return m
    return rot(1, yaw) @ rot(0, pitch) @ rot(2, roll)


def box(extents, centre) -> trimesh.Trimesh:
    return trimesh.creation.box(extents=extents, transform=trimesh.transformations.translation_matrix(centre))


def make_world(with_boxes=True) -> World:
    grey = Material("grey")
    checker = Material("checker", texture=np.kron((np.indices((8, 8)).sum(0) % 2) * 255, np.ones((4, 4)))
                       .astype(np.uint8)[..., None].repeat(3, 2))
    parts = [MeshPart(box((100, 100, 0.1), (0, 30, -0.05)), grey),      # ground, top at z = 0
             MeshPart(box((40, 0.5, 12), (0, 20.25, 6)), checker)]      # wall, front face at y = 20
    if with_boxes:
        parts += [MeshPart(box((1, 1, 1), (-2, 8, 0.5)), grey),
                  MeshPart(box((2, 2, 3), (4, 13, 1.5)), checker),
                  MeshPart(box((1.5, 1.5, 0.8), (-5, 15, 0.4)), grey)]
    return World(static_parts=parts, dynamic=[], lights=[], route=np.zeros((0, 2)))


@functools.lru_cache(maxsize=None)
def static_mesh(with_boxes=True) -> trimesh.Trimesh:
    return make_world(with_boxes).static_mesh()


def raycast_depth(mesh, pose, K, width=W, height=H) -> np.ndarray:
    """Depth (metres along the optical axis, 0 = sky) at every pixel centre."""
    ys, xs = np.mgrid[0:height, 0:width]
    origins, dirs = pixel_rays(np.column_stack([xs.ravel(), ys.ravel()]), pose, K)
    loc, idx, _ = mesh.ray.intersects_location(origins, dirs, multiple_hits=False)
    depth = np.zeros(width * height, np.float32)
    depth[idx] = (loc - origins[idx]) @ (-pose[:3, 2])
    return depth.reshape(height, width)


def depths_for(mesh, poses, Ks):
    Ks = np.broadcast_to(Ks, (len(poses), 3, 3))
    return [raycast_depth(mesh, p, k) for p, k in zip(poses, Ks)]


K0 = intrinsics(W, H, FOV_Y)
BASE = look_at(EYE, EYE + [0, 20, 0])


def by_uid(records):
    """uid -> list of frame indices where it was recorded."""
    out: dict[int, list[int]] = {}
    for r in records:
        for u in r.uids:
            out.setdefault(int(u), []).append(r.index)
    return out


# ----------------------------------------------------------------------------- exactness

@pytest.mark.parametrize("alpha,zoom", [(0.01, 1.01), (-0.015, 0.985), (0.0, 1.02), (0.02, 1.0)])
def test_roll_and_zoom_are_recovered_exactly(alpha, zoom, tmp_path):
    n = 10
    poses = np.stack([BASE @ cam_rotation(roll=alpha * i) for i in range(n)])
    Ks = np.stack([K0 * [[zoom ** i], [zoom ** i], [1]] for i in range(n)])
    Ks[:, :2, 2] = K0[:2, 2]  # principal point stays at the image centre
    mesh = static_mesh()
    recs = gt.track_hypothetical_objects(mesh, poses, Ks, W, H, depths_for(mesh, poses, Ks),
                                         period_frames=3, points_per_sample=24)
    # Through the XML files: the round trip must not cost exactness.
    gt.write_frames_xml(recs, tmp_path)
    recs = gt.read_frames_xml(tmp_path)
    params, rms, npts = gt.fit_pair_motions(recs, W, H)
    assert np.all(npts >= 10)
    # A camera rolled by +alpha about its own viewing axis (+z, towards the viewer, OpenGL)
    # turns the picture by +alpha in motion.py's sense (+x towards +y, clockwise on screen).
    truth = np.array([0.0, 0.0, alpha, zoom])
    err = np.abs(params - truth).max()
    assert err < 1e-9, err
    assert rms.max() < 1e-7
    ref, ref_rms, _ = gt.exact_pair_motions(poses, Ks, W, H, depths_for(mesh, poses, Ks))
    np.testing.assert_allclose(ref, np.broadcast_to(truth, ref.shape), atol=1e-6)  # float32 flow
    # The exact flow of a roll + zoom is the similarity itself at every pixel.
    f = exact_static_flow(depths_for(mesh, poses[:1], Ks[:1])[0], poses[0], poses[1], Ks[0], Ks[1])
    m = motion.params_to_matrix(truth, W, H)
    ys, xs = np.mgrid[0:H, 0:W]
    p = np.stack([xs, ys], -1).astype(float)
    expect = np.moveaxis(p @ m[:, :2].T + m[:, 2] - p, -1, 0)
    ok = np.isfinite(f[0])
    assert ok.mean() > 0.5
    np.testing.assert_allclose(f[:, ok], expect[:, ok], atol=1e-3)


def test_recorded_objects_lie_on_the_visible_surface():
    """Wall + ground only (no silhouettes): each recorded object is exactly what the pixel shows."""
    mesh = static_mesh(with_boxes=False)
    n = 16
    poses = np.stack([look_at(EYE + [0.05 * i, 0.3 * i, 0.02 * i], EYE + [2 - 0.2 * i, 20, 0.5]) for i in range(n)])
    depths = depths_for(mesh, poses, K0)
    recs = gt.track_hypothetical_objects(mesh, poses, K0, W, H, depths, period_frames=2, points_per_sample=40)
    total = 0
    for r, d in zip(recs, depths):
        if not len(r):
            continue
        total += len(r)
        uv, z = project(r.xyz, r.pose, r.K)
        np.testing.assert_allclose(uv, r.uv, atol=1e-9)
        np.testing.assert_allclose(z, r.depth, rtol=1e-12)
        # Depth map at the pixel: the object's depth lies within its 2x2 pixel-centre neighbourhood
        # (exact for planes), and the nearest pixel agrees to the local depth gradient.
        # (Only between pixel centres: the outermost half pixel would need extrapolation.)
        x0 = np.clip(np.floor(r.uv[:, 0]).astype(int), 0, W - 2)
        y0 = np.clip(np.floor(r.uv[:, 1]).astype(int), 0, H - 2)
        nb = np.stack([d[y0, x0], d[y0, x0 + 1], d[y0 + 1, x0], d[y0 + 1, x0 + 1]]).astype(float)
        inner = np.all((r.uv >= 0) & (r.uv <= [W - 1, H - 1]), axis=1) & np.all(nb > 0, axis=0)
        assert inner.mean() > 0.8
        z, nb = r.depth[inner], nb[:, inner]
        assert np.all(z >= nb.min(0) * (1 - 1e-5)) and np.all(z <= nb.max(0) * (1 + 1e-5))
        near = d[np.rint(r.uv[:, 1]).astype(int).clip(0, H - 1), np.rint(r.uv[:, 0]).astype(int).clip(0, W - 1)]
        assert np.all(np.abs(near[inner] - z) <= (nb.max(0) - nb.min(0)) + 1e-5 * z)
        # An independent ray through (u, v) hits the object itself.
        o, dirs = pixel_rays(r.uv, r.pose, r.K)
        loc, idx, _ = mesh.ray.intersects_location(o, dirs, multiple_hits=False)
        assert len(idx) == len(r)
        hit = np.empty_like(r.xyz)
        hit[idx] = loc
        np.testing.assert_allclose(hit, r.xyz, atol=1e-4 * r.depth.max())
    assert total > 300


def test_objects_die_after_their_lifetime():
    n, fps = 60, 24.0
    poses = np.repeat(BASE[None], n, axis=0)  # a still camera: only age can kill an object
    mesh = static_mesh()
    depth = raycast_depth(mesh, BASE, K0)
    for beta in (1.0, 0.5):
        recs = gt.track_hypothetical_objects(mesh, poses, K0, W, H, lambda i: depth, fps=fps,
                                             period_frames=4, points_per_sample=8, lifetime_s=beta)
        life = int(fps * beta)
        tracks = by_uid(recs)
        assert len(tracks) > 50
        for uid, frames in tracks.items():
            born = frames[0]
            assert born % 4 == 0
            assert frames == list(range(born, min(born + life, n))), (uid, frames)
        assert max(len(f) for f in tracks.values()) == life
        assert all(r.time == r.index / fps for r in recs)


def test_occluded_objects_are_destroyed_and_never_come_back():
    n = 30
    poses = np.repeat(BASE[None], n, axis=0)
    mesh = static_mesh()
    occluder = box((4, 0.5, 3), (0, 10, 1.6))  # a moving "person" between camera and wall
    with_occ = trimesh.util.concatenate([mesh, occluder])
    d_free = raycast_depth(mesh, BASE, K0)
    d_occ = raycast_depth(with_occ, BASE, K0)
    depths = [d_occ if 10 <= i < 20 else d_free for i in range(n)]
    recs = gt.track_hypothetical_objects(mesh, poses, K0, W, H, depths, period_frames=2,
                                         points_per_sample=40, lifetime_s=2.0)
    hidden = d_occ < d_free * 0.9
    core = cv2.erode(hidden.astype(np.uint8), np.ones((3, 3), np.uint8)).astype(bool)
    assert core.sum() > 100

    def in_core(r):
        return core[np.rint(r.uv[:, 1]).astype(int), np.rint(r.uv[:, 0]).astype(int)]

    for r in recs[10:20]:
        assert not in_core(r).any()
    victims = set(recs[9].uids[in_core(recs[9])].tolist())
    assert len(victims) > 5
    for r in recs[10:]:
        assert victims.isdisjoint(r.uids.tolist())
    # Objects away from the occluder live on (a still camera, a 2 s lifetime).
    r9 = recs[9]
    near_occ = cv2.dilate(hidden.astype(np.uint8), np.ones((3, 3), np.uint8)).astype(bool)
    clear = ~near_occ[np.rint(r9.uv[:, 1]).astype(int), np.rint(r9.uv[:, 0]).astype(int)]
    assert clear.sum() > 20 and set(r9.uids[clear].tolist()) <= set(recs[19].uids.tolist())
    # After the occluder leaves, new objects appear there again.
    assert in_core(recs[24]).any()


# ----------------------------------------------------------------------------- XML

def _record(n_obj=3, index=5):
    rng = np.random.default_rng(index)
    return gt.FrameRecord(index=index, time=index / 24.0, fps=24.0, width=W, height=H, K=K0.copy(),
                          pose=look_at(rng.normal(size=3), [0, 20, 1]), uids=np.arange(n_obj, dtype=np.int64) * 7,
                          born=np.full(n_obj, index - 1, np.int64), uv=rng.uniform(0, 90, (n_obj, 2)),
                          depth=rng.uniform(1, 50, n_obj), xyz=rng.normal(size=(n_obj, 3)) * 10)


def test_xml_round_trip_is_exact(tmp_path):
    for n_obj in (0, 1, 5):
        rec = _record(n_obj)
        path = gt.write_frame_xml(rec, tmp_path / "f.xml")
        back = gt.read_frame_xml(path)
        for name in ("index", "time", "fps", "width", "height"):
            assert getattr(back, name) == getattr(rec, name)
        for name in ("K", "pose", "uids", "born", "uv", "depth", "xyz"):
            np.testing.assert_array_equal(getattr(back, name), getattr(rec, name))
    assert os.listdir(tmp_path) == ["f.xml"]  # atomic write leaves no temporary behind
    text = (tmp_path / "f.xml").read_text()
    assert f'schema="{gt.SCHEMA}"' in text and "<pose>" in text


def _element_tree_xml(rec) -> bytes:
    """The schema written with ElementTree (what ``frame_to_xml`` writes as text directly)."""
    import xml.etree.ElementTree as ET

    def num(x):
        return repr(float(x))
    root = ET.Element("frame", {"schema": gt.SCHEMA, "index": str(int(rec.index)), "time": num(rec.time),
                                "fps": num(rec.fps), "width": str(int(rec.width)), "height": str(int(rec.height))})
    cam = ET.SubElement(root, "camera", {k: num(v) for k, v in (("fx", rec.K[0, 0]), ("fy", rec.K[1, 1]),
                                                                 ("cx", rec.K[0, 2]), ("cy", rec.K[1, 2]))})
    ET.SubElement(cam, "pose").text = " ".join(num(v) for v in np.asarray(rec.pose).reshape(-1))
    for j in range(len(rec.uids)):
        ET.SubElement(root, "object", {"uid": str(int(rec.uids[j])), "born": str(int(rec.born[j])),
                                       **{k: num(v) for k, v in zip(("u", "v", "depth", "x", "y", "z"),
                                                                    [*rec.uv[j], rec.depth[j], *rec.xyz[j]])}})
    ET.indent(root)
    return ET.tostring(root, encoding="utf-8", xml_declaration=True) + b"\n"


@pytest.mark.parametrize("n_obj", [0, 1, 40])
def test_xml_text_is_element_tree_s(n_obj):
    rec = _record(n_obj)
    rec.xyz[:1] *= 1e-9   # exponents in repr
    assert gt.frame_to_xml(rec) == _element_tree_xml(rec)


def test_oversized_xml_is_refused_without_reading_it_all(tmp_path):
    path = gt.write_frame_xml(_record(5), tmp_path / "f.xml")
    assert gt.read_frame_xml(path).uids.size == 5  # a normal frame still parses
    big = path.read_text().replace("</frame>", "<!--" + "x" * gt.MAX_XML_BYTES + "--></frame>")
    path.write_text(big)
    with pytest.raises(gt.GroundTruthError, match="larger than"):
        gt.read_frame_xml(path)
    with pytest.raises(gt.GroundTruthError, match="larger than"):
        gt.frame_from_xml(big)


def test_a_fifo_is_not_read(tmp_path):
    fifo = tmp_path / "f.xml"
    os.mkfifo(fifo)
    with pytest.raises(gt.GroundTruthError, match="not a regular file"):
        gt.read_frame_xml(fifo)


BILLION_LAUGHS = """<?xml version="1.0"?>
<!DOCTYPE lolz [<!ENTITY lol "lol"><!ENTITY lol2 "&lol;&lol;&lol;&lol;&lol;&lol;&lol;&lol;&lol;&lol;">
<!ENTITY lol3 "&lol2;&lol2;&lol2;&lol2;&lol2;&lol2;&lol2;&lol2;&lol2;&lol2;">]>
<frame schema="synthstab-gt/1" index="&lol3;" time="0" fps="24" width="1" height="1"/>"""
EXTERNAL = """<?xml version="1.0"?><!DOCTYPE f [<!ENTITY x SYSTEM "file:///etc/passwd">]>
<frame schema="synthstab-gt/1" index="0" time="0" fps="24" width="1" height="1">&x;</frame>"""


@pytest.mark.parametrize("mutate,needle", [
    (lambda s: s[: len(s) // 2], "malformed"),
    (lambda s: "", "malformed"),
    (lambda s: s.replace("synthstab-gt/1", "synthstab-gt/2"), "schema"),
    (lambda s: s.replace(' schema="synthstab-gt/1"', ""), "schema"),
    (lambda s: s.replace("<frame ", "<frames ").replace("</frame>", "</frames>"), "root"),
    (lambda s: s.replace(' fx="', ' fq="'), "fx"),
    (lambda s: s.replace(' uid="7"', ' uid="seven"'), "uid"),
    (lambda s: s.replace(' uid="7"', ' uid="0"'), "duplicate"),
    (lambda s: s.replace(' depth="', ' depth="nan" old="', 1), "finite"),
    (lambda s: s.replace("<pose>", "<pose>1 "), "16"),
    (lambda s: BILLION_LAUGHS, "unsafe"),
    (lambda s: EXTERNAL, "unsafe"),
])
def test_bad_xml_raises_one_clear_error(tmp_path, mutate, needle):
    good = gt.frame_to_xml(_record(3)).decode()
    path = tmp_path / "bad.xml"
    path.write_text(mutate(good))
    with pytest.raises(gt.GroundTruthError) as info:
        gt.read_frame_xml(path)
    msg = str(info.value)
    assert isinstance(info.value, ValueError)
    assert "\n" not in msg and needle in msg and "bad.xml" in msg, msg


def test_missing_file_is_a_clear_error(tmp_path):
    with pytest.raises(gt.GroundTruthError, match="cannot read"):
        gt.read_frame_xml(tmp_path / "nope.xml")


# ----------------------------------------------------------------------------- pair fits

def test_pairs_with_too_few_shared_objects_are_nan():
    a, b, c = _record(5, 0), _record(5, 1), _record(5, 2)
    b.uids = np.array([0, 7, 100, 101, 102])   # shares 2 with a
    c.uids = np.array([0, 7, 100, 200, 201])   # shares 3 with b
    params, rms, npts = gt.fit_pair_motions([a, b, c], W, H, min_points=3)
    assert np.all(np.isnan(params[0])) and np.isnan(rms[0]) and npts[0] == 0
    assert np.all(np.isfinite(params[1])) and npts[1] == 3
    with pytest.raises(ValueError, match="consecutive"):
        gt.fit_pair_motions([a, c], W, H)


@settings(max_examples=12, deadline=None, suppress_health_check=[HealthCheck.too_slow])
@given(yaw=st.floats(-0.02, 0.02), pitch=st.floats(-0.02, 0.02), roll=st.floats(-0.03, 0.03),
       move=st.tuples(st.floats(-0.2, 0.2), st.floats(-0.2, 0.2), st.floats(-0.3, 0.3)),
       seed=st.integers(0, 1000))
def test_random_camera_motions(yaw, pitch, roll, move, seed):
    mesh = static_mesh()
    step = cam_rotation(yaw, pitch, roll)
    # Pure rotation: the induced homography K R K^-1 is close to a similarity for small angles.
    poses = np.stack([BASE, BASE @ step, BASE @ step @ step])
    depths = depths_for(mesh, poses, K0)
    recs = gt.track_hypothetical_objects(mesh, poses, K0, W, H, depths, period_frames=1, points_per_sample=32,
                                         seed=seed)
    params, rms, npts = gt.fit_pair_motions(recs, W, H, min_points=3)
    assert np.all(npts >= 20)
    f = K0[1, 1]
    r2 = ((W / 2) ** 2 + (H / 2) ** 2)
    bound = (abs(yaw) + abs(pitch)) * r2 / f + 1e-6  # size of the perspective (non-similarity) term
    assert np.all(rms <= 0.5 * bound), (rms, bound)
    ref, ref_rms, _ = gt.exact_pair_motions(poses, K0, W, H, depths)
    # Same model fitted to other points: agree to the model error.
    # (Observed: theta within 0.05 * bound / f of the roll, translations within 0.06 * bound.)
    assert np.all(np.abs(params[:, 2] - ref[:, 2]) <= 0.5 * bound / f + 1e-6)
    assert np.all(np.abs(params[:, 2] - roll) <= 0.5 * bound / f + 1e-6)
    assert np.all(np.abs(motion.translation_px(params - ref, W, H)) <= 0.5 * bound + 1e-4)
    # With translation too: finite exactly where enough objects are shared.
    trans = np.eye(4)
    trans[:3, 3] = move
    poses2 = np.stack([BASE, BASE @ step @ trans, BASE @ step @ trans @ step @ trans])
    recs2 = gt.track_hypothetical_objects(mesh, poses2, K0, W, H, depths_for(mesh, poses2, K0),
                                          period_frames=2, points_per_sample=16, seed=seed)
    p2, rms2, n2 = gt.fit_pair_motions(recs2, W, H, min_points=3)
    assert np.all(np.isfinite(p2[n2 >= 3])) and np.all(np.isfinite(rms2[n2 >= 3]))
    assert np.all(np.isnan(p2[n2 == 0]))


# ----------------------------------------------------------------------------- flow convention

def test_exact_flow_of_a_sideways_translation_is_constant():
    wall = box((400, 0.5, 400), (0, 20.25, 0))  # fronto-parallel, fills the view at Z = 20
    pose0 = BASE
    for t in (0.1, -0.25):
        pose1 = pose0.copy()
        pose1[:3, 3] += t * pose0[:3, 0]  # move along the camera's +x (right)
        depth = raycast_depth(wall, pose0, K0)
        np.testing.assert_allclose(depth, 20.0, rtol=1e-6)
        f = exact_static_flow(depth, pose0, pose1, K0)
        flowmod.check_flow(f, H, W)
        assert f.dtype == np.float32
        # Camera moves right -> the picture moves left by f t / Z.
        np.testing.assert_allclose(f[0], -K0[0, 0] * t / 20.0, atol=1e-4)
        np.testing.assert_allclose(f[1], 0.0, atol=1e-4)
    sky = np.zeros((H, W), np.float32)
    assert np.all(np.isnan(exact_static_flow(sky, pose0, pose0, K0)))


def test_exact_flow_at_grid_pixels_equals_the_full_frame_flow():
    """exact_pair_motions evaluates the exact flow at its grid only: the same numbers."""
    from pipeline.silver.exact_flow import exact_static_flow_at
    mesh = static_mesh()
    pose0 = BASE
    pose1 = BASE @ np.linalg.inv(cam_rotation(yaw=0.01, roll=0.004))
    pose1[:3, 3] += [0.05, 0.1, -0.02]
    K1 = K0.copy()
    K1[0, 0] *= 1.01
    K1[1, 1] *= 1.01
    depth = raycast_depth(mesh, pose0, K0)
    full = exact_static_flow(depth, pose0, pose1, K0, K1)
    ys, xs = np.mgrid[0:H:4, 0:W:4]
    at = exact_static_flow_at(depth[ys, xs], xs, ys, pose0, pose1, K0, K1)
    np.testing.assert_array_equal(at, full[:, ys, xs])
    assert np.isnan(at).any() and np.isfinite(at).any()   # sky and geometry both present


def test_visible_flow_masks_what_the_next_frame_does_not_show():
    """A sideways step past a wall: pixels leaving the frame and pixels hidden behind a new
    occluder in frame i+1 are NaN; everything else keeps the exact static flow."""
    from pipeline.silver.exact_flow import visible_static_flow
    wall = box((400, 0.5, 400), (0, 20.25, 0))
    pose0 = BASE
    pose1 = pose0.copy()
    pose1[:3, 3] += 0.5 * pose0[:3, 0]
    depth0 = raycast_depth(wall, pose0, K0)
    depth1 = raycast_depth(wall, pose1, K0)
    exact = exact_static_flow(depth0, pose0, pose1, K0)
    flow = visible_static_flow(depth0, depth1, pose0, pose1, K0)
    shift = -K0[0, 0] * 0.5 / 20.0                      # the picture moves left
    leaving = np.arange(W) + shift < 0
    assert np.all(np.isnan(flow[:, :, leaving]))
    np.testing.assert_array_equal(flow[:, :, ~leaving], exact[:, :, ~leaving])
    # an occluder appears in frame i+1 (a moving object, or something closer): masked there
    occluded = depth1.copy()
    occluded[10:20, 30:50] = 5.0
    flow = visible_static_flow(depth0, occluded, pose0, pose1, K0)
    landing = np.round(np.arange(W) + shift).astype(int)
    hidden_cols = (landing >= 31) & (landing <= 48)
    assert np.all(np.isnan(flow[0, 11:19][:, hidden_cols]))
    assert np.isfinite(flow[0, 30:40][:, ~leaving]).all()
    with pytest.raises(ValueError, match="one shape"):
        visible_static_flow(depth0, depth1[:-1], pose0, pose1, K0)
