"""Optimisers for the calibration: Levenberg-Marquardt (default), Adam and L-BFGS.

All three work on the unconstrained coordinates ``z`` of an objective with the method
``evaluate(z) -> Evaluation`` (residuals ``r``, exact Jacobian ``J = dr/dz``) and share
the same rules:

* a point whose residuals or Jacobian are not finite (NaN from the model, a failed
  simulation) is **rejected** and the step is retried smaller; it is never accepted; a
  run whose steps shrink to nothing on such points (the loss falls towards a region
  where the model fails) stops with ``converged`` false, saying so;
* one progress line per iteration: loss, step length (in ``z``), wall time;
* the best point seen so far is kept (:class:`Tracker`) and handed to ``on_improve``
  after every improvement, so an interrupted run still has it;
* ``multistart`` > 1 runs from the given start and from points spread around it in
  ``z`` (a factor ``exp(spread)`` for log-mapped parameters) and keeps the best;
  ``multistart="auto"`` runs the given start, and the other starts of a multistart of
  :data:`AUTO_STARTS` only if its residuals are above the noise level (residual variance
  above 1 by more than :data:`~calibrate.uncertainty.RESIDUAL_SDS` of its sampling SDs:
  a far local minimum says so, docs/calibration.md section 3).

Levenberg-Marquardt solves ``(J~^T J~ + mu D) h = -J~^T r~`` with Marquardt's scaling
``D`` (the running maximum of diag(J~^T J~)) and Nielsen's update of the damping ``mu``;
``mu -> 0`` is Gauss-Newton. With a robust loss, ``r~, J~`` are the residuals and Jacobian
weighted by ``sqrt(rho'(r^2))`` (iteratively reweighted least squares). Adam
(``optax.adam``) and L-BFGS (the ``optax.scale_by_lbfgs`` direction with a backtracking
Armijo line search in Python, so that NaN points can be rejected) use the gradient
``J~^T r~``, exact as well. The default was chosen by measurement (docs/calibration.md).
"""

from __future__ import annotations

import math
import threading
import time
from collections.abc import Callable
from dataclasses import dataclass, field

import numpy as np
import optax

from ._checks import is_number, whole
from ._threads import Watched, one_at_a_time, run_all
from .uncertainty import residual_check

__all__ = ["AUTO_STARTS", "METHODS", "OptimiseOptions", "OptimiseResult", "Tracker", "optimise"]

#: the starts of ``multistart="auto"`` when the first one's residuals are above the noise
#: level: with four, none of the twin coverage study's 30 fits ended in a far minimum,
#: against 2 with one start (docs/calibration.md section 3)
AUTO_STARTS = 4

METHODS = ("lm", "adam", "lbfgs")
MU_MAX = 1e16  # damping at which LM gives up: no step of any size decreases the loss
MAX_HALVINGS = 30  # step halvings tried after NaN or no decrease before stopping


@dataclass(frozen=True)
class OptimiseOptions:
    """Settings of :func:`optimise`.

    Parameters
    ----------
    method : {'lm', 'adam', 'lbfgs'}
    max_iter : int
        Iterations per start (an iteration is one trial step; LM counts rejected ones).
    ftol : float
        Stop when an accepted step lowers the loss by less than ``ftol * loss`` (LM: the
        predicted decrease too; Adam runs to ``max_iter`` or ``gtol``).
    xtol : float
        LM: stop when the step is shorter than ``xtol * (|z| + xtol)`` (L-BFGS stops
        when its line search finds no decrease).
    gtol : float
        Stop when ``max |gradient|`` falls below ``gtol``.
    max_step : float
        Largest change of any coordinate in one step (a factor ``e**max_step`` on a
        log-mapped parameter).
    learning_rate : float
        Adam's step size in ``z``.
    multistart : int or "auto"
        Number of starts (>= 1); ``"auto"``: one, and :data:`AUTO_STARTS` if its best
        point's residuals are above the noise level (normalised residuals, as
        :class:`calibrate.objective.Objective` gives them) or its start gives NaN.
        1 here, for any least-squares problem; ``"auto"`` is the default of a
        calibration's ``[options] multistart``, whose residuals are normalised.
    spread : float
        Half-width (> 0) of the box in ``z`` from which the extra starts are drawn.
    seed : int
        Seed of the extra starts (>= 0).
    frozen : tuple of int
        Coordinates held at their start (LM only; used by profiles).
    stol : float
        LM: stop when the Gauss-Newton step (damping below 1) predicts a decrease below
        ``stol * s^2``, with ``s^2 = 2 loss / (residuals - parameters)`` the residual
        variance: such a step would move the parameters by less than ``sqrt(2 stol)``
        standard errors (0.1 at the default 5e-3), which no inference drawn from the fit
        can see. The bonded model's misfit is not smooth below that scale (a jump of
        about 1e-3 s^2 at any step size, from the contacts' saturation fade), so smaller
        steps there only spend evaluations. 0 switches the test off.
    """

    method: str = "lm"
    max_iter: int = 50
    ftol: float = 1e-6
    xtol: float = 1e-10
    gtol: float = 1e-10
    max_step: float = 2.0
    learning_rate: float = 0.05
    multistart: int | str = 1
    spread: float = 0.5
    seed: int = 0
    frozen: tuple[int, ...] = ()
    stol: float = 5e-3

    def __post_init__(self):
        if self.method not in METHODS:
            raise ValueError(
                f"optimiser={self.method!r} is not allowed; allowed: {', '.join(METHODS)}"
            )
        for name, lo in (("max_iter", 1), ("multistart", 1), ("seed", 0)):
            v = getattr(self, name)
            # (multistart: its every refusal names "auto" too, as the configuration's does)
            auto = " or 'auto'" if name == "multistart" else ""
            if name == "multistart" and isinstance(v, str) and v == "auto":
                object.__setattr__(self, name, "auto")  # (a NumPy string: Python's)
                continue
            if not isinstance(v, (int, np.integer)) or isinstance(v, bool) or v < lo:
                raise ValueError(
                    f"{name}={v!r} is not allowed; it must be an integer >= {lo}{auto}"
                )
            object.__setattr__(self, name, int(v))  # (NumPy's integers too)
        for name in ("ftol", "xtol", "gtol", "stol", "max_step", "learning_rate", "spread"):
            v = getattr(self, name)
            positive = name in ("max_step", "learning_rate", "spread")
            if not (is_number(v) and math.isfinite(v) and (v > 0 if positive else v >= 0)):
                raise ValueError(
                    f"{name}={v!r} is not allowed; it must be a finite number "
                    f"{'>' if positive else '>='} 0"
                )
            object.__setattr__(self, name, float(v))
        frozen = self.frozen
        if isinstance(frozen, (str, bytes)) or not all(
            isinstance(i, (int, np.integer)) and not isinstance(i, bool) and i >= 0
            for i in np.ravel(np.asarray(frozen, object))
        ):
            raise ValueError(
                f"frozen={frozen!r} is not allowed; it must be a tuple of coordinate "
                "indices (integers >= 0)"
            )
        if len(set(np.ravel(np.asarray(frozen, object)))) != np.size(frozen):
            raise ValueError(f"frozen={frozen!r} is not allowed: it names a coordinate twice")
        if self.frozen and self.method != "lm":
            raise ValueError("frozen coordinates are supported by method 'lm' only")


@dataclass
class Tracker:
    """Keeps the best finite evaluation seen and reports improvements.

    ``on_improve(evaluation, iteration, start)`` is called after each improvement;
    ``iterations`` counts the iterations of every run it was given to (an interrupted
    run's count). Offers from several threads (a profile's refits) are taken one at a
    time, and ``on_improve`` is called under the same lock (a checkpoint is written by
    one thread at a time). Of equal losses the one of the earliest start, then
    iteration, is kept: the one offered first when the starts run one after the other,
    whatever order threads offer them in.
    """

    on_improve: Callable | None = None
    best: object = None  # Evaluation
    best_iteration: int = 0
    best_start: int = 0
    iterations: int = 0
    _lock: threading.RLock = field(default_factory=threading.RLock, repr=False, compare=False)

    def offer(self, ev, iteration: int, start: int) -> bool:
        with self._lock:
            if not ev.finite:
                return False
            if self.best is not None and not ev.loss < self.best.loss:
                earlier = (start, iteration) < (self.best_start, self.best_iteration)
                if not (ev.loss == self.best.loss and earlier):
                    return False
            self.best, self.best_iteration, self.best_start = ev, iteration, start
            if self.on_improve is not None:
                self.on_improve(ev, iteration, start)
            return True


@dataclass
class OptimiseResult:
    """Outcome of :func:`optimise` (the best point over all starts)."""

    best: object  # Evaluation at the best point
    loss: float
    iterations: int
    evaluations: int
    wall_s: float
    converged: bool
    message: str
    method: str
    starts: list[dict] = field(default_factory=list)
    history: list[dict] = field(default_factory=list)


class _Run:
    """Book-keeping of one start: counters, progress lines, history."""

    def __init__(self, obj, tracker, progress, start, t0, method):
        self.obj, self.tracker, self.progress = obj, tracker, progress
        self.start, self.t0, self.method = start, t0, method
        self.iterations = 0
        self.evaluations = 0
        self.history: list[dict] = []

    def evaluate(self, z):
        self.evaluations += 1
        return self.obj.evaluate(z)

    def report(self, loss, step, note=""):
        self.iterations += 1
        with self.tracker._lock:  # (a multistart's starts in threads share it)
            self.tracker.iterations += 1
        t = time.perf_counter() - self.t0
        self.history.append(
            {
                "start": self.start,
                "iteration": self.iterations,
                "loss": loss,
                "step": step,
                "time_s": t,
                "note": note,
            }
        )
        if self.progress is not None:
            self.progress(
                f"{self.method} start {self.start} iter {self.iterations:3d}  "
                f"loss {loss:.6e}  step {step:.3e}  t {t:7.2f} s  {note}".rstrip()
            )


def _why(obj, ev) -> str:
    describe = getattr(obj, "failure", None)
    return (describe(ev) if describe is not None else "") or "NaN"


def _weighted(obj, ev):
    return ev.weighted(getattr(obj, "robust", "none"), getattr(obj, "robust_scale", 1.0))


def stationary(obj, ev, stol: float, held=()) -> bool:
    """Whether ``ev`` passes Levenberg-Marquardt's ``stol`` test undamped in the
    coordinates not ``held``: the Gauss-Newton step from it would lower the loss by at
    most ``stol s^2`` (it would move them by less than ``sqrt(2 stol)`` standard errors).
    For a point the optimiser did not end at: a profile's refit, with the profiled
    parameter ``held`` (its profile, not this test, says how the loss varies with it).
    Directions the data do not determine (singular values below 1e-6 of the largest)
    are left out."""
    r, J = _weighted(obj, ev)
    free = [j for j in range(J.shape[1]) if j not in set(held)]
    dof = J.shape[0] - J.shape[1]
    if dof <= 0 or not free:
        return dof > 0
    Jf = J[:, free]
    step = Jf @ np.linalg.lstsq(Jf, -r, rcond=1e-6)[0]
    return _within_stol(-(r @ step + 0.5 * float(step @ step)), ev.loss, dof, stol)


def _within_stol(pred: float, loss: float, dof: int, stol: float) -> bool:
    """Whether a step's predicted decrease of the loss is at most ``stol s^2``, with
    ``s^2 = 2 loss / dof`` the residual variance (the ``stol`` test)."""
    return bool(pred <= stol * 2.0 * loss / dof)


def _clip(h, max_step):
    big = float(np.max(np.abs(h))) if h.size else 0.0
    return h * (max_step / big) if big > max_step else h


def _boxed_in(why: str, step: float) -> str:
    return (
        f"stopped, not converged: the trial steps from this point fail ({why}) down to a "
        f"step of {step:.2e} (a region where the model cannot be evaluated)"
    )


def _lm(run: _Run, ev, o: OptimiseOptions):
    mu, nu = 1e-3, 2.0
    D = None
    # why the latest trial points failed (NaN), until a point at a shorter step is
    # finite and no lower or a step near Gauss-Newton's is taken: a step shrunk to
    # nothing by failed points (a region where the model fails) is no convergence
    failing = ""
    # the length (largest coordinate) of the trial steps: max_step, halved after a
    # rejected step it shortened (raising mu alone can leave the damped step longer than
    # the clip: the same clipped step, the same point, again), doubled back towards
    # max_step after an accepted one
    radius = o.max_step
    free = [j for j in range(ev.z.size) if j not in set(o.frozen)]
    for _ in range(o.max_iter):
        r, J = _weighted(run.obj, ev)
        if o.frozen:
            J = J.copy()
            J[:, list(o.frozen)] = 0.0
        A = J.T @ J
        g = J.T @ r
        if float(np.max(np.abs(g))) <= o.gtol:
            return ev, True, "converged: gradient below gtol"
        diag = np.diag(A).copy()
        diag[list(o.frozen)] = 1.0  # (frozen: no column, and no step below)
        D = diag if D is None else np.maximum(D, diag)
        Ds = np.maximum(D, 1e-12 * max(float(np.max(D)), 1e-300))
        # frozen coordinates: h = 0 exactly (the solve over every coordinate moved them
        # by up to 1e-4 where their damping met a small singular value of the others)
        raw = np.zeros_like(g)
        M = (A + mu * np.diag(Ds))[np.ix_(free, free)]
        raw[free] = np.linalg.lstsq(M, -g[free], rcond=None)[0]
        h = _clip(raw, o.max_step)
        step = float(np.linalg.norm(h))
        if step <= o.xtol * (float(np.linalg.norm(ev.z)) + o.xtol):
            if failing:
                return ev, False, _boxed_in(failing, step)
            return ev, True, "converged: step below xtol"
        pred = -(g @ h + 0.5 * h @ A @ h)
        # the tests of convergence judge the damped step, not its clip: a step clipped
        # short predicts little where the whole step would move the parameters far
        whole = pred if h is raw else -(g @ raw + 0.5 * raw @ A @ raw)
        dof = J.shape[0] - (J.shape[1] - len(o.frozen))  # no s^2 without residual dof
        if dof > 0 and mu <= 1.0 and _within_stol(whole, ev.loss, dof, o.stol):
            return (
                ev,
                True,
                (
                    f"converged: the next step would move the parameters by less than "
                    f"{math.sqrt(2.0 * o.stol):.2g} standard errors (stol)"
                ),
            )
        trial = _clip(raw, radius)  # (h itself while the radius is max_step)
        limited = trial is not raw  # (its length is the clip's: a rejection halves it)
        step = float(np.linalg.norm(trial))
        tried = -(g @ trial + 0.5 * trial @ A @ trial)
        new = run.evaluate(ev.z + trial)
        if not new.finite:
            mu, nu = mu * nu, nu * 2.0
            radius *= 0.5 if limited else 1.0
            failing = _why(run.obj, new)
            run.report(ev.loss, step, f"rejected ({failing}), damping raised")
        else:
            actual = ev.loss - new.loss
            gain = actual / tried if tried > 0 else -1.0
            if gain > 1e-4:
                ev = new
                run.tracker.offer(ev, run.iterations + 1, run.start)
                mu *= max(1.0 / 3.0, 1.0 - (2.0 * gain - 1.0) ** 3)
                nu = 2.0
                radius = min(o.max_step, 2.0 * radius)
                failing = failing if mu > 1.0 else ""
                run.report(ev.loss, step, f"mu {mu:.2e}")
                small = o.ftol * max(new.loss, 1e-300)
                # a tiny step under heavy damping (e.g. boxed in by failed simulations)
                # is no sign of convergence: only a near Gauss-Newton step counts
                if actual <= small and whole <= small and mu <= 1.0:
                    return ev, True, "converged: loss change below ftol"
                continue
            mu, nu = mu * nu, nu * 2.0
            radius *= 0.5 if limited else 1.0
            failing = ""
            run.report(ev.loss, step, "rejected: no decrease, damping raised")
        if mu > MU_MAX:
            if failing:
                return ev, False, _boxed_in(failing, step)
            return ev, True, "converged: no step decreases the loss (damping at its limit)"
    return ev, False, f"stopped: max_iter={o.max_iter} reached"


def _search(run: _Run, ev, direction, g, o: OptimiseOptions, *, armijo=True):
    """Backtracking from a full step; NaN points and (with armijo) no decrease are halved.

    Returns (evaluation or None, step length, NaN points rejected, note); with None, the
    note is empty where the shortest step tried was a finite point, no lower, and says
    why it failed where it was NaN."""
    direction = _clip(direction, o.max_step)
    slope = float(g @ direction)
    t = 1.0
    nans = 0
    for _ in range(MAX_HALVINGS):
        new = run.evaluate(ev.z + t * direction)
        nans += not new.finite
        if new.finite and (not armijo or new.loss <= ev.loss + 1e-4 * t * slope):
            note = f"rejected {nans} NaN point(s), " if nans else ""
            note += f"step fraction {t:g}" if t != 1.0 else ""
            return new, t * float(np.linalg.norm(direction)), nans, note.rstrip(", ")
        t *= 0.5
    if new.finite:
        return None, 0.0, nans, ""
    shortest = 2.0 * t * float(np.linalg.norm(direction))
    return None, 0.0, nans, _boxed_in(_why(run.obj, new), shortest)


def _adam(run: _Run, ev, o: OptimiseOptions):
    tx = optax.adam(o.learning_rate)
    state = tx.init(ev.z)
    for _ in range(o.max_iter):
        r, J = _weighted(run.obj, ev)
        g = J.T @ r
        if float(np.max(np.abs(g))) <= o.gtol:
            return ev, True, "converged: gradient below gtol"
        updates, state = tx.update(g, state, ev.z)
        new, step, _, note = _search(run, ev, np.asarray(updates, float), g, o, armijo=False)
        if new is None:  # (every point was NaN)
            return ev, False, note
        ev = new
        run.tracker.offer(ev, run.iterations + 1, run.start)
        run.report(ev.loss, step, note)
    return ev, False, f"stopped: max_iter={o.max_iter} reached"


def _lbfgs(run: _Run, ev, o: OptimiseOptions):
    tx = optax.scale_by_lbfgs()
    state = tx.init(ev.z)
    for k in range(o.max_iter):
        r, J = _weighted(run.obj, ev)
        g = J.T @ r
        if float(np.max(np.abs(g))) <= o.gtol:
            return ev, True, "converged: gradient below gtol"
        precond, state = tx.update(g, state, ev.z)
        direction = -np.asarray(precond, float)
        # a step of the quasi-Newton direction, whole: the first is the gradient scaled
        # to length 1 at most, and a clipped one is short (each lowers the loss a little
        # far from the optimum; no sign of convergence)
        newton = k > 0 and _clip(direction, o.max_step) is direction
        if not np.all(np.isfinite(direction)) or g @ direction >= 0:
            direction = -g / max(float(np.linalg.norm(g)), 1e-300)
            newton = False
        new, step, nans, note = _search(run, ev, direction, g, o)
        if new is None:
            if note:  # (its shortest step failed too)
                return ev, False, note
            return ev, True, "converged: the line search finds no decrease"
        change = ev.loss - new.loss
        ev = new
        run.tracker.offer(ev, run.iterations + 1, run.start)
        run.report(ev.loss, step, note)
        # (a step shortened by failed points is no sign of convergence: see _lm)
        if newton and not nans and change <= o.ftol * max(ev.loss, 1e-300):
            return ev, True, "converged: loss change below ftol"
    return ev, False, f"stopped: max_iter={o.max_iter} reached"


_METHOD = {"lm": _lm, "adam": _adam, "lbfgs": _lbfgs}


def n_starts(o: OptimiseOptions) -> int:
    """How many starts ``o`` may run (``"auto"``: :data:`AUTO_STARTS`)."""
    return AUTO_STARTS if o.multistart == "auto" else o.multistart


def above_noise(objective, ev) -> bool:
    """Whether the (robustly weighted) residuals of ``ev`` are above the noise level:
    :func:`calibrate.uncertainty.residual_check`'s ``"above"``, as the result reports it."""
    r, _ = _weighted(objective, ev)
    dof = r.size - np.size(ev.z)
    return dof > 0 and residual_check(float(r @ r) / dof, dof)["level"] == "above"


def start_points(z0, o: OptimiseOptions) -> list[np.ndarray]:
    """The given start and ``multistart - 1`` points drawn around it (Latin hypercube);
    the ``frozen`` coordinates keep their start in every one."""
    z0 = np.asarray(z0, float)
    pts = [z0]
    n = n_starts(o) - 1
    if n:
        rng = np.random.default_rng(o.seed)
        u = (np.stack([rng.permutation(n) for _ in z0], axis=1) + rng.random((n, z0.size))) / n
        offset = o.spread * (2.0 * u - 1.0)
        offset[:, list(o.frozen)] = 0.0  # (they were spread, and a profile point moved)
        pts += [z0 + row for row in offset]
    return pts


def optimise(
    objective,
    z0,
    options: OptimiseOptions | None = None,
    *,
    progress: Callable[[str], None] | None = print,
    tracker: Tracker | None = None,
    workers: int = 1,
) -> OptimiseResult:
    """Minimise ``objective``'s loss from ``z0`` (and extra starts).

    Parameters
    ----------
    objective : object
        Has ``evaluate(z) -> Evaluation`` (see :class:`calibrate.objective.Evaluation`)
        and optionally ``robust`` and ``robust_scale``.
    z0 : array (P,)
        Starting coordinates.
    options : OptimiseOptions, optional
    progress : callable, optional
        Receives one line per iteration; None for silence. An exception it raises
        (e.g. KeyboardInterrupt) stops the run; the tracker still holds the best point.
    tracker : Tracker, optional
        Receives every improvement (pass one with ``on_improve`` to checkpoint).
    workers : int
        Starts run at once, in threads (a multistart; XLA runs each on a core of its
        own). The result is the same whatever their number; the progress lines of the
        starts are then interleaved. An error or a Ctrl-C stops every start.

    Returns
    -------
    OptimiseResult

    Raises
    ------
    ValueError
        If no start point gives a finite evaluation.
    """
    o = OptimiseOptions() if options is None else options
    if not isinstance(o, OptimiseOptions):
        raise TypeError(
            f"options must be an OptimiseOptions, got a {type(o).__name__}; e.g. "
            "OptimiseOptions(max_iter=20)"
        )
    z0 = np.asarray(z0, float)
    if z0.ndim != 1 or z0.size == 0:
        raise ValueError(f"z0 has the shape {z0.shape}; it must be 1-d, one coordinate each")
    if any(i >= z0.size for i in o.frozen):
        raise ValueError(
            f"frozen={o.frozen!r} is not allowed: z0 has {z0.size} coordinates, indices "
            f"0 to {z0.size - 1}"
        )
    workers = whole("workers", workers, 1)
    tracker = tracker or Tracker()
    t0 = time.perf_counter()
    stopping = threading.Event()  # an error or a Ctrl-C in one start stops the others
    watched = objective
    if workers > 1 and n_starts(o) > 1:  # (the starts in threads)
        watched = Watched(objective, stopping)
        progress = one_at_a_time(progress)  # (the starts' lines, whole)

    def one(item):
        """One start: its run, and (end, converged, message), None for a NaN start."""
        k, z = item
        run = _Run(watched, tracker, progress, k, t0, o.method)
        ev = run.evaluate(z)
        if not ev.finite:
            if progress is not None:
                progress(f"{o.method} start {k}: the starting point gives NaN; skipped")
            return run, None
        tracker.offer(ev, 0, k)
        return run, _METHOD[o.method](run, ev, o)

    points = list(enumerate(start_points(z0, o)))
    if o.multistart != "auto":
        done = run_all(one, points, workers, stopping, name="start")
    else:  # the first start; the others if it ends above the noise level
        done = run_all(one, points[:1], workers, stopping, name="start")
        # (a first start that gives NaN has no residuals to judge: the others run,
        # whatever point a caller's tracker held from before this call)
        nan = done[0][1] is None
        if not nan and not above_noise(objective, tracker.best):
            points = points[:1]
        else:
            if progress is not None:
                why = (
                    "the first start gives NaN"
                    if nan
                    else "the residuals are above the noise level (a far local minimum?)"
                )
                progress(f"{o.method}: {why}: {len(points) - 1} more starts (multistart = 'auto')")
            done += run_all(one, points[1:], workers, stopping, name="start")
    total_it = total_ev = 0
    starts, history = [], []
    outcome = {}
    for (k, z), (run, end) in zip(points, done, strict=True):
        total_ev += run.evaluations
        if end is None:
            # (every start has the same keys, as docs/calibration.md lists them)
            starts.append(
                {
                    "start": k,
                    "loss": None,
                    "iterations": 0,
                    "converged": False,
                    "message": "start gives NaN: skipped",
                    "z0": [float(v) for v in z],
                    "z": None,
                }
            )
            continue
        end, converged, message = end
        total_it += run.iterations
        history += run.history
        starts.append(
            {
                "start": k,
                "loss": end.loss,
                "iterations": run.iterations,
                "converged": converged,
                "message": message,
                "z0": [float(v) for v in z],
                "z": [float(v) for v in end.z],
            }
        )
        outcome[k] = (converged, message)
    if tracker.best is None:
        raise ValueError(
            "no starting point gives a finite model evaluation (NaN or a failed simulation); "
            "change the starting values"
        )
    converged, message = outcome.get(tracker.best_start, (False, "best point from a start"))
    return OptimiseResult(
        tracker.best,
        tracker.best.loss,
        total_it,
        total_ev,
        time.perf_counter() - t0,
        converged,
        message,
        o.method,
        starts,
        history,
    )
