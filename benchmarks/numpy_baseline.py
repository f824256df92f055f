"""A plain NumPy implementation of the model, the speed baseline of the benchmarks.

What a careful engineer would write without JAX: a Python loop over load steps, NumPy
arrays over the contact orientations, the paper's 74-point rule (Bazant & Oh's 37
hemisphere points, built here from the generators of MODEL.md section 3), the general 3D
(Voigt) kinematics the paper uses, and the explicit Euler step with the same equations as
``micromech.integrator`` (scheme ``euler``): elastic trial pass, loading pass, the
consistency correction, and the bender-element G at every step. Bond damage is explicit
(f_ad within a step is the value at its start; the correction returns the contacts to
their yield surfaces after the bonds have weakened). It is written from
MODEL.md, independently of the library (only ``micromech.params`` supplies the numbers
of the materials), and the tests check that both give the same path.

Only drained and undrained triaxial compression are implemented: the benchmarks need no
more. Units as inside the model: N, mm, MPa, strain as a fraction, compression positive.
"""

from __future__ import annotations

import itertools
import math

import numpy as np

# Numerical constants of the model (the same values as in the library).
P_FLOOR = 1e-3  # MPa
YIELD_TOL = 1e-6
CORRECTION_CAP = 1.0
SATURATION_TAPER = 1e-2
SATURATION_TAPER_BONDED = 0.2  # f_ad0 > 0
F_STAR_FLOOR = 1e-9  # N
H_FLOOR = 1e-10
E_MAX = 13.28 / 8.0
GRADING = 2.0  # monotonic shearing: step j ends at (j / N) ** 2 of the strain

W = np.array([1.0, 1, 1, 2, 2, 2])  # work weights of Voigt components (tensor shear)
VOL = np.array([1.0, 1, 1, 0, 0, 0])
MEAN = VOL / 3.0

_GENERATORS = [
    ((1.0, 0.0, 0.0), 0.01072388573030),
    ((1 / math.sqrt(2), 1 / math.sqrt(2), 0.0), 0.02114160951980),
    ((0.951077869651, 0.308951267775, 0.0), 0.00535505590837),
    ((0.335154591939, 0.335154591939, 0.880535518310), 0.01677709091560),
    ((1 / math.sqrt(3), 1 / math.sqrt(3), 1 / math.sqrt(3)), 0.01884823095080),
]


def rule_74():
    """The 74-point rule as 37 hemisphere normals (37, 3) and weights (37,), sum 1."""
    normals, weights = [], []
    for gen, w in _GENERATORS:
        pts = {
            tuple(round(s * c, 12) for s, c in zip(signs, perm, strict=True))
            for perm in itertools.permutations(gen)
            for signs in itertools.product((1, -1), repeat=3)
        }
        for p in sorted(pts):
            first = next(c for c in p if abs(c) > 1e-12)
            if first > 0:  # one of each antipodal pair, carrying both weights
                normals.append(p)
                weights.append(2 * w)
    n = np.array(normals)
    n /= np.linalg.norm(n, axis=1, keepdims=True)
    w = np.array(weights)
    return n, w / w.sum()


def traction_matrices(n):
    """T (N, 3, 6): the traction sigma . n = T @ sigma_voigt, for each normal."""
    N = n.shape[0]
    T = np.zeros((N, 3, 6))
    n1, n2, n3 = n[:, 0], n[:, 1], n[:, 2]
    T[:, 0, 0], T[:, 0, 4], T[:, 0, 5] = n1, n3, n2
    T[:, 1, 1], T[:, 1, 3], T[:, 1, 5] = n2, n3, n1
    T[:, 2, 2], T[:, 2, 3], T[:, 2, 4] = n3, n2, n1
    return T


def triaxial_controls(axial_strain, steps, drained=True):
    """Six Voigt control rows per step: eps_11 driven to ``axial_strain`` (absolute
    target, graded steps), shear stresses held, and either both radial stresses held
    (drained) or the volume and sigma_22 - sigma_33 held (undrained)."""
    A_s = np.zeros((6, 6))
    A_e = np.zeros((6, 6))
    A_e[0, 0] = 1.0
    if drained:
        A_s[1, 1] = A_s[2, 2] = 1.0
    else:
        A_e[1, :3] = 1.0
        A_s[2, 1], A_s[2, 2] = 1.0, -1.0
    A_s[3, 3] = A_s[4, 4] = A_s[5, 5] = 1.0
    target = np.zeros(6)
    target[0] = axial_strain
    absolute = np.zeros(6, bool)
    absolute[0] = True
    ends = (np.arange(1, steps + 1) / steps) ** GRADING
    share = np.diff(np.concatenate([[0.0], ends]))
    left = np.cumsum(share[::-1])[::-1]
    return A_s, A_e, target, absolute, share, share / left


class Baseline:
    """The model on one material; :meth:`run` integrates a triaxial test."""

    def __init__(self, material):
        s, g = material.sand, material.grout
        self.d50, self.k_n0, self.k_t0, self.k_p0 = s.d50, s.k_n0, s.k_t0, s.k_p0
        self.n_exp, self.g_grain = s.n_exp, s.g_grain
        self.e_ref, self.p_ref, self.lam = s.e_ref, s.p_ref, s.lambda_csl
        self.tan_mu, self.tan_0, self.m_exp = math.tan(s.phi_mu), math.tan(s.phi_0), s.m
        self.fad0, self.xi, self.eta_b = float(g.fad0), float(g.xi), float(g.eta_b)
        self.delta_b, self.beta = float(g.delta_b), float(g.beta)
        self.bonded = self.fad0 > 0
        self.n, self.w = rule_74()
        self.T = traction_matrices(self.n)
        self.S = np.swapaxes(self.T, 1, 2) / W[None, :, None]  # (N, 6, 3)
        self.wS = (3.0 / self.d50) * self.w[:, None, None] * self.S
        self.nn = self.n[:, :, None] * self.n[:, None, :]
        self.t_perp = np.eye(3)[None] - self.nn

    # ------------------------------------------------------------------ packing
    def packing(self, sigma, eps, e0):
        e = (1.0 + e0) * math.exp(-VOL @ eps) - 1.0
        e_ok = min(max(e, 1e-6), E_MAX - 1e-6)
        nc = 13.28 - 8.0 * e_ok
        N_V = 3.0 * nc / (math.pi * self.d50**3 * (1.0 + e_ok))
        gamma = 8.0 * (1.0 + e_ok) / nc + 1.0  # d ln N_V / d eps_v
        p = MEAN @ sigma
        p_safe = p if p > P_FLOOR else P_FLOOR
        e_c = max(self.e_ref - self.lam * math.log(p_safe / self.p_ref), 1e-3)
        tau = (e_c / e_ok) ** self.m_exp * self.tan_mu
        q_sig = (-tau * self.m_exp * self.lam / (p_safe * e_c) if p > P_FLOOR else 0.0) * MEAN
        q_v = tau * self.m_exp * (1.0 + e_ok) / e_ok
        return dict(
            e=e, N_V=N_V, cf=3.0 / (N_V * self.d50), gamma=gamma, tau=tau, q_sig=q_sig, q_v=q_v
        )

    # ------------------------------------------------------------------ contacts
    def adhesion(self, rho_max):
        return self.fad0 * np.exp(-np.maximum(rho_max - self.delta_b, 0.0) / self.eta_b)

    def rho(self, disp, path):
        opening = np.maximum(-np.sum(self.n * disp, axis=1), 0.0)
        return np.sqrt((self.beta * opening) ** 2 + path**2)

    def split(self, f):
        f_n = np.sum(self.n * f, axis=1)
        f_t = f - f_n[:, None] * self.n
        T = np.linalg.norm(f_t, axis=1)
        t = np.where(T[:, None] > 1e-15, f_t / np.where(T > 1e-15, T, 1.0)[:, None], 0.0)
        return f_n, T, t

    def tangent(self, f, state, tau):
        f_n, T, t = self.split(f)
        if self.bonded:
            f_ad = self.adhesion(state["rho_max"])
            f_star = f_n + self.xi * f_ad
        else:
            f_ad = np.zeros_like(f_n)
            f_star = f_n
        f_hat = f_n + f_ad
        scale = self.g_grain * self.d50**2
        ratio_k = np.maximum(f_star / scale, F_STAR_FLOOR / scale) ** self.n_exp
        k_n, k_t = self.k_n0 * ratio_k, self.k_t0 * ratio_k
        # the sliding stiffness scales like k_n, k_t: k_p = k_p0 (f_n* / (G_g l^2))^n
        k_p = self.k_p0 * ratio_k
        dkp_df = np.where(f_star / scale > F_STAR_FLOOR / scale, self.n_exp * k_p / f_star, 0.0)
        Ce = self.nn / k_n[:, None, None] + self.t_perp / k_t[:, None, None]
        a = np.abs(f_hat) * tau
        kd = k_p * state["slip"]
        den = a + kd
        den = np.where(den > 0, den, 1.0)
        kappa = tau * kd / den
        k_slip = k_p * tau * a / den**2
        k_fhat = -kappa * tau / den
        k_tan = (kd / den) ** 2
        k_kp = tau * state["slip"] * a / den**2
        yield_f = T - f_hat * kappa
        ratio = np.where(f_hat > 0, T / np.where(f_hat > 0, f_hat, 1.0), 0.0)
        m = t + (self.tan_0 - ratio)[:, None] * self.n
        mu = kappa + f_hat * (k_fhat + k_kp * dkp_df)
        g = t - mu[:, None] * self.n
        H = f_hat * k_slip
        h_min = H_FLOOR * k_p
        H = np.where(np.abs(H) < h_min, np.where(H < 0, -h_min, h_min), H)
        return dict(
            Ce=Ce,
            m=m,
            g=g,
            c_tau=-f_hat * k_tan,
            H=H,
            yield_f=yield_f,
            f_hat=f_hat,
            f_ad=f_ad,
            k_n=k_n,
            k_t=k_t,
            T=T,
        )

    def shear_modulus(self, pk, tg):
        """Bender-element G = 1 / (4 C_1313), axial direction 1, radial 3 (MPa)."""
        a2, b2 = self.n[:, 0] ** 2, self.n[:, 2] ** 2
        c = (1 / tg["k_n"] - 1 / tg["k_t"]) * a2 * b2 + (a2 + b2) / (4 * tg["k_t"])
        C = 9.0 / (pk["N_V"] * self.d50**2) * np.sum(self.w * c)
        return 1.0 / (4.0 * C)

    # ------------------------------------------------------------------ one step
    def increment(self, sigma, eps, state, ctrl, e0):
        A_s, A_e, target, absolute, share, fraction = ctrl
        pk = self.packing(sigma, eps, e0)
        f = pk["cf"] * (self.T @ sigma)  # (N, 3)
        tg = self.tangent(f, state, pk["tau"])
        value = A_s @ sigma + A_e @ eps
        r = np.where(absolute, (target - value) * fraction, target * share)
        Ce, m0, g0, H, c_tau = tg["Ce"], tg["m"], tg["g"], tg["H"], tg["c_tau"]
        cf, gamma = pk["cf"], pk["gamma"]
        Cf = np.einsum("ade,ae->ad", Ce, f)
        CT = Ce @ self.T  # (N, 3, 6)

        def solve(w, tv):
            # tv: sliding direction of the contacts without a shear force (zero else)
            m, g = m0 + tv, g0 + tv
            gT = np.einsum("ad,adk->ak", g, self.T)
            gf = np.sum(g * f, axis=1)
            inv_h = w / H  # each contact's plastic share of the step
            lin = cf * gT + c_tau[:, None] * pk["q_sig"][None, :]  # (N, 6)
            A = cf * CT + (inv_h[:, None] * m)[:, :, None] * lin[:, None, :]
            beta = -gamma * Cf + (inv_h * (-gamma * gf + c_tau * pk["q_v"]))[:, None] * m
            D = np.einsum("akd,adj->kj", self.wS, A)
            b = np.einsum("akd,ad->k", self.wS, beta)
            M = np.block([[-D, np.eye(6) - np.outer(b, VOL)], [A_s, A_e]])
            x = np.linalg.solve(M, np.concatenate([np.zeros(6), r]))
            dsigma, deps = x[:6], x[6:]
            dev = VOL @ deps
            df = cf * (self.T @ dsigma) - gamma * f * dev
            dtau = pk["q_sig"] @ dsigma + pk["q_v"] * dev
            num = np.sum(g * df, axis=1) + c_tau * dtau
            return dsigma, deps, df, num, inv_h * num, M

        # elastic trial; a contact without a shear force (apex of its yield cone)
        # slides along its trial shear-force increment (unless that is round-off);
        # plastic share of the step after the yield surface is reached; verification:
        # contacts the coupled solve unloads are dropped, solved again
        zero = np.zeros_like(m0)
        _, _, df, trial, _, _ = solve(np.zeros(len(H)), zero)
        df_n = np.sum(self.n * df, axis=1)
        df_t = df - df_n[:, None] * self.n
        size = np.linalg.norm(df_t, axis=1)
        real = (tg["T"] <= 1e-15) & (size > 64 * np.finfo(float).eps * (np.abs(df_n) + size))
        tv = np.where(real[:, None], df_t / np.where(real, size, 1.0)[:, None], 0.0)
        trial = trial + np.sum(tv * df, axis=1)
        tol = YIELD_TOL * (tg["f_hat"] * pk["tau"] + 1e-30)
        pos = trial > 0
        w = np.where(pos, np.clip((tg["yield_f"] + tol + trial) / np.where(pos, trial, 1), 0, 1), 0)
        w = np.where(solve(w, tv)[3] > 0, w, 0.0)
        dsigma, deps, df, num, _, M = solve(w, tv)
        m = m0 + tv
        dslip = w * np.maximum(num, 0.0) / H
        ddisp = np.einsum("ade,ae->ad", Ce, df) + m * dslip[:, None]
        dwp = pk["N_V"] * np.sum(self.w * np.sum(f * m, axis=1) * dslip)
        bad = not (np.all(np.isfinite(dsigma)) and np.all(np.isfinite(deps)))
        inc = dict(dsigma=dsigma, deps=deps, dslip=dslip, ddisp=ddisp, dwp=dwp, M=M)
        return inc, pk, tg, bad

    def correction(self, sigma, eps, state, slip_step, M, e0):
        """Return the contacts to their yield surfaces (the slip capped at the step's own
        slip); the strain of the extra slip is a residual of the step's mixed-control
        system ``M``, solved for the (stress, strain) change that keeps every control row
        (one Newton correction)."""
        pk = self.packing(sigma, eps, e0)
        f = pk["cf"] * (self.T @ sigma)
        f_n, T, t = self.split(f)
        f_ad = self.adhesion(state["rho_max"]) if self.bonded else 0.0
        f_hat = f_n + f_ad
        pos = f_hat > 0
        f_hat_safe = np.where(pos, f_hat, 1.0)
        ratio = np.where(pos, T / f_hat_safe, 0.0)
        tau = pk["tau"]
        reachable = pos & (ratio < tau * (1.0 - 1e-9))
        gap = np.maximum(tau - ratio, 1e-12 * tau)
        f_star = f_n + self.xi * f_ad if self.bonded else f_n
        scale = self.g_grain * self.d50**2
        k_p = self.k_p0 * np.maximum(f_star / scale, F_STAR_FLOOR / scale) ** self.n_exp
        need = np.maximum(np.abs(f_hat_safe) * tau * ratio / (k_p * gap), 0.0)
        cap = CORRECTION_CAP * np.maximum(slip_step, 0.0)
        width = SATURATION_TAPER_BONDED if self.bonded else SATURATION_TAPER
        x = np.clip((1.0 - ratio / tau) / width, 0.0, 1.0)
        taper = x * x * (3.0 - 2.0 * x)  # fades out before saturation
        extra = np.where(reachable, taper * np.clip(need - state["slip"], 0.0, cap), 0.0)
        dd = extra[:, None] * (t + (self.tan_0 - ratio)[:, None] * self.n)
        extra_eps = np.einsum("akd,ad->k", self.wS, dd)
        x = np.linalg.solve(M, np.concatenate([extra_eps, np.zeros(6)]))
        if not np.all(np.isfinite(x)):
            x = np.zeros(12)
        dwp = pk["N_V"] * np.sum(self.w * np.sum(f * dd, axis=1))
        new = dict(state, slip=state["slip"] + extra)
        if self.bonded:
            dn = np.sum(self.n * dd, axis=1)
            new["disp"] = state["disp"] + dd
            new["path"] = state["path"] + np.linalg.norm(dd - dn[:, None] * self.n, axis=1)
            new["rho_max"] = np.maximum(state["rho_max"], self.rho(new["disp"], new["path"]))
        return sigma + x[:6], eps + x[6:], new, dwp

    def advance(self, state, inc):
        new = dict(state, slip=state["slip"] + np.maximum(inc["dslip"], 0.0))
        if self.bonded:
            dn = np.sum(self.n * inc["ddisp"], axis=1)
            dpath = np.linalg.norm(inc["ddisp"] - dn[:, None] * self.n, axis=1)
            new["disp"] = state["disp"] + inc["ddisp"]
            new["path"] = state["path"] + dpath
            new["rho_max"] = np.maximum(state["rho_max"], self.rho(new["disp"], new["path"]))
        return new

    # ------------------------------------------------------------------ driver
    def run(self, e0, p0, axial_strain, steps, drained=True):
        """Triaxial compression from the isotropic state (p0 MPa, e0) to ``axial_strain``
        (fraction) in ``steps`` graded Euler steps.

        Returns a dict of arrays (steps + 1,): eps_axial, eps_vol, q, p, u (MPa),
        void_ratio, G (MPa), status (0 ok; the state freezes at the first failure)."""
        controls = triaxial_controls(axial_strain, steps, drained)
        A_s, A_e, target, absolute, share, fraction = controls
        N = len(self.w)
        sigma = np.array([p0, p0, p0, 0.0, 0.0, 0.0])
        eps = np.zeros(6)
        state = {"slip": np.zeros(N)}  # isotropic start: no tangential force, no slip
        if self.bonded:
            state.update(disp=np.zeros((N, 3)), path=np.zeros(N), rho_max=np.zeros(N))
        w_plastic, status = 0.0, 0
        rows = []
        for j in range(steps + 1):
            ctrl = (
                A_s,
                A_e,
                target,
                absolute,
                share[min(j, steps - 1)],
                fraction[min(j, steps - 1)],
            )
            inc, pk, tg, bad = self.increment(sigma, eps, state, ctrl, e0)
            rows.append((sigma.copy(), eps.copy(), pk["e"], self.shear_modulus(pk, tg), status))
            if j == steps:
                break
            step_status = 1 if bad else 0
            if np.any(tg["f_hat"] <= 0):
                step_status = 2
            if pk["e"] <= 0 or pk["e"] >= E_MAX:
                step_status = 3
            if status != 0 or step_status != 0:
                status = status or step_status
                continue
            new_state = self.advance(state, inc)
            sigma, eps, state, dwp = self.correction(
                sigma + inc["dsigma"], eps + inc["deps"], new_state, inc["dslip"], inc["M"], e0
            )
            w_plastic += inc["dwp"] + dwp
        s = np.array([r[0] for r in rows])
        e = np.array([r[1] for r in rows])
        sr = 0.5 * (s[:, 1] + s[:, 2])
        return dict(
            eps_axial=e[:, 0],
            eps_vol=e[:, :3].sum(axis=1),
            q=s[:, 0] - sr,
            p=s[:, :3].mean(axis=1),
            u=np.zeros(len(s)) if drained else p0 - sr,
            void_ratio=np.array([r[2] for r in rows]),
            G=np.array([r[3] for r in rows]),
            status=np.array([r[4] for r in rows]),
        )


def simulate_triaxial(material, e0, p0_kpa=100.0, axial_strain_pct=20.0, steps=200, drained=True):
    """Triaxial compression with the NumPy baseline, boundary units as the library's
    scenes (kPa, percent); returns model units (see :meth:`Baseline.run`)."""
    return Baseline(material).run(
        float(e0), p0_kpa / 1000.0, axial_strain_pct / 100.0, int(steps), drained
    )
