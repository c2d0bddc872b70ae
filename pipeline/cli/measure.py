"""The measuring commands: ``benchmark``, ``memory-benchmark``, ``affine-benchmark``,
``render-benchmark``, ``yardstick``, ``crop-curve``, ``live-benchmark``, ``fill-benchmark``, ``rolling-shutter``,
``flow-accuracy``.

Each has a handler (``cmd_*``) and an argument builder (``_args_*``); both import what they
need when they run, so ``synthstab stabilize`` loads none of it.
"""

from __future__ import annotations

import argparse
import sys
from pathlib import Path

from pipeline.cli.checks import _check_options, _check_writable_file
from pipeline.core.errors import SynthstabError


def cmd_benchmark(args: argparse.Namespace) -> int:
    from pipeline.core.console import check_stdout
    from pipeline.evaluation.benchmark import check_benchmark_options, run_benchmark, run_synthetic_benchmark

    # every option before the first clip: a bad one must not fail minutes into the run
    check_benchmark_options(methods=args.methods, max_frames=args.max_frames, repeats=args.repeats, sizes=args.sizes)
    if args.no_timing and args.no_quality:
        raise SynthstabError("--no-timing and --no-quality together leave nothing to measure")
    check_stdout()
    if args.synthetic_sizes:  # whole-process timing on generated clips instead of the real folder
        if args.sizes or args.max_frames or args.no_timing:
            raise SynthstabError("--synthetic-sizes times generated clips: it takes no --sizes, --max-frames "
                                 "or --no-timing (use --synthetic-frames for their length)")
        run_synthetic_benchmark(sizes=args.synthetic_sizes.split(","), n_frames=args.synthetic_frames,
                                repeats=args.repeats, methods=args.methods or ("klt",), out_dir=args.out,
                                include_vidstab=not args.no_vidstab, markdown=args.markdown)
        return 0
    result = run_benchmark(videos=args.videos, methods=args.methods, out_dir=args.out, max_frames=args.max_frames,
                           sizes=args.sizes, repeats=args.repeats, timing=not args.no_timing,
                           quality=not args.no_quality, include_vidstab=not args.no_vidstab, markdown=args.markdown)
    if not result.benchmarked:  # the table above lists every clip with its error
        raise SynthstabError(f"nothing could be benchmarked: all {len(result.failed) or 'the'} clip(s) failed "
                             "(the table lists each with its error)")
    return 0


def cmd_memory_benchmark(args: argparse.Namespace) -> int:
    import math

    from pipeline.core import catalogue
    from pipeline.core.console import check_stdout
    from pipeline.evaluation.memory_benchmark import run_memory_benchmark
    from pipeline.evaluation.shaky_clips import parse_size

    if not all(math.isfinite(s) and s > 0 for s in args.seconds):
        raise SynthstabError(f"--seconds must be positive numbers, got {' '.join(map(str, args.seconds))}")
    if not (math.isfinite(args.fps) and args.fps > 0):
        raise SynthstabError(f"--fps must be a positive number, got {args.fps}")
    if args.motion not in catalogue.ESTIMATORS:
        raise SynthstabError(f"--motion: unknown estimator '{args.motion}' "
                             f"(one of {', '.join(sorted(catalogue.ESTIMATORS))})")
    try:
        parse_size(args.size)
    except ValueError as err:
        raise SynthstabError(f"--size: {err}") from None
    check_stdout()
    run_memory_benchmark(seconds=args.seconds, size=args.size, fps=args.fps, out_dir=args.out,
                         motion=args.motion, markdown=args.markdown)
    return 0


def cmd_affine_benchmark(args: argparse.Namespace) -> int:
    from pipeline.core import clips
    from pipeline.core.layout import Layout, SyntheticVideo
    from pipeline.estimation.factory import CLASSICAL_METHODS, LEARNED_VARIANTS
    from pipeline.evaluation import affine_benchmark
    from pipeline.silver import datasets

    if args.json_out:
        _check_writable_file(Path(args.json_out))
    profile = datasets.active_profile()
    root = Path(args.synthetic) if args.synthetic else Layout.at().synthetic_root(profile.name)
    videos = [SyntheticVideo(root / k) for k in datasets.dataset_keys("adverse_test", profile)]
    synthetic = [v.folder for v in videos if v.gt_motion.is_file()]
    real = [c.path for c in clips.list_clips(args.videos)] if not args.no_real else []
    if not synthetic and not real:
        raise SynthstabError(f"nothing to evaluate: no rendered adverse_test videos under '{root}' and no real clips")
    methods = args.methods or [*CLASSICAL_METHODS, *LEARNED_VARIANTS]
    affine_benchmark.run(synthetic_dirs=synthetic, real_clips=real, methods=methods, weights=args.weights,
                         pairs_per_clip=args.pairs_per_clip, json_path=args.json_out)
    return 0


def cmd_flow_accuracy(args: argparse.Namespace) -> int:
    import json
    import tempfile

    from tqdm import tqdm

    from pipeline.core import clips
    from pipeline.core.atomic import atomic_write_text
    from pipeline.core.console import print_result
    from pipeline.core.layout import Layout, SyntheticVideo
    from pipeline.evaluation import flow_accuracy
    from pipeline.silver import datasets
    from pipeline.silver.generate import render_video

    if args.json:
        _check_writable_file(Path(args.json))
    if args.per_video < 1 or args.pairs_per_clip < 0:
        raise SynthstabError("flow-accuracy needs --per-video >= 1 and --pairs-per-clip >= 0")
    profile = datasets.active_profile()
    root = Path(args.synthetic or args.out or tempfile.mkdtemp(prefix="synthstab-flow-"))
    dirs = []
    if not args.no_synthetic:
        recipes = flow_accuracy.held_out_recipes(profile)
        if args.synthetic is None:  # a storage root's held-out renders, when there
            stored = Layout.at().synthetic_root(profile.name)
            for r in recipes:
                if SyntheticVideo(stored / r.name).camera.is_file():
                    dirs.append(stored / r.name)
            recipes = [r for r in recipes if stored / r.name not in dirs]
        for r in tqdm(recipes, desc="render held-out", unit="video", disable=args.quiet, leave=False):
            folder = root / r.name
            if not SyntheticVideo(folder).camera.is_file():
                render_video(r, folder)
            dirs.append(folder)
    real = [c.path for c in clips.list_clips(args.videos)] if args.pairs_per_clip else []
    results = {}
    for bed, pairs in flow_accuracy.flow_beds(dirs, real, per_video=args.per_video,
                                              pairs_per_clip=args.pairs_per_clip).items():
        with tqdm(desc=f"flow {bed}", unit="pair", disable=args.quiet, leave=False) as bar:
            errors = flow_accuracy.evaluate(pairs, args.methods, weights=args.weights, progress=bar.update)
        print_result(f"\n{flow_accuracy.BED_TITLES[bed]}: mean end-point error, px\n\n" +
                     flow_accuracy.format_table(errors, markdown=args.markdown))
        results[bed] = flow_accuracy.summarize(errors)
    if not results:
        raise SynthstabError("nothing to evaluate: no held-out Silver videos and no real clips")
    if args.json:
        atomic_write_text(Path(args.json), json.dumps(results, indent=2))
    return 0


def cmd_render_benchmark(args: argparse.Namespace) -> int:
    from pipeline.evaluation.render_benchmark import run

    if args.jobs < 1 or args.frames < 2:
        raise SynthstabError("render-benchmark needs --jobs >= 1 and --frames >= 2")
    run(n_frames=args.frames, jobs=args.jobs, sizes=not args.paper_only)
    return 0


def cmd_yardstick(args: argparse.Namespace) -> int:
    from pipeline.evaluation import yardstick
    from pipeline.evaluation.shaky_clips import parse_size

    if args.json:
        _check_writable_file(Path(args.json))
    width, height = parse_size(args.size)
    yardstick.run_yardstick(methods=args.methods, conditions=args.conditions, n_scenes=args.scenes,
                            scenes=args.scene or None, videos=args.videos, seed=args.seed, width=width,
                            height=height, n_frames=args.frames, weights=args.weights, json_path=args.json,
                            out_dir=args.out, verify=not args.no_verify, keep_videos=args.keep_videos,
                            lookahead=args.lookahead)
    return 0


def cmd_crop_curve(args: argparse.Namespace) -> int:
    import tempfile

    from pipeline.core import video_io
    from pipeline.core.console import check_stdout, print_result
    from pipeline.evaluation import crop_curve
    from pipeline.stabilizer.plan import check_crop_ratio

    if args.max_frames != 0 and args.max_frames < 3:
        raise SynthstabError(f"--max-frames must be 0 (all frames) or at least 3 (the scores need 3), "
                             f"got {args.max_frames}")
    src = Path(args.input)
    video_io.probe_video(src)
    for option, path in (("--plot", args.plot), ("--json", args.json)):
        if path:  # before minutes of work, not after
            _check_writable_file(Path(path), option)
    for crop in args.crops:
        check_crop_ratio(crop, "--crops")
    check_stdout()
    with tempfile.TemporaryDirectory(prefix="synthstab-crop-curve-") as work:
        source = src
        if args.max_frames:
            source = Path(work) / "input.mp4"
            video_io.trim_video(src, source, max_frames=args.max_frames)
        frames = video_io.probe_video(source).frame_count or None  # 0: the container does not say
        rows = crop_curve.crop_curve(source, work, crops=args.crops, motion_method=args.motion,
                                     include_vidstab=not args.no_vidstab)
    if args.json:
        crop_curve.write_json(args.json, rows, clip=src.name, motion=args.motion, frames=frames)
        print(f"json: {args.json}", file=sys.stderr)
    text = crop_curve.format_rows(rows)
    verdict = crop_curve.passes_below(rows)
    if verdict is not None:
        text += (f"\n\nsteadier than vid.stab at a cropping within {crop_curve.CROP_MARGIN} of its own: "
                 f"{'yes' if verdict else 'no'}")
    print_result(text)
    if args.plot:
        crop_curve.save_plot(crop_curve.plot_crop_curve(rows, title=src.name), args.plot)
        print(f"plot: {args.plot}", file=sys.stderr)
    return 0


def cmd_live_benchmark(args: argparse.Namespace) -> int:
    from pipeline.core import clips
    from pipeline.evaluation import live_benchmark
    from pipeline.evaluation.shaky_clips import parse_size

    size = parse_size(args.size) if args.size else None
    if args.frames < 2:
        raise SynthstabError(f"--frames must be at least 2, got {args.frames}")
    sources = [Path(p) for p in args.inputs] or [c.path for c in clips.list_clips(None)]
    rows = []
    for source in sources:
        for lookahead in args.lookahead:
            run = live_benchmark.run_live(source, lookahead_s=lookahead, size=size, max_frames=args.frames,
                                          realtime=not args.as_fast_as_possible)
            rows.append(run.summary())
            if not args.quiet:
                print(f"{source.name}: lookahead {lookahead} s, p95 latency {rows[-1]['latency_p95_s']} s",
                      file=sys.stderr)
    print(live_benchmark.format_rows(rows, markdown=args.markdown))
    return 0


def cmd_fill_benchmark(args: argparse.Namespace) -> int:
    from pipeline.evaluation import fill_quality, fill_tables
    from pipeline.evaluation.shaky_clips import parse_size

    try:
        width, height = parse_size(args.size)
    except ValueError as err:
        raise SynthstabError(f"--size: {err}") from None
    fill_quality.check_options(conditions=args.conditions, n_scenes=args.scenes, width=width, height=height,
                               n_frames=args.frames, motion_method=args.motion)
    _check_options(args)  # --lookahead, before minutes of rendering
    if args.json:
        _check_writable_file(Path(args.json), "--json")
    if args.silver:  # held-out Silver, filmed on a larger sensor: 3-D scenes, parallax, movers
        from pipeline.evaluation.silver_fill import run_silver_fill

        results = run_silver_fill(conditions=args.conditions, n_frames=args.frames, width=width, height=height,
                                  seed=args.seed, markdown=args.markdown, json_path=args.json)
        print(results["table"])
        return 0
    results = fill_quality.run_fill_benchmark(conditions=args.conditions, n_scenes=args.scenes,
                                              scenes=args.scene or None, videos=args.videos, seed=args.seed,
                                              width=width, height=height, n_frames=args.frames,
                                              motion_method=args.motion, weights=args.weights,
                                              oracle=not args.no_oracle, lookahead=args.lookahead,
                                              json_path=args.json, quiet=args.quiet)
    print(fill_tables.format_tables(results, markdown=args.markdown))
    if args.json:
        print(f"json: {args.json}", file=sys.stderr)
    return 0


def _args_benchmark(p: argparse.ArgumentParser) -> None:
    from pipeline.core.catalogue import DEFAULT_ESTIMATOR as DEFAULT_METHOD

    p.add_argument("--videos", default=None, help="folder of clips (default: $SYNTHSTAB_REAL_VIDEOS, else the embedded sample)")
    p.add_argument("--methods", nargs="+", default=None, help="our motion estimators to run "
                   f"(default: {DEFAULT_METHOD} klt); a name ending in '+full' runs it full-frame "
                   f"(--fill neighbours), e.g. {DEFAULT_METHOD}+full")
    p.add_argument("--out", default=None, help="folder for inputs and outputs, kept (default: a temp folder)")
    p.add_argument("--max-frames", type=int, default=None, help="use the first N frames of each clip (N >= 3; "
                   "a re-encode at crf 12 that writes the same frames on every call)")
    p.add_argument("--sizes", metavar="WxH,...", default=None,
                   help="scale each clip to these sizes first (e.g. 640x360,1920x1080,3840x2160; cover and centre-crop, "
                        "a portrait clip stays portrait)")
    p.add_argument("--repeats", type=int, default=3, help="timed runs per method (the median is reported)")
    p.add_argument("--no-timing", action="store_true", help="run each method once and report only the metrics")
    p.add_argument("--no-quality", action="store_true", help="timing only: do not score the outputs")
    p.add_argument("--no-vidstab", action="store_true")
    p.add_argument("--markdown", action="store_true", help="print Markdown tables")
    p.add_argument("--synthetic-sizes", metavar="WxH,...", default=None,
                   help="time generated shaky clips of these sizes (e.g. 640x360,1920x1080) instead of the "
                        "clip folder")
    p.add_argument("--synthetic-frames", type=int, default=150, help="frames per generated clip")
    p.set_defaults(func=cmd_benchmark)


def _args_memory_benchmark(p: argparse.ArgumentParser) -> None:
    p.add_argument("--seconds", type=float, nargs="+", default=[10.0, 60.0], help="clip lengths in seconds")
    p.add_argument("--size", default="1920x1080", help="frame size WxH")
    p.add_argument("--fps", type=float, default=30.0)
    p.add_argument("--motion", default="klt", help="motion estimator passed to stabilize")
    p.add_argument("--out", default=None, help="folder for the clips, reused when run again (default: a temp folder)")
    p.add_argument("--markdown", action="store_true", help="print a Markdown table")
    p.set_defaults(func=cmd_memory_benchmark)


def _args_affine_benchmark(p: argparse.ArgumentParser) -> None:
    p.add_argument("--synthetic", default=None, help="folder of rendered synthetic videos "
                   "(default: <storage>/synthetic/<profile>)")
    p.add_argument("--videos", default=None, help="folder of real clips (default: $SYNTHSTAB_REAL_VIDEOS, else the embedded sample)")
    p.add_argument("--no-real", action="store_true", help="skip the real-frames test bed")
    p.add_argument("--methods", nargs="+", default=None, help="estimators (default: all classical + learned)")
    p.add_argument("--weights", default=None, help="folder with the learned estimators' checkpoints "
                   "(default: assets/models)")
    p.add_argument("--pairs-per-clip", type=int, default=6)
    p.add_argument("--json-out", metavar="FILE", default=None,
                   help="also write the errors as JSON (the report's affine accuracy, paper Table 5, reads "
                        "data/metrics/affine_accuracy.json)")
    p.set_defaults(func=cmd_affine_benchmark)


def _args_flow_accuracy(p: argparse.ArgumentParser) -> None:
    from pipeline.estimation.dense_flow import FLOW_METHODS
    from pipeline.evaluation.flow_accuracy import DEFAULT_METHODS

    p.add_argument("--synthetic", default=None, help="folder of rendered held-out videos (rendered there when "
                   "missing; default: the storage root's, else --out)")
    p.add_argument("--out", default=None, help="folder to render missing held-out videos into (default: a temp folder)")
    p.add_argument("--no-synthetic", action="store_true", help="skip held-out Silver")
    p.add_argument("--videos", default=None, help="folder of real clips (default: $SYNTHSTAB_REAL_VIDEOS, else the embedded sample)")
    p.add_argument("--pairs-per-clip", type=int, default=4, help="real frames per clip (0: skip the real bed)")
    p.add_argument("--per-video", type=int, default=8, help="pairs per held-out video")
    p.add_argument("--methods", nargs="+", default=list(DEFAULT_METHODS), choices=list(FLOW_METHODS),
                   help="flow methods")
    p.add_argument("--weights", default=None, help="SilverFlow checkpoint (default: assets/models/f_flow.pt)")
    p.add_argument("--json", metavar="FILE", default=None, help="also write the mean EPEs as JSON")
    p.add_argument("--markdown", action="store_true", help="print Markdown tables")
    p.add_argument("-q", "--quiet", action="store_true", help="no progress bars")
    p.set_defaults(func=cmd_flow_accuracy)


def _args_render_benchmark(p: argparse.ArgumentParser) -> None:
    p.add_argument("--frames", type=int, default=24, help="frames rendered per measurement")
    p.add_argument("--jobs", type=int, default=2,
                   help="processes side by side for the paper-profile projection (partitions in parallel)")
    p.add_argument("--paper-only", action="store_true", help="skip the per-size table; only the paper projection")
    p.set_defaults(func=cmd_render_benchmark)


def _args_yardstick(p: argparse.ArgumentParser) -> None:
    from pipeline.core.conditions import CONDITIONS, HARD_CONDITIONS

    p.add_argument("--methods", nargs="+", default=["klt", "learned", "vid.stab"],
                   help="estimators (any --motion name) and/or vid.stab")
    p.add_argument("--conditions", nargs="+", default=list(CONDITIONS),
                   help=f"conditions to render: {', '.join(CONDITIONS)} (the default), or the harder "
                        f"{', '.join(HARD_CONDITIONS)} (older names such as 'clean' are read too)")
    p.add_argument("--scenes", type=int, default=3, help="stills drawn from the clip folder")
    p.add_argument("--scene", action="append", default=None, metavar="KEY", help="take this clip's still (repeatable)")
    p.add_argument("--videos", default=None, help="folder of clips for the stills (default: the real clip folder)")
    p.add_argument("--seed", type=int, default=0)
    p.add_argument("--size", default="480x270", help="rendered clip size WxH")
    p.add_argument("--frames", type=int, default=120)
    p.add_argument("--weights", default=None, help="checkpoint folder of the learned estimators")
    p.add_argument("--json", metavar="FILE", default=None, help="also write the results as strict JSON")
    p.add_argument("--out", metavar="DIR", default=None, help="keep the degraded inputs here")
    p.add_argument("--keep-videos", action="store_true", help="with --out: keep vid.stab's real outputs too")
    p.add_argument("--no-verify", action="store_true", help="skip the registration self-check on our outputs")
    p.add_argument("--lookahead", default="auto", metavar="SECONDS",
                   help="our stabilizer's --lookahead (default: auto, as 'synthstab stabilize')")
    p.set_defaults(func=cmd_yardstick)


def _args_crop_curve(p: argparse.ArgumentParser) -> None:
    from pipeline.core.catalogue import DEFAULT_ESTIMATOR as DEFAULT_METHOD
    from pipeline.core.catalogue import ESTIMATORS
    from pipeline.evaluation.crop_curve import DEFAULT_CROPS

    p.add_argument("input")
    p.add_argument("--crops", type=float, nargs="+", default=list(DEFAULT_CROPS), help="fixed crop ratios to try")
    p.add_argument("--motion", default=DEFAULT_METHOD, choices=sorted(ESTIMATORS))
    p.add_argument("--max-frames", type=int, default=150, help="use the first frames only (0: all)")
    p.add_argument("--plot", metavar="PNG", default=None, help="write the curve as a PNG")
    p.add_argument("--json", metavar="FILE", default=None,
                   help="also write the points as strict JSON (the report plots data/metrics/crop_curve.json)")
    p.add_argument("--no-vidstab", action="store_true")
    p.set_defaults(func=cmd_crop_curve)


def _args_live_benchmark(p: argparse.ArgumentParser) -> None:
    p.add_argument("inputs", nargs="*", help="clips (default: the configured clip folder)")
    p.add_argument("--lookahead", type=float, nargs="+", default=[1.0], help="lookaheads to try, seconds")
    p.add_argument("--size", default=None, help="scale the clips to WxH first (e.g. 1280x720)")
    p.add_argument("--frames", type=int, default=300, help="frames sent per clip")
    p.add_argument("--as-fast-as-possible", action="store_true", help="do not pace the input at its frame rate")
    p.add_argument("--markdown", action="store_true", help="print a Markdown table")
    p.add_argument("-q", "--quiet", action="store_true")
    p.set_defaults(func=cmd_live_benchmark)


def _args_fill_benchmark(p: argparse.ArgumentParser) -> None:
    from pipeline.core.catalogue import DEFAULT_ESTIMATOR, ESTIMATORS
    from pipeline.core.conditions import CONDITIONS
    from pipeline.evaluation.fill_quality import DEFAULT_FRAMES, DEFAULT_SCENES, DEFAULT_SIZE

    p.add_argument("--conditions", nargs="+", default=list(CONDITIONS), metavar="CONDITION",
                   help=f"conditions to render: {', '.join(CONDITIONS)} (default: all)")
    p.add_argument("--scenes", type=int, default=DEFAULT_SCENES,
                   help=f"stills drawn from the clip folder, as the yardstick draws them (default: {DEFAULT_SCENES})")
    p.add_argument("--scene", action="append", default=None, metavar="KEY", help="take this clip's still (repeatable)")
    p.add_argument("--videos", default=None, help="folder of clips for the stills (default: the real clip folder)")
    p.add_argument("--seed", type=int, default=0, help="seeds the scenes, the shake and the weather")
    p.add_argument("--size", default=f"{DEFAULT_SIZE[0]}x{DEFAULT_SIZE[1]}", metavar="WxH",
                   help="rendered clip size, even (default: %(default)s)")
    p.add_argument("--frames", type=int, default=DEFAULT_FRAMES, help="frames per clip (default: %(default)s)")
    p.add_argument("--motion", default=DEFAULT_ESTIMATOR, metavar="METHOD",
                   help=f"our stabilizer's motion estimator: {', '.join(sorted(ESTIMATORS))} (default: %(default)s)")
    p.add_argument("--weights", default=None, help="checkpoint folder of the learned estimators")
    p.add_argument("--lookahead", default="auto", metavar="SECONDS",
                   help="our stabilizer's --lookahead (default: auto, as 'synthstab stabilize')")
    p.add_argument("--no-oracle", action="store_true",
                   help="skip the fill with exact pair motions (which separates the fill from motion error)")
    p.add_argument("--silver", action="store_true",
                   help="film held-out Silver clips instead (3-D streets: parallax, people and cars; one clip per "
                        "condition; try --size 456x256 --frames 72)")
    p.add_argument("--json", metavar="FILE", default=None, help="also write every row and the summary as strict JSON")
    p.add_argument("--markdown", action="store_true", help="print Markdown tables")
    p.add_argument("-q", "--quiet", action="store_true", help="no per-clip progress lines on stderr")
    p.set_defaults(func=cmd_fill_benchmark)


def cmd_rolling_shutter(args: argparse.Namespace) -> int:
    from pipeline.core.atomic import atomic_write_json
    from pipeline.evaluation.yardstick.conditions import CONDITIONS as YARDSTICK_CONDITIONS

    bad = [c for c in args.conditions if c not in YARDSTICK_CONDITIONS]
    if bad:
        raise SynthstabError(f"unknown condition {bad[0]!r}; choose from {', '.join(YARDSTICK_CONDITIONS)}")
    if any(not 0.0 <= r <= 33.0 for r in args.readouts):  # at most one frame interval at 30 fps
        raise SynthstabError("--readouts are milliseconds in [0, 33]")
    if args.json:
        _check_writable_file(Path(args.json), "--json")
    if args.bed == "silver":
        from pipeline.evaluation.silver_rolling_shutter import run_silver_rolling_shutter

        results = run_silver_rolling_shutter(conditions=args.conditions, readouts_ms=args.readouts,
                                             markdown=args.markdown)
        print(results["table"])
        if args.json:
            atomic_write_json(args.json, {"rows": results["rows"], "tables": results["table"]})
        return 0
    from pipeline.evaluation.yardstick.rolling_shutter_run import run_rolling_shutter_yardstick

    run_rolling_shutter_yardstick(readouts_ms=args.readouts, conditions=args.conditions,
                                  methods=("input", "learned", "default", "vid.stab"), markdown=args.markdown,
                                  json_path=args.json)
    return 0


def _args_rolling_shutter(p: argparse.ArgumentParser) -> None:
    p.add_argument("--bed", choices=("yardstick", "silver"), default="yardstick",
                   help="'yardstick': a real still moved along a known path, filmed row by row (480x270, "
                        "120 frames, ~12 min); 'silver': held-out 3-D Silver clips, one per condition (~10 min)")
    p.add_argument("--readouts", nargs="+", type=float, default=[0.0, 15.0, 30.0], metavar="MS",
                   help="rolling-shutter readouts in ms (0: a global shutter; default: 0 15 30)")
    p.add_argument("--conditions", nargs="+", default=["normal", "fog", "rain", "snow", "night"], metavar="CONDITION",
                   help="weather conditions (default: normal fog rain snow night)")
    p.add_argument("--json", metavar="FILE", default=None, help="also write every row and the tables as strict JSON")
    p.add_argument("--markdown", action="store_true", help="print Markdown tables")
    p.set_defaults(func=cmd_rolling_shutter)


#: Command -> (its sub-parser's keywords, its argument builder); merged into ``pipeline.cli.COMMANDS``.
MEASURE_COMMANDS = {
    "benchmark": (dict(help="ours vs FFmpeg vid.stab timed as whole processes, with the field's metrics",
        description="Times 'synthstab stabilize', FFmpeg vid.stab's two passes and the floor (ffmpeg decode + "
                    "x264 encode alone; all x264 veryfast crf 18) as whole processes, start-up included, "
                    "alternating ours and vid.stab in pairs; prints medians over --repeats, then the metrics "
                    "of the same outputs. A clip or method that fails is a row with its error and the others "
                    "still run. Exit status: 0 when at least one clip was benchmarked, 2 when none could be "
                    "(or an option is wrong)."), _args_benchmark),
    "memory-benchmark": (dict(help="peak RSS of 'synthstab stabilize' on a short and a long clip"), _args_memory_benchmark),
    "affine-benchmark": (dict(help="affine-estimation accuracy per condition (paper Table 5)"), _args_affine_benchmark),
    "render-benchmark": (dict(help="Silver rendering speed per condition and size"), _args_render_benchmark),
    "flow-accuracy": (dict(help="optical-flow end-point error per condition: the learned flow (SilverFlow) "
                                "against DIS and Farneback, on held-out Silver and real frames moved by a "
                                "known warp"), _args_flow_accuracy),
    "yardstick": (dict(help="exact residual shake on real stills moved along a known path, "
                                         "in normal weather and under fog, rain, snow and night, beside vid.stab"), _args_yardstick),
    "crop-curve": (dict(help="residual shake against cropping ratio for one clip, with vid.stab's point"), _args_crop_curve),
    "live-benchmark": (dict(help="latency of live stabilization: clips sent through a pipe at their "
                                              "frame rate to 'stabilize - -o -', each frame timed"), _args_live_benchmark),
    "fill-benchmark": (dict(help="quality of the full-frame fill (--fill neighbours) against the exact truth, "
                                 "beside naive fills, in normal weather and under fog, rain, snow and night",
        description="Films the yardstick's real stills along a known camera path (plus hand shake, on a "
                    "larger sensor so the truth beyond every frame edge is known, weather included), stabilizes "
                    "each degraded clip with 'stabilize --fill neighbours' and scores the pixels the fill makes "
                    "(luma PSNR, SSIM, motion-compensated flicker) beside black, vid.stab's keep, OpenCV's "
                    "Telea inpainting and a replicated border on exactly the same pixels, and our fill with "
                    "exact motions. One row per condition: mean over scenes, worst in brackets."),
                       _args_fill_benchmark),
    "rolling-shutter": (dict(help="rolling-shutter wobble and shake: the default (which rectifies a clear readout), "
                                  "the similarity model and vid.stab, with exact per-row truth",
        description="Films scenes with a rolling shutter of each readout, shaking and vibrating (the "
                    "yardstick's still, or held-out 3-D Silver clips rendered row by row), stabilizes each "
                    "with the default, with --rolling-shutter off and with FFmpeg vid.stab, and measures the "
                    "within-frame wobble and the residual shake against the exact truth (px), and the readout "
                    "the default found."), _args_rolling_shutter),
}
