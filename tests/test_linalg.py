"""The integrator's small linear algebra (micromech._linalg)."""

import numpy as np
import pytest

from micromech._linalg import bordered_control, det_small, solve_mixed


@pytest.mark.parametrize("k", [1, 2, 3, 4, 7])
def test_det_small_is_the_determinant(k):
    rng = np.random.default_rng(k)
    for _ in range(20):
        A = rng.normal(size=(k, k))
        assert float(det_small(A)) == pytest.approx(np.linalg.det(A), rel=1e-12, abs=1e-14)


@pytest.mark.parametrize("k", [2, 6])
def test_the_bordered_control_matrix_has_the_determinant_s_det_k(k):
    """det P = s det K, K = A_s + A_e (I - b vol^T)^-1 D the matrix of one step
    (D13's check): so P is singular where the step's solve is, and stays finite where s
    passes through zero, where K does not."""
    rng = np.random.default_rng(10 + k)
    vol = rng.normal(size=k)
    for _ in range(50):
        D, A_s, A_e = (rng.normal(size=(k, k)) for _ in range(3))
        b = 0.5 * rng.normal(size=k)
        s = 1.0 - vol @ b
        K = A_s + A_e @ np.linalg.solve(np.eye(k) - np.outer(b, vol), D)
        P = np.asarray(bordered_control(D, b, vol, A_s, A_e))
        assert P.shape == (k + 1, k + 1)
        assert np.linalg.det(P) == pytest.approx(s * np.linalg.det(K), rel=1e-9)
    # at s = 0 (b . vol = 1) K has no inverse-free form, and P is still finite
    b = vol / (vol @ vol)
    assert np.all(np.isfinite(np.asarray(bordered_control(D, b, vol, A_s, A_e))))
    # where P is singular, so is the step's solve
    y = rng.normal(size=k)
    A_s = -A_e @ np.linalg.solve(np.eye(k) - np.outer(0.3 * b, vol), D)  # K = 0
    ds, _ = solve_mixed(D, 0.3 * b, vol, A_s, A_e, np.zeros(k), y)
    assert abs(np.linalg.det(np.asarray(bordered_control(D, 0.3 * b, vol, A_s, A_e)))) < 1e-10
    assert not np.all(np.abs(np.asarray(ds)) < 1e6)  # (non-finite, or round-off over zero)
