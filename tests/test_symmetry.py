"""Symmetries of programmes and rules, the symmetric path they keep (D10), and the
reduced rules they allow (a mirror half, one orientation of each orbit)."""

import dataclasses
import importlib

import numpy as np
import pytest

import micromech as mm
from micromech import integrator as itg
from micromech import scenes, symmetry
from micromech.scenes import Row, Scene, Segment

SIM = importlib.import_module("micromech.simulate")
CLEAN = mm.material("fontainebleau", "clean")
GROUTED = mm.material("fontainebleau", "intra-j-0.175")
E_DENSE = mm.void_ratio_from_density_index(0.9)
E_GROUTED = mm.void_ratio_from_density_index(0.95)
PAIRS = ((0, 0), (1, 1), (2, 2), (1, 2), (0, 2), (0, 1))


def _tensor(v):
    t = np.zeros((3, 3))
    for x, (a, b) in zip(v, PAIRS, strict=True):
        t[a, b] = t[b, a] = x
    return t


@pytest.mark.parametrize("name", list(symmetry.AXIS_MAPS))
def test_voigt_map_is_the_map_of_the_stress_tensor(name):
    rng = np.random.default_rng(1)
    x = rng.normal(size=6)
    perm, signs = symmetry.voigt_map(name)
    Q = symmetry.AXIS_MAPS[name]
    image = Q @ _tensor(x) @ Q.T
    np.testing.assert_allclose(_tensor(np.asarray(signs) * x[list(perm)]), image, atol=1e-15)


CUBIC = ("mirror-3", "swap-12", "swap-13", "swap-23")


def test_groups_are_closed_and_averaging_projects_onto_the_invariants():
    assert len(symmetry.group(("mirror-3",))) == 2
    assert len(symmetry.group(("mirror-3", "swap-12"))) == 4
    assert len(symmetry.group(("swap-12", "swap-23"))) == 6  # the permutations of 3 axes
    assert len(symmetry.group(("mirror-3", "swap-23"))) == 8  # the square's symmetries
    assert len(symmetry.group(CUBIC)) == 48  # the cube's symmetries
    rng = np.random.default_rng(2)
    for names in (("mirror-3", "swap-12"), ("swap-12", "swap-23"), ("mirror-3", "swap-23"), CUBIC):
        x, m = rng.normal(size=6), rng.normal(size=(6, 6))
        ax, am = np.asarray(symmetry.average(x, names)), np.asarray(symmetry.average(m, names))
        # the mean of the images, summed one by one
        images = [(np.asarray(g), list(p)) for p, g in symmetry.group(names)]
        np.testing.assert_allclose(ax, np.mean([s * x[p] for s, p in images], 0), atol=1e-15)
        mean = np.mean([np.outer(s, s) * m[p][:, p] for s, p in images], 0)
        np.testing.assert_allclose(am, mean, atol=1e-15)
        np.testing.assert_allclose(symmetry.average(ax, names), ax, atol=1e-15)
        np.testing.assert_allclose(symmetry.average(am, names), am, atol=1e-15)
        for perm, signs in symmetry.group(names):
            # the average is invariant under every element, exactly (each orbit's mean
            # is computed once), so round-off cannot break a symmetric path
            s, p = np.asarray(signs), list(perm)
            assert np.array_equal(s * ax[p], ax)
            assert np.array_equal(np.outer(s, s) * am[p][:, p], am)
        # and a part that is already invariant is kept
        np.testing.assert_allclose(symmetry.average(x - ax, names), 0.0, atol=1e-14)
    assert symmetry.average(m, ()) is m


@pytest.mark.parametrize(
    "names, dim",
    [((), 6), (("mirror-3",), 4), (("mirror-3", "swap-12"), 3), (("mirror-3", "swap-23"), 2)],
)
def test_the_invariant_basis_spans_what_averaging_keeps(names, dim):
    """symmetry.invariant_basis, the subspace D13's check is made on: orthonormal, every
    vector of it unchanged by the group, and every average in it."""
    B = symmetry.invariant_basis(names)
    assert B.shape == (6, dim)
    np.testing.assert_allclose(B.T @ B, np.eye(dim), atol=1e-14)
    for perm, signs in symmetry.group(names):
        np.testing.assert_allclose(np.asarray(signs)[:, None] * B[list(perm)], B, atol=1e-14)
    x = np.random.default_rng(3).normal(size=6)
    ax = np.asarray(symmetry.average(x, names))
    np.testing.assert_allclose(B @ (B.T @ ax), ax, atol=1e-14)  # (the average is in it)
    np.testing.assert_allclose(B @ (B.T @ x), ax, atol=1e-14)  # (and is its projection)


def test_the_symmetries_of_programmes():
    assert set(scenes.simple_shear().symmetries) == {"mirror-3", "swap-12"}
    # from a K0 start, or with the normal stress held (row 22 a stress, row 11 a strain),
    # axes 1 and 2 differ
    assert "swap-12" not in scenes.simple_shear(k0=0.5).symmetries
    assert "swap-12" not in scenes.simple_shear(constant_volume=False).symmetries
    for sc in (scenes.drained_triaxial(100.0, 20.0), scenes.cyclic_triaxial(100.0)):
        assert set(sc.symmetries) == {"mirror-3", "swap-23"}  # axis 1 is the axial one
    shear = scenes.simple_shear(steps=10)
    tilted = Scene("mixed", False, (0.1, 0.1, 0.1, 0.0, 0.01, 0.0), shear.segments)
    assert tilted.symmetries == ()
    rows = tuple(Row(f"eps_{c}", 0.0) for c in ("11", "22", "33", "23", "13")) + (
        Row("eps_12", 0.01, True),
    )
    # the same shear with eps_13 held instead of sig_13: still mirror-symmetric
    assert "mirror-3" in Scene("mixed", False, shear.sigma0, (Segment(rows, 10),)).symmetries


def test_the_symmetries_of_rules():
    assert symmetry.rule_closed("gauss-16x128", "swap-12")  # azimuths a multiple of 4
    assert not symmetry.rule_closed("gauss-12x30", "swap-12")
    assert not symmetry.rule_closed("gauss-16x128", "swap-23")  # polar axis x3
    assert all(symmetry.rule_closed("bazant-oh-74", n) for n in symmetry.AXIS_MAPS)
    assert not symmetry.rule_closed("axisym-32", "mirror-3")
    cfg = mm.config_for(scenes.simple_shear(), CLEAN, rule="gauss-16x128")
    assert cfg.mirror and cfg.symmetric == ("swap-12",) and cfg.reduce
    assert itg.n_orientations(cfg) == 2048 // 4  # one orientation of each orbit of 4
    assert mm.config_for(scenes.simple_shear(), CLEAN, rule="gauss-12x30").symmetric == ()
    hist = mm.config_for(scenes.simple_shear(), CLEAN, rule="gauss-16x128", history=True)
    assert not hist.mirror and hist.symmetric == ("mirror-3", "swap-12") and not hist.reduce
    with pytest.raises(ValueError, match="reduce=True needs the maps"):
        itg.Config(rule="gauss-16x128", reduce=True)
    with pytest.raises(ValueError, match="closed under swap-12"):
        itg.Config(rule="gauss-12x30", symmetric=("swap-12",))
    with pytest.raises(ValueError, match="unknown symmetry 'swap-99'"):
        itg.Config(rule="gauss-16x128", symmetric=("swap-99",))


def test_simple_shear_keeps_its_symmetric_path_through_the_bifurcation():
    """Constant-volume simple shear of dense sand from an isotropic start: sigma_11 =
    sigma_22 all along (swap-12). Near 1.2-1.6 % shear strain the homogenised response
    bifurcates (docs/stability.md D10): without the averaging, round-off of the rule's
    normals grows into a split of sigma_22 (0.57 % at 800 steps before session 11, 0.18 %
    after it: the size depends on the round-off that seeds it; 1e-5 at 400 steps); with
    it, the split stays round-off and the path converges in the steps (400 -> 800 moves
    sigma_22 by 0.038 % of itself, the same before and after)."""
    mat, e0, rule = CLEAN, E_DENSE, "gauss-8x32"
    runs = {}
    for n in (400, 800):
        sc = scenes.simple_shear(steps=n)
        cfg = mm.config_for(sc, mat, rule=rule)
        assert cfg.symmetric == ("swap-12",) and cfg.reduce
        for sym in (True, False):
            c = cfg if sym else dataclasses.replace(cfg, symmetric=(), reduce=False)
            r = SIM._simulate(sc, mat, e0, c, "heun", False, None)
            assert r.status == 0
            runs[n, sym] = r
    split = {
        k: np.max(np.abs(r["sigma_11_kPa"] - r["sigma_22_kPa"]) / r["sigma_22_kPa"])
        for k, r in runs.items()
    }
    assert split[800, False] > 1e-4  # the other branch: round-off grown by 1e10
    assert split[400, True] < 1e-11 and split[800, True] < 1e-11
    # on the symmetric path the steps converge: 400 -> 800 moves sigma_22 by less than
    # 0.1 % of itself (a fixed bound: the split above, which
    # this was once compared with, is round-off grown, not a property of the model)
    s22_400, s22_800 = runs[400, True]["sigma_22_kPa"], runs[800, True]["sigma_22_kPa"]
    assert len(s22_800) == 2 * len(s22_400) - 1  # frame j of 400 is frame 2j of 800
    moved = np.max(np.abs(s22_800[::2] - s22_400) / s22_400)
    assert moved < 1e-3


def test_a_configuration_is_refused_for_a_scene_without_its_symmetries():
    """A configuration built for simple shear (mirror half, swap-12 orbits) would run
    another programme on the symmetric part of its path, silently: refused, naming the
    map; one without symmetries serves any scene (the fuzzer's shared programs)."""
    shear = scenes.simple_shear(steps=10)
    cfg = mm.config_for(shear, CLEAN, rule="gauss-6x12")
    k0 = scenes.simple_shear(k0=0.5, steps=10)  # axes 1 and 2 differ from the start
    with pytest.raises(ValueError, match="averages over swap-12.*'simple-shear'"):
        mm.make_simulator(k0, cfg)
    tilted = Scene("mixed", False, (0.1, 0.1, 0.1, 0.0, 0.01, 0.0), shear.segments)
    with pytest.raises(ValueError, match="averages over mirror-3, swap-12"):
        mm.make_simulator(tilted, cfg)
    plain = dataclasses.replace(cfg, mirror=False, symmetric=(), reduce=False)
    out = mm.make_simulator(tilted, plain)(CLEAN, E_DENSE)
    assert np.all(np.isfinite(np.asarray(out["q"])))


# ---------------------------------------------------------------------- mirror symmetry


@pytest.mark.parametrize(
    "scene,mat,e0,rule,rtol",
    [
        (scenes.simple_shear(steps=60), CLEAN, E_DENSE, "gauss-6x12", 1e-9),
        (scenes.simple_shear(constant_volume=False, steps=60), CLEAN, E_DENSE, "gauss-6x12", 1e-9),
        (scenes.simple_shear(steps=60), GROUTED, E_GROUTED, "gauss-8x16", 1e-9),
        (scenes.drained_triaxial(100.0, 10.0, steps=40), GROUTED, E_GROUTED, "bazant-oh-74", 1e-9),
    ],
    ids=["shear-clean", "shear-constant-stress", "shear-grouted", "triaxial-74"],
)
def test_mirror_half_of_the_rule_is_the_whole_rule(scene, mat, e0, rule, rtol):
    """A programme unchanged by the reflection x3 -> -x3 (Scene.mirror_symmetric) runs on
    one orientation of each mirror pair (Config.mirror, the default there), and, where a
    swap of axes leaves it unchanged too (Scene.symmetries: simple shear at constant
    volume, swap-12; a triaxial, swap-23), on one orientation of each orbit of those
    maps (Config.reduce): the same path as the whole rule, to rounding, for a half, a
    quarter or less of the orientations."""
    cfg = mm.config_for(scene, mat, rule=rule)
    assert cfg.mirror and scene.mirror_symmetric
    mirror_only = dataclasses.replace(cfg, reduce=False)
    whole = dataclasses.replace(cfg, mirror=False, reduce=False)
    n_part, n_half, n_whole = (itg.n_orientations(c) for c in (cfg, mirror_only, whole))
    assert n_half < 0.7 * n_whole
    if cfg.reduce:
        assert n_part < 0.7 * n_half
    b = SIM._simulate(scene, mat, e0, whole, "heun", False, None)
    for part in (cfg, mirror_only) if cfg.reduce else (cfg,):
        a = SIM._simulate(scene, mat, e0, part, "heun", False, None)
        assert a.status == b.status
        for col in ("q_kPa", "p_kPa", "sigma_axial_kPa", "eps_axial_pct", "G_MPa", "w_plastic_kPa"):
            scale = np.max(np.abs(b[col]))
            # (+ 1e-12: columns held at zero, eps_axial of simple shear, are round-off)
            np.testing.assert_allclose(
                a[col], b[col], rtol=0, atol=rtol * scale + 1e-12, err_msg=col
            )


def test_mirror_needs_a_symmetric_programme_and_rule():
    shear = scenes.simple_shear(steps=20)
    tilted = Scene(
        "mixed", False, (0.1, 0.1, 0.1, 0.0, 0.01, 0.0), shear.segments
    )  # a shear stress in 13 at the start
    assert not tilted.mirror_symmetric
    assert not mm.config_for(tilted, CLEAN).mirror
    assert not mm.config_for(shear, CLEAN, history=True).mirror  # histories: every orientation
    with pytest.raises(ValueError, match="closed under the reflection"):
        itg.Config(rule="gauss-5x9", mirror=True)  # an odd number of azimuths
