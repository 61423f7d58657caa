"""The fit's result (`LineFit`) and the reports built from the final state.

    fit.fx_px, fit.sigmas["fx"], fit.to_dict()      # plain types for YAML
    model = cameramodel(fit, pixels)                # mrcal.cameramodel, imagersize (pixels, 1)

The reports read the final (problem, layout, state) of `fit_session`.
"""

from __future__ import annotations

import math
from collections.abc import Mapping
from dataclasses import dataclass, field

import mrcal
import numpy as np

from linecal import fileio, headframe
from linecal import lensmodel as lm

from .layout import Layout
from .problem import ROLL, TILT_OFFSET, FitState, Problem, intrinsics, turntable_name


def intrinsics_block(lensmodel: str, intrinsics, values: Mapping, sigmas: Mapping) -> dict:
    """The head of an `mrcal` block: lensmodel, intrinsics, fx_px, u0_px, the distortion
    coefficients the model frees (k1, k2, ...: `lensmodel.describe`) and their 1-sigma
    (fx_sigma_px, ..., k1_sigma)."""
    ks = lm.describe(lensmodel).distortion
    return {
        "lensmodel": lensmodel,
        "intrinsics": intrinsics,
        "fx_px": values["fx"],
        "u0_px": values["u0"],
        **{k: values[k] for k in ks},
        "fx_sigma_px": sigmas["fx"],
        "u0_sigma_px": sigmas["u0"],
        **{f"{k}_sigma": sigmas[k] for k in ks},
    }


def offset_covariance(free_names, covariance) -> np.ndarray:
    """2 x 2 covariance of (c_x, c_z), camera frame, from a fit's covariance over its
    free globals (free_names order; 0 for a held one)."""
    cov = np.zeros((2, 2))
    idx = [list(free_names).index(n) if n in free_names else None for n in ("c_x", "c_z")]
    for i, a in enumerate(idx):
        for j, b in enumerate(idx):
            if a is not None and b is not None:
                cov[i, j] = covariance[a, b]
    return cov


class FittedIntrinsics:
    """fx_px and u0_px of a fit's `values` (a session's LineFit, a mount's MountFit)."""

    values: dict

    @property
    def fx_px(self) -> float:
        return self.values["fx"]

    @property
    def u0_px(self) -> float:
        return self.values["u0"]


@dataclass
class LineFit(FittedIntrinsics):
    """Result of `fit_session`; `to_dict()` gives plain Python types.

    values and sigmas are in each global's unit (`unit`: px, 1, mm, deg);
    u_fit_px, residual_px, rejected_mask and p_cam (mm) have one row per
    observation, in input order.
    """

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
    yaw_deg: float = 0.0  # the board's common yaw from facing its edges
    yaw_sigma_deg: float | None = None  # None where psi is held
    start: object = None  # start.FitStart: where the fit started
    search: object = None  # search.YawSearch, or None where the search did not run
    cross_validation: object = None  # crossval.CrossValidation, or None
    # 1-sigma (px) of fx and u0 from the held globals over half their plausible ranges
    # (`fit.held_sigma`): what holding them at 0 may cost; in the stated sigmas
    held_sigma_px: dict[str, float] = field(default_factory=dict)
    # the part of it from a smooth systematic turntable error (`fit.systematic_pan_sigma`)
    systematic_pan_sigma_px: dict[str, float] = field(default_factory=dict)
    # its responses, (shapes, n_globals) (`fit.systematic_pan_responses`; the hand-over's
    # covariance reads them), None where not taken
    systematic_pan_responses: np.ndarray | None = field(default=None, repr=False)
    # no head stated, tilts logged per stripe: |fx|, |u0| bias (px) a pan_over_tilt head
    # would leave (`fit.unstated_head_bias`); empty otherwise
    unstated_head_px: dict[str, float] = field(default_factory=dict)
    # there: the fx and u0 (px) of the cone's model refitted on the same edges
    # (`fit.unstated_head_cone`): what a fallback's widening is measured from
    unstated_head_cone_px: dict[str, float] = field(default_factory=dict)
    # there: the closed-form bound of the logged tilts (`fit.unstated_head_bound`,
    # `linecal.headbound`), what the record falls back on where the cone has no result
    unstated_head_bound: dict[str, float] = field(default_factory=dict)
    # a pan_over_tilt head's unstated row offset: its 1-sigma share of fx and u0 (px, in
    # held_sigma_px) and of the tilt offset and roll (deg, in stated_sigmas)
    # (`fit.row_offset_sigma`); empty otherwise
    row_offset_share: dict[str, float] = field(default_factory=dict)
    # the yaw search's chosen minimum away from yaw 0 and from its other minima: fx, u0
    # (px; fx's in held_sigma_px) (`fit.with_yaw_branch_share`); empty where the search
    # did not run
    yaw_branch_px: dict[str, float] = field(default_factory=dict)
    # where stage B ended (a mount's joint fit starts each session from there)
    problem: Problem | None = field(default=None, repr=False)
    layout: Layout | None = field(default=None, repr=False)
    state: FitState | None = field(default=None, repr=False)

    def stated_sigmas(self) -> dict[str, float | None]:
        """The sigmas with the held globals' share in fx and u0 (`held_sigma_px`): the
        covariance alone is conditional on every held global being exactly 0."""
        out = dict(self.sigmas)
        for q, extra in self.held_sigma_px.items():
            if out.get(q) is not None and extra:
                out[q] = math.hypot(out[q], extra)
        for q in (TILT_OFFSET, ROLL):  # an unstated row offset's share (deg)
            if out.get(q) is not None and self.row_offset_share.get(q):
                out[q] = math.hypot(out[q], self.row_offset_share[q])
        return out

    def to_dict(self) -> dict:
        v, s = self.values, self.stated_sigmas()
        out = {
            **intrinsics_block(self.lensmodel, self.intrinsics, v, s),
            "fx_sigma_free_px": self.sigmas["fx"],
            "u0_sigma_free_px": self.sigmas["u0"],
            "held_sigma_px": {q: float(x) for q, x in self.held_sigma_px.items()},
            "systematic_pan_sigma_px": {
                q: float(x) for q, x in self.systematic_pan_sigma_px.items()
            },
            "rms_px": self.rms_px,
            "noise_px": self.noise_px,
            "n_observations": self.n_observations,
            "n_used": self.n_used,
            "n_rejected": self.n_observations - self.n_used,
            "held": {
                n: {
                    "reason": why,
                    "unit": unit(n),
                    "fx_per_unit": self.sensitivities.get(n, {}).get("fx"),
                    "u0_per_unit": self.sensitivities.get(n, {}).get("u0"),
                }
                for n, why in self.held.items()
            },
            "axis_offset_mm": self._offset_dict(),
            "turntable": self._turntable_dict(),
            "board_yaw": {
                "yaw_deg": self.yaw_deg,
                "sigma_deg": self.yaw_sigma_deg,
                "fitted": self.yaw_sigma_deg is not None,
                "note": "common to every stripe, from the board facing the middle of its edges",
            },
            "stripes": self.stripes,
            "distortion_band": self.distortion_band,
            "converged": self.converged,
            "message": self.message,
            "notes": list(self.notes),
            "start": self.start.to_dict() if self.start is not None else None,
            "global_search": self.search.to_dict() if self.search is not None else None,
            "cross_validation": (
                self.cross_validation.to_dict() if self.cross_validation is not None else None
            ),
            "rejected": self.rejected,
        }
        if getattr(self.problem, "head", None):  # revision 3: only where session.yaml has one
            out["head"] = self._head_dict()
        if self.unstated_head_px:  # tilts logged, no head stated (`linecal.head`)
            out["unstated_head_px"] = {q: float(x) for q, x in self.unstated_head_px.items()}
        if self.unstated_head_cone_px:
            out["unstated_head_cone_px"] = {
                q: float(x) for q, x in self.unstated_head_cone_px.items()
            }
        if self.unstated_head_bound:
            out["unstated_head_bound"] = dict(self.unstated_head_bound)
        if not self.converged:  # the last iterate is no result: no sigmas as if it were
            for k in [k for k in out if k.endswith(("_sigma_px", "_sigma"))]:
                out[k] = None
            out["not_a_result"] = (
                "the fit did not converge: its values are the last iterate, without sigmas; "
                "calibration.yaml does not use them"
            )
        return fileio.to_plain(out, nan_as_none=True)

    def _head_dict(self) -> dict:
        """The turntable head (`linecal.head`): its kind, the stated row offset, and on a
        pan_over_tilt head the fitted tilt offset (the tilt reading's zero plus the
        camera's pitch, deg) and roll (deg), each with its sigma and whether held."""
        p = self.problem
        out = {"kind": p.head, "row_offset_px": p.row_offset_px}
        share = self.row_offset_share
        if share:  # held at the principal point: its share of the sigmas
            out["row_offset_sigma_px"] = {q: float(share[q]) for q in ("fx", "u0")}
            out["row_offset_sigma_deg"] = {q: float(share.get(q, 0.0)) for q in (TILT_OFFSET, ROLL)}
        if p.cone:
            stated = self.stated_sigmas()
            for name in (TILT_OFFSET, ROLL):
                out[f"{name}_deg"] = self.values[name]
                out[f"{name}_sigma_deg"] = stated[name]
                out[f"{name}_held"] = name in self.held
            out["note"] = (
                "the camera sweeps a cone: each stripe's tau = its tilt reading + "
                "tilt_offset (the reading's zero and the camera's pitch act alike; an "
                "unstated row offset's atan(row / fx) too); roll about the optical axis; "
                "a stated row offset is modelled, an unstated one held at 0 with its effect "
                "in the sigmas (row_offset_sigma_px, row_offset_sigma_deg)"
            )
        return out

    def _head_frame(self) -> dict | None:
        """The offset in the contract's head frame (`headframe`), or None without u_m."""
        u_m = getattr(self.problem, "u_m_px", math.nan)
        if not math.isfinite(u_m):
            return None
        a = headframe.u_m_angle_rad(self.lensmodel, self.intrinsics, u_m)
        x, z = headframe.camera_to_head(self.values["c_x"], self.values["c_z"], a)
        sx, sz = headframe.head_sigmas(offset_covariance(self.free_names, self.covariance), a)
        return {
            "x": x,
            "z": z,
            "x_sigma": sx,
            "z_sigma": sz,
            "u_m_angle_deg": math.degrees(a),
            "note": "z along the line of sight of u_m in the reference pose (the contract's "
            "head frame); x, z above are the camera frame's (z the optical axis)",
        }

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
        out["head_frame"] = self._head_frame()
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
                name = turntable_name(kind, p)
                row[f"{kind}_deg"] = self.values[name]
                row[f"{kind}_sigma_deg"] = self.sigmas[name]
                row[f"{kind}_held"] = name in self.held
            terms.append(row)
        shapes = getattr(self.problem, "shape_names", ())
        estimated = _shape_rows(self.values, self.sigmas, shapes)
        return {
            "periods_deg": list(self.periods_deg),
            "terms": terms,
            **({"legendre_shapes": estimated} if estimated else {}),
            "accuracy_deg": self.accuracy_deg,
            "per_capture_errors": "estimated with the accuracy_deg prior (marginalised)"
            if self.accuracy_deg
            else "not modelled (no turntable.accuracy_deg)",
            "scale": "unobservable: degenerate with fx (fx is in the turntable's angle units)",
        }


def _shape_rows(values, sigmas, shapes) -> list[dict]:
    """mrcal.yaml turntable.legendre_shapes: each estimated amplitude (mrcal_fit
    systematic_pan_estimate; deg at the sweep's ends) and its sigma."""
    return [
        {"legendre": n, "amplitude_deg": values[name], "sigma_deg": sigmas[name]}
        for n, name in enumerate(shapes, start=1)
    ]


def unit(name: str) -> str:
    """Unit of a global parameter."""
    if name in ("fx", "u0"):
        return "px"
    if name.startswith("c_"):
        return "mm"
    return "deg" if name.startswith("tt_") or name in (TILT_OFFSET, ROLL) else "1"


def stripe_report(problem: Problem, lay: Layout, state: FitState, cov_a) -> list[dict]:
    """Per stripe: psi_s (deg, with its reference pan r_s added back) and its sigma,
    the edges and observations used, and the span of the board's edges (mm); cov_a:
    the covariance of [free globals | free psi]."""
    out = []
    for i in range(problem.n_stripes):
        edges = (problem.edge_stripe == i) & lay.edge_used
        X = problem.scale_distance * np.tan(state.beta[edges] - state.psi[i])
        free = bool(lay.psi_free[i])
        col = lay.psi_column[i]
        out.append(
            {
                "stripe": int(problem.stripe_ids[i]),
                "psi_deg": math.degrees(state.psi[i]) + float(problem.reference_pan_deg[i]),
                "psi_sigma_deg": math.degrees(math.sqrt(cov_a[col, col])) if free else None,
                "psi_held": not free,
                "pan_reference_deg": float(problem.reference_pan_deg[i]),
                "n_edges": int(edges.sum()),
                "n_observations": int(np.sum(problem.obs_stripe[lay.active] == i)),
                "board_span_mm": [float(X.min()), float(X.max())] if X.size else None,
            }
        )
    return out


def intrinsics_gradient(lensmodel: str, du_dintrinsics: np.ndarray, free_names) -> np.ndarray:
    """(N, len(free_names)): du/d(each free global) from mrcal's du/d(intrinsics vector)
    (N, n_intrinsics); fx moves fx and fy; 0 for globals that are not intrinsics."""
    model = lm.describe(lensmodel)
    grad = np.zeros((du_dintrinsics.shape[0], len(free_names)))
    for j, n in enumerate(free_names):
        if n == "fx":
            grad[:, j] = du_dintrinsics[:, model.index("fx")] + du_dintrinsics[:, model.index("fy")]
        elif n in model.fitted:
            grad[:, j] = du_dintrinsics[:, model.index(n)]
    return grad


def distortion_band(problem: Problem, g, free_names, cov, n_points: int) -> dict:
    """u_distorted - u_pinhole (px) at pixels across the sensor, with its 1-sigma.

    At a fixed pixel u the ray x(u) moves with the intrinsics (implicit
    differentiation of q(x) = u), so the band includes fx and u0's share.
    `cov` is the covariance of the globals free_names.
    """
    u = np.linspace(0, problem.pixels - 1, n_points)
    intr = intrinsics(problem, g)
    fx, u0 = g[problem.global_index["fx"]], g[problem.global_index["u0"]]
    v = mrcal.unproject(np.stack([u, np.zeros_like(u)], axis=1), problem.lensmodel, intr)
    x = v[:, 0] / v[:, 2]
    p = np.stack([x, np.zeros_like(x), np.ones_like(x)], axis=1)
    _, dq_dp, dq_di = mrcal.project(p, problem.lensmodel, intr, get_gradients=True)
    dq = intrinsics_gradient(problem.lensmodel, dq_di[:, 0, :], free_names)
    dx = -dq / dq_dp[:, 0, 0:1]  # the ray at fixed u moves with the intrinsics
    grad = -fx * dx
    for j, n in enumerate(free_names):
        if n in ("fx", "u0"):
            grad[:, j] -= x if n == "fx" else 1.0
    sigma = np.sqrt(np.maximum(np.einsum("ij,jk,ik->i", grad, cov, grad), 0.0))
    return {"u_px": u, "displacement_px": u - fx * x - u0, "sigma_px": sigma}


def cameramodel(fit: LineFit, pixels: int) -> mrcal.cameramodel:
    """The fitted model as an mrcal.cameramodel: imagersize (pixels, 1), rt_cam_ref zero."""
    return mrcal.cameramodel(
        intrinsics=(fit.lensmodel, np.asarray(fit.intrinsics, dtype=float)),
        imagersize=np.array([int(pixels), 1]),
        rt_cam_ref=np.zeros(6),
    )
