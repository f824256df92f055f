"""Refits and starts in threads (the ``workers`` of ``calibrate.profile`` and
``calibrate.optimise``): the profile and the fit are the same whatever their number,
they do run at once, an error or a Ctrl-C in one of them
stops the others, and what the threads share (the tracker that writes checkpoints, the
objective's counts and its latest evaluation) stays right."""

from __future__ import annotations

import threading
import time

import numpy as np
import pytest

from calibrate.objective import Evaluation
from calibrate.optimise import OptimiseOptions, Tracker, optimise
from calibrate.profile import profile
from calibrate.transforms import Transform


class Slow:
    """A linear least-squares objective r = X z - y whose evaluations take ``pause``
    seconds (outside the GIL, as XLA's do) and count how many run at once."""

    robust, robust_scale = "none", 1.0

    def __init__(self, pause=0.002, fail_above=None):
        rng = np.random.default_rng(0)
        X = rng.standard_normal((40, 2))
        X[:, 1] += 0.8 * X[:, 0]  # correlated: each refit moves the other coordinate
        self.X, self.y = X, X @ np.array([0.3, -0.2]) + 0.5 * rng.standard_normal(40)
        self.transform = Transform.for_names(["k_p0", "xi"])
        self.pause, self.fail_above = pause, fail_above
        self.running = self.most = self.calls = 0
        self._lock = threading.Lock()

    def evaluate(self, z):
        z = np.asarray(z, float)
        if self.fail_above is not None and z[0] > self.fail_above:
            raise RuntimeError("the model broke")
        with self._lock:
            self.running += 1
            self.calls += 1
            self.most = max(self.most, self.running)
        time.sleep(self.wait(z))
        with self._lock:
            self.running -= 1
        r = self.X @ z - self.y
        return Evaluation(z, r, self.X.copy(), [], np.zeros(1), 0.5 * float(r @ r), True)

    def wait(self, z):
        """The seconds an evaluation at z takes."""
        return self.pause

    def optimum(self):
        return self.evaluate(np.linalg.lstsq(self.X, self.y, rcond=None)[0])


def _profile_threads() -> list[str]:
    return [t.name for t in threading.enumerate() if t.name.startswith("profile")]


@pytest.mark.parametrize("workers", [2, 4])
def test_a_profile_is_the_same_whatever_its_workers(workers):
    serial = Slow()
    best = serial.optimum()
    serial.calls = 0
    args = dict(index=0, s2=0.25, step=0.1, max_steps=4, extend=2, max_iter=8)
    one = profile(serial, best, **args)
    assert serial.most == 1
    many_obj = Slow(pause=0.01)  # (long enough for the threads to overlap on a busy machine)
    tracker = Tracker()
    tracker.offer(best, 0, 0)
    lines: list[str] = []
    many = profile(many_obj, best, **args, workers=workers, tracker=tracker, progress=lines.append)
    assert many == one  # every point, bound and refit, to the last bit
    assert many_obj.calls == serial.calls
    assert many_obj.most >= 2  # the refits ran at once
    assert many_obj.most <= workers
    assert len(lines) == len(one["points"]) - 1  # one line a point, in the order they end
    assert not _profile_threads()  # every thread ended with the profile


def test_an_error_in_one_refit_stops_the_others_and_is_raised():
    obj = Slow(pause=0.01)
    best = obj.optimum()
    obj.fail_above = best.z[0] + 0.15  # the second point of the upper side
    with pytest.raises(RuntimeError, match="the model broke"):
        profile(obj, best, 0, 0.25, step=0.1, max_steps=5, extend=3, max_iter=8, workers=4)
    assert not _profile_threads()
    serial = Slow(pause=0.0)
    profile(serial, best, 0, 0.25, step=0.1, max_steps=5, extend=3, max_iter=8)
    assert obj.calls < serial.calls / 2  # the lower side stopped when the upper failed


def test_a_ctrl_c_in_a_refit_thread_stops_the_profile():
    obj = Slow(pause=0.02)  # (a point takes longer than the wait for the stop)
    best = obj.optimum()
    full = profile(Slow(pause=0.0), best, 0, 0.25, step=0.1, max_steps=5, max_iter=8)
    seen = []

    def progress(line):
        seen.append(line)
        if len(seen) == 2:
            raise KeyboardInterrupt

    with pytest.raises(KeyboardInterrupt):
        profile(obj, best, 0, 0.25, step=0.1, max_steps=5, max_iter=8, workers=2, progress=progress)
    # (the other side may end the point it is at)
    assert len(seen) <= 3 < len(full["points"]) - 1 and not _profile_threads()


def test_the_tracker_takes_one_offer_at_a_time():
    """A profile's refits offer their points from several threads; the tracker's
    ``on_improve`` writes the checkpoint file, so two of them must never run at once, and
    the best kept is the lowest offered."""
    inside, most, calls = [0], [0], []
    lock = threading.Lock()

    def on_improve(ev, iteration, start):
        with lock:
            inside[0] += 1
            most[0] = max(most[0], inside[0])
        time.sleep(0.001)  # (a checkpoint's write)
        calls.append(ev.loss)
        with lock:
            inside[0] -= 1

    tracker = Tracker(on_improve=on_improve)
    z = np.zeros(1)

    def offer(losses):
        for loss in losses:
            tracker.offer(Evaluation(z, z, z[None], [], z, loss, True), 0, 0)

    lists = [list(np.linspace(100.0 - k, 1.0 + k / 10, 40)) for k in range(4)]
    threads = [threading.Thread(target=offer, args=(ls,)) for ls in lists]
    for t in threads:
        t.start()
    for t in threads:
        t.join()
    assert most[0] == 1
    assert tracker.best.loss == 1.0
    assert calls == sorted(calls, reverse=True)  # each call an improvement on the last


def _tiny_objective():
    """A grouted triaxial of 5 Euler steps, fad0_n and beta fitted (compiles in seconds)."""
    import calibrate.objective as obj_mod
    import micromech as mm
    from calibrate.model import BatchedModel, TestSpec
    from micromech import scenes

    specs = [TestSpec("tx", scenes.drained_triaxial(100.0, 2.0, steps=5), 0.57)]
    grouted = mm.material("fontainebleau", "intra-j-0.175")
    model = BatchedModel(specs, grouted, ("fad0_n", "beta"), scheme="euler", bender=False)
    series = obj_mod.Series(0, "q_kPa", np.array([0.5, 1.0, 2.0]), np.array([50.0, 90, 120]))
    return obj_mod.Objective(model, [series], Transform.for_names(model.names))


ZA, ZB = np.log([300.0, 2.0]), np.log([250.0, 3.0])


def test_each_thread_keeps_its_own_latest_evaluation():
    """``Objective.evaluate`` gives the latest call's evaluation again for the same z
    without running the model (the command line evaluates the start, and the fit starts
    from it). With refits in threads, "latest" is the calling thread's: a shared one
    would be the other thread's, so a repeated z ran again and the evaluation counts
    (in the result) depended on how the threads interleaved."""
    obj = _tiny_objective()
    here = obj.evaluate(ZA)
    there = []
    other = threading.Thread(target=lambda: there.append(obj.evaluate(ZB)))
    other.start()
    other.join()
    assert obj.evaluations == 2
    assert obj.evaluate(ZA) is here  # this thread's latest, not run again
    assert obj.evaluations == 2
    assert there[0].loss != here.loss


def test_a_refit_thread_evaluates_in_the_mode_the_program_was_compiled_in():
    """JAX's float64 mode (``jax.enable_x64``) is the calling thread's: ``run_config``
    enables it around the calibration, and a thread it starts begins in the default,
    float32. The profile's refits then called the float64 program with z truncated to
    float32 and failed with a TypeError (the command line, which enables float64 for
    the whole process, did not show it; these tests' conftest does the same, so the
    process-wide mode is turned off here, and back)."""
    import jax

    was = jax.config.jax_enable_x64
    jax.config.update("jax_enable_x64", False)
    try:
        with jax.enable_x64(True):
            obj = _tiny_objective()
            here = obj.evaluate(ZB)
            best = obj.evaluate(ZA)
        got = []
        other = threading.Thread(target=lambda: got.append(obj.evaluate(ZB, rerun=True)))
        other.start()
        other.join()
        assert got and got[0].r.dtype == np.float64
        np.testing.assert_array_equal(got[0].r, here.r)
        np.testing.assert_array_equal(got[0].J, here.J)
        with jax.enable_x64(True):  # as run_config calls it
            prof = profile(obj, best, 1, 1.0, max_steps=2, extend=0, max_iter=2, workers=2)
        assert len(prof["points"]) == 5 and all(np.isfinite(p["loss"]) for p in prof["points"])
    finally:
        jax.config.update("jax_enable_x64", was)


def _no_cgroup_limit(monkeypatch, tmp_path):
    from calibrate import _threads

    monkeypatch.setattr(_threads, "CGROUP_V2", tmp_path / "none" / "cpu.max")
    monkeypatch.setattr(_threads, "CGROUP_V1", (tmp_path / "none" / "q", tmp_path / "none" / "p"))
    return _threads


@pytest.mark.parametrize("cores,expected", [(1, 1), (2, 2), (3, 3), (16, 4)])
def test_a_profile_uses_the_cores_it_may_up_to_four(monkeypatch, tmp_path, cores, expected):
    from calibrate import cli

    _no_cgroup_limit(monkeypatch, tmp_path)  # (the machine's own limit, if any, left out)
    monkeypatch.setattr(cli.os, "sched_getaffinity", lambda pid: set(range(cores)), raising=False)
    assert cli.workers(None) == expected
    assert cli.workers(7) == 7  # (given in [options]: as given)


@pytest.mark.parametrize(
    "v2,v1,expected",
    [
        ("150000 100000\n", None, 2),  # (--cpus=1.5: two threads can run)
        ("50000 100000\n", None, 1),
        ("max 100000\n", None, 16),  # (no limit)
        (None, ("300000", "100000"), 3),  # (cgroup v1)
        (None, ("-1", "100000"), 16),  # (v1 without a limit)
        ("garbage\n", None, 16),
    ],
)
def test_the_default_workers_keep_within_a_containers_cpu_limit(
    monkeypatch, tmp_path, v2, v1, expected
):
    """In a container limited to fewer CPUs than the host has (docker --cpus), the
    cores a process may run on are the host's: the default took 4 workers on a
    1.5-CPU container, whose threads then only waited for each other."""
    from calibrate import cli

    threads = _no_cgroup_limit(monkeypatch, tmp_path)
    if v2 is not None:
        threads.CGROUP_V2.parent.mkdir(parents=True)
        threads.CGROUP_V2.write_text(v2)
    if v1 is not None:
        threads.CGROUP_V1[0].parent.mkdir(parents=True)
        for f, text in zip(threads.CGROUP_V1, v1, strict=True):
            f.write_text(text + "\n")
    monkeypatch.setattr(cli.os, "sched_getaffinity", lambda pid: set(range(16)), raising=False)
    assert threads.cores() == expected
    assert cli.workers(None) == min(4, expected)


def _same_run(a, b):
    """Two OptimiseResults alike but for their times."""
    assert a.best.loss == b.best.loss and np.array_equal(a.best.z, b.best.z)
    assert (a.iterations, a.evaluations, a.converged, a.message) == (
        b.iterations,
        b.evaluations,
        b.converged,
        b.message,
    )
    assert a.starts == b.starts
    drop = lambda h: [{k: v for k, v in row.items() if k != "time_s"} for row in h]  # noqa: E731
    assert drop(a.history) == drop(b.history)


def test_a_multistart_is_the_same_whatever_its_workers():
    opts = OptimiseOptions("lm", 6, multistart=4, spread=1.0, seed=3)
    one_obj, many_obj = Slow(), Slow(pause=0.01)
    z0 = np.array([2.0, -2.0])
    one = optimise(one_obj, z0, opts, progress=None)
    lines = []
    many = optimise(many_obj, z0, opts, progress=lines.append, workers=4)
    _same_run(one, many)
    assert one_obj.most == 1 and 2 <= many_obj.most <= 4
    assert {line.split()[2] for line in lines} == {"0", "1", "2", "3"}  # every start's lines
    assert not [t for t in threading.enumerate() if t.name.startswith("start")]


def test_an_error_in_one_start_stops_the_others_and_is_raised():
    obj = Slow(pause=0.01)
    opts = OptimiseOptions("lm", 20, multistart=4, spread=1.0, seed=3)
    # (start 1 is drawn past z_0 = 2.3 at this seed: it fails on its first evaluation)
    from calibrate.optimise import start_points

    zs = start_points(np.array([1.5, -2.0]), opts)
    assert [z[0] > 2.3 for z in zs] == [False, True, False, False]
    obj.fail_above = 2.3
    tracker = Tracker()
    with pytest.raises(RuntimeError, match="the model broke"):
        optimise(obj, np.array([1.5, -2.0]), opts, progress=None, tracker=tracker, workers=4)
    full = Slow(pause=0.0)
    optimise(full, np.array([1.5, -2.0]), opts, progress=None)
    assert obj.calls < full.calls / 2  # the other starts stopped
    assert not [t for t in threading.enumerate() if t.name.startswith("start")]


class Flat(Slow):
    """``Slow`` with a third coordinate the residuals do not depend on (an
    unidentifiable parameter, the kind the command line profiles), and the latest
    evaluation of each thread given again for the same z, as ``Objective.evaluate``
    does; ``calls`` counts the model's runs (the result's ``evaluations``)."""

    def __init__(self, pause=0.002):
        super().__init__(pause)
        self.X = np.column_stack([self.X, np.zeros(len(self.y))])
        self.transform = Transform.for_names(["k_p0", "xi", "beta"])
        self._local = threading.local()

    def evaluate(self, z):
        z = np.asarray(z, float)
        last = getattr(self._local, "last", None)
        if last is not None and np.array_equal(last.z, z):
            return last
        self._local.last = super().evaluate(z)
        return self._local.last

    def optimum(self):
        z = np.zeros(3)
        z[:2] = np.linalg.lstsq(self.X[:, :2], self.y, rcond=None)[0]
        return self.evaluate(z)


@pytest.mark.parametrize("workers", [2, 4])
def test_a_flat_profile_counts_the_same_evaluations_whatever_its_workers(workers):
    """Profiling a parameter the data do not determine, each refit ends where it
    starts (the others are at their optimum already), so a point's two warm starts, from
    the point before and from the optimum, are the same z. With one worker the second
    refit's evaluation was the first's again (the thread's latest evaluation); with
    several it ran in a thread of its own and ran the model again: 22 evaluations
    against 12, in the result's count. The same start is now refitted once."""
    args = dict(index=2, s2=0.25, step=0.5, max_steps=4, extend=2, max_iter=8)
    serial = Flat()
    best = serial.optimum()
    serial.calls = 0
    one = profile(serial, best, **args)
    assert all(p["dloss"] == 0.0 for p in one["points"])  # (flat: every point compatible)
    many_obj = Flat(pause=0.01)
    many = profile(many_obj, many_obj.optimum(), **args, workers=workers)
    many_obj.calls -= 1  # (the optimum's)
    assert many == one
    assert serial.calls == many_obj.calls == len(one["points"]) - 1  # one a point


class Lopsided(Slow):
    """``Slow`` whose evaluations below ``z_0 = low`` take ``slow`` seconds."""

    def __init__(self, low, slow=0.06):
        super().__init__(pause=0.005)
        self.low, self.slow = low, slow

    def wait(self, z):
        return self.slow if z[0] < self.low else self.pause


def test_a_profile_runs_at_most_its_workers_refits_at_once():
    """A point's one refit (the first point of a side, from the optimum) ran in its
    side's thread, outside the pool of ``workers`` threads: with 2 workers, the lower
    side's first refit (slow here) ran beside the upper side's next point's two refits,
    3 at once on 2 cores. Every refit now runs in the pool."""
    best = Slow().optimum()
    obj = Lopsided(best.z[0])
    args = dict(index=0, s2=0.25, step=0.1, max_steps=4, extend=0, max_iter=8)
    prof = profile(obj, best, **args, workers=2)
    assert obj.most == 2  # (not 3)
    assert prof == profile(Slow(pause=0.0), best, **args)
    assert not _profile_threads()


class Saturated(Slow):
    """``Slow`` whose model sees z clipped to [-1, 1] (a parameter past its cap): every
    start beyond the cap in both coordinates has the same loss and no gradient. Start 0
    (at z0) is slow, so that the starts in threads offer theirs first."""

    def __init__(self, z0, pause=0.0):
        super().__init__(pause)
        self.z0 = np.asarray(z0, float)

    def wait(self, z):
        return 0.05 if np.array_equal(z, self.z0) and self.pause else self.pause

    def evaluate(self, z):
        z = np.asarray(z, float)
        time.sleep(self.wait(z))
        r = self.X @ np.clip(z, -1.0, 1.0) - self.y
        J = self.X * (np.abs(z) < 1.0)
        return Evaluation(z, r, J, [], np.zeros(1), 0.5 * float(r @ r), True)


def test_a_multistart_keeps_the_same_start_of_equal_losses_whatever_its_workers():
    """Starts of equal losses (here past a cap, where the loss does not change) were
    kept in the order the threads offered them: one after the other, start 0's;
    in threads, the first start to offer (here start 1, 2 or 3), so the result's point
    depended on the workers. The earliest start of equal losses is kept."""
    z0 = np.array([3.0, 3.0])
    opts = OptimiseOptions("lm", 6, multistart=4, spread=0.9, seed=3)
    one = optimise(Saturated(z0), z0, opts, progress=None)
    assert len({s["loss"] for s in one.starts}) == 1  # (every start alike)
    tracker = Tracker()
    many = optimise(Saturated(z0, pause=0.01), z0, opts, progress=None, workers=4, tracker=tracker)
    assert tracker.best_start == 0 and np.array_equal(many.best.z, z0)
    _same_run(one, many)


class Broken(Slow):
    """``Slow`` that fails at the upper side's second point from the optimum (``best``'s
    other coordinate), and whose other evaluations there take 0.2 s, listed in
    ``upper``."""

    def __init__(self, best):
        super().__init__(pause=0.01)
        self.best, self.upper = best, []

    def far(self, z):
        return z[0] > self.best.z[0] + 0.15

    def evaluate(self, z):
        z = np.asarray(z, float)
        if self.far(z) and z[1] == self.best.z[1]:
            raise RuntimeError("the model broke")
        if self.far(z):
            self.upper.append(z)
        return super().evaluate(z)

    def wait(self, z):
        return 0.2 if self.far(z) else self.pause


def test_an_error_in_a_point_s_second_refit_stops_its_first_at_once():
    """An error in a refit of the profile's pool was seen when its side's thread read
    it, after the point's refits listed before it had ended: the refit from the point
    before (slow here) ran to its end, and the other side went on meanwhile. It now
    stops the others at their next evaluation, and is raised."""
    best = Slow().optimum()
    obj = Broken(best)
    with pytest.raises(RuntimeError, match="the model broke"):
        profile(obj, best, 0, 0.25, step=0.1, max_steps=5, extend=0, max_iter=8, workers=4)
    assert len(obj.upper) == 1  # the evaluation under way when the other failed (not 2)
    assert not _profile_threads()


class Inside:
    """A progress callback that takes its time and counts the threads inside it."""

    def __init__(self):
        self.lines, self.inside, self.most = [], 0, 0
        self._lock = threading.Lock()

    def __call__(self, line):
        with self._lock:
            self.inside += 1
            self.most = max(self.most, self.inside)
        time.sleep(0.01)  # (print's line, then its newline)
        self.lines.append(line)
        with self._lock:
            self.inside -= 1


def test_progress_is_called_by_one_thread_at_a_time():
    """The starts of a multistart and the sides of a profile called ``progress`` from
    their threads at once: ``print`` writes a line and its newline apart, so the
    command's lines could run together, and a caller's callback had to be thread-safe.
    It is now called by one thread at a time, every line still given."""
    opts = OptimiseOptions("lm", 6, multistart=4, spread=1.0, seed=3)
    z0 = np.array([2.0, -2.0])
    seen = Inside()
    many = optimise(Slow(pause=0.0), z0, opts, progress=seen, workers=4)
    assert seen.most == 1 and len(seen.lines) == many.iterations
    best = Slow().optimum()
    seen = Inside()
    args = dict(index=0, s2=0.25, step=0.1, max_steps=4, extend=0, max_iter=8)
    prof = profile(Slow(pause=0.0), best, **args, workers=4, progress=seen)
    assert seen.most == 1 and len(seen.lines) == len(prof["points"]) - 1
