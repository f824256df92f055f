"""Tests of the benchmark suite (benchmarks/) and of batched evaluation (micromech.batch).

No timing is asserted: the suite must run and report finite numbers, the NumPy baseline
must compute the same model as the library, batched runs must equal a loop, and sharding
across devices must not change the numbers.
"""

import importlib.util
import json
import math
import os
import subprocess
import sys
import textwrap
from pathlib import Path

import numpy as np
import pytest

import micromech as mm
from micromech import batch, scenes
from micromech.integrator import Config

REPO = Path(__file__).resolve().parents[1]
BENCH = REPO / "benchmarks"


def _load(name):
    """Import benchmarks/<name>.py (not a package) once, as module ``bench_<name>``."""
    if f"bench_{name}" in sys.modules:
        return sys.modules[f"bench_{name}"]
    spec = importlib.util.spec_from_file_location(f"bench_{name}", BENCH / f"{name}.py")
    mod = importlib.util.module_from_spec(spec)
    sys.modules[spec.name] = mod
    sys.path.insert(0, str(BENCH))
    try:
        spec.loader.exec_module(mod)
    finally:
        sys.path.remove(str(BENCH))
    return mod


def test_cavitation_script_prints_the_documented_quantities(capsys):
    """benchmarks/cavitation.py (docs/numerics.md section 2.4's table), on one case and
    a shorter reference: the floor reached and held, the drained end state, the error of
    the default steps."""
    mod = _load("cavitation")
    args = ["--e0", "0.6", "--cavitation-kpa", "300", "--reference-steps", "400"]
    assert mod.main(args) == 0
    header, row = capsys.readouterr().out.strip().splitlines()
    assert header.startswith("e0    U kPa  free u_min kPa")
    e0, cav, free, u_min, at, q_end, q_drained, e_end, e_drained, err_q, _, err_v, _ = row.split()
    assert (float(e0), float(cav), float(u_min)) == (0.6, 300.0, -300.0)
    assert float(free) < -30_000 and 0.5 < float(at) < 5.0
    assert float(q_end) == pytest.approx(float(q_drained), rel=5e-3)
    assert float(e_end) == pytest.approx(float(e_drained), abs=2e-3)
    assert 0 < float(err_q) < 0.5 and 0 < float(err_v) < 0.5  # (%)


# --------------------------------------------------------------------------- baseline
@pytest.mark.parametrize(
    "grout, drained, strain_pct",
    [("clean", True, 5.0), ("clean", False, 5.0), ("intra-j-0.175", True, 1.0)],
)
def test_numpy_baseline_equals_library(grout, drained, strain_pct):
    """Written independently from MODEL.md, the NumPy loop and the JAX integrator (rule
    bazant-oh-74, Euler) must give the same path to rounding. One compiled program
    serves all cases: bonded arithmetic with f_ad0 = 0 is clean sand, and the scene only
    changes arrays."""
    nb = _load("numpy_baseline")
    mat = mm.material("fontainebleau", grout)
    steps = 30
    build = scenes.drained_triaxial if drained else scenes.undrained_triaxial
    scene = build(100.0, strain_pct, steps=steps)
    cfg = Config(rule="bazant-oh-74", scheme="euler", bonded=True)
    e0 = 0.5285 if grout != "clean" else 0.547
    obs = mm.make_simulator(scene, cfg)(mat, e0)
    base = nb.simulate_triaxial(mat, e0, 100.0, strain_pct, steps, drained)
    assert int(obs["status"][-1]) == 0 and base["status"][-1] == 0
    for key in ("q", "eps_vol", "p", "u", "G", "void_ratio", "eps_axial"):
        a, b = np.asarray(obs[key]), base[key]
        scale = max(float(np.max(np.abs(b))), 1e-12)
        assert np.max(np.abs(a - b)) <= 1e-9 * scale + 1e-14, key
    # the path is not trivial: the sample hardens well beyond its elastic range
    assert base["q"].max() > 0.5 * 0.1


def test_numpy_baseline_rule_is_the_papers():
    nb = _load("numpy_baseline")
    n, w = nb.rule_74()
    assert n.shape == (37, 3) and np.all(w > 0)
    assert math.isclose(w.sum(), 1.0, rel_tol=1e-14)
    # degree-2 and degree-4 moments of the full sphere: <n_i n_j> = delta/3, <n1^4> = 1/5
    np.testing.assert_allclose(np.einsum("a,ai,aj->ij", w, n, n), np.eye(3) / 3, atol=1e-10)
    assert math.isclose(float(np.sum(w * n[:, 0] ** 4)), 0.2, rel_tol=1e-9)


# --------------------------------------------------------------------------- error measure
def test_path_error_measures_known_offsets():
    run = _load("run")
    x = np.linspace(0.0, 0.2, 201)
    q = 0.3 * np.sin(np.pi * x / 0.2) + 0.1 * x
    v = -0.05 * x
    ref = {"eps_axial": x, "q": q, "eps_vol": v, "u": 0 * x, "status": 0, "drained": True}
    same = dict(ref)
    assert run.path_error(same, ref)["error"] == 0.0
    peak = float(np.max(q))
    off = dict(ref, q=q + 0.01 * peak, eps_vol=v + 0.002)
    err = run.path_error(off, ref)
    assert math.isclose(err["error_q"], 0.01, rel_tol=1e-9)
    assert math.isclose(err["error_v"], 0.002 / 0.01, rel_tol=1e-9)
    assert math.isclose(err["error_peak"], 0.01, rel_tol=1e-9)
    assert err["error"] == max(err["error_q"], err["error_v"], err["error_peak"])
    # a coarser path of the same curve is compared on the common grid by interpolation
    xc = x[::10]
    coarse = dict(ref, eps_axial=xc, q=np.interp(xc, x, q), eps_vol=np.interp(xc, x, v))
    assert 0 < run.path_error(coarse, ref)["error_q"] < 0.01
    # undrained: the pore pressure takes the place of eps_v
    und = dict(ref, drained=False, u=0.2 * x)
    assert math.isclose(
        run.path_error(dict(und, u=0.2 * x + 0.004), und)["error_v"], 0.1, rel_tol=1e-9
    )
    failed = dict(ref, status=2)
    assert run.path_error(failed, ref)["error"] is None


def test_scene_defaults_compares_a_mixed_paths_strains_and_builds_its_paths():
    """benchmarks/scene_defaults.py compared the stresses of a 3D run but none of its
    strain components, so a mixed path whose radial strains part (eps_22 against eps_33:
    the README's example on gauss-6x12) counted only by their mean, eps_radial_pct.
    Every Voigt strain is compared now, and each path of MIXED_PATHS builds as a user's
    table does, with its own steps."""
    sd = _load("scene_defaults")
    x = np.linspace(0.0, 1.0, 11)
    ref = {"eps_22_pct": -0.2 * x, "eps_33_pct": -0.2 * x, "eps_radial_pct": -0.2 * x}
    parted = dict(ref, eps_22_pct=-0.15 * x, eps_33_pct=-0.25 * x)
    errs = sd.column_errors(parted, ref)
    assert errs["eps_radial_pct"] == 0.0
    rms = 100.0 * np.sqrt(np.mean((0.05 * x) ** 2)) / 0.2
    assert math.isclose(errs["eps_22_pct"], rms, rel_tol=1e-12)
    assert math.isclose(errs["eps_33_pct"], rms, rel_tol=1e-12)
    readme = sd.build("mixed-readme")
    assert readme.name == "mixed" and readme.steps == 100  # (50 a segment, as the README)
    assert sd.build("mixed-true-triaxial").steps == 2 * scenes.DEFAULT_STEPS["mixed"]
    assert {sd.build(n).name for n in sd.MIXED_PATHS} == {"mixed"}


def test_pareto_front():
    run = _load("run")
    pts = [(1.0, 0.1), (2.0, 0.05), (1.5, 0.2), (3.0, 0.06), (4.0, 0.01)]
    assert run.pareto(pts) == [0, 1, 4]


# --------------------------------------------------------------------------- batch
CFG = Config(rule="axisym-4", scheme="euler")


def _batch_inputs():
    mats = [
        mm.material(k_p0=k, phi_mu_deg=mu) for k, mu in ((5.0, 32.0), (10.0, 33.0), (20.0, 35.0))
    ]
    return mats, np.array([0.55, 0.60, 0.52])


def test_batch_equals_loop():
    scene = scenes.drained_triaxial(100.0, 5.0, steps=20)
    mats, e0s = _batch_inputs()
    out = batch.simulate_batch(scene, batch.stack(mats), e0s, CFG, shard=False)
    sim = mm.make_simulator(scene, CFG)
    for i, (mat, e0) in enumerate(zip(mats, e0s, strict=True)):
        one = sim(mat, e0)
        for key in ("q", "eps_vol", "p", "G", "status"):
            np.testing.assert_allclose(
                np.asarray(out[key][i]), np.asarray(one[key]), rtol=1e-12, atol=1e-15, err_msg=key
            )
    # the members differ, so the batch did not repeat one of them
    assert float(np.ptp(np.asarray(out["q"])[:, -1])) > 1e-3
    # repeated calls reuse the compiled program
    n = batch._batched.cache_info().hits
    batch.simulate_batch(scene, batch.stack(mats), e0s, CFG, shard=False)
    assert batch._batched.cache_info().hits == n + 1


def test_a_batch_runs_a_scene_on_its_default_steps_as_make_simulator_does():
    """A scene on its default steps equals (and hashes as) the same scene given those
    steps, and the batch's cache of compiled programs was keyed on it: a grouted
    unconfined test on its default 200 steps (800 for a bonded material) ran 200 after a
    batch of the one given steps=200, and the other way round, 800 for the 200 asked."""
    grouted = mm.material("fontainebleau", "intra-j-0.175")
    default = scenes.unconfined(0.5)
    given = scenes.unconfined(0.5, steps=default.steps)
    assert default == given and default.steps == 200
    cfg = mm.config_for(given, grouted, rule="axisym-4", scheme="euler")
    for scene, rows in ((given, 201), (default, 801), (given, 201)):
        out = batch.simulate_batch(scene, batch.stack([grouted]), 0.55, cfg, shard=False)
        one = mm.make_simulator(scene, cfg)(grouted, 0.55)
        assert np.shape(out["q"]) == (1, rows) and np.shape(one["q"]) == (rows,)
        np.testing.assert_allclose(np.asarray(out["q"][0]), np.asarray(one["q"]), rtol=1e-12)


def test_a_batch_of_clean_and_grouted_members_keeps_the_bonds():
    """A batch whose first member is clean took its configuration, without bond
    arithmetic, for every member: the grouted one ran as clean sand (q 301 kPa for its
    865 kPa). Without ``cfg`` each member now equals its own run on the batch's rule
    (the grouted one, axisym-512, whatever the steps); a ``cfg`` without bonds refuses a
    grouted member, as make_simulator's function does."""
    scene = scenes.drained_triaxial(100.0, 2.0, steps=10)
    clean, grouted = mm.material(), mm.material("fontainebleau", "intra-j-0.175")
    out = batch.simulate_batch(scene, batch.stack([clean, grouted]), 0.6, shard=False)
    rule = mm.config_for(scene, grouted).rule
    assert rule == "axisym-512"
    for i, mat in enumerate((clean, grouted)):
        one = mm.make_simulator(scene, mm.config_for(scene, mat, rule=rule))(mat, 0.6)
        np.testing.assert_allclose(np.asarray(out["q"][i]), np.asarray(one["q"]), rtol=1e-12)
    q = np.asarray(out["q"])[:, -1]
    assert q[1] > 2.0 * q[0]  # the bonds carry load
    clean_cfg = mm.config_for(scene, clean)
    with pytest.raises(ValueError, match=r"materials_stacked\[1\] is grouted \(fad0_n=0.01\)"):
        batch.simulate_batch(scene, batch.stack([clean, grouted]), 0.6, clean_cfg)
    with pytest.raises(ValueError, match="material is grouted .* cfg.bonded is False"):
        mm.make_simulator(scene, clean_cfg)(grouted, 0.6)


def test_a_batch_refuses_a_member_whose_start_is_past_its_strength():
    """An anisotropic start (a mixed path's sigma0_kpa, a simple shear's k0) that one
    member cannot carry, which mm.simulate refuses: in a batch that member ran with
    status 0 and q held at its start (300 kPa at every row while it was strained). It is
    refused, named by its index; the members that can carry it run as each alone."""
    scene = scenes.mixed_path([250.0, 100.0, 100.0, 0.0, 0.0, 0.0], [dict(steps=6, eps_11_pct=0.2)])
    cfg = mm.config_for(scene, mm.material(), rule="gauss-6x12", scheme="euler")
    strong, weak = mm.material(), mm.material(phi_mu_deg=20.0)
    with pytest.raises(ValueError, match="past the strength of this sample at e0=0.7"):
        mm.simulate(scene, weak, 0.7, rule="gauss-6x12", scheme="euler")
    with pytest.raises(
        ValueError,
        match=r"materials_stacked\[1\] with e0s\[1\]=0.7: sigma0_kpa=\(250, 100, 100, 0, 0, "
        r"0\) kPa is not allowed: it is past the strength of this sample at e0=0.7",
    ):
        batch.simulate_batch(scene, batch.stack([strong, weak]), [0.6, 0.7], cfg, shard=False)
    shear = scenes.simple_shear(100.0, 2.0, k0=0.4, steps=6)
    with pytest.raises(ValueError, match=r"materials_stacked\[0\] with e0s\[0\]=0.7: the initial"):
        batch.simulate_batch(
            shear, batch.stack([weak, strong]), [0.7, 0.6], mm.config_for(shear, rule="gauss-6x12")
        )
    out = batch.simulate_batch(scene, batch.stack([strong, strong]), [0.6, 0.8], cfg, shard=False)
    sim = mm.make_simulator(scene, cfg)
    for i, e0 in enumerate((0.6, 0.8)):
        one = sim(strong, e0)
        np.testing.assert_allclose(np.asarray(out["q"][i]), np.asarray(one["q"]), rtol=1e-12)
    q = np.asarray(out["q"])
    assert np.all(np.asarray(out["status"]) == 0)
    assert np.all(np.abs(q[:, -1] - 0.15) > 1e-3)  # the deviator moves from its start


def test_batch_rejects_bad_input():
    scene = scenes.drained_triaxial(100.0, 5.0, steps=20)
    mats, _ = _batch_inputs()
    with pytest.raises(ValueError, match="e0s has 2 values but materials_stacked has batch size 3"):
        batch.simulate_batch(scene, batch.stack(mats), [0.5, 0.6], CFG)
    with pytest.raises(ValueError, match="e0s="):
        batch.simulate_batch(scene, batch.stack(mats), [0.5, -0.6, 0.5], CFG)
    bad = batch.stack(mats)._replace(sand=batch.stack(mats).sand._replace(k_p0=np.ones(2)))
    with pytest.raises(ValueError, match="different batch sizes"):
        batch.simulate_batch(scene, bad, 0.55, CFG)
    with pytest.raises(ValueError, match="materials is empty"):
        batch.stack([])


@pytest.mark.slow
def test_float32_batch_agrees_with_float64_and_has_no_ynn_fusions():
    """A float32 batch of 320 members x 64 orientations (20480: beyond the 16384 where
    XLA:CPU's YNNPACK fusions returned the later members wrong, defect D7) agrees with
    float64 to single precision, and the batch program holds no YNNPACK fusion (they
    also made it 4.8 times slower)."""
    scene = scenes.drained_triaxial(100.0, 2.0, steps=6)
    cfg = Config(rule="axisym-64", scheme="heun")
    rng = np.random.default_rng(1)
    B = 320
    mats = mm.material()
    mats = mats._replace(
        sand=mats.sand._replace(k_p0=mats.sand.k_p0 * np.exp(rng.uniform(-1.0, 1.0, B)))
    )
    e0s = rng.uniform(0.55, 0.65, B)
    a = batch.simulate_batch(scene, mats, e0s, cfg, shard=False)
    b = batch.simulate_batch(scene, mats, e0s, cfg, shard=False, dtype=np.float32)
    qa, qb = np.asarray(a["q"]), np.asarray(b["q"], float)
    assert np.all(np.asarray(a["status"]) == 0) and np.all(np.asarray(b["status"]) == 0)
    assert float(np.max(np.abs(qa - qb).max(axis=1) / np.abs(qa).max(axis=1))) < 1e-4
    fn, _ = batch._batched(scene, cfg, np.dtype("float32"), 1)
    m32, e32, _ = batch._broadcast(mats, e0s, np.float32)
    text = fn.lower(m32, e32).compile(compiler_options=fn._options or None).as_text()
    assert "kind=kCustom" not in text  # YNNPACK fusions are custom fusions


SHARDED = textwrap.dedent("""
    import jax
    jax.config.update("jax_enable_x64", True)
    import numpy as np
    import micromech as mm
    from micromech import batch, scenes
    from micromech.integrator import Config
    assert jax.device_count() == 4, jax.devices()
    scene = scenes.drained_triaxial(100.0, 5.0, steps=20)
    cfg = Config(rule="axisym-4", scheme="euler")
    mats = batch.stack([mm.material(k_p0=k) for k in (4.0, 6.0, 8.0, 10.0, 12.0, 16.0)])
    e0s = np.linspace(0.52, 0.62, 6)  # 6 members on 4 devices: padded to 8
    a = batch.simulate_batch(scene, mats, e0s, cfg, shard=True)
    b = batch.simulate_batch(scene, mats, e0s, cfg, shard=False)
    fn, sharding = batch._batched(scene, cfg, np.dtype("float64"), 4)
    assert sharding is not None and len(sharding.device_set) == 4
    worst = max(float(np.max(np.abs(np.asarray(a[k]) - np.asarray(b[k])))) for k in b)
    print("WORST", worst, np.asarray(a["q"]).shape)
""")


@pytest.mark.slow
def test_batch_sharded_equals_unsharded():
    env = dict(
        os.environ, XLA_FLAGS="--xla_force_host_platform_device_count=4", JAX_PLATFORMS="cpu"
    )
    proc = subprocess.run(
        [sys.executable, "-c", SHARDED],
        capture_output=True,
        text=True,
        cwd=REPO,
        env=env,
        timeout=900,
    )
    assert proc.returncode == 0, proc.stderr[-3000:]
    line = [ln for ln in proc.stdout.splitlines() if ln.startswith("WORST")][-1]
    worst = float(line.split()[1])
    assert worst <= 1e-12
    assert "(6, 21)" in line


# --------------------------------------------------------------------------- the suite
NEEDS = {
    "forward-drained-default": ("ms", "error"),
    "forward-numpy-baseline": ("ms", "error"),
    "grad-reverse-3x5": ("ms", "ratio"),
    # the same in fresh processes, XLA:CPU's default thread pool and one thread
    "grad-reverse-3x5-processes": ("ratio_paired", "ratio_paired_one_thread"),
    "first-call": ("ms",),
    "batch-1024": ("ms",),
    "calibration-grout": ("ms", "evaluations", "error"),
    "calibration-grainlearning": ("ms", "evaluations", "error"),
}


@pytest.mark.slow
def test_suite_runs_tiny(tmp_path):
    """``run.py --tiny``: every named line appears, with finite numbers (or, for the
    optional GrainLearning peer only, a reason why it was skipped), plus the summary."""
    env = dict(os.environ, XLA_FLAGS="--xla_backend_optimization_level=0")
    proc = subprocess.run(
        [sys.executable, str(BENCH / "run.py"), "--tiny", "--out", str(tmp_path)],
        capture_output=True,
        text=True,
        cwd=REPO,
        env=env,
        timeout=1800,
    )
    assert proc.returncode == 0, proc.stderr[-3000:]
    lines = [json.loads(ln) for ln in proc.stdout.splitlines() if ln.startswith("{")]
    by_name = {r["name"]: r for r in lines}
    for name, fields in NEEDS.items():
        assert name in by_name, f"no line for {name}"
        rec = by_name[name]
        if name == "calibration-grainlearning" and "skipped" in rec:
            assert isinstance(rec["skipped"], str) and rec["skipped"]
            continue
        assert "skipped" not in rec, rec
        for f in fields:
            assert isinstance(rec.get(f), (int, float)) and math.isfinite(rec[f]), (name, f)
            assert rec[f] >= 0, (name, f)
    assert by_name["calibration-grout"]["evaluations"] >= 1
    cal = by_name["calibration-grout"]  # the compile, and of it JAX's trace and lowering
    assert 0 < cal["lower_ms"] < cal["compile_ms"] < cal["ms"]
    summary = json.loads((tmp_path / "summary.json").read_text())
    assert summary["mode"] == "tiny"
    assert {r["name"] for r in summary["benchmarks"]} >= set(NEEDS)
    for png in summary["plots"]:
        assert (tmp_path / png).read_bytes()[:8] == b"\x89PNG\r\n\x1a\n"
    assert summary["plots"], "no plot written"
    # --tables of a run merged with a rerun of it: the rerun's lines replace the run's
    # (one row each in the tables, no second copy), in their places
    run = _load("run")
    rerun = json.loads(json.dumps(summary))
    rerun["benchmarks"][0]["ms"] = -1.0  # tells the rerun's line from the run's
    merged = run.merge_summaries([summary, rerun])
    assert [r["name"] for r in merged["benchmarks"]] == [r["name"] for r in summary["benchmarks"]]
    assert merged["benchmarks"][0]["ms"] == -1.0
    assert run.tables(merged) == run.tables(rerun)
