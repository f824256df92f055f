"""How micromech's programs are compiled: XLA:CPU options, chosen by measurement.

The programs are long chains of tiny kernels (a few dozen orientations, 2 or 6 stress
components per step). On CPU, XLA's newer fusion emitters spend most of the compile on
them without making the program faster; optimisation level 1 compiles faster than the
default level and runs as fast. Measured on the default drained triaxial (one process,
interleaved, ``benchmarks/run.py --only first-call`` for the cold-process figure):
about 1.0 s instead of 1.9 s of compile for the same warm time
(docs/performance-history.md, session 3).

Nothing here changes JAX's global configuration: the options travel with each compile.
On another backend (GPU) the programs are compiled with XLA's defaults.
"""

from __future__ import annotations

import functools

import jax

#: XLA:CPU compile options of every micromech program. No YNNPACK fusions: for large
#: vectorised programs (a batch of 1024) XLA:CPU hands the broadcast multiply-sums to
#: YNNPACK, which made the batch 4.8 times slower (1.76 s against 0.37 s) and, in
#: float32, wrong (defect D7 of docs/stability.md); small programs have none either way.
CPU_OPTIONS = {
    "xla_cpu_use_fusion_emitters": False,
    "xla_backend_optimization_level": 1,
    "xla_cpu_experimental_ynn_fusion_type": "",
}
#: Level 0: about half the compile again for evaluations about five times slower.
CPU_FAST_OPTIONS = {**CPU_OPTIONS, "xla_backend_optimization_level": 0}


def options_for_backend(options: dict | None = None) -> dict | None:
    """``options`` (default :data:`CPU_OPTIONS`) on CPU, None elsewhere."""
    if jax.default_backend() != "cpu":
        return None
    return dict(CPU_OPTIONS if options is None else options)


def _drop_unknown(exc: Exception, options: dict | None) -> bool:
    """Remove from ``options`` those ``exc`` names (an XLA that does not know them);
    False if it names none (then ``exc`` is a real error)."""
    unknown = [k for k in (options or {}) if k in str(exc)]
    for k in unknown:
        options.pop(k)
    return bool(unknown)


def compile_lowered(lowered, options: dict | None = None):
    """``lowered.compile`` with the backend's options; an XLA that does not know an
    option compiles without it (the options change speed, never results)."""
    opts = options_for_backend(options)
    while True:
        try:
            return lowered.compile(compiler_options=opts or None)
        except Exception as exc:  # an unknown debug option in another jaxlib
            if not _drop_unknown(exc, opts):
                raise


class LazyJit:
    """``jax.jit(fun, **kw)`` built at its first call, with :data:`CPU_OPTIONS` when the
    backend is the CPU (deciding at import would initialise JAX's backends then).
    Attribute access (``lower``, ``trace``, ``_cache_size``) goes to the jitted function;
    inside another transformation it is inlined as any jitted function is."""

    def __init__(self, fun, **jit_kwargs):
        functools.update_wrapper(self, fun)
        self._fun, self._kw = fun, jit_kwargs
        self._jitted = None
        self._options: dict | None = None

    def _build(self):
        if self._jitted is None:
            self._options = options_for_backend()
            self._jitted = jax.jit(self._fun, compiler_options=self._options, **self._kw)
        return self._jitted

    def __call__(self, *args, **kwargs):
        jitted = self._build()
        try:
            return jitted(*args, **kwargs)
        except Exception as exc:
            if not _drop_unknown(exc, self._options):
                raise
            # rebuild without the options this XLA does not know
            self._jitted = jax.jit(self._fun, compiler_options=self._options or None, **self._kw)
            return self._jitted(*args, **kwargs)

    def __getattr__(self, name):
        if name.startswith("__"):
            raise AttributeError(name)
        return getattr(self._build(), name)


def jit(fun=None, **jit_kwargs):
    """``jax.jit`` with micromech's XLA:CPU options (:data:`CPU_OPTIONS`), also as
    ``micromech.jit``: use it for your own programs around the simulator (a ``vmap`` of
    :func:`micromech.make_simulator`, a gradient of a misfit), since an outer
    ``jax.jit`` inlines the simulator's own jit and with it these options. Decorator
    form too: ``@jit`` or ``@jit(static_argnames=...)``."""
    if fun is None:
        return functools.partial(jit, **jit_kwargs)
    return LazyJit(fun, **jit_kwargs)
