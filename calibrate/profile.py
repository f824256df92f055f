"""Profiles of unidentifiable parameters: what the linearised errors cannot see.

At the optimum, an unidentifiable parameter often sits where its effect has vanished
(a damage onset far below the first reading, say): the Jacobian says "anything goes"
for it, and the standard errors of the others, computed with it held fixed, are then
conditional and can be far too small, because the others shift when it moves to a
region where it matters again (the twin experiment has two nearly equal minima, with
``delta_b_mm`` about 1e-6 and 1e-4 mm). The profile fixes the parameter's coordinate
at ``z_u +- k * step`` (a factor ``e**step`` per point for log-mapped parameters;
``k`` = 1 ... ``max_steps``, then doubling up to ``extend`` times while no point is
excluded),
refits the others from the neighbouring point (Levenberg-Marquardt, coordinate frozen)
and records the loss. Points with ``(loss - best) / s^2 <= threshold`` (1.92: the 95 %
likelihood-ratio limit for one parameter) are compatible with the data:

* the parameter's range over them is reported as its profile bounds (None on a side
  where every scanned point is compatible: no bound within the scan; the parameter is
  then ``unidentifiable``, without a standard error, whatever the Jacobian says);
* the other parameters' spread over them widens their standard errors
  (``std_z^2 = conditional^2 + (range_z / 2)^2``), a profiled parameter's too by the
  points of the other profiles (the result can move to one, where the Jacobian may
  find it "identified").
"""

from __future__ import annotations

import math
import threading
from collections.abc import Callable
from concurrent.futures import ThreadPoolExecutor, wait

import numpy as np

from . import _checks
from ._threads import Watched, cause, in_caller_mode, one_at_a_time, run_all
from .objective import Evaluation
from .optimise import OptimiseOptions, Tracker, optimise
from .uncertainty import INTERVAL_PROFILE, INTERVAL_WIDENED

__all__ = ["THRESHOLD", "describe", "profile", "rebase", "widen"]

THRESHOLD = 1.92  # half the 95 % chi-square quantile with one degree of freedom


def profile(
    objective,
    best,
    index: int,
    s2: float,
    *,
    step: float = 1.0,
    max_steps: int = 5,
    extend: int = 3,
    max_iter: int = 8,
    threshold: float = THRESHOLD,
    stop: float = 50.0,
    tracker: Tracker | None = None,
    progress: Callable[[str], None] | None = None,
    workers: int = 1,
) -> dict:
    """Profile coordinate ``index`` around the evaluation ``best``.

    ``s2`` is the residual variance, the unit of ``dloss`` (None, 0 or inf, as
    :func:`calibrate.uncertainty.analyse` gives it for a perfect fit or no degrees of
    freedom: the loss itself is the unit). ``step`` (finite, > 0) is the distance in the
    coordinate between points, ``max_steps`` (>= 1) the points a step apart on each side,
    ``extend`` (>= 0) the further points at twice the distance each, ``threshold``
    (finite, > 0) the largest ``dloss`` of a compatible point, and ``stop`` (> 0) the
    ``dloss`` past which a side's scan ends. ``workers`` (>= 1): refits run at once,
    in threads (the two sides, and a point's two warm starts; XLA runs each on a core
    of its own): the profile is the same whatever their number, only the order of the
    progress lines is not.

    Raises
    ------
    TypeError
        If ``best`` is not an :class:`calibrate.objective.Evaluation`.
    ValueError
        If ``best`` is not finite, ``index`` is not a coordinate's or a setting is out
        of its range above.

    Returns
    -------
    dict
        ``name``, ``points`` (list of {value (public), z (all coordinates), loss,
        dloss (in units of s^2), compatible}), ``lower``/``upper`` (public bound or None
        for "none within the scan"), ``bound_kind`` ({'lower', 'upper'}: 'profile' for
        a point that fits worse by more than ``threshold``, 'simulation' for a value
        where the model cannot be simulated, None without a bound), ``scanned``
        ([lowest, highest] value tried).
    """
    tr = objective.transform
    index = _check(tr, best, index, s2, step, max_steps, extend, threshold, stop)
    workers = _checks.whole("workers", workers, 1)
    name = tr.names[index]
    s2 = s2 if s2 and math.isfinite(s2) and s2 > 0 else 1.0

    def point(ev):
        dl = (ev.loss - best.loss) / s2
        return {
            "value": float(np.asarray(tr.to_theta(ev.z))[index]),
            "z": ev.z.tolist(),
            "loss": ev.loss,
            "dloss": dl,
            "compatible": bool(dl <= threshold),
        }

    opts = OptimiseOptions("lm", max_iter, frozen=(index,), ftol=1e-6)
    # the scan: max_steps points a step apart, then, on a side where all of them fit as
    # well as the optimum, up to ``extend`` more at twice the distance each (a flat
    # profile near the optimum can hide where the parameter matters again, and the
    # others' errors would not be widened: session 17's review started the twin at
    # delta_b = 1e-9 mm, scanned 2.5e-12 to 2e-8 and left f_ad0's error 9 times too small)
    offsets = [*range(1, max_steps + 1), *(max_steps * 2**j for j in range(1, extend + 1))]
    stopping = threading.Event()  # set on an error or a Ctrl-C: the other refits stop
    watched = Watched(objective, stopping)
    pool = ThreadPoolExecutor(workers, thread_name_prefix="profile") if workers > 1 else None
    if pool is not None:
        progress = one_at_a_time(progress)  # (the two sides' lines, whole)

    def refit(z):
        """The others refitted with the coordinate held at z's; None where the model
        cannot be simulated."""
        try:
            return optimise(watched, z, opts, progress=None).best
        except ValueError:
            return None

    in_mode = in_caller_mode(refit)

    def refit_there(z):
        """``refit`` in a pool thread; an error stops the other refits at once (not
        when its side's thread reads it, after the refits before it in its list)."""
        try:
            return in_mode(z)
        except BaseException:
            stopping.set()
            raise

    def scan(side):
        """One side's points and the value that ends it (None: no bound)."""
        ev, bound, points = best, None, []
        for k in offsets:
            if k > max_steps and bound is not None:
                break  # the uniform scan found a bound on this side
            value_z = best.z[index] + side * k * step
            # two warm starts: the neighbouring profile point and the optimum (the
            # landscape can hold separate basins; the better refit is kept)
            starts = []
            for origin in (ev, best) if ev is not best else (best,):
                z = origin.z.copy()
                z[index] = value_z
                # (the same start twice, where the refit before did not move the others:
                # a flat profile. One refit: run twice, the second was the model run
                # again in a thread of its own, and the first's latest evaluation again
                # in the same thread, so the count depended on the workers)
                if not (starts and np.array_equal(starts[0], z)):
                    starts.append(z)
            if pool is None:
                fits = [refit(z) for z in starts]
            else:  # (every refit in the pool, one start too: at most ``workers`` at once)
                fits = _results([pool.submit(refit_there, z) for z in starts])
            fits = [f for f in fits if f is not None]
            if not fits:
                bound = float(np.asarray(tr.to_theta(z))[index])
                break
            ev = min(fits, key=lambda e: e.loss)
            if tracker is not None:  # a profile may find a lower minimum: keep it
                tracker.offer(ev, tracker.best_iteration, tracker.best_start)
            p = point(ev)
            points.append(p)
            if progress is not None:
                progress(
                    f"profile {name} = {p['value']:.4g}: loss {p['loss']:.6e} "
                    f"({p['dloss']:+.3g} s^2){'' if p['compatible'] else ', excluded'}"
                )
            if not p["compatible"]:
                bound = p["value"]
                if p["dloss"] > stop:
                    break
        return points, bound

    try:  # the sides in threads of their own (they wait on the pool's refits)
        found = run_all(scan, (1, -1), 2 if pool else 1, stopping, name="profile-side")
    finally:
        if pool is not None:
            pool.shutdown(wait=True)
    sides = dict(zip((1, -1), found, strict=True))
    points = [point(best)] + [p for side in (1, -1) for p in sides[side][0]]
    bounds = {side: sides[side][1] for side in (1, -1)}
    prof = {"name": name, "points": points, "threshold": threshold, "limits": bounds}
    return _with_bounds(prof)


def _results(futures) -> list:
    """The results of a point's refits, once all have ended; where one failed, its
    error, one other than :class:`Stopped` first (the cause, not a stop it caused)."""
    wait(futures)
    errors = [f.exception() for f in futures if f.exception() is not None]
    if errors:
        raise cause(errors)
    return [f.result() for f in futures]


def _check(tr, best, index, s2, step, max_steps, extend, threshold, stop) -> int:
    """The arguments of :func:`profile`, checked (see its docstring); the index."""
    if not isinstance(best, Evaluation):
        raise TypeError(
            f"best must be an Evaluation (objective.evaluate(z) at the optimum), got a "
            f"{type(best).__name__}"
        )
    if not best.finite:
        raise ValueError(
            "best is not finite (NaN residuals or Jacobian): a profile starts from an optimum"
        )
    P = len(tr.names)
    index = _checks.whole("index", index, 0, P - 1)
    if np.shape(best.z) != (P,):
        raise ValueError(f"best.z has the shape {np.shape(best.z)}; it must be ({P},)")
    if s2 is not None and not (_checks.is_number(s2) and float(s2) >= 0):
        raise ValueError(
            f"s2={s2!r} is not allowed; it must be the residual variance, a number >= 0 "
            "(None, 0 or inf: the loss itself is the unit)"
        )
    _checks.positive("step", step)
    _checks.whole("max_steps", max_steps, 1)
    _checks.whole("extend", extend, 0)
    far = step * max_steps * 2.0**extend  # the farthest point from the optimum
    z = np.array(best.z, float)
    z[index] += far
    with np.errstate(over="ignore"):
        top = float(np.asarray(tr.to_theta(z))[index])
    if not math.isfinite(far) or not math.isfinite(top):
        raise ValueError(
            f"step={step!r}, max_steps={max_steps!r} and extend={extend!r} are not allowed "
            f"together: the farthest point, {far:g} from the optimum in "
            f"{tr.coordinate_label(index)}, puts {tr.names[index]} at {top:g}"
        )
    _checks.positive("threshold", threshold)
    _checks.positive("stop", stop, inf=True)
    return index


def _with_bounds(prof: dict) -> dict:
    """Sort the points and set ``lower``, ``upper`` and ``scanned`` from them."""
    points = sorted(prof["points"], key=lambda p: p["value"])
    limits = prof.get("limits", {})
    ok = [p for p in points if p["compatible"]]
    lower = upper = None
    if ok:
        lo_ok, hi_ok = ok[0]["value"], ok[-1]["value"]
        below = [p["value"] for p in points if p["value"] < lo_ok]
        above = [p["value"] for p in points if p["value"] > hi_ok]
        # a side's limit (where a scan ended) only beyond the compatible points: merged
        # by rebase from an earlier round, it can be a point that a later round's refit
        # at that value or beyond fits as well
        lo_lim, hi_lim = limits.get(-1), limits.get(1)
        lower = max(below) if below else (lo_lim if lo_lim is not None and lo_lim < lo_ok else None)
        upper = min(above) if above else (hi_lim if hi_lim is not None and hi_lim > hi_ok else None)
    # what ends each side: a point that fits worse by more than the threshold (a
    # likelihood bound), or a value where the model cannot be simulated (a limit of the
    # model, not of the data: the side's own limit, with no point beyond the fitting ones)
    kinds = {}
    for side, bound in (("lower", lower), ("upper", upper)):
        kinds[side] = None if bound is None else "profile"
        if bound is not None and not any(p["value"] == bound for p in points):
            kinds[side] = "simulation"
    return {
        **prof,
        "points": points,
        "lower": lower,
        "upper": upper,
        "bound_kind": kinds,
        "scanned": [points[0]["value"], points[-1]["value"]],
    }


def rebase(profiles: list[dict], best_loss: float, s2: float, extra=()) -> list[dict]:
    """Profiles judged against a new optimum ``best_loss`` (residual variance ``s2``).

    A profile can find a lower minimum than the point it started from (the fit then
    moves there). Its points' compatibility was judged against the old optimum, so
    points of the old, worse basin would count as "fitting as well" and widen the
    others' errors for nothing. Here every point is judged again, and the points of
    ``extra`` (profiles of the same parameters from the new optimum) are merged in: the
    profile at a value is the best refit found there.
    """
    s2 = s2 if s2 and math.isfinite(s2) and s2 > 0 else 1.0
    by_name: dict[str, dict] = {}
    for prof in [*profiles, *extra]:
        into = by_name.setdefault(
            prof["name"], {**prof, "points": [], "limits": dict(prof.get("limits", {}))}
        )
        into["points"] += prof["points"]
        for side, v in prof.get("limits", {}).items():
            into["limits"][side] = into["limits"].get(side) if v is None else v
    out = []
    for prof in by_name.values():
        points = []
        for p in prof["points"]:
            dl = (p["loss"] - best_loss) / s2
            points.append({**p, "dloss": dl, "compatible": bool(dl <= prof["threshold"])})
        out.append(_with_bounds({**prof, "points": points}))
    return out


def widen(
    unc: dict, profiles: list[dict], transform, z, *, weak: float, unidentifiable: float
) -> dict:
    """Fold the spread of profile-compatible points into the standard errors of ``unc``."""
    if not profiles:
        return unc
    names = list(transform.names)
    dtheta = transform.dtheta_dz(z)
    unc = {
        **unc,
        "std_conditional": dict(unc["std"]),
        "std": dict(unc["std"]),
        "std_z": dict(unc["std_z"]),
        "status": dict(unc["status"]),
        "interval": dict(unc["interval"]),
        "interval_kind": dict(unc["interval_kind"]),
    }
    was = dict(unc["status"])
    profiled = {prof["name"] for prof in profiles}
    for i, n in enumerate(names):
        if unc["std_z"][n] is None:
            continue
        # the compatible points of the profiles (of the others' only for a profiled
        # parameter: its own gives its bounds, below); a profiled parameter can be
        # identified by the Jacobian where the result moved to (a point of another
        # profile), and the others' profiles are its spread there too (session 24: the
        # Karlsruhe fit with phi_mu moved to e_ref's bound, phi_mu "identified" +- 0.10
        # deg while e_ref's compatible points held it from 18 to 53 deg)
        ok = [
            np.asarray(p["z"])
            for prof in profiles
            if prof["name"] != n
            for p in prof["points"]
            if p["compatible"]
        ]
        sz = math.hypot(unc["std_z"][n], 0.5 * np.ptp([zz[i] for zz in ok]) if ok else 0.0)
        unc["std_z"][n] = sz
        if sz >= unidentifiable:
            unc["status"][n], unc["std"][n] = "unidentifiable", None
        else:
            unc["status"][n] = "weak" if sz >= weak else "identified"
            unc["std"][n] = float(abs(dtheta[i]) * sz)
        if n in profiled:
            continue
        vals = [float(np.asarray(transform.to_theta(zz))[i]) for zz in ok]
        if vals:
            unc["interval_kind"][n] = INTERVAL_WIDENED
        lo, hi = unc["interval"][n]
        unc["interval"][n] = [
            min([lo] + vals) if lo is not None else None,
            max([hi] + vals) if hi is not None else None,
        ]
    for prof in profiles:
        n = prof["name"]
        unc["interval"][n] = [prof["lower"], prof["upper"]]
        unc["interval_kind"][n] = INTERVAL_PROFILE
        if prof["lower"] is None or prof["upper"] is None:
            # a profile that does not rise past its threshold on a side bounds the
            # parameter on the other side at most: no standard error, whatever the
            # Jacobian at the result says
            unc["status"][n], unc["std"][n], unc["std_z"][n] = "unidentifiable", None, None
    # no correlation for a parameter without a standard error (as analyse leaves them)
    lost = [i for i, n in enumerate(names) if unc["status"][n] == "unidentifiable" != was[n]]
    if lost:
        matrix = [list(row) for row in unc["correlation"]["matrix"]]
        for i in lost:
            for j in range(len(names)):
                matrix[i][j] = matrix[j][i] = None
            matrix[i][i] = 1.0
        unc["correlation"] = {**unc["correlation"], "matrix": matrix}
    return unc


def describe(prof: dict) -> str:
    """A profile in words."""
    n = prof["name"]
    lo, hi = prof["lower"], prof["upper"]
    a, b = prof["scanned"]
    kinds = prof.get("bound_kind", {})
    fails = [
        f"the model cannot be simulated at {n} = {v:.3g}"
        for side, v in (("lower", lo), ("upper", hi))
        if kinds.get(side) == "simulation"
    ]
    how = "(profile, 95 %" + "".join(f"; {f}" for f in fails) + ")"
    if not any(p["compatible"] for p in prof["points"]):
        # (rebase: profiled from an earlier optimum only; without a compatible point it
        # bounds neither side, and is no flat profile either)
        return (
            f"{n}: no value scanned from {a:.3g} to {b:.3g} fits the data as well as the "
            "result (profiled from an earlier optimum only: no bound, no error)"
        )
    if lo is None and hi is None:
        return f"{n}: every value scanned from {a:.3g} to {b:.3g} fits the data as well"
    if lo is None:
        return f"{n} < {hi:.3g} {how}; no lower bound down to {a:.3g}"
    if hi is None:
        return f"{n} > {lo:.3g} {how}; no upper bound up to {b:.3g}"
    return f"{lo:.3g} < {n} < {hi:.3g} {how}"
