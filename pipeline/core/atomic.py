"""Atomic file output: write a temporary file next to the target, then ``os.replace`` it.

Every output of the pipeline goes through here (or through :class:`pipeline.core.video_io.VideoWriter`,
which uses :func:`temp_path`), so a crash, a kill or an exception mid-write never leaves a
truncated file at the final path: the target is either absent, its previous version, or
complete. ``os.replace`` is atomic on POSIX and Windows when both paths are on one file
system, which is why the temporary file lives in the target's own folder.

What a hard kill (SIGKILL, power loss) can leave is a hidden temporary file
``.<name>.partial-XXXXXXXX<ext>`` beside the target; it is never mistaken for an output
(hidden, its own name), and the next write of the same target removes it. A writer holds an
exclusive ``flock`` on its temporary file for as long as it writes, so a leftover is
recognised by its free lock (its writer is gone; the kernel drops a dead process's locks)
and a file that another live process is still writing is never touched. A name that would
pass the file system's ``NAME_MAX`` with the 18 characters the temporary name adds gets a
shortened stem in its temporary name (the target keeps its name).
Writes are atomic against process crashes; pass ``durable=True`` to also ``fsync`` the data
before the rename (survives power loss, costs a disk flush per file).

JSON is written strictly (:func:`strict_json`): NaN and infinities become ``null``, since
``NaN`` is not JSON and strict parsers (browsers, ``jq``, most languages) refuse it.

Temporary files are created with mode ``0o666`` minus the umask, like ``open(path, "w")``
(``tempfile.mkstemp`` would make every output ``0o600``).
"""

from __future__ import annotations

import json
import math
import os
import re
import threading
from collections.abc import Iterator, Mapping
from contextlib import contextmanager
from pathlib import Path
from typing import Any

import numpy as np

try:
    import fcntl
except ImportError:  # not POSIX: no locks, so leftovers are not cleaned up (still hidden)
    fcntl = None

PathLike = str | os.PathLike[str]

__all__ = [
    "atomic_path",
    "atomic_save_npy",
    "atomic_save_npz",
    "atomic_write_bytes",
    "atomic_write_json",
    "atomic_write_text",
    "release_temp",
    "remove_stale_partials",
    "strict_json",
    "strict_json_dumps",
    "temp_path",
]

#: Characters the temporary name adds to the target's: ``.`` + ``.partial-`` + 8 hex digits.
TEMP_NAME_EXTRA = 18
_TOKEN_HEX = 8

# Temporary files this process has open and locked: path -> fd (the lock lives on the fd).
_HELD: dict[str, int] = {}
_HELD_LOCK = threading.Lock()


# -- strict JSON ------------------------------------------------------------------------------

def strict_json(value: Any) -> Any:
    """``value`` with every non-finite float (NaN, +-inf) replaced by ``None``, recursively.

    NumPy scalars and arrays become Python numbers and lists, tuples become lists; mappings
    keep their keys. Anything else is returned as is (``json`` or its ``default`` handles it).
    """
    if isinstance(value, np.generic):  # before float: np.float64 is a float
        return strict_json(value.item())
    if value is None or isinstance(value, (bool, int, str)):
        return value
    if isinstance(value, float):
        return value if math.isfinite(value) else None
    if isinstance(value, np.ndarray):
        return strict_json(value.tolist())
    if isinstance(value, Mapping):
        return {k: strict_json(v) for k, v in value.items()}
    if isinstance(value, (list, tuple)):
        return [strict_json(v) for v in value]
    return value


def _json_default(obj: Any) -> Any:
    if isinstance(obj, os.PathLike):
        return os.fspath(obj)
    number = float(obj)  # other number-like objects (a 0-d tensor, Decimal): as before
    return number if math.isfinite(number) else None


def strict_json_dumps(data: Any, *, indent: int | None = 2) -> str:
    """``data`` as strict JSON text: non-finite floats as ``null`` (:func:`strict_json`), so
    any JSON parser reads it; ``allow_nan=False`` guarantees no ``NaN`` slips through."""
    return json.dumps(strict_json(data), indent=indent, allow_nan=False, default=_json_default)


# -- temporary files ------------------------------------------------------------------------

def _name_max(folder: Path) -> int:
    try:
        return os.pathconf(folder if folder.is_dir() else ".", "PC_NAME_MAX")
    except (OSError, ValueError, AttributeError):
        return 255


def _temp_stem(target: Path) -> str:
    """The stem used in ``target``'s temporary names: shortened (whole characters) so that
    ``.<stem>.partial-XXXXXXXX<ext>`` fits in the folder's ``NAME_MAX`` bytes."""
    stem, budget = target.stem, _name_max(target.parent) - TEMP_NAME_EXTRA - len(os.fsencode(target.suffix))
    while stem and len(os.fsencode(stem)) > budget:
        stem = stem[:-1]
    return stem


def _temp_pattern(target: Path) -> re.Pattern[str]:
    return re.compile(re.escape(f".{_temp_stem(target)}.partial-") + f"[0-9a-f]{{{_TOKEN_HEX}}}"
                      + re.escape(target.suffix))


def _prune_held() -> None:
    """Close the locks of temporary files that were renamed or removed (their writes ended)."""
    with _HELD_LOCK:
        for path, fd in list(_HELD.items()):
            try:
                same = os.path.samestat(os.fstat(fd), os.stat(path))
            except OSError:
                same = False
            if not same:
                os.close(_HELD.pop(path))


def release_temp(tmp: PathLike) -> None:
    """Drop this process's lock on a temporary file from :func:`temp_path` (call it once the
    file was renamed or removed; :func:`atomic_path` and ``VideoWriter`` do). Idempotent."""
    with _HELD_LOCK:
        fd = _HELD.pop(os.fspath(tmp), None)
    if fd is not None:
        os.close(fd)


def remove_stale_partials(path: PathLike) -> list[Path]:
    """Remove the hidden temporary files of ``path`` that no live process is writing.

    A writer keeps an exclusive ``flock`` on its temporary file; a leftover of a killed
    writer has none, so taking the lock (without waiting) proves it is garbage. Files this
    process holds are skipped. Returns the removed paths. Without ``fcntl`` nothing is done.
    """
    if fcntl is None:
        return []
    target = Path(path)
    pattern = _temp_pattern(target)
    removed = []
    try:
        entries = [e.name for e in os.scandir(target.parent if str(target.parent) else ".")
                   if e.name.startswith(".") and pattern.fullmatch(e.name)]
    except OSError:
        return []
    with _HELD_LOCK:
        held = set(_HELD)
    for name in entries:
        candidate = target.with_name(name)
        if os.fspath(candidate) in held:
            continue
        try:
            fd = os.open(candidate, os.O_RDWR | os.O_CLOEXEC | getattr(os, "O_NOFOLLOW", 0))
        except OSError:
            continue
        try:
            fcntl.flock(fd, fcntl.LOCK_EX | fcntl.LOCK_NB)
        except OSError:  # a live writer holds it
            os.close(fd)
            continue
        try:  # still the file we locked (not renamed into place or replaced meanwhile)
            if os.path.samestat(os.fstat(fd), os.stat(candidate)):
                os.unlink(candidate)
                removed.append(candidate)
        except OSError:
            pass
        finally:
            os.close(fd)
    return removed


def temp_path(path: PathLike, *, mkdir: bool = False) -> Path:
    """Create (exclusively, empty, locked) and return a hidden temporary file beside ``path``.

    The name keeps ``path``'s extension, because writers such as ``np.save``, ``np.savez``,
    ``cv2.imwrite`` and FFmpeg pick or append a format from it. Leftovers of earlier writers
    of ``path`` that were killed are removed first (:func:`remove_stale_partials`). The file
    stays locked by this process until :func:`release_temp` (or until it is renamed or
    removed and the next ``temp_path`` call notices, or the process ends).

    Parameters
    ----------
    path : str or os.PathLike
        The final target.
    mkdir : bool
        Create the target's missing parent folders first.

    Raises
    ------
    OSError
        The folder does not exist (and ``mkdir`` is False) or is not writable.
    """
    target = Path(path)
    if mkdir:
        target.parent.mkdir(parents=True, exist_ok=True)
    _prune_held()
    remove_stale_partials(target)
    stem = _temp_stem(target)
    while True:
        tmp = target.with_name(f".{stem}.partial-{os.urandom(_TOKEN_HEX // 2).hex()}{target.suffix}")
        try:
            fd = os.open(tmp, os.O_RDWR | os.O_CREAT | os.O_EXCL | os.O_CLOEXEC, 0o666)
        except FileExistsError:  # 1 in 4 billion: draw another name
            continue
        if fcntl is None:
            os.close(fd)
            return tmp
        fcntl.flock(fd, fcntl.LOCK_EX)  # ours alone: nobody else knows the name yet
        try:  # a cleaner may have taken it between open and flock: then draw another name
            ours = os.path.samestat(os.fstat(fd), os.stat(tmp))
        except FileNotFoundError:
            ours = False
        if not ours:
            os.close(fd)
            continue
        with _HELD_LOCK:
            _HELD[os.fspath(tmp)] = fd
        return tmp


def _fsync(path: Path) -> None:
    fd = os.open(path, os.O_RDONLY)
    try:
        os.fsync(fd)
    finally:
        os.close(fd)


@contextmanager
def atomic_path(path: PathLike, *, mkdir: bool = True, durable: bool = False) -> Iterator[Path]:
    """Context manager: a temporary path to write to, moved onto ``path`` on a clean exit.

    On an exception the temporary file is removed and an existing ``path`` is untouched.

    Parameters
    ----------
    path : str or os.PathLike
        The final target.
    mkdir : bool
        Create missing parent folders.
    durable : bool
        ``fsync`` the written file before the rename.

    Yields
    ------
    pathlib.Path
        An existing, empty file beside ``path`` with the same extension; write to it by name.

    Examples
    --------
    >>> with atomic_path("out/model.pt") as tmp:  # doctest: +SKIP
    ...     torch.save(state, tmp)
    """
    target = Path(path)
    tmp = temp_path(target, mkdir=mkdir)
    try:
        yield tmp
        if durable:
            _fsync(tmp)
        try:
            os.replace(tmp, target)
        except OSError as err:  # name the user's target, not the hidden temporary file
            raise type(err)(err.errno, err.strerror, os.fspath(target)) from err
    except BaseException:
        tmp.unlink(missing_ok=True)
        raise
    finally:
        release_temp(tmp)


def atomic_write_bytes(path: PathLike, data: bytes, *, mkdir: bool = True, durable: bool = False) -> Path:
    """Write ``data`` to ``path`` atomically; returns ``path`` as a ``Path``."""
    with atomic_path(path, mkdir=mkdir, durable=durable) as tmp, open(tmp, "wb") as fh:
        fh.write(data)
    return Path(path)


def atomic_write_text(path: PathLike, text: str, *, encoding: str = "utf-8", mkdir: bool = True,
                      durable: bool = False) -> Path:
    """Write ``text`` to ``path`` atomically (``encoding``, ``\\n`` line ends kept as given)."""
    return atomic_write_bytes(path, text.encode(encoding), mkdir=mkdir, durable=durable)


def atomic_write_json(path: PathLike, data: Any, *, mkdir: bool = True, durable: bool = False) -> Path:
    """``data`` as indented strict JSON with a final newline, atomically.

    NaN and infinities are written as ``null`` and NumPy scalars and arrays as numbers and
    lists (:func:`strict_json`): the file parses with any JSON reader.
    """
    return atomic_write_text(path, strict_json_dumps(data) + "\n", mkdir=mkdir, durable=durable)


def atomic_save_npy(path: PathLike, array: np.ndarray, *, mkdir: bool = True, durable: bool = False) -> Path:
    """``np.save`` atomically (``path`` should end in ``.npy``, or NumPy appends it to the temp name)."""
    if Path(path).suffix != ".npy":
        raise ValueError(f"an .npy path is needed, got '{path}'")
    with atomic_path(path, mkdir=mkdir, durable=durable) as tmp:
        np.save(tmp, np.asanyarray(array))
    return Path(path)


def atomic_save_npz(path: PathLike, *, compressed: bool = True, mkdir: bool = True, durable: bool = False,
                    **arrays: np.ndarray) -> Path:
    """``np.savez_compressed`` (or ``np.savez``) of ``arrays`` atomically; ``path`` must end in ``.npz``."""
    if Path(path).suffix != ".npz":
        raise ValueError(f"an .npz path is needed, got '{path}'")
    save = np.savez_compressed if compressed else np.savez
    with atomic_path(path, mkdir=mkdir, durable=durable) as tmp:
        save(tmp, **arrays)
    return Path(path)
