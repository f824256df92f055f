"""BatchedModel's derivatives: the forward-mode adjoint against JAX's reverse sweep."""

import jax
import jax.numpy as jnp
import numpy as np
import pytest

import micromech as mm
from calibrate.model import FORWARD_ADJOINT_MAX, BatchedModel, TestSpec
from micromech import scenes
from micromech.params import GROUT_NAMES

BASE = mm.material("fontainebleau", "intra-j-0.175")
SPECS = [
    TestSpec(f"tx{p:g}", scenes.drained_triaxial(p, 3.0, steps=20), 0.5285) for p in (100.0, 300.0)
]
NAMES = tuple(GROUT_NAMES)


def _model(adjoint):
    model = BatchedModel(SPECS, BASE, NAMES, adjoint=adjoint)
    return model, jax.tree_util.tree_map(jnp.asarray, model.arrays())


def _misfit(model):
    def misfit(theta, arrays):
        out = model.observe(theta, arrays)
        return sum(jnp.sum((o["q"] / 1e-1) ** 2) + jnp.sum(o["G"] / 1e2) for o in out)

    return misfit


THETA = jnp.asarray([mm.to_public(BASE)[n] for n in NAMES])


def test_the_forward_adjoint_gives_the_gradients_of_the_reverse_sweep():
    """jax.grad through both adjoints at two points, against each other and against
    central differences; the tangent of an array (the initial stress, which takes the
    plain jvp). (Second order and vmap of grad also agree, jax.hessian against
    jacfwd(jacfwd) to 4e-14, but each compile is long: not in the suite.)"""
    fwd, a_f = _model("forward")
    rev, a_r = _model("reverse")
    m_f, m_r = _misfit(fwd), _misfit(rev)
    # value and gradient from one program each (the suite compiles four, not six)
    vg_f, vg_r = mm.jit(jax.value_and_grad(m_f)), mm.jit(jax.value_and_grad(m_r))
    for theta in (THETA, 1.1 * THETA):
        (v_f, g_f), (v_r, g_r) = vg_f(theta, a_f), vg_r(theta, a_r)
        np.testing.assert_allclose(g_f, g_r, rtol=1e-12)
        # two compiled programs of one computation: the same value to round-off
        assert float(v_f) == pytest.approx(float(v_r), rel=1e-13)
    g = np.asarray(vg_f(THETA, a_f)[1])
    for i in (0, 1, 4):  # f_ad0, xi, beta: the well-constrained ones
        h = 1e-5 * float(THETA[i])
        e = jnp.zeros_like(THETA).at[i].set(h)
        up, down = float(vg_f(THETA + e, a_f)[0]), float(vg_f(THETA - e, a_f)[0])
        fd = (up - down) / (2 * h)
        assert abs(g[i] - fd) <= 1e-5 * abs(fd), (NAMES[i], g[i], fd)

    def sigma0_jvp(misfit, arrays):
        def f(sigma0):
            group = (sigma0, *arrays["groups"][0][1:])
            return misfit(THETA, {"material": arrays["material"], "groups": [group]})

        s0 = arrays["groups"][0][0]
        return mm.jit(lambda: jax.jvp(f, (s0,), (jnp.ones_like(s0),)))()

    (v_f, t_f), (v_r, t_r) = sigma0_jvp(m_f, a_f), sigma0_jvp(m_r, a_r)
    assert float(v_f) == pytest.approx(float(v_r), rel=1e-13) and abs(float(t_r)) > 0
    np.testing.assert_allclose(t_f, t_r, rtol=1e-12)


def test_the_reverse_pass_of_the_forward_adjoint_has_no_reverse_scan():
    """The point of the forward adjoint: jax.grad transposes a product, not the scan."""

    def reverse_scans(adjoint):
        model, arrays = _model(adjoint)
        text = str(jax.make_jaxpr(jax.grad(_misfit(model)))(THETA, arrays))
        return text.count("reverse=True")

    assert reverse_scans("reverse") >= 1
    assert reverse_scans("forward") == 0


def test_auto_adjoint_is_forward_for_few_parameters_and_a_bad_name_is_refused():
    assert BatchedModel(SPECS, BASE, NAMES).adjoint == "forward"
    many = NAMES + ("k_n0", "k_t0", "k_p0", "phi_mu_deg")
    assert len(many) > FORWARD_ADJOINT_MAX
    assert BatchedModel(SPECS, BASE, many).adjoint == "reverse"
    with pytest.raises(ValueError, match="adjoint='sideways' is not allowed; allowed: auto"):
        BatchedModel(SPECS, BASE, NAMES, adjoint="sideways")
    with pytest.raises(ValueError, match="adjoint='auto' is not allowed; allowed: forward"):
        BatchedModel(SPECS, BASE, NAMES).observe(THETA, adjoint="auto")


@pytest.mark.parametrize("e0", [0.1, 1.7, float("nan")])
def test_a_test_whose_void_ratio_the_model_cannot_take_is_refused(e0):
    """As simulate's check: e0 within [0.16, 1.66) (the packing relation's 12 contacts a
    grain down to none), naming the test (the model used to accept it)."""
    bad = [SPECS[0], TestSpec("loose", SPECS[1].scene, e0)]
    with pytest.raises(ValueError, match=r"test 'loose': e0=.* is not allowed"):
        BatchedModel(bad, BASE, NAMES)


def test_a_complex_dtype_is_taken_as_astype_takes_it():
    """BatchedModel(..., dtype=jnp.complex128), the complex-step model of
    micromech.complex_step's docs and of the dtype parameter, was refused as "not a
    floating type"; it computes what astype(jnp.complex128) computes, and its real part
    is the real model's."""
    specs = [TestSpec("tx", scenes.drained_triaxial(100.0, 1.0, steps=5), 0.5285)]
    model = BatchedModel(specs, BASE, ["xi"], rule="axisym-4", dtype=jnp.complex128)
    real = BatchedModel(specs, BASE, ["xi"], rule="axisym-4")
    assert model.dtype == jnp.complex128
    # (the same program as astype's: one key, the same arrays; jitted, each observe is
    # one compile, where eager calls compiled op by op, 38 s for the test)
    as_complex = real.astype(jnp.complex128)
    assert model.static_key() == as_complex.static_key()
    for a, b in zip(
        jax.tree_util.tree_leaves(model.arrays()),
        jax.tree_util.tree_leaves(as_complex.arrays()),
        strict=True,
    ):
        assert a.dtype == b.dtype and np.array_equal(a, b)
    theta = jnp.asarray([20.0])
    q = mm.jit(lambda t: model.observe(t)[0]["q"])(theta)
    assert q.dtype == jnp.complex128
    q_real = mm.jit(lambda t: real.observe(t)[0]["q"])(theta)
    np.testing.assert_allclose(q.real, q_real, rtol=1e-12)
    assert float(jnp.max(q.real)) > 0.01  # (a loaded test, not zeros)
    with pytest.raises(ValueError, match="it must be a floating type"):
        BatchedModel(specs, BASE, ["xi"], dtype=jnp.int32)


def test_astype_refuses_what_the_constructor_refuses():
    """BatchedModel.astype took any dtype: an integer one died in the scan, and float64
    or complex128 with JAX's 64-bit types off computed in 32 bits without a word, where
    BatchedModel(..., dtype=...) refuses both (session 22)."""
    specs = [TestSpec("tx", scenes.drained_triaxial(100.0, 1.0, steps=5), 0.5285)]
    model = BatchedModel(specs, BASE, ["xi"], rule="axisym-4")
    with pytest.raises(ValueError, match="dtype=<class 'jax.numpy.int32'> is not allowed; it"):
        model.astype(jnp.int32)
    with jax.enable_x64(False):
        for dtype, narrow in ((jnp.float64, "float32"), (jnp.complex128, "complex64")):
            with pytest.raises(
                ValueError, match=f"64-bit types are off: it would compute in {narrow}"
            ):
                model.astype(dtype)
    assert model.astype(jnp.complex128).dtype == jnp.complex128  # (64-bit types on here)
    assert model.astype(jnp.float32).dtype == jnp.float32
