"""Which observations count, and the edge noise sigma_u that weighs them.

    active_mask, edge_ok = active_observations(problem, outlier, min_obs)
    outlier = outliers(problem, state, active_mask, edge_ok, k)
    sigma_u_px = noise_estimate(problem, lay, state)

sigma_u weighs the data residuals (`FitState.sigma_u_px`); outliers use a robust
sigma (MAD) of the residuals instead.
"""

from __future__ import annotations

import numpy as np

from .layout import Layout
from .normal import normal_equations
from .problem import FitState, Problem, project
from .residuals import board_prior, jacobian_columns, residuals


def robust_sigma(r: np.ndarray) -> float:
    """1.4826 MAD, floored at 1e-4 px (no edge position is better; noiseless data)."""
    return max(1.4826 * float(np.median(np.abs(r - np.median(r)))), 1e-4)


def active_observations(problem: Problem, outlier: np.ndarray, min_obs: int):
    """Used observations (mask): not outliers, on edges seen at least min_obs times
    by used observations; and, per observation, whether its edge is seen that often."""
    active = ~outlier
    while True:
        ok = np.bincount(problem.obs_edge[active], minlength=problem.n_edges)[problem.obs_edge]
        ok = ok >= min_obs
        if np.all(ok[active]):
            return active, ok
        active &= ok


def edge_medians(problem: Problem, r: np.ndarray, mask: np.ndarray) -> np.ndarray:
    """(n_edges,) the median of r over each edge's observations in mask (over all its
    observations where mask has none)."""
    e = problem.obs_edge
    has = np.bincount(e[mask], minlength=problem.n_edges) > 0
    idx = np.flatnonzero(mask | ~has[e])
    # one sort by edge, then residual: the key e + (0.5 + atan(r) / pi) rises with both
    order = idx[np.argsort(e[idx] + (0.5 + np.arctan(r[idx]) / np.pi) * 0.5)]
    counts = np.bincount(e[order], minlength=problem.n_edges)
    starts = np.concatenate([[0], np.cumsum(counts)[:-1]])
    lo = np.minimum(starts + (counts - 1) // 2, max(order.size - 1, 0))
    hi = np.minimum(starts + counts // 2, max(order.size - 1, 0))
    return np.where(counts > 0, 0.5 * (r[order[lo]] + r[order[hi]]), 0.0)


def outliers(problem: Problem, state: FitState, active_mask, edge_ok, k: float) -> np.ndarray:
    """Observations (of well-seen edges) off the model by more than k robust sigmas of
    the used ones' residuals, each residual less its edge's median: over a short track
    an outlier pulls the edge's bearing, and every one of its observations would
    look bad (and the edge would come and go between rounds)."""
    r = problem.u_px - project(problem, state)[0]
    d = r - edge_medians(problem, r, active_mask)[problem.obs_edge]
    return edge_ok & (np.abs(d) > k * robust_sigma(d[active_mask]))


def noise_within_captures(problem: Problem, lay: Layout, state: FitState, normal=None) -> float:
    """sigma_u (px) from iid-fit residuals, less each capture's common pan-error component
    (the projection of its residuals on g = du/dphi): the start for stage B. normal:
    the normal equations of lay near `state` (their residuals and columns), if at hand."""
    if normal is not None:
        r, g = normal.r, normal.columns.vd
    else:
        r, V = jacobian_columns(problem, lay, state)
        g = V[:, -1]
    k = problem.obs_capture[lay.active]
    K = problem.n_captures
    gr = np.bincount(k, g * r, K)
    gg = np.bincount(k, g * g, K)
    stated = problem.accuracy_deg
    chi2 = r @ r - (np.sum(gr[gg > 0] ** 2 / gg[gg > 0]) if stated else 0.0)
    dof = lay.active.size - lay.n_unknowns - (np.count_nonzero(gg) if stated else 0)
    return float(state.sigma_u_px * np.sqrt(chi2 / max(dof, 1)))


def noise_estimate(problem: Problem, lay: Layout, state: FitState, normal=None) -> float:
    """sigma_u (px): chi^2 of the data over the degrees of freedom the data use
    (the priors' share, their posterior leverage, taken out); `normal`: the normal
    equations at `state`, if at hand."""
    normal = normal or normal_equations(problem, lay, state)
    r_px = residuals(problem, lay, state)[: lay.active.size] * state.sigma_u_px
    cov = normal.covariance()
    J_board = board_prior(problem, lay, state)[1]
    prior_leverage = float(np.sum((J_board.T @ J_board) * cov.aa[lay.col_psi :, lay.col_psi :]))
    if lay.pan_errors:
        prior_leverage += float(np.sum(cov.var_d)) / problem.sigma_pan_rad**2
    dof = max(lay.active.size - (lay.n_unknowns - prior_leverage), 1.0)
    return float(np.sqrt(r_px @ r_px / dof))
