"""Compiled programs kept on disk between processes (opt-in): a calibration's, and a
simulation's (moved here from ``calibrate.program_cache`` in session 21; that name is
still this module).

JAX's persistent compilation cache (which ``micromech calibrate`` switched on until
session 20) spares a second calibration of the same shapes XLA's compile, but not JAX's
trace and lowering of the program, which its key is computed from: about 2 s of the 3 s
such a run took on the twin calibration (docs/calibration.md, "Compilation cache"). This
cache keeps the compiled executable itself (``jax.experimental.serialize_executable``),
keyed by what the program is built from, so that a later process loads it without
tracing: the twin calibration then takes about 1 s. Only a program that XLA compiled in
that process is kept (:func:`compile_and_keep`): on XLA:CPU one that JAX's persistent
cache served serialises without its kernels.

What the key holds (:func:`key`): the objective's ``static_key`` (the shapes and the
static configuration: what the in-process cache already keys by) or, for a function
jitted with ``micromech.jit(..., keep=True)`` (the simulation's program,
``micromech._compile.LazyJit``), its name, its static arguments and its array
arguments' :func:`signature`; the XLA options, the
float64 setting, and a fingerprint of everything else the program could depend on: the
source of the ``micromech`` and ``calibrate`` packages, the versions of Python, JAX,
jaxlib and NumPy, JAX's configuration, ``XLA_FLAGS``, the devices and the host CPU's
model and instruction-set flags (an executable compiled for one CPU may not run on
another). A static key with a part that has no text that is the same in every process
and tells its values apart (an object shown by its address, an object of a type
:func:`_stable` does not know, a function outside the keyed packages, whose code the key
does not hold, a closure, a function given another's name by ``functools.wraps``) gets no
key, and the program is simply compiled.

Off unless :func:`set_directory` names a directory (the command line does, in its cache
directory; ``--no-compile-cache`` switches it off). An entry that cannot be read (cut
short, another jaxlib), or whose bytes are not those written for its key (each entry
holds its key and a SHA-256 of its content), is ignored and compiled again; entries are
written atomically, and the least recently used are removed beyond :data:`MAX_ENTRIES`.
The entries are pickles of executables, native code: the directory must be as trusted
as JAX's own cache.
"""

from __future__ import annotations

import contextlib
import dataclasses
import enum
import functools
import hashlib
import inspect
import os
import pickle
import platform
import sys
import threading
import time
from pathlib import Path

import jax
import numpy as np

from micromech._atomic import atomic_write

#: entries kept (about 3 MB for the twin calibration's Jacobian program, and under 1 MB
#: for a simulation's)
MAX_ENTRIES = 32
SUFFIX = ".program"

_directory: Path | None = None


def set_directory(path) -> None:
    """Keep compiled programs in ``path`` (None: switch the cache off)."""
    global _directory
    _directory = None if path is None else Path(path)


def directory() -> Path | None:
    """The directory in use, or None (off)."""
    return _directory


class _Unstable(Exception):
    """A value whose text differs between processes."""


#: packages whose code is in the key (their source is in :func:`_fingerprint`, or their
#: version): a function or an enum of any other module is known by its name only, which
#: another script or an edit gives to other code
_KEYED_PACKAGES = ("micromech", "calibrate", "builtins", "math", "jax", "jaxlib", "numpy")


def _keyed(module) -> bool:
    return isinstance(module, str) and module.split(".")[0] in _KEYED_PACKAGES


def _stable(x) -> str:
    """A text of ``x`` that is the same in every process that builds the same value, and
    differs for values that differ; :class:`_Unstable` where there is none."""
    if x is None or isinstance(x, bool | int | float | str | bytes):
        return repr(x)
    if isinstance(x, np.dtype):
        return f"dtype({x})"
    if isinstance(x, np.ndarray):  # (its repr rounds to 8 digits and elides long arrays)
        digest = hashlib.sha256(np.ascontiguousarray(x).tobytes()).hexdigest()
        return f"ndarray({x.dtype},{x.shape},{digest})"
    if isinstance(x, np.generic):  # (NumPy scalars: a round-trip repr with the type)
        return f"{type(x).__module__}.{type(x).__qualname__}:{x!r}"
    if isinstance(x, tuple | list):
        items = ",".join(_stable(v) for v in x)
        if hasattr(x, "_fields"):  # a NamedTuple
            return f"{type(x).__module__}.{type(x).__qualname__}({items})"
        return f"({items})" if isinstance(x, tuple) else f"[{items}]"
    if isinstance(x, dict):  # (sorted by the keys' text: keys of mixed types sort too)
        items = sorted(f"{_stable(k)}:{_stable(v)}" for k, v in x.items())
        return "{" + ",".join(items) + "}"
    if isinstance(x, set | frozenset):  # (iteration order varies with string hashing)
        return f"{type(x).__name__}({','.join(sorted(_stable(v) for v in x))})"
    if dataclasses.is_dataclass(x) and not isinstance(x, type):
        fields = ",".join(f"{f.name}={_stable(getattr(x, f.name))}" for f in dataclasses.fields(x))
        return f"{type(x).__module__}.{type(x).__qualname__}({fields})"
    if inspect.isfunction(x) or inspect.isbuiltin(x):
        if "<locals>" in x.__qualname__ or "<lambda>" in x.__qualname__ or not _keyed(x.__module__):
            raise _Unstable(x)
        if inspect.isfunction(x) and not _named_by_its_code(x):
            raise _Unstable(x)
        return f"{x.__module__}.{x.__qualname__}"
    if isinstance(x, enum.Enum) and _keyed(type(x).__module__):
        return f"{type(x).__module__}.{type(x).__qualname__}.{x.name}"
    if isinstance(x, np.ufunc):
        return f"numpy.ufunc:{x.__name__}"
    if isinstance(x, jax.tree_util.PyTreeDef):  # (its nodes by their types' names)
        text = str(x)
        if " at 0x" in text:  # (a node's auxiliary data shown by its address)
            raise _Unstable(x)
        return f"PyTreeDef:{text}"
    # anything else (an object whose text may not say all its state): no key
    raise _Unstable(x)


def _named_by_its_code(fn) -> bool:
    """Whether function ``fn`` is the one its name says: no closure (the values of its
    cells are in no source) and the name and module of its own code (a wrapper given
    another function's name by ``functools.wraps``, or a script's function given a
    keyed module's, has that function's text and computes something else)."""
    code = fn.__code__
    return (
        fn.__closure__ is None
        and code.co_name == fn.__name__
        and getattr(code, "co_qualname", fn.__qualname__) == fn.__qualname__
        and _keyed(fn.__globals__.get("__name__"))
    )


def _package_sources() -> list[tuple[str, bytes]]:
    import importlib

    files = []
    for name in ("micromech", "calibrate"):  # (calibrate, where it is installed)
        if importlib.util.find_spec(name) is None:
            continue
        pkg = importlib.import_module(name)
        root = Path(pkg.__file__).resolve().parent
        for path in sorted(root.rglob("*.py")):
            files.append((f"{name}/{path.relative_to(root).as_posix()}", path.read_bytes()))
    return files


def _cpu() -> str:
    """The host CPU's model and instruction-set flags (Linux), or what platform says."""
    with contextlib.suppress(OSError):
        with open("/proc/cpuinfo", encoding="utf-8", errors="replace") as fh:
            lines = [ln.strip() for ln in fh if ln.startswith(("model name", "flags"))]
        if lines:
            return "\n".join(sorted(set(lines)))
    return f"{platform.processor()} {platform.machine()}"


@functools.cache
def _fingerprint() -> str:
    """Everything but the program's own description and JAX's configuration that a
    compiled program depends on (computed once per process)."""
    import jaxlib

    h = hashlib.sha256()
    for name, data in _package_sources():
        h.update(name.encode())
        h.update(hashlib.sha256(data).digest())
    devices = [(d.platform, d.device_kind) for d in jax.devices()]
    for part in (
        sys.version,
        jax.__version__,
        jaxlib.__version__,
        np.__version__,
        os.environ.get("XLA_FLAGS", ""),
        repr(devices),
        _cpu(),
    ):
        h.update(b"\0" + part.encode())
    return h.hexdigest()


def key(what: str, static_key, options) -> str | None:
    """The cache key of program ``what`` of an objective with ``static_key``, compiled
    with the XLA ``options``; None where the cache is off or the key has no stable text."""
    if _directory is None:
        return None
    try:
        text = _stable((what, static_key, options, bool(jax.config.jax_enable_x64)))
    except _Unstable:
        return None
    return hashlib.sha256(f"{_fingerprint()}\n{jax_config()}\n{text}".encode()).hexdigest()


def signature(tree) -> tuple:
    """What a jitted function's program depends on in its array arguments ``tree``:
    their tree structure and each leaf's shape, dtype and weak type (not the values)."""
    from jax.api_util import shaped_abstractify

    leaves, treedef = jax.tree_util.tree_flatten(tree)
    avals = []
    for x in leaves:
        a = shaped_abstractify(x)
        avals.append((tuple(a.shape), str(a.dtype), bool(getattr(a, "weak_type", False))))
    return treedef, tuple(avals)


def jax_config() -> str:
    """JAX's configuration now (not once per process: ``jax.config.update`` and its
    context managers change it), less the caches' own settings."""
    config = {
        k: v for k, v in jax.config.values.items() if "cache" not in k and " at 0x" not in repr(v)
    }
    return repr(sorted(config.items()))


def _path(k: str) -> Path:
    return _directory / f"{k}{SUFFIX}"


#: an entry: this header with its key, the SHA-256 of the pickle, the pickle
_MAGIC = b"micromech-program 1\n"
_DIGEST = hashlib.sha256().digest_size


def _header(k: str) -> bytes:
    return _MAGIC + k.encode() + b"\n"


def _digest(blob: bytes) -> bytes:
    return hashlib.sha256(blob).digest()


def exists(k: str | None) -> bool:
    """Whether an entry is stored under key ``k`` (not whether it will load); False
    where the directory cannot be read (as :func:`load` finds nothing there)."""
    if k is None or _directory is None:
        return False
    try:
        return _path(k).is_file()
    except OSError:  # (is_file raises all but 'no such file': a directory not searchable)
        return False


@functools.cache
def _prepare_lapack() -> None:
    """Lower (not compile) a small linear solve, once per process: jaxlib fills its table
    of LAPACK functions when a program that calls one is lowered, which a loaded program
    never is. Without it the first run of a loaded program that calls LAPACK called a
    null pointer: a simulation on a 3D rule (whose step solves with jnp.linalg.solve)
    killed its process with SIGSEGV, exit 139, on every run after the one that kept it."""
    import jax.numpy as jnp

    spec = jax.ShapeDtypeStruct
    jax.jit(jnp.linalg.solve).lower(spec((2, 2), np.float32), spec((2,), np.float32))


def load(k: str | None):
    """The compiled program stored under key ``k``, or None (none there, or unreadable)."""
    if k is None or _directory is None:
        return None
    from jax.experimental.serialize_executable import deserialize_and_load

    path = _path(k)
    try:
        data = path.read_bytes()
        # (an entry of another key, or whose bytes changed since they were written, is
        # never loaded: an executable with one byte of its code changed deserialises
        # and runs, and gave another number, or aborted the process in LLVM)
        head = _header(k)
        blob = data[len(head) + _DIGEST :]
        if not data.startswith(head) or data[len(head) : len(head) + _DIGEST] != _digest(blob):
            return None
        payload, in_tree, out_tree = pickle.loads(blob)
        _prepare_lapack()
        compiled = deserialize_and_load(payload, in_tree, out_tree)
    except FileNotFoundError:
        return None
    except Exception:  # cut short, or written by another jaxlib: compiled again
        return None
    with contextlib.suppress(OSError):
        os.utime(path)  # (recently used: pruned last)
    return compiled


#: JAX's monitoring events of a compile that goes through its persistent cache
_CACHE_REQUEST = "/jax/compilation_cache/compile_requests_use_cache"
_CACHE_HIT = "/jax/compilation_cache/cache_hits"
_watch = threading.local()
_listening = threading.Lock()
_listener: list = []


def _record(event: str, **kwargs) -> None:
    events = getattr(_watch, "events", None)
    if events is not None:
        events.append(event)


def compile_and_keep(k: str | None, compile):
    """``compile()``, and the program it returns stored under key ``k`` if XLA compiled
    it in this call. A program that JAX read from its persistent compilation cache is
    not stored: on XLA:CPU such an executable serialises without its kernels, and the
    process that loaded it failed with "Function ... not found" (session 20). Where it
    cannot be told which it was (JAX's cache on, but no event of it seen), nothing is
    stored either."""
    if k is None or _directory is None:
        return compile()
    with _listening:
        if not _listener:
            jax.monitoring.register_event_listener(_record)
            _listener.append(_record)
    _watch.events = []
    try:
        compiled = compile()
        events = _watch.events
    finally:
        _watch.events = None
    jax_cache = bool(jax.config.jax_compilation_cache_dir)
    if _CACHE_HIT not in events and (_CACHE_REQUEST in events or not jax_cache):
        save(k, compiled)
    return compiled


def save(k: str | None, compiled) -> bool:
    """Store ``compiled`` under key ``k`` (whole or not at all; :func:`compile_and_keep`
    decides whether it may be); False where it was not stored (cache off, no key, the
    directory not writable, a program JAX cannot serialise). Never raises: the cache
    only ever saves time."""
    if k is None or _directory is None:
        return False
    from jax.experimental.serialize_executable import serialize

    try:
        blob = pickle.dumps(serialize(compiled), protocol=pickle.HIGHEST_PROTOCOL)
        data = _header(k) + _digest(blob) + blob
        _directory.mkdir(parents=True, exist_ok=True)
        atomic_write(_path(k), lambda fh: fh.write(data), binary=True)
    except Exception:
        return False
    _prune()
    return True


def discard(k: str | None) -> None:
    """Remove the entry of key ``k``, if there is one (a program that loaded and did not
    run: :meth:`calibrate.objective.Objective.evaluate`)."""
    if k is None or _directory is None:
        return
    with contextlib.suppress(OSError):
        _path(k).unlink()


#: a temporary file of a write this much older than now was left by a writer that died
STALE_TMP_S = 3600.0


def _prune() -> None:
    """Remove the least recently used entries beyond :data:`MAX_ENTRIES`, and the
    temporary files that writers killed mid-write left (older than :data:`STALE_TMP_S`:
    a younger one may be another process's write in progress)."""
    with contextlib.suppress(OSError):
        entries = sorted(_directory.glob(f"*{SUFFIX}"), key=lambda p: p.stat().st_mtime)
        stale = time.time() - STALE_TMP_S
        for path in _directory.glob(f".*{SUFFIX}.*.tmp"):
            with contextlib.suppress(OSError):
                if path.stat().st_mtime < stale:
                    path.unlink()
        for path in entries[: max(len(entries) - MAX_ENTRIES, 0)]:
            with contextlib.suppress(OSError):
                path.unlink()


# ---------------------------------------------------------------- the command line's cache
CACHE_ENV = "MICROMECH_COMPILE_CACHE"  # a directory, or 0 / off / no / false / "" for none
_OFF = ("", "0", "off", "no", "false", "none")
PROGRAMS = "programs"  # the subdirectory of the compiled programs


def compile_cache_dir(explicit: str | None = None, env=None) -> Path | None:
    """The command line's cache directory (None: none); its compiled programs go in
    its subdirectory :data:`PROGRAMS`.

    ``explicit`` (``--compile-cache DIR``) first, then ``$MICROMECH_COMPILE_CACHE`` (a
    directory, or ``0``/``off`` to switch the cache off), then
    ``$XDG_CACHE_HOME/micromech/jax`` or ``~/.cache/micromech/jax``. Pure: reads ``env``
    (default ``os.environ``), sets nothing.
    """
    env = os.environ if env is None else env
    if explicit is not None:
        return Path(explicit).expanduser()
    if CACHE_ENV in env:
        value = env[CACHE_ENV].strip()
        return None if value.lower() in _OFF else Path(value).expanduser()
    base = env.get("XDG_CACHE_HOME") or os.path.join(os.path.expanduser("~"), ".cache")
    return Path(base) / "micromech" / "jax"


def enable_compile_cache(explicit: str | None = None) -> Path | None:
    """Keep the command line's compiled programs in :func:`compile_cache_dir`, in its
    subdirectory :data:`PROGRAMS` (``micromech simulate`` and ``micromech calibrate``
    call it; from Python, :func:`set_directory`).

    A later run with the same shapes then loads its program without tracing or
    compiling it: a calibration with the same tests, step counts and fitted names (any
    data, start or fixed values) its residuals-and-Jacobian program and the model-error
    check's reference program; a simulation of the same scene shape, steps and
    settings (any parameters, e0 or stresses) its program (``micromech.jit(...,
    keep=True)``). JAX's own persistent compilation cache is not switched on (before
    session 20 it was, for the calibration): a program that it serves cannot be kept
    (:func:`compile_and_keep`), so with it on, a program JAX had cached before would
    never be. A directory chosen
    for it with ``JAX_COMPILATION_CACHE_DIR`` is kept where neither ``explicit`` nor
    ``$MICROMECH_COMPILE_CACHE`` names one, and the programs go beside its entries (a
    ``--compile-cache DIR`` given beside it used to lose to it silently). Returns the
    directory in use, or None (switched off, or not writable: the run then simply
    compiles).
    """
    current = jax.config.jax_compilation_cache_dir
    if current and explicit is None and CACHE_ENV not in os.environ:
        set_directory(Path(current) / PROGRAMS)
        return Path(current)
    set_directory(None)  # (until it is known to be usable: not an earlier one)
    directory = compile_cache_dir(explicit)
    if directory is None:
        return None
    try:
        directory.mkdir(parents=True, exist_ok=True)
        if not os.access(directory, os.W_OK):
            return None
    except OSError:
        return None
    set_directory(directory / PROGRAMS)
    return directory
