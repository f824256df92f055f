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

**Serially correlated residuals** (:func:`serial_correlation`). ``s^2 (J^T J)^-1`` holds
for independent residuals. A model that cannot follow the data leaves a smooth misfit
along each series (the Karlsruhe fit: lag-1 autocorrelation 0.99 and more), and then it
understates the errors by a large factor. Beside it, :func:`analyse` computes a
sandwich (heteroskedasticity and autocorrelation consistent, Newey-West) covariance

    C_serial = m / (m - P) * A^+ S A^+,   S = sum over series of
        sum_{|l| < b} (1 - |l| / b) sum_t g_t g_{t-l}^T,   g_t = r_t J_t,

with ``A^+`` the same truncated pseudo-inverse of ``J^T J`` as above (the same
unidentifiable directions left out) and lags taken within one series only: a series is
one compared quantity of one test, readings in the order of its strains, and the
residuals of different series or tests are never paired. The Bartlett weights keep
``S`` positive semi-definite. The bandwidth ``b`` of each series is Andrews' (1991)
AR(1) plug-in for the Bartlett kernel, ``b = 1.1447 (alpha n)^(1/3)``, ``alpha = 4
rho^2 / ((1 - rho)^2 (1 + rho)^2)``, with ``rho`` the series' lag-1 autocorrelation of
the residuals (about 0, not their mean: a bias is part of the misfit) and ``n`` its
readings; the residuals' rho stands for that of the scores ``g_t`` because the Jacobian
varies slowly along a series. It is capped at half the series (:data:`BANDWIDTH_CAP`):
for rho near 1 (a smooth misfit) the rule asks for more lags than the series has, and
beyond half of it the lagged products rest on fewer than half the readings. With no
correlation (rho about 0) ``b`` is about 1 and ``S`` is White's ``sum r_t^2 J_t J_t^T``,
which agrees with ``s^2 J^T J`` within sampling for independent residuals of one level;
the factor m / (m - P) is the same degrees-of-freedom correction as s^2's. The Bartlett
estimator is biased low for strong correlation: measured on AR(1) residuals along
smooth regressors, five series of 200 readings, 400 draws
(tests/test_calibrate_uncertainty.py), its standard errors are 0.91, 0.85 and 0.79 of
the estimates' true scatter at rho = 0.5, 0.8 and 0.95, where the Gauss-Newton ones are
0.59, 0.35 and 0.19 of it (and 1.0 both at rho = 0). So they are a lower bound rather
than exact there; for a model's error (not a random process at all) they are the honest
order of magnitude, not a coverage guarantee.

The result reports, per parameter, ``std_serial`` (public units; None where ``std`` is),
and a block with the lag-1 autocorrelations (pooled and per series), the bandwidths,
the inflation ``std_serial / std`` per parameter and a one-line summary, which says
plainly when the inflation exceeds :data:`SERIAL_MATERIAL` for some parameter with a
standard error. The other fields keep their meaning: ``std``, ``interval``,
``correlation`` and ``status`` are the Gauss-Newton ones.
"""

from __future__ import annotations

import math
from collections.abc import Sequence

import numpy as np

from . import _checks
from .transforms import Transform

__all__ = [
    "analyse",
    "describe_direction",
    "residual_check",
    "serial_correlation",
    "summarise",
]

WEAK = 0.1
UNIDENTIFIABLE = 1.0
SIGNIFICANT = 0.2  # |component| of a unit direction for a parameter to be named in it
#: the largest bandwidth of a series, as a fraction of its readings (module docstring)
BANDWIDTH_CAP = 0.5
#: what an ``interval`` is (the result's ``interval_kind``): theta(z -+ std_z); that
#: joined with the parameter's values at the profile-compatible points of the other
#: parameters' profiles (:func:`calibrate.profile.widen`); a profiled parameter's own 95 %
#: profile bounds
INTERVAL_ONE_SIGMA = "one-sigma"
INTERVAL_WIDENED = "one-sigma-and-profiles"
INTERVAL_PROFILE = "profile-95"

#: an inflation std_serial / std above this, for some parameter, is said plainly
SERIAL_MATERIAL = 1.5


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
    series: Sequence[int] | None = None,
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
    series : sequence of int, optional
        The lengths of the series the residuals are made of, in their order (one per
        compared quantity of each test: :class:`calibrate.objective.Objective`'s
        order), summing to m; the serial correlation is taken within each only.
        Default one series of all m residuals.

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
        directions with their std, weak combinations in words, summary),
        ``residual_variance``, ``std_serial`` (public units, allowing for serially
        correlated residuals; None where ``std`` is) and ``serial_correlation`` (see
        the module docstring: ``method``, ``lag1``, ``series`` with each one's
        ``readings``, ``lag1`` and ``bandwidth``, ``std_z``, ``inflation``,
        ``largest_inflation``, ``material``, ``threshold``, ``summary``).
    """
    J, r, z, dof = _arguments(J, r, transform, z, weak, unidentifiable, dof)
    lengths = _series(series, J.shape[0])
    m, P = J.shape
    names = list(transform.names)
    s2 = float(r @ r) / dof if dof > 0 else math.inf
    s = math.sqrt(s2)
    _, S, Vt, dir_std = singular_directions(J, s)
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
    # the sandwich A^+ S A^+ with the same truncated pseudo-inverse A^+ of J^T J
    inv = np.zeros(S.shape)
    inv[~free] = 1.0 / S[~free] ** 2
    a_plus = (Vt.T * inv) @ Vt
    serial = serial_correlation(J, r, lengths)
    # (no degrees of freedom: every direction is left out above, a_plus is 0)
    cov_serial = (m / dof if dof > 0 else 1.0) * (a_plus @ serial.pop("meat") @ a_plus)
    std_z_serial = np.where(lost, np.inf, np.sqrt(np.maximum(np.diag(cov_serial), 0.0)))
    status, std, interval = {}, {}, {}
    # (what each interval is; calibrate.profile.widen changes it)
    interval_kind = dict.fromkeys(names, INTERVAL_ONE_SIGMA)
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
    std_serial = {
        n: None if std[n] is None else float(abs(dtheta[i]) * std_z_serial[i])
        for i, n in enumerate(names)
    }
    with np.errstate(invalid="ignore", divide="ignore"):
        ratio = std_z_serial / std_z
    inflation = {
        n: _num(ratio[i]) if std[n] is not None and std_z[i] > 0 else None
        for i, n in enumerate(names)
    }
    serial.update(
        std_z={n: _num(std_z_serial[i]) for i, n in enumerate(names)},
        inflation=inflation,
    )
    serial = _serial_verdict(serial, std, std_serial)
    summary = summarise(status, conditional=bool(free.any()))
    if serial["material"]:
        summary += "; " + serial["summary"]
    return {
        "std": std,
        "std_serial": std_serial,
        "serial_correlation": serial,
        "std_z": {n: _num(std_z[i]) for i, n in enumerate(names)},
        "interval": interval,
        "interval_kind": interval_kind,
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
            "summary": summary,
        },
    }


def singular_directions(J, s: float):
    """``(U, S, Vt, dir_std)``: the SVD of ``J`` (m x P) and each right singular
    direction's standard deviation ``s / S`` (inf where S is at round-off: never 0 * inf).

    With fewer residuals than parameters, zero rows are added first: they leave J^T J
    unchanged and give the P - m directions of its null space their singular value 0
    (the reduced SVD of the m x P matrix has m only: the others were missing, so not
    reported as undetermined); U then has P rows, the first m those of J's residuals.
    The directions the data determine are those of ``dir_std`` below the unidentifiable
    threshold (:func:`analyse`, calibrate.discretisation)."""
    J = np.asarray(J, float)
    m, P = J.shape
    padded = np.concatenate([J, np.zeros((max(P - m, 0), P))])
    U, S, Vt = np.linalg.svd(padded, full_matrices=False)
    tol = (S[0] if S.size else 0.0) * max(m, P) * np.finfo(float).eps
    dir_std = np.full(S.shape, np.inf)
    dir_std[S > tol] = s / S[S > tol]
    return U, S, Vt, dir_std


def _series(series, m: int) -> list[int]:
    """The lengths of the residuals' series, checked: whole numbers >= 1 summing to m."""
    if series is None:
        return [m]
    if isinstance(series, (str, bytes)) or not hasattr(series, "__len__"):
        raise TypeError(f"series={series!r} must be a sequence of lengths, e.g. [{m}]")
    out = [_checks.whole(f"series[{k}]", n, 1, m) for k, n in enumerate(series)]
    if sum(out) != m:
        raise ValueError(
            f"series has lengths summing to {sum(out)}; they must sum to {m}, the number "
            "of residuals (one length per series, in the residuals' order)"
        )
    return out


def andrews_bandwidth(rho: float, n: int, *, cap: float = BANDWIDTH_CAP) -> float:
    """Andrews' (1991) AR(1) plug-in bandwidth of the Bartlett kernel for a series of
    ``n`` readings with lag-1 autocorrelation ``rho``: ``1.1447 (alpha n)^(1/3)``,
    ``alpha = 4 rho^2 / ((1 - rho)^2 (1 + rho)^2)``, at least 1 (lag 0 only) and at
    most ``max(1, cap * n)``; ``|rho| >= 1`` takes the cap."""
    most = max(1.0, cap * n)
    if not abs(rho) < 1.0:
        return most
    alpha = 4.0 * rho**2 / ((1.0 - rho) ** 2 * (1.0 + rho) ** 2)
    return float(min(most, max(1.0, 1.1447 * (alpha * n) ** (1.0 / 3.0))))


def serial_correlation(J, r, series: Sequence[int]) -> dict:
    """The serial correlation of the residuals ``r`` along each of the consecutive
    series of the given lengths, and the sandwich's middle matrix (the module
    docstring): ``meat`` (P, P), the sum over series of the Bartlett-weighted lagged
    cross products of ``g_t = r_t J_t`` (lags within a series only), ``lag1`` pooled
    (``sum r_t r_(t-1) / sum r_t^2`` over every series; None where every residual is 0)
    and ``series``, each one's ``readings``, ``lag1`` (None with fewer than 2 readings
    or all residuals 0) and ``bandwidth``."""
    J = np.asarray(J, float)
    r = np.asarray(r, float)
    P = J.shape[1]
    meat = np.zeros((P, P))
    rows, num, den = [], 0.0, 0.0
    start = 0
    for n in series:
        rr, jj = r[start : start + n], J[start : start + n]
        start += n
        lagged = float(rr[1:] @ rr[:-1])
        power = float(rr @ rr)
        num, den = num + lagged, den + power
        rho = lagged / power if n > 1 and power > 0 else None
        b = andrews_bandwidth(rho, n) if rho is not None else 1.0
        g = jj * rr[:, None]
        part = g.T @ g
        for lag in range(1, min(n, math.ceil(b))):
            w = 1.0 - lag / b
            cross = g[lag:].T @ g[:-lag]
            part += w * (cross + cross.T)
        meat += part
        rows.append({"readings": int(n), "lag1": rho, "bandwidth": float(b)})
    return {
        "method": "Newey-West (Bartlett kernel) within each series; bandwidth Andrews' "
        f"AR(1) plug-in, at most {BANDWIDTH_CAP:g} of the series' readings",
        "lag1": num / den if den > 0 else None,
        "series": rows,
        "meat": meat,
    }


def _r(x: float) -> str:
    """A correlation with three decimals (0.000, not -0.000)."""
    text = f"{x:.3f}"
    return "0.000" if text == "-0.000" else text


def _serial_verdict(serial: dict, std: dict, std_serial: dict) -> dict:
    """``serial`` with ``largest_inflation``, ``material``, ``threshold`` and its
    ``summary`` line."""
    rho = serial["lag1"]
    said = "lag-1 r unknown" if rho is None else f"lag-1 r = {_r(rho)}"
    by = [s["lag1"] for s in serial["series"] if s["lag1"] is not None]
    if len(by) > 1:
        said += f" pooled, {_r(min(by))} to {_r(max(by))} by series"
    ratios = {n: v for n, v in serial["inflation"].items() if v is not None}
    largest = max(ratios.values()) if ratios else None
    material = largest is not None and largest > SERIAL_MATERIAL
    serial = {
        **serial,
        "largest_inflation": largest,
        "material": bool(material),
        "threshold": SERIAL_MATERIAL,
    }
    if largest is None:
        serial["summary"] = (
            f"residuals along the series: {said}; no standard errors to compare "
            "(no parameter has one)"
        )
    elif material:
        worst = sorted(ratios, key=lambda n: -ratios[n])
        what = ", ".join(
            f"{n} {std[n]:.3g} -> {std_serial[n]:.3g} (x{ratios[n]:.1f})" for n in worst
        )
        serial["summary"] = (
            f"the residuals are serially correlated along the series ({said}); standard "
            f"errors that allow for it (std_serial) are up to {largest:.1f} times larger: "
            f"{what}; the Gauss-Newton std assumes independent residuals and understates "
            "the uncertainty"
        )
    else:
        low = min(ratios.values())
        serial["summary"] = (
            f"no material serial correlation of the residuals along the series ({said}); "
            f"standard errors that allow for it (std_serial) are {low:.2f} to {largest:.2f} "
            "times std"
        )
    return serial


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


def residual_check(s2, dof, start_losses=(), serial: dict | None = None) -> dict:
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
    the starts can tell. Scaling the standard errors by ``s2`` is right for noise levels
    set too small (independent scatter), not for a model's error, which is smooth along
    each series: ``serial`` (:func:`analyse`'s ``serial_correlation``) gives the lag-1
    autocorrelation and the inflation of the errors that allow for it, and the summary
    quotes them."""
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
    out["starts_chi2_spread"] = spread
    if n <= 1:
        cause = "a local minimum (a multistart tells), "
    elif spread is not None and spread <= 1.0:
        cause = (
            f"not a far local minimum as far as {n} starts tell (they ended within "
            f"{spread:.2g} of chi-square of each other), so "
        )
    else:
        cause = f"a local minimum ({n} starts ended no lower), "
    said = f"residual variance {s2:.3g}, {abs(k):.1f} sampling SDs {side} 1"
    if abs(k) <= RESIDUAL_SDS:
        out["level"] = "noise"
        out["summary"] = f"the residuals are at the noise level of the configuration ({said})"
        if serial and serial.get("material"):  # (correlated all the same: a misfit's sign)
            out["summary"] += (
                ", but correlated along the series: the standard errors are scaled by it, "
                "which is right for independent scatter only" + _serial_clause(serial)
            )
    elif k > 0:
        out["level"] = "above"
        out["summary"] = (
            f"the residuals exceed the noise level of the configuration ({said}): {cause}"
            "a model that cannot follow the data, or noise levels set too small (given, or "
            "1 % of each series' largest magnitude by default); the standard errors are "
            "scaled by it, which is right for noise levels set too small (independent "
            "scatter), not for a model's error, which is correlated along each series"
            + _serial_clause(serial)
        )
    else:
        out["level"] = "below"
        out["summary"] = (
            f"the residuals are below the noise level of the configuration ({said}): its "
            "noise levels are larger than the data's scatter (the standard errors are "
            "scaled by the residual variance, not by them)"
        )
        if serial and serial.get("material"):
            out["summary"] += "; but they are correlated along the series" + _serial_clause(serial)
    return out


def _serial_clause(serial: dict | None) -> str:
    """What the serial correlation says, for :func:`residual_check`'s summary."""
    if not serial or serial.get("lag1") is None:
        return ""
    rho, most = serial["lag1"], serial.get("largest_inflation")
    if most is None:
        return f" (lag-1 autocorrelation {_r(rho)})"
    if serial.get("material"):
        return (
            f": here the lag-1 autocorrelation is {_r(rho)} and standard errors that allow "
            f"for it (std_serial) are up to {most:.1f} times larger"
        )
    return (
        f": here the lag-1 autocorrelation is {_r(rho)} and standard errors that allow "
        f"for it (std_serial) are at most {most:.2f} times std, so the scaling holds"
    )
