"""CLI behaviour: it works, and bad input gives one line, a non-zero exit and no partial output."""

import json
import os
import subprocess
import sys

import pytest

from pipeline.cli import main


def run_cli(*args):
    proc = subprocess.run([sys.executable, "-m", "pipeline.cli", *map(str, args)], capture_output=True, text=True)
    return proc.returncode, proc.stdout, proc.stderr


def assert_one_line_error(code, err, needle):
    assert code != 0
    lines = [l for l in err.strip().splitlines() if l.strip()]
    assert len(lines) == 1, err
    assert "Traceback" not in err and needle in lines[0], err


def test_stabilize_and_score(shaky_video, tmp_path):
    path, _ = shaky_video
    out, transforms = tmp_path / "stable.mp4", tmp_path / "t.csv"
    before = path.read_bytes()
    code, _, err = run_cli("stabilize", path, "-o", out, "--motion", "klt", "--crop", "0.85",
                           "--transforms", transforms)
    assert code == 0, err
    assert out.is_file() and transforms.is_file()
    assert "stabilize" in err and "48/48" in err  # the one pass's progress bar, on stderr
    assert path.read_bytes() == before         # the input is never modified
    code, stdout, err = run_cli("score", path, out, "--json")
    assert code == 0, err
    scores = json.loads(stdout)
    assert scores["valid"] and 0.8 < scores["cropping"] < 0.9


def test_missing_input(tmp_path):
    code, _, err = run_cli("stabilize", tmp_path / "nope.mp4", "-o", tmp_path / "o.mp4")
    assert_one_line_error(code, err, "nope.mp4")
    assert not (tmp_path / "o.mp4").exists()


def test_not_a_video(tmp_path):
    bad = tmp_path / "notes.mp4"
    bad.write_text("this is not a video\n")
    code, _, err = run_cli("stabilize", bad, "-o", tmp_path / "o.mp4")
    assert_one_line_error(code, err, "notes.mp4")
    assert not (tmp_path / "o.mp4").exists()


def test_single_frame_video(shaky_clip, tmp_path):
    from pipeline.core.video_io import VideoWriter

    one = tmp_path / "one.mp4"
    with VideoWriter(one, fps=24, width=320, height=180) as writer:
        writer.write(shaky_clip.frames[0])
    assert main(["stabilize", str(one), "-o", str(tmp_path / "o.mp4"), "-q"]) == 2
    assert not (tmp_path / "o.mp4").exists()
    assert [p.name for p in tmp_path.iterdir()] == ["one.mp4"]  # no partial files either


def test_unwritable_output(shaky_video, tmp_path, capsys):
    path, _ = shaky_video
    blocker = tmp_path / "file"
    blocker.write_text("x")
    assert main(["stabilize", str(path), "-o", str(blocker / "o.mp4"), "-q"]) == 2
    err = capsys.readouterr().err
    assert err.count("\n") == 1 and "cannot write" in err
    if os.geteuid() != 0:  # root ignores permission bits
        ro = tmp_path / "ro"
        ro.mkdir(mode=0o500)
        assert main(["stabilize", str(path), "-o", str(ro / "o.mp4"), "-q"]) == 2


def test_output_must_be_a_video_and_not_the_input(shaky_video, tmp_path, capsys):
    path, _ = shaky_video
    assert main(["stabilize", str(path), "-o", str(tmp_path / "o.txt"), "-q"]) == 2
    assert main(["stabilize", str(path), "-o", str(path), "-q"]) == 2
    assert "is the input" in capsys.readouterr().err


def test_bad_options(shaky_video, tmp_path, capsys):
    path, _ = shaky_video
    assert main(["stabilize", str(path), "-o", str(tmp_path / "o.mp4"), "--crop", "1.7", "-q"]) == 2
    with pytest.raises(SystemExit) as exc:  # argparse rejects unknown choices itself
        main(["stabilize", str(path), "-o", str(tmp_path / "o.mp4"), "--motion", "magic"])
    assert exc.value.code == 2


def test_score_errors(shaky_video, tmp_path):
    path, _ = shaky_video
    code, _, err = run_cli("score", path, tmp_path / "missing.mp4")
    assert_one_line_error(code, err, "missing.mp4")


def test_score_max_side_defaults_to_the_metrics_own_analysis_size(capsys):
    # Was a literal 480 in the CLI, free to drift from metrics.DEFAULT_MAX_SIDE.
    from pipeline.cli import build_parser
    from pipeline.evaluation import metrics

    args = build_parser().parse_args(["score", "a.mp4", "b.mp4"])
    assert args.max_side == metrics.DEFAULT_MAX_SIDE
    with pytest.raises(SystemExit):
        main(["score", "--help"])
    assert f"(default: {metrics.DEFAULT_MAX_SIDE})" in " ".join(capsys.readouterr().out.split())


def test_crop_curve_refuses_bad_crops_and_side_outputs_before_any_work(shaky_video, tmp_path, capsys):
    path, _ = shaky_video
    assert main(["crop-curve", str(path), "--crops", "0.9", "0.01", "--no-vidstab"]) == 2
    assert_one_line_error(2, capsys.readouterr().err, "--crops must be a ratio in [0.1, 1]")
    assert main(["crop-curve", str(path), "--json", str(tmp_path), "--no-vidstab"]) == 2
    assert_one_line_error(2, capsys.readouterr().err, "--json")
