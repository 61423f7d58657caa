"""The board's known layout (`board.layout_mm`): each edge's printed position, and the rows
that tie a session's bearings and distance to it (issue 12).

    board = match_layout(problem, state, edge_used, layout_mm, sigma_mm)   # BoardLayout
    cost = board_cost(problem, board, state, k)                            # chi^2 / 2
    normal = with_board(normal, problem, lay, state, board, k)            # + a k column

Model: the fit places edge e of stripe s at X_se = D_s tan(beta_e - psi_s) along the
board line, D_s = D cos(psi_s - alpha_s) / cos(psi_0) the line's normal distance: D the
stated board.distance_mm (the scale of the session's geometry, `problem`), measured
from the pan axis to the stripe's centre (the layout's 0, Section 3.2's set-up puts it
on the line of sight of u_m), alpha_s the centre's bearing at the match
(`BoardLayout.centre_rad`), the board turned by psi_s - alpha_s from facing the axis,
psi_0 the mean of that turn over the matched stripes at the match (`BoardLayout.yaw_rad`:
the parallax, `problem`, takes one normal distance D for every stripe, so the board's
common turn goes into the distance scale k; with cos(psi_s - alpha_s) alone a board set
up at 25 deg put the 16 mm mount's fx 4 px off, docs/benchmarks/accuracy.md "Boards set
up at a yaw"), on a pan_over_tilt head (revision 3, `Problem.cone`), where one D for
every stripe read the stripes' own set-up yaws as scale errors of their bearings, whose
pattern over the stripes the tilt offset took. Elsewhere D_s = D, as revision 2 has it:
its sessions' results stay as they were (their stripes' slant distances D / cos(tilt)
on a tilting turntable are not in the rows either). With the distance scale k =
D_stated / D_true (D_true the board's normal distance, the centres' distance times
cos(psi_0) on a cone), a printed position X_e (mm, from board.layout_mm) is seen
at k X_e + t_s, t_s the stripe's unknown shift along the board. The rows

    r_s = P_s (D_s tan(beta_e - psi_s) - k X_e) / sigma_mm    (e: the stripe's matched edges)

with P_s = I - 1 1^T / n_s, the centring that eliminates t_s exactly (least squares
over t_s), say that the stripe's bearings are rigid up to its shift, its normal psi_s
and the session's scale: the segment lengths fix each session's distance, and the
bearings' freedom (one unknown per edge) drops to three per stripe (t_s, psi_s, k).
sigma_mm is the print's accuracy (mrcal_fit: board_layout_sigma_mm).

Matching (`match_layout`): the observed edges are numbered along the board, not by
their place in the layout; a stripe's consecutive used edges are matched to a run of
consecutive layout positions (either direction) by their spacing, with k within
`SCALE_RANGE` of the stated distance. A run whose edges miss one in the middle,
fewer than `MIN_EDGES` edges, or two runs with different spacing that fit equally
well leave that stripe unmatched (its reason in `stripes`); runs with the same
spacing differ by a shift only, which t_s absorbs.
"""

from __future__ import annotations

import math
from collections.abc import Sequence
from dataclasses import dataclass, replace

import numpy as np

from .layout import Layout
from .normal import NormalEquations
from .problem import FitState, Problem

MIN_EDGES = 3  # a stripe needs this many matched edges (two fix only its shift and scale)
SCALE_RANGE = (0.8, 1.25)  # k = D_stated / D_true accepted in a match
MATCH_TOLERANCE = 0.25  # a match's RMS misfit must stay below this share of the shortest segment


@dataclass(frozen=True, eq=False)
class BoardLayout:
    """The printed positions of a session's matched edges and how each stripe matched.

    x_mm: (n_edges,) each edge's position from board.layout_mm (NaN: not matched);
    groups: per matched stripe, its matched edges (edge indices, board order);
    stripes: per stripe a report (stripe id, matched, edges, first layout index,
    reversed, rms_mm, scale k of the match, reason where unmatched); centre_rad:
    (n_stripes,) alpha_s, the bearing of each stripe's centre (module docstring; psi_s
    at the match where unmatched), None off a cone (D_s = D); yaw_rad: psi_0, the mean of
    psi_s - alpha_s over the matched stripes (0 off a cone)."""

    x_mm: np.ndarray
    groups: tuple[np.ndarray, ...]
    sigma_mm: float
    stripes: tuple[dict, ...]
    centre_rad: np.ndarray | None = None
    yaw_rad: float = 0.0

    @property
    def n_matched(self) -> int:
        return len(self.groups)

    def matched_stripes(self, problem: Problem) -> np.ndarray:
        """(n_stripes,) bool: the stripe has matched edges."""
        out = np.zeros(problem.n_stripes, dtype=bool)
        for e in self.groups:
            out[problem.edge_stripe[e[0]]] = True
        return out

    def scale(self) -> float:
        """k from the matches (the median over the matched stripes), 1 without."""
        ks = [s["scale"] for s in self.stripes if s["matched"]]
        return float(np.median(ks)) if ks else 1.0


def match_layout(
    problem: Problem,
    state: FitState,
    edge_used: np.ndarray,
    layout_mm: Sequence[float],
    sigma_mm: float,
) -> BoardLayout:
    """Match each stripe's used edges (edge_used) at `state`'s bearings to board.layout_mm
    (module docstring). Needs board.distance_mm (problem.distance_mm): without it the
    scale k is not bounded and no stripe is matched."""
    L = np.asarray(layout_mm, dtype=float)
    centre = np.array(state.psi, dtype=float) if problem.cone else None  # module docstring
    x_mm = np.full(problem.n_edges, np.nan)
    groups, reports = [], []
    min_gap = float(np.min(np.diff(L))) if L.size > 1 else math.nan
    for s, sid in enumerate(problem.stripe_ids):
        edges = np.flatnonzero((problem.edge_stripe == s) & edge_used)
        report = {"stripe": int(sid), "matched": False, "edges": int(edges.size)}
        if problem.distance_mm is None:
            report["reason"] = "no board.distance_mm: the layout's scale is not bounded"
        elif edges.size < MIN_EDGES:
            report["reason"] = f"{edges.size} used edges, fewer than {MIN_EDGES}"
        elif edges.size > L.size:
            report["reason"] = f"{edges.size} edges, more than board.layout_mm has ({L.size})"
        else:
            x = problem.scale_distance * np.tan(state.beta[edges] - state.psi[s])
            found = _match_run(x, L, min_gap)
            report.update(found)
            if found["matched"]:
                x_mm[edges] = found.pop("x_mm")
                groups.append(edges)
                if centre is not None:  # the printed centre (X = 0) at x = t: psi + atan(t/D)
                    t = float(np.mean(x - report["scale"] * x_mm[edges]))
                    centre[s] = state.psi[s] + math.atan(t / problem.scale_distance)
        reports.append(report)
    yaw = 0.0
    if centre is not None and groups:
        matched = [int(problem.edge_stripe[e[0]]) for e in groups]
        yaw = float(np.mean(state.psi[matched] - centre[matched]))
    return BoardLayout(x_mm, tuple(groups), float(sigma_mm), tuple(reports), centre, yaw)


def _match_run(x: np.ndarray, L: np.ndarray, min_gap: float) -> dict:
    """The run of consecutive layout positions (either direction) whose spacing fits x."""
    n = x.size
    candidates = []
    for reverse in (False, True):
        Lo = -L[::-1] if reverse else L
        for j in range(L.size - n + 1):
            X = Lo[j : j + n]
            A = np.column_stack([X, np.ones(n)])
            (k, t), *_ = np.linalg.lstsq(A, x, rcond=None)
            rms = float(np.sqrt(np.mean((A @ [k, t] - x) ** 2)))
            if SCALE_RANGE[0] <= k <= SCALE_RANGE[1]:
                candidates.append((rms, j, reverse, float(k), X))
    if not candidates:
        return {"matched": False, "reason": "no run of the layout fits within the scale range"}
    candidates.sort(key=lambda c: c[0])
    rms, j, reverse, k, X = candidates[0]
    tolerance = MATCH_TOLERANCE * min_gap
    out = {"first_index": int(j), "reversed": bool(reverse), "rms_mm": rms, "scale": k}
    if rms > tolerance:
        return {
            **out,
            "matched": False,
            "reason": f"the edges' spacing misfits board.layout_mm by {rms:.3g} mm RMS at "
            f"best (an edge missing, or another board); tolerance {tolerance:.3g} mm",
        }
    centred = X - X.mean()
    for other in candidates[1:]:
        if other[0] > tolerance:
            break
        if np.max(np.abs((other[4] - other[4].mean()) - centred)) > 1e-6:
            return {
                **out,
                "matched": False,
                "reason": "two runs of board.layout_mm with different spacing fit equally well",
            }
    return {**out, "matched": True, "x_mm": X}


def _group_terms(problem: Problem, board: BoardLayout, state: FitState, k: float, e):
    """Per matched stripe: (s, d = dy/dbeta, P y, P X, P q, q = -dy/dpsi) with
    y = D_s tan(beta - psi) - k X, D_s = D cos(psi - alpha) (module docstring)."""
    s = problem.edge_stripe[e[0]]
    a = state.beta[e] - state.psi[s]
    D = problem.scale_distance
    X = board.x_mm[e]
    if board.centre_rad is None:  # one normal distance D (revision 2)
        y = D * np.tan(a) - k * X
        d = D / np.cos(a) ** 2
        return s, d, y - y.mean(), X - X.mean(), d - d.mean(), d
    yaw = float(state.psi[s] - board.centre_rad[s])
    D_0 = D / math.cos(board.yaw_rad)  # the board's common turn in k (module docstring)
    D_s = D_0 * math.cos(yaw)
    y = D_s * np.tan(a) - k * X
    d = D_s / np.cos(a) ** 2
    q = d + D_0 * math.sin(yaw) * np.tan(a)
    return s, d, y - y.mean(), X - X.mean(), q - q.mean(), q


def board_cost(problem: Problem, board: BoardLayout, state: FitState, k: float) -> float:
    """chi^2 / 2 of the board's rows (module docstring)."""
    w2 = 1.0 / board.sigma_mm**2
    return sum(
        0.5 * w2 * float(Py @ Py)
        for _, _, Py, *_ in (_group_terms(problem, board, state, k, e) for e in board.groups)
    )


def board_residuals_mm(problem: Problem, board: BoardLayout, state: FitState, k: float):
    """Per matched edge, the fitted position minus the printed one after each stripe's
    shift (mm): what the certificate and the mount's report show."""
    return np.concatenate(
        [_group_terms(problem, board, state, k, e)[2] for e in board.groups] or [np.zeros(0)]
    )


def with_board(
    normal: NormalEquations,
    problem: Problem,
    lay: Layout,
    state: FitState,
    board: BoardLayout,
    k: float,
) -> NormalEquations:
    """The normal equations plus the board's rows, over a = [free globals | board | k]:
    k, the distance scale, a new last column of a (module docstring). A stripe's
    bearings become a dense block (`StripeBlock.H_bb_dense`)."""
    na = normal.n_a
    w2 = 1.0 / board.sigma_mm**2
    H_aa = np.zeros((na + 1, na + 1))
    H_aa[:na, :na] = normal.H_aa
    g_a = np.append(normal.g_a, 0.0)
    # every stripe's block gets k's row (zero where no row of the board reaches it)
    blocks = [
        replace(blk, H_ab=np.vstack([blk.H_ab, np.zeros(blk.H_ab.shape[1])]))
        for blk in normal.blocks
    ]
    start_of = np.array([blk.beta.start for blk in blocks])
    for e in board.groups:
        s, d, Py, PX, Pq, q = _group_terms(problem, board, state, k, e)
        bi = lay.beta_column[e] - lay.col_beta
        i = int(np.searchsorted(start_of, bi[0], side="right") - 1)
        blk = blocks[i]
        local = bi - blk.beta.start
        H_ab = blk.H_ab.copy()
        H_bb = blk.H_bb.copy()
        dense = np.diag(blk.H_bb) if blk.H_bb_dense is None else blk.H_bb_dense.copy()
        g_b = blk.g_b.copy()
        dense[np.ix_(local, local)] += w2 * (np.diag(d * d) - np.outer(d, d) / d.size)
        H_bb[local] = np.diag(dense)[local]
        g_b[local] += w2 * d * Py
        H_ab[na, local] += -w2 * d * PX
        H_aa[na, na] += w2 * float(PX @ PX)
        g_a[na] += -w2 * float(PX @ Py)
        pc = lay.psi_column[s]
        if pc >= 0:
            H_ab[pc, local] += -w2 * d * Pq
            H_aa[pc, pc] += w2 * float(q @ Pq)
            H_aa[pc, na] += w2 * float(q @ PX)
            H_aa[na, pc] += w2 * float(q @ PX)
            g_a[pc] += -w2 * float(q @ Py)
        blocks[i] = replace(blk, H_ab=H_ab, H_bb=H_bb, g_b=g_b, H_bb_dense=dense)
    H_ad = None if normal.H_ad is None else np.vstack([normal.H_ad, np.zeros(normal.H_ad.shape[1])])
    return replace(
        normal,
        H_aa=H_aa,
        g_a=g_a,
        blocks=tuple(blocks),
        H_ad=H_ad,
        columns=normal.columns.padded(1),
    )
