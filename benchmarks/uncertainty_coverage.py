"""Coverage of the calibration's reported uncertainty on the grout twin: R noise draws.

    python benchmarks/uncertainty_coverage.py [--replicates 30] [--seed 0] [--steps 100]
        [--points 100] [--noise 0.01] [--no-profile] [--multistart auto|N] [--out FILE.jsonl]
    python benchmarks/uncertainty_coverage.py --from FILE.jsonl   # statistics only

The problem is ``calibrate.twin``'s (three drained triaxial compressions of grouted
sand, 100, 300 and 800 kPa, q, eps_v and G at ``--points`` strains, the five grout
parameters fitted from the start 40 % off the truth), at small settings (``--steps``
100, the calibration's default rule axisym-32). The model's clean paths at the truth
are simulated once; each replicate adds its own Gaussian noise (``--noise`` times each
series' largest magnitude, the twin's noise model; replicate k draws from
``SeedSequence(seed).spawn(R)[k]``, so its data do not depend on R) and is calibrated
by :func:`calibrate.cli.run_config`, what ``micromech calibrate`` runs: LM from the
start, the profiles of the parameters found unidentifiable and the widening of the
others' errors (``--no-profile``: without), no discretisation check (the data are
simulated at the fit's own settings). Every replicate's objective has the same shapes,
so the one compiled residuals-and-Jacobian program is reused (the data are its
arguments); the summary says how many programs were compiled.

Per replicate one JSON line (``"kind": "replicate"``, with ``--out`` also written to a
file): estimate, ``std``, ``std_conditional``, ``std_z``, ``interval``, status,
profile bounds. Then per parameter a line (``"kind": "parameter"``): the replicates
with a standard error, the empirical SD of the estimates in z (log of the value) and in
the parameter's unit, the median reported standard error in both (widened, and
conditional), their ratio with its sampling uncertainty (``1 / sqrt(2 (n - 1))``
relative, normal estimates), the mean error in z, and the coverage of the truth by the
reported errors: ``|z - z_true| <= k std_z`` for k = 1 and 2 (what ``std`` says; the
nominal 0.683 and 0.954), by the reported ``interval`` (for a profiled parameter its
95 % profile bounds, nominal 0.95) and by the conditional errors, each with its
binomial standard error ``sqrt(p (1 - p) / n)``; the same for the subsets ``near`` (no
far local minimum: residual variance within four sampling SDs of 1) and, of those,
``near_delta_b_low`` and ``near_delta_b_high`` (delta_b below or above 1e-5 mm). A last
line (``"kind": "summary"``) gives the settings, the counts and the time.
"""

from __future__ import annotations

import argparse
import json
import math
import sys
import tempfile
import time
from pathlib import Path

import jax

jax.config.update("jax_enable_x64", True)  # a command: float64, as the suite

import numpy as np  # noqa: E402

sys.path.insert(0, str(Path(__file__).resolve().parents[1]))

from calibrate import objective as objective_mod  # noqa: E402
from calibrate import twin  # noqa: E402
from calibrate.cli import run_config  # noqa: E402
from calibrate.config import load_config  # noqa: E402
from calibrate.data import LabTest, write_csv  # noqa: E402
from calibrate.transforms import Transform  # noqa: E402
from micromech._atomic import atomic_write  # noqa: E402

NOMINAL = {1: 0.6827, 2: 0.9545}
#: delta_b (mm) below which the twin's profile of it is flat (docs/calibration.md)
DELTA_B_LOW = 1e-5


def _noisy(clean: list[LabTest], noise: float, rng) -> list[LabTest]:
    """The twin's noise model (``calibrate.twin.twin_tests``) on the clean tests."""
    out = []
    for t in clean:
        cols = {"eps_axial_pct": t.columns["eps_axial_pct"]}
        for c in twin.COLUMNS:
            y = np.asarray(t.columns[c], float)
            cols[c] = y + noise * np.max(np.abs(y)) * rng.standard_normal(y.shape)
        out.append(LabTest(t.name, cols, {**t.meta, "noise_fraction": noise}))
    return out


def _starts(text: str):
    """``--multistart``: ``auto`` or an integer >= 1."""
    if text == "auto":
        return text
    try:
        n = int(text)
    except ValueError:
        n = 0
    if n < 1:
        raise argparse.ArgumentTypeError(
            f"{text!r} is not allowed; it must be an integer >= 1 or auto"
        )
    return n


def replicate(
    folder: Path, toml: Path, tests: list[LabTest], profile: bool, multistart="auto"
) -> dict:
    """One calibration of ``tests`` as ``micromech calibrate`` runs it (``multistart``
    starts: ``[options] multistart``, in threads as the command runs them); its record."""
    for t in tests:
        write_csv(folder / f"{t.name}.csv", t)
    cfg = load_config(toml)
    cfg.options["discretisation_check"] = False
    cfg.options["profile"] = profile
    cfg.options["multistart"] = multistart
    t0 = time.perf_counter()
    doc = run_config(cfg, str(folder / "result.json"), progress=None, warn=lambda text: None)
    keys = ("values", "std", "std_conditional", "std_z", "interval", "status")
    rec = {k: doc[k] for k in keys}
    rec["profiles"] = {p["name"]: [p["lower"], p["upper"]] for p in doc.get("profiles", [])}
    for k in ("loss", "residual_variance", "dof", "iterations", "evaluations", "converged"):
        rec[k] = doc[k]
    rec["at_optimum"] = doc["at_optimum"]
    rec["message"] = doc["message"]
    rec["starts"] = len(doc["starts"])  # (multistart "auto": 1, or 4 above the noise)
    rec["compile_s"] = doc["compile_s"]
    rec["wall_s"] = time.perf_counter() - t0
    return rec


def _fraction(hits: list[bool]) -> dict:
    n = len(hits)
    if n == 0:
        return {"p": None, "se": None, "n": 0}
    p = sum(hits) / n
    return {"p": p, "se": math.sqrt(p * (1.0 - p) / n), "n": n}


def _inside(truth: float, interval) -> bool:
    lo, hi = interval
    return (lo is None or lo <= truth) and (hi is None or truth <= hi)


def far_minimum(rec: dict) -> bool:
    """Whether a fit ended in a far local minimum: its residual variance is more than
    four of its sampling standard deviations (``sqrt(2 / dof)``) above 1, the noise
    level the twin's data carry by construction (the objective's default noise, 1 % of
    each series' peak, is the twin's)."""
    return rec["residual_variance"] > 1.0 + 4.0 * math.sqrt(2.0 / rec["dof"])


def _stats(name: str, i: int, records: list[dict], tr: Transform) -> dict:
    """Spread, reported errors and coverage of ``name`` over ``records`` (those with a
    standard error)."""
    truth = twin.TRUTH[name]
    z_true = float(tr.to_z([twin.TRUTH[n] for n in tr.names])[i])
    with_std = [rec for rec in records if rec["std"][name] is not None]
    n = len(with_std)
    line = {"n": n}
    if n < 2:
        return line
    z = np.array([tr.to_z([rec["values"][nn] for nn in tr.names])[i] for rec in with_std])
    sz = np.array([rec["std_z"][name] for rec in with_std])
    values = np.array([rec["values"][name] for rec in with_std])
    se = np.array([rec["std"][name] for rec in with_std])
    # the conditional std in z: std_conditional / |dtheta/dz| (the same factor as std's)
    sz_c = np.array(
        [
            rec["std_conditional"][name] / rec["std"][name] * rec["std_z"][name]
            if rec["std_conditional"][name] is not None
            else math.inf
            for rec in with_std
        ]
    )
    sd_z = float(np.std(z, ddof=1))
    line.update(
        {
            "mean_error_z": float(np.mean(z - z_true)),
            "sd_z": sd_z,
            "median_std_z": float(np.median(sz)),
            "median_std_z_conditional": float(np.median(sz_c)),
            "ratio_sd_to_std": sd_z / float(np.median(sz)),
            "ratio_sd_to_std_conditional": sd_z / float(np.median(sz_c)),
            "ratio_relative_uncertainty": 1.0 / math.sqrt(2.0 * (n - 1)),
            "sd": float(np.std(values, ddof=1)),
            "median_std": float(np.median(se)),
            "rms_error_over_std_z": float(np.sqrt(np.mean(((z - z_true) / sz) ** 2))),
        }
    )
    for k in (1, 2):
        line[f"coverage_{k}sigma"] = _fraction(list(np.abs(z - z_true) <= k * sz))
        line[f"coverage_{k}sigma_conditional"] = _fraction(list(np.abs(z - z_true) <= k * sz_c))
    line["coverage_interval"] = _fraction(
        [_inside(truth, rec["interval"][name]) for rec in with_std]
    )
    return line


def parameter_stats(name: str, i: int, records: list[dict], tr: Transform) -> dict:
    """The line of parameter ``name`` (coordinate ``i``) over the replicates: all of
    them, and the subsets ``near`` (no far local minimum, :func:`far_minimum`),
    ``near_delta_b_low`` and ``near_delta_b_high`` (of those, delta_b estimated below
    and above :data:`DELTA_B_LOW`: the flat lower end of its profile, or the truth's
    region)."""
    truth = twin.TRUTH[name]
    status = {}
    for rec in records:
        status[rec["status"][name]] = status.get(rec["status"][name], 0) + 1
    line = {"kind": "parameter", "name": name, "truth": truth, "status": status}
    line["median_estimate"] = float(np.median([rec["values"][name] for rec in records]))
    if any(name in rec["profiles"] for rec in records):
        prof = [rec for rec in records if name in rec["profiles"]]
        line["profile_coverage_95"] = _fraction(
            [_inside(truth, rec["profiles"][name]) for rec in prof]
        )
    line.update(_stats(name, i, records, tr))
    line["nominal"] = {f"{k}sigma": v for k, v in NOMINAL.items()}
    near = [rec for rec in records if not far_minimum(rec)]
    low = [rec for rec in near if rec["values"]["delta_b_mm"] < DELTA_B_LOW]
    line["near"] = _stats(name, i, near, tr)
    line["near_delta_b_low"] = _stats(name, i, low, tr)
    line["near_delta_b_high"] = _stats(name, i, [r for r in near if r not in low], tr)
    return line


def main(argv=None) -> int:
    parser = argparse.ArgumentParser(
        prog="python benchmarks/uncertainty_coverage.py", description=__doc__.split("\n")[0]
    )
    parser.add_argument("--replicates", type=int, default=30, help="noise draws (default 30)")
    parser.add_argument("--seed", type=int, default=0, help="seed of the draws (default 0)")
    parser.add_argument("--steps", type=int, default=100, help="steps per test (default 100)")
    parser.add_argument("--points", type=int, default=100, help="readings per series")
    parser.add_argument("--noise", type=float, default=0.01, help="fraction of the peak")
    parser.add_argument("--no-profile", action="store_true", help="no profiles")
    parser.add_argument(
        "--multistart",
        type=_starts,
        default="auto",
        help="starts of each fit: a number or auto ([options] multistart, default auto)",
    )
    parser.add_argument("--out", help="also write every line to this file (JSON lines)")
    parser.add_argument(
        "--from",
        dest="source",
        metavar="FILE",
        help="no fits: the parameter and summary lines of the replicates in FILE (an --out)",
    )
    args = parser.parse_args(argv)
    if args.replicates < 2:
        parser.error(f"--replicates {args.replicates} is not allowed; it must be >= 2")
    if args.seed < 0:
        parser.error(f"--seed {args.seed} is not allowed; it must be >= 0")
    t0 = time.perf_counter()
    lines = []

    def emit(line: dict) -> None:
        lines.append(line)
        print(json.dumps(line), flush=True)

    tr = Transform.for_names(tuple(twin.TRUTH))
    if args.source:
        try:
            old = [json.loads(x) for x in Path(args.source).read_text().splitlines() if x]
        except (OSError, ValueError) as exc:
            parser.error(f"--from {args.source}: {exc}")
        records = [x for x in old if x.get("kind") == "replicate"]
        settings = next((x for x in old if x.get("kind") == "summary"), {})
        if len(records) < 2:
            parser.error(f"--from {args.source}: it holds {len(records)} replicate lines, not >= 2")
    else:
        folder = Path(tempfile.mkdtemp(prefix="micromech-coverage-"))
        # the config (start 40 % off, profile_steps 3) and the clean model at the truth
        toml = twin.write_twin(folder, steps=args.steps, points=args.points, noise=0.0)
        clean = twin.twin_tests(steps=args.steps, points=args.points, noise=0.0)
        assert tuple(load_config(toml).fit) == tr.names
        records = []
        for k, seq in enumerate(np.random.SeedSequence(args.seed).spawn(args.replicates)):
            tests = _noisy(clean, args.noise, np.random.default_rng(seq))
            rec = replicate(folder, toml, tests, not args.no_profile, args.multistart)
            rec = {"kind": "replicate", "replicate": k, **rec}
            records.append(rec)
            emit(rec)
        settings = {
            "seed": args.seed,
            "steps": args.steps,
            "points": args.points,
            "noise": args.noise,
            "profile": not args.no_profile,
            "multistart": args.multistart,
            "programs_compiled": len(objective_mod._COMPILED),
            "compile_s": records[0]["compile_s"],
            "wall_s": time.perf_counter() - t0,
        }
    for i, name in enumerate(tr.names):
        emit(parameter_stats(name, i, records, tr))
    keys = ("seed", "steps", "points", "noise", "profile", "multistart", "programs_compiled")
    keys += ("compile_s",)
    emit(
        {
            "kind": "summary",
            "replicates": len(records),
            **{k: settings.get(k) for k in keys},
            "converged": sum(bool(r["converged"]) for r in records),
            "at_optimum": sum(bool(r["at_optimum"]) for r in records),
            "far_minima": [r["replicate"] for r in records if far_minimum(r)],
            "delta_b_low": sum(r["values"]["delta_b_mm"] < DELTA_B_LOW for r in records),
            "median_residual_variance": float(np.median([r["residual_variance"] for r in records])),
            "median_evaluations": float(np.median([r["evaluations"] for r in records])),
            "wall_s": settings.get("wall_s"),
            "from": args.source,
        }
    )
    if args.out:
        text = "".join(json.dumps(x) + "\n" for x in lines)
        atomic_write(Path(args.out), lambda fh: fh.write(text))
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
