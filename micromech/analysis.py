"""Reading element tests the way the paper does: peak envelopes, stiffness decay, bond
damage, cement content (MODEL.md sections 7-9, paper sections 3-4).

Everything here takes plain arrays (or :class:`~micromech.observables.Result` objects)
in user units: stresses in kPa, strains in percent, G in MPa, compression positive.

Examples
--------
>>> import numpy as np
>>> from micromech.analysis import fit_envelope
>>> s3 = np.array([100.0, 300.0, 800.0])
>>> phi, c = np.radians(35.0), 50.0
>>> s1 = (s3 * (1 + np.sin(phi)) + 2 * c * np.cos(phi)) / (1 - np.sin(phi))
>>> env = fit_envelope(s1, s3)
>>> round(env.c_kpa, 6), round(env.phi_deg, 6)
(50.0, 35.0)
"""

from __future__ import annotations

import math
from typing import NamedTuple

import jax
import jax.numpy as jnp
import numpy as np

from . import scenes
from .observables import Result
from .params import (
    Material,
    fad0_from_cement_content,
    material,
    validate,
    void_ratio_from_density_index,
)
from .simulate import DEFAULT_AXISYM_RULE, check_state, config_for, make_simulator

# --------------------------------------------------------------------------- envelopes


class Envelope(NamedTuple):
    """A straight Mohr-Coulomb envelope fitted in the s-t plane.

    t = c cos(phi) + s sin(phi) = a + s tan(alpha), with t = (sigma_1' - sigma_3') / 2
    and s = (sigma_1' + sigma_3') / 2.
    """

    c_kpa: float  # cohesion c (kPa)
    phi_deg: float  # friction angle phi (degrees)
    a_kpa: float  # intercept a = c cos(phi) of the s-t line (kPa)
    alpha_deg: float  # inclination alpha of the s-t line, tan(alpha) = sin(phi) (degrees)
    r2: float  # coefficient of determination of the s-t fit (nan for two points)
    n: int  # number of peak states used


def _short(x) -> str:
    """``repr(x)``, cut to one line of reasonable length for a message."""
    text = " ".join(repr(x).split())
    return text if len(text) <= 80 else text[:77] + "..."


def _numbers(name, x) -> np.ndarray:
    """``x`` as a float array; what holds no numbers (None, a string, a dict, booleans, a
    Result, ragged lists) refused by ``name`` (NumPy's own errors named nothing, and a
    string of digits or booleans were taken as numbers)."""
    if isinstance(x, Result):
        raise ValueError(
            f"{name} is a Result; give one of its columns (an array of numbers), e.g. "
            "result['eps_axial_pct']"
        )
    try:
        raw = np.asarray(x) if not isinstance(x, (str, bytes, dict)) else None
    except (TypeError, ValueError):
        raw = None
    if raw is None or raw.dtype.kind not in "iuf":
        raise ValueError(f"{name}={_short(x)} is not allowed; it must be an array of numbers")
    return raw.astype(float)


def _number(name, value) -> float:
    """One number (an int or float, NumPy's too, or an array of one number; not a bool
    or a string), refused by name."""
    kind = getattr(getattr(value, "dtype", None), "kind", None)
    if getattr(value, "shape", None) == () and kind in ("i", "u", "f"):
        return float(value)
    if isinstance(value, (bool, np.bool_)) or not isinstance(
        value, (int, float, np.integer, np.floating)
    ):
        raise ValueError(f"{name}={value!r} is not allowed; it must be a number")
    return float(value)


def _finite_1d(name, x):
    a = np.atleast_1d(_numbers(name, x))
    if a.ndim != 1:
        raise ValueError(f"{name} must be one-dimensional, got shape {a.shape}")
    bad = np.nonzero(~np.isfinite(a))[0]
    if bad.size:
        i = int(bad[0])
        raise ValueError(f"{name}[{i}]={a[i]:g} is not finite; every value must be")
    return a


def s_t(sigma1_kpa, sigma3_kpa):
    """(s, t) = ((sigma_1 + sigma_3) / 2, (sigma_1 - sigma_3) / 2), kPa."""
    s1 = _finite_1d("sigma1_kpa", sigma1_kpa)
    s3 = _finite_1d("sigma3_kpa", sigma3_kpa)
    if s1.shape != s3.shape:
        raise ValueError(f"sigma1_kpa has {s1.size} values but sigma3_kpa has {s3.size}")
    return 0.5 * (s1 + s3), 0.5 * (s1 - s3)


def fit_envelope(sigma1_kpa, sigma3_kpa) -> Envelope:
    """Least-squares Mohr-Coulomb envelope of peak states.

    Fits t = a + s tan(alpha) by least squares in the s-t plane and converts it with
    sin(phi) = tan(alpha), c = a / cos(phi) (MODEL.md section 7).

    Parameters
    ----------
    sigma1_kpa, sigma3_kpa : array_like, shape (n,), n >= 2
        Major and minor principal effective stresses at peak (kPa, compression positive).

    Returns
    -------
    Envelope
        c (kPa), phi (deg), a (kPa), alpha (deg), r^2 of the s-t fit, n.
    """
    s, t = s_t(sigma1_kpa, sigma3_kpa)
    below = np.nonzero(t < 0)[0]
    if below.size:
        i = int(below[0])
        raise ValueError(
            f"sigma1_kpa[{i}]={s[i] + t[i]:g} is below sigma3_kpa[{i}]={s[i] - t[i]:g}: "
            "sigma1_kpa holds the major principal stresses, sigma3_kpa the minor ones "
            "(compression positive)"
        )
    if s.size < 2:
        raise ValueError(f"an envelope needs at least 2 peak states, got {s.size}")
    if np.ptp(s) <= 1e-9 * max(1.0, float(np.max(np.abs(s)))):
        raise ValueError("the peak states all have the same s: the envelope is undefined")
    A = np.column_stack([np.ones_like(s), s])
    (a, slope), *_ = np.linalg.lstsq(A, t, rcond=None)
    if not -1.0 < slope < 1.0:
        raise ValueError(
            f"the fitted s-t slope tan(alpha)={slope:.4g} is outside (-1, 1): these peak "
            "states have no Mohr-Coulomb envelope"
        )
    resid = t - (a + slope * s)
    ss_tot = float(np.sum((t - t.mean()) ** 2))
    r2 = 1.0 - float(np.sum(resid**2)) / ss_tot if s.size > 2 and ss_tot > 0 else math.nan
    phi = math.asin(slope)
    return Envelope(
        float(a / math.cos(phi)),
        math.degrees(phi),
        float(a),
        math.degrees(math.atan(slope)),
        r2,
        int(s.size),
    )


def peak_state(result) -> dict:
    """Peak (largest q) of a triaxial :class:`Result`, with s and t added (kPa, %).

    Keys: q_kPa, p_kPa, eps_axial_pct, eps_vol_pct, sigma1_kPa, sigma3_kPa, s_kPa, t_kPa,
    phi_mob_deg, void_ratio, G_MPa, bond_ratio, step.

    Refused (ValueError) where the largest q is no triaxial peak: a result with no
    deviator (isotropic), one whose stress there is not axisymmetric about the axis
    (simple shear: sigma_1' and sigma_3' are not its axial and radial stresses), and one
    that stopped early (status != 0) with |q| still at its largest in its last row (a
    stress-controlled test past its strength). A result that stopped after its peak
    keeps that peak.
    """
    if not isinstance(result, Result):
        raise TypeError(
            f"result must be a micromech Result (what simulate returns), got a "
            f"{type(result).__name__}"
        )
    pk = result.peak()
    _check_peak(result, pk)
    s1 = max(pk["sigma_axial_kPa"], pk["sigma_radial_kPa"])
    s3 = min(pk["sigma_axial_kPa"], pk["sigma_radial_kPa"])
    keys = (
        "q_kPa",
        "p_kPa",
        "eps_axial_pct",
        "eps_vol_pct",
        "phi_mob_deg",
        "void_ratio",
        "G_MPa",
        "bond_ratio",
        "step",
    )
    out = {k: pk[k] for k in keys if k in pk}
    out.update(sigma1_kPa=s1, sigma3_kPa=s3, s_kPa=0.5 * (s1 + s3), t_kPa=0.5 * (s1 - s3))
    return out


def _check_peak(result, pk) -> None:
    """Refuse a result whose largest q is no triaxial peak: one with no deviator (an
    isotropic test), one whose stress at that row is not axisymmetric about the axis
    (simple shear: sigma_1' and sigma_3' are not the axial and radial stresses there),
    or one that stopped early while |q| was still rising (its last row)."""
    q = np.abs(np.asarray(result.columns["q_kPa"], float))
    last = np.isfinite(q[-1]) and q[-1] >= np.nanmax(np.where(np.isfinite(q), q, np.nan))
    if result.status != 0 and last:
        raise ValueError(
            f"this {result.scene!r} result {result.message}, with |q| = {q[-1]:.4g} kPa "
            "still at its largest in its last row: the test ended before its peak, so "
            "that is no peak strength"
        )
    scale = max(1.0, abs(pk.get("p_kPa", 0.0)))
    if not np.nanmax(q) > 1e-9 * scale:
        raise ValueError(
            f"this {result.scene!r} result has q_kPa = 0 at every row: a test with no "
            "deviator has no peak"
        )
    if "sigma_12_kPa" in pk:
        off = {
            "sigma_12": pk["sigma_12_kPa"],
            "sigma_13": pk["sigma_13_kPa"],
            "sigma_23": pk["sigma_23_kPa"],
            "sigma_22 - sigma_33": pk["sigma_22_kPa"] - pk["sigma_33_kPa"],
        }
        big = max(abs(pk[f"sigma_{c}_kPa"]) for c in ("11", "22", "33"))
        name, worst = max(off.items(), key=lambda kv: abs(kv[1]))
        if abs(worst) > 1e-6 * max(big, 1.0):
            raise ValueError(
                f"this {result.scene!r} result's stress at its largest q is not "
                f"axisymmetric about axis 1 ({name} = {worst:.4g} kPa), so sigma_1' and "
                "sigma_3' are not its axial and radial stresses: peak_state is for "
                "triaxial results"
            )


def envelope_of(peaks) -> Envelope:
    """:func:`fit_envelope` of a sequence of :func:`peak_state` dicts."""
    if isinstance(peaks, (Result, dict, str)) or not hasattr(peaks, "__iter__"):
        raise TypeError(
            f"peaks must be a sequence of peak_state dicts, got a {type(peaks).__name__}"
        )
    peaks = list(peaks)
    for i, p in enumerate(peaks):
        if isinstance(p, Result):
            raise TypeError(f"peaks[{i}] is a Result; give peak_state(result)")
        if not isinstance(p, dict) or not {"sigma1_kPa", "sigma3_kPa"} <= set(p):
            what = f"a {type(p).__name__}"
            if isinstance(p, dict):
                what = "a dict with no sigma1_kPa or sigma3_kPa"
            raise TypeError(f"peaks[{i}] is {what}; each must be a peak_state dict")
    return fit_envelope([p["sigma1_kPa"] for p in peaks], [p["sigma3_kPa"] for p in peaks])


class LinearFit(NamedTuple):
    """y = slope x + intercept, least squares."""

    slope: float
    intercept: float
    r2: float


def linear_fit(x, y) -> LinearFit:
    """Least-squares straight line through (x, y) with its r^2 (nan for two points)."""
    x = _finite_1d("x", x)
    y = _finite_1d("y", y)
    if x.size != y.size or x.size < 2:
        raise ValueError(f"need as many x as y values, at least 2; got {x.size} and {y.size}")
    if np.ptp(x) == 0:
        raise ValueError("all x values are equal: the line is undefined")
    slope, intercept = np.polyfit(x, y, 1)
    resid = y - (slope * x + intercept)
    ss_tot = float(np.sum((y - y.mean()) ** 2))
    r2 = 1.0 - float(np.sum(resid**2)) / ss_tot if x.size > 2 and ss_tot > 0 else math.nan
    return LinearFit(float(slope), float(intercept), r2)


# --------------------------------------------------------------------------- stiffness


def stiffness_decay(eps_axial_pct, G_mpa):
    """Stiffness-decay curve: (eps_axial_pct, G / G0), G0 the modulus of the first row.

    Parameters
    ----------
    eps_axial_pct : array_like, shape (n,)
        Axial strain (%).
    G_mpa : array_like, shape (n,)
        Bender-element shear modulus along the test (MPa).
    """
    eps = _finite_1d("eps_axial_pct", eps_axial_pct)
    G = _finite_1d("G_mpa", G_mpa)
    if eps.size != G.size:
        raise ValueError(f"eps_axial_pct has {eps.size} values but G_mpa has {G.size}")
    if G.size == 0:
        raise ValueError("eps_axial_pct and G_mpa are empty: a stiffness decay needs rows")
    if np.any(G < 0):
        i = int(np.nonzero(G < 0)[0][0])
        raise ValueError(f"G_mpa[{i}]={G[i]:g} is not allowed; a shear modulus is >= 0")
    if not G[0] > 0:
        raise ValueError(f"G0 = G_mpa[0] = {G[0]:g} must be > 0")
    return eps, G / G[0]


def _first_crossing(x, y, level):
    """First x where y (starting above ``level``) falls below it, interpolated; nan if never."""
    below = np.nonzero(y < level)[0]
    if below.size == 0:
        return math.nan
    j = int(below[0])
    if j == 0:
        return float(x[0])
    x0, x1, y0, y1 = x[j - 1], x[j], y[j - 1], y[j]
    return float(x0 + (level - y0) * (x1 - x0) / (y1 - y0))


def damage_onset(eps_axial_pct, G_mpa, tol: float = 0.01) -> float:
    """Axial strain (%) at which the bender-element G first falls below (1 - tol) G0.

    Linear interpolation between rows; nan if G never falls that far.
    """
    if not 0.0 < _number("tol", tol) < 1.0:
        raise ValueError(f"tol={tol!r} must be in (0, 1)")
    eps, ratio = stiffness_decay(eps_axial_pct, G_mpa)
    return _first_crossing(eps, ratio, 1.0 - tol)


def bond_break_onset(eps_axial_pct, bond_ratio, tol: float = 1e-6) -> float:
    """Axial strain (%) at which the first contact's rho_max passes delta_b.

    Below delta_b every bond keeps f_ad0 (eq. 16), so the bond ratio mean(f_ad) / f_ad0 is
    exactly 1; it leaves 1 at the step in which the first contact family crosses delta_b.
    The crossing is placed by extrapolating the bond deficit 1 - ratio of the first two
    damaged rows linearly back to zero, inside the step that brackets it.

    Returns nan if the bonds never break (or if there are none).
    """
    if not 0.0 <= _number("tol", tol) < 1.0:
        raise ValueError(f"tol={tol!r} must be in [0, 1)")
    eps = _finite_1d("eps_axial_pct", eps_axial_pct)
    br = np.atleast_1d(_numbers("bond_ratio", bond_ratio))
    if br.shape != eps.shape:
        raise ValueError(f"eps_axial_pct has {eps.size} values but bond_ratio has {br.size}")
    deficit = 1.0 - br
    hit = np.nonzero(np.isfinite(deficit) & (deficit > tol))[0]
    if hit.size == 0 or not np.isclose(br[0], 1.0, atol=tol):
        return math.nan
    j = int(hit[0])
    if j == 0:
        return float(eps[0])
    lo, hi = float(eps[j - 1]), float(eps[j])
    if j + 1 < eps.size and deficit[j + 1] > deficit[j] and eps[j + 1] > eps[j]:
        slope = (deficit[j + 1] - deficit[j]) / (eps[j + 1] - eps[j])
        return float(np.clip(eps[j] - deficit[j] / slope, lo, hi))
    return hi


def bond_ratio(f_ad, weights, fad0) -> np.ndarray:
    """Bond ratio mean(f_ad) / f_ad0 over orientations (MODEL.md section 7).

    Parameters
    ----------
    f_ad : array_like, shape (..., N)
        Adhesive force of every orientation (N), e.g. per step.
    weights : array_like, shape (N,)
        Orientation weights (sum 1).
    fad0 : float
        Initial adhesive force f_ad0 (N), > 0.
    """
    fad0 = _number("fad0", fad0)
    if not 0 < fad0 < math.inf:
        raise ValueError(f"fad0={fad0:g} must be finite and > 0: clean sand has no bonds")
    w = _finite_1d("weights", weights)
    f = _numbers("f_ad", f_ad)
    if f.ndim == 0 or f.shape[-1] != w.size:
        raise ValueError(
            f"f_ad has shape {f.shape} but weights has {w.size} values: the last axis of "
            "f_ad is the orientations, one weight each"
        )
    if np.any(w < 0) or not w.sum() > 0:
        raise ValueError(f"weights={_short(weights)}: each must be >= 0, their sum > 0")
    return f @ (w / w.sum()) / fad0


def fad0_from_zeta(zeta) -> np.ndarray:
    """Paper eq. 18, checked: f_ad0 = 0.15 zeta (N), zeta = e0 - e_f >= 0."""
    z = _numbers("zeta", zeta)
    if not np.all(np.isfinite(z)) or np.any(z < 0) or np.any(z >= 1.6):
        raise ValueError(f"zeta={zeta!r} is not allowed: cement contents must be in [0, 1.6)")
    return np.asarray(fad0_from_cement_content(z), float)


# --------------------------------------------------------------------------- cement content

DEFAULT_PRESSURES_KPA = (100.0, 300.0, 800.0)
GROUTED_I_D = 0.95  # density index of the grouted samples (MODEL.md section 8)


class GroutProperties(NamedTuple):
    """Predicted properties of grouted sand for a series of cement contents."""

    zeta: np.ndarray  # cement content (n,)
    fad0_n: np.ndarray  # eq. 18 (N), (n,)
    pressures_kpa: np.ndarray  # confining stresses of the triaxials (kPa), (m,)
    peak_q_kpa: np.ndarray  # peak deviator (kPa), (n, m)
    sigma1_kpa: np.ndarray  # sigma_1' at peak (kPa), (n, m)
    peak_strain_pct: np.ndarray  # axial strain at peak (%), (n, m)
    G0_mpa: np.ndarray  # bender-element G of the initial state (MPa), (n, m)
    c_kpa: np.ndarray  # cohesion of the fitted envelope (kPa), (n,)
    phi_deg: np.ndarray  # friction angle of the fitted envelope (degrees), (n,)
    r2: np.ndarray  # r^2 of each envelope fit, (n,)
    status: np.ndarray  # integrator status per test (0 ok), (n, m)
    # A test that stopped (status != 0) before its peak has NaN in peak_q_kpa,
    # sigma1_kpa and peak_strain_pct and is left out of its envelope; an envelope of
    # fewer than 2 peaks is NaN (c_kpa, phi_deg, r2).


def _stack_materials(mats):
    return jax.tree_util.tree_map(lambda *xs: jnp.stack([jnp.asarray(x) for x in xs]), *mats)


def grout_properties(
    zeta,
    *,
    grout="intra-j-0.175",
    sand="fontainebleau",
    e0=None,
    pressures_kpa=DEFAULT_PRESSURES_KPA,
    axial_strain_pct=10.0,
    steps=120,
    rule=None,
) -> GroutProperties:
    """Cohesion, friction angle and small-strain stiffness against cement content.

    For each zeta the initial adhesive force is f_ad0 = 0.15 zeta (eq. 18); the other
    grout constants are those of ``grout`` (default Intra-J C/W 0.175, paper Table 2).
    A drained triaxial is run at every confining stress, the cement contents batched
    with ``jax.vmap`` (one compile per batch size), and a Mohr-Coulomb envelope is
    fitted to each zeta's peaks.

    Parameters
    ----------
    zeta : array_like, shape (n,)
        Cement contents zeta = e0 - e_f (-), each > 0.
    e0 : float, optional
        Void ratio of the sand skeleton (default: I_D = 0.95, as the paper's grouted
        samples).
    pressures_kpa : sequence of float
        Confining stresses (kPa), at least 2.
    steps, rule : int, str, optional
        Steps of each triaxial and its orientation rule (None: axisym-32, the cheapest,
        not :func:`micromech.simulate`'s default for grouted sand, axisym-512 with 1600
        steps; docs/numerics.md section 2.2 has the error of each).
    """

    z = _finite_1d("zeta", zeta)
    if z.size == 0:
        raise ValueError("zeta is empty; give at least one cement content")
    if np.any(z <= 0):
        raise ValueError(f"zeta={zeta!r} is not allowed: every cement content must be > 0")
    fad0 = fad0_from_zeta(z)
    press = _finite_1d("pressures_kpa", pressures_kpa)
    if press.size < 2 or np.any(press <= 0) or np.ptp(press) == 0:
        # (one stress given twice ran every test, then died in the fit, naming no argument)
        raise ValueError(
            f"pressures_kpa={pressures_kpa!r}: give at least 2 values, each > 0, not all "
            "the same (an envelope needs peaks at different confining stresses)"
        )
    strain = _number("axial_strain_pct", axial_strain_pct)
    if not strain > 0:
        raise ValueError(
            f"axial_strain_pct={axial_strain_pct!r} is not allowed; the envelopes are of "
            "triaxial compression, so it must be > 0"
        )
    e0 = void_ratio_from_density_index(GROUTED_I_D) if e0 is None else _number("e0", e0)
    base = material(sand, grout)
    mats = []
    for f in fad0:
        m = Material(base.sand, base.grout._replace(fad0=float(f)))
        validate(m)
        mats.append(m)
    stacked = _stack_materials(mats)
    e0s = jnp.full(z.size, e0)
    n, k = z.size, press.size
    q = np.zeros((n, k))
    s1 = np.zeros((n, k))
    ea = np.zeros((n, k))
    G0 = np.zeros((n, k))
    status = np.zeros((n, k), int)
    cheap = DEFAULT_AXISYM_RULE
    for j, p in enumerate(press):
        scene = scenes.drained_triaxial(float(p), axial_strain_pct, steps=steps)
        check_state(scene, mats[0], e0)
        cfg = config_for(scene, mats[0], rule=cheap if rule is None else rule, bonded=True)
        sim = make_simulator(scene, cfg)
        obs = jax.vmap(sim)(stacked, e0s)
        qq = np.asarray(obs["q"]) * 1000.0
        st = np.asarray(obs["status"])
        i, reached = _peak_rows(qq, st)
        rows = np.arange(n)
        q[:, j] = np.where(reached, qq[rows, i], np.nan)
        s1[:, j] = np.where(reached, np.asarray(obs["sigma_axial"])[rows, i] * 1000.0, np.nan)
        ea[:, j] = np.where(reached, np.asarray(obs["eps_axial"])[rows, i] * 100.0, np.nan)
        G0[:, j] = np.asarray(obs["G"])[:, 0]
        status[:, j] = st[:, -1]
    c, phi, r2 = np.full(n, np.nan), np.full(n, np.nan), np.full(n, np.nan)
    for row in range(n):
        ok = np.isfinite(s1[row])
        if ok.sum() >= 2:
            env = fit_envelope(s1[row, ok], press[ok])
            c[row], phi[row], r2[row] = env.c_kpa, env.phi_deg, env.r2
    return GroutProperties(z, fad0, press, q, s1, ea, G0, c, phi, r2, status)


def _peak_rows(q, status):
    """Row of each run's peak q, and whether the run reached it: (n,) ints, (n,) bools.

    Rows after a failure are frozen copies, so the peak is sought on the valid part. A
    run that stopped (status != 0) while q was still rising, its largest q in its last
    valid row, has not shown its peak: that q is the load it stopped at, not a strength,
    and an envelope fitted to it would be too low."""
    q, status = np.asarray(q), np.asarray(status)
    valid = np.cumsum(status != 0, axis=1) == 0
    i = np.argmax(np.where(valid, q, -np.inf), axis=1)
    last = np.maximum(valid.sum(axis=1) - 1, 0)
    return i, (status[:, -1] == 0) | (i < last)


class InjectionProfile(NamedTuple):
    """Grouted-sand properties against distance from the injection point."""

    distance: np.ndarray  # distance from the injection point (user's unit), (n,)
    properties: GroutProperties  # per distance (rows in the same order)


def injection_profile(distance, zeta, **kwargs) -> InjectionProfile:
    """The paper's section 4 use: predict cohesion, friction angle and small-strain
    stiffness around an injection point from the cement content left by filtration.

    Parameters
    ----------
    distance : array_like, shape (n,)
        Distances from the injection point (any length unit; carried through).
    zeta : array_like, shape (n,)
        Cement content zeta = e0 - e_f measured (or computed) at each distance.
    **kwargs
        Passed to :func:`grout_properties` (grout, e0, pressures_kpa, steps, rule).
    """
    d = _finite_1d("distance", distance)
    z = _finite_1d("zeta", zeta)
    if d.size != z.size:
        raise ValueError(f"distance has {d.size} values but zeta has {z.size}")
    return InjectionProfile(d, grout_properties(z, **kwargs))


__all__ = [
    "Envelope",
    "GroutProperties",
    "InjectionProfile",
    "LinearFit",
    "bond_break_onset",
    "bond_ratio",
    "damage_onset",
    "envelope_of",
    "fad0_from_zeta",
    "fit_envelope",
    "grout_properties",
    "injection_profile",
    "linear_fit",
    "peak_state",
    "s_t",
    "stiffness_decay",
]
