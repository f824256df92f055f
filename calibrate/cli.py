"""Run a calibration from a TOML file: ``micromech calibrate CONFIG.toml --out result.json``.

:func:`run` is what the command line calls. It reads and validates the configuration
(:mod:`calibrate.config`), builds the objective (tests with the same shape share one
compiled, vectorised simulation), fits in float64, and writes the result
(:mod:`calibrate.result`) atomically to ``out``: after every improving iteration as a
checkpoint, and at the end. On Ctrl-C (KeyboardInterrupt) or an error during the fit the
best result so far is written (``converged`` false, ``message`` saying why) before the
exception propagates, so the file on disk is always a whole, usable result.
"""

from __future__ import annotations

import math
import os
import time
import warnings
from collections.abc import Callable
from dataclasses import dataclass
from pathlib import Path

import jax
import numpy as np

from micromech import program_cache
from micromech._checks import is_number
from micromech.params import to_public
from micromech.program_cache import (  # (the command line's cache, shared with simulate)
    CACHE_ENV,  # noqa: F401
    PROGRAMS,  # noqa: F401
    compile_cache_dir,
    enable_compile_cache,
)
from micromech.simulate import DEFAULT_AXISYM_RULE

from . import _threads, discretisation
from .config import CalibrationConfig, ConfigError, load_config, refuse_input_as_out
from .model import BatchedModel, TestSpec
from .objective import Objective, Series
from .optimise import OptimiseOptions, Tracker, optimise, stationary
from .profile import THRESHOLD as PROFILE_THRESHOLD
from .profile import profile, rebase
from .result import _clean, build_result, parameter_table, read_json, write_json
from .transforms import Transform
from .uncertainty import analyse

__all__ = [
    "Problem",
    "build_problem",
    "compile_cache_dir",
    "enable_compile_cache",
    "evaluate_result",
    "run",
    "run_config",
]


@dataclass
class Problem:
    """Everything a calibration needs, built from a configuration."""

    config: CalibrationConfig
    objective: Objective
    transform: Transform
    z0: np.ndarray
    start: dict[str, float]


def build_problem(cfg: CalibrationConfig, *, start: dict | None = None) -> Problem:
    """Objective, coordinates and start point of a configuration.

    Call it (and evaluate the objective) with 64-bit floats enabled, e.g. inside
    ``with jax.enable_x64(True):``; :func:`run` does.
    """
    mat = cfg.material()
    pub = to_public(mat)
    if start:
        pub.update(start)
    values = {n: pub[n] for n in cfg.fit}
    specs = [TestSpec(t.name, t.build_scene(), t.e0) for t in cfg.tests]
    needs_g = any("G_MPa" in t.columns for t in cfg.tests)
    model = BatchedModel(
        specs,
        mat,
        cfg.fit,
        rule=cfg.options["rule"],
        scheme=cfg.options["scheme"],
        bender=needs_g,
        ties=cfg.ties,
    )
    # each compared column at the strains where it was read (a reading not taken, NaN,
    # is left out: bender G at a few strains of a test whose stresses are read at many)
    readings = [
        (i, t, col, *t.data.readings(col)) for i, t in enumerate(cfg.tests) for col in t.columns
    ]
    n_mean = np.mean([len(x) for *_, x, _ in readings])
    balance = cfg.options["balance"] == "points"
    series = [
        Series(
            i,
            col,
            x,
            y,
            sigma=t.noise.get(col),
            weight=t.weight * (n_mean / len(x) if balance else 1.0),
            label=t.name,
        )
        for i, t, col, x, y in readings
    ]
    tr = Transform.for_names(cfg.fit, cfg.bounds)
    obj = Objective(
        model,
        series,
        tr,
        robust=cfg.options["robust"],
        robust_scale=cfg.options["robust_scale"],
        fast_compile=cfg.options["fast_compile"],
    )
    return Problem(cfg, obj, tr, tr.to_z([values[n] for n in cfg.fit]), values)


def evaluate_result(problem: Problem, doc: dict):
    """The objective of ``problem`` evaluated at the fitted values of the result ``doc``
    (what :func:`run` returns, or its JSON read back with
    :func:`calibrate.result.read_json`): an :class:`~calibrate.objective.Evaluation`
    with the loss, the residuals and, in ``paths``, each test's simulated path, for
    :func:`calibrate.plots.fit_tests`. The result must fit the problem's parameters.
    Call it with 64-bit floats enabled, as :func:`build_problem`."""
    names = list(problem.transform.names)
    fitted = list(doc.get("fitted", [])) if isinstance(doc, dict) else None
    if fitted != names:
        raise ValueError(
            f"the result fits {fitted}, the configuration {names}: evaluate a result of "
            "this configuration's fit"
        )
    z = problem.transform.to_z([doc["values"][n] for n in names])
    return problem.objective.evaluate(z)


def _from_result(path: str | os.PathLike, out: Path) -> str:
    """``path`` as the result at ``out`` records it: relative to the result's folder (a
    result moves with its data and configuration), absolute only where no relative path
    exists (another drive on Windows)."""
    path = Path(path).resolve()
    try:
        return os.path.relpath(path, out.resolve().parent)
    except ValueError:  # another drive on Windows
        return str(path)


def _extra(problem: Problem, config_path: Path, out: Path, method: str) -> dict:
    cfg = problem.config
    tests = []
    for t in cfg.tests:
        data = _from_result(t.data_path, out)
        tests.append(
            {
                "scene": t.scene,
                "scene_args": t.scene_args,
                "e0": t.e0,
                "steps": t.steps,
                "weight": t.weight,
                "columns": t.columns,
                "noise": t.noise,
                "data": data,
                "strain_range_pct": t.strain_range_pct,
            }
        )
    o = cfg.options
    return {
        "tests": tests,
        "start": problem.start,
        "optimiser": method,
        "settings": {
            "rule": o["rule"] or f"default ({DEFAULT_AXISYM_RULE} for axisymmetric scenes)",
            "scheme": o["scheme"],
            "material_preset": cfg.material_preset,
            "material_values": cfg.material_values,
            "grout_preset": cfg.grout_preset,
            "grout_values": cfg.grout_values,
            "bounds": cfg.bounds,
            "ties": cfg.ties,
            "balance": o["balance"],
            "robust": o["robust"],
            "robust_scale": o["robust_scale"],
        },
        "config": _from_result(config_path, out),
    }


def _resume_point(
    out_path: Path, fit: list[str], bounds: dict, say
) -> tuple[dict | None, dict | None]:
    """(start values, description) from the result or checkpoint at ``out_path``.

    The file holds the best point of the earlier run (it is rewritten after every
    improvement and on Ctrl-C), so resuming restarts from its best. A missing file means
    a fresh start (said in a progress line); a file that is not a calibration result, or
    the result of a fit of other parameters, which a fresh start would write over, is
    refused."""
    if not out_path.exists():
        say(f"not resuming: {out_path} does not exist yet; starting from the configuration")
        return None, None
    try:
        old = read_json(out_path)
        fitted, params = old["fitted"], old["params"]
        if not isinstance(fitted, list) or not all(isinstance(n, str) for n in fitted):
            # ("k_p0", a hand edit, was a result of other names: a fresh start over it)
            raise TypeError(f"fitted = {fitted!r} is not a list of parameter names")
        values = {n: float(params[n]) for n in fit} if fitted == fit else None
        for n in fit if values is not None else ():  # (float() takes true, "5e3")
            if not is_number(params[n]):
                raise TypeError(f"params.{n} = {params[n]!r} is not a number")
    except (ValueError, KeyError, TypeError) as exc:
        raise ConfigError(
            f"--resume: {out_path} is not a calibration result ({type(exc).__name__}: {exc}); "
            "remove it or write the result elsewhere"
        ) from None
    if values is None:
        # (a fresh start would write its checkpoints over another fit's result: a
        # mistyped --out lost a finished calibration without a word under --quiet)
        raise ConfigError(
            f"--resume: {out_path} is the result of a fit of {fitted}, not of this "
            f"configuration's {fit}; a fit from the configuration would write over it: "
            "give another --out, or remove the file (or leave out --resume) to replace it"
        )
    try:  # (a start the fit cannot take: out of range or of the [bounds], or not finite)
        Transform.for_names(fit, bounds).to_z([values[n] for n in fit])
    except ValueError as exc:
        raise ConfigError(
            f"--resume: {out_path} cannot start this fit: {exc} (the [bounds] of the "
            "configuration, or the parameter's range); remove it or write the result elsewhere"
        ) from None
    say(
        f"resuming from {out_path}: loss {old.get('loss')}, {old.get('iterations')} iterations "
        f"({old.get('message', '')})"
    )
    info = {k: old.get(k) for k in ("loss", "iterations", "evaluations", "message", "converged")}
    # (its tests and settings, for :func:`_resumed_elsewhere`; not kept in the result)
    info["_written_for"] = {k: old.get(k) for k in _SAME_RUN}
    return values, {"file": out_path.name, **info}  # (itself, from its own folder)


#: what a result records of the run that wrote it and a resumed run should have too
_SAME_RUN = ("tests", "settings")


def _resumed_elsewhere(resumed: dict, extra: dict) -> list[str]:
    """Which of :data:`_SAME_RUN` the result resumed from has other than this run (its
    values are a start for any run that fits the same names; its loss is its own)."""
    then = resumed.pop("_written_for")
    tests, now = then.get("tests"), extra["tests"]
    if isinstance(tests, list) and len(tests) == len(now):  # (a result adds each's misfits)
        pairs = zip(tests, now, strict=True)
        tests = [{k: t.get(k) for k in n} if isinstance(t, dict) else t for t, n in pairs]
    then = {**then, "tests": tests}
    return [k for k in _SAME_RUN if _clean(then.get(k)) != _clean(extra[k])]


def _profiles(obj, best, cfg, say, tracker) -> list[dict]:
    """Profiles of the parameters the linearised analysis finds unidentifiable."""
    o = cfg.options
    r, J = best.weighted(obj.robust, obj.robust_scale)
    unc = analyse(
        J, r, obj.transform, best.z, weak=o["weak_std"], unidentifiable=o["unidentifiable_std"]
    )
    out = []
    for i, name in enumerate(cfg.fit):
        if unc["status"][name] != "unidentifiable":
            continue
        say(
            f"profiling {name} (unidentifiable at the optimum): refitting the others with "
            f"{name} moved by factors of e**{o['profile_step']:g}; each point's rise in "
            f"loss is in units of s^2, the residual variance, and a point above "
            f"{PROFILE_THRESHOLD:g} s^2 is excluded (95 %)"
        )
        out.append(
            profile(
                obj,
                best,
                i,
                unc["residual_variance"],
                step=o["profile_step"],
                max_steps=o["profile_steps"],
                tracker=tracker,
                progress=say,
                workers=workers(o["workers"]),  # (the same profile whatever the number)
            )
        )
    return out


#: the most refits (or starts) run at once by default: a profile's two sides, and each
#: point's two warm starts
MAX_WORKERS = 4


def workers(given: int | None) -> int:
    """The refits of a profile, or starts of a multistart, run at once: ``given``, or
    the cores this process may use (within a container's CPU limit:
    :func:`calibrate._threads.cores`), up to :data:`MAX_WORKERS` (each refit's program
    runs on about one core: docs/calibration.md, "Profiles on several cores")."""
    if given is not None:
        return given
    return max(1, min(MAX_WORKERS, _threads.cores()))


#: rounds of profiles at most: each one after the first starts from the lower loss the
#: one before found (and the result moves there)
PROFILE_ROUNDS = 4


def _profile_rounds(obj, best, message, cfg, say, tracker, stol):
    """The profiles of the fit's end point ``best``, and again from each lower loss a
    profile finds, up to :data:`PROFILE_ROUNDS` rounds; ``(best, message, profiles,
    moved)``: the result's point (the lowest loss found), its message, the profiles
    judged against it, and why it is not an optimum (None where it is).

    Until session 23 a second lower loss ended the rounds: the result moved there with
    only the profiles of the other basin, every point of them excluded against it, so
    its profile bounds were the nearest of those points and the others' errors were
    not widened by them (benchmarks/uncertainty_coverage.py, the twin at 100 steps: 3
    of 30 noise draws; one ended at a loss of 477.9 with eta_b 8 standard errors from
    the truth, where the third round finds 423.0 and 0.96)."""
    profiles = _profiles(obj, best, cfg, say, tracker)
    moved = None
    rounds = 1
    while tracker.best.loss < best.loss * (1.0 - 1e-9):
        best = tracker.best
        if rounds == 1:
            message += "; a profile found a lower loss and the result moved there"
            moved = (
                "a profile found a lower loss than the optimiser's end point: the "
                "result is that profile point (a refit with one parameter held), "
                "and a Gauss-Newton step from it would still move the others by "
                f"more than {math.sqrt(2.0 * stol):.2g} standard errors"
            )
        if rounds == PROFILE_ROUNDS:
            say(
                f"a profile found a lower loss ({best.loss:.6e}) after {rounds} rounds of "
                "profiles: the result moves there, its profiles are those of the rounds "
                "before, judged against it"
            )
            break
        say(
            f"a profile found a lower loss ({best.loss:.6e}): profiling again "
            "from there, and judging every profile point against it"
        )
        profiles = [*profiles, *_profiles(obj, best, cfg, say, tracker)]
        rounds += 1
    if rounds > 1:  # every round's points merged by parameter, judged against the end point
        r, J = best.weighted(obj.robust, obj.robust_scale)
        s2 = analyse(J, r, obj.transform, best.z)["residual_variance"]
        profiles = rebase(profiles, best.loss, s2)
        held = [cfg.fit.index(p["name"]) for p in profiles]
        if stationary(obj, best, stol, held):
            moved = None  # as converged in the others as the fit's end point
    return best, message, profiles, moved


def _python_warning(text: str) -> None:
    """A data warning for a caller without progress output: a UserWarning."""
    warnings.warn(text, UserWarning, stacklevel=4)


def run(
    config_path: str,
    out: str,
    plots: str | None = None,
    max_iter: int | None = None,
    progress: Callable[[str], None] | None = print,
    *,
    resume: bool = False,
    warn: Callable[[str], None] | None = None,
) -> dict:
    """Calibrate as ``config_path`` says and write the result to ``out``.

    Parameters
    ----------
    config_path : str
        The TOML configuration (see :mod:`calibrate.config`).
    out : str
        Result JSON path (written atomically; also the checkpoint).
    plots : str, optional
        Directory for figures (fit per test, correlation, singular values).
    max_iter : int, optional
        Overrides ``options.max_iter``.
    progress : callable, optional
        Receives progress lines (default ``print``); None for silence.
    resume : bool
        Start from the parameters in ``out`` (the best point of an earlier, possibly
        interrupted run: checkpoints are written there) if it exists and fits the same
        names; the result then records ``resumed_from``.
    warn : callable, optional
        Receives each warning about the data (units that look wrong,
        ``CalibrationConfig.warnings``), before the run; default: ``progress``, as a line
        ``warning: ...``, or a ``UserWarning`` where ``progress`` is None. ``micromech
        calibrate`` sends them to stderr, even with ``--quiet``.

    Returns
    -------
    dict
        The result document (as written to ``out``).

    Raises
    ------
    ConfigError
        If the configuration is invalid (nothing is written).
    ValueError
        If the starting point cannot be simulated.
    KeyboardInterrupt
        Re-raised after the best result so far has been written.
    """
    cfg = load_config(config_path)
    return run_config(cfg, out, plots, max_iter, progress, resume=resume, warn=warn)


def run_config(
    cfg: CalibrationConfig,
    out: str,
    plots: str | None = None,
    max_iter: int | None = None,
    progress: Callable[[str], None] | None = print,
    *,
    resume: bool = False,
    warn: Callable[[str], None] | None = None,
) -> dict:
    """:func:`run` on an already loaded (and possibly edited) configuration."""
    t0 = time.perf_counter()
    c0 = time.process_time()
    config_path = cfg.path
    out_path = Path(out)
    refuse_input_as_out(cfg, out_path)
    say = progress or (lambda line: None)
    if warn is None:  # the progress line, or (no progress either) a Python warning
        warn = (lambda text: say(f"warning: {text}")) if progress else _python_warning
    for line in cfg.warnings:  # units that look wrong (config._check_units)
        warn(line)
    if max_iter is not None:
        if not isinstance(max_iter, int) or isinstance(max_iter, bool) or max_iter < 1:
            raise ConfigError(f"max_iter={max_iter!r} is not allowed; it must be an integer >= 1")
        cfg.options["max_iter"] = max_iter
    o = cfg.options
    options = OptimiseOptions(
        o["optimiser"],
        o["max_iter"],
        o["ftol"],
        o["xtol"],
        o["gtol"],
        o["max_step"],
        o["learning_rate"],
        o["multistart"],
        o["spread"],
        o["seed"],
        stol=o["stol"],
    )
    start, resumed = None, None
    if resume:
        start, resumed = _resume_point(out_path, cfg.fit, cfg.bounds, say)
    with jax.enable_x64(True):
        problem = build_problem(cfg, start=start)
        obj = problem.objective
        extra = _extra(problem, config_path, out_path, options.method)
        n_groups = obj.model.n_compiled_groups()
        verb = "loading the kept" if obj.program_kept() else "compiling"
        say(
            f"{verb} residuals and Jacobian: {len(cfg.tests)} tests in {n_groups} "
            f"vectorised simulation(s), {obj.n_residuals} residuals, {obj.n_params} parameters"
        )
        first = obj.evaluate(problem.z0)
        if obj.program_loaded:
            where = program_cache.directory()
            say(f"loaded the compiled program in {obj.compile_s:.1f} s (from {where})")
        else:
            say(f"compiled in {obj.compile_s:.1f} s")
        if not first.finite:
            failed = [problem.config.tests[i].name for i, s in enumerate(first.status) if s != 0]
            why = f"simulation stopped early in {', '.join(failed)}" if failed else "NaN"
            raise ValueError(
                f"the starting point cannot be simulated ({why}); change the "
                "starting values in the configuration"
            )
        obj.check_coverage(first)
        # the model-error check's program compiles in the background while the fit runs
        prepared = None
        if o["discretisation_check"]:
            try:
                prepared = discretisation.prepare(cfg, problem)
            except Exception:  # (the check at the end then says why)
                prepared = None
        extra["start_loss"] = first.loss
        extra["workers"] = workers(o["workers"])  # (refits, starts at once)
        if resumed is not None:
            differ = _resumed_elsewhere(resumed, extra)
            if differ:
                say(
                    f"note: {out_path.name} was written by a run of another configuration "
                    f"(its {' and '.join(differ)} differ from this one's): its values are "
                    f"this fit's start, and its loss {resumed['loss']} is that run's"
                )
                resumed["configuration_differed"] = differ
            extra["resumed_from"] = resumed
        state = {"it": 0}

        def document(
            ev, converged, message, iterations, profiles=None, not_at_optimum=None, losses=()
        ):
            return build_result(
                obj,
                ev,
                converged=converged,
                message=message,
                iterations=iterations,
                evaluations=obj.evaluations,
                wall_s=time.perf_counter() - t0,
                extra={**extra, "cpu_s": time.process_time() - c0},
                weak=o["weak_std"],
                unidentifiable=o["unidentifiable_std"],
                profiles=profiles,
                not_at_optimum=not_at_optimum,
                start_losses=losses,
            )

        def checkpoint(ev, iteration, start_index):
            state["it"] = iteration
            write_json(
                out_path,
                document(
                    ev,
                    False,
                    f"checkpoint: best so far (start {start_index}, iteration "
                    f"{iteration}); the fit is still running or was stopped",
                    iteration,
                    not_at_optimum="a checkpoint, written during the fit: its best point so far",
                ),
            )

        tracker = Tracker(on_improve=checkpoint)
        tracker.offer(first, 0, 0)
        profiles: list[dict] = []
        moved = None
        try:
            res = optimise(
                obj, problem.z0, options, progress=say, tracker=tracker, workers=extra["workers"]
            )
            best, message = res.best, res.message
            if o["profile"]:
                best, message, profiles, moved = _profile_rounds(
                    obj, best, message, cfg, say, tracker, options.stol
                )
        except KeyboardInterrupt:
            write_json(
                out_path,
                document(
                    tracker.best,
                    False,
                    "interrupted (KeyboardInterrupt): best result so far",
                    tracker.iterations,
                    not_at_optimum="the fit was interrupted (KeyboardInterrupt): its best "
                    "point so far",
                ),
            )
            say(
                f"interrupted; best result so far written to {out_path} (its standard errors "
                "are those of that point, not of an optimum)"
            )
            raise
        except Exception as exc:
            write_json(
                out_path,
                document(
                    tracker.best,
                    False,
                    f"failed ({type(exc).__name__}: {exc}); best result so far",
                    tracker.iterations,
                    not_at_optimum=f"the fit failed ({type(exc).__name__}): its best point so far",
                ),
            )
            raise  # (a process leaving now waits for the check's compile: no daemon)
        # (the starts that ran: one skipped for NaN ended nowhere, lower or not)
        ran = [s["loss"] for s in res.starts if s["z"] is not None]
        doc = document(best, res.converged, message, res.iterations, profiles, moved, ran)
        doc["starts"] = res.starts
        write_json(out_path, doc)
        if o["discretisation_check"]:
            if prepared is None or prepared.skip is None:  # (else it says why not, below)
                say("checking the fit at micromech.simulate's default settings (the model's error)")
            try:
                doc["discretisation"] = discretisation.check(cfg, problem, best, doc, prepared)
            except Exception as exc:  # the result is written already; say why and go on
                doc["discretisation"] = {"checked": False, "summary": f"failed: {exc}"}
            doc["wall_s"] = time.perf_counter() - t0
            write_json(out_path, doc)
        say(
            f"{message}; loss {doc['loss']:.6e} after {res.iterations} iterations, "
            f"{obj.evaluations} evaluations, {doc['wall_s']:.1f} s; written to {out_path}"
        )
        if not doc["at_optimum"]:
            say(f"not at an optimum: {doc['at_optimum_reason']}")
        for line in parameter_table(doc):
            say(line)
        say(f"residuals: {doc['residual_check']['summary']}")
        say(f"identifiability: {doc['identifiability']['summary']}")
        for text in doc["identifiability"]["weak_combinations"]:
            say(f"  {text}")
        if "discretisation" in doc:
            say(f"discretisation: {doc['discretisation']['summary']}")
        if plots:
            from .plots import save_calibration_plots

            files = save_calibration_plots(problem, best, doc, plots)
            say(f"plots: {', '.join(str(f) for f in files)}")
    return doc
