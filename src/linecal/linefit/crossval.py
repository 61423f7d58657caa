"""Split-half cross-validation: the fit on odd stripes against the fit on even stripes;
and `fit_session`, a session's fit with its cross-validation.

    fit = fit_session(obs, meta, FitSettings())            # fit.cross_validation: cv
    cv = split_half_cross_validation(obs, meta, settings, held=fit.held)
    cv.ok, cv.worst_sigma, cv.to_dict()
    diff_px, sigma_px = projection_diff(fit_a, fit_b, u_px)

The halves are the sorted stripe ids at even and odd positions (1st, 3rd, ...
against 2nd, 4th, ...): interleaved, so each spans the stripes' tilts. Each is
fitted on its own from its own tracked edges (`fit.fit_observations`: its own
start, global search and outliers), with the full fit's held globals, so that
the two answer the same model. They are compared as mrcal's projection_diff
does, in one dimension: a pixel u of the line is unprojected with one half's
intrinsics and projected with the other's; the difference is set against the
combined 1-sigma of both halves' projections of that ray (each from its own
covariance; the halves share no observation). Flagged (`ok` false) where the
halves differ by more than cv_threshold_sigma anywhere on the sensor.

No implied rotation is fitted between the halves (mrcal fits one between two
calibrations' camera frames): here the camera frame is the head frame moved by
the offset c, and a camera yaw on the head is not a parameter at all (it is
the same as turning every bearing and board normal, which are free), so
each half's intrinsics fix the ray of every pixel in the same frame. A
rotation fitted on top would absorb a disagreement in u0 (a yaw y shifts u0
by ~fx y over a narrow field), the very thing the check is for.
"""

from __future__ import annotations

import math
import time
from collections.abc import Mapping
from dataclasses import dataclass, replace

import mrcal
import numpy as np

from linecal.errors import LinecalError

from .fit import (
    fit_observations,
    unstated_head_bound,
    unstated_head_cone_fit,
    with_systematic_pan_sigma,
    with_unstated_head,
    with_yaw_branch_share,
)
from .result import LineFit, intrinsics_gradient
from .settings import FitSettings


@dataclass(frozen=True)
class Half:
    """One half's fit: its stripe ids, fx, u0 (px) with their sigmas, convergence."""

    stripes: tuple[int, ...]
    fx_px: float
    u0_px: float
    fx_sigma_px: float
    u0_sigma_px: float
    converged: bool

    def to_dict(self) -> dict:
        return {
            "stripes": [int(s) for s in self.stripes],
            "fx_px": float(self.fx_px),
            "fx_sigma_px": float(self.fx_sigma_px),
            "u0_px": float(self.u0_px),
            "u0_sigma_px": float(self.u0_sigma_px),
            "converged": bool(self.converged),
        }


@dataclass(frozen=True, eq=False)
class CrossValidation:
    """The halves' projection difference across the line: at pixels u_px, diff_px
    (the even half's projection of the odd half's ray, minus u) and sigma_px
    (combined 1-sigma); worst_sigma = max |diff| / sigma; ok: worst_sigma within
    threshold_sigma."""

    u_px: np.ndarray
    diff_px: np.ndarray
    sigma_px: np.ndarray
    worst_sigma: float
    ok: bool
    halves: tuple[Half, Half]
    threshold_sigma: float

    def to_dict(self) -> dict:
        worst = int(np.argmax(np.abs(self.diff_px) / self.sigma_px))
        return {
            "ok": bool(self.ok),
            "worst_sigma": float(self.worst_sigma),
            "worst_u_px": float(self.u_px[worst]),
            "threshold_sigma": float(self.threshold_sigma),
            "max_abs_diff_px": float(np.max(np.abs(self.diff_px))),
            "halves": [h.to_dict() for h in self.halves],
            "u_px": [float(v) for v in self.u_px],
            "diff_px": [float(v) for v in self.diff_px],
            "sigma_px": [float(v) for v in self.sigma_px],
        }


def half_stripes(stripe_ids) -> tuple[np.ndarray, np.ndarray]:
    """The sorted stripe ids at even and at odd positions (1st, 3rd, ...; 2nd, 4th, ...)."""
    ids = np.unique(np.asarray(stripe_ids))
    return ids[0::2], ids[1::2]


def projection_sigma_px(fit: LineFit, p: np.ndarray) -> np.ndarray:
    """1-sigma (px) of the fit's projection of camera-frame rays p (N, 3), from its
    covariance of the free intrinsics."""
    _, _, dq_di = mrcal.project(p, fit.lensmodel, fit.intrinsics, get_gradients=True)
    grad = intrinsics_gradient(fit.lensmodel, dq_di[:, 0, :], fit.free_names)
    var = np.einsum("ij,jk,ik->i", grad, fit.covariance, grad)
    return np.sqrt(np.maximum(var, 0.0))


def projection_diff(fit_a: LineFit, fit_b: LineFit, u_px: np.ndarray):
    """(diff_px, sigma_px): fit_b's projection of the ray fit_a sees at each u_px, minus
    u_px, and the combined 1-sigma of both fits' projections of that ray."""
    q = np.stack([u_px, np.zeros_like(u_px)], axis=1)
    v = mrcal.unproject(q, fit_a.lensmodel, fit_a.intrinsics)
    p = v / v[:, 2:3]
    u_b = mrcal.project(p, fit_b.lensmodel, fit_b.intrinsics)[:, 0]
    sigma = np.hypot(projection_sigma_px(fit_a, p), projection_sigma_px(fit_b, p))
    return u_b - u_px, sigma


def _half(ids, fit: LineFit) -> Half:
    return Half(
        tuple(int(i) for i in ids),
        fit.fx_px,
        fit.u0_px,
        fit.sigmas["fx"],
        fit.sigmas["u0"],
        fit.converged,
    )


def split_half_cross_validation(
    obs: Mapping,
    meta: Mapping,
    settings: FitSettings | None = None,
    held: Mapping[str, str] | None = None,
) -> CrossValidation:
    """Fit the odd and the even stripes of `obs` apart and compare their projections
    across the line. held: the globals both halves hold (the full fit's `held`;
    None: each half decides). Raises LinecalError with fewer than two stripes."""
    settings = settings or FitSettings()
    stripe = np.asarray(obs["stripe"])
    halves = half_stripes(stripe)
    if halves[1].size == 0:
        raise LinecalError(
            None,
            "one stripe only: a split-half cross-validation needs two or more",
            "sweep more stripes (tilt the turntable between them)",
        )
    n = stripe.size
    fits = []
    for ids in halves:
        keep = np.isin(stripe, ids)
        part = {k: (np.asarray(v)[keep] if np.size(v) == n else v) for k, v in obs.items()}
        fits.append(fit_observations(part, meta, settings, held=held))
    pixels = int(meta["sensor"]["pixels"])
    u = np.linspace(0.0, pixels - 1.0, settings.cv_points)
    diff, sigma = projection_diff(fits[0], fits[1], u)
    ratio = np.abs(diff) / np.maximum(sigma, 1e-300)
    worst = float(np.max(ratio)) if np.all(np.isfinite(ratio)) else math.inf
    return CrossValidation(
        u_px=u,
        diff_px=diff,
        sigma_px=sigma,
        worst_sigma=worst,
        ok=bool(worst <= settings.cv_threshold_sigma),
        halves=(_half(halves[0], fits[0]), _half(halves[1], fits[1])),
        threshold_sigma=settings.cv_threshold_sigma,
    )


def fit_session(
    obs: Mapping,
    meta: Mapping,
    settings: FitSettings | None = None,
    initial: Mapping | None = None,
    progress=None,
) -> LineFit:
    """Fit the line-camera model to every observation of a session (`fit.fit_observations`,
    its stated sigmas with a smooth turntable error: `fit.with_systematic_pan_sigma`); returns
    a LineFit, with the split-half cross-validation where settings.cross_validation.

    obs: columns row, stripe, edge, pan_deg, u_px (arrays); meta: session.yaml
    contents (nominal_focal_length_mm, sensor, board.distance_mm, turntable);
    initial: a start (fx_px, u0_px, k1, k2; e.g. the paper's solution) or None:
    the rates of the tracked edges; progress: a callable taking one line of
    text per stage.
    """
    settings = settings or FitSettings()
    fit = fit_observations(obs, meta, settings, initial, progress=progress)
    unstated = fit.problem is not None and fit.problem.unstated_tilt_rad is not None
    cone = unstated_head_cone_fit(obs, meta, settings) if unstated else None
    fit = with_systematic_pan_sigma(fit, settings.systematic_pan_shapes, settings)
    fit = with_yaw_branch_share(fit)
    fit = with_unstated_head(fit, cone, unstated_head_bound(obs, meta, settings))
    if not settings.cross_validation:
        return fit
    t0 = time.perf_counter()
    say = progress or (lambda _line: None)
    say("cross-validation: odd stripes against even stripes")
    try:
        cv = split_half_cross_validation(obs, meta, settings, held=fit.held)
    except LinecalError as e:
        return replace(fit, notes=[*fit.notes, f"no split-half cross-validation: {e.problem}"])
    return replace(fit, cross_validation=cv, runtime_s=fit.runtime_s + time.perf_counter() - t0)
