"""Standard errors and identifiability on linear least squares, where they are known."""

import dataclasses
import math
import warnings

import numpy as np
import pytest

from calibrate.transforms import Transform
from calibrate.uncertainty import analyse

NAMES = ["k_p0", "k_n0", "xi"]  # log-mapped: theta = exp(z), so std(theta) = theta std(z)


def design(m=200, seed=0):
    rng = np.random.default_rng(seed)
    x = np.linspace(0.0, 1.0, m)
    return np.column_stack([np.ones(m), x, x**2]) + 0.01 * rng.standard_normal((m, 3))


def test_covariance_is_the_least_squares_one():
    X = design()
    sigma = 0.05
    rng = np.random.default_rng(1)
    z_true = np.array([0.2, -0.4, 1.0])
    y = X @ z_true + sigma * rng.standard_normal(X.shape[0])
    z_hat = np.linalg.lstsq(X, y, rcond=None)[0]
    r = X @ z_hat - y
    out = analyse(X, r, Transform.for_names(NAMES), z_hat)
    s2 = r @ r / (X.shape[0] - 3)
    cov = s2 * np.linalg.inv(X.T @ X)
    std = np.sqrt(np.diag(cov))
    assert out["residual_variance"] == pytest.approx(s2, rel=1e-12)
    np.testing.assert_allclose([out["std_z"][n] for n in NAMES], std, rtol=1e-8)
    np.testing.assert_allclose([out["std"][n] for n in NAMES], np.exp(z_hat) * std, rtol=1e-8)
    corr = np.array(out["correlation"]["matrix"])
    np.testing.assert_allclose(corr, cov / np.outer(std, std), atol=1e-10)
    np.testing.assert_allclose(
        out["identifiability"]["singular_values"], np.linalg.svd(X, compute_uv=False), rtol=1e-12
    )
    assert all(v == "identified" for v in out["status"].values())
    assert out["identifiability"]["weak_combinations"] == []


def test_standard_errors_match_the_scatter_of_repeated_fits():
    X = design(m=60)
    sigma = 0.02
    rng = np.random.default_rng(7)
    z_true = np.array([0.1, 0.3, -0.2])
    fits, predicted = [], []
    for _ in range(400):
        y = X @ z_true + sigma * rng.standard_normal(X.shape[0])
        z = np.linalg.lstsq(X, y, rcond=None)[0]
        fits.append(z)
        predicted.append(
            list(analyse(X, X @ z - y, Transform.for_names(NAMES), z)["std_z"].values())
        )
    scatter = np.std(fits, axis=0)
    np.testing.assert_allclose(np.mean(predicted, axis=0), scatter, rtol=0.1)
    # about 99.7 % of the fits lie within 3 reported standard errors
    inside = np.abs(np.array(fits) - z_true) <= 3 * np.array(predicted)
    assert inside.mean() > 0.98


def test_two_parameters_that_act_alike_are_named_together():
    rng = np.random.default_rng(3)
    m = 100
    a = rng.standard_normal(m)
    b = rng.standard_normal(m)
    # columns 1 and 2 only act through their sum: z1 + z2 is known, z1 - z2 is not
    X = np.column_stack([a, b, b])
    r = 0.01 * rng.standard_normal(m)
    out = analyse(X, r, Transform.for_names(NAMES), np.zeros(3))
    assert out["status"] == {"k_p0": "identified", "k_n0": "unidentifiable", "xi": "unidentifiable"}
    assert out["std"]["k_n0"] is None and out["std"]["xi"] is None
    assert out["std"]["k_p0"] == pytest.approx(
        np.sqrt(r @ r / (m - 3)) / np.linalg.norm(a - a @ b / (b @ b) * b), rel=1e-6
    )
    words = out["identifiability"]["weak_combinations"]
    assert len(words) == 1
    assert "k_n0 and xi trade off" in words[0]
    assert "only 0.71*log(k_n0) + 0.71*log(xi) is constrained" in words[0]
    assert "not identifiable from these data: k_n0, xi" in out["identifiability"]["summary"]
    corr = out["correlation"]["matrix"]
    assert corr[1][2] is None and corr[0][0] == 1.0


def test_a_parameter_without_influence_is_reported_as_such():
    rng = np.random.default_rng(4)
    X = np.column_stack([rng.standard_normal(50), np.zeros(50), rng.standard_normal(50)])
    out = analyse(X, 0.1 * rng.standard_normal(50), Transform.for_names(NAMES), np.zeros(3))
    assert out["status"]["k_n0"] == "unidentifiable" and out["std"]["k_n0"] is None
    assert any(
        w.startswith("k_n0 is not constrained") for w in out["identifiability"]["weak_combinations"]
    )
    assert out["status"]["k_p0"] == "identified"


def test_a_weak_parameter_keeps_a_number_and_is_flagged():
    rng = np.random.default_rng(5)
    m = 40
    X = np.column_stack(
        [rng.standard_normal(m), 0.01 * rng.standard_normal(m), rng.standard_normal(m)]
    )
    out = analyse(X, 0.02 * rng.standard_normal(m), Transform.for_names(NAMES), np.zeros(3))
    assert out["status"]["k_n0"] == "weak"
    assert 0.1 <= out["std_z"]["k_n0"] < 1.0
    assert out["std"]["k_n0"] == pytest.approx(out["std_z"]["k_n0"])  # theta = exp(0) = 1
    lo, hi = out["interval"]["k_n0"]
    assert out["interval_kind"] == dict.fromkeys(NAMES, "one-sigma")
    assert lo == pytest.approx(np.exp(-out["std_z"]["k_n0"]))
    assert hi == pytest.approx(np.exp(out["std_z"]["k_n0"]))


def test_profile_points_of_a_worse_basin_stop_counting_once_a_better_optimum_is_found():
    from calibrate.profile import rebase, widen

    names = ["k_p0", "xi"]
    tr = Transform.for_names(names)

    def point(u, loss, other):
        return {"value": float(np.exp(u)), "z": [u, other], "loss": loss, "compatible": True}

    # profiled from an optimum at loss 500: the points near it (other = 0.3) looked fine;
    # one point found a basin at loss 400 (other = 0.0); a second profile from there
    old = {"name": "k_p0", "threshold": 1.92, "limits": {1: None, -1: None}}
    old["points"] = [point(-1.0, 500.5, 0.3), point(0.0, 500.0, 0.3), point(1.0, 400.0, 0.0)]
    new = {**old, "points": [point(2.0, 401.0, 0.02), point(3.0, 430.0, 0.1)]}
    (prof,) = rebase([old], 400.0, 1.0, [new])
    ok = [p["value"] for p in prof["points"] if p["compatible"]]
    np.testing.assert_allclose(ok, np.exp([1.0, 2.0]))
    assert prof["lower"] == pytest.approx(np.exp(0.0)) and prof["upper"] == pytest.approx(np.exp(3))
    # the spread of xi over the compatible points widens its error; the old basin does not
    X = np.column_stack([np.ones(50), np.linspace(0, 1, 50)])
    r = 0.01 * np.random.default_rng(0).standard_normal(50)
    unc = analyse(X, r, tr, np.array([1.0, 0.0]))
    wide = widen(unc, [prof], tr, np.array([1.0, 0.0]), weak=0.1, unidentifiable=1.0)
    assert wide["std_z"]["xi"] == pytest.approx(np.hypot(unc["std_z"]["xi"], 0.01))


def test_a_bound_of_an_earlier_round_that_a_later_refit_fits_is_no_bound():
    # a fit on two Karlsruhe tests with phi_mu, e_ref and lambda (docs/stability.md
    # section 4, session 25): e_ref's first round ended its upper side at 1.15, excluded;
    # later rounds, from the lower loss at e_ref = 1.4, refit 1.15 and every value up to
    # 1.4 as well, but the merged profile kept the first round's end: "e_ref < 1.15
    # (profile, 95 %)" with e_ref = 1.4 in the same result
    from calibrate.profile import describe, rebase

    def point(u, loss):
        return {"value": float(np.exp(u)), "z": [u, 0.0], "loss": loss, "compatible": True}

    first = {"name": "k_p0", "threshold": 1.92, "limits": {1: float(np.exp(1.0)), -1: None}}
    first["points"] = [point(-1.0, 500.5), point(0.0, 500.0), point(1.0, 530.0)]
    # the later round, from the lower loss at u = 2: compatible up to the end of its scan
    later = {"name": "k_p0", "threshold": 1.92, "limits": {1: None, -1: float(np.exp(0.0))}}
    later["points"] = [point(0.0, 470.0), point(1.0, 400.5), point(2.0, 400.0), point(3.0, 401.0)]
    (prof,) = rebase([first, later], 400.0, 1.0)
    assert prof["upper"] is None and prof["bound_kind"]["upper"] is None
    assert prof["lower"] == pytest.approx(np.exp(0.0)) and prof["bound_kind"]["lower"] == "profile"
    assert describe(prof) == "k_p0 > 1 (profile, 95 %); no upper bound up to 20.1"
    # a limit beyond every compatible point still bounds (the model cannot be simulated)
    later["limits"][1] = float(np.exp(4.0))
    (prof,) = rebase([first, later], 400.0, 1.0)
    assert prof["upper"] == pytest.approx(np.exp(4.0))
    assert prof["bound_kind"]["upper"] == "simulation"


def test_a_profile_without_a_compatible_point_is_not_called_flat():
    # the same fit: phi_mu was profiled in the first round only (the Jacobian found it
    # identified at the lower loss); judged against the result, every point of its
    # profile fitted worse, and the words said "phi_mu_deg: every value scanned from 15.4
    # to 54.4 fits the data as well", the opposite of what the points said
    from calibrate.profile import describe, rebase

    def point(x, loss):
        return {"value": float(np.exp(x)), "z": [0.0, x], "loss": loss, "compatible": True}

    stale = {"name": "xi", "threshold": 1.92, "limits": {1: None, -1: None}}
    stale["points"] = [point(x, 500.0 + x) for x in (-1.0, 0.0, 1.0)]
    (prof,) = rebase([stale], 400.0, 1.0)
    assert not any(p["compatible"] for p in prof["points"])
    assert prof["lower"] is None and prof["upper"] is None
    text = describe(prof)
    assert text == (
        "xi: no value scanned from 0.368 to 2.72 fits the data as well as the result "
        "(profiled from an earlier optimum only: no bound, no error)"
    )
    # a profile with a compatible point reads as before
    flat = rebase([stale], 499.0, 1.0)[0]
    assert describe(flat) == "xi < 2.72 (profile, 95 %); no lower bound down to 0.368"


def test_fewer_residuals_than_parameters_leave_the_rest_undetermined():
    """The reduced SVD of an m x P Jacobian with m < P has m singular values only: the
    null space's directions were missing, and a parameter without any influence came out
    identified with a standard error of 0 (with dof given; with no rows at all, for
    every parameter). They are now singular values 0: unidentifiable."""
    tr = Transform.for_names(NAMES)
    r = np.array([0.01, -0.01])
    with warnings.catch_warnings():
        warnings.simplefilter("error")  # (no 0 * inf on the way)
        out = analyse(np.array([[1.0, 0.0, 0.0], [0.0, 1.0, 0.0]]), r, tr, np.zeros(3), dof=1)
        assert out["status"] == {"k_p0": "identified", "k_n0": "identified", "xi": "unidentifiable"}
        assert out["std"]["xi"] is None
        assert out["std"]["k_p0"] == pytest.approx(np.sqrt(r @ r))  # s^2 = |r|^2 / 1
        assert out["identifiability"]["singular_values"] == [1.0, 1.0, 0.0]
        assert out["identifiability"]["weak_combinations"] == [
            "xi is not constrained by these data (log(xi) unbounded)"
        ]
        mixed = analyse(np.array([[1.0, 1.0, 0.5], [0.0, 1.0, 2.0]]), r, tr, np.zeros(3), dof=1)
        assert set(mixed["status"].values()) == {"unidentifiable"}
        # the default dof, m - P = -1: no residual variance, nothing determined
        out = analyse(np.eye(3)[:2], r, tr, np.zeros(3))
        assert out["residual_variance"] is None and out["dof"] == -1
        assert set(out["status"].values()) == {"unidentifiable"}
        # a perfect fit (s = 0) of a rank-deficient J: the missing direction stays undetermined
        X = np.column_stack([np.ones(5), np.arange(5.0), np.arange(5.0)])
        out = analyse(X, np.zeros(5), tr, np.zeros(3))
        assert out["status"] == {
            "k_p0": "identified",
            "k_n0": "unidentifiable",
            "xi": "unidentifiable",
        }


X3 = design(m=20)
R3 = 0.01 * np.ones(20)
ANALYSE_CASES = [
    # (argument changes, error, expected message fragment)
    (dict(J=X3[:, :2]), "J has the shape (20, 2); it must be (m, 3), one column per fitted"),
    (dict(J=X3[:, 0]), "J has the shape (20,); it must be (m, 3)"),
    (dict(J=np.zeros((0, 3)), r=np.zeros(0)), "J has no rows: there are no residuals"),
    (dict(J="J"), "J must be an array of numbers (m, P)"),
    (dict(r=R3[:5]), "r has the shape (5,); it must be (20,), one per row of J"),
    (dict(z=np.zeros(2)), "z has the shape (2,); it must be (3,), one per parameter"),
    (dict(J=np.where(np.eye(20, 3) == 1, np.nan, X3)), "J[0, 0] = nan is not allowed"),
    (dict(J=np.where(np.eye(20, 3) == 1, np.inf, X3)), "J[0, 0] = inf is not allowed"),
    (dict(r=np.r_[R3[:19], np.nan]), "r[19] = nan is not allowed; the uncertainty needs finite"),
    (dict(z=[0.0, np.nan, 0.0]), "z[1] = nan is not allowed"),
    (dict(weak=np.nan), "weak=nan is not allowed; it must be a finite number > 0"),
    (dict(weak=-0.1), "weak=-0.1 is not allowed"),
    (dict(unidentifiable=0.0), "unidentifiable=0.0 is not allowed"),
    (dict(unidentifiable=np.inf), "unidentifiable=inf is not allowed"),
    (dict(weak=2.0), "weak=2 is not allowed with unidentifiable=1; it must be <= unidentifiable"),
    (dict(dof=0), "dof=0 is not allowed; it must be a whole number from 1 to 20"),
    (dict(dof=2.5), "dof=2.5 is not allowed"),
    (dict(dof=True), "dof=True is not allowed"),
    (dict(dof=10**9), "dof=1000000000 is not allowed"),
]


@pytest.mark.parametrize(("change", "fragment"), ANALYSE_CASES)
def test_analyse_refuses_bad_input(change, fragment):
    """A NaN in J died in the SVD ('SVD did not converge'), an inf made every parameter
    'not identifiable from these data', a NaN z gave std NaN with the status
    'identified', a short r gave a wrong residual variance, other shapes died with
    IndexError or broadcasting errors, J without rows reported every parameter identified
    with std 0, a NaN or negative threshold silently classed all parameters alike, and
    dof = 2.5 or True was used as given."""
    args = dict(J=X3, r=R3, transform=Transform.for_names(NAMES), z=np.zeros(3))
    args.update(change)
    with pytest.raises(ValueError) as info:
        analyse(**args)
    assert fragment in str(info.value)


def test_analyse_refuses_what_is_not_a_transform():
    with pytest.raises(TypeError, match="transform must be a calibrate.transforms.Transform"):
        analyse(X3, R3, NAMES, np.zeros(3))


class Linear:
    """A linear least-squares objective r = X z - y (what profile and optimise use)."""

    robust, robust_scale = "none", 1.0

    def __init__(self, X, y, names):
        self.X, self.y, self.transform = X, y, Transform.for_names(names)

    def evaluate(self, z):
        from calibrate.objective import Evaluation

        z = np.asarray(z, float)
        r = self.X @ z - self.y
        return Evaluation(z, r, self.X.copy(), [], np.zeros(1), 0.5 * float(r @ r), True)


def linear_problem():
    rng = np.random.default_rng(0)
    X = rng.standard_normal((40, 2))
    X[:, 1] += 0.8 * X[:, 0]  # correlated: the refit of the other moves along the profile
    y = X @ np.array([0.3, -0.2]) + 0.5 * rng.standard_normal(40)
    obj = Linear(X, y, ["k_p0", "xi"])
    best = obj.evaluate(np.linalg.lstsq(X, y, rcond=None)[0])
    s2 = float(best.r @ best.r) / 38
    return obj, best, s2, s2 * np.linalg.inv(X.T @ X)


def test_the_profile_of_a_linear_problem_is_its_marginal_likelihood():
    """Moving z_0 by d and refitting z_1 raises the loss by d^2 / (2 C_00) (in units of
    s^2) and moves z_1 by C_10 / C_00 d; the optimum is the profile's minimum, and the
    bounds are the nearest points beyond the 1.92 limit (|d| > 1.96 sqrt(C_00))."""
    from calibrate.profile import describe, profile

    obj, best, s2, C = linear_problem()
    prof = profile(obj, best, 0, s2, step=0.05, max_steps=5, max_iter=20)
    d = np.array([p["z"][0] for p in prof["points"]]) - best.z[0]
    np.testing.assert_allclose(d, 0.05 * np.arange(-5, 6), atol=1e-12)
    dloss = np.array([p["dloss"] for p in prof["points"]])
    # the refits stop at a relative change of the loss of 1e-6 (profile's ftol): never
    # below the exact profile, above it by at most that
    exact = d**2 / (2 * C[0, 0])
    assert np.all(dloss >= exact - 1e-12)
    assert np.all(dloss <= exact + 1e-6 * best.loss / s2)
    other = np.array([p["z"][1] for p in prof["points"]])
    slack = np.sqrt(2e-6 * best.loss / (obj.X[:, 1] @ obj.X[:, 1]))  # (from that loss)
    np.testing.assert_allclose(other, best.z[1] + C[1, 0] / C[0, 0] * d, rtol=0, atol=slack)
    assert min(dloss) == 0.0 and prof["points"][5]["z"] == best.z.tolist()
    inside = np.abs(d) <= np.sqrt(2 * 1.92 * C[0, 0])
    assert [p["compatible"] for p in prof["points"]] == inside.tolist()
    assert prof["lower"] == pytest.approx(np.exp(best.z[0] - 0.25))
    assert prof["upper"] == pytest.approx(np.exp(best.z[0] + 0.25))
    assert describe(prof) == f"{prof['lower']:.3g} < k_p0 < {prof['upper']:.3g} (profile, 95 %)"


PROFILE_CASES = [
    # (argument changes, error, expected message fragment)
    (dict(index=2), ValueError, "index=2 is not allowed; it must be a whole number from 0 to 1"),
    (dict(index=-1), ValueError, "index=-1 is not allowed"),
    (dict(index=True), ValueError, "index=True is not allowed"),
    (dict(index="xi"), ValueError, "index='xi' is not allowed"),
    (dict(step=0.0), ValueError, "step=0.0 is not allowed; it must be a finite number > 0"),
    (dict(step=-1.0), ValueError, "step=-1.0 is not allowed"),
    (dict(step=np.nan), ValueError, "step=nan is not allowed"),
    (dict(max_steps=0), ValueError, "max_steps=0 is not allowed; it must be a whole number >= 1"),
    (dict(max_steps=2.5), ValueError, "max_steps=2.5 is not allowed"),
    (dict(extend=-1), ValueError, "extend=-1 is not allowed; it must be a whole number >= 0"),
    (
        dict(extend=60),
        ValueError,
        "extend=60 are not allowed together: the farthest point, 1.15292e+18 from the optimum "
        "in log(k_p0), puts k_p0 at inf",
    ),
    (dict(threshold=np.nan), ValueError, "threshold=nan is not allowed"),
    (dict(threshold=-1.0), ValueError, "threshold=-1.0 is not allowed"),
    (dict(stop=0.0), ValueError, "stop=0.0 is not allowed; it must be a number > 0"),
    (dict(s2=-1.0), ValueError, "s2=-1.0 is not allowed; it must be the residual variance"),
    (dict(s2=np.nan), ValueError, "s2=nan is not allowed"),
    (dict(best="z"), TypeError, "best must be an Evaluation (objective.evaluate(z) at the"),
    (dict(best="nan"), ValueError, "best is not finite (NaN residuals or Jacobian)"),
]


@pytest.mark.parametrize(("change", "error", "fragment"), PROFILE_CASES)
def test_profile_refuses_bad_input(change, error, fragment):
    """step = 0 scanned the optimum 17 times and said 'every value scanned from 1.27 to
    1.27 fits the data as well', as max_steps = 0 did; a NaN threshold or a NaN best
    left no point compatible, which read the same ('no bound within the scan'); a NaN
    step gave NaN bounds, extend = 60 bounds of 0 and inf; an index out of range died
    with IndexError, -1 with a message about frozen=(-1,), a negative s2 was taken as 1."""
    from calibrate.objective import Evaluation
    from calibrate.profile import profile

    obj, best, s2, _ = linear_problem()
    if change.get("best") == "nan":
        change = dict(
            best=Evaluation(best.z, best.r * np.nan, best.J, [], best.status, np.nan, False)
        )
    args = dict(objective=obj, best=best, index=0, s2=s2, max_steps=1, extend=0, max_iter=2)
    args.update(change)
    with pytest.raises(error) as info:
        profile(**args)
    assert fragment in str(info.value)


def test_profile_takes_the_residual_variance_analyse_gives_for_no_dof():
    from calibrate.profile import profile

    obj, best, _, _ = linear_problem()
    for s2 in (None, 0.0, np.inf):  # (the loss itself is the unit)
        prof = profile(obj, best, 0, s2, step=0.5, max_steps=1, extend=0, max_iter=5)
        np.testing.assert_allclose(
            [p["dloss"] for p in prof["points"]], [p["loss"] - best.loss for p in prof["points"]]
        )


def _rounds_problem(moves: int):
    """A fake calibration for ``calibrate.cli._profile_rounds``: each profile of k_p0
    (coordinate 0) finds compatible points one step either side of the point it starts
    from (xi 0.3 apart there), and the first ``moves`` profiles also find a lower loss
    elsewhere (each 50 below the one before, xi 1 farther)."""
    from types import SimpleNamespace

    from calibrate import cli
    from calibrate.objective import Evaluation
    from calibrate.optimise import Tracker
    from calibrate.profile import _with_bounds

    tr = Transform.for_names(["k_p0", "xi"])
    rng = np.random.default_rng(3)
    J = np.column_stack([1e-4 * rng.standard_normal(40), rng.standard_normal(40)])
    r0 = rng.standard_normal(40)

    def ev(z, loss):
        r = r0 * np.sqrt(2.0 * loss / float(r0 @ r0))
        return Evaluation(np.array(z, float), r, J, [], np.zeros(1), loss, True)

    calls = []

    def profiles(obj, best, cfg, say, tracker):
        calls.append(best)
        u, x = best.z
        s2 = 2.0 * best.loss / 38
        points = [
            {"value": float(np.exp(u + d)), "z": [u + d, x + 0.3 * d], "loss": loss}
            for d, loss in ((-2, best.loss + 50 * s2), (-1, best.loss + s2), (0, best.loss))
            + ((1, best.loss + s2), (2, best.loss + 50 * s2))
        ]
        for p in points:
            p["dloss"] = (p["loss"] - best.loss) / s2
            p["compatible"] = bool(p["dloss"] <= 1.92)
        if len(calls) <= moves:  # a refit elsewhere found a lower loss
            tracker.offer(ev([u + 5.0, x + 1.0], best.loss - 50.0), 0, 0)
        prof = {"name": "k_p0", "points": points, "threshold": 1.92, "limits": {}}
        return [_with_bounds(prof)]

    obj = SimpleNamespace(robust="none", robust_scale=1.0, transform=tr)
    cfg = SimpleNamespace(fit=["k_p0", "xi"])
    tracker = Tracker()
    start = ev([0.0, 0.0], 500.0)
    tracker.offer(start, 0, 0)
    return cli, obj, cfg, tracker, start, calls, profiles


@pytest.mark.parametrize("moves", [1, 2, 3])
def test_every_lower_loss_a_profile_finds_is_profiled_again(monkeypatch, moves):
    # session 23 (benchmarks/uncertainty_coverage.py): a second lower loss ended the
    # rounds, and the result moved there with the profiles of the other basin only,
    # every point of them excluded against it: bounds from those points and no widening
    cli, obj, cfg, tracker, start, calls, profiles = _rounds_problem(moves)
    monkeypatch.setattr(cli, "_profiles", profiles)
    best, message, profs, moved = cli._profile_rounds(
        obj, start, "converged", cfg, lambda line: None, tracker, 5e-3
    )
    assert len(calls) == moves + 1
    assert best is tracker.best and best.loss == pytest.approx(500.0 - 50.0 * moves)
    assert calls[-1] is best  # the result's point was profiled
    assert "a profile found a lower loss and the result moved there" in message
    (prof,) = profs
    ok = [p for p in prof["points"] if p["compatible"]]
    u = best.z[0]
    np.testing.assert_allclose(sorted(p["z"][0] for p in ok), [u - 1, u, u + 1])
    assert prof["lower"] == pytest.approx(np.exp(u - 2)) and prof["upper"] == pytest.approx(
        np.exp(u + 2)
    )
    unc = analyse(best.J, best.r, obj.transform, best.z)
    from calibrate.profile import widen

    wide = widen(unc, profs, obj.transform, best.z, weak=0.1, unidentifiable=1.0)
    assert wide["std_z"]["xi"] == pytest.approx(np.hypot(unc["std_z"]["xi"], 0.3))


def test_profile_rounds_stop_at_their_limit_at_the_lowest_loss(monkeypatch):
    cli, obj, cfg, tracker, start, calls, profiles = _rounds_problem(100)
    monkeypatch.setattr(cli, "_profiles", profiles)
    lines = []
    best, _, profs, _ = cli._profile_rounds(
        obj, start, "converged", cfg, lines.append, tracker, 5e-3
    )
    assert len(calls) == cli.PROFILE_ROUNDS
    assert best is tracker.best and best.loss == pytest.approx(500.0 - 50.0 * cli.PROFILE_ROUNDS)
    assert f"after {cli.PROFILE_ROUNDS} rounds of profiles" in lines[-1]
    # none of the profiles started from it: judged against it, every point is excluded
    assert not any(p["compatible"] for p in profs[0]["points"])


def test_the_residual_check_tells_the_noise_level_from_a_misfit():
    from calibrate.result import residual_check

    rng = np.random.default_rng(3)
    X = rng.normal(size=(300, 3))
    levels = []
    for scale in (1.0, 1.25, 0.7):
        seen = []
        for _ in range(40):  # linear least squares with noise of `scale` times the stated
            y = X @ [0.2, -0.4, 1.0] + scale * rng.normal(size=300)
            z = np.linalg.lstsq(X, y, rcond=None)[0]
            unc = analyse(X, X @ z - y, Transform.for_names(NAMES), z)
            seen.append(residual_check(unc["residual_variance"], unc["dof"])["level"])
        levels.append(seen)
    assert levels[0].count("noise") >= 39  # 4 sampling SDs: a false alarm ~1e-4 a fit
    assert levels[1].count("above") >= 38  # s^2 1.56: 6.7 SDs above
    assert levels[2].count("below") >= 38  # s^2 0.49: 6.2 SDs below
    # the far local minimum of the coverage study: replicate 9 (docs/calibration.md)
    far = residual_check(1.39, 895)
    assert far["level"] == "above" and far["sds_from_1"] == pytest.approx(8.25, abs=0.01)
    assert "local minimum" in far["summary"] and "8.3 sampling SDs above 1" in far["summary"]
    none = residual_check(None, 0)
    assert none["level"] is None and "no residual degrees of freedom" in none["summary"]


def test_the_residual_check_says_whether_the_starts_found_one_minimum():
    """Above the noise level, starts that all ended at one loss (within one unit of
    chi-square, 2 (max - min) / s^2 <= 1) say the misfit is not a far local minimum
    they could leave: the Karlsruhe fit's four starts, losses 237461.38 to 237461.72 at
    s^2 82.4 (docs/calibration.md section 4); starts far apart, a local minimum
    possible (the twin's replicate 9: 622.0 and 475.1 at s^2 1.06)."""
    from calibrate.result import residual_check

    one = residual_check(82.4, 5761, [237461.69, 237461.41, 237461.72, 237461.38])
    assert one["level"] == "above" and one["starts"] == 4
    assert one["starts_chi2_spread"] == pytest.approx(2 * 0.34 / 82.4)
    assert "not a far local minimum as far as 4 starts tell" in one["summary"]
    assert "a local minimum (" not in one["summary"]
    # s^2 scaling is not claimed right for a model's error (correlated along the series)
    assert "right for both" not in one["summary"]
    assert "not for a model's error, which is correlated along each series" in one["summary"]
    apart = residual_check(1.39, 895, [622.0, 475.1, 475.1, 622.0])
    assert apart["starts_chi2_spread"] == pytest.approx(2 * 146.9 / 1.39)
    assert "a local minimum (4 starts ended no lower)" in apart["summary"]
    assert "right for noise levels set too small (independent scatter)" in apart["summary"]
    alone = residual_check(1.39, 895, [622.0])
    assert alone["starts"] == 1 and alone["starts_chi2_spread"] is None
    assert "a local minimum (a multistart tells)" in alone["summary"]
    # (a start skipped for NaN has no loss: not counted)
    assert residual_check(1.39, 895, [622.0, None, 475.1])["starts"] == 2


class Model:
    """A least-squares objective r(z) with its Jacobian (what profile and optimise use)."""

    robust, robust_scale = "none", 1.0

    def __init__(self, fun, jac, transform):
        self.fun, self.jac, self.transform = fun, jac, transform

    def evaluate(self, z):
        from calibrate.objective import Evaluation

        z = np.asarray(z, float)
        r = self.fun(z)
        return Evaluation(z, r, self.jac(z), [], np.zeros(1), 0.5 * float(r @ r), True)


def test_a_parameter_whose_profile_stays_flat_on_a_side_is_not_called_identified():
    """xi acts through c (1 - exp(-20 xi')) t (xi' = log xi): the Jacobian at the optimum
    sees a steep response (std of log xi 0.05, "identified"), but above it the effect
    saturates at a misfit of about 0.5 s^2, and its profile never rises past 1.92 there.
    A profile like that bounds xi from below only (widen had left a profiled parameter
    with the Jacobian's verdict: such a one, where the result moved to a point at which
    the Jacobian is steep, was "identified" +- 5 %)."""
    from calibrate.profile import describe, profile, widen

    m = 50
    t = np.linspace(-1.0, 1.0, m)
    rng = np.random.default_rng(1)
    eps = 0.01 * rng.standard_normal(m)
    eps -= eps.mean() + (eps @ t) / (t @ t) * t  # none along the model's directions
    y = 1.0 + eps
    c = 0.01 / np.linalg.norm(t)

    def fun(z):
        return z[0] + c * (1.0 - np.exp(-20.0 * z[1])) * t - y

    def jac(z):
        return np.column_stack([np.ones(m), 20.0 * c * np.exp(-20.0 * z[1]) * t])

    tr = Transform.for_names(["k_p0", "xi"])
    obj = Model(fun, jac, tr)
    best = obj.evaluate([1.0, 0.0])
    unc = analyse(best.J, best.r, tr, best.z)
    s2 = unc["residual_variance"]
    assert unc["status"]["xi"] == "identified" and unc["std_z"]["xi"] < 0.1
    prof = profile(obj, best, 1, s2, max_iter=20)
    assert prof["lower"] == pytest.approx(np.exp(-1.0)) and prof["upper"] is None
    top = max(p["dloss"] for p in prof["points"] if p["value"] > 1.0)
    assert 0.2 < top < 1.92  # the flat side: the misfit saturates below the threshold
    wide = widen(unc, [prof], tr, best.z, weak=0.1, unidentifiable=1.0)
    assert wide["status"]["xi"] == "unidentifiable"
    assert wide["std"]["xi"] is None and wide["std_z"]["xi"] is None
    assert wide["interval"]["xi"] == [prof["lower"], None]
    # (what each interval is: xi's the profile's bounds; k_p0's its one sigma joined with
    # the values of xi's compatible profile points; the input's left as it was)
    assert wide["interval_kind"] == {"k_p0": "one-sigma-and-profiles", "xi": "profile-95"}
    assert unc["interval_kind"] == {"k_p0": "one-sigma", "xi": "one-sigma"}
    assert wide["std_conditional"]["xi"] == unc["std"]["xi"]  # (the Jacobian's, kept)
    assert describe(prof).startswith(f"xi > {np.exp(-1.0):.3g} (profile, 95 %); no upper")


def test_a_profiled_parameter_is_widened_by_the_other_profiles_points():
    """The Karlsruhe fit with phi_mu in miniature (docs/calibration.md section 4): only
    phi_mu / 30 + e_ref is measured, e_ref has the bounds 0.7 to 1.4, and the result sits
    at e_ref's bound, where the logit coordinate leaves e_ref no effect and the Jacobian
    calls phi_mu "identified" to 0.01 deg. e_ref's profile fits the data as well along
    all its bounds with phi_mu refitted from 54 to 33 deg; phi_mu's own profile, one
    logit step either side, cannot be followed (e_ref would leave its bounds) and is
    excluded at both. phi_mu had kept the Jacobian's verdict, as a profiled parameter;
    its error covers the other profile's spread now."""
    from calibrate.profile import profile, widen

    m = 30
    tr = Transform.for_names(["phi_mu_deg", "e_ref"], {"e_ref": (0.7, 1.4)})
    y = 2.5 + 0.001 * np.random.default_rng(2).standard_normal(m)

    def fun(z):
        phi, e = np.asarray(tr.to_theta(z))
        return (phi / 30.0 + e - y) / 0.001

    def jac(z):
        d = tr.dtheta_dz(z)
        return np.tile([d[0] / 30.0 / 0.001, d[1] / 0.001], (m, 1))

    obj = Model(fun, jac, tr)
    z = np.array(tr.to_z([30.0 * (y.mean() - 0.7), 0.7 + 1e-9]), float)
    best = obj.evaluate(z)
    unc = analyse(best.J, best.r, tr, best.z)
    s2 = unc["residual_variance"]
    assert unc["status"] == {"phi_mu_deg": "identified", "e_ref": "unidentifiable"}
    assert unc["std"]["phi_mu_deg"] < 0.01
    profs = [profile(obj, best, i, s2, max_iter=20) for i in (0, 1)]
    assert profs[0]["lower"] is not None and profs[0]["upper"] is not None
    assert profs[1]["lower"] is None and profs[1]["upper"] is None
    phi = [p["z"][0] for p in profs[1]["points"] if p["compatible"]]
    degrees = [float(np.asarray(tr.to_theta([u, 0.0]))[0]) for u in phi]
    assert np.ptp(degrees) > 20.0
    wide = widen(unc, profs, tr, best.z, weak=0.1, unidentifiable=1.0)
    assert wide["status"]["phi_mu_deg"] != "identified"
    assert wide["std_z"]["phi_mu_deg"] >= 0.5 * np.ptp(phi)
    assert wide["interval"]["phi_mu_deg"] == [profs[0]["lower"], profs[0]["upper"]]
    assert wide["interval_kind"] == dict.fromkeys(["phi_mu_deg", "e_ref"], "profile-95")
    assert wide["status"]["e_ref"] == "unidentifiable" and wide["std"]["e_ref"] is None


def test_a_parameter_the_profiles_make_unidentifiable_has_no_correlations():
    """analyse leaves the correlations of an unidentifiable parameter undefined (None);
    one that the profiles' spread made unidentifiable kept the Jacobian's conditional
    correlations (here -0.90 with k_p0) beside its std of null."""
    from calibrate.profile import widen

    tr = Transform.for_names(["k_p0", "xi", "k_n0"])
    rng = np.random.default_rng(3)
    X = rng.standard_normal((40, 3))
    X[:, 1] += 2.0 * X[:, 0]
    unc = analyse(X, 0.1 * rng.standard_normal(40), tr, np.zeros(3))
    assert unc["status"]["xi"] == "identified"
    assert abs(unc["correlation"]["matrix"][0][1]) > 0.5
    points = [{"z": [0.0, u, 5.0 * u], "compatible": True} for u in (-1.5, 0.0, 1.5)]
    prof = {"name": "k_n0", "points": points, "lower": None, "upper": None}
    wide = widen(unc, [prof], tr, np.zeros(3), weak=0.1, unidentifiable=1.0)
    status = {"k_p0": "identified", "xi": "unidentifiable", "k_n0": "unidentifiable"}
    assert wide["status"] == status
    matrix = wide["correlation"]["matrix"]
    assert [row[1] for row in matrix] == [None, 1.0, None] and matrix[1] == [None, 1.0, None]
    assert [row[2] for row in matrix] == [None, None, 1.0] and matrix[2] == [None, None, 1.0]
    assert matrix[0][0] == 1.0
    assert unc["correlation"]["matrix"][0][1] is not None  # (analyse's result untouched)


class FailsAbove(Linear):
    """:class:`Linear` whose model cannot be simulated (NaN) above z_0 = ``top``."""

    def __init__(self, X, y, names, top):
        super().__init__(X, y, names)
        self.top = top

    def evaluate(self, z):
        ev = super().evaluate(z)
        if ev.z[0] <= self.top:
            return ev
        nan = np.full_like(ev.r, np.nan)
        return dataclasses.replace(ev, r=nan, loss=float("nan"), finite=False)


def test_a_profile_bound_where_the_model_fails_is_not_called_a_likelihood_bound():
    """A side whose scan ended where the model cannot be simulated reported that value as
    its bound, '(profile, 95 %)', as if the data excluded it; the data say nothing
    there. The bound is kept (beyond it there is no model), and named for what it is."""
    from calibrate.profile import describe, profile

    obj0, best, s2, C = linear_problem()
    sd = float(np.sqrt(C[0, 0]))
    obj = FailsAbove(obj0.X, obj0.y, ["k_p0", "xi"], top=best.z[0] + 1.5 * sd)
    prof = profile(obj, best, 0, s2, step=sd, max_steps=5, max_iter=20)
    tr = obj.transform
    at = lambda z0: float(np.asarray(tr.to_theta(np.array([z0, 0.0])))[0])  # noqa: E731
    # below: the data exclude 2 sd (dloss 2 > 1.92) and admit 1 sd (0.5)
    assert prof["lower"] == pytest.approx(at(best.z[0] - 2 * sd))
    assert prof["bound_kind"] == {"lower": "profile", "upper": "simulation"}
    # above: 1 sd fits, the model fails at 2 sd, where the scan stopped
    assert prof["upper"] == pytest.approx(at(best.z[0] + 2 * sd))
    assert max(p["value"] for p in prof["points"]) == pytest.approx(at(best.z[0] + sd))
    words = describe(prof)
    assert f"the model cannot be simulated at k_p0 = {prof['upper']:.3g}" in words
    assert words.startswith(f"{prof['lower']:.3g} < k_p0 < {prof['upper']:.3g} (profile, 95 %;")
    # a scan that the data end on both sides says so without the note
    both = profile(obj0, best, 0, s2, step=sd, max_steps=5, max_iter=20)
    assert both["bound_kind"] == {"lower": "profile", "upper": "profile"}
    assert describe(both).endswith("(profile, 95 %)")


# --- serially correlated residuals (uncertainty.serial_correlation) -------------------


def smooth_series_design(n, k, seed=0):
    """``k`` series of ``n`` readings each, regressors smooth along each series (1, x,
    x^2 of the position: what a Jacobian along a loading path looks like)."""
    x = np.linspace(0.0, 1.0, n)
    block = np.column_stack([np.ones(n), x, x**2])
    rng = np.random.default_rng(seed)
    return np.concatenate([block * (1.0 + 0.2 * rng.random(3)) for _ in range(k)])


def ar1(rng, rho, n, k):
    """``k`` independent AR(1) series of ``n`` readings, unit innovation variance, each
    started in its stationary distribution."""
    out = []
    for _ in range(k):
        e = rng.standard_normal(n)
        u = np.empty(n)
        u[0] = e[0] / math.sqrt(1.0 - rho**2)
        for t in range(1, n):
            u[t] = rho * u[t - 1] + e[t]
        out.append(u)
    return np.concatenate(out)


def fits(X, noise, seeds, lengths):
    """Linear least squares on ``X`` with the noise ``noise(rng)``, one fit per seed:
    the estimates, the Gauss-Newton std_z and the serial std_z."""
    tr = Transform.for_names(NAMES)
    z_true = np.array([0.2, -0.4, 1.0])
    est, gn, hac, blocks = [], [], [], []
    for seed in seeds:
        rng = np.random.default_rng(seed)
        y = X @ z_true + noise(rng)
        z = np.linalg.lstsq(X, y, rcond=None)[0]
        out = analyse(X, X @ z - y, tr, z, series=lengths)
        est.append(z)
        gn.append([out["std_z"][n] for n in NAMES])
        hac.append([out["serial_correlation"]["std_z"][n] for n in NAMES])
        blocks.append(out)
    return np.array(est), np.array(gn), np.array(hac), blocks


def test_serial_errors_agree_with_gauss_newton_for_independent_residuals():
    """iid Gaussian residuals: no lag-1 correlation, bandwidths about 1, and the serial
    (sandwich) standard errors within sampling of the Gauss-Newton ones: not material."""
    n, k = 250, 4
    X = smooth_series_design(n, k)
    est, gn, hac, blocks = fits(
        X, lambda rng: 0.05 * rng.standard_normal(n * k), range(200), [n] * k
    )
    ratio = hac / gn
    # a sandwich's own scatter: a few % of the std at m = 1000 (and a bandwidth of ~1-2)
    np.testing.assert_allclose(ratio.mean(axis=0), 1.0, atol=0.04)
    assert 0.75 < ratio.min() and ratio.max() < 1.3, (ratio.min(), ratio.max())
    # and both the size of the fits' scatter (sampling error of an SD over 200: 5 %)
    np.testing.assert_allclose(hac.mean(axis=0) / est.std(axis=0), 1.0, atol=0.15)
    lag1 = np.array([b["serial_correlation"]["lag1"] for b in blocks])
    assert abs(lag1.mean()) < 0.01 and np.abs(lag1).max() < 4.0 / math.sqrt(n * k)
    widths = [s["bandwidth"] for b in blocks for s in b["serial_correlation"]["series"]]
    assert max(widths) < 5.0
    assert sum(b["serial_correlation"]["material"] for b in blocks) == 0
    assert "no material serial correlation" in blocks[0]["serial_correlation"]["summary"]
    assert blocks[0]["std_serial"]["xi"] == pytest.approx(
        math.exp(est[0][2]) * hac[0][2], rel=1e-12
    )


@pytest.mark.parametrize("rho", [0.5, 0.8])
def test_serial_errors_hold_the_sampling_scatter_of_ar1_residuals(rho):
    """AR(1) residuals along smooth regressors: the Gauss-Newton std is too small by
    about sqrt((1 + rho) / (1 - rho)) against the fits' true scatter (400 seeds), the
    serial std is close to that scatter, a little low (the Bartlett estimator's known
    bias with Andrews' bandwidth: about 9 % at rho 0.5 and 15 % at 0.8 over 200
    readings)."""
    n, k = 200, 5
    X = smooth_series_design(n, k, seed=1)
    est, gn, hac, blocks = fits(X, lambda rng: 0.05 * ar1(rng, rho, n, k), range(400), [n] * k)
    true = est.std(axis=0)  # the sampling SD of the estimates (sampling error ~3.5 %)
    factor = math.sqrt((1.0 + rho) / (1.0 - rho))  # 1.73 and 3.0
    np.testing.assert_allclose(true / gn.mean(axis=0), factor, rtol=0.15)
    # measured (these seeds): 0.90-0.92 at rho 0.5, 0.85 at 0.8; the Gauss-Newton 0.59, 0.35
    low = {0.5: 0.86, 0.8: 0.80}[rho]
    ratio = hac.mean(axis=0) / true
    assert np.all((low < ratio) & (ratio < 1.03)), ratio
    lag1 = np.mean([b["serial_correlation"]["lag1"] for b in blocks])
    assert lag1 == pytest.approx(rho, abs=0.03)
    for b in blocks:  # "material": an inflation above 1.5 (about 1.55 at rho 0.5)
        serial = b["serial_correlation"]
        assert serial["material"] == (serial["largest_inflation"] > 1.5)
        said = "serially correlated along the series" in b["identifiability"]["summary"]
        assert said == serial["material"]
    assert all(b["serial_correlation"]["material"] for b in blocks) == (rho == 0.8)


def reference_meat(J, r, lengths, widths, *, across=False):
    """The sandwich's middle matrix by brute force over all pairs of readings (s, t):
    weight 1 - |s - t| / b where |s - t| < b, b the bandwidth of s's series, and only
    pairs within one series unless ``across``."""
    which = np.repeat(np.arange(len(lengths)), lengths)
    b = np.repeat(widths, lengths)
    lag = np.abs(np.subtract.outer(np.arange(r.size), np.arange(r.size)))
    w = np.where(lag < b[:, None], 1.0 - lag / b[:, None], 0.0)
    if not across:
        w = np.where(which[:, None] == which[None, :], w, 0.0)
    g = J * r[:, None]
    return g.T @ w @ g


def test_serial_lags_never_cross_series():
    """Two series, each strongly correlated within, the second the first read backwards:
    their concatenation runs on smoothly across the join, so pairing readings across it
    would add to the sandwich. It does not: the errors are those of the pairs within
    each series (brute force), unchanged when the series swap places; every series a
    single reading leaves White's estimator."""
    from calibrate.uncertainty import serial_correlation

    n = 120
    rng = np.random.default_rng(5)
    a = 0.01 * ar1(rng, 0.95, n, 1)
    r = np.concatenate([a, a[::-1]])
    x = np.linspace(0.0, 1.0, n)
    J = np.concatenate([np.column_stack([np.ones(n), x, x**2])] * 2)
    J[n:] = J[n:][::-1]  # (the same regressors, read backwards with the residuals)
    got = serial_correlation(J, r, [n, n])
    widths = [s["bandwidth"] for s in got["series"]]
    assert widths[0] == widths[1] > 10  # (rho 0.95: Andrews' rule gives ~25 lags)
    np.testing.assert_allclose(got["meat"], reference_meat(J, r, [n, n], widths), rtol=1e-12)
    across = reference_meat(J, r, [n, n], widths, across=True)
    assert np.abs(across - got["meat"]).max() > 0.05 * np.abs(got["meat"]).max()
    # through analyse: std_serial is the sandwich of those pairs only
    tr = Transform.for_names(NAMES)
    z = np.zeros(3)
    out = analyse(J, r, tr, z, series=[n, n])
    a_plus = np.linalg.inv(J.T @ J)
    cov = (2 * n) / (2 * n - 3) * a_plus @ reference_meat(J, r, [n, n], widths) @ a_plus
    np.testing.assert_allclose(
        [out["serial_correlation"]["std_z"][k] for k in NAMES], np.sqrt(np.diag(cov)), rtol=1e-10
    )
    rows = out["serial_correlation"]["series"]
    assert [s["readings"] for s in rows] == [n, n] and rows[0]["lag1"] > 0.8
    # the other order of the series: the same
    swapped = analyse(
        np.concatenate([J[n:], J[:n]]), np.concatenate([r[n:], r[:n]]), tr, z, series=[n, n]
    )
    assert swapped["serial_correlation"]["std_z"] == pytest.approx(
        out["serial_correlation"]["std_z"], rel=1e-12
    )
    # one series of both: the join's pairs counted, another answer
    joined = analyse(J, r, tr, z, series=[2 * n])
    assert joined["serial_correlation"]["std_z"] != pytest.approx(
        out["serial_correlation"]["std_z"], rel=0.02
    )
    # a reading per series: no lags at all (White's heteroskedasticity-robust estimator)
    alone = analyse(J, r, tr, z, series=[1] * (2 * n))
    white = (2 * n) / (2 * n - 3) * a_plus @ ((J * r[:, None] ** 2).T @ J) @ a_plus
    np.testing.assert_allclose(
        [alone["serial_correlation"]["std_z"][k] for k in NAMES],
        np.sqrt(np.diag(white)),
        rtol=1e-10,
    )
    assert all(s["lag1"] is None for s in alone["serial_correlation"]["series"])


def test_serial_series_lengths_are_checked():
    X = smooth_series_design(10, 2)
    tr = Transform.for_names(NAMES)
    r = np.ones(20)
    with pytest.raises(ValueError, match="sum to 20"):
        analyse(X, r, tr, np.zeros(3), series=[10, 9])
    with pytest.raises(ValueError, match="series\\[1\\]"):
        analyse(X, r, tr, np.zeros(3), series=[20, 0])
    with pytest.raises(TypeError, match="sequence of lengths"):
        analyse(X, r, tr, np.zeros(3), series=20)


def test_the_residual_check_quotes_the_serial_correlation():
    """Above the noise level the residual check says s^2 scaling is right for too small
    noise levels only, and quotes the serial correlation: the Karlsruhe fit's numbers
    (docs/calibration.md section 3, "Serially correlated residuals")."""
    from calibrate.result import residual_check

    kfs = {"lag1": 0.998, "largest_inflation": 11.8, "material": True}
    above = residual_check(82.4, 5761, [237461.69, 237461.38], kfs)["summary"]
    assert "here the lag-1 autocorrelation is 0.998" in above
    assert "(std_serial) are up to 11.8 times larger" in above
    quiet = {"lag1": 0.02, "largest_inflation": 1.04, "material": False}
    said = residual_check(1.5, 895, [], quiet)["summary"]
    assert "at most 1.04 times std, so the scaling holds" in said
    # at the noise level: quiet residuals say nothing more, correlated ones say so
    assert "correlated" not in residual_check(1.0, 895, [], quiet)["summary"]
    noisy = residual_check(1.0, 895, [], {**kfs, "lag1": 0.6, "largest_inflation": 1.9})
    assert "but correlated along the series" in noisy["summary"]
    assert "up to 1.9 times larger" in noisy["summary"]
