"""From contacts to the continuum under the static hypothesis (MODEL.md section 5).

Stress and strain are handled in *reduced coordinates* of k components:

- general ("voigt"): k = 6, (11, 22, 33, 23, 13, 12), tensor (not engineering) shear
  strains, contact space d = 3;
- axisymmetric ("axisym"): k = 2, (axial, radial), contacts on one meridian, d = 2; the
  azimuthal average is exact and done in closed form.

For both, a contact with normal n sees the traction ``T(n) @ sigma`` (= sigma . n), and
its displacement contributes ``S(n) @ d(delta)`` (= sym(n x d(delta))), with
``S = diag(1/W) T^T`` and ``W`` the work weights (sigma : eps = sum W sigma eps). Hence

    f = 3 T sigma / (N_V l),      d eps = (3 / l) sum_a w_a S_a d(delta_a),

and the energy identity sigma : d eps = N_V sum_a w_a f_a . d(delta_a) holds exactly.
The isotropic fabric A/V = N_V l^2 / 3 I is what turns A^-1 l V into 3 n / (N_V l).
"""

from __future__ import annotations

from typing import NamedTuple

import jax.numpy as jnp
import numpy as np


class Kinematics(NamedTuple):
    name: str
    k: int  # stress/strain components
    d: int  # contact space dimension
    W: np.ndarray  # (k,) work weights
    vol: np.ndarray  # (k,) eps_v = vol . eps
    mean: np.ndarray  # (k,) p = mean . sigma


VOIGT = Kinematics(
    "voigt",
    6,
    3,
    np.array([1.0, 1, 1, 2, 2, 2]),
    np.array([1.0, 1, 1, 0, 0, 0]),
    np.array([1.0, 1, 1, 0, 0, 0]) / 3.0,
)
AXISYM = Kinematics(
    "axisym",
    2,
    2,
    np.array([1.0, 2.0]),
    np.array([1.0, 2.0]),
    np.array([1.0, 2.0]) / 3.0,
)


def traction_matrix(n, kin: Kinematics):
    """T(n) of shape (d, k): sigma . n = T(n) @ sigma_reduced."""
    if kin.name == "axisym":
        c, s = n[0], n[1]
        z = jnp.zeros_like(c)
        return jnp.array([[c, z], [z, s]])
    n1, n2, n3 = n[0], n[1], n[2]
    z = jnp.zeros_like(n1)
    return jnp.array(
        [
            [n1, z, z, z, n3, n2],
            [z, n2, z, n3, z, n1],
            [z, z, n3, n2, n1, z],
        ]
    )


def strain_matrix(n, kin: Kinematics):
    """S(n) of shape (k, d): sym(n x d(delta)) in reduced coordinates."""
    return traction_matrix(n, kin).T / jnp.asarray(kin.W)[:, None]


def force_factor(N_V, l):
    """c_f = 3 / (N_V l): contact force per unit traction (N per MPa = mm^2)."""
    return 3.0 / (N_V * l)


def shear_compliance_1313(n, k_n, k_t, kin: Kinematics):
    """One contact's contribution to C_1313 before the factor 9 / (N_V l^2).

    Axial direction 1, radial direction 3. For a meridian contact the azimuthal average
    is taken in closed form."""
    a, b = shear_1313_geometry(n, kin)
    return shear_1313_compliance(a, b, 1.0 / k_n, 1.0 / k_t)


def shear_1313_compliance(a, b, c_n, c_t):
    """A contact's C_1313 from its geometry's (a, b) (:func:`shear_1313_geometry`) and
    its compliances c_n = 1 / k_n, c_t = 1 / k_t."""
    return (c_n - c_t) * a + c_t * b


def shear_1313_geometry(n, kin: Kinematics):
    """(a, b) with a contact's C_1313 = (1 / k_n - 1 / k_t) a + b / k_t: functions of its
    normal ``n`` (..., d) alone (NumPy or JAX arrays)."""
    if kin.name == "axisym":
        c2 = n[..., 0] ** 2
        s2 = n[..., 1] ** 2
        return c2 * s2 / 2.0, (c2 + s2 / 2.0) / 4.0
    a2 = n[..., 0] ** 2
    b2 = n[..., 2] ** 2
    return a2 * b2, (a2 + b2) / 4.0


def to_tensor(x, kin: Kinematics):
    """Reduced coordinates to a 3x3 symmetric tensor (axisymmetric: axis 1)."""
    x = jnp.asarray(x)
    if kin.name == "axisym":
        a, r = x[..., 0], x[..., 1]
        z = jnp.zeros_like(a)
        return jnp.stack(
            [jnp.stack([a, z, z], -1), jnp.stack([z, r, z], -1), jnp.stack([z, z, r], -1)], -2
        )
    s11, s22, s33, s23, s13, s12 = (x[..., i] for i in range(6))
    return jnp.stack(
        [
            jnp.stack([s11, s12, s13], -1),
            jnp.stack([s12, s22, s23], -1),
            jnp.stack([s13, s23, s33], -1),
        ],
        -2,
    )


def from_tensor(t):
    """3x3 symmetric tensor to Voigt order (11, 22, 33, 23, 13, 12)."""
    return jnp.stack(
        [t[..., 0, 0], t[..., 1, 1], t[..., 2, 2], t[..., 1, 2], t[..., 0, 2], t[..., 0, 1]], -1
    )
