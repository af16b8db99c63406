"""Helpers shared by the sweep tests (``tests/cli``, ``tests/unit``, ``tests/ray``)."""

from __future__ import annotations


class StopAfter:
    """A progress callback that raises ``KeyboardInterrupt`` (a Ctrl-C in the
    driver) once ``n`` tasks have finished in this call."""

    def __init__(self, n: int) -> None:
        self.n, self.seen = n, 0

    def __call__(self, done: int, total: int, task: object) -> None:
        if task is not None:
            self.seen += 1
            if self.seen == self.n:
                raise KeyboardInterrupt
