"""Fitted coordinates: the maps stay inside the admissible ranges and invert exactly."""

import math

import jax.numpy as jnp
import numpy as np
import pytest

from calibrate.transforms import Transform
from micromech.params import PARAM_NAMES, RANGES, check_value, material, to_public


def test_every_parameter_round_trips_and_stays_admissible():
    names = list(PARAM_NAMES)
    tr = Transform.for_names(names)
    theta = np.array([to_public(material("fontainebleau", "intra-j-0.175"))[n] for n in names])
    z = tr.to_z(theta)
    np.testing.assert_allclose(np.asarray(tr.to_theta(z)), theta, rtol=1e-12)
    for zz in (np.full(len(names), -30.0), np.full(len(names), 30.0), z + 7.0, z - 7.0):
        back = np.asarray(tr.to_theta(jnp.asarray(zz)))
        for n, v in zip(names, back, strict=True):
            lo, hi, _, _ = RANGES[n]
            assert lo <= v <= hi, (n, v)
            if math.isfinite(hi) or v > lo:  # exp(-30) > 0 for every half-open map
                check_value(n, v) if lo < v < hi else None


def test_log_and_logit_maps_are_the_documented_ones():
    tr = Transform.for_names(["k_p0", "phi_mu_deg"])
    assert tr.coordinate_label(0) == "log(k_p0)"
    assert tr.coordinate_label(1) == "logit(phi_mu_deg)"
    z = tr.to_z([10.0, 45.0])
    assert z[0] == pytest.approx(math.log(10.0))
    assert z[1] == pytest.approx(0.0)  # the middle of (0, 90)


def test_derivative_matches_finite_differences():
    tr = Transform.for_names(["fad0_n", "lambda_csl", "m", "e_ref"])
    z = tr.to_z([0.01, 0.03, 0.5, 0.95])
    h = 1e-6
    fd = [
        (np.asarray(tr.to_theta(z + h * e)) - np.asarray(tr.to_theta(z - h * e)))[i] / (2 * h)
        for i, e in enumerate(np.eye(4))
    ]
    np.testing.assert_allclose(tr.dtheta_dz(z), fd, rtol=1e-7)


def test_bounds_narrow_the_range_and_bad_bounds_name_the_parameter():
    tr = Transform.for_names(["phi_mu_deg", "k_p0"], {"phi_mu_deg": (20.0, 40.0)})
    assert np.asarray(tr.to_theta(np.array([50.0, 0.0])))[0] == pytest.approx(40.0)
    with pytest.raises(ValueError, match="phi_mu_deg"):
        Transform.for_names(["phi_mu_deg"], {"phi_mu_deg": (20.0, 95.0)})
    with pytest.raises(ValueError, match="not fitted"):
        Transform.for_names(["k_p0"], {"m": (0.1, 1.0)})
    with pytest.raises(ValueError, match="unknown parameter 'kp0'"):
        Transform.for_names(["kp0"])


def test_a_start_on_the_boundary_is_refused_by_name():
    tr = Transform.for_names(["delta_b_mm"])
    with pytest.raises(ValueError, match="delta_b_mm=0"):
        tr.to_z([0.0])


def test_a_value_an_ulp_inside_a_bound_has_a_finite_coordinate():
    """to_z computed log(u / (1 - u)) with u = (v - lo) / (hi - lo), which rounds to 1 an
    ulp below hi for many bounds: a start (or a resumed value) there got z = inf (with a
    RuntimeWarning), and the fit ran at the bound itself, every step from z = inf
    landing on it again."""
    for lo, hi in ((13.8, 50.629), (21.09, 55.18), (0.0, 90.0), (0.7, 0.71)):
        tr = Transform.for_names(["phi_mu_deg"], {"phi_mu_deg": (lo, hi)})
        for v in (np.nextafter(hi, -np.inf), np.nextafter(lo, np.inf)):
            with np.errstate(all="raise"):
                z = tr.to_z([v])
            assert np.all(np.isfinite(z)), (lo, hi, v, z)
            back = float(np.asarray(tr.to_theta(z))[0])
            assert back == pytest.approx(v, rel=1e-15, abs=(hi - lo) * 1e-15)


@pytest.mark.parametrize("xp", [np, jnp])
def test_every_coordinate_maps_strictly_inside_the_bounds(xp):
    """The sigmoid rounds to 0 or 1 from |z| ~ 37 (and exp(z) to 0 beside lo): a fit
    whose optimum lies outside its bounds reached theta = lo exactly, which to_z (and so
    --resume) refuses, and lo + (hi - lo) rounds to 55.180000000000007 for [21.09,
    55.18], past the bound. Every finite z is strictly inside and maps back."""
    bounds = {"phi_mu_deg": (21.09, 55.18), "phi_0_deg": (13.8, 50.629), "k_p0": (1e3, np.inf)}
    tr = Transform.for_names(["phi_mu_deg", "phi_0_deg", "k_p0", "m", "k_n0"], bounds)
    for z in (40.0, -40.0, 700.0, -800.0):
        theta = np.asarray(tr.to_theta(xp.asarray(np.full(5, z))))
        assert np.all((np.asarray(tr.lo) < theta) & (theta < np.asarray(tr.hi))), (z, theta)
        back = tr.to_z(theta)
        assert np.all(np.isfinite(back))
        np.testing.assert_allclose(np.asarray(tr.to_theta(back)), theta, rtol=1e-13)
    # the clamp is an ulp wide: the map is unchanged inside (its derivative too)
    z = tr.to_z([30.0, 20.0, 2e3, 0.5, 1e4])
    np.testing.assert_allclose(np.asarray(tr.to_theta(xp.asarray(z))), [30, 20, 2e3, 0.5, 1e4])
