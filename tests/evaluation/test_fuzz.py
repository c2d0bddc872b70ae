"""The mutation fuzzer: its mutants, its oracle, and a small seeded batch through the real CLI."""

from __future__ import annotations

import shutil
import sys
import textwrap

import numpy as np
import pytest

from pipeline.evaluation import fuzz

SEEDS = {"a.mp4": bytes(range(256)) * 8, "b.ts": b"\x47" + bytes(1000), "c.m2v": b"\x00\x00\x01\xb3" + bytes(64)}


def test_mutants_are_deterministic_per_seed_and_case():
    first = [fuzz.make_mutant(SEEDS, 3, case) for case in range(30)]
    again = [fuzz.make_mutant(SEEDS, 3, case) for case in range(30)]
    assert first == again
    assert len({m.data for m in first}) > 25  # cases differ
    assert {m.suffix for m in first} <= {".mp4", ".ts", ".m2v"}
    assert set().union(*(m.mutators for m in first)) <= set(fuzz.MUTATORS)


def test_every_mutator_runs_on_every_kind_of_seed():
    rng = np.random.default_rng(0)
    others = list(SEEDS.values())
    for name, mutator in fuzz.MUTATORS.items():
        for data in [*SEEDS.values(), b"", b"x"]:
            out, detail = mutator(data, rng, others)
            assert isinstance(out, bytes) and isinstance(detail, str), name


def test_mp4_boxes_and_the_mpeg2_size_patch(tmp_path):
    seeds = fuzz.make_seeds(tmp_path)
    kinds = [kind for _, _, kind in fuzz.mp4_boxes(seeds["writer.mp4"].read_bytes())]
    assert {b"ftyp", b"moov", b"trak", b"stsz", b"avc1", b"tkhd"} <= set(kinds)
    header = b"\x00\x00\x01\xb3\x04\x00\x30\x23" + b"\x00\x00\x01\xb5\x14\x8a\x00\x01"
    patched = fuzz.patch_mpeg2_size(header, 16000, 16000)
    w12, h12 = (patched[4] << 4) | (patched[5] >> 4), ((patched[5] & 0xF) << 8) | patched[6]
    h_ext, v_ext = ((patched[13] & 1) << 1) | (patched[14] >> 7), (patched[14] >> 5) & 3
    assert (h_ext << 12 | w12, v_ext << 12 | h12) == (16000, 16000)


FAKE = textwrap.dedent('''
    import os, sys, time
    mode, command, args = sys.argv[1], sys.argv[2], sys.argv[3:]
    if command == "score":
        print('{"stability": NaN}' if mode == "nan" else '{"stability": null}')
        sys.exit(0)
    src, out = args[0], args[2]
    if mode == "traceback":
        print("Traceback (most recent call last):", file=sys.stderr)
        sys.exit(1)
    if mode == "hang":
        time.sleep(120)
    if mode == "leftover":
        open(os.path.join(os.path.dirname(out), ".stable.partial-00000000.mp4"), "w").close()
        print("synthstab: error: refused", file=sys.stderr)
        sys.exit(2)
    if mode == "two_lines":
        print("synthstab: error: a\\nsynthstab: error: b", file=sys.stderr)
        sys.exit(2)
    if mode == "touch_input":
        open(src, "ab").write(b"!")
    print("synthstab: error: refused", file=sys.stderr)
    sys.exit(2)
''')


@pytest.mark.parametrize(("mode", "problem"), [
    ("traceback", "traceback"), ("hang", "hang"), ("leftover", "failed but left"),
    ("two_lines", "not one 'synthstab: error:' line"), ("touch_input", "input file was changed"),
    ("nan", "invalid JSON"),
])
def test_the_oracle_catches_each_kind_of_misbehaviour(tmp_path, mode, problem):
    script = tmp_path / "fake_cli.py"
    script.write_text(FAKE)
    mutant = fuzz.Mutant(case=1, seed_name="x.mp4", mutators=("bit_flips",), detail="test", data=b"data")
    work = tmp_path / "work"
    result = fuzz.run_case(mutant, work, timeout_s=3 if mode == "hang" else 60,
                           command=[sys.executable, str(script), mode])
    assert any(problem in p for p in result.problems), result.problems


def test_a_behaving_command_has_no_problems(tmp_path):
    script = tmp_path / "fake_cli.py"
    script.write_text(FAKE)
    mutant = fuzz.Mutant(case=2, seed_name="x.mp4", mutators=("truncate",), detail="test", data=b"data")
    result = fuzz.run_case(mutant, tmp_path / "work", command=[sys.executable, str(script), "fine"])
    assert result.problems == [] and result.outcome == "stabilize refused, score ok"
    assert result.stabilize.peak_rss_mb > 0


@pytest.mark.skipif(shutil.which("ffmpeg") is None, reason="the ffmpeg CLI makes most seed clips")
def test_a_seeded_batch_through_the_cli_finds_nothing(tmp_path):
    # 20 mutants x (stabilize + score) as subprocesses: about 30 s on two cores.
    report = fuzz.run_fuzz(cases=20, seed=2026, jobs=2, timeout_s=90, keep_dir=tmp_path / "failures")
    assert report.cases == 20 and len(report.seeds) >= 8
    assert not report.failures, report.summary()
    assert sum(report.outcomes.values()) == 20 and report.peak_rss_mb < 2048
    assert "20 case(s) with seed 2026" in report.summary()


# -- the media families: time, sound, shape and names ------------------------------------------

from pipeline.evaluation import media_fuzz  # noqa: E402

needs_ffmpeg = pytest.mark.skipif(not media_fuzz.has_tools(), reason="the ffmpeg and ffprobe CLIs build and measure")

#: A stand-in for the CLI built on ffmpeg: ``copy`` keeps every stream, frame time and tag
#: (a faithful stabilizer as far as the oracle can tell); the other modes lose what a broken
#: one loses. ``url`` hands the name to ffmpeg as it is (a protocol prefix is obeyed).
FFMPEG_CLI = textwrap.dedent('''
    import json, os, subprocess, sys
    mode, command, args = sys.argv[1], sys.argv[2], sys.argv[3:]
    def name(path):
        return path if mode == "url" else "file:" + os.path.abspath(path)
    if command == "score":
        probe = subprocess.run(["ffprobe", "-v", "error", "-select_streams", "v", "-count_frames", "-show_entries",
                                "stream=nb_read_frames:stream_disposition=default", "-of", "json", name(args[0])],
                               capture_output=True, text=True, stdin=subprocess.DEVNULL)
        streams = json.loads(probe.stdout or "{}").get("streams") or [{"nb_read_frames": 0}]
        shown = next((s for s in streams if s.get("disposition", {}).get("default")), streams[0])
        print(json.dumps({"n_frames": int(shown["nb_read_frames"])}))
        sys.exit(0)
    src, dst = args[0], os.path.abspath(args[2])
    tmp = os.path.join(os.path.dirname(dst), ".partial" + os.path.splitext(dst)[1])
    extra = {"copy": [], "url": [], "noaudio": ["-an"], "cfr": ["-r", "25"], "square": ["-vf", "setsar=1"]}[mode]
    codec = ["-c", "copy"] if mode in ("copy", "url", "noaudio") else ["-c:a", "copy", "-c:v", "libx264"]
    proc = subprocess.run(["ffmpeg", "-hide_banner", "-loglevel", "error", "-y", "-i", name(src), "-map", "0",
                           *codec, *extra, "-map_chapters", "0", "file:" + tmp], capture_output=True, text=True)
    if proc.returncode != 0:
        if os.path.exists(tmp):
            os.unlink(tmp)
        print("synthstab: error: " + (proc.stderr.strip().splitlines() or ["?"])[-1], file=sys.stderr)
        sys.exit(2)
    os.replace(tmp, dst)
''')


def ffmpeg_cli(tmp_path, mode: str) -> list[str]:
    script = tmp_path / "ffmpeg_cli.py"
    script.write_text(FFMPEG_CLI)
    return [sys.executable, str(script), mode]


def test_families_are_parsed_and_cover_the_media_builders():
    assert fuzz.parse_families(["all"]) == fuzz.FAMILIES
    assert fuzz.parse_families(["vfr,bytes", "names"]) == ("bytes", "vfr", "names")
    assert set(media_fuzz.BUILDERS) == set(media_fuzz.FAMILIES) == set(fuzz.FAMILIES) - {"bytes"}
    with pytest.raises(fuzz_errors(), match="nosuch"):
        fuzz.parse_families(["nosuch"])


def fuzz_errors():
    from pipeline.core.errors import SynthstabError

    return SynthstabError


def facts(**overrides) -> media_fuzz.MediaFacts:
    base = dict(video=[{"index": 0, "width": 64, "height": 48, "sar": 1.0, "rotation": 0, "default": True}],
                frame_times=[i / 10 for i in range(12)], frame_durations=[0.1] * 12,
                audio=[{"channels": 2, "start": 0.0, "duration": 1.2}], subtitles=0, chapters=0, title=None,
                start=0.0)
    base.update(overrides)
    return media_fuzz.MediaFacts(**base)


def test_the_media_oracle_on_measured_facts():
    same = facts()
    assert media_fuzz.compare_media(same, facts()) == []
    squashed = facts(video=[{**same.video[0], "sar": 2.0}])
    assert any("displayed at" in p for p in media_fuzz.compare_media(squashed, same))
    turned = facts(video=[{**same.video[0], "rotation": 90}])
    assert media_fuzz.compare_media(turned, facts(video=[{**same.video[0], "width": 48, "height": 64}])) == []
    assert any("displayed at" in p for p in media_fuzz.compare_media(turned, same))
    late = facts(audio=[{"channels": 2, "start": 0.3, "duration": 0.9}])
    assert any("starts +0.00 s from the picture, in the input +0.30 s" in p
               for p in media_fuzz.compare_media(late, facts(audio=[{"channels": 2, "start": 0.0, "duration": 0.9}])))
    cut = facts(audio=[{"channels": 6, "start": 0.0, "duration": 0.6}])
    problems = media_fuzz.compare_media(same, cut)
    assert any("2 channel(s) became 6" in p for p in problems) and any("lasts 0.60 s" in p for p in problems)
    # a 1-hour gap squeezed into a constant rate: every frame's time is kept, within one frame
    gap = facts(frame_times=[*(i / 10 for i in range(6)), *(3600 + i / 10 for i in range(6, 12))])
    cfr = facts(frame_times=[i * 3601.1 / 11 for i in range(12)])
    assert any("is shown at" in p for p in media_fuzz.compare_media(gap, cfr))
    with_chapters = facts(chapters=2, subtitles=1, title="A day out")
    assert len(media_fuzz.compare_media(with_chapters, same)) == 3
    assert media_fuzz.compare_media(with_chapters, same, stderr="synthstab: warning: subtitle track, chapters "
                                                                "and the title are not kept") == []


@needs_ffmpeg
def test_a_faithful_copy_passes_every_family(tmp_path):
    # one case of each media family through ffmpeg's stream copy: the oracle finds nothing
    report = fuzz.run_fuzz(cases=5, seed=0, jobs=2, timeout_s=90, families=media_fuzz.FAMILIES,
                           command=ffmpeg_cli(tmp_path, "copy"))
    assert report.cases == 5 and set(report.mutators) == set(media_fuzz.FAMILIES)
    assert not report.failures, report.summary()


@needs_ffmpeg
@pytest.mark.parametrize(("mode", "family", "case", "problem"), [
    ("noaudio", "timestamps", 0, "audio stream(s) became 0"),   # late_audio: the sound dropped
    ("cfr", "vfr", 1, "frames became"),                          # irregular times forced to 25 fps
    ("square", "aspect", 7, "displayed at"),                     # SAR 1:2 + rotation: square pixels
    ("url", "names", 19, "12 frames became 7"),                  # 'cache:b.mp4' read as b.mp4 (the decoy)
])
def test_the_media_oracle_catches_what_a_user_would_notice(tmp_path, mode, family, case, problem):
    scenario = media_fuzz.make_scenario(family, 0, case, tmp_path / "build")
    result = media_fuzz.run_scenario(scenario, tmp_path / "work", timeout_s=90, command=ffmpeg_cli(tmp_path, mode))
    assert any(problem in p for p in result.problems), (scenario.detail, result.problems)


@needs_ffmpeg
def test_scenarios_are_the_same_for_a_seed_and_case(tmp_path):
    a = media_fuzz.make_scenario("names", 3, 9, tmp_path / "a")
    b = media_fuzz.make_scenario("names", 3, 9, tmp_path / "b")
    assert (a.input_name, a.output_name, a.cwd, a.detail, sorted(a.files)) == \
        (b.input_name, b.output_name, b.cwd, b.detail, sorted(b.files))


@needs_ffmpeg
def test_a_seeded_batch_of_the_media_families_finds_nothing(tmp_path):
    # 10 cases (2 per family) x (stabilize + score) through the real CLI: about 25 s on two cores.
    report = fuzz.run_fuzz(cases=10, seed=2026, jobs=2, timeout_s=90, families=media_fuzz.FAMILIES,
                           keep_dir=tmp_path / "failures")
    assert report.cases == 10 and set(report.mutators) == set(media_fuzz.FAMILIES)
    assert not report.failures, report.summary()
