"""Local sensitivities of the model's outputs to its parameters, and batched evaluation.

* :func:`path_sensitivity`: ``d y / d log(theta)`` along the load path of one test for
  every output ``y`` and parameter ``theta`` (forward mode, :func:`jax.jacfwd`); the
  value is the change of ``y`` for a 1 % change of ``theta``, times 100.
* :func:`sensitivity_map`: a test x parameter map, the root mean square over the path of
  ``(d y / d log theta) / max |y|``: how strongly each test can see each parameter.
* :func:`evaluate_batch`: many parameter sets through one compiled simulation
  (:func:`jax.vmap`), e.g. Monte-Carlo bands or a parameter scan.

All functions switch 64-bit floats on for their own computation
(``jax.enable_x64``) and return numpy arrays.
"""

from __future__ import annotations

from collections.abc import Sequence

import jax
import jax.numpy as jnp
import numpy as np

from micromech._compile import jit
from micromech.params import PARAM_NAMES, Material, check_material, in_range, range_text, to_public

from . import _checks
from .model import BatchedModel, TestSpec
from .objective import QUANTITIES

__all__ = ["evaluate_batch", "path_sensitivity", "sensitivity_map"]

DEFAULT_QUANTITIES = ("q_kPa", "eps_vol_pct", "G_MPa")


def _arguments(names, quantities) -> tuple[list[str], list[str]]:
    """``names`` and ``quantities`` checked: sequences (not a string) of distinct known
    names, neither empty."""
    names = _checks.names("names", names, PARAM_NAMES)
    quantities = _checks.names("quantities", quantities, QUANTITIES, what="quantity")
    return names, quantities


def _positive_at(material, names) -> None:
    """A sensitivity per unit log(theta) needs theta > 0 (at 0 it is 0, whatever the
    model: a clean sand's xi = 0 gave zeros, not the influence of the grout)."""
    pub = to_public(check_material(material))
    for n in names:
        if not pub[n] > 0:
            raise ValueError(
                f"names: {n}={pub[n]:g} in the material; a sensitivity to log({n}) needs "
                f"{n} > 0 (set it in the material, e.g. a grout preset for the grout's "
                "parameters)"
            )


def _outputs(obs: dict, quantities: Sequence[str], test: str) -> dict:
    out = {"eps_axial_pct": 100.0 * obs["eps_axial"], "status": obs["status"]}
    for q in quantities:
        key, factor = QUANTITIES[q]
        if key not in obs:  # (bond_ratio of a clean sand died with a KeyError 'bond_ratio')
            reported = ", ".join(c for c, (k, _) in QUANTITIES.items() if k in obs)
            raise ValueError(
                f"quantities: the model does not report {q!r} for test {test!r} (bond_ratio "
                f"needs a grouted material); reported: {reported}"
            )
        out[q] = factor * obs[key]
    return out


def _log_jacobian(specs, material, names, quantities, rule, scheme):
    model = BatchedModel(
        specs, material, names, rule=rule, scheme=scheme, bender="G_MPa" in quantities
    )
    theta0 = np.array([to_public(material)[n] for n in names], float)

    def f(logt):
        obs = model.observe(jnp.exp(logt), adjoint="reverse")
        outs = [_outputs(o, quantities, s.name) for o, s in zip(obs, specs, strict=True)]
        ys = [{q: o[q] for q in quantities} for o in outs]
        return ys, outs

    J, outs = jit(jax.jacfwd(f, has_aux=True))(jnp.log(jnp.asarray(theta0)))
    return jax.tree_util.tree_map(np.asarray, J), jax.tree_util.tree_map(np.asarray, outs)


def path_sensitivity(
    scene,
    material: Material,
    e0: float,
    names: Sequence[str],
    quantities: Sequence[str] = DEFAULT_QUANTITIES,
    *,
    rule=None,
    scheme: str = "heun",
) -> dict:
    """Sensitivities ``d y / d log(theta)`` along one test's path.

    Parameters
    ----------
    scene : micromech.scenes.Scene
    material : Material
        Parameter values at which to differentiate (all > 0 for the names given).
    e0 : float
        Initial void ratio.
    names : sequence of str
        Public parameter names.
    quantities : sequence of str
        Output columns (see :data:`calibrate.objective.QUANTITIES`).

    Returns
    -------
    dict
        ``eps_axial_pct`` (N+1,), ``values`` {q: (N+1,)}, ``sensitivity``
        {q: (N+1, P)} in the unit of q per unit log(theta), ``names``, ``status``.
    """
    names, quantities = _arguments(names, quantities)
    _positive_at(material, names)
    with jax.enable_x64(True):
        J, outs = _log_jacobian(
            [TestSpec("test", scene, e0)], material, names, quantities, rule, scheme
        )
    o = outs[0]
    return {
        "eps_axial_pct": o["eps_axial_pct"],
        "values": {q: o[q] for q in quantities},
        "sensitivity": {q: J[0][q] for q in quantities},
        "names": list(names),
        "status": int(o["status"][-1]),
    }


def sensitivity_map(
    specs: Sequence[TestSpec],
    material: Material,
    names: Sequence[str],
    quantities: Sequence[str] = DEFAULT_QUANTITIES,
    *,
    rule=None,
    scheme: str = "heun",
) -> dict:
    """Test x parameter map of normalised sensitivities.

    ``S[t, q, j] = sqrt(mean_path((d y_q / d log theta_j)^2)) / max_path |y_q|`` for
    test t; ``map[t, j]`` is the root mean square over the quantities. Tests with the
    same shape share one compiled, vectorised simulation.

    Returns
    -------
    dict
        ``map`` (T, P), ``by_quantity`` (T, Q, P), ``tests``, ``names``, ``quantities``,
        ``paths`` (per test: strain and values), ``jacobians`` (per test: {q: (N+1, P)},
        d q / d log theta along the path), ``status`` (T,).
    """
    names, quantities = _arguments(names, quantities)
    specs = list(specs)
    if not specs:
        raise ValueError("specs is empty; give at least one TestSpec(name, scene, e0)")
    _positive_at(material, names)
    with jax.enable_x64(True):
        J, outs = _log_jacobian(specs, material, names, quantities, rule, scheme)
    by_q = np.zeros((len(specs), len(quantities), len(names)))
    for t in range(len(specs)):
        for k, q in enumerate(quantities):
            scale = float(np.max(np.abs(outs[t][q]))) or 1.0
            by_q[t, k] = np.sqrt(np.mean(J[t][q] ** 2, axis=0)) / scale
    return {
        "map": np.sqrt(np.mean(by_q**2, axis=1)),
        "by_quantity": by_q,
        "tests": [s.name for s in specs],
        "names": names,
        "quantities": quantities,
        "paths": outs,
        "jacobians": [{q: J[t][q] for q in quantities} for t in range(len(specs))],
        "status": np.array([int(o["status"][-1]) for o in outs]),
    }


def evaluate_batch(
    scene,
    material: Material,
    e0: float,
    names: Sequence[str],
    values,
    quantities: Sequence[str] = DEFAULT_QUANTITIES,
    *,
    rule=None,
    scheme: str = "heun",
) -> dict:
    """Run one test for S parameter sets at once (``vmap`` over sets, one compile).

    Parameters
    ----------
    values : array (S, P)
        Values of ``names`` (public units), one row per set; each within its range
        (:data:`micromech.params.RANGES`).

    Returns
    -------
    dict
        ``eps_axial_pct`` and each quantity as (S, N+1) arrays, ``status`` (S,).
    """
    names, quantities = _arguments(names, quantities)
    raw = np.asarray(values)
    if raw.dtype.kind not in "iuf":  # (bools, strings, objects; float(True) is 1.0)
        raise ValueError(
            f"values of dtype {raw.dtype} are not allowed; they must be numbers, one row of "
            f"{len(names)} per set (names {names})"
        )
    values = raw.astype(float)
    if values.ndim != 2 or values.shape[1] != len(names):
        raise ValueError(
            f"values must have shape (sets, {len(names)}) for names {names}; got {values.shape}"
        )
    if values.shape[0] == 0:
        raise ValueError(f"values has no rows; give at least one set of {len(names)} values")
    for j, n in enumerate(names):  # (one vectorised check per parameter)
        bad = np.flatnonzero(~in_range(n, values[:, j]))
        if bad.size:
            raise ValueError(
                f"values[{bad[0]}, {j}]: parameter {n}={values[bad[0], j]:g} is outside its "
                f"allowed range {range_text(n)}"
            )
    with jax.enable_x64(True):
        model = BatchedModel(
            [TestSpec("test", scene, e0)],
            material,
            names,
            rule=rule,
            scheme=scheme,
            bender="G_MPa" in quantities,
        )

        def one(theta):
            return _outputs(model.observe(theta)[0], quantities, "test")

        out = jit(jax.vmap(one))(jnp.asarray(values))
        out = {k: np.asarray(v) for k, v in out.items()}
    out["status"] = out["status"][:, -1]
    return out
