"""Complex-step derivatives: a check of the model's autodiff that shares none of its rules.

For a function that is real-analytic where it is evaluated,

    f'(x) = Im f(x + i h) / h + O(h^2),

and no difference is taken, so nothing cancels: with h = 1e-20 the derivative is exact
to round-off (Squire & Trapp 1998; Martins, Sturdza & Alonso 2003). The project's
central differences agree with ``jax.grad`` to 5e-9 to 5e-6 (docs/numerics.md section
3); complex steps agree with ``jax.jacfwd`` to 1e-13, and they go through none of JAX's
differentiation rules, the project's own ``custom_jvp`` rules included
(``integrator.step``, ``calibrate.model``).

The model's arithmetic goes through complex numbers as it is written:

- ``abs`` and ``clip`` follow the branch of the real part (``micromech._safe.abs_value``
  and ``clip``; for real arrays they are ``jnp.abs`` and ``jnp.clip``, the same program);
- comparisons and ``jnp.maximum`` order complex numbers as JAX does, lexicographically:
  by the real part, except at an exact tie of the real parts. There (a kink, or the
  boundary of a guard such as ``safe_sqrt``'s at 0) the two derivatives may take
  different branches;
- the sorted search of ``calibrate.objective.interp_weights`` runs on the real parts.

A model in complex arithmetic is ``BatchedModel(..., dtype=jnp.complex128)`` or
``model.astype(jnp.complex128)``. This is a check, not a faster derivative: on the
grout twin a Jacobian by complex steps evaluates about 3 times slower than
``jax.jacfwd`` and compiles no faster (``benchmarks/derivative_alternatives.py``,
docs/performance.md).
"""

from __future__ import annotations

import jax
import jax.numpy as jnp
import numpy as np

from ._checks import is_number

__all__ = ["STEP", "STEP_FLOAT32", "jacobian"]

#: The imaginary step in float64. Any h far below the scale of x serves (the error is
#: O(h^2)); 1e-20 keeps h^2 below every number the model forms, and h f' far above
#: underflow. In float32 (complex64), whose smallest normal number is 1e-38, it is 1e-10.
STEP = 1e-20
STEP_FLOAT32 = 1e-10


def jacobian(fun, x, *, step: float | None = None):
    """``(fun(x), d fun / d x)`` at a real 1-d ``x`` by one complex step per entry.

    ``fun`` takes a complex array of ``x``'s shape and returns a pytree of arrays; the
    steps are evaluated together (``jax.vmap``). Returns the value (real parts of the
    floating leaves; other leaves as they are) and the Jacobian, a pytree of the same
    structure whose floating leaves have shape ``leaf.shape + (len(x),)`` as
    ``jax.jacfwd`` gives; the Jacobian of a non-floating leaf is zeros, and so is that
    of a real floating leaf beside complex ones. A ``fun`` whose floating leaves are all
    real (a model in a real type, which drops the step's imaginary part) is refused: its
    Jacobian would be zeros whatever the derivative.
    """
    x = jnp.asarray(x)
    if x.ndim != 1 or not jnp.issubdtype(x.dtype, jnp.floating):
        raise ValueError(f"x must be a real 1-d array; got {x.dtype} of shape {x.shape}")
    if x.shape[0] == 0:  # (it died with an IndexError)
        raise ValueError("x is empty; give at least one value to differentiate by")
    if step is None:
        step = STEP if jnp.finfo(x.dtype).bits >= 64 else STEP_FLOAT32
    # (True ran as a step of 1, a text died in NumPy's isfinite)
    if not (is_number(step) and np.isfinite(step) and step > 0):
        raise ValueError(f"step={step!r} is not allowed; it must be a finite number > 0")
    n = x.shape[0]
    cdtype = jnp.result_type(x.dtype, jnp.complex64)
    xs = x.astype(cdtype)[None, :] + (1j * step) * jnp.eye(n, dtype=x.dtype)
    out = jax.vmap(fun)(xs)
    leaves = [jnp.result_type(leaf) for leaf in jax.tree_util.tree_leaves(out)]
    if any(jnp.issubdtype(t, jnp.floating) for t in leaves) and not any(
        jnp.issubdtype(t, jnp.complexfloating) for t in leaves
    ):
        raise ValueError(
            "fun returned no complex value: it drops the imaginary part of the step (a "
            "model in a real type: its Jacobian would be zeros); compute in complex, e.g. "
            "micromech.make_simulator(scene, cfg, dtype=jnp.complex128) or "
            "BatchedModel(..., dtype=jnp.complex128)"
        )

    def value(leaf):
        return jnp.real(leaf[0]) if jnp.iscomplexobj(leaf) else leaf[0]

    def derivative(leaf):
        if jnp.iscomplexobj(leaf):
            return jnp.moveaxis(jnp.imag(leaf), 0, -1) / step
        # no imaginary part, so no dependence on x (integers: zeros of x's type)
        real = jnp.issubdtype(leaf.dtype, jnp.floating)
        return jnp.zeros(leaf.shape[1:] + (n,), leaf.dtype if real else x.dtype)

    return jax.tree_util.tree_map(value, out), jax.tree_util.tree_map(derivative, out)
