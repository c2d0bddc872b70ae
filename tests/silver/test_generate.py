"""One tiny-profile video through :mod:`pipeline.silver.generate`: the renderer it uses, the
static geometry it hands to Algorithm 1, and that the frames are deterministic."""

from __future__ import annotations

import numpy as np
import pytest

from pipeline.core.layout import SyntheticVideo
from pipeline.core.video_io import iter_frames
from pipeline.silver import datasets, generate

pytestmark = pytest.mark.slow  # renders


def _recipe():
    return datasets.recipe_for("vsnc35-000", datasets.PROFILES["tiny"])


def test_render_video_uses_the_single_sample_renderer_and_is_deterministic(tmp_path, monkeypatch):
    from pipeline.silver import render

    used = []

    class Recording(render.Renderer):
        def __init__(self, *args, **kwargs):
            super().__init__(*args, **kwargs)
            used.append((self.msaa, self.optics_sigma_px))

    monkeypatch.setattr(render, "Renderer", Recording)
    recipe = _recipe()
    for run in ("a", "b"):
        generate.render_video(recipe, tmp_path / run)
    assert used == [(False, render.OPTICS_SIGMA_PX)] * 2
    a, b = (list(iter_frames(SyntheticVideo(tmp_path / run).frames)) for run in ("a", "b"))
    assert len(a) == recipe.n_frames
    for fa, fb in zip(a, b):
        np.testing.assert_array_equal(fa, fb)
    np.testing.assert_array_equal(generate.load_depth(tmp_path / "a"), generate.load_depth(tmp_path / "b"))


def test_ground_truth_uses_the_rendered_static_mesh(tmp_path, monkeypatch):
    recipe = _recipe()
    generate.render_video(recipe, tmp_path)
    files = SyntheticVideo(tmp_path)
    assert files.static_mesh.is_file()

    from pipeline.silver import scene

    def no_rebuild(_recipe):
        raise AssertionError("the world was rebuilt")

    with monkeypatch.context() as m:  # the file is used: no world build
        m.setattr(scene, "build_world", no_rebuild)
        generate.write_gt_xml(recipe, tmp_path, files.xml)
    with_file = {p.name: p.read_bytes() for p in sorted(files.xml.glob("*.xml"))}
    files.static_mesh.unlink()  # an older render folder: rebuilt, same XML
    generate.write_gt_xml(recipe, tmp_path, files.xml)
    assert {p.name: p.read_bytes() for p in sorted(files.xml.glob("*.xml"))} == with_file
    assert len(with_file) == recipe.n_frames

    # a file of another recipe is not used
    other = datasets.recipe_for("vsnc35-001", datasets.PROFILES["tiny"])
    generate.render_video(other, tmp_path / "other")
    files.static_mesh.write_bytes(SyntheticVideo(tmp_path / "other").static_mesh.read_bytes())
    mesh = generate.load_static_mesh(recipe, tmp_path)
    from pipeline.silver.scene import build_world
    rebuilt = build_world(recipe).static_mesh().vertices
    np.testing.assert_array_equal(mesh.vertices, rebuilt)
    files.static_mesh.write_bytes(b"not a zip")   # nor an unreadable one
    np.testing.assert_array_equal(generate.load_static_mesh(recipe, tmp_path).vertices, rebuilt)
