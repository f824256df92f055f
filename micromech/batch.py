"""Many parameter sets at once: ``vmap`` over materials and initial void ratios, and the
batch split across devices with ``jax.sharding``.

One scene and one :class:`~micromech.integrator.Config` give one compiled program; a
batch of B parameter sets (a :class:`~micromech.params.Material` whose leaves carry a
leading axis of length B, and B initial void ratios) runs through it in one call. With
several devices (``jax.devices()``: GPUs, or CPU host devices made with
``XLA_FLAGS=--xla_force_host_platform_device_count=N``) and ``shard=True``, the batch is
padded to a multiple of the device count and split along its leading axis, each device
running the vectorised simulator on its share (``shard_map`` over a one-axis mesh).

Examples
--------
>>> import micromech as mm
>>> from micromech import batch, scenes
>>> scene = scenes.drained_triaxial(100.0, 20.0, steps=80)
>>> mats = batch.stack([mm.material(k_p0=k) for k in (5.0, 10.0, 20.0)])
>>> cfg = mm.config_for(scene, mm.material())
>>> obs = batch.simulate_batch(scene, mats, [0.55, 0.55, 0.6], cfg)  # doctest: +SKIP
>>> obs["q"].shape  # doctest: +SKIP
(3, 81)
"""

from __future__ import annotations

import functools
import inspect

import jax
import jax.numpy as jnp
import numpy as np
from jax.sharding import Mesh, NamedSharding, PartitionSpec

from . import integrator as itg
from ._compile import jit
from .packing import E_MAX_PACKING, E_MIN_PACKING
from .params import Material, check_fields, check_material, first_invalid, validate
from .scenes import Scene
from .simulate import (
    START_LIMIT,
    check_bonds,
    check_concrete,
    check_config,
    check_dtype,
    check_scene,
    check_start,
    config_for,
    isotropic_start,
    make_simulator,
    resolve_steps,
    start_margins,
    warn_float32_bonds,
)

try:  # jax >= 0.6 exports it at the top level
    from jax import shard_map as _shard_map
except ImportError:  # pragma: no cover - older jax
    from jax.experimental.shard_map import shard_map as _shard_map

AXIS = "batch"
_NO_CHECK = (
    {"check_vma": False}
    if "check_vma" in inspect.signature(_shard_map).parameters
    else {"check_rep": False}
)


def stack(materials) -> Material:
    """Stack a sequence of :class:`Material` into one whose leaves have a leading axis."""
    materials = list(materials)
    if not materials:
        raise ValueError("materials is empty: give at least one Material to stack")
    for i, mat in enumerate(materials):
        check_material(mat, f"materials[{i}]")
        # (a field of another shape or type died in jnp.stack, naming neither; complex
        # materials, those of make_simulator's complex steps, are stacked as they were)
        check_fields(mat, f"materials[{i}]", one=True, kinds="iufc")
    return jax.tree_util.tree_map(lambda *xs: jnp.stack([jnp.asarray(x) for x in xs]), *materials)


def batch_size(materials: Material) -> int:
    """Length B of the leading axis of a stacked material (0-d leaves broadcast)."""
    sizes = {int(np.shape(x)[0]) for x in jax.tree_util.tree_leaves(materials) if np.ndim(x) > 0}
    if len(sizes) > 1:
        raise ValueError(
            f"materials_stacked has leaves of different batch sizes {sorted(sizes)}; every "
            "leaf must have the same leading length B (or be a scalar, shared by all)"
        )
    if any(np.ndim(x) > 1 for x in jax.tree_util.tree_leaves(materials)):
        raise ValueError("materials_stacked leaves must be scalars or 1-d arrays of length B")
    return sizes.pop() if sizes else 1


def _broadcast(materials: Material, e0s, dtype):
    B = batch_size(materials)
    try:
        kind = np.asarray(e0s).dtype.kind
        if isinstance(e0s, (bool, np.bool_)) or kind not in "iuf":
            # (float(True) is 1.0: a slip, not a void ratio; "0.6" a text, read as 0.6)
            raise TypeError
        e0s = np.asarray(e0s, float)
    except (TypeError, ValueError):
        raise ValueError(f"e0s={e0s!r} is not allowed: the void ratios must be numbers") from None
    if e0s.ndim > 1:
        raise ValueError(f"e0s must be a number or a 1-d array, got shape {e0s.shape}")
    if e0s.ndim == 1:
        if B == 1 and not any(np.ndim(x) for x in jax.tree_util.tree_leaves(materials)):
            B = e0s.shape[0]
        elif e0s.shape[0] != B:
            raise ValueError(
                f"e0s has {e0s.shape[0]} values but materials_stacked has batch size {B}; "
                "give one initial void ratio per parameter set (or one for all)"
            )
    if B == 0:
        raise ValueError(
            "the batch is empty (materials_stacked or e0s of length 0); give at least one "
            "parameter set"
        )
    if not np.all(np.isfinite(e0s) & (e0s >= E_MIN_PACKING) & (e0s < E_MAX_PACKING)):
        raise ValueError(
            f"e0s={e0s!r} is not allowed: every void ratio must be finite and within "
            f"[{E_MIN_PACKING:.2f}, {E_MAX_PACKING:.3f}), where the packing relation "
            "n_c = 13.28 - 8 e gives from 12 contacts per grain down to none"
        )
    mats = jax.tree_util.tree_map(
        lambda x: jnp.broadcast_to(jnp.asarray(x, dtype), (B,)), materials
    )
    return mats, jnp.broadcast_to(jnp.asarray(e0s, dtype), (B,)), B


def _validate_members(mats: Material, B: int) -> None:
    """Check every member's values as :func:`micromech.simulate` checks one sample's
    (a negative stiffness ran, giving a q of thousands of MPa), naming its index: one
    vectorised check per field (a loop over 1024 members took longer than the batch),
    then the first bad member's own message."""
    i = first_invalid(mats)
    if i is None:
        return
    host = jax.tree_util.tree_map(np.asarray, mats)
    try:
        validate(jax.tree_util.tree_map(lambda x: x[i].item(), host))
    except ValueError as exc:
        raise ValueError(f"materials_stacked[{i}]: {exc}") from None


def _check_starts(scene: Scene, mats: Material, e0, cfg: itg.Config) -> None:
    """Refuse a member whose anisotropic start (a mixed path's ``sigma0_kpa``, a simple
    shear with k0 != 1) it cannot carry, as :func:`micromech.simulate` refuses one
    sample's (:func:`micromech.simulate.check_start`), naming its index: such a member
    ran with status 0 and its q held at the start whatever the strain. One vectorised
    check, then the first bad member's own message."""
    if isotropic_start(scene):
        return
    low, worst, _ = _start_margins(scene, cfg, jnp.result_type(float))(mats, e0)
    bad = np.flatnonzero((np.asarray(low) <= 0) | (np.asarray(worst) >= START_LIMIT))
    if bad.size == 0:
        return
    i = int(bad[0])
    host = jax.tree_util.tree_map(lambda x: np.asarray(x)[i].item(), mats)
    e0_i = float(np.asarray(e0)[i])
    try:
        check_start(scene, host, e0_i, cfg)
    except ValueError as exc:
        raise ValueError(f"materials_stacked[{i}] with e0s[{i}]={e0_i:g}: {exc}") from None


@functools.lru_cache(maxsize=32)
def _start_margins(scene: Scene, cfg: itg.Config, dtype):
    """:func:`micromech.simulate.start_margins` over a batch's members, jitted once per
    (scene, cfg, its type: float64 where JAX's 64-bit types are on): eagerly its packing
    state and contact forces ran op by op at every call."""
    return jax.jit(jax.vmap(start_margins(scene, cfg)))


@functools.lru_cache(maxsize=32)
def _batched(scene: Scene, cfg: itg.Config, dtype, n_dev: int):
    """The jitted batched simulator of (scene, cfg) over ``n_dev`` devices (cached, so
    repeated calls do not recompile)."""
    sim = jax.vmap(make_simulator(scene, cfg, dtype))
    # compiled with micromech's options (an outer jit inlines the simulator's own jit,
    # and with it its options): without them XLA:CPU gives a large batch to YNNPACK,
    # 4.8 times slower and, in float32, wrong (micromech._compile.CPU_OPTIONS)
    if n_dev <= 1:
        return jit(sim), None
    mesh = Mesh(np.asarray(jax.devices()[:n_dev]), (AXIS,))
    spec = PartitionSpec(AXIS)
    # The integrator's scan starts from constants (zero strain, zero plastic work) that
    # are the same on every device; the varying-manual-axes check would reject them.
    fn = _shard_map(sim, mesh=mesh, in_specs=(spec, spec), out_specs=spec, **_NO_CHECK)
    return jit(fn), NamedSharding(mesh, spec)


def simulate_batch(
    scene: Scene,
    materials_stacked: Material,
    e0s,
    cfg: itg.Config | None = None,
    shard: bool = True,
    dtype=None,
) -> dict:
    """Run ``scene`` for a batch of parameter sets; return the observables in model units.

    Parameters
    ----------
    scene : Scene
        The loading programme, the same for every member of the batch.
    materials_stacked : Material
        Parameters with a leading batch axis of length B on each leaf (see :func:`stack`);
        scalar leaves are shared by the whole batch. Internal units (N, mm, MPa, rad).
    e0s : float or array (B,)
        Initial void ratios.
    cfg : Config, optional
        Static settings; default ``config_for(scene, first material)``, with bond
        arithmetic where any member is grouted. A given ``cfg`` without it
        (``bonded=False``) refuses a grouted member. One configuration serves the whole
        batch: in a batch with a grouted member the clean ones run with the grouted
        defaults too (the grouted rule, whatever the steps, and for a scene on its
        default steps those of grouted sand), which are finer than their own.
    shard : bool
        Split the batch across ``jax.devices()`` when there are several (padding it to a
        multiple of the device count); the result does not depend on it.
    dtype : optional
        Floating dtype of the computation (default: JAX's default float, float32 where
        JAX's 64-bit types are off; a grouted batch in float32 warns, since float32 is
        not reliable for grouted sand past its peak: docs/stability.md section 3).

    Returns
    -------
    dict of arrays (B, steps + 1)
        As :func:`micromech.make_simulator` returns for one sample (MPa, strain as a
        fraction), with the batch as the leading axis; ``status`` (B, steps + 1) holds each
        run's status codes (0: ok). A member that fails is reported as it failed: the
        batch does not run it again with more steps, as :func:`micromech.simulate` does
        (its ``refine``).
    """
    check_scene(scene)
    check_dtype(dtype)
    if not isinstance(shard, bool):
        raise ValueError(f"shard={shard!r} is not allowed; it must be True or False")
    if cfg is not None:
        check_config(cfg)
    dtype = dtype or jnp.result_type(float)
    check_material(materials_stacked, "materials_stacked")
    check_concrete("simulate_batch", materials_stacked, "materials_stacked", e0s, "e0s")
    check_fields(materials_stacked, "materials_stacked")  # (before the cast to dtype)
    mats, e0, B = _broadcast(materials_stacked, e0s, dtype)
    _validate_members(mats, B)
    if cfg is None:
        # (with bonds if any member has them: the first member's alone ran the grouted
        # members of a batch that starts with a clean one as clean sand)
        first = jax.tree_util.tree_map(lambda x: x[0], mats)
        cfg = config_for(scene, first, bonded=bool(np.any(np.asarray(mats.grout.fad0) > 0)))
    else:  # (a cfg made here has the bonds its members need)
        check_bonds(mats.grout.fad0, cfg, "materials_stacked")
    _check_starts(scene, mats, e0, cfg)
    if cfg.bonded and np.dtype(dtype) == np.float32:
        warn_float32_bonds("simulate_batch", stacklevel=2)  # (the user's line)
    n_dev = len(jax.devices()) if shard else 1
    n_dev = max(1, min(n_dev, B))
    # keyed on the scene as it runs: a scene on its default steps equals (and hashes as)
    # the same scene given those steps, so the cache served whichever came first (a
    # grouted unconfined test on its default 200 steps ran 200, not 800, after one given
    # steps=200; and the other way round)
    fn, sharding = _batched(resolve_steps(scene, cfg), cfg, jnp.dtype(dtype), n_dev)
    if sharding is None:
        return fn(mats, e0)
    pad = (-B) % n_dev
    if pad:  # repeat the last member; its copies are dropped below
        mats, e0 = jax.tree_util.tree_map(
            lambda x: jnp.concatenate([x, jnp.repeat(x[-1:], pad, axis=0)]), (mats, e0)
        )
    mats, e0 = jax.device_put((mats, e0), sharding)
    out = fn(mats, e0)
    if pad:
        out = jax.tree_util.tree_map(lambda x: x[:B], out)
    return out
