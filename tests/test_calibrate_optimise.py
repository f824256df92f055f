"""Optimisers on problems with known answers: quadratics, a curved valley, NaN regions."""

import math
import re

import numpy as np
import pytest

from calibrate.objective import Evaluation
from calibrate.optimise import OptimiseOptions, Tracker, optimise, start_points


class Toy:
    """A least-squares problem r(z) given by numpy functions, with an optional NaN region."""

    def __init__(self, fun, jac, nan_if=None, robust="none", robust_scale=1.0):
        self.fun, self.jac, self.nan_if = fun, jac, nan_if
        self.robust, self.robust_scale = robust, robust_scale
        self.evaluations = 0
        self.nan_evaluations = 0
        self.points = []

    def evaluate(self, z):
        z = np.asarray(z, float)
        self.evaluations += 1
        r, J = self.fun(z), self.jac(z)
        if self.nan_if is not None and self.nan_if(z):
            self.nan_evaluations += 1
            r = np.full_like(r, np.nan)
        finite = bool(np.all(np.isfinite(r)) and np.all(np.isfinite(J)))
        self.points.append((z.copy(), finite))
        loss = 0.5 * float(r @ r) if finite else math.nan
        return Evaluation(z, r, J, [], np.zeros(1, int), loss, finite)


A = np.array([[3.0, 1.0], [1.0, 2.0], [0.0, 1.0]])
B = np.array([1.0, -2.0, 0.5])
Z_STAR = np.linalg.lstsq(A, B, rcond=None)[0]


def quadratic(**kw):
    return Toy(lambda z: A @ z - B, lambda z: A, **kw)


def rosenbrock(**kw):
    return Toy(
        lambda z: np.array([10.0 * (z[1] - z[0] ** 2), 1.0 - z[0]]),
        lambda z: np.array([[-20.0 * z[0], 10.0], [-1.0, 0.0]]),
        **kw,
    )


@pytest.mark.parametrize("method,iters", [("lm", 30), ("lbfgs", 100), ("adam", 3000)])
def test_every_method_finds_the_least_squares_solution(method, iters):
    res = optimise(
        quadratic(),
        np.array([4.0, -3.0]),
        OptimiseOptions(method, iters, learning_rate=0.05, ftol=1e-14, gtol=1e-12, stol=0.0),
        progress=None,
    )
    tol = 1e-3 if method == "adam" else 1e-7
    np.testing.assert_allclose(res.best.z, Z_STAR, atol=tol)
    assert res.loss == pytest.approx(0.5 * np.sum((A @ Z_STAR - B) ** 2), rel=1e-6)


def test_lm_stops_within_a_tenth_of_a_standard_error():
    """stol: LM stops once the next step would move the parameters by less than
    sqrt(2 stol) standard errors; the answer is then that close to the exact optimum, in
    fewer evaluations."""
    t = np.linspace(0.0, 3.0, 40)
    rng = np.random.default_rng(3)
    y = 2.0 * np.exp(-1.3 * t) + 0.05 * rng.standard_normal(t.size)

    def toy():
        return Toy(
            lambda z: (np.exp(z[0]) * np.exp(-np.exp(z[1]) * t) - y) / 0.05,
            lambda z: (
                np.stack(
                    [
                        np.exp(z[0]) * np.exp(-np.exp(z[1]) * t),
                        -np.exp(z[0]) * np.exp(z[1]) * t * np.exp(-np.exp(z[1]) * t),
                    ],
                    axis=1,
                )
                / 0.05
            ),
        )

    z0 = np.log([0.5, 4.0])
    exact_toy, quick_toy = toy(), toy()
    exact = optimise(exact_toy, z0, OptimiseOptions("lm", 100, ftol=1e-15, stol=0.0), progress=None)
    quick = optimise(quick_toy, z0, OptimiseOptions("lm", 100, ftol=1e-15), progress=None)
    assert "stol" in quick.message and quick.converged
    ev = exact.best
    s2 = 2.0 * ev.loss / (t.size - 2)
    cov = s2 * np.linalg.inv(ev.J.T @ ev.J)
    dz = quick.best.z - ev.z
    distance = float(np.sqrt(dz @ np.linalg.solve(cov, dz)))  # in standard errors
    assert distance < np.sqrt(2 * 5e-3)
    assert distance > 0.0  # it did stop short of the exact optimum
    assert quick_toy.evaluations < exact_toy.evaluations


def test_lm_solves_the_curved_valley_and_reports_convergence():
    res = optimise(
        rosenbrock(), np.array([-1.2, 1.0]), OptimiseOptions("lm", 200, ftol=1e-15), progress=None
    )
    np.testing.assert_allclose(res.best.z, [1.0, 1.0], atol=1e-6)
    assert res.converged and res.message.startswith("converged")


def test_lm_on_a_linear_problem_needs_a_few_iterations_and_prints_one_line_each():
    lines = []
    res = optimise(
        quadratic(),
        np.zeros(2),
        OptimiseOptions("lm", 10, max_step=100, stol=0.0),
        progress=lines.append,
    )
    assert res.iterations <= 4
    assert len(lines) == res.iterations
    np.testing.assert_allclose(res.best.z, Z_STAR, atol=1e-6)


@pytest.mark.parametrize("method", ["lm", "lbfgs", "adam"])
def test_a_nan_point_is_rejected_never_accepted(method):
    z0 = np.array([4.0, -3.0])
    opts = OptimiseOptions(
        method,
        {"lm": 60, "lbfgs": 200, "adam": 4000}[method],
        max_step=1.0,
        learning_rate=0.05,
        ftol=1e-14,
        stol=0.0,
    )
    clean = quadratic()
    optimise(clean, z0, opts, progress=None)
    # NaN region: a ball around the first point the method tries, far from the optimum
    centre = clean.points[1][0]
    radius = 0.25 * np.linalg.norm(centre - z0)
    assert np.linalg.norm(Z_STAR - centre) > 2 * radius
    nan_if = lambda z: np.linalg.norm(z - centre) < radius  # noqa: E731
    toy = quadratic(nan_if=nan_if)
    res = optimise(toy, z0, opts, progress=None)
    assert toy.nan_evaluations >= 1
    assert any("NaN" in h["note"] for h in res.history)
    # every evaluated point in the region came back non-finite and none was accepted
    assert all(finite != nan_if(z) for z, finite in toy.points)
    assert res.best.finite and not nan_if(res.best.z)
    if method == "adam":
        assert res.loss < toy.points[0][0] @ A.T @ A @ toy.points[0][0]
    else:
        np.testing.assert_allclose(res.best.z, Z_STAR, atol=1e-6)
        assert res.converged


@pytest.mark.parametrize("method", ["lm", "lbfgs", "adam"])
def test_a_fit_stopped_where_the_model_fails_does_not_say_it_converged(method):
    """The loss falls towards a region where the model gives NaN (z[0] > 0.3), and the
    steps into it shrink on failed points to nothing. LM said "converged: step below
    xtol" and L-BFGS "converged: loss change below ftol" (a step cut short by NaN points)
    or "... the line search finds no decrease", at a point with a gradient of order 1."""
    z0 = np.array([-2.0, 0.0])
    toy = quadratic(nan_if=lambda z: z[0] > 0.3)
    res = optimise(toy, z0, OptimiseOptions(method, 300), progress=None)
    assert toy.nan_evaluations > 0
    assert not res.converged
    assert res.message.startswith("stopped, not converged") and "(NaN)" in res.message
    assert res.best.finite and 0.3 - 1e-6 < res.best.z[0] <= 0.3  # at the edge, kept
    assert res.loss < toy.points[0][0] @ A.T @ A @ toy.points[0][0]
    assert np.max(np.abs(res.best.J.T @ res.best.r)) > 0.1  # no stationary point
    # the edge 1e-3 past the optimum: steps into it fail, and it still converges there
    if method != "adam":
        edge = quadratic(nan_if=lambda z: z[0] > Z_STAR[0] + 1e-3)
        opts = OptimiseOptions(method, 300, stol=0.0, ftol=1e-15, gtol=0.0)
        res = optimise(edge, np.zeros(2), opts, progress=None)
        assert res.converged and res.message.startswith("converged")
        np.testing.assert_allclose(res.best.z, Z_STAR, atol=1e-7)


def test_a_run_from_a_nan_start_is_refused():
    toy = quadratic(nan_if=lambda z: True)
    with pytest.raises(ValueError, match="no starting point"):
        optimise(toy, np.zeros(2), OptimiseOptions("lm", 5), progress=None)


def test_multistart_keeps_the_best_start_and_counts_every_evaluation():
    # two minima at z = +-1 of r = (z^2 - 1, 0.1 (z - 1)): the one at +1 is better
    toy = Toy(
        lambda z: np.array([z[0] ** 2 - 1.0, 0.1 * (z[0] - 1.0)]),
        lambda z: np.array([[2.0 * z[0]], [0.1]]),
    )
    res = optimise(
        toy, np.array([-1.5]), OptimiseOptions("lm", 40, multistart=5, spread=3.0), progress=None
    )
    assert len(res.starts) == 5
    assert res.best.z[0] == pytest.approx(1.0, abs=1e-6)
    assert res.evaluations == toy.evaluations
    assert min(s["loss"] for s in res.starts) == pytest.approx(res.loss)
    assert res.iterations == sum(s["iterations"] for s in res.starts) == len(res.history)


def test_a_start_skipped_for_nan_has_every_key_a_start_has():
    """A start skipped for NaN recorded only start, loss and message, where the docs
    list start, loss, iterations, converged, message, z0 and z for every start."""
    toy = quadratic(nan_if=lambda z: z[0] > 0.0)
    o = OptimiseOptions("lm", 20, multistart=6, spread=3.0, seed=1)
    res = optimise(toy, np.array([-1.0, 0.0]), o, progress=None)
    skipped = [s for s in res.starts if s["message"] == "start gives NaN: skipped"]
    run = [s for s in res.starts if s not in skipped]
    assert skipped and run  # (the seed draws both)
    assert all(set(s) == set(run[0]) for s in res.starts)
    for s, z in zip(res.starts, start_points(np.array([-1.0, 0.0]), o), strict=True):
        assert s["z0"] == pytest.approx(list(z))
    assert all(s["iterations"] == 0 and s["converged"] is False for s in skipped)
    assert all(s["loss"] is None and s["z"] is None for s in skipped)
    assert res.iterations == sum(s["iterations"] for s in res.starts)


def test_start_points_are_reproducible_and_inside_the_box():
    o = OptimiseOptions(multistart=6, spread=0.5, seed=3)
    a, b = start_points(np.zeros(3), o), start_points(np.zeros(3), o)
    assert len(a) == 6
    np.testing.assert_array_equal(np.stack(a), np.stack(b))
    assert np.all(np.abs(np.stack(a)) <= 0.5)


def test_multistart_holds_the_frozen_coordinates_at_their_start():
    """A frozen coordinate was spread with the others: every extra start moved it, and
    the fit ended with it elsewhere than where it was to be held."""
    toy = quadratic()
    z0 = np.array([-1.0, 0.7])
    o = OptimiseOptions("lm", 20, multistart=5, spread=2.0, seed=2, frozen=(1,))
    pts = start_points(z0, o)
    assert len(pts) == 5
    assert all(p[1] == 0.7 for p in pts)
    assert len({p[0] for p in pts}) == 5  # (the free one is still spread)
    res = optimise(toy, z0, o, progress=None)
    assert [s["z0"][1] for s in res.starts] == [0.7] * 5
    assert all(s["z"][1] == 0.7 for s in res.starts)
    assert res.best.z[1] == 0.7


def test_an_exception_in_progress_stops_the_run_and_the_tracker_keeps_the_best():
    seen = []

    def progress(line):
        seen.append(line)
        if len(seen) == 2:
            raise KeyboardInterrupt

    tracker = Tracker()
    with pytest.raises(KeyboardInterrupt):
        optimise(
            quadratic(),
            np.array([4.0, -3.0]),
            OptimiseOptions("lm", 100, max_step=1.0),
            progress=progress,
            tracker=tracker,
        )
    assert tracker.best is not None and tracker.best.finite
    start = np.array([4.0, -3.0])
    assert tracker.best.loss < 0.5 * np.sum((A @ start - B) ** 2)
    assert tracker.best_iteration == 2
    assert tracker.iterations == 2  # (over every start: the interrupted run's count)
    assert all("loss" in line and "step" in line and " s" in line for line in seen)


def test_options_are_validated_by_name():
    with pytest.raises(ValueError, match="optimiser='newton'"):
        OptimiseOptions("newton")
    with pytest.raises(ValueError, match="max_iter=0"):
        OptimiseOptions(max_iter=0)
    with pytest.raises(ValueError, match="spread"):
        OptimiseOptions(spread=-1.0)


def test_options_take_numpy_numbers():
    """max_iter=np.int64(5) was refused as "not allowed; it must be an integer >= 1", and
    ftol=np.float32(1e-6) as not a finite number (the library's checks take NumPy's)."""
    o = OptimiseOptions(max_iter=np.int64(5), multistart=np.int32(2), ftol=np.float32(0.5))
    assert (o.max_iter, o.multistart, o.ftol) == (5, 2, 0.5)
    assert type(o.max_iter) is int and type(o.ftol) is float
    res = optimise(rosenbrock(), np.array([-1.2, 1.0]), o, progress=None)
    assert res.iterations <= 10 and len(res.starts) == 2
    with pytest.raises(ValueError, match=r"max_iter=np.int64\(0\) is not allowed"):
        OptimiseOptions(max_iter=np.int64(0))
    with pytest.raises(ValueError, match="ftol=np.True_ is not allowed"):
        OptimiseOptions(ftol=np.True_)


POSITIVE = "is not allowed; it must be a finite number > 0"


@pytest.mark.parametrize(
    ("kwargs", "fragment"),
    [
        (dict(learning_rate=0.0), f"learning_rate=0.0 {POSITIVE}"),
        (dict(max_step=0), f"max_step=0 {POSITIVE}"),
        (dict(spread=0.0, multistart=3), f"spread=0.0 {POSITIVE}"),
        (dict(seed=-1, multistart=3), "seed=-1 is not allowed; it must be an integer >= 0"),
        (dict(seed=1.5, multistart=3), "seed=1.5 is not allowed; it must be an integer >= 0"),
        (dict(seed="x"), "seed='x' is not allowed; it must be an integer >= 0"),
        (dict(frozen=(0, 0)), "frozen=(0, 0) is not allowed: it names a coordinate twice"),
    ],
)
def test_options_name_the_bad_value(kwargs, fragment):
    """learning_rate or max_step 0 was refused as "max_step and learning_rate must be >
    0", naming neither the one given nor its value; spread 0 ran every start from the
    same point; the seed was not checked (-1 and 1.5 failed in NumPy at the first extra
    start, naming no option, "x" was taken without a word); frozen=(0, 0) counted the
    coordinate twice in the stol test's degrees of freedom."""
    with pytest.raises(ValueError) as info:
        OptimiseOptions(**kwargs)
    assert fragment in str(info.value)


def test_robust_loss_resists_an_outlier():
    # fit a constant to data with one gross outlier
    y = np.array([1.0, 1.1, 0.9, 1.05, 0.95, 30.0])

    def make(kind):
        return Toy(
            lambda z: z[0] - y, lambda z: np.ones((y.size, 1)), robust=kind, robust_scale=0.2
        )

    class RobustToy(Toy):
        def evaluate(self, z):
            ev = super().evaluate(z)
            from calibrate.objective import robust_rho

            c2 = self.robust_scale**2
            rho, _ = robust_rho(ev.r**2 / c2, self.robust)
            ev.loss = 0.5 * c2 * float(np.sum(rho))
            return ev

    plain = optimise(make("none"), np.zeros(1), OptimiseOptions("lm", 50, stol=0.0), progress=None)
    rob = RobustToy(
        lambda z: z[0] - y, lambda z: np.ones((y.size, 1)), robust="soft_l1", robust_scale=0.2
    )
    robust = optimise(rob, np.zeros(1), OptimiseOptions("lm", 100, ftol=1e-12), progress=None)
    assert plain.best.z[0] == pytest.approx(np.mean(y))
    assert abs(robust.best.z[0] - 1.0) < 0.1 < abs(plain.best.z[0] - 1.0)


def test_a_flat_profile_is_scanned_on_until_the_parameter_matters():
    """A parameter whose effect vanishes near the optimum (b: a sigmoid that switches on
    at b = 8) is unidentifiable there, and a profile that stays within a few steps of it
    sees a flat loss with the other parameter (a) unmoved, so a's error would not be
    widened. Past the uniform steps the scan doubles its distance (6, 12, 24 steps of
    one) while every point fits as well, and reaches b = 12, where a must move by 1 to
    compensate. (Found in session 17's review: the twin started at delta_b = 1e-9 mm.)"""
    from types import SimpleNamespace

    from calibrate.profile import profile

    t = np.linspace(0.0, 1.0, 20)

    def s(b):
        return 1.0 / (1.0 + math.exp(-(b - 8.0)))

    def fun(z):  # a + s(b) = 1 fits: b can compensate a wholly, far from b = 0
        return (z[0] + s(z[1]) - 1.0) * (1.0 + t) / 0.01

    def jac(z):
        d = s(z[1]) * (1.0 - s(z[1]))
        return np.stack([(1.0 + t) / 0.01, d * (1.0 + t) / 0.01], axis=1)

    toy = Toy(fun, jac)
    toy.transform = SimpleNamespace(names=("a", "b"), to_theta=lambda z: np.asarray(z))
    # the optimum with b held where its effect has all but vanished (s(0) = 3e-4), as
    # delta_b's has at the twin's 1e-6 mm
    opts = OptimiseOptions("lm", 30, frozen=(1,))
    best = optimise(toy, np.array([0.5, 0.0]), opts, progress=None).best
    assert best.z[1] == 0.0 and best.z[0] == pytest.approx(1.0 - s(0.0), abs=1e-8)
    near = profile(toy, best, 1, 1.0, step=1.0, max_steps=3, extend=0)
    far = profile(toy, best, 1, 1.0, step=1.0, max_steps=3)
    span = [np.ptp([p["z"][0] for p in prof["points"] if p["compatible"]]) for prof in (near, far)]
    assert span[0] < 0.05  # a stays put within 3 steps of b = 0
    assert span[1] > 0.9  # b = 12: a = 1 - s(12) = 0.018
    assert far["scanned"] == [-24.0, 24.0] and far["lower"] is None and far["upper"] is None


def test_a_point_is_stationary_where_a_gauss_newton_step_would_not_move_it():
    # the quadratic's residual variance s^2 = 2 loss / dof; stol 5e-3 allows a step of
    # 0.1 standard errors
    from calibrate.optimise import stationary

    toy = quadratic()
    at = toy.evaluate(Z_STAR)
    assert stationary(toy, at, 5e-3)
    cov = np.linalg.inv(A.T @ A) * (2.0 * at.loss / (len(B) - 2))
    std = np.sqrt(np.diag(cov))
    # 0.05 standard errors off: a step of 0.05 s.e. predicts a decrease below stol s^2
    assert stationary(toy, toy.evaluate(Z_STAR + np.array([0.05 * std[0], 0.0])), 5e-3)
    assert not stationary(toy, toy.evaluate(Z_STAR + np.array([0.5 * std[0], 0.0])), 5e-3)
    # a direction the data do not determine (a zero column) is left out
    A4, B4 = np.vstack([A, [1.0, -1.0]]), np.append(B, 0.3)
    z4 = np.linalg.lstsq(A4, B4, rcond=None)[0]
    flat = Toy(lambda z: A4 @ z[:2] - B4, lambda z: np.hstack([A4, np.zeros((4, 1))]))
    assert stationary(flat, flat.evaluate(np.array([*z4, 7.0])), 5e-3)
    off = flat.evaluate(np.array([z4[0] + 0.5, z4[1], 7.0]))
    assert not stationary(flat, off, 5e-3)
    # a held coordinate (a profile's) is not tested: only the others
    assert stationary(flat, off, 5e-3, held=[0]) is False  # z[1] is off its refit too
    refit = z4[1] + np.linalg.lstsq(A4[:, 1:], B4 - A4 @ [z4[0] + 0.5, z4[1]], rcond=None)[0][0]
    assert stationary(flat, flat.evaluate(np.array([z4[0] + 0.5, refit, 7.0])), 5e-3, held=[0])


@pytest.mark.parametrize("target", [10.0, 35.0])
def test_a_fit_driven_onto_its_bound_writes_a_value_resume_takes(tmp_path, target):
    """With every tolerance 0, a fit whose optimum lies outside its bounds (phi_mu_deg
    in [20, 25], the data at 10) ran until the sigmoid rounded to 0: theta = 20 exactly
    in the result, which --resume refused ("the fit needs a value strictly inside (20,
    25)"). The map keeps theta an ulp inside, and the result is a start."""
    import json

    from calibrate.cli import _resume_point
    from calibrate.transforms import Transform

    bounds = {"phi_mu_deg": (20.0, 25.0)}
    tr = Transform.for_names(["phi_mu_deg"], bounds)
    toy = Toy(
        lambda z: (np.asarray(tr.to_theta(z)) - target) / 0.1 * np.ones(3),
        lambda z: tr.dtheta_dz(z) / 0.1 * np.ones((3, 1)),
    )
    o = OptimiseOptions("lm", 200, ftol=0.0, xtol=0.0, gtol=0.0, stol=0.0)
    res = optimise(toy, tr.to_z([22.0]), o, progress=None)
    theta = float(np.asarray(tr.to_theta(res.best.z))[0])  # (as build_result writes it)
    assert abs(theta - min(max(target, 20.0), 25.0)) < 1e-13 and 20.0 < theta < 25.0
    out = tmp_path / "r.json"
    out.write_text(json.dumps({"fitted": ["phi_mu_deg"], "params": {"phi_mu_deg": theta}}))
    lines = []
    start, _ = _resume_point(out, ["phi_mu_deg"], bounds, lines.append)
    assert start == {"phi_mu_deg": theta} and lines[0].startswith("resuming from")


def test_lm_does_not_try_the_same_clipped_step_again():
    """r = z^2 - 1 from z = 0.01: the Gauss-Newton step (about 50) is clipped to max_step
    = 2 and rejected; raising mu left the damped step longer than 2, so the same clipped
    step, the same point z = 2.01, was tried 5 times (21 evaluations, 17 points) before mu
    (about 2e3) shortened it, and the run crept on from there. A rejected clipped step
    halves the clip: every trial point is new, each retry half as long."""
    toy = Toy(lambda z: np.array([z[0] ** 2 - 1.0]), lambda z: np.array([[2.0 * z[0]]]))
    res = optimise(toy, np.array([0.01]), OptimiseOptions("lm", 50, max_step=2.0), progress=None)
    assert res.converged and res.best.z[0] == pytest.approx(1.0, abs=1e-8)
    points = [float(z[0]) for z, _ in toy.points]
    assert len(set(points)) == len(points) == res.evaluations
    assert res.evaluations <= 8
    steps = [h["step"] for h in res.history]
    rejected = [i for i, h in enumerate(res.history) if h["note"].startswith("rejected")]
    assert rejected and all(steps[i + 1] <= 0.5 * steps[i] * (1 + 1e-12) for i in rejected)
    # a clipped step that is accepted keeps the clip at max_step: the same path as before
    far = quadratic()
    res = optimise(far, np.array([40.0, -30.0]), OptimiseOptions("lm", 50, stol=0.0), progress=None)
    assert all(h["note"].startswith("mu") for h in res.history)
    np.testing.assert_allclose(res.best.z, Z_STAR, atol=1e-8)


def test_frozen_coordinates_do_not_move():
    """LM zeroed a frozen coordinate's column and solved for every coordinate: where the
    frozen one's damping met a small singular value of the others (columns scaled from
    1e-3 to 1e6), the solve mixed them and the frozen coordinate moved, by 1.4e-4 in 1
    of 6 of these problems (a profile's held parameter off its grid point)."""
    rng = np.random.default_rng(1)
    moved = 0
    for _ in range(60):
        M = rng.standard_normal((12, 4)) * 10 ** rng.uniform(-3, 6, 4)
        b = rng.standard_normal(12) * 10 ** rng.uniform(-2, 4)
        toy = Toy(
            lambda z, M=M, b=b: M @ z + 0.1 * np.sin(z).sum() - b,
            lambda z, M=M: M + 0.1 * np.outer(np.ones(12), np.cos(z)),
        )
        z0 = rng.standard_normal(4)
        frozen = tuple(sorted(rng.choice(4, size=rng.integers(1, 3), replace=False).tolist()))
        res = optimise(toy, z0, OptimiseOptions("lm", 30, frozen=frozen), progress=None)
        for z, _ in toy.points:
            assert np.array_equal(z[list(frozen)], z0[list(frozen)]), (frozen, z - z0)
        moved += bool(np.any(res.best.z != z0))
    assert moved > 25  # (the others moved)


def test_a_step_clipped_short_is_no_sign_of_convergence():
    """The stol and ftol tests judged the step after max_step's clip: for a parameter
    known to about 1000 in z (an unidentifiable one), a start 2 standard errors from the
    optimum "converged: the next step would move the parameters by less than 0.1
    standard errors (stol)" at iteration 0, the step of 2000 clipped to 2 predicting
    0.002 s^2. They judge the damped step itself."""
    n = 20
    e = np.random.default_rng(0).standard_normal(n)
    e -= e.mean()
    c = 1.0 / (1000.0 * math.sqrt(n))  # (std of z about 1000 s)

    def toy():
        return Toy(lambda z: c * (z[0] - 2000.0) + e, lambda z: np.full((n, 1), c))

    res = optimise(toy(), np.zeros(1), OptimiseOptions("lm", 20), progress=None)
    assert not res.converged and res.message == "stopped: max_iter=20 reached"
    assert res.best.z[0] == pytest.approx(40.0)  # (20 steps of max_step)
    # ftol too: 20 clipped steps lowering the loss by less than 1e-3 of it each
    res = optimise(
        toy(), np.zeros(1), OptimiseOptions("lm", 20, ftol=1e-3, stol=0.0), progress=None
    )
    assert not res.converged
    # unclipped, it converges next to the optimum at once
    res = optimise(toy(), np.zeros(1), OptimiseOptions("lm", 20, max_step=1e4), progress=None)
    assert res.converged and abs(res.best.z[0] - 2000.0) < 100.0  # (0.1 std)


def test_an_lbfgs_step_that_is_not_quasi_newton_is_no_sign_of_convergence():
    """L-BFGS's first direction is the gradient scaled to length 1 at most: for the
    parameter known to about 1000 in z of the test above, it moved z by 0.002 and ended
    "converged: loss change below ftol", 2 standard errors from the optimum; a step
    clipped by max_step said the same. Only a whole quasi-Newton step counts."""
    n = 20
    e = np.random.default_rng(0).standard_normal(n)
    e -= e.mean()
    c = 1.0 / (1000.0 * math.sqrt(n))

    def toy():
        return Toy(lambda z: c * (z[0] - 2000.0) + e, lambda z: np.full((n, 1), c))

    for ftol in (1e-6, 1e-3):
        res = optimise(toy(), np.zeros(1), OptimiseOptions("lbfgs", 20, ftol=ftol), progress=None)
        assert not res.converged and res.message == "stopped: max_iter=20 reached"
        assert 30.0 < res.best.z[0] <= 40.0  # (clipped steps of max_step after the first)
    res = optimise(toy(), np.zeros(1), OptimiseOptions("lbfgs", 20, max_step=1e4), progress=None)
    assert res.converged and res.best.z[0] == pytest.approx(2000.0, abs=1e-3)


def _two_basins():
    """Normalised residuals (unit noise) of 400 readings with two minima, z = +1 at the
    noise level (residual variance about 1) and z = -1 far above it (about 2)."""
    rng = np.random.default_rng(7)
    e, c, d = rng.standard_normal(400), rng.standard_normal(400), 5.0 * rng.standard_normal(400)
    return Toy(
        lambda z: c * (z[0] ** 2 - 1.0) + 0.1 * d * (z[0] - 1.0) + e,
        lambda z: (2.0 * c * z[0] + 0.1 * d)[:, None],
    )


def test_multistart_auto_runs_more_starts_only_above_the_noise_level():
    """``multistart="auto"``: one start, and the others of a multistart of AUTO_STARTS
    only if the first ends above the noise level (residual_check's "above"), then the
    same result as that multistart."""
    from calibrate.optimise import AUTO_STARTS, above_noise

    # (the far start at its minimum: the extra starts' strata are [-4, -2], [-2, 0], [0, 2])
    o = dict(method="lm", max_iter=40, spread=3.0, seed=0)
    far, near = np.array([-1.0]), np.array([1.5])
    lines = []
    res = optimise(
        _two_basins(), far, OptimiseOptions(**o, multistart="auto"), progress=lines.append
    )
    four = optimise(_two_basins(), far, OptimiseOptions(**o, multistart=AUTO_STARTS), progress=None)
    assert AUTO_STARTS == 4 and len(res.starts) == 4
    assert any(s["z0"][0] > 0.0 for s in res.starts)  # (a start in the near basin)
    assert res.starts[0]["z"][0] < 0.0  # (the far minimum, about -0.86)
    assert res.best.z[0] == pytest.approx(1.0, abs=0.05)  # (the near one, moved by the noise)
    assert res.starts == four.starts and res.loss == four.loss
    assert sum("3 more starts (multistart = 'auto')" in line for line in lines) == 1, lines
    toy = _two_basins()
    assert above_noise(toy, toy.evaluate(np.array(res.starts[0]["z"])))
    assert not above_noise(toy, toy.evaluate(np.array([1.0])))
    # at the noise level: the one start, as multistart=1 gives it
    lines = []
    res = optimise(
        _two_basins(), near, OptimiseOptions(**o, multistart="auto"), progress=lines.append
    )
    one = optimise(_two_basins(), near, OptimiseOptions(**o, multistart=1), progress=None)
    assert len(res.starts) == 1 and res.starts == one.starts and res.loss == one.loss
    assert one.best.z[0] == pytest.approx(four.best.z[0], abs=0.01)  # (the same minimum)
    assert not any("more starts" in line for line in lines)


def test_multistart_other_than_a_count_or_auto_is_refused():
    with pytest.raises(
        ValueError, match=r"multistart='many' is not allowed; it must be an integer >= 1 or 'auto'"
    ):
        OptimiseOptions(multistart="many")
    assert OptimiseOptions(multistart="auto").multistart == "auto"


def test_multistart_auto_after_a_first_start_that_gives_nan_says_so():
    """``multistart="auto"`` whose first start gives NaN runs the other starts (there are
    no residuals to judge), and says why: the progress line said "the residuals are above
    the noise level (a far local minimum?)" of a start that had none. With a tracker that
    already held a point (a caller's), that point, not the start, decided: no more starts,
    and the result was the caller's point."""
    from calibrate.optimise import Tracker

    def toy():  # (NaN at the given start, z = 5; the optimum at z = 0)
        return Toy(
            lambda z: np.array([z[0], 0.5 * z[0]]),
            lambda z: np.array([[1.0], [0.5]]),
            nan_if=lambda z: z[0] == 5.0,
        )

    o = OptimiseOptions("lm", 30, multistart="auto", spread=2.0, seed=1)
    lines = []
    res = optimise(toy(), np.array([5.0]), o, progress=lines.append)
    assert len(res.starts) == 4 and res.starts[0]["message"] == "start gives NaN: skipped"
    assert res.best.z[0] == pytest.approx(0.0, abs=1e-6)
    assert not any("above the noise level" in line for line in lines), lines
    assert sum("the first start gives NaN: 3 more starts" in line for line in lines) == 1, lines
    # a caller's tracker holding a point below the noise level (an earlier fit's, say)
    held = Tracker()
    other = toy()
    held.offer(other.evaluate(np.array([0.01])), 0, 0)
    res = optimise(toy(), np.array([5.0]), o, progress=None, tracker=held)
    assert len(res.starts) == 4 and res.best.z[0] == pytest.approx(0.0, abs=1e-6)


@pytest.mark.parametrize("bad", [0, -2, 2.0, True, None, b"auto", "Auto"])
def test_a_refused_multistart_names_auto_as_the_configuration_does(bad):
    """``OptimiseOptions(multistart=0)`` (or 2.0, True) said "it must be an integer >= 1",
    leaving out "auto", the calibration's default, which ``[options] multistart``'s
    refusal of the same value names."""
    with pytest.raises(
        ValueError,
        match=rf"^multistart={re.escape(repr(bad))} is not allowed; it must be an integer "
        r">= 1 or 'auto'$",
    ):
        OptimiseOptions(multistart=bad)
    assert OptimiseOptions(multistart=np.int64(3)).multistart == 3
    assert type(OptimiseOptions(multistart=np.str_("auto")).multistart) is str
