"""Batches loaded ahead of the training step, in a background thread."""

from __future__ import annotations

import concurrent.futures as cf
from collections import deque
from typing import Iterator


class Prefetcher:
    """Iterates ``(step, batch)`` for ``steps``, loading up to ``depth`` batches ahead in a
    background thread so the training step does not wait on decoding. An error while
    loading a batch is raised when that batch is reached."""

    def __init__(self, source, steps: range, batch_size: int, *, depth: int = 2, rows=None):
        self.source, self.batch_size, self.rows = source, batch_size, rows
        self._steps = iter(steps)
        self._pool = cf.ThreadPoolExecutor(1, thread_name_prefix="sdjax-prefetch")
        self._queue: deque = deque()
        for _ in range(max(1, depth)):
            self._submit()

    def _submit(self) -> None:
        step = next(self._steps, None)
        if step is not None:
            self._queue.append((step, self._pool.submit(self.source.batch, step, self.batch_size, rows=self.rows)))

    def __iter__(self) -> Iterator[tuple[int, dict]]:
        return self

    def __next__(self) -> tuple[int, dict]:
        if not self._queue:
            raise StopIteration
        step, future = self._queue.popleft()
        self._submit()
        return step, future.result()

    def close(self) -> None:
        for _, future in self._queue:
            future.cancel()
        self._pool.shutdown(wait=True, cancel_futures=True)

    def __enter__(self):
        return self

    def __exit__(self, *exc):
        self.close()
