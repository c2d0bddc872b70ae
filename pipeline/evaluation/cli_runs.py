"""Running ``synthstab`` as a user does, in a subprocess, and judging how it behaved.

Shared by the fuzzers (:mod:`pipeline.evaluation.fuzz`, :mod:`pipeline.evaluation.media_fuzz`)
and the benchmarks: how a child command line is started (:func:`synthstab_command`,
:func:`synthstab_env`), one bounded run (:func:`run_command`) and the promises every command
keeps (:func:`cli_problems`): an answer in time, exit 0 or 2, one ``synthstab: error:`` line
when it fails, only ``synthstab: warning:`` lines when it succeeds.
"""

from __future__ import annotations

import hashlib
import os
import signal
import subprocess
import sys
import threading
import time
from collections.abc import Sequence
from dataclasses import dataclass, field
from pathlib import Path
from typing import IO


def synthstab_command() -> list[str]:
    """How a child starts the command line: this interpreter, ``-m pipeline.cli``."""
    return [sys.executable, "-m", "pipeline.cli"]


def synthstab_env(**extra: str) -> dict[str, str]:
    """The environment of a ``synthstab`` child: ours, this checkout first on the path, and ``extra``."""
    repo = str(Path(__file__).resolve().parents[2])
    env = dict(os.environ)
    env["PYTHONPATH"] = repo + (os.pathsep + env["PYTHONPATH"] if env.get("PYTHONPATH") else "")
    env.update(extra)
    return env


def sha256_file(path: Path) -> str:
    return hashlib.sha256(Path(path).read_bytes()).hexdigest()


def refuse_json_constant(name: str):
    """``json.loads(..., parse_constant=refuse_json_constant)``: NaN and Infinity are not JSON."""
    raise ValueError(f"{name} is not JSON")


@dataclass(frozen=True)
class Mutant:
    """One fuzz case: its seed clip (or family and input name), its mutation(s), and the input's bytes."""

    case: int
    seed_name: str
    mutators: tuple[str, ...]
    detail: str
    data: bytes

    @property
    def suffix(self) -> str:
        return Path(self.seed_name).suffix


@dataclass
class Completed:
    """One command's outcome (``returncode`` None: killed at the time bound)."""

    command: list[str]
    returncode: int | None
    stdout: str
    stderr: str
    seconds: float
    peak_rss_mb: float = 0.0

    @property
    def timed_out(self) -> bool:
        return self.returncode is None


def run_command(command: Sequence[str], *, timeout_s: float, cwd: str | os.PathLike | None = None,
                env: dict[str, str] | None = None, stdin_path: str | os.PathLike | None = None) -> Completed:
    """Run ``command`` in its own session; killed (with its children) after ``timeout_s``.

    Standard input is empty, or the file ``stdin_path``. On Linux the child's peak RSS
    comes from ``wait4`` (its own, not its children's).
    """
    t0 = time.monotonic()
    with open(stdin_path, "rb") if stdin_path is not None else open(os.devnull, "rb") as stdin:
        proc = subprocess.Popen(list(map(str, command)), stdin=stdin, stdout=subprocess.PIPE,
                                stderr=subprocess.PIPE, cwd=cwd, env=env, start_new_session=True)
    chunks: dict[str, bytes] = {}

    def drain(name: str, stream: IO[bytes]) -> None:
        chunks[name] = stream.read()

    readers = [threading.Thread(target=drain, args=(n, s), daemon=True)
               for n, s in (("out", proc.stdout), ("err", proc.stderr))]
    for reader in readers:
        reader.start()
    state = {"done": False, "killed": False}
    guard = threading.Lock()

    def kill() -> None:
        with guard:
            if not state["done"]:
                state["killed"] = True
                try:
                    os.killpg(proc.pid, signal.SIGKILL)  # its own session: the child and its children
                except ProcessLookupError:
                    pass

    timer = threading.Timer(timeout_s, kill)
    timer.start()
    rss_mb = 0.0
    try:
        if hasattr(os, "wait4"):
            _, status, usage = os.wait4(proc.pid, 0)
            with guard:
                state["done"] = True
            proc.returncode = os.waitstatus_to_exitcode(status)
            rss_mb = usage.ru_maxrss / 1024.0  # KiB on Linux
        else:
            proc.wait()
            with guard:
                state["done"] = True
    finally:
        timer.cancel()
    for reader in readers:
        reader.join(timeout=10)
    for stream in (proc.stdout, proc.stderr):
        stream.close()
    if state["killed"]:  # its children may still hold the pipes: they were killed with it
        returncode = None
    else:
        returncode = proc.returncode
    return Completed(list(map(str, command)), returncode, chunks.get("out", b"").decode("utf-8", "replace"),
                     chunks.get("err", b"").decode("utf-8", "replace"), time.monotonic() - t0, rss_mb)


def cli_problems(done: Completed, *, max_warnings: int = 2, rss_limit_mb: float | None = None) -> list[str]:
    """What is wrong with one command's behaviour (empty: it behaved)."""
    if done.timed_out:
        return [f"hang: no answer within {done.seconds:.0f} s"]
    problems = []
    lines = [line for line in done.stderr.splitlines() if line.strip()]
    if "Traceback" in done.stderr:
        problems.append("traceback on stderr")
    if done.returncode < 0:
        problems.append(f"crashed: {signal.Signals(-done.returncode).name}")
    elif done.returncode == 2:
        if len(lines) != 1 or not lines[0].startswith("synthstab: error: "):
            problems.append(f"the error is not one 'synthstab: error:' line ({len(lines)} lines)")
    elif done.returncode == 0:
        noise = [line for line in lines if not line.startswith("synthstab: warning: ")]
        if noise:
            problems.append(f"unexpected stderr on success: {noise[0][:120]!r}")
        elif len(lines) > max_warnings:
            problems.append(f"{len(lines)} warning lines (at most {max_warnings})")
    else:
        problems.append(f"exit status {done.returncode}" + (" (internal error)" if done.returncode == 1 else ""))
    if rss_limit_mb is not None and done.peak_rss_mb > rss_limit_mb:
        problems.append(f"peak RSS {done.peak_rss_mb:.0f} MB (limit {rss_limit_mb:.0f} MB)")
    return problems


@dataclass
class CaseResult:
    """One mutant through ``stabilize`` and ``score``."""

    mutant: Mutant
    stabilize: Completed
    score: Completed
    problems: list[str] = field(default_factory=list)

    @property
    def outcome(self) -> str:
        return f"stabilize {_word(self.stabilize)}, score {_word(self.score)}"


def _word(done: Completed) -> str:
    return {0: "ok", 2: "refused", None: "hung"}.get(done.returncode, f"exit {done.returncode}")
