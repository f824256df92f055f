"""How far the calibration's model is from the converged one, at the optimum.

A calibration simulates its tests at settings chosen for speed (by default the cheapest
orientation rule and 200 steps: docs/calibration.md), coarser than those
:func:`micromech.simulate` uses by default, which keep every scene within 0.5 % of its
converged path (docs/performance.md). The standard errors of a fit cover the scatter of
the data, not this error of the model. So :func:`check` simulates the best parameters
again at the default settings (the finer of the two, test by test) and reports:

- ``rms_difference``: the RMS change of the weighted residuals (each series in units of
  its noise), and ``ratio``, that over the residuals' standard deviation;
- ``shift`` and ``shift_std``: where the fit at the finer settings would move each
  parameter, estimated by one Gauss-Newton step from the optimum with the calibration's
  Jacobian, as a relative change and in standard errors (None for a parameter the data
  do not identify). A shift of a standard error or more means the settings, not the
  data, limit the result: calibrate at finer settings (``options.rule``, the tests'
  ``steps``).

It costs one compile of the residuals at the finer settings and one evaluation.
:func:`prepare` starts that compile in a background thread while the fit runs (the
command line starts it once the fit's own program is compiled), so that the check at
the end waits only for what is left of it.
"""

from __future__ import annotations

import copy
import dataclasses
import threading

import jax
import numpy as np

from micromech import program_cache
from micromech._compile import CPU_OPTIONS, compile_lowered
from micromech.orientations import get_rule
from micromech.scenes import SCENES
from micromech.simulate import config_for, default_rule, resolve_steps

from .uncertainty import singular_directions

#: a shift beyond this many standard errors is reported as the settings limiting the fit
SHIFT_LIMIT = 1.0
#: compiled reference residuals by the reference objective's static key (a calibration
#: run again in the same process, with other data or starting values, reuses them)
_COMPILED: dict = {}
_CACHE_SIZE = 4


def reference_settings(cfg, bonded: bool) -> tuple[dict[str, int], str, dict[str, int], str]:
    """(steps by test, rule) of the calibration and of its reference: per test the finer
    of the calibration's steps and micromech.simulate's default for its scene and
    material, and the finest of the tests' rules."""
    mat = cfg.material()
    steps, ref_steps, rules, ref_rules = {}, {}, [], []
    for t in cfg.tests:
        scene = t.build_scene()
        default = SCENES[t.scene](**t.scene_args)  # (built with its default steps)
        ref_rules.append(default_rule(default, bonded))
        default = resolve_steps(default, config_for(default, mat, bonded=bonded))
        steps[t.name] = scene.steps
        ref_steps[t.name] = max(scene.steps, default.steps)
        rules.append(cfg.options["rule"] or default_rule(scene, cheap=True))
    size = lambda name: len(np.asarray(get_rule(name).weights))  # noqa: E731
    rule = max(rules, key=size)
    ref_rule = max([rule, *ref_rules], key=size)
    return steps, rule, ref_steps, ref_rule


def reference_problem(cfg, problem, doc: dict):
    """The calibration problem of ``cfg`` at its reference settings, started at the fit
    ``doc`` (its ``z0`` is the fit's point)."""
    _, _, ref_steps, ref_rule = reference_settings(cfg, problem.objective.model.bonded)
    return _problem_at(cfg, ref_steps, ref_rule, doc)


def _problem_at(cfg, steps: dict[str, int], rule: str, doc: dict):
    from .cli import build_problem

    ref = copy.copy(cfg)
    ref.tests = [dataclasses.replace(t, steps=steps[t.name]) for t in cfg.tests]
    ref.options = {**cfg.options, "rule": rule}
    return build_problem(ref, start=dict(doc["values"]))


def _unchecked(cfg, steps, rule, ref_steps, ref_rule) -> str | None:
    """Why the check does not run (None: it runs)."""
    if len({t.build_scene().axisymmetric for t in cfg.tests}) > 1:
        return (
            "not checked: the tests mix axisymmetric and 3D scenes, and the check runs "
            "one rule for all"
        )
    if ref_steps == steps and get_rule(ref_rule).name == get_rule(rule).name:
        return "not checked: the calibration runs at micromech.simulate's default settings or finer"
    return None


class Prepared:
    """The reference residuals of a calibration, compiled in a background thread
    (:func:`prepare`); :meth:`get` waits for them."""

    def __init__(self, cfg, problem):
        obj = problem.objective
        self.settings = reference_settings(cfg, obj.model.bonded)
        _, _, ref_steps, ref_rule = self.settings
        self.skip = _unchecked(cfg, *self.settings)
        self._value = self._error = None
        self._thread = None
        if self.skip is None:
            z = np.asarray(problem.z0, obj.model.dtype)
            x64 = bool(jax.config.jax_enable_x64)  # (a thread starts with the default)
            self._thread = threading.Thread(
                target=self._compile,
                args=(cfg, ref_steps, ref_rule, z, x64),
                name="micromech-discretisation-check",
                # not a daemon: the interpreter's shutdown waits for it (a daemon thread
                # stopped there inside XLA aborts the process, 'FATAL: exception not
                # rethrown', exit 134, after the error the process was leaving with); the
                # command line's Ctrl-C leaves by os._exit, which does not wait
                daemon=False,
            )
            self._thread.start()

    def _compile(self, cfg, ref_steps, ref_rule, z, x64):
        try:
            with jax.enable_x64(x64):
                ref_obj = _problem_at(cfg, ref_steps, ref_rule, {"values": {}}).objective
                arrays = ref_obj.arrays()
                # (micromech's XLA options; the step's looped program: evaluated once, so
                # its compile is what counts, and it compiles faster than the unrolled
                # one, for the same value to round-off: docs/performance.md, "One run
                # per process")
                key = ref_obj.static_key()
                compiled = _COMPILED.get(key)
                if compiled is None:  # (or from an earlier process: program_cache)
                    disk_key = program_cache.key("reference-residuals", key, CPU_OPTIONS)
                    compiled = program_cache.load(disk_key)
                    if compiled is None:
                        fn = jax.jit(
                            lambda z, arrays: ref_obj.residuals(z, arrays, unroll=False)[0]
                        )
                        lowered = fn.lower(z, arrays)
                        compiled = program_cache.compile_and_keep(
                            disk_key, lambda: compile_lowered(lowered)
                        )
                    if len(_COMPILED) >= _CACHE_SIZE:
                        _COMPILED.pop(next(iter(_COMPILED)))
                    _COMPILED[key] = compiled
                self._value = (compiled, arrays)
        except Exception as exc:  # said by the check, which the caller reports
            self._error = exc

    def wait(self) -> None:
        """Wait for the background compile to end, whatever its outcome (a process
        should not exit while XLA compiles in one of its threads)."""
        if self._thread is not None:
            self._thread.join()

    def get(self):
        """(compiled residuals ``(z, arrays) -> r``, their arrays), once compiled."""
        self.wait()
        if self._error is not None:
            raise self._error
        return self._value


def _settings_step(J, change, s: float, unidentifiable: float):
    """The Gauss-Newton step ``-J^+ change`` of the residuals' ``change`` at the finer
    settings, in the directions the data determine: those of standard deviation ``s / S``
    below ``unidentifiable`` (the directions :func:`calibrate.uncertainty.analyse` keeps).

    The change is the reference's residuals less the fit's own, so the step is what the
    settings move, not what is left of the fit's convergence. Both were in the step
    before session 32 (``lstsq(J, -r_ref)``, cut only at 1e-6 of the largest singular
    value): along an unidentified direction (the twin's delta_b at 2e-4 of it) the fit's
    own gradient, which its tolerances leave, became a large step, and a parameter with a
    share of that direction moved with it: at two optima 0.0013 apart in loss, fad0_n
    moved +0.1 and +3.9 standard errors (a first-use audit)."""
    change = np.asarray(change, float)
    # (no residual variance: every direction above round-off, as s = 0 makes them)
    U, S, Vt, dir_std = singular_directions(J, s if np.isfinite(s) else 0.0)
    keep = dir_std < unidentifiable
    coef = (U[: change.size, keep].T @ -change) / S[keep]
    return Vt[keep].T @ coef


def prepare(cfg, problem) -> Prepared:
    """Start compiling the check's reference residuals in a background thread (nothing
    is started where the check would not run); give the result to :func:`check`."""
    return Prepared(cfg, problem)


def check(cfg, problem, best, doc: dict, prepared: Prepared | None = None) -> dict:
    """The model error of the fit ``best`` (an Evaluation of ``problem``) with result
    ``doc`` (see the module docstring). Call it with 64-bit floats enabled.
    ``prepared``: the reference residuals from :func:`prepare` (else compiled here)."""
    obj = problem.objective
    prepared = Prepared(cfg, problem) if prepared is None else prepared
    steps, rule, ref_steps, ref_rule = prepared.settings
    out = {
        "calibration": {"steps": steps, "rule": rule},
        "reference": {"steps": ref_steps, "rule": ref_rule},
    }
    if prepared.skip is not None:
        out["checked"] = False
        out["summary"] = prepared.skip
        return out
    fn, arrays = prepared.get()
    r_ref = np.asarray(fn(np.asarray(best.z, obj.model.dtype), arrays), float)
    out["checked"] = True
    if not np.all(np.isfinite(r_ref)):
        out["summary"] = "the simulation at the reference settings stopped early"
        out["finite"] = False
        return out
    kind, scale = obj.robust, obj.robust_scale
    r, J = best.weighted(kind, scale)
    w = np.ones_like(r) if kind == "none" else r / np.where(best.r != 0, best.r, 1.0)
    r_ref_w = w * r_ref
    s = float(np.sqrt(doc["residual_variance"])) if doc["residual_variance"] else float("nan")
    diff = float(np.sqrt(np.mean((r_ref_w - r) ** 2)))
    dz = _settings_step(J, r_ref_w - r, s, cfg.options["unidentifiable_std"])
    names = list(problem.transform.names)
    theta = np.asarray(problem.transform.to_theta(best.z), float)
    theta_ref = np.asarray(problem.transform.to_theta(np.asarray(best.z) + dz), float)
    shift, shift_std = {}, {}
    for i, n in enumerate(names):
        known = doc["status"][n] != "unidentifiable" and doc["std_z"][n]
        shift[n] = float(theta_ref[i] / theta[i] - 1.0) if known and theta[i] != 0 else None
        shift_std[n] = float(dz[i] / doc["std_z"][n]) if known else None
    out.update(
        finite=True,
        rms_difference=diff,
        ratio=diff / s if s > 0 else None,
        loss_reference=float(0.5 * np.sum(r_ref_w**2)),
        shift=shift,
        shift_std=shift_std,
    )
    big = {n: v for n, v in shift_std.items() if v is not None and abs(v) >= SHIFT_LIMIT}
    settings = f"{'/'.join(str(v) for v in dict.fromkeys(ref_steps.values()))} steps, {ref_rule}"
    own = f"{'/'.join(str(v) for v in dict.fromkeys(steps.values()))} steps, {rule}"
    head = (
        f"at {settings} (micromech.simulate's defaults) the fitted paths differ from the "
        f"calibration's ({own}) by {diff:.3g} noise units RMS"
        + (f", {diff / s:.2f} of the residuals' scatter" if s > 0 else "")
    )
    if big:
        moves = ", ".join(f"{n} by {v:+.1f}" for n, v in big.items())
        out["summary"] = (
            f"{head}; a fit there would move {moves} standard errors, which the standard "
            "errors do not include: calibrate at finer settings (options.rule, the tests' "
            "steps)"
        )
    else:
        largest = max((abs(v) for v in shift_std.values() if v is not None), default=0.0)
        out["summary"] = (
            f"{head}; a fit there would move no parameter by more than {largest:.2f} "
            "standard errors"
        )
    out["limits_fit"] = bool(big)
    return out
