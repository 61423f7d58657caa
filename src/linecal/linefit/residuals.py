"""Weighted residuals and their analytic Jacobian (mrcal's gradients, the chain rule).

    r = residuals(problem, lay, state)        # (lay.n_residuals,)
    J = jacobian(problem, lay, state)         # CSR (lay.n_residuals, lay.n_unknowns)
    r_data, V = jacobian_columns(problem, lay, state)

Rows: [(u_fit - u) / sigma_u of the used observations | the board's prior
(`board_prior`: (psi_s - psi_prior_s - yaw) / sigma_psi of the free psi_s, yaw /
sigma_yaw) | delta / sigma_pan when the layout frees the pan errors].
"""

from __future__ import annotations

import numpy as np
import scipy.sparse as sp

from .layout import Layout, jacobian_structure
from .problem import FitState, Problem, project


def board_prior(problem: Problem, lay: Layout, state: FitState):
    """The board's prior rows and their Jacobian over its columns [yaw | free psi_s]:
    (r (n_board,), J (n_board, n_board)); empty where psi is held. One board: each
    free psi_s about psi_prior_s + yaw (sigma_psi_rad), the yaw about 0 (sigma_yaw_rad)."""
    n = lay.n_psi_free
    if not n:
        return np.zeros(0), np.zeros((0, 0))
    s_psi, s_yaw = problem.sigma_psi_rad, problem.sigma_yaw_rad
    dev = (state.psi - state.psi_prior)[lay.psi_free] - state.yaw
    r = np.concatenate([dev / s_psi, [state.yaw / s_yaw]])
    J = np.zeros((n + 1, n + 1))
    J[np.arange(n), 1 + np.arange(n)] = 1 / s_psi
    J[:n, 0] = -1 / s_psi
    J[n, 0] = 1 / s_yaw
    return r, J


def residuals(problem: Problem, lay: Layout, state: FitState) -> np.ndarray:
    """The weighted residuals (dimensionless) of `state` under layout lay."""
    u_fit, _ = project(problem, state, lay.obs)
    parts = [(u_fit - lay.obs.u_px) / state.sigma_u_px]
    parts.append(board_prior(problem, lay, state)[0])
    if lay.pan_errors:
        parts.append(state.delta / problem.sigma_pan_rad)
    return np.concatenate(parts)


def jacobian_columns(problem: Problem, lay: Layout, state: FitState):
    """Data residuals and their Jacobian columns, both / sigma_u: (r, V).

    V is column-major (n_active, n_free_globals + 3): a column per free global
    (lay.free_names order), then d/dpsi_s, d/dbeta_e and d/ddelta_k of each
    observation (each row has one of each): what the normal equations need.
    """
    u_fit, _, dudp, dudi, (rho, tbp, sg, cg, xh, zh) = project(problem, state, lay.obs, jac=True)
    w = 1 / state.sigma_u_px  # every column and the residuals are weighted
    dudx = dudp[:, 0] * w  # contiguous copies: the strided views are read many times
    dudz = dudp[:, 2] * w
    ng = len(lay.free_names)
    V = np.empty((lay.obs.n, ng + 3), order="F")
    dudphi = V[:, ng + 2]
    np.subtract(dudz * xh, dudx * zh, out=dudphi)  # delta
    for j, name in enumerate(lay.free_names):
        if name == "fx":
            np.add(dudi[:, 0], dudi[:, 1], out=V[:, j])
            V[:, j] *= w
        elif name == "u0":
            np.multiply(dudi[:, 2], w, out=V[:, j])
        elif name in problem.distortion_index:
            np.multiply(dudi[:, problem.distortion_index[name]], w, out=V[:, j])
        elif name == "c_x":
            np.negative(dudx, out=V[:, j])
        elif name == "c_z":
            np.negative(dudz, out=V[:, j])
        else:
            term = problem.global_index[name] - problem.col_turntable
            np.multiply(dudphi, lay.obs.basis[:, term], out=V[:, j])
    rt = rho * tbp
    a, b = dudx * sg, dudz * cg
    np.add(a, b, out=V[:, ng])
    V[:, ng] *= -rt  # psi
    # beta: dudx (rt sg + rho cg) + dudz (rt cg - rho sg) = rt (a + b) + rho (dudx cg - dudz sg)
    np.multiply(dudx, cg, out=a)
    np.multiply(dudz, sg, out=b)
    np.subtract(a, b, out=a)
    np.multiply(rho, a, out=V[:, ng + 1])
    V[:, ng + 1] -= V[:, ng]
    return (u_fit - lay.obs.u_px) * w, V


def jacobian(problem: Problem, lay: Layout, state: FitState) -> sp.csr_matrix:
    """The sparse Jacobian of `residuals` with respect to the unknowns x of lay (CSR)."""
    _, V = jacobian_columns(problem, lay, state)
    if not lay.pan_errors:
        V = V[:, :-1]
    mask, indptr, indices = jacobian_structure(problem, lay)
    data = sp.csr_matrix(
        (np.ravel(V, order="C")[mask], indices, indptr), shape=(lay.active.size, lay.n_unknowns)
    )
    _, J_board = board_prior(problem, lay, state)
    board = sp.lil_matrix((J_board.shape[0], lay.n_unknowns))
    board[:, lay.col_psi : lay.col_beta] = J_board
    parts = [data, board.tocsr()]
    if lay.pan_errors:
        K = problem.n_captures
        parts.append(
            sp.csr_matrix(
                (
                    np.full(K, 1 / problem.sigma_pan_rad),
                    (np.arange(K), lay.col_delta + np.arange(K)),
                ),
                shape=(K, lay.n_unknowns),
            )
        )
    return sp.vstack(parts, format="csr")
