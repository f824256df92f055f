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

import contextlib
import functools
import inspect
import threading

import jax

from . import program_cache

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


#: A context manager factory that every :func:`compile_lowered` runs its compile in;
#: none by default. The command line, which owns its process, sets one that holds a
#: Ctrl-C until the compile returns (:func:`micromech.cli.ctrl_c_after_compiles`): jaxlib
#: lets a SIGINT interrupt the compile's wait while XLA goes on compiling in its own
#: threads, and the process then crashed (SIGSEGV, in libjax_common.so or an LLVM worker)
#: in the next fraction of a second, or at its exit.
compile_guard = contextlib.nullcontext


def compile_lowered(lowered, options: dict | None = None):
    """``lowered.compile`` with the backend's options; an XLA that does not know an
    option compiles without it (the options change speed, never results). The compile
    runs in :data:`compile_guard`."""
    opts = options_for_backend(options)
    while True:
        try:
            with compile_guard():
                return lowered.compile(compiler_options=opts or None)
        except Exception as exc:  # an unknown debug option in another jaxlib
            if not _drop_unknown(exc, opts):
                raise


class LazyJit:
    """``jax.jit(fun, **kw)`` built at its first call, with :data:`CPU_OPTIONS` when the
    backend is the CPU (deciding at import would initialise JAX's backends then).
    Attribute access (``lower``, ``trace``, ``_cache_size``) goes to the jitted function;
    inside another transformation it is inlined as any jitted function is."""

    def __init__(self, fun, keep: bool = False, **jit_kwargs):
        functools.update_wrapper(self, fun)
        self._fun, self._kw = fun, jit_kwargs
        self._jitted = None
        self._options: dict | None = None
        self._keep = keep
        self._programs: dict = {}  # key -> compiled program (the kept path)
        self._keys: dict = {}  # what a key is computed from -> the key
        self._first_static: float | None = None  # (_static_position)
        #: whether the last call of the kept path loaded its program from the disk
        self.last_loaded = False

    def _build(self):
        if self._jitted is None:
            self._options = options_for_backend()
            self._jitted = jax.jit(self._fun, compiler_options=self._options, **self._kw)
        return self._jitted

    def __call__(self, *args, **kwargs):
        if self._keep and program_cache.directory() is not None:
            out = self._kept_call(args, kwargs)
            if out is not _PLAIN:
                return out
        jitted = self._build()
        try:
            return jitted(*args, **kwargs)
        except Exception as exc:
            if not _drop_unknown(exc, self._options):
                raise
            # rebuild without the options this XLA does not know
            self._jitted = jax.jit(self._fun, compiler_options=self._options or None, **self._kw)
            return self._jitted(*args, **kwargs)

    def _kept_call(self, args, kwargs):
        """The call through a program kept on disk (:mod:`micromech.program_cache`),
        keyed by the function, its static arguments and its arrays' shapes and types:
        a later process with the same shapes loads it instead of tracing and compiling.
        ``_PLAIN`` where there is no key (traced arguments: inside another
        transformation the function is inlined as ever; a function or a static argument
        without a stable text, :func:`micromech.program_cache.key`)."""
        if jax.config.jax_disable_jit:
            # (op by op, as jax.jit runs then: a compiled program refuses to run,
            # 'Disable jit is not supported in the AOT path')
            return _PLAIN
        static = self._kw.get("static_argnames", ())
        static = (static,) if isinstance(static, str) else tuple(static)
        if len(args) > self._static_position(static):
            # (a static argument given by position: as an array of its shape it would
            # not be in the key, and the program, compiled without it, refuses the call)
            return _PLAIN
        dynamic = {k: v for k, v in kwargs.items() if k not in static}
        if any(isinstance(x, jax.core.Tracer) for x in jax.tree_util.tree_leaves((args, dynamic))):
            return _PLAIN
        self._build()
        fixed = tuple(sorted((k, v) for k, v in kwargs.items() if k in static))
        try:
            shapes = program_cache.signature((args, dynamic))
            hash(fixed)
        except TypeError:  # (an argument jax.jit refuses, with its error that names it:
            return _PLAIN  # a leaf that is no array, a static value without a hash)
        # (the key's text takes 0.5-0.7 ms: computed once per shapes and configuration)
        # (with the static values' types: 1 == 1.0, which jax.jit tells apart)
        memo = (fixed, tuple(type(v) for _, v in fixed), shapes)
        memo += (tuple(sorted((self._options or {}).items())),)
        memo += (program_cache.jax_config(),)
        k = self._keys.get(memo, _PLAIN)
        if k is _PLAIN:
            # (the function itself: a closure, a lambda or a function outside micromech's
            # packages has no key, since its name does not say what it computes)
            # (with jax.jit's own arguments: a program that donates its inputs is not
            # one that leaves them)
            k = program_cache.key("jit", (self._fun, self._kw, fixed, shapes), self._options)
            self._keys[memo] = k
        if k is None:
            return _PLAIN

        def compile_fresh():
            lowered = self._jitted.lower(*args, **kwargs)
            return program_cache.compile_and_keep(
                k, lambda: compile_lowered(lowered, dict(self._options or {}))
            )

        compiled, loaded = self._programs.get(k), False
        if compiled is None:
            compiled = program_cache.load(k)
            loaded = compiled is not None
            if compiled is None:
                compiled = compile_fresh()
        try:
            out = compiled(*args, **dynamic)
        except jax.errors.JaxRuntimeError:
            if not loaded:
                raise
            # a kept program that loads but does not run: compiled afresh
            program_cache.discard(k)
            compiled, loaded = compile_fresh(), False
            out = compiled(*args, **dynamic)
        with _KEPT_LOCK:  # (two threads past the bound at once: one eviction each)
            if len(self._programs) >= _KEPT_IN_PROCESS:
                self._programs.pop(next(iter(self._programs)), None)
                self._keys.clear()
            self._programs[k] = compiled
        self.last_loaded = loaded
        return out

    def _static_position(self, static) -> float:
        """The position of the first static parameter (``static_argnames``), where it
        can be given by position; -1 with ``static_argnums``, whose static arguments the
        kept path does not tell apart (computed once)."""
        if self._first_static is None:
            first = float("inf")
            if self._kw.get("static_argnums") not in (None, (), []):
                first = -1
            elif static:
                try:
                    params = list(inspect.signature(self._fun).parameters.values())
                except (TypeError, ValueError):
                    params = []
                    first = 0
                kinds = (inspect.Parameter.POSITIONAL_ONLY, inspect.Parameter.POSITIONAL_OR_KEYWORD)
                at = [i for i, p in enumerate(params) if p.kind in kinds and p.name in static]
                first = min(at, default=first)
            self._first_static = first
        return self._first_static

    def __getattr__(self, name):
        if name.startswith("__"):
            raise AttributeError(name)
        return getattr(self._build(), name)


_PLAIN = object()  # (LazyJit._kept_call: take the plain jitted call)
_KEPT_IN_PROCESS = 32  # programs of the kept path held in a process, per function
_KEPT_LOCK = threading.Lock()


def jit(fun=None, **jit_kwargs):
    """``jax.jit`` with micromech's XLA:CPU options (:data:`CPU_OPTIONS`), also as
    ``micromech.jit``: use it for your own programs around the simulator (a ``vmap`` of
    :func:`micromech.make_simulator`, a gradient of a misfit), since an outer
    ``jax.jit`` inlines the simulator's own jit and with it these options. Decorator
    form too: ``@jit`` or ``@jit(static_argnames=...)``.

    ``keep=True``: where :func:`micromech.program_cache.set_directory` names a
    directory, a call outside any transformation takes its compiled program from there,
    or compiles and keeps it there (``micromech simulate`` does this for its program);
    a call that gives a static argument by position, or a function jitted with
    ``static_argnums``, is compiled as by ``jax.jit`` (give static arguments by name)."""
    if fun is None:
        return functools.partial(jit, **jit_kwargs)
    return LazyJit(fun, **jit_kwargs)
