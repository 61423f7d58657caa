"""Weighted residuals and their analytic Jacobian (mrcal's gradients, the chain rule).

    r = residuals(problem, lay, state)        # (lay.n_residuals,)
    J = jacobian(problem, lay, state)         # CSR (lay.n_residuals, lay.n_unknowns)
    r_data, V = jacobian_columns(problem, lay, state)

Rows: [(u_fit - u) / sigma_u of the used observations | the board's prior
(`board_prior`: (psi_s - psi_prior_s - yaw) / sigma_psi of the free psi_s, yaw /
sigma_yaw) | the estimated shapes' prior (`shape_prior`: t_n / accuracy_deg) |
delta / sigma_pan when the layout frees the pan errors].
"""

from __future__ import annotations

import numpy as np
import scipy.sparse as sp

from .layout import Layout, jacobian_structure
from .problem import ROLL, TILT_OFFSET, FitState, Problem, cone_terms, project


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


def shape_prior(problem: Problem, lay: Layout, state: FitState):
    """The prior rows of the smooth error's free amplitudes (`Problem.shape_names`, each
    N(0, accuracy_deg)) and their Jacobian over the free globals' columns: (r (n,), J
    (n, lay.col_psi)); empty where none is free."""
    names = list(lay.free_names)
    free = [n for n in problem.shape_names if n in names]
    J = np.zeros((len(free), lay.col_psi))
    if not free:
        return np.zeros(0), J
    s = problem.accuracy_deg
    J[np.arange(len(free)), [names.index(n) for n in free]] = 1 / s
    return state.g[[problem.global_index[n] for n in free]] / s, J


def residuals(problem: Problem, lay: Layout, state: FitState) -> np.ndarray:
    """The weighted residuals (dimensionless) of `state` under layout lay."""
    u_fit, _ = project(problem, state, lay.obs)
    parts = [(u_fit - lay.obs.u_px) / state.sigma_u_px]
    parts.append(board_prior(problem, lay, state)[0])
    if problem.n_shapes:
        parts.append(shape_prior(problem, lay, state)[0])
    if lay.pan_errors:
        parts.append(state.delta / problem.sigma_pan_rad)
    return np.concatenate(parts)


def jacobian_columns(problem: Problem, lay: Layout, state: FitState):
    """Data residuals and their Jacobian columns, both / sigma_u: (r, V).

    V is column-major (n_active, n_free_globals + 3): a column per free global
    (lay.free_names order), then d/dpsi_s, d/dbeta_e and d/ddelta_k of each
    observation (each row has one of each): what the normal equations need.
    """
    from . import _kernels

    u_fit, _, dudp, dudi, pieces = project(problem, state, lay.obs, jac=True)
    rho, tan_edge, sg, cg, xh, zh = pieces[:6]
    s_mm = pieces[6] if len(pieces) > 6 else None  # a stated row offset (`along_edge`)
    kind, arg = _column_kinds(problem, lay)
    if problem.cone:  # du/d(x_h, z_h) through the cone (`problem.cone_terms`) for the kernel
        terms = cone_terms(problem, lay.obs, state.g)
        sec_t, tan_t, sec_r, tan_r = terms
        dudx, dudz = dudp[:, 0].copy(), dudp[:, 2].copy()
        dudp_row = dudp
        dudp = dudp.copy()
        dudp[:, 0] = dudx * sec_r - dudz * (tan_r * tan_t)
        dudp[:, 2] = dudz * sec_t
    V = np.empty((lay.obs.n, kind.size + 3), order="F")
    r = _kernels.jacobian_columns(
        u_fit,
        lay.obs.u_px,
        dudp,
        dudi,
        rho,
        tan_edge,
        lay.obs.edge,
        sg,
        cg,
        xh,
        zh,
        lay.obs.basis,
        kind,
        arg,
        1 / state.sigma_u_px,  # every column and the residuals are weighted
        V,
    )
    if problem.cone:
        slide = None if s_mm is None else (s_mm, dudp_row)
        _cone_columns(lay, state, V, dudx, dudz, terms, xh, zh, slide)
    return r, V


def _cone_columns(lay: Layout, state: FitState, V, dudx, dudz, terms, xh, zh, slide) -> None:
    """The columns of a pan_over_tilt head (`problem.cone_terms`: p_x = x_h sec(rho) -
    c_x, p_z = z_h sec(tau) - x_h tan(rho) tan(tau) - c_z), in place: c_x's and c_z's
    are -du/dx and -du/dz (the kernel saw du/dx_h, du/dz_h), tilt_offset's and roll's
    per degree; the kernel's psi, beta, delta and turntable columns carry the cone
    through du/d(x_h, z_h). slide: with a stated row offset (s, du/dp), the point's
    distance s along the edge's direction w (`problem.along_edge`), which turns with
    tau and rho: + du/dp . s dw/d(tau, rho)."""
    sec_t, tan_t, sec_r, tan_r = terms
    w = (np.pi / 180) / state.sigma_u_px
    names = list(lay.free_names)
    d_tau = dudz * (zh * sec_t * tan_t - xh * tan_r * sec_t * sec_t)
    d_roll = dudx * xh * sec_r * tan_r - dudz * xh * sec_r * sec_r * tan_t
    if slide is not None:  # w = (sin rho cos tau, cos rho cos tau, -sin tau)
        s_mm, g = slide
        cos_t, sin_t, cos_r, sin_r = 1 / sec_t, tan_t / sec_t, 1 / sec_r, tan_r / sec_r
        d_tau = d_tau - s_mm * (g[:, 0] * sin_r * sin_t + g[:, 1] * cos_r * sin_t + g[:, 2] * cos_t)
        d_roll = d_roll + s_mm * (g[:, 0] * cos_r * cos_t - g[:, 1] * sin_r * cos_t)
    columns = {
        "c_x": -dudx / state.sigma_u_px,
        "c_z": -dudz / state.sigma_u_px,
        TILT_OFFSET: d_tau * w,
        ROLL: d_roll * w,
    }
    for name, column in columns.items():
        if name in names:
            V[:, names.index(name)] = column


def _column_kinds(problem: Problem, lay: Layout):
    """(kind, arg) of each free global for `_kernels.jacobian_columns`: fx (du/dfx +
    du/dfy), u0, a distortion coefficient (its index in mrcal's intrinsics), c_x, c_z,
    a turntable term (its column of the turntable basis)."""
    from . import _kernels

    kind = np.empty(len(lay.free_names), np.int64)
    arg = np.zeros(len(lay.free_names), np.int64)
    for j, name in enumerate(lay.free_names):
        if name == "fx":
            kind[j] = _kernels.FX
        elif name == "u0":
            kind[j] = _kernels.U0
        elif name in problem.distortion_index:
            kind[j], arg[j] = _kernels.DISTORTION, problem.distortion_index[name]
        elif name == "c_x":
            kind[j] = _kernels.C_X
        elif name in ("c_z", TILT_OFFSET, ROLL):  # a head's: `_cone_columns` fills them
            kind[j] = _kernels.C_Z
        else:
            kind[j] = _kernels.TURNTABLE
            arg[j] = problem.global_index[name] - problem.col_turntable
    return kind, arg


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
    if problem.n_shapes:
        _, J_shape = shape_prior(problem, lay, state)
        shape = sp.lil_matrix((J_shape.shape[0], lay.n_unknowns))
        shape[:, : lay.col_psi] = J_shape
        parts.append(shape.tocsr())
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
