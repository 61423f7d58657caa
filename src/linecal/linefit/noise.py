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
from .residuals import jacobian_columns, residuals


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


def outliers(problem: Problem, state: FitState, active_mask, edge_ok, k: float) -> np.ndarray:
    """Observations (of well-seen edges) off the model by more than k robust sigmas
    of the used ones' residuals."""
    r = problem.u_px - project(problem, state, np.arange(problem.n_obs))[0]
    return edge_ok & (np.abs(r) > k * robust_sigma(r[active_mask]))


def noise_within_captures(problem: Problem, lay: Layout, state: FitState) -> float:
    """sigma_u (px) from iid-fit residuals, less each capture's common pan-error component
    (the projection of its residuals on g = du/dphi): the start for stage B."""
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
    prior_leverage = float(np.trace(cov.aa[lay.col_psi :, lay.col_psi :]))
    prior_leverage /= problem.sigma_psi_rad**2
    if lay.pan_errors:
        prior_leverage += float(np.sum(cov.var_d)) / problem.sigma_pan_rad**2
    dof = max(lay.active.size - (lay.n_unknowns - prior_leverage), 1.0)
    return float(np.sqrt(r_px @ r_px / dof))
