"""The exact normal equations J^T J, J^T r, built block by block, and their arrow solvers.

    normal = normal_equations(problem, lay, state)
    dx, predicted_decrease = normal.step(lam)     # Levenberg-Marquardt step
    cov = normal.covariance()                     # delta_k marginalised

Unknowns r = [globals | psi | bearings] and d = delta_k. H_rr is an arrow
matrix: dense over the globals and psi, block diagonal per stripe over the
bearings (after n_arrow); H_dd is diagonal, so d is eliminated by a Schur
complement.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np
import scipy.sparse as sp

from .layout import Layout
from .problem import FitState, Problem
from .residuals import jacobian_columns


@dataclass(frozen=True, eq=False)
class NormalEquations:
    """J^T J and J^T r; the per-capture unknowns d (a diagonal block) are eliminable."""

    H_rr: np.ndarray  # J^T J over r = [globals | psi | bearings]
    g_r: np.ndarray  # J^T r over r
    n_arrow: int  # bearings (block diagonal per stripe) start here
    blocks: tuple[tuple[int, int], ...]  # the bearings' blocks: (start, stop) after n_arrow
    H_rd: sp.csr_matrix | None = None  # J^T J between r and d; None: no pan errors
    H_dd: np.ndarray | None = None  # the diagonal of J^T J over d
    g_d: np.ndarray | None = None  # J^T r over d

    @property
    def has_pan_errors(self) -> bool:
        return self.H_rd is not None

    def covariance(self) -> np.ndarray:
        """Inverse of the reduced normal matrix (the per-capture unknowns marginalised)."""
        return inv_arrow(self.reduced()[0], self.n_arrow, self.blocks)

    def reduced(self, lam: float = 0.0):
        """Normal matrix and gradient over r (d eliminated), Marquardt damping lam."""
        H = self.H_rr + lam * np.diag(np.diag(self.H_rr))
        g = self.g_r
        if self.has_pan_errors:
            W = self.H_rd.multiply(1 / (self.H_dd * (1 + lam))[None, :]).tocsr()
            H = H - (W @ self.H_rd.T).toarray()
            g = g - W @ self.g_d
        return H, g

    def step(self, lam: float):
        """Damped Gauss-Newton step dx (layout order) and the cost decrease the
        linear model predicts."""
        H, g = self.reduced(lam)
        dr = -solve_arrow(H, g, self.n_arrow, self.blocks)
        dx, grad = [dr], [self.g_r]
        quad = dr @ self.H_rr @ dr
        if self.has_pan_errors:
            dd = -(self.g_d + self.H_rd.T @ dr) / (self.H_dd * (1 + lam))
            dx.append(dd)
            grad.append(self.g_d)
            quad += 2 * dr @ (self.H_rd @ dd) + dd @ (self.H_dd * dd)
        dx, grad = np.concatenate(dx), np.concatenate(grad)
        return dx, -(grad @ dx + 0.5 * quad)


def _sum_per(Vg: np.ndarray, index: np.ndarray, w: np.ndarray, n: int) -> np.ndarray:
    """(n_globals, n): the sum of Vg[:, j] w over each value of index, per global column j."""
    out = np.empty((Vg.shape[1], n))
    for j in range(Vg.shape[1]):
        out[j] = np.bincount(index, Vg[:, j] * w, n)
    return out


def normal_equations(problem: Problem, lay: Layout, state: FitState) -> NormalEquations:
    """J^T J and J^T r of layout lay at `state`, assembled block by block from the columns."""
    r, V = jacobian_columns(problem, lay, state)
    ng, op, ob, od = lay.col_psi, lay.col_psi, lay.col_beta, lay.col_delta
    npsi, nb = lay.n_psi_free, lay.n_beta
    Vg, vp, vb = V[:, :ng], V[:, ng], V[:, ng + 1]
    eb = lay.beta_column[problem.obs_edge[lay.active]] - ob
    H = np.zeros((od, od))
    gr = np.zeros(od)
    H[:ng, :ng] = Vg.T @ Vg
    gr[:ng] = Vg.T @ r
    H[:ng, ob:od] = _sum_per(Vg, eb, vb, nb)
    H[ob:od, ob:od][np.diag_indices(nb)] = np.bincount(eb, vb * vb, nb)
    gr[ob:od] = np.bincount(eb, vb * r, nb)
    if npsi:
        pc = lay.psi_column[problem.obs_stripe[lay.active]] - op
        held = pc < 0
        ps = np.where(held, 0, pc)
        vpm = np.where(held, 0.0, vp)  # held stripes: no psi column
        H[:ng, op:ob] = _sum_per(Vg, ps, vpm, npsi)
        prior = 1 / problem.sigma_psi_rad**2
        H[op:ob, op:ob][np.diag_indices(npsi)] = np.bincount(ps, vpm * vpm, npsi) + prior
        dpsi = (state.psi - state.psi_prior)[lay.psi_free]
        gr[op:ob] = np.bincount(ps, vpm * r, npsi) + dpsi * prior
        pb = np.bincount(ps * nb + eb, vpm * vb, npsi * nb).reshape(npsi, nb)
        H[op:ob, ob:od] = pb
    H = np.triu(H) + np.triu(H, 1).T
    if not lay.pan_errors:
        return NormalEquations(H, gr, ob, lay.beta_blocks)
    H_rd, H_dd, g_d = _pan_error_blocks(problem, lay, state, r, V, eb)
    return NormalEquations(H, gr, ob, lay.beta_blocks, H_rd, H_dd, g_d)


def _pan_error_blocks(problem: Problem, lay: Layout, state: FitState, r, V, eb):
    """J^T J between r and d (sparse), the diagonal over d, and J^T r over d."""
    ng, op = lay.col_psi, lay.col_psi
    npsi, K = lay.n_psi_free, problem.n_captures
    Vg, vp, vb, vd = V[:, :ng], V[:, ng], V[:, ng + 1], V[:, ng + 2]
    kk = problem.obs_capture[lay.active]
    prior = 1 / problem.sigma_pan_rad**2
    dd = np.bincount(kk, vd * vd, K) + prior
    gd = np.bincount(kk, vd * r, K) + state.delta * prior
    rows = [np.repeat(np.arange(ng), K), eb + lay.col_beta]
    cols = [np.tile(np.arange(K), ng), kk]
    vals = [_sum_per(Vg, kk, vd, K).ravel(), vb * vd]
    if npsi:
        pc = lay.psi_column[problem.obs_stripe[lay.active]] - op
        keep = ~(pc < 0)
        rows.append(pc[keep] + op)
        cols.append(kk[keep])
        vals.append(vp[keep] * vd[keep])
    H_rd = sp.csr_matrix(
        (np.concatenate(vals), (np.concatenate(rows), np.concatenate(cols))),
        shape=(lay.col_delta, K),
    )
    return H_rd, dd, gd


def solve_spd(H: np.ndarray, b: np.ndarray) -> np.ndarray:
    """H^-1 b for a symmetric positive definite H (b: vector or matrix), equilibrated."""
    d = np.sqrt(np.maximum(np.diag(H), 1e-300))
    dc = d.reshape((-1,) + (1,) * (np.ndim(b) - 1))
    return np.linalg.solve(H / d[:, None] / d[None, :], b / dc) / dc


def inv_spd(H: np.ndarray) -> np.ndarray:
    """H^-1 for a symmetric positive definite H, equilibrated."""
    d = np.sqrt(np.maximum(np.diag(H), 1e-300))
    return np.linalg.inv(H / d[:, None] / d[None, :]) / d[:, None] / d[None, :]


def solve_arrow(H: np.ndarray, b: np.ndarray, na: int, blocks) -> np.ndarray:
    """H^-1 b where H[na:, na:] is block diagonal (blocks: (start, stop) within it);
    b is a vector or a matrix."""
    b2 = b.reshape(b.shape[0], -1)
    Haa, Hab, ba, bb = H[:na, :na], H[:na, na:], b2[:na], b2[na:]
    Y = np.empty((bb.shape[0], na))
    y = np.empty(bb.shape)
    for i0, i1 in blocks:
        sol = solve_spd(
            H[na + i0 : na + i1, na + i0 : na + i1],
            np.concatenate([Hab[:, i0:i1].T, bb[i0:i1]], axis=1),
        )
        Y[i0:i1], y[i0:i1] = sol[:, :na], sol[:, na:]
    xa = solve_spd(Haa - Hab @ Y, ba - Hab @ y) if na else np.zeros((0, b2.shape[1]))
    return np.concatenate([xa, y - Y @ xa]).reshape(b.shape)


def inv_arrow(H: np.ndarray, na: int, blocks) -> np.ndarray:
    """H^-1 for H[na:, na:] block diagonal: cov_aa = S^-1, cov_ab = -S^-1 Y^T,
    cov_bb = Hbb^-1 + Y S^-1 Y^T with Y = Hbb^-1 Hba and S the Schur complement."""
    Hab = H[:na, na:]
    nb = H.shape[0] - na
    Y = np.empty((nb, na))
    cov = np.zeros_like(H)
    for i0, i1 in blocks:
        inv = inv_spd(H[na + i0 : na + i1, na + i0 : na + i1])
        cov[na + i0 : na + i1, na + i0 : na + i1] = inv
        Y[i0:i1] = inv @ Hab[:, i0:i1].T
    Saa = inv_spd(H[:na, :na] - Hab @ Y) if na else np.zeros((0, 0))
    cov[:na, :na] = Saa
    cov[:na, na:] = -Saa @ Y.T
    cov[na:, :na] = cov[:na, na:].T
    cov[na:, na:] += Y @ Saa @ Y.T
    return cov
