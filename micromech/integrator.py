"""Time integration of a loading programme: one pure step, run in a ``lax.scan``.

Each step solves the linearised mixed-control problem (MODEL.md section 5)

    d eps = D d sigma + b d eps_v          (homogenised contact compliances)
    A_s d sigma + A_e d eps = r            (k control rows: stress, strain or mixtures)

for (d sigma, d eps), a 2k x 2k linear system, and updates every contact with the
plastic slip its consistency condition gives. ``b`` carries the packing's dependence on
the void ratio (contact density N_V(e) and interlocking tan(phi_p)(e, p')), which is
what produces softening of dense sand. The loading/unloading state of each contact is
found with a trial pass (the elastic response) followed by the pass with the contacts
it takes to their yield surface, and verified by a third pass without the contacts that
this solution unloads: three solves per stage, each in closed form (``_linalg``). The
homogenised compliance is assembled from moments of the geometry (its elastic part, a
sum of two fixed matrices per orientation weighted by the contact compliances) and
rank-one plastic terms, with no per-orientation matrix product.

Schemes: ``euler`` (explicit, first order) and ``heun`` (explicit trapezoidal
predictor-corrector, second order on smooth paths); the measured orders are in
docs/numerics.md.
"""

from __future__ import annotations

import functools
from collections.abc import Callable
from dataclasses import dataclass
from typing import NamedTuple

import jax
import jax.numpy as jnp
import numpy as np

from . import contact as cl
from . import symmetry
from ._linalg import bordered_control, contract, det_small, solve_mixed
from ._safe import clip, real_part
from .homogenisation import (
    AXISYM,
    VOIGT,
    Kinematics,
    shear_1313_compliance,
    shear_1313_geometry,
    traction_matrix,
)
from .orientations import Rule, get_rule, mirror_half
from .packing import (
    E_MAX_PACKING,
    E_MIN_PACKING,
    contact_density,
    coordination_number,
    dlog_density_dvol,
)
from .packing import void_ratio as void_ratio_of
from .params import Material

P_FLOOR = 1e-3  # MPa: p' used by the critical state line is held above 1 kPa
YIELD_TOL = 1e-6
# D12's check of a dropped contact counts those above this share of their friction
DROPPED_MOBILISED = 0.5
UNSTABLE_TOL = 1e-6  # of |d sigma| |d eps|: round-off of a vanishing second-order work
PAST_STRENGTH_TOL = 1e-3  # of a contact's friction f^_n tan phi_p: see _past_strength
STRESS_ROW_TOL = 1e-4  # of the largest control entry: a stress part on the symmetric subspace
FLOOR_SET_TOL = 0.25  # of a step's strain: its change when the floored H double (1/2 if all theirs)
CORRECTION_CAP = 1.0  # the correction's slip is at most this times the step's own
SATURATION_TAPER = 1e-2  # the correction fades out over this last part of T / f^ / tan phi_p
SATURATION_TAPER_BONDED = 0.2  # ... and over this much with bonds (consistency_correction)

# status codes of a run (the first failure freezes the state)
OK = 0
SINGULAR = 1  # the control problem had no finite solution (e.g. stress control past a peak)
CONTACT_LOST = 2  # a contact's cohesive normal force f_n + f_ad went to zero (tension)
VOID_RATIO = 3  # the void ratio left the range where the packing relation holds
STATUS_TEXT = {
    OK: "completed",
    SINGULAR: "no finite response to the requested loading (a stress-controlled path "
    "beyond the peak strength, a stress held past the point where it can be held, or a "
    "singular control)",
    CONTACT_LOST: "a contact went into tension beyond its adhesive strength "
    "(f_n + f_ad <= 0); the static hypothesis cannot carry it (in compression it is an "
    "overshoot of an explicit step too coarse for the path, seen at the reversals of "
    "cycles with a few steps each: try twice the steps; mm.simulate does so by itself, "
    "see its refine argument)",
    VOID_RATIO: "the void ratio left [0.16, 1.66), where the coordination number "
    "13.28 - 8 e is between 12 (the most a sphere can have among spheres of its size) and 0",
}
#: a short name of each status, for summaries
STATUS_NAME = {
    OK: "ok",
    SINGULAR: "singular",
    CONTACT_LOST: "contact lost",
    VOID_RATIO: "void ratio",
}


@dataclass(frozen=True)
class Config:
    """Static (non-traced) settings of a simulation; one compile per distinct Config."""

    rule: str = "axisym-32"
    scheme: str = "heun"
    bonded: bool = False  # False: clean sand, no bond arithmetic at all
    bender: bool = True  # compute the bender-element G at every step
    history: bool = False  # also return per-orientation histories
    correct: bool = True  # consistency correction after each step (see below)
    coordination: Callable = coordination_number
    # loading programmes with reversals (``Scene.reverses``): contacts that start a step
    # inside their yield surface and reach it part-way through slide with the flow
    # direction of the surface (contact.tangent's flow_at_yield; docs/numerics.md 2.3)
    reloading: bool = False
    # the programme is symmetric under the reflection x3 -> -x3 (Scene.mirror_symmetric,
    # 3D rules): the orientations of each mirror pair carry the same state, so one of
    # them is integrated and the homogenised sums take in its image (half the work)
    mirror: bool = False
    # maps of the axes (micromech.symmetry.AXIS_MAPS) that leave the programme and the
    # rule unchanged (Scene.symmetries): the homogenised sums are averaged over the
    # group they generate (with ``mirror``, mirror-3's with them), so that round-off
    # cannot grow into a break of the symmetry at a bifurcation (docs/stability.md D10)
    symmetric: tuple[str, ...] = ()
    # with ``symmetric``: integrate one orientation of each orbit of those maps as well
    # (their images carry the same state, as mirror pairs do): a quarter of a
    # gauss-NxM rule for simple shear
    reduce: bool = False
    # the programme can have stress-driven steps (``Scene.stress_controlled``): the step
    # checks for a stress-controlled load past the strength (D12 of docs/stability.md)
    # and, in every step, for a loss of control (D13); False, for a strain-driven
    # programme, leaves those checks out of the program
    stress_control: bool = True
    # the step's value from its unrolled program (step: forward runs ~20 % faster);
    # False: from the looped one, which its derivatives use either way, so that a
    # program that is only ever differentiated (calibration's Jacobian) traces one
    # program of the step instead of two (0.9 s of its trace)
    unroll: bool = True

    def __post_init__(self):
        get_rule(self.rule)  # raises a clear ValueError for unknown rules
        if self.mirror and mirror_half(self.rule) is None:
            raise ValueError(
                f"mirror=True needs a 3D rule closed under the reflection x3 -> -x3; "
                f"{self.rule!r} is not (gauss-NxM with M even and bazant-oh-74 are)"
            )
        for name in self.symmetric:
            if not symmetry.rule_closed(self.rule, name):  # (an unknown name raises)
                raise ValueError(
                    f"symmetric={self.symmetric!r} needs a 3D rule closed under {name}; "
                    f"{self.rule!r} is not"
                )
        if self.reduce and not self.symmetric:
            raise ValueError("reduce=True needs the maps to reduce by in symmetric")
        if self.scheme not in ("euler", "heun"):
            raise ValueError(f"unknown scheme {self.scheme!r}; allowed: 'euler', 'heun'")

    @property
    def averaged_over(self) -> tuple[str, ...]:
        """The maps over whose group the homogenised sums are averaged: mirror-3 with
        ``mirror``, and ``symmetric``."""
        own = ("mirror-3",) if self.mirror else ()
        return own + tuple(n for n in self.symmetric if n not in own)

    @property
    def reduced_by(self) -> tuple[str, ...]:
        """The maps whose orbits the integrated orientations represent."""
        if self.reduce:
            return self.averaged_over
        return ("mirror-3",) if self.mirror else ()

    @property
    def orientations(self) -> Rule:
        """The rule integrated: the mirror half with ``mirror``, one orientation of each
        orbit with ``reduce``."""
        names = self.reduced_by
        return symmetry.reduced_rule(self.rule, names) if names else get_rule(self.rule)

    @property
    def kinematics(self) -> Kinematics:
        return AXISYM if get_rule(self.rule).axisymmetric else VOIGT


class Controls(NamedTuple):
    """Per-step control rows, leading axis = step. Row i reads
    A_sigma[i] . d sigma + A_eps[i] . d eps = r_i, with
    r_i = (target_i - value_i) * fraction if absolute[i] else target_i * share.

    Absolute rows aim at the segment's end value from wherever the state is, so any
    error of a step (for instance the consistency correction's extra strain) is taken
    back by the following steps instead of accumulating."""

    A_sigma: jnp.ndarray  # (N, k, k)
    A_eps: jnp.ndarray  # (N, k, k)
    target: jnp.ndarray  # (N, k), MPa or strain
    absolute: jnp.ndarray  # (N, k) bool
    share: jnp.ndarray  # (N,) this step's share of its segment
    fraction: jnp.ndarray  # (N,) this step's share of what is left of its segment
    # the rows of an undrained programme once its pore water has cavitated (not per step)
    cavitation: Cavitation | None = None


class Cavitation(NamedTuple):
    """Where the pore water of an undrained programme cavitates (``scenes.Scene``'s
    ``cavitation``, :func:`scenes.build_cavitation`): a step that starts with the pore
    pressure at its floor u = -U, sigma'_r at ``level`` = sigma'_r0 + U, runs the drained rows
    ``A_sigma``, ``A_eps`` (sigma'_r held there) while the sample has expanded (the
    cavities are open, eps_v < 0) or where the undrained step before went past the
    floor; the rows ``held`` aim at ``level`` from wherever the state is (the overshoot
    of the step that crossed it is taken back at once), the others are the step's own.
    Once the sample has contracted back to its volume the undrained rows hold again."""

    A_sigma: jnp.ndarray  # (k, k)
    A_eps: jnp.ndarray  # (k, k)
    held: jnp.ndarray  # (k,) bool
    level: jnp.ndarray  # () sigma'_r where u = -U (MPa)
    radial: jnp.ndarray  # (k,): radial . sigma = sigma'_r


#: relative tolerance on sigma'_r at the floor of u (:class:`Cavitation`): the held rows
#: leave it there to round-off
CAVITY_TOL = 1e-9


def controls_of(arrays) -> Controls:
    """:class:`Controls` from the tuple of arrays that ``scenes.build_controls`` gives,
    followed by those of ``scenes.build_cavitation`` where the scene has them."""
    arrays = tuple(arrays)
    cav = Cavitation(*arrays[6:]) if len(arrays) > 6 else None
    return Controls(*arrays[:6], cav)


def cavitated_rows(y: State, ctrl_row, cav: Cavitation | None, crossing, cfg: Config):
    """The control rows (A_sigma, A_eps) and right-hand side r of the step that starts at
    ``y``: ``ctrl_row``'s, or the drained rows of ``cav`` where the pore water has
    cavitated (:class:`Cavitation`) or where ``crossing`` (the step is expected to take
    u past its floor, :func:`integrate`)."""
    r = control_increment(y, ctrl_row)
    A_s, A_e = ctrl_row[0], ctrl_row[1]
    if cav is None:
        return A_s, A_e, r
    s_r = jnp.sum(cav.radial * y.sigma)
    eps_v = jnp.sum(jnp.asarray(cfg.kinematics.vol, y.eps.dtype) * y.eps)
    floor = cav.level * (1.0 - CAVITY_TOL)
    cavitated = ((s_r >= floor) & (eps_v < 0)) | (s_r > cav.level * (1.0 + CAVITY_TOL)) | crossing
    value = contract("ij,j->i", cav.A_sigma, y.sigma)
    r_cav = jnp.where(cav.held, cav.level - value, r)
    return (
        jnp.where(cavitated, cav.A_sigma, A_s),
        jnp.where(cavitated, cav.A_eps, A_e),
        jnp.where(cavitated, r_cav, r),
    )


class State(NamedTuple):
    sigma: jnp.ndarray  # effective stress, reduced coordinates (MPa), (k,)
    eps: jnp.ndarray  # strain, compression positive, (k,)
    contacts: cl.ContactState  # batched over orientations
    w_plastic: jnp.ndarray  # plastic work per unit volume (MPa), ()
    status: jnp.ndarray  # int32, see STATUS_TEXT


class Frame(NamedTuple):
    """What is recorded at each output state."""

    sigma: jnp.ndarray
    eps: jnp.ndarray
    void_ratio: jnp.ndarray
    w_plastic: jnp.ndarray
    status: jnp.ndarray
    G: jnp.ndarray | None  # bender-element shear modulus (MPa)
    bond_ratio: jnp.ndarray | None  # mean f_ad / f_ad0
    contacts: cl.ContactState | None  # per orientation, with history
    force: jnp.ndarray | None  # per-orientation contact forces (N), with history
    f_ad: jnp.ndarray | None  # per-orientation adhesive forces (N), with history


class _Geometry(NamedTuple):
    normals: jnp.ndarray  # (N, d)
    weights: jnp.ndarray  # (N,)
    T: jnp.ndarray  # (N, d, k) traction matrices
    S: jnp.ndarray  # (N, k, d) strain matrices
    # the moments of the elastic compliance: sum_a w_a S_a Ce_a T_a =
    # sum_a (c_n,a P_a + c_t,a Q_a), with Ce_a = c_n n n^T + c_t (I - n n^T)
    P: jnp.ndarray  # (N, k, k) w S n n^T T
    Q: jnp.ndarray  # (N, k, k) w S (I - n n^T) T


def geometry(rule: Rule, kin: Kinematics, dtype) -> _Geometry:
    n = jnp.asarray(rule.normals, dtype)
    w = jnp.asarray(rule.weights, dtype)
    T = jax.vmap(lambda x: traction_matrix(x, kin))(n)
    S = jnp.swapaxes(T, 1, 2) / jnp.asarray(kin.W, dtype)[None, :, None]
    wS = w[:, None, None] * S
    Sn = contract("akd,ad->ak", wS, n)
    nT = contract("ad,adk->ak", n, T)
    P = Sn[:, :, None] * nT[:, None, :]
    Q = contract("akd,adj->akj", wS, T) - P
    return _Geometry(n, w, T, S, P, Q)


class _Packing(NamedTuple):
    e: jnp.ndarray
    N_V: jnp.ndarray
    cf: jnp.ndarray
    gamma: jnp.ndarray
    tau: jnp.ndarray
    q_sig: jnp.ndarray
    q_v: jnp.ndarray
    p: jnp.ndarray


def packing_state(sigma, eps, e0, mat: Material, cfg: Config) -> _Packing:
    kin = cfg.kinematics
    sand = mat.sand
    e = void_ratio_of(e0, jnp.sum(jnp.asarray(kin.vol, eps.dtype) * eps))
    e_ok = clip(e, 1e-6, E_MAX_PACKING - 1e-6)
    N_V = contact_density(e_ok, sand.d50, cfg.coordination)
    cf = 3.0 / (N_V * sand.d50)
    gamma = dlog_density_dvol(e_ok, cfg.coordination)
    p = jnp.sum(jnp.asarray(kin.mean, sigma.dtype) * sigma)
    above = p > P_FLOOR
    p_safe = jnp.where(above, p, P_FLOOR)
    e_c = sand.e_ref - sand.lambda_csl * jnp.log(p_safe / sand.p_ref)
    e_c = jnp.maximum(e_c, 1e-3)
    tau = (e_c / e_ok) ** sand.m * jnp.tan(sand.phi_mu)
    mean = jnp.asarray(kin.mean, sigma.dtype)
    q_sig = jnp.where(above, -tau * sand.m * sand.lambda_csl / (p_safe * e_c), 0.0) * mean
    q_v = tau * sand.m * (1.0 + e_ok) / e_ok
    return _Packing(e, N_V, cf, gamma, tau, q_sig, q_v, p)


def symmetrised(x, cfg: Config):
    """A homogenised sum (Voigt vector or matrix) averaged over the images of the
    group of ``cfg``'s symmetries: over the mirror half of a rule (``mirror``) this
    adds the images of its orientations, (x + R x R) / 2 with R the reflection
    x3 -> -x3 (the half's weights are the pairs'); over a whole rule (``symmetric``) it
    removes the part that breaks the symmetry, round-off only, until a bifurcation
    would let it grow. ``x`` itself when there is none."""
    return symmetry.average(x, cfg.averaged_over)


def _grout(mat, cfg):
    return mat.grout if cfg.bonded else None


def contact_forces(sigma, pk: _Packing, geo: _Geometry):
    return pk.cf * contract("adk,k->ad", geo.T, sigma)


def normal_and_shear(f, normals):
    """(f_n, T, t) of every contact: normal force, shear force (round-off taken as none,
    :func:`contact.shear_force`) and its direction, for forces ``f`` (N, d)."""
    f_n = contract("ad,ad->a", normals, f)
    T, t = cl.shear_force(f_n, f - f_n[:, None] * normals)
    return f_n, T, t


def _tangents(sigma, contacts, pk, geo, mat, cfg):
    f = contact_forces(sigma, pk, geo)
    law = functools.partial(cl.tangent, flow_at_yield=cfg.reloading)
    tg = jax.vmap(law, in_axes=(0, 0, 0, None, None, None))(
        geo.normals, f, contacts, pk.tau, mat.sand, _grout(mat, cfg)
    )
    return f, tg


class _Increment(NamedTuple):
    dsigma: jnp.ndarray
    deps: jnp.ndarray
    dslip: jnp.ndarray
    ddisp: jnp.ndarray | None
    dpath: jnp.ndarray | None
    dwp: jnp.ndarray


def control_increment(y: State, ctrl_row):
    """The right-hand side r of the control rows for the step that starts at ``y``."""
    A_s, A_e, target, absolute, share, fraction = ctrl_row
    value = contract("ij,j->i", A_s, y.sigma) + contract("ij,j->i", A_e, y.eps)
    return jnp.where(absolute, (target - value) * fraction, target * share)


def _tied_zeros(shapes, like):
    """Zeros of ``shapes`` (a pytree of ShapeDtypeStructs) tied to the traced scalar
    ``like``: a loop's carry that starts from them is traced like its inputs, so that
    jvp and vmap transform the loop's body once."""
    return jax.tree_util.tree_map(
        lambda z: jnp.zeros(z.shape, z.dtype) + (like * 0).astype(z.dtype), shapes
    )


def _materialised(fn, like):
    """``fn()``, computed in a loop of two trips, as the step's looped program (the one
    its derivatives take) does: a loop's outputs are materialised once, where XLA would
    fuse their tangent chains into every consumer and compute them again there. For the
    contact law (``_tangents``) that made the gradient benchmark 13-20 % faster with one
    thread, for the cost of evaluating the law twice (session 19, docs/performance.md).
    ``like``: a traced scalar (:func:`_tied_zeros`)."""
    return jax.lax.fori_loop(0, 2, lambda i, carry: fn(), _tied_zeros(jax.eval_shape(fn), like))


def _increment(
    y: State, A_s, A_e, r, e0, mat, geo, cfg, loops: bool = True
) -> tuple[_Increment, tuple]:
    kin = cfg.kinematics
    dtype = y.sigma.dtype
    pk = packing_state(y.sigma, y.eps, e0, mat, cfg)
    tangents = functools.partial(_tangents, y.sigma, y.contacts, pk, geo, mat, cfg)
    f, tg = _materialised(tangents, y.sigma[0]) if loops else tangents()
    vol = jnp.asarray(kin.vol, dtype)
    gf = contract("ad,ad->a", tg.g, f)
    wS = (3.0 / mat.sand.d50) * geo.weights[:, None, None] * geo.S  # (N, k, d)
    # the elastic part of the homogenised compliance from the geometry's moments (no
    # per-orientation matrix products), and of b: sum_a wS_a Ce_a f_a = D_el sigma
    D_el = (
        (3.0 / mat.sand.d50)
        * pk.cf
        * (contract("a,akj->kj", tg.c_n, geo.P) + contract("a,akj->kj", tg.c_t, geo.Q))
    )
    b_el = symmetrised(-pk.gamma * contract("kj,j->k", D_el, y.sigma), cfg)
    D_el = symmetrised(D_el, cfg)
    Tdsig_of = lambda ds: contract("adk,k->ad", geo.T, ds)  # noqa: E731
    zeros_k = jnp.zeros(kin.k, dtype)

    def solve(D, b, g):
        dsigma, deps = solve_mixed(D, b, vol, A_s, A_e, zeros_k, r)
        deps_v = jnp.sum(vol * deps)
        df = pk.cf * Tdsig_of(dsigma) - pk.gamma * f * deps_v
        dtau = jnp.sum(pk.q_sig * dsigma) + pk.q_v * deps_v
        num = contract("ad,ad->a", g, df) + tg.c_tau * dtau
        return dsigma, deps, df, num, (D, b)

    # Active set in three passes (MODEL.md section 5, docs/numerics.md):
    # 0. the elastic response (D_el, b_el); a contact whose yield function F it takes
    #    from F_0 <= 0 through 0 (F_0 + trial > 0, also from slightly inside: the
    #    explicit steps leave contacts a little off the surface either way) loads
    #    plastically over the part of the step after it reaches the surface,
    #    w = (F_0 + trial) / trial of it;
    # 1. the elastic-plastic solve with those shares;
    # 2. verification: a contact of the plastic set whose coupled solution unloads it
    #    (num < 0) would get a negative slip and carry its (huge, near saturation)
    #    plastic compliance with the wrong sign; it is dropped and the system solved
    #    once more (defect D2 of docs/stability.md).
    # The shares make the step continuous in the state and the parameters where a
    # contact starts to slide (an all-or-nothing set would jump there, and with it the
    # gradients that calibration uses). Pass 1 decides only which contacts stay in the
    # set, a choice without a derivative: it is computed without tangents.
    tol = YIELD_TOL * (tg.f_hat * pk.tau + 1e-30)
    _, _, df0, num0, _ = solve(D_el, b_el, tg.g)
    # a contact without a shear force sits on the apex of its yield cone
    # |f_t| = f^_n kappa, where F grows by |df_t|; it slides along the direction of its
    # shear-force increment, taken from the elastic response (docs/stability.md D11)
    # (a shear-force increment of round-off, as under isotropic loading, has none)
    dfn = contract("ad,ad->a", geo.normals, df0)
    dft = df0 - dfn[:, None] * geo.normals
    sq = contract("ad,ad->a", dft, dft)
    size = jnp.sqrt(jnp.where(sq > 0, sq, 1.0))
    real = tg.free & (sq > 0) & cl.shear_is_real(dfn, size)
    tv = jnp.where(real[:, None], dft / size[:, None], 0.0)  # zero for the others
    num0 = num0 + jnp.where(real, size, 0.0)  # + tv . df
    pos = num0 > 0
    w1 = jnp.where(pos, clip((tg.yield_f + tol + num0) / jnp.where(pos, num0, 1.0), 0.0, 1.0), 0.0)
    # the plastic parts of D and b as sums of rank-one terms u_a v_a^T: with
    # d(delta)_a = A_a d sigma + beta_a d eps_v,
    # A_a = cf Ce_a T_a + w_a m_a (cf g_a T_a + c_tau q_sig) / H_a and
    # beta_a = -gamma Ce_a f_a + w_a m_a (-gamma g_a . f_a + c_tau q_v) / H_a,
    # D = sum_a wS_a A_a = D_el + sum_a u_a v_a^T with u_a = w_a wS_a m_a / H_a
    # (m and g with tv for the contacts without a shear force)
    plastic = (
        contract("akd,ad->ak", wS, tg.m + tv),
        pk.cf * contract("ad,adk->ak", tg.g + tv, geo.T) + tg.c_tau[:, None] * pk.q_sig,
        -pk.gamma * gf + tg.c_tau * pk.q_v,
        tg.g + tv,
        tg.H,
    )

    def plastic_solve(w, wSm, v, s_v, g, H):
        u = (w / H)[:, None] * wSm
        D = symmetrised(D_el + contract("ak,aj->kj", u, v), cfg)
        b = symmetrised(b_el + contract("ak,a->k", u, s_v), cfg)
        return solve(D, b, g)

    if loops:
        # passes 1 and 2 as a loop of one solve (the programs that differentiate the
        # step: the loop's boundary keeps XLA from fusing the tangent chains of its
        # inputs into every consumer, where they would be computed again; pass 1's
        # tangent is computed, unused); the solution's carry starts as zeros tied to w1,
        # so that jvp and vmap transform the body once
        def plastic_pass(i, carry):
            sol = plastic_solve(carry[0], *plastic)
            return jnp.where(i == 0, jnp.where(sol[3] > 0, carry[0], 0.0), carry[0]), sol

        sol0 = _tied_zeros(jax.eval_shape(plastic_solve, w1, *plastic), w1[0])
        w, sol = jax.lax.fori_loop(0, 2, plastic_pass, (w1, sol0))
    else:
        num1 = plastic_solve(*jax.lax.stop_gradient((w1, *plastic)))[3]
        w = jnp.where(num1 > 0, w1, 0.0)
        sol = plastic_solve(w, *plastic)
    dsigma, deps, df, num, tangent = sol
    m = tg.m + tv
    dslip = w * jnp.maximum(num, 0.0) / tg.H
    ddisp = cl.elastic_displacement(geo.normals, tg.c_n, tg.c_t, df) + m * dslip[:, None]
    fm = contract("ad,ad->a", f, m)  # work of the force on the flow, per unit slip
    if cfg.reloading:
        # ... at the yield surface, where the contact slides (T = f^_n kappa there):
        # with the surface's dilatancy and the start's T, the work of a contact that
        # starts inside would lack T - f^_n kappa = F < 0, and could be negative
        fm = fm + jnp.maximum(-tg.yield_f, 0.0)
    dwp = pk.N_V * jnp.sum(geo.weights * fm * dslip)
    if cfg.bonded:
        dn = contract("ad,ad->a", geo.normals, ddisp)
        dpath = cl.safe_norm(ddisp - dn[:, None] * geo.normals)
    else:
        ddisp = dpath = None
    bad = ~(jnp.all(jnp.isfinite(dsigma)) & jnp.all(jnp.isfinite(deps)))
    # no consistent active set: a contact that the plastic solution unloads (dropped in
    # pass 2) is loaded by the solution without it. Under stress control that is a
    # limit point (D12 of docs/stability.md): the plastic solution has crossed it and
    # reverses every sliding contact, and the solution without them is the elastic
    # response of a sample that is past its strength (the caller refuses such a
    # stress-driven step, :func:`_stress_driven`)
    # Only a dropped contact whose shear force is above DROPPED_MOBILISED of its
    # friction counts: near an isotropic state on a soft sliding stiffness there is no
    # consistent active set either (every contact on the apex of its cone: pass 1
    # slides them all, their soft slip reverses their shear increments, and the elastic
    # solution loads them again), with every contact far from its friction (an
    # oedometer refused at its first step: docs/stability.md section 1, session 24)
    # (read only by the checks of stress control: a strain-driven programme traces none)
    dropped_loading = floor_set = jnp.zeros((), bool)
    if cfg.stress_control:
        _, T, _ = normal_and_shear(f, geo.normals)
        mobilised = T > DROPPED_MOBILISED * tg.f_hat * pk.tau
        dropped_loading = jnp.any((w1 > 0) & (w == 0) & (num > 0) & mobilised)
        floor_set = _set_by_the_floor(deps, plastic_solve, w, plastic, tg, cfg)
    # the control lost: past a point where the rows no longer fix a finite response of
    # the tangent (refused in any step of such a programme, :func:`_lost_control`), or
    # where the response is the floor's on the plastic modulus (:func:`_set_by_the_floor`)
    lost = _lost_control(tangent, (D_el, b_el), vol, A_s, A_e, cfg) | floor_set
    aux = (pk, f, tg, bad, tangent, dropped_loading, lost)
    return _Increment(dsigma, deps, dslip, ddisp, dpath, dwp), aux


def _apply(y: State, inc: _Increment, scale, mat, geo, cfg) -> State:
    c = y.contacts
    slip = c.slip + scale * jnp.maximum(inc.dslip, 0.0)
    if cfg.bonded:
        disp = c.disp + scale * inc.ddisp
        path = c.path_t + scale * inc.dpath
        rho = jax.vmap(cl.equivalent_displacement, in_axes=(0, 0, 0, None))(
            geo.normals, disp, path, mat.grout
        )
        contacts = cl.ContactState(slip, disp, path, jnp.maximum(c.rho_max, rho))
    else:
        contacts = cl.ContactState(slip)
    return State(
        y.sigma + scale * inc.dsigma,
        y.eps + scale * inc.deps,
        contacts,
        y.w_plastic + scale * inc.dwp,
        y.status,
    )


@functools.cache
def _orbit_1313_geometry(cfg: Config):
    """homogenisation.shear_1313_geometry of each integrated orientation averaged over
    the images of its orbit (``cfg.reduce``), in NumPy: constants of the program, one
    term per orientation whatever the group's size."""
    normals = np.asarray(cfg.orientations.normals, float)
    maps = symmetry.group3(cfg.reduced_by)
    parts = [shear_1313_geometry(normals @ np.asarray(M).T, cfg.kinematics) for M in maps]
    return tuple(np.mean([p[i] for p in parts], axis=0) for i in (0, 1))


def _frame(y: State, pk: _Packing, f, tg, mat, geo, cfg) -> Frame:
    G = bond = None
    if cfg.bender:
        if cfg.reduce:  # each orientation stands for its orbit: C_1313 of its images
            a, b = (jnp.asarray(x, geo.normals.dtype) for x in _orbit_1313_geometry(cfg))
        else:
            a, b = shear_1313_geometry(geo.normals, cfg.kinematics)
        c1313 = shear_1313_compliance(a, b, tg.c_n, tg.c_t)
        C = 9.0 / (pk.N_V * mat.sand.d50**2) * jnp.sum(geo.weights * c1313)
        G = 1.0 / (4.0 * C)
    if cfg.bonded:
        # (no bonds, f_ad0 = 0, as in the clean members of a batch run with bond
        # arithmetic: 0, as for clean sand (observables.user_columns), where 0 / 0 was NaN)
        has = mat.grout.fad0 > 0
        bond = jnp.where(
            has, jnp.sum(geo.weights * tg.f_ad) / jnp.where(has, mat.grout.fad0, 1.0), 0.0
        )
    hist = force = fad = None
    if cfg.history:
        hist, force = y.contacts, f
        fad = tg.f_ad
    return Frame(y.sigma, y.eps, pk.e, y.w_plastic, y.status, G, bond, hist, force, fad)


def _stress_driven(ctrl_row, r):
    """Whether every control row that moves in this step is a stress row (no strain in
    it): a stress-controlled step, which has no solution past a limit point."""
    A_e = ctrl_row[1]
    moving = r != 0
    stress_row = jnp.all(A_e == 0, axis=1)
    return jnp.any(moving) & jnp.all(jnp.where(moving, stress_row, True))


def _unstable(inc: _Increment, cfg: Config):
    """Whether a step has negative second-order work, d sigma : d eps < 0. In a
    stress-driven step (:func:`_stress_driven`) its load has passed a limit point, where
    no stress-controlled path goes on, and the explicit step has crossed to a spurious
    branch (defect D9 of docs/stability.md: q = -80 kPa reached with eps_a at +17 %).
    Such a step is refused as SINGULAR, as a non-finite solve is, and so is one without
    a consistent active set (D12, :func:`_increment`). A strain-driven step (softening
    under strain control) is never refused here."""
    W = jnp.asarray(cfg.kinematics.W, inc.dsigma.dtype)
    work = jnp.sum(W * inc.dsigma * inc.deps)
    size = jnp.sqrt(jnp.sum(W * inc.dsigma**2) * jnp.sum(W * inc.deps**2))
    return work < -UNSTABLE_TOL * size


def _lost_control(tangent, elastic, vol, A_s, A_e, cfg: Config):
    """Whether the step's tangent is past a loss of control (D13 of
    docs/stability.md): the control rows, which fixed a finite response of the elastic
    tangent at the same state, have passed a point where they fix none. There a stress
    held in a step that moves a strain can no longer be held (the stiffness of the
    held directions at the driven strains has lost its positive determinant), and
    beyond it the explicit step follows a spurious branch of the linearised problem (a
    held shear stress whose shear strain reversed).

    The test: P = :func:`_linalg.bordered_control` of the tangent, singular where the
    step's matrix K is, restricted to the Voigt vectors the programme's symmetries
    leave unchanged (``cfg.averaged_over``, basis B, the border's component with it),
    has det((P_el B)^T P B) < 0, with P_el the elastic tangent's: the restriction has
    passed through singular (det(P_el^T P) = det P_el det P without symmetries). Where
    the symmetric path passes a bifurcation into a mode the symmetries exclude (D10),
    the restriction stays regular and the path is followed, as it is without the
    check. Softening under strain control changes no sign (the compliance passes
    through infinity there), and a step without a stress row on that subspace (pure
    strain control there) is not checked: there P is singular where the compliance
    is (an infinitely stiff mode), which D10's bifurcation of simple shear passes.
    Checked in every step of a programme with stress-driven steps
    (``cfg.stress_control``) and in none of a strain-driven one, which compiles none
    of it."""
    if not cfg.stress_control:
        return jnp.zeros((), bool)
    dtype = vol.dtype
    B_sym, B = (jnp.asarray(x, dtype) for x in _control_basis(cfg))
    P, P_el = (
        contract("ij,jk->ik", jax.lax.stop_gradient(bordered_control(D, b, vol, A_s, A_e)), B)
        for D, b in (tangent, elastic)
    )
    # (the real part: a complex step, micromech.complex_step, perturbs it by i h only)
    det = jnp.real(det_small(contract("ji,jk->ik", P_el, P)))
    # a stress row on the symmetric subspace: the rows' stress parts on its vectors (a
    # row that holds a stress the symmetries keep at zero, sigma_13 of a mirror-3
    # programme, has none there: with strain rows alone the step is under pure strain
    # control on that subspace, and is not checked; the tolerance is for the round-off
    # of the basis)
    on_sym = contract("ij,jk->ik", A_s, B_sym)
    size = jnp.maximum(jnp.max(jnp.abs(A_s)), jnp.max(jnp.abs(A_e)))
    stress_row = jnp.any(jnp.abs(on_sym) > STRESS_ROW_TOL * size)
    return stress_row & (det < 0)


def _set_by_the_floor(deps, plastic_solve, w, plastic, tg, cfg: Config):
    """Whether the step's strain is set by the floor on the plastic modulus (D15 of
    docs/stability.md): the step solved again with the floored contacts' H doubled
    (``contact.H_FLOOR``: their own modulus is below the floor, down to zero at
    saturation) changes the strain by more than FLOOR_SET_TOL of it. A response that
    follows the floor has no finite limit as the floor goes to zero: where the control
    rows leave that contact's sliding free (a held stress it loads, at or past its
    strength), the explicit step gives a strain of the floor's choosing, as large as
    1 / H_FLOOR makes it (fuzz case 60 of seed 0: lateral strains of +-4986 % under
    held stresses, with status 0). Where the rows fix it (a driven strain), the
    contact's slip is the kinematics', and doubling H changes nothing."""
    # (a test without a derivative: no tangent arithmetic for it)
    deps, w, plastic = jax.lax.stop_gradient((deps, w, plastic))
    floored = tg.floored & (w > 0)
    W = jnp.asarray(cfg.kinematics.W, deps.dtype)

    def changed(_):
        H2 = jnp.where(floored, 2.0 * plastic[4], plastic[4])
        deps2 = plastic_solve(w, *plastic[:4], H2)[1]
        # (the real parts: a complex step, micromech.complex_step, perturbs them by i h)
        change, size = (real_part(jnp.sum(W * x**2)) for x in (deps2 - deps, deps))
        return change > FLOOR_SET_TOL**2 * size

    # (solved again only where a floored contact slides: in a single run the other
    # steps skip it; under vmap, a batch, both branches are computed)
    return jax.lax.cond(jnp.any(floored), changed, lambda _: jnp.zeros((), bool), None)


@functools.cache
def _control_basis(cfg: Config):
    """(B_sym, B) of :func:`_lost_control`, in NumPy: an orthonormal basis (k, m) of the
    Voigt vectors ``cfg``'s symmetries leave unchanged (all of them without symmetries)
    and its extension (k + 1, m + 1) by the bordered matrix's last component."""
    k = cfg.kinematics.k
    B_sym = (
        symmetry.invariant_basis(cfg.averaged_over) if k == 6 and cfg.averaged_over else np.eye(k)
    )
    m = B_sym.shape[1]
    return B_sym, np.block([[B_sym, np.zeros((k, 1))], [np.zeros((1, m)), np.ones((1, 1))]])


def _past_strength(f, pk: _Packing, tg, geo: _Geometry, cfg: Config):
    """Whether a contact of clean sand carries more than its friction at the start of
    the step, T > f^_n tan(phi_p) (by more than PAST_STRENGTH_TOL of it). No slip can
    bring it back (the hardening saturates at tan phi_p), so the stress is past the
    strength of its plane: a stress-driven step that got there has crossed the limit
    point within one step, too coarse for :func:`_increment`'s check to see it (D12).
    With bonds such contacts are the model's own (bond damage lowers f^_n under a
    sliding contact, :func:`consistency_correction`), and none is refused."""
    if cfg.bonded:
        return jnp.zeros((), bool)
    _, T, _ = normal_and_shear(f, geo.normals)
    return _beyond_friction(T, tg.f_hat, pk.tau)


def _ends_past_strength(new: State, e0, mat: Material, geo: _Geometry, cfg: Config):
    """:func:`_past_strength` of the state a step ends at (the check the next step
    would make at its start, made one step earlier)."""
    if cfg.bonded:
        return jnp.zeros((), bool)
    pk = packing_state(new.sigma, new.eps, e0, mat, cfg)
    f_n, T, _ = normal_and_shear(contact_forces(new.sigma, pk, geo), geo.normals)
    return _beyond_friction(T, f_n, pk.tau)


def _beyond_friction(T, f_hat, tau):
    """Whether a contact's shear force exceeds its friction f^_n tan(phi_p) by more than
    PAST_STRENGTH_TOL of it (:func:`_past_strength`)."""
    return jnp.any(T > (1.0 + PAST_STRENGTH_TOL) * f_hat * tau)


def _check(y: State, pk: _Packing, tg, bad) -> jnp.ndarray:
    status = jnp.where(bad, SINGULAR, OK)
    status = jnp.where(jnp.any(tg.f_hat <= 0.0), CONTACT_LOST, status)
    # (below E_MIN_PACKING a grain would touch more than 12 others: packing.check_void_ratio)
    status = jnp.where((pk.e < E_MIN_PACKING) | (pk.e >= E_MAX_PACKING), VOID_RATIO, status)
    return jnp.where(y.status != OK, y.status, status).astype(jnp.int32)


def consistency_correction(
    y: State, slip_step, tangent, controls, e0, mat: Material, geo: _Geometry, cfg: Config
) -> State:
    """Return every contact to its yield surface at the end of a step.

    The explicit step linearises a hardening law that saturates (kappa -> tan phi_p),
    so it under-estimates the slip a contact needs to carry its new force. Because the
    forces follow from the stress (static hypothesis), the slip consistent with them is
    known in closed form (:func:`contact.slip_for_ratio`); the missing slip is added,
    with its plastic displacement along the flow direction and the strain it makes.
    That strain is not simply added: it is taken as a residual and redistributed with
    the step's tangent (``M``, the mixed-control matrix) so that every control row
    still holds (an undrained test stays at constant volume, a held stress stays held):
    one Newton correction of the implicit step. The scheme does not drift off the yield
    surface and does not accumulate error.

    Close to saturation (T / f^_n -> tan phi_p) the consistent slip is infinitely
    sensitive to the force, so the correction is capped at CORRECTION_CAP times the
    slip the step itself predicted: it removes the drift of the hardening phase and
    cannot turn a round-off in stress into a runaway strain at the critical state.
    """
    pk = packing_state(y.sigma, y.eps, e0, mat, cfg)
    f = contact_forces(y.sigma, pk, geo)
    n = geo.normals
    f_n, T, t = normal_and_shear(f, n)
    c = y.contacts
    f_ad = cl.adhesive_force(c.rho_max, mat.grout) if cfg.bonded else 0.0
    f_hat = f_n + f_ad
    pos = f_hat > 0
    f_hat_safe = jnp.where(pos, f_hat, 1.0)
    ratio = jnp.where(pos, T / f_hat_safe, 0.0)
    reachable = pos & (ratio < pk.tau * (1.0 - 1e-9))
    f_star = f_n + mat.grout.xi * f_ad if cfg.bonded else f_n
    k_p, _ = cl.plastic_stiffness(f_star, mat.sand)
    need = cl.slip_for_ratio(ratio, f_hat_safe, pk.tau, k_p)
    cap = CORRECTION_CAP * jnp.maximum(slip_step, 0.0)
    # Beyond saturation (ratio >= tan phi_p, where bond damage has lowered f^_n under a
    # sliding contact) no slip is consistent; such a contact gets none here, and the
    # correction fades out smoothly over the last part of the ratio before it, so that
    # it does not jump from the cap to nothing there (a jump of the whole path with the
    # parameters). The widths are measured choices (docs/numerics.md section 2):
    # - bonded, SATURATION_TAPER_BONDED = 20 %: each orientation's fade is a step of the
    #   homogenised response in the parameters, and over 1 % or 10 % of the ratio these
    #   steps made the grouted misfit a staircase on which Levenberg-Marquardt stalled
    #   (twin fit 7-13 % off, standard errors 7-8 from the truth); over 20 % it is smooth
    #   and the twin recovers the truth within one standard error. The grouted peak at
    #   800 steps is 2-3 % higher than with 1 % (30 %: 3.5-5 %, and slower convergence
    #   with the steps); giving beyond-saturation contacts the cap instead lowers it by
    #   9 %: the grouted response depends on this treatment, which a tangent with the
    #   damage in it would remove;
    # - clean, SATURATION_TAPER = 1 %: no contact of clean sand goes beyond saturation,
    #   and the correction close to it is what keeps coarse steps accurate (max q error
    #   of 50 steps 7.6e-4 of the peak; 1.1e-2 with a 30 % fade).
    # (by the value of f_ad0, so that bond arithmetic with f_ad0 = 0 stays clean sand)
    width = (
        jnp.where(mat.grout.fad0 > 0, SATURATION_TAPER_BONDED, SATURATION_TAPER)
        if cfg.bonded
        else SATURATION_TAPER
    )
    x = clip((1.0 - ratio / pk.tau) / width, 0.0, 1.0)
    taper = x * x * (3.0 - 2.0 * x)  # smoothstep: no kink where the fade starts or ends
    extra = jnp.where(reachable, taper * clip(need - c.slip, 0.0, cap), 0.0)
    m = t + (jnp.tan(mat.sand.phi_0) - ratio)[:, None] * n
    dd = extra[:, None] * m
    extra_eps = (3.0 / mat.sand.d50) * contract("a,akd,ad->k", geo.weights, geo.S, dd)
    extra_eps = symmetrised(extra_eps, cfg)
    D, b = tangent
    A_s, A_e = controls
    vol = jnp.asarray(cfg.kinematics.vol, extra_eps.dtype)
    dsigma, deps = solve_mixed(D, b, vol, A_s, A_e, extra_eps, jnp.zeros_like(extra_eps))
    dwp = pk.N_V * jnp.sum(geo.weights * contract("ad,ad->a", f, dd))
    if cfg.bonded:
        disp = c.disp + dd
        dn = contract("ad,ad->a", n, dd)
        path = c.path_t + cl.safe_norm(dd - dn[:, None] * n)
        rho = jax.vmap(cl.equivalent_displacement, in_axes=(0, 0, 0, None))(
            n, disp, path, mat.grout
        )
        contacts = cl.ContactState(c.slip + extra, disp, path, jnp.maximum(c.rho_max, rho))
    else:
        contacts = cl.ContactState(c.slip + extra)
    ok = jnp.all(jnp.isfinite(dsigma)) & jnp.all(jnp.isfinite(deps))
    dsigma = jnp.where(ok, dsigma, 0.0)
    deps = jnp.where(ok, deps, 0.0)
    return y._replace(
        sigma=y.sigma + dsigma, eps=y.eps + deps, contacts=contacts, w_plastic=y.w_plastic + dwp
    )


PREDICTOR_SCALES = (1.0, 0.5, 0.25, 0.125)


def _predictor_scale(y: State, inc: _Increment, pk: _Packing, f, tg, e0, geo, cfg):
    """The largest s of PREDICTOR_SCALES for which y + s inc keeps every cohesive normal
    force positive and the void ratio in range, estimated linearly from the start of
    the step (forces at the start's contact density and adhesion)."""
    n = geo.normals
    dfn = pk.cf * contract("ad,adk,k->a", n, geo.T, inc.dsigma)
    vol = jnp.asarray(cfg.kinematics.vol, y.eps.dtype)
    ev0, dev = jnp.sum(vol * y.eps), jnp.sum(vol * inc.deps)
    scale = jnp.asarray(PREDICTOR_SCALES[-1], y.sigma.dtype)
    for sc in PREDICTOR_SCALES[-2::-1]:
        e = void_ratio_of(e0, ev0 + sc * dev)
        ok = jnp.all(tg.f_hat + sc * dfn > 0) & (e >= E_MIN_PACKING) & (e < E_MAX_PACKING)
        scale = jnp.where(ok, sc, scale)
    return scale


def step(y: State, ctrl_row, e0, mat: Material, geo: _Geometry, cfg: Config):
    """One load step: returns (new state, frame of the state at the start of the step).

    Two programs of the same step (:func:`_step`): the value is computed with its two
    small loops (Heun's two stages, the active set's plastic passes) unrolled, and its
    derivatives (jvp, and so jacfwd, grad, linearize) with them as loops. On XLA:CPU the
    unrolled step takes about 20 % less time (no while loop left inside the scan's
    body), but its jvp takes 12-16 % more than the looped one's: XLA fuses the stages'
    tangent chains into their consumers and recomputes them there, where a loop
    boundary materialises them once (benchmarks/unroll_ab.py, docs/performance-history.md,
    session 10). The two agree to round-off. ``cfg.unroll=False``: the looped program
    for the value too."""
    if not cfg.unroll:
        return _step(y, ctrl_row, e0, mat, geo, cfg, loops=True)
    return _step_fast(cfg, y, ctrl_row, e0, mat, geo)


@functools.partial(jax.custom_jvp, nondiff_argnums=(0,))
def _step_fast(cfg, y, ctrl_row, e0, mat, geo):
    return _step(y, ctrl_row, e0, mat, geo, cfg, loops=False)


def _step_fast_jvp(cfg, primals, tangents):
    # the looped step's own jvp, over the inputs that have a tangent (symbolic zeros
    # elsewhere: no tangent arithmetic for the controls, e0 or the geometry)
    leaves, tree = jax.tree_util.tree_flatten(primals)
    t_leaves = jax.tree_util.tree_leaves(tangents, is_leaf=_is_symbolic_zero)
    live = [
        not _is_symbolic_zero(t) and jax.dtypes.result_type(t) != jax.dtypes.float0
        for t in t_leaves
    ]

    def looped(*live_leaves):
        it = iter(live_leaves)
        args = [next(it) if on else x for x, on in zip(leaves, live, strict=True)]
        return _step(*jax.tree_util.tree_unflatten(tree, args), cfg, loops=True)

    picked = [x for x, on in zip(leaves, live, strict=True) if on]
    t_picked = [t for t, on in zip(t_leaves, live, strict=True) if on]
    return jax.jvp(looped, picked, t_picked)


_step_fast.defjvp(_step_fast_jvp, symbolic_zeros=True)


def _is_symbolic_zero(x) -> bool:
    return isinstance(x, jax.custom_derivatives.SymbolicZero)


def _step(y: State, ctrl_row, e0, mat: Material, geo: _Geometry, cfg: Config, loops: bool):
    """The step of :func:`step`; ``loops``: Heun's stages and the active set's two
    plastic passes as loops (one compiled copy each) or unrolled.

    The start state is checked (a contact in tension, a void ratio out of range, a
    singular control): a failure freezes the state from there on.

    Heun's scheme evaluates its second tangent at the end of the Euler step. Where that
    point is not admissible (at a reversal a coarse elastic step can overshoot into
    tension: the stiffness is taken at the start, where the contact forces are largest),
    the second tangent is taken at a fraction s = 1/2 (the midpoint rule, also second
    order), 1/4 or 1/8 of the step instead, the largest that is admissible; for s < 1/2
    the step follows the first tangent up to s and that tangent over the rest (D14 of
    docs/stability.md). If even that point fails the check the step is
    an Euler step, and the next step's check decides on the state actually reached
    (defect D3 of docs/stability.md)."""
    # r is fixed at the start of the step: both stages of Heun's scheme aim at it
    cav, crossing = ctrl_row[6] if len(ctrl_row) > 6 else (None, None)
    A_s, A_e, r = cavitated_rows(y, ctrl_row[:6], cav, crossing, cfg)
    ctrl_row = (A_s, A_e, *ctrl_row[2:6])
    if cfg.scheme == "heun":
        # both stages in a loop of two (with ``loops``), so that _increment is compiled once
        def stage(y_in, _):
            inc, aux = _increment(y_in, A_s, A_e, r, e0, mat, geo, cfg, loops)
            pk_, f_, tg_ = aux[0], aux[1], aux[2]
            sc = _predictor_scale(y_in, inc, pk_, f_, tg_, e0, geo, cfg)
            return _apply(y, inc, sc, mat, geo, cfg), (inc, aux, sc, y_in)

        if loops:
            _, outs = jax.lax.scan(stage, y, None, length=2)
            first, second = (jax.tree_util.tree_map(lambda a: a[i], outs) for i in (0, 1))  # noqa: B023
        else:
            y_first, first = stage(y, None)
            _, second = stage(y_first, None)
        inc1, (pk, f, tg, bad, tangent, dropped, lost), sc, _ = first
        inc2, (pk2, _, tg2, bad2, _, _, lost2), _, y_pred = second
        usable = _check(y_pred._replace(status=jnp.int32(OK)), pk2, tg2, bad2) == OK
        # second-order weights for s >= 1/2 (1 - 1/(2s), 1/(2s)); below, the first
        # tangent up to s and the second from there (s, 1 - s: no member of the
        # second-order family has weights >= 0 there, and the second tangent alone,
        # the rule before session 31, left out the part of the step up to s: at a
        # coarse reversal from failure, the whole elastic unloading, D14 of
        # docs/stability.md); Euler where the predictor is not admissible
        w2 = jnp.where(usable, jnp.where(sc >= 0.5, 0.5 / sc, 1.0 - sc), 0.0)
        # (a predicted state past a loss of control: the step crosses it)
        lost = lost | (usable & lost2)
        # an unusable second stage is dropped, not weighted by zero: it may hold NaN (a
        # singular solve at the predicted state), and 0 * NaN would carry it into the
        # state unseen (fuzz case 118 of docs/stability.md, section 1, session 9)
        inc = jax.tree_util.tree_map(
            lambda a, b: jnp.where(usable, (1.0 - w2) * a + w2 * b, a), inc1, inc2
        )
    else:
        inc, (pk, f, tg, bad, tangent, dropped, lost) = _increment(
            y, A_s, A_e, r, e0, mat, geo, cfg, loops
        )
    frame = _frame(y, pk, f, tg, mat, geo, cfg)
    new = _apply(y, inc, 1.0, mat, geo, cfg)
    if cfg.correct:
        new = consistency_correction(new, inc.dslip, tangent, (A_s, A_e), e0, mat, geo, cfg)
    if cfg.stress_control:
        # (a step that ends past the strength is the step that crossed it: refused, so
        # that the state stays at the last one the model admits)
        failing = (
            _unstable(inc, cfg)
            | dropped
            | _past_strength(f, pk, tg, geo, cfg)
            | _ends_past_strength(new, e0, mat, geo, cfg)
        )
        bad = bad | (_stress_driven(ctrl_row, r) & failing) | lost
    status = _check(y, pk, tg, bad)
    ok = status == OK
    new = jax.tree_util.tree_map(lambda a, b: jnp.where(ok, a, b), new, y)
    return new._replace(status=status), frame


def initial_state(sigma0, e0, mat: Material, cfg: Config, dtype=None) -> State:
    """State at (sigma0, e0): bonds intact, contacts on their yield surfaces (for an
    anisotropic sigma0 the slip is the one at which kappa equals T / f^_n)."""
    kin = cfg.kinematics
    dtype = dtype or jnp.result_type(float)
    sigma0 = jnp.asarray(sigma0, dtype)
    geo = geometry(cfg.orientations, kin, dtype)
    n_orient = geo.weights.shape[0]
    eps0 = jnp.zeros(kin.k, dtype)
    pk = packing_state(sigma0, eps0, e0, mat, cfg)
    f = contact_forces(sigma0, pk, geo)
    f_n, T, _ = normal_and_shear(f, geo.normals)
    grout = _grout(mat, cfg)
    f_hat = f_n + (grout.fad0 if grout is not None else 0.0)
    f_hat_safe = jnp.where(f_hat > 0, f_hat, 1.0)
    ratio = jnp.where(f_hat > 0, T / f_hat_safe, 0.0)
    f_star = f_n + (grout.xi * grout.fad0 if grout is not None else 0.0)
    k_p, _ = cl.plastic_stiffness(f_star, mat.sand)
    slip = cl.slip_for_ratio(ratio, f_hat_safe, pk.tau, k_p).astype(dtype)
    if cfg.bonded:
        z = jnp.zeros(n_orient, dtype)
        contacts = cl.ContactState(slip, jnp.zeros((n_orient, kin.d), dtype), z, z)
    else:
        contacts = cl.ContactState(slip)
    return State(sigma0, eps0, contacts, jnp.zeros((), dtype), jnp.zeros((), jnp.int32))


def integrate(y0: State, controls: Controls, e0, mat: Material, cfg: Config):
    """Run the loading programme. Returns (final state, frames) where frames hold the
    N + 1 states: the initial one and the state after each step.

    The scan runs N + 1 steps: the last repeats the last control row with a zero share
    of its segment (so it changes nothing: a zero right-hand side of the same,
    non-singular system) and exists for its frame, the state after step N with its
    check. That keeps the whole programme in the loop body: the final frame does not
    need a tangent evaluation and a concatenation of every field after the loop."""
    dtype = y0.sigma.dtype
    geo = geometry(cfg.orientations, cfg.kinematics, dtype)
    rows, last = scan_rows(controls)
    cav = controls.cavitation if isinstance(controls, Controls) else None
    if cav is not None:
        return _integrate_cavitation(y0, rows, last, cav, e0, mat, geo, cfg)

    def body(y, xs):
        row, is_last = xs[:-1], xs[-1]
        new, frame = step(y, row, e0, mat, geo, cfg)
        # the frame of the extra step carries the check of the final state
        return new, frame._replace(status=jnp.where(is_last, new.status, frame.status))

    y_end, frames = jax.lax.scan(body, y0, (*rows, last))
    return y_end, frames


def _integrate_cavitation(y0, rows, last, cav: Cavitation, e0, mat, geo, cfg: Config):
    """:func:`integrate` of a programme whose pore water can cavitate (:class:`Cavitation`).

    The step that would take u past its floor is run on the drained rows from its start
    (sigma'_r aimed at the floor), so that u never goes below -U: an undrained step that
    crossed it would overshoot by its own increment (-341 kPa at U = 300 kPa, a dense
    sand's default 100 steps). Whether it will is predicted from the step before, its
    change of sigma'_r scaled by the ratio of their shares; a step whose rate grew past
    the prediction still crosses, and the next one takes the overshoot back."""

    def s_r(y):
        return jnp.sum(cav.radial * y.sigma)

    def body(carry, xs):
        y, ds_before, share_before = carry
        row, is_last = xs[:-1], xs[-1]
        share = row[4]
        had = share_before > 0
        ahead = jnp.where(had, share / jnp.where(had, share_before, 1.0), 0.0)
        crossing = s_r(y) + ahead * ds_before > cav.level * (1.0 + CAVITY_TOL)
        new, frame = step(y, (*row, (cav, crossing)), e0, mat, geo, cfg)
        frame = frame._replace(status=jnp.where(is_last, new.status, frame.status))
        return (new, s_r(new) - s_r(y), share), frame

    zero = jnp.zeros((), y0.sigma.dtype)
    (y_end, _, _), frames = jax.lax.scan(body, (y0, zero, zero), (*rows, last))
    return y_end, frames


def scan_rows(controls: Controls):
    """The control rows :func:`integrate` scans: ``controls`` and the null final step
    (the last row again, with zero shares), and a mask (N + 1,) true at that step."""
    rows = tuple(controls)[:6]
    null = tuple(c[-1:] for c in rows[:4]) + tuple(jnp.zeros_like(c[-1:]) for c in rows[4:])
    rows = tuple(jnp.concatenate([c, z]) for c, z in zip(rows, null, strict=True))
    return rows, jnp.arange(rows[0].shape[0]) == rows[0].shape[0] - 1


def n_orientations(cfg: Config) -> int:
    return int(np.asarray(cfg.orientations.weights).shape[0])
