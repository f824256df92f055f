"""Unconstrained coordinates for the fitted parameters.

The optimiser works on ``z``, one real number per fitted parameter, mapped onto the
parameter's admissible range (:data:`micromech.params.RANGES`, or tighter bounds given
by the user) so that no step can leave it:

* range ``[lo, inf)`` or ``(lo, inf)`` (stiffnesses, grout constants): ``theta = lo + exp(z)``,
  so ``z = log(theta - lo)`` and a unit step in ``z`` is a factor ``e`` on ``theta - lo``;
* finite range ``[lo, hi]`` (angles, ``lambda_csl``, ``m``, ``e_ref``, ``n_exp``):
  ``theta = lo + (hi - lo) * sigmoid(z)`` (the logit).

Every finite ``z`` gives a ``theta`` strictly inside ``(lo, hi)``: where the sigmoid or
``exp`` rounds onto an end, ``theta`` is held an ulp inside it (above ``lo = 0`` by the
smallest normal number), so that :meth:`Transform.to_z` takes back any value a fit
reaches: a fit whose optimum lies outside the bounds ends next to one, and ``--resume``
starts there.

Standard errors computed in ``z`` are carried to ``theta`` by the derivative
``dtheta/dz`` (delta method); for log-mapped parameters the std of ``z`` is the relative
standard error of ``theta - lo``.
"""

from __future__ import annotations

import math
from collections.abc import Mapping, Sequence
from dataclasses import dataclass

import jax
import jax.numpy as jnp
import numpy as np

from micromech.params import RANGES, range_text

__all__ = ["Transform"]


@dataclass(frozen=True)
class Transform:
    """Map between fitted public parameters and unconstrained coordinates.

    Parameters
    ----------
    names : sequence of str
        Public parameter names (see :data:`micromech.params.PARAM_NAMES`).
    bounds : mapping, optional
        ``name -> (lo, hi)`` in public units, narrowing :data:`RANGES`; ``hi`` may be
        ``inf``. A finite ``hi`` selects the logit map.

    Raises
    ------
    ValueError
        If a name is unknown or a bound lies outside the admissible range.
    """

    names: tuple[str, ...]
    lo: tuple[float, ...]
    hi: tuple[float, ...]

    @classmethod
    def for_names(
        cls, names: Sequence[str], bounds: Mapping[str, Sequence[float]] | None = None
    ) -> Transform:
        bounds = dict(bounds or {})
        lo, hi = [], []
        for name in names:
            if name not in RANGES:
                raise ValueError(f"unknown parameter {name!r}; allowed: {', '.join(RANGES)}")
            r_lo, r_hi, _, _ = RANGES[name]
            b_lo, b_hi = bounds.pop(name, (r_lo, r_hi))
            b_lo, b_hi = float(b_lo), float(b_hi)
            if not (r_lo <= b_lo < b_hi <= r_hi) or math.isnan(b_lo) or math.isinf(b_lo):
                raise ValueError(
                    f"bounds for {name} = [{b_lo:g}, {b_hi:g}] are not allowed; they must "
                    f"satisfy lo < hi, lo finite, and lie inside {range_text(name)}"
                )
            lo.append(b_lo)
            hi.append(b_hi)
        if bounds:
            raise ValueError(
                f"bounds given for {', '.join(sorted(bounds))}, which are not fitted; "
                f"allowed: the fitted names {', '.join(names)}"
            )
        return cls(tuple(names), tuple(lo), tuple(hi))

    @property
    def logit(self) -> np.ndarray:
        """Boolean mask: True where the map is the logit (finite upper bound)."""
        return np.isfinite(np.asarray(self.hi))

    def coordinate_label(self, i: int) -> str:
        """How coordinate ``i`` reads in words, e.g. ``'log(k_p0)'``."""
        name = self.names[i]
        shift = "" if self.lo[i] == 0 else f" - {self.lo[i]:g}"
        if self.logit[i]:
            return f"logit({name})"
        return f"log({name}{shift})"

    def to_theta(self, z):
        """Public values from coordinates. ``z``: (P,) -> (P,).

        jax-traceable; a NumPy (or list) ``z`` is mapped with NumPy and gives a NumPy
        array: the optimiser's bookkeeping then dispatches no JAX operations, each of
        which compiled a small program of its own (about 0.3 s of a calibration)."""
        xp = jnp if isinstance(z, jax.Array) else np
        z = xp.asarray(z) if xp is jnp else np.asarray(z, float)
        lo = xp.asarray(self.lo, z.dtype)
        width = xp.asarray(np.where(self.logit, np.subtract(self.hi, self.lo), 1.0), z.dtype)
        bounded = lo + width * 0.5 * (xp.tanh(0.5 * z) + 1.0)
        half_open = lo + xp.exp(xp.where(self.logit, 0.0, z))
        theta = xp.where(xp.asarray(self.logit), bounded, half_open)
        if np.iscomplexobj(z):  # (complex steps, micromech.complex_step: their model)
            return theta
        # strictly inside, as to_z takes it: the sigmoid rounds to 0 or 1 from |z| ~ 37
        # (exp(z) to 0 next to lo), and lo + width rounds past hi for some bounds; above
        # 0 by the smallest normal number (XLA on the CPU flushes a subnormal one to 0)
        inf = np.asarray(np.inf, z.dtype)
        lo_ = np.asarray(self.lo, z.dtype)
        first = np.maximum(np.nextafter(lo_, inf), lo_ + np.finfo(z.dtype).tiny)
        last = np.where(self.logit, np.nextafter(np.asarray(self.hi, z.dtype), -inf), inf)
        return xp.clip(theta, xp.asarray(first), xp.asarray(last))

    def to_z(self, theta) -> np.ndarray:
        """Coordinates from public values (numpy).

        Raises
        ------
        ValueError
            If a value is not strictly inside its range (the map cannot reach the ends).
        """
        theta = np.asarray(theta, float)
        out = np.empty_like(theta)
        for i, name in enumerate(self.names):
            lo, hi, v = self.lo[i], self.hi[i], theta[i]
            if not (lo < v < hi) or not math.isfinite(v):
                raise ValueError(
                    f"starting value {name}={v:g} is not allowed: the fit needs a value "
                    f"strictly inside ({lo:g}, {hi:g})"
                )
            if self.logit[i]:  # (not log(u / (1 - u)): u = (v - lo) / (hi - lo) rounds
                # to 1 within an ulp of hi, and a start there was z = inf, the bound)
                out[i] = math.log(v - lo) - math.log(hi - v)
            else:
                out[i] = math.log(v - lo)
        return out

    def dtheta_dz(self, z) -> np.ndarray:
        """Derivative of each public value with respect to its coordinate (numpy)."""
        z = np.asarray(z, float)
        theta = np.asarray(self.to_theta(z), float)
        lo = np.asarray(self.lo)
        width = np.where(self.logit, np.subtract(self.hi, self.lo), 1.0)
        s = 1.0 / (1.0 + np.exp(-z))
        return np.where(self.logit, width * s * (1.0 - s), theta - lo)
