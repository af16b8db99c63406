"""Two independent halves of a torch computation, on one thread or two.

The batched PPO trainer's actor and critic share no parameter, so the actor's
loss and its gradients and the critic's loss and its gradients can be computed
side by side. Torch releases the GIL inside its kernels, so on two threads the
halves run in parallel for most of their time; they meet once per call, not once
per kernel as torch's own intra-op threads do (on a machine shared with other
jobs, a per-kernel barrier waits for a descheduled thread at every operation:
measured 5x slower than one thread, see docs/performance.md).

Each half computes exactly what it would on the calling thread (same kernels,
same inputs, one intra-op thread), so the result does not depend on whether it
ran on one thread or two.
"""

from __future__ import annotations

from collections.abc import Callable
from concurrent.futures import Future, ThreadPoolExecutor
from typing import Any, TypeVar

__all__ = ["Halves"]

A = TypeVar("A")
B = TypeVar("B")


class Halves:
    """Runs ``first(*args)`` on the calling thread and ``second(*args)`` on a
    helper thread (or both on the calling thread, in that order).

    Parameters
    ----------
    parallel : bool
        Use the helper thread. The thread is started on the first call and ends
        when this object is garbage-collected or :meth:`close` is called.
    """

    def __init__(self, parallel: bool) -> None:
        if not isinstance(parallel, bool):
            raise TypeError(f"Halves.parallel: a bool, got {parallel!r}")
        self.parallel = parallel
        self._pool: ThreadPoolExecutor | None = None

    def run(
        self, first: Callable[..., A], second: Callable[..., B], *args: Any
    ) -> tuple[A, B]:
        """``(first(*args), second(*args))``; both have finished on return (also
        when one raised: the first exception raised is re-raised)."""
        if not self.parallel:
            return first(*args), second(*args)
        future = self._helper().submit(second, *args)
        try:
            a = first(*args)
        except BaseException:
            future.exception()  # wait: the helper may still touch shared tensors
            raise
        return a, future.result()

    def submit(self, fn: Callable[..., A], *args: Any) -> Future[A]:
        """``fn(*args)`` on the helper thread (queued behind earlier calls), or
        now on the calling thread; read the result with ``.result()``."""
        if self.parallel:
            return self._helper().submit(fn, *args)
        done: Future[A] = Future()
        done.set_result(fn(*args))
        return done

    def _helper(self) -> ThreadPoolExecutor:
        if self._pool is None:
            self._pool = ThreadPoolExecutor(1, thread_name_prefix="halves")
        return self._pool

    def __getstate__(self) -> dict[str, Any]:
        # copies and pickles carry the setting, not the thread
        return {"parallel": self.parallel}

    def __setstate__(self, state: dict[str, Any]) -> None:
        self.parallel = bool(state["parallel"])
        self._pool = None

    def close(self) -> None:
        """Stop the helper thread (a later :meth:`run` starts a new one)."""
        if self._pool is not None:
            self._pool.shutdown(wait=True)
            self._pool = None
