"""Symmetries of a loading programme and of an orientation rule (docs/numerics.md 4).

A map of the axes (the reflection x3 -> -x3, or a swap of two axes) that leaves a
scene's programme (its start and every control row) and the orientation rule unchanged
leaves the exact response unchanged too: simple shear in the 1-2 plane from an
isotropic start has sigma_11 = sigma_22 all along. The integrated response keeps that
symmetry only to round-off, and at a bifurcation of the homogenised response (constant-
volume simple shear of dense sand, docs/stability.md D10) round-off grows into a
different branch whose size depends on the number of steps. The integrator therefore
averages the homogenised sums (the compliance D, the dilatancy vector b, the
correction's strain) over the group such maps generate
(``integrator.Config.symmetric``), which keeps a symmetric programme on its symmetric
path at the cost of a few operations on 6 x 6 matrices per solve.

In Voigt components (11, 22, 33, 23, 13, 12) every map here is a signed permutation:
the image of a stress ``x`` is ``signs * x[perm]``.
"""

from __future__ import annotations

import functools

import jax.numpy as jnp
import numpy as np

from .orientations import get_rule, mirror_half, symmetric_part

#: The maps of the axes considered, as 3 x 3 orthogonal matrices.
AXIS_MAPS: dict[str, np.ndarray] = {
    "mirror-3": np.diag([1.0, 1.0, -1.0]),
    "swap-12": np.eye(3)[[1, 0, 2]],
    "swap-13": np.eye(3)[[2, 1, 0]],
    "swap-23": np.eye(3)[[0, 2, 1]],
}

#: Voigt components as tensor indices
_PAIRS = ((0, 0), (1, 1), (2, 2), (1, 2), (0, 2), (0, 1))


def voigt_map(name: str) -> tuple[tuple[int, ...], tuple[float, ...]]:
    """(perm, signs) of the map ``name`` on Voigt components: Q sigma Q^T in Voigt form
    is ``signs * sigma[perm]``."""
    _check(name)
    return _voigt_of(tuple(map(tuple, AXIS_MAPS[name])))


def _check(name: str) -> None:
    if name not in AXIS_MAPS:
        raise ValueError(f"unknown symmetry {name!r}; allowed: {', '.join(AXIS_MAPS)}")


@functools.cache
def _voigt_of(Q: tuple) -> tuple[tuple[int, ...], tuple[float, ...]]:
    Q = np.asarray(Q, float)
    M = np.zeros((6, 6))
    for i, (a, b) in enumerate(_PAIRS):  # column i: the image of unit component i
        t = np.zeros((3, 3))
        t[a, b] = t[b, a] = 1.0
        img = Q @ t @ Q.T
        M[:, i] = [img[p, q] for p, q in _PAIRS]
    perm = tuple(int(np.argmax(np.abs(M[i]))) for i in range(6))
    signs = tuple(float(M[i, perm[i]]) + 0.0 for i in range(6))
    return perm, signs


@functools.cache
def group(names: tuple[str, ...]) -> tuple[tuple[tuple[int, ...], tuple[float, ...]], ...]:
    """Every element of the group the maps ``names`` generate, as signed permutations
    of Voigt components, the identity first, in a fixed order (so that a program is
    the same from one call to the next)."""
    return tuple(_voigt_of(M) for M in group3(tuple(names)))


@functools.cache
def invariant_basis(names: tuple[str, ...]) -> np.ndarray:
    """An orthonormal basis (6, m) of the Voigt vectors that every map of the group of
    ``names`` leaves unchanged (the range of :func:`average` on vectors): the
    identity for no maps."""
    P = np.zeros((6, 6))
    for perm, signs in group(tuple(names)):
        M = np.zeros((6, 6))
        M[np.arange(6), perm] = signs  # (M x)_i = signs_i x_perm_i
        P += M
    P /= len(group(tuple(names)))
    vals, vecs = np.linalg.eigh(0.5 * (P + P.T))
    basis = vecs[:, vals > 0.5]
    basis.setflags(write=False)  # (cached: shared by every caller)
    return basis


def average(x, names: tuple[str, ...]):
    """The mean of ``x`` (a Voigt vector or 6 x 6 matrix) over the images of the group
    of ``names``: (1/|G|) sum_g M_g x (vector) or M_g x M_g^T (matrix). ``x`` itself
    when ``names`` is empty.

    Computed by orbits (:func:`_orbit_operator`): the mean of each orbit of components
    (with their signs), copied with its sign to each member. So the result is exactly
    symmetric (each orbit's sum is computed once, in one order), and the traced program
    does not grow with the group: a sum of its 48 images (an isotropic start on
    bazant-oh-74) took 11-22 s of a first call's compile, against 2.8-3.7 s. Where every
    orbit is one component (mirror-3 alone) it is a mask."""
    if len(group(tuple(names))) == 1:
        return x
    members, coeff, index, sign = _orbit_operator(tuple(names), x.ndim)
    sign = jnp.asarray(sign.reshape(x.shape), x.dtype)
    if members.shape[1] == 1:  # each component its own orbit: kept or forced to zero
        return sign * x
    flat = x.reshape(-1)
    means = jnp.sum(jnp.asarray(coeff, x.dtype) * flat[members], axis=1)
    return sign * means[index].reshape(x.shape)


@functools.cache
def _orbit_operator(names: tuple[str, ...], ndim: int):
    """(members, coeff, index, sign) with mean(x) = sign * m[index], m = sum over the
    second axis of coeff * x.ravel()[members], for the group of ``names`` on Voigt
    vectors (``ndim`` 1) or 6 x 6 matrices (2, row-major). Row o of ``members`` holds the
    components of orbit o (padded with its first one, at ``coeff`` 0), ``coeff`` their
    signs relative to its first over the orbit's size; ``index`` is the orbit of each
    component and ``sign`` its sign relative to the orbit's first (0 where the group
    forces the component to zero: it is its own image with the opposite sign)."""
    images = []
    for perm, signs in group(names):
        P = np.zeros((6, 6))
        P[np.arange(6), perm] = signs
        images.append(P if ndim == 1 else np.kron(P, P))  # vec(P X P^T) = (P (x) P) vec(X)
    A = sum(images) / len(images)  # the mean as a matrix: row i, the mean of component i
    n = A.shape[0]
    first, sign = np.arange(n), np.ones(n)
    for i in range(n):
        if not np.any(A[i]):
            sign[i] = 0.0
            continue
        for M in images:  # the smallest component the group maps i to, with its sign
            j = int(np.argmax(np.abs(M[i])))
            if j < first[i]:
                first[i], sign[i] = j, M[i, j]
    orbits = sorted({int(f) for f, s in zip(first, sign, strict=True) if s != 0})
    index = np.array(
        [orbits.index(int(f)) if s != 0 else 0 for f, s in zip(first, sign, strict=True)]
    )
    cols = [np.flatnonzero(A[o]) for o in orbits]
    width = max(len(c) for c in cols)
    members = np.array([np.pad(c, (0, width - len(c)), constant_values=c[0]) for c in cols])
    coeff = np.array(
        [np.pad(A[o, c], (0, width - len(c))) for o, c in zip(orbits, cols, strict=True)]
    )
    return members, coeff, index, sign


def _canonical(A_s, A_e, values, absolute) -> list:
    """Control rows up to their signs (a row and its negative with the negated value
    are the same constraint), rounded and sorted, for comparing sets of rows."""
    coeffs = np.concatenate([A_s, A_e], axis=1)
    lead = coeffs[np.arange(len(coeffs)), np.argmax(np.abs(coeffs) > 1e-12, axis=1)]
    sign = np.where(lead > 0, 1.0, -1.0)[:, None]
    X = np.round(sign * np.concatenate([coeffs, np.asarray(values)[:, None]], axis=1), 12)
    return sorted(zip(map(tuple, X + 0.0), map(bool, absolute), strict=True))


def programme_maps(sigma0, segments_rows) -> tuple[str, ...]:
    """The maps of :data:`AXIS_MAPS` under which a programme is unchanged: its Voigt
    start ``sigma0`` and, segment by segment, its set of Voigt control rows
    ``(A_sigma, A_eps, value, absolute)`` (a row maps to ``A M^T``)."""
    s0 = np.asarray(sigma0, float)
    segs = []
    for rows in segments_rows:
        A_s = np.stack([r[0] for r in rows])
        A_e = np.stack([r[1] for r in rows])
        values = np.array([float(r[2]) for r in rows])
        absolute = [r[3] for r in rows]
        segs.append((A_s, A_e, values, absolute, _canonical(A_s, A_e, values, absolute)))
    found = []
    for name in AXIS_MAPS:
        perm, signs = voigt_map(name)
        M = np.zeros((6, 6))
        M[np.arange(6), perm] = signs
        if not np.allclose(M @ s0, s0, rtol=0.0, atol=1e-15 * max(1.0, np.max(np.abs(s0)))):
            continue
        if all(
            _canonical(A_s @ M.T, A_e @ M.T, values, absolute) == mine
            for A_s, A_e, values, absolute, mine in segs
        ):
            found.append(name)
    return tuple(found)


@functools.cache
def group3(names: tuple[str, ...]) -> tuple:
    """The group the maps ``names`` generate, as 3 x 3 matrices (nested tuples, the
    identity first), for :func:`micromech.orientations.symmetric_part`."""
    for n in names:
        _check(n)
    gens = [AXIS_MAPS[n] for n in names]
    out = [np.eye(3)]
    frontier = [np.eye(3)]
    while frontier:
        new = []
        for g in frontier:
            for h in gens:
                hg = h @ g
                if not any(np.array_equal(hg, m) for m in out):
                    out.append(hg)
                    new.append(hg)
        frontier = new
    return tuple(tuple(map(tuple, m + 0.0)) for m in out)


def reduced_rule(rule: str, names: tuple[str, ...]):
    """One orientation of each orbit of the group of ``names`` on ``rule``, with the
    orbit's weight (None if the rule is not closed under them); the mirror half for
    mirror-3 alone."""
    if tuple(names) == ("mirror-3",):
        return mirror_half(rule)
    return symmetric_part(rule, group3(tuple(names)), "reduced by " + ", ".join(names))


@functools.cache
def rule_closed(rule: str, name: str) -> bool:
    """Whether the 3D rule ``rule`` is unchanged by the map ``name``: every normal's
    image (or its antipode) is a normal of the rule with the same weight."""
    return get_rule(rule).axisymmetric is False and reduced_rule(rule, (name,)) is not None
