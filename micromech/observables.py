"""What a scene reports (MODEL.md section 7), derived from the integrator's frames.

:func:`derive` is pure JAX (differentiable, used by calibration and sensitivity
studies) and returns model units; :class:`Result` holds the user-facing columns in kPa,
percent and MPa, with the unit in every name, and writes them as CSV.
"""

from __future__ import annotations

from dataclasses import dataclass, field

import jax.numpy as jnp
import numpy as np

from ._atomic import atomic_write
from ._safe import safe_sqrt
from .homogenisation import Kinematics
from .integrator import STATUS_NAME


def derive(frames, kin: Kinematics, sigma0, drained) -> dict:
    """Observables along the path, in model units (MPa, strain as fraction).

    Keys: eps_axial, eps_radial, eps_vol, eps_q, sigma_axial, sigma_radial, q, p, u,
    stress_ratio, phi_mob (rad), void_ratio, w_plastic, and G (MPa) and bond_ratio when
    computed; for general scenes also the Voigt arrays sigma and eps.
    """
    s, e = frames.sigma, frames.eps
    if kin.name == "axisym":
        ea, er = e[:, 0], e[:, 1]
        sa, sr = s[:, 0], s[:, 1]
        ev = ea + 2 * er
        eq = 2.0 / 3.0 * (ea - er)
        sr0 = sigma0[1]
    else:
        ea, er = e[:, 0], 0.5 * (e[:, 1] + e[:, 2])
        sa, sr = s[:, 0], 0.5 * (s[:, 1] + s[:, 2])
        ev = e[:, 0] + e[:, 1] + e[:, 2]
        dev = e[:, :3] - ev[:, None] / 3.0
        j2 = jnp.sum(dev**2, axis=1) + 2.0 * jnp.sum(e[:, 3:] ** 2, axis=1)
        eq = safe_sqrt(2.0 / 3.0 * j2)
        sr0 = 0.5 * (sigma0[1] + sigma0[2])
    q = sa - sr
    p = (sa + 2.0 * sr) / 3.0
    big = jnp.maximum(sa, sr)
    small = jnp.minimum(sa, sr)
    # sin phi = (big - small) / (big + small); at zero stress (an unconfined test's
    # start) both arguments are 0, where arctan2's derivative is 0 / 0: phi = 0 there,
    # with a zero derivative (the stress is zero whatever the parameters)
    num, den = big - small, 2.0 * safe_sqrt(big * small)
    some = (num > 0) | (den > 0)
    phi = jnp.arctan2(jnp.where(some, num, 0.0), jnp.where(some, den, 1.0))
    ok = jnp.abs(p) > 1e-12
    ratio = jnp.where(ok, q / jnp.where(ok, p, 1.0), 0.0)
    u = jnp.where(drained, 0.0, sr0 - sr)  # drained may be traced
    out = dict(
        eps_axial=ea,
        eps_radial=er,
        eps_vol=ev,
        eps_q=eq,
        sigma_axial=sa,
        sigma_radial=sr,
        q=q,
        p=p,
        u=u,
        stress_ratio=ratio,
        phi_mob=phi,
        void_ratio=frames.void_ratio,
        w_plastic=frames.w_plastic,
    )
    if frames.G is not None:
        out["G"] = frames.G
    if frames.bond_ratio is not None:
        out["bond_ratio"] = frames.bond_ratio
    if kin.name != "axisym":
        out["sigma"] = s
        out["eps"] = e
    return out


# model-unit key -> (CSV column, factor)
CSV_COLUMNS = {
    "eps_axial": ("eps_axial_pct", 100.0),
    "eps_vol": ("eps_vol_pct", 100.0),
    "q": ("q_kPa", 1000.0),
    "p": ("p_kPa", 1000.0),
    "u": ("u_kPa", 1000.0),
    "void_ratio": ("void_ratio", 1.0),
    "G": ("G_MPa", 1.0),
    "bond_ratio": ("bond_ratio", 1.0),
    "eps_radial": ("eps_radial_pct", 100.0),
    "eps_q": ("eps_q_pct", 100.0),
    "sigma_axial": ("sigma_axial_kPa", 1000.0),
    "sigma_radial": ("sigma_radial_kPa", 1000.0),
    "stress_ratio": ("stress_ratio", 1.0),
    "phi_mob": ("phi_mob_deg", 180.0 / np.pi),
    "w_plastic": ("w_plastic_kPa", 1000.0),
}
REQUIRED_CSV = (
    "eps_axial_pct",
    "eps_vol_pct",
    "q_kPa",
    "p_kPa",
    "u_kPa",
    "void_ratio",
    "G_MPa",
    "bond_ratio",
)
VOIGT_NAMES = ("11", "22", "33", "23", "13", "12")


def user_columns(obs: dict, *, bonded: bool) -> dict[str, np.ndarray]:
    """Model-unit observables to user columns (kPa, %, MPa, degrees)."""
    cols = {}
    n = len(np.asarray(obs["q"]))
    for key, (name, factor) in CSV_COLUMNS.items():
        if key in obs:
            cols[name] = np.asarray(obs[key], float) * factor
    if "bond_ratio_pct" not in cols and "bond_ratio" not in cols:
        # clean sand: no bonds, none broken (the ratio is undefined; 0 states "no bonds")
        cols["bond_ratio"] = np.zeros(n) if not bonded else np.ones(n)
    if "G_MPa" not in cols:
        cols["G_MPa"] = np.full(n, np.nan)
    if "sigma" in obs:
        for i, c in enumerate(VOIGT_NAMES):
            cols[f"sigma_{c}_kPa"] = np.asarray(obs["sigma"][:, i]) * 1000.0
            cols[f"eps_{c}_pct"] = np.asarray(obs["eps"][:, i]) * 100.0
    return cols


def write_csv_atomic(path, columns: dict[str, np.ndarray], header_lines=()):
    """Write columns as CSV, whole or not at all (temp file + os.replace)."""
    names = list(columns)
    data = np.column_stack([np.asarray(columns[k], float) for k in names])

    def write(fh):
        for line in header_lines:
            fh.write(f"# {line}\n")
        fh.write(",".join(names) + "\n")
        np.savetxt(fh, data, delimiter=",", fmt="%.10g")

    atomic_write(path, write)


@dataclass
class Result:
    """A finished simulation: user columns plus status and provenance."""

    scene: str
    columns: dict[str, np.ndarray]
    status: int
    message: str
    failed_step: int | None
    params: dict = field(default_factory=dict)
    settings: dict = field(default_factory=dict)
    frames: object = None  # raw frames (model units), per-orientation history if asked

    def __getitem__(self, name):
        return self.columns[name]

    @property
    def ok(self) -> bool:
        return self.status == 0

    def peak(self) -> dict:
        """The state of largest |q| along the path (user units).

        A result with no q_kPa column, no rows, or no finite q is refused with a
        ValueError that says so (NumPy's own error named none of it)."""
        if "q_kPa" not in self.columns:
            raise ValueError(
                f"this {self.scene!r} result has no 'q_kPa' column, so no peak; its "
                f"columns: {', '.join(self.columns) or 'none'}"
            )
        q = np.asarray(self.columns["q_kPa"], float)
        if q.size == 0:
            raise ValueError(f"this {self.scene!r} result has no rows ({self.message}): no peak")
        if not np.any(np.isfinite(q)):
            raise ValueError(
                f"this {self.scene!r} result's q_kPa is not finite at any of its {q.size} "
                f"rows ({self.message}): no peak"
            )
        i = int(np.nanargmax(np.where(np.isfinite(q), np.abs(q), np.nan)))
        return {k: float(v[i]) for k, v in self.columns.items()}

    def to_csv(self, path):
        """Write the result to ``path`` as ``micromech simulate`` does (README,
        "Conventions and units"): ``#`` lines (how the run ended, then ``key = value`` for
        the settings and every parameter), the header and one row per step. Written
        atomically: whole or not at all."""
        lines = [f"micromech {self.scene}: {self.message}"]
        # (how the run ended, for a script: the first line says it in words)
        lines.append(f"status = {STATUS_NAME.get(self.status, self.status)}")
        if self.failed_step is not None:
            lines.append(f"failed_step = {self.failed_step}")
        lines += [
            f"{k} = {v:.10g}" if isinstance(v, float) else f"{k} = {v}"
            for k, v in self.settings.items()
        ]
        lines += [f"{k} = {v:.10g}" for k, v in self.params.items()]
        order = list(REQUIRED_CSV) + [k for k in self.columns if k not in REQUIRED_CSV]
        write_csv_atomic(path, {k: self.columns[k] for k in order}, lines)
