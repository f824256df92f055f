"""Quadrature rules over contact orientations.

Every rule here is centrally symmetric and the model is even in the normal (a contact
seen from either grain is the same contact), so a rule is stored as its **hemisphere**
half: unit normals ``n`` of shape (N, 3) and weights ``w`` of shape (N,) summing to 1.
The paper's 74-point rule is therefore 37 evaluations.

Rules for axisymmetric scenes live on one meridian: ``n`` has shape (N, 2) holding
(cos theta, sin theta), theta the angle to the symmetry (axial) axis; the azimuthal
integral is done in closed form by the homogenisation.
"""

from __future__ import annotations

import functools
import itertools
import math
from typing import NamedTuple

import numpy as np


class Rule(NamedTuple):
    name: str
    normals: np.ndarray  # (N, 3) hemisphere unit normals, or (N, 2) meridian (cos, sin)
    weights: np.ndarray  # (N,), positive, sum 1
    axisymmetric: bool
    degree: int  # highest polynomial degree integrated exactly on the sphere


# Bazant & Oh (1986) 37-point hemisphere rule (MODEL.md section 3): generators and weights.
_BAZANT_OH_74 = [
    ((1.0, 0.0, 0.0), 0.01072388573030),
    ((1 / math.sqrt(2), 1 / math.sqrt(2), 0.0), 0.02114160951980),
    ((0.951077869651, 0.308951267775, 0.0), 0.00535505590837),
    ((0.335154591939, 0.335154591939, 0.880535518310), 0.01677709091560),
    ((1 / math.sqrt(3), 1 / math.sqrt(3), 1 / math.sqrt(3)), 0.01884823095080),
]


def _orbit(v):
    """All permutations and sign changes of v, unique, as an array."""
    pts = set()
    for perm in itertools.permutations(v):
        for signs in itertools.product((1, -1), repeat=3):
            pts.add(tuple(round(s * c, 12) for s, c in zip(signs, perm, strict=True)))
    return np.array(sorted(pts))


def _hemisphere(normals, weights):
    """Keep one of each antipodal pair (first nonzero component positive), weight doubled."""
    keep = []
    for i, p in enumerate(normals):
        nz = p[np.abs(p) > 1e-12][0]
        if nz > 0:
            keep.append(i)
    n = normals[keep]
    w = 2.0 * weights[keep]
    return n, w


def bazant_oh_74() -> Rule:
    pts, wts = [], []
    for gen, w in _BAZANT_OH_74:
        o = _orbit(gen)
        pts.append(o)
        wts.append(np.full(len(o), w))
    n = np.concatenate(pts)
    w = np.concatenate(wts)
    n = n / np.linalg.norm(n, axis=1, keepdims=True)
    n, w = _hemisphere(n, w)
    # The table's weights sum to 1 on the full sphere up to the printed digits.
    w = w / w.sum()
    return Rule("bazant-oh-74", n, w, False, 11)


def gauss_product(n_theta: int, n_phi: int | None = None) -> Rule:
    """Product rule: Gauss-Legendre in z = cos(theta) on the hemisphere [0, 1] times the
    trapezoidal rule in azimuth. Positive weights; exact on the sphere for polynomials of
    degree min(4 n_theta - 1, n_phi - 1) that are even in n."""
    n_phi = n_phi if n_phi is not None else 2 * n_theta
    x, wx = np.polynomial.legendre.leggauss(2 * n_theta)
    z, wz = x[x > 0], wx[x > 0]  # half of an even-order rule on [-1, 1]
    # the upper hemisphere z > 0 with the full circle of azimuths: every antipodal pair
    # of the sphere once
    phi = (np.arange(n_phi) + 0.5) * (2.0 * math.pi / n_phi)
    zz, pp = np.meshgrid(z, phi, indexing="ij")
    s = np.sqrt(1 - zz**2)
    n = np.stack([s * np.cos(pp), s * np.sin(pp), zz], axis=-1).reshape(-1, 3)
    w = (np.repeat(wz[:, None], n_phi, axis=1) / n_phi).reshape(-1)
    w = w / w.sum()
    degree = min(4 * n_theta - 1, n_phi - 1)
    return Rule(f"gauss-{n_theta}x{n_phi}", n, w, False, degree)


def axisymmetric(n_theta: int) -> Rule:
    """Meridian rule for axisymmetric states: Gauss-Legendre in cos(theta) on [0, 1]."""
    x, wx = np.polynomial.legendre.leggauss(2 * n_theta)
    c, wc = x[x > 0], wx[x > 0]
    n = np.stack([c, np.sqrt(1 - c**2)], axis=-1)
    w = wc / wc.sum()
    return Rule(f"axisym-{n_theta}", n, w, True, 4 * n_theta - 1)


#: The largest N of axisym-N and gauss-NxM, and M of gauss-NxM: the nodes in theta are an
#: eigenvalue problem of size 2N (numpy's leggauss: about 40 s at N = 2048 on a loaded
#: 2-core machine, and memory as N squared); the suite's reference is axisym-2048, and
#: axisym-1024 is within 0.02 % of its peak q (docs/performance.md)
MAX_NODES = 4096
MAX_AZIMUTHS = 65536
#: ... and of the N M orientations of gauss-NxM (gauss-8x16 has 128, bazant-oh-74 37)
MAX_ORIENTATIONS = 2**20


def _sizes(name: str) -> tuple[int, int | None] | None:
    """(N, M) of 'gauss-NxM' (M: 2 N where not given), (N, None) of 'axisym-N', None for a
    name of neither form."""
    if name.startswith("gauss-"):
        parts, most = name[len("gauss-") :].split("x"), 2
    elif name.startswith("axisym-"):
        parts, most = [name[len("axisym-") :]], 1
    else:
        return None
    # (0 is a size, refused as below the minimum, MIN_NODES, with the minimum named)
    if len(parts) > most or not all(p.isdecimal() for p in parts):
        return None
    nt = int(parts[0])
    if most == 1:
        return nt, None
    return nt, int(parts[1]) if len(parts) > 1 else 2 * nt


#: The least N of axisym-N and gauss-NxM, and M of gauss-NxM, that integrate exactly the
#: moments of the contact normal the model is built from: the homogenisation's
#: <n_i n_j> = delta_ij / 3 and, for the elastic compliance (the static hypothesis:
#: strain from contact forces along n, twice), the degree-4 moments <n_i n_j n_k n_l> =
#: (d_ij d_kl + d_ik d_jl + d_il d_jk) / 15. Gauss-Legendre with 2 N nodes in cos(theta)
#: is exact to degree 4 N - 1 (N = 1: <n_3^4> = 1/9, not 1/5); M azimuths integrate
#: cos(k phi) for k < M, and the degree-4 monomials hold k up to 4 (M = 4: <n_1^4> is
#: 2/15, not 1/5; M = 3 misses the k = 3 of n_1^3 n_3). On the meridian (axisym-N, the
#: azimuth in closed form) the same moments are <cos^2> = 1/3 and <cos^4> = 1/5.
#: Before this check gauss-1x1 ran a drained triaxial of dense sand (e0 0.57) to a peak q
#: of 13,750 kPa at p0 = 100 kPa (axisym-32: 324 kPa).
MIN_NODES = 2
MIN_AZIMUTHS = 5
#: the moments every rule is checked against, and the tolerance (round-off of the
#: largest rules' sums)
MOMENT_TOL = 1e-9


def _minimum_text() -> str:
    return (
        f"allowed: gauss-NxM with N >= {MIN_NODES} and M >= {MIN_AZIMUTHS} (gauss-N is "
        f"gauss-Nx2N, so N >= {max(MIN_NODES, (MIN_AZIMUTHS + 1) // 2)}), axisym-N with "
        f"N >= {MIN_NODES}, or bazant-oh-74"
    )


def moment_error(rule: Rule) -> float:
    """The largest error of ``rule`` on the moments of the unit normal up to degree 4
    (:data:`MIN_NODES`): <n_i n_j> = delta_ij / 3 and <n_i n_j n_k n_l> = (d_ij d_kl +
    d_ik d_jl + d_il d_jk) / 15, or for a meridian rule <cos^2> = 1/3 and <cos^4> = 1/5;
    and of the weights' sum, 1."""
    n, w = np.asarray(rule.normals, float), np.asarray(rule.weights, float)
    errors = [abs(w.sum() - 1.0)]
    if rule.axisymmetric:
        c2 = n[:, 0] ** 2
        errors += [abs(w @ c2 - 1 / 3), abs(w @ c2**2 - 1 / 5)]
        return max(errors)
    eye = np.eye(3)
    m2 = np.einsum("a,ai,aj->ij", w, n, n)
    errors.append(np.max(np.abs(m2 - eye / 3)))
    exact4 = (
        np.einsum("ij,kl->ijkl", eye, eye)
        + np.einsum("ik,jl->ijkl", eye, eye)
        + np.einsum("il,jk->ijkl", eye, eye)
    ) / 15
    # (by pairs: n_i n_j once per orientation, then their products)
    nn = np.einsum("ai,aj->aij", n, n).reshape(len(n), 9)
    m4 = np.einsum("a,ap,aq->pq", w, nn, nn).reshape(3, 3, 3, 3)
    errors.append(np.max(np.abs(m4 - exact4)))
    return float(max(errors))


def _check_moments(rule: Rule) -> Rule:
    """``rule`` if it integrates the moments of :func:`moment_error` exactly (to
    :data:`MOMENT_TOL`); otherwise refused, naming the least rules that do."""
    err = moment_error(rule)
    if not err <= MOMENT_TOL:
        raise ValueError(
            f"orientation rule {rule.name!r} is too coarse: it integrates the moments of "
            "the contact normal the model is built from (<n_i n_j> = delta_ij/3 and the "
            f"degree-4 moments of the elastic compliance) with an error of {err:.3g}; "
            + _minimum_text()
        )
    return rule


def _parse(name: str) -> Rule:
    if not isinstance(name, str):  # (an int, say, died in str.startswith)
        raise ValueError(
            f"orientation rule {name!r} is not allowed; it must be a name such as "
            "'bazant-oh-74', 'gauss-8x16' or 'axisym-12'"
        )
    if name in ("bazant-oh-74", "paper-74", "74"):
        return _check_moments(bazant_oh_74())
    sizes = _sizes(name)
    if sizes is None:
        raise ValueError(
            f"unknown orientation rule {name!r}; allowed: 'bazant-oh-74' (the paper's), "
            "'gauss-NxM' (positive product rule, e.g. gauss-8x16), 'axisym-N' (axisymmetric "
            "scenes only, e.g. axisym-12)"
        )
    nt, nphi = sizes
    if nt < MIN_NODES or (nphi is not None and nphi < MIN_AZIMUTHS):
        given = f"N = {nt}" + (f", M = {nphi}" if nphi is not None else "")
        raise ValueError(
            f"orientation rule {name!r} is too coarse ({given}): it does not integrate "
            "exactly the moments of the contact normal the model is built from "
            "(<n_i n_j> = delta_ij/3 and the degree-4 moments of the elastic compliance); "
            + _minimum_text()
        )
    if nt > MAX_NODES or (
        nphi is not None and (nphi > MAX_AZIMUTHS or nt * nphi > MAX_ORIENTATIONS)
    ):
        limits = f"N <= {MAX_NODES}" + (
            f", M <= {MAX_AZIMUTHS} and N M <= {MAX_ORIENTATIONS}" if nphi is not None else ""
        )
        raise ValueError(
            f"orientation rule {name!r} is too large; allowed: {limits} (axisym-1024 is "
            "within 0.02 % of axisym-2048, the suite's reference; the nodes of such rules "
            "take tens of seconds, and memory grows as N squared)"
        )
    return _check_moments(axisymmetric(nt) if nphi is None else gauss_product(nt, nphi))


@functools.lru_cache(maxsize=64)
def get_rule(name: str) -> Rule:
    """Look a rule up by name: 'bazant-oh-74', 'gauss-NxM', 'axisym-N'. A rule too
    coarse to integrate the degree-4 moments of the normal exactly (:data:`MIN_NODES`,
    :data:`MIN_AZIMUTHS`) is refused; :func:`gauss_product` and :func:`axisymmetric`
    build any size."""
    return _parse(name)


MIRROR_3 = ((1.0, 0.0, 0.0), (0.0, 1.0, 0.0), (0.0, 0.0, -1.0))  # x3 -> -x3
IDENTITY = ((1.0, 0.0, 0.0), (0.0, 1.0, 0.0), (0.0, 0.0, 1.0))


def mirror_half(name: str) -> Rule | None:
    """The rule ``name`` for states symmetric under the reflection x3 -> -x3: one of
    each pair of orientations that are mirror images (n and (n1, n2, -n3), or its
    antipode (-n1, -n2, n3)) with the pair's weight, and the orientations that are
    their own image (n3 = 0) with theirs. The integrator adds the mirror image of every
    homogenised sum (``integrator.Config.mirror``). None for an axisymmetric rule or
    one that is not closed under the reflection."""
    return symmetric_part(name, (IDENTITY, MIRROR_3), "mirror half")


@functools.lru_cache(maxsize=64)
def symmetric_part(name: str, maps: tuple, label: str = "symmetric part") -> Rule | None:
    """The rule ``name`` for states symmetric under a group of maps of the axes
    (``maps``: 3 x 3 orthogonal matrices as nested tuples, closed under products, the
    identity first): one orientation of each orbit (its images; an orientation and its
    antipode are one) with the orbit's weight. None for an axisymmetric rule or one that
    is not closed under the maps (an image that is not a normal of the rule, or is one
    of another weight)."""
    rule = get_rule(name)
    if rule.axisymmetric:
        return None
    n, w = np.asarray(rule.normals, float), np.asarray(rule.weights, float)
    mats = [np.asarray(m, float) for m in maps]
    index = {_key(v): j for j, v in enumerate(n)}
    keep, weights, used = [], [], np.zeros(len(n), bool)
    for i in range(len(n)):
        if used[i]:
            continue
        orbit = []
        for M in mats:
            j = _find(n, index, M @ n[i])
            if j is None or abs(w[j] - w[i]) > 1e-12 * max(w[i], 1e-300):
                return None
            if j not in orbit:
                orbit.append(j)
        used[orbit] = True
        keep.append(i)
        total = 0.0
        for j in orbit:
            total += w[j]
        weights.append(total)
    return Rule(f"{name} ({label})", n[keep], np.asarray(weights), False, rule.degree)


def _key(v) -> tuple:
    """A normal up to its antipode, rounded: the same key for n and -n."""
    v = np.round(v, 9) + 0.0
    lead = v[np.flatnonzero(v)[0]]
    return tuple(v if lead > 0 else -v + 0.0)


def _find(n, index: dict, v) -> int | None:
    """The normal of ``n`` that is ``v`` or its antipode (None if none is)."""
    j = index.get(_key(v))
    if j is not None and min(np.linalg.norm(n[j] - v), np.linalg.norm(n[j] + v)) <= 1e-9:
        return j
    # a key on a rounding boundary: search
    dist = np.minimum(np.linalg.norm(n - v, axis=1), np.linalg.norm(n + v, axis=1))
    j = int(np.argmin(dist))
    return j if dist[j] <= 1e-9 else None


RULE_NAMES_HELP = (
    "bazant-oh-74 (or paper-74, 74), gauss-NxM (N >= 2, M >= 5; gauss-N is gauss-Nx2N), "
    "axisym-N (N >= 2)"
)
