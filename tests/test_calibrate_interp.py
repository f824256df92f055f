"""The shared-search interpolation of the objective equals numpy's interp, with gradients."""

import jax
import jax.numpy as jnp
import numpy as np

from calibrate.objective import interp_apply, interp_weights


def test_equals_numpy_interp_beyond_the_ends_and_on_flat_steps():
    rng = np.random.default_rng(3)
    xp = np.sort(rng.uniform(0.0, 10.0, 60))
    xp[20] = xp[21] = xp[22]  # cummax of a path that went back: a flat run of strain
    x = np.concatenate([rng.uniform(-2.0, 12.0, 300), xp, [xp[0], xp[-1]]])
    w = interp_weights(jnp.asarray(x), jnp.asarray(xp))
    for _ in range(3):  # several quantities on one search
        fp = rng.normal(size=xp.size)
        np.testing.assert_allclose(
            np.asarray(interp_apply(w, jnp.asarray(fp))), np.interp(x, xp, fp), rtol=0, atol=1e-14
        )


def test_gradients_match_jnp_interp_and_finite_differences():
    rng = np.random.default_rng(4)
    xp = jnp.asarray(np.sort(rng.uniform(0.0, 5.0, 30)))
    x = jnp.asarray(rng.uniform(-0.5, 5.5, 80))
    fp = jnp.asarray(rng.normal(size=30))

    def ours(f, s):
        return jnp.sum(interp_apply(interp_weights(x, s * xp), f) ** 2)

    def theirs(f, s):
        return jnp.sum(jnp.interp(x, s * xp, f) ** 2)

    g1 = jax.grad(ours, argnums=(0, 1))(fp, 1.0)
    g2 = jax.grad(theirs, argnums=(0, 1))(fp, 1.0)
    np.testing.assert_allclose(np.asarray(g1[0]), np.asarray(g2[0]), atol=1e-12)
    np.testing.assert_allclose(float(g1[1]), float(g2[1]), rtol=1e-12)
    h = 1e-6
    fd = (ours(fp, 1.0 + h) - ours(fp, 1.0 - h)) / (2 * h)
    np.testing.assert_allclose(float(g1[1]), float(fd), rtol=1e-6)


def test_running_max_is_cummax_with_its_derivative():
    from calibrate.objective import running_max

    rng = np.random.default_rng(5)
    x = jnp.asarray(np.cumsum(rng.normal(0.2, 1.0, 120)))  # goes back now and then
    np.testing.assert_array_equal(np.asarray(running_max(x)), np.asarray(jax.lax.cummax(x)))
    v = jnp.asarray(rng.normal(size=120))
    _, t1 = jax.jvp(running_max, (x,), (v,))
    _, t2 = jax.jvp(jax.lax.cummax, (x,), (v,))
    np.testing.assert_allclose(np.asarray(t1), np.asarray(t2), atol=1e-15)
