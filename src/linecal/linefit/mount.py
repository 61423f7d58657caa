"""The joint fit of a mount: one set of intrinsics and one projection-centre offset for
the sessions of one mounting of the camera, taken at several board distances (issue 12).

    fit = fit_mount([(obs, meta), ...], FitSettings())     # MountFit
    fit.fx_px, fit.sigmas["fx"], fit.values["c_z"]         # c in mm, the head frame
    fit.to_dict()                                          # the per-mount mrcal block
    crb = cramer_rao_bound_mount([(obs, meta, truth), ...], edge_noise_px, fit.free_names)

Why: the offset c of the projection centre from the pan axis enters a session's
data as about fx c_z / D (the focal length seen at distance D); from one distance
fx and c_z trade, from two they separate.

Model: each session as the session fit models it (`problem`: its board normals
psi_s and common yaw, its bearings beta_e, its pan errors delta_k, its turntable
terms), with the shared globals g_s = (fx, u0, distortion, c_z, c_x) one value
for the whole mount. The cost is

    chi^2 / 2 = sum_i [|r_i(g_s, l_i, k_i)|^2 + (k_i - 1)^2 / sigma_k_i^2] / 2
              + sum_{c in c_x, c_z} (c - c_prior)^2 / (2 sigma_c^2)

with r_i session i's weighted residuals (`residuals`), l_i its local unknowns,
k_i its distance scale (below), and the last term the hand-measured
`mount.axis_offset_mm` prior where stated.

Normal equations: each session's arrow (`normal`: pan errors, then bearings
eliminated stripe by stripe) reduces to its Schur complement over a_i = [globals |
board], mapped to the mount's unknowns by T_i (g_c = k_i c: T^T S T); a_i splits
into the shared columns and the session's own (k_i, turntable terms,
yaw, psi_s), which are eliminated per session: one more level of the arrow,
S = sum_i (S_ss - S_sl S_ll^-1 S_ls) + P over the shared globals alone.

Procedure: every session fitted alone (`fit_observations`: its outliers, its
psi_s decision, its sigma_u); the joint start is the information-weighted mean of
their shared globals (each session's marginal information); each session's own
unknowns re-fitted at that start; Gauss-Newton on the joint problem (damped
where no step length lowers the cost), sigma_u of each session re-estimated
from its residuals (`noise_estimate`) and the joint problem solved again until
they settle. The covariance of g_s is S^-1 at the solution: its sigmas carry the
residual noise through sigma_u, as the session fit's do. The stated sigmas add, as the
session fit's do, the allowance turntable.accuracy_deg takes for a smooth error over
each session's sweep (`joint_systematic_responses`: each session's Legendre shapes on
their own, the sessions' errors independent) and an unstated row offset's share.

psi_s: as each session's fit decided (`observable_psi`: free where that
session's offset alone is significant), and free on every stripe matched to
board.layout_mm (below). Where only the joint data make c
significant psi_s stays held: freeing it there needs the session fit's global
search over the board yaw (`search`), not done here (without it, at 35 mm, the
common yaw wandered and fx's sigma rose above the bound: docs/benchmarks/history.md).

Held: fx, u0, k1 never; the other distortion terms where every session's fit
held them; c_z and c_x as the settings say, or (auto, no prior) where the joint
data fix them worse than their plausible ranges (range_offset_rel of the
nearest distance, range_offset_x_mm). Outliers stay as each session's fit
decided them.

Distances: the data fix c / D_i, not c. Session i keeps its board.distance_mm
as the scale of its geometry (as the session fit does) and sees the offset
k_i c, k_i = D_stated_i / D_i its distance scale, a local unknown with the prior
1 +- mount_distance_sigma_mm / D_stated_i (the stated distance as a prior, not a
constant). Held at 1, a 10 mm error at 1 m biased fx by 13 sigma at 16 mm.
Where the session states board.layout_mm (`board`), its edges are matched to the
printed positions (at its own fit, or at the board's common yaw that matches more
stripes: `start_layout_match`) and the board's rows tie its bearings and k to them:
the segment lengths fix each D_i (to ~0.01 mm at 1 m) and leave a stripe three
unknowns (shift, psi_s, k) instead of one bearing per edge; psi_s is then free on
every matched stripe (the layout fixes the board's normal). k is a column of the
session's reduced system, eliminated with its other own unknowns. Without the
layout the mount's fx sigma carries the distance prior's share (16 mm, 1 + 2 m:
0.14 / 0.17 / 0.18 px at 0.015 / 0.03 / 0.06 px of edge noise).
"""

from __future__ import annotations

import math
from collections.abc import Mapping, Sequence
from dataclasses import dataclass, field, replace

import numpy as np
import scipy.linalg

from linecal import fileio, headframe
from linecal.errors import LinecalError
from linecal.head import as_pan_over_tilt

from .board import BoardLayout, board_cost, board_residuals_mm, match_layout, with_board
from .bound import truth_state, with_systematic_shapes
from .fit import ROW_OFFSET_SIGMA_PX, fit_observations, pan_sigma_of, two_sided_responses
from .layout import Layout, layout, pack, unpack
from .noise import active_observations, noise_estimate
from .normal import NormalEquations, inv_spd, normal_equations
from .observability import allowance_shapes_deg, observable_psi
from .problem import ROLL, TILT_OFFSET, FitState, Problem, intrinsics, project
from .residuals import residuals
from .result import FittedIntrinsics, LineFit, intrinsics_block, offset_covariance
from .settings import NEVER_HELD, FitSettings, for_session
from .solvers import levenberg_marquardt

OFFSETS = ("c_z", "c_x")
CROSSCHECK_SIGMAS = 3.0  # a session whose fx or u0 differs from the mount's by more is flagged


def is_shared(name: str) -> bool:
    """Is global `name` one value for the whole mount (intrinsics and offset), not per
    session (the turntable terms)?"""
    return not name.startswith("tt_")


def session_name(meta: Mapping) -> str:
    """A session's name in messages: session.yaml's `path` when the caller set one, else
    lens/session."""
    return str(meta.get("path") or f"{meta.get('lens', '?')}/{meta.get('session', '?')}")


def check_sessions(metas: Sequence[Mapping]) -> None:
    """Refuse sessions that cannot be one mount: they must agree on lens, sensor and the
    mount block (LinecalError naming the first session that differs)."""
    if not metas:
        raise LinecalError(None, "a mount with no sessions", "give the mount its sessions")
    first = metas[0]
    for meta in metas[1:]:
        for key in ("lens", "sensor", "mount"):
            if meta.get(key) != first.get(key):
                raise LinecalError(
                    session_name(meta),
                    f"its {key} ({meta.get(key)!r}) differs from {session_name(first)}'s "
                    f"({first.get(key)!r}): the sessions of one mount share one lens, one "
                    "sensor and one mounting",
                    "give it its own mount.id, or correct its session.yaml",
                )


@dataclass(frozen=True)
class OffsetPrior:
    """The hand-measured `mount.axis_offset_mm` prior: {c_x, c_z: (value mm, sigma mm)}."""

    terms: dict

    @classmethod
    def from_meta(cls, meta: Mapping) -> OffsetPrior:
        m = meta.get("mount") or {}
        if m.get("axis_offset_mm") is None:
            return cls({})
        x, z = (float(v) for v in m["axis_offset_mm"])
        s = np.broadcast_to(np.asarray(m["axis_offset_sigma_mm"], dtype=float), (2,))
        return cls({"c_x": (x, float(s[0])), "c_z": (z, float(s[1]))})

    def in_camera_frame(self, a: float) -> OffsetPrior:
        """The prior (stated in the head frame) in the fit's camera frame, turned by
        a (`headframe`); its sigmas turned as a diagonal covariance (exact when one
        sigma is given for both)."""
        if not self.terms:
            return self
        (x, sx), (z, sz) = self.terms["c_x"], self.terms["c_z"]
        cx, cz = headframe.head_to_camera(x, z, a)
        c, s = math.cos(a), math.sin(a)
        return OffsetPrior(
            {
                "c_x": (cx, math.sqrt((c * sx) ** 2 + (s * sz) ** 2)),
                "c_z": (cz, math.sqrt((s * sx) ** 2 + (c * sz) ** 2)),
            }
        )

    def normal(self, names: Sequence[str], g_s: np.ndarray):
        """(H, g, cost) of the prior over the shared globals `names` at g_s."""
        n = len(names)
        H, g, cost = np.zeros((n, n)), np.zeros(n), 0.0
        for j, name in enumerate(names):
            if name in self.terms:
                value, sigma = self.terms[name]
                r = (g_s[j] - value) / sigma
                H[j, j], g[j], cost = 1 / sigma**2, r / sigma, cost + 0.5 * r * r
        return H, g, cost


@dataclass(frozen=True, eq=False)
class MountSession:
    """One session of the joint problem: its problem, layout (shared globals and its own
    turntable terms free), state, and distance scale k = D_stated / D (the session's
    offset is k c in its own frame; prior 1 +- sigma_scale; None where no offset is
    free)."""

    name: str
    problem: Problem
    layout: Layout
    state: FitState
    scale: float = 1.0
    sigma_scale: float | None = None
    board: BoardLayout | None = None  # board.layout_mm matched: k is then a column of a
    layout_match: BoardLayout | None = None  # the attempt, matched or not (for its reasons)

    @property
    def has_scale(self) -> bool:
        """Is k an unknown (a free offset sees it, or the board's layout fixes it)?"""
        return self.sigma_scale is not None or self.board is not None

    @property
    def n_a(self) -> int:
        """Columns of a: [free globals | board], and k last with the board's layout."""
        return self.layout.col_beta + (self.board is not None)

    def normal(self) -> NormalEquations:
        """The session's normal equations at its state, with the board's rows."""
        ne = normal_equations(self.problem, self.layout, self.state)
        if self.board is None:
            return ne
        return with_board(ne, self.problem, self.layout, self.state, self.board, self.scale)

    def shared_columns(self, shared: Sequence[str]):
        """Positions in a of the shared globals and of the rest (k last where in a)."""
        names = list(self.layout.free_names)
        si = np.array([names.index(n) for n in shared], dtype=int)
        li = np.setdiff1d(np.arange(self.n_a), si)
        return si, li

    def shared_values(self, shared: Sequence[str]) -> np.ndarray:
        """The shared globals (the offset in the mount's frame: c = g_c / k)."""
        gi = self.problem.global_index
        k = self.scale
        return np.array([self.state.g[gi[n]] / (k if n in OFFSETS else 1.0) for n in shared])

    def transform(self, shared: Sequence[str]) -> np.ndarray | None:
        """T with a = T [a with c as the mount's | k] to first order (g_c = k c): the
        session's reduced system over the mount's unknowns is T^T S T (with the board's
        layout k is already a's last column). None where no offset sees k."""
        if self.sigma_scale is None:
            return None
        n_a = self.layout.col_beta
        T = np.eye(self.n_a) if self.board is not None else np.eye(n_a, n_a + 1)
        c = self.shared_values(shared)
        for j, n in enumerate(shared):
            if n in OFFSETS:
                T[j, j] = self.scale
                T[j, -1] = c[j]
        return T

    def own_cost(self) -> float:
        """chi^2 / 2 of k's prior and of the board's rows."""
        cost = 0.0
        if self.sigma_scale is not None:
            cost += 0.5 * ((self.scale - 1) / self.sigma_scale) ** 2
        if self.board is not None:
            cost += board_cost(self.problem, self.board, self.state, self.scale)
        return cost


@dataclass(frozen=True, eq=False)
class SessionPart:
    """A session's share of the joint system: its Factor, the positions of the shared
    (si) and own (li) unknowns, its own block's Cholesky factor, Y = A_ll^-1 A_ls and
    y = A_ll^-1 r_l, the Factor's partial solutions (ys, b_d), T (or None)."""

    factor: object
    si: np.ndarray
    li: np.ndarray
    chol: object
    Y: np.ndarray | None
    y: np.ndarray | None
    ys: list
    b_d: np.ndarray | None
    T: np.ndarray | None
    k_column: int | None  # where k sits in the session's x (the board's layout), else None
    has_scale: bool


@dataclass(frozen=True, eq=False)
class JointSystem:
    """The joint normal equations reduced to the shared globals (module docstring): S,
    its right-hand side, and what the back-substitution into each session needs."""

    S: np.ndarray
    rhs: np.ndarray
    parts: tuple
    gradient_dot: tuple  # per session: its gradient (layout order), diagonal, g of k's prior

    def step(self, lam: float, prior_g: np.ndarray):
        """(the shared step, per session (dx_i in its layout order, dk_i or 0), the
        predicted cost decrease)."""
        x_s = scipy.linalg.solve(self.S, self.rhs, assume_a="pos")
        steps, predicted = [], -0.5 * (prior_g @ -x_s)
        for p, (grad, diag, g_k) in zip(self.parts, self.gradient_dot, strict=True):
            x_m = np.zeros(p.si.size + p.li.size)  # the mount's unknowns of the session
            x_m[p.si] = x_s
            if p.li.size:
                x_m[p.li] = p.y - p.Y @ x_s
            x_a = x_m if p.T is None else p.T @ x_m
            dk = -x_m[-1] if p.has_scale else 0.0
            dx = -p.factor.back_substitute(x_a, p.ys, p.b_d)
            predicted += -0.5 * (grad @ dx) + 0.5 * lam * (diag @ (dx * dx)) - 0.5 * g_k * dk
            steps.append((dx if p.k_column is None else np.delete(dx, p.k_column), dk))
        return -x_s, steps, float(predicted)


def joint_system(
    sessions: Sequence[MountSession],
    normals: Sequence[NormalEquations],
    shared: Sequence[str],
    prior_H: np.ndarray,
    prior_g: np.ndarray,
    lam: float = 0.0,
) -> JointSystem:
    """The joint system damped by lam (each session's Marquardt damping, `Factor`):
    every session's reduced system, its own columns eliminated, summed over the shared
    globals with the prior. LinAlgError where it is singular."""
    S, rhs = prior_H.copy(), prior_g.copy()
    parts, grads = [], []
    for ms, ne in zip(sessions, normals, strict=True):
        factor = ne.factor(lam)
        b_d = ne.g_d
        r, ys = factor.reduce(ne.g_a, ne.g_b, b_d)
        A = factor.schur
        if A.shape[0] > ms.n_a:  # nuisance columns after a (`joint_information`'s shapes)
            A, r = _marginalised(A, r, ms.n_a)
        si, li = ms.shared_columns(shared)
        T, g_k = ms.transform(shared), 0.0
        if T is not None:  # the mount's unknowns: c in its frame and the distance scale k
            A, r = T.T @ A @ T, T.T @ r
            g_k = (ms.scale - 1) / ms.sigma_scale**2
            A[-1, -1] += 1 / ms.sigma_scale**2
            r[-1] += g_k
            if ms.board is None:
                li = np.append(li, A.shape[0] - 1)
        chol = Y = y = None
        S_ss, r_s = A[np.ix_(si, si)], r[si]
        if li.size:
            chol = scipy.linalg.cho_factor(A[np.ix_(li, li)])
            Y = scipy.linalg.cho_solve(chol, A[np.ix_(li, si)])
            y = scipy.linalg.cho_solve(chol, r[li])
            S_ss = S_ss - A[np.ix_(si, li)] @ Y
            r_s = r_s - A[np.ix_(si, li)] @ y
        S += S_ss
        rhs += r_s
        k_column = ms.layout.col_beta if ms.board is not None else None
        parts.append(SessionPart(factor, si, li, chol, Y, y, ys, b_d, T, k_column, ms.has_scale))
        grad = np.concatenate([ne.g_a, ne.g_b, *([b_d] if ne.has_pan_errors else [])])
        grads.append((grad, ne.diagonal(), g_k))
    return JointSystem(S, rhs, tuple(parts), tuple(grads))


def _marginalised(A: np.ndarray, r: np.ndarray, n: int) -> tuple[np.ndarray, np.ndarray]:
    """(A, r) over the first n unknowns, the rest eliminated (their Schur complement)."""
    chol = scipy.linalg.cho_factor(A[n:, n:])
    Y = scipy.linalg.cho_solve(chol, A[n:, :n])
    return A[:n, :n] - A[:n, n:] @ Y, r[:n] - Y.T @ r[n:]


def joint_information(sessions, shared, prior: OffsetPrior, shapes: int = 0) -> np.ndarray:
    """The information (S at lam 0) of the shared globals at the sessions' states, every
    session's own unknowns and distance scale marginalised; with `shapes`, each
    session's own smooth-error amplitudes P1..P`shapes` too, each with its N(0, 1) prior
    (`bound.with_systematic_shapes`; the sessions' smooth errors independent,
    docs/session-format.md accuracy_deg). Information only: the system's
    back-substitution (`JointSystem.step`) does not apply to it where shapes are given."""
    normals = [
        with_systematic_shapes(m.problem, m.layout, m.normal(), shapes) if shapes else m.normal()
        for m in sessions
    ]
    H, g, _ = prior.normal(shared, sessions[0].shared_values(shared))
    return joint_system(sessions, normals, shared, H, g).S


def scale_sigmas(sessions, shared, prior: OffsetPrior) -> list[float | None]:
    """The 1-sigma of each session's distance scale k (None where it has none): from the
    inverse of the whole joint system over [shared | every k], by the Schur complement."""
    normals = [m.normal() for m in sessions]
    H, g, _ = prior.normal(shared, sessions[0].shared_values(shared))
    system = joint_system(sessions, normals, shared, H, g)
    C_ss = inv_spd(system.S)
    out = []
    for p in system.parts:
        if not p.has_scale:
            out.append(None)
            continue
        # cov of the own unknowns: A_ll^-1 + Y C_ss Y^T; k is the last of them
        e = np.zeros(p.li.size)
        e[-1] = 1.0
        v = scipy.linalg.cho_solve(p.chol, e)[-1] + p.Y[-1] @ C_ss @ p.Y[-1]
        out.append(float(math.sqrt(v)))
    return out


def joint_cost(sessions, prior: OffsetPrior, shared) -> float:
    """chi^2 / 2 of the joint problem (the module docstring's, with the k priors)."""
    cost = sum(
        0.5 * float(r @ r) + m.own_cost()
        for m, r in ((m, residuals(m.problem, m.layout, m.state)) for m in sessions)
    )
    return cost + prior.normal(shared, sessions[0].shared_values(shared))[2]


@dataclass(frozen=True, eq=False)
class JointSolved:
    sessions: tuple[MountSession, ...]
    converged: bool
    message: str


def joint_gauss_newton(
    sessions, shared, prior: OffsetPrior, max_iterations: int, tol_cost: float = 1e-4
) -> JointSolved:
    """Gauss-Newton on the joint problem with a backtracking line search, damped
    (Levenberg-Marquardt) only where no step length lowers the cost; converged when the
    predicted decrease is below tol_cost (as `solvers.levenberg_marquardt`)."""
    sessions = tuple(sessions)
    cost, lam = joint_cost(sessions, prior, shared), 0.0
    for it in range(max_iterations):
        normals = [m.normal() for m in sessions]
        pH, pg, _ = prior.normal(shared, sessions[0].shared_values(shared))
        while True:
            try:
                system = joint_system(sessions, normals, shared, pH, pg, lam)
                dx_s, steps, predicted = system.step(lam, pg)
            except np.linalg.LinAlgError:
                steps, predicted = None, 0.0
            if steps is not None and lam == 0.0 and 0 <= predicted < tol_cost:
                return JointSolved(sessions, True, f"converged in {it} iterations")
            trial, cost_new = None, math.inf
            for alpha in (1.0, 0.5, 0.25, 0.125) if steps is not None else ():
                trial = tuple(
                    _moved(m, shared, alpha * dx_s, alpha * dx, alpha * dk)
                    for m, (dx, dk) in zip(sessions, steps, strict=True)
                )
                cost_new = joint_cost(trial, prior, shared)
                if cost_new <= cost or lam > 0:
                    break
            if cost_new <= cost:
                break
            lam = max(10 * lam, 1e-6)
            if lam > 1e8:
                return JointSolved(sessions, True, f"converged (no lower cost; {it} iterations)")
        decrease = cost - cost_new
        sessions, cost = trial, cost_new
        lam = lam / 10 if lam > 1e-6 else 0.0
        if decrease < tol_cost and predicted < 10 * tol_cost:
            return JointSolved(sessions, True, f"converged in {it + 1} iterations")
    return JointSolved(sessions, False, f"not converged after {max_iterations} iterations")


def _moved(ms: MountSession, shared, dx_s, dx: np.ndarray, dk: float) -> MountSession:
    """The session moved by its step; with a distance scale, its offset is k c exactly
    (the step moved it to first order)."""
    c_s = ms.shared_values(shared) + dx_s
    state = unpack(ms.layout, pack(ms.layout, ms.state) + dx, ms.state)
    if not ms.has_scale:
        return replace(ms, state=state)
    k = ms.scale + dk
    if ms.sigma_scale is None:
        return replace(ms, state=state, scale=k)
    g = state.g.copy()
    for j, n in enumerate(shared):
        if n in OFFSETS:
            g[ms.problem.global_index[n]] = k * c_s[j]
    return replace(ms, state=replace(state, g=g), scale=k)


@dataclass
class MountFit(FittedIntrinsics):
    """Result of `fit_mount`. values and sigmas: the shared globals (px, 1, mm; None for
    a held sigma); covariance over free_names; sessions: per session its fit alone,
    the joint fit's residuals in it, and the difference in sigmas (`session_reports`)."""

    lensmodel: str
    intrinsics: np.ndarray
    names: list[str]
    values: dict[str, float]
    sigmas: dict[str, float | None]
    held: dict[str, str]
    free_names: list[str]
    covariance: np.ndarray
    noise_px: float  # pooled over the sessions
    rms_px: float
    n_observations: int
    n_used: int
    converged: bool
    message: str
    sessions: list[dict]
    psi_free: list[list[bool]]  # per session, per stripe
    prior: dict = field(default_factory=dict)  # {c_x, c_z: (mm, sigma mm)} where stated
    u_m_angle_rad: float = 0.0  # the head frame's turn from the camera frame (`headframe`)
    notes: list[str] = field(default_factory=list)
    session_fits: list[LineFit] = field(default_factory=list, repr=False)
    # on a pan_over_tilt head without sensor.row_offset_px: what an unstated row offset
    # leaves in fx, u0 (px) and the head's angles (deg), `joint_row_offset_share`
    row_offset_share: dict[str, float] = field(default_factory=dict)
    # with turntable.accuracy_deg: what a smooth turntable error leaves in fx, u0 (px) and
    # the tilt offset (deg) (`with_systematic_pan_share`) and its responses, (rows,
    # n_globals) (`joint_systematic_responses`); empty / None without accuracy_deg
    systematic_pan_share: dict[str, float] = field(default_factory=dict)
    systematic_pan_responses: np.ndarray | None = field(default=None, repr=False)
    # tilts logged, no head stated: |fx|, |u0| bias (px) a pan_over_tilt head would leave
    # and that head's joint fx, u0 (`with_unstated_head_mount`); empty otherwise
    unstated_head_px: dict[str, float] = field(default_factory=dict)
    unstated_head_cone_px: dict[str, float] = field(default_factory=dict)
    # there, where that head's joint fit gave no result: why no fx, u0 sigma is stated
    unstated_head_unbounded: str = ""
    # per session, the board's common yaw at the joint solution (deg; FitState.yaw)
    board_yaw_deg: list[float] = field(default_factory=list)

    def stated_sigmas(self) -> dict[str, float | None]:
        """The sigmas with a smooth turntable error's share (`systematic_pan_share`) and
        an unstated row offset's (`row_offset_share`); the covariance alone takes the
        turntable's error as random per capture and the row at the principal point."""
        out = dict(self.sigmas)
        for share in self._shares:
            for q, extra in share.items():
                if out.get(q) is not None and extra:
                    out[q] = math.hypot(out[q], extra)
        return out

    @property
    def _shares(self) -> tuple[dict[str, float], ...]:
        """The shares of the stated sigmas beyond the covariance: the smooth turntable
        error's and the unstated row offset's."""
        return (self.systematic_pan_share, self.row_offset_share)

    @property
    def held_sigma_px(self) -> dict[str, float]:
        """{fx, u0: px}: `_shares` of the stated fx and u0 sigmas in quadrature (the
        session block's held_sigma_px)."""
        return {q: math.hypot(*(s.get(q, 0.0) for s in self._shares)) for q in ("fx", "u0")}

    def to_dict(self) -> dict:
        """The per-mount `mrcal` block (docs/session-format.md, revision 2)."""
        v, s = self.values, self.stated_sigmas()
        for q, d in self.unstated_head_px.items():  # the stated sigma covers the bias
            s[q] = math.hypot(s[q], d) if s[q] is not None else None
        if self.unstated_head_unbounded:  # no bias measured, none bounded: no sigma claimed
            s["fx"] = s["u0"] = None
        a = self.u_m_angle_rad
        head = headframe.camera_to_head(v["c_x"], v["c_z"], a)
        head_sigma = headframe.head_sigmas(offset_covariance(self.free_names, self.covariance), a)
        out = {
            **intrinsics_block(self.lensmodel, self.intrinsics, v, s),
            "fx_sigma_free_px": self.sigmas["fx"],
            "u0_sigma_free_px": self.sigmas["u0"],
            "held_sigma_px": self.held_sigma_px,
            "systematic_pan_sigma_px": {
                q: x for q, x in self.systematic_pan_share.items() if q in ("fx", "u0")
            },
            # the contract's head frame (z along u_m's line of sight, `linefit.headframe`)
            "axis_offset_mm": list(head),
            "axis_offset_sigma_mm": [
                h if s[n] is not None else None
                for h, n in zip(head_sigma, ("c_x", "c_z"), strict=True)
            ],
            "axis_offset_camera_mm": [v["c_x"], v["c_z"]],
            "axis_offset_camera_sigma_mm": [s["c_x"], s["c_z"]],
            "u_m_angle_deg": math.degrees(a),
            "axis_offset_prior_mm": {k[-1]: list(t) for k, t in self.prior.items()} or None,
            "rms_px": self.rms_px,
            "noise_px": self.noise_px,
            "n_observations": self.n_observations,
            "n_used": self.n_used,
            "n_rejected": self.n_observations - self.n_used,
            "held": dict(self.held),
            "free": list(self.free_names),
            "converged": self.converged,
            "message": self.message,
            "notes": list(self.notes),
            "sessions": self.sessions,
        }
        if self.unstated_head_px or self.unstated_head_unbounded:  # `with_unstated_head_mount`
            out["fx_sigma_joint_px"], out["u0_sigma_joint_px"] = (
                self.sigmas["fx"],
                self.sigmas["u0"],
            )
        if self.unstated_head_px:
            out["unstated_head_px"] = dict(self.unstated_head_px)
            out["unstated_head_cone_px"] = dict(self.unstated_head_cone_px)
        return fileio.to_plain(out, nan_as_none=True)


def fit_mount(
    sessions: Sequence[tuple[Mapping, Mapping]],
    settings: FitSettings | None = None,
    progress=None,
) -> MountFit:
    """The joint fit of a mount's sessions [(obs, meta), ...] (module docstring).

    obs: each session's observations.vnl columns; meta: its session.yaml (they must
    agree on lens, sensor and mount: `check_sessions`; a `path` key names the session
    in messages). Raises LinecalError where they cannot be one mount or the joint
    problem is singular."""
    settings = settings or FitSettings()
    say = progress or (lambda _line: None)
    metas = [m for _, m in sessions]
    check_sessions(metas)
    fits = []
    for obs, meta in sessions:
        say(f"{session_name(meta)}: the session alone")
        fits.append(fit_observations(obs, meta, settings))
    stated = OffsetPrior.from_meta(metas[0])  # in the head frame, as the contract says
    f0 = fits[0]
    a = headframe.u_m_angle_rad(f0.lensmodel, f0.intrinsics, f0.problem.u_m_px)
    try:
        mount = _joint(fits, metas, settings, stated.in_camera_frame(a), say)
    except np.linalg.LinAlgError as e:
        raise LinecalError(
            session_name(metas[0]),
            f"the mount's joint normal equations are singular ({e})",
            "take the sessions at distances further apart, or hold the offset "
            "(mrcal_fit: fit_axis_offset_z / fit_axis_offset_x: hold)",
        ) from None
    a = headframe.u_m_angle_rad(mount.lensmodel, mount.intrinsics, f0.problem.u_m_px)
    mount = replace(mount, prior=dict(stated.terms), u_m_angle_rad=a)
    return with_unstated_head_mount(mount, sessions, settings, say)


def with_unstated_head_mount(mount: MountFit, sessions, settings: FitSettings, say) -> MountFit:
    """The mount with the bias a pan_over_tilt head that its session.yaml files do not
    state would leave, where a session logs its tilts (its observations carry
    tilt_deg, `linecal.head.with_tilt`) and mrcal_fit unstated_head is widen: the joint
    fit again on the same edges with turntable.head: pan_over_tilt (the cone's model,
    `fit_mount`; a session that logs no tilts at tilt 0 there, the paper's plane but for
    the shared tilt offset's cos, of second order), and |the mount's fx, u0 - the
    cone's| (`unstated_head_px`, by which its stated fx and u0 sigmas are widened:
    `MountFit.to_dict`). Unchanged otherwise. Where the cone's joint fit gives no result
    the mount states no fx and u0 sigma (`unstated_head_unbounded`, a note): the
    closed-form bound of the tilts (`linecal.headbound`) does not hold for a joint fit
    that frees the offset (docs/benchmarks/accuracy.md, region head-unstated)."""
    fits = mount.session_fits
    if not fits or all(f.problem.unstated_tilt_rad is None for f in fits):
        return mount
    say("the mount again on a pan_over_tilt head (tilts are logged, no head is stated)")
    cones = [
        (
            obs if f.problem.unstated_tilt_rad is not None else _at_tilt_zero(obs),
            as_pan_over_tilt(meta),
        )
        for (obs, meta), f in zip(sessions, fits, strict=True)
    ]
    # the smooth error's amplitudes estimated or not as in the plane's fit of a session
    # whose tilts are unstated (`settings.for_session`)
    logged = [f.problem.unstated_tilt_rad is not None for f in fits]
    hypothesis = for_session(settings, sessions[logged.index(True)][1])
    try:
        cone = fit_mount(cones, hypothesis, progress=say)
    except (LinecalError, np.linalg.LinAlgError) as e:
        why = e.problem if isinstance(e, LinecalError) else str(e)
        note = (
            "no fx and u0 sigma stated: the bias of an unstated pan_over_tilt head (the "
            f"tilts logged differ between stripes) is not measured, its joint fit failed ({why})"
        )
        return replace(mount, unstated_head_unbounded=why, notes=[*mount.notes, note])
    values = {q: float(cone.values[q]) for q in ("fx", "u0")}
    bias = {q: abs(float(mount.values[q]) - values[q]) for q in values}
    note = (
        f"fx and u0 sigmas widened by {bias['fx']:.3g} px and {bias['u0']:.3g} px, the bias a "
        "pan_over_tilt head would leave (the tilts logged differ between stripes, no "
        "turntable.head stated): the mount's distance from that head's joint fit"
    )
    return replace(
        mount, unstated_head_px=bias, unstated_head_cone_px=values, notes=[*mount.notes, note]
    )


def _at_tilt_zero(obs: Mapping) -> dict:
    """obs of a session that logs no tilts (or one tilt), at tilt 0 on the cone."""
    return {**obs, "tilt_deg": np.zeros(np.size(obs["u_px"]))}


def _shared_free(problem: Problem, fits, settings: FitSettings, prior) -> list[str]:
    """The shared globals the joint fit frees before its observability check."""
    free = []
    for name in problem.names:
        if not is_shared(name):
            continue
        if name in OFFSETS:
            mode = settings.fit_axis_offset_z if name == "c_z" else settings.fit_axis_offset_x
            if mode != "hold" and (problem.distance_mm or name in prior.terms):
                free.append(name)
        elif name in NEVER_HELD or any(name in f.free_names for f in fits):
            free.append(name)
    return free


def distance_scale_sigma(problem: Problem, shared, settings: FitSettings) -> float | None:
    """The prior sigma of a session's distance scale k: mount_distance_sigma_mm over its
    stated distance; None where no offset is free (k then has no effect)."""
    if problem.distance_mm is None or not any(n in OFFSETS for n in shared):
        return None
    return settings.mount_distance_sigma_mm / problem.distance_mm


def session_layout_match(problem: Problem, state: FitState, edge_used, meta: Mapping, settings):
    """The session's board.layout_mm matched at `state` (`board.match_layout`: every
    stripe's match or the reason it has none), or None where it states no layout or the
    settings do not use it."""
    layout_mm = (meta.get("board") or {}).get("layout_mm")
    if not settings.use_board_layout or not layout_mm:
        return None
    return match_layout(problem, state, edge_used, layout_mm, settings.board_layout_sigma_mm)


LAYOUT_YAW_SIGMAS = 3.0  # the layout's yaw scan spans +- this many of the yaw prior's sigma
LAYOUT_YAW_STEP_DEG = 1.0  # its step: a match holds over a few deg of yaw (16 mm at 2 m: ~3)


def start_layout_match(
    fit: LineFit, meta: Mapping, settings
) -> tuple[BoardLayout | None, FitState]:
    """(the session's board.layout_mm matched for the joint start, the state to start
    from): the match at its own fit (`session_layout_match`) or, where that leaves
    stripes unmatched, the best over the board's common yaw y: psi_s = psi_prior_s + y,
    y on a grid of LAYOUT_YAW_STEP_DEG over +-LAYOUT_YAW_SIGMAS of the yaw prior
    (mrcal_fit psi_prior_deg) about the board facing its edges (Section 3.2's set-up),
    the most stripes matched, then the smallest mean misfit; the own fit's match and state
    unless the scan matches more stripes, else the scan's with its yaw.

    The match places each edge at D tan(beta_e - psi_s) on the board line, and a session
    alone fixes its board's yaw poorly: on the 16 mm two-distance mount with the
    contract's smooth turntable error its own fit took the 2 m board's common yaw to
    -10 deg (the truth's 0), where no stripe's spacing matched (13.5 mm RMS against a
    2.5 mm tolerance), and with a board set up at a yaw its fit stays near the prior's
    0; without the layout the joint fit kept that yaw and u0 was 3.7 px off
    (docs/benchmarks/accuracy.md, region head-mount-contract). The layout fixes the
    board's normal once it is matched (the joint fit frees psi_s on the matched
    stripes)."""
    p, used = fit.problem, fit.layout.edge_used
    own = session_layout_match(p, fit.state, used, meta, settings)
    if own is None or own.n_matched == p.n_stripes or p.distance_mm is None:
        return own, fit.state  # without board.distance_mm no yaw matches (`match_layout`)
    n = round(LAYOUT_YAW_SIGMAS * math.degrees(p.sigma_yaw_rad) / LAYOUT_YAW_STEP_DEG)
    best, start, key = own, fit.state, (own.n_matched, 0.0)
    for y in sorted(LAYOUT_YAW_STEP_DEG * np.arange(-n, n + 1), key=abs):  # ties: nearest 0
        yaw = math.radians(y)
        state = replace(fit.state, psi=fit.state.psi_prior + yaw, yaw=yaw)
        match = session_layout_match(p, state, used, meta, settings)
        rms = [r["rms_mm"] for r in match.stripes if r["matched"]]
        mine = (match.n_matched, -float(np.mean(rms)) if rms else 0.0)
        if mine > key:
            best, start, key = match, state, mine
    return best, start


def session_board(problem: Problem, state: FitState, edge_used, meta: Mapping, settings):
    """`session_layout_match` where some stripe matched (the layout then enters the
    fit), else None."""
    board = session_layout_match(problem, state, edge_used, meta, settings)
    return board if board is not None and board.n_matched else None


def _sessions_at(
    fits, attempts, starts, names, shared, g_s, g_free_local, settings
) -> list[MountSession]:
    """Every session at the shared values g_s (held shared globals at 0) from its start
    state (starts: `start_layout_match`'s, else its own fit's), its layout
    freeing `shared` and (g_free_local) its own free turntable terms; with its board's
    layout matched (attempts: `session_layout_match` of each, or None; a layout enters
    where some stripe matched), k from the match and psi_s free on the matched stripes
    (the layout fixes the board's normal), else k = 1."""
    out = []
    for f, attempt, start, name in zip(fits, attempts, starts, names, strict=True):
        board = attempt if attempt is not None and attempt.n_matched else None
        p = f.problem
        k = board.scale() if board is not None else 1.0
        g = start.g.copy()
        for n in p.names:
            if is_shared(n):
                g[p.global_index[n]] = 0.0
        for n, v in zip(shared, g_s, strict=True):
            g[p.global_index[n]] = v * (k if n in OFFSETS else 1.0)
        own = np.array([(n in f.free_names) and not is_shared(n) for n in p.names])
        g_free = np.isin(p.names, list(shared)) | (own if g_free_local else False)
        psi_free = f.layout.psi_free | (board.matched_stripes(p) if board is not None else False)
        lay = layout(p, g_free, psi_free, p.has_pan_errors, f.layout.active_mask)
        sigma_k = distance_scale_sigma(p, shared, settings)
        state = replace(start, g=g)
        out.append(MountSession(name, p, lay, state, k, sigma_k, board, attempt))
    return out


CENTRE_SETTLED_RAD = 1e-5  # the stripes' centre bearings moved less: settled (`recentred`)


def recentred(ms: MountSession, meta: Mapping) -> tuple[MountSession, bool]:
    """(the session with its board's stripe centres alpha_s taken at its state, whether
    one moved by more than CENTRE_SETTLED_RAD): on a pan_over_tilt head, where the rows
    place each stripe's printed centre at the stated distance (D_s = D cos(psi_s -
    alpha_s), `board`). The match is made at the session's own fit, whose bearings a
    smooth turntable error can turn by mrad (docs/benchmarks/accuracy.md, region
    head-mount-contract): alpha_s frozen there read as scale errors of the
    stripes' bearings, which the tilt offset took (docs/benchmarks/accuracy.md "The
    mount's tilt offset"). The joint fit re-centres at its solution and solves again
    until they settle. The match itself (which edge at which printed position) is
    kept: where the match at the state differs, the session as it is. Unchanged off a
    cone (one D for every stripe) or without the layout."""
    board = ms.board
    if board is None or board.centre_rad is None:
        return ms, False
    p = ms.problem
    layout_mm = meta["board"]["layout_mm"]
    again = match_layout(p, ms.state, ms.layout.edge_used, layout_mm, board.sigma_mm)
    same = len(again.groups) == len(board.groups) and all(
        np.array_equal(a, b) for a, b in zip(again.groups, board.groups, strict=True)
    )
    if not same or not np.array_equal(again.x_mm, board.x_mm, equal_nan=True):
        return ms, False
    matched = board.matched_stripes(p)
    change = np.abs(again.centre_rad - board.centre_rad)[matched]
    moved = bool(change.size) and float(change.max()) > CENTRE_SETTLED_RAD
    moved |= abs(again.yaw_rad - board.yaw_rad) > CENTRE_SETTLED_RAD
    centred = replace(board, centre_rad=again.centre_rad, yaw_rad=again.yaw_rad)
    return replace(ms, board=centred), moved


def weighted_start(fits, shared: Sequence[str]) -> np.ndarray:
    """The information-weighted mean of the sessions' shared globals: each session's
    marginal information over those of `shared` it fitted (held ones carry none)."""
    n = len(shared)
    info, rhs = np.zeros((n, n)), np.zeros(n)
    for f in fits:
        mine = [j for j, name in enumerate(shared) if name in f.free_names]
        cols = [f.free_names.index(shared[j]) for j in mine]
        I_f = inv_spd(f.covariance[np.ix_(cols, cols)])
        x = np.array([f.values[shared[j]] for j in mine])
        info[np.ix_(mine, mine)] += I_f
        rhs[mine] += I_f @ x
    fitted = np.diag(info) > 0
    out = np.zeros(n)
    out[fitted] = np.linalg.solve(info[np.ix_(fitted, fitted)], rhs[fitted])
    return out


def _joint(fits, metas, settings: FitSettings, prior: OffsetPrior, say) -> MountFit:
    names = [session_name(m) for m in metas]
    boards, starts = zip(
        *(start_layout_match(f, m, settings) for f, m in zip(fits, metas, strict=True)),
        strict=True,
    )
    p0 = fits[0].problem
    shared = _shared_free(p0, fits, settings, prior)
    g_s = weighted_start(fits, shared)
    held = {n: "held by the settings or no board.distance_mm" for n in OFFSETS if n not in shared}
    for n in p0.names:
        if is_shared(n) and n not in shared and n not in OFFSETS:
            held[n] = "held in every session's fit: the data do not fix it"
    # auto offsets the joint data do not fix within their plausible ranges are held
    sessions = _sessions_at(fits, boards, starts, names, shared, g_s, False, settings)
    info = joint_information(sessions, shared, prior)
    cov = inv_spd(info)
    near_mm = min(f.problem.scale_distance for f in fits)
    ranges = {"c_z": settings.range_offset_rel * near_mm, "c_x": settings.range_offset_x_mm}
    for n in OFFSETS:
        mode = settings.fit_axis_offset_z if n == "c_z" else settings.fit_axis_offset_x
        j = shared.index(n) if n in shared else None
        if j is not None and mode == "auto" and math.sqrt(cov[j, j]) > ranges[n]:
            held[n] = (
                f"the joint data fix it to {math.sqrt(cov[j, j]):.3g} mm, worse than its "
                f"plausible range {ranges[n]:.3g} mm"
            )
    keep = [j for j, n in enumerate(shared) if n not in held]
    shared, g_s = [shared[j] for j in keep], g_s[keep]
    say(f"joint start: fx {g_s[0]:.2f} px, u0 {g_s[1]:.2f} px; free: {', '.join(shared)}")
    # each session's own unknowns re-fitted at the joint start
    sessions = []
    for ms in _sessions_at(fits, boards, starts, names, shared, g_s, True, settings):
        own = ms.layout.g_free & ~np.isin(ms.problem.names, shared)
        lay = layout(
            ms.problem, own, ms.layout.psi_free, ms.layout.pan_errors, ms.layout.active_mask
        )
        solved = levenberg_marquardt(ms.problem, lay, ms.state, settings.max_iterations)
        sessions.append(replace(ms, state=solved.state))
    solved = None
    for _ in range(settings.max_outlier_rounds):
        solved = joint_gauss_newton(sessions, shared, prior, settings.max_iterations)
        sessions = list(solved.sessions)
        settled = True
        for i, ms in enumerate(sessions):
            sigma = noise_estimate(ms.problem, ms.layout, ms.state)
            settled &= abs(sigma / ms.state.sigma_u_px - 1) < 0.1
            ms, moved = recentred(replace(ms, state=replace(ms.state, sigma_u_px=sigma)), metas[i])
            sessions[i] = ms
            settled &= not moved
        if settled:
            break
    say(f"joint fit: {solved.message}")
    cov = inv_spd(joint_information(sessions, shared, prior))
    sigma_k = scale_sigmas(sessions, shared, prior)
    mount = _mount_fit(fits, sessions, shared, cov, sigma_k, held, prior, solved)
    mount = with_systematic_pan_share(mount, sessions, shared, prior, settings)
    try:
        return replace(mount, row_offset_share=joint_row_offset_share(sessions, shared, prior))
    except np.linalg.LinAlgError:
        return mount


def _joint_step(sessions, shared, prior: OffsetPrior) -> np.ndarray:
    """The shared globals' Gauss-Newton step (undamped) of the joint problem at the
    sessions' states."""
    normals = [m.normal() for m in sessions]
    H, g, _ = prior.normal(shared, sessions[0].shared_values(shared))
    return joint_system(sessions, normals, shared, H, g).step(0.0, g)[0]


def joint_row_offset_share(sessions, shared, prior: OffsetPrior) -> dict[str, float]:
    """{fx, u0: 1-sigma px; tilt_offset, roll: 1-sigma deg} that an unstated row offset
    leaves in the mount's shared globals on a pan_over_tilt head: `fit.row_offset_sigma`
    for the joint problem (one camera: one row in every session). Each session's edges
    are moved to where the model with the row at +-ROW_OFFSET_SIGMA_PX puts them, its
    tilt offset by the row's own elevation -atan(eta) (the view plane's, which the
    fitted offset takes: no error of it), and the joint Gauss-Newton step taken from
    there, the unperturbed step subtracted; the larger of the two. Empty off a cone,
    where sensor.row_offset_px is stated (then modelled) or the tilt offset is held."""
    p0 = sessions[0].problem
    if not p0.cone or p0.row_offset_px is not None or TILT_OFFSET not in shared:
        return {}
    base = _joint_step(sessions, shared, prior)
    out = dict.fromkeys(("fx", "u0", TILT_OFFSET, ROLL), 0.0)
    for row_px in (-ROW_OFFSET_SIGMA_PX, ROW_OFFSET_SIGMA_PX):
        moved = []
        for ms in sessions:
            p, lay, gi = ms.problem, ms.layout, ms.problem.global_index
            du = project(replace(p, row_offset_px=row_px), ms.state)[0] - project(p, ms.state)[0]
            g = ms.state.g.copy()
            g[gi[TILT_OFFSET]] -= math.degrees(math.atan(row_px / float(g[gi["fx"]])))
            p_s = replace(p, u_px=p.u_px + du)
            lay_s = layout(p_s, lay.g_free, lay.psi_free, lay.pan_errors, lay.active_mask)
            moved.append(replace(ms, problem=p_s, layout=lay_s, state=replace(ms.state, g=g)))
        d = _joint_step(moved, shared, prior) - base
        for name in out:
            if name in shared:
                out[name] = max(out[name], abs(float(d[shared.index(name)])))
    return out


def _with_pan_error(ms: MountSession, e_deg: np.ndarray) -> MountSession:
    """The session with e_deg (deg, one value per observation) added to its pan readings,
    its layout rebuilt on them."""
    p, lay = ms.problem, ms.layout
    p_s = replace(p, pan_rad=p.pan_rad + np.radians(e_deg))
    lay_s = layout(p_s, lay.g_free, lay.psi_free, lay.pan_errors, lay.active_mask)
    return replace(ms, problem=p_s, layout=lay_s)


def joint_systematic_responses(
    sessions, shared, prior: OffsetPrior, shapes: int, settings: FitSettings
) -> np.ndarray:
    """(n_sessions x shapes, n_globals of the first session's problem): the joint fit's
    response in its shared globals to each session's Legendre P1..P`shapes` of its pan
    reading over its own sweep, accuracy_deg at the sweep's ends
    (`observability.allowance_shapes_deg`: those the session does not estimate), added
    to that session's readings alone; 0 in every other global.
    `fit.systematic_pan_responses` for the joint problem.

    One row per session and shape, not one per shape for all sessions at once: the
    sessions' smooth errors are independent (docs/session-format.md, accuracy_deg).
    Each session sweeps its own span of the turntable's readings (the board placed anew
    at each distance; the simulator's sessions each at their own reference reading,
    `simulate.systematic_pan` drawing each session's amplitudes on its own), and the
    low-order shape of a gear's error over one span says nothing of its shape over
    another. Only an angle-scale error is one number for the turntable: P1 at one
    amplitude in every session, whose response in fx is smaller than the sessions' own
    P1 rows' in quadrature (they move fx in opposite directions, through c_z); the two
    models compared: docs/benchmarks/accuracy.md, region head-mount-contract.

    Linear (one joint Gauss-Newton step, the unperturbed step subtracted) where every
    session holds psi_s; where some session frees psi_s (its own fit's decision, or the
    stripes matched to board.layout_mm), the joint refit's change from the solution
    (`joint_gauss_newton`, the fit's iterations) at +1 and -1 sigma, combined as the
    session fit's (`fit.two_sided_responses`)."""
    p0 = sessions[0].problem
    n = len(p0.names)
    cols = [p0.global_index[q] for q in shared]
    refit = any(np.any(ms.layout.psi_free) for ms in sessions)
    base = sessions[0].shared_values(shared) if refit else _joint_step(sessions, shared, prior)
    rows = []
    for i, ms in enumerate(sessions):

        def change(e_deg: np.ndarray, i=i, ms=ms) -> np.ndarray:
            moved = [*sessions[:i], _with_pan_error(ms, e_deg), *sessions[i + 1 :]]
            out = np.zeros(n)
            if refit:
                solved = joint_gauss_newton(moved, shared, prior, settings.max_iterations)
                out[cols] = solved.sessions[0].shared_values(shared) - base
            else:
                out[cols] = _joint_step(moved, shared, prior) - base
            return out

        shapes_deg = allowance_shapes_deg(ms.problem, ms.layout.g_free, shapes)
        if refit:
            rows.extend(two_sided_responses(shapes_deg, change, n))
        else:
            rows.extend(change(e) for e in shapes_deg)
    return np.array(rows, dtype=float).reshape(len(rows), n)


def with_systematic_pan_share(mount: MountFit, sessions, shared, prior, settings) -> MountFit:
    """The mount with the smooth turntable error's allowance in its stated sigmas
    (`fit.with_systematic_pan_sigma` for the joint fit): the root sum of squares of
    `joint_systematic_responses` in fx, u0 (px) and, where free, the tilt offset (deg)
    in systematic_pan_share. Unchanged where the joint system is singular there."""
    try:
        responses = joint_systematic_responses(
            sessions, shared, prior, settings.systematic_pan_shapes, settings
        )
    except np.linalg.LinAlgError:
        return mount
    names = ("fx", "u0", *((TILT_OFFSET,) if TILT_OFFSET in shared else ()))
    share = pan_sigma_of(sessions[0].problem, responses, names)
    return replace(mount, systematic_pan_share=share, systematic_pan_responses=responses)


def _mount_fit(fits, sessions, shared, cov, sigma_k, held, prior, solved) -> MountFit:
    p0 = sessions[0].problem
    names = [n for n in p0.names if is_shared(n)]
    values = dict(zip(names, (float(v) for v in sessions[0].shared_values(names)), strict=True))
    g = sessions[0].state.g.copy()
    for n in OFFSETS:
        g[p0.global_index[n]] = values[n]
    sigmas = dict.fromkeys(names)
    sigmas.update({n: float(math.sqrt(cov[j, j])) for j, n in enumerate(shared)})
    n_used = sum(int(m.layout.active.size) for m in sessions)
    sq = 0.0
    reports = []
    for f, ms, s_k in zip(fits, sessions, sigma_k, strict=True):
        r = residuals(ms.problem, ms.layout, ms.state)[: ms.layout.active.size]
        r_px = r * ms.state.sigma_u_px
        sq += float(r_px @ r_px)
        reports.append(session_report(f, ms, values, sigmas, s_k))
    noise = math.sqrt(
        sum(m.state.sigma_u_px**2 * m.layout.active.size for m in sessions) / max(n_used, 1)
    )
    notes = [
        "each session's board.distance_mm a prior (mrcal_fit: mount_distance_sigma_mm), its "
        "fitted distance in sessions; outliers as each session's own fit rejected them"
    ]
    if not solved.converged:
        notes.append(solved.message)
    return MountFit(
        lensmodel=p0.lensmodel,
        intrinsics=intrinsics(p0, g),
        names=names,
        values=values,
        sigmas=sigmas,
        held=held,
        free_names=list(shared),
        covariance=cov,
        noise_px=noise,
        rms_px=math.sqrt(sq / max(n_used, 1)),
        n_observations=sum(m.problem.n_obs for m in sessions),
        n_used=n_used,
        converged=bool(solved.converged),
        message=str(solved.message),
        sessions=reports,
        psi_free=[[bool(v) for v in m.layout.psi_free] for m in sessions],
        prior=dict(prior.terms),
        notes=notes,
        session_fits=list(fits),
        board_yaw_deg=[math.degrees(m.state.yaw) for m in sessions],
    )


def board_report(ms: MountSession) -> dict | None:
    """How the session's edges matched board.layout_mm and how the joint fit meets it:
    stripes matched, the residual of the printed positions (mm RMS), each stripe's
    match, or the reason it has none (None where the session states no layout or the
    settings do not use it); `used`: whether the layout entered the joint fit (some
    stripe matched)."""
    if ms.board is None:
        if ms.layout_match is None:
            return None
        return {
            "used": False,
            "stripes_matched": 0,
            "stripes": ms.problem.n_stripes,
            "edges_matched": 0,
            "rms_mm": None,
            "sigma_mm": ms.layout_match.sigma_mm,
            "matches": [dict(m) for m in ms.layout_match.stripes],
        }
    r_mm = board_residuals_mm(ms.problem, ms.board, ms.state, ms.scale)
    return {
        "used": True,
        "stripes_matched": ms.board.n_matched,
        "stripes": ms.problem.n_stripes,
        "edges_matched": int(r_mm.size),
        "rms_mm": float(np.sqrt(np.mean(r_mm**2))) if r_mm.size else None,
        "sigma_mm": ms.board.sigma_mm,
        "matches": [dict(m) for m in ms.board.stripes],
    }


def session_report(fit: LineFit, ms: MountSession, values, sigmas, sigma_k=None) -> dict:
    """One session against its mount: its own fit's fx and u0 minus the mount's, in
    sigmas of the difference sqrt(|sigma_session^2 - sigma_mount^2|) (the mount's
    estimate includes the session's data; where the session held what the mount
    frees, e.g. c_x, named in `held_in_session`, this is only a guide), flagged beyond
    CROSSCHECK_SIGMAS, its fitted distance D_stated / k, and the joint fit's
    residuals in it."""
    r = residuals(ms.problem, ms.layout, ms.state)[: ms.layout.active.size] * ms.state.sigma_u_px
    D = ms.problem.distance_mm
    fitted = ms.has_scale and D is not None
    out = {
        "session": ms.name,
        "distance_mm": D,
        "distance_fit_mm": D / ms.scale if fitted else None,
        "distance_fit_sigma_mm": D * sigma_k / ms.scale**2 if fitted and sigma_k else None,
        "n_used": int(ms.layout.active.size),
        "noise_px": ms.state.sigma_u_px,
        "rms_px": float(np.sqrt(np.mean(r**2))) if r.size else None,
        "board_layout": board_report(ms),
    }
    for q in ("fx", "u0"):
        s_sess, s_mount = fit.sigmas[q], sigmas[q]
        diff = fit.values[q] - values[q]
        s_diff = math.sqrt(abs(s_sess**2 - s_mount**2)) if s_sess and s_mount else math.nan
        out[f"{q}_px"] = fit.values[q]
        out[f"{q}_sigma_px"] = s_sess
        out[f"{q}_minus_mount_px"] = diff
        out[f"{q}_minus_mount_sigmas"] = diff / s_diff if s_diff > 0 else math.nan
    out["c_z_mm"], out["c_z_held"] = fit.values["c_z"], "c_z" in fit.held
    out["held_in_session"] = sorted(n for n in fit.held if sigmas.get(n) is not None)
    z = [abs(out[f"{q}_minus_mount_sigmas"]) for q in ("fx", "u0")]
    out["flagged"] = bool(any(v > CROSSCHECK_SIGMAS for v in z if math.isfinite(v)))
    return out


def cramer_rao_bound_mount(
    sessions: Sequence[tuple[Mapping, Mapping, Mapping]],
    edge_noise_px: float,
    free_names=("fx", "u0", "k1", "k2", "c_z", "c_x"),
    settings: FitSettings | None = None,
    psi_free=None,
    shapes: int = 0,
) -> dict:
    """The Cramer-Rao bound of the joint model at the truth: sessions [(obs, meta,
    truth), ...], truth `benchmarks.obsim.truth_geometry` (each mapped by
    `truth_state`), iid edge noise edge_noise_px, the pan errors as the fit models
    them, the shared globals `free_names` free (the turntable terms held at the
    truth), every bearing free, psi_s as psi_free says (per session, per stripe,
    e.g. MountFit.psi_free) or, when None, where each session's offset is
    significant (`observable_psi`), each stated distance a prior as in the fit, and
    the mount's axis-offset prior where stated.

    `shapes`: each session's readings also carry the contract's smooth error, its own
    Legendre P1..P`shapes` amplitudes nuisance unknowns with their N(0, 1) prior
    (`joint_information`; as `bound.cramer_rao_bound`'s `shapes`, no accuracy_deg: none).

    Returns {name: 1-sigma} of the free globals, `covariance`, `free_names` and
    `without_shapes` ({name: 1-sigma}: the per-capture bound, the smooth error known)."""
    items, shared, prior = truth_sessions(sessions, edge_noise_px, free_names, settings, psi_free)
    known = inv_spd(joint_information(items, shared, prior))
    cov = inv_spd(joint_information(items, shared, prior, shapes)) if shapes else known
    out = {n: float(math.sqrt(cov[j, j])) for j, n in enumerate(shared)}
    without = {n: float(math.sqrt(known[j, j])) for j, n in enumerate(shared)}
    return {**out, "covariance": cov, "free_names": list(shared), "without_shapes": without}


def linear_error_mount(
    sessions: Sequence[tuple[Mapping, Mapping, Mapping]],
    edge_noise_px: float,
    free_names=("fx", "u0", "k1", "k2", "c_z", "c_x"),
    settings: FitSettings | None = None,
) -> dict:
    """{name: error} of the shared globals `free_names` one joint Gauss-Newton step from
    the truth reaches on these (noisy) observations: the joint fit's error to first
    order, in the model of `cramer_rao_bound_mount` (whose covariance it has when the
    data's noise is the model's)."""
    items, shared, prior = truth_sessions(sessions, edge_noise_px, free_names, settings)
    dx_s = _joint_step(items, shared, prior)
    return {n: float(v) for n, v in zip(shared, dx_s, strict=True)}


def truth_sessions(sessions, edge_noise_px: float, free_names, settings=None, psi_free=None):
    """(MountSessions at the truth, the shared free globals, the offset prior) of
    `cramer_rao_bound_mount`'s joint model."""
    settings = settings or FitSettings()
    check_sessions([m for _, m, _ in sessions])
    shared = None
    items = []
    for i, (obs, meta, truth) in enumerate(sessions):
        problem = Problem.from_session(obs, meta, settings)
        state = truth_state(problem, truth, edge_noise_px)
        normal_mm = np.mean(
            [truth["stripes"][int(s)]["normal_distance_mm"] for s in problem.stripe_ids]
        )
        shared = [n for n in problem.names if n in set(free_names) and is_shared(n)]
        active, _ = active_observations(
            problem, np.zeros(problem.n_obs, dtype=bool), settings.min_edge_observations
        )
        g_free = np.isin(problem.names, shared)
        if psi_free is None:
            sigmas, shapes = settings.psi_free_offset_sigmas, settings.systematic_pan_shapes
            psi = observable_psi(problem, g_free, active, state, sigmas, shapes)
        else:
            psi = np.asarray(psi_free[i], dtype=bool)
        lay = layout(problem, g_free, psi, problem.has_pan_errors, active)
        board = session_board(problem, state, lay.edge_used, meta, settings)
        if board is not None and psi_free is None:
            psi = psi | board.matched_stripes(problem)
            lay = layout(problem, g_free, psi, problem.has_pan_errors, active)
        k = problem.scale_distance / normal_mm  # truth_state's: g_c = k c
        sigma_k = distance_scale_sigma(problem, shared, settings)
        items.append(MountSession(session_name(meta), problem, lay, state, k, sigma_k, board))
    p0, s0 = items[0].problem, items[0].state
    a = headframe.u_m_angle_rad(p0.lensmodel, intrinsics(p0, s0.g), p0.u_m_px)
    prior = OffsetPrior.from_meta(sessions[0][1]).in_camera_frame(a)
    return items, shared, prior
