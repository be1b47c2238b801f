"""Batches drawn ahead on a background thread while the training step runs.

A batch of the memory-mapped cache costs a few milliseconds to draw: its rows are gathered
from the mapped files, and the loader drops the mapped pages after every batch so that the
cache does not grow in the process's resident set (:class:`ptnet.data.datamodule.SampleDataset`),
so every row read is a minor page fault. Worker processes would hide that but send every batch
through shared memory, which costs as much as it saves here. :class:`PrefetchingLoader` instead
draws the next ``prefetch`` batches on one thread of the same process: the gathers and page
faults release the GIL and run on another core while the step computes. The batches, their
order and their epochs are those of the plain loader; an error while drawing one is raised
where that batch would have been returned.
"""

from __future__ import annotations

import queue
import threading
from collections.abc import Iterator

from torch.utils.data import DataLoader

from ptnet.config_checks import require_count

PUT_TIMEOUT = 0.1
"""Seconds the drawing thread waits for room in the queue before it checks whether the
iterator was abandoned (closed, or collected before its end)."""


def prefetch_depth(value) -> int:
    """``data.prefetch_batches`` as a batch count; a ``ValueError`` naming the setting unless
    it is a whole number >= 0."""
    return require_count("data.prefetch_batches", value, 0, noun="batch count")


class PrefetchingLoader(DataLoader):
    """A :class:`~torch.utils.data.DataLoader` whose iterator draws ``prefetch`` batches ahead
    on a background thread (module docstring); ``prefetch=0``, or worker processes
    (``num_workers > 0``, which prefetch themselves), iterate as the plain loader does."""

    def __init__(self, *args, prefetch: int = 0, **kwargs):
        self.prefetch = prefetch_depth(prefetch)
        super().__init__(*args, **kwargs)

    def __iter__(self) -> Iterator:
        batches = super().__iter__()
        if self.prefetch == 0 or self.num_workers > 0:
            return batches
        return PrefetchedBatches(batches, self.prefetch)


class PrefetchedBatches:
    """Iterates ``batches`` with up to ``depth`` of them drawn ahead on a daemon thread,
    started by the first :meth:`__next__`.

    The thread stops at the end of ``batches``, on an error (raised by :meth:`__next__` in
    turn, with its traceback) or once :meth:`close` is called (also when the iterator is
    collected), within :data:`PUT_TIMEOUT`.
    """

    def __init__(self, batches: Iterator, depth: int):
        self._queue: queue.Queue = queue.Queue(maxsize=depth)
        self._stop = threading.Event()
        self._finished = False
        # The thread holds the queue and the event, not this iterator, so that an abandoned
        # iterator is collected (and its __del__ stops the thread).
        self._thread = threading.Thread(
            target=_draw,
            args=(batches, self._queue, self._stop),
            name="ptnet-batch-prefetch",
            daemon=True,
        )

    def __iter__(self) -> PrefetchedBatches:
        return self

    def __next__(self):
        if self._finished:
            raise StopIteration
        if self._thread.ident is None:
            # Started at the first request, not at iter(): the sampler reads its epoch
            # (Lightning's set_epoch may come after iter()) when the plain loader's would.
            self._thread.start()
        item = self._queue.get()
        if item is _END or isinstance(item, BaseException):
            self._finished = True
            self.close()
            if isinstance(item, BaseException):
                raise item
            raise StopIteration
        return item

    def close(self) -> None:
        """Stop the drawing thread (the batches it drew and did not hand out are dropped)."""
        self._stop.set()

    def __del__(self) -> None:
        self.close()


_END = object()
"""Queued after the last batch."""


def _draw(batches: Iterator, ready: queue.Queue, stop: threading.Event) -> None:
    """The drawing thread: every batch of ``batches`` into ``ready``, then :data:`_END`, or
    the error that stopped it (raised in the consumer's thread by ``__next__``)."""
    try:
        for batch in batches:
            if not _put(ready, stop, batch):
                return
        _put(ready, stop, _END)
    except BaseException as error:
        _put(ready, stop, error)


def _put(ready: queue.Queue, stop: threading.Event, item) -> bool:
    """Queue ``item``; False once ``stop`` is set (the iterator was closed)."""
    while not stop.is_set():
        try:
            ready.put(item, timeout=PUT_TIMEOUT)
            return True
        except queue.Full:
            continue
    return False
