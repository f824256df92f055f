"""The forward model of a calibration: several tests, grouped by shape, each group one vmap.

Tests whose scenes have the same number of steps and control rows, the same drainage
and the same :class:`micromech.integrator.Config` differ only in arrays (initial stress,
control targets, ``e0``), so they run as one vectorised simulation: a drained triaxial
series at 100, 300 and 800 kPa is one group, traced and compiled once. The function
:meth:`BatchedModel.observe` is pure JAX (jit, jvp and vmap go through it); it is built
from the integrator's own pieces (:func:`micromech.integrator.initial_state`,
:func:`~micromech.integrator.integrate`, :func:`micromech.observables.derive`).
"""

from __future__ import annotations

import copy
import functools
from collections.abc import Mapping, Sequence
from dataclasses import dataclass, replace

import jax
import jax.numpy as jnp
import numpy as np
from jax.custom_derivatives import SymbolicZero

from micromech import integrator as itg
from micromech._safe import real_part
from micromech.observables import derive
from micromech.packing import check_void_ratio
from micromech.params import (
    GROUT_NAMES,
    PARAM_NAMES,
    RANGES,
    Material,
    check_material,
    in_range,
    range_text,
    to_public,
    validate,
    with_public,
)
from micromech.scenes import Scene, build_cavitation, build_controls, sigma0_reduced
from micromech.simulate import check_dtype, check_scene, config_for, default_rule

__all__ = ["ADJOINTS", "FORWARD_ADJOINT_MAX", "BatchedModel", "TestSpec"]

ADJOINTS = ("auto", "forward", "reverse")
#: ``adjoint='auto'`` differentiates by forward mode up to this many fitted parameters.
#: Measured on 3 drained grouted tests, 100 Heun steps (value and gradient over the
#: forward run, one process; docs/performance-history.md session 5): 5 parameters 8.2-10.0x
#: against 11.9-12.6x for the sweep; 8 parameters 10.3x / 9.7x against 9.9x / 10.3x (two
#: runs of benchmarks/adjoint_crossover.py), compiled in 5.1-5.2 s against 11.5-14.2 s and
#: with nothing stored per step, so 8 is about the crossover.
FORWARD_ADJOINT_MAX = 8


@dataclass(frozen=True)
class TestSpec:
    """One simulated test: a scene and the initial void ratio ``e0`` (-)."""

    __test__ = False  # not a pytest test class

    name: str
    scene: Scene
    e0: float


@dataclass(frozen=True)
class _Group:
    indices: tuple[int, ...]  # positions of the group's tests in the spec list
    cfg: itg.Config
    drained: bool
    sigma0: np.ndarray  # (B, k) MPa
    controls: tuple  # integrator.Controls fields, each with a leading axis B
    e0: np.ndarray  # (B,)


class BatchedModel:
    """Simulate many tests for one set of (possibly traced) parameter values.

    Parameters
    ----------
    specs : sequence of TestSpec
        The tests, in the order :meth:`observe` returns them.
    material : Material
        Values of every parameter that is not given to :meth:`observe`.
    names : sequence of str
        Public names of the parameters passed to :meth:`observe` (the fitted ones).
    rule, scheme : str, optional
        Orientation rule (default: the cheapest the scene allows, axisym-32 for
        axisymmetric scenes, also for bonded materials: the finer rule of a grouted
        drained triaxial's default settings goes with their 1600 steps, see
        ``micromech.simulate.BONDED_DEFAULT_RULES``) and time scheme.
    bender : bool
        Compute the bender-element G along the path (needed only when G is compared).
    ties : mapping, optional
        ``target -> source``: the unfitted parameter ``target`` keeps its starting ratio
        to the fitted ``source`` (e.g. ``{"k_t0": "k_n0"}`` holds k_t0 / k_n0).
    dtype : dtype, optional
        Floating type of the simulation (default: JAX's default float); a complex type
        computes complex-step derivatives (:mod:`micromech.complex_step`).
    adjoint : {'auto', 'forward', 'reverse'}
        How :meth:`observe` is differentiated in reverse mode (``jax.grad``, ``vjp``).
        ``'forward'``: every derivative is built from the forward-mode Jacobian with
        respect to ``theta`` (one jvp with P tangents through the scan, then a
        product), so a gradient costs what ``jax.jacfwd`` costs and stores nothing per
        step. ``'reverse'``: JAX's own rules, a reverse sweep over the scan that keeps
        every step's intermediates. ``'auto'`` (default): forward for at most
        :data:`FORWARD_ADJOINT_MAX` parameters, where it measured faster (3 tests, 5
        parameters: 8.2-10.0x the forward run against 11.9-12.6x, compile 6.3-7.4 s
        against 12.3-16.7 s; docs/performance-history.md, session 5). Values are the same
        either way.
    """

    def __init__(
        self,
        specs: Sequence[TestSpec],
        material: Material,
        names: Sequence[str],
        *,
        rule: str | None = None,
        scheme: str = "heun",
        bender: bool = True,
        ties: Mapping[str, str] | None = None,
        dtype=None,
        adjoint: str = "auto",
    ):
        if adjoint not in ADJOINTS:
            raise ValueError(f"adjoint={adjoint!r} is not allowed; allowed: {', '.join(ADJOINTS)}")
        self.specs = tuple(specs)
        for i, spec in enumerate(self.specs):
            if not isinstance(spec, TestSpec):
                raise TypeError(
                    f"specs[{i}] must be a TestSpec(name, scene, e0), got a {type(spec).__name__}"
                )
            try:
                check_scene(spec.scene)
            except TypeError as exc:
                raise TypeError(f"test {spec.name!r}: {exc}") from None
        if isinstance(names, str):  # (tuple('xi') is ('x', 'i'))
            raise TypeError(f"names={names!r} must be a sequence of names, e.g. [{names!r}]")
        self.names = tuple(names)
        for name in self.names:
            if name not in PARAM_NAMES:
                raise ValueError(
                    f"names: unknown parameter {name!r}; allowed: {', '.join(PARAM_NAMES)}"
                )
        if len(set(self.names)) != len(self.names):
            raise ValueError(f"names={list(self.names)!r} names a parameter twice")
        self.adjoint = (
            ("forward" if len(self.names) <= FORWARD_ADJOINT_MAX else "reverse")
            if adjoint == "auto"
            else adjoint
        )
        self._bind_adjoint()
        self.material = check_material(material)
        validate(material)  # (a fixed value out of range ran: k_p0 = -1 gave a q of GPa)
        self.ties = dict(ties or {})
        pub = to_public(material)
        for target, source in self.ties.items():
            if target not in pub:
                raise ValueError(
                    f"tie {target} = {source!r} is not allowed: unknown parameter {target!r}; "
                    f"allowed: {', '.join(PARAM_NAMES)}"
                )
            if source not in self.names or target in self.names:
                raise ValueError(
                    f"tie {target} = {source!r} is not allowed: {source!r} must be fitted "
                    f"and {target!r} not"
                )
            if not pub[source] > 0:
                raise ValueError(f"tie {target} = {source!r} needs {source} > 0 at the start")
        # target = ratio * source, the ratio of the starting values
        self._tie_ratio = tuple((t, s, pub[t] / pub[s]) for t, s in self.ties.items())
        # (an integer type died in the scan, naming its carries; a complex one, which
        # the complex steps take, is allowed: it was refused as not floating)
        check_dtype(dtype, complex_ok=True)
        self.dtype = dtype or jnp.result_type(float)
        bonded = float(np.asarray(material.grout.fad0)) > 0 or any(
            n in GROUT_NAMES for n in self.names
        )
        self.bonded = bonded
        groups: dict[tuple, list[int]] = {}
        cfgs = {}
        for i, spec in enumerate(self.specs):
            try:
                check_void_ratio(spec.e0)
            except ValueError as exc:
                raise ValueError(f"test {spec.name!r}: {exc}") from None
            cfg = config_for(
                spec.scene,
                material,
                rule=default_rule(spec.scene, cheap=True) if rule is None else rule,
                scheme=scheme,
                bonded=bonded,
                bender=bender,
            )
            ctrl = build_controls(spec.scene, cfg.kinematics)
            cav = build_cavitation(spec.scene, cfg.kinematics)
            ctrl = ctrl if cav is None else (*ctrl, *cav)
            key = (cfg, spec.scene.drained, ctrl[0].shape, len(ctrl))
            groups.setdefault(key, []).append(i)
            cfgs[i] = (cfg, ctrl)
        self.groups = []
        for (cfg, drained, _, fields), idx in groups.items():
            ctrls = [cfgs[i][1] for i in idx]
            controls = tuple(np.stack([c[j] for c in ctrls]) for j in range(fields))
            sigma0 = np.stack([sigma0_reduced(self.specs[i].scene, cfg.kinematics) for i in idx])
            e0 = np.array([self.specs[i].e0 for i in idx], float)
            self.groups.append(_Group(tuple(idx), cfg, drained, sigma0, controls, e0))

    def _bind_adjoint(self) -> None:
        looped = functools.partial(self._observe, unroll=False)
        self._observe_fwd = {
            u: _forward_adjoint(functools.partial(self._observe, unroll=u), looped)
            for u in (True, False)
        }

    def astype(self, dtype) -> BatchedModel:
        """The same model computing in ``dtype``: ``jnp.float32``, or ``jnp.complex128``
        for the complex-step derivatives of :mod:`micromech.complex_step`."""
        # (as the constructor checks it: an integer type died in the scan, and float64
        # with JAX's 64-bit types off computed in float32)
        check_dtype(dtype, complex_ok=True)
        new = copy.copy(self)
        new.dtype = jnp.dtype(dtype)
        new._bind_adjoint()
        return new

    def arrays(self) -> dict:
        """Every array the simulation reads: the fixed material and each group's initial
        stress, controls and e0. Passing them as arguments (not constants) lets one
        compiled program serve any data of the same shapes."""
        mat = jax.tree_util.tree_map(lambda x: np.asarray(x, self.dtype), self.material)
        groups = [
            (
                np.asarray(g.sigma0, self.dtype),
                tuple(np.asarray(c, bool if c.dtype == bool else self.dtype) for c in g.controls),
                np.asarray(g.e0, self.dtype),
            )
            for g in self.groups
        ]
        return {"material": mat, "groups": groups}

    def static_key(self) -> tuple:
        """Hashable description of everything the traced program depends on besides
        :meth:`arrays`: equal keys mean one compiled program serves both."""
        return (
            self.names,
            self._tie_ratio,
            str(np.dtype(self.dtype)),
            tuple(
                (g.cfg, g.drained, g.indices, g.controls[0].shape, len(g.controls))
                for g in self.groups
            ),
        )

    def ties_in_range(self, theta):
        """Whether every tied value (ratio x its fitted source, at ``theta``) lies in its
        admissible range (jax-traceable; True without ties). The fitted values' own
        coordinates keep them in theirs, a tied one only its source's: a tie to a
        bounded parameter (phi_mu_deg to phi_0_deg, ratio 1.14) was simulated at 97
        degrees, with a finite nonsense q, as a point of the fit like any other."""
        ok = jnp.asarray(True)
        for target, source, ratio in self._tie_ratio:
            v = ratio * real_part(theta[self.names.index(source)])
            lo, hi, lo_open, hi_open = RANGES[target]
            ok &= jnp.isfinite(v) & ((v > lo) if lo_open else (v >= lo))
            ok &= (v < hi) if hi_open else (v <= hi)
        return ok

    def ties_outside(self, theta) -> list[str]:
        """The tied values at ``theta`` (numpy) outside their range, in words."""
        values = dict(zip(self.names, np.asarray(theta, float), strict=True))
        out = []
        for target, source, ratio in self._tie_ratio:
            v = ratio * values[source]
            if not in_range(target, v):
                out.append(
                    f"the tied {target} = {ratio:g} x {source} = {v:g} is outside its "
                    f"range {range_text(target)}"
                )
        return out

    def material_for(self, theta, base: Material | None = None) -> Material:
        """The material with the fitted parameters set to ``theta`` (public units)."""
        base = self.material if base is None else base
        values = dict(zip(self.names, theta, strict=True))
        for target, source, ratio in self._tie_ratio:
            values[target] = ratio * values[source]
        mat = with_public(base, values)
        return jax.tree_util.tree_map(lambda x: jnp.asarray(x, self.dtype), mat)

    def observe(
        self,
        theta,
        arrays: dict | None = None,
        *,
        adjoint: str | None = None,
        unroll: bool = True,
    ) -> list[dict]:
        """Observables of every test (model units, see :func:`micromech.observables.derive`).

        Parameters
        ----------
        theta : array (P,)
            Values of :attr:`names` in public units; may be traced.
        arrays : dict, optional
            :meth:`arrays` (possibly traced); default this model's own.
        adjoint : {'forward', 'reverse'}, optional
            This call's adjoint instead of :attr:`adjoint` (a program that only takes
            ``jax.jacfwd`` does best with 'reverse', JAX's own rules: the forward one
            adds a product of the Jacobian by the identity).
        unroll : bool
            The value from the step's unrolled program (``Config.unroll``, see
            :func:`micromech.integrator.step`); False for a program that is only
            ever differentiated: its derivatives take the looped program either way,
            and it then traces one program of the step instead of two.

        Returns
        -------
        list of dict
            One dict per test (spec order) of arrays (steps + 1,), with ``status``.
        """
        arrays = self.arrays() if arrays is None else arrays
        theta = jnp.asarray(theta, self.dtype)
        if theta.shape != (len(self.names),):  # (a short one read its last value again)
            raise ValueError(
                f"theta has the shape {theta.shape}; it must be ({len(self.names)},), one "
                f"value for each fitted parameter ({', '.join(self.names) or 'none'})"
            )
        adjoint = self.adjoint if adjoint is None else adjoint
        if adjoint not in ADJOINTS[1:]:
            raise ValueError(f"adjoint={adjoint!r} is not allowed; allowed: forward, reverse")
        if adjoint == "forward" and self.names:
            return self._observe_fwd[unroll](theta, arrays)
        return self._observe(theta, arrays, unroll)

    def _observe(self, theta, arrays: dict, unroll: bool = True) -> list[dict]:
        mat = self.material_for([theta[i] for i in range(len(self.names))], arrays["material"])
        out: list[dict | None] = [None] * len(self.specs)
        for g, (sigma0, controls, e0) in zip(self.groups, arrays["groups"], strict=True):
            obs = _run_group(g, mat, sigma0, controls, e0, self.dtype, unroll)
            for b, i in enumerate(g.indices):
                out[i] = {k: v[b] for k, v in obs.items()}
        return out

    def n_compiled_groups(self) -> int:
        """How many distinct simulations (shapes) one evaluation holds."""
        return len(self.groups)


def _forward_adjoint(fun, differentiated):
    """``fun(theta, arrays)`` whose derivatives all come from its forward-mode Jacobian
    in ``theta``; ``differentiated``: the same function, for the jvps of the rule (the
    step's looped program, which the derivatives take anyway: one trace less).

    The JVP rule computes ``J = d out / d theta`` (P tangents in one vectorised jvp, the
    primal once) and returns ``J @ dtheta``: linear in the tangent through a product,
    so reverse mode transposes a product instead of the scan, and ``jax.jacfwd`` costs
    what it cost without the rule. Tangents of ``arrays`` (derivatives with respect to
    the data or a fixed parameter) take the plain jvp, so every derivative stays right."""

    @jax.custom_jvp
    def wrapped(theta, arrays):
        return fun(theta, arrays)

    def rule(primals, tangents):
        theta, arrays = primals
        t_theta, t_arrays = tangents
        meta = {}

        def split(th, arr):  # (the rule runs only under differentiation)
            leaves, treedef = jax.tree_util.tree_flatten(differentiated(th, arr))
            mask = tuple(bool(jnp.issubdtype(x.dtype, jnp.inexact)) for x in leaves)
            meta["treedef"], meta["mask"] = treedef, mask
            floats = [x for x, m in zip(leaves, mask, strict=True) if m]
            return floats, [x for x, m in zip(leaves, mask, strict=True) if not m]

        if isinstance(t_theta, SymbolicZero):
            floats, others = split(theta, arrays)
            t_floats = [jnp.zeros_like(x) for x in floats]
        else:
            eye = jnp.eye(theta.shape[0], dtype=theta.dtype)
            floats, jac, others = jax.vmap(
                lambda v: jax.jvp(lambda th: split(th, arrays), (theta,), (v,), has_aux=True),
                out_axes=(None, -1, None),
            )(eye)
            t_floats = [j @ t_theta for j in jac]
        t_leaves = jax.tree_util.tree_leaves(t_arrays, is_leaf=_is_zero)
        if not all(isinstance(t, SymbolicZero) for t in t_leaves):
            t_arr = jax.tree_util.tree_map(_instantiate, arrays, t_arrays, is_leaf=_is_zero)
            _, extra, _ = jax.jvp(lambda a: split(theta, a), (arrays,), (t_arr,), has_aux=True)
            t_floats = [a + b for a, b in zip(t_floats, extra, strict=True)]
        f_it, o_it, t_it = iter(floats), iter(others), iter(t_floats)
        out, t_out = [], []
        for m in meta["mask"]:
            if m:
                out.append(next(f_it))
                t_out.append(next(t_it))
            else:
                o = next(o_it)
                out.append(o)
                t_out.append(np.zeros(np.shape(o), jax.dtypes.float0))
        unflatten = jax.tree_util.tree_unflatten
        return unflatten(meta["treedef"], out), unflatten(meta["treedef"], t_out)

    wrapped.defjvp(rule, symbolic_zeros=True)
    return wrapped


def _is_zero(x) -> bool:
    return isinstance(x, SymbolicZero)


def _instantiate(primal, tangent):
    if not isinstance(tangent, SymbolicZero):
        return tangent
    if jnp.issubdtype(jnp.result_type(primal), jnp.inexact):
        return jnp.zeros_like(primal)
    return np.zeros(np.shape(primal), jax.dtypes.float0)


def _run_group(group: _Group, mat: Material, sigma0, controls, e0, dtype, unroll) -> dict:
    cfg = group.cfg if group.cfg.unroll == unroll else replace(group.cfg, unroll=unroll)
    kin = cfg.kinematics

    def one(sigma0, controls, e0):
        y0 = _anchored(itg.initial_state(sigma0, e0, mat, cfg, dtype=dtype), mat, e0)
        _, frames = itg.integrate(y0, itg.controls_of(controls), e0, mat, cfg)
        obs = derive(frames, kin, sigma0, group.drained)
        obs["status"] = frames.status
        return obs

    return jax.vmap(one)(sigma0, controls, e0)


def _anchored(y0, mat: Material, e0):
    """``y0`` with every leaf formally depending on the parameters and on ``e0``.

    The values do not change (a select that always takes the original). What changes is
    tracing: ``jvp`` and ``vmap`` of a ``lax.scan`` find which carries have a tangent or
    a batch axis by a fixed-point iteration that retraces the step once per change. A
    carry that starts as a constant (zero strain, zero plastic work, status 0) but gains
    a tangent after the first step costs one more retrace of the whole step for each
    transformation; starting every carry "dependent" makes the first trace the fixed
    point (measured in docs/calibration.md)."""
    leaves = [jnp.asarray(x) for x in jax.tree_util.tree_leaves(mat)]
    leaves = [x for x in leaves if jnp.issubdtype(x.dtype, jnp.inexact)]
    seed = jnp.asarray(e0) + sum(jnp.sum(x) for x in leaves)
    keep = jnp.isfinite(seed) | True  # always True, but traced through ``seed``

    def tie(x):
        if jnp.issubdtype(x.dtype, jnp.inexact):
            return jnp.where(keep, x, seed.astype(x.dtype))
        return jnp.where(keep, x, real_part(seed).astype(x.dtype) * 0).astype(x.dtype)

    return jax.tree_util.tree_map(tie, y0)


def public_theta(material: Material, names: Sequence[str]) -> np.ndarray:
    """Current values of ``names`` (public units) in ``material``."""
    pub = to_public(material)
    return np.array([pub[n] for n in names], float)


def merge_values(base: Mapping[str, float], names: Sequence[str], theta) -> dict[str, float]:
    """``base`` with ``names`` replaced by ``theta`` (plain floats)."""
    out = dict(base)
    out.update({n: float(v) for n, v in zip(names, np.asarray(theta, float), strict=True)})
    return out
