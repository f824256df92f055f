"""Small dense linear algebra for the integrator, written for XLA:CPU.

The integrator's arrays are tiny (a few dozen orientations, 2 or 6 stress components),
so the cost of a step is the number of kernels, not arithmetic. Two things here keep
that number low:

- :func:`contract` evaluates an einsum as a broadcast multiply and a sum, which XLA
  fuses with its neighbours (an einsum becomes a separate ``dot`` kernel on CPU);
- :func:`solve_mixed` solves the mixed-control system of a step by blocks: the
  volumetric coupling ``I - b vol^T`` is inverted by Sherman-Morrison and, for
  axisymmetric scenes (k = 2), the remaining 2x2 system in closed form, so no LAPACK
  call (and no pivoting loop) is left in the step.

Both were measured against ``jnp.einsum`` / ``jnp.linalg.solve`` on the default drained
triaxial (docs/performance.md, the profile table): the same stresses to 1e-14 MPa and
0.62 of the time of the Heun step.
"""

from __future__ import annotations

import jax.numpy as jnp


def contract(spec: str, *ops):
    """``jnp.einsum(spec, *ops)`` as a broadcast multiply-sum (fusible on CPU)."""
    ins, out = spec.replace(" ", "").split("->")
    ins = ins.split(",")
    letters = list(out) + sorted(set("".join(ins)) - set(out))
    sizes = {}
    for s, o in zip(ins, ops, strict=True):
        for c, n in zip(s, o.shape, strict=True):
            sizes[c] = n
    prod = None
    for s, o in zip(ins, ops, strict=True):
        o = jnp.transpose(o, [s.index(c) for c in letters if c in s])
        o = o.reshape([sizes[c] if c in s else 1 for c in letters])
        prod = o if prod is None else prod * o
    axes = tuple(range(len(out), len(letters)))
    return jnp.sum(prod, axis=axes) if axes else prod


def _inv2(A):
    adj = jnp.stack([jnp.stack([A[1, 1], -A[0, 1]]), jnp.stack([-A[1, 0], A[0, 0]])])
    return adj / det_small(A)


def solve_small(A, y):
    """``A^-1 y`` for a k x k matrix; closed form for k <= 2 (inf/NaN when singular,
    as ``jnp.linalg.solve`` gives)."""
    k = A.shape[0]
    if k == 1:
        return y / A[0, 0]
    if k == 2:
        return contract("ij,j->i", _inv2(A), y)
    return jnp.linalg.solve(A, y)


def det_small(A):
    """``det A`` for a k x k matrix; closed form for k <= 3."""
    k = A.shape[0]
    if k == 1:
        return A[0, 0]
    if k == 2:
        return A[0, 0] * A[1, 1] - A[0, 1] * A[1, 0]
    if k == 3:
        return (
            A[0, 0] * (A[1, 1] * A[2, 2] - A[1, 2] * A[2, 1])
            - A[0, 1] * (A[1, 0] * A[2, 2] - A[1, 2] * A[2, 0])
            + A[0, 2] * (A[1, 0] * A[2, 1] - A[1, 1] * A[2, 0])
        )
    return jnp.linalg.det(A)


def bordered_control(D, b, vol, A_s, A_e):
    """The (k + 1) x (k + 1) matrix

        P = [[A_s + A_e D, A_e b], [-vol^T D, s]],   s = 1 - vol . b,

    whose determinant is s det K, with K = A_s + A_e QD the matrix :func:`solve_mixed`
    inverts (QD = (I - b vol^T)^-1 D); no division by s. P is singular where K
    is, where the control rows stop fixing a finite response of the tangent, and not
    where s passes through zero (the compliance QD through infinity, at a peak under
    strain control, which K^-1 passes through zero)."""
    s = 1.0 - jnp.sum(vol * b)
    top = jnp.concatenate(
        [A_s + contract("ij,jk->ik", A_e, D), contract("ij,j->i", A_e, b)[:, None]], axis=1
    )
    bottom = jnp.concatenate([-contract("i,ij->j", vol, D), s[None]])[None, :]
    return jnp.concatenate([top, bottom], axis=0)


def solve_mixed(D, b, vol, A_s, A_e, y1, y2):
    """Solve for (d sigma, d eps) the 2k x 2k system of one step

        -D d sigma + (I - b vol^T) d eps = y1     (homogenised tangent)
        A_s d sigma + A_e d eps         = y2     (control rows)

    Sherman-Morrison: (I - b vol^T)^-1 = I + b vol^T / (1 - vol . b). Returns
    (d sigma, d eps); non-finite where the control problem is singular."""
    s = 1.0 - jnp.sum(vol * b)
    QD = D + b[:, None] * contract("i,ij->j", vol, D)[None, :] / s  # (I - b vol^T)^-1 D
    K = A_s + contract("ij,jk->ik", A_e, QD)

    def blocks(r1, r2):
        Qy = r1 + b * jnp.sum(vol * r1) / s
        ds = solve_small(K, r2 - contract("ij,j->i", A_e, Qy))
        return ds, Qy + contract("ij,j->i", QD, ds)

    dsigma, deps = blocks(y1, y2)
    if jnp.finfo(D.dtype).bits >= 64:
        return dsigma, deps
    # below float64, one step of iterative refinement: near a peak K is ill-conditioned
    # and, in float32, the control rows (an undrained test's eps_v = 0) would hold only
    # to cond(K) x round-off without it. In float64 the refinement changed no residual
    # of the twin calibration in its last bit and cost 57 of its 567 kernels
    # (docs/performance-history.md, session 5), so it is left out there.
    res1 = y1 + contract("ij,j->i", D, dsigma) - deps + b * jnp.sum(vol * deps)
    res2 = y2 - contract("ij,j->i", A_s, dsigma) - contract("ij,j->i", A_e, deps)
    c_sigma, c_eps = blocks(res1, res2)
    return dsigma + c_sigma, deps + c_eps
