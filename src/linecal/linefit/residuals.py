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
    u_fit, _ = project(problem, state, lay.obs)
    parts = [(u_fit - lay.obs.u_px) / state.sigma_u_px]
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
    values = [
        np.ravel(V, order="C")[mask],
        np.full(lay.n_psi_free, 1 / problem.sigma_psi_rad),
    ]
    if lay.pan_errors:
        values.append(np.full(problem.n_captures, 1 / problem.sigma_pan_rad))
    values = np.concatenate(values)
    return sp.csr_matrix((values, indices, indptr), shape=(lay.n_residuals, lay.n_unknowns))
