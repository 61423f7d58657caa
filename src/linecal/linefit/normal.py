"""The exact normal equations J^T J, J^T r, built block by block, and their solvers.

    normal = normal_equations(problem, lay, state)
    dx, predicted = normal.step(lam)       # Levenberg-Marquardt step (layout order)
    factor = normal.factor(lam)            # the damped system with the pan errors eliminated
    factor.schur                           # information of a = [globals | psi] (b, d out)
    cov = normal.covariance()              # Covariance: of a, per stripe, var(delta_k)
    H, g = normal.dense()                  # the whole J^T J and J^T r (tests)

Unknowns a = [free globals | free psi_s] (a few dozen), per stripe s its
bearings b_s, and d = the per-capture pan errors delta_k. An observation
couples a with one bearing and one capture, both of its stripe, so J^T J is an
arrow: H_aa dense, per stripe H_ab_s and H_bd_s (its bearings by its
captures, dense), H_bb diagonal, H_ad, H_dd diagonal. The pan errors go first
(a diagonal), then the bearings stripe by stripe (dense blocks of a few
hundred, Cholesky), leaving the Schur complement over a: dense linear algebra
on small blocks, linear in the number of observations and captures.
"""

from __future__ import annotations

from dataclasses import dataclass, replace
from functools import cached_property

import numpy as np
import scipy.linalg

from .layout import Layout
from .problem import FitState, Problem
from .residuals import board_prior, jacobian_columns, shape_prior


@dataclass(frozen=True, eq=False)
class StripeBlock:
    """One stripe's share of J^T J and J^T r: its bearings (`beta`, a slice of b) and
    its captures (capture indices)."""

    beta: slice
    captures: np.ndarray
    H_ab: np.ndarray  # (n_a, n_b_s)
    H_bb: np.ndarray  # (n_b_s,) the diagonal
    g_b: np.ndarray  # (n_b_s,)
    H_bd: np.ndarray | None  # (n_b_s, n_captures_s); None without pan errors
    H_bb_dense: np.ndarray | None = None  # (n_b_s, n_b_s) where rows couple the bearings
    # (the board's layout, `board`); H_bb is then its diagonal


@dataclass(frozen=True, eq=False)
class NormalEquations:
    """J^T J and J^T r over [a | b | d] (see the module docstring); d absent without
    pan errors; r, the weighted data residuals, and the Jacobian's columns they
    came from (`jt`: J^T w of other data residuals)."""

    H_aa: np.ndarray
    g_a: np.ndarray
    blocks: tuple[StripeBlock, ...]
    n_b: int
    H_ad: np.ndarray | None  # (n_a, n_captures)
    H_dd: np.ndarray | None  # (n_captures,) the diagonal
    g_d: np.ndarray | None
    r: np.ndarray  # (n_active,) weighted data residuals at the linearisation point
    columns: _Columns

    def jt(self, w: np.ndarray) -> tuple[np.ndarray, ...]:
        """J^T w over (a, b[, d]) for weighted data residuals w (no prior rows)."""
        c = self.columns
        parts = [c.Va.T @ w, np.bincount(c.eb, c.vb * w, self.n_b)]
        if self.has_pan_errors:
            parts.append(np.bincount(c.kk, c.vd * w, self.H_dd.size))
        return tuple(parts)

    @property
    def n_a(self) -> int:
        return self.g_a.size

    @property
    def has_pan_errors(self) -> bool:
        return self.H_dd is not None

    @property
    def g_b(self) -> np.ndarray:
        return np.concatenate([blk.g_b for blk in self.blocks]) if self.blocks else np.zeros(0)

    def factor(self, lam: float = 0.0) -> Factor:
        """The system damped by lam diag(J^T J) (Marquardt), d and b eliminated."""
        return Factor(self, lam)

    def covariance(self) -> Covariance:
        """The inverse of J^T J: of a, of each stripe's bearings, and var(delta_k)."""
        return self.factor(0.0).covariance()

    def step(self, lam: float):
        """Damped Gauss-Newton step dx (layout order) and the cost decrease the
        linear model predicts."""
        dx = -self.factor(lam).solve(self.g_a, self.g_b, self.g_d)
        damping = lam * (self.diagonal() @ (dx * dx))
        grad = np.concatenate([self.g_a, self.g_b, *([self.g_d] if self.has_pan_errors else [])])
        return dx, -0.5 * (grad @ dx) + 0.5 * damping

    def diagonal(self) -> np.ndarray:
        """The diagonal of J^T J (layout order): Marquardt's damping."""
        diag = [np.diag(self.H_aa), *(blk.H_bb for blk in self.blocks)]
        if self.has_pan_errors:
            diag.append(self.H_dd)
        return np.concatenate(diag)

    def dense(self):
        """(H, g): J^T J and J^T r as dense arrays over the layout's unknowns."""
        na, nb = self.n_a, self.n_b
        nd = self.H_dd.size if self.has_pan_errors else 0
        H = np.zeros((na + nb + nd, na + nb + nd))
        H[:na, :na] = self.H_aa
        for blk in self.blocks:
            b = slice(na + blk.beta.start, na + blk.beta.stop)
            H[:na, b] = blk.H_ab
            H[b, b] = np.diag(blk.H_bb) if blk.H_bb_dense is None else blk.H_bb_dense
            if self.has_pan_errors:
                H[b, na + nb + blk.captures] = blk.H_bd
        if self.has_pan_errors:
            H[:na, na + nb :] = self.H_ad
            H[na + nb :, na + nb :] = np.diag(self.H_dd)
        H = np.triu(H) + np.triu(H, 1).T
        parts = [self.g_a, self.g_b, *([self.g_d] if self.has_pan_errors else [])]
        return H, np.concatenate(parts)


def _cholesky(H: np.ndarray):
    """Cholesky factor of a symmetric positive definite H, equilibrated by its diagonal:
    (factor, scale). LinAlgError where H is not positive definite."""
    d = np.sqrt(np.maximum(np.diag(H), 1e-300))
    return scipy.linalg.cho_factor(H / d[:, None] / d[None, :], check_finite=False), d


def _cho_solve(chol, b: np.ndarray) -> np.ndarray:
    factor, d = chol
    dc = d.reshape((-1,) + (1,) * (np.ndim(b) - 1))
    return scipy.linalg.cho_solve(factor, b / dc, check_finite=False) / dc


class Factor:
    """The damped normal equations with d and b eliminated: `schur` (the information of
    a), `solve`, `covariance` (lam 0 only)."""

    def __init__(self, normal: NormalEquations, lam: float):
        self.normal, self.lam = normal, lam
        H = normal.H_aa + lam * np.diag(np.diag(normal.H_aa))
        self.D = self.Wa = None
        if normal.has_pan_errors:
            self.D = normal.H_dd * (1 + lam)
            self.Wa = normal.H_ad / self.D
            H = H - self.Wa @ normal.H_ad.T
        self.parts = []  # per block: (H_ab reduced, Cholesky of H_bb reduced, Y, W_b)
        for blk in normal.blocks:
            if blk.H_bb_dense is None:
                Hbb = np.diag(blk.H_bb * (1 + lam))
            else:
                Hbb = blk.H_bb_dense + lam * np.diag(blk.H_bb)
            Hab, Wb = blk.H_ab, None
            if normal.has_pan_errors:
                Wb = blk.H_bd / self.D[blk.captures]
                Hbb = Hbb - Wb @ blk.H_bd.T
                Hab = Hab - self.Wa[:, blk.captures] @ blk.H_bd.T
            chol = _cholesky(Hbb)
            Y = _cho_solve(chol, Hab.T)
            H = H - Hab @ Y
            self.parts.append((Hab, chol, Y, Wb))
        self.schur = H

    @cached_property
    def _schur_cholesky(self):
        return _cholesky(self.schur)

    def solve(self, b_a: np.ndarray, b_b: np.ndarray, b_d: np.ndarray | None) -> np.ndarray:
        """x with (damped J^T J) x = [b_a | b_b | b_d] (layout order)."""
        rhs, ys = self.reduce(b_a, b_b, b_d)
        return self.back_substitute(_cho_solve(self._schur_cholesky, rhs), ys, b_d)

    def reduce(self, b_a: np.ndarray, b_b: np.ndarray, b_d: np.ndarray | None):
        """The right-hand side over a with b and d eliminated, (rhs, ys): `schur` x_a =
        rhs; ys, the bearings' partial solutions `back_substitute` needs. A mount's
        joint solve (`mount`) sums several sessions' reduced systems over shared a."""
        n = self.normal
        if n.has_pan_errors:
            b_a = b_a - self.Wa @ b_d
        ys, rhs = [], b_a.copy()
        for blk, (Hab, chol, _, Wb) in zip(n.blocks, self.parts, strict=True):
            bb = b_b[blk.beta] - (Wb @ b_d[blk.captures] if Wb is not None else 0.0)
            y = _cho_solve(chol, bb)
            rhs -= Hab @ y
            ys.append(y)
        return rhs, ys

    def back_substitute(self, x_a: np.ndarray, ys, b_d: np.ndarray | None) -> np.ndarray:
        """The whole x (layout order) from x_a and `reduce`'s ys (b_d as given to it)."""
        n = self.normal
        x_b = [y - Y @ x_a for y, (_, _, Y, _) in zip(ys, self.parts, strict=True)]
        x = [x_a, *x_b]
        if n.has_pan_errors:
            r_d = b_d - n.H_ad.T @ x_a
            for blk, xb in zip(n.blocks, x_b, strict=True):
                r_d[blk.captures] -= blk.H_bd.T @ xb
            x.append(r_d / self.D)
        return np.concatenate(x)

    def covariance(self) -> Covariance:
        """The inverse of J^T J (lam must be 0): cov(a), per stripe cov(a, b_s) and
        cov(b_s), and the marginal variance of every delta_k."""
        n = self.normal
        C_aa = _cho_solve(self._schur_cholesky, np.eye(n.n_a))
        C_ab, C_bb = [], []
        for Hab, chol, Y, _ in self.parts:
            C_ab.append(-C_aa @ Y.T)
            C_bb.append(_cho_solve(chol, np.eye(Hab.shape[1])) + Y @ C_aa @ Y.T)
        var_d = None
        if n.has_pan_errors:
            # var(delta_k) = 1/D_k + h_k^T C h_k / D_k^2, h_k its column of J^T J over [a | b]
            q = np.sum(n.H_ad * (C_aa @ n.H_ad), axis=0)
            for blk, cab, cbb in zip(n.blocks, C_ab, C_bb, strict=True):
                Ha = n.H_ad[:, blk.captures]
                q[blk.captures] += 2 * np.sum(Ha * (cab @ blk.H_bd), axis=0)
                q[blk.captures] += np.sum(blk.H_bd * (cbb @ blk.H_bd), axis=0)
            var_d = 1 / n.H_dd + q / n.H_dd**2
        return Covariance(C_aa, tuple(C_ab), tuple(C_bb), var_d)


@dataclass(frozen=True, eq=False)
class Covariance:
    """The inverse of J^T J in blocks: aa over [free globals | free psi], ab and bb per
    stripe block, var_d the marginal variance of each delta_k (None without)."""

    aa: np.ndarray
    ab: tuple[np.ndarray, ...]
    bb: tuple[np.ndarray, ...]
    var_d: np.ndarray | None


def _sum_per(Vg: np.ndarray, index: np.ndarray, w: np.ndarray, n: int) -> np.ndarray:
    """(n_globals, n): the sum of Vg[:, j] w over each value of index, per global column j
    (`_kernels.sum_per`: bincount's sums, one pass)."""
    from . import _kernels

    return _kernels.sum_per(Vg, index, w, n)


@dataclass(frozen=True, eq=False)
class _Columns:
    """Per used observation: its Jacobian columns and where they go in [a | b | d]."""

    Va: np.ndarray  # (n, n_a): d/d(free globals) and, in its stripe's column, d/dpsi
    vb: np.ndarray  # d/d(its bearing)
    vd: np.ndarray  # d/d(its capture's pan error)
    eb: np.ndarray  # its bearing's index in b
    kk: np.ndarray  # its capture index

    def padded(self, n: int) -> _Columns:
        """The same with n more unknowns at the end of a that no observation sees."""
        Va = np.zeros((self.Va.shape[0], self.Va.shape[1] + n), order="F")
        Va[:, : self.Va.shape[1]] = self.Va
        return replace(self, Va=Va)


def _columns(problem: Problem, lay: Layout, V: np.ndarray) -> _Columns:
    ng = lay.col_psi
    if lay.n_psi_free:
        Va = np.zeros((V.shape[0], lay.col_beta), order="F")  # the board's yaw: no data column
        Va[:, :ng] = V[:, :ng]
        pc = lay.psi_column[problem.obs_stripe[lay.active]]
        free = pc >= 0
        Va[np.flatnonzero(free), pc[free]] = V[free, ng]
    else:  # a = the free globals: V's first columns (F-order), not a copy of them
        Va = V[:, :ng]
    eb = lay.beta_column[problem.obs_edge[lay.active]] - lay.col_beta
    return _Columns(Va, V[:, ng + 1], V[:, ng + 2], eb, problem.obs_capture[lay.active])


def normal_equations(problem: Problem, lay: Layout, state: FitState) -> NormalEquations:
    """J^T J and J^T r of layout lay at `state`, assembled block by block from the columns."""
    r, V = jacobian_columns(problem, lay, state)
    c = _columns(problem, lay, V)
    ng, nb = lay.col_psi, lay.n_beta
    H_aa = c.Va.T @ c.Va
    g_a = c.Va.T @ r
    r_board, J_board = board_prior(problem, lay, state)
    H_aa[ng:, ng:] += J_board.T @ J_board
    g_a[ng:] += J_board.T @ r_board
    if problem.n_shapes:  # the estimated shapes' prior rows (`shape_prior`)
        r_shape, J_shape = shape_prior(problem, lay, state)
        H_aa[:ng, :ng] += J_shape.T @ J_shape
        g_a[:ng] += J_shape.T @ r_shape
    H_ab = _sum_per(c.Va, c.eb, c.vb, nb)
    H_bb = np.bincount(c.eb, c.vb * c.vb, nb)
    g_b = np.bincount(c.eb, c.vb * r, nb)
    K = problem.n_captures
    H_ad = H_dd = g_d = None
    if lay.pan_errors:
        prior = 1 / problem.sigma_pan_rad**2
        H_ad = _sum_per(c.Va, c.kk, c.vd, K)
        H_dd = np.bincount(c.kk, c.vd * c.vd, K) + prior
        g_d = np.bincount(c.kk, c.vd * r, K) + state.delta * prior
    blocks = _stripe_blocks(problem, lay, c, H_ab, H_bb, g_b)
    return NormalEquations(H_aa, g_a, blocks, nb, H_ad, H_dd, g_d, r, c)


def _stripe_blocks(problem: Problem, lay: Layout, c: _Columns, H_ab, H_bb, g_b):
    """The per-stripe blocks: H_ab, H_bb, g_b split by stripe, and H_bd of each stripe
    (its bearings by its captures) from its observations (lay.stripe_order)."""
    counts = np.bincount(problem.edge_stripe[lay.edge_used], minlength=problem.n_stripes)
    local = np.empty(problem.n_captures, dtype=np.int64)
    blocks = []
    for (start, stop), s in zip(lay.beta_blocks, np.flatnonzero(counts), strict=True):
        captures = np.flatnonzero(problem.capture_stripe == s)
        H_bd = None
        if lay.pan_errors:
            local[captures] = np.arange(captures.size)
            mine = lay.stripe_order[lay.stripe_bounds[s] : lay.stripe_bounds[s + 1]]
            flat = (c.eb[mine] - start) * captures.size + local[c.kk[mine]]
            w = c.vb[mine] * c.vd[mine]
            H_bd = np.bincount(flat, w, (stop - start) * captures.size)
            H_bd = H_bd.reshape(stop - start, captures.size)
        blocks.append(
            StripeBlock(
                slice(start, stop),
                captures,
                H_ab[:, start:stop],
                H_bb[start:stop],
                g_b[start:stop],
                H_bd,
            )
        )
    return tuple(blocks)


def solve_spd(H: np.ndarray, b: np.ndarray) -> np.ndarray:
    """H^-1 b for a symmetric positive definite H (b: vector or matrix), equilibrated."""
    d = np.sqrt(np.maximum(np.diag(H), 1e-300))
    dc = d.reshape((-1,) + (1,) * (np.ndim(b) - 1))
    return np.linalg.solve(H / d[:, None] / d[None, :], b / dc) / dc


def inv_spd(H: np.ndarray) -> np.ndarray:
    """H^-1 for a symmetric positive definite H, equilibrated."""
    d = np.sqrt(np.maximum(np.diag(H), 1e-300))
    return np.linalg.inv(H / d[:, None] / d[None, :]) / d[:, None] / d[None, :]
