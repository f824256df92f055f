"""Work in threads for the calibration: a profile's refits, a multistart's starts.

XLA:CPU runs one evaluation of a calibration's program on about one core, whatever the
size of its thread pool, so independent refits or starts in threads share the machine
instead of waiting for each other (docs/calibration.md, "Profiles on several cores").
What they share is made safe where it lives (``Tracker.offer`` takes one offer at a
time, ``Objective.evaluate`` keeps each thread's latest evaluation and runs in the
float64 mode its program was compiled in); this module holds what starts and stops them.
"""

from __future__ import annotations

import math
import os
import threading
from collections.abc import Callable, Sequence
from pathlib import Path

import jax

__all__ = [
    "Stopped",
    "Watched",
    "cause",
    "cores",
    "cpu_quota",
    "in_caller_mode",
    "one_at_a_time",
    "run_all",
]

#: where Linux gives a container's CPU limit: cgroup v2 ("QUOTA PERIOD" or "max PERIOD"),
#: and cgroup v1's two files
CGROUP_V2 = Path("/sys/fs/cgroup/cpu.max")
CGROUP_V1 = (
    Path("/sys/fs/cgroup/cpu/cpu.cfs_quota_us"),
    Path("/sys/fs/cgroup/cpu/cpu.cfs_period_us"),
)


def cpu_quota() -> int | None:
    """The cores a CPU limit of this process's control group allows (a container's
    ``--cpus``; rounded up), or None without one. The cores a process may run on
    (``os.sched_getaffinity``) are the host's in such a container: threads beyond the
    quota only wait for each other."""
    try:
        quota, period = CGROUP_V2.read_text().split()[:2]
    except (OSError, ValueError):
        try:
            quota, period = (f.read_text().strip() for f in CGROUP_V1)
        except (OSError, ValueError):
            return None
    try:
        q, p = int(quota), int(period)
    except ValueError:  # ("max": no limit)
        return None
    return max(1, math.ceil(q / p)) if q > 0 and p > 0 else None


def cores() -> int:
    """The cores this process may use: those it may run on, within its control group's
    CPU limit (:func:`cpu_quota`)."""
    try:
        n = len(os.sched_getaffinity(0))
    except AttributeError:  # (not on every platform)
        n = os.cpu_count() or 1
    quota = cpu_quota()
    return max(1, min(n, quota) if quota is not None else n)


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


def one_at_a_time(fn: Callable | None) -> Callable | None:
    """``fn`` (a progress callback; None stays None) called by one thread at a time:
    ``print`` writes a line and its newline apart, so two threads' lines could run
    together, and a caller's callback need not be thread-safe."""
    if fn is None:
        return None
    lock = threading.Lock()

    def call(*args, **kwargs):
        with lock:
            return fn(*args, **kwargs)

    return call


def run_all(
    fn: Callable, items: Sequence, workers: int, stopping: threading.Event, *, name: str
) -> list:
    """``[fn(item) for item in items]``, ``workers`` at a time: this thread and
    ``workers - 1`` others take the next item as each is done, this one the first item
    (its latest evaluation is this thread's, as without threads: a multistart's first
    start is the point the command line evaluated already). The first error (or a
    Ctrl-C) sets ``stopping``, the others stop, and it is raised (the cause, not a
    :class:`Stopped` it caused elsewhere)."""
    items = list(items)
    if workers <= 1 or len(items) <= 1:
        return [fn(item) for item in items]
    results: dict[int, object] = {}
    errors: dict[int, BaseException] = {}
    lock = threading.Lock()
    queue = iter(range(1, len(items)))

    def work(i, call):
        while i is not None and not stopping.is_set():
            try:
                results[i] = call(items[i])
            except BaseException as exc:  # (a Ctrl-C in this thread too)
                errors[i] = exc
                stopping.set()
                return
            with lock:
                i = next(queue, None)

    def take(call):
        with lock:
            i = next(queue, None)
        work(i, call)

    call = in_caller_mode(fn)
    threads = [
        threading.Thread(target=take, args=(call,), name=f"{name}-{k}")
        for k in range(min(workers, len(items)) - 1)
    ]
    for t in threads:
        t.start()
    try:
        work(0, fn)
        for t in threads:
            t.join()
    except BaseException:  # (a Ctrl-C while waiting for the others)
        stopping.set()
        for t in threads:
            t.join()
        raise
    if errors:
        raise cause([errors[i] for i in sorted(errors)])
    return [results[i] for i in range(len(items))]


def cause(errors: Sequence[BaseException]) -> BaseException:
    """Of the errors of work stopped together, the first that is not a :class:`Stopped`
    (the cause, not a stop it caused elsewhere), else the first."""
    return min(errors, key=lambda exc: isinstance(exc, Stopped))
