"""The perception latency, shared by every perception pipeline.

A FIFO that releases what a pipeline took a fixed number of ticks later.
"""

from __future__ import annotations

from collections import deque


class Delayed:
    """A FIFO releasing items a fixed number of ticks after they were taken."""

    def __init__(self, latency_ticks: int) -> None:
        self.latency_ticks = latency_ticks
        self._queue: deque[tuple[int, object]] = deque()

    def push(self, tick: int, item: object) -> None:
        """Take ``item`` at ``tick``; it is due ``latency_ticks`` later."""
        self._queue.append((tick + self.latency_ticks, item))

    def pop_due(self, tick: int) -> list[object]:
        """Every item due by ``tick``, oldest first."""
        out = []
        while self._queue and self._queue[0][0] <= tick:
            out.append(self._queue.popleft()[1])
        return out
