"""Cavitation of the pore water in undrained triaxial tests (``cavitation_kpa``,
docs/numerics.md section 2.4): u never falls below -U, the path is the undrained one
until it gets there, the sample then drains at that u and ends at the drained test's
large-strain state at sigma'_r = p0 + U; the switch itself, its derivatives, a 3D rule, the
command line and a calibration's test with the key."""

import sys

import jax
import jax.numpy as jnp
import numpy as np
import pytest

import micromech as mm
from micromech import integrator as itg
from micromech import scenes
from micromech.cli import main
from micromech.homogenisation import AXISYM

SAND = mm.material()
E_DENSE = 0.6  # dense at 100 kPa: u falls to -37 MPa by 20 % without a limit
P0, U = 100.0, 300.0  # kPa


@pytest.fixture(scope="module")
def free():
    return mm.simulate(scenes.undrained_triaxial(P0), SAND, E_DENSE)


@pytest.fixture(scope="module")
def limited():
    return mm.simulate(scenes.undrained_triaxial(P0, cavitation_kpa=U), SAND, E_DENSE)


def test_u_never_falls_below_the_limit_and_stays_there(free, limited):
    assert free.status == limited.status == 0
    u = limited["u_kPa"]
    assert free["u_kPa"].min() < -30_000  # the suction without a limit
    # not past it, also in the step that reaches it (an undrained step that crossed it
    # overshot to -341 kPa at the default 100 steps)
    assert u.min() >= -U * (1 + 1e-9)
    at = np.flatnonzero(u <= -U * (1 - 1e-9))
    assert 0 < at[0] < len(u) // 2  # reached early in the test ...
    np.testing.assert_allclose(u[at[0] :], -U, rtol=1e-9)  # ... and held from there
    np.testing.assert_allclose(limited["sigma_radial_kPa"][at[0] :], P0 + U, rtol=1e-9)


def test_the_path_is_undrained_until_the_water_cavitates(free, limited):
    u, ev = limited["u_kPa"], limited["eps_vol_pct"]
    first = int(np.flatnonzero(u <= -U * (1 - 1e-9))[0])
    # the steps before the one that reaches the floor are those of the test without it
    for col in ("q_kPa", "u_kPa", "eps_vol_pct", "G_MPa"):
        np.testing.assert_allclose(
            limited[col][:first], free[col][:first], rtol=1e-12, atol=1e-12, err_msg=col
        )
    assert np.all(np.abs(ev[:first]) < 1e-10)
    # then it takes in water: the dense sand dilates, by several % at 20 % axial strain
    assert np.all(np.diff(ev[first:]) <= 1e-12)
    assert ev[-1] < -3.0


def test_it_ends_at_the_large_strain_state_of_the_drained_test_at_that_stress(limited):
    # once cavitated it is a drained test at sigma'_r = p0 + U: at 20 % both have reached
    # the same large-strain state, which has forgotten the way there
    drained = mm.simulate(scenes.drained_triaxial(P0 + U), SAND, E_DENSE)
    assert limited["q_kPa"][-1] == pytest.approx(drained["q_kPa"][-1], rel=5e-3)
    assert limited["void_ratio"][-1] == pytest.approx(drained["void_ratio"][-1], abs=2e-3)
    # and far below the undrained test's q of 96 MPa
    assert limited["q_kPa"].max() < 4 * (P0 + U)


def test_a_limit_the_test_does_not_reach_changes_nothing(free):
    far = mm.simulate(scenes.undrained_triaxial(P0, cavitation_kpa=1e5), SAND, E_DENSE)
    for col in ("q_kPa", "u_kPa", "eps_vol_pct", "p_kPa"):
        np.testing.assert_array_equal(far[col], free[col], err_msg=col)
    # loose sand whose u rises (to +66 kPa by 1 %): never cavitates
    loose = [
        mm.simulate(scenes.undrained_triaxial(P0, 1.0, cavitation_kpa=c), SAND, 0.93)
        for c in (None, 1.0)
    ]
    assert loose[0]["u_kPa"].min() > -1.0 and loose[0]["u_kPa"].max() > 50.0
    np.testing.assert_array_equal(loose[1]["q_kPa"], loose[0]["q_kPa"])


def test_it_converges_with_the_steps():
    runs = {
        n: mm.simulate(scenes.undrained_triaxial(P0, steps=n, cavitation_kpa=U), SAND, E_DENSE)
        for n in (100, 800)
    }
    grid = np.linspace(0.0, 20.0, 201)
    q = {n: np.interp(grid, r["eps_axial_pct"], r["q_kPa"]) for n, r in runs.items()}
    ev = {n: np.interp(grid, r["eps_axial_pct"], r["eps_vol_pct"]) for n, r in runs.items()}
    # the default steps within 0.5 % of the path, relative to the column's largest
    # magnitude (docs/numerics.md section 2.4, against 1600 steps: 0.12 % in q, 0.024 %
    # in eps_vol)
    assert np.sqrt(np.mean((q[100] - q[800]) ** 2)) < 5e-3 * q[800].max()
    assert np.sqrt(np.mean((ev[100] - ev[800]) ** 2)) < 5e-3 * np.abs(ev[800]).max()


def test_the_switch_of_rows():
    scene = scenes.undrained_triaxial(P0, cavitation_kpa=U)
    cfg = mm.config_for(scene, SAND)
    ctrl = scenes.build_controls(scene, AXISYM)
    cav = itg.Cavitation(*(jnp.asarray(x) for x in scenes.build_cavitation(scene, AXISYM)))
    row = tuple(jnp.asarray(c[10]) for c in ctrl)
    level = (P0 + U) / 1000
    contacts = itg.initial_state(jnp.array([0.1, 0.1]), E_DENSE, SAND, cfg).contacts

    def rows(s_r, eps_v, crossing=False):
        y = itg.State(
            jnp.array([0.5, s_r]), jnp.array([0.01, (eps_v - 0.01) / 2]), contacts, 0.0, 0
        )
        A_s, A_e, r = itg.cavitated_rows(y, row, cav, jnp.asarray(crossing), cfg)
        drained = bool(np.any(np.asarray(A_s)[1] != 0))
        return drained, np.asarray(r)

    assert not rows(0.3, 0.0)[0]  # below the floor: undrained
    assert not rows(0.3, -0.01)[0]  # ... even with the sample expanded
    assert rows(0.3, 0.0, crossing=True)[0]  # the step predicted to cross it: drained
    assert rows(level, -1e-3)[0]  # at the floor with the cavities open: drained
    assert not rows(level, 0.0)[0]  # at the floor, back to its volume: undrained again
    assert not rows(level, 1e-4)[0]
    drained, r = rows(level * 1.01, 0.0)  # past the floor (a step that crossed it)
    assert drained and r[1] == pytest.approx(-0.01 * level)  # taken back at once
    np.testing.assert_allclose(r[0], rows(0.3, 0.0)[1][0])  # the axial row its own


@pytest.mark.parametrize(
    ("mat", "names", "x"),
    [
        (SAND, ("k_p0", "phi_0_deg"), (13500.0, 29.0)),
        (mm.material("fontainebleau", "intra-j-0.175"), ("fad0_n", "xi"), (0.01, 20.0)),
    ],
    ids=["clean", "grouted"],
)
def test_derivatives_through_a_cavitated_path_match_finite_differences(mat, names, x):
    scene = scenes.undrained_triaxial(P0, 10.0, steps=60, cavitation_kpa=U)
    cfg = mm.config_for(scene, mat, rule="axisym-32")
    sim = mm.make_simulator(scene, cfg)

    def misfit(*theta):
        obs = sim(mm.with_public(mat, dict(zip(names, theta, strict=True))), E_DENSE)
        return jnp.sum(obs["q"]) + 100.0 * jnp.sum(obs["eps_vol"])

    obs = sim(mm.with_public(mat, dict(zip(names, x, strict=True))), E_DENSE)
    assert float(jnp.min(obs["eps_vol"])) < -0.01  # the path has cavitated
    grads = jax.jacfwd(misfit, argnums=(0, 1))(*x)
    for i, g in enumerate(grads):
        h = 1e-6 * x[i]
        up, down = list(x), list(x)
        up[i] += h
        down[i] -= h
        fd = (misfit(*up) - misfit(*down)) / (2 * h)
        # (measured: 3e-9 clean and grouted)
        assert float(g) == pytest.approx(float(fd), rel=1e-6), names[i]
        assert abs(float(g)) > 0
    if mat is SAND:  # and complex steps, which take none of JAX's rules (1e-13)
        from micromech import complex_step

        sim_c = mm.make_simulator(scene, cfg, dtype=jnp.complex128)

        def misfit_c(theta):
            obs = sim_c(mm.with_public(mat, dict(zip(names, theta, strict=True))), E_DENSE)
            return jnp.sum(obs["q"]) + 100.0 * jnp.sum(obs["eps_vol"])

        _, jac = complex_step.jacobian(misfit_c, np.array(x))
        np.testing.assert_allclose(jac, np.array([float(g) for g in grads]), rtol=1e-10)


def test_random_tests_keep_the_floor_and_their_volume():
    """Random materials (micromech.fuzzing's ranges, clean and grouted), void ratios,
    confinements, limits and strains (a quarter in extension): every row finite, u never
    below -U, held there while the cavities are open, and the sample never smaller than
    its volume (but for the step whose contraction closes them)."""
    from micromech import fuzzing

    rng = np.random.default_rng(3)
    reached = 0
    for i in range(24):
        bonded = i % 2 == 1
        pub = fuzzing.sample_material(rng, bonded)
        mat = mm.with_public(fuzzing.base_material(bonded), pub)
        e0 = rng.uniform(0.5, 0.95)
        p0 = float(np.exp(rng.uniform(np.log(10.0), np.log(2000.0))))
        cav = float(np.exp(rng.uniform(np.log(10.0), np.log(3000.0))))
        ea = rng.uniform(1.0, 20.0) * (1.0 if rng.uniform() < 0.75 else -0.5)
        scene = scenes.undrained_triaxial(p0, ea, steps=100, cavitation_kpa=cav)
        res = mm.simulate(scene, mat, e0, rule="axisym-32", refine=0)
        case = f"case {i}: {res.message}"
        for col in ("q_kPa", "u_kPa", "eps_vol_pct", "p_kPa"):
            assert np.all(np.isfinite(res[col])), (case, col)
        u, ev = res["u_kPa"], res["eps_vol_pct"]
        assert u.min() >= -cav * (1 + 1e-9), case
        opened = ev < -1e-9
        if opened.any():
            reached += 1
            np.testing.assert_allclose(u[opened], -cav, rtol=1e-9, err_msg=case)
        # (measured: 4e-13 %; a case of the same draws beyond these 24 closed its
        # cavities with a contraction 0.0031 % past its volume)
        assert ev.max() < 1e-2, case
    assert reached >= 6  # (measured: 8 of 24 cavitate)


def test_a_3d_rule_holds_both_radial_stresses():
    res = mm.simulate(
        scenes.undrained_triaxial(P0, 10.0, cavitation_kpa=U), SAND, E_DENSE, rule="gauss-6x12"
    )
    assert res.status == 0
    assert res["u_kPa"].min() >= -U * (1 + 1e-9)
    assert res["u_kPa"][-1] == pytest.approx(-U, rel=1e-9)
    assert res["eps_vol_pct"][-1] < -1.0


def test_only_undrained_triaxial_takes_it():
    with pytest.raises(TypeError):
        scenes.drained_triaxial(P0, cavitation_kpa=U)
    for bad in (0.0, -3.0, float("nan"), "300"):
        with pytest.raises(ValueError, match="cavitation_kpa"):
            scenes.undrained_triaxial(P0, cavitation_kpa=bad)
    drained = scenes.Scene("x", True, (0.1, 0.1), (), cavitation=0.3)
    with pytest.raises(ValueError, match="undrained axisymmetric"):
        scenes.build_cavitation(drained, AXISYM)
    scene = scenes.undrained_triaxial(P0, cavitation_kpa=U)
    assert "cavitates at u = -300 kPa" in scene.describe()
    assert scene.with_steps(40).cavitation == scene.cavitation


def test_the_command_line(tmp_path, capsys):
    out = tmp_path / "u.csv"
    args = ["simulate", "--scene", "undrained-triaxial", "--e0", "0.6", "--out", str(out)]
    assert main([*args, "--cavitation-kpa", "300"]) == 0
    line = capsys.readouterr().out
    assert "the pore water cavitated at eps_axial" in line and "u -300 kPa" in line, line
    assert "# cavitation_kpa = 300" in out.read_text()
    assert main(args) == 0  # without: a note on the suction reached
    assert "--cavitation-kpa U bounds u at -U" in capsys.readouterr().out
    bad = ["simulate", "--scene", "drained-triaxial", "--e0", "0.6", "--out", str(out)]
    assert main([*bad, "--cavitation-kpa", "300"]) == 2
    assert "--cavitation-kpa does not apply to scene drained-triaxial" in capsys.readouterr().err


def test_a_calibration_test_takes_the_key(tmp_path):
    from calibrate.cli import build_problem
    from calibrate.config import load_config

    truth = mm.simulate(scenes.undrained_triaxial(P0, cavitation_kpa=U), SAND, E_DENSE)
    truth.to_csv(tmp_path / "u.csv")
    (tmp_path / "cal.toml").write_text(
        'material = "fontainebleau"\nfit = ["k_p0"]\n[options]\nprofile = false\n'
        "discretisation_check = false\n[[tests]]\n"
        f'scene = "undrained-triaxial"\np0_kpa = {P0}\ne0 = {E_DENSE}\n'
        f'cavitation_kpa = {U}\ndata = "u.csv"\ncolumns = ["q_kPa", "u_kPa"]\n'
        "steps = 100\naxial_strain_pct = 20.0\n"
    )
    cfg = load_config(tmp_path / "cal.toml")
    assert cfg.tests[0].build_scene().cavitation == pytest.approx(U / 1000)
    problem = build_problem(cfg)
    rms = {
        k: float(
            np.sqrt(
                np.mean(problem.objective.evaluate(problem.transform.to_z(np.array([k]))).r ** 2)
            )
        )
        for k in (13500.0, 11000.0)
    }
    # the data are the model's with the limit: at the truth only the CSV's rounding is
    # left (without the limit, u would fall to -37 MPa and q rise to 96 MPa)
    assert rms[13500.0] < 1e-3 * rms[11000.0]


def test_a_batch_runs_it_as_single_runs_do(limited):
    from micromech.batch import simulate_batch, stack

    kp = (1.0e4, 13500.0)
    mats = stack([mm.with_public(SAND, {"k_p0": k}) for k in kp])
    scene = scenes.undrained_triaxial(P0, cavitation_kpa=U)
    out = simulate_batch(scene, mats, np.full(2, E_DENSE))
    np.testing.assert_allclose(np.asarray(out["u"]).min(axis=1), -U / 1000, rtol=1e-9)
    np.testing.assert_allclose(1000 * np.asarray(out["q"][1]), limited["q_kPa"], rtol=1e-9)
    # (the softer contacts dilate less by 20 %: -7.85 % against -7.97 %)
    assert out["eps_vol"][0, -1] > out["eps_vol"][1, -1]


def test_a_grouted_test_with_a_limit_runs_finer_steps_by_default():
    """Grouted, the switch converges slowly in the steps: 1.44 % off at the undrained
    grouted default of 200, 0.42 % at 1600 (docs/numerics.md section 2.4); a scene on its
    default steps runs 1600, one given its steps runs those."""
    sim = sys.modules["micromech.simulate"]
    grouted = mm.material("fontainebleau", "intra-j-0.175")
    cfg = mm.config_for(scenes.undrained_triaxial(P0), grouted)
    with_limit = scenes.undrained_triaxial(P0, cavitation_kpa=U)
    assert sim.resolve_steps(with_limit, cfg).steps == 1600
    assert sim.resolve_steps(scenes.undrained_triaxial(P0), cfg).steps == 200
    given = scenes.undrained_triaxial(P0, steps=300, cavitation_kpa=U)
    assert sim.resolve_steps(given, cfg).steps == 300
    clean = mm.config_for(with_limit, SAND)
    assert sim.resolve_steps(with_limit, clean).steps == 100
