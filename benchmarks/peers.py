"""Calibration peers on one twin problem: our Levenberg-Marquardt fit, scipy's
``least_squares`` with finite differences, and GrainLearning's iterative Bayesian filter.

The problem is ``calibrate.twin``: three drained triaxial tests of grouted sand (100, 300,
800 kPa) simulated from the Intra-J C/W 0.175 parameters with 1 % noise, the five grout
parameters to find, the start 40 % off the truth (``calibrate.twin.twin_start``). Every
method sees the same data, the same simulator settings and the same start (the Bayesian
filter: a box of a factor 2 either side of the start, which holds the truth).

Counted per method: wall time including compilation, ``evaluations`` (calls of the model
on the three tests: for LM each call also returns the exact Jacobian, by forward mode;
for scipy each call is one residual vector, the finite-difference ones included; for
the filter each is one parameter sample), and the parameter error: the RMS over the five
parameters of (estimate - truth) / truth.

GrainLearning (GPL-2.0) is **not** a dependency. It runs, when available, in its own
interpreter (``pip install grainlearning --no-deps`` into a separate virtual
environment with numpy, scipy, scikit-learn and matplotlib; point
``MICROMECH_GRAINLEARNING_PYTHON`` at its python, or create ``out/glvenv``): this file
is then started there as a driver (``--grainlearning-driver``) that asks this process,
over a pipe, to simulate each iteration's samples in one vectorised call. Without it the
benchmark reports that it was skipped and why.

This module imports jax and the project lazily so that the driver runs in an interpreter
that has neither.
"""

from __future__ import annotations

import json
import os
import subprocess
import sys
import tempfile
import time
from pathlib import Path

import numpy as np

REPO = Path(__file__).resolve().parents[1]
GL_ENV = "MICROMECH_GRAINLEARNING_PYTHON"
NAN_RESIDUAL = 1e3  # what scipy sees for a failed simulation (it cannot take NaN)


#: The twin's parameters that its data identify (docs/calibration.md section 3): delta_b
#: is not identifiable from these tests, so no method can estimate it and its error,
#: near 100 % for any estimate at the lower end of its range, swamps ``error``; the
#: comparison of methods is made on ``error_identified``.
IDENTIFIED = ("fad0_n", "xi", "eta_b_mm", "beta")


class TwinProblem:
    """The twin data, written as the calibration command would read them."""

    def __init__(
        self,
        *,
        steps: int = 100,
        points: int = 100,
        noise: float = 0.01,
        seed: int = 0,
        scheme: str = "heun",
    ):
        import jax

        from calibrate import twin
        from calibrate.config import load_config

        self.dir = Path(tempfile.mkdtemp(prefix="micromech-twin-"))
        with jax.enable_x64(True):
            toml = twin.write_twin(self.dir, steps=steps, points=points, noise=noise, seed=seed)
        self.config = load_config(toml)
        if scheme != self.config.options["scheme"]:  # the smoke run fits with Euler
            self.config.options["scheme"] = scheme
        self.names = tuple(self.config.fit)
        self.truth = np.array([twin.TRUTH[n] for n in self.names])
        start = twin.twin_start()
        self.start = np.array([start[n] for n in self.names])
        self.steps, self.points = steps, points

    def problem(self):
        from calibrate.cli import build_problem

        return build_problem(self.config)

    def parameter_error(self, theta, names=None) -> float:
        """RMS of (estimate - truth) / truth over ``names`` (default: all fitted)."""
        rel = (np.asarray(theta, float) - self.truth) / self.truth
        if names is not None:
            rel = rel[[self.names.index(n) for n in names if n in self.names]]
        return float(np.sqrt(np.mean(rel**2)))

    def describe(self, theta) -> dict:
        return {n: float(v) for n, v in zip(self.names, np.asarray(theta, float), strict=True)}

    def errors(self, theta) -> dict:
        """(estimate - truth) / truth of each parameter."""
        rel = (np.asarray(theta, float) - self.truth) / self.truth
        return {n: float(v) for n, v in zip(self.names, rel, strict=True)}


def run_lm(twin: TwinProblem, *, max_iter: int = 30) -> dict:
    """``calibrate.optimise`` (Levenberg-Marquardt, exact Jacobian), compile included."""
    import jax

    from calibrate.optimise import OptimiseOptions, optimise

    t0 = time.perf_counter()
    with jax.enable_x64(True):
        problem = twin.problem()
        res = optimise(
            problem.objective, problem.z0, OptimiseOptions(max_iter=max_iter), progress=None
        )
        theta = np.asarray(problem.transform.to_theta(res.best.z), float)
    wall = time.perf_counter() - t0
    return {
        "ms": 1e3 * wall,
        "compile_ms": 1e3 * problem.objective.compile_s,
        "lower_ms": 1e3 * problem.objective.lower_s,  # (of compile_ms: trace and lowering)
        "program_loaded": problem.objective.program_loaded,  # (calibrate.program_cache)
        "evaluations": res.evaluations,
        "iterations": res.iterations,
        "error": twin.parameter_error(theta),
        "error_identified": twin.parameter_error(theta, IDENTIFIED),
        "loss": res.loss,
        "converged": res.converged,
        "message": res.message,
        "estimate": twin.describe(theta),
        "parameter_errors": twin.errors(theta),
        "method": "calibrate.optimise lm",
        "tests": 3,
        "parameters": len(twin.names),
        "steps": twin.steps,
    }


def run_scipy(twin: TwinProblem, *, max_nfev: int = 400) -> dict:
    """``scipy.optimize.least_squares`` (trf, 2-point finite differences) on the same
    residuals and coordinates, compile included. Raises ImportError without scipy."""
    import jax
    import jax.numpy as jnp
    from scipy.optimize import least_squares

    t0 = time.perf_counter()
    with jax.enable_x64(True):
        problem = twin.problem()
        obj = problem.objective
        arrays = jax.tree_util.tree_map(jnp.asarray, obj.arrays())
        residuals = jax.jit(lambda z, a: obj.residuals(z, a)[0])
        calls = [0]

        def fun(z):
            calls[0] += 1
            r = np.asarray(residuals(jnp.asarray(z), arrays), float)
            return np.where(np.isfinite(r), r, NAN_RESIDUAL)

        sol = least_squares(
            fun, np.asarray(problem.z0, float), jac="2-point", method="trf", max_nfev=max_nfev
        )
        theta = np.asarray(problem.transform.to_theta(jnp.asarray(sol.x)), float)
    wall = time.perf_counter() - t0
    return {
        "ms": 1e3 * wall,
        "evaluations": calls[0],
        "error": twin.parameter_error(theta),
        "error_identified": twin.parameter_error(theta, IDENTIFIED),
        "loss": float(sol.cost),
        "converged": bool(sol.success),
        "message": str(sol.message),
        "estimate": twin.describe(theta),
        "parameter_errors": twin.errors(theta),
        "method": "scipy.optimize.least_squares trf, jac 2-point",
        "tests": 3,
        "parameters": len(twin.names),
        "steps": twin.steps,
    }


# --------------------------------------------------------------------------- GrainLearning
def grainlearning_python() -> tuple[str | None, str]:
    """The interpreter that has GrainLearning, and where it was found (or why not)."""
    env = os.environ.get(GL_ENV)
    if env:
        return (
            (env, f"${GL_ENV}") if Path(env).exists() else (None, f"${GL_ENV}={env} does not exist")
        )
    try:
        import grainlearning  # noqa: F401

        return sys.executable, "this interpreter"
    except ImportError:
        pass
    local = REPO / "out" / "glvenv" / "bin" / "python"
    if local.exists():
        return str(local), "out/glvenv"
    return None, (
        f"GrainLearning is not installed (optional, GPL-2.0, not a dependency): "
        f"set {GL_ENV} to a python that has it, or see benchmarks/README.md"
    )


def _observations(twin: TwinProblem):
    """Data as GrainLearning's (num_obs, num_steps) table: one row per test and quantity,
    all on the twin's common strain points."""
    rows, names = [], []
    strain = None
    for t in twin.config.tests:
        x = np.asarray(t.data.strain, float)
        strain = x if strain is None else strain
        if not np.allclose(x, strain):
            raise ValueError("the GrainLearning driver needs every test on the same strains")
        for col in t.columns:
            y = np.asarray(t.data.columns[col], float)
            rows.append(y)
            names.append(f"{t.name}/{col}")
    return np.array(rows), strain, names


def run_grainlearning(
    twin: TwinProblem, *, iterations: int = 6, samples: int = 60, seed: int = 0
) -> dict:
    """GrainLearning's iterative Bayesian filter (SMC + Gaussian-mixture resampling);
    returns ``{"skipped": reason}`` when GrainLearning is not available."""
    python, where = grainlearning_python()
    if python is None:
        return {"skipped": where}
    import jax
    import jax.numpy as jnp

    t0 = time.perf_counter()
    obs, strain, obs_names = _observations(twin)
    with jax.enable_x64(True):
        problem = twin.problem()
        model = problem.objective.model
        arrays = jax.tree_util.tree_map(jnp.asarray, model.arrays())
        columns = [(i, col) for i, t in enumerate(twin.config.tests) for col in t.columns]
        from calibrate.objective import QUANTITIES

        def observe(theta):
            out = model.observe(theta, arrays)
            rows = []
            for i, col in columns:
                key, factor = QUANTITIES[col]
                x = jax.lax.cummax(100.0 * out[i]["eps_axial"])
                rows.append(jnp.interp(jnp.asarray(strain), x, factor * out[i][key]))
            ok = jnp.all(jnp.stack([o["status"][-1] == 0 for o in out]))
            return jnp.stack(rows), ok

        batched = jax.jit(jax.vmap(observe))
    box = {
        "param_names": list(twin.names),
        "param_min": list(twin.start / 2.0),
        "param_max": list(twin.start * 2.0),
        "num_samples": samples,
        "num_iter": iterations,
        "obs_data": obs.tolist(),
        "ctrl_data": strain.tolist(),
        "obs_names": obs_names,
        "seed": seed,
    }
    proc = subprocess.Popen(
        [python, str(Path(__file__).resolve()), "--grainlearning-driver"],
        stdin=subprocess.PIPE,
        stdout=subprocess.PIPE,
        stderr=subprocess.PIPE,
        text=True,
        cwd=REPO,
    )
    evaluations = failed = 0
    try:
        proc.stdin.write(json.dumps(box) + "\n")
        proc.stdin.flush()
        while True:
            line = proc.stdout.readline()
            if not line:
                raise RuntimeError(
                    "GrainLearning driver ended early:\n" + proc.stderr.read()[-2000:]
                )
            msg = json.loads(line)
            if "params" in msg:
                theta = np.asarray(msg["params"], float)
                with jax.enable_x64(True):
                    sim, ok = batched(jnp.asarray(theta))
                sim, ok = np.asarray(sim, float), np.asarray(ok)
                evaluations += len(theta)
                failed += int(np.sum(~ok))
                # a failed run is as far from the data as can be: it gets no weight
                sim = np.where(ok[:, None, None] & np.isfinite(sim), sim, 1e6)
                proc.stdin.write(json.dumps({"sim": sim.tolist()}) + "\n")
                proc.stdin.flush()
            elif "done" in msg:
                done = msg["done"]
                break
    finally:
        proc.stdin.close()
        proc.wait(timeout=60)
    wall = time.perf_counter() - t0
    mean = np.asarray(done["mean"], float)
    best = np.asarray(done["most_probable"], float)
    return {
        "ms": 1e3 * wall,
        "evaluations": evaluations,
        "failed_samples": failed,
        "error": twin.parameter_error(mean),
        "error_identified": twin.parameter_error(mean, IDENTIFIED),
        "error_most_probable": twin.parameter_error(best),
        "estimate": twin.describe(mean),
        "parameter_errors": twin.errors(mean),
        "iterations": iterations,
        "samples_per_iteration": samples,
        "method": f"GrainLearning {done['version']} iterative Bayesian filter",
        "interpreter": where,
        "tests": 3,
        "parameters": len(twin.names),
        "steps": twin.steps,
    }


def _driver() -> None:  # pragma: no cover - runs in GrainLearning's interpreter
    """The GrainLearning side of the pipe (see :func:`run_grainlearning`)."""
    proto = os.fdopen(os.dup(sys.stdout.fileno()), "w")
    sys.stdout = sys.stderr  # GrainLearning prints progress; keep the pipe clean
    box = json.loads(sys.stdin.readline())
    from importlib.metadata import version

    from grainlearning import BayesianCalibration

    def callback(calibration):
        params = np.asarray(calibration.system.param_data, float)
        proto.write(json.dumps({"params": params.tolist()}) + "\n")
        proto.flush()
        calibration.system.set_sim_data(json.loads(sys.stdin.readline())["sim"])

    calibration = BayesianCalibration.from_dict(
        {
            "num_iter": box["num_iter"],
            "callback": callback,
            "system": {
                "param_names": box["param_names"],
                "param_min": box["param_min"],
                "param_max": box["param_max"],
                "num_samples": box["num_samples"],
                "obs_data": box["obs_data"],
                "ctrl_data": box["ctrl_data"],
                "obs_names": box["obs_names"],
                "sim_name": "micromech-twin",
            },
            # noise relative to each series' largest value, as the twin data's (1 % of max)
            "inference": {
                "Bayes_filter": {"ess_target": 0.3, "scale_cov_with_max": True},
                "sampling": {"max_num_components": 2, "random_state": box["seed"]},
            },
            "save_fig": -1,
        }
    )
    calibration.run()
    mean = calibration.system.estimated_params[-1]
    proto.write(
        json.dumps(
            {
                "done": {
                    "mean": [float(v) for v in mean],
                    "most_probable": [float(v) for v in calibration.get_most_prob_params()],
                    "version": version("grainlearning"),
                }
            }
        )
        + "\n"
    )
    proto.flush()


if __name__ == "__main__":
    if sys.argv[1:] == ["--grainlearning-driver"]:
        _driver()
    else:
        sys.exit(f"usage: {sys.argv[0]} --grainlearning-driver (started by benchmarks/run.py)")
