"""Which unknowns a solve frees, and where they sit in x (`Layout`, immutable).

    lay = layout(problem, g_free, psi_free, pan_errors, active_mask)
    x = pack(lay, state)                     # (lay.n_unknowns,)
    state = unpack(lay, x, state)            # a new FitState

x = [free globals | the board: yaw, free psi_s | bearings of used edges | delta_k];
the columns start at 0, col_psi, col_beta and col_delta; the common board yaw is
free (column col_psi) with any psi_s. The residuals (rows) are [data of the used
observations | priors of the free psi_s (about psi_prior + yaw) | the yaw's prior |
the free shape amplitudes' priors | delta priors].
The Jacobian's sparsity (`jacobian_structure`) is built only for scipy's trf.
"""

from __future__ import annotations

from dataclasses import dataclass, replace

import numpy as np

from .problem import FitState, Problem, Selection, freeze_arrays, select


@dataclass(frozen=True, eq=False)
class Layout:
    """Free unknowns, their columns and the Jacobian's sparsity. Build with `layout`."""

    g_free: np.ndarray  # (n_globals,) bool: the global is an unknown
    free_names: tuple[str, ...]  # the free globals, Problem.names order
    psi_free: np.ndarray  # (n_stripes,) bool: psi_s is an unknown
    pan_errors: bool  # the delta_k are unknowns
    active_mask: np.ndarray  # (n_obs,) bool: the observation is used
    active: np.ndarray  # indices of the used observations (input order)
    edge_used: np.ndarray  # (n_edges,) bool: the edge has a used observation
    col_psi: int  # first board column, the yaw's where free (= the number of free globals)
    col_beta: int  # first bearing column
    col_delta: int  # first delta column (= n_unknowns without pan errors)
    n_unknowns: int
    psi_column: np.ndarray  # (n_stripes,) column of psi_s, -1 where held
    beta_column: np.ndarray  # (n_edges,) column of beta_e, -1 where unused
    beta_blocks: tuple[tuple[int, int], ...]  # per stripe: (start, stop) after col_beta
    obs: Selection  # the columns of the used observations
    stripe_order: np.ndarray  # positions in `active` grouped by stripe (stable)
    stripe_bounds: np.ndarray  # (n_stripes + 1,) stripe i is stripe_order[b[i]:b[i + 1]]
    n_residuals: int

    def __post_init__(self):
        freeze_arrays(self)

    @property
    def n_psi_free(self) -> int:
        """The free psi_s (the board's columns less the yaw)."""
        return int(self.psi_free.sum())

    @property
    def yaw_free(self) -> bool:
        return bool(self.psi_free.any())

    @property
    def n_board(self) -> int:
        """Columns of the board: the yaw and the free psi_s (0 where psi is held)."""
        return self.col_beta - self.col_psi

    @property
    def n_beta(self) -> int:
        return self.col_delta - self.col_beta


def layout(problem: Problem, g_free, psi_free, pan_errors: bool, active_mask) -> Layout:
    """The layout freeing the globals where g_free, psi_s where psi_free (masks, or
    one bool for all), the delta_k if pan_errors, the bearings of the edges the used
    observations (active_mask) see."""
    g_free = np.broadcast_to(np.asarray(g_free, dtype=bool), (len(problem.names),)).copy()
    psi_free = np.broadcast_to(np.asarray(psi_free, dtype=bool), (problem.n_stripes,)).copy()
    pan_errors = bool(pan_errors)
    if pan_errors and not problem.has_pan_errors:
        raise ValueError("pan errors requested, but the problem has no sigma for them")
    active_mask = np.asarray(active_mask, dtype=bool).copy()
    active = np.flatnonzero(active_mask)
    edge_used = np.bincount(problem.obs_edge[active], minlength=problem.n_edges) > 0
    ng, npsi, nb = int(g_free.sum()), int(psi_free.sum()), int(edge_used.sum())
    n_board = npsi + (1 if npsi else 0)  # the common yaw with any psi_s
    col_psi, col_beta = ng, ng + n_board
    col_delta = col_beta + nb
    psi_column = np.full(problem.n_stripes, -1)
    psi_column[psi_free] = col_psi + 1 + np.arange(npsi)
    beta_column = np.full(problem.n_edges, -1)
    beta_column[edge_used] = col_beta + np.arange(nb)
    # bearings are contiguous per stripe (edges sorted by stripe, then edge)
    counts = np.bincount(problem.edge_stripe[edge_used], minlength=problem.n_stripes)
    ends = np.cumsum(counts)
    blocks = tuple((int(e - c), int(e)) for c, e in zip(counts, ends, strict=True) if c)
    n_shapes = sum(bool(g_free[problem.global_index[n]]) for n in problem.shape_names)
    n_prior = n_board + n_shapes + (problem.n_captures if pan_errors else 0)
    obs_stripe = problem.obs_stripe[active]
    return Layout(
        g_free=g_free,
        free_names=tuple(str(n) for n in np.asarray(problem.names)[g_free]),
        psi_free=psi_free,
        pan_errors=pan_errors,
        active_mask=active_mask,
        active=active,
        edge_used=edge_used,
        col_psi=col_psi,
        col_beta=col_beta,
        col_delta=col_delta,
        n_unknowns=col_delta + (problem.n_captures if pan_errors else 0),
        psi_column=psi_column,
        beta_column=beta_column,
        beta_blocks=blocks,
        obs=select(problem, active),
        stripe_order=np.argsort(obs_stripe, kind="stable"),
        stripe_bounds=np.searchsorted(np.sort(obs_stripe), np.arange(problem.n_stripes + 1)),
        n_residuals=active.size + n_prior,
    )


def jacobian_structure(problem: Problem, lay: Layout):
    """CSR structure of the data rows of the Jacobian of lay (`residuals.jacobian`, for
    scipy's trf): (mask of their nonzero column slots, indptr, indices)."""
    a = lay.active
    ng = lay.col_psi
    columns = [np.broadcast_to(np.arange(ng), (a.size, ng))]
    columns += [lay.psi_column[problem.obs_stripe[a]][:, None]]
    columns += [lay.beta_column[problem.obs_edge[a]][:, None]]
    if lay.pan_errors:
        columns.append((lay.col_delta + problem.obs_capture[a])[:, None])
    columns = np.concatenate(columns, axis=1)
    nonzero = columns >= 0
    indptr = np.concatenate([[0], np.cumsum(nonzero.sum(axis=1))])
    mask = nonzero.ravel()
    return mask, indptr, columns.ravel()[mask].astype(np.int32)


def pack(lay: Layout, state: FitState) -> np.ndarray:
    """The unknowns of `state` as the vector x of layout lay."""
    yaw = [state.yaw] if lay.yaw_free else []
    parts = [state.g[lay.g_free], yaw, state.psi[lay.psi_free], state.beta[lay.edge_used]]
    if lay.pan_errors:
        parts.append(state.delta)
    return np.concatenate(parts)


def unpack(lay: Layout, x: np.ndarray, state: FitState) -> FitState:
    """`state` with the unknowns of layout lay taken from x."""
    g, psi, beta = state.g.copy(), state.psi.copy(), state.beta.copy()
    g[lay.g_free] = x[: lay.col_psi]
    yaw = float(x[lay.col_psi]) if lay.yaw_free else state.yaw
    psi[lay.psi_free] = x[lay.col_psi + lay.yaw_free : lay.col_beta]
    beta[lay.edge_used] = x[lay.col_beta : lay.col_delta]
    delta = x[lay.col_delta :].copy() if lay.pan_errors else state.delta
    return replace(state, g=g, psi=psi, beta=beta, delta=delta, yaw=yaw)
