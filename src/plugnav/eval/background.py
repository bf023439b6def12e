"""One daemon thread that writes queued items in order, so disk and encoding time stay off the stepping loop.

The first write error stops further writing (the run itself goes on) and is re-raised by ``close``, which
first waits for every item queued before it. The thread never dies early: after an error it keeps taking
items (dropping them) and setting barriers, so nothing waits on it forever.
"""

from __future__ import annotations

import queue
import threading
from collections.abc import Callable
from typing import Generic, TypeVar

T = TypeVar("T")


class BackgroundWriter(Generic[T]):
    """Calls ``write(item)`` for each :meth:`put` item on a thread named ``name``.

    Args:
        name: the thread's name.
        write: writes one item.
        errors: what a failed write may raise (a full disk, a bad frame); ``close`` raises it as an ``OSError``
            with ``failure``. Anything else is a bug: ``close`` re-raises it as it is.
        failure: the ``close`` error's message before the first error's, e.g. ``"saving frames under X failed"``.
        max_queued: items waiting before ``put`` blocks; 0 = no bound.
    """

    def __init__(
        self,
        name: str,
        write: Callable[[T], None],
        errors: tuple[type[BaseException], ...],
        failure: str,
        *,
        max_queued: int = 0,
    ) -> None:
        self._write = write
        self._errors = errors
        self._failure = failure
        self._queue: queue.Queue[T | threading.Event | None] = queue.Queue(maxsize=max_queued)
        self._error: BaseException | None = None
        self._closed = False
        self._thread = threading.Thread(target=self._work, name=name, daemon=True)
        self._thread.start()

    @property
    def failed(self) -> bool:
        return self._error is not None

    def put(self, item: T) -> None:
        """Queue ``item``; dropped once a write has failed (``close`` reports it).

        Raises:
            RuntimeError: the writer is closed.
        """
        if self._closed:
            raise RuntimeError(f"{self._thread.name}: put() after close()")
        if self._error is None:
            self._queue.put(item)

    def barrier(self) -> threading.Event:
        """An event set once every item put before this call is written (or failed)."""
        event = threading.Event()
        if self._thread.is_alive():
            self._queue.put(event)
        else:
            event.set()
        return event

    def close(self) -> None:
        """Wait for every queued item, then raise the first failed write, if any (once)."""
        self._closed = True
        if self._thread.is_alive():
            self._queue.put(None)
            self._thread.join()
        if self._error is not None:
            error, self._error = self._error, None
            if not isinstance(error, self._errors):
                raise error
            raise OSError(f"{self._failure}: {error}") from error

    def _work(self) -> None:
        while True:
            item = self._queue.get()
            if item is None:
                return
            if isinstance(item, threading.Event):
                item.set()
                continue
            if self._error is not None:
                continue
            try:
                self._write(item)
            except BaseException as exc:  # kept for close(); the thread goes on draining
                self._error = exc
