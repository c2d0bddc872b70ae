"""Command line: ``synthstab stabilize | score | sample | fuzz`` here, the measuring commands
(``benchmark``, ``yardstick``, ``fill-benchmark``, ...) in :mod:`pipeline.cli.measure`, the
shared checks in :mod:`pipeline.cli.checks` (``synthstab COMMAND --help`` for each).

User errors, usage errors included, print one line (``synthstab: error: ...``) and exit
with status 2; no traceback (``--debug`` shows one). Warnings (a damaged input) print one
line each (``synthstab: warning: ...``). Outputs are written atomically; SIGTERM, SIGHUP
and Ctrl-C remove partial output.
"""

from __future__ import annotations

import argparse
import logging
import os
import signal
import sys
from pathlib import Path

from pipeline.cli.checks import VIDEO_SUFFIXES, _check_options, _check_output, _check_writable_file
from pipeline.cli.measure import MEASURE_COMMANDS
from pipeline.core.errors import SynthstabError


def _progress_factory(enabled: bool):
    """``progress(stage, total) -> update(i)`` backed by tqdm on stderr."""
    if not enabled:
        return None
    from tqdm import tqdm

    bars = []

    def factory(stage: str, total: int):
        for bar in bars:
            bar.close()
        bar = tqdm(total=total or None, desc=f"{stage:>6}", unit="frame", file=sys.stderr, leave=True,
                   dynamic_ncols=True)
        bars.append(bar)
        return lambda i: bar.update(1)

    return factory


def cmd_stabilize(args: argparse.Namespace) -> int:
    from pipeline.core.threads import keep_freed_memory, one_blas_thread_from_start

    one_blas_thread_from_start()  # before numpy is imported
    from pipeline import stabilizer
    from pipeline.core import catalogue, video_io

    src_stream, dst_stream = args.input == "-", args.output == "-"
    src, dst = Path(args.input), Path(args.output)
    _check_options(args)
    if args.weights and not catalogue.estimator(args.motion).learned:
        raise SynthstabError("--weights only applies to the learned estimators (--motion learned...)")
    if args.weights:
        _check_weights_folder(Path(args.weights))
    if dst_stream and sys.stdout.isatty():
        raise SynthstabError("'-o -' writes video to standard output, which is a terminal; pipe it on "
                             "(e.g. '| ffplay -') or give a file name")
    if not dst_stream:
        _check_output(dst)
    if args.rrd and (src_stream or dst_stream):
        raise SynthstabError("--rrd reads the input and output videos again; it needs files, not '-'")
    if args.transforms:
        transforms = Path(args.transforms)
        for other, what, stream in ((src, "input", src_stream), (dst, "output", dst_stream)):
            if not stream and video_io.same_file(transforms, other):  # the CSV would overwrite a video
                raise SynthstabError(f"--transforms '{transforms}' is the {what} video; choose another path")
        _check_writable_file(transforms, "--transforms")
    if args.rrd:
        rrd = Path(args.rrd)
        if rrd.suffix.lower() != ".rrd":
            raise SynthstabError(f"--rrd '{rrd}' needs the .rrd extension")
        _check_writable_file(rrd, "--rrd")
        if args.transforms and video_io.same_file(rrd, args.transforms):
            raise SynthstabError(f"--rrd '{rrd}' and --transforms are the same file; choose two paths")
    # opens the input once, parses the crop, refuses output == input, builds the estimator
    # the raw stdin: a read returns what the pipe has, instead of waiting to fill a buffer
    job = stabilizer.prepare_stabilization(sys.stdin.buffer.raw if src_stream else src,
                                           sys.stdout.buffer if dst_stream else dst,
                                           motion_method=args.motion, weights=args.weights,
                                           smoothing=args.smoothing, crop=args.crop, min_crop=args.min_crop,
                                           crf=args.crf, stabilize_zoom=args.stabilize_zoom,
                                           lookahead=args.lookahead, fill_mode=args.fill,
                                           rolling_shutter=args.rolling_shutter)
    keep_freed_memory(job.info.width * job.info.height)  # every frame allocates the same sizes again
    result = stabilizer.run_stabilization(job, progress=_progress_factory(not args.quiet))
    for option, path in (("--transforms", args.transforms), ("--rrd", args.rrd)):
        if not path:
            continue
        try:  # the video is complete by now: say so if a side output still fails (disk full)
            if option == "--transforms":
                stabilizer.write_transforms_csv(path, result)
            else:
                from pipeline.reporting.recording import record_stabilization

                record_stabilization(path, result, src, dst)
        except (OSError, SynthstabError) as err:
            reason = _os_error_text(err) if isinstance(err, OSError) else str(err)
            raise SynthstabError(f"wrote '{dst}', but cannot write {option} '{path}': {reason}") from err
    summary = result.summary()
    if not args.quiet:
        where = "standard output" if dst_stream else str(dst)
        frames = result.frames_written if result.frames_written is not None else summary["frames"]
        framing = (f"full frame ({100 * summary['filled_fraction']:.1f}% filled from neighbours)"
                   if args.fill != "none" else f"crop {summary['crop']:.3f}")
        shutter = ""
        wobble = summary["rolling_shutter_wobble_px"]
        if summary["rolling_shutter_corrected"]:
            shutter = f", rolling shutter {summary['readout_ms']:.0f} ms corrected"
        elif wobble is not None and summary["readout_ms"]:
            from pipeline.stabilizer.shutter import MIN_WOBBLE_PX

            why = (f"its wobble {wobble:.2f} px is too small to correct" if wobble < MIN_WOBBLE_PX
                   else "rows are rectified only with the whole-clip plan: --lookahead clip")
            shutter = f", rolling shutter {summary['readout_ms']:.0f} ms left ({why})"
        codec = ", a block codec's grid seen: motion tracked on deblocked frames" if summary["deblocked"] else ""
        print(f"wrote {where}: {frames} frames, {framing}, "
              f"{summary['failed_pairs']} failed pair(s) bridged{shutter}{codec}", file=sys.stderr)
    return 0


def _check_weights_folder(folder: Path) -> None:
    """``--weights`` must name an existing folder (a file or a typo is said as such)."""
    if not folder.exists():
        raise SynthstabError(f"--weights '{folder}' does not exist; give the folder that holds the checkpoints")
    if not folder.is_dir():
        raise SynthstabError(f"--weights '{folder}' is a file; give the folder that holds it")


def _score_length_check(n_frames: int, original: str) -> None:
    """Refuse a clip too short for the motion scores to mean anything; warn when stability can't.

    From the metric's own definitions (:mod:`pipeline.evaluation.metrics`): residual shake is
    the path's deviation from its centred moving average, whose two end samples are zero by
    construction, so under 3 frames it is 0 px whatever the video (and stability 1.0: a
    perfect, meaningless score). Stability's low-frequency ratio is 1.0 by construction while
    ``n // 2 <= N_LOW_BINS``, i.e. under ``2 * (N_LOW_BINS + 1)`` = 12 frames.
    """
    from pipeline.evaluation import metrics

    if n_frames < 3:
        raise SynthstabError(f"cannot score '{original}': it has {n_frames} frame(s); the motion scores need at "
                             "least 3 (residual shake is 0 by construction below that)")
    stable_from = 2 * (metrics.N_LOW_BINS + 1)
    if n_frames < stable_from:
        logging.getLogger("pipeline.cli").warning(
            f"'{original}' has {n_frames} frames: stability is 1.0 by construction below {stable_from} frames; "
            "read residual shake, cropping and distortion instead")


def cmd_score(args: argparse.Namespace) -> int:
    from pipeline.core import video_io
    from pipeline.core.atomic import strict_json_dumps
    from pipeline.core.console import check_stdout, print_result
    from pipeline.evaluation import metrics

    _check_options(args)
    check_stdout()  # before the work: with stdout closed the scores would go nowhere
    original, stabilized = (video_io.probe_video(p) for p in (args.original, args.stabilized))
    if (original.width, original.height) != (stabilized.width, stabilized.height):
        raise SynthstabError(f"cannot score '{args.stabilized}' against '{args.original}': their frame sizes differ "
                             f"({stabilized.width}x{stabilized.height} vs {original.width}x{original.height}); "
                             "a stabilized video keeps its original's size")
    try:
        scores = metrics.score_videos(video_io.iter_frames(args.original), video_io.iter_frames(args.stabilized),
                                      max_side=args.max_side)
    except ValueError as err:  # e.g. the two videos have different frame counts: the user's input
        if isinstance(err, SynthstabError):
            raise
        raise SynthstabError(f"cannot score '{args.stabilized}' against '{args.original}': {err}") from err
    _score_length_check(scores.n_frames, args.original)
    data = scores.as_dict()
    if args.json:  # strict JSON: a score that could not be computed is null, never NaN
        print_result(strict_json_dumps(data))
    else:
        width = max(len(k) for k in data)
        print_result("\n".join(f"{key:<{width}}  {value:.4f}" if isinstance(value, float) else
                                f"{key:<{width}}  {value}" for key, value in data.items()))
    return 0


#: ``synthstab sample`` options by the keyword of :func:`pipeline.evaluation.sample.make_shaky_frames` they set.
SAMPLE_OPTIONS = {"width": "--width", "height": "--height", "n_frames": "--frames", "seed": "--seed",
                  "shake_px": "--shake-px", "haze": "--haze"}


def cmd_sample(args: argparse.Namespace) -> int:
    from pipeline.evaluation.sample import MIN_FRAMES, check_sample_options, write_shaky_clip

    out = Path(args.output)
    options = dict(width=args.width, height=args.height, n_frames=args.frames, seed=args.seed,
                   shake_px=args.shake_px, haze=args.haze)
    check_sample_options(**options, min_frames=MIN_FRAMES, names=SAMPLE_OPTIONS)  # before any rendering
    _check_output(out)
    write_shaky_clip(out, **options)
    print(f"wrote {out}", file=sys.stderr)
    return 0


def cmd_fuzz(args: argparse.Namespace) -> int:
    from pipeline.core.console import check_stdout, print_result
    from pipeline.evaluation import fuzz

    if args.cases < 1 or args.jobs < 1 or not args.timeout > 0:
        raise SynthstabError("--cases and --jobs must be at least 1 and --timeout positive")
    families = fuzz.parse_families(args.families)
    if args.keep:
        keep = Path(args.keep)
        if keep.exists() and not keep.is_dir():
            raise SynthstabError(f"--keep '{keep}' is not a folder")
    check_stdout()
    report = fuzz.run_fuzz(cases=args.cases, seed=args.seed, jobs=args.jobs, timeout_s=args.timeout,
                           keep_dir=args.keep, families=families, progress=None if args.quiet else sys.stderr)
    print_result(report.summary())
    return 0 if not report.failures else 1


class _UsageError(Exception):
    """argparse's complaint about the command line, raised instead of its usage block."""


class _ArgumentParser(argparse.ArgumentParser):
    """argparse, but a usage error is one line (``main`` prints it); ``--help`` is unchanged."""

    def error(self, message: str):
        raise _UsageError(message)


def _dash_hint(argv: list[str]) -> str:
    """A hint when a word of ``argv`` that starts with '-' looks like a file name."""
    after_end = argv[argv.index("--") + 1:] if "--" in argv else []
    for word in argv:
        if (word.startswith("-") and word not in ("-", "--") and word not in after_end
                and (os.path.exists(word) or Path(word).suffix.lower() in VIDEO_SUFFIXES)):
            return (f" ('{word}' starts with '-', so it reads as an option: write it as './{word}', "
                    "or after '--', which ends the options)")
    return ""


def _args_stabilize(p: argparse.ArgumentParser) -> None:
    from pipeline.core.catalogue import DEFAULT_ESTIMATOR as DEFAULT_METHOD
    from pipeline.core.catalogue import ESTIMATORS
    from pipeline.core.catalogue import SMOOTHERS
    from pipeline.core.catalogue import DEFAULT_SMOOTHER as DEFAULT_SMOOTHING
    from pipeline.stabilizer.options import MIN_CROP_RATIO
    from pipeline.stabilizer.options import DEFAULT_MIN_CROP, DEFAULT_ROLLING_SHUTTER

    p.add_argument("input", help="shaky input video, or '-' to read a stream (Matroska, NUT, MPEG-TS...) "
                   "from standard input")
    p.add_argument("-o", "--output", required=True, help="output video (.mp4, .mkv, .mov, .avi, .nut), "
                   "or '-' to write Matroska to standard output")
    p.add_argument("--motion", default=DEFAULT_METHOD, choices=sorted(ESTIMATORS), help="pair-motion estimator")
    p.add_argument("--weights", metavar="DIR", help="folder with the checkpoints of the learned estimators "
                   "(f_fit.pt for 'learned', f_tr.pt + f_rs.pt for 'learned-paper', ...; default: assets/models)")
    p.add_argument("--smoothing", default=DEFAULT_SMOOTHING, choices=sorted(SMOOTHERS), help="trajectory smoother")
    p.add_argument("--crop", default="auto",
                   help=f"'auto' (the knee of the clip's shake-vs-crop curve) or a ratio in [{MIN_CROP_RATIO}, 1]")
    p.add_argument("--min-crop", type=float, default=DEFAULT_MIN_CROP, help="smallest ratio 'auto' may pick")
    p.add_argument("--fill", choices=("none", "neighbours", "neighbours-fast"), default="none",
                   help="'neighbours': keep the full frame, filling the border a correction uncovers from "
                        "motion-compensated neighbouring frames, each aligned by the parallax the global motion "
                        "leaves (--crop is then the fillable margin); 'neighbours-fast': placed by the global "
                        "motion alone (faster, seams on 3-D scenes)")
    p.add_argument("--rolling-shutter", default=DEFAULT_ROLLING_SHUTTER, metavar="off|auto|MS",
                   help="'auto' (default): estimate the camera's readout and, where its wobble shows, rectify "
                        "each row (jello); a known readout in milliseconds; 'off': one similarity a frame")
    p.add_argument("--stabilize-zoom", default="auto", choices=("auto", "on", "off"),
                   help="smooth the zoom too: 'auto' (default) unless its jitter looks like parallax "
                   "rather than hand shake")
    p.add_argument("--lookahead", default="auto", metavar="SECONDS",
                   help="seconds of video seen after a frame before it is written: bounds the delay and "
                   "the memory ('auto': 2 for a file, 1 for a stream; 'clip': the whole clip, every frame "
                   "held in memory)")
    p.add_argument("--transforms", metavar="FILE", help="write per-frame motion and trajectories as CSV")
    p.add_argument("--rrd", metavar="FILE", help="write a Rerun recording (trajectories, envelopes, frames); "
                   "open it with .venv/bin/rerun FILE")
    p.add_argument("--crf", type=int, default=18, help="x264 quality (lower is better)")
    p.add_argument("-q", "--quiet", action="store_true", help="no progress bars")
    p.set_defaults(func=cmd_stabilize)


def _args_score(p: argparse.ArgumentParser) -> None:
    from pipeline.evaluation.metrics import DEFAULT_MAX_SIDE

    p.add_argument("original")
    p.add_argument("stabilized")
    p.add_argument("--json", action="store_true", help="print JSON")
    # the metric's own analysis size, so the CLI and library scores cannot drift apart
    p.add_argument("--max-side", type=int, default=DEFAULT_MAX_SIDE,
                   help=f"frames are scored at this longer side (default: {DEFAULT_MAX_SIDE})")
    p.set_defaults(func=cmd_score)


def _args_sample(p: argparse.ArgumentParser) -> None:
    p.add_argument("output")
    p.add_argument("--width", type=int, default=480, help="frame width, at least 2 (an odd size is written as 4:4:4)")
    p.add_argument("--height", type=int, default=270, help="frame height, at least 2")
    p.add_argument("--frames", type=int, default=144, help="number of frames, at least 2")
    p.add_argument("--seed", type=int, default=0, help="an integer >= 0: the same seed gives the same clip")
    p.add_argument("--shake-px", type=float, default=6.0, help="shake amplitude in pixels (>= 0)")
    p.add_argument("--haze", type=float, default=0.0, help="uniform fog in [0, 1)")
    p.set_defaults(func=cmd_sample)


def _args_fuzz(p: argparse.ArgumentParser) -> None:
    from pipeline.evaluation.fuzz import FAMILIES

    p.add_argument("--cases", type=int, default=200, help="cases to try")
    p.add_argument("--seed", type=int, default=0, help="case i of seed S is always the same case")
    p.add_argument("--families", nargs="+", default=["all"], metavar="FAMILY",
                   help=f"which cases: {', '.join(FAMILIES)}, or all (default); cases take the families in turn")
    p.add_argument("--jobs", type=int, default=max(1, min(4, os.cpu_count() or 1)), help="cases run at once")
    p.add_argument("--timeout", type=float, default=60.0, help="seconds one command may take (else: a hang)")
    p.add_argument("--keep", metavar="DIR", default=None, help="copy each failing case here, to reproduce it")
    p.add_argument("-q", "--quiet", action="store_true", help="no per-failure lines while running")
    p.set_defaults(func=cmd_fuzz)


#: Every command: the keywords of its sub-parser (help, description) and the function that adds
#: its arguments. Only the command being run has its arguments built (each builder imports what
#: its defaults come from), so ``synthstab stabilize`` does not import what ``score`` needs.
COMMANDS = {
    "stabilize": (dict(help="stabilize a video (a file, or a live stream with '-')"), _args_stabilize),
    "score": (dict(help="score a stabilized video against its original"), _args_score),
    "sample": (dict(help="render the embedded synthetic shaky sample clip"), _args_sample),
    **MEASURE_COMMANDS,
    "fuzz": (dict(help="seeded fuzzing of 'stabilize' and 'score': damaged bytes, timestamps, "
                       "aspect, stream layouts and file names"), _args_fuzz),
}


def _command_of(argv: list[str]) -> str | None:
    """The command word of ``argv`` (the first word that is not a global option), if known."""
    for word in argv:
        if word in COMMANDS:
            return word
        if not word.startswith("-"):
            return None
    return None


def build_parser(command: str | None = None) -> argparse.ArgumentParser:
    """The ``synthstab`` parser; with ``command``, only that command's arguments are built
    (the others are listed, with their help, for ``synthstab --help`` and usage errors)."""
    parser = _ArgumentParser(prog="synthstab", description="Video stabilization that holds up in bad weather.")
    parser.add_argument("--debug", action="store_true", help="show tracebacks")
    sub = parser.add_subparsers(dest="command", required=True)
    for name, (keywords, add_arguments) in COMMANDS.items():
        p = sub.add_parser(name, **keywords)
        if command is None or command == name:
            add_arguments(p)
    return parser


class _Terminated(BaseException):
    """SIGTERM or SIGHUP, raised in the main thread so ``with`` blocks remove their partial outputs."""

    def __init__(self, signum: int):
        super().__init__(signum)
        self.signum = signum


def _on_signal(signum, frame):
    raise _Terminated(signum)


#: Signals that end a run like Ctrl-C does: partial outputs removed, exit 128 + signal.
_HANDLED_SIGNALS = tuple(getattr(signal, name) for name in ("SIGTERM", "SIGHUP") if hasattr(signal, name))


class _Warnings(logging.Handler):
    """Collects the pipeline's warnings (a damaged input), each once, for the end of a run:
    a run that succeeds prints them as ``synthstab: warning: ...`` lines; a run that fails
    folds the first into its one error line."""

    def __init__(self):
        super().__init__(logging.WARNING)
        self.messages: list[str] = []

    def emit(self, record: logging.LogRecord) -> None:
        message = _one_line(record.getMessage())
        if message not in self.messages:
            self.messages.append(message)

    def error_suffix(self) -> str:
        return f" (also: {self.messages[0]})" if self.messages else ""

    def flush_to(self, stream) -> None:
        for message in self.messages:
            print(f"synthstab: warning: {message}", file=stream)


def _one_line(text: object, limit: int = 600) -> str:
    """A message on one line (OpenCV and others put newlines in theirs), at most ``limit`` chars."""
    line = " ".join(str(text).split())
    return line if len(line) <= limit else line[: limit - 3] + "..."


def _os_error_text(err: OSError) -> str:
    where = f" '{err.filename}'" if getattr(err, "filename", None) else ""
    return f"{err.strerror or err}{where}"


def main(argv: list[str] | None = None) -> int:
    argv = sys.argv[1:] if argv is None else list(argv)
    parser = build_parser(_command_of(argv) or "")
    try:
        args = parser.parse_args(argv)
    except _UsageError as err:  # one line, with the valid choices argparse names
        message = _one_line(err)
        if message.endswith("required: command"):
            commands = next(a for a in parser._actions if isinstance(a, argparse._SubParsersAction)).choices
            message += f" (one of {', '.join(commands)}; synthstab COMMAND --help)"
        print(f"synthstab: error: {message}{_dash_hint(argv)}", file=sys.stderr)
        raise SystemExit(2) from None
    previous = {}
    for signum in _HANDLED_SIGNALS:
        try:  # only the main thread may install handlers (tests call main() from others)
            previous[signum] = signal.signal(signum, _on_signal)
        except ValueError:
            pass
    # Warnings of the pipeline (a damaged input): one line each at the end, or in the error.
    warnings = _Warnings()
    logger = logging.getLogger("pipeline")
    logger.addHandler(warnings)
    try:
        code = args.func(args)
        warnings.flush_to(sys.stderr)
        return code
    except SynthstabError as err:
        if args.debug:
            raise
        print(_one_line(f"synthstab: error: {err}{warnings.error_suffix()}", limit=1000), file=sys.stderr)
        return 2
    except OSError as err:  # disk full, permissions, ...: the environment, not a bug
        if args.debug:
            raise
        print(_one_line(f"synthstab: error: {_os_error_text(err)}{warnings.error_suffix()}", limit=1000),
              file=sys.stderr)
        return 2
    except KeyboardInterrupt:
        print("synthstab: interrupted", file=sys.stderr)
        return 130
    except _Terminated as sig:
        print("synthstab: terminated" if sig.signum == signal.SIGTERM else
              f"synthstab: terminated ({signal.Signals(sig.signum).name})", file=sys.stderr)
        return 128 + sig.signum
    except MemoryError:
        print("synthstab: error: out of memory", file=sys.stderr)
        return 1
    except Exception as err:  # a bug, not the user's fault: still one line unless --debug
        if args.debug:
            raise

        print(_one_line(f"synthstab: internal error: {type(err).__name__}: {err}") +
              " (rerun with --debug for a traceback)", file=sys.stderr)
        return 1
    finally:
        logger.removeHandler(warnings)
        for signum, handler_before in previous.items():
            signal.signal(signum, handler_before)
