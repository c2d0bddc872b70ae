"""Benchmark: our stabilizer against FFmpeg's vid.stab, timed the way a user times them.

Speed. Every timed run is a whole process, start-up included: ``synthstab stabilize`` (this
interpreter running ``-m pipeline.cli``), vid.stab's two ``ffmpeg`` passes (their sum), and
the floor, ``ffmpeg`` decoding the clip and encoding it again and nothing else (the least any
stabilizer that writes H.264 can take). All three encode with x264 ``veryfast`` at crf 18
(:data:`pipeline.evaluation.baselines.OUTPUT_PRESET`, ``OUTPUT_CRF``). Wall time is taken
around each process; CPU time is the process's own user + system time from ``wait4`` (its
threads, and children it waited for). Within each repeat the runs alternate in pairs,
ours then vid.stab for each of our methods (the order of a pair flips every repeat), then
the floor, so load from other processes on a shared machine hits both sides alike; the
table quotes medians over the repeats.

Quality. The field's metrics (residual shake, stability, distortion, cropping) of the
outputs of those same processes, scored against their input, beside the input scored as
its own output (the bar) and the input re-encoded at the outputs' crf (the metric's own
noise): :func:`format_table`.

Inputs: the clips of a folder as they are, or their first ``max_frames`` frames, or scaled to
``sizes`` (``640x360``, ``1920x1080``, ``3840x2160``) first: :func:`pipeline.core.video_io.trim_video`,
which writes the same frames on every call; or generated shaky clips of any size
(:func:`run_synthetic_benchmark`). A clip that cannot be read is a row with its error, and
the others still run. Run it with ``synthstab benchmark``; it is not a test.
"""

from __future__ import annotations

import os
import shutil
import statistics
import subprocess
import sys
import tempfile
import time
from collections.abc import Iterator, Sequence
from contextlib import contextmanager
from dataclasses import dataclass
from pathlib import Path

import numpy as np

from pipeline.core import clips, tables, video_io
from pipeline.core.catalogue import DEFAULT_ESTIMATOR
from pipeline.core.console import print_result
from pipeline.core.errors import SynthstabError
from pipeline.evaluation import baselines, metrics
from pipeline.evaluation.cli_runs import synthstab_command, synthstab_env

DEFAULT_METHODS = (DEFAULT_ESTIMATOR, "klt")  # the default, and the classical tracker beside it
COLUMNS = ("fps", "stability", "shake_px", "distortion", "cropping", "valid")
#: The row of each clip that scores the input itself (its residual shake is the bar).
INPUT = "input"
#: The row that scores the input re-encoded as every output is (x264 at the outputs' crf): a
#: stabilizer that does nothing. How far it lands from the input row is the metric's own
#: noise on that clip (dense fog at 1080p: 31.6 vs 23.5 px), so the check reports the clips
#: shakier than the input and, of those, the ones beyond that noise.
REENCODED = "re-encoded"
#: The crf of our outputs (``stabilize``'s default) and so of the re-encoded row.
OUTPUT_CRF = baselines.OUTPUT_CRF
#: The baseline's name in the rows, and the floor's (decode + encode alone).
VIDSTAB, FLOOR = "vidstab", "floor"
#: A stabilized clip must keep at least this distortion score.
MIN_DISTORTION = 0.95
#: Against vid.stab a clip passes when its shake is no higher at a cropping ratio at most
#: this much below vid.stab's.
CROP_SLACK = 0.02


@contextmanager
def work_folder(out_dir: str | os.PathLike | None, *, prefix: str) -> Iterator[Path]:
    """``out_dir`` (created; kept), or a temporary folder removed afterwards when it is None."""
    if out_dir is not None:
        out = Path(out_dir)
        out.mkdir(parents=True, exist_ok=True)
        yield out
        return
    tmp = tempfile.mkdtemp(prefix=prefix)
    try:
        yield Path(tmp)
    finally:
        shutil.rmtree(tmp, ignore_errors=True)


def _vidstab_wanted(include_vidstab: bool) -> bool:
    """``include_vidstab``, unless ffmpeg lacks vid.stab (then say so once)."""
    if include_vidstab and not baselines.has_vidstab():
        print("ffmpeg with vid.stab not found: skipping the baseline", file=sys.stderr)
        return False
    return include_vidstab


# --------------------------------------------------------------------------- whole processes

@dataclass(frozen=True)
class ProcessRun:
    """One timed run (one or more processes back to back): wall and CPU seconds, or its error;
    the peak resident set (MiB) of its largest process."""

    wall_s: float
    cpu_s: float
    error: str | None = None
    peak_rss_mib: float = float("nan")


def run_process(command: Sequence[str | os.PathLike], *, env: dict[str, str] | None = None) -> ProcessRun:
    """Run ``command`` to its end: wall time around it, CPU time from ``wait4``.

    ``wait4`` reports the child's own user + system time (all its threads, and its own
    children that it waited for), so nothing else on the machine is counted, and its own
    peak RSS (``getrusage(RUSAGE_CHILDREN)`` would be the largest child ever waited for).
    """
    with tempfile.TemporaryFile(mode="w+b") as err:
        t0 = time.perf_counter()
        proc = subprocess.Popen([os.fspath(c) for c in command], stdin=subprocess.DEVNULL,
                                stdout=subprocess.DEVNULL, stderr=err, env=env)
        _, status, usage = os.wait4(proc.pid, 0)
        wall = time.perf_counter() - t0
        proc.returncode = os.waitstatus_to_exitcode(status)  # already reaped: tell Popen
        cpu, rss = usage.ru_utime + usage.ru_stime, usage.ru_maxrss / 1024.0  # Linux: KiB
        if proc.returncode == 0:
            return ProcessRun(wall, cpu, peak_rss_mib=rss)
        err.seek(0)
        lines = [line for line in err.read().decode("utf-8", "replace").splitlines() if line.strip()]
        return ProcessRun(float("nan"), float("nan"), f"exit {proc.returncode}: {(lines or ['no output'])[-1]}", rss)


def _run_all(commands: Sequence[Sequence], env: dict[str, str] | None = None) -> ProcessRun:
    """Commands one after the other (vid.stab's two passes): their summed times, or the first error."""
    wall = cpu = rss = 0.0
    for command in commands:
        run = run_process(command, env=env)
        if run.error:
            return run
        wall, cpu, rss = wall + run.wall_s, cpu + run.cpu_s, max(rss, run.peak_rss_mib)
    return ProcessRun(wall, cpu, peak_rss_mib=rss)


def _runners(source: Path, outputs: dict[str, Path], methods: Sequence[str], *, include_vidstab: bool,
             include_floor: bool) -> dict[str, object]:
    """Name -> a callable doing one whole-process run into ``outputs[name]``."""
    src = source.resolve()  # an absolute path is never read as a protocol URL ("cache:x.mp4")
    env = synthstab_env()
    runners = {}
    for method in methods:
        motion, stabilize_options = split_method(method)
        command = [*synthstab_command(), "stabilize", src, "-o", outputs[method].resolve(), "-q", "--motion", motion,
                   *stabilize_options]
        runners[method] = lambda command=command: run_process(command, env=env)
    if include_vidstab:
        commands = baselines.vidstab_commands(src, outputs[VIDSTAB].resolve(),
                                              outputs[VIDSTAB].with_suffix(".trf").resolve())
        runners[VIDSTAB] = lambda: _run_all(commands)
    if include_floor:
        command = baselines.floor_command(src, outputs[FLOOR].resolve())
        runners[FLOOR] = lambda: run_process(command)
    return runners


#: A method name ending in this runs it in full-frame mode (``stabilize --fill neighbours``;
#: ``+fullfast``: ``--fill neighbours-fast``, placed by the global motion alone).
FULL_FRAME_SUFFIX = "+full"
FAST_FULL_FRAME_SUFFIX = "+fullfast"
ROLLING_SHUTTER_SUFFIX = "+rs"


def split_method(method: str) -> tuple[str, list[str]]:
    """A benchmark method name -> (the ``--motion`` estimator, further ``stabilize`` options):
    ``learned+full`` is the default estimator in full-frame mode, ``learned+rs`` with the
    rolling-shutter correction on (``--rolling-shutter auto``)."""
    if method.endswith(FAST_FULL_FRAME_SUFFIX):
        return method[:-len(FAST_FULL_FRAME_SUFFIX)], ["--fill", "neighbours-fast"]
    if method.endswith(FULL_FRAME_SUFFIX):
        return method[:-len(FULL_FRAME_SUFFIX)], ["--fill", "neighbours"]
    if method.endswith(ROLLING_SHUTTER_SUFFIX):
        return method[:-len(ROLLING_SHUTTER_SUFFIX)], ["--rolling-shutter", "auto"]
    return method, []


def run_order(methods: Sequence[str], repeats: int, *, include_vidstab: bool, include_floor: bool,
              paired: bool = True) -> list[str]:
    """The order of the runs: per repeat, ours then vid.stab for each of our methods (the pair
    reversed on odd repeats), then the floor. ``paired=False`` (nothing is timed, the outputs
    are only scored): each method once, vid.stab once."""
    if not paired:
        return [*methods, *([VIDSTAB] if include_vidstab else []), *([FLOOR] if include_floor else [])]
    order = []
    for rep in range(repeats):
        for method in methods:
            pair = [method, VIDSTAB] if include_vidstab else [method]
            order += pair[::-1] if rep % 2 else pair
        if include_floor:
            order.append(FLOOR)
    return order


def _median(values: Sequence[float]) -> float:
    done = [v for v in values if np.isfinite(v)]
    return float(statistics.median(done)) if done else float("nan")


def time_methods(source: Path, out_dir: Path, *, methods: Sequence[str], repeats: int, include_vidstab: bool,
                 include_floor: bool = True, label: str = "", progress=None,
                 paired: bool = True) -> dict[str, list[ProcessRun]]:
    """Whole-process runs of each method, vid.stab and the floor on ``source`` (:func:`run_order`).

    Every run writes ``out_dir / <stem>.<name>.mp4``; the last run's file stays there (the
    quality part scores it).

    Returns
    -------
    dict name -> its runs, in order.
    """
    progress = progress or sys.stderr
    names = [*methods, *([VIDSTAB] if include_vidstab else []), *([FLOOR] if include_floor else [])]
    outputs = {name: out_dir / f"{source.stem}.{name}.mp4" for name in names}
    runners = _runners(source, outputs, methods, include_vidstab=include_vidstab, include_floor=include_floor)
    runs: dict[str, list[ProcessRun]] = {name: [] for name in names}
    order = run_order(methods, repeats, include_vidstab=include_vidstab, include_floor=include_floor, paired=paired)
    for name in order:
        run = runners[name]()
        runs[name].append(run)
        what = f"failed: {run.error}" if run.error else f"{run.wall_s:.2f} s ({run.cpu_s:.2f} CPU s)"
        print(f"  {label} {name} run {len(runs[name])}: {what}", file=progress)
    return runs


def timing_rows(runs: dict[str, list[ProcessRun]], *, clip: str, condition: str, size: str, frames: int) -> list[dict]:
    """One row per method (ours, ``vidstab``, ``floor``): medians, the runs, and the ratios.

    ``ratio`` is the fps ratio ours / vid.stab (vid.stab's median wall time over ours; higher
    is faster); ``cpu_ratio`` vid.stab's median CPU time over ours (higher: we need less).
    """
    rows = []
    for name, done in runs.items():
        wall, cpu = _median([r.wall_s for r in done]), _median([r.cpu_s for r in done])
        errors = [r.error for r in done if r.error]
        rows.append({"clip": clip, "condition": condition, "size": size, "frames": frames, "method": name,
                     "wall_s": wall, "cpu_s": cpu, "runs_s": [round(r.wall_s, 2) for r in done],
                     "fps": frames / wall if wall > 0 else float("nan"),
                     "cpu_ms_per_frame": 1000 * cpu / frames if frames else float("nan"),
                     "error": errors[0] if errors else None})
    by_name = {r["method"]: r for r in rows}
    base = by_name.get(VIDSTAB)
    for r in rows:
        ours = r["method"] not in (VIDSTAB, FLOOR) and base is not None
        r["ratio"] = base["wall_s"] / r["wall_s"] if ours and r["wall_s"] > 0 else float("nan")
        r["cpu_ratio"] = base["cpu_s"] / r["cpu_s"] if ours and r["cpu_s"] > 0 else float("nan")
    return rows


# --------------------------------------------------------------------------- quality

def _row(clip: str, condition: str, method: str, fps: float, s: metrics.VideoScores | None,
         error: str | None = None, size: str = "") -> dict:
    row = {"clip": clip, "condition": condition, "size": size, "method": method, "fps": fps, "error": error}
    if s is None:
        row.update(stability=float("nan"), shake_px=float("nan"), distortion=float("nan"),
                   cropping=float("nan"), valid=False)
    else:
        row.update(stability=s.stability, shake_px=s.residual_shake_px, distortion=s.distortion,
                   cropping=s.cropping, valid=bool(s.valid))
    return row


def _score_outputs(source: Path, outputs: dict[str, Path]) -> dict[str, metrics.VideoScores | str]:
    """Scores of every output against ``source`` in one pass (each on its own if that fails)."""
    def frames(path: Path):
        return video_io.iter_frames(path)

    try:
        return dict(metrics.score_many(frames(source), {n: frames(p) for n, p in outputs.items()}))
    except (ValueError, SynthstabError):  # one output of another length: score them one by one
        pass
    scored: dict[str, metrics.VideoScores | str] = {}
    for name, path in outputs.items():
        try:
            scored[name] = metrics.score_videos(frames(source), frames(path))
        except (ValueError, SynthstabError) as err:
            scored[name] = f"cannot score: {err}"
    return scored


def quality_rows(source: Path, out_dir: Path, *, clip: str, condition: str, size: str, methods: Sequence[str],
                 outputs: dict[str, Path], errors: dict[str, str | None], fps: dict[str, float],
                 n_frames: int) -> list[dict]:
    """The metric rows of one input: itself, re-encoded, and each output (its error if it has none)."""
    reencoded = out_dir / f"{source.stem}.{REENCODED}.mp4"
    video_io.trim_video(source, reencoded, max_frames=n_frames, crf=OUTPUT_CRF)
    present = {name: path for name, path in outputs.items() if not errors.get(name) and path.is_file()}
    scores = _score_outputs(source, {INPUT: source, REENCODED: reencoded, **present})
    rows = []
    for name in (INPUT, REENCODED, *methods, VIDSTAB):
        if name not in outputs and name not in (INPUT, REENCODED):
            continue
        s = scores.get(name)
        error = errors.get(name) or (s if isinstance(s, str) else None)
        rows.append(_row(clip, condition, name, fps.get(name, float("nan")),
                         s if isinstance(s, metrics.VideoScores) else None, error, size))
    return rows


# --------------------------------------------------------------------------- one input, a folder

def benchmark_input(source: Path, out_dir: Path, *, clip: str, condition: str, size: str, methods: Sequence[str],
                    repeats: int, timing: bool, quality: bool, include_vidstab: bool,
                    progress=None) -> tuple[list[dict], list[dict]]:
    """Timing rows and quality rows of one prepared input (``repeats`` runs each, or one when
    ``timing`` is off: its output is still scored)."""
    frames = video_io.count_frames(source)
    runs = time_methods(source, out_dir, methods=methods, repeats=repeats if timing else 1,
                        include_vidstab=include_vidstab, include_floor=timing, label=f"{clip} {size}",
                        progress=progress, paired=timing)
    times = timing_rows(runs, clip=clip, condition=condition, size=size, frames=frames) if timing else []
    quality_part = []
    if quality:
        names = [*methods, *([VIDSTAB] if include_vidstab else [])]
        outputs = {name: out_dir / f"{source.stem}.{name}.mp4" for name in names}
        errors = {name: next((r.error for r in runs[name] if r.error), None) for name in names}
        fps = {r["method"]: r["fps"] for r in times}
        quality_part = quality_rows(source, out_dir, clip=clip, condition=condition, size=size, methods=methods,
                                    outputs=outputs, errors=errors, fps=fps, n_frames=frames)
    return times, quality_part


@dataclass
class BenchmarkResult:
    """What :func:`run_benchmark` measured: timing rows, quality rows, and the clips that failed."""

    timing: list[dict]
    quality: list[dict]
    failed: list[dict]

    @property
    def benchmarked(self) -> int:
        """Inputs (clip x size) on which at least one method ran."""
        ran = {(r["clip"], r["size"]) for r in [*self.timing, *self.quality]
               if r["method"] not in (INPUT, REENCODED, FLOOR) and not r.get("error")}
        return len(ran)


def _size_label(path: Path) -> str:
    info = video_io.probe_video(path)
    return f"{info.width}x{info.height}"


def parse_sizes(text: str | Sequence[str] | None, option: str = "--sizes") -> list[tuple[str, int, int]]:
    """``"640x360,1920x1080"`` (or a list of such) -> ``[(label, width, height), ...]``; one line if bad."""
    from pipeline.evaluation.shaky_clips import parse_size

    if text is None:
        return []
    items = [s.strip() for s in (text.split(",") if isinstance(text, str) else text) if s.strip()]
    if not items:
        raise SynthstabError(f"{option} needs at least one size like 640x360")
    try:
        return [(s, *parse_size(s)) for s in items]
    except ValueError as err:
        raise SynthstabError(f"{option}: {err}") from None


def check_benchmark_options(*, methods=None, max_frames=None, repeats: int = 1, sizes=None) -> None:
    """Refuse, before any clip is touched, what would fail later (one line each)."""
    from pipeline.core import catalogue

    unknown = [m for m in methods or () if split_method(m)[0] not in catalogue.ESTIMATORS]
    if unknown:
        raise SynthstabError(f"--methods: unknown estimator(s) {', '.join(unknown)} "
                             f"(one of {', '.join(sorted(catalogue.ESTIMATORS))}; add {FULL_FRAME_SUFFIX} or "
                             f"{FAST_FULL_FRAME_SUFFIX} for the full-frame mode)")
    if max_frames is not None and max_frames < 3:
        raise SynthstabError(f"--max-frames must be at least 3 (the scores need 3 frames), got {max_frames}")
    if repeats < 1:
        raise SynthstabError(f"--repeats must be at least 1, got {repeats}")
    parse_sizes(sizes)


def run_benchmark(*, videos=None, methods=None, out_dir=None, max_frames: int | None = None, sizes=None,
                  repeats: int = 3, timing: bool = True, quality: bool = True, include_vidstab: bool = True,
                  markdown: bool = False, progress=None) -> BenchmarkResult:
    """Benchmark every clip of ``videos`` (as it is, trimmed to ``max_frames``, or scaled to each of ``sizes``).

    Parameters
    ----------
    videos : folder of clips (default: :func:`pipeline.core.clips.default_video_folder`).
    methods : our estimators (default :data:`DEFAULT_METHODS`).
    out_dir : keep the inputs and outputs here (default: a temporary folder).
    max_frames : the first frames only; sizes : ``"WxH,..."`` or a list of ``"WxH"``.
    repeats : timed runs per method (medians reported).
    timing, quality : the whole-process timing, the metrics (either may be off; with timing
        off each method runs once, for its output).

    Returns
    -------
    BenchmarkResult (its tables are printed on stdout).
    """
    progress = progress or sys.stderr
    methods = tuple(methods or DEFAULT_METHODS)
    check_benchmark_options(methods=methods, max_frames=max_frames, repeats=repeats, sizes=sizes)
    selected = clips.list_clips(videos)
    if not selected:
        raise SynthstabError(f"no video clips found in '{videos or clips.default_video_folder()}'")
    include_vidstab = _vidstab_wanted(include_vidstab)
    targets = parse_sizes(sizes) or [(None, None, None)]
    result = BenchmarkResult([], [], [])
    with work_folder(out_dir, prefix="synthstab-bench-") as out:
        for clip in selected:
            for label, width, height in targets:
                what = f"{clip.key}" + (f" at {label}" if label else "")
                print(f"benchmarking {what} ({clip.condition})", file=progress)
                try:  # one clip that cannot be read must not hide the others
                    source = clip.path
                    if max_frames or label:  # the same frames for every method, on every call
                        source = out / f"{clip.key}{'.' + label if label else ''}.input.mp4"
                        video_io.trim_video(clip.path, source, max_frames=max_frames,
                                            size=(width, height) if label else None)
                    size = _size_label(source)
                    times, scored = benchmark_input(source, out, clip=clip.key, condition=clip.condition, size=size,
                                                    methods=methods, repeats=repeats, timing=timing,
                                                    quality=quality, include_vidstab=include_vidstab,
                                                    progress=progress)
                except (SynthstabError, OSError) as err:
                    message = str(err) if isinstance(err, SynthstabError) else (err.strerror or str(err))
                    print(f"  {what}: failed: {message}", file=progress)
                    result.failed.append({"clip": clip.key, "condition": clip.condition, "size": label or "",
                                          "method": "-", "error": message})
                    continue
                result.timing += times
                result.quality += scored
    if timing:
        print_result(format_throughput_table([*result.timing, *result.failed], markdown=markdown))
    if quality:
        if timing:
            print_result("")
        print_result(format_table([*result.quality, *result.failed], markdown=markdown))
    return result


# --------------------------------------------------------------------------- tables

def _keys(rows: list[dict], sized: bool = False) -> str:
    """`` (13, 19)``: the clips' numbers (their keys' first field; ``13@640x360`` with sizes), or nothing."""
    names = [r["clip"].split("_")[0] + (f"@{r.get('size', '')}" if sized else "") for r in rows]
    return f" ({', '.join(names)})" if rows else ""


def _mean(values) -> float:
    vals = [float(v) for v in values if v is not None and np.isfinite(float(v))]
    return float(np.mean(vals)) if vals else float("nan")


def _fmt(value) -> str:
    if isinstance(value, bool):
        return "yes" if value else "no"
    if isinstance(value, float):
        return tables.MISSING if not np.isfinite(value) else (f"{value:.1f}" if abs(value) >= 10 else f"{value:.3f}")
    return str(value)


def _render(head: list[str], table: list[list[str]], markdown: bool) -> str:
    if markdown:
        return "\n".join(["| " + " | ".join(head) + " |", "|" + "|".join("---" for _ in head) + "|",
                          *("| " + " | ".join(row) + " |" for row in table)])
    widths = [max(len(str(x)) for x in col) for col in zip(head, *table)]
    return "\n".join("  ".join(str(x).ljust(w) for x, w in zip(row, widths)).rstrip() for row in [head, *table])


def _with_errors(head: list[str], table: list[list[str]], rows: list[dict]) -> tuple[list[str], list[list[str]]]:
    """An ``error`` column when some row has one (a clip or a method that failed)."""
    if not any(r.get("error") for r in rows):
        return head, table
    return [*head, "error"], [[*line, r.get("error") or ""] for line, r in zip(table, rows)]


def format_table(rows: list[dict], *, markdown: bool = False) -> str:
    """Quality rows + per-method means + ours/vid.stab ratios and checks, as text or Markdown.

    ``fps`` is the whole-process fps of the timed runs (frames over the median wall time).
    A row with an ``error`` (a clip that cannot be read, a method that failed) shows it. With
    several sizes of a clip (``--sizes``), each size is an input of its own (a ``size`` column).
    """
    failed = [r for r in rows if r["method"] == "-"]
    rows = [r for r in rows if r["method"] != "-"]
    methods = list(dict.fromkeys(r["method"] for r in rows))
    sized = len({r.get("size", "") for r in rows}) > 1

    def key(r: dict) -> tuple[str, str]:  # one input: a clip at one size
        return r["clip"], r.get("size", "")

    def keys(sel: list[dict]) -> str:
        return _keys(sel, sized)

    head = ["clip", *(["size"] if sized else []), "cond", "method", *COLUMNS]
    listed = [*rows, *failed]
    table = [[r["clip"][:34], *([r.get("size", "")] if sized else []), r["condition"], r["method"],
              *(_fmt(r.get(c, "")) if r["method"] != "-" else "-" for c in COLUMNS)] for r in listed]
    pad = [""] if sized else []
    summary: list[list[str]] = []
    for m in methods:
        sel = [r for r in rows if r["method"] == m]
        summary.append(["MEAN", *pad, "all", m, *(_fmt(_mean([r[c] for r in sel])) for c in COLUMNS)])
    base = {key(r): r for r in rows if r["method"] == VIDSTAB}  # vid.stab's row of each input
    inputs = {key(r): r for r in rows if r["method"] == INPUT}
    noise = {key(r): abs(r["shake_px"] - inputs[key(r)]["shake_px"]) for r in rows
             if r["method"] == REENCODED and key(r) in inputs and np.isfinite(r["shake_px"])}
    if base:
        for m in methods:
            if m in (VIDSTAB, INPUT, REENCODED):
                continue
            ratios = {c: [] for c in COLUMNS if c != "valid"}
            for r in rows:
                if r["method"] == m and key(r) in base:
                    for c in ratios:
                        b = base[key(r)][c]
                        ratios[c].append(r[c] / b if b else float("nan"))
            summary.append(["RATIO", *pad, "ours/vidstab", m,
                            *(_fmt(_mean(ratios[c])) if c in ratios else "" for c in COLUMNS)])
    for m in methods:
        if m in (INPUT, REENCODED):
            continue
        sel = [r for r in rows if r["method"] == m]
        shakier = [r for r in sel if key(r) in inputs
                   and not r["shake_px"] <= inputs[key(r)]["shake_px"]]  # NaN (failed) counts as shakier
        beyond = [r for r in shakier
                  if not r["shake_px"] <= inputs[key(r)]["shake_px"] + noise.get(key(r), 0.0)]
        warped = [r for r in sel if not r["distortion"] >= MIN_DISTORTION]
        summary.append(["CHECK", *pad, "all", m, "", "",
                        f"{len(shakier)} shakier than input{keys(shakier)}, {len(beyond)} beyond re-encode noise"
                        f"{keys(beyond)}", f"{len(warped)} below {MIN_DISTORTION}{keys(warped)}", "", ""])
        if m != VIDSTAB and base:
            # the planner's bar: no shakier than vid.stab at a crop no more than 0.02 tighter
            behind = [r for r in sel if key(r) in base
                      and not (r["shake_px"] <= base[key(r)]["shake_px"]
                               and r["cropping"] >= base[key(r)]["cropping"] - CROP_SLACK)]
            summary.append(["CHECK", *pad, "vs vidstab", m, "", "", f"{len(behind)} behind vid.stab{keys(behind)}",
                            "", "", ""])
    head, table = _with_errors(head, table, listed)
    return _render(head, table + [line + [""] * (len(head) - len(line)) for line in summary], markdown)


def format_throughput_table(rows: list[dict], *, markdown: bool = False) -> str:
    """The timing table: one line per input (clip x size) and our method.

    Columns: frames; our median wall seconds, vid.stab's (its two passes) and the floor's
    (ffmpeg decode + encode alone); ``fps ratio`` ours / vid.stab (higher: we are faster);
    the median CPU seconds of each; our runs. A final ``ALL`` line per method gives the
    median fps ratio over the inputs. Failed clips and methods show their error.
    """
    failed = [r for r in rows if r["method"] == "-"]
    rows = [r for r in rows if r["method"] != "-"]
    head = ["clip", "size", "frames", "method", "ours s", "vid.stab s", "floor s", "fps ratio",
            "ours CPU s", "vid.stab CPU s", "floor CPU s", "runs (s)"]
    groups: dict[tuple[str, str], dict[str, dict]] = {}
    for r in rows:
        groups.setdefault((r["clip"], r["size"]), {})[r["method"]] = r
    listed, table = [], []
    ratios: dict[str, list[float]] = {}
    for (clip, size), by_method in groups.items():
        base, floor = by_method.get(VIDSTAB, {}), by_method.get(FLOOR, {})
        ours = [m for m in by_method if m not in (VIDSTAB, FLOOR)]
        for m in ours:
            r = by_method[m]
            ratios.setdefault(m, []).append(r["ratio"])
            errors = "; ".join(f"{name}: {x['error']}" for name, x in (("ours", r), ("vid.stab", base), ("floor", floor))
                               if x.get("error"))
            listed.append({"error": errors or None})
            table.append([clip[:34], size, str(r["frames"]), m, _fmt(r["wall_s"]), _fmt(base.get("wall_s", float("nan"))),
                          _fmt(floor.get("wall_s", float("nan"))), _fmt(r["ratio"]), _fmt(r["cpu_s"]),
                          _fmt(base.get("cpu_s", float("nan"))), _fmt(floor.get("cpu_s", float("nan"))),
                          " ".join(_fmt(s) for s in r["runs_s"])])
    for r in failed:
        listed.append(r)
        table.append([r["clip"][:34], r.get("size", ""), "-", "-", "-", "-", "-", "-", "-", "-", "-", "-"])
    summary = [["ALL", "", "", m, "", "", "", _fmt(_median(v)), "", "", "", ""] for m, v in ratios.items()
               if len(groups) > 1]
    head, table = _with_errors(head, table, listed)
    return _render(head, table + [line + [""] * (len(head) - len(line)) for line in summary], markdown)


# --------------------------------------------------------------------------- generated clips

SYNTHETIC_SIZES = ("640x360", "1920x1080")


def run_synthetic_benchmark(*, sizes=SYNTHETIC_SIZES, n_frames: int = 150, fps: float = 30.0, repeats: int = 3,
                            methods=("klt",), out_dir=None, include_vidstab=True, markdown=False,
                            seed: int = 0, progress=None) -> list[dict]:
    """Whole-process timing on generated shaky clips (:mod:`pipeline.evaluation.shaky_clips`) of each size.

    Parameters
    ----------
    sizes : ``"WxH"`` strings.
    n_frames, fps : length of each generated clip.
    repeats : runs per method; the table reports the medians.

    Returns
    -------
    list of dict, the timing rows (one per size and method, vid.stab and the floor
    included; also printed as a table).
    """
    from pipeline.evaluation.shaky_clips import write_shaky_video

    progress = progress or sys.stderr
    parsed = parse_sizes(list(sizes), "--synthetic-sizes")
    check_benchmark_options(methods=methods, repeats=repeats)
    if n_frames < 3:
        raise SynthstabError(f"--synthetic-frames must be at least 3, got {n_frames}")
    include_vidstab = _vidstab_wanted(include_vidstab)
    rows: list[dict] = []
    with work_folder(out_dir, prefix="synthstab-throughput-") as out:
        for label, width, height in parsed:
            clip = out / f"shaky_{label}.mp4"
            print(f"generating {clip.name} ({n_frames} frames)", file=progress)
            write_shaky_video(clip, width=width, height=height, n_frames=n_frames, fps=fps, seed=seed)
            runs = time_methods(clip, out, methods=methods, repeats=repeats, include_vidstab=include_vidstab,
                                label=label, progress=progress)
            rows += timing_rows(runs, clip=clip.stem, condition="generated", size=label,
                                frames=video_io.count_frames(clip))
    print_result(format_throughput_table(rows, markdown=markdown))
    return rows
