"""Studies of the paper's solver (linecal.paper): where its Section 2.4 rounds lead, and how
a common offset of the crossings moves each estimator. Not part of the package.

    fp = rounds_fixed_point(u_px, theta_rad, u_m_px, PaperSettings(distortion_step="affine"))
    round_map_eigenvalues(u_px, theta_rad, u_m_px, settings)[0]   # the rounds' contraction
    estimate(u_px, theta_rad, u_m_px, "literal")                    # fx, u0, k1, k2
    common_offset_sensitivity(u_px, theta_rad, u_m_px, "affine").u0_px_per_px

linecal.paper's docstring says why the rounds are not the reported estimate; these
are the measurements behind it (tests/test_paper_solver.py runs them on Table 1
replicas).
"""

from __future__ import annotations

import math
from dataclasses import dataclass, replace

import numpy as np

from linecal.errors import LinecalError
from linecal.paper import (
    PaperSettings,
    _check_input,
    _predicted_u,
    intrinsics_loop,
    joint_round,
    solve_paper,
)

ESTIMATORS = ("least_squares", "affine", "literal")


@dataclass
class FixedPoint:
    """Where the Section 2.4 rounds of one eq. 16 reading lead (`rounds_fixed_point`)."""

    params: np.ndarray  # fx, u0, k1, k2
    tan_theta0: float
    jacobian: np.ndarray  # of the round map (fx, u0, tan theta0) -> next, at the last state
    reached: bool


def _round_map(u, th, u_m, st: PaperSettings):
    """One Section 2.4 round as a map of the state s = (fx, u0, tan theta0): (s', (k1, k2))."""

    def step(s):
        k1, k2, sub = joint_round(u, th, u_m, s[0], s[1], s[2], st)
        return np.array([sub.fx_px, sub.u0_px, sub.tan_theta0]), (k1, k2)

    return step


def _map_jacobian(step, s, rel_step: float) -> np.ndarray:
    """Central differences of the round map, steps rel_step * (fx, fx, 1)."""
    h = rel_step * np.array([s[0], s[0], 1.0])
    cols = [
        (step(s + hj * e)[0] - step(s - hj * e)[0]) / (2 * hj)
        for hj, e in zip(h, np.eye(3), strict=True)
    ]
    return np.column_stack(cols)


def rounds_fixed_point(
    u_px,
    theta_rad,
    u_m_px: float,
    settings: PaperSettings,
    tol_px: float = 1e-8,
    max_newton: int = 20,
    rel_step: float = 1e-4,
) -> FixedPoint:
    """The fixed point of the Section 2.4 rounds (`settings.distortion_step`), for comparisons.

    The rounds contract slowly (module docstring), so the fixed point s = F(s) of
    the round map is found by Newton's method on F(s) - s (F's Jacobian by
    central differences), from the Section 2.2 result after three plain rounds,
    with the Section 2.2 loops settled to tol_px / 100. Reached: one more round
    moves no edge's predicted u by tol_px. Not the paper's rule, nor its procedure.
    """
    u, th, u_m = _check_input(u_px, theta_rad, u_m_px)
    st = replace(settings, settle_tol_px=min(settings.settle_tol_px, tol_px / 100))
    loop = intrinsics_loop(u, th, u_m, st, record=False)
    step = _round_map(u, th, u_m, st)
    s = np.array([loop.fx_px, loop.u0_px, loop.tan_theta0])
    for _ in range(3):
        s = step(s)[0]
    jac, reached = np.eye(3), False
    for _ in range(max_newton):
        f, k = step(s)
        moved = np.abs(_predicted_u(th, *f[[0, 2, 1]], *k) - _predicted_u(th, *s[[0, 2, 1]], *k))
        jac = _map_jacobian(step, s, rel_step)
        if float(np.max(moved)) < tol_px:
            s, reached = f, True
            break
        s = s - np.linalg.solve(jac - np.eye(3), f - s)
    return FixedPoint(np.array([s[0], s[1], *k]), float(s[2]), jac, reached)


def round_map_eigenvalues(u_px, theta_rad, u_m_px: float, settings: PaperSettings) -> np.ndarray:
    """Eigenvalues (largest modulus first) of the Section 2.4 round map at its fixed point.

    The map takes the state (fx, u0, tan theta0) of one round to the next (k1, k2
    follow from it by eq. 16); the leading modulus is the factor by which the
    rounds shrink their error once close to the fixed point.
    """
    ev = np.linalg.eigvals(rounds_fixed_point(u_px, theta_rad, u_m_px, settings).jacobian)
    return ev[np.argsort(-np.abs(ev))]


def estimate(
    u_px,
    theta_rad,
    u_m_px: float,
    estimator: str = "least_squares",
    settings: PaperSettings | None = None,
    **sigmas,
) -> np.ndarray:
    """fx, u0, k1, k2 by one of ESTIMATORS: the least-squares solution (`solve_paper`, NaN
    unless converged; `sigmas` u_sigma_px / theta_sigma_rad weight it), or the fixed
    point of the Section 2.4 rounds with eq. 16 `affine` or `literal` (unweighted,
    `rounds_fixed_point`)."""
    st = settings or PaperSettings()
    if estimator == "least_squares":
        sol = solve_paper(u_px, theta_rad, u_m_px, st, **sigmas)
        return sol.params if sol.converged else np.full(4, math.nan)
    if estimator not in ESTIMATORS:
        raise LinecalError(None, f"estimator {estimator!r}", f"use one of {ESTIMATORS}")
    return rounds_fixed_point(
        u_px, theta_rad, u_m_px, replace(st, distortion_step=estimator)
    ).params


@dataclass
class OffsetSensitivity:
    """d(fx, u0, k1, k2) / d delta, delta a common shift (px) of every crossing's pixel."""

    estimator: str
    delta_px: float
    d_params: np.ndarray  # per px of delta: fx px/px, u0 px/px, k1 /px, k2 /px

    @property
    def u0_px_per_px(self) -> float:
        return float(self.d_params[1])

    @property
    def fx_px_per_px(self) -> float:
        return float(self.d_params[0])


def common_offset_sensitivity(
    u_px,
    theta_rad,
    u_m_px: float,
    estimator: str = "least_squares",
    settings: PaperSettings | None = None,
    delta_px: float = 0.01,
    **sigmas,
) -> OffsetSensitivity:
    """How a common error of the crossings moves an estimator's result.

    Every theta_i is measured where edge i crosses the same pixels around u_m,
    so an error common to those pixels (a PRNU or vignetting bias of the edge
    positions there, a misplaced u_m) puts every crossing at u_m + delta. To
    first order that is crossings at u_m with the solver told u_m - delta, so
    this is the central difference of `estimate` over u_m -/+ delta (tested
    against crossings really placed at u_m +- delta). The reference pan's error,
    common to every edge of a stripe, acts the same way: delta = its angle times
    du/dtheta at u_m.
    """
    plus = estimate(u_px, theta_rad, u_m_px - delta_px, estimator, settings, **sigmas)
    minus = estimate(u_px, theta_rad, u_m_px + delta_px, estimator, settings, **sigmas)
    return OffsetSensitivity(estimator, float(delta_px), (plus - minus) / (2 * delta_px))
