"""The calibration objective: normalised residuals of several tests and quantities at once.

Each compared quantity of each test is a :class:`Series`: data points (axial strain,
value) and a noise level ``sigma`` in the quantity's unit. The model is read at the
data's own strains by linear interpolation of its path (``jnp.interp``), so data and
model steps need not match. The residual of point i is

    r_i = sqrt(w) * (y_model(eps_i) - y_i) / sigma,

with ``w`` the test's weight and ``sigma`` the given noise or, by default, 1 % of the
series' largest magnitude (so that r = 1 reads "1 % of the peak"). The loss is
``0.5 * sum rho(r_i^2)`` with ``rho`` the identity (least squares) or a robust function
(Huber, soft-L1, Cauchy; scale ``c`` in units of r), which grows more slowly for outliers.

The parameters are fitted in unconstrained coordinates ``z`` (:mod:`calibrate.transforms`):
no value of ``z`` leaves the admissible range. The residuals and their exact Jacobian
``dr/dz`` come from one compiled program (forward mode, :func:`jax.jacfwd`: cheap for a
handful of parameters). A simulation that stops early (status != 0) or gives a
non-finite number, or a tied parameter outside its range, makes the whole residual
vector NaN, so that the optimiser rejects the point instead of fitting a frozen state.
"""

from __future__ import annotations

import inspect
import math
import threading
import time
from dataclasses import dataclass, field

import jax
import jax.numpy as jnp
import numpy as np

from micromech import _compile as _compile_mod
from micromech import program_cache
from micromech._safe import real_part
from micromech.observables import CSV_COLUMNS
from micromech.scenes import SCENES

from .model import BatchedModel
from .transforms import Transform

__all__ = ["QUANTITIES", "ROBUST", "Evaluation", "Objective", "Series", "robust_rho"]

#: Comparable quantities: public column -> (model key, factor model -> column unit).
QUANTITIES: dict[str, tuple[str, float]] = {
    col: (key, factor) for key, (col, factor) in CSV_COLUMNS.items() if col != "eps_axial_pct"
}
#: Robust loss functions rho(s), s = r^2 / c^2 (loss per point c^2 rho(r^2 / c^2)).
ROBUST = ("none", "huber", "soft_l1", "cauchy")
DEFAULT_NOISE_FRACTION = 0.01
_COMPILED: dict = {}  # static key -> compiled residuals-and-Jacobian program
_CACHE_SIZE = 8


#: XLA:CPU options (micromech._compile, shared with the forward programs), measured on
#: the twin (docs/calibration.md): without XLA's newer fusion emitters the program
#: compiles about twice as fast and evaluates as fast; optimisation level 1 compiles
#: faster than the default level and evaluates as fast. ``fast_compile`` (level 0)
#: halves the compile again for evaluations about five times slower: the better trade
#: only for a fit of a dozen evaluations without a persistent compilation cache.
CPU_OPTIONS = _compile_mod.CPU_OPTIONS
CPU_FAST_OPTIONS = _compile_mod.CPU_FAST_OPTIONS


def running_max(x):
    """``jax.lax.cummax`` of a 1-d array as one masked maximum over all pairs.

    The same values; but ``cummax`` lowers to an associative scan whose forward-mode
    derivative made up a third of the compile of the calibration program (twin, 100
    steps: 10.6 s with it, 6.7 s without, trace 3.5 s against 1.7 s); the masked form
    is one fused reduction (n^2 = a few hundred thousand comparisons at most)."""
    n = x.shape[-1]
    lower = np.tril(np.ones((n, n), bool))  # row i holds the entries j <= i
    return jnp.max(jnp.where(lower, x[None, :], -jnp.inf), axis=1)


#: where the path of a scene without an axial_strain_pct reaches its largest axial strain,
#: in its own keys (check_coverage's message)
_LOADING_END = {
    "oedometer": "an oedometer test at stress_end_kpa",
    "isotropic": "an isotropic test at stress_end_kpa",
    "cyclic-triaxial": (
        "a cyclic test is compared along its first quarter cycle, which ends at "
        "q_amplitude_kpa in stress control, at mean_pct + amplitude_pct in strain control"
    ),
}


def interp_weights(x, xp):
    """Where the points ``x`` fall on the sorted ``xp``, for :func:`interp_apply`.

    ``interp_apply(interp_weights(x, xp), fp)`` is ``jnp.interp(x, xp, fp)`` where ``xp``
    rises strictly, with the same guard of zero-length intervals and ``fp[0]`` below the
    start, so that several ``fp`` on one ``xp`` share the search. On a flat run of ``xp``
    (the running maximum of a path that went back: an unloading, the cycles of a cyclic
    test) a point is read where ``xp`` first reached it, and beyond the end where ``xp``
    first reached its last value: the path's first loading, not the state after its
    reversals (``jnp.interp`` reads the end of the run, and beyond the end ``fp[-1]``,
    the end of the path). The search compares all pairs (``method='compare_all'``: a few
    hundred by a few hundred here), which compiles to one fused comparison instead of a
    loop."""
    n = xp.shape[0]
    # (on the real parts: a complex-step derivative, micromech.complex_step, finds the
    # same interval)
    x = jnp.where(real_part(x) > real_part(xp[-1]), xp[-1], x)
    found = jnp.searchsorted(real_part(xp), real_part(x), side="left", method="compare_all")
    i = jnp.clip(found, 1, n - 1)
    dx = xp[i] - xp[i - 1]
    delta = x - xp[i - 1]
    dx0 = jnp.abs(dx) <= np.spacing(np.finfo(xp.dtype).eps)
    t = delta / jnp.where(dx0, 1, dx)
    return i, t, dx0, x < xp[0]


def interp_apply(weights, fp):
    """Values of ``fp`` at the points of :func:`interp_weights`."""
    i, t, dx0, below = weights
    f = jnp.where(dx0, fp[i - 1], fp[i - 1] + t * (fp[i] - fp[i - 1]))
    return jnp.where(below, fp[0], f)


def _compile(lowered, fast: bool):
    """``lowered.compile`` with :data:`CPU_OPTIONS` (``fast``: :data:`CPU_FAST_OPTIONS`)."""
    return _compile_mod.compile_lowered(lowered, CPU_FAST_OPTIONS if fast else CPU_OPTIONS)


def padded_length(n: int) -> int:
    """The length a series of ``n`` readings is padded to in the compiled program: the
    next power of two, at least 8. Calibrations whose series differ only in their
    numbers of readings within one of these (another strain range, another sample's
    data) share one compiled program; the padding costs at most a series' length of
    interpolation, little beside the simulation."""
    return max(8, 1 << (int(n) - 1).bit_length())


@dataclass(frozen=True)
class Series:
    """One compared quantity of one test.

    Parameters
    ----------
    test : int
        Index of the test in the model's spec list.
    quantity : str
        Public column name, e.g. ``'q_kPa'`` (see :data:`QUANTITIES`).
    strain_pct : array (n,)
        Axial strain of the data points (%), strictly monotone (decreasing for
        extension).
    values : array (n,)
        Measured values in the column's unit.
    sigma : float or array (n,), optional
        Noise standard deviation in the column's unit; default 1 % of ``max|values|``.
    weight : float
        Weight of the test (multiplies the squared residuals).
    """

    test: int
    quantity: str
    strain_pct: np.ndarray
    values: np.ndarray
    sigma: np.ndarray | float | None = None
    weight: float = 1.0
    label: str = ""
    scale: float = field(init=False)

    def __post_init__(self):
        where = f"series {self.label or self.test}/{self.quantity}"
        if self.quantity not in QUANTITIES:
            raise ValueError(
                f"{where}: quantity {self.quantity!r} cannot be compared; "
                f"allowed: {', '.join(QUANTITIES)}"
            )
        x = np.asarray(self.strain_pct, float)
        y = np.asarray(self.values, float)
        if x.ndim != 1 or x.shape != y.shape or x.size < 1:
            raise ValueError(
                f"{where}: strain_pct and values must be 1-D of equal length >= 1; "
                f"got shapes {x.shape} and {y.shape}"
            )
        if not (np.all(np.isfinite(x)) and np.all(np.isfinite(y))):
            raise ValueError(f"{where}: strains and values must be finite")
        if x.size > 1:
            d = np.diff(x)
            if not (np.all(d > 0) or np.all(d < 0)):
                raise ValueError(f"{where}: strain_pct must be strictly monotone")
        scale = float(np.max(np.abs(y)))
        if self.sigma is None:
            if scale == 0:
                raise ValueError(
                    f"{where}: all values are 0, so the default noise (1 % of the largest "
                    "magnitude) is 0; give the noise explicitly"
                )
            sigma = np.full(x.shape, DEFAULT_NOISE_FRACTION * scale)
        else:
            sigma = np.broadcast_to(np.asarray(self.sigma, float), x.shape).copy()
            if not np.all(np.isfinite(sigma) & (sigma > 0)):
                raise ValueError(f"{where}: noise must be finite and > 0, got {self.sigma!r}")
        w = self.weight
        number = isinstance(w, (int, float, np.integer, np.floating)) and not isinstance(
            w, (bool, np.bool_)
        )
        if not (number and math.isfinite(w) and w > 0):
            raise ValueError(f"{where}: weight={self.weight!r} must be finite and > 0")
        object.__setattr__(self, "strain_pct", x)
        object.__setattr__(self, "values", y)
        object.__setattr__(self, "sigma", sigma)
        object.__setattr__(self, "scale", scale)

    @property
    def sign(self) -> float:
        """+1 for increasing data strains (compression), -1 for decreasing (extension);
        a single reading by its own sign (a path starts at 0: below it, extension)."""
        x = self.strain_pct
        return -1.0 if (x[-1] < x[0] if x.size > 1 else x[0] < 0) else 1.0

    def __len__(self) -> int:
        return self.strain_pct.size


def robust_rho(s, kind: str):
    """rho(s) and rho'(s) of a robust loss, s = (r / c)^2 >= 0 (numpy or jax arrays)."""
    xp = jnp if isinstance(s, jax.Array) else np
    if kind == "none":
        return s, xp.ones_like(s)
    if kind == "huber":
        big = s > 1.0
        root = xp.sqrt(xp.where(big, s, 1.0))
        return xp.where(big, 2.0 * root - 1.0, s), xp.where(big, 1.0 / root, 1.0)
    if kind == "soft_l1":
        t = xp.sqrt(1.0 + s)
        return 2.0 * (t - 1.0), 1.0 / t
    if kind == "cauchy":
        return xp.log1p(s), 1.0 / (1.0 + s)
    raise ValueError(f"robust={kind!r} is not allowed; allowed: {', '.join(ROBUST)}")


@dataclass
class Evaluation:
    """Residuals, Jacobian and model paths at one point ``z`` (numpy)."""

    z: np.ndarray
    r: np.ndarray  # (m,) raw normalised residuals
    J: np.ndarray  # (m, P) dr/dz
    paths: list[dict]  # per test: model eps_axial_pct and the compared quantities
    status: np.ndarray  # (T,) final status of each test
    loss: float  # 0.5 * sum rho(r^2)
    finite: bool

    def weighted(self, kind: str, scale: float) -> tuple[np.ndarray, np.ndarray]:
        """IRLS form (r~, J~) whose 0.5 |r~|^2 matches the robust loss to first order."""
        if kind == "none":
            return self.r, self.J
        _, drho = robust_rho((self.r / scale) ** 2, kind)
        w = np.sqrt(drho)
        return w * self.r, w[:, None] * self.J


class Objective:
    """Residuals of many series, their Jacobian, and the loss.

    Parameters
    ----------
    model : BatchedModel
        Simulates every test for the fitted parameter values.
    series : list of Series
        What is compared.
    transform : Transform
        Coordinates of the fitted parameters (same names as ``model.names``).
    robust : {'none', 'huber', 'soft_l1', 'cauchy'}
        Loss function.
    robust_scale : float
        Residual (in units of r) beyond which a point counts as an outlier.
    fast_compile : bool
        Compile with the XLA CPU backend's optimisation level 0 (:data:`CPU_FAST_OPTIONS`)
        instead of 1 (:data:`CPU_OPTIONS`): about half the compile time for about five
        times slower evaluations (see docs/calibration.md).
    """

    def __init__(
        self,
        model: BatchedModel,
        series: list[Series],
        transform: Transform,
        *,
        robust: str = "none",
        robust_scale: float = 1.0,
        fast_compile: bool = False,
    ):
        if tuple(transform.names) != tuple(model.names):
            raise ValueError("transform and model must fit the same parameters in order")
        robust_rho(np.zeros(1), robust)  # validates the name
        if not (math.isfinite(robust_scale) and robust_scale > 0):
            raise ValueError(f"robust_scale={robust_scale!r} must be finite and > 0")
        if not series:
            raise ValueError("series is empty: give at least one Series to compare")
        for s in series:
            if not isinstance(s.test, (int, np.integer)) or isinstance(s.test, bool):
                raise ValueError(
                    f"series {s.label!r}: test={s.test!r} is not allowed; it must be the "
                    "integer index of a test in the model's spec list"
                )
            if not 0 <= s.test < len(model.specs):
                raise ValueError(f"series {s.label!r}: test index {s.test} out of range")
        self.model = model
        self.series = list(series)
        self.transform = transform
        self.robust = robust
        self.robust_scale = float(robust_scale)
        self.fast_compile = fast_compile
        self.evaluations = 0
        self.compile_s = 0.0
        self.lower_s = 0.0  # (of compile_s: JAX's trace and lowering; the rest is XLA's)
        self.compile_cpu_s = 0.0
        #: whether the compiled program was loaded from :mod:`calibrate.program_cache`
        self.program_loaded = False
        self._disk_key = None
        self._compiled = None
        self._x64 = True
        # the latest Evaluation of each thread (the same z again is not run again; a
        # profile refits from several threads at once, calibrate.profile)
        self._local = threading.local()
        self._lock = threading.Lock()  # the count, and a compile on first use
        self._offsets = np.cumsum([0] + [len(s) for s in self.series])
        # each series padded to a length of padded_length: the compiled program's
        # residuals, whose real ones are at _keep
        self._padded = [padded_length(len(s)) for s in self.series]
        starts = np.cumsum([0] + self._padded[:-1])
        self._keep = np.concatenate(
            [a + np.arange(len(s)) for a, s in zip(starts, self.series, strict=True)]
        )
        self._quantities = tuple(
            tuple(dict.fromkeys(s.quantity for s in self.series if s.test == t))
            for t in range(len(model.specs))
        )

    @property
    def n_params(self) -> int:
        return len(self.transform.names)

    @property
    def n_residuals(self) -> int:
        return int(self._offsets[-1])

    # ------------------------------------------------------------------ traced
    def arrays(self) -> dict:
        """The data and the model's arrays: the arguments of the compiled program. Each
        series is padded to :func:`padded_length` with its last reading, at a scale of
        0 (its residuals there are 0 and not reported)."""
        dt = self.model.dtype
        series = []
        for s, m in zip(self.series, self._padded, strict=True):
            pad = m - len(s)
            series.append(
                (
                    np.asarray(np.pad(s.sign * s.strain_pct, (0, pad), mode="edge"), dt),
                    np.asarray(np.pad(s.values, (0, pad), mode="edge"), dt),
                    np.asarray(np.pad(math.sqrt(s.weight) / s.sigma, (0, pad)), dt),
                )
            )
        return {"model": self.model.arrays(), "series": series}

    def static_key(self) -> tuple:
        """What the compiled program depends on besides :meth:`arrays`."""
        return (
            self.model.static_key(),
            self.transform,
            tuple(
                (s.test, s.quantity, s.sign, m)
                for s, m in zip(self.series, self._padded, strict=True)
            ),
            self._quantities,
            self.fast_compile,
            jax.default_backend(),
        )

    def residuals(self, z, arrays: dict | None = None, *, unroll: bool = True):
        """(r, (r, status, paths)) at ``z`` (jax-traceable; r is NaN if a test failed).
        ``unroll``: :meth:`BatchedModel.observe`'s (False in the Jacobian program)."""
        r, (_, status, paths) = self._residuals_padded(z, arrays, unroll=unroll)
        r = r[self._keep]
        return r, (r, status, paths)

    def _residuals_padded(self, z, arrays: dict | None = None, *, unroll: bool = True):
        """:meth:`residuals` with each series padded (:meth:`arrays`): what the compiled
        program computes, so that its shapes are the padded lengths' only."""
        arrays = self.arrays() if arrays is None else arrays
        theta = self.transform.to_theta(z)
        # the Jacobian is jax.jacfwd of this: JAX's own forward-mode rules serve it best
        obs = self.model.observe(theta, arrays["model"], adjoint="reverse", unroll=unroll)
        # The series of one test (and loading direction) share the model's strain path:
        # where each data strain falls on it is found once for all of them (one sorted
        # search of their strains together), then each quantity is interpolated there.
        # Units (test, direction) whose paths have the same length are done together,
        # vectorised over the units (each unit's data strains padded to the longest with
        # its last one): a handful of operations per batch instead of per series, so the
        # calibration program has fewer kernels to trace and compile.
        units: dict[tuple, list[int]] = {}
        for j, s in enumerate(self.series):
            o = obs[s.test]
            key, _ = QUANTITIES[s.quantity]
            if key not in o:
                raise ValueError(
                    f"series {s.label or s.test}: the model does not report {s.quantity!r} "
                    "for this scene"
                )
            units.setdefault((s.test, s.sign), []).append(j)
        batches: dict[int, list[tuple]] = {}
        for unit in units:
            batches.setdefault(obs[unit[0]]["eps_axial"].shape[0], []).append(unit)
        parts: list = [None] * len(self.series)
        for batch in batches.values():
            lengths = [sum(self._padded[j] for j in units[u]) for u in batch]
            n_max = max(lengths)
            signs = np.array([sign for _, sign in batch], float)[:, None]
            x = jax.vmap(running_max)(
                signs * 100.0 * jnp.stack([obs[t]["eps_axial"] for t, _ in batch])
            )
            x_data = []
            for u, n in zip(batch, lengths, strict=True):
                xs = [arrays["series"][j][0] for j in units[u]]
                if n < n_max:
                    xs.append(jnp.broadcast_to(xs[-1][-1], (n_max - n,)))
                x_data.append(jnp.concatenate(xs))
            w = jax.vmap(interp_weights)(jnp.stack(x_data), x)
            values = {}
            for q in dict.fromkeys(self.series[j].quantity for u in batch for j in units[u]):
                key, factor = QUANTITIES[q]
                fp = [
                    factor * obs[t][key] if key in obs[t] else jnp.zeros_like(x[0])
                    for t, _ in batch
                ]
                values[q] = jax.vmap(interp_apply)(w, jnp.stack(fp))
            for b, u in enumerate(batch):
                start = 0
                for j in units[u]:
                    s, (_, y_data, scale) = self.series[j], arrays["series"][j]
                    model_at = values[s.quantity][b, start : start + self._padded[j]]
                    start += self._padded[j]
                    parts[j] = scale * (model_at - y_data)
        r = jnp.concatenate(parts)
        status = jnp.stack([o["status"][-1] for o in obs])
        ok = jnp.all(status == 0) & jnp.all(jnp.isfinite(r)) & self.model.ties_in_range(theta)
        r = jnp.where(ok, r, jnp.nan)
        paths = []
        for t, o in enumerate(obs):
            p = {"eps_axial_pct": 100.0 * o["eps_axial"]}
            for q in self._quantities[t]:
                key, factor = QUANTITIES[q]
                p[q] = factor * o[key]
            paths.append(p)
        return r, (r, status, paths)

    # ------------------------------------------------------------------ numeric
    def _check_z(self, z, name: str) -> np.ndarray:
        """``z`` as floats, if it holds one coordinate per fitted parameter (another
        length died in the compiled program's argument check, deep in JAX)."""
        z = np.asarray(z, float)
        if z.shape != (self.n_params,):
            raise ValueError(
                f"{name} has the shape {z.shape}; it must be ({self.n_params},), one "
                f"coordinate for each fitted parameter ({', '.join(self.transform.names)})"
            )
        return z

    def program_kept(self) -> bool:
        """Whether :meth:`compile` will find its program compiled already: in this
        process, or kept on disk by an earlier one (:mod:`micromech.program_cache`; an
        entry that turns out unreadable is compiled after all)."""
        if self._compiled is not None or self.static_key() in _COMPILED:
            return True
        options = CPU_FAST_OPTIONS if self.fast_compile else CPU_OPTIONS
        return program_cache.exists(
            program_cache.key("residuals-and-jacobian", self.static_key(), options)
        )

    def compile(self, z0=None) -> float:
        """Trace and compile residuals + Jacobian once; return the seconds it took.

        Compiled programs are kept for the life of the process, keyed by
        :meth:`static_key`: a second objective of the same shapes (other data, other
        starting values, other fixed parameters) reuses the program.
        """
        if self._compiled is not None:
            return 0.0
        t0 = time.perf_counter()
        c0 = time.process_time()
        key = self.static_key()
        compiled = _COMPILED.get(key)
        disk_key = None
        if compiled is None:  # another process may have compiled it (program_cache)
            options = CPU_FAST_OPTIONS if self.fast_compile else CPU_OPTIONS
            disk_key = program_cache.key("residuals-and-jacobian", key, options)
            compiled = program_cache.load(disk_key)
            self.program_loaded = compiled is not None
            self._disk_key = disk_key
        if compiled is None:
            z0 = jnp.zeros(self.n_params, self.model.dtype) if z0 is None else z0
            self._check_z(z0, "z0")

            # (the program is only ever differentiated: the step's looped program alone)
            def residuals(z, arrays):  # (the name of the program in JAX's log)
                return self._residuals_padded(z, arrays, unroll=False)

            fn = jax.jit(jax.jacfwd(residuals, has_aux=True))
            lowered = fn.lower(jnp.asarray(z0, self.model.dtype), self.arrays())
            self.lower_s = time.perf_counter() - t0
            compiled = program_cache.compile_and_keep(
                disk_key, lambda: _compile(lowered, self.fast_compile)
            )
        if _COMPILED.get(key) is not compiled:
            if len(_COMPILED) >= _CACHE_SIZE:
                _COMPILED.pop(next(iter(_COMPILED)))
            _COMPILED[key] = compiled
        self._compiled = compiled
        # the mode its argument types were fixed in: a thread starts in JAX's default
        # (float32) whatever the one that compiled (calibrate.profile's refits)
        self._x64 = bool(jax.config.jax_enable_x64)
        self._arrays = jax.device_put(self.arrays())
        self.compile_s = time.perf_counter() - t0
        self.compile_cpu_s = time.process_time() - c0
        return self.compile_s

    def evaluate(self, z, *, rerun: bool = False) -> Evaluation:
        """Residuals, exact Jacobian and paths at ``z`` (compiles on first use).

        The same ``z`` as the latest call's gives that call's evaluation again, without
        running the model or counting an evaluation (the command line evaluates the
        start, and the optimiser then starts from it); ``rerun``: run it all the same
        (to time an evaluation)."""
        z = self._check_z(z, "z")
        last = getattr(self._local, "last", None)
        if not rerun and last is not None and np.array_equal(last.z, z):
            return last
        with self._lock:
            if self._compiled is None:
                self.compile(z)
            # (whether it is a kept one, as it was when taken: another thread that
            # compiles it afresh below changes program_loaded)
            compiled, loaded = self._compiled, self.program_loaded
        try:
            with jax.enable_x64(self._x64):
                out = jax.block_until_ready(
                    compiled(jnp.asarray(z, self.model.dtype), self._arrays)
                )
        except jax.errors.JaxRuntimeError:
            if not loaded:
                raise
            # a kept program that loads but does not run (program_cache: one that JAX's
            # persistent cache had served, "Function ... not found"): compiled afresh
            with self._lock:
                if self._compiled is compiled:
                    program_cache.discard(self._disk_key)
                    _COMPILED.pop(self.static_key(), None)
                    self._compiled, self.program_loaded = None, False
                    self.compile(z)
                compiled = self._compiled
            with jax.enable_x64(self._x64):
                out = compiled(jnp.asarray(z, self.model.dtype), self._arrays)
        J, (r, status, paths) = out
        with self._lock:
            self.evaluations += 1
        r = np.asarray(r, float)[self._keep]  # (the padded series' own readings)
        J = np.asarray(J, float)[self._keep]
        finite = bool(np.all(np.isfinite(r)) and np.all(np.isfinite(J)))
        loss = self.loss(r) if finite else math.nan
        paths = [{k: np.asarray(v, float) for k, v in p.items()} for p in paths]
        # (a copy of z: the caller's array may change after the call)
        last = Evaluation(z.copy(), r, J, paths, np.asarray(status), loss, finite)
        self._local.last = last
        return last

    def failure(self, ev: Evaluation) -> str:
        """Why an evaluation is not finite, in words (empty if it is)."""
        if ev.finite:
            return ""
        from micromech.integrator import STATUS_TEXT

        bad = [(self.model.specs[i].name, int(c)) for i, c in enumerate(ev.status) if c != 0]
        ties = self.model.ties_outside(self.transform.to_theta(np.asarray(ev.z, float)))
        if ties:  # (its simulation ran, the point is refused all the same)
            return "; ".join(ties)
        if not bad:
            return "non-finite model output"
        codes = sorted({c for _, c in bad})
        return (
            f"simulation stopped early in {', '.join(n for n, _ in bad)} ("
            + "; ".join(f"status {c}: {STATUS_TEXT.get(c, '?')}" for c in codes)
            + ")"
        )

    def loss(self, r) -> float:
        """0.5 * sum c^2 rho(r^2 / c^2) (0.5 |r|^2 for least squares)."""
        c2 = self.robust_scale**2
        rho, _ = robust_rho(np.asarray(r, float) ** 2 / c2, self.robust)
        return 0.5 * c2 * float(np.sum(rho))

    def split(self, r) -> list[np.ndarray]:
        """The residual vector cut into one array per series."""
        r = np.asarray(r)
        return [r[a:b] for a, b in zip(self._offsets[:-1], self._offsets[1:], strict=True)]

    def check_coverage(self, ev: Evaluation) -> None:
        """Raise ValueError if a series' strains reach beyond its test's model path, or
        lie wholly before its start (read at the simulation's initial state)."""
        for s in self.series:
            x = s.sign * ev.paths[s.test]["eps_axial_pct"]
            far = float(np.max(s.sign * s.strain_pct))
            name = s.label or s.test
            if far > float(np.max(x)) * (1 + 1e-9) + 1e-12:
                scene = self.model.specs[s.test].scene.name
                if "axial_strain_pct" in inspect.signature(SCENES[scene]).parameters:
                    how = "raise axial_strain_pct or drop the data beyond it"
                else:  # (an oedometer or isotropic test ends at its stress, not a strain)
                    how = (
                        f"scene {scene!r} takes no axial_strain_pct: its path ends where its "
                        f"loading does ({_LOADING_END.get(scene, 'its last segment')}), and "
                        "the model deforms less than the data by then at these parameter "
                        "values: start from softer ones, load further, or drop the data "
                        "beyond it (strain_range_pct)"
                    )
                raise ValueError(
                    f"test {name}: data reach axial strain {s.sign * far:g} % "
                    f"but the simulation stops at {s.sign * float(np.max(x)):g} %; {how}"
                )
            if far < float(x[0]) - 1e-12:  # (an unloading branch: strains of the loading)
                way = "decreases" if s.sign < 0 else "increases"
                side = "extension, at strains below" if s.sign < 0 else "compression, above"
                lo, hi = float(s.strain_pct[0]), float(s.strain_pct[-1])
                raise ValueError(
                    f"test {name}: the data's axial strain {way} ({lo:g} to {hi:g} %), so "
                    f"they are read as {side} the simulated path's start "
                    f"({s.sign * float(x[0]):g} %); none lies there, and every reading would "
                    "be compared with the initial state. The model is read at the data's "
                    "axial strains: a branch that goes back over strains reached before (an "
                    "unloading) cannot be compared; give the loading branch, or data whose "
                    "strain moves away from 0 the way the test loads"
                )

    def metrics(self, r) -> list[dict]:
        """Per series: points, RMS misfit in the data unit and in % of max|data|."""
        out = []
        for s, part in zip(self.series, self.split(r), strict=True):
            diff = part * s.sigma / math.sqrt(s.weight)
            rms = float(np.sqrt(np.mean(diff**2)))
            out.append(
                {
                    "test": s.test,
                    "quantity": s.quantity,
                    "points": len(s),
                    "rms": rms,
                    "rms_pct_of_max": 100.0 * rms / s.scale if s.scale > 0 else None,
                    "bias": float(np.mean(diff)),
                }
            )
        return out
