"""Derivatives of real simulations at the model's singular points (float64).

Each test takes ``jax.jacfwd`` (the calibration's mode) of a short run (10 steps,
axisym-32) at a point where a guarded operation sits at its singular point along the
path: zero stress (an unconfined test's start), no bonds in bond arithmetic
(f_ad0 = 0), rho_max = delta_b (delta_b = 0), xi = 0, beta = 0, contacts on their yield
surface from the start, steps without a strain increment (held segments, at the start
and at the end), data points exactly at a model point. It checks that every derivative
is finite, that it matches central differences where the function is smooth there, and
at a kink that it is one of the one-sided slopes.

Steps and tolerances. Central differences with a relative step of 1e-6 and a tolerance
of 1e-5, as in test_gradients.py: the truncation error is O(h^2) (~1e-12), the round-off
of the float64 path over h about 1e-10 of the value, and what limits the agreement is a
switch of the piecewise-smooth path (a contact joining the loading set) within h, which
shows as a difference far above 1e-5 (test_gradients.py's counter-example: 3e-4). At a
kink the one-sided slopes come from second-order one-sided differences,
(-3 f(0) + 4 f(h) - f(2h)) / 2h, with the same step and tolerance; each such test also
checks that the two slopes differ by far more than the tolerance, so that agreeing
with one of them says something.
"""

import jax
import jax.numpy as jnp
import numpy as np
import pytest
from test_gradients import E_GROUTED, GROUTED, SIM

import micromech as mm
from calibrate.model import BatchedModel, TestSpec
from calibrate.objective import Objective, Series
from calibrate.transforms import Transform
from micromech import scenes
from micromech.observables import derive
from micromech.scenes import Row, Scene, Segment, build_controls

RULE = "axisym-32"
REL_STEP = 1e-6
TOL = 1e-5
STEPS = 10
NAMES = ("fad0_n", "xi", "beta", "delta_b_mm", "eta_b_mm", "k_p0", "phi_0_deg")


def summary(obs):
    """A scalar of every kind of output: q, eps_v, phi_mob along the path, G at the end,
    and the bond ratio (MPa, strain fraction, rad)."""
    s = jnp.sum(obs["q"]) + 100.0 * jnp.sum(obs["eps_vol"]) + jnp.sum(obs["phi_mob"])
    s = s + obs["G"][-1] / 100.0
    if "bond_ratio" in obs:
        s = s + jnp.sum(obs["bond_ratio"])
    return s


class Program:
    """One compiled simulation (``simulate._run`` and ``derive``, the body of
    ``mm.make_simulator``) with its forward-mode Jacobian in the public parameters
    ``names``, in bond arithmetic (f_ad0 = 0 runs clean sand's path in it); the scene's
    arrays are arguments, so every scene of one shape shares the one compile (the
    differences are taken with it too)."""

    def __init__(self, base, names, probe):
        self.base, self.names = base, names
        self.cfg = mm.config_for(probe, base, rule=RULE, bonded=True)

        def observe(pub, e0, sigma0, controls):
            frames = SIM._run(sigma0, controls, e0, mm.with_public(base, pub), self.cfg)
            obs = derive(frames, self.cfg.kinematics, sigma0, True)
            return obs, (obs, frames.status)

        self.jac = mm.jit(jax.jacfwd(observe, has_aux=True))

    def arrays(self, scene):
        kin = self.cfg.kinematics
        sigma0 = jnp.asarray(scenes.sigma0_reduced(scene, kin))
        return sigma0, tuple(jnp.asarray(c) for c in build_controls(scene, kin))

    def pub(self, **values):
        pub = {k: v for k, v in mm.to_public(self.base).items() if k in self.names}
        pub.update(values)
        return {k: jnp.asarray(float(v)) for k, v in pub.items()}

    def run(self, scene, e0, pub):
        """(observables, their Jacobian {key: {name: (steps + 1,)}}, final status)."""
        sigma0, controls = self.arrays(scene)
        jac, (obs, status) = self.jac(pub, jnp.asarray(e0), sigma0, controls)
        return obs, jac, int(status[-1])

    def summary_at(self, scene, e0, pub, name, dx):
        p = dict(pub)
        p[name] = p[name] + dx
        obs, _, status = self.run(scene, e0, p)
        assert status == 0
        return float(summary(obs))

    def slopes(self, scene, e0, pub, name):
        """(central, right, left) differences of the summary in ``name``."""
        h = REL_STEP * max(abs(float(pub[name])), 1e-3)
        f = {k: self.summary_at(scene, e0, pub, name, k * h) for k in (-2, -1, 0, 1, 2)}
        central = (f[1] - f[-1]) / (2 * h)
        right = (-3 * f[0] + 4 * f[1] - f[2]) / (2 * h)
        left = (3 * f[0] - 4 * f[-1] + f[-2]) / (2 * h)
        return central, right, left


def summary_gradient(jac):
    """The summary's gradient from the Jacobian of the observables (it is linear in
    them), name -> float."""
    names = jac["q"].keys()
    return {n: float(summary({k: v[n] for k, v in jac.items()})) for n in names}


def assert_all_finite(obs, jac):
    for key, v in obs.items():
        assert np.all(np.isfinite(np.asarray(v))), key
    for key, per in jac.items():
        for name, d in per.items():
            assert np.all(np.isfinite(np.asarray(d))), (key, name)


def close(a, b):
    return abs(a - b) <= TOL * max(abs(a), abs(b), 1e-8)


_PROGRAM = []


def program():
    if not _PROGRAM:
        probe = scenes.drained_triaxial(100.0, 1.0, steps=STEPS)
        _PROGRAM.append(Program(GROUTED, NAMES, probe))
    return _PROGRAM[0]


def check_against_central(scene, e0, pub):
    """Every derivative finite; the summary's gradient as central differences in every
    parameter but f_ad0 at f_ad0 = 0, where the path jumps (the correction's taper
    width, integrator.consistency_correction: clean sand's below, the grouted one's
    above; a decision, docs/numerics.md section 2) and jacfwd gives clean sand's side."""
    prog = program()
    obs, jac, status = prog.run(scene, e0, pub)
    assert status == 0
    assert_all_finite(obs, jac)
    grad = summary_gradient(jac)
    for name in prog.names:
        if name == "fad0_n" and float(pub[name]) == 0.0:
            continue
        central, _, _ = prog.slopes(scene, e0, pub, name)
        assert close(grad[name], central), (name, grad[name], central)
    return obs, jac


def held(sigma0, first, then):
    """An axisymmetric programme of two segments (rows eps_a absolute, sig_r held):
    ``first`` and ``then`` are (axial strain target, steps); a target equal to the one
    before is a segment without a strain increment."""
    segs = tuple(Segment((Row("eps_a", ea, True), Row("sig_r", 0.0)), n) for ea, n in (first, then))
    return Scene("held", True, tuple(sigma0), segs)


def test_unconfined_start_at_zero_stress_has_finite_derivatives():
    """An unconfined test starts at sigma = 0, where phi_mob = arctan2(0, 0): the
    derivative of arctan2 there is 0 / 0, and jax.jacfwd gave NaN for phi_mob at the
    first frame (the stress is zero whatever the parameters: the derivative is 0).
    Through BatchedModel's forward adjoint that NaN reached every reverse-mode
    gradient of a function of phi_mob (0 x NaN in the transposed product)."""
    scene = scenes.unconfined(1.0, steps=STEPS)
    obs, jac = check_against_central(scene, E_GROUTED, program().pub())
    assert float(obs["phi_mob"][0]) == 0.0 and float(obs["sigma_axial"][0]) == 0.0
    for name in NAMES:
        assert float(jac["phi_mob"][name][0]) == 0.0


def test_delta_b_zero_takes_the_slope_of_the_admissible_side():
    """delta_b = 0: every contact starts at rho_max = 0 = delta_b, a kink of the
    adhesive force. jnp.maximum gave the mean of the two one-sided slopes there (what
    central differences give: measured 6628.6 against 6449.4 and 6807.8); the
    derivative is now the slope towards delta_b > 0 (delta_b < 0 is not admissible)."""
    prog = program()
    scene = scenes.drained_triaxial(100.0, 1.0, steps=STEPS)
    pub = prog.pub(delta_b_mm=0.0)
    obs, jac, status = prog.run(scene, E_GROUTED, pub)
    assert status == 0
    assert_all_finite(obs, jac)
    grad = summary_gradient(jac)["delta_b_mm"]
    central, right, left = prog.slopes(scene, E_GROUTED, pub, "delta_b_mm")
    assert abs(right - left) > 100 * TOL * abs(right)  # a real kink
    assert close(grad, right), (grad, right, left, central)


@pytest.mark.parametrize("name", ["xi", "beta"])
def test_xi_and_beta_zero_match_central_differences(name):
    """xi = 0 (no adhesive stiffening) and beta = 0 (opening does not damage bonds):
    smooth there, jax.jacfwd matches central differences in every parameter."""
    scene = scenes.drained_triaxial(300.0, 1.0, steps=STEPS)
    check_against_central(scene, E_GROUTED, program().pub(**{name: 0.0}))


def test_no_bonds_in_bond_arithmetic_has_finite_values_and_derivatives():
    """f_ad0 = 0 with bond arithmetic (the clean members of a batch that mixes clean and
    grouted ones, run with bonded=True as simulate_batch says): the bond ratio was
    0 / 0 = NaN at every step; it is 0, as for clean sand, and every derivative is
    finite (xi, beta, eta_b, delta_b change nothing without bonds)."""
    prog = program()
    scene = scenes.drained_triaxial(100.0, 1.0, steps=STEPS)
    pub = prog.pub(fad0_n=0.0)
    obs, jac, status = prog.run(scene, 0.6, pub)
    assert status == 0
    assert_all_finite(obs, jac)
    assert np.all(np.asarray(obs["bond_ratio"]) == 0.0)
    grad = summary_gradient(jac)
    for name in ("xi", "beta", "delta_b_mm", "eta_b_mm"):
        assert grad[name] == 0.0, name
    central, _, _ = prog.slopes(scene, 0.6, pub, "k_p0")
    assert close(grad["k_p0"], central)
    # (f_ad0 itself: the jump of the correction's taper at f_ad0 = 0, see above)
    _, right, _ = prog.slopes(scene, 0.6, pub, "fad0_n")
    assert abs(right) > 1e3 * abs(grad["fad0_n"])


@pytest.mark.parametrize("fad0", [GROUTED.grout.fad0, 0.0])
def test_held_segment_at_the_end_changes_no_derivative(fad0):
    """Steps with no strain increment after a compression (r = 0 up to round-off): every
    derivative finite, the derivatives of the held state those of the state it holds,
    and central differences agree (grouted, and clean sand's path: f_ad0 = 0)."""
    scene = held((0.1, 0.1), (0.005, 6), (0.005, STEPS - 6))
    obs, jac = check_against_central(scene, 0.6, program().pub(fad0_n=fad0))
    q = np.asarray(obs["q"])
    assert np.all(np.abs(q[6:] - q[6]) <= 1e-12 * q[6])
    for name in NAMES:
        dq = np.asarray(jac["q"][name])
        assert np.all(np.abs(dq[6:] - dq[6]) <= 1e-9 * np.abs(dq).max()), name


@pytest.mark.parametrize("fad0", [GROUTED.grout.fad0, 0.0])
def test_held_isotropic_start_then_first_step_from_rest(fad0):
    """Held steps at the isotropic start (every contact at the apex of its yield cone,
    T = 0, and a zero increment: no sliding direction at all), then the first loading
    steps from rest: finite, and as central differences."""
    scene = held((0.1, 0.1), (0.0, 4), (0.005, STEPS - 4))
    obs, jac = check_against_central(scene, 0.6, program().pub(fad0_n=fad0))
    assert np.all(np.asarray(obs["q"])[:5] == 0.0)
    for name in NAMES:
        assert np.all(np.asarray(jac["q"][name])[:5] == 0.0)


def test_anisotropic_start_on_the_yield_surface():
    """sigma0 = (150, 100) kPa: the initial slip puts every contact exactly on its yield
    surface (T = f^_n kappa); the derivatives of the compression from there are finite
    and match central differences."""
    scene = held((0.15, 0.1), (0.005, 6), (0.005, STEPS - 6))
    check_against_central(scene, E_GROUTED, program().pub())


def test_objective_at_data_points_on_model_points():
    """Objective.residuals' Jacobian (jax.jacfwd, the optimiser's) on a grouted
    oedometer from zero stress (stress-driven: the model's axial strains move with the
    parameters).

    - q at an interior model strain sits on a kink of the interpolant in the parameters,
      and q at the model's last strain on the end of the path (data ending exactly at a
      model point): the Jacobian is one of the one-sided slopes there;
    - phi_mob at 0 % (the first model point, at zero stress, where jacfwd was NaN) and
      inside the first interval: smooth, central differences agree.
    """
    seg = Segment((Row("sig_a", 0.4, True), Row("eps_r", 0.0)), STEPS)
    oedo = Scene("oedometer", True, (0.0, 0.0), (seg,))
    names = ("k_n0", "k_p0", "fad0_n")
    model = BatchedModel([TestSpec("oedo", oedo, E_GROUTED)], GROUTED, names, rule=RULE)
    tr = Transform.for_names(names)
    pub = mm.to_public(GROUTED)
    z0 = tr.to_z([pub[n] for n in names])

    def objective(x_q, x_phi, values):
        series = [
            Series(0, "q_kPa", x_q, values[:2]),
            Series(0, "phi_mob_deg", x_phi, values[2:]),
        ]
        return Objective(model, series, tr, fast_compile=True)  # (half the compile)

    # the model's path at z0, from the program the objective below reuses
    path = objective(np.array([0.1, 0.2]), np.array([0.0, 0.1]), np.ones(4)).evaluate(z0).paths[0]
    x, q, phi = path["eps_axial_pct"], path["q_kPa"], path["phi_mob_deg"]
    values = np.array([1.02 * q[4], 1.02 * q[STEPS], 0.5 * phi[1], 1.02 * phi[1]])
    obj = objective(x[[4, STEPS]], np.array([0.0, 0.5 * x[1]]), values)
    ev = obj.evaluate(z0)
    assert ev.finite and np.all(np.isfinite(ev.J))
    h = REL_STEP
    eye = np.eye(len(names))
    r = {k: np.stack([obj.evaluate(z0 + k * h * e).r for e in eye], 1) for k in (-2, -1, 1, 2)}
    central = (r[1] - r[-1]) / (2 * h)
    right = (-3 * ev.r[:, None] + 4 * r[1] - r[2]) / (2 * h)
    left = (3 * ev.r[:, None] - 4 * r[-1] + r[-2]) / (2 * h)
    scale = np.maximum(np.abs(right), np.abs(left)) + 1e-8
    for i in (0, 1):  # q on model points: one of the one-sided slopes
        for j, name in enumerate(names):
            on_right = abs(ev.J[i, j] - right[i, j]) <= TOL * scale[i, j]
            on_left = abs(ev.J[i, j] - left[i, j]) <= TOL * scale[i, j]
            assert on_right or on_left, (i, name, ev.J[i, j], right[i, j], left[i, j])
    assert np.all(np.abs(right[0] - left[0]) > 100 * TOL * scale[0]), (right[0], left[0])
    for i in (2, 3):  # phi_mob: smooth
        for j, name in enumerate(names):
            assert close(ev.J[i, j], central[i, j]), (i, name, ev.J[i, j], central[i, j])
