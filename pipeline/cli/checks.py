"""Checks the commands share, made before any work: option values, output paths."""

from __future__ import annotations

import argparse
import os
from pathlib import Path

from pipeline.core.errors import SynthstabError

VIDEO_SUFFIXES = (".mp4", ".mkv", ".mov", ".avi")


def _check_output(path: Path) -> None:
    if path.suffix.lower() not in VIDEO_SUFFIXES:
        raise SynthstabError(f"output '{path}' needs a video extension ({', '.join(VIDEO_SUFFIXES)})")
    parent = path.parent if str(path.parent) else Path(".")
    if not parent.is_dir():
        raise SynthstabError(f"cannot write '{path}': folder '{parent}' does not exist")
    if not os.access(parent, os.W_OK):
        raise SynthstabError(f"cannot write '{path}': folder '{parent}' is not writable")
    if path.is_dir():
        raise SynthstabError(f"cannot write '{path}': it is a folder")


def _check_writable_file(path: Path, option: str = "") -> None:
    """Refuse, before any work, a side-output path that cannot become a file."""
    what = f"{option} '{path}'" if option else f"'{path}'"
    parent = path.parent if str(path.parent) else Path(".")
    if path.is_dir():
        raise SynthstabError(f"cannot write {what}: it is a folder; give a file name")
    if not parent.is_dir() or not os.access(parent, os.W_OK):
        raise SynthstabError(f"cannot write {what}: folder '{parent}' is missing or not writable")
    if path.exists() and not path.is_file():
        raise SynthstabError(f"cannot write {what}: it exists and is not a regular file")


def _check_options(args: argparse.Namespace) -> None:
    """Numeric options argparse cannot range-check (NaN would pass a plain comparison)."""
    # the crop bounds are the library's own (plan.check_crop_ratio), named as options here
    from pipeline.stabilizer.plan import check_crop_ratio, parse_crop

    min_crop = getattr(args, "min_crop", None)
    if min_crop is not None:
        check_crop_ratio(min_crop, "--min-crop")
    crop = getattr(args, "crop", None)
    if crop is not None:
        parse_crop(crop, "--crop")
    crf = getattr(args, "crf", None)
    if crf is not None and not 0 <= crf <= 51:
        raise SynthstabError(f"--crf must be in 0..51 (x264), got {crf}")
    lookahead = getattr(args, "lookahead", None)
    if lookahead is not None and str(lookahead).strip().lower() != "auto":
        from pipeline.stabilizer.driver import _lookahead_seconds

        try:
            _lookahead_seconds(lookahead)
        except SynthstabError:
            raise SynthstabError(f"--lookahead must be a positive number of seconds, 'auto' or 'clip', "
                                 f"got {lookahead!r}") from None
    max_side = getattr(args, "max_side", None)
    if max_side is not None and max_side < 32:
        raise SynthstabError(f"--max-side must be at least 32 pixels, got {max_side}")
