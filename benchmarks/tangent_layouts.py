"""Two layouts of forward-mode tangents, tried for issue 5's gradient target and not kept
(docs/performance.md, the index): interpreters of a jaxpr that emit a new program.

- **Stacked**: the value and its P tangents in one array of shape (1 + P, ...). Linear
  primitives (sums, reshapes, gathers, selects...) act on the whole stack, one operation
  for the value and the tangents; nonlinear ones take the value's slice, broadcast,
  elementwise over the stack with no concatenation. The hope was a batch's fusion, where
  jvp keeps the value and the tangents apart.
- **Dual numbers in complex arithmetic**: each direction of a complex-step Jacobian
  (``micromech.complex_step``) with its transcendental functions, division and products
  replaced by their first-order forms, f(a + ib) = f(a) + i f'(a) b, exact for a step
  of 1e-20: the arithmetic of a dual number in the layout of one complex number.

Both give the exact gradient (the same as ``jax.value_and_grad`` to 1e-14). Measured
on the gradient benchmark's misfit (``run.py``, ``grad-reverse-3x5``), paired with the
forward in one process:

    python benchmarks/tangent_layouts.py [--repeats 15] [--calibration]

``--calibration`` also compiles the twin's calibration Jacobian both ways (``jax.jacfwd``
and stacked). One JSON line per measurement.
"""

from __future__ import annotations

import argparse
import functools
import json
import statistics
import sys
import time
from pathlib import Path

import jax
import jax.numpy as jnp
import numpy as np
from jax import lax
from jax.extend import core as jc

sys.path.insert(0, str(Path(__file__).resolve().parent))


# ----------------------------------------------------------------------- stacked tangents
class Stk:
    """A value with its tangents: ``a[0]`` the value, ``a[1:]`` the P tangents. Values
    without tangents (integers, booleans, constants) stay plain arrays."""

    __slots__ = ("a",)

    def __init__(self, a):
        self.a = a

    def __repr__(self):
        return f"Stk{self.a.shape}"


def _is_float(x):
    return jnp.issubdtype(jnp.result_type(x), jnp.inexact)


def p0(v):
    """The value (slot 0) of a stacked or plain value."""
    return v.a[0] if isinstance(v, Stk) else v


def tan(v):
    """The tangents of a stacked value; None for a plain one (zero tangents)."""
    return v.a[1:] if isinstance(v, Stk) else None


def mk(z0, t):
    """The stacked value with value ``z0`` and tangents ``t`` (plain if t is None)."""
    if t is None:
        return z0
    t = jnp.broadcast_to(t, (t.shape[0],) + jnp.shape(z0)).astype(z0.dtype)
    return Stk(jnp.concatenate([z0[None], t], axis=0))


def lift(v, S):
    """A plain float as a stacked value with zero tangents (for sums and selects)."""
    if isinstance(v, Stk) or not _is_float(v):
        return v
    v = jnp.asarray(v)
    full = jnp.broadcast_to(v, (S,) + v.shape)
    return Stk(jnp.where(_e0(S, v.shape), full, jnp.zeros_like(full)))


def _shape_of(*vals):
    return tuple(np.broadcast_shapes(*[jnp.shape(p0(v)) for v in vals]))


def _e0(S, shape):
    """True in slot 0 (the value) of a (S, *shape) stack."""
    return lax.broadcasted_iota(jnp.int32, (S,) + tuple(shape), 0) == 0


def _full(v, S, shape):
    """the stack of v broadcast to (S, *shape); plain v: its value in every slot."""
    if isinstance(v, Stk):
        a = v.a
        r = a.ndim - 1
        if r < len(shape):
            a = a.reshape((S,) + (1,) * (len(shape) - r) + a.shape[1:])
        return jnp.broadcast_to(a, (S,) + tuple(shape))
    return jnp.broadcast_to(jnp.asarray(v), (S,) + tuple(shape))


def _pb(v, S, shape):
    """the primal of v broadcast to (S, *shape)."""
    x0 = p0(v)
    return jnp.broadcast_to(jnp.asarray(x0), (S,) + tuple(shape))


ZERO = {
    "gt",
    "lt",
    "ge",
    "le",
    "eq",
    "ne",
    "le_to",
    "lt_to",
    "and",
    "or",
    "not",
    "xor",
    "is_finite",
    "iota",
    "reduce_and",
    "reduce_or",
    "sign",
    "floor",
    "ceil",
    "round",
    "argmax",
    "argmin",
    "stop_gradient",
    "population_count",
    "shift_left",
    "shift_right_logical",
    "rem_int",
}
UNARY_LINEAR = {
    "neg",
    "reshape",
    "broadcast_in_dim",
    "transpose",
    "squeeze",
    "expand_dims",
    "slice",
    "reduce_sum",
    "copy",
    "copy_p",
    "rev",
    "cumsum",
    "reduce_precision",
    "real",
    "imag",
    "gather",
    "dynamic_slice",
}
ADDITIVE = {
    "add",
    "sub",
    "add_any",
    "concatenate",
    "stack",
    "pad",
    "select_n",
    "dynamic_update_slice",
}


def _vmap_bind(prim, params, vals):
    axes = tuple(0 if isinstance(v, Stk) else None for v in vals)
    arrs = [v.a if isinstance(v, Stk) else v for v in vals]
    out = jax.vmap(lambda *xs: prim.bind(*xs, **params), in_axes=axes)(*arrs)
    return out


def _unary(df):
    def rule(prim, params, x):
        S = x.a.shape[0]
        shape = jnp.shape(p0(x))
        xb = _pb(x, S, shape)
        zb = prim.bind(xb, **params)
        return Stk(jnp.where(_e0(S, shape), zb, df(xb, zb) * x.a))

    return rule


def _mul(prim, params, x, y):
    S = (x if isinstance(x, Stk) else y).a.shape[0]
    shape = _shape_of(x, y)
    xb, yb = _pb(x, S, shape), _pb(y, S, shape)
    X, Y = _full(x, S, shape), _full(y, S, shape)
    return Stk(jnp.where(_e0(S, shape), xb * yb, X * yb + xb * Y))


def _div(prim, params, x, y):
    S = (x if isinstance(x, Stk) else y).a.shape[0]
    shape = _shape_of(x, y)
    xb, yb = _pb(x, S, shape), _pb(y, S, shape)
    zb = xb / yb
    X = _full(x, S, shape) if isinstance(x, Stk) else jnp.zeros_like(zb)
    Y = _full(y, S, shape)
    return Stk(jnp.where(_e0(S, shape), zb, (X - zb * Y) / yb))


def _pow(prim, params, x, y):
    S = (x if isinstance(x, Stk) else y).a.shape[0]
    shape = _shape_of(x, y)
    xb, yb = _pb(x, S, shape), _pb(y, S, shape)
    zb = prim.bind(xb, yb, **params)
    t = jnp.zeros_like(zb)
    if isinstance(x, Stk):
        t = t + jnp.where(yb == 0, 0.0, yb * lax.pow(xb, yb - 1)) * _full(x, S, shape)
    if isinstance(y, Stk):
        t = t + jnp.where(xb == 0, 0.0, zb * jnp.log(jnp.where(xb == 0, 1.0, xb))) * _full(
            y, S, shape
        )
    return Stk(jnp.where(_e0(S, shape), zb, t))


def _atan2(prim, params, y, x):
    S = (x if isinstance(x, Stk) else y).a.shape[0]
    shape = _shape_of(x, y)
    xb, yb = _pb(x, S, shape), _pb(y, S, shape)
    zb = prim.bind(yb, xb, **params)
    d = xb * xb + yb * yb
    t = jnp.zeros_like(zb)
    if isinstance(y, Stk):
        t = t + (xb / d) * _full(y, S, shape)
    if isinstance(x, Stk):
        t = t - (yb / d) * _full(x, S, shape)
    return Stk(jnp.where(_e0(S, shape), zb, t))


def _max_min(op):
    def rule(prim, params, x, y):
        S = (x if isinstance(x, Stk) else y).a.shape[0]
        shape = _shape_of(x, y)
        xb, yb = _pb(x, S, shape), _pb(y, S, shape)
        zb = prim.bind(xb, yb, **params)
        px = (xb > yb) if op is lax.max else (xb < yb)
        wx = jnp.where(px, 1.0, jnp.where(xb == yb, 0.5, 0.0)).astype(zb.dtype)
        X = _full(x, S, shape) if isinstance(x, Stk) else jnp.zeros_like(zb)
        Y = _full(y, S, shape) if isinstance(y, Stk) else jnp.zeros_like(zb)
        return Stk(jnp.where(_e0(S, shape), zb, wx * X + (1 - wx) * Y))

    return rule


def _reduce_max(prim, params, x):
    x0 = p0(x)
    axes = params["axes"]
    z0 = prim.bind(x0, **params)
    if tan(x) is None:
        return z0
    keep = [i for i in range(x0.ndim) if i not in axes]
    zb = lax.broadcast_in_dim(z0, x0.shape, keep)
    m = (x0 == zb).astype(x0.dtype)
    cnt = jnp.sum(m, axis=axes)
    t = jnp.sum(tan(x) * m[None], axis=tuple(a + 1 for a in axes)) / cnt
    return mk(z0, t)


def _integer_pow(prim, params, x):
    S = x.a.shape[0]
    shape = jnp.shape(p0(x))
    y = params["y"]
    xb = _pb(x, S, shape)
    zb = prim.bind(xb, **params)
    jac = y * lax.integer_pow(xb, y - 1) if y != 1 else jnp.ones_like(xb)
    return Stk(jnp.where(_e0(S, shape), zb, jac * x.a))


RULES = dict(
    mul=_mul,
    div=_div,
    pow=_pow,
    atan2=_atan2,
    max=_max_min(lax.max),
    min=_max_min(lax.min),
    reduce_max=_reduce_max,
    integer_pow=_integer_pow,
    sqrt=_unary(lambda x, z: 0.5 / z),
    rsqrt=_unary(lambda x, z: -0.5 * z / x),
    exp=_unary(lambda x, z: z),
    log=_unary(lambda x, z: 1 / x),
    tan=_unary(lambda x, z: 1 + z * z),
    tanh=_unary(lambda x, z: 1 - z * z),
    sin=_unary(lambda x, z: jnp.cos(x)),
    cos=_unary(lambda x, z: -jnp.sin(x)),
    log1p=_unary(lambda x, z: 1 / (1 + x)),
    expm1=_unary(lambda x, z: z + 1),
    logistic=_unary(lambda x, z: z * (1 - z)),
    abs=_unary(lambda x, z: jnp.sign(x)),
)


def _read(env, v):
    return v.val if isinstance(v, jc.Literal) else env[v]


def _interpret(jaxpr, consts, args, apply_eqn):
    """Evaluate ``jaxpr`` equation by equation, ``apply_eqn(eqn, inputs)`` giving the
    outputs of each (both layouts share this loop)."""
    env = dict(zip(jaxpr.constvars, consts, strict=True))
    env.update(zip(jaxpr.invars, args, strict=True))
    for eqn in jaxpr.eqns:
        outs = apply_eqn(eqn, [_read(env, v) for v in eqn.invars])
        if not eqn.primitive.multiple_results:
            outs = [outs]
        for v, o in zip(eqn.outvars, outs, strict=True):
            if not isinstance(v, jc.DropVar):
                env[v] = o
    return [_read(env, v) for v in jaxpr.outvars]


def eval_jaxpr(jaxpr, consts, args, S):
    return _interpret(jaxpr, consts, args, lambda eqn, ins: apply(eqn, ins, S))


def apply(eqn, ins, S):
    prim, params = eqn.primitive, eqn.params
    name = prim.name
    if not any(isinstance(v, Stk) for v in ins) and name not in ("scan",):
        return prim.bind(*ins, **params)
    if name in ("jit", "pjit", "closed_call", "core_call", "remat", "checkpoint"):
        cj = params["jaxpr"] if "jaxpr" in params else params["call_jaxpr"]
        return eval_jaxpr(cj.jaxpr, cj.consts, ins, S)
    if name == "custom_jvp_call":
        cj = params["call_jaxpr"]
        return eval_jaxpr(cj.jaxpr, cj.consts, ins, S)
    if name == "custom_vjp_call":
        cj = params["call_jaxpr"] if "call_jaxpr" in params else params["fun_jaxpr"]
        return eval_jaxpr(cj.jaxpr, cj.consts, ins, S)
    if name == "scan":
        return _scan(eqn, ins, S)
    if name in ZERO:
        return prim.bind(*[p0(v) for v in ins], **params)
    if name == "convert_element_type":
        if not jnp.issubdtype(params["new_dtype"], jnp.inexact):
            return prim.bind(p0(ins[0]), **params)
        return Stk(_vmap_bind(prim, params, ins))
    if name in UNARY_LINEAR:
        return Stk(_vmap_bind(prim, params, ins))
    if name in ADDITIVE:
        ins = [lift(v, S) for v in ins]
        out = _vmap_bind(prim, params, ins)
        return Stk(out)
    if name in ("mul", "dot_general") and sum(isinstance(v, Stk) for v in ins) == 1:
        return Stk(_vmap_bind(prim, params, ins))
    if name == "div" and not isinstance(ins[1], Stk):
        return Stk(_vmap_bind(prim, params, ins))
    if name in RULES:
        return RULES[name](prim, params, *ins)
    raise NotImplementedError(name)


def _scan(eqn, ins, S):
    p = eqn.params
    nc, nk = p["num_consts"], p["num_carry"]
    consts, carry, xs = ins[:nc], ins[nc : nc + nk], ins[nc + nk :]
    carry = [lift(c, S) for c in carry]
    cflags = [isinstance(c, Stk) for c in carry]
    xflags = [isinstance(x, Stk) for x in xs]
    xs_arr = [jnp.moveaxis(x.a, 0, 1) if isinstance(x, Stk) else x for x in xs]
    c_arr = [c.a if isinstance(c, Stk) else c for c in carry]
    cj = p["jaxpr"]
    yflags = []

    def body(c, x):
        cv = [Stk(a) if f else a for a, f in zip(c, cflags, strict=True)]
        xv = [Stk(a) if f else a for a, f in zip(x, xflags, strict=True)]
        outs = eval_jaxpr(cj.jaxpr, cj.consts, list(consts) + cv + xv, S)
        co, yo = outs[:nk], outs[nk:]
        co = [lift(o, S) if f else o for o, f in zip(co, cflags, strict=True)]
        co = [o.a if isinstance(o, Stk) else o for o in co]
        yflags[:] = [isinstance(o, Stk) for o in yo]
        return co, [o.a if isinstance(o, Stk) else o for o in yo]

    c_out, ys = lax.scan(
        body, c_arr, xs_arr, length=p["length"], reverse=p["reverse"], unroll=p["unroll"]
    )
    c_out = [Stk(a) if f else a for a, f in zip(c_out, cflags, strict=True)]
    ys = [Stk(jnp.moveaxis(a, 1, 0)) if f else a for a, f in zip(ys, yflags, strict=True)]
    return c_out + ys


def jacfwd_stacked(fun):
    """(value, jacobian) of fun(x) for a 1-d float x; fun returns a pytree."""

    def wrapped(x, *rest):
        P = x.shape[0]
        S = P + 1
        cj = jax.make_jaxpr(lambda x_: fun(x_, *rest))(x)
        X = Stk(jnp.concatenate([x[None], jnp.eye(P, dtype=x.dtype)], axis=0))
        outs = eval_jaxpr(cj.jaxpr, cj.consts, [X], S)
        tree = jax.tree_util.tree_structure(jax.eval_shape(lambda x_: fun(x_, *rest), x))
        vals = [o.a[0] if isinstance(o, Stk) else o for o in outs]
        jacs = [
            jnp.moveaxis(o.a[1:], 0, -1) if isinstance(o, Stk) else jnp.zeros(jnp.shape(o) + (P,))
            for o in outs
        ]
        return (jax.tree_util.tree_unflatten(tree, vals), jax.tree_util.tree_unflatten(tree, jacs))

    return wrapped


# ------------------------------------------------------------ dual numbers in complex
def _ri(z):
    return jnp.real(z), jnp.imag(z)


def _c(re, im):
    return lax.complex(re, im)


def _is_c(x):
    return jnp.iscomplexobj(x)


def _exp(z, **p):
    a, b = _ri(z)
    e = jnp.exp(a)
    return _c(e, e * b)


def _log(z, **p):
    a, b = _ri(z)
    return _c(jnp.log(a), b / a)


def _sqrt(z, **p):
    a, b = _ri(z)
    s = jnp.sqrt(a)
    return _c(s, b / (2 * s))


def _rsqrt(z, **p):
    a, b = _ri(z)
    r = lax.rsqrt(a)
    return _c(r, -0.5 * r * b / a)


def _tan(z, **p):
    a, b = _ri(z)
    t = jnp.tan(a)
    return _c(t, (1 + t * t) * b)


def _tanh(z, **p):
    a, b = _ri(z)
    t = jnp.tanh(a)
    return _c(t, (1 - t * t) * b)


def _ddiv(x, y, **p):
    if not _is_c(y):
        return x / y
    c, d = _ri(y)
    if _is_c(x):
        a, b = _ri(x)
    else:
        a, b = x, jnp.zeros_like(c)
    q = a / c
    return _c(q, (b - q * d) / c)


def _dpow(x, y, **p):
    if _is_c(x):
        a, b = _ri(x)
    else:
        a, b = x, None
    if _is_c(y):
        c, d = _ri(y)
    else:
        c, d = y, None
    z = lax.pow(a, c)
    t = 0.0
    if b is not None:
        t = t + jnp.where(c == 0, 0.0, c * lax.pow(a, c - 1)) * b
    if d is not None:
        t = t + jnp.where(a == 0, 0.0, z * jnp.log(jnp.where(a == 0, 1.0, a))) * d
    return _c(z, jnp.broadcast_to(t, jnp.shape(z)).astype(z.dtype))


def _datan2(y, x, **p):
    ya, yb = _ri(y) if _is_c(y) else (y, 0.0)
    xa, xb = _ri(x) if _is_c(x) else (x, 0.0)
    return _c(jnp.arctan2(ya, xa), (xa * yb - ya * xb) / (xa * xa + ya * ya))


def _dmul(x, y, **p):
    if not (_is_c(x) and _is_c(y)):
        return lax.mul(x, y)
    a, b = _ri(x)
    c, d = _ri(y)
    return _c(a * c, a * d + b * c)


OVERRIDE = {
    "exp": _exp,
    "log": _log,
    "sqrt": _sqrt,
    "rsqrt": _rsqrt,
    "tan": _tan,
    "tanh": _tanh,
    "div": _ddiv,
    "pow": _dpow,
    "atan2": _datan2,
}
DUAL_RULES = dict(OVERRIDE, mul=_dmul)


def dual_interpret(jaxpr, consts, args, rules):
    return _interpret(jaxpr, consts, args, lambda eqn, ins: _dapply(eqn, ins, rules))


def _dapply(eqn, ins, rules):
    prim, params = eqn.primitive, eqn.params
    name = prim.name
    if name in ("jit", "pjit", "closed_call", "core_call"):
        cj = params["jaxpr"]
        return dual_interpret(cj.jaxpr, cj.consts, ins, rules)
    if name == "custom_jvp_call":
        cj = params["call_jaxpr"]
        return dual_interpret(cj.jaxpr, cj.consts, ins, rules)
    if name == "scan":
        return _dscan(params, ins, rules)
    if name in rules and any(_is_c(x) for x in ins):
        return rules[name](*ins, **params)
    return prim.bind(*ins, **params)


def _dscan(p, ins, rules):
    nc, nk = p["num_consts"], p["num_carry"]
    consts, carry, xs = ins[:nc], ins[nc : nc + nk], ins[nc + nk :]
    cj = p["jaxpr"]

    def body(c, x):
        outs = dual_interpret(cj.jaxpr, cj.consts, list(consts) + list(c) + list(x), rules)
        return outs[:nk], outs[nk:]

    c_out, ys = lax.scan(
        body, list(carry), list(xs), length=p["length"], reverse=p["reverse"], unroll=p["unroll"]
    )
    return list(c_out) + list(ys)


def dual(fun, rules=DUAL_RULES):
    """fun with its transcendental ops evaluated as dual numbers (complex inputs)."""

    def wrapped(*args):
        cj = jax.make_jaxpr(fun)(*args)
        flat = jax.tree_util.tree_leaves(args)
        outs = dual_interpret(cj.jaxpr, cj.consts, flat, rules)
        tree = jax.tree_util.tree_structure(jax.eval_shape(fun, *args))
        return jax.tree_util.tree_unflatten(tree, outs)

    return wrapped


# ----------------------------------------------------------------------- measurement
def _paired(programs, args, repeats):
    ratios = {k: [] for k in programs if k != "forward"}
    for _ in range(repeats):
        t0 = time.perf_counter()
        jax.block_until_ready(programs["forward"](args))
        base = time.perf_counter() - t0
        for k in ratios:
            t0 = time.perf_counter()
            jax.block_until_ready(programs[k](args))
            ratios[k].append((time.perf_counter() - t0) / base)
    return {k: statistics.median(v) for k, v in ratios.items()}


def gradient_layouts(repeats: int) -> list[dict]:
    from derivative_alternatives import gradient_problem

    import micromech as mm
    from micromech import complex_step

    misfit, looped, _, cmisfit, z0 = gradient_problem()
    programs = {
        "forward": mm.jit(misfit),
        "value-and-grad": mm.jit(jax.value_and_grad(misfit)),
        "stacked": mm.jit(jacfwd_stacked(looped)),
        "dual-complex": mm.jit(lambda z: complex_step.jacobian(dual(cmisfit), z)),
    }
    outs, first = {}, {}
    for k, fn in programs.items():
        t0 = time.perf_counter()
        outs[k] = jax.block_until_ready(fn(z0))
        first[k] = time.perf_counter() - t0
    ratios = _paired(programs, z0, repeats)
    g_ref = np.asarray(outs["value-and-grad"][1])
    recs = []
    for k, fn in programs.items():
        rec = {
            "name": f"tangent-layout-{k}",
            "ratio_paired": ratios.get(k, 1.0),
            "first_call_s": first[k],
            "fusions": fn.lower(z0).compile().as_text().count(" fusion("),
        }
        if k != "forward":
            g = np.asarray(outs[k][1])
            rec["gradient_error"] = float(np.max(np.abs(g - g_ref)) / np.max(np.abs(g_ref)))
        recs.append(rec)
    return recs


def calibration_layouts() -> list[dict]:
    import peers
    from derivative_alternatives import compile_and_time

    twin = peers.TwinProblem(steps=200, points=100, scheme="heun")
    recs, jacobians = [], {}
    with jax.enable_x64(True):
        problem = twin.problem()
        obj = problem.objective
        z0 = jnp.asarray(problem.z0, obj.model.dtype)
        residuals = functools.partial(obj.residuals, unroll=False)
        builds = {
            "jacfwd": jax.jit(lambda z, a: jax.jacfwd(lambda q: residuals(q, a)[0])(z)),
            "stacked": jax.jit(lambda z, a: jacfwd_stacked(lambda q: residuals(q, a)[0])(z)[1]),
        }
        arrays = obj.arrays()
        for k, fn in builds.items():
            rec, out = compile_and_time(f"tangent-layout-calibration-{k}", fn, z0, arrays)
            jacobians[k] = np.asarray(out)
            recs.append(rec)
        a, b = jacobians["jacfwd"], jacobians["stacked"]
        recs[-1]["jacobian_difference"] = float(np.max(np.abs(a - b)) / np.max(np.abs(a)))
    return recs


def main(argv=None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    ap.add_argument("--repeats", type=int, default=15)
    ap.add_argument("--calibration", action="store_true")
    args = ap.parse_args(argv)
    jax.config.update("jax_enable_x64", True)  # a script, not the library
    for rec in gradient_layouts(args.repeats):
        print(json.dumps(rec), flush=True)
    if args.calibration:
        for rec in calibration_layouts():
            print(json.dumps(rec), flush=True)
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
