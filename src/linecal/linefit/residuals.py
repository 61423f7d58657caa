"""Weighted residuals and their analytic Jacobian (mrcal's gradients, the chain rule).

    r = residuals(problem, lay, state)        # (lay.n_residuals,)
    J = jacobian(problem, lay, state)         # CSR (lay.n_residuals, lay.n_unknowns)
    r_data, V = jacobian_columns(problem, lay, state)

Rows: [(u_fit - u) / sigma_u of the used observations, (psi - psi_prior) /
sigma_psi of the free psi_s, delta / sigma_pan when the layout frees the
pan errors].
"""

from __future__ import annotations

import numpy as np
import scipy.sparse as sp

from .layout import Layout, jacobian_structure
from .problem import FitState, Problem, project


def residuals(problem: Problem, lay: Layout, state: FitState) -> np.ndarray:
    """The weighted residuals (dimensionless) of `state` under layout lay."""
    u_fit, _ = project(problem, state, lay.active)
    parts = [(u_fit - problem.u_px[lay.active]) / state.sigma_u_px]
    parts.append((state.psi - state.psi_prior)[lay.psi_free] / problem.sigma_psi_rad)
    if lay.pan_errors:
        parts.append(state.delta / problem.sigma_pan_rad)
    return np.concatenate(parts)


def jacobian_columns(problem: Problem, lay: Layout, state: FitState):
    """Data residuals and their Jacobian columns, both / sigma_u: (r, V).

    V is column-major (n_active, n_free_globals + 3): a column per free global
    (lay.free_names order), then d/dpsi_s, d/dbeta_e and d/ddelta_k of each
    observation (each row has one of each): what the normal equations need.
    """
    a = lay.active
    u_fit, _, dudp, dudi, (rho, tbp, sg, cg, xh, zh) = project(problem, state, a, jac=True)
    dudx, dudz = dudp[:, 0], dudp[:, 2]
    ng = len(lay.free_names)
    V = np.empty((a.size, ng + 3), order="F")
    dudphi = V[:, ng + 2]
    np.subtract(dudz * xh, dudx * zh, out=dudphi)  # delta
    for j, name in enumerate(lay.free_names):
        if name == "fx":
            np.add(dudi[:, 0], dudi[:, 1], out=V[:, j])
        elif name == "u0":
            V[:, j] = dudi[:, 2]
        elif name in problem.distortion_index:
            V[:, j] = dudi[:, problem.distortion_index[name]]
        elif name == "c_x":
            np.negative(dudx, out=V[:, j])
        elif name == "c_z":
            np.negative(dudz, out=V[:, j])
        else:
            term = problem.global_index[name] - problem.col_turntable
            np.multiply(dudphi, problem.turntable_basis[a, term], out=V[:, j])
    rt = rho * tbp
    V[:, ng] = -rt * (dudx * sg + dudz * cg)  # psi
    V[:, ng + 1] = dudx * (rt * sg + rho * cg) + dudz * (rt * cg - rho * sg)  # beta
    V *= 1 / state.sigma_u_px
    return (u_fit - problem.u_px[a]) / state.sigma_u_px, V


def jacobian(problem: Problem, lay: Layout, state: FitState) -> sp.csr_matrix:
    """The sparse Jacobian of `residuals` with respect to the unknowns x of lay (CSR)."""
    _, V = jacobian_columns(problem, lay, state)
    if not lay.pan_errors:
        V = V[:, :-1]
    mask, indptr, indices = jacobian_structure(problem, lay)
    values = [
        np.ravel(V, order="C")[mask],
        np.full(lay.n_psi_free, 1 / problem.sigma_psi_rad),
    ]
    if lay.pan_errors:
        values.append(np.full(problem.n_captures, 1 / problem.sigma_pan_rad))
    values = np.concatenate(values)
    return sp.csr_matrix((values, indices, indptr), shape=(lay.n_residuals, lay.n_unknowns))
