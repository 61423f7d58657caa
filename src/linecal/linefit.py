"""The generalised line-projection fit: every observation, through mrcal's projection.

    fit = fit_session(obs, meta, FitSettings(), initial=paper_block)
    fit.fx_px, fit.sigmas["fx"], fit.to_dict()      # plain types for YAML
    model = cameramodel(fit, pixels)                # mrcal.cameramodel, imagersize (pixels, 1)

`obs` holds the columns of observations.vnl (row stripe edge pan_deg u_px ...):
one row per tracked edge per capture; `(stripe, edge)` is one physical edge.

Model (the pan plane; signs as `linecal.simulate`). Stripe s is the board line
{p: n_s . p = D}, n_s = (sin psi_s, cos psi_s), D = board.distance_mm (fixed:
it sets the scale). Its edge e is parametrised by its bearing beta_e (angle
from +z toward +x): p = rho_e (sin beta_e, cos beta_e), rho_e = D / cos(beta_e
- psi_s), so X_se = D tan(beta_e - psi_s). Bearings rather than X decouple psi
from the edges: with the projection centre on the pan axis psi has no effect
at all. At physical pan phi the head sees (x_h, z_h) = rho (sin(beta - phi),
cos(beta - phi)); the projection centre sits at c = (c_x, c_z) in the head
frame, p_cam = (x_h - c_x, 0, z_h - c_z), u = mrcal.project(p_cam, lensmodel,
intrinsics)[0]. Angles are per stripe, from its median pan reading r_s (a
constant pan offset per stripe is exactly a rotation of its board: psi_s):

    phi = (reading - r_s) + sum_j [a_j sin(2 pi reading / P_j) + b_j cos(...)] + delta_k

delta_k, the random pan error of capture k, is estimated with the prior
sigma turntable.accuracy_deg: the same as marginalising that error, which is
common to every edge of a capture (correlated noise, not iid).

Lens models: LENSMODEL_OPENCV4 (free fx = fy, cx = u0, k1, k2; cy = 0,
p1 = p2 = 0) or LENSMODEL_OPENCV8 (free k1..k6, tangential 0).

Procedure:
1. bearings by back-projection with the initial intrinsics (closed form);
2. stage A: fx, u0, k1, k2 and the bearings with c = 0 and iid noise, by
   scipy's least_squares (trf, sparse analytic Jacobian from mrcal's
   gradients); gross outliers (4 k sigma) out;
3. observability: the normal matrix of the candidate globals, marginal over
   the bearings and scaled by plausible ranges; a direction the data fix
   worse than its range is held, the most dispensable parameter first (k6,
   k5, k4, c_x, turntable terms, k3, c_z, k2), and reported with the
   sensitivity of fx and u0 to it;
4. stage B: the full model by Levenberg-Marquardt on the exact normal
   equations (per-capture pan errors eliminated by a Schur complement; the
   bearings' block is then block diagonal per stripe), with a line search;
   trf's inexact lsmr steps need tens of evaluations here (10 s and more).
   psi_s is freed only where the data fix it to 1/10 of its prior (it acts
   through c: with c ~ 0 it is a flat, curved valley). Outliers (k sigma,
   MAD) are re-decided from all observations each round.
Covariance: the inverse normal matrix at the solution, with sigma_u from the
residuals (chi^2 over the degrees of freedom the data use, the priors' share
taken out).

Unobservable by construction: a turntable scale error (degenerate with fx: fx
is in units of the turntable's angle scale); without board.distance_mm the
offset c (only c / D enters: c is held at 0 and its sensitivity reported).
"""

from __future__ import annotations

import math
import time
from collections.abc import Mapping
from dataclasses import dataclass, field, fields

import mrcal
import numpy as np
import scipy.sparse as sp
from scipy.optimize import least_squares

from linecal import fileio
from linecal import lensmodel as lm
from linecal.errors import LinecalError

LENSMODELS = {
    # name -> (number of intrinsics, {distortion coefficient: index in the mrcal vector})
    "LENSMODEL_OPENCV4": (8, {"k1": 4, "k2": 5}),
    "LENSMODEL_OPENCV8": (12, {"k1": 4, "k2": 5, "k3": 8, "k4": 9, "k5": 10, "k6": 11}),
}
# Which candidate goes first when the data cannot fix a direction.
HOLD_PRIORITY = ("k6", "k5", "k4", "c_x", "tt", "k3", "c_z", "k2")
NEVER_HELD = ("fx", "u0", "k1")


@dataclass(frozen=True)
class FitSettings:
    """Knobs of the fit (the workflow's `mrcal_fit` config block)."""

    lensmodel: str = "LENSMODEL_OPENCV4"
    turntable_periods_deg: tuple[float, ...] = ()
    outlier_k: float = 5.0  # reject |residual| > k sigma (robust sigma: MAD)
    max_outlier_rounds: int = 6
    min_edge_observations: int = 3  # edges seen fewer times are not used
    fit_axis_offset_z: str = "auto"  # auto (held if unobservable) | fit | hold
    fit_axis_offset_x: str = "auto"
    pan_noise: str = "auto"  # auto: per-capture pan errors when accuracy_deg is stated | none
    psi_prior_deg: float = 10.0  # board normal vs. its initial value (Section 3.2's set-up)
    psi_hold_ratio: float = 0.1  # hold psi_s when its sigma exceeds this x the prior
    # plausible ranges for the observability check
    range_fx_rel: float = 0.05
    range_u0_rel: float = 0.05  # of the sensor length
    range_distortion: float = 0.5
    range_offset_rel: float = 0.05  # c_z (along the optical axis), of board.distance_mm
    range_offset_x_mm: float = 5.0  # c_x (sideways): a lens mount centred on the pan axis
    range_turntable_deg: float = 0.01
    band_points: int = 50
    max_iterations: int = 30  # Levenberg-Marquardt iterations per stage-B solve
    max_nfev: int = 100  # least_squares evaluations in stage A

    @classmethod
    def from_mapping(cls, values: Mapping | None) -> FitSettings:
        """Settings from a config mapping; unknown keys raise ValueError."""
        values = dict(values or {})
        unknown = sorted(set(values) - {f.name for f in fields(cls)})
        if unknown:
            raise ValueError(f"unknown mrcal_fit setting(s): {', '.join(unknown)}")
        if "turntable_periods_deg" in values:
            values["turntable_periods_deg"] = tuple(
                float(v) for v in values["turntable_periods_deg"] or ()
            )
        s = cls(**values)
        if s.lensmodel not in LENSMODELS:
            raise ValueError(f"lensmodel {s.lensmodel!r}: use one of {', '.join(LENSMODELS)}")
        for name in ("fit_axis_offset_z", "fit_axis_offset_x"):
            if getattr(s, name) not in ("auto", "fit", "hold"):
                raise ValueError(f"{name} must be auto, fit or hold")
        if s.pan_noise not in ("auto", "none"):
            raise ValueError("pan_noise must be auto or none")
        if any(p <= 0 for p in s.turntable_periods_deg):
            raise ValueError("turntable_periods_deg must be positive")
        return s


@dataclass
class LineFit:
    """Result of `fit_session`; `to_dict()` gives plain Python types."""

    lensmodel: str
    intrinsics: np.ndarray  # the full mrcal intrinsics vector
    names: list[str]  # global parameters
    values: dict[str, float]
    sigmas: dict[str, float | None]  # None for held parameters
    held: dict[str, str]  # held parameter -> why
    sensitivities: dict[str, dict[str, float]]  # d(fx, u0) / d(parameter), it fixed
    free_names: list[str]
    covariance: np.ndarray  # of the free globals, free_names order
    distance_mm: float | None
    accuracy_deg: float | None
    periods_deg: list[float]
    noise_px: float
    rms_px: float
    n_observations: int
    n_used: int
    rejected: list[dict]
    stripes: list[dict]
    distortion_band: dict[str, list[float]]
    converged: bool
    message: str
    runtime_s: float
    u_fit_px: np.ndarray = field(repr=False)  # per observation, input order
    residual_px: np.ndarray = field(repr=False)  # u_px - u_fit_px
    rejected_mask: np.ndarray = field(repr=False)
    p_cam: np.ndarray = field(repr=False)  # (N, 3) fitted camera-frame points
    notes: list[str] = field(default_factory=list)
    psi_free: list[bool] = field(default_factory=list)  # per stripe (sorted ids): psi_s fitted

    @property
    def fx_px(self) -> float:
        return self.values["fx"]

    @property
    def u0_px(self) -> float:
        return self.values["u0"]

    def to_dict(self) -> dict:
        v, s = self.values, self.sigmas
        ks = [k for k in ("k1", "k2", "k3", "k4", "k5", "k6") if k in v]
        out = {
            "lensmodel": self.lensmodel,
            "intrinsics": self.intrinsics,
            "fx_px": v["fx"],
            "u0_px": v["u0"],
            **{k: v[k] for k in ks},
            "fx_sigma_px": s["fx"],
            "u0_sigma_px": s["u0"],
            **{f"{k}_sigma": s[k] for k in ks},
            "rms_px": self.rms_px,
            "noise_px": self.noise_px,
            "n_observations": self.n_observations,
            "n_used": self.n_used,
            "n_rejected": self.n_observations - self.n_used,
            "held": {
                n: {
                    "reason": why,
                    "unit": _unit(n),
                    "fx_per_unit": self.sensitivities.get(n, {}).get("fx"),
                    "u0_per_unit": self.sensitivities.get(n, {}).get("u0"),
                }
                for n, why in self.held.items()
            },
            "axis_offset_mm": self._offset_dict(),
            "turntable": self._turntable_dict(),
            "stripes": self.stripes,
            "distortion_band": self.distortion_band,
            "converged": self.converged,
            "message": self.message,
            "notes": list(self.notes),
            "rejected": self.rejected,
        }
        return fileio.to_plain(out, nan_as_none=True)

    def _offset_dict(self) -> dict:
        out = {}
        for axis in ("z", "x"):
            name = f"c_{axis}"
            out[axis] = self.values[name]
            out[f"{axis}_sigma"] = self.sigmas[name]
            if name in self.held:
                out[f"{axis}_held"] = True
        fx_ratio = self.sensitivities["c_z"]["fx"]  # px per mm of c_z with D as given (or 1)
        scale = self.distance_mm or 1.0
        out["fx_per_mm"] = fx_ratio if self.distance_mm else None
        out["u0_per_mm_x"] = self.sensitivities["c_x"]["u0"] if self.distance_mm else None
        out["fx_per_offset_ratio"] = fx_ratio * scale  # px per unit c_z / D
        out["distance_mm"] = self.distance_mm
        out["scale"] = (
            "mm at board.distance_mm as stated: the data fix c / D; the sigmas leave out the "
            "distance's own error"
            if self.distance_mm
            else "no board.distance_mm: c held at 0 (only c / D enters)"
        )
        return out

    def _turntable_dict(self) -> dict:
        terms = []
        for p in self.periods_deg:
            row = {"period_deg": p}
            for kind in ("sin", "cos"):
                name = _tt_name(kind, p)
                row[f"{kind}_deg"] = self.values[name]
                row[f"{kind}_sigma_deg"] = self.sigmas[name]
                row[f"{kind}_held"] = name in self.held
            terms.append(row)
        return {
            "periods_deg": list(self.periods_deg),
            "terms": terms,
            "accuracy_deg": self.accuracy_deg,
            "per_capture_errors": "estimated with the accuracy_deg prior (marginalised)"
            if self.accuracy_deg
            else "not modelled (no turntable.accuracy_deg)",
            "scale": "unobservable: degenerate with fx (fx is in the turntable's angle units)",
        }


def _unit(name: str) -> str:
    """Unit of a global parameter."""
    if name in ("fx", "u0"):
        return "px"
    if name.startswith("c_"):
        return "mm"
    return "deg" if name.startswith("tt_") else "1"


def _tt_name(kind: str, period_deg: float) -> str:
    return f"tt_{kind}_{period_deg:g}"


# ------------------------------------------------------------ the problem -----


class _Problem:
    """Observations, parameter layout, residuals and the sparse Jacobian.

    Unknowns x = [free globals, free psi_s, bearings of used edges, delta_k];
    residuals = [(u_fit - u) / sigma_e, (psi - psi0) / sigma_psi, delta / sigma_t].
    """

    def __init__(self, obs, meta, settings: FitSettings):
        self.lensmodel = settings.lensmodel
        self.n_intrinsics, self.dist_index = LENSMODELS[self.lensmodel]
        stripe = np.asarray(obs["stripe"], dtype=np.int64)
        edge = np.asarray(obs["edge"], dtype=np.int64)
        row = np.asarray(obs["row"], dtype=np.int64)
        self.reading_deg = np.asarray(obs["pan_deg"], dtype=float)
        self.u = np.asarray(obs["u_px"], dtype=float)
        self.n = self.u.size
        if self.n == 0:
            raise LinecalError(None, "no observations", "run the edge stage on a session first")
        if not (np.all(np.isfinite(self.u)) and np.all(np.isfinite(self.reading_deg))):
            raise LinecalError(None, "non-finite u_px or pan_deg", "drop those observations")
        self.stripe_ids, self.s = np.unique(stripe, return_inverse=True)
        span = int(edge.max() - edge.min()) + 1
        keys, self.e = np.unique(
            (stripe - stripe.min()) * span + (edge - edge.min()), return_inverse=True
        )
        self.edge_keys = np.stack([keys // span + stripe.min(), keys % span + edge.min()], 1)
        self.rows, self.k = np.unique(row, return_inverse=True)
        self.S, self.E, self.K = len(self.stripe_ids), len(self.edge_keys), len(self.rows)
        self.edge_stripe = np.searchsorted(self.stripe_ids, self.edge_keys[:, 0])
        self.r_s_deg = np.array([np.median(self.reading_deg[self.s == i]) for i in range(self.S)])
        self.phi0 = np.radians(self.reading_deg - self.r_s_deg[self.s])
        dist = (meta.get("board") or {}).get("distance_mm")
        self.distance_mm = float(dist) if dist else None
        self.D = self.distance_mm or 1.0
        acc = (meta.get("turntable") or {}).get("accuracy_deg")
        self.accuracy_deg = float(acc) if acc else None
        self.pixels = int(meta["sensor"]["pixels"])
        self.periods = [float(p) for p in settings.turntable_periods_deg]
        self.names = ["fx", "u0", *self.dist_index, "c_z", "c_x"]
        self.n_tt0 = len(self.names)
        for p in self.periods:
            self.names += [_tt_name("sin", p), _tt_name("cos", p)]
        self.gi = {n: i for i, n in enumerate(self.names)}
        self.tt_basis = np.zeros((self.n, 2 * len(self.periods)))
        for j, p in enumerate(self.periods):
            w = 2 * np.pi * self.reading_deg / p
            self.tt_basis[:, 2 * j] = np.radians(np.sin(w))  # amplitudes in degrees
            self.tt_basis[:, 2 * j + 1] = np.radians(np.cos(w))
        self.sigma_e = 1.0
        self.sigma_t = None
        self.sigma_psi = math.radians(settings.psi_prior_deg)
        self.psi0 = np.zeros(self.S)

    def set_layout(self, g_free, psi_free, use_delta: bool, active):
        """Free globals (mask), free psi_s (mask), per-capture pan errors?, used observations."""
        self.g_free = np.asarray(g_free, dtype=bool).copy()
        self.psi_free = np.broadcast_to(np.asarray(psi_free, dtype=bool), (self.S,)).copy()
        self.use_delta = bool(use_delta) and self.sigma_t is not None
        self.active = np.flatnonzero(active)
        self.edge_used = np.bincount(self.e[self.active], minlength=self.E) > 0
        ng, npsi, nb = int(self.g_free.sum()), int(self.psi_free.sum()), int(self.edge_used.sum())
        self.op, self.ob = ng, ng + npsi
        self.od = self.ob + nb
        self.nx = self.od + (self.K if self.use_delta else 0)
        self.pcol = np.full(self.S, -1)
        self.pcol[self.psi_free] = self.op + np.arange(npsi)
        self.ecol = np.full(self.E, -1)
        self.ecol[self.edge_used] = self.ob + np.arange(nb)
        # bearings are contiguous per stripe (edges sorted by stripe, then edge)
        counts = np.bincount(self.edge_stripe[self.edge_used], minlength=self.S)
        ends = np.cumsum(counts)
        self.beta_blocks = [(int(e - c), int(e)) for c, e in zip(counts, ends, strict=True) if c]
        a = self.active
        cols = [np.broadcast_to(np.arange(ng), (a.size, ng)), self.pcol[self.s[a]][:, None]]
        cols.append(self.ecol[self.e[a]][:, None])
        if self.use_delta:
            cols.append((self.od + self.k[a])[:, None])
        cols = np.concatenate(cols, axis=1)
        self.jmask = (cols >= 0).ravel()
        prior_cols = [self.pcol[self.psi_free]]
        if self.use_delta:
            prior_cols.append(self.od + np.arange(self.K))
        prior_cols = np.concatenate(prior_cols)
        nnz_row = (cols >= 0).sum(axis=1)
        self.indptr = np.concatenate(
            [[0], np.cumsum(nnz_row), nnz_row.sum() + np.arange(1, prior_cols.size + 1)]
        )
        self.indices = np.concatenate([cols.ravel()[self.jmask], prior_cols]).astype(np.int32)
        self.n_res = a.size + prior_cols.size

    def pack(self, st) -> np.ndarray:
        parts = [st["g"][self.g_free], st["psi"][self.psi_free], st["beta"][self.edge_used]]
        if self.use_delta:
            parts.append(st["delta"])
        return np.concatenate(parts)

    def unpack(self, x, st) -> dict:
        st = {k: v.copy() for k, v in st.items()}
        st["g"][self.g_free] = x[: self.op]
        st["psi"][self.psi_free] = x[self.op : self.ob]
        st["beta"][self.edge_used] = x[self.ob : self.od]
        if self.use_delta:
            st["delta"] = x[self.od :].copy()
        return st

    def intrinsics(self, g) -> np.ndarray:
        intr = np.zeros(self.n_intrinsics)
        intr[0] = intr[1] = g[self.gi["fx"]]
        intr[2] = g[self.gi["u0"]]
        for name, i in self.dist_index.items():
            intr[i] = g[self.gi[name]]
        return intr

    def project(self, st, idx, jac=False):
        """u and p_cam of observations `idx` (with jac: du/dp_cam, du/dintrinsics, pieces)."""
        g = st["g"]
        s, e = self.s[idx], self.e[idx]
        phi = self.phi0[idx] + st["delta"][self.k[idx]]
        if self.periods:
            phi = phi + self.tt_basis[idx] @ g[self.n_tt0 :]
        beta = st["beta"][e]
        bp = beta - st["psi"][s]
        rho = self.D / np.cos(bp)
        gam = beta - phi
        sg, cg = np.sin(gam), np.cos(gam)
        xh, zh = rho * sg, rho * cg
        p = np.zeros((idx.size, 3))
        p[:, 0] = xh - g[self.gi["c_x"]]
        p[:, 2] = zh - g[self.gi["c_z"]]
        intr = self.intrinsics(g)
        if not jac:
            return mrcal.project(p, self.lensmodel, intr)[:, 0], p
        q, dq_dp, dq_di = mrcal.project(p, self.lensmodel, intr, get_gradients=True)
        return q[:, 0], p, dq_dp[:, 0, :], dq_di[:, 0, :], (rho, np.tan(bp), sg, cg, xh, zh)

    def residuals(self, x, st):
        st = self.unpack(x, st)
        u_fit, _ = self.project(st, self.active)
        parts = [(u_fit - self.u[self.active]) / self.sigma_e]
        parts.append((st["psi"] - self.psi0)[self.psi_free] / self.sigma_psi)
        if self.use_delta:
            parts.append(st["delta"] / self.sigma_t)
        return np.concatenate(parts)

    def columns(self, st):
        """Data residuals and Jacobian columns (globals, psi, beta, delta), both / sigma_e.

        V is column-major (n, n_free_globals + 3): columns are what the normal
        equations need."""
        a = self.active
        u_fit, _, dudp, dudi, (rho, tbp, sg, cg, xh, zh) = self.project(st, a, jac=True)
        dudx, dudz = dudp[:, 0], dudp[:, 2]
        names = np.asarray(self.names)[self.g_free]
        ng = names.size
        V = np.empty((a.size, ng + 3), order="F")
        dudphi = V[:, ng + 2]
        np.subtract(dudz * xh, dudx * zh, out=dudphi)  # delta
        for j, name in enumerate(names):
            if name == "fx":
                np.add(dudi[:, 0], dudi[:, 1], out=V[:, j])
            elif name == "u0":
                V[:, j] = dudi[:, 2]
            elif name in self.dist_index:
                V[:, j] = dudi[:, self.dist_index[name]]
            elif name == "c_x":
                np.negative(dudx, out=V[:, j])
            elif name == "c_z":
                np.negative(dudz, out=V[:, j])
            else:
                np.multiply(dudphi, self.tt_basis[a, self.gi[name] - self.n_tt0], out=V[:, j])
        rt = rho * tbp
        V[:, ng] = -rt * (dudx * sg + dudz * cg)  # psi
        V[:, ng + 1] = dudx * (rt * sg + rho * cg) + dudz * (rt * cg - rho * sg)  # beta
        V *= 1 / self.sigma_e
        return (u_fit - self.u[a]) / self.sigma_e, V

    def jacobian(self, x, st):
        """The sparse Jacobian of `residuals` (CSR)."""
        _, V = self.columns(self.unpack(x, st))
        if not self.use_delta:
            V = V[:, :-1]
        vals = [
            np.ravel(V, order="C")[self.jmask],
            np.full(int(self.psi_free.sum()), 1 / self.sigma_psi),
        ]
        if self.use_delta:
            vals.append(np.full(self.K, 1 / self.sigma_t))
        vals = np.concatenate(vals)
        return sp.csr_matrix((vals, self.indices, self.indptr), shape=(self.n_res, self.nx))

    def normal(self, st) -> _Normal:
        """J^T J and J^T r of the current layout, assembled block by block from the columns."""
        r, V = self.columns(st)
        ng, op, ob, od = self.op, self.op, self.ob, self.od
        npsi, nb = ob - op, od - ob
        Vg, vp, vb, vd = V[:, :ng], V[:, ng], V[:, ng + 1], V[:, ng + 2]
        eb = self.ecol[self.e[self.active]] - ob

        def per(index, w, n):  # sum of w over index, for each global column: (ng, n)
            out = np.empty((ng, n))
            for j in range(ng):
                out[j] = np.bincount(index, Vg[:, j] * w, n)
            return out

        H = np.zeros((od, od))
        gr = np.zeros(od)
        H[:ng, :ng] = Vg.T @ Vg
        gr[:ng] = Vg.T @ r
        H[:ng, ob:od] = per(eb, vb, nb)
        H[ob:od, ob:od][np.diag_indices(nb)] = np.bincount(eb, vb * vb, nb)
        gr[ob:od] = np.bincount(eb, vb * r, nb)
        if npsi:
            pc = self.pcol[self.s[self.active]] - op
            held = pc < 0
            ps = np.where(held, 0, pc)
            vpm = np.where(held, 0.0, vp)  # held stripes: no psi column
            H[:ng, op:ob] = per(ps, vpm, npsi)
            prior = 1 / self.sigma_psi**2
            H[op:ob, op:ob][np.diag_indices(npsi)] = np.bincount(ps, vpm * vpm, npsi) + prior
            dpsi = (st["psi"] - self.psi0)[self.psi_free]
            gr[op:ob] = np.bincount(ps, vpm * r, npsi) + dpsi * prior
            pb = np.bincount(ps * nb + eb, vpm * vb, npsi * nb).reshape(npsi, nb)
            H[op:ob, ob:od] = pb
        H = np.triu(H) + np.triu(H, 1).T
        normal = _Normal(H, gr, ob, self.beta_blocks)
        if self.use_delta:
            kk = self.k[self.active]
            K = self.K
            prior = 1 / self.sigma_t**2
            dd = np.bincount(kk, vd * vd, K) + prior
            gd = np.bincount(kk, vd * r, K) + st["delta"] * prior
            rows = [np.repeat(np.arange(ng), K), eb + ob]
            cols = [np.tile(np.arange(K), ng), kk]
            vals = [per(kk, vd, K).ravel(), vb * vd]
            if npsi:
                keep = ~held
                rows.append(pc[keep] + op)
                cols.append(kk[keep])
                vals.append(vp[keep] * vd[keep])
            Hrd = sp.csr_matrix(
                (np.concatenate(vals), (np.concatenate(rows), np.concatenate(cols))),
                shape=(od, K),
            )
            normal.add_delta(Hrd, dd, gd)
        return normal


class _Normal:
    """J^T J and J^T r; the per-capture unknowns (a diagonal block) are eliminable."""

    def __init__(self, Hrr, gr, na, blocks):
        self.Hrr, self.gr = Hrr, gr
        self.na, self.blocks = na, blocks  # bearings: block diagonal per stripe after na
        self.use_delta = False

    def add_delta(self, Hrd, dd, gd):
        self.Hrd, self.dd, self.gd = Hrd, dd, gd
        self.use_delta = True

    def covariance(self):
        """Inverse of the reduced normal matrix (the per-capture unknowns marginalised)."""
        return _inv_arrow(self.reduced()[0], self.na, self.blocks)

    def reduced(self, lam=0.0):
        """Normal matrix and gradient over the non-delta unknowns, Marquardt damping lam."""
        H = self.Hrr + lam * np.diag(np.diag(self.Hrr))
        g = self.gr
        if self.use_delta:
            W = self.Hrd.multiply(1 / (self.dd * (1 + lam))[None, :]).tocsr()
            H = H - (W @ self.Hrd.T).toarray()
            g = g - W @ self.gd
        return H, g

    def step(self, lam):
        """Damped Gauss-Newton step and the cost decrease the linear model predicts."""
        H, g = self.reduced(lam)
        dr = -_solve_arrow(H, g, self.na, self.blocks)
        dx, grad = [dr], [self.gr]
        quad = dr @ self.Hrr @ dr
        if self.use_delta:
            dd = -(self.gd + self.Hrd.T @ dr) / (self.dd * (1 + lam))
            dx.append(dd)
            grad.append(self.gd)
            quad += 2 * dr @ (self.Hrd @ dd) + dd @ (self.dd * dd)
        dx, grad = np.concatenate(dx), np.concatenate(grad)
        return dx, -(grad @ dx + 0.5 * quad)


def _solve_spd(H, b):
    """H^-1 b for a symmetric positive definite H (b: vector or matrix), equilibrated."""
    d = np.sqrt(np.maximum(np.diag(H), 1e-300))
    dc = d.reshape((-1,) + (1,) * (np.ndim(b) - 1))
    return np.linalg.solve(H / d[:, None] / d[None, :], b / dc) / dc


def _solve_arrow(H, b, na, blocks):
    """H^-1 b where H[na:, na:] is block diagonal (blocks: (start, stop) within it);
    b is a vector or a matrix."""
    b2 = b.reshape(b.shape[0], -1)
    Haa, Hab, ba, bb = H[:na, :na], H[:na, na:], b2[:na], b2[na:]
    Y = np.empty((bb.shape[0], na))
    y = np.empty(bb.shape)
    for i0, i1 in blocks:
        sol = _solve_spd(
            H[na + i0 : na + i1, na + i0 : na + i1],
            np.concatenate([Hab[:, i0:i1].T, bb[i0:i1]], axis=1),
        )
        Y[i0:i1], y[i0:i1] = sol[:, :na], sol[:, na:]
    xa = _solve_spd(Haa - Hab @ Y, ba - Hab @ y) if na else np.zeros((0, b2.shape[1]))
    return np.concatenate([xa, y - Y @ xa]).reshape(b.shape)


def _inv_arrow(H, na, blocks):
    """H^-1 for H[na:, na:] block diagonal: cov_aa = S^-1, cov_ab = -S^-1 Y^T,
    cov_bb = Hbb^-1 + Y S^-1 Y^T with Y = Hbb^-1 Hba and S the Schur complement."""
    Hab = H[:na, na:]
    nb = H.shape[0] - na
    Y = np.empty((nb, na))
    cov = np.zeros_like(H)
    for i0, i1 in blocks:
        inv = _inv_spd(H[na + i0 : na + i1, na + i0 : na + i1])
        cov[na + i0 : na + i1, na + i0 : na + i1] = inv
        Y[i0:i1] = inv @ Hab[:, i0:i1].T
    Saa = _inv_spd(H[:na, :na] - Hab @ Y) if na else np.zeros((0, 0))
    cov[:na, :na] = Saa
    cov[:na, na:] = -Saa @ Y.T
    cov[na:, :na] = cov[:na, na:].T
    cov[na:, na:] += Y @ Saa @ Y.T
    return cov


def _inv_spd(H):
    d = np.sqrt(np.maximum(np.diag(H), 1e-300))
    return np.linalg.inv(H / d[:, None] / d[None, :]) / d[:, None] / d[None, :]


# ------------------------------------------------------------ the solvers -----


def _trf(prob: _Problem, st, max_nfev):
    res = least_squares(
        prob.residuals,
        prob.pack(st),
        jac=prob.jacobian,
        args=(st,),
        method="trf",
        x_scale="jac",
        tr_solver="lsmr",
        ftol=1e-10,
        xtol=1e-10,
        gtol=1e-10,
        max_nfev=max_nfev,
    )
    return prob.unpack(res.x, st), res.status > 0, res.message


def _lm(prob: _Problem, st, max_iterations, tol_cost=1e-4):
    """Levenberg-Marquardt on the exact normal equations, with a line search along
    the step (a weak, curved direction makes plain Gauss-Newton converge linearly).
    Converged when a step lowers the cost (chi^2 / 2) by less than tol_cost: no
    combination of the parameters then moves by more than ~0.015 sigma."""
    x = prob.pack(st)
    r = prob.residuals(x, st)
    cost = 0.5 * r @ r

    def cost_at(xt):
        rt = prob.residuals(xt, st)
        return 0.5 * rt @ rt, rt

    lam = 1e-4
    for it in range(max_iterations):
        normal = prob.normal(prob.unpack(x, st))
        while True:
            dx, predicted = normal.step(lam)
            cost_new, r_new = cost_at(x + dx)
            if cost_new <= cost:
                break
            lam *= 10
            if lam > 1e8 or predicted < 1e-12:
                return prob.unpack(x, st), True, f"converged (no lower cost; {it} iterations)"
        alpha = 1.0
        if lam < 1e-3 and cost - cost_new > tol_cost:
            c2, r2 = cost_at(x + 2 * dx)
            if c2 < cost_new:
                a = 0.5 * (c2 - 2 * cost_new + cost)
                b = cost_new - cost - a
                alpha_q = min(-b / (2 * a), 8.0) if a > 0 else 8.0
                cq, rq = cost_at(x + alpha_q * dx)
                alpha, cost_new, r_new = (alpha_q, cq, rq) if cq < c2 else (2.0, c2, r2)
        x, r, decrease, cost = x + alpha * dx, r_new, cost - cost_new, cost_new
        lam = max(lam / 10, 1e-9)
        if decrease < tol_cost and predicted < 10 * tol_cost:
            return prob.unpack(x, st), True, f"converged in {it + 1} iterations"
    return prob.unpack(x, st), False, f"not converged after {max_iterations} iterations"


# ------------------------------------------------------------- the fit -----


def _initial_globals(prob: _Problem, meta, initial) -> np.ndarray:
    g = np.zeros(len(prob.names))
    if initial and all(np.isfinite(float(initial.get(k, np.nan))) for k in ("fx_px", "u0_px")):
        g[prob.gi["fx"]] = float(initial["fx_px"])
        g[prob.gi["u0"]] = float(initial["u0_px"])
        g[prob.gi["k1"]] = float(initial.get("k1") or 0.0)
        g[prob.gi["k2"]] = float(initial.get("k2") or 0.0)
    else:
        pitch_mm = float(meta["sensor"]["pixel_pitch_um"]) / 1000
        g[prob.gi["fx"]] = float(meta["nominal_focal_length_mm"]) / pitch_mm
        g[prob.gi["u0"]] = float(meta["sensor"].get("image_center_px", (prob.pixels - 1) / 2))
    return g


def _initial_bearings(prob: _Problem, g):
    """Bearings by back-projection with c = 0 (beta = atan x(u) + phi, median per edge);
    psi_s facing the middle of its edges."""
    fx, u0, k1, k2 = (g[prob.gi[n]] for n in ("fx", "u0", "k1", "k2"))
    try:
        x = lm.unproject_u(prob.u, fx, u0, k1, k2)
    except ValueError:
        x = lm.unproject_u(prob.u, fx, u0)
    b = np.arctan(x) + prob.phi0
    order = np.argsort(prob.e, kind="stable")
    starts = np.searchsorted(prob.e[order], np.arange(1, prob.E))
    beta = np.array([np.median(v) for v in np.split(b[order], starts)])
    return beta, _facing_middle(prob, beta)


def _facing_middle(prob: _Problem, beta) -> np.ndarray:
    """psi_s of each stripe: the normal toward the middle of its edges' bearings."""
    return np.array(
        [
            0.5 * (beta[prob.edge_stripe == i].min() + beta[prob.edge_stripe == i].max())
            for i in range(prob.S)
        ]
    )


def _robust_sigma(r):
    """1.4826 MAD, floored at 1e-4 px (no edge position is better; noiseless data)."""
    return max(1.4826 * float(np.median(np.abs(r - np.median(r)))), 1e-4)


def _active_mask(prob: _Problem, outlier, min_obs):
    """Used observations: not outliers, on edges seen at least min_obs times."""
    active = ~outlier
    while True:
        ok = np.bincount(prob.e[active], minlength=prob.E)[prob.e] >= min_obs
        if np.all(ok[active]):
            return active, ok
        active &= ok


def _outliers(prob, st, active, edge_ok, k):
    r = prob.u - prob.project(st, np.arange(prob.n))[0]
    return edge_ok & (np.abs(r) > k * _robust_sigma(r[active]))


def _global_normal(prob: _Problem, st, names) -> np.ndarray:
    """Normal matrix of the globals `names`, marginal over psi, bearings and pan errors."""
    keep = prob.g_free, prob.psi_free, prob.use_delta, np.isin(np.arange(prob.n), prob.active)
    prob.set_layout(np.isin(prob.names, names), keep[1], keep[2], keep[3])
    normal = prob.normal(st)
    H = normal.reduced()[0]
    prob.set_layout(*keep)
    ng = len(names)
    A, B, C = H[:ng, :ng], H[:ng, ng:], H[ng:, ng:]
    order = [n for n in prob.names if n in names]
    Hg = A - B @ _solve_arrow(C, B.T, int(prob.psi_free.sum()), normal.blocks)
    idx = [order.index(n) for n in names]
    return Hg[np.ix_(idx, idx)]


def _choose_held(prob: _Problem, st, candidates, fixed, settings: FitSettings, fx0):
    """Hold candidates the data cannot fix (scaled eigen-analysis); returns {name: reason}."""
    scale = {}
    for name in prob.names:
        if name == "fx":
            scale[name] = settings.range_fx_rel * fx0
        elif name == "u0":
            scale[name] = settings.range_u0_rel * prob.pixels
        elif name in prob.dist_index:
            scale[name] = settings.range_distortion
        elif name == "c_x":
            scale[name] = settings.range_offset_x_mm
        elif name.startswith("c_"):
            scale[name] = settings.range_offset_rel * prob.D
        else:
            scale[name] = settings.range_turntable_deg
    names = [n for n in prob.names if n not in fixed]
    Hall = _global_normal(prob, st, names)
    held = {}
    while True:
        idx = [names.index(n) for n in names if n not in held]
        free = [names[i] for i in idx]
        s = np.array([scale[n] for n in free])
        w, v = np.linalg.eigh(Hall[np.ix_(idx, idx)] * s[:, None] * s[None, :])
        if w[0] >= 1.0:
            return held
        vec = np.abs(v[:, 0])
        pick = None
        for group in HOLD_PRIORITY:
            for i, n in enumerate(free):
                hit = n.startswith("tt_") if group == "tt" else n == group
                if hit and n in candidates and vec[i] > 0.3 * vec.max():
                    pick = n
                    break
            if pick:
                break
        if pick is None:
            # no candidate dominates the weak direction (e.g. u0 with c_x and k2 over a
            # narrow field): hold the one that takes the largest part in it
            involved = [(vec[i], n) for i, n in enumerate(free) if n in candidates]
            if involved and max(involved)[0] > 0.1 * vec.max():
                pick = max(involved)[1]
        if pick is None:
            weak = ", ".join(f"{n} {vec[i]:.2f}" for i, n in enumerate(free))
            raise LinecalError(
                None,
                f"the observations do not determine the intrinsics (weakest direction: {weak})",
                "sweep the board across the whole sensor, with more stripes",
            )
        sigma = 1 / math.sqrt(max(w[0], 1e-300))
        held[pick] = (
            f"not observable: the data fix its weakest direction to {sigma:.3g} x the "
            f"plausible range ({scale[pick]:g})"
        )


def fit_session(
    obs: Mapping, meta: Mapping, settings: FitSettings | None = None, initial=None, progress=None
):
    """Fit the line-camera model to every observation of a session; returns a LineFit.

    obs: columns row, stripe, edge, pan_deg, u_px (arrays); meta: session.yaml
    contents; initial: the paper's solution (fx_px, u0_px, k1, k2) or None.
    """
    t0 = time.perf_counter()
    settings = settings or FitSettings()
    prob = _Problem(obs, meta, settings)
    notes = []
    g = _initial_globals(prob, meta, initial)
    fx0 = float(g[prob.gi["fx"]])
    beta, psi = _initial_bearings(prob, g)
    prob.psi0 = psi.copy()
    st = {"g": g, "psi": psi, "beta": beta, "delta": np.zeros(prob.K)}
    outlier = np.zeros(prob.n, dtype=bool)
    min_obs = settings.min_edge_observations

    say = progress or (lambda _line: None)
    say(f"stage A: intrinsics and bearings, {len(obs['u_px'])} observations")
    # stage A: fx, u0, k1, k2 and bearings; c = 0, psi held, iid noise
    free_a = np.isin(prob.names, ["fx", "u0", "k1", "k2"])
    for _ in range(2):  # gross outliers only (4 k sigma): stage B re-decides from all
        active, edge_ok = _active_mask(prob, outlier, min_obs)
        prob.set_layout(free_a, False, False, active)
        st, _, _ = _trf(prob, st, settings.max_nfev)
        new = _outliers(prob, st, active, edge_ok, 4 * settings.outlier_k)
        if np.array_equal(new, outlier):
            break
        outlier = new
    active, edge_ok = _active_mask(prob, outlier, min_obs)
    prob.set_layout(free_a, False, False, active)
    prob.sigma_e = _noise_within_captures(prob, st)
    # psi_s faces the middle of its edges: from stage A's bearings, not the start's
    # (with the nominal focal length as the start those are scaled by its error)
    psi = _facing_middle(prob, st["beta"])
    prob.psi0, st["psi"] = psi.copy(), psi

    # observability of the candidate globals at the stage-A solution
    fixed = {}
    for axis in ("z", "x"):
        mode = getattr(settings, f"fit_axis_offset_{axis}")
        if prob.distance_mm is None:
            fixed[f"c_{axis}"] = "held at 0: no board.distance_mm (the scale is unknown)"
        elif mode == "hold":
            fixed[f"c_{axis}"] = "held at 0 by the settings"
    candidates = [
        n
        for n in prob.names
        if n not in NEVER_HELD
        and not (n.startswith("c_") and getattr(settings, f"fit_axis_offset_{n[2]}") == "fit")
    ]
    use_delta = prob.accuracy_deg is not None and settings.pan_noise == "auto"
    prob.sigma_t = math.radians(prob.accuracy_deg) if use_delta else None
    prob.set_layout(free_a, False, use_delta, active)
    held = {**fixed, **_choose_held(prob, st, candidates, fixed, settings, fx0)}
    free_b = np.array([n not in held for n in prob.names])
    offset_free = bool(free_b[prob.gi["c_z"]] or free_b[prob.gi["c_x"]])

    # stage B0 (only with an offset): c with psi held, iid; then which psi_s the data fix
    psi_free = np.zeros(prob.S, dtype=bool)
    if offset_free:
        prob.set_layout(free_b, False, False, active)
        st, _, _ = _lm(prob, st, 2)  # c's size is all psi's question needs
        prob.set_layout(free_b, True, use_delta, active)
        cov = prob.normal(st).covariance()
        ratio = np.sqrt(np.diag(cov)[prob.op : prob.ob]) / prob.sigma_psi
        psi_free = ratio < settings.psi_hold_ratio
    if not np.all(psi_free):
        notes.append(
            f"psi held for {int((~psi_free).sum())} of {prob.S} stripes: the data do not fix it "
            "(it acts only through the projection-centre offset)"
        )

    say(f"stage B: the full model, held: {', '.join(sorted(held)) or 'nothing'}")
    # stage B: the full model; outliers re-decided from all observations each round
    converged, message = False, ""
    for _ in range(settings.max_outlier_rounds):
        active, edge_ok = _active_mask(prob, outlier, min_obs)
        prob.set_layout(free_b, psi_free, use_delta, active)
        st, converged, message = _lm(prob, st, settings.max_iterations)
        sigma_new = _noise(prob, st)
        new = _outliers(prob, st, active, edge_ok, settings.outlier_k)
        stable = np.array_equal(new, outlier) and abs(sigma_new / prob.sigma_e - 1) < 0.1
        prob.sigma_e = sigma_new
        if stable:
            break
        outlier = new
    else:
        notes.append("outlier rejection did not settle within max_outlier_rounds")

    # covariance at the solution, with the final sigma_e
    prob.set_layout(free_b, psi_free, use_delta, active)
    cov_red = prob.normal(st).covariance()
    ng = prob.op
    free_names = [str(n) for n in np.asarray(prob.names)[free_b]]
    cov = cov_red[:ng, :ng]
    sigmas = dict.fromkeys(prob.names)
    sigmas.update({n: float(math.sqrt(cov[i, i])) for i, n in enumerate(free_names)})
    sens = _sensitivities(prob, st, free_names)
    u_fit, p_cam = prob.project(st, np.arange(prob.n))
    resid = prob.u - u_fit
    g = st["g"]
    rejected = [
        {
            "row": int(obs["row"][i]),
            "stripe": int(obs["stripe"][i]),
            "edge": int(obs["edge"][i]),
            "residual_px": float(resid[i]),
            "reason": "outlier" if outlier[i] and edge_ok[i] else "edge seen too few times",
        }
        for i in np.flatnonzero(~active)
    ]
    if prob.accuracy_deg is None:
        notes.append("no turntable.accuracy_deg: random pan errors are not modelled")
    return LineFit(
        lensmodel=prob.lensmodel,
        intrinsics=prob.intrinsics(g),
        names=list(prob.names),
        values={n: float(g[i]) for i, n in enumerate(prob.names)},
        sigmas=sigmas,
        held=held,
        sensitivities=sens,
        free_names=free_names,
        covariance=cov,
        distance_mm=prob.distance_mm,
        accuracy_deg=prob.accuracy_deg,
        periods_deg=prob.periods,
        noise_px=prob.sigma_e,
        rms_px=float(np.sqrt(np.mean(resid[active] ** 2))),
        n_observations=prob.n,
        n_used=int(active.sum()),
        rejected=rejected,
        stripes=_stripe_report(prob, st, cov_red),
        distortion_band=_distortion_band(prob, g, free_names, cov, settings.band_points),
        converged=bool(converged),
        message=str(message),
        runtime_s=time.perf_counter() - t0,
        u_fit_px=u_fit,
        residual_px=resid,
        rejected_mask=~active,
        p_cam=p_cam,
        notes=notes,
        psi_free=[bool(v) for v in psi_free],
    )


def cramer_rao_bound(
    obs: Mapping,
    meta: Mapping,
    truth: Mapping,
    edge_noise_px: float,
    free_names=("fx", "u0", "k1", "k2"),
    settings: FitSettings | None = None,
    psi_free=None,
) -> dict:
    """The Cramer-Rao bound of the fit's model at the true parameters.

    The inverse Fisher information of the observations `obs` (the columns
    `fit_session` reads) with iid edge noise `edge_noise_px` and the per-capture
    pan errors of prior sigma meta's turntable.accuracy_deg (the simulator's
    random pan error), the globals `free_names` free (the others held at their
    true values), every bearing free, and psi_s free as `psi_free` says (one
    flag per stripe, e.g. a fit's `LineFit.psi_free`: the same layout as that
    fit) or, when None, where the data fix it to `psi_hold_ratio` of its prior
    (the fit's rule, applied at the truth). `truth` is
    `linecal.obsim.truth_geometry`: its world frames are mapped to the fit's
    (angles from each stripe's median pan reading; c scaled by the fit's fixed
    board distance over the board's true normal distance).

    Returns {name: 1-sigma bound} of the free globals, `covariance` (free_names
    order) and `model_rms_px`, the RMS of u_px minus the model at the truth (on
    noise-free observations: the model's own mismatch with the simulator).
    """
    settings = settings or FitSettings()
    prob = _Problem(obs, meta, settings)
    g = np.zeros(len(prob.names))
    for name in ("fx", "u0", "k1", "k2"):
        g[prob.gi[name]] = float(truth[name])
    stripes = truth["stripes"]
    scale = prob.D / np.mean([stripes[int(i)]["normal_distance_mm"] for i in prob.stripe_ids])
    g[prob.gi["c_x"]] = float(truth["c_x"]) * scale
    g[prob.gi["c_z"]] = float(truth["c_z"]) * scale
    beta, psi = np.zeros(prob.E), np.zeros(prob.S)
    delta = np.zeros(prob.K)
    rows = np.asarray(obs["row"], dtype=np.int64)
    for i, sid in enumerate(prob.stripe_ids):
        t = stripes[int(sid)]
        turn = math.radians(prob.r_s_deg[i] - t["reference_reading_deg"])
        mine = prob.edge_stripe == i
        beta[mine] = np.asarray(t["bearing_rad"])[prob.edge_keys[mine, 1]] - turn
        psi[i] = t["psi_rad"] - turn
        k_of = prob.k[prob.s == i]
        r_of = rows[prob.s == i] - int(t["first_row"])
        delta[k_of] = np.radians(np.asarray(t["pan_error_deg"])[r_of])
    st = {"g": g, "psi": psi, "beta": beta, "delta": delta}
    model_rms = float(np.sqrt(np.mean((prob.project(st, np.arange(prob.n))[0] - prob.u) ** 2)))

    prob.sigma_e = float(edge_noise_px)
    use_delta = prob.accuracy_deg is not None and settings.pan_noise == "auto"
    prob.sigma_t = math.radians(prob.accuracy_deg) if use_delta else None
    active, _ = _active_mask(prob, np.zeros(prob.n, dtype=bool), settings.min_edge_observations)
    g_free = np.isin(prob.names, list(free_names))
    if psi_free is not None:
        psi_free = np.asarray(psi_free, dtype=bool)
        if psi_free.shape != (prob.S,):
            raise ValueError(f"psi_free needs one flag per stripe ({prob.S})")
    elif g_free[prob.gi["c_x"]] or g_free[prob.gi["c_z"]]:
        prob.set_layout(g_free, True, use_delta, active)
        cov = prob.normal(st).covariance()
        psi_free = (
            np.sqrt(np.diag(cov)[prob.op : prob.ob]) / prob.sigma_psi < settings.psi_hold_ratio
        )
    else:
        psi_free = np.zeros(prob.S, dtype=bool)
    prob.set_layout(g_free, psi_free, use_delta, active)
    cov = prob.normal(st).covariance()[: prob.op, : prob.op]
    names = [str(n) for n in np.asarray(prob.names)[g_free]]
    out = {n: float(math.sqrt(cov[j, j])) for j, n in enumerate(names)}
    return {**out, "covariance": cov, "free_names": names, "model_rms_px": model_rms}


def _noise_within_captures(prob: _Problem, st) -> float:
    """sigma_u from iid-fit residuals, less each capture's common pan-error component
    (the projection of its residuals on g = du/dphi): the start for stage B."""
    r, V = prob.columns(st)
    g = V[:, -1]
    k = prob.k[prob.active]
    gr = np.bincount(k, g * r, prob.K)
    gg = np.bincount(k, g * g, prob.K)
    chi2 = r @ r - (np.sum(gr[gg > 0] ** 2 / gg[gg > 0]) if prob.accuracy_deg else 0.0)
    dof = prob.active.size - prob.nx - (np.count_nonzero(gg) if prob.accuracy_deg else 0)
    return float(prob.sigma_e * np.sqrt(chi2 / max(dof, 1)))


def _noise(prob: _Problem, st) -> float:
    """sigma_u: chi^2 of the data over the degrees of freedom the data use (priors' share out)."""
    normal = prob.normal(st)
    x = prob.pack(st)
    r_px = prob.residuals(x, st)[: prob.active.size] * prob.sigma_e
    cov = normal.covariance()
    prior_leverage = float(np.sum(np.diag(cov)[prob.op : prob.ob])) / prob.sigma_psi**2
    if prob.use_delta:
        # marginal posterior variance of each delta_k: 1/dd + (h^T cov h) / dd^2
        ht = normal.Hrd.T.tocsr()
        hch = np.asarray(ht.multiply(ht @ cov).sum(axis=1)).ravel()
        var = 1 / normal.dd + hch / normal.dd**2
        prior_leverage += float(np.sum(var)) / prob.sigma_t**2
    dof = max(prob.active.size - (prob.nx - prior_leverage), 1.0)
    return float(np.sqrt(r_px @ r_px / dof))


def _sensitivities(prob: _Problem, st, free_names):
    """d(fx, u0)/d(p) for every held p and for c_z, c_x: p fixed, the rest refitted."""
    targets = [n for n in prob.names if n not in free_names]
    targets += [n for n in ("c_z", "c_x") if n not in targets]
    names = free_names + [n for n in targets if n not in free_names]
    Hall = _global_normal(prob, st, names)
    out = {}
    for name in targets:
        rest = [i for i, n in enumerate(names) if n in free_names and n != name]
        j = names.index(name)
        s = -_solve_spd(Hall[np.ix_(rest, rest)], Hall[rest, j])
        out[name] = {names[i]: float(s[a]) for a, i in enumerate(rest) if names[i] in ("fx", "u0")}
    return out


def _stripe_report(prob: _Problem, st, cov_red):
    out = []
    for i in range(prob.S):
        edges = (prob.edge_stripe == i) & prob.edge_used
        X = prob.D * np.tan(st["beta"][edges] - st["psi"][i])
        free = bool(prob.psi_free[i])
        col = prob.pcol[i]
        out.append(
            {
                "stripe": int(prob.stripe_ids[i]),
                "psi_deg": math.degrees(st["psi"][i]) + float(prob.r_s_deg[i]),
                "psi_sigma_deg": math.degrees(math.sqrt(cov_red[col, col])) if free else None,
                "psi_held": not free,
                "pan_reference_deg": float(prob.r_s_deg[i]),
                "n_edges": int(edges.sum()),
                "n_observations": int(np.sum(prob.s[prob.active] == i)),
                "board_span_mm": [float(X.min()), float(X.max())] if X.size else None,
            }
        )
    return out


def _distortion_band(prob: _Problem, g, free_names, cov, n_points):
    """u_distorted - u_pinhole (px) at pixels across the sensor, with its 1-sigma.

    At a fixed pixel u the ray x(u) moves with the intrinsics (implicit
    differentiation of q(x) = u), so the band includes fx and u0's share.
    """
    u = np.linspace(0, prob.pixels - 1, n_points)
    intr = prob.intrinsics(g)
    fx, u0 = g[prob.gi["fx"]], g[prob.gi["u0"]]
    v = mrcal.unproject(np.stack([u, np.zeros_like(u)], axis=1), prob.lensmodel, intr)
    x = v[:, 0] / v[:, 2]
    p = np.stack([x, np.zeros_like(x), np.ones_like(x)], axis=1)
    _, dq_dp, dq_di = mrcal.project(p, prob.lensmodel, intr, get_gradients=True)
    grad = np.zeros((n_points, len(free_names)))
    for j, n in enumerate(free_names):
        if n == "fx":
            dq = dq_di[:, 0, 0] + dq_di[:, 0, 1]
        elif n == "u0":
            dq = dq_di[:, 0, 2]
        elif n in prob.dist_index:
            dq = dq_di[:, 0, prob.dist_index[n]]
        else:
            continue
        dx = -dq / dq_dp[:, 0, 0]
        grad[:, j] = -fx * dx - (x if n == "fx" else 0.0) - (1.0 if n == "u0" else 0.0)
    sigma = np.sqrt(np.maximum(np.einsum("ij,jk,ik->i", grad, cov, grad), 0.0))
    return {"u_px": u, "displacement_px": u - fx * x - u0, "sigma_px": sigma}


def cameramodel(fit: LineFit, pixels: int) -> mrcal.cameramodel:
    """The fitted model as an mrcal.cameramodel: imagersize (pixels, 1), rt_cam_ref zero."""
    return mrcal.cameramodel(
        intrinsics=(fit.lensmodel, np.asarray(fit.intrinsics, dtype=float)),
        imagersize=np.array([int(pixels), 1]),
        rt_cam_ref=np.zeros(6),
    )
