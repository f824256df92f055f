"""Gradients of simulated tests against central finite differences (float64), and
finite gradients at the model's singular points: no tangential force, bonds fully
damaged, the reversals of a cycle (split from test_integrator.py, so that the suite's
parallel workers, which take a file each, share what was its longest file)."""

import sys

import jax
import jax.numpy as jnp
import numpy as np
import pytest

import micromech as mm
from micromech import scenes
from micromech.observables import derive
from micromech.params import PARAM_NAMES, SAND_NAMES
from micromech.scenes import build_controls

SIM = sys.modules["micromech.simulate"]  # the package attribute is the function
CLEAN = mm.material()
GROUTED = mm.material("fontainebleau", "intra-j-0.175")
E_DENSE = mm.void_ratio_from_density_index(0.9)  # 0.547
E_GROUTED = mm.void_ratio_from_density_index(0.95)  # 0.5285

GRAD_STEPS = 40


def _objective(base, bonded):
    """(public params, e0, p0 [MPa], axial strain end) -> scalar, aux; p0 enters through
    the initial stress, which make_simulator closes over, so _run is called directly."""
    scene = scenes.drained_triaxial(100.0, 20.0).with_steps(GRAD_STEPS)
    cfg = mm.config_for(scene, base, bonded=bonded, rule="axisym-32")  # (grouted: not axisym-512)
    kin = cfg.kinematics
    A_s, A_e, target, absolute, share, fraction = (
        jnp.asarray(c) for c in build_controls(scene, kin)
    )
    assert np.all(np.asarray(target[:, 0]) == 0.2) and np.all(np.asarray(target[:, 1]) == 0)

    def objective(pub, e0, p0, ea_end):
        sigma0 = jnp.stack([p0, p0])
        # row 0 drives eps_a to its absolute target, row 1 holds sigma_r
        tgt = jnp.stack([jnp.full(target.shape[0], ea_end), target[:, 1]], axis=1)
        controls = (A_s, A_e, tgt, absolute, share, fraction)
        frames = SIM._run(sigma0, controls, e0, mm.with_public(base, pub), cfg)
        obs = derive(frames, kin, sigma0, True)
        value = jnp.sum(obs["q"]) + 100.0 * jnp.sum(obs["eps_vol"]) + obs["G"][-1] / 100.0
        bond = obs["bond_ratio"][-1] if bonded else jnp.ones(())
        return value, (frames.status[-1], bond)

    return mm.jit(jax.value_and_grad(objective, argnums=(0, 1, 2), has_aux=True))


_OBJECTIVES = {}


def objective(bonded):
    if bonded not in _OBJECTIVES:
        base = GROUTED if bonded else CLEAN
        _OBJECTIVES[bonded] = _objective(base, bonded)
    return _OBJECTIVES[bonded]


def public_params(mat, bonded):
    names = PARAM_NAMES if bonded else SAND_NAMES
    return {k: jnp.asarray(v) for k, v in mm.to_public(mat).items() if k in names}


def fd_compare(bonded, pub, e0, p0, ea_end, rel_step=1e-6):
    """Relative differences between jax.grad and central differences, per input."""
    vg = objective(bonded)
    args = (pub, jnp.asarray(e0), jnp.asarray(p0), jnp.asarray(ea_end))
    (_, (status, _)), (g_pub, g_e0, g_p0) = vg(*args)
    assert int(status) == 0
    grads = dict(g_pub, e0=g_e0, p0=g_p0)
    out = {}
    for name, ad in grads.items():
        x = {"e0": e0, "p0": p0}.get(name, None)
        x = float(pub[name]) if x is None else x
        h = rel_step * max(abs(x), 1e-3)

        def value(dx, name=name):
            p = dict(pub)
            e, s = jnp.asarray(e0), jnp.asarray(p0)
            if name == "e0":
                e = e + dx
            elif name == "p0":
                s = s + dx
            else:
                p[name] = p[name] + dx
            return float(vg(p, e, s, jnp.asarray(ea_end))[0][0])

        fd = (value(h) - value(-h)) / (2 * h)
        ad = float(ad)
        assert np.isfinite(ad)
        out[name] = abs(ad - fd) / max(abs(fd), 1e-8 * max(1.0, abs(ad)))
    return out


# D11 (docs/stability.md): from an isotropic state every contact sits on the apex of its
# yield cone (T = 0 and kappa = 0: F = |f_t|), so it slides as soon as it is sheared. The
# first step took it elastically (no shear force, no sliding direction), and the step's
# correction then left q a little above or below zero, which chose the branch. Near the
# optimum of the KFSDB calibration (docs/calibration.md) 50 and 100 steps of a drained
# compression went to negative q and back (path errors of 199 % and 82 % of the peak,
# status 0) and 200 steps to q = -54 kPa, where a contact opened.
KFSDB_NEAR_OPTIMUM = {
    "d50_mm": 0.14,
    "phi_mu_deg": 33.1,
    "k_n0": 2.698e5,
    "k_t0": 1.349e5,
    "k_p0": 1383.0,
    "phi_0_deg": 29.66,
    "e_ref": 0.98742,
    "lambda_csl": 0.02029,
    "m": 2.0103,
}


def test_first_step_from_an_isotropic_state_slides_every_contact():
    mat = mm.with_public(CLEAN, KFSDB_NEAR_OPTIMUM)
    runs = {
        n: mm.simulate(scenes.drained_triaxial(50.6, 27.44, steps=n), mat, 0.9961, refine=0)
        for n in (50, 100, 200, 1600)
    }
    fine = runs.pop(1600)
    errors = []
    for n, res in runs.items():
        assert res.status == 0
        q = res["q_kPa"]
        assert np.all(np.diff(q[: n // 4]) > 0)  # loose sand hardens from the start
        q_ref = np.interp(res["eps_axial_pct"], fine["eps_axial_pct"], fine["q_kPa"])
        assert q[1] == pytest.approx(q_ref[1], rel=1e-3)  # the first step's modulus
        errors.append(np.max(np.abs(q - q_ref)) / fine["q_kPa"].max())
    # measured 1.2e-3, 4.3e-4, 1.2e-4: second order, as Heun's scheme on a smooth path
    assert errors[0] < 2e-3 and errors[1] < errors[0] / 2.5 and errors[2] < errors[1] / 2.5


# The simulated path is piecewise smooth in the parameters (contacts join and leave the
# loading set, the consistency correction's cap switches): jax.grad gives the slope of
# the piece, so central differences agree only where no switch lies within the step.
# Measured at these points (session 23): at most 7.1e-7 (clean, k_t0 at 20 %, with a
# relative step of 1e-6), 4.5e-7 (grouted, k_n0 at 800 kPa, 20 %).
# Counter-example kept out: clean at eps_a = 3 % has a switch within 1e-6 of the presets
# (d50, k_p0 differ by 3e-4 with a 1e-6 step, agree to 3e-8 with a 1e-7 step).
# At 20 % the difference of k_t0 (a small sensitivity) is round-off: it grows as the step
# shrinks, 2.2e-7 / 1.1e-5 / 1.0e-4 with relative steps 1e-5 / 1e-6 / 1e-7 (float64 solve
# without refinement; 4.3e-7 / 5.0e-6 / 8.0e-5 with it; 1.6e-7 / 7.1e-7 with 1e-5 / 1e-6
# in session 23), so that case uses 1e-5.
@pytest.mark.parametrize("p0,ea_end,rel_step", [(0.1, 0.005, 1e-6), (0.1, 0.2, 1e-5)])
def test_gradients_match_finite_differences_clean(p0, ea_end, rel_step):
    rel = fd_compare(False, public_params(CLEAN, False), 0.6, p0, ea_end, rel_step)
    assert set(rel) == set(SAND_NAMES) | {"e0", "p0"}
    assert max(rel.values()) < 1e-5, rel


@pytest.mark.parametrize("p0,ea_end", [(0.1, 0.01), (0.8, 0.2)])
def test_gradients_match_finite_differences_grouted(p0, ea_end):
    rel = fd_compare(True, public_params(GROUTED, True), E_GROUTED, p0, ea_end)
    assert set(rel) == set(PARAM_NAMES) | {"e0", "p0"}
    assert max(rel.values()) < 2e-5, rel


def _finite_grads(bonded, pub, e0, p0, ea_end):
    (value, aux), grads = objective(bonded)(
        pub, jnp.asarray(e0), jnp.asarray(p0), jnp.asarray(ea_end)
    )
    leaves = jax.tree_util.tree_leaves(grads)
    assert np.isfinite(float(value))
    assert all(np.isfinite(float(g)) for g in leaves)
    return aux, grads


@pytest.mark.parametrize("bonded", [False, True])
def test_gradients_finite_at_zero_tangential_force(bonded):
    # no axial strain: every contact keeps T = 0 for the whole run
    mat = GROUTED if bonded else CLEAN
    aux, grads = _finite_grads(bonded, public_params(mat, bonded), 0.6, 0.1, 0.0)
    assert int(aux[0]) == 0
    # and the full 20 % path, from the isotropic (T = 0) start
    _finite_grads(bonded, public_params(mat, bonded), 0.6, 0.1, 0.2)


def test_gradients_finite_with_bonds_fully_damaged():
    pub = public_params(GROUTED, True)
    pub["eta_b_mm"] = jnp.asarray(1e-6)  # bonds break within the first steps
    pub["delta_b_mm"] = jnp.asarray(0.0)
    (status, bond), grads = _finite_grads(True, pub, E_GROUTED, 0.3, 0.05)
    assert int(status) == 0
    assert float(bond) < 1e-6  # really broken
    assert all(np.isfinite(float(g)) for g in jax.tree_util.tree_leaves(grads))


def test_gradients_of_a_cycle_match_finite_differences():
    """Config.reloading keeps the cyclic path differentiable: jax.grad of the cycle's
    volume change and extension q against central differences (relative step 1e-6)."""
    scene = scenes.cyclic_triaxial(cycles=1, steps=80)
    cfg = mm.config_for(scene, CLEAN)
    assert cfg.reloading
    sim = mm.make_simulator(scene, cfg)
    per = scene.segments[0].steps
    names = ("k_p0", "phi_0_deg", "n_exp", "e_ref")
    pub0 = {k: jnp.asarray(v) for k, v in mm.to_public(CLEAN).items() if k in names}

    def f(pub, e0):
        o = sim(mm.with_public(CLEAN, pub), e0)
        return 100.0 * o["eps_vol"][-1] + o["q"][3 * per]

    value = mm.jit(f)
    g_pub, g_e0 = mm.jit(jax.grad(f, argnums=(0, 1)))(pub0, jnp.asarray(E_DENSE))
    for name in names:
        h = 1e-6 * abs(float(pub0[name]))
        up, down = dict(pub0), dict(pub0)
        up[name], down[name] = pub0[name] + h, pub0[name] - h
        fd = float(value(up, E_DENSE) - value(down, E_DENSE)) / (2 * h)
        assert float(g_pub[name]) == pytest.approx(fd, rel=1e-5), name
    h = 1e-6
    fd = float(value(pub0, E_DENSE + h) - value(pub0, E_DENSE - h)) / (2 * h)
    assert float(g_e0) == pytest.approx(fd, rel=1e-5)
