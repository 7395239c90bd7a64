"""Background threads for the streaming loop: decoding ahead of the detector, drawing and writing behind it.

:func:`prefetch` runs an iterator in a thread and hands its items over through a bounded queue (at most
``depth`` items wait), so decoding and letterboxing overlap the model while memory stays bounded.
:class:`Sink` consumes items in a thread the same way. An exception in either thread is raised again in
the caller (from ``next`` / :meth:`Sink.put` / :meth:`Sink.close`), so a bad frame still ends the command
with its message. The standard library's ``concurrent.futures`` offers no bounded producer/consumer
queue, hence these few lines.
"""

from __future__ import annotations

import queue
import threading
from collections.abc import Callable, Iterable, Iterator
from typing import Any, Generic, TypeVar

T = TypeVar("T")
_END = object()


class _Failure:
    def __init__(self, error: BaseException) -> None:
        self.error = error


def prefetch(items: Iterable[T], depth: int = 2) -> Iterator[T]:
    """``items`` produced in a daemon thread, at most ``depth`` ahead of the consumer."""
    handoff: queue.Queue = queue.Queue(maxsize=depth)
    stop = threading.Event()

    def offer(item: Any) -> bool:
        while not stop.is_set():
            try:
                handoff.put(item, timeout=0.1)
                return True
            except queue.Full:
                continue
        return False

    def produce() -> None:
        try:
            for item in items:
                if not offer(item):
                    return
            offer(_END)
        except BaseException as error:  # handed to the consumer, raised there
            offer(_Failure(error))

    worker = threading.Thread(target=produce, name="uavfuse-prefetch", daemon=True)
    worker.start()
    try:
        while True:
            item = handoff.get()
            if item is _END:
                return
            if isinstance(item, _Failure):
                raise item.error
            yield item
    finally:
        stop.set()
        worker.join()
        close = getattr(items, "close", None)
        if close is not None:
            close()


class Sink(Generic[T]):
    """``consume(item)`` for every :meth:`put` item, in a daemon thread, at most ``depth`` items behind.
    :meth:`close` waits for the rest; use it as a context manager (on an error the rest is dropped)."""

    def __init__(self, consume: Callable[[T], None], depth: int = 2) -> None:
        self._consume = consume
        self._queue: queue.Queue = queue.Queue(maxsize=depth)
        self._error: BaseException | None = None
        self._thread = threading.Thread(target=self._run, name="uavfuse-sink", daemon=True)
        self._thread.start()

    def _run(self) -> None:
        while (item := self._queue.get()) is not _END:
            if self._error is None:
                try:
                    self._consume(item)
                except BaseException as error:  # raised in the producer at its next put / close
                    self._error = error

    def _raise(self) -> None:
        if self._error is not None:
            raise self._error

    def put(self, item: T) -> None:
        self._raise()
        self._queue.put(item)

    def close(self) -> None:
        self._queue.put(_END)
        self._thread.join()
        self._raise()

    def __enter__(self) -> Sink[T]:
        return self

    def __exit__(self, kind, error, tb) -> None:
        if kind is None:
            self.close()
        else:
            self._error = self._error or error
            self._queue.put(_END)
            self._thread.join()
