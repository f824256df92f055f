"""The shared-search interpolation of the objective equals numpy's interp, with gradients."""

import jax
import jax.numpy as jnp
import numpy as np
import pytest

from calibrate.objective import interp_apply, interp_weights


def test_equals_numpy_interp_beyond_the_ends_and_reads_a_flat_run_where_it_starts():
    rng = np.random.default_rng(3)
    xp = np.sort(rng.uniform(0.0, 10.0, 60))
    x = np.concatenate([rng.uniform(-2.0, 12.0, 300), xp, [xp[0], xp[-1]]])
    w = interp_weights(jnp.asarray(x), jnp.asarray(xp))
    for _ in range(3):  # several quantities on one search
        fp = rng.normal(size=xp.size)
        np.testing.assert_allclose(
            np.asarray(interp_apply(w, jnp.asarray(fp))), np.interp(x, xp, fp), rtol=0, atol=1e-14
        )
    # the running maximum of a path that went back (an unloading and reloading, then a
    # last unloading: cycles) has flat runs; a point on one, or beyond the end, is read
    # where the path first reached it (numpy's interp reads the end of the run, and
    # beyond the end the path's last state, after its reversals)
    xp[20:23] = xp[20]
    xp[50:] = xp[50]
    w = interp_weights(jnp.asarray(x), jnp.asarray(xp))
    fp = rng.normal(size=xp.size)
    ours = np.asarray(interp_apply(w, jnp.asarray(fp)))
    expected = np.interp(x, xp, fp)  # (between two runs, from the end of one as numpy)
    on_run = np.isin(x, [xp[20], xp[50]]) | (x > xp[50])
    expected[on_run] = np.where(x[on_run] == xp[20], fp[20], fp[50])
    assert on_run.sum() > 20
    np.testing.assert_allclose(ours, expected, rtol=0, atol=1e-14)
    assert ours[-1] == pytest.approx(fp[50]) and ours[-1] != pytest.approx(fp[-1])


def test_gradients_match_jnp_interp_and_finite_differences():
    rng = np.random.default_rng(4)
    xp = jnp.asarray(np.sort(rng.uniform(0.0, 5.0, 30)))
    x = jnp.asarray(rng.uniform(-0.5, 5.5, 80))
    fp = jnp.asarray(rng.normal(size=30))

    def ours(f, s):
        return jnp.sum(interp_apply(interp_weights(x, s * xp), f) ** 2)

    def theirs(f, s):
        return jnp.sum(jnp.interp(x, s * xp, f) ** 2)

    # (jitted: one compile each, where eager calls dispatched op by op, 4.2 s for the test)
    g1 = jax.jit(jax.grad(ours, argnums=(0, 1)))(fp, 1.0)
    g2 = jax.jit(jax.grad(theirs, argnums=(0, 1)))(fp, 1.0)
    np.testing.assert_allclose(np.asarray(g1[0]), np.asarray(g2[0]), atol=1e-12)
    np.testing.assert_allclose(float(g1[1]), float(g2[1]), rtol=1e-12)
    h = 1e-6
    value = jax.jit(ours)
    fd = (value(fp, 1.0 + h) - value(fp, 1.0 - h)) / (2 * h)
    np.testing.assert_allclose(float(g1[1]), float(fd), rtol=1e-6)


def test_running_max_is_cummax_with_its_derivative():
    from calibrate.objective import running_max

    rng = np.random.default_rng(5)
    x = jnp.asarray(np.cumsum(rng.normal(0.2, 1.0, 120)))  # goes back now and then
    np.testing.assert_array_equal(np.asarray(running_max(x)), np.asarray(jax.lax.cummax(x)))
    v = jnp.asarray(rng.normal(size=120))
    # (jitted, as the objective uses them: cummax's associative scan run op by op took
    # 4.5 s, one compile 1.0 s)
    _, t1 = jax.jit(lambda a, b: jax.jvp(running_max, (a,), (b,)))(x, v)
    _, t2 = jax.jit(lambda a, b: jax.jvp(jax.lax.cummax, (a,), (b,)))(x, v)
    np.testing.assert_allclose(np.asarray(t1), np.asarray(t2), atol=1e-15)


def test_residuals_of_series_of_unequal_lengths_are_each_interpolated_on_its_own_path():
    """Units of one batch (same path length) with different numbers of data points and
    different quantities: the padded, vectorised interpolation gives each series the
    numpy interp of its own test's path."""
    import micromech as mm
    from calibrate.model import BatchedModel, TestSpec
    from calibrate.objective import Objective, Series
    from calibrate.transforms import Transform
    from micromech import scenes

    mat = mm.material("fontainebleau", "intra-j-0.175")
    specs = [
        TestSpec(f"tx{p:g}", scenes.drained_triaxial(p, 3.0, steps=20), 0.5285)
        for p in (100.0, 300.0)
    ]
    names = ("fad0_n", "xi")
    model = BatchedModel(specs, mat, names)
    rng = np.random.default_rng(0)

    def series(test, quantity, n):
        strain = np.sort(rng.uniform(0.05, 2.9, n))
        return Series(test, quantity, strain, rng.normal(0.0, 1.0, n) + 5.0, sigma=0.5)

    ss = [series(0, "q_kPa", 7), series(0, "eps_vol_pct", 12), series(1, "q_kPa", 5)]
    ss.append(series(1, "G_MPa", 3))
    obj = Objective(model, ss, Transform.for_names(names))
    theta = np.array([mm.to_public(mat)[n] for n in names])
    z = obj.transform.to_z(theta)
    r, (_, status, paths) = mm.jit(obj.residuals)(jnp.asarray(z), obj.arrays())
    assert np.all(np.asarray(status) == 0)
    parts = obj.split(np.asarray(r))
    assert [len(p) for p in parts] == [7, 12, 5, 3]
    for s, part in zip(ss, parts, strict=True):
        path = {k: np.asarray(v) for k, v in paths[s.test].items()}
        model_at = np.interp(s.strain_pct, path["eps_axial_pct"], path[s.quantity])
        np.testing.assert_allclose(part, (model_at - s.values) / 0.5, rtol=1e-12, atol=1e-12)


def test_a_single_reading_of_an_extension_test_is_read_on_the_extension_path():
    """Bender G read once in a triaxial extension (strains falling from 0): a series of
    one reading was taken as compression, refused by check_coverage as "the data's axial
    strain increases (-0.024 to -0.024 %)" and interpolated on the path read the wrong
    way; it is now read at its strain on the extension path, as two readings were."""
    import micromech as mm
    from calibrate.model import BatchedModel, TestSpec
    from calibrate.objective import Objective, Series
    from calibrate.transforms import Transform
    from micromech import scenes

    mat = mm.material("fontainebleau", "intra-j-0.175")
    spec = TestSpec("te300", scenes.drained_triaxial(300.0, -0.04, steps=20), 0.5285)
    names = ("fad0_n",)
    model = BatchedModel([spec], mat, names)
    strain = np.linspace(-0.003, -0.036, 8)
    ss = [
        Series(0, "q_kPa", strain, -300.0 - 1e4 * strain, sigma=5.0),
        Series(0, "G_MPa", np.array([-0.024]), np.array([900.0]), sigma=10.0),
    ]
    obj = Objective(model, ss, Transform.for_names(names))
    z = obj.transform.to_z(np.array([mm.to_public(mat)["fad0_n"]]))
    ev = obj.evaluate(z)
    obj.check_coverage(ev)
    path = ev.paths[0]
    assert path["eps_axial_pct"][-1] < -0.039  # (the path goes into extension)
    for s, part in zip(ss, obj.split(ev.r), strict=True):
        model_at = np.interp(-s.strain_pct, -path["eps_axial_pct"], path[s.quantity])
        np.testing.assert_allclose(part, (model_at - s.values) / s.sigma, rtol=1e-10)
    assert 850.0 < np.interp(0.024, -path["eps_axial_pct"], path["G_MPa"]) < 1000.0


def test_the_first_quarter_of_a_strain_cycle_is_read_on_its_first_loading():
    """A cyclic test's model path goes back after its first quarter; the objective reads
    it on its running maximum, flat from the first peak on. The first quarter's last
    reading, at the amplitude, was read at the end of that flat run (the state after the
    cycle, where the reloading returns to the amplitude): at the truth its eps_v
    residual alone made a loss of 2e5, and LM ended at phi_mu 25 deg (truth 33) with a
    residual variance of 275. Data of the model itself now fit it exactly there, and the
    loss rises on both sides of phi_mu."""
    import micromech as mm
    from calibrate.model import BatchedModel, TestSpec
    from calibrate.objective import Objective, Series
    from calibrate.transforms import Transform
    from micromech import scenes

    mat = mm.material("fontainebleau")
    scene = scenes.cyclic_triaxial(100.0, amplitude_pct=0.5, cycles=1, steps=40)
    res = mm.simulate(scene, mat, 0.6, rule="axisym-32")
    assert res.status == 0
    strain = np.asarray(res["eps_axial_pct"])
    top = int(np.argmax(strain))  # the first quarter: 8 steps to 0.5 %
    assert strain[top] == pytest.approx(0.5) and strain[-1] == pytest.approx(0.5)
    names = ("phi_mu_deg",)
    model = BatchedModel([TestSpec("cyc", scene, 0.6)], mat, names)
    ss = [
        Series(0, q, strain[1 : top + 1], np.asarray(res[q])[1 : top + 1])
        for q in ("q_kPa", "eps_vol_pct")
    ]
    obj = Objective(model, ss, Transform.for_names(names))
    assert (
        abs(float(np.asarray(res["eps_vol_pct"])[-1] - ss[1].values[-1])) > 0.1
    )  # (after the cycle)
    loss = [
        0.5 * float(np.sum(obj.evaluate(obj.transform.to_z([phi])).r ** 2))
        for phi in (32.0, 33.0, 34.0)
    ]
    assert loss[1] < 1e-16 and loss[0] > 10.0 and loss[2] > 10.0, loss
