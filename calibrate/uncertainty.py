"""Standard errors, correlations and identifiability from the Jacobian at the optimum.

Gauss-Newton approximation: near the optimum the covariance of the fitted coordinates
``z`` is ``C = s^2 (J^T J)^-1`` with ``s^2 = |r|^2 / (m - P)`` the residual variance
(m residuals, P parameters), ``J = dr/dz``. It is computed from the singular value
decomposition ``J = U S V^T``: along the right singular vector ``v_k`` the coordinate
combination ``v_k . z`` has standard deviation ``s / S_k``. A combination whose standard
deviation exceeds ``weak`` (default 0.1: about 10 % on log-mapped parameters) is
**weakly constrained**, beyond ``unidentifiable`` (default 1: a factor e) the data do
not determine it. Each such direction is named in words, e.g.
``"delta_b_mm and beta trade off: only 0.71*log(delta_b_mm) + 0.70*log(beta) is
constrained"``.

Directions beyond ``unidentifiable`` are left out of the covariance (a truncated
pseudo-inverse): a parameter with a large share (a component >= 0.2) in one of them, or
whose own standard deviation in ``z`` still exceeds ``unidentifiable``, gets
``std = None`` and the status ``"unidentifiable"``: its value is whatever the start and
the optimiser left, not a measurement. The standard errors of the other parameters are
then conditional on the unidentified combinations (the summary says so; see
:mod:`calibrate.profile` for the widening that removes the condition). Otherwise the
standard error in public units is ``|dtheta/dz| std_z`` (delta method) and the one-sigma
interval ``theta(z -+ std_z)`` is given as well (it is the honest one for log-mapped
parameters with large errors).
"""

from __future__ import annotations

import math
from collections.abc import Sequence

import numpy as np

from . import _checks
from .transforms import Transform

__all__ = ["analyse", "describe_direction", "residual_check", "summarise"]

WEAK = 0.1
UNIDENTIFIABLE = 1.0
SIGNIFICANT = 0.2  # |component| of a unit direction for a parameter to be named in it


def _num(x) -> float | None:
    x = float(x)
    return x if math.isfinite(x) else None


def _combination(coef: Sequence[float], labels: Sequence[str]) -> str:
    terms = []
    for c, lab in zip(coef, labels, strict=True):
        sign = "-" if c < 0 else "+"
        terms.append(f"{sign} {abs(c):.2f}*{lab}" if terms else f"{c:.2f}*{lab}")
    return " ".join(terms)


def describe_direction(v, std: float, transform: Transform, *, unidentifiable: float) -> str:
    """A poorly constrained direction ``v`` (unit vector in z) in plain words."""
    v = np.asarray(v, float)
    idx = [i for i in range(v.size) if abs(v[i]) >= SIGNIFICANT]
    idx = idx or [int(np.argmax(np.abs(v)))]
    if v[idx[0]] < 0:
        v = -v
    labels = [transform.coordinate_label(i) for i in idx]
    names = [transform.names[i] for i in idx]
    how = "not constrained" if not std < unidentifiable else "weakly constrained"
    spread = "unbounded" if not math.isfinite(std) else f"std {std:.2g}"
    if len(idx) == 1:
        return f"{names[0]} is {how} by these data ({labels[0]} {spread})"
    free = _combination(v[idx], labels)
    if len(idx) == 2:
        a, b = v[idx]
        norm = math.hypot(a, b)
        kept = _combination([b / norm, -a / norm], labels)
        if b < 0:  # write the constrained combination with a positive first coefficient
            kept = _combination([-b / norm, a / norm], labels)
        return (
            f"{names[0]} and {names[1]} trade off: only {kept} is constrained; "
            f"{free} is {how} ({spread})"
        )
    return (
        f"{', '.join(names[:-1])} and {names[-1]} trade off: the combination {free} is "
        f"{how} ({spread}); only combinations orthogonal to it are constrained"
    )


def analyse(
    J,
    r,
    transform: Transform,
    z,
    *,
    weak: float = WEAK,
    unidentifiable: float = UNIDENTIFIABLE,
    dof: int | None = None,
) -> dict:
    """Uncertainty and identifiability at the optimum.

    Parameters
    ----------
    J : array (m, P)
        Jacobian of the (weighted) residuals with respect to the coordinates z.
    r : array (m,)
        Residuals at the optimum.
    transform : Transform
        The coordinates' map (names, labels, dtheta/dz).
    z : array (P,)
        The optimum.
    weak, unidentifiable : float
        Thresholds on standard deviations in z (see the module docstring).
    dof : int, optional
        Degrees of freedom of the residual variance, 1 to m; default ``m - P`` (at most
        0 where there are no more residuals than parameters: every parameter is then
        unidentifiable).

    Raises
    ------
    ValueError
        If the shapes do not agree with ``transform.names``, ``J`` has no rows, a
        value is not finite, the thresholds are not finite with
        ``0 < weak <= unidentifiable``, or ``dof`` is not a whole number from 1 to m.

    Returns
    -------
    dict
        ``std`` (public units; None where unidentifiable), ``std_z``, ``interval``
        (one-sigma, public units), ``status`` per parameter (``identified``, ``weak``,
        ``unidentifiable``), ``correlation`` (names, matrix; None entries where
        undefined), ``identifiability`` (singular values, their ratio to the largest,
        directions with their std, weak combinations in words, summary) and
        ``residual_variance``.
    """
    J, r, z, dof = _arguments(J, r, transform, z, weak, unidentifiable, dof)
    m, P = J.shape
    names = list(transform.names)
    s2 = float(r @ r) / dof if dof > 0 else math.inf
    s = math.sqrt(s2)
    # fewer residuals than parameters: the zero rows added give J^T J unchanged and the
    # P - m directions of its null space their singular value 0 (the reduced SVD of the
    # m x P matrix has m only: the others were missing, so not reported as undetermined)
    padded = np.concatenate([J, np.zeros((max(P - m, 0), P))])
    U, S, Vt = np.linalg.svd(padded, full_matrices=False)
    tol = (S[0] if S.size else 0.0) * max(m, P) * np.finfo(float).eps
    dir_std = np.full(S.shape, np.inf)  # (s / S where S > tol: never 0 * inf)
    dir_std[S > tol] = s / S[S > tol]
    # Directions the data do not determine are left out of the covariance: the standard
    # errors of the other parameters are then conditional on those combinations.
    free = ~(dir_std < unidentifiable)
    kept = np.where(free, 0.0, dir_std)
    cov = (Vt.T * kept**2) @ Vt
    std_z = np.sqrt(np.diag(cov))
    loading = np.max(np.abs(Vt[free]), axis=0) if free.any() else np.zeros(P)
    lost = (loading >= SIGNIFICANT) | ~(std_z < unidentifiable)
    std_z = np.where(lost, np.inf, std_z)
    with np.errstate(invalid="ignore", divide="ignore"):
        corr = cov / np.outer(std_z, std_z)
    corr[lost, :] = np.nan
    corr[:, lost] = np.nan
    corr[~np.isfinite(corr)] = np.nan
    np.fill_diagonal(corr, 1.0)
    dtheta = transform.dtheta_dz(z)
    status, std, interval = {}, {}, {}
    for i, n in enumerate(names):
        sz = std_z[i]
        if not sz < unidentifiable:
            status[n] = "unidentifiable"
            std[n] = None
        else:
            status[n] = "weak" if sz >= weak else "identified"
            std[n] = float(abs(dtheta[i]) * sz)
        lo_z = z.copy()
        hi_z = z.copy()
        lo_z[i] -= sz if math.isfinite(sz) else 50.0
        hi_z[i] += sz if math.isfinite(sz) else 50.0
        interval[n] = [
            _num(np.asarray(transform.to_theta(lo_z))[i]),
            _num(np.asarray(transform.to_theta(hi_z))[i]),
        ]
    directions = []
    words = []
    for k in range(S.size):
        entry = {
            "singular_value": float(S[k]),
            "std": _num(dir_std[k]),
            "vector": {n: float(Vt[k, i]) for i, n in enumerate(names)},
        }
        if not dir_std[k] < weak:
            text = describe_direction(
                Vt[k], float(dir_std[k]), transform, unidentifiable=unidentifiable
            )
            entry["words"] = text
            words.append(text)
        directions.append(entry)
    return {
        "std": std,
        "std_z": {n: _num(std_z[i]) for i, n in enumerate(names)},
        "interval": interval,
        "status": status,
        "correlation": {"names": names, "matrix": [[_num(c) for c in row] for row in corr]},
        "residual_variance": _num(s2),
        "dof": int(dof),
        "identifiability": {
            "singular_values": [float(x) for x in S],
            "relative_singular_values": [float(x / S[0]) if S[0] > 0 else 0.0 for x in S],
            "directions": directions,
            "weak_combinations": words,
            "thresholds": {
                "weak": weak,
                "unidentifiable": unidentifiable,
                "coordinates": [transform.coordinate_label(i) for i in range(P)],
            },
            "summary": summarise(status, conditional=bool(free.any())),
        },
    }


def _arguments(J, r, transform, z, weak, unidentifiable, dof):
    """The arguments of :func:`analyse`, checked: shapes that agree with the transform's
    names, finite numbers, 0 < weak <= unidentifiable, dof a whole number from 1 to m."""
    if not isinstance(transform, Transform):
        raise TypeError(
            f"transform must be a calibrate.transforms.Transform, got a {type(transform).__name__};"
            " make one with Transform.for_names(names)"
        )
    P = len(transform.names)
    arrays = {}
    for name, value, shape, what in (
        ("J", J, "(m, P)", "the Jacobian of the residuals"),
        ("r", r, "(m,)", "the residuals"),
        ("z", z, "(P,)", "the optimum's coordinates"),
    ):
        try:
            a = np.asarray(value, float)
        except (TypeError, ValueError):
            raise ValueError(f"{name} must be an array of numbers {shape}, {what}") from None
        arrays[name] = a
    J, r, z = arrays["J"], arrays["r"], arrays["z"]
    if J.ndim != 2 or J.shape[1] != P:
        raise ValueError(
            f"J has the shape {J.shape}; it must be (m, {P}), one column per fitted "
            f"parameter ({', '.join(transform.names)})"
        )
    m = J.shape[0]
    if m == 0:
        raise ValueError("J has no rows: there are no residuals to analyse")
    if r.shape != (m,):
        raise ValueError(f"r has the shape {r.shape}; it must be ({m},), one per row of J")
    if z.shape != (P,):
        raise ValueError(f"z has the shape {z.shape}; it must be ({P},), one per parameter")
    for name, a in (("J", J), ("r", r), ("z", z)):
        bad = np.argwhere(~np.isfinite(a))
        if bad.size:
            at = ", ".join(str(int(i)) for i in bad[0])
            raise ValueError(
                f"{name}[{at}] = {a[tuple(bad[0])]} is not allowed; the uncertainty needs "
                f"finite numbers (a NaN or inf {name} is not an optimum's)"
            )
    weak = _checks.positive("weak", weak)
    unidentifiable = _checks.positive("unidentifiable", unidentifiable)
    if weak > unidentifiable:
        raise ValueError(
            f"weak={weak:g} is not allowed with unidentifiable={unidentifiable:g}; "
            "it must be <= unidentifiable"
        )
    dof = m - P if dof is None else _checks.whole("dof", dof, 1, m)
    return J, r, z, dof


def summarise(status: dict, *, conditional: bool) -> str:
    """One line: which parameters are identified, weak, unidentifiable."""
    parts = []
    for key, label in (
        ("identified", "identified"),
        ("weak", "weakly constrained"),
        ("unidentifiable", "not identifiable from these data"),
    ):
        names = [n for n, s in status.items() if s == key]
        if names:
            parts.append(f"{label}: {', '.join(names)}")
    if conditional:
        parts.append("standard errors of the others hold the unidentifiable combination(s) fixed")
    return "; ".join(parts)


#: a residual variance further than this many of its sampling SDs (sqrt(2 / dof)) from 1
#: says the residuals are not at the noise level the configuration gives
RESIDUAL_SDS = 4.0


def residual_check(s2, dof, start_losses=()) -> dict:
    """Whether the residuals are at the noise level of the configuration: the residual
    variance ``s2`` (normalised residuals: about 1 there) against its sampling SD
    ``sqrt(2 / dof)``. A fit that "converged" at a far local minimum says so by nothing
    else (docs/calibration.md section 3, "Coverage of the reported uncertainty": two of
    30 twin fits ended 8 and 10 SDs above 1, one with every test of convergence met;
    ``multistart = "auto"`` runs more starts then, calibrate.optimise). ``start_losses``:
    the end losses of the starts the fit ran. Above the noise level, the summary says
    how many ended no lower, or, where they all ended within one unit of chi-square
    (``2 (max - min) / s2 <= 1``: one standard error's worth) of each other, that they
    found one minimum: then the misfit is the model's or the noise levels', as far as
    the starts can tell."""
    losses = [float(v) for v in start_losses if v is not None and math.isfinite(v)]
    out = {
        "residual_variance": s2,
        "sampling_sd": None,
        "sds_from_1": None,
        "level": None,
        "starts": len(losses),
        "starts_chi2_spread": None,
    }
    if s2 is None or not math.isfinite(s2) or not dof or dof <= 0:
        out["summary"] = "no residual variance (no residual degrees of freedom)"
        return out
    sd = math.sqrt(2.0 / dof)
    k = (s2 - 1.0) / sd
    out.update(sampling_sd=sd, sds_from_1=k)
    side = "above" if k > 0 else "below"
    # (what tells a far local minimum: more starts, or those that ended no lower)
    n = len(losses)
    spread = 2.0 * (max(losses) - min(losses)) / s2 if n > 1 and s2 > 0 else None
    which = "the last two only"
    out["starts_chi2_spread"] = spread
    if n <= 1:
        cause = "a local minimum (a multistart tells), "
    elif spread is not None and spread <= 1.0:
        cause = (
            f"not a far local minimum as far as {n} starts tell (they ended within "
            f"{spread:.2g} of chi-square of each other), so "
        )
        which = "both"
    else:
        cause = f"a local minimum ({n} starts ended no lower), "
    said = f"residual variance {s2:.3g}, {abs(k):.1f} sampling SDs {side} 1"
    if abs(k) <= RESIDUAL_SDS:
        out["level"] = "noise"
        out["summary"] = f"the residuals are at the noise level of the configuration ({said})"
    elif k > 0:
        out["level"] = "above"
        out["summary"] = (
            f"the residuals exceed the noise level of the configuration ({said}): {cause}"
            "a model that cannot follow the data, or noise levels set too small (given, or "
            "1 % of each series' largest magnitude by default); the standard errors are "
            f"scaled by it, which is right for {which}"
        )
    else:
        out["level"] = "below"
        out["summary"] = (
            f"the residuals are below the noise level of the configuration ({said}): its "
            "noise levels are larger than the data's scatter (the standard errors are "
            "scaled by the residual variance, not by them)"
        )
    return out
