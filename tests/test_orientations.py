"""Orientation rules (micromech/orientations.py, MODEL.md section 3).

A rule is stored as its hemisphere half (the model is even in the contact normal), so
it must integrate every even spherical polynomial: the sphere mean of x^a y^b z^c is
(a-1)!! (b-1)!! (c-1)!! / (a+b+c+1)!! when a, b, c are all even and 0 otherwise.
"""

import math

import numpy as np
import pytest

import micromech as mm
from micromech.orientations import (
    MIN_AZIMUTHS,
    MIN_NODES,
    axisymmetric,
    bazant_oh_74,
    gauss_product,
    get_rule,
    moment_error,
)


def _dfact(n):
    return 1 if n <= 0 else n * _dfact(n - 2)


def sphere_mean(a, b, c):
    """Exact mean of x^a y^b z^c over the unit sphere."""
    if a % 2 or b % 2 or c % 2:
        return 0.0
    return _dfact(a - 1) * _dfact(b - 1) * _dfact(c - 1) / _dfact(a + b + c + 1)


GAUSS_RULES = ["gauss-2x5", "gauss-3x6", "gauss-4x8", "gauss-6x12", "gauss-8x16"]


def monomial_error(rule, degree):
    """Largest |rule mean - sphere mean| over the monomials of one (even) total degree."""
    n, w = np.asarray(rule.normals), np.asarray(rule.weights)
    worst = 0.0
    for a in range(degree + 1):
        for b in range(degree + 1 - a):
            c = degree - a - b
            got = np.sum(w * n[:, 0] ** a * n[:, 1] ** b * n[:, 2] ** c)
            worst = max(worst, abs(got - sphere_mean(a, b, c)))
    return worst


def test_sphere_mean_reference_values():
    # the reference itself: <x^2> = 1/3, <x^4> = 1/5, <x^2 y^2> = 1/15, <x^2 y^2 z^2> = 1/105
    assert sphere_mean(2, 0, 0) == pytest.approx(1 / 3, rel=1e-15)
    assert sphere_mean(4, 0, 0) == pytest.approx(1 / 5, rel=1e-15)
    assert sphere_mean(2, 2, 0) == pytest.approx(1 / 15, rel=1e-15)
    assert sphere_mean(2, 2, 2) == pytest.approx(1 / 105, rel=1e-15)
    assert sphere_mean(1, 1, 0) == 0.0


def test_bazant_oh_74_structure():
    rule = get_rule("bazant-oh-74")
    n, w = np.asarray(rule.normals), np.asarray(rule.weights)
    assert n.shape == (37, 3)  # 74 directions stored as 37 antipodal pairs
    assert not rule.axisymmetric
    np.testing.assert_allclose(np.linalg.norm(n, axis=1), 1.0, atol=1e-12)
    assert np.all(w > 0)
    assert w.sum() == pytest.approx(1.0, abs=1e-14)
    # no two stored normals are the same direction or antipodes
    dots = np.abs(n @ n.T) - np.eye(37)
    assert dots.max() < 1 - 1e-6
    # the table weights (MODEL.md section 3), doubled on the hemisphere
    assert 2 * 0.01072388573030 == pytest.approx(w[np.argmax(np.abs(n[:, 0]))], rel=1e-9)
    assert get_rule("paper-74").normals.shape == (37, 3)


@pytest.mark.parametrize("degree", [0, 2, 4, 6, 8, 10])
def test_bazant_oh_74_exact_to_degree_10(degree):
    assert monomial_error(get_rule("bazant-oh-74"), degree) < 1e-12


def test_bazant_oh_74_degree_claim_is_tight():
    rule = get_rule("bazant-oh-74")
    assert rule.degree == 11
    # degree 12 is not integrated exactly (measured error 6.8e-5)
    assert monomial_error(rule, 12) > 1e-6


@pytest.mark.parametrize(
    "name", ["gauss-2x5", "gauss-3x6", "gauss-4x8", "gauss-6x12", "gauss-8x16"]
)
def test_gauss_product_weights_and_normals(name):
    rule = get_rule(name)
    n, w = np.asarray(rule.normals), np.asarray(rule.weights)
    nt, nphi = (int(x) for x in name.split("-")[1].split("x"))
    assert n.shape == (nt * nphi, 3)
    np.testing.assert_allclose(np.linalg.norm(n, axis=1), 1.0, atol=1e-13)
    assert np.all(w > 0)
    assert w.sum() == pytest.approx(1.0, abs=1e-14)


# gauss_product once stored a quarter sphere (<y z> = 0.214 on gauss-8x16); this checks
# every even monomial up to the claimed degree.


@pytest.mark.parametrize(
    "name", ["gauss-2x5", "gauss-3x6", "gauss-4x8", "gauss-6x12", "gauss-8x16"]
)
def test_gauss_product_exact_to_its_claimed_degree(name):
    rule = get_rule(name)
    errors = {d: monomial_error(rule, d) for d in range(0, rule.degree + 1, 2)}
    assert max(errors.values()) < 1e-12, errors


def test_gauss_product_degree_claim():
    # the degree attribute follows the rule's construction: 2 nt Gauss-Legendre points in z
    # (exact to 4 nt - 1) and n_phi azimuths
    for nt, nphi in [(2, 5), (3, 6), (6, 12), (6, 5), (8, 16)]:
        rule = get_rule(f"gauss-{nt}x{nphi}")
        assert rule.degree <= 4 * nt - 1
        assert rule.name == f"gauss-{nt}x{nphi}"
    assert get_rule("gauss-6").name == "gauss-6x12"  # n_phi defaults to 2 n_theta


@pytest.mark.parametrize("nt", [1, 2, 4, 8, 12])
def test_axisym_rule_integrates_cos_powers(nt):
    # (axisym-1 by its builder: get_rule refuses it, below)
    rule = axisymmetric(nt) if nt < MIN_NODES else get_rule(f"axisym-{nt}")
    c, s = np.asarray(rule.normals).T
    w = np.asarray(rule.weights)
    assert rule.axisymmetric
    assert rule.degree == 4 * nt - 1
    assert np.all(w > 0) and w.sum() == pytest.approx(1.0, abs=1e-14)
    np.testing.assert_allclose(c**2 + s**2, 1.0, atol=1e-14)
    assert np.all(c > 0) and np.all(s > 0)
    # sphere mean of cos^2k(theta) is 1 / (2k + 1); exact for 2k <= 4 nt - 2
    for k in range(0, 2 * nt):
        assert np.sum(w * c ** (2 * k)) == pytest.approx(1 / (2 * k + 1), rel=1e-12, abs=1e-14)
    # and not beyond: cos^(4 nt) is off (visibly so for small rules; the Gauss error
    # of the first inexact power falls below round-off from nt = 8 on)
    if nt <= 4:
        k = 2 * nt
        assert abs(np.sum(w * c ** (2 * k)) - 1 / (2 * k + 1)) > 1e-8


def test_axisym_rule_with_azimuthal_average_reproduces_sphere_moments():
    # the meridian rule plus the closed-form azimuthal mean of cos^2 (1/2) and cos^4 (3/8)
    # gives the 3D moments used by the homogenisation
    rule = get_rule("axisym-12")
    c, s = np.asarray(rule.normals).T
    w = np.asarray(rule.weights)
    # <n1^2 n3^2> with axis 1 the symmetry axis: c^2 s^2 <cos^2 phi>
    assert np.sum(w * c**2 * s**2 / 2) == pytest.approx(1 / 15, rel=1e-13)
    # <n3^4> = s^4 <cos^4 phi>
    assert np.sum(w * s**4 * 3 / 8) == pytest.approx(1 / 5, rel=1e-13)
    # <n2^2 n3^2> = s^4 <cos^2 sin^2> = s^4 / 8
    assert np.sum(w * s**4 / 8) == pytest.approx(1 / 15, rel=1e-13)


@pytest.mark.parametrize(
    "name",
    [
        "lebedev-74", "gauss-ax4", "gauss-", "axisym-x",
        "74x", "gauss-6x12x3", "gauss-6x", "gauss- 6x12", "axisym-+8",
    ],
)  # fmt: skip
def test_unknown_rule_names_raise_naming_the_rule(name):
    with pytest.raises(ValueError) as err:
        get_rule(name)
    msg = str(err.value)
    assert repr(name) in msg
    assert "bazant-oh-74" in msg and "gauss-NxM" in msg and "axisym-N" in msg


def test_the_minimum_rules_are_the_least_that_integrate_the_degree_4_moments():
    """The elastic compliance is a degree-4 moment of the normal and the homogenisation a
    degree-2 one: gauss-NxM integrates both exactly from N = 2 and M = 5, axisym-N (the
    meridian's <cos^2> = 1/3, <cos^4> = 1/5) from N = 2; a smaller one misses them by
    more than 0.05. Every smaller rule is below the minimum, every other size above it."""
    assert (MIN_NODES, MIN_AZIMUTHS) == (2, 5)
    for nt in (1, 2, 3, 8):
        for nphi in (1, 2, 3, 4, 5, 6, 7, 16):
            err = moment_error(gauss_product(nt, nphi))
            assert (err < 1e-12) == (nt >= MIN_NODES and nphi >= MIN_AZIMUTHS), (nt, nphi)
            if err >= 1e-12:
                assert err > 0.05
        assert (moment_error(axisymmetric(nt)) < 1e-12) == (nt >= MIN_NODES)
    assert moment_error(bazant_oh_74()) < 1e-12
    # (the sphere's moments themselves, as the monomial test writes them)
    assert monomial_error(gauss_product(2, 5), 4) < 1e-12
    assert monomial_error(gauss_product(2, 4), 4) > 0.05


@pytest.mark.parametrize(
    ("name", "given"),
    [
        ("gauss-1x1", "N = 1, M = 1"),  # ran a drained triaxial to peak q 13,750 kPa
        ("gauss-2x4", "N = 2, M = 4"),
        ("gauss-2", "N = 2, M = 4"),
        ("gauss-0x4", "N = 0, M = 4"),
        ("gauss-3x0", "N = 3, M = 0"),
        ("gauss-8x3", "N = 8, M = 3"),
        ("axisym-1", "N = 1"),
        ("axisym-0", "N = 0"),
    ],
)
def test_a_rule_too_coarse_for_the_model_is_refused_with_the_minimum(name, given):
    with pytest.raises(ValueError) as err:
        get_rule(name)
    msg = str(err.value)
    assert msg.startswith(f"orientation rule {name!r} is too coarse ({given}): ")
    assert "degree-4 moments" in msg
    assert "gauss-NxM with N >= 2 and M >= 5" in msg and "axisym-N with N >= 2" in msg


# every rule the project names (its defaults, references, docs, benchmarks and tests)
# passes, to round-off
SHIPPED = [
    "bazant-oh-74", "74", "paper-74", "axisym-2", "axisym-4", "axisym-8", "axisym-32",
    "axisym-128", "axisym-512", "axisym-1024", "gauss-2x5", "gauss-3x6", "gauss-4x8",
    "gauss-5x9", "gauss-6", "gauss-6x12", "gauss-7", "gauss-8x8", "gauss-8x16",
    "gauss-12x24", "gauss-12x30", "gauss-12x128", "gauss-16x128", "gauss-24x96",
    "gauss-32x256", "gauss-48x512",
]  # fmt: skip


@pytest.mark.parametrize("name", SHIPPED)
def test_every_rule_the_project_uses_integrates_the_degree_4_moments(name):
    assert moment_error(get_rule(name)) < 1e-12


def test_unknown_rule_rejected_by_config_and_simulate():
    with pytest.raises(ValueError, match="'nope-12'"):
        mm.Config(rule="nope-12")
    scene = mm.scenes.drained_triaxial(100.0, 1.0, steps=4)
    with pytest.raises(ValueError, match="'gauss-7y'"):
        mm.simulate(scene, mm.material(), 0.6, rule="gauss-7y")


def test_axisymmetric_rule_refused_for_general_scene():
    scene = mm.scenes.simple_shear(100.0, 1.0, steps=4)
    with pytest.raises(ValueError, match="axisym-12"):
        mm.config_for(scene, mm.material(), rule="axisym-12")


def test_rules_are_cached_and_immutable_in_use():
    a = get_rule("gauss-4x8")
    b = get_rule("gauss-4x8")
    assert a is b
    assert math.isclose(float(np.sum(a.weights)), 1.0, abs_tol=1e-14)


def test_a_short_name_is_recorded_by_the_full_name_of_the_rule_it_means():
    scene = mm.scenes.drained_triaxial(100.0, 5.0, steps=10)
    assert mm.config_for(scene, mm.material(), rule="gauss-6").rule == "gauss-6x12"
    assert mm.config_for(scene, mm.material(), rule="74").rule == "bazant-oh-74"
