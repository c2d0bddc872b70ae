"""Printing a command's results to standard output, and noticing when nobody can read them.

A command whose output is its result (``score``, ``benchmark``, ``crop-curve``, ``fuzz``, ...)
must not exit 0 when the result went nowhere: with stdout closed (``cmd >&-``) Python's
``print`` silently does nothing (``sys.stdout`` is None), and with a reader that went away
(``cmd | head -0``) the error only shows at exit, as an "Exception ignored" message. Here both
are one :class:`~pipeline.core.errors.SynthstabError` line, which the CLI prints on stderr
with a non-zero exit status.
"""

from __future__ import annotations

import os
import sys

from pipeline.core.errors import SynthstabError

__all__ = ["check_stdout", "print_result"]


def check_stdout() -> None:
    """Refuse up front, before minutes of work, when standard output is closed."""
    if sys.stdout is None:
        raise SynthstabError("standard output is closed: there is nowhere to print the results "
                             "(redirect it to a file instead of closing it)")


def print_result(text: str) -> None:
    """Print ``text`` and a newline to standard output and flush it.

    Raises
    ------
    SynthstabError
        Standard output is closed, its reader went away (a broken pipe) or the write failed
        (a full disk).
    """
    check_stdout()
    stream = sys.stdout
    try:
        stream.write(f"{text}\n")
        stream.flush()
    except BrokenPipeError:
        _silence_stdout()
        raise SynthstabError("cannot print the results: standard output was closed (broken pipe)") from None
    except (OSError, ValueError) as err:  # ValueError: a closed file object
        _silence_stdout()
        reason = getattr(err, "strerror", None) or str(err)
        raise SynthstabError(f"cannot print the results: standard output: {reason}") from None


def _silence_stdout() -> None:
    """Point file descriptor 1 at /dev/null, so the interpreter's final flush of what is still
    buffered cannot fail again at exit (Python's advice for broken pipes)."""
    try:
        fd = sys.stdout.fileno()
        devnull = os.open(os.devnull, os.O_WRONLY)
        os.dup2(devnull, fd)
        os.close(devnull)
    except (OSError, ValueError, AttributeError):  # not a real file (a test's capture): nothing to silence
        pass
