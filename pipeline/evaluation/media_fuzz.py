"""Fuzz families of valid but unusual media: time, sound, shape and names (``synthstab fuzz``).

The byte mutants of :mod:`pipeline.evaluation.fuzz` damage files; the cases here are files a
camera, an editor or a user really makes, built with the ffmpeg CLI from tiny ``lavfi``
sources (64x48 pictures, 10 fps, about a second), one family per way a stabilizer can lose
something without a word:

- ``timestamps``: a PTS gap (up to an hour), a PTS reversal (two MPEG-TS recordings back to
  back), an MPEG-TS clock that wraps, a clip that starts late, audio that starts late;
- ``vfr``: frames at irregular times (Matroska and mp4);
- ``aspect``: non-square pixels (``setsar``) and rotation side data, alone and together;
- ``layout``: two video streams, subtitles, chapters, a title, 1 / 2 / 6 / 16 audio channels
  (PCM in Matroska, AAC in mp4, 16 channels into an mp4 output), no audio;
- ``names``: local files whose names FFmpeg would read as protocols (``cache:b.mp4``,
  ``concat:a.mp4|b.mp4``, ``pipe:0.mp4``, ``file:x.mp4``, and ``-o pipe:1.mp4`` /
  ``-o file:o.mp4``), each beside a decoy: the file (or stdin) FFmpeg would open instead,
  with another frame size and frame count.

The oracle checks what a user would notice, measured with ``ffprobe`` (JSON) on the input
and the output: every frame kept at its time (the output lasts as long as the input, within
one frame), every audio stream kept with its channels and duration, the audio-video offset
kept, the displayed shape kept (pixel aspect ratio and rotation), the stream a player shows
chosen, subtitles / chapters / title kept or named in a warning, and the named file read,
not the decoy (its size and frame count would show). A valid input refused is a failure too,
except where the case allows one clear line (a 16-channel track an mp4 cannot take, a
clock that runs backwards).
"""

from __future__ import annotations

import json
import os
import shutil
import subprocess
from collections.abc import Sequence
from dataclasses import dataclass, field
from pathlib import Path

import numpy as np

from pipeline.evaluation import cli_runs

#: The families of this module (:data:`pipeline.evaluation.fuzz.FAMILIES` adds the byte mutants).
FAMILIES = ("timestamps", "vfr", "aspect", "layout", "names")
W, H, RATE = 64, 48, 10
#: Frames of an ordinary case (1.2 s at 10 fps).
FRAMES = 12
#: A displayed aspect ratio within this fraction of the input's is kept.
ASPECT_TOLERANCE = 0.01


# -- building cases -------------------------------------------------------------------------

@dataclass(frozen=True)
class Scenario:
    """One case: the files to lay out, how to name them on the command line, what must hold.

    ``files`` are written into the case's input folder (the input and any decoys);
    ``input_name`` is the input's name there. With ``cwd="in"`` the commands run in the input
    folder and name the input relatively, as a user types it; with ``cwd="out"`` they run in
    the output folder and name the output ``output_name`` relatively. ``stdin`` is the name
    of a file fed on standard input (a decoy for ``pipe:0``). ``refusal_ok`` allows one clear
    error line instead of an output. ``expected`` overrides what ffprobe reads from the input
    (``frames``, ``duration``) where the input's own timestamps are not what a player shows.
    """

    case: int
    family: str
    name: str
    files: dict[str, bytes]
    input_name: str
    output_name: str = "stable.mp4"
    cwd: str = "in"
    stdin: str | None = None
    refusal_ok: bool = False
    expected: dict = field(default_factory=dict)
    detail: str = ""

    @property
    def seed_name(self) -> str:  # what a FuzzReport names a case by (its suffix: the input's)
        return f"{self.family}/{self.name}"


def _ffmpeg(*args: str | os.PathLike, cwd: Path) -> None:
    subprocess.run(["ffmpeg", "-hide_banner", "-loglevel", "error", "-nostdin", "-y", *map(str, args)],
                   check=True, stdin=subprocess.DEVNULL, capture_output=True, timeout=120, cwd=cwd)


def _video(seconds: float = FRAMES / RATE, size: tuple[int, int] = (W, H), source: str = "testsrc") -> list[str]:
    return ["-f", "lavfi", "-i", f"{source}=size={size[0]}x{size[1]}:rate={RATE}:duration={seconds:g}"]


def _tone(seconds: float, rate: int = 16000) -> list[str]:
    return ["-f", "lavfi", "-i", f"sine=frequency=440:sample_rate={rate}:duration={seconds:g}"]


H264 = ["-c:v", "libx264", "-pix_fmt", "yuv420p", "-g", "6"]


def _build(work: Path, name: str, *args: str | os.PathLike) -> bytes:
    _ffmpeg(*args, work / name, cwd=work)
    return (work / name).read_bytes()


def _timestamps(rng: np.random.Generator, work: Path) -> tuple[str, dict, dict]:
    kind = ("gap", "gap_hour", "reversal", "wrap", "late_start", "late_audio")[int(rng.integers(6))]
    ext = (".mp4", ".mkv")[int(rng.integers(2))]
    if kind in ("gap", "gap_hour"):
        at = int(rng.integers(2, FRAMES - 2))
        gap = 3600.0 if kind == "gap_hour" else float(rng.choice([0.5, 2.0, 5.0]))
        name = f"{kind}{ext}"
        data = _build(work, name, *_video(), "-vf", f"setpts='N/{RATE}/TB+gte(N\\,{at})*{gap:g}/TB'",
                      "-fps_mode", "passthrough", *H264)
        if kind == "gap_hour":  # a broken clock, not a pause: closed, with a warning (video_io.reader.JUMP_S)
            return name, {name: data}, {"detail": f"a {gap:g} s gap before frame {at}",
                                        "expected": {"frames": FRAMES, "duration": FRAMES / RATE}}
        return name, {name: data}, {"detail": f"a {gap:g} s gap before frame {at}"}
    if kind == "reversal":  # two recordings back to back: the clock restarts mid-file
        _build(work, "part.ts", *_video(), *H264, "-bf", "0", "-f", "mpegts")
        data = (work / "part.ts").read_bytes() * 2
        return "reversal.ts", {"reversal.ts": data}, {
            "detail": "the PTS run backwards half-way (two MPEG-TS recordings concatenated)", "refusal_ok": True,
            "expected": {"frames": 2 * FRAMES, "duration": 2 * FRAMES / RATE}}
    if kind == "wrap":  # the 33-bit MPEG-TS clock wraps 0.4 s into the clip
        data = _build(work, "wrap.ts", *_video(), *_tone(FRAMES / RATE), *H264, "-c:a", "aac",
                      "-output_ts_offset", f"{2 ** 33 / 90000 - 0.4:.3f}", "-f", "mpegts")
        return "wrap.ts", {"wrap.ts": data}, {"detail": "the MPEG-TS clock wraps 0.4 s in"}
    if kind == "late_start":
        offset = float(rng.choice([0.5, 5.0, 100.0]))
        name = f"late_start{ext}"
        data = _build(work, name, *_video(), *_tone(FRAMES / RATE), *H264, "-c:a", "aac",
                      "-output_ts_offset", f"{offset:g}")
        return name, {name: data}, {"detail": f"picture and sound start at {offset:g} s"}
    delay = float(rng.choice([0.3, 0.5]))
    name = f"late_audio{ext}"
    data = _build(work, name, *_video(), "-itsoffset", f"{delay:g}", *_tone(FRAMES / RATE - delay), "-map", "0:v",
                  "-map", "1:a", *H264, "-c:a", "aac")
    return name, {name: data}, {"detail": f"the sound starts {delay:g} s after the picture"}


def _vfr(rng: np.random.Generator, work: Path) -> tuple[str, dict, dict]:
    ext = (".mkv", ".mp4")[int(rng.integers(2))]
    n = int(rng.integers(20, 31))
    step = float(rng.uniform(0.05, 0.1))  # mean frame interval
    # times N*step + wobble*(1 - cos(0.7 N)): irregular, and increasing since their slope
    # step + 0.7 wobble sin(0.7 N) stays above step - 0.7 wobble = 0.2 step
    wobble = 0.8 * step / 0.7
    span = (n - 1) * step + wobble * (1 - np.cos(0.7 * (n - 1))) + step  # the last frame's time + one
    name = f"vfr{ext}"
    data = _build(work, name, *_video(n / RATE), *_tone(round(span, 2)),
                  "-vf", f"setpts='(N*{step:.4f}+{wobble:.4f}*(1-cos(0.7*N)))/TB'", "-fps_mode", "passthrough",
                  "-map", "0:v", "-map", "1:a", *H264, "-c:a", "aac")
    return name, {name: data}, {"detail": f"{n} frames at irregular times over {span:.2f} s, audio beside them"}


def _aspect(rng: np.random.Generator, work: Path) -> tuple[str, dict, dict]:
    ext = (".mp4", ".mkv", ".mov")[int(rng.integers(3))]
    sar = str(rng.choice(["1/1", "2/1", "1/2", "4/3", "32/27"]))
    rotation = int(rng.choice([0, 90, 180, 270])) if ext != ".mkv" else 0  # mkv: no display matrix in 5.x
    if sar == "1/1" and rotation == 0:
        sar = "2/1"
    name = f"sar{sar.replace('/', '_')}_rot{rotation}{ext}"
    _build(work, f"plain{ext}", *_video(), *_tone(FRAMES / RATE), "-vf", f"setsar={sar}", *H264, "-c:a", "aac")
    if rotation:
        try:
            _build(work, name, "-display_rotation", str(rotation), "-i", f"plain{ext}", "-c", "copy")
        except subprocess.CalledProcessError:  # ffmpeg < 6: the legacy tag
            _build(work, name, "-i", f"plain{ext}", "-c", "copy", "-metadata:s:v", f"rotate={rotation}")
    else:
        os.replace(work / f"plain{ext}", work / name)
    return name, {name: (work / name).read_bytes()}, {"detail": f"pixel aspect {sar}, rotation {rotation}"}


def _layout(rng: np.random.Generator, work: Path) -> tuple[str, dict, dict]:
    kind = ("two_video", "subtitles", "chapters", "title", "channels", "channels_to_mp4", "no_audio")[
        int(rng.integers(7))]
    secs = FRAMES / RATE
    if kind == "two_video":  # the second stream is larger and the default: what ffmpeg and players pick
        data = _build(work, "two_video.mkv", *_video(), *_video(size=(96, 64), source="testsrc2"),
                      "-map", "0:v", "-map", "1:v", *H264, "-disposition:v:0", "0", "-disposition:v:1", "default")
        return "two_video.mkv", {"two_video.mkv": data}, {
            "detail": "two video streams: 64x48, then 96x64 (default)", "expected": {"video_stream": 1}}
    if kind == "subtitles":
        (work / "s.srt").write_text("1\n00:00:00,000 --> 00:00:00,800\nhello\n")
        data = _build(work, "subtitles.mkv", *_video(), "-i", "s.srt", *H264, "-c:s", "srt")
        return "subtitles.mkv", {"subtitles.mkv": data}, {"detail": "a subtitle track",
                                                          "output_name": "stable.mkv"}
    if kind == "chapters":
        (work / "ch.txt").write_text(";FFMETADATA1\n[CHAPTER]\nTIMEBASE=1/1000\nSTART=0\nEND=600\ntitle=one\n"
                                     "[CHAPTER]\nTIMEBASE=1/1000\nSTART=600\nEND=1200\ntitle=two\n")
        data = _build(work, "chapters.mkv", *_video(), "-i", "ch.txt", "-map", "0", "-map_chapters", "1", *H264)
        return "chapters.mkv", {"chapters.mkv": data}, {"detail": "two chapters", "output_name": "stable.mkv"}
    if kind == "title":
        ext = (".mp4", ".mkv")[int(rng.integers(2))]
        data = _build(work, f"title{ext}", *_video(), *H264, "-metadata", "title=A day out")
        return f"title{ext}", {f"title{ext}": data}, {"detail": "a title", "output_name": f"stable{ext}"}
    if kind in ("channels", "channels_to_mp4"):
        channels = 16 if kind == "channels_to_mp4" else int(rng.choice([1, 2, 6, 16]))
        layout = {1: "mono", 2: "stereo", 6: "5.1", 16: "hexadecagonal"}[channels]
        pan = "|".join(f"c{i}=c0" for i in range(channels))
        pcm = channels == 16 or rng.random() < 0.5
        ext = ".mkv" if pcm else ".mp4"
        name = f"audio{channels}{ext}"
        data = _build(work, name, *_video(), "-f", "lavfi", "-i", f"anoisesrc=d={secs:g}:r=16000:a=0.1",
                      "-filter_complex", f"[1:a]aformat=channel_layouts=mono,pan={layout}|{pan}[a]",
                      "-map", "0:v", "-map", "[a]", *H264, "-c:a", "pcm_s16le" if pcm else "aac")
        out = "stable.mp4" if kind == "channels_to_mp4" else f"stable{ext}"
        return name, {name: data}, {"detail": f"{channels}-channel {'PCM' if pcm else 'AAC'} audio into {out}",
                                    "output_name": out, "refusal_ok": kind == "channels_to_mp4"}
    data = _build(work, "no_audio.mp4", *_video(), *H264)
    return "no_audio.mp4", {"no_audio.mp4": data}, {"detail": "no audio"}


#: Names FFmpeg would read as a protocol, each with the file(s) it would read instead.
INPUT_NAMES = {"cache:b.mp4": ("b.mp4",), "concat:a.mp4|b.mp4": ("a.mp4", "b.mp4"), "pipe:0.mp4": ("<stdin>",),
               "file:x.mp4": ("x.mp4",)}
#: Output names FFmpeg would write elsewhere (``pipe:1``: standard output; ``file:o.mp4``: ``o.mp4``).
OUTPUT_NAMES = ("pipe:1.mp4", "file:o.mp4")


def _names(rng: np.random.Generator, work: Path) -> tuple[str, dict, dict]:
    named = _build(work, "named.mp4", *_video(), *_tone(FRAMES / RATE), *H264, "-c:a", "aac")
    # the decoys: another size and length, faststart so a pipe could read them too
    decoy = _build(work, "decoy.mp4", *_video(0.7, (96, 64), "testsrc2"), *H264, "-movflags", "+faststart")
    choice = int(rng.integers(len(INPUT_NAMES) + len(OUTPUT_NAMES)))
    if choice < len(INPUT_NAMES):
        name = sorted(INPUT_NAMES)[choice]
        files = {name: named, **{d: decoy for d in INPUT_NAMES[name] if d != "<stdin>"}}
        extra = {"stdin": "<decoy>" if "<stdin>" in INPUT_NAMES[name] else None, "decoy": decoy,
                 "detail": f"input named '{name}' beside {', '.join(INPUT_NAMES[name])} (a 96x64 decoy)"}
        return name, files, extra
    out = OUTPUT_NAMES[choice - len(INPUT_NAMES)]
    return "named.mp4", {"named.mp4": named}, {"output_name": out, "cwd": "out",
                                               "detail": f"output named '{out}'"}


BUILDERS = {"timestamps": _timestamps, "vfr": _vfr, "aspect": _aspect, "layout": _layout, "names": _names}


def make_scenario(family: str, seed: int, case: int, work: str | os.PathLike) -> Scenario:
    """Case ``case`` of run ``seed`` in ``family`` (deterministic), built in ``work``."""
    rng = np.random.default_rng([seed, case, FAMILIES.index(family)])
    folder = Path(work) / f"build{case:06d}"  # cases are built side by side: a folder each
    folder.mkdir(parents=True, exist_ok=True)
    try:
        input_name, files, extra = BUILDERS[family](rng, folder)
    finally:
        shutil.rmtree(folder, ignore_errors=True)
    decoy = extra.pop("decoy", None)
    if extra.pop("stdin", None):
        files = {**files, ".stdin": decoy}  # fed on stdin; hidden, so no input of its own
        extra["stdin"] = ".stdin"
    return Scenario(case=case, family=family, name=input_name, files=files, input_name=input_name, **extra)


# -- measuring ------------------------------------------------------------------------------

@dataclass
class MediaFacts:
    """What ffprobe reads from a file: streams, the shown video stream's frames, audio, extras."""

    video: list[dict]                  # per video stream: index, width, height, sar, rotation, default
    frame_times: list[float]           # the shown video stream's frames (s), in file order
    frame_durations: list[float]
    audio: list[dict]                  # per audio stream: channels, start (s), duration (s)
    subtitles: int
    chapters: int
    title: str | None
    start: float | None                # the shown video stream's first frame time

    def shown(self, index: int | None = None) -> dict | None:
        """The video stream a player shows: ``index`` of the video streams, else the default one,
        else the first."""
        if not self.video:
            return None
        if index is not None:
            return self.video[index]
        return next((v for v in self.video if v["default"]), self.video[0])

    @property
    def duration(self) -> float:
        """First frame to the end of the last (its own duration, else the median interval)."""
        if not self.frame_times:
            return 0.0
        last = self.frame_durations[-1] if self.frame_durations and self.frame_durations[-1] > 0 else self.interval
        return max(self.frame_times) + last - min(self.frame_times)

    @property
    def interval(self) -> float:
        """One frame: the median interval between frames (0.1 s when there is one frame)."""
        times = sorted(self.frame_times)
        steps = [b - a for a, b in zip(times, times[1:]) if b > a]
        return float(np.median(steps)) if steps else 1.0 / RATE


def _ffprobe(path: Path, *args: str) -> dict:
    # "file:" + an absolute path: ffprobe itself must not read a name as a protocol
    proc = subprocess.run(["ffprobe", "-v", "error", "-print_format", "json", *args, f"file:{path.resolve()}"],
                          capture_output=True, text=True, timeout=60, stdin=subprocess.DEVNULL)
    if proc.returncode != 0:
        raise ValueError(f"ffprobe cannot read '{path.name}': {proc.stderr.strip()[-200:]}")
    return json.loads(proc.stdout or "{}")


def _fraction(text: str | None) -> float:
    try:
        num, den = (float(x) for x in str(text).split(":" if ":" in str(text) else "/"))
        return num / den if num > 0 and den > 0 else 1.0
    except (ValueError, ZeroDivisionError):
        return 1.0


def _rotation(stream: dict) -> int:
    for side in stream.get("side_data_list") or []:
        if "rotation" in side:
            return int(round(float(side["rotation"]))) % 360
    return int(float((stream.get("tags") or {}).get("rotate", 0))) % 360


def _time(entry: dict, *keys: str) -> float | None:
    for key in keys:
        value = entry.get(key)
        if value not in (None, "N/A"):
            return float(value)
    return None


def media_facts(path: str | os.PathLike, *, video_stream: int | None = None) -> MediaFacts:
    """Measure ``path`` with ffprobe (JSON): its streams, the shown video stream's frames, audio.

    Parameters
    ----------
    video_stream : which video stream is shown (an index among the video streams); default:
        the one with the default disposition, else the first.
    """
    path = Path(path)
    info = _ffprobe(path, "-show_streams", "-show_format", "-show_chapters")
    streams = info.get("streams", [])
    video = [{"index": s["index"], "width": int(s.get("width") or 0), "height": int(s.get("height") or 0),
              "sar": _fraction(s.get("sample_aspect_ratio")), "rotation": _rotation(s),
              "default": bool((s.get("disposition") or {}).get("default"))}
             for s in streams if s.get("codec_type") == "video" and not (s.get("disposition") or {}).get("attached_pic")]
    facts = MediaFacts(video=video, frame_times=[], frame_durations=[], audio=[],
                       subtitles=sum(s.get("codec_type") == "subtitle" for s in streams),
                       chapters=len(info.get("chapters", [])),
                       title=((info.get("format") or {}).get("tags") or {}).get("title"), start=None)
    shown = facts.shown(video_stream)
    if shown is not None:
        frames = _ffprobe(path, "-select_streams", str(shown["index"]), "-show_entries",
                          "frame=best_effort_timestamp_time,pts_time,pkt_dts_time,duration_time,pkt_duration_time")
        for frame in frames.get("frames", []):
            t = _time(frame, "best_effort_timestamp_time", "pts_time", "pkt_dts_time")
            if t is not None:
                facts.frame_times.append(t)
                facts.frame_durations.append(_time(frame, "duration_time", "pkt_duration_time") or 0.0)
        facts.start = min(facts.frame_times) if facts.frame_times else None
    for s in streams:
        if s.get("codec_type") != "audio":
            continue
        packets = _ffprobe(path, "-select_streams", str(s["index"]), "-show_entries",
                           "packet=pts_time,dts_time,duration_time").get("packets", [])
        spans = [(t, t + (_time(p, "duration_time") or 0.0)) for p in packets
                 if (t := _time(p, "pts_time", "dts_time")) is not None]
        start = min((a for a, _ in spans), default=None)
        facts.audio.append({"channels": int(s.get("channels") or 0), "start": start,
                            "duration": (max(b for _, b in spans) - start) if spans else 0.0})
    return facts


def display_aspect(stream: dict) -> float:
    """Width over height as shown: pixel aspect ratio applied, then the rotation."""
    aspect = stream["width"] * stream["sar"] / max(1, stream["height"])
    return 1.0 / aspect if stream["rotation"] in (90, 270) and aspect else aspect


# -- the oracle -----------------------------------------------------------------------------

def compare_media(expected: MediaFacts, got: MediaFacts, *, stderr: str = "", frames: int | None = None,
                  duration: float | None = None, video_stream: int | None = None) -> list[str]:
    """What a user would notice between an input (``expected``) and its stabilized output (``got``).

    ``frames`` and ``duration`` replace the input's own where its timestamps are not what a
    player shows (a clock that restarts); ``stderr`` is searched for the warning that says a
    subtitle track, chapters or a title were not kept.
    """
    problems = []
    one = expected.interval
    want_frames = frames if frames is not None else len(expected.frame_times)
    want_duration = duration if duration is not None else expected.duration
    shown_in, shown_out = expected.shown(video_stream), got.shown()
    if shown_out is None:
        return ["the output has no video stream"]
    if len(got.frame_times) != want_frames:
        problems.append(f"{want_frames} frames became {len(got.frame_times)}")
    if abs(got.duration - want_duration) > one + 1e-3:
        problems.append(f"the video lasts {got.duration:.2f} s, the input {want_duration:.2f} s")
    elif frames is None and len(got.frame_times) == want_frames and want_frames:
        rel_in = np.array(expected.frame_times) - expected.start
        rel_out = np.array(got.frame_times) - got.start
        worst = int(np.argmax(np.abs(np.sort(rel_out) - np.sort(rel_in))))
        if abs(np.sort(rel_out)[worst] - np.sort(rel_in)[worst]) > one + 1e-3:
            problems.append(f"frame {worst} is shown at {np.sort(rel_out)[worst]:.2f} s, "
                            f"in the input at {np.sort(rel_in)[worst]:.2f} s")
    if shown_in is not None:
        a_in, a_out = display_aspect(shown_in), display_aspect(shown_out)
        if abs(a_out / a_in - 1) > ASPECT_TOLERANCE:
            problems.append(f"displayed at {a_out:.3f}:1 ({shown_out['width']}x{shown_out['height']}, pixel aspect "
                            f"{shown_out['sar']:.3g}, rotation {shown_out['rotation']}), the input at {a_in:.3f}:1 "
                            f"({shown_in['width']}x{shown_in['height']}, pixel aspect {shown_in['sar']:.3g}, "
                            f"rotation {shown_in['rotation']})")
    if len(got.audio) != len(expected.audio):
        problems.append(f"{len(expected.audio)} audio stream(s) became {len(got.audio)}")
    for k, (a_in, a_out) in enumerate(zip(expected.audio, got.audio)):
        if a_out["channels"] != a_in["channels"] and "downmixed" not in stderr.lower():
            problems.append(f"audio {k}: {a_in['channels']} channel(s) became {a_out['channels']} without a warning")
        if abs(a_out["duration"] - a_in["duration"]) > max(one, 0.05) + 1e-3:
            problems.append(f"audio {k} lasts {a_out['duration']:.2f} s, in the input {a_in['duration']:.2f} s")
        if None not in (a_in["start"], a_out["start"], expected.start, got.start):
            off_in, off_out = a_in["start"] - expected.start, a_out["start"] - got.start
            if abs(off_out - off_in) > one + 1e-3:
                problems.append(f"audio {k} starts {off_out:+.2f} s from the picture, in the input {off_in:+.2f} s")
    said = stderr.lower()
    for what, had, kept, word in (("subtitle track(s)", expected.subtitles, got.subtitles, "subtitle"),
                                  ("chapter(s)", expected.chapters, got.chapters, "chapter"),
                                  ("title", 1 if expected.title else 0, 1 if got.title == expected.title else 0,
                                   "title")):
        if had and kept < had and word not in said:
            problems.append(f"the {what} dropped without a warning")
    return problems


def _problem_lines(label: str, done: cli_runs.Completed, max_warnings: int, rss_limit_mb: float | None) -> list[str]:
    return [f"{label}: {p}" for p in cli_runs.cli_problems(done, max_warnings=max_warnings, rss_limit_mb=rss_limit_mb)]


def run_scenario(scenario: Scenario, workdir: str | os.PathLike, *, timeout_s: float = 60.0,
                 command: Sequence[str] | None = None, rss_limit_mb: float | None = 2048.0) -> cli_runs.CaseResult:
    """Run one case through ``stabilize`` then ``score`` and check what a user would notice."""
    prefix = list(command or cli_runs.synthstab_command())
    case_dir = Path(workdir) / f"case{scenario.case:06d}"
    in_dir, out_dir = case_dir / "in", case_dir / "out"
    in_dir.mkdir(parents=True)
    out_dir.mkdir()
    for name, data in scenario.files.items():
        (in_dir / name).write_bytes(data)
    src = in_dir / scenario.input_name
    digests = {name: cli_runs.sha256_file(in_dir / name) for name in scenario.files}
    out = out_dir / scenario.output_name
    cwd = in_dir if scenario.cwd == "in" else out_dir
    src_arg = scenario.input_name if scenario.cwd == "in" else str(src)
    out_arg = scenario.output_name if scenario.cwd == "out" else str(out)
    stdin = in_dir / scenario.stdin if scenario.stdin else None
    env = cli_runs.synthstab_env()  # the child's copy of ours: one BLAS thread unless we say otherwise
    env.setdefault("OMP_NUM_THREADS", "1")

    stab = cli_runs.run_command([*prefix, "stabilize", src_arg, "-o", out_arg, "-q"], timeout_s=timeout_s, cwd=cwd,
                            env=env, stdin_path=stdin)
    problems = _problem_lines("stabilize", stab, 2, rss_limit_mb)
    if stab.stdout.strip():
        problems.append(f"stabilize: wrote {len(stab.stdout)} characters to stdout (the video went to a pipe?)")
    left = sorted(os.listdir(out_dir))
    expected = facts_error = None
    try:
        expected = media_facts(src, video_stream=scenario.expected.get("video_stream"))
    except ValueError as err:
        facts_error = str(err)
    if stab.returncode == 0:
        if left != [scenario.output_name]:
            problems.append(f"stabilize: succeeded but the output folder holds {left}, not ['{scenario.output_name}']")
        if out.is_file() and expected is not None:
            try:
                got = media_facts(out)
                problems += [f"stabilize: {p}" for p in compare_media(
                    expected, got, stderr=stab.stderr, frames=scenario.expected.get("frames"),
                    duration=scenario.expected.get("duration"), video_stream=scenario.expected.get("video_stream"))]
            except ValueError as err:
                problems.append(f"stabilize: the output does not read ({err})")
        elif facts_error:
            problems.append(f"case: the input does not read ({facts_error})")
    else:
        if left:
            problems.append(f"stabilize: failed but left {left}")
        if stab.returncode == 2 and not scenario.refusal_ok:
            line = (stab.stderr.strip().splitlines() or [""])[-1]
            problems.append(f"stabilize: refused a valid input: {line[:200]}")
    # score the output against its input (the input against itself when there is none)
    against = (out_arg if out.is_file() else src_arg) if stab.returncode == 0 else src_arg
    score = cli_runs.run_command([*prefix, "score", src_arg, against, "--json"], timeout_s=timeout_s, cwd=cwd, env=env,
                             stdin_path=stdin)
    problems += _problem_lines("score", score, 2, rss_limit_mb)
    if score.returncode == 0:
        try:
            scores = json.loads(score.stdout, parse_constant=cli_runs.refuse_json_constant)
            want = scenario.expected.get("frames", len(expected.frame_times) if expected else None)
            if want is not None and scores.get("n_frames") != want:
                problems.append(f"score: scored {scores.get('n_frames')} frames of the input, it has {want}")
        except ValueError as err:
            problems.append(f"score: --json printed invalid JSON ({err})")
    elif score.returncode == 2 and not scenario.refusal_ok:
        line = (score.stderr.strip().splitlines() or [""])[-1]
        problems.append(f"score: refused a valid input: {line[:200]}")
    beside = sorted(os.listdir(in_dir))
    if beside != sorted(scenario.files):
        problems.append(f"files appeared beside the input: {sorted(set(beside) - set(scenario.files))}")
    changed = [n for n, d in digests.items() if not (in_dir / n).is_file() or cli_runs.sha256_file(in_dir / n) != d]
    if changed:
        problems.append(f"the input folder's files were changed: {changed}")
    if sorted(os.listdir(case_dir)) != ["in", "out"]:
        problems.append(f"files appeared in the working folder: {sorted(os.listdir(case_dir))}")
    mutant = cli_runs.Mutant(scenario.case, scenario.seed_name, (scenario.family,), scenario.detail,
                         scenario.files[scenario.input_name])
    return cli_runs.CaseResult(mutant, stab, score, problems)


def has_tools() -> bool:
    """Whether the ffmpeg and ffprobe CLIs these families need are installed."""
    return shutil.which("ffmpeg") is not None and shutil.which("ffprobe") is not None
