"""Speed against accuracy: the benchmark suite of micromech (issue 5).

    python benchmarks/run.py            # full suite (about 30 min on 2 cores)
    python benchmarks/run.py --quick    # shorter studies (a few minutes)
    python benchmarks/run.py --tiny     # smoke run of every benchmark (the test suite's)
    python benchmarks/run.py --out DIR  # where summary.json and the plots go
                                        # (default out/benchmarks)

Each benchmark prints one JSON line ``{"name": ..., "ms": ..., "error": ..., ...}``;
``summary.json`` in the output directory collects them with the machine and settings,
and the PNG plots show run time against error (Pareto fronts).

Timing: one warm-up call (which compiles; three for the default-settings forward runs),
then the median of ``repeats`` calls (``forward_repeats`` for those), each ended with
``jax.block_until_ready``. ``ms`` is that median wall time, ``ms_min`` the
fastest call, ``cpu_ms`` the median CPU time of the process (all threads): on a shared,
busy machine CPU time is the steadier number. Ratios (speed-ups, gradient cost) are
taken within one run.

Error (against a converged reference of the same scene, all paths compared on a common
grid of 1001 axial strains by linear interpolation):

* ``error_q``: RMS of q - q_ref over the path, divided by the reference peak |q|;
* ``error_v``: RMS of eps_v - eps_v_ref divided by the range of eps_v_ref (drained), or,
  for undrained tests (eps_v = 0), of u - u_ref divided by the range of u_ref;
* ``error_peak``: |max q - max q_ref| divided by the reference peak;
* ``error``: the largest of the three (a fraction: 0.005 is 0.5 %).

The reference is the finest rule, ``axisym-2048`` in the full suite, extrapolated in the
steps: ``2 P(2S) - P(S)`` from runs of S = 1600 and 3200 Heun steps (Richardson for a
first-order error: grouted paths converge at first order in the steps,
benchmarks/grouted_convergence.py and docs/numerics.md section 2.2; clean ones at second
order, for which the extrapolation changes nothing measurable at these S). Its distance
to ``axisym-1024`` with 800 steps is reported in the ``reference-*`` lines.
"""

from __future__ import annotations

import argparse
import json
import math
import os
import platform
import statistics
import subprocess
import sys
import tempfile
import time
from dataclasses import asdict, dataclass, replace
from pathlib import Path

import jax

jax.config.update("jax_enable_x64", True)  # a command, like the CLI: float64 numbers

import jax.numpy as jnp  # noqa: E402
import numpy as np  # noqa: E402

import micromech as mm  # noqa: E402
from micromech import batch, scenes  # noqa: E402

HERE = Path(__file__).resolve().parent
REPO = HERE.parent
sys.path.insert(0, str(HERE))
import numpy_baseline  # noqa: E402

# The seven names the project's checks read (each always gets a line).
REQUIRED = (
    "forward-drained-default",
    "forward-numpy-baseline",
    "grad-reverse-3x5",
    "first-call",
    "batch-1024",
    "calibration-grout",
    "calibration-grainlearning",
)
GRID_POINTS = 1001
from micromech.simulate import DEFAULT_AXISYM_RULE as DEFAULT_RULE  # noqa: E402


# --------------------------------------------------------------------------- settings
@dataclass(frozen=True)
class Settings:
    """What a mode of the suite measures."""

    mode: str
    axial_strain_pct: float = 20.0
    # finer than every default (the grouted drained triaxial runs axisym-512: its rule
    # error is 0.51 % at axisym-256 against axisym-2048, 0.21 % at 512, 0.02 % at 1024)
    ref_rule: str = "axisym-2048"
    ref_steps: int = 1600
    ref_scheme: str = "heun"
    check_rule: str = "axisym-1024"  # the reference's own convergence: against this ...
    check_steps: int = 800  # ... and this
    default_steps: int | None = None  # None: micromech.scenes.DEFAULT_STEPS
    rules: tuple = (
        "axisym-4",
        "axisym-6",
        "axisym-8",
        "axisym-12",
        "axisym-16",
        "axisym-24",
        "axisym-32",
        "axisym-48",
        "axisym-64",
        "axisym-96",
        "axisym-128",
        "bazant-oh-74",
        "gauss-4x8",
        "gauss-6x12",
        "gauss-8x16",
        "gauss-12x24",
    )
    steps: tuple = (25, 50, 100, 200, 400, 800, 1600)
    study_scenes: tuple = ("drained-clean", "undrained-clean", "drained-grouted")
    baseline_steps: tuple = (100, 200, 400, 800)  # 800: the baseline
    repeats: int = 15
    # the default-settings forward runs, the headline number: a 2 ms call, so
    # many repeats cost nothing, and the median of 15 moved by half a millisecond
    # between runs of the same code (docs/performance-history.md, session 5)
    forward_repeats: int = 101
    baseline_repeats: int = 3
    batch: int = 1024
    grad_strain_pct: float = 10.0
    grad_steps: int = 100
    grad_scheme: str = "heun"  # as calibration uses
    calib_steps: int = 200  # the calibration's default (bench_calibration says why)
    calib_points: int = 100
    calib_max_iter: int = 30
    scipy_max_nfev: int = 400
    gl_iterations: int = 6
    gl_samples: int = 60
    forward_cases: tuple = (
        "drained-clean",
        "undrained-clean",
        "drained-grouted",
        "undrained-grouted",
    )
    check_reference: bool = True  # also run the reference's own convergence check
    baseline_same: bool = True  # also time JAX on the baseline's settings
    forward_mode: bool = True  # also time jax.jacfwd of the misfit
    sweep: bool = True  # also time the reverse sweep (adjoint='reverse'; a long compile)
    groups: tuple = (
        "forward",
        "baseline",
        "first-call",
        "gradients",
        "batch",
        "calibration",
        "rules",
        "steps",
        "float32",
        "profile",
    )


MODES = {
    "full": Settings("full"),
    "quick": Settings(
        "quick",
        ref_rule="axisym-128",
        ref_steps=800,
        check_rule="axisym-96",
        check_steps=400,
        rules=(
            "axisym-4",
            "axisym-8",
            "axisym-12",
            "axisym-24",
            "axisym-32",
            "axisym-64",
            "bazant-oh-74",
            "gauss-6x12",
        ),
        steps=(50, 100, 200, 400, 800),
        study_scenes=("drained-clean", "undrained-clean"),
        baseline_steps=(200,),
        repeats=7,
        forward_repeats=31,
        baseline_repeats=2,
        scipy_max_nfev=200,
        gl_iterations=4,
        gl_samples=40,
    ),
    "tiny": Settings(
        "tiny",
        axial_strain_pct=5.0,
        ref_rule="axisym-4",
        ref_steps=40,
        ref_scheme="euler",
        default_steps=20,
        rules=("axisym-4", "bazant-oh-74"),
        steps=(10, 20),
        study_scenes=("drained-clean",),
        baseline_steps=(20,),
        repeats=2,
        forward_repeats=2,
        baseline_repeats=1,
        batch=8,
        grad_strain_pct=2.0,
        grad_steps=10,
        grad_scheme="euler",
        calib_steps=10,
        calib_points=10,
        calib_max_iter=2,
        scipy_max_nfev=8,
        gl_iterations=1,
        gl_samples=6,
        forward_cases=("drained-clean",),
        check_reference=False,
        baseline_same=False,
        forward_mode=False,
        sweep=False,
        groups=("forward", "baseline", "first-call", "gradients", "batch", "calibration"),
    ),
}


@dataclass(frozen=True)
class Case:
    """A benchmark scene: a triaxial test on one material."""

    key: str
    drained: bool
    grout: str
    e0: float
    p0_kpa: float = 100.0

    def material(self):
        return mm.material("fontainebleau", self.grout)

    def scene(self, settings: Settings, steps=None):
        build = scenes.drained_triaxial if self.drained else scenes.undrained_triaxial
        steps = steps if steps is not None else settings.default_steps
        return build(self.p0_kpa, settings.axial_strain_pct, steps=steps)


E0_CLEAN = mm.void_ratio_from_density_index(0.9)  # MODEL.md: clean sand at I_D 0.9
E0_GROUTED = mm.void_ratio_from_density_index(0.95)  # grouted samples at I_D 0.95
CASES = {
    "drained-clean": Case("drained-clean", True, "clean", E0_CLEAN),
    "undrained-clean": Case("undrained-clean", False, "clean", E0_CLEAN),
    "drained-grouted": Case("drained-grouted", True, "intra-j-0.175", E0_GROUTED),
    "undrained-grouted": Case("undrained-grouted", False, "intra-j-0.175", E0_GROUTED),
}
FORWARD_NAMES = {
    "drained-clean": "forward-drained-default",
    "undrained-clean": "forward-undrained-default",
    "drained-grouted": "forward-drained-grouted-default",
    "undrained-grouted": "forward-undrained-grouted-default",
}


# --------------------------------------------------------------------------- output
class Report:
    """Prints one JSON line per benchmark and keeps them for the summary."""

    def __init__(self):
        self.records: list[dict] = []

    def emit(self, record: dict) -> dict:
        record = _clean(record)
        self.records.append(record)
        print(json.dumps(record, allow_nan=False), flush=True)
        return record

    def get(self, name: str) -> dict | None:
        for r in self.records:
            if r.get("name") == name:
                return r
        return None


def _clean(x):
    """JSON-safe: numpy scalars to Python, non-finite floats to None."""
    if isinstance(x, dict):
        return {str(k): _clean(v) for k, v in x.items()}
    if isinstance(x, (list, tuple)):
        return [_clean(v) for v in x]
    if isinstance(x, (np.integer,)):
        return int(x)
    if isinstance(x, (float, np.floating)):
        x = float(x)
        return x if math.isfinite(x) else None
    if isinstance(x, np.ndarray):
        return _clean(x.tolist())
    return x


def write_json_atomic(path: Path, doc) -> None:
    path.parent.mkdir(parents=True, exist_ok=True)
    fd, tmp = tempfile.mkstemp(prefix=".tmp-", suffix=".json", dir=path.parent)
    try:
        with os.fdopen(fd, "w") as fh:
            json.dump(_clean(doc), fh, indent=1, allow_nan=False)
            fh.write("\n")
        os.chmod(tmp, 0o644)
        os.replace(tmp, path)
    except BaseException:
        if os.path.exists(tmp):
            os.unlink(tmp)
        raise


def machine() -> dict:
    cpu = platform.processor() or platform.machine()
    try:
        with open("/proc/cpuinfo") as fh:
            for line in fh:
                if line.startswith("model name"):
                    cpu = line.split(":", 1)[1].strip()
                    break
    except OSError:
        pass
    return {
        "cpu": cpu,
        "cores": os.cpu_count(),
        "devices": [str(d) for d in jax.devices()],
        "backend": jax.default_backend(),
        "jax": jax.__version__,
        "numpy": np.__version__,
        "python": platform.python_version(),
        "load_average": list(os.getloadavg()) if hasattr(os, "getloadavg") else None,
    }


# --------------------------------------------------------------------------- timing
def paired_ratios(fns: dict, base, repeats: int) -> dict:
    """Median over ``repeats`` rounds of t(fn) / t(base), each round calling ``base``
    and then every fn once (warm programs), so that a ratio is of calls made under the
    same load."""
    ratios = {k: [] for k in fns}
    for _ in range(repeats):
        t0 = time.perf_counter()
        jax.block_until_ready(base())
        t_base = time.perf_counter() - t0
        for k, fn in fns.items():
            t0 = time.perf_counter()
            jax.block_until_ready(fn())
            ratios[k].append((time.perf_counter() - t0) / t_base)
    return {k: statistics.median(v) for k, v in ratios.items() if v}


def timed(fn, repeats: int, warmup: int = 1) -> dict:
    """Median wall and CPU time (ms) of ``fn()`` after ``warmup`` calls; the first warm-up
    call's time is returned as ``first_ms`` (compile included when fn is fresh)."""
    first_ms = None
    out = None
    for i in range(warmup):
        t0 = time.perf_counter()
        out = jax.block_until_ready(fn())
        if i == 0:
            first_ms = 1e3 * (time.perf_counter() - t0)
    walls, cpus = [], []
    for _ in range(repeats):
        t0, c0 = time.perf_counter(), time.process_time()
        out = jax.block_until_ready(fn())
        walls.append(1e3 * (time.perf_counter() - t0))
        cpus.append(1e3 * (time.process_time() - c0))
    if not walls:
        return {"ms": None, "first_ms": first_ms, "repeats": 0, "out": out}
    return {
        "ms": statistics.median(walls),
        "ms_min": min(walls),
        "cpu_ms": statistics.median(cpus),
        "first_ms": first_ms,
        "repeats": repeats,
        "out": out,
    }


# --------------------------------------------------------------------------- error
def path_of(obs, drained: bool) -> dict:
    """The arrays the error measure compares, as numpy (model units)."""
    status = np.asarray(obs["status"])
    out = {k: np.asarray(obs[k], float) for k in ("eps_axial", "q", "eps_vol", "u")}
    out["status"] = int(status[-1])
    out["drained"] = drained
    return out


def path_error(path: dict, ref: dict) -> dict:
    """RMS errors of q and eps_v (or u) over the path and the error of the peak q, each
    relative as described in the module docstring; all None if the run failed."""
    if path["status"] != 0:
        return {"error": None, "error_q": None, "error_v": None, "error_peak": None}
    end = ref["eps_axial"][-1]
    grid = np.linspace(0.0, end, GRID_POINTS)
    vol = "eps_vol" if ref["drained"] else "u"

    def on_grid(p, key):
        return np.interp(grid, p["eps_axial"], p[key])

    q_ref, q = on_grid(ref, "q"), on_grid(path, "q")
    v_ref, v = on_grid(ref, vol), on_grid(path, vol)
    peak_ref = float(np.max(np.abs(ref["q"])))
    v_range = float(np.max(v_ref) - np.min(v_ref)) or 1.0
    e_q = float(np.sqrt(np.mean((q - q_ref) ** 2)) / peak_ref)
    e_v = float(np.sqrt(np.mean((v - v_ref) ** 2)) / v_range)
    e_peak = abs(float(np.max(path["q"])) - float(np.max(ref["q"]))) / peak_ref
    return {"error": max(e_q, e_v, e_peak), "error_q": e_q, "error_v": e_v, "error_peak": e_peak}


def extrapolate(coarse: dict, fine: dict) -> dict:
    """Richardson for a first-order error, ``2 fine - coarse``, of two paths of
    :func:`path_of` with S and 2S steps, on the coarse path's strains: the graded steps
    of 2S end on every strain of S's, so nothing is interpolated between steps."""
    out = dict(coarse)
    for key in ("q", "eps_vol", "u"):
        out[key] = 2.0 * np.interp(coarse["eps_axial"], fine["eps_axial"], fine[key]) - coarse[key]
    out["status"] = max(coarse["status"], fine["status"])
    return out


# --------------------------------------------------------------------------- forward
class Forward:
    """Compiled simulators and converged references, shared by the benchmarks."""

    def __init__(self, settings: Settings, report: Report):
        self.s = settings
        self.report = report
        self.refs: dict = {}
        self.same_rule_refs: dict = {}

    def simulate(
        self,
        case: Case,
        *,
        rule=None,
        scheme="heun",
        steps=None,
        repeats=None,
        dtype=None,
        warmup=1,
    ):
        """Time a forward run; return (timing without 'out', path)."""
        scene = case.scene(self.s, steps)
        mat = case.material()
        cfg = mm.config_for(scene, mat, rule=rule, scheme=scheme)
        scene = sys.modules["micromech.simulate"].resolve_steps(scene, cfg)  # as it runs
        sim = mm.make_simulator(scene, cfg, dtype)
        if dtype is not None:
            mat = jax.tree_util.tree_map(lambda x: jnp.asarray(x, dtype), mat)
        t = timed(
            lambda: sim(mat, case.e0),
            self.s.repeats if repeats is None else repeats,
            warmup=warmup,
        )
        path = path_of(t.pop("out"), case.drained)
        if t["ms"] is not None:
            t["compile_ms"] = t["first_ms"] - t["ms"]
        t.update(rule=cfg.rule, scheme=scheme, steps=scene.steps, status=path["status"])
        return t, path

    def limit(self, case: Case, rule: str, scheme: str = "heun") -> tuple[dict, dict]:
        """(timing, path) of ``rule`` extrapolated in the steps: 2 P(2S) - P(S) with S
        the reference's steps, on P(S)'s strains (the graded steps of 2S runs end on
        every strain of S's, so nothing is interpolated between steps there)."""
        n = self.s.ref_steps
        t, coarse = self.simulate(case, rule=rule, steps=n, scheme=scheme, repeats=0)
        t2, fine = self.simulate(case, rule=rule, steps=2 * n, scheme=scheme, repeats=0)
        t["first_ms"] = t["first_ms"] + t2["first_ms"]
        return t, extrapolate(coarse, fine)

    def reference(self, case: Case) -> dict:
        if case.key not in self.refs:
            t, ref = self.limit(case, self.s.ref_rule, self.s.ref_scheme)
            self.refs[case.key] = ref
            rec = {
                "name": f"reference-{case.key}",
                "rule": self.s.ref_rule,
                "steps": self.s.ref_steps,
                "extrapolated_from_steps": [self.s.ref_steps, 2 * self.s.ref_steps],
                "scheme": self.s.ref_scheme,
                "status": ref["status"],
                "first_ms": t["first_ms"],
                "peak_q_kpa": 1e3 * float(np.max(ref["q"])),
            }
            if self.s.check_reference:
                # how far a setting half as fine is: the reference's own error, roughly
                _, chk = self.simulate(
                    case, rule=self.s.check_rule, steps=self.s.check_steps, repeats=0
                )
                rec["check"] = f"{self.s.check_rule} with {self.s.check_steps} steps"
                rec.update(path_error(chk, ref) if ref["status"] == 0 else {"error": None})
            self.report.emit(rec)
        return self.refs[case.key]

    def same_rule_reference(self, case: Case, rule: str) -> dict:
        key = (case.key, rule)
        if key not in self.same_rule_refs:
            _, ref = self.limit(case, rule)
            self.same_rule_refs[key] = ref
        return self.same_rule_refs[key]

    def measure(self, name: str, case: Case, **kw) -> dict:
        t, path = self.simulate(case, **kw)
        ref = self.reference(case)
        rec = {"name": name, "scene": case.key, **t, **path_error(path, ref)}
        if rec["status"] != 0:
            rec["message"] = mm.integrator.STATUS_TEXT.get(rec["status"], "failed")
        return self.report.emit(rec)


def bench_forward(fw: Forward) -> None:
    """Every benchmark scene at its default settings."""
    for key in fw.s.forward_cases:
        fw.measure(FORWARD_NAMES[key], CASES[key], repeats=fw.s.forward_repeats, warmup=3)


def bench_float32(fw: Forward) -> None:
    """The default drained triaxial in float32 (speed of single precision)."""
    case = CASES["drained-clean"]
    with jax.enable_x64(False):
        t, path = fw.simulate(case, dtype=jnp.float32)
    rec = {
        "name": "forward-drained-float32",
        "scene": case.key,
        **t,
        **path_error(path, fw.reference(case)),
    }
    fw.report.emit(rec)


def bench_rules(fw: Forward) -> None:
    """Orientation rules at the default steps: axisym-N, the paper's 74, gauss-NxM."""
    for key in fw.s.study_scenes:
        case = CASES[key]
        for rule in fw.s.rules:
            fw.measure(f"rule-{key}-{rule}", case, rule=rule)


def default_rule_of(case: Case, settings: Settings) -> str:
    """The rule ``case`` runs with at its default settings (micromech.config_for)."""
    return mm.config_for(case.scene(settings), case.material()).rule


def bench_steps(fw: Forward) -> None:
    """Number of steps and scheme at the scene's default rule; ``error_time`` is the
    error against the same rule's limit, extrapolated from the reference's steps (the
    time-discretisation part)."""
    for key in fw.s.study_scenes:
        case = CASES[key]
        rule = default_rule_of(case, fw.s)
        same = fw.same_rule_reference(case, rule)
        for scheme in ("euler", "heun"):
            for n in fw.s.steps:
                t, path = fw.simulate(case, rule=rule, scheme=scheme, steps=n)
                rec = {
                    "name": f"steps-{key}-{scheme}-{n}",
                    "scene": key,
                    **t,
                    **path_error(path, fw.reference(case)),
                }
                rec["error_time"] = path_error(path, same)["error"]
                fw.report.emit(rec)


def bench_baseline(fw: Forward) -> None:
    """The plain NumPy loop (74-point rule, Euler) against JAX on the same settings and
    against JAX at its defaults."""
    case = CASES["drained-clean"]
    ref = fw.reference(case)
    default = fw.report.get("forward-drained-default") or fw.measure(
        "forward-drained-default", case
    )
    mat = case.material()
    for n in fw.s.baseline_steps:
        base = numpy_baseline.Baseline(mat)
        args = (case.e0, case.p0_kpa / 1e3, fw.s.axial_strain_pct / 100.0, n, case.drained)
        t = timed(lambda b=base, a=args: b.run(*a), fw.s.baseline_repeats, warmup=0)
        path = path_of(t.pop("out"), case.drained)
        name = (
            "forward-numpy-baseline"
            if n == _baseline_main(fw.s)
            else (f"forward-numpy-baseline-{n}")
        )
        rec = {
            "name": name,
            "scene": case.key,
            "rule": "bazant-oh-74 (numpy)",
            "scheme": "euler",
            "steps": n,
            **t,
            "status": path["status"],
            **path_error(path, ref),
            "speedup_jax_default": t["ms"] / default["ms"],
            "speedup_jax_default_min": t["ms_min"] / default["ms_min"],
            "speedup_jax_default_cpu": t["cpu_ms"] / default["cpu_ms"],
            "jax_default_ms": default["ms"],
            "jax_default_error": default["error"],
        }
        if fw.s.baseline_same:
            same = fw.measure(
                f"forward-jax-74-euler-{n}", case, rule="bazant-oh-74", scheme="euler", steps=n
            )
            rec["speedup_jax_same_settings"] = t["ms"] / same["ms"]
            rec["jax_same_settings_ms"] = same["ms"]
        fw.report.emit(rec)


def _baseline_main(s: Settings) -> int:
    """The baseline's headline steps: the default number of steps if measured."""
    n = s.default_steps or scenes.DEFAULT_STEPS["drained-triaxial"]
    return n if n in s.baseline_steps else s.baseline_steps[0]


# --------------------------------------------------------------------------- first call
FIRST_CALL = r"""
import json, sys, time
t0 = time.perf_counter()
import jax
jax.config.update("jax_enable_x64", True)
import micromech as mm
from micromech import scenes
if len(sys.argv) > 3:  # the compiled program kept there, as micromech simulate does
    from micromech import program_cache
    program_cache.set_directory(sys.argv[3])
t1 = time.perf_counter()
steps = None if sys.argv[1] == "default" else int(sys.argv[1])
res = mm.simulate(scenes.drained_triaxial(100.0, float(sys.argv[2]), steps=steps),
                  mm.material(), mm.void_ratio_from_density_index(0.9))
t2 = time.perf_counter()
import importlib
loaded = importlib.import_module("micromech.simulate")._observe_packed.last_loaded
res2 = mm.simulate(scenes.drained_triaxial(100.0, float(sys.argv[2]), steps=steps),
                   mm.material(), mm.void_ratio_from_density_index(0.9))
t3 = time.perf_counter()
print(json.dumps({"import_ms": 1e3 * (t1 - t0), "first_ms": 1e3 * (t2 - t1),
                  "second_ms": 1e3 * (t3 - t2), "status": res.status,
                  "program_loaded": loaded}))
"""


CALIBRATION = r"""
import json, sys
sys.path.insert(0, "benchmarks")
import peers
if len(sys.argv) > 5:  # the compiled programs kept there, as micromech calibrate does
    from micromech import program_cache
    program_cache.set_directory(sys.argv[5])
twin = peers.TwinProblem(steps=int(sys.argv[1]), points=int(sys.argv[2]), scheme=sys.argv[3])
out = peers.run_lm(twin, max_iter=int(sys.argv[4]))
print(json.dumps({k: out[k] for k in ("ms", "compile_ms", "lower_ms", "evaluations", "error",
                                       "error_identified", "program_loaded")}))
"""


def _run_script(what: str, script: str, args, env=None) -> dict:
    """Run ``script`` in a fresh interpreter (``env`` added to this environment) and
    return the JSON object of its last line of output, with ``process_ms``."""
    t0 = time.perf_counter()
    proc = subprocess.run(
        [sys.executable, "-c", script, *map(str, args)],
        capture_output=True,
        text=True,
        cwd=REPO,
        timeout=900,
        env=None if env is None else {**os.environ, **env},
    )
    total = 1e3 * (time.perf_counter() - t0)
    if proc.returncode != 0:
        raise RuntimeError(f"{what} subprocess failed:\n{proc.stderr[-2000:]}")
    out = json.loads(proc.stdout.strip().splitlines()[-1])
    out["process_ms"] = total
    return out


def _first_call(fw: Forward, env=None, programs=None) -> dict:
    steps = "default" if fw.s.default_steps is None else str(fw.s.default_steps)
    args = (steps, fw.s.axial_strain_pct) + (() if programs is None else (programs,))
    return _run_script("first-call", FIRST_CALL, args, env)


def bench_first_call(fw: Forward) -> None:
    """A fresh interpreter: import, then the first ``simulate`` (compile included); and
    the same with JAX's persistent compilation cache already filled by an earlier process
    (what a command line that enables the cache would see from its second run on)."""
    out = _first_call(fw)
    what = (
        "mm.simulate of the default drained triaxial in a fresh process, compile "
        "included, import excluded"
    )
    fw.report.emit(
        {
            "name": "first-call",
            "ms": out["first_ms"],
            "import_ms": out["import_ms"],
            "second_ms": out["second_ms"],
            "process_ms": out["process_ms"],
            "status": out["status"],
            "what": what,
        }
    )
    if fw.s.mode == "tiny":
        return
    with tempfile.TemporaryDirectory() as cache:
        env = {
            "JAX_COMPILATION_CACHE_DIR": cache,
            "JAX_PERSISTENT_CACHE_MIN_COMPILE_TIME_SECS": "0",
        }
        _first_call(fw, env)  # fills the cache
        out = _first_call(fw, env)
    fw.report.emit(
        {
            "name": "first-call-cached",
            "ms": out["first_ms"],
            "import_ms": out["import_ms"],
            "process_ms": out["process_ms"],
            "status": out["status"],
            "what": what + ", persistent compilation cache filled by an earlier process",
        }
    )
    with tempfile.TemporaryDirectory() as programs:
        _first_call(fw, programs=programs)  # compiles and keeps the program
        out = _first_call(fw, programs=programs)
    fw.report.emit(
        {
            "name": "first-call-program-cache",
            "ms": out["first_ms"],
            "import_ms": out["import_ms"],
            "process_ms": out["process_ms"],
            "status": out["status"],
            "program_loaded": out["program_loaded"],
            "what": what + ", the compiled program kept by an earlier process "
            "(micromech.program_cache, as micromech simulate does)",
        }
    )


# --------------------------------------------------------------------------- gradients
GRAD_NAMES = ("fad0_n", "xi", "eta_b_mm", "delta_b_mm", "beta")
GRAD_P0 = (100.0, 300.0, 800.0)


def gradient_misfit(model, arrays, unroll: bool = True):
    """(misfit(z), z0) of the gradient benchmark: half the mean squared error of q and
    eps_v, each over its largest magnitude, against the model's own paths at the preset
    (z: log of the GRAD_NAMES parameters; z0 10-30 % off them). ``unroll``: of
    ``BatchedModel.observe`` (False: the step's looped program, which the derivatives
    take either way)."""
    pub = mm.to_public(model.material)
    theta_true = np.array([pub[n] for n in GRAD_NAMES])
    truth = model.observe(jnp.asarray(theta_true), arrays)
    targets = [(np.asarray(o["q"]), np.asarray(o["eps_vol"])) for o in truth]
    scales = [(float(np.max(np.abs(q))), float(np.max(np.abs(v))) or 1.0) for q, v in targets]

    def misfit(z):
        obs = model.observe(jnp.exp(z), arrays, unroll=unroll)
        total = 0.0
        for o, (q_t, v_t), (sq, sv) in zip(obs, targets, scales, strict=True):
            total = total + jnp.mean(((o["q"] - q_t) / sq) ** 2)
            total = total + jnp.mean(((o["eps_vol"] - v_t) / sv) ** 2)
        return 0.5 * total

    return misfit, jnp.log(jnp.asarray(theta_true * np.array([1.3, 0.8, 1.2, 0.9, 1.1])))


def gradient_problem(s: Settings, adjoint: str = "forward"):
    """(model, arrays, specs) of the gradient benchmark: three drained triaxial tests of
    grouted sand at GRAD_P0 in one BatchedModel over the GRAD_NAMES parameters."""
    from calibrate.model import BatchedModel, TestSpec

    case = CASES["drained-grouted"]
    specs = [
        TestSpec(
            f"tx{p:g}", scenes.drained_triaxial(p, s.grad_strain_pct, steps=s.grad_steps), case.e0
        )
        for p in GRAD_P0
    ]
    model = BatchedModel(specs, case.material(), GRAD_NAMES, scheme=s.grad_scheme, adjoint=adjoint)
    return model, jax.tree_util.tree_map(jnp.asarray, model.arrays()), specs


GRADIENT = r"""
import json, sys
sys.path.insert(0, sys.argv[1])
import run as suite
import jax
import micromech as mm
s = suite.MODES[sys.argv[2]]
model, arrays, _ = suite.gradient_problem(s)
misfit, z0 = suite.gradient_misfit(model, arrays)
fwd, rev = mm.jit(misfit), mm.jit(jax.value_and_grad(misfit))
tf = suite.timed(lambda: fwd(z0), s.repeats)
tr = suite.timed(lambda: rev(z0), s.repeats)
paired = suite.paired_ratios({"rev": lambda: rev(z0)}, lambda: fwd(z0), 2 * s.repeats)
print(json.dumps({"forward_ms": tf["ms"], "ms": tr["ms"], "ratio_paired": paired["rev"]}))
"""

#: the thread settings of ``grad-reverse-3x5-processes``: XLA:CPU's default pool, and one
#: thread (``PJRT_NPROC=1``, read when JAX creates its CPU client)
THREADS = {"default": {}, "one_thread": {"PJRT_NPROC": "1"}}


def bench_gradient_processes(fw: Forward) -> None:
    """The gradient benchmark's paired ratio in fresh processes, alternating XLA:CPU's
    default thread pool and one thread (docs/performance.md, "One process is one
    draw"): the default pool runs the derivative program's independent kernels on both
    cores, and its time is bimodal between processes (about 6.6x or 9.4x on this
    machine), while one thread gives the same time in every process.

    A tiny run's processes share JAX's persistent compilation cache, so that only the
    first compiles (a smoke run, whose timings mean nothing; the timed calls follow a
    warm-up either way); the other modes' processes each compile as a user's would."""
    s = fw.s
    n = 1 if s.mode == "tiny" else 3
    runs = {k: [] for k in THREADS}
    with tempfile.TemporaryDirectory() as cache:
        shared = {}
        if s.mode == "tiny":
            shared = {
                "JAX_COMPILATION_CACHE_DIR": cache,
                "JAX_PERSISTENT_CACHE_MIN_COMPILE_TIME_SECS": "0",
            }
        for _ in range(n):
            for k, env in THREADS.items():
                runs[k].append(_run_script("gradient", GRADIENT, (HERE, s.mode), {**shared, **env}))
    rec = {"name": "grad-reverse-3x5-processes", "processes": n, "steps": s.grad_steps}
    for k, outs in runs.items():
        ratios = sorted(o["ratio_paired"] for o in outs)
        sfx = "" if k == "default" else f"_{k}"
        rec[f"ratio_paired{sfx}"] = statistics.median(ratios)
        rec[f"ratios_paired{sfx}"] = ratios
        rec[f"ms{sfx}"] = statistics.median(o["ms"] for o in outs)
        rec[f"forward_ms{sfx}"] = statistics.median(o["forward_ms"] for o in outs)
    fw.report.emit(rec)


def bench_gradients(fw: Forward) -> None:
    """Misfit of three drained triaxial tests of grouted sand (100, 300, 800 kPa, one
    vectorised simulation as in calibration) w.r.t. the five grout parameters (log
    coordinates): forward, reverse mode (jax.value_and_grad) and forward mode
    (jax.jacfwd), each one jitted program, timed in the same run; then the same
    gradient in fresh processes (:func:`bench_gradient_processes`)."""
    s = fw.s
    model, arrays, _ = gradient_problem(s)
    misfit, z0 = gradient_misfit(model, arrays)
    # mm.jit: jax.jit with micromech's compile options, as the README tells users to.
    # ``rev`` is what a user's jax.value_and_grad gets (BatchedModel's default adjoint,
    # forward mode for 5 parameters); ``swp`` the reverse sweep through the scan.
    fwd = mm.jit(misfit)
    rev = mm.jit(jax.value_and_grad(misfit))
    tf = timed(lambda: fwd(z0), s.repeats)
    tr = timed(lambda: rev(z0), s.repeats)
    tf.pop("out")
    g_rev = np.asarray(tr.pop("out")[1])
    pairs = {"rev": lambda: rev(z0)}
    if s.sweep:  # (its misfit's targets are a simulation of their own: built only here)
        sweep = gradient_problem(s, adjoint="reverse")[0]
        swp = mm.jit(jax.value_and_grad(gradient_misfit(sweep, arrays)[0]))
        ts = timed(lambda: swp(z0), s.repeats)
        g_swp = np.asarray(ts.pop("out")[1])
        pairs["swp"] = lambda: swp(z0)
    # the same programs called in turn, so that both see the same machine: the median
    # of the per-pair ratios (the blocks above can each meet a different load)
    paired = paired_ratios(pairs, lambda: fwd(z0), s.repeats)
    # the same misfit with the step's looped program for the value (Config.unroll=False):
    # the program whose jvp the derivatives are, so the ratio to it is the jvp's own cost
    fwd_looped = mm.jit(gradient_misfit(model, arrays, unroll=False)[0])
    tl = timed(lambda: fwd_looped(z0), s.repeats)
    tl.pop("out")
    paired_looped = paired_ratios(pairs, lambda: fwd_looped(z0), s.repeats)
    common = {
        "tests": 3,
        "parameters": len(GRAD_NAMES),
        "steps": s.grad_steps,
        "scheme": s.grad_scheme,
        "axial_strain_pct": s.grad_strain_pct,
        "forward_ms": tf["ms"],
        "forward_ms_min": tf["ms_min"],
        "forward_cpu_ms": tf["cpu_ms"],
        "forward_compile_ms": tf["first_ms"] - tf["ms"],
        "forward_looped_ms": tl["ms"],
        "forward_looped_ms_min": tl["ms_min"],
    }

    def record(name, t, g, adjoint=None, key=None):
        rec = {
            "name": name,
            "ms": t["ms"],
            "ms_min": t["ms_min"],
            "cpu_ms": t["cpu_ms"],
            "ratio": t["ms"] / tf["ms"],
            "ratio_min": t["ms_min"] / tf["ms_min"],
            "ratio_paired": paired.get(key),
            "ratio_paired_looped": paired_looped.get(key),
            "ratio_cpu": t["cpu_ms"] / tf["cpu_ms"],
            "compile_ms": t["first_ms"] - t["ms"],
            "finite": bool(np.all(np.isfinite(g))),
            **common,
        }
        if adjoint is not None:
            rec["adjoint"] = adjoint
        return rec

    rec = record("grad-reverse-3x5", tr, g_rev, model.adjoint, "rev")
    records = [rec]
    if s.sweep:
        scale = max(float(np.max(np.abs(g_swp))), 1e-300)
        rec["vs_reverse_sweep"] = float(np.max(np.abs(g_rev - g_swp)) / scale)
        records.append(record("grad-reverse-3x5-sweep", ts, g_swp, sweep.adjoint, "swp"))
    if s.forward_mode:
        jfw = mm.jit(jax.jacfwd(misfit))
        tj = timed(lambda: jfw(z0), s.repeats)
        g_fwd = np.asarray(tj.pop("out"))
        paired.update(paired_ratios({"jfw": lambda: jfw(z0)}, lambda: fwd(z0), s.repeats))
        paired_looped.update(
            paired_ratios({"jfw": lambda: jfw(z0)}, lambda: fwd_looped(z0), s.repeats)
        )
        scale = max(float(np.max(np.abs(g_fwd))), 1e-300)
        rec["reverse_vs_forward_mode"] = float(np.max(np.abs(g_rev - g_fwd)) / scale)
        records.append(record("grad-forward-3x5", tj, g_fwd, key="jfw"))
    for r in records:
        fw.report.emit(r)
    bench_gradient_processes(fw)


# --------------------------------------------------------------------------- batch
def batch_inputs(B: int, settings: Settings):
    """The batch of :func:`bench_batch`: (scene, stacked materials, e0s, cfg). k_p0
    log-uniform over 0.3-3 times the preset (1.35e4 N/mm), phi_mu 30-36 deg, phi_0
    26-30 deg, e0 0.53-0.70, drawn at random (seed 0)."""
    case = CASES["drained-clean"]
    scene = case.scene(settings)
    rng = np.random.default_rng(0)
    base = case.material()
    mats = batch.stack(
        [
            mm.with_public(base, {"k_p0": k, "phi_mu_deg": mu, "phi_0_deg": p0})
            for k, mu, p0 in zip(
                13500.0 * np.exp(rng.uniform(np.log(0.3), np.log(3.0), B)),
                rng.uniform(30, 36, B),
                rng.uniform(26, 30, B),
                strict=True,
            )
        ]
    )
    e0s = rng.uniform(0.53, 0.70, B)
    return scene, mats, e0s, mm.config_for(scene, base)


BATCH_SHARDED = r"""
import json, os, sys, time
sys.path.insert(0, sys.argv[1])
import run as suite
import jax
from micromech import batch
settings = suite.MODES[sys.argv[2]]
scene, mats, e0s, cfg = suite.batch_inputs(int(sys.argv[3]), settings)
t = suite.timed(lambda: batch.simulate_batch(scene, mats, e0s, cfg), int(sys.argv[4]))
out = t.pop("out")
t["completed"] = int((out["status"][:, -1] == 0).sum())
t["devices"] = len(jax.devices())
print(json.dumps(t))
"""


def bench_batch(fw: Forward) -> None:
    """B parameter sets in one call (:func:`batch_inputs`) on one device, then the same
    batch sharded across one CPU host device per core (a fresh process with
    ``XLA_FLAGS=--xla_force_host_platform_device_count=N``: global configuration, which
    is a user's choice, so it is measured apart)."""
    s = fw.s
    B = s.batch
    scene, mats, e0s, cfg = batch_inputs(B, s)
    repeats = max(2, s.repeats // 5)
    t = timed(lambda: batch.simulate_batch(scene, mats, e0s, cfg), repeats)
    out = t.pop("out")
    ok = int(np.sum(np.asarray(out["status"])[:, -1] == 0))
    single = fw.report.get("forward-drained-default")
    rec = {
        "name": "batch-1024",
        "batch": B,
        **t,
        "compile_ms": t["first_ms"] - t["ms"],
        "ms_per_member": t["ms"] / B,
        "completed": ok,
        "steps": scene.steps,
        "rule": cfg.rule,
        "devices": len(jax.devices()),
    }
    if single:
        rec["speedup_vs_loop"] = B * single["ms"] / t["ms"]
    fw.report.emit(rec)
    cores = os.cpu_count() or 1
    if cores < 2 or s.mode == "tiny":
        return
    flags = os.environ.get("XLA_FLAGS", "") + f" --xla_force_host_platform_device_count={cores}"
    sh = _run_script(
        "sharded batch",
        BATCH_SHARDED,
        (HERE, s.mode, B, repeats),
        {"XLA_FLAGS": flags.strip()},
    )
    fw.report.emit(
        {
            "name": "batch-1024-sharded",
            "batch": B,
            **sh,
            "compile_ms": sh["first_ms"] - sh["ms"],
            "ms_per_member": sh["ms"] / B,
            "speedup_vs_one_device": t["ms"] / sh["ms"],
            "steps": scene.steps,
            "rule": cfg.rule,
            "what": f"batch.simulate_batch sharded over {sh['devices']} CPU host devices",
        }
    )


# --------------------------------------------------------------------------- calibration
def bench_calibration(fw: Forward) -> None:
    """The grout twin experiment: LM (calibrate), scipy least_squares with finite
    differences, and GrainLearning's Bayesian filter (when installed).

    200 steps per test (``calib_steps``), the calibration's own default: at 100 the
    grouted response jumps between branches for tiny parameter changes
    (docs/calibration.md section 5, item 1), and in session 9 LM stopped on such a
    step at loss 480 where the optimum is 422 (identified-parameter error 3.9 % against
    1.8 % at 200 steps; sessions 2-8 ran this benchmark at 100 steps)."""
    import peers

    s = fw.s
    problem = peers.TwinProblem(steps=s.calib_steps, points=s.calib_points, scheme=s.grad_scheme)
    lm = peers.run_lm(problem, max_iter=s.calib_max_iter)
    fw.report.emit({"name": "calibration-grout", **lm})
    if s.mode != "tiny":
        # a second process with JAX's persistent compilation cache filled by a first:
        # trace and lowering remain, the XLA compile is read; then with the compiled
        # program kept too (calibrate.program_cache: what `micromech calibrate`, which
        # switches both on, sees from its second run with the same shapes), nothing is
        # traced
        args = (s.calib_steps, s.calib_points, s.grad_scheme, s.calib_max_iter)
        with tempfile.TemporaryDirectory() as cache:
            env = {"JAX_COMPILATION_CACHE_DIR": cache}
            _run_script("calibration", CALIBRATION, args, env)  # fills the cache
            cached = _run_script("calibration", CALIBRATION, args, env)
        with tempfile.TemporaryDirectory() as cache:  # (a program JAX's cache served is
            env = {"JAX_COMPILATION_CACHE_DIR": cache}  # not kept: program_cache)
            programs = (*args, os.path.join(cache, "programs"))
            _run_script("calibration", CALIBRATION, programs, env)  # keeps the program
            loaded = _run_script("calibration", CALIBRATION, programs, env)
        cached["what"] = "calibration-grout in a second process, persistent cache filled"
        cached["method"] = "calibrate.optimise lm, persistent cache filled"
        fw.report.emit({"name": "calibration-grout-cached", **cached})
        loaded["what"] = (
            "calibration-grout in a later process, the compiled program kept "
            "(calibrate.program_cache, as micromech calibrate does)"
        )
        loaded["method"] = "calibrate.optimise lm, compiled program loaded"
        fw.report.emit({"name": "calibration-grout-program-cache", **loaded})
    if s.mode == "full":
        fw.report.emit({"name": "calibration-command", **_calibration_command()})
    try:
        sp = peers.run_scipy(problem, max_nfev=s.scipy_max_nfev)
        fw.report.emit({"name": "calibration-scipy-fd", **sp})
    except ImportError as exc:
        fw.report.emit({"name": "calibration-scipy-fd", "skipped": f"scipy not installed ({exc})"})
    try:
        gl = peers.run_grainlearning(problem, iterations=s.gl_iterations, samples=s.gl_samples)
    except RuntimeError as exc:  # the peer's own failure must not end the suite
        last = str(exc).strip().splitlines()[-1] if str(exc).strip() else repr(exc)
        gl = {"skipped": f"GrainLearning failed on these settings: {last}", "failed": True}
    if "skipped" not in gl and lm.get("evaluations"):
        gl["evaluations_ratio_to_lm"] = gl["evaluations"] / lm["evaluations"]
    fw.report.emit({"name": "calibration-grainlearning", **gl})


def _calibration_command() -> dict:
    """The whole ``micromech calibrate data/twin/calibrate.toml`` (the shipped twin: 400
    steps, the LM fit, its profile rounds of delta_b and the model-error check) in fresh
    processes without a compilation cache, with one worker and with the default number
    (the profile's refits in threads: docs/calibration.md, "Profiles on several cores"),
    one after the other; the times from each result's ``wall_s`` and ``compile_s``."""
    config = REPO / "data" / "twin" / "calibrate.toml"
    runs = {}
    with tempfile.TemporaryDirectory() as where:
        for label, extra in (("one", ["--workers", "1"]), ("default", [])):
            out = Path(where) / f"{label}.json"
            cmd = [sys.executable, "-m", "micromech", "calibrate", str(config), "--out", str(out)]
            cmd += ["--no-compile-cache", "--quiet", *extra]
            proc = subprocess.run(cmd, capture_output=True, text=True, cwd=REPO, timeout=900)
            if proc.returncode != 0:
                return {"skipped": f"micromech calibrate failed: {proc.stderr[-500:]}"}
            runs[label] = json.loads(out.read_text())
    one, default = runs["one"], runs["default"]
    return {
        "ms": 1e3 * default["wall_s"],
        "compile_ms": 1e3 * default["compile_s"],
        "after_compile_ms": 1e3 * (default["wall_s"] - default["compile_s"]),
        "workers": default["workers"],
        "ms_one_worker": 1e3 * one["wall_s"],
        "after_compile_ms_one_worker": 1e3 * (one["wall_s"] - one["compile_s"]),
        "ratio_one_worker": (one["wall_s"] - one["compile_s"])
        / (default["wall_s"] - default["compile_s"]),
        "evaluations": default["evaluations"],
        "same_result": one["loss"] == default["loss"]
        and one["evaluations"] == default["evaluations"],
        "what": "micromech calibrate data/twin/calibrate.toml, fresh process, no cache",
    }


# --------------------------------------------------------------------------- profile
def _lapack_solve_mixed(D, b, vol, A_s, A_e, y1, y2):
    """The step's 2k x 2k mixed-control system assembled and solved by LAPACK (what the
    integrator did before ``micromech._linalg.solve_mixed``)."""
    k = D.shape[0]
    top = jnp.concatenate([-D, jnp.eye(k, dtype=D.dtype) - jnp.outer(b, vol)], axis=1)
    M = jnp.concatenate([top, jnp.concatenate([A_s, A_e], axis=1)], axis=0)
    x = jnp.linalg.solve(M, jnp.concatenate([y1, y2]))
    return x[:k], x[k:]


# variant -> (Config fields, replacement of integrator.solve_mixed, of integrator.contract)
PROFILE_VARIANTS = {
    "heun": ({"scheme": "heun"}, None, None),
    "euler": ({"scheme": "euler"}, None, None),
    "heun-looped": ({"scheme": "heun", "unroll": False}, None, None),
    "euler-looped": ({"scheme": "euler", "unroll": False}, None, None),
    "heun-no-correction": ({"scheme": "heun", "correct": False}, None, None),
    "heun-no-bender": ({"scheme": "heun", "bender": False}, None, None),
    "heun-lapack-solve": ({"scheme": "heun"}, _lapack_solve_mixed, None),
    "heun-einsum": ({"scheme": "heun"}, None, jnp.einsum),
    "heun-lapack-solve-einsum": ({"scheme": "heun"}, _lapack_solve_mixed, jnp.einsum),
}


def bench_profile(fw: Forward) -> None:
    """Where the forward time goes: the default drained triaxial under variants of the
    integrator: the step's looped program for the value (``Config.unroll=False``, what
    the derivatives take), without the consistency correction or the bender G, and with the
    closed-form block solve and fused contractions of ``micromech._linalg`` swapped back
    to the LAPACK solve of the assembled system and ``jnp.einsum`` (for this process
    only; the library's files are untouched), timed interleaved (rounds over all
    variants; ``ms_min`` is the steadiest number)."""
    from micromech import integrator as itg

    simulate_mod = sys.modules["micromech.simulate"]
    case = CASES["drained-clean"]
    scene = case.scene(fw.s)
    mat = case.material()
    real = (itg.solve_mixed, itg.contract)
    compiled = {}
    try:
        for name, (cfg_kw, solve, einsum) in PROFILE_VARIANTS.items():
            itg.solve_mixed = solve or real[0]
            itg.contract = einsum or real[1]
            jax.clear_caches()
            cfg = itg.Config(rule=DEFAULT_RULE, **cfg_kw)
            sigma0, controls = simulate_mod._arrays(scene, cfg, jnp.float64)
            args = (sigma0, controls, jnp.asarray(case.e0), mat)
            n_lines = len(
                str(
                    jax.make_jaxpr(lambda *a, c=cfg: simulate_mod._run(*a, cfg=c))(*args)
                ).splitlines()
            )
            t0, c0 = time.perf_counter(), time.process_time()
            exe = simulate_mod._run.lower(*args, cfg=cfg).compile()
            compile_ms = 1e3 * (time.perf_counter() - t0)
            compile_cpu_ms = 1e3 * (time.process_time() - c0)
            hlo = exe.as_text()
            sigma = np.asarray(jax.block_until_ready(exe(*args)).sigma)
            compiled[name] = (
                exe,
                args,
                sigma,
                {
                    "jaxpr_lines": n_lines,
                    "hlo_lines": hlo.count("\n"),
                    "fusions": hlo.count(" fusion("),
                    "dots": hlo.count(" dot("),
                    "lapack_calls": hlo.count("custom-call("),
                    "while_loops": hlo.count(" while("),
                    "compile_ms": compile_ms,
                    "compile_cpu_ms": compile_cpu_ms,
                },
            )
    finally:
        itg.solve_mixed, itg.contract = real
        jax.clear_caches()
    times = {n: [] for n in compiled}
    for _ in range(max(3, 3 * fw.s.repeats)):
        for n, (exe, args, _, _) in compiled.items():
            t0 = time.perf_counter()
            jax.block_until_ready(exe(*args))
            times[n].append(1e3 * (time.perf_counter() - t0))
    base = min(times["heun"])
    for n, (_, _, sigma, info) in compiled.items():
        same = compiled["euler" if n.startswith("euler") else "heun"][2]
        fw.report.emit(
            {
                "name": f"profile-{n}",
                "ms": statistics.median(times[n]),
                "ms_min": min(times[n]),
                "us_per_step": 1e3 * min(times[n]) / scene.steps,
                "relative_to_heun": min(times[n]) / base,
                "steps": scene.steps,
                "max_sigma_change": float(np.max(np.abs(sigma - same))),
                **info,
            }
        )


# --------------------------------------------------------------------------- plots
def pareto(points):
    """Indices of the non-dominated (time, error) points, by increasing time."""
    order = sorted(range(len(points)), key=lambda i: (points[i][0], points[i][1]))
    front, best = [], math.inf
    for i in order:
        if points[i][1] < best:
            front.append(i)
            best = points[i][1]
    return front


def plot_all(records: list[dict], out: Path) -> list[str]:
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    written = []
    by_name = {r["name"]: r for r in records}
    scenes_seen = sorted(
        {
            r["scene"]
            for r in records
            if r.get("scene") and (r["name"].startswith("rule-") or r["name"].startswith("steps-"))
        }
    )
    for key in scenes_seen:
        fig, axes = plt.subplots(1, 2, figsize=(13, 5.2), sharex=True)
        panels = (
            (axes[0], "error", "error (%): max of RMS q, RMS eps_v (or u), peak q"),
            (axes[1], "error_q", "RMS error of q (% of peak q)"),
        )
        for ax, field, label in panels:
            _pareto_panel(ax, records, by_name, key, field)
            ax.set_ylabel(label)
        axes[0].legend(fontsize=8)
        fig.suptitle(
            f"{key} triaxial: warm run time (median; bar to the fastest call) against error"
        )
        path = out / f"pareto-{key}.png"
        _save(fig, path)
        plt.close(fig)
        written.append(path.name)
    cal = [
        by_name.get(n)
        for n in ("calibration-grout", "calibration-scipy-fd", "calibration-grainlearning")
    ]
    cal = [r for r in cal if r and r.get("evaluations") and r.get("error") is not None]
    if cal:
        fig, ax = plt.subplots(figsize=(6.5, 4.5))
        for r in cal:
            ax.scatter(r["evaluations"], 100 * max(r["error"], 1e-6), s=60, zorder=3)
            ax.annotate(
                f"{r['name']} ({r['ms'] / 1e3:.1f} s)",
                (r["evaluations"], 100 * max(r["error"], 1e-6)),
                fontsize=8,
                xytext=(4, 4),
                textcoords="offset points",
            )
        ax.set_xscale("log")
        ax.set_yscale("log")
        ax.set_xlabel("model evaluations")
        ax.set_ylabel("parameter error (%, RMS relative)")
        ax.set_title("grout twin calibration: cost against parameter error")
        ax.grid(True, which="both", alpha=0.3)
        path = out / "pareto-calibration.png"
        _save(fig, path)
        plt.close(fig)
        written.append(path.name)
    return written


def _pareto_panel(ax, records, by_name, key, field) -> None:
    """Rules (circles: axisymmetric, squares: 3D), steps per scheme (lines), the default
    and the NumPy baseline; the dotted line is the Pareto front of all points."""
    from matplotlib.ticker import NullFormatter

    pts = []

    def point(r, fmt, **kw):
        y = 100 * r[field]
        lo = r.get("ms_min") or r["ms"]
        ax.errorbar(r["ms"], y, xerr=[[r["ms"] - lo], [0]], fmt=fmt, capsize=0, **kw)
        pts.append((r["ms"], r[field]))

    for r in records:
        if r["name"].startswith(f"rule-{key}-") and r.get(field):
            three_d = not r["rule"].startswith("axisym")
            color = "tab:purple" if three_d else "tab:blue"
            point(r, "s" if three_d else "o", color=color, zorder=3)
            ax.annotate(
                r["rule"],
                (r["ms"], 100 * r[field]),
                fontsize=7,
                xytext=(3, 3),
                textcoords="offset points",
            )
    for scheme, color in (("euler", "tab:orange"), ("heun", "tab:green")):
        st = [r for r in records if r["name"].startswith(f"steps-{key}-{scheme}-")]
        st = sorted((r for r in st if r.get(field)), key=lambda r: r["steps"])
        if st:
            label = f"{DEFAULT_RULE}, {scheme}, {st[0]['steps']}-{st[-1]['steps']} steps"
            ax.plot(
                [r["ms"] for r in st], [100 * r[field] for r in st], "-^", color=color, label=label
            )
            pts += [(r["ms"], r[field]) for r in st]
            for r in (st[0], st[-1]):
                ax.annotate(
                    str(r["steps"]),
                    (r["ms"], 100 * r[field]),
                    fontsize=7,
                    xytext=(3, -9),
                    textcoords="offset points",
                    color=color,
                )
    marks = [(by_name.get(FORWARD_NAMES.get(key, "")), "k*", "JAX default")]
    if key == "drained-clean":
        marks.append((by_name.get("forward-numpy-baseline"), "rX", "NumPy baseline (74, Euler)"))
    for r, fmt, lab in marks:
        if r and r.get(field):
            point(r, fmt, markersize=13, label=lab, zorder=4)
    if pts:
        front = pareto(pts)
        ax.step(
            [pts[i][0] for i in front],
            [100 * pts[i][1] for i in front],
            "k:",
            where="post",
            alpha=0.6,
            label="Pareto front",
        )
    ax.axhline(0.5, color="gray", lw=0.8, ls="--")
    ax.set_xscale("log")
    ax.set_yscale("log")
    ax.xaxis.set_minor_formatter(NullFormatter())
    ax.set_xlabel("warm run time (ms)")
    ax.grid(True, which="both", alpha=0.3)


def _save(fig, path: Path) -> None:
    fd, tmp = tempfile.mkstemp(prefix=".tmp-", suffix=".png", dir=path.parent)
    os.close(fd)
    try:
        fig.savefig(tmp, dpi=110, bbox_inches="tight", format="png")
        os.chmod(tmp, 0o644)
        os.replace(tmp, path)
    except BaseException:
        if os.path.exists(tmp):
            os.unlink(tmp)
        raise


# --------------------------------------------------------------------------- tables
def _f(x, digits=3):
    if x is None:
        return "-"
    if isinstance(x, bool):
        return "yes" if x else "no"
    if isinstance(x, int):
        return str(x)
    return f"{x:.0f}" if abs(x) >= 100 else f"{x:.{digits}g}"


def _pct(x):
    return "-" if x is None else f"{100 * x:.3g}"


def _table(header, rows) -> str:
    lines = ["| " + " | ".join(header) + " |", "|" + "---|" * len(header)]
    lines += ["| " + " | ".join(str(c) for c in row) + " |" for row in rows]
    return "\n".join(lines)


def merge_summaries(docs: list[dict]) -> dict:
    """Several summary.json documents as one (the first's settings and machine): a
    benchmark that a later run measured again replaces the earlier line in its place,
    new ones are appended, and the distinct commands are joined. So a rerun of some
    groups updates a full run's tables instead of adding a second row for each."""
    merged = dict(docs[0])
    by_name: dict[str, dict] = {}
    for doc in docs:
        for rec in doc["benchmarks"]:
            by_name[rec["name"]] = rec  # (dicts keep the first position of a key)
    merged["benchmarks"] = list(by_name.values())
    commands = list(dict.fromkeys(doc["command"] for doc in docs))
    merged["command"] = "` and `".join(commands)
    return merged


def tables(summary: dict) -> str:
    """The Markdown tables of docs/performance.md, from a summary.json."""
    recs = summary["benchmarks"]
    by = {r["name"]: r for r in recs}
    m = summary["machine"]
    out = [
        f"Run: `{summary['command']}` ({summary['mode']} mode, {summary['wall_s'] / 60:.0f} "
        f"min), {m['cpu']}, {m['cores']} cores, no GPU, jax {m['jax']}; load average at the "
        f"end {', '.join(f'{x:.1f}' for x in m['load_average'] or [])}."
    ]

    def t(name):
        return by.get(name) or {}

    fwd, base = t("forward-drained-default"), t("forward-numpy-baseline")
    grad, first, b = t("grad-reverse-3x5"), t("first-call"), t("batch-1024")
    sweep = t("grad-reverse-3x5-sweep")
    gp = t("grad-reverse-3x5-processes")
    bs = t("batch-1024-sharded")
    cal, gl = t("calibration-grout"), t("calibration-grainlearning")
    cached = t("first-call-cached")
    gl_text = (
        ("skipped: " + gl["skipped"])
        if "skipped" in gl
        else (
            f"{_f(gl.get('evaluations'))} evaluations, parameter error {_pct(gl.get('error'))} % "
            f"(identified parameters {_pct(gl.get('error_identified'))} %)"
        )
    )
    head = [
        (
            "forward drained triaxial, default settings: warm time",
            "< 2 ms",
            f"{_f(fwd.get('ms'))} ms (fastest {_f(fwd.get('ms_min'))}, "
            f"CPU {_f(fwd.get('cpu_ms'))})",
        ),
        (
            "... its error",
            "< 0.5 %",
            f"{_pct(fwd.get('error'))} % (q {_pct(fwd.get('error_q'))}, "
            f"eps_v {_pct(fwd.get('error_v'))}, peak {_pct(fwd.get('error_peak'))})",
        ),
        (
            "speed-up over the NumPy baseline at equal or better error",
            ">= 40x",
            f"{_f(base.get('speedup_jax_default'))}x (fastest calls "
            f"{_f(base.get('speedup_jax_default_min'))}x, CPU "
            f"{_f(base.get('speedup_jax_default_cpu'))}x); baseline error "
            f"{_pct(base.get('error'))} %",
        ),
        (
            "reverse-mode gradient, 3 tests x 5 parameters, over the forward",
            "< 5x",
            f"{_f(grad.get('ratio'))}x (paired {_f(grad.get('ratio_paired'))}x, fastest "
            f"{_f(grad.get('ratio_min'))}x, CPU {_f(grad.get('ratio_cpu'))}x; "
            f"{grad.get('adjoint', '?')} adjoint); "
            f"reverse sweep {_f(sweep.get('ratio'))}x"
            + (
                f"; paired in {gp.get('processes')} fresh processes each: "
                f"{', '.join(_f(x) for x in gp.get('ratios_paired', []))}x, "
                f"one thread {', '.join(_f(x) for x in gp.get('ratios_paired_one_thread', []))}x"
                if gp
                else ""
            ),
        ),
        (
            "first call (compile included)",
            "< 3 s",
            f"{_f(first.get('ms'))} ms; with a filled persistent cache {_f(cached.get('ms'))} ms; "
            f"the program kept {_f(t('first-call-program-cache').get('ms'))} ms "
            f"(import {_f(first.get('import_ms'))} ms apart)",
        ),
        (
            "1024 parameter sets in one batch",
            "< 1 s",
            f"{_f(b.get('ms'))} ms (fastest {_f(b.get('ms_min'))}) on one device"
            + (
                f"; sharded over {bs.get('devices')} CPU host devices {_f(bs.get('ms'))} ms "
                f"(fastest {_f(bs.get('ms_min'))})"
                if bs
                else ""
            ),
        ),
        (
            "grout calibration, 3 tests, 5 parameters, compile included",
            "< 5 s",
            f"{_f(cal.get('ms'))} ms ({_f(cal.get('compile_ms'))} ms compiling), "
            f"{_f(cal.get('evaluations'))} evaluations, parameter error {_pct(cal.get('error'))} % "
            f"(identified parameters {_pct(cal.get('error_identified'))} %); with a filled "
            f"persistent cache {_f(t('calibration-grout-cached').get('ms'))} ms; with the "
            f"compiled program kept {_f(t('calibration-grout-program-cache').get('ms'))} ms",
        ),
        ("... against the Bayesian filter", ">= 10x fewer evaluations, better error", gl_text),
    ]
    out += ["### Targets", _table(["what", "target", "measured"], head)]
    rows = []
    for key, name in FORWARD_NAMES.items():
        r, ref = t(name), t(f"reference-{key}")
        if r:
            rows.append(
                [
                    key,
                    r.get("rule"),
                    r.get("scheme"),
                    r.get("steps"),
                    _f(r.get("ms")),
                    _f(r.get("ms_min")),
                    _pct(r.get("error")),
                    _pct(r.get("error_q")),
                    _pct(r.get("error_v")),
                    _pct(r.get("error_peak")),
                    r.get("status"),
                    _pct(ref.get("error")),
                ]
            )
    out += [
        "### Forward runs at the default settings",
        _table(
            [
                "scene",
                "rule",
                "scheme",
                "steps",
                "ms",
                "ms min",
                "error %",
                "q %",
                "eps_v/u %",
                "peak %",
                "status",
                "reference check %",
            ],
            rows,
        ),
    ]
    scenes_seen = list(dict.fromkeys(r["scene"] for r in recs if r["name"].startswith("rule-")))
    for key in scenes_seen:
        rows = [
            [
                r["rule"],
                _f(r.get("ms")),
                _f(r.get("ms_min")),
                _pct(r.get("error")),
                _pct(r.get("error_q")),
                _pct(r.get("error_v")),
                _pct(r.get("error_peak")),
                r.get("status"),
            ]
            for r in recs
            if r["name"].startswith(f"rule-{key}-")
        ]
        out += [
            f"### Orientation rules, {key} (default steps, Heun)",
            _table(
                ["rule", "ms", "ms min", "error %", "q %", "eps_v/u %", "peak %", "status"], rows
            ),
        ]
    for key in dict.fromkeys(r["scene"] for r in recs if r["name"].startswith("steps-")):
        rows = [
            [
                r["scheme"],
                r["steps"],
                _f(r.get("ms")),
                _f(r.get("ms_min")),
                _pct(r.get("error")),
                _pct(r.get("error_time")),
            ]
            for r in recs
            if r["name"].startswith(f"steps-{key}-")
        ]
        rule = next(r["rule"] for r in recs if r["name"].startswith(f"steps-{key}-"))
        out += [
            f"### Steps and scheme, {key} ({rule}; error_time: against {rule} "
            "extrapolated from the reference's steps)",
            _table(["scheme", "steps", "ms", "ms min", "error %", "error_time %"], rows),
        ]
    rows = []
    for r in recs:
        if r["name"].startswith("forward-numpy-baseline"):
            same = t(f"forward-jax-74-euler-{r['steps']}")
            rows.append(
                [
                    r["steps"],
                    _f(r.get("ms")),
                    _f(r.get("cpu_ms")),
                    _pct(r.get("error")),
                    _f(same.get("ms")),
                    _f(same.get("cpu_ms")),
                    _f(r.get("speedup_jax_same_settings")),
                    _f(r.get("speedup_jax_default")),
                    _f(r.get("speedup_jax_default_cpu")),
                ]
            )
    out += [
        "### NumPy baseline (74 points, Euler) against JAX",
        _table(
            [
                "steps",
                "NumPy ms",
                "NumPy CPU ms",
                "error %",
                "JAX same settings ms",
                "JAX same CPU ms",
                "speed-up same settings",
                "speed-up vs JAX default",
                "same, CPU time",
            ],
            rows,
        ),
    ]
    rows = []
    for name in ("grad-reverse-3x5", "grad-reverse-3x5-sweep", "grad-forward-3x5"):
        r = t(name)
        if r:
            rows.append(
                [
                    name + (f" ({r['adjoint']} adjoint)" if r.get("adjoint") else ""),
                    _f(r.get("forward_ms")),
                    _f(r.get("ms")),
                    _f(r.get("ratio")),
                    _f(r.get("ratio_paired")),
                    _f(r.get("ratio_paired_looped")),
                    _f(r.get("ratio_min")),
                    _f(r.get("ratio_cpu")),
                    _f(r.get("compile_ms")),
                    _f(r.get("forward_compile_ms")),
                ]
            )
    out += [
        "### Gradients of the 3-test misfit w.r.t. 5 grout parameters",
        _table(
            [
                "mode",
                "forward ms",
                "gradient ms",
                "ratio",
                "ratio (paired)",
                "ratio (paired) to the looped forward",
                "ratio (fastest)",
                "ratio (CPU)",
                "compile ms",
                "forward compile ms",
            ],
            rows,
        ),
    ]
    rows = [
        [n, _f(t(n).get("ms")), _f(t(n).get("import_ms")), _f(t(n).get("process_ms"))]
        for n in ("first-call", "first-call-cached", "first-call-program-cache")
        if t(n)
    ]
    out += [
        "### First call in a fresh process",
        _table(["name", "first simulate ms", "import ms", "whole process ms"], rows),
    ]
    if b:
        out += [
            "### Batch",
            _table(
                [
                    "members",
                    "devices",
                    "ms",
                    "ms min",
                    "compile ms",
                    "ms per member",
                    "speed-up vs a loop",
                    "completed",
                ],
                [
                    [
                        r.get("batch"),
                        r.get("devices"),
                        _f(r.get("ms")),
                        _f(r.get("ms_min")),
                        _f(r.get("compile_ms")),
                        _f(r.get("ms_per_member")),
                        _f(r.get("speedup_vs_loop")),
                        r.get("completed"),
                    ]
                    for r in (b, bs)
                    if r
                ],
            ),
        ]
    rows = []
    for name in (
        "calibration-grout",
        "calibration-grout-cached",
        "calibration-grout-program-cache",
        "calibration-scipy-fd",
        "calibration-grainlearning",
    ):
        r = t(name)
        if "skipped" in r:
            rows.append([name, "skipped", r["skipped"], "", "", "", ""])
        elif r:
            rows.append(
                [
                    name,
                    r.get("method"),
                    _f(r.get("ms")),
                    _f(r.get("evaluations")),
                    _pct(r.get("error")),
                    _pct(r.get("error_identified")),
                    _f(r.get("loss")),
                ]
            )
    out += [
        "### Grout twin calibration",
        _table(
            [
                "name",
                "method",
                "ms (compile included)",
                "evaluations",
                "parameter error % (all 5)",
                "error % (identified 4)",
                "loss",
            ],
            rows,
        ),
    ]
    cmd = t("calibration-command")
    if cmd and "skipped" not in cmd:
        out += [
            "### The whole calibrate command on the twin (fit, profiles, model-error check)",
            _table(
                ["workers", "ms", "compile ms", "after the compile ms", "evaluations"],
                [
                    [1, _f(cmd["ms_one_worker"]), "", _f(cmd["after_compile_ms_one_worker"]), ""],
                    [
                        cmd["workers"],
                        _f(cmd["ms"]),
                        _f(cmd["compile_ms"]),
                        _f(cmd["after_compile_ms"]),
                        cmd["evaluations"],
                    ],
                ],
            ),
        ]
    rows = [
        [
            r["name"][len("profile-") :],
            _f(r.get("ms_min")),
            _f(r.get("us_per_step")),
            _f(r.get("relative_to_heun")),
            r.get("fusions"),
            r.get("dots"),
            r.get("lapack_calls"),
            r.get("while_loops"),
            _f(r.get("compile_cpu_ms")),
            _f(r.get("max_sigma_change")),
        ]
        for r in recs
        if r["name"].startswith("profile-")
    ]
    if rows:
        out += [
            "### Integrator variants (profile)",
            _table(
                [
                    "variant",
                    "ms min",
                    "us/step",
                    "time vs heun",
                    "fusions",
                    "dots",
                    "LAPACK calls",
                    "while loops",
                    "compile CPU ms",
                    "max change of sigma (MPa)",
                ],
                rows,
            ),
        ]
    return "\n\n".join(out) + "\n"


# --------------------------------------------------------------------------- main
BENCHMARKS = {
    "forward": bench_forward,
    "baseline": bench_baseline,
    "first-call": bench_first_call,
    "gradients": bench_gradients,
    "batch": bench_batch,
    "calibration": bench_calibration,
    "rules": bench_rules,
    "steps": bench_steps,
    "float32": bench_float32,
    "profile": bench_profile,
}


def main(argv=None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    mode = ap.add_mutually_exclusive_group()
    mode.add_argument("--quick", action="store_true", help="shorter studies")
    mode.add_argument("--tiny", action="store_true", help="smoke run of every benchmark")
    ap.add_argument("--out", default="out/benchmarks", help="output directory")
    ap.add_argument(
        "--only", default=None, help=f"comma-separated groups, of: {', '.join(BENCHMARKS)}"
    )
    ap.add_argument("--repeats", type=int, default=None, help="timed repeats per benchmark")
    ap.add_argument(
        "--tables",
        metavar="SUMMARY",
        help="print the Markdown tables of a summary.json (or several, merged) and exit",
        nargs="+",
    )
    args = ap.parse_args(argv)
    if args.tables:
        print(tables(merge_summaries([json.loads(Path(p).read_text()) for p in args.tables])))
        return 0
    settings = MODES["tiny" if args.tiny else "quick" if args.quick else "full"]
    if args.repeats is not None:
        if args.repeats < 1:
            ap.error(f"--repeats={args.repeats} must be >= 1")
        settings = replace(settings, repeats=args.repeats)
    groups = list(settings.groups)
    if args.only:
        groups = [g.strip() for g in args.only.split(",") if g.strip()]
        unknown = [g for g in groups if g not in BENCHMARKS]
        if unknown:
            ap.error(f"--only: unknown group(s) {unknown}; allowed: {', '.join(BENCHMARKS)}")
    if args.tiny:
        # a smoke run, whose timings mean nothing: every program of this process at XLA
        # optimisation level 0 (about half the compile; the fresh processes it starts,
        # first-call and the cached calibration, compile as a user's would)
        from micromech import _compile

        _compile.CPU_OPTIONS["xla_backend_optimization_level"] = 0
    out = Path(args.out)
    out.mkdir(parents=True, exist_ok=True)
    report = Report()
    fw = Forward(settings, report)
    t0 = time.perf_counter()
    failures = {}
    for g in groups:
        try:
            BENCHMARKS[g](fw)
        except Exception as exc:  # one broken benchmark must not hide the others
            failures[g] = f"{type(exc).__name__}: {exc}"
            print(f"# benchmark group {g!r} failed: {failures[g]}", file=sys.stderr, flush=True)
    missing = [n for n in REQUIRED if report.get(n) is None]
    if not args.only:
        for n in missing:
            report.emit(
                {
                    "name": n,
                    "skipped": "its benchmark group failed: " + "; ".join(failures.values()),
                }
            )
    plots = plot_all(report.records, out)
    summary = {
        "mode": settings.mode,
        "settings": asdict(settings),
        "machine": machine(),
        "wall_s": time.perf_counter() - t0,
        "failures": failures,
        "command": "python benchmarks/run.py " + " ".join(argv or sys.argv[1:]),
        "plots": plots,
        "benchmarks": report.records,
    }
    write_json_atomic(out / "summary.json", summary)
    return 1 if failures else 0


if __name__ == "__main__":
    raise SystemExit(main())
