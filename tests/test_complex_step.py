"""Complex-step derivatives (micromech.complex_step) against JAX's forward mode: the
contact law and whole simulations, where the two share no differentiation rule. They
must agree to round-off (benchmarks/complex_step_check.py prints the differences: 7e-16
to 3e-15 for the law, 1e-15 to 3e-13 for the simulations); finite differences
(test_gradients.py) can only show 1e-6."""

from dataclasses import replace

import jax
import jax.numpy as jnp
import numpy as np
import pytest

import micromech as mm
from calibrate.model import BatchedModel, TestSpec
from micromech import complex_step, scenes
from micromech import contact as cl
from micromech._safe import abs_value, clip
from micromech.params import FONTAINEBLEAU, GROUT_NAMES, INTRA_J

SAND = FONTAINEBLEAU
GROUT = INTRA_J["intra-j-0.175"]


def test_abs_and_clip_are_jnp_for_real_arrays_and_follow_the_real_branch():
    x = jnp.array([-2.0, -0.0, 0.0, 0.3, 5.0])
    assert abs_value(x).dtype == x.dtype
    np.testing.assert_array_equal(abs_value(x), jnp.abs(x))
    np.testing.assert_array_equal(clip(x, -1.0, 1.0), jnp.clip(x, -1.0, 1.0))
    # d|x|/dx = sign(x) away from 0; d clip / dx = 1 inside the bounds, 0 outside
    _, d_abs = complex_step.jacobian(abs_value, jnp.array([-2.0, 3.0, 0.0]))
    np.testing.assert_array_equal(d_abs, np.diag([-1.0, 1.0, 1.0]))  # at 0: jvp's 1
    np.testing.assert_array_equal(jax.jacfwd(abs_value)(jnp.array([-2.0, 3.0, 0.0])), d_abs)
    v, d_clip = complex_step.jacobian(lambda z: clip(z, -1.0, 1.0), jnp.array([-2.0, 0.5, 4.0]))
    np.testing.assert_array_equal(v, [-1.0, 0.5, 1.0])
    np.testing.assert_array_equal(d_clip, np.diag([0.0, 1.0, 0.0]))


def test_jacobian_is_exact_on_a_known_function():
    def f(z):
        return {"a": jnp.sin(z[0]) * jnp.exp(z[1]), "b": z[0] ** 2.5 / z[1], "n": jnp.int32(3)}

    x = jnp.array([0.7, 1.3])
    value, jac = complex_step.jacobian(f, x)
    assert float(value["a"]) == pytest.approx(np.sin(0.7) * np.exp(1.3), rel=1e-15)
    np.testing.assert_allclose(
        jac["a"], [np.cos(0.7) * np.exp(1.3), np.sin(0.7) * np.exp(1.3)], rtol=1e-15
    )
    np.testing.assert_allclose(jac["b"], [2.5 * 0.7**1.5 / 1.3, -(0.7**2.5) / 1.3**2], rtol=1e-14)
    assert int(value["n"]) == 3 and np.all(np.asarray(jac["n"]) == 0)
    # float32: complex64 and a larger step (1e-20 f' would approach underflow)
    v32, j32 = complex_step.jacobian(f, x.astype(jnp.float32))
    assert j32["a"].dtype == jnp.float32
    np.testing.assert_allclose(j32["a"], jac["a"], rtol=1e-6)
    np.testing.assert_allclose(j32["b"], jac["b"], rtol=1e-6)
    with pytest.raises(ValueError, match="real 1-d"):
        complex_step.jacobian(f, jnp.ones((2, 2)))
    with pytest.raises(ValueError, match="step"):
        complex_step.jacobian(f, x, step=0.0)


@pytest.mark.parametrize(
    ("fun", "x", "kwargs", "fragment"),
    [
        # a function in a real type (as a float64 model, which casts its complex
        # parameters to real) gave a Jacobian of zeros, whatever the derivative
        (lambda z: {"y": jnp.real(z) ** 2, "n": jnp.int32(1)}, [1.0, 2.0], {}, "no complex"),
        (lambda z: z**2, np.zeros(0), {}, "x is empty"),  # (an IndexError)
        (lambda z: z**2, [1.0], dict(step=True), "step=True is not allowed"),  # (a step of 1)
        (lambda z: z**2, [1.0], dict(step="1e-20"), "step='1e-20' is not allowed"),
    ],
    ids=["real-function", "empty-x", "bool-step", "text-step"],
)
def test_jacobian_refuses_what_it_cannot_differentiate(fun, x, kwargs, fragment):
    with pytest.raises(ValueError, match=fragment):
        complex_step.jacobian(fun, jnp.asarray(x, float), **kwargs)
    # (a real leaf beside a complex one is a leaf without x in it: zeros)
    _, jac = complex_step.jacobian(lambda z: (z**2, jnp.real(z)), jnp.asarray([1.0, 2.0]))
    np.testing.assert_array_equal(jac[0], np.diag([2.0, 4.0]))
    np.testing.assert_array_equal(jac[1], np.zeros((2, 2)))


# the contact law as a function of one vector: force (3), slip, rho_max, tan(phi_p) and
# the five grout parameters; outputs every floating field of the Tangent
N3 = jnp.array([0.0, 0.6, 0.8])


def _law(v):
    f, slip, rho_max, tan_p = v[:3], v[3], v[4], v[5]
    grout = GROUT._replace(fad0=v[6], xi=v[7], eta_b=v[8], delta_b=v[9], beta=v[10])
    state = cl.ContactState(slip, jnp.zeros(3, v.dtype), jnp.zeros((), v.dtype), rho_max)
    sand = jax.tree_util.tree_map(lambda a: jnp.asarray(a, v.dtype), SAND)
    tg = cl.tangent(N3.astype(v.dtype), f, state, tan_p, sand, grout)
    return {k: x for k, x in tg._asdict().items() if k not in ("free", "floored")}


# jitted once for the three points (run op by op, the first point took 10 s)
_LAW, _LAW_AD = jax.jit(_law), jax.jit(jax.jacfwd(_law))
_LAW_CS = jax.jit(lambda x: complex_step.jacobian(_law, x))


def _law_point(force, slip, rho_max):
    g = GROUT
    return jnp.array([*force, slip, rho_max, 0.7, g.fad0, g.xi, g.eta_b, g.delta_b, g.beta])


@pytest.mark.parametrize(
    "force, slip, rho_max",
    [
        ((0.002, 0.012, 0.016), 1e-4, 0.0),  # sliding, bonds intact
        ((0.004, 0.012, 0.016), 3e-4, 3.0 * GROUT.delta_b),  # bonds decaying
        ((0.0, 0.012, 0.016), 0.0, 0.0),  # no shear force, no slip
    ],
)
def test_contact_law_derivatives_match_forward_mode(force, slip, rho_max):
    x = _law_point(force, slip, rho_max)
    value, cs = _LAW_CS(x)
    ad = _LAW_AD(x)
    plain = _LAW(x)
    for k in plain:
        np.testing.assert_allclose(value[k], plain[k], rtol=1e-14, atol=0, err_msg=k)
        # (an exact zero of forward mode can read 1e-30 here: the step's O(h^2) error
        # where the function is quadratic, e.g. kappa near Dp = 0; in the units of the
        # law, N and mm, 1e-20 is nothing)
        scale = float(np.max(np.abs(ad[k])))
        np.testing.assert_allclose(cs[k], ad[k], rtol=0, atol=1e-13 * scale + 1e-20, err_msg=k)
    assert float(np.max(np.abs(ad["f_ad"]))) > 0  # the bond parameters do enter


BASE = mm.material("fontainebleau", "intra-j-0.175")
NAMES = (*GROUT_NAMES, "k_n0")  # the five grout parameters and a sand stiffness
KEYS = ("q", "p", "eps_vol", "eps_axial", "G", "bond_ratio")  # the paths compared
CASES = {
    # a drained and an undrained group, axisymmetric rule
    "triaxials": (
        [
            TestSpec("drained", scenes.drained_triaxial(100.0, 3.0, steps=20), 0.5285),
            TestSpec("undrained", scenes.undrained_triaxial(300.0, 3.0, steps=20), 0.5285),
        ],
        None,
    ),
    # a 3D rule (Voigt kinematics, the mirror half and the averaging over the
    # programme's symmetries) and reversals (the reloading flow direction)
    "3d-cyclic": (
        [
            TestSpec(
                "cyclic",
                scenes.cyclic_triaxial(100.0, 0.2, cycles=1, steps=40),
                0.5285,
            )
        ],
        "gauss-4x8",
    ),
}


def simulation_jacobians(case):
    """(theta, the Jacobians by jax.jacfwd and by complex steps, the real and complex
    paths, the statuses) of ``CASES[case]``: one dictionary of paths per test
    (benchmarks/complex_step_check.py prints their differences)."""
    specs, rule = CASES[case]
    model = BatchedModel(specs, BASE, NAMES, rule=rule)
    arrays = jax.tree_util.tree_map(jnp.asarray, model.arrays())
    cmodel = model.astype(jnp.complex128)
    carrays = jax.tree_util.tree_map(jnp.asarray, cmodel.arrays())
    theta = jnp.asarray([mm.to_public(BASE)[n] for n in NAMES])

    def pick(out):
        return [{k: o[k] for k in KEYS if k in o} for o in out]

    def observed(th):
        out = model.observe(th, arrays, adjoint="reverse")  # JAX's rules, unrolled step
        return pick(out), (pick(out), [o["status"][-1] for o in out])

    ad, (plain, status) = mm.jit(jax.jacfwd(observed, has_aux=True))(theta)
    # (the step's looped program: the unrolled one takes twice its compile in complex)
    value, cs = mm.jit(
        lambda th: complex_step.jacobian(
            lambda z: pick(cmodel.observe(z, carrays, unroll=False)), th
        )
    )(theta)
    return theta, ad, cs, plain, value, status


@pytest.mark.parametrize("case", list(CASES))
def test_simulation_jacobian_matches_forward_mode(case):
    """Grouted tests, Heun: the Jacobian of every observable path with respect to the
    grout parameters and k_n0, by jax.jacfwd of the step's unrolled program (so through
    its custom jvp, integrator.step) and by complex steps, which go through no
    differentiation rule. (The forward-mode adjoint of BatchedModel is checked against
    the reverse sweep in test_calibrate_model.py, and the calibration's Jacobian against
    complex steps in test_calibrate_twin.py.)"""
    specs = CASES[case][0]
    theta, ad, cs, plain, value, status = simulation_jacobians(case)
    for i, spec in enumerate(specs):
        assert int(status[i]) == 0
        for k in plain[i]:
            where = f"{spec.name}/{k}"
            np.testing.assert_allclose(value[i][k], plain[i][k], rtol=1e-12, atol=1e-15)
            # (strains measured by the axial strain: an undrained eps_vol is round-off)
            size = float(np.max(np.abs(plain[i]["eps_axial" if "eps" in k else k])))
            for j, name in enumerate(NAMES):
                a, c = np.asarray(ad[i][k])[..., j], np.asarray(cs[i][k])[..., j]
                # 1e-11 of the largest derivative, or a sensitivity theta dy/dtheta of
                # 1e-12 of the path's size (a controlled path's derivatives are round-off
                # in both)
                tol = 1e-11 * float(np.max(np.abs(a))) + 1e-12 * size / float(theta[j])
                np.testing.assert_allclose(c, a, rtol=0, atol=tol, err_msg=f"{where} {name}")
    # the bond parameters move the paths (the comparison is not one of zeros)
    assert float(np.max(np.abs(np.asarray(ad[0]["q"])[..., 0]))) > 0


SCENE_NAMES = ("phi_mu_deg", "k_n0", "fad0_n", "eta_b_mm", "beta")
SCENE_CASES = {
    # one-dimensional compression and unloading (a reversal, bonds intact)
    "oedometer-unload": scenes.oedometer(10.0, 400.0, unload_to_kpa=50.0, steps=40),
    # no confinement: the grout's cohesion carries the sample, and bonds break
    "unconfined": scenes.unconfined(0.5, steps=30),
}


def scene_jacobians(case):
    """(theta, the Jacobians by jax.jacfwd and by complex steps, the real and complex
    paths, the status) of ``SCENE_CASES[case]`` through micromech.make_simulator."""
    scene = SCENE_CASES[case]
    cfg = mm.config_for(scene, BASE, bonded=True, rule="axisym-32")  # (not unconfined's 128)
    sim = mm.make_simulator(scene, cfg)
    # (the step's looped program in complex: the unrolled one takes twice its compile)
    csim = mm.make_simulator(scene, replace(cfg, unroll=False), dtype=jnp.complex128)
    theta = jnp.asarray([mm.to_public(BASE)[n] for n in SCENE_NAMES])

    def observed(th, simulator):
        out = simulator(mm.with_public(BASE, dict(zip(SCENE_NAMES, th, strict=True))), 0.5285)
        return {k: out[k] for k in KEYS}, out["status"][-1]

    def with_aux(th):  # (one simulation traced, its observables also as the aux)
        out = observed(th, sim)
        return out[0], out

    ad, (plain, status) = mm.jit(jax.jacfwd(with_aux, has_aux=True))(theta)
    value, cs = mm.jit(lambda th: complex_step.jacobian(lambda z: observed(z, csim)[0], th))(theta)
    return theta, ad, cs, plain, value, status


@pytest.mark.parametrize("case", list(SCENE_CASES))
def test_scene_jacobian_matches_forward_mode(case):
    """Through micromech.make_simulator (the path of mm.simulate and the fuzzing), on
    scenes other than triaxials: jax.jacfwd against complex steps, for a sand friction
    angle, a stiffness and three grout parameters."""
    theta, ad, cs, plain, value, status = scene_jacobians(case)
    assert int(status) == 0
    for k in KEYS:
        np.testing.assert_allclose(value[k], plain[k], rtol=1e-12, atol=1e-15, err_msg=k)
        size = float(np.max(np.abs(plain["eps_axial" if "eps" in k else k])))
        for j, name in enumerate(SCENE_NAMES):
            a, c = np.asarray(ad[k])[..., j], np.asarray(cs[k])[..., j]
            tol = 1e-11 * float(np.max(np.abs(a))) + 1e-12 * size / float(theta[j])
            np.testing.assert_allclose(c, a, rtol=0, atol=tol, err_msg=f"{case}/{k} {name}")
    assert float(np.max(np.abs(np.asarray(ad["eps_vol"])))) > 0
