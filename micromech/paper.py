"""Reproduce the paper's programme (MODEL.md sections 8-9) and write its figures.

``reproduce_paper(out_dir)`` runs

* Fig. 1: clean Fontainebleau sand, I_D = 0.9, drained triaxial at 0.1, 0.3, 0.8 MPa;
* Figs. 2-3: Intra-J grout C/W 0.175 and 0.23 (Tables 2-3), I_D = 0.95, same stresses,
  against the clean sand;
* Fig. 5: five cement contents zeta from 0.22 to 0.075 at 0.8 MPa with f_ad0 = 0.15 zeta
  (eq. 18), the other grout constants those of C/W 0.175 (the paper does not say which
  grout its Fig. 5 used; C/W 0.175 is the one whose f_ad0 = 0.01 N lies on eq. 18's line
  inside the range, at zeta = 0.067); each zeta is also run at 0.1 and 0.3 MPa so that its
  cohesion can be fitted;
* the bender-element stiffness decay and bond ratio of the grouted tests;
* the Mohr-Coulomb peak envelopes of the three materials;
* loose clean sand (I_D = 0.1) at 0.8 MPa, drained and undrained, for section 9 point 5,

and writes PNG figures, one CSV per test (``tests/``) and ``summary.json`` to
``out_dir``. ``quick=True`` uses fewer load steps (for tests and notebooks). The files
are made in a hidden folder inside ``out_dir`` and written there once the run is done,
``summary.json`` last and an earlier one removed first: a run that fails or is
interrupted leaves the earlier files as they were, and a ``summary.json`` in ``out_dir``
is always that of the files beside it. A hidden folder that a run killed outright
(SIGKILL) left is removed by the next run in ``out_dir`` (:func:`remove_stale_stages`).
"""

from __future__ import annotations

import contextlib
import errno
import json
import math
import os
import re
import shutil
import socket
import tempfile
import time

import numpy as np

from . import _interrupts, _paper_steps, scenes
from . import analysis as an
from . import plotting as pl
from ._atomic import atomic_write, write_target
from .params import INTRA_J, Material, material, to_public, void_ratio_from_density_index
from .simulate import DEFAULT_AXISYM_RULE, simulate

PRESSURES_KPA = (100.0, 300.0, 800.0)
CLEAN_I_D = 0.9
GROUTED_I_D = 0.95
LOOSE_I_D = 0.1
GROUTS = ("intra-j-0.175", "intra-j-0.23")
ZETAS = (0.22, 0.18375, 0.1475, 0.11125, 0.075)  # specimens 1 to 5 of Fig. 5
ZETA_GROUT = "intra-j-0.175"
ZETA_PRESSURE_KPA = 800.0
AXIAL_STRAIN_PCT = 15.0
# Orientation rule and load steps: the cheapest axisymmetric rule
# (simulate.DEFAULT_AXISYM_RULE, axisym-32) for every test, grouted ones included (the
# default rule of a grouted drained triaxial is finer: simulate.BONDED_DEFAULT_RULES),
# and 400 graded steps (docs/paper.md).
RULE = DEFAULT_AXISYM_RULE
STEPS = _paper_steps.STEPS
QUICK_STEPS = _paper_steps.QUICK_STEPS
#: significant digits of the parameters written in summary.json's settings (their
#: round trip through radians made phi_0_deg 29.000000000000004)
PARAM_DIGITS = 12
G_ONSET_TOL = 0.01  # damage onset: G below (1 - tol) G0
#: the figures written to ``out_dir``, in the order they are made (:func:`_figures`)
FIGURES = (
    "fig1_clean_sand.png",
    "fig2_intra-j-0175.png",
    "fig3_intra-j-023.png",
    "fig5_cement_content.png",
    "fig_stiffness_decay.png",
    "fig5_stiffness_decay.png",
    "fig_envelopes.png",
    "fig_cohesion_vs_zeta.png",
    "fig_critical_state.png",
)
SUMMARY = "summary.json"
TESTS_DIR = "tests"


def output_names() -> list[str]:
    """Every file :func:`reproduce_paper` writes, relative to ``out_dir``: one CSV per
    test in ``tests/``, the figures, and ``summary.json`` (last)."""
    return [*(_csv_name(t) for t in programme()), *FIGURES, SUMMARY]


def _csv_name(test: dict) -> str:
    """A test's CSV, relative to ``out_dir`` (or the stage)."""
    return os.path.join(TESTS_DIR, f"{test['name']}.csv")


def check_targets(out_dir) -> None:
    """Raise an OSError naming the path where a file that :func:`reproduce_paper` writes
    cannot be, before the run: ``tests`` there that is not a directory, or a file name
    held by a directory, a device, a pipe, or a link that leads back to itself (each is
    replaced by a regular file, micromech._atomic). Found at the end, such a conflict
    cost the whole run, after the earlier ``summary.json`` had been removed."""
    out_dir = os.fspath(out_dir)
    tests = os.path.join(out_dir, TESTS_DIR)
    if os.path.lexists(tests) and not os.path.isdir(tests):
        raise FileExistsError(errno.EEXIST, "exists and is not a directory", tests)
    for name in output_names():
        write_target(os.path.join(out_dir, name))


def _zeta_material(zeta: float) -> Material:
    base = material("fontainebleau", ZETA_GROUT)
    return Material(base.sand, base.grout._replace(fad0=float(an.fad0_from_zeta(zeta))))


def programme() -> list[dict]:
    """The list of tests: name, group, material, e0, p0_kPa, drained (and zeta)."""
    e_clean = void_ratio_from_density_index(CLEAN_I_D)
    e_grout = void_ratio_from_density_index(GROUTED_I_D)
    tests = []
    for p in PRESSURES_KPA:
        tests.append(
            dict(
                name=f"clean-p{p:.0f}",
                group="clean",
                material=material(),
                e0=e_clean,
                I_D=CLEAN_I_D,
                p0_kPa=p,
                drained=True,
            )
        )
    for g in GROUTS:
        for p in PRESSURES_KPA:
            tests.append(
                dict(
                    name=f"{g}-p{p:.0f}",
                    group=g,
                    material=material("fontainebleau", g),
                    e0=e_grout,
                    I_D=GROUTED_I_D,
                    p0_kPa=p,
                    drained=True,
                )
            )
    for i, z in enumerate(ZETAS):
        for p in PRESSURES_KPA:
            tests.append(
                dict(
                    name=f"zeta{i + 1}-{z:.3f}-p{p:.0f}",
                    group=f"zeta{i + 1}",
                    material=_zeta_material(z),
                    e0=e_grout,
                    I_D=GROUTED_I_D,
                    p0_kPa=p,
                    drained=True,
                    zeta=z,
                )
            )
    e_loose = void_ratio_from_density_index(LOOSE_I_D)
    for drained in (True, False):
        kind = "drained" if drained else "undrained"
        tests.append(
            dict(
                name=f"loose-{kind}-p800",
                group="loose",
                material=material(),
                e0=e_loose,
                I_D=LOOSE_I_D,
                p0_kPa=800.0,
                drained=drained,
            )
        )
    return tests


def _critical_void_ratio(p_kpa, sand) -> float:
    p = max(float(p_kpa) / 1000.0, 1e-3)
    return float(sand.e_ref - sand.lambda_csl * math.log(p / sand.p_ref))


def _run(test: dict, steps: int):
    build = scenes.drained_triaxial if test["drained"] else scenes.undrained_triaxial
    scene = build(test["p0_kPa"], AXIAL_STRAIN_PCT, steps=steps)
    return simulate(scene, test["material"], test["e0"], rule=RULE)


def _describe(test: dict, res) -> dict:
    cols = res.columns
    mat = test["material"]
    bonded = float(mat.grout.fad0) > 0
    peak = an.peak_state(res)
    out = {
        "group": test["group"],
        "p0_kPa": test["p0_kPa"],
        "e0": test["e0"],
        "I_D": test["I_D"],
        "drained": test["drained"],
        "fad0_N": float(mat.grout.fad0),
        "status": res.status,
        "message": res.message,
        "peak": peak,
        "G0_MPa": float(cols["G_MPa"][0]),
    }
    if "zeta" in test:
        out["zeta"] = test["zeta"]
    e_end = float(cols["void_ratio"][-1])
    p_end = float(cols["p_kPa"][-1])
    out["end"] = {
        "eps_axial_pct": float(cols["eps_axial_pct"][-1]),
        "q_kPa": float(cols["q_kPa"][-1]),
        "p_kPa": p_end,
        "eps_vol_pct": float(cols["eps_vol_pct"][-1]),
        "void_ratio": e_end,
        "e_c": _critical_void_ratio(p_end, mat.sand),
    }
    out["e_c_start"] = _critical_void_ratio(test["p0_kPa"], mat.sand)
    out["min_p_kPa"] = float(np.min(cols["p_kPa"]))
    out["max_eps_vol_pct"] = float(np.max(cols["eps_vol_pct"]))
    if bonded:
        out["G_onset_pct"] = an.damage_onset(cols["eps_axial_pct"], cols["G_MPa"], G_ONSET_TOL)
        out["bond_onset_pct"] = an.bond_break_onset(cols["eps_axial_pct"], cols["bond_ratio"])
        out["bond_ratio_end"] = float(cols["bond_ratio"][-1])
        out["G_end_over_G0"] = float(cols["G_MPa"][-1] / cols["G_MPa"][0])
    return out


def _envelope_dict(env: an.Envelope) -> dict:
    return {
        "c_kPa": env.c_kpa,
        "phi_deg": env.phi_deg,
        "a_kPa": env.a_kpa,
        "alpha_deg": env.alpha_deg,
        "r2": env.r2,
        "n": env.n,
    }


#: why a number of the summary is not finite, by its key (JSON has no NaN: such a number
#: is written null, with this beside it as ``<key>_reason``)
NULL_REASONS = {
    "G_onset_pct": "G did not fall below (1 - G_onset_tol) G0 within the test",
    "bond_onset_pct": "no bond broke within the test (or there are none)",
    "r2": "r2 is undefined for fewer than 3 points or for points of equal value",
    "envelope_r2": "null where r2 is undefined: fewer than 3 points or points of equal value",
}
NULL_REASON = "not a finite number (NaN or infinite), which JSON cannot hold"


def _not_finite(x) -> bool:
    return isinstance(x, (float, np.floating)) and not math.isfinite(x)


def strict_json(x):
    """``x`` as strict JSON can hold it: a number that is not finite becomes null, and
    the dict that holds it (or the list of such numbers) gets ``<key>_reason`` beside it,
    from :data:`NULL_REASONS`; every key is kept. NumPy scalars become Python ones."""
    if isinstance(x, dict):
        out = {}
        for k, v in x.items():
            out[k] = strict_json(v)
            bad = _not_finite(v) or (isinstance(v, (list, tuple)) and any(map(_not_finite, v)))
            if bad:
                out[f"{k}_reason"] = NULL_REASONS.get(k, NULL_REASON)
        return out
    if isinstance(x, (list, tuple)):
        return [strict_json(v) for v in x]
    if isinstance(x, (bool, np.bool_)):
        return bool(x)
    if isinstance(x, (int, np.integer)):
        return int(x)
    if isinstance(x, (float, np.floating)):
        return float(x) if math.isfinite(x) else None
    return x


def _write_json(path, data):
    text = json.dumps(strict_json(data), indent=2, allow_nan=False) + "\n"
    atomic_write(path, lambda fh: fh.write(text))


def section9(summary: dict) -> dict:
    """The qualitative results of MODEL.md section 9, evaluated on a summary."""
    t = summary["tests"]
    env = summary["envelopes"]
    out = {}
    ok1 = []
    for p in PRESSURES_KPA:
        qc = t[f"clean-p{p:.0f}"]["peak"]["q_kPa"]
        q1 = t[f"intra-j-0.175-p{p:.0f}"]["peak"]["q_kPa"]
        q2 = t[f"intra-j-0.23-p{p:.0f}"]["peak"]["q_kPa"]
        ok1.append(
            {
                "p0_kPa": p,
                "clean": qc,
                "intra-j-0.175": q1,
                "intra-j-0.23": q2,
                "holds": bool(q2 > q1 > qc),
            }
        )
    out["1_strength_up_with_grout_and_C/W"] = {
        "holds": all(r["holds"] for r in ok1),
        "peaks_kPa": ok1,
    }
    phis = [env[m]["phi_deg"] for m in env]
    cs = {m: env[m]["c_kPa"] for m in env}
    out["2_parallel_envelopes"] = {
        "holds": bool(
            max(phis) - min(phis) <= 3.0
            and cs["clean"] < 0.25 * cs["intra-j-0.175"]
            and cs["intra-j-0.23"] > cs["intra-j-0.175"] > 0
        ),
        "phi_spread_deg": max(phis) - min(phis),
        "c_kPa": cs,
    }
    rows = []
    for name, r in t.items():
        if "G_onset_pct" in r:
            rows.append(
                {
                    "test": name,
                    "bond_onset_pct": r["bond_onset_pct"],
                    "G_onset_pct": r["G_onset_pct"],
                    "G_end_over_G0": r["G_end_over_G0"],
                }
            )
    out["3_G_constant_then_decays"] = {
        "holds": all(
            r["G_onset_pct"] >= r["bond_onset_pct"] and r["G_end_over_G0"] < 0.9 for r in rows
        ),
        "tests": rows,
    }
    fit = summary["cement_content"]["fit_c"]
    out["4_cohesion_linear_in_zeta"] = {"holds": bool(fit["r2"] > 0.9 and fit["slope"] > 0), **fit}
    dense = t["clean-p100"]
    ld, lu = t["loose-drained-p800"], t["loose-undrained-p800"]
    soft = dense["end"]["q_kPa"] < 0.95 * dense["peak"]["q_kPa"]
    dil = dense["end"]["eps_vol_pct"] < 0
    toward = (dense["end"]["e_c"] - dense["end"]["void_ratio"]) < (dense["e_c_start"] - dense["e0"])
    # loose sand contracts first; see docs/paper.md for why it later dilates (phi_0 < phi_mu)
    contracts = ld["max_eps_vol_pct"] > 0.3
    loses_p = lu["min_p_kPa"] < 0.8 * lu["p0_kPa"]
    out["5_dense_softens_dilates_loose_contracts"] = {
        "holds": bool(soft and dil and toward and contracts and loses_p),
        "dense_softens": bool(soft),
        "dense_dilates": bool(dil),
        "dense_moves_toward_e_c": bool(toward),
        "loose_contracts_first": bool(contracts),
        "loose_max_eps_vol_pct": ld["max_eps_vol_pct"],
        "loose_eps_vol_end_pct": ld["end"]["eps_vol_pct"],
        "undrained_loose_loses_p": bool(loses_p),
    }
    return out


def reproduce_paper(out_dir: str, quick: bool = False, progress=print) -> dict:
    """Run the paper's programme, write figures, CSVs and ``summary.json`` to ``out_dir``.

    Parameters
    ----------
    out_dir : str
        Output folder (created if missing).
    quick : bool
        Fewer load steps (``QUICK_STEPS`` instead of ``STEPS``).
    progress : callable or None
        Called with one line of text per test and per figure.

    Returns
    -------
    dict
        The summary also written to ``summary.json``: every test's peak state, the
        envelopes (c in kPa, phi in degrees) per material, damage onsets, the cohesion
        against zeta fit, the section 9 checks, settings and timings. A number that is
        not finite (a damage onset never reached: NaN here) is null in the file, with
        ``<key>_reason`` beside it saying why (:func:`strict_json`): strict JSON.

    Raises
    ------
    OSError
        Before the run, where one of its files cannot be written (:func:`check_targets`).
    """
    say = progress if progress is not None else (lambda _msg: None)
    out_dir = os.fspath(out_dir)
    check_targets(out_dir)  # (before the run, not when its files are published)
    os.makedirs(os.path.join(out_dir, TESTS_DIR), exist_ok=True)
    # every file is made in a folder inside out_dir and published once the run is done
    # (_publish): a run that fails or is interrupted before then leaves out_dir as it was
    remove_stale_stages(out_dir)  # (left by a run killed outright, SIGKILL)
    stage = tempfile.mkdtemp(prefix=f"{STAGE_PREFIX}{_host()}-{os.getpid()}-", dir=out_dir)
    try:
        os.mkdir(os.path.join(stage, TESTS_DIR))
        return _reproduce(out_dir, stage, quick, say)
    finally:
        shutil.rmtree(stage, ignore_errors=True)


#: the hidden folder a run makes its files in, inside ``out_dir``: the prefix, then the
#: host and the process that owns it, then mkdtemp's random letters (no "-" in them)
STAGE_PREFIX = ".reproduce-paper-"


def _host() -> str:
    return re.sub(r"[^A-Za-z0-9.]", "_", socket.gethostname())[:64] or "host"


def _alive(pid: int) -> bool:
    """Whether the process ``pid`` of this host runs (one of another user counts)."""
    try:
        os.kill(pid, 0)
    except ProcessLookupError:
        return False
    except OSError:  # (PermissionError: another user's)
        return True
    return True


def remove_stale_stages(out_dir) -> list[str]:
    """Remove the hidden folders (:data:`STAGE_PREFIX`) in ``out_dir`` that no running
    run owns: those a run stopped by SIGKILL (or a crash) left, which nothing else
    removes. A folder is stale where its name says it was made on this host by a process
    that no longer runs, or where it has no owner in its name (made before the owner was
    written there); one of another host (an ``out_dir`` shared over the network), or of
    a process still running, is kept. Only on POSIX (elsewhere ``os.kill`` cannot ask).
    Returns the names removed."""
    if os.name != "posix":
        return []
    host, removed = _host(), []
    with contextlib.suppress(OSError), os.scandir(out_dir) as entries:
        for entry in entries:
            if not entry.name.startswith(STAGE_PREFIX):
                continue
            if not entry.is_dir(follow_symlinks=False):
                continue
            owner = entry.name[len(STAGE_PREFIX) :].rsplit("-", 2)
            if len(owner) == 3 and owner[1].isdigit():
                if owner[0] != host or _alive(int(owner[1])):
                    continue
            shutil.rmtree(entry.path, ignore_errors=True)
            removed.append(entry.name)
    return removed


def _publish(stage: str, out_dir: str, names: list[str], summary: dict) -> None:
    """Write the files ``names`` made in ``stage`` to ``out_dir`` (each whole, through
    :func:`atomic_write`), then ``summary.json``. An earlier ``summary.json`` is removed
    first, so the one in ``out_dir`` is always that of the files beside it: where the
    copies stop half way (Ctrl-C, a full disk), there is none."""
    final = os.path.join(out_dir, SUMMARY)
    with contextlib.suppress(FileNotFoundError):
        os.unlink(write_target(final))  # (through a link, as the write below goes)
    for name in names:
        with open(os.path.join(stage, name), "rb") as fh:
            content = fh.read()
        atomic_write(os.path.join(out_dir, name), lambda out, c=content: out.write(c), binary=True)
    _interrupts.checkpoint()  # (an interrupt whose KeyboardInterrupt was lost: no summary)
    _write_json(final, summary)


def _public(mat: Material) -> dict:
    """The public parameters of ``mat`` (:func:`to_public`) to :data:`PARAM_DIGITS`
    significant digits, as they were given (29 deg, not 29.000000000000004)."""
    return {k: float(f"{float(v):.{PARAM_DIGITS}g}") for k, v in to_public(mat).items()}


def _reproduce(out_dir: str, stage: str, quick: bool, say) -> dict:
    """:func:`reproduce_paper`, its files made in ``stage`` and published to
    ``out_dir`` at the end."""
    t_start = time.perf_counter()
    steps = QUICK_STEPS if quick else STEPS
    tests = programme()
    results, described = {}, {}
    for i, test in enumerate(tests, 1):
        t0 = time.perf_counter()
        res = _run(test, steps)
        res.to_csv(os.path.join(stage, _csv_name(test)))
        results[test["name"]] = res
        _interrupts.checkpoint()  # (stop at an interrupt whose KeyboardInterrupt was lost)
        described[test["name"]] = d = _describe(test, res)
        pk = d["peak"]
        say(
            f"[{i:2d}/{len(tests)}] {test['name']:<24s} peak q {pk['q_kPa']:7.0f} kPa at "
            f"{pk['eps_axial_pct']:5.2f} %  ({res.message}; {time.perf_counter() - t0:.2f} s)"
        )
    t_sim = time.perf_counter() - t_start

    envelopes = {}
    for m in ("clean", *GROUTS):
        peaks = [described[f"{m}-p{p:.0f}"]["peak"] for p in PRESSURES_KPA]
        envelopes[m] = an.envelope_of(peaks)
    zeta_env = []
    for i, _z in enumerate(ZETAS):
        peaks = [described[f"zeta{i + 1}-{ZETAS[i]:.3f}-p{p:.0f}"]["peak"] for p in PRESSURES_KPA]
        zeta_env.append(an.envelope_of(peaks))
    z = np.asarray(ZETAS)
    c_z = np.array([e.c_kpa for e in zeta_env])
    q_z = np.array(
        [
            described[f"zeta{i + 1}-{ZETAS[i]:.3f}-p{ZETA_PRESSURE_KPA:.0f}"]["peak"]["q_kPa"]
            for i in range(len(ZETAS))
        ]
    )
    fit_c = an.linear_fit(z, c_z)
    fit_q = an.linear_fit(z, q_z)

    summary = {
        "settings": {
            "quick": quick,
            "steps": steps,
            "rule": next(iter(results.values())).settings["rule"],
            "scheme": "heun",
            "axial_strain_pct": AXIAL_STRAIN_PCT,
            "pressures_kPa": list(PRESSURES_KPA),
            "clean_I_D": CLEAN_I_D,
            "grouted_I_D": GROUTED_I_D,
            "loose_I_D": LOOSE_I_D,
            "zeta_grout": f"{ZETA_GROUT} constants with f_ad0 = 0.15 zeta (eq. 18)",
            "G_onset_tol": G_ONSET_TOL,
            "sand": _public(material()),
            "grouts": {g: _public(material("fontainebleau", g)) for g in INTRA_J},
        },
        "tests": described,
        "envelopes": {m: _envelope_dict(e) for m, e in envelopes.items()},
        "damage_onset": {
            n: {"G_onset_pct": d["G_onset_pct"], "bond_onset_pct": d["bond_onset_pct"]}
            for n, d in described.items()
            if "G_onset_pct" in d
        },
        "cement_content": {
            "pressure_kPa": ZETA_PRESSURE_KPA,
            "zeta": list(ZETAS),
            "fad0_N": [float(x) for x in an.fad0_from_zeta(z)],
            "c_kPa": c_z.tolist(),
            "phi_deg": [e.phi_deg for e in zeta_env],
            "envelope_r2": [e.r2 for e in zeta_env],
            "peak_q_kPa": q_z.tolist(),
            "fit_c": fit_c._asdict(),
            "fit_peak_q": fit_q._asdict(),
        },
    }
    summary["section9"] = section9(summary)

    t_fig = time.perf_counter()
    figures = _figures(stage, results, described, envelopes, z, c_z, fit_c, q_z, fit_q)
    for f in figures:
        say(f"figure {f}")
    summary["figures"] = figures
    summary["timing_s"] = {
        "simulations": t_sim,
        "figures": time.perf_counter() - t_fig,
        "total": time.perf_counter() - t_start,
    }
    csvs = [_csv_name(t) for t in tests]
    _interrupts.checkpoint()  # (before anything of this run is published)
    _publish(stage, out_dir, csvs + figures, summary)
    say(f"summary {os.path.join(out_dir, SUMMARY)} ({summary['timing_s']['total']:.1f} s in all)")
    for key, val in summary["section9"].items():
        say(f"section 9 point {key}: {'holds' if val['holds'] else 'DOES NOT HOLD'}")
    return summary


def _figures(out_dir, results, described, envelopes, z, c_z, fit_c, q_z, fit_q):
    names = []

    def save(fig, name):
        pl.save_figure(fig, os.path.join(out_dir, name))
        names.append(name)

    def tri(group, p, label, **style):
        return pl.curve(results[f"{group}-p{p:.0f}"], label, **style)

    clean = [
        tri("clean", p, f"σ3' = {p:.0f} kPa", color=pl.pressure_colour(p)) for p in PRESSURES_KPA
    ]
    save(
        pl.triaxial_figure(
            clean, f"Fig. 1: clean Fontainebleau sand, $I_D$ = {CLEAN_I_D}, drained triaxial"
        ),
        "fig1_clean_sand.png",
    )
    for fig_no, g in zip((2, 3), GROUTS, strict=True):
        curves = []
        for p in PRESSURES_KPA:
            curves.append(tri(g, p, f"grouted, σ3' = {p:.0f} kPa", color=pl.pressure_colour(p)))
        for p in PRESSURES_KPA:
            curves.append(
                tri(
                    "clean",
                    p,
                    f"clean, σ3' = {p:.0f} kPa",
                    color=pl.pressure_colour(p),
                    linestyle="--",
                    linewidth=1.1,
                )
            )
        title = (
            f"Fig. {fig_no}: Fontainebleau sand grouted with {pl.MATERIAL_LABELS[g]} "
            f"($I_D$ = {GROUTED_I_D}); dashed: clean sand ($I_D$ = {CLEAN_I_D})"
        )
        save(pl.triaxial_figure(curves, title), f"fig{fig_no}_{g.replace('.', '')}.png")

    cols = pl.sequential_colours(len(ZETAS))
    zc = [
        pl.curve(
            results[f"zeta{i + 1}-{zz:.3f}-p{ZETA_PRESSURE_KPA:.0f}"],
            f"specimen {i + 1}: ζ = {zz:.3f}, " + r"$f_{ad}^0$" + f" = {0.15 * zz:.4f} N",
            color=cols[i],
        )
        for i, zz in enumerate(ZETAS)
    ]
    zc.append(
        tri(
            "clean",
            ZETA_PRESSURE_KPA,
            f"clean sand ($I_D$ {CLEAN_I_D})",
            color="#4d4d4d",
            linestyle="--",
            linewidth=1.1,
        )
    )
    save(
        pl.triaxial_figure(
            zc,
            f"Fig. 5: cement content, σ3' = {ZETA_PRESSURE_KPA:.0f} kPa, "
            f"{pl.MATERIAL_LABELS[ZETA_GROUT]} constants, " + r"$f_{ad}^0 = 0.15\,\zeta$",
        ),
        "fig5_cement_content.png",
    )

    decay = []
    for g in GROUTS:
        for p, ls in zip(PRESSURES_KPA, ("-", "--", ":"), strict=True):
            name = f"{g}-p{p:.0f}"
            c = pl.curve(
                results[name],
                f"{pl.MATERIAL_LABELS[g]}, σ3' = {p:.0f} kPa",
                color=pl.MATERIAL_COLOURS[g],
                linestyle=ls,
            )
            c["onset_pct"] = described[name]["G_onset_pct"]
            c["bond_onset_pct"] = described[name]["bond_onset_pct"]
            decay.append(c)
    save(
        pl.stiffness_decay_figure(
            decay, "Bender-element stiffness decay and bond damage, grouted drained triaxials"
        ),
        "fig_stiffness_decay.png",
    )
    zd = []
    for i, zz in enumerate(ZETAS):
        name = f"zeta{i + 1}-{zz:.3f}-p{ZETA_PRESSURE_KPA:.0f}"
        c = pl.curve(results[name], f"ζ = {zz:.3f}", color=cols[i])
        c["onset_pct"] = described[name]["G_onset_pct"]
        c["bond_onset_pct"] = described[name]["bond_onset_pct"]
        zd.append(c)
    save(
        pl.stiffness_decay_figure(
            zd, f"Stiffness decay against cement content, σ3' = {ZETA_PRESSURE_KPA:.0f} kPa"
        ),
        "fig5_stiffness_decay.png",
    )

    mats = []
    for m in ("clean", *GROUTS):
        pk = [described[f"{m}-p{p:.0f}"]["peak"] for p in PRESSURES_KPA]
        mats.append(
            {
                "label": pl.MATERIAL_LABELS[m],
                "s_kPa": [x["s_kPa"] for x in pk],
                "t_kPa": [x["t_kPa"] for x in pk],
                "envelope": envelopes[m],
                "color": pl.MATERIAL_COLOURS[m],
            }
        )
    save(
        pl.envelope_figure(mats, "Mohr-Coulomb peak envelopes (σ3' = 100, 300, 800 kPa)"),
        "fig_envelopes.png",
    )
    save(
        pl.cement_content_figure(
            z,
            c_z,
            fit_c,
            q_z,
            fit_q,
            ZETA_PRESSURE_KPA,
            "Cohesion and strength against cement content (eq. 18)",
        ),
        "fig_cohesion_vs_zeta.png",
    )

    sand = material().sand
    cs = [
        pl.curve(
            results[f"clean-p{p:.0f}"],
            f"dense ($I_D$ {CLEAN_I_D}), σ3' = {p:.0f} kPa",
            color=pl.pressure_colour(p),
        )
        for p in PRESSURES_KPA
    ]
    cs.append(
        pl.curve(
            results["loose-drained-p800"],
            f"loose ($I_D$ {LOOSE_I_D}), drained, σ3' = 800 kPa",
            color="#9467bd",
        )
    )
    cs.append(
        pl.curve(
            results["loose-undrained-p800"],
            f"loose ($I_D$ {LOOSE_I_D}), undrained, p0' = 800 kPa",
            color="#9467bd",
            linestyle="--",
        )
    )
    save(
        pl.critical_state_figure(
            cs,
            sand.e_ref,
            sand.p_ref * 1000.0,
            sand.lambda_csl,
            "Clean sand paths toward the critical state",
        ),
        "fig_critical_state.png",
    )
    return names
