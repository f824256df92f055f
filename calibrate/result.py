"""The calibration result: one JSON document, written whole or not at all.

:func:`build_result` assembles it from an evaluation (the best point) and the
uncertainty analysis; :func:`write_json` writes it atomically (temporary file in the
target directory, then ``os.replace``), so a reader sees the previous complete file or
the new complete file, never a part. The same document is the checkpoint written after
each improving iteration (``converged`` false, ``message`` saying so).

Keys: ``params`` (every model parameter under its public name: what
``micromech simulate --params result.json`` reads), ``fitted``, ``std`` (None where
unidentifiable), ``std_z``, ``std_serial`` and ``serial_correlation`` (errors that allow
for residuals correlated along each series: :mod:`calibrate.uncertainty`), ``interval``,
``status``, ``correlation``, ``identifiability``,
``loss``, ``iterations``, ``evaluations``, ``wall_s``, ``compile_s``, ``program_loaded``,
``converged``,
``message``, ``at_optimum`` and ``at_optimum_reason`` (false, and why, where the point is
not an optimum: a checkpoint, an interrupted, failed or unconverged fit; the standard
errors are then those of that point), ``tests`` (settings and fit metrics per test),
``settings``, ``start``; every
key is described in docs/calibration.md, "The result".
"""

from __future__ import annotations

import json
import math
import os
from pathlib import Path

import numpy as np

from micromech._atomic import atomic_write
from micromech._checks import NotFiniteJSON, loads_finite
from micromech.params import to_public

from .profile import describe, widen
from .uncertainty import (  # noqa: F401
    INTERVAL_ONE_SIGMA,
    INTERVAL_PROFILE,
    INTERVAL_WIDENED,
    RESIDUAL_SDS,
    analyse,
    residual_check,
    summarise,
)

__all__ = ["FORMAT", "build_result", "parameter_table", "read_json", "write_json"]

FORMAT = "micromech-calibration/1"


def _clean(x):
    """JSON-safe copy: numpy scalars to floats, non-finite numbers to None."""
    if isinstance(x, dict):
        return {str(k): _clean(v) for k, v in x.items()}
    if isinstance(x, (list, tuple)):
        return [_clean(v) for v in x]
    if isinstance(x, np.ndarray):
        return _clean(x.tolist())
    if isinstance(x, (bool, np.bool_)):
        return bool(x)
    if isinstance(x, (int, np.integer)):
        return int(x)
    if isinstance(x, (float, np.floating)):
        x = float(x)
        return x if math.isfinite(x) else None
    return x


def write_json(path: str | os.PathLike, doc: dict) -> None:
    """Write ``doc`` as JSON atomically (temporary file + ``os.replace``)."""
    path = Path(path)
    text = json.dumps(_clean(doc), indent=2, allow_nan=False) + "\n"
    path.resolve().parent.mkdir(parents=True, exist_ok=True)
    atomic_write(path, lambda fh: fh.write(text))


def read_json(path: str | os.PathLike) -> dict:
    """Read a result (or checkpoint) file.

    Raises
    ------
    ValueError
        Naming the file, where it is not valid UTF-8 JSON (a truncated file, or one
        edited by hand: the position is given), holds NaN or Infinity (no JSON, which
        :func:`write_json` never writes: it writes null; Python's json reads them as
        floats, and a resumed loss of Infinity was quoted as the earlier run's) or is not
        a JSON object.
    OSError
        Where the file cannot be read.
    """
    try:
        doc = loads_finite(Path(path).read_text(encoding="utf-8"))
    except NotFiniteJSON as exc:
        raise ValueError(
            f"{os.fspath(path)!r}: {exc}, so the file was changed since micromech wrote it, "
            "or is not a result"
        ) from None
    except RecursionError:
        raise ValueError(f"{os.fspath(path)!r}: not valid JSON (nested too deeply)") from None
    except ValueError as exc:  # (JSONDecodeError, UnicodeDecodeError)
        raise ValueError(
            f"{os.fspath(path)!r}: not valid JSON ({exc}); micromech writes a result whole, "
            "so the file was cut short or changed since, or is not a result"
        ) from None
    if not isinstance(doc, dict):
        raise ValueError(
            f"{os.fspath(path)!r}: a calibration result is a JSON object, this file holds "
            f"a {type(doc).__name__}"
        )
    return doc


def metrics_by_test(objective, r, names: list[str]) -> list[dict]:
    """RMS misfit per test and quantity (data unit and % of the largest data value)."""
    per = [{"name": n, "rms": {}, "rms_pct_of_max": {}, "bias": {}, "points": {}} for n in names]
    for m in objective.metrics(r):
        t = per[m["test"]]
        q = m["quantity"]
        t["rms"][q] = m["rms"]
        t["rms_pct_of_max"][q] = m["rms_pct_of_max"]
        t["bias"][q] = m["bias"]
        t["points"][q] = m["points"]
    return per


def build_result(
    objective,
    ev,
    *,
    converged: bool,
    message: str,
    iterations: int,
    evaluations: int,
    wall_s: float,
    extra: dict | None = None,
    weak: float = 0.1,
    unidentifiable: float = 1.0,
    profiles: list[dict] | None = None,
    not_at_optimum: str | None = None,
    start_losses=(),
) -> dict:
    """The result document at evaluation ``ev`` (see the module docstring).

    ``not_at_optimum`` says why ``ev`` is not an optimum (a checkpoint, an interrupted or
    failed fit); None for the end point of a fit, which is then an optimum if it
    ``converged``. The document's ``at_optimum`` and ``at_optimum_reason`` carry it: the
    standard errors are computed at ``ev`` whatever it is. ``start_losses``: the end
    losses of the starts the fit ran (:func:`calibrate.uncertainty.residual_check`).
    """
    if not_at_optimum is None and not converged:
        not_at_optimum = f"the fit ended without converging ({message})"
    tr = objective.transform
    model = objective.model
    theta = np.asarray(tr.to_theta(ev.z), float)
    mat = model.material_for(theta)
    params = to_public(mat)
    r, J = ev.weighted(objective.robust, objective.robust_scale)
    lengths = [len(s) for s in objective.series]
    unc = analyse(J, r, tr, ev.z, weak=weak, unidentifiable=unidentifiable, series=lengths)
    serial = unc["serial_correlation"]
    for row, s in zip(serial["series"], objective.series, strict=True):
        row["test"], row["quantity"] = model.specs[s.test].name, s.quantity
    if profiles:
        unc = widen(unc, profiles, tr, ev.z, weak=weak, unidentifiable=unidentifiable)
        words = [describe(p) for p in profiles]
        unc["identifiability"] = {**unc["identifiability"], "profiles": words}
        unc["identifiability"]["summary"] = (
            summarise(unc["status"], conditional=True)
            + "; profiles of the unidentifiable parameter(s) widen the others' errors: "
            + "; ".join(words)
        )
        if serial["material"]:  # (conditional errors, as std_conditional)
            unc["identifiability"]["summary"] += (
                "; " + serial["summary"] + " (before the profiles' widening)"
            )
    doc = {
        "format": FORMAT,
        "params": params,
        "fitted": list(tr.names),
        "values": {n: float(v) for n, v in zip(tr.names, theta, strict=True)},
        "std": unc["std"],
        "std_z": unc["std_z"],
        "std_conditional": unc.get("std_conditional", unc["std"]),
        "std_serial": unc["std_serial"],
        "serial_correlation": serial,
        "interval": unc["interval"],
        "interval_kind": unc["interval_kind"],
        "status": unc["status"],
        "correlation": unc["correlation"],
        "identifiability": unc["identifiability"],
        "residual_variance": unc["residual_variance"],
        "dof": unc["dof"],
        "residual_check": residual_check(
            unc["residual_variance"], unc["dof"], start_losses, serial
        ),
        "loss": ev.loss,
        "rms_residual": float(np.sqrt(np.mean(ev.r**2))),
        "residuals": int(ev.r.size),
        "iterations": int(iterations),
        "evaluations": int(evaluations),
        "wall_s": float(wall_s),
        "compile_s": float(objective.compile_s),
        "compile_cpu_s": float(objective.compile_cpu_s),
        "program_loaded": bool(objective.program_loaded),
        "converged": bool(converged),
        "message": message,
        "at_optimum": not_at_optimum is None,
        "at_optimum_reason": None
        if not_at_optimum is None
        else f"{not_at_optimum}: the standard errors, correlations and identifiability are "
        "those of this point, not of an optimum",
        "robust": objective.robust,
        "tests": metrics_by_test(objective, ev.r, [s.name for s in model.specs]),
    }
    if profiles:
        doc["profiles"] = [
            {
                "name": p["name"],
                "lower": p["lower"],
                "upper": p["upper"],
                "bound_kind": p.get("bound_kind", {"lower": None, "upper": None}),
                "scanned": p["scanned"],
                "threshold": p["threshold"],
                "points": [
                    {
                        "value": q["value"],
                        "loss": q["loss"],
                        "dloss": q["dloss"],
                        "compatible": q["compatible"],
                        "values": {
                            n: float(v)
                            for n, v in zip(
                                tr.names, np.asarray(tr.to_theta(np.asarray(q["z"]))), strict=True
                            )
                        },
                    }
                    for q in p["points"]
                ],
            }
            for p in profiles
        ]
    if extra:
        for k, v in extra.items():
            if k == "tests":
                for t, more in zip(doc["tests"], v, strict=True):
                    t.update(more)
            else:
                doc[k] = v
    return _clean(doc)


def parameter_table(doc: dict) -> list[str]:
    """The fitted parameters of a result document as lines of a table: name, value, one
    standard error (``std``), status and ``interval`` (by its ``interval_kind``: one
    sigma, ``theta(z -+ std_z)``; that joined with the profiles' compatible points; or a
    profile's 95 % bounds for a profiled parameter), in public units.

    Where the residuals are materially serially correlated (``serial_correlation``'s
    ``material``), a column after ``std`` gives ``std_serial``, the error that allows for
    it: the Gauss-Newton one understates the uncertainty there (9 to 12 times on the
    Karlsruhe tests), and a table of it alone would hide that.

    What ``micromech calibrate`` prints after its fit: the numbers an engineer looks for
    first, which are otherwise only in the JSON."""
    names = list(doc.get("fitted", []))
    if not names:
        return ["no fitted parameters"]
    profiled = {p["name"] for p in doc.get("profiles") or []}
    # (results written before session 32 have no interval_kind: a profiled parameter's
    # interval is its profile's, the others' one sigma)
    kinds = doc.get("interval_kind") or {
        n: INTERVAL_PROFILE if n in profiled else INTERVAL_ONE_SIGMA for n in names
    }

    def num(x, digits):
        text = "-" if x is None else f"{x:.{digits}g}"
        # (103 at two digits is '1e+02': whole numbers as they are)
        return f"{x:.0f}" if "e+" in text and abs(x) < 1e6 else text

    serial = bool((doc.get("serial_correlation") or {}).get("material"))
    rows = []
    for n in names:
        value = doc["values"][n]
        std = doc["std"].get(n)
        lo, hi = (doc.get("interval") or {}).get(n) or (None, None)
        if kinds.get(n) == INTERVAL_PROFILE:
            if lo is None and hi is None:
                where = "profile: no bound"
            elif lo is None:
                where = f"profile (95 %): below {num(hi, 3)}"
            elif hi is None:
                where = f"profile (95 %): above {num(lo, 3)}"
            else:
                where = f"profile (95 %): {num(lo, 3)} to {num(hi, 3)}"
        elif lo is None or hi is None:
            where = ""
        else:
            label = "1 sigma and profiles" if kinds.get(n) == INTERVAL_WIDENED else "1 sigma"
            where = f"{label}: {num(lo, 4)} to {num(hi, 4)}"
        row = [n, num(value, 6), "" if std is None else f"+- {num(std, 2)}"]
        if serial:
            s_std = (doc.get("std_serial") or {}).get(n)
            row.append("" if s_std is None else f"serial +- {num(s_std, 2)}")
        rows.append((*row, doc["status"][n], where))
    columns = len(rows[0]) - 1
    widths = [max(len(r[i]) for r in rows) for i in range(columns)]
    what = "value, one standard error, "
    if serial:
        what += "one allowing for the residuals' serial correlation, "
    lines = [f"fitted parameters ({what}status, interval):"]
    for r in rows:
        cells = [r[i].ljust(widths[i]) for i in range(columns)] + [r[columns]]
        lines.append("  " + "  ".join(cells).rstrip())
    return lines
