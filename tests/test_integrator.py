"""Numerics of the integrator (micromech/integrator.py, simulate.py): convergence with
step size, vmap, compile caching, reversals (the gradients against finite differences
are in test_gradients.py, the mirror and orbit reductions in test_symmetry.py).

The convergence study runs the model's own step function (``integrator.step``) in a
``lax.scan`` over chunks of CHUNK steps, so that every step count reuses one compile per
scheme; ``test_chunked_driver_is_the_simulator`` checks that this is the same
computation as ``simulate``. docs/numerics.md states the measured numbers and how to
reproduce them.
"""

import dataclasses
import sys

import jax
import jax.numpy as jnp
import numpy as np
import pytest

import micromech as mm
from micromech import integrator as itg
from micromech import scenes
from micromech.orientations import get_rule
from micromech.scenes import build_controls, sigma0_reduced

SIM = sys.modules["micromech.simulate"]  # the package attribute is the function
CLEAN = mm.material()
GROUTED = mm.material("fontainebleau", "intra-j-0.175")
E_DENSE = mm.void_ratio_from_density_index(0.9)  # 0.547
E_LOOSE = 0.89
E_GROUTED = mm.void_ratio_from_density_index(0.95)  # 0.5285

# ---------------------------------------------------------------------- chunked driver

CHUNK = 25


def _chunk_runner(cfg):
    geo = itg.geometry(get_rule(cfg.rule), cfg.kinematics, jnp.float64)

    def run(y, rows, e0, mat):
        def body(y, row):
            new, _ = itg.step(y, row, e0, mat, geo, cfg)
            return new, (new.sigma, new.eps, new.status)

        return jax.lax.scan(body, y, rows)

    return mm.jit(run)


_RUNNERS = {}


def drive(scene, mat, e0, scheme="heun"):
    """Axisymmetric run of ``scene`` with the integrator's step, CHUNK steps per call.
    Returns q, eps_axial, eps_vol (model units) and status, initial state included."""
    cfg = mm.config_for(scene, mat, scheme=scheme)
    if cfg not in _RUNNERS:
        _RUNNERS[cfg] = _chunk_runner(cfg)
    run = _RUNNERS[cfg]
    kin = cfg.kinematics
    ctrl = [np.asarray(c) for c in build_controls(scene, kin)]
    n = ctrl[0].shape[0]
    assert n % CHUNK == 0
    y = itg.initial_state(jnp.asarray(sigma0_reduced(scene, kin)), e0, mat, cfg)
    sig, eps, status = [np.asarray(y.sigma)[None]], [np.asarray(y.eps)[None]], [[0]]
    for i in range(0, n, CHUNK):
        rows = tuple(jnp.asarray(c[i : i + CHUNK]) for c in ctrl)
        y, (s, e, st) = run(y, rows, jnp.asarray(e0), mat)
        sig.append(np.asarray(s))
        eps.append(np.asarray(e))
        status.append(np.asarray(st))
    s, e = np.concatenate(sig), np.concatenate(eps)
    return {
        "q": s[:, 0] - s[:, 1],
        "ea": e[:, 0],
        "ev": e[:, 0] + 2 * e[:, 1],
        "status": np.concatenate(status),
    }


def test_chunked_driver_is_the_simulator():
    scene = scenes.drained_triaxial(100.0, 20.0)
    res = mm.simulate(scene, CLEAN, E_DENSE)
    run = drive(scene, CLEAN, E_DENSE)
    np.testing.assert_allclose(run["q"] * 1000, res["q_kPa"], rtol=1e-12, atol=1e-10)
    np.testing.assert_allclose(run["ev"] * 100, res["eps_vol_pct"], rtol=1e-12, atol=1e-12)
    np.testing.assert_allclose(run["ea"] * 100, res["eps_axial_pct"], rtol=1e-12, atol=1e-12)


# ---------------------------------------------------------------------- convergence

STEP_COUNTS = (25, 50, 100, 200, 400)
REFERENCE_STEPS = 3200
GRID = 0.20 * (np.arange(1, 26) / 25) ** 2  # the 25-step nodes: a common strain grid


def path_errors(run, ref):
    """(max |q - q_ref| / max q_ref, max |eps_v - eps_v_ref|) on GRID (strain fraction)."""
    q = np.interp(GRID, run["ea"], run["q"])
    q_ref = np.interp(GRID, ref["ea"], ref["q"])
    ev = np.interp(GRID, run["ea"], run["ev"])
    ev_ref = np.interp(GRID, ref["ea"], ref["ev"])
    return np.max(np.abs(q - q_ref)) / np.max(q_ref), np.max(np.abs(ev - ev_ref))


def observed_order(steps, errors):
    """Least-squares slope of -log(error) against log(steps)."""
    return -np.polyfit(np.log(steps), np.log(errors), 1)[0]


@pytest.fixture(scope="module")
def convergence():
    scene = scenes.drained_triaxial(100.0, 20.0)
    ref = drive(scene.with_steps(REFERENCE_STEPS), CLEAN, E_DENSE, "heun")
    half = drive(scene.with_steps(REFERENCE_STEPS // 2), CLEAN, E_DENSE, "heun")
    out = {"reference": ref, "reference_error": path_errors(half, ref)}
    for scheme in ("euler", "heun"):
        for n in STEP_COUNTS:
            run = drive(scene.with_steps(n), CLEAN, E_DENSE, scheme)
            assert np.all(run["status"] == 0)
            assert np.all(np.diff(run["ea"]) > 0)
            out[scheme, n] = path_errors(run, ref)
    return out


# Measured (docs/numerics.md section 1, its script rerun in session 23), max errors for
# 25, 50, 100, 200, 400 steps against 3200:
#   heun  q 4.0e-2 2.4e-4 8.8e-4 3.3e-4 9.9e-5, eps_v 7.0e-3 9.9e-5 3.2e-5 9.0e-6 2.4e-6;
#   euler q 8.6e-2 1.3e-2 4.5e-3 3.4e-3 2.0e-3, eps_v 4.7e-3 3.7e-4 1.9e-4 1.1e-4 5.6e-5.
# The q error sits in the hardening before the peak (0.1 - 0.5 % strain), where
# contacts join the loading set; below 100 steps it changes sign along the path (Heun's
# 50-step error is smaller than its 100-step error by cancellation), so the orders are
# fitted over 100 - 400 steps, the asymptotic range: Heun q 1.58, eps_v 1.87; Euler q
# 0.59 (its error decreases by a factor 0.75 then 0.59 per doubling, approaching first
# order slowly), eps_v 0.89.
FIT_FROM = 2  # STEP_COUNTS[2] = 100
MIN_ORDER = {("heun", 0): 1.3, ("heun", 1): 1.8, ("euler", 0): 0.55, ("euler", 1): 0.8}


@pytest.mark.parametrize("scheme", ["euler", "heun"])
@pytest.mark.parametrize("which", [0, 1], ids=["q", "eps_v"])
def test_convergence_with_step_size(convergence, scheme, which):
    errors = np.array([convergence[scheme, n][which] for n in STEP_COUNTS])
    assert errors[1] < 0.2 * errors[0], errors  # 25 steps is far coarser than 50
    assert np.all(np.diff(errors[FIT_FROM:]) < 0), errors  # every doubling helps
    order = observed_order(STEP_COUNTS[FIT_FROM:], errors[FIT_FROM:])
    assert order >= MIN_ORDER[scheme, which], (order, errors)
    # the reference is converged well beyond the finest run
    assert convergence["reference_error"][which] < 0.5 * errors[-1]


def test_heun_at_default_steps_is_accurate(convergence):
    q_err, ev_err = convergence["heun", 200]
    assert q_err < 1e-3  # 0.1 % of the peak deviator (measured 3.3e-4)
    assert ev_err < 1e-4  # 0.01 % volumetric strain (measured 9.0e-6)


# Both Heun stages aim at the control increment r fixed at the start of the step (with r
# re-evaluated at the predicted state, every step did about half its share: a triaxial
# to 20 % ended at 19.84 % with 200 steps, and the scheme was first order).
def test_heun_reaches_the_control_targets():
    res = mm.simulate(scenes.drained_triaxial(100.0, 20.0), CLEAN, E_DENSE)
    assert res["eps_axial_pct"][-1] == pytest.approx(20.0, rel=1e-9)
    iso = mm.simulate(scenes.isotropic(100.0, 400.0, steps=200), CLEAN, E_DENSE)
    assert iso["p_kPa"][-1] == pytest.approx(400.0, rel=1e-9)


def test_euler_reaches_the_control_targets():
    run = drive(scenes.drained_triaxial(100.0, 20.0), CLEAN, E_DENSE, scheme="euler")
    assert run["ea"][-1] == pytest.approx(0.2, rel=1e-9)


def _peak_change(a, b):
    return abs(b.max() / a.max() - 1)


@pytest.mark.parametrize("e0", [E_DENSE, E_LOOSE], ids=["dense", "loose"])
def test_peak_q_settled_at_default_steps_clean(e0):
    scene = scenes.drained_triaxial(100.0, 20.0)
    n = scenes.DEFAULT_STEPS["drained-triaxial"]
    a = drive(scene.with_steps(n), CLEAN, e0)
    b = drive(scene.with_steps(2 * n), CLEAN, e0)
    assert _peak_change(a["q"], b["q"]) < 0.005


# measured change of the peak from the default to twice its steps (docs/numerics.md):
# dense 2.3e-4, loose 5.1e-5 (50 -> 100); grouted, which runs bonded_default_steps (1600,
# with axisym-512 since session 6), 1600 -> 3200: 1.7e-3 (100 kPa), 1.6e-3 at 300 kPa and
# 1.3e-3 at 800 kPa (axisym-256, benchmarks/grouted_convergence.py; 200 -> 400 with
# axisym-32, the old default, was 4.9e-3 / 6.8e-3 / 5.3e-3): the grouted peak converges
# at first order with the steps (explicit bond damage, docs/numerics.md section 2.2)
def test_peak_q_settled_at_default_steps_grouted():
    scene = scenes.drained_triaxial(100.0, 20.0)
    n = SIM.bonded_default_steps(scene)
    a = mm.simulate(scene, GROUTED, E_GROUTED)
    b = mm.simulate(scene, GROUTED, E_GROUTED, steps=2 * n)
    assert a.status == 0 and b.status == 0
    assert a.settings["steps"] == n and b.settings["steps"] == 2 * n
    assert _peak_change(a["q_kPa"], b["q_kPa"]) < 0.005


# ---------------------------------------------------------------------- vmap, caching


def test_vmap_over_parameter_sets_equals_loop():
    scene = scenes.drained_triaxial(800.0, 5.0)
    cfg = mm.config_for(scene, GROUTED)
    sim = mm.make_simulator(scene, cfg)
    k_p0 = np.array([5.0, 10.0, 20.0, 40.0])
    fad0 = np.array([0.005, 0.01, 0.015, 0.02])

    def one(k, f):
        obs = sim(mm.with_public(GROUTED, {"k_p0": k, "fad0_n": f}), E_GROUTED)
        return obs["q"], obs["eps_vol"], obs["G"]

    q_v, ev_v, g_v = jax.vmap(one)(jnp.asarray(k_p0), jnp.asarray(fad0))
    for i, (k, f) in enumerate(zip(k_p0, fad0, strict=True)):
        res = mm.simulate(
            scene, mm.material("fontainebleau", "intra-j-0.175", k_p0=k, fad0_n=f), E_GROUTED
        )
        assert res.status == 0
        np.testing.assert_allclose(np.asarray(q_v[i]) * 1000, res["q_kPa"], rtol=1e-9, atol=1e-9)
        np.testing.assert_allclose(
            np.asarray(ev_v[i]) * 100, res["eps_vol_pct"], rtol=1e-9, atol=1e-11
        )
        np.testing.assert_allclose(np.asarray(g_v[i]), res["G_MPa"], rtol=1e-9)
    # the parameter sets really differ
    assert np.ptp(np.asarray(q_v).max(axis=1)) > 0.05 * np.asarray(q_v).max()


def _compiled_programs():
    return SIM._observe._cache_size() + SIM._observe_packed._cache_size()


def test_one_compile_per_configuration():
    scene = scenes.drained_triaxial(100.0, 20.0)
    mm.simulate(scene, CLEAN, E_DENSE)
    before = _compiled_programs()
    mm.simulate(scene, mm.material(k_p0=6750.0, phi_mu_deg=31.0), 0.7)
    mm.simulate(scenes.drained_triaxial(300.0, 10.0), CLEAN, 0.62)  # same shapes
    n = scenes.DEFAULT_STEPS["drained-triaxial"]  # undrained defaults to more steps
    mm.simulate(scenes.undrained_triaxial(100.0, 20.0, steps=n), CLEAN, E_DENSE)  # same shapes
    assert _compiled_programs() == before
    # the differentiable path: one trace for any number of calls with new values
    sim = mm.make_simulator(scene, mm.config_for(scene, CLEAN))
    sim(CLEAN, 0.6)
    after_first = _compiled_programs()
    for e0, k in ((0.65, 12.0), (0.7, 30.0)):
        sim(mm.with_public(CLEAN, {"k_p0": k}), e0)
    assert _compiled_programs() == after_first
    # device-array parameters take the plain path: one more program, then none
    dev = jax.tree_util.tree_map(jnp.asarray, CLEAN)
    sim(dev, jnp.asarray(0.6))
    with_plain = _compiled_programs()
    sim(jax.tree_util.tree_map(lambda x: x * 1.01, dev), jnp.asarray(0.62))
    assert _compiled_programs() == with_plain


def test_packed_and_plain_paths_agree_to_rounding():
    """A material of plain numbers goes to the device as one array (simulate.observe);
    the results are those of the per-parameter path. They are two compiled programs, which
    XLA may fuse differently, so the last bit can differ (measured: G by 8e-16 relative in
    CI, bitwise equal on the development machine); any real difference would be far
    larger."""
    scene = scenes.drained_triaxial(100.0, 5.0, steps=20)
    sim = mm.make_simulator(scene, mm.config_for(scene, CLEAN))
    packed = sim(CLEAN, E_DENSE)
    plain = sim(jax.tree_util.tree_map(jnp.asarray, CLEAN), jnp.asarray(E_DENSE))
    for key in packed:
        a, b = np.asarray(packed[key]), np.asarray(plain[key])
        np.testing.assert_allclose(a, b, rtol=1e-13, atol=1e-13 * np.max(np.abs(b)), err_msg=key)


@pytest.mark.parametrize(
    "scene,mat,e0,scheme,jvp",
    [
        (scenes.drained_triaxial(300.0, 10.0, steps=100), GROUTED, E_GROUTED, "heun", True),
        (scenes.undrained_triaxial(100.0, 10.0, steps=60), CLEAN, E_LOOSE, "heun", False),
        (scenes.drained_triaxial(100.0, 10.0, steps=40), CLEAN, E_DENSE, "euler", False),
    ],
    ids=["grouted-drained-heun", "clean-undrained-heun", "clean-drained-euler"],
)
def test_unrolled_and_looped_steps_are_one_computation(scene, mat, e0, scheme, jvp):
    """integrator.step: the value from the unrolled program, the derivatives from the
    looped one. Both programs give the same path to round-off, and the derivative of
    the unrolled configuration is the looped one's (the same jvp; checked on the
    grouted case, whose jvp programs are the slowest compiles of this test; on
    axisym-32, not the grouted drained triaxial's default axisym-512)."""
    cfg = mm.config_for(scene, mat, scheme=scheme, rule="axisym-32")
    runs = {}
    for unroll in (True, False):
        c = dataclasses.replace(cfg, unroll=unroll)
        runs[unroll] = mm.make_simulator(scene, c)(mat, e0)
    assert int(runs[True]["status"][-1]) == 0
    strain = np.max(np.abs(np.asarray(runs[False]["eps_axial"])))
    for key in runs[True]:
        a, b = np.asarray(runs[True][key]), np.asarray(runs[False][key])
        # (a strain against the path's strain: undrained, eps_vol is round-off of zero)
        scale = strain if key.startswith("eps") else (np.max(np.abs(b)) or 1.0)
        np.testing.assert_allclose(a, b, rtol=1e-12, atol=1e-12 * scale, err_msg=key)
    if not jvp:
        return

    def q_end(k_p0, unroll):
        c = dataclasses.replace(cfg, unroll=unroll)
        m = mm.with_public(mat, {"k_p0": k_p0})
        return mm.make_simulator(scene, c)(m, e0)["q"][-1]

    k = float(mm.to_public(mat)["k_p0"])
    d = {u: jax.jvp(lambda x, u=u: q_end(x, u), (k,), (1.0,)) for u in (True, False)}
    assert float(d[True][0]) == pytest.approx(float(d[False][0]), rel=1e-12)
    assert float(d[True][1]) == pytest.approx(float(d[False][1]), rel=1e-12)
    assert abs(float(d[True][1])) > 0


def test_the_calibration_jacobian_traces_the_looped_step_alone(monkeypatch):
    """A program that is only differentiated (calibrate.objective's Jacobian) takes
    the step's looped program for its value too: the unrolled one is never traced."""
    from calibrate import objective as obj_mod
    from calibrate.model import BatchedModel, TestSpec

    traced = []
    step_impl = itg._step

    def counting(*args, loops, **kw):
        traced.append(loops)
        return step_impl(*args, loops=loops, **kw)

    monkeypatch.setattr(itg, "_step", counting)
    specs = [TestSpec("tx", scenes.drained_triaxial(100.0, 2.0, steps=5), E_GROUTED)]
    model = BatchedModel(specs, GROUTED, ("fad0_n", "beta"), scheme="euler", bender=False)
    # a plain forward: the unrolled step (jitted: one compile, where the eager call
    # dispatched op by op, 10.6 s against 2.1 s; the trace is the same)
    obs = mm.jit(model.observe)(jnp.asarray([300.0, 2.0]))
    assert traced == [False] and np.isfinite(np.asarray(obs[0]["q"])).all()
    traced.clear()
    from calibrate.transforms import Transform

    series = obj_mod.Series(0, "q_kPa", np.array([0.5, 1.0, 2.0]), np.array([50.0, 90, 120]))
    objective = obj_mod.Objective(model, [series], Transform.for_names(model.names))
    obj_mod._COMPILED.clear()
    monkeypatch.setattr(obj_mod, "_compile", lambda lowered, fast: None)  # trace, lower
    objective.compile()
    obj_mod._COMPILED.clear()  # (no program was compiled)
    assert traced and all(traced), traced  # only loops=True: the looped step


def test_default_steps_refined_only_for_bonded_materials():
    """A scene built without ``steps`` runs BONDED_STEP_FACTOR times its steps (at least
    BONDED_DEFAULT_STEPS) for a bonded material, as it was built for clean sand, and never
    overrides a given count."""
    default = scenes.drained_triaxial(100.0, 1.0)
    given = scenes.drained_triaxial(100.0, 1.0, steps=60)
    n = scenes.DEFAULT_STEPS["drained-triaxial"]
    assert default.default_steps and not given.default_steps
    assert not default.with_steps(n).default_steps
    assert mm.simulate(default, CLEAN, E_DENSE).settings["steps"] == n
    bonded = mm.simulate(default, GROUTED, E_GROUTED)
    m = max(SIM.BONDED_STEP_FACTOR * n, SIM.BONDED_DEFAULT_STEPS["drained-triaxial"])
    assert m == SIM.bonded_default_steps(default) > n
    assert bonded.settings["steps"] == m
    assert len(bonded["q_kPa"]) == m + 1
    assert mm.simulate(given, GROUTED, E_GROUTED).settings["steps"] == 60


@pytest.mark.parametrize("name", sorted(SIM.BONDED_DEFAULT_RULES))
def test_a_grouted_scene_given_its_default_steps_runs_as_its_default(name):
    """The rule of BONDED_DEFAULT_RULES applies whenever the rule is left to its
    default, whatever the steps: the grouted drained triaxial given its default 1600
    steps ran axisym-32 (2.5 % off its converged path), the same scene without them
    axisym-512 (0.40 %). Given the default steps, in the builder or to simulate, a
    scene runs the rule and the path of its defaults; the cheap rule is asked for."""
    default = scenes.SCENES[name]()
    n = SIM.bonded_default_steps(default)
    want = SIM.BONDED_DEFAULT_RULES[name]
    ref = mm.simulate(default, GROUTED, E_GROUTED)
    for res in (
        mm.simulate(scenes.SCENES[name](steps=n), GROUTED, E_GROUTED),
        mm.simulate(default, GROUTED, E_GROUTED, steps=n),
    ):
        assert res.settings == ref.settings and res.settings["rule"] == want
        assert res.settings["steps"] == n and res.status == ref.status
        for k in ref.columns:
            np.testing.assert_array_equal(res[k], ref[k], err_msg=k)
    other = scenes.SCENES[name](steps=60)  # any other count: the same rule
    assert mm.config_for(other, GROUTED).rule == want
    assert mm.config_for(other, GROUTED, rule="axisym-32").rule == "axisym-32"
    assert SIM.default_rule(other, True, cheap=True) == SIM.DEFAULT_AXISYM_RULE
    assert mm.config_for(other, CLEAN).rule == SIM.DEFAULT_AXISYM_RULE


# ---------------------------------------------------------------------- reversals


def _cyclic(steps, reloading):
    scene = scenes.cyclic_triaxial(cycles=1, steps=steps)
    cfg = dataclasses.replace(mm.config_for(scene, CLEAN), reloading=reloading)
    scene = SIM.resolve_steps(scene, cfg)
    return SIM._simulate(scene, CLEAN, E_DENSE, cfg, "heun", False, None)


def test_reloading_step_keeps_the_volume_change_of_a_cycle():
    """One strain cycle of +-0.5 % (compression, extension, compression) of dense sand:
    160 steps against 1280. Contacts that start a step inside their yield surface and
    reach it part-way slide with the surface's dilatancy (Config.reloading, chosen for
    programmes that reverse); with the dilatancy of their start, far inside the surface
    after a reversal, they contract far too much and the cycle's volume change is 31 %
    short (measured in session 23: eps_v RMS 17 % of its range, 1.5 % with the reloading
    step; 23 %, 12 % and 1.2 % before)."""
    assert mm.config_for(scenes.cyclic_triaxial(), CLEAN).reloading
    ref = _cyclic(1280, True)
    ev_ref = ref["eps_vol_pct"][::8]

    def rms(res):
        return np.sqrt(np.mean((res["eps_vol_pct"] - ev_ref) ** 2)) / np.ptp(ev_ref)

    good, bad = _cyclic(160, True), _cyclic(160, False)
    assert good.status == bad.status == 0
    assert rms(good) < 0.02
    assert abs(good["eps_vol_pct"][-1] / ev_ref[-1] - 1) < 0.02
    # the scenario is one the start's dilatancy gets wrong
    assert rms(bad) > 0.08
    # and both converge to the same path
    assert abs(_cyclic(1280, False)["eps_vol_pct"][-1] / ev_ref[-1] - 1) < 0.005


def _stress_then_strain(steps):
    """A mixed path that loads axis 1 by its stress (to 300 kPa) and drives it back by
    its strain, into extension (to -0.5 %): a reversal of axis 1 by two different rows."""
    return scenes.mixed_path(
        100.0,
        [
            {"steps": steps, "sigma_11_kpa": 300.0},
            {"steps": 2 * steps, "eps_11_pct": -0.5},
        ],
    )


def test_a_reversal_from_a_stress_row_to_a_strain_row_takes_the_reloading_step():
    """Scene.reverses compared each row with itself only, so this programme (sig_11 up,
    then eps_11 down) ran without the reloading step: at 40 + 80 steps its final eps_v
    was 17 % short of 320 + 640 steps (RMS 5.6 % of the range; 2.6 % and 1.1 % with
    the step, measured in session 24)."""
    # (on gauss-6x12, the rule the numbers above were measured on: the steps are tested)
    coarse, fine = (
        mm.simulate(_stress_then_strain(n), CLEAN, E_DENSE, rule="gauss-6x12") for n in (40, 320)
    )
    assert coarse.status == fine.status == 0
    ev, ev_ref = coarse["eps_vol_pct"], fine["eps_vol_pct"][::8]
    assert ev_ref[-1] < -0.15  # the extension dilates the sample
    assert abs(ev[-1] / ev_ref[-1] - 1) < 0.05
    assert np.sqrt(np.mean((ev - ev_ref) ** 2)) / np.ptp(ev_ref) < 0.02
    assert mm.config_for(_stress_then_strain(40), CLEAN).reloading
