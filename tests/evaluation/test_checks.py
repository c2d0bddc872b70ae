"""The pure quality checks: stabilized outputs (decode, frames and size, borders) and checkpoints."""

from __future__ import annotations

import shutil

import cv2
import numpy as np
import pytest

from pipeline.core import catalogue, video_io
from pipeline.core.layout import SHIPPED_WEIGHTS
from pipeline.evaluation import checks

W, H, N = 96, 64, 12


def _scene(seed: int, *, dark: bool = False) -> np.ndarray:
    """A textured frame twice the video's size (so shifted crops stay inside it)."""
    rng = np.random.default_rng(seed)
    img = cv2.GaussianBlur(rng.integers(0, 256, (2 * H, 2 * W, 3), dtype=np.uint8), (0, 0), 2)
    img = cv2.normalize(img, None, 60, 230, cv2.NORM_MINMAX)
    if dark:  # a night street: mostly near-black, a few lit patches, black at the edges too
        img = (img.astype(np.float32) * 0.12).astype(np.uint8)
        img[H // 2:H, W // 2:W] = 200
    return img


def _frames(dark: bool = False):
    scene = _scene(0, dark=dark)
    for i in range(N):
        x, y = W // 2 + (i % 3), H // 2 + (i % 2)  # a little shake
        yield np.ascontiguousarray(scene[y:y + H, x:x + W])


def _write(path, frames, size=(W, H)):
    with video_io.VideoWriter(path, fps=12, width=size[0], height=size[1]) as writer:
        for frame in frames:
            writer.write(frame)
    return path


def _zoom(frame, crop=0.9):
    """A border-free stabilized frame: the centre crop scaled back up (what our stabilizer does)."""
    h, w = frame.shape[:2]
    ch, cw = int(h * crop), int(w * crop)
    y, x = (h - ch) // 2, (w - cw) // 2
    return cv2.resize(frame[y:y + ch, x:x + cw], (w, h), interpolation=cv2.INTER_LINEAR)


def _shift_black(frame, dx=6, dy=0):
    """A bordered frame: moved with black fill (cv2.warpAffine's default)."""
    return cv2.warpAffine(frame, np.float32([[1, 0, dx], [0, 1, dy]]), (frame.shape[1], frame.shape[0]))


@pytest.fixture
def clip(tmp_path):
    return _write(tmp_path / "input.mp4", _frames())


def _by_name(outcomes):
    return {o.name: o for o in outcomes}


def test_a_good_output_passes_every_check(clip, tmp_path):
    good = _write(tmp_path / "good.mp4", (_zoom(f) for f in _frames()))
    result = _by_name(checks.check_outputs(clip, {"ours": good}))
    assert set(result) == set(checks.OUTPUT_CHECKS)
    assert all(o.passed for o in result.values()), [o.message for o in result.values()]
    assert result["no_border"].metadata["methods"]["ours"]["bordered_frames"] == 0


def test_a_bordered_output_fails_no_border(clip, tmp_path):
    bordered = _write(tmp_path / "bordered.mp4", (_shift_black(_zoom(f)) for f in _frames()))
    result = _by_name(checks.check_outputs(clip, {"bordered": bordered}))
    assert result["outputs_decode"].passed and result["frames_and_size"].passed
    assert not result["no_border"].passed
    info = result["no_border"].metadata["methods"]["bordered"]
    assert info["bordered_frames"] == N and info["worst_side"] == "left"


def test_a_rotation_wedge_is_a_border(clip, tmp_path):
    def rotate(frame):
        m = cv2.getRotationMatrix2D((W / 2, H / 2), 8, 1.0)
        return cv2.warpAffine(frame, m, (W, H))
    bordered = _write(tmp_path / "rotated.mp4", (rotate(f) for f in _frames()))
    assert not _by_name(checks.check_outputs(clip, {"r": bordered}))["no_border"].passed


def test_a_dark_night_input_is_not_a_border(tmp_path):
    night = _write(tmp_path / "night.mp4", _frames(dark=True))
    good = _write(tmp_path / "good.mp4", (_zoom(f) for f in _frames(dark=True)))
    result = _by_name(checks.check_outputs(night, {"ours": good}))
    assert result["no_border"].passed, result["no_border"].metadata
    # a fill border is still caught where the night is not black (the lit patch at the top) ...
    top = _write(tmp_path / "top.mp4", (_shift_black(_zoom(f), dx=0, dy=8) for f in _frames(dark=True)))
    assert not _by_name(checks.check_outputs(night, {"b": top}))["no_border"].passed
    # ... and not where it is (the documented blind spot: nothing visible is lost there)
    bottom = _write(tmp_path / "bottom.mp4", (_shift_black(_zoom(f), dx=0, dy=-8) for f in _frames(dark=True)))
    assert _by_name(checks.check_outputs(night, {"b": bottom}))["no_border"].passed


def test_an_exempt_baseline_border_is_reported_not_failed(clip, tmp_path):
    bordered = _write(tmp_path / "b.mp4", (_shift_black(f) for f in _frames()))
    result = _by_name(checks.check_outputs(clip, {"vidstab-python": bordered}, border_exempt=["vidstab-python"]))
    assert result["no_border"].passed
    assert result["no_border"].metadata["methods"]["vidstab-python"]["bordered_frames"] == N


def test_no_output_at_all_fails_outputs_decode(clip):
    assert not _by_name(checks.check_outputs(clip, {}))["outputs_decode"].passed


def test_a_wrong_frame_count_or_size_fails(clip, tmp_path):
    short = _write(tmp_path / "short.mp4", list(_frames())[:-2])
    small = _write(tmp_path / "small.mp4", (cv2.resize(f, (W - 2, H - 2)) for f in _frames()), size=(W - 2, H - 2))
    result = _by_name(checks.check_outputs(clip, {"short": short, "small": small}))
    assert result["outputs_decode"].passed
    assert not result["frames_and_size"].passed
    assert set(result["frames_and_size"].metadata["mismatched"]) == {"short", "small"}


def test_an_output_that_does_not_decode_fails(clip, tmp_path):
    broken = tmp_path / "broken.mp4"
    broken.write_bytes(b"\x00" * 4096)
    good = _write(tmp_path / "good.mp4", (_zoom(f) for f in _frames()))
    result = _by_name(checks.check_outputs(clip, {"broken": broken, "good": good, "missing": tmp_path / "no.mp4"}))
    assert not result["outputs_decode"].passed
    assert result["outputs_decode"].metadata["outputs"]["good"] == "ok"
    assert {n for n, v in result["outputs_decode"].metadata["outputs"].items() if v != "ok"} == {"broken", "missing"}
    assert result["frames_and_size"].passed and result["no_border"].passed  # the good one


# --------------------------------------------------------------------------- checkpoints

torch = pytest.importorskip("torch")


def _copy(tmp_path, name):
    spec = catalogue.CHECKPOINTS[name]
    dst = tmp_path / spec.file
    shutil.copy(SHIPPED_WEIGHTS / spec.file, dst)
    if spec.head == "fit":
        shutil.copy(SHIPPED_WEIGHTS / f"{name}.npz", dst.with_suffix(".npz"))
    return spec, dst


def _edit(path, change):
    ckpt = torch.load(path, map_location="cpu", weights_only=True)
    change(ckpt)
    torch.save(ckpt, path)


@pytest.mark.parametrize("name", sorted(catalogue.CHECKPOINTS))
def test_the_shipped_checkpoints_pass_their_model_card(name):
    spec = catalogue.CHECKPOINTS[name]
    result = _by_name(checks.check_checkpoint(spec, SHIPPED_WEIGHTS / spec.file))
    assert set(result) == set(checks.CHECKPOINT_CHECKS)
    assert all(o.passed for o in result.values()), {o.name: o.message for o in result.values()}


def test_a_non_finite_weight_fails_the_checkpoint(tmp_path):
    spec, path = _copy(tmp_path, "f_tr")

    def poison(ckpt):
        name = next(k for k, v in ckpt["model"].items() if v.is_floating_point())
        ckpt["model"][name].view(-1)[0] = float("nan")
    _edit(path, poison)
    result = _by_name(checks.check_checkpoint(spec, path))
    assert not result["finite_weights"].passed and result["finite_weights"].severity == checks.ERROR
    assert result["config_in_bounds"].passed  # the configuration itself is fine


def test_a_non_finite_flowfit_export_fails(tmp_path):
    spec, path = _copy(tmp_path, "f_fit")
    npz = path.with_suffix(".npz")
    with np.load(npz) as data:
        arrays = {k: data[k] for k in data.files}
    key = next(k for k in arrays if k != "meta")
    arrays[key] = arrays[key].copy()
    arrays[key].flat[0] = np.inf
    np.savez(npz, **arrays)
    result = _by_name(checks.check_checkpoint(spec, path))
    assert not result["finite_weights"].passed
    assert any(key in n for n in result["finite_weights"].metadata["non_finite"])


def test_a_configuration_out_of_bounds_fails(tmp_path):
    spec, path = _copy(tmp_path, "f_rs")
    _edit(path, lambda c: c["model_config"].update(dropout=0.99, conv_channels=[16, 32, 64, 100_000]))
    result = _by_name(checks.check_checkpoint(spec, path))
    assert not result["config_in_bounds"].passed
    assert "dropout" in result["config_in_bounds"].message and "conv_channels" in result["config_in_bounds"].message
    # a no-flow ablation that sees flow is not what the catalogue says
    spec = catalogue.CHECKPOINTS["f_tr_noflow"]
    result = _by_name(checks.check_checkpoint(spec, SHIPPED_WEIGHTS / "f_tr.pt"))
    assert not result["config_in_bounds"].passed and "in_channels" in result["config_in_bounds"].message


def test_a_validation_error_above_the_model_card_warns(tmp_path):
    spec, path = _copy(tmp_path, "f_tr")

    def worse(ckpt):
        ckpt["history"][-1]["val_rmse"] = [v * 3 for v in ckpt["history"][-1]["val_rmse"]]
    _edit(path, worse)
    result = _by_name(checks.check_checkpoint(spec, path))
    assert not result["validation_error"].passed and result["validation_error"].severity == checks.WARN
    assert result["finite_weights"].passed and result["config_in_bounds"].passed


def test_a_missing_or_foreign_checkpoint_fails_every_check(tmp_path):
    spec = catalogue.CHECKPOINTS["f_tr"]
    assert not any(o.passed for o in checks.check_checkpoint(spec, tmp_path / "f_tr.pt"))
    (tmp_path / "f_tr.pt").write_bytes(b"not a checkpoint")
    outcomes = checks.check_checkpoint(spec, tmp_path / "f_tr.pt")
    assert not any(o.passed for o in outcomes) and "cannot read" in outcomes[0].message


def test_every_checkpoint_has_a_model_card_bound_on_every_trained_profile():
    for profile in ("default", "paper"):
        for name, spec in catalogue.CHECKPOINTS.items():
            bound = checks.validation_bound(name, profile)
            assert bound is not None, (profile, name)
            assert len(bound) == (4 if spec.head in ("all", "fit") else 2)
    assert checks.validation_bound("f_tr", "tiny") is None


def test_the_bound_follows_the_profile_the_checkpoint_was_trained_on(tmp_path):
    spec, path = _copy(tmp_path, "f_tr")
    bounds = {p: checks.validation_bound("f_tr", p) for p in ("default", "paper")}
    i = int(np.argmax([abs(a - b) for a, b in zip(bounds["default"], bounds["paper"])]))
    loose = max(bounds, key=lambda p: bounds[p][i])
    strict = min(bounds, key=lambda p: bounds[p][i])
    assert loose != strict
    # within every bound, except output i: there only within the looser profile's bound
    rmse = [0.5 * min(a, b) for a, b in zip(bounds["default"], bounds["paper"])]
    rmse[i] = 0.5 * (bounds["default"][i] + bounds["paper"][i])

    def trained_on(profile):
        def change(ckpt):
            ckpt["data"]["profile"] = profile
            ckpt["history"][-1]["val_rmse"] = rmse
        return change
    _edit(path, trained_on(loose))
    assert _by_name(checks.check_checkpoint(spec, path))["validation_error"].passed
    _edit(path, trained_on(strict))
    assert not _by_name(checks.check_checkpoint(spec, path))["validation_error"].passed
