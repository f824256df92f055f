"""Work in threads for the calibration: a profile's refits, a multistart's starts.

XLA:CPU runs one evaluation of a calibration's program on about one core, whatever the
size of its thread pool, so independent refits or starts in threads share the machine
instead of waiting for each other (docs/calibration.md, "Profiles on several cores").
What they share is made safe where it lives (``Tracker.offer`` takes one offer at a
time, ``Objective.evaluate`` keeps each thread's latest evaluation and runs in the
float64 mode its program was compiled in); this module holds what starts and stops them.
"""

from __future__ import annotations

import threading
from collections.abc import Callable, Sequence
from concurrent.futures import ThreadPoolExecutor, wait

import jax

__all__ = ["Stopped", "Watched", "in_caller_mode", "run_all"]


class Stopped(Exception):
    """A refit or start stopped because another failed or the work was interrupted."""


class Watched:
    """An objective whose evaluations stop (raise :class:`Stopped`) once ``stopping``
    is set; every other attribute is the objective's."""

    def __init__(self, objective, stopping: threading.Event):
        self._objective, self._stopping = objective, stopping

    def evaluate(self, z):
        if self._stopping.is_set():
            raise Stopped("stopped: another refit or start failed, or a Ctrl-C")
        return self._objective.evaluate(z)

    def __getattr__(self, name):
        return getattr(self._objective, name)


def in_caller_mode(fn: Callable) -> Callable:
    """``fn`` to run in another thread in this thread's float64 mode (``jax.enable_x64``
    is a thread's own, and a new thread starts in JAX's default)."""
    x64 = bool(jax.config.jax_enable_x64)

    def call(*args):
        with jax.enable_x64(x64):
            return fn(*args)

    return call


_STOPPED = object()


def run_all(
    fn: Callable, items: Sequence, workers: int, stopping: threading.Event, *, name: str
) -> list:
    """``[fn(item) for item in items]``, ``workers`` at a time: the first item in this
    thread (its latest evaluation is this thread's, as without threads: a multistart's
    first start is the point the command line evaluated already), the others in
    threads. The first error (or a Ctrl-C) sets ``stopping``, waits for the others to
    stop and is raised."""
    items = list(items)
    if workers <= 1 or len(items) <= 1:
        return [fn(item) for item in items]
    pool = ThreadPoolExecutor(min(workers, len(items)) - 1 or 1, thread_name_prefix=name)
    call = in_caller_mode(fn)

    def stop_on_error(f):
        if f.exception() is not None:
            stopping.set()

    futures = []
    try:
        for item in items[1:]:
            futures.append(pool.submit(call, item))
            futures[-1].add_done_callback(stop_on_error)
        try:
            first = fn(items[0])
        except Stopped:  # (stopped by another's error: that one is raised below)
            first = _STOPPED
        wait(futures)
        failed = [f for f in futures if f.exception() is not None]
        if failed:  # the cause, not a Stopped it caused elsewhere (nested pools)
            failed.sort(key=lambda f: isinstance(f.exception(), Stopped))
            failed[0].result()  # (raises it)
        if first is _STOPPED:  # (by a Ctrl-C in a nested pool's caller, say)
            raise Stopped("stopped")
        return [first] + [f.result() for f in futures]
    except BaseException:
        stopping.set()
        raise
    finally:
        pool.shutdown(wait=True)
