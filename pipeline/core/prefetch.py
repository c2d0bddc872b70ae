"""Run a producer (decoding, warping) in a background thread, bounded, so stages overlap.

PyAV and OpenCV release the GIL in their C code, so decode / warp / encode of
neighbouring frames run in parallel on two cores while memory stays bounded by ``depth``.
"""

from __future__ import annotations

import queue
import threading
from typing import Iterable, Iterator, TypeVar

T = TypeVar("T")
_DONE = object()
#: Seconds a blocked stage waits before it looks at the stop flags again.
_POLL_S = 0.05


def prefetch(items: Iterable[T], *, depth: int = 8, halt: threading.Event | None = None) -> Iterator[T]:
    """Yield ``items`` in order, produced ahead by a daemon thread (at most ``depth`` ahead).

    Exceptions in the producer are re-raised in the consumer. Closing the consumer stops
    the producer, which then closes ``items`` in its own thread (a generator's ``finally``
    runs there), and waits for its thread to end. ``halt``, shared by the stages of a
    chain, stops them all at once: each producer and each consumer waiting on a queue
    returns within a fraction of a second once it is set, so the owner of the chain can set
    it, then close every stage, last first, and no thread is left running.
    """
    buf: queue.Queue = queue.Queue(maxsize=depth)
    stop = threading.Event()

    def stopped() -> bool:
        return stop.is_set() or (halt is not None and halt.is_set())

    def put(item) -> bool:
        while not stopped():
            try:
                buf.put(item, timeout=_POLL_S)
                return True
            except queue.Full:
                continue
        return False

    def produce() -> None:
        try:
            for item in items:
                if not put(item):
                    return
            put(_DONE)
        except BaseException as err:  # forwarded to the consumer
            put(err)
        finally:
            close = getattr(items, "close", None)
            if close is not None:
                try:
                    close()
                except BaseException:  # the consumer already has the first error
                    pass

    thread = threading.Thread(target=produce, daemon=True, name="synthstab-prefetch")
    try:
        thread.start()  # inside the try: a signal here must still stop and join the thread
        while True:
            try:
                item = buf.get(timeout=_POLL_S)
            except queue.Empty:
                if halt is not None and halt.is_set():
                    return
                continue
            if item is _DONE:
                return
            if isinstance(item, BaseException):
                raise item
            yield item
    finally:
        stop.set()
        while thread.ident is not None and thread.is_alive():  # unblock a producer waiting on a full queue
            try:
                buf.get_nowait()
            except queue.Empty:
                thread.join(timeout=_POLL_S)
