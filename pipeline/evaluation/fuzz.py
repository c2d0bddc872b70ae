"""Seeded mutation fuzzing of ``synthstab stabilize`` and ``synthstab score``.

Tiny seed clips (64x48, a dozen frames, in several containers and codecs) are mutated -
bit flips, byte runs, truncations, deleted / duplicated / inserted ranges, header and
size-field edits (mp4 box sizes and the integer fields inside boxes, MPEG-2 sequence
header sizes), invalid UTF-8 in text fields, stream concatenations and splices - and every
mutant goes through the real command line in a subprocess, with a time bound per command.
A case fails when a command

- hangs (no answer within ``timeout_s``), crashes (a signal) or exits other than 0 or 2,
- prints a traceback, an error that is not one ``synthstab: error: ...`` line, or anything
  on stderr but ``synthstab: warning: ...`` lines when it succeeds,
- leaves output behind when it fails (a video, a hidden partial, anything beside the input),
  or writes a video that does not decode when it succeeds,
- prints JSON that a strict parser refuses (``score --json``: ``NaN`` is not JSON),
- changes the input file (its SHA-256), or peaks above ``rss_limit_mb`` of memory.

These byte mutants are the ``bytes`` family. The other families
(:mod:`pipeline.evaluation.media_fuzz`: ``timestamps``, ``vfr``, ``aspect``, ``layout``,
``names``) are valid but unusual files, checked for what a user would notice: time, sound,
shape and which file was read. A run takes its families in turn (case ``i`` is family
``i % k``).

Case ``i`` of seed ``S`` is always the same case (for one FFmpeg and x264 version), so
``synthstab fuzz --seed S --cases N --families ...`` replays a run; ``--keep DIR`` also
copies each failing input there. :func:`run_fuzz` is the library entry (the test suite
runs small batches); ``synthstab fuzz`` is the longer benchmark run.
"""

from __future__ import annotations

import json
import os
import shutil
import struct
import subprocess
import tempfile
import threading
import time
from collections import Counter
from collections.abc import Callable, Sequence
from concurrent.futures import ThreadPoolExecutor
from dataclasses import dataclass, field
from pathlib import Path
from typing import IO

import numpy as np

from pipeline.evaluation import media_fuzz
from pipeline.evaluation.cli_runs import (CaseResult, Completed, Mutant, cli_problems, refuse_json_constant,
                                          run_command, sha256_file, synthstab_command, synthstab_env)

__all__ = ["FAMILIES", "MUTATORS", "CaseResult", "Completed", "FuzzReport", "Mutant", "cli_problems",
           "default_command", "make_mutant", "make_seeds", "mp4_boxes", "parse_families", "patch_mpeg2_size",
           "run_case", "run_command", "run_fuzz"]

#: Seed clip size and length: small enough that a case takes about a second per command.
SEED_WIDTH, SEED_HEIGHT, SEED_FRAMES = 64, 48, 12
#: mp4 / mov boxes that hold other boxes (walked to find size fields).
_CONTAINER_BOXES = {b"moov", b"trak", b"mdia", b"minf", b"stbl", b"edts", b"dinf", b"udta", b"mvex", b"moof",
                    b"traf", b"meta", b"stsd"}
#: Bytes between a container box's header and its first child (full-box fields, entry count).
_CHILDREN_AT = {b"meta": 4, b"stsd": 8}
#: Values written into size and count fields: empty, tiny, off by one, huge, sign-bit.
_EXTREME_U32 = (0, 1, 2, 7, 8, 0xFF, 0xFFFF, 0x10000, 0x7FFFFFFF, 0x80000000, 0xFFFFFFFE, 0xFFFFFFFF)

Rng = np.random.Generator

#: Every family of cases: the byte mutants here, the media families of
#: :mod:`pipeline.evaluation.media_fuzz`.
FAMILIES = ("bytes", *media_fuzz.FAMILIES)


def parse_families(names: Sequence[str]) -> tuple[str, ...]:
    """``["all"]`` or family names -> the families, in :data:`FAMILIES` order; one line if unknown."""
    from pipeline.core.errors import SynthstabError

    wanted = [n.strip() for name in names for n in name.split(",") if n.strip()]
    if not wanted or "all" in wanted:
        return FAMILIES
    unknown = [n for n in wanted if n not in FAMILIES]
    if unknown:
        raise SynthstabError(f"--families: unknown family {', '.join(unknown)} (one of {', '.join(FAMILIES)}, or all)")
    return tuple(f for f in FAMILIES if f in wanted)


# -- seeds ----------------------------------------------------------------------------------

def _ffmpeg(*args: str | os.PathLike) -> None:
    subprocess.run(["ffmpeg", "-hide_banner", "-loglevel", "error", "-nostdin", "-y", *map(str, args)],
                   check=True, stdin=subprocess.DEVNULL, timeout=120)


def make_seeds(folder: str | os.PathLike) -> dict[str, Path]:
    """Write the seed clips into ``folder``; returns ``{name: path}``.

    Always our own writer's H.264 in mp4, mkv and mov; with the ffmpeg CLI also a
    faststart mp4 with AAC audio, an MPEG-TS, raw H.264 Annex-B streams of two sizes,
    MPEG-2 elementary video, MPEG-4 Part 2 in AVI and FFV1 + PCM in Matroska.
    """
    from pipeline.evaluation.sample import write_shaky_clip

    root = Path(folder)
    root.mkdir(parents=True, exist_ok=True)
    seeds: dict[str, Path] = {}
    for ext in (".mp4", ".mkv", ".mov"):
        seeds[f"writer{ext}"] = root / f"writer{ext}"
        write_shaky_clip(seeds[f"writer{ext}"], width=SEED_WIDTH, height=SEED_HEIGHT, n_frames=SEED_FRAMES, seed=7)
    if shutil.which("ffmpeg") is None:
        return seeds
    duration = f"{SEED_FRAMES / 10:.1f}"
    video = ["-f", "lavfi", "-i", f"testsrc=size={SEED_WIDTH}x{SEED_HEIGHT}:rate=10:duration={duration}"]
    audio = ["-f", "lavfi", "-i", f"sine=frequency=440:sample_rate=16000:duration={duration}"]
    h264 = ["-c:v", "libx264", "-pix_fmt", "yuv420p", "-g", "4"]
    recipes = {
        "faststart_aac.mp4": [*video, *audio, *h264, "-c:a", "aac", "-movflags", "+faststart"],
        "stream.ts": [*video, *h264, "-f", "mpegts"],
        "annexb.h264": [*video, *h264, "-bsf:v", "h264_mp4toannexb", "-f", "h264"],
        "annexb96.h264": ["-f", "lavfi", "-i", f"testsrc=size=96x64:rate=10:duration={duration}", *h264,
                          "-f", "h264"],
        "mpeg2.m2v": [*video, "-c:v", "mpeg2video", "-q:v", "4", "-g", "4", "-f", "mpeg2video"],
        "mpeg4.avi": [*video, "-c:v", "mpeg4", "-q:v", "4"],
        "ffv1_pcm.mkv": [*video, *audio, "-c:v", "ffv1", "-c:a", "pcm_s16le"],
    }
    for name, recipe in recipes.items():
        try:
            _ffmpeg(*recipe, root / name)
        except (subprocess.CalledProcessError, subprocess.TimeoutExpired):  # an encoder this ffmpeg lacks
            continue
        seeds[name] = root / name
    return seeds


# -- mutators -------------------------------------------------------------------------------

def _positions(rng: Rng, n: int, count: int) -> np.ndarray:
    """``count`` offsets in ``[0, n)``, half of them in the first 4 KiB (where headers live)."""
    head = rng.integers(0, max(1, min(n, 4096)), count)
    anywhere = rng.integers(0, max(1, n), count)
    return np.where(rng.random(count) < 0.5, head, anywhere)


def _span(rng: Rng, n: int, longest: int) -> tuple[int, int]:
    start = int(rng.integers(0, max(1, n)))
    return start, min(n, start + int(rng.integers(1, longest + 1)))


def mutate_bit_flips(data: bytes, rng: Rng, others: Sequence[bytes]) -> tuple[bytes, str]:
    if not data:
        return data, "empty"
    out = bytearray(data)
    count = int(rng.integers(1, 33))
    for pos in _positions(rng, len(out), count):
        out[pos] ^= 1 << int(rng.integers(8))
    return bytes(out), f"{count} bit(s)"


def mutate_byte_runs(data: bytes, rng: Rng, others: Sequence[bytes]) -> tuple[bytes, str]:
    if not data:
        return data, "empty"
    out = bytearray(data)
    runs = int(rng.integers(1, 4))
    for _ in range(runs):
        start, stop = _span(rng, len(out), 64)
        fill = int(rng.integers(3))
        chunk = (rng.integers(0, 256, stop - start, dtype=np.uint8).tobytes() if fill == 0
                 else bytes([0x00 if fill == 1 else 0xFF]) * (stop - start))
        out[start:stop] = chunk
    return bytes(out), f"{runs} run(s)"


def mutate_truncate(data: bytes, rng: Rng, others: Sequence[bytes]) -> tuple[bytes, str]:
    n = len(data)
    where = int(rng.integers(3))  # anywhere, near the end (a cut download), in the headers
    keep = (int(rng.integers(0, n + 1)) if where == 0 else int(n * (1 - rng.random() ** 3 * 0.3)) if where == 1
            else int(rng.integers(0, min(n, 2048) + 1)))
    return data[:keep], f"{keep} of {n} bytes"


def mutate_ranges(data: bytes, rng: Rng, others: Sequence[bytes]) -> tuple[bytes, str]:
    """Delete, duplicate, zero or insert a range of bytes."""
    start, stop = _span(rng, len(data), 2048)
    how = ("delete", "duplicate", "zero", "insert")[int(rng.integers(4))]
    if how == "delete":
        out = data[:start] + data[stop:]
    elif how == "duplicate":
        out = data[:stop] + data[start:stop] + data[stop:]
    elif how == "zero":
        out = data[:start] + bytes(stop - start) + data[stop:]
    else:
        out = data[:start] + rng.integers(0, 256, stop - start, dtype=np.uint8).tobytes() + data[start:]
    return out, f"{how} [{start}:{stop}]"


def mp4_boxes(data: bytes) -> list[tuple[int, int, bytes]]:
    """``(offset, size, type)`` of every mp4 / mov box, nested ones included (best effort)."""
    boxes: list[tuple[int, int, bytes]] = []

    def walk(start: int, end: int, depth: int) -> None:
        pos = start
        while pos + 8 <= end and depth < 8:
            size, kind = struct.unpack(">I4s", data[pos:pos + 8])
            header = 8
            if size == 1 and pos + 16 <= end:
                size, header = struct.unpack(">Q", data[pos + 8:pos + 16])[0], 16
            elif size == 0:
                size = end - pos
            if size < header or pos + size > end or not all(32 <= c < 127 for c in kind):
                return
            boxes.append((pos, size, kind))
            if kind in _CONTAINER_BOXES:
                walk(pos + header + _CHILDREN_AT.get(kind, 0), pos + size, depth + 1)
            pos += size

    walk(0, len(data), 0)
    return boxes


def _u32_value(rng: Rng, current: int) -> int:
    if rng.random() < 0.3:
        return int(np.clip(current + int(rng.integers(-2, 3)), 0, 0xFFFFFFFF))
    return int(rng.choice(_EXTREME_U32))


def mutate_box_size(data: bytes, rng: Rng, others: Sequence[bytes]) -> tuple[bytes, str]:
    """Rewrite the 32-bit size of one mp4 box (any file: a 32-bit word at a random offset)."""
    boxes = mp4_boxes(data)
    out = bytearray(data)
    if not boxes:
        pos = int(rng.integers(0, max(1, len(out) - 4)))
        out[pos:pos + 4] = struct.pack(">I", int(rng.choice(_EXTREME_U32)))
        return bytes(out), f"u32 at {pos}"
    pos, size, kind = boxes[int(rng.integers(len(boxes)))]
    new = _u32_value(rng, size)
    out[pos:pos + 4] = struct.pack(">I", new)
    return bytes(out), f"{kind.decode('ascii', 'replace')} size {size} -> {new}"


def mutate_box_field(data: bytes, rng: Rng, others: Sequence[bytes]) -> tuple[bytes, str]:
    """Rewrite an integer field inside one mp4 box (counts, sizes, dimensions, offsets)."""
    boxes = [b for b in mp4_boxes(data) if b[2] not in _CONTAINER_BOXES and b[1] >= 12]
    out = bytearray(data)
    if not boxes:  # other containers: an integer field somewhere in the first KiB
        pos = int(rng.integers(0, max(1, min(len(out), 1024) - 4)))
        where = f"field at {pos}"
    else:
        start, size, kind = boxes[int(rng.integers(len(boxes)))]
        pos = start + 8 + int(rng.integers(0, max(1, size - 12)))
        where = f"{kind.decode('ascii', 'replace')}+{pos - start}"
    width = 2 if rng.random() < 0.3 else 4
    old = int.from_bytes(out[pos:pos + width], "big")
    new = _u32_value(rng, old) & (0xFFFF if width == 2 else 0xFFFFFFFF)
    out[pos:pos + width] = new.to_bytes(width, "big")[:len(out) - pos]
    return bytes(out), f"{where}: {old} -> {new}"


def patch_mpeg2_size(data: bytes, width: int, height: int) -> bytes:
    """Every MPEG-1/2 sequence header of ``data`` rewritten to ``width`` x ``height`` (the 12-bit
    fields and, for MPEG-2, the 2-bit size extensions): a cheap stream that claims huge frames."""
    out = bytearray(data)
    i = 0
    while (i := out.find(b"\x00\x00\x01\xb3", i)) >= 0 and i + 7 <= len(out):
        w, h = width & 0xFFF, height & 0xFFF
        out[i + 4] = w >> 4
        out[i + 5] = ((w & 0xF) << 4) | (h >> 8)
        out[i + 6] = h & 0xFF
        j = out.find(b"\x00\x00\x01\xb5", i + 4)
        if 0 <= j <= len(out) - 7 and out[j + 4] >> 4 == 1:  # sequence extension
            out[j + 5] = (out[j + 5] & 0xFE) | ((width >> 13) & 1)
            out[j + 6] = (out[j + 6] & 0x1F) | (((width >> 12) & 1) << 7) | (((height >> 12) & 3) << 5)
        i += 4
    return bytes(out)


def mutate_frame_size(data: bytes, rng: Rng, others: Sequence[bytes]) -> tuple[bytes, str]:
    """Claim another frame size: MPEG-2 sequence headers, else the 16-bit width / height of
    an mp4 sample entry or track header, else a box field."""
    sizes = [(4095, 4095), (16000, 16000), (1, 1), (0, 0), (7696, 4320), (65535, 2)]
    width, height = sizes[int(rng.integers(len(sizes)))]
    if b"\x00\x00\x01\xb3" in data:
        half = len(data) // 2 if rng.random() < 0.5 else 0  # from the middle on: a mid-stream switch
        return data[:half] + patch_mpeg2_size(data[half:], width, height), f"mpeg2 {width}x{height} from {half}"
    entries = [b for b in mp4_boxes(data) if b[2] in (b"avc1", b"mp4v", b"hvc1", b"tkhd")]
    if not entries:
        return mutate_box_field(data, rng, others)
    out = bytearray(data)
    pos, size, kind = entries[int(rng.integers(len(entries)))]
    if kind == b"tkhd":  # 16.16 fixed point at the end of the box
        out[pos + size - 8:pos + size] = struct.pack(">II", (width & 0xFFFF) << 16, (height & 0xFFFF) << 16)
    elif pos + 36 <= len(out):  # VisualSampleEntry: width, height at +32
        out[pos + 32:pos + 36] = struct.pack(">HH", width & 0xFFFF, height & 0xFFFF)
    return bytes(out), f"{kind.decode()} {width}x{height}"


def mutate_text_bytes(data: bytes, rng: Rng, others: Sequence[bytes]) -> tuple[bytes, str]:
    """Invalid UTF-8 inside a run of text (a brand, a tag, a handler or encoder name)."""
    runs, start = [], None
    for i, c in enumerate(data[:65536]):
        if 32 <= c < 127:
            start = i if start is None else start
        else:
            if start is not None and i - start >= 4:
                runs.append((start, i))
            start = None
    if not runs:
        return mutate_bit_flips(data, rng, others)
    early = [r for r in runs if r[0] < 1024]  # brands and tags sit in the headers
    pick = early if early and rng.random() < 0.7 else runs
    a, b = pick[int(rng.integers(len(pick)))]
    out = bytearray(data)
    for pos in rng.integers(a, b, int(rng.integers(1, 5))):
        out[pos] = int(rng.integers(0x80, 0x100))
    return bytes(out), f"text [{a}:{b}]"


def mutate_concat(data: bytes, rng: Rng, others: Sequence[bytes]) -> tuple[bytes, str]:
    """Another seed (or this one) appended: concatenated streams, a second header mid-file."""
    other = others[int(rng.integers(len(others)))] if others else data
    return data + other, f"+ {len(other)} bytes"


def mutate_splice(data: bytes, rng: Rng, others: Sequence[bytes]) -> tuple[bytes, str]:
    """The head of this seed and the tail of another."""
    other = others[int(rng.integers(len(others)))] if others else data
    i, j = int(rng.integers(0, max(1, len(data)))), int(rng.integers(0, max(1, len(other))))
    return data[:i] + other[j:], f"[:{i}] + other[{j}:]"


Mutator = Callable[[bytes, Rng, Sequence[bytes]], tuple[bytes, str]]
MUTATORS: dict[str, Mutator] = {
    "bit_flips": mutate_bit_flips,
    "byte_runs": mutate_byte_runs,
    "truncate": mutate_truncate,
    "ranges": mutate_ranges,
    "box_size": mutate_box_size,
    "box_field": mutate_box_field,
    "frame_size": mutate_frame_size,
    "text_bytes": mutate_text_bytes,
    "concat": mutate_concat,
    "splice": mutate_splice,
}


def make_mutant(seeds: dict[str, bytes], seed: int, case: int) -> Mutant:
    """Case ``case`` of run ``seed``: a seed clip with one to three mutations (deterministic)."""
    rng = np.random.default_rng([seed, case])
    names = sorted(seeds)
    name = names[int(rng.integers(len(names)))]
    data = seeds[name]
    others = [seeds[n] for n in names if n != name]
    applied, details = [], []
    for _ in range(1 if rng.random() < 0.6 else int(rng.integers(2, 4))):
        mutator = sorted(MUTATORS)[int(rng.integers(len(MUTATORS)))]
        data, detail = MUTATORS[mutator](data, rng, others)
        applied.append(mutator)
        details.append(f"{mutator}: {detail}")
    return Mutant(case, name, tuple(applied), "; ".join(details), data)


# -- running a case -------------------------------------------------------------------------

def default_command() -> list[str]:
    """How the fuzzer starts the command line (:func:`pipeline.evaluation.cli_runs.synthstab_command`)."""
    return synthstab_command()


def _child_env() -> dict[str, str]:
    return synthstab_env(OMP_NUM_THREADS=os.environ.get("OMP_NUM_THREADS", "1"))


def run_case(mutant: Mutant, workdir: str | os.PathLike, *, timeout_s: float = 60.0,
             command: Sequence[str] | None = None, rss_limit_mb: float | None = 2048.0) -> CaseResult:
    """Run one mutant through ``stabilize`` then ``score`` and check every promise."""
    from pipeline.core import video_io
    from pipeline.core.errors import VideoError

    prefix = list(command or default_command())
    case_dir = Path(workdir) / f"case{mutant.case:06d}"
    in_dir, out_dir = case_dir / "in", case_dir / "out"
    in_dir.mkdir(parents=True)
    out_dir.mkdir()
    src = in_dir / f"mutant{mutant.suffix}"
    src.write_bytes(mutant.data)
    digest = sha256_file(src)
    out = out_dir / "stable.mp4"
    env = _child_env()

    stab = run_command([*prefix, "stabilize", src, "-o", out, "-q"], timeout_s=timeout_s, cwd=case_dir, env=env)
    problems = [f"stabilize: {p}" for p in cli_problems(stab, max_warnings=1, rss_limit_mb=rss_limit_mb)]
    left = sorted(os.listdir(out_dir))
    if stab.returncode == 0:
        if left != ["stable.mp4"]:
            problems.append(f"stabilize: succeeded but the output folder holds {left}")
        else:
            try:
                if video_io.count_frames(out) < 2:
                    problems.append("stabilize: the output has fewer than 2 frames")
            except VideoError as err:
                problems.append(f"stabilize: the output does not decode ({err})")
    elif left:
        problems.append(f"stabilize: failed but left {left}")
    against = out if stab.returncode == 0 and out.is_file() else src
    score = run_command([*prefix, "score", src, against, "--json"], timeout_s=timeout_s, cwd=case_dir, env=env)
    problems += [f"score: {p}" for p in cli_problems(score, max_warnings=2, rss_limit_mb=rss_limit_mb)]
    if score.returncode == 0:
        try:
            json.loads(score.stdout, parse_constant=refuse_json_constant)
        except ValueError as err:
            problems.append(f"score: --json printed invalid JSON ({err})")
    beside = sorted(os.listdir(in_dir))
    if beside != [src.name]:
        problems.append(f"files appeared beside the input: {beside}")
    if not src.is_file() or sha256_file(src) != digest:
        problems.append("the input file was changed")
    if sorted(os.listdir(case_dir)) != ["in", "out"]:
        problems.append(f"files appeared in the working folder: {sorted(os.listdir(case_dir))}")
    return CaseResult(mutant, stab, score, problems)


# -- a run ----------------------------------------------------------------------------------

@dataclass
class FuzzReport:
    """What a run tried and found."""

    seed: int
    families: tuple[str, ...] = ("bytes",)
    cases: int = 0
    seconds: float = 0.0
    failures: list[CaseResult] = field(default_factory=list)
    outcomes: Counter = field(default_factory=Counter)
    mutators: Counter = field(default_factory=Counter)
    seeds: list[str] = field(default_factory=list)
    peak_rss_mb: float = 0.0
    slowest_s: float = 0.0

    def summary(self) -> str:
        """A few lines: cases, outcomes, failures (with how to replay them)."""
        lines = [f"fuzz: {self.cases} case(s) with seed {self.seed} in {self.seconds:.0f} s over "
                 f"{len(self.seeds)} seed clip(s): {len(self.failures)} failure(s)",
                 "families: " + ", ".join(self.families),
                 "outcomes: " + ", ".join(f"{k}: {v}" for k, v in sorted(self.outcomes.items())),
                 "mutators: " + ", ".join(f"{k}: {v}" for k, v in sorted(self.mutators.items())),
                 f"slowest command {self.slowest_s:.1f} s, peak RSS {self.peak_rss_mb:.0f} MB"]
        for result in self.failures:
            m = result.mutant
            lines.append(f"FAIL case {m.case} ({m.seed_name}; {m.detail}): {'; '.join(result.problems)}")
        return "\n".join(lines)


def run_fuzz(*, cases: int = 100, seed: int = 0, jobs: int = 2, timeout_s: float = 60.0,
             first_case: int = 0, keep_dir: str | os.PathLike | None = None,
             command: Sequence[str] | None = None, rss_limit_mb: float | None = 2048.0,
             families: Sequence[str] = ("bytes",), progress: IO[str] | None = None) -> FuzzReport:
    """Fuzz ``cases`` cases (cases ``first_case`` ... ``first_case + cases - 1`` of ``seed``).

    Parameters
    ----------
    jobs : cases run at once (each runs its two commands one after the other).
    timeout_s : time bound of one command; beyond it the case is a hang.
    keep_dir : copy each failing input (and its stderr) here.
    command : the command-line prefix (default :func:`default_command`; tests plant others).
    rss_limit_mb : peak memory of one command above which the case fails (None: no limit).
    families : of :data:`FAMILIES`; case ``i`` is of family ``families[i % len(families)]``
        (the default, the byte mutants alone, keeps every case of earlier runs).
    progress : a stream for one line per failure as it happens.
    """
    families = tuple(families)
    report = FuzzReport(seed=seed, families=families)
    t0 = time.monotonic()
    with tempfile.TemporaryDirectory(prefix="synthstab-fuzz-") as tmp:
        seeds: dict[str, bytes] = {}
        if "bytes" in families:
            seed_paths = make_seeds(Path(tmp) / "seeds")
            seeds = {name: path.read_bytes() for name, path in seed_paths.items()}
        report.seeds = sorted(seeds)
        work = Path(tmp) / "cases"
        work.mkdir()

        def one(case: int) -> CaseResult:
            family = families[case % len(families)]
            if family == "bytes":
                result = run_case(make_mutant(seeds, seed, case), work, timeout_s=timeout_s, command=command,
                                  rss_limit_mb=rss_limit_mb)
            else:
                scenario = media_fuzz.make_scenario(family, seed, case, Path(tmp) / "build")
                result = media_fuzz.run_scenario(scenario, work, timeout_s=timeout_s, command=command,
                                                 rss_limit_mb=rss_limit_mb)
            if not result.problems:
                shutil.rmtree(work / f"case{case:06d}", ignore_errors=True)
            return result

        lock = threading.Lock()
        with ThreadPoolExecutor(max_workers=max(1, jobs)) as pool:
            for result in pool.map(one, range(first_case, first_case + cases)):
                with lock:
                    report.cases += 1
                    report.outcomes[result.outcome] += 1
                    report.mutators.update(result.mutant.mutators)
                    report.peak_rss_mb = max(report.peak_rss_mb, result.stabilize.peak_rss_mb,
                                             result.score.peak_rss_mb)
                    report.slowest_s = max(report.slowest_s, result.stabilize.seconds, result.score.seconds)
                    if result.problems:
                        report.failures.append(result)
                        if keep_dir is not None:
                            _keep(result, Path(keep_dir))
                        if progress is not None:
                            m = result.mutant
                            print(f"FAIL case {m.case} ({m.seed_name}; {m.detail}): {'; '.join(result.problems)}",
                                  file=progress, flush=True)
    report.seconds = time.monotonic() - t0
    return report


def _keep(result: CaseResult, folder: Path) -> None:
    folder.mkdir(parents=True, exist_ok=True)
    m = result.mutant
    stem = f"case{m.case:06d}"
    (folder / f"{stem}{m.suffix}").write_bytes(m.data)
    (folder / f"{stem}.txt").write_text(
        f"seed clip: {m.seed_name}\nmutations: {m.detail}\nproblems: {'; '.join(result.problems)}\n\n"
        f"$ {' '.join(result.stabilize.command)}\nexit {result.stabilize.returncode}\n{result.stabilize.stderr}\n"
        f"$ {' '.join(result.score.command)}\nexit {result.score.returncode}\n{result.score.stderr}\n")
