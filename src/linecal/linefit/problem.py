"""What is fitted (`Problem`, immutable) and where the fit is (`FitState`), and the model.

    problem = Problem.from_session(obs, meta, settings)
    state = FitState(g, psi, beta, delta, sigma_u_px=1.0, psi_prior=psi)
    u_px, p_cam = project(problem, state, idx)       # (len(idx),), (len(idx), 3)
    sel = select(problem, idx)                       # the columns project reads

The model (the pan plane; see the package docstring): observation i of edge
e (stripe s, capture k) at pan reading r_i is seen at

    phi_i = (r_i - r_s) + sum_j [a_j sin(2 pi r_i / P_j) + b_j cos(...)] + delta_k
            (+ sum_n t_n P_n(r_i): the smooth error's estimated shapes, `legendre_shapes`)
    rho = D / cos(beta_e - psi_s)
    p_cam = (rho sin(beta_e - phi_i) - c_x, 0, rho cos(beta_e - phi_i) - c_z)
    u_i = mrcal.project(p_cam, lensmodel, intrinsics)[0]

On a pan_over_tilt head (session.yaml `turntable.head`, revision 3) the camera raised
by tau_i = (the tilt reading of its capture) + tilt_offset and rolled by `roll` sweeps
a cone: with x_h, z_h as above, p_cam = (x_h / cos(roll) - c_x, 0, z_h / cos(tau_i) -
x_h tan(roll) tan(tau_i) - c_z) (`linecal.head`, docs/method.md "The head").
"""

from __future__ import annotations

import math
from collections.abc import Mapping
from dataclasses import dataclass, fields

import mrcal
import numpy as np

from linecal.errors import LinecalError
from linecal.head import Head

from .settings import LENSMODELS, FitSettings, estimates_shapes, pan_error_sigma_rad

# the global of a pan_over_tilt head (deg): the tilt reading's zero plus the camera's
# pitch on the platform (both turn about the tilt axis: one offset of every stripe's tau)
TILT_OFFSET = "tilt_offset"
# and the camera's roll on the platform about its optical axis (deg)
ROLL = "roll"


def turntable_name(kind: str, period_deg: float) -> str:
    """Name of a turntable term (kind sin or cos) of period period_deg: tt_sin_7."""
    return f"tt_{kind}_{period_deg:g}"


def shape_name(n: int) -> str:
    """Name of the amplitude of Legendre P`n` of the smooth turntable error: tt_legendre_2."""
    return f"tt_legendre_{n}"


def legendre_shapes(reading_deg: np.ndarray, shapes: int) -> list[np.ndarray]:
    """Legendre P1..P`shapes` of the pan reading over its span (1 at its ends; one value
    per reading): the smooth turntable error's shapes (`observability.systematic_shapes_deg`
    scales them by accuracy_deg); none for an empty span."""
    r = reading_deg
    half = 0.5 * float(np.ptp(r))
    if half <= 0 or shapes <= 0:
        return []
    t = (r - 0.5 * (r.max() + r.min())) / half
    return [np.polynomial.legendre.legval(t, [0.0] * n + [1.0]) for n in range(1, shapes + 1)]


def freeze_arrays(obj) -> None:
    """Lock every numpy array field of a dataclass against writing."""
    for f in fields(obj):
        value = getattr(obj, f.name)
        if isinstance(value, np.ndarray):
            value.flags.writeable = False


@dataclass(frozen=True, eq=False)
class Problem:
    """The observations of a session, their indexing and what is known up front. Immutable.

    Indices: s (stripe index, 0..n_stripes-1, sorted ids), e (edge index: one
    physical edge, a (stripe, edge) pair, sorted), k (capture index: one
    observations.vnl row, sorted). Globals g (`names` order): fx, u0 (px),
    the lens model's distortion coefficients (1), c_z, c_x (mm; in units of D
    without board.distance_mm), the turntable terms (deg).
    """

    lensmodel: str
    n_intrinsics: int  # length of the mrcal intrinsics vector
    distortion_index: dict[str, int]  # distortion coefficient -> index in the mrcal vector
    names: tuple[str, ...]  # the global parameters
    global_index: dict[str, int]  # name -> index in g
    col_turntable: int  # index in g of the first turntable term
    periods_deg: tuple[float, ...]  # turntable error periods P_j
    u_px: np.ndarray  # (n_obs,) observed edge positions
    reading_deg: np.ndarray  # (n_obs,) pan readings r_i
    stripe_ids: np.ndarray  # (n_stripes,) stripe ids, sorted
    edge_keys: np.ndarray  # (n_edges, 2) stripe id and edge id of each edge
    capture_rows: np.ndarray  # (n_captures,) observations.vnl row of each capture
    obs_stripe: np.ndarray  # (n_obs,) stripe index s of each observation
    obs_edge: np.ndarray  # (n_obs,) edge index e
    obs_capture: np.ndarray  # (n_obs,) capture index k
    edge_stripe: np.ndarray  # (n_edges,) stripe index of each edge
    capture_stripe: np.ndarray  # (n_captures,) stripe index of each capture
    reference_pan_deg: np.ndarray  # (n_stripes,) r_s: median pan reading of the stripe
    pan_rad: np.ndarray  # (n_obs,) r_i - r_s
    turntable_basis: np.ndarray  # (n_obs, 2 n_periods + n_shapes): d phi / d(a_j, b_j, t_n)
    distance_mm: float | None  # board.distance_mm
    scale_distance: float  # D: board.distance_mm, or 1 without it (c in units of D)
    accuracy_deg: float | None  # turntable.accuracy_deg
    pixels: int  # sensor length
    sigma_psi_rad: float  # prior sigma of psi_s about FitState.psi_prior + FitState.yaw
    sigma_yaw_rad: float  # prior sigma of the common board yaw FitState.yaw about 0
    sigma_pan_rad: float | None  # prior sigma of delta_k; None: delta not modelled
    u_m_px: float = math.nan  # sensor.image_center_px (the head frame's z: its ray, `headframe`)
    # revision 3 (`linecal.head`): with a pan_over_tilt head the tilt reading of each
    # observation (rad), and the globals TILT_OFFSET and ROLL; None: the paper's plane
    tilt_rad: np.ndarray | None = None
    head: str | None = None  # turntable.head as session.yaml states it
    row_offset_px: float | None = None  # sensor.row_offset_px as stated (`along_edge`)
    # no head stated but tilts logged that differ between stripes (`head.tilt_warning`):
    # each observation's tilt reading (rad), for the bias a cone would leave (not fitted)
    unstated_tilt_rad: np.ndarray | None = None
    # mrcal_fit systematic_pan_estimate: the amplitudes of Legendre P1..P`n_shapes` of the
    # smooth turntable error (`legendre_shapes`; deg at the sweep's ends, globals
    # `shape_names` after the periodic terms, prior N(0, accuracy_deg)); 0: not estimated
    n_shapes: int = 0

    def __post_init__(self):
        freeze_arrays(self)

    @property
    def n_obs(self) -> int:
        return self.u_px.size

    @property
    def n_stripes(self) -> int:
        return self.stripe_ids.size

    @property
    def n_edges(self) -> int:
        return self.edge_keys.shape[0]

    @property
    def n_captures(self) -> int:
        return self.capture_rows.size

    @property
    def cone(self) -> bool:
        """Does the camera sweep a cone (a pan_over_tilt head, `linecal.head`)?"""
        return self.tilt_rad is not None

    @property
    def shape_names(self) -> tuple[str, ...]:
        """The globals of the smooth error's estimated amplitudes (`n_shapes`)."""
        return tuple(shape_name(n) for n in range(1, self.n_shapes + 1))

    @property
    def has_pan_errors(self) -> bool:
        """Are the per-capture pan errors delta_k modelled (`pan_error_sigma_rad`)?"""
        return self.sigma_pan_rad is not None

    @classmethod
    def from_session(cls, obs: Mapping, meta: Mapping, settings: FitSettings) -> Problem:
        """The problem of observations `obs` (columns row, stripe, edge, pan_deg, u_px)
        of the session `meta` (session.yaml contents)."""
        n_intrinsics, distortion_index = LENSMODELS[settings.lensmodel]
        stripe = np.asarray(obs["stripe"], dtype=np.int64)
        edge = np.asarray(obs["edge"], dtype=np.int64)
        row = np.asarray(obs["row"], dtype=np.int64)
        reading_deg = np.array(obs["pan_deg"], dtype=float)
        u_px = np.array(obs["u_px"], dtype=float)
        if u_px.size == 0:
            raise LinecalError(None, "no observations", "run the edge stage on a session first")
        if not (np.all(np.isfinite(u_px)) and np.all(np.isfinite(reading_deg))):
            raise LinecalError(None, "non-finite u_px or pan_deg", "drop those observations")
        stripe_ids, obs_stripe = np.unique(stripe, return_inverse=True)
        span = int(edge.max() - edge.min()) + 1
        keys, obs_edge = np.unique(
            (stripe - stripe.min()) * span + (edge - edge.min()), return_inverse=True
        )
        edge_keys = np.stack([keys // span + stripe.min(), keys % span + edge.min()], 1)
        capture_rows, obs_capture = np.unique(row, return_inverse=True)
        capture_stripe = np.zeros(capture_rows.size, dtype=np.int64)
        capture_stripe[obs_capture] = obs_stripe
        if np.any(capture_stripe[obs_capture] != obs_stripe):
            raise LinecalError(
                None,
                "a row of observations.vnl holds edges of two stripes (a capture is one stripe)",
                "rerun the edge stage on turntable.vnl and captures.png",
            )
        n_stripes = len(stripe_ids)
        reference_pan_deg = np.array(
            [np.median(reading_deg[obs_stripe == i]) for i in range(n_stripes)]
        )
        periods = tuple(float(p) for p in settings.turntable_periods_deg)
        names = ["fx", "u0", *distortion_index, "c_z", "c_x"]
        head = Head.from_meta(meta)
        tilt_rad = None
        if head.cone:  # revision 3: the tilt of each observation, its common offset
            if "tilt_deg" not in obs:
                raise LinecalError(
                    None,
                    "turntable.head is pan_over_tilt but the observations carry no tilt_deg",
                    "give the fit observations with tilt_deg (linecal.head.with_tilt)",
                )
            tilt_rad = np.radians(np.array(obs["tilt_deg"], dtype=float))
            names += [TILT_OFFSET, ROLL]
        unstated = None
        warned = head.kind is None and "tilt_deg" in obs  # `head.with_tilt`: not fitted
        if warned and settings.unstated_head == "widen":
            unstated = np.radians(np.array(obs["tilt_deg"], dtype=float))
        col_turntable = len(names)
        for p in periods:
            names += [turntable_name("sin", p), turntable_name("cos", p)]
        dist = (meta.get("board") or {}).get("distance_mm")
        acc = (meta.get("turntable") or {}).get("accuracy_deg")
        accuracy_deg = float(acc) if acc else None
        estimated = estimates_shapes(settings, meta) and accuracy_deg is not None
        shapes = legendre_shapes(reading_deg, settings.systematic_pan_shapes if estimated else 0)
        names += [shape_name(n) for n in range(1, len(shapes) + 1)]
        return cls(
            lensmodel=settings.lensmodel,
            n_intrinsics=n_intrinsics,
            distortion_index=distortion_index,
            names=tuple(names),
            global_index={n: i for i, n in enumerate(names)},
            col_turntable=col_turntable,
            periods_deg=periods,
            u_px=u_px,
            reading_deg=reading_deg,
            stripe_ids=stripe_ids,
            edge_keys=edge_keys,
            capture_rows=capture_rows,
            obs_stripe=obs_stripe,
            obs_edge=obs_edge,
            obs_capture=obs_capture,
            edge_stripe=np.searchsorted(stripe_ids, edge_keys[:, 0]),
            capture_stripe=capture_stripe,
            reference_pan_deg=reference_pan_deg,
            pan_rad=np.radians(reading_deg - reference_pan_deg[obs_stripe]),
            turntable_basis=_turntable_basis(reading_deg, periods, shapes),
            distance_mm=float(dist) if dist else None,
            scale_distance=float(dist) if dist else 1.0,
            accuracy_deg=accuracy_deg,
            pixels=int(meta["sensor"]["pixels"]),
            sigma_psi_rad=math.radians(settings.psi_stripe_sigma_deg),
            sigma_yaw_rad=math.radians(settings.psi_prior_deg),
            sigma_pan_rad=pan_error_sigma_rad(accuracy_deg, settings),
            u_m_px=float(
                meta["sensor"].get("image_center_px", (int(meta["sensor"]["pixels"]) - 1) / 2)
            ),
            **({"tilt_rad": tilt_rad} if tilt_rad is not None else {}),
            **({"head": head.kind} if head.kind else {}),
            **({"row_offset_px": head.row_offset_px} if head.row_offset_px is not None else {}),
            **({"unstated_tilt_rad": unstated} if unstated is not None else {}),
            **({"n_shapes": len(shapes)} if shapes else {}),
        )


def _turntable_basis(reading_deg: np.ndarray, periods_deg, shapes=()) -> np.ndarray:
    """(n_obs, 2 n_periods + len(shapes)): sin and cos of 2 pi r / P_j, then the smooth
    error's Legendre shapes (`legendre_shapes`), in rad per deg of amplitude."""
    n = 2 * len(periods_deg)
    basis = np.zeros((reading_deg.size, n + len(shapes)))
    for j, p in enumerate(periods_deg):
        w = 2 * np.pi * reading_deg / p
        basis[:, 2 * j] = np.radians(np.sin(w))  # amplitudes in degrees
        basis[:, 2 * j + 1] = np.radians(np.cos(w))
    for j, shape in enumerate(shapes):
        basis[:, n + j] = np.radians(shape)
    return basis


@dataclass(frozen=True, eq=False)
class FitState:
    """Where the fit is: the unknowns, and what it re-estimates between solves. Immutable
    (build a new one with `dataclasses.replace`).

    g: (n_globals,) Problem.names order; psi: (n_stripes,) board normals psi_s
    (rad, from r_s); beta: (n_edges,) bearings beta_e (rad, from r_s); delta:
    (n_captures,) per-capture pan errors delta_k (rad); sigma_u_px: the edge
    noise the data residuals are divided by; psi_prior: (n_stripes,) the
    board facing the middle of its edges (rad); yaw: the board's common yaw from
    there (rad). The board is one object: psi_s has the prior psi_prior_s + yaw
    (Problem.sigma_psi_rad, the per-stripe set-up), yaw its own (sigma_yaw_rad).
    """

    g: np.ndarray
    psi: np.ndarray
    beta: np.ndarray
    delta: np.ndarray
    sigma_u_px: float
    psi_prior: np.ndarray
    yaw: float = 0.0

    def __post_init__(self):
        freeze_arrays(self)


def intrinsics(problem: Problem, g: np.ndarray) -> np.ndarray:
    """The mrcal intrinsics vector of globals g: fx = fy, cx = u0, cy = 0, distortion."""
    intr = np.zeros(problem.n_intrinsics)
    intr[0] = intr[1] = g[problem.global_index["fx"]]
    intr[2] = g[problem.global_index["u0"]]
    for name, i in problem.distortion_index.items():
        intr[i] = g[problem.global_index[name]]
    return intr


@dataclass(frozen=True, eq=False)
class Selection:
    """The columns of a set of observations (`Problem.select`): what `project` reads.
    Its arrays are not written once it is made (`project` compares them with those of
    the projections it keeps)."""

    n: int
    edge: np.ndarray
    capture: np.ndarray
    pan_rad: np.ndarray
    basis: np.ndarray  # turntable_basis rows
    u_px: np.ndarray
    tilt_rad: np.ndarray | None = None  # Problem.tilt_rad rows (a cone), or None


def select(problem: Problem, idx: np.ndarray | None = None) -> Selection:
    """The observations idx (integer indices; None: all, without a copy)."""
    if idx is None:
        cols = (problem.obs_edge, problem.obs_capture, problem.pan_rad, problem.turntable_basis)
        return Selection(problem.n_obs, *cols, problem.u_px, problem.tilt_rad)
    return Selection(
        int(idx.size),
        problem.obs_edge[idx],
        problem.obs_capture[idx],
        problem.pan_rad[idx],
        problem.turntable_basis[idx],
        problem.u_px[idx],
        None if problem.tilt_rad is None else problem.tilt_rad[idx],
    )


def cone_terms(problem: Problem, sel: Selection, g: np.ndarray):
    """(sec tau, tan tau) of each observation of sel and (sec rho, tan rho): tau = its
    tilt reading + TILT_OFFSET, rho = ROLL. On a pan_over_tilt head the view plane of
    the camera raised by tau and rolled by rho meets a vertical edge at (x_h, z_h) at
    p = (x_h sec rho - c_x, 0, z_h sec tau - x_h tan rho tan tau - c_z) (`linecal.head`)."""
    tau = sel.tilt_rad + math.radians(float(g[problem.global_index[TILT_OFFSET]]))
    rho = math.radians(float(g[problem.global_index[ROLL]]))
    return 1.0 / np.cos(tau), np.tan(tau), 1.0 / math.cos(rho), math.tan(rho)


def project(problem: Problem, state: FitState, idx=None, jac: bool = False):
    """u (px) and p_cam (mm) of observations idx (integer indices, a `Selection`, or
    None: all).

    With jac, also du/dp_cam (n, 3), du/dintrinsics (n, n_intrinsics) and the
    pieces of the chain rule: per observation rho, sin(beta - phi), cos(beta - phi),
    x_h, z_h, and tan(beta - psi) per edge, as (rho, tan_edge, sg, cg, xh, zh).

    The points: rho = D / cos(beta_e - psi_s), phi = pan + delta_k (+ the turntable's
    periodic terms), p = (rho sin(beta_e - phi) - c_x, 0, rho cos(beta_e - phi) - c_z)
    (`_kernels.camera_points`, one pass).

    A fit projects one state several times (a step its line search accepted, then the
    step's normal equations; the solution, then its noise, outliers and information):
    the last PROJECTED_STATES projections are kept (`_Projected`) and a call on the
    same observations at the same state bit for bit returns their arrays, the
    doubles it would compute (mrcal's u is the same with and without its gradients).
    The arrays returned may be shared with another call's: never write into them.
    """
    sel = idx if isinstance(idx, Selection) else select(problem, idx)
    key = _projection_key(problem, sel, state)
    at = next((i for i, kept in enumerate(_PROJECTED) if kept.matches(key)), None)
    kept = None if at is None else _PROJECTED.pop(at)
    if kept is None or (jac and kept.grads is None):  # not kept, or not its gradients
        points = _points(problem, state, sel) if kept is None else kept.points
        result = _project(problem, points, jac)
        kept = _Projected(key, points, result[:2], result[2:] if jac else None)
    _PROJECTED.insert(0, kept)  # the most recent first
    del _PROJECTED[PROJECTED_STATES:]
    return (*kept.value, *kept.grads) if jac else kept.value


# the projections `project` keeps: the last (a step its line search took, the solution)
PROJECTED_STATES = 1


@dataclass(frozen=True, eq=False)
class _Projected:
    """One projection: its key (`_projection_key`), its points (`_points`), (u, p) and,
    when made with jac, (du/dp, du/dintrinsics, pieces)."""

    key: tuple
    points: tuple
    value: tuple
    grads: tuple | None

    def matches(self, key: tuple) -> bool:
        problem, n, columns, shape, state = self.key
        return (
            key[0] is problem
            and key[1] == n
            and key[3] == shape
            and key[4] == state
            and all(map(_same_array, key[2], columns))
        )


def _projection_key(problem: Problem, sel: Selection, state: FitState) -> tuple:
    """What `project` reads: the problem (immutable: known by identity), the
    selection's columns (each layout of one set of observations has its own copies)
    and the state's g, psi, beta and delta as bytes."""
    columns = (sel.edge, sel.capture, sel.pan_rad, sel.basis, sel.tilt_rad)
    arrays = [np.asarray(a) for a in (state.g, state.psi, state.beta, state.delta)]
    shape = tuple((a.dtype.str, a.shape) for a in arrays)
    return problem, sel.n, columns, shape, b"".join(a.tobytes() for a in arrays)


def _same_array(a, b) -> bool:
    """a and b hold the same values bit for bit (or are both None)."""
    if a is b:
        return True
    if a is None or b is None or a.dtype != b.dtype or a.shape != b.shape:
        return False
    return a.tobytes() == b.tobytes()


def clear_projections() -> None:
    """Forget the projections `project` keeps (their arrays are freed with them)."""
    _PROJECTED.clear()


_PROJECTED: list[_Projected] = []  # the most recent first


def _points(problem: Problem, state: FitState, sel: Selection):
    """(p, intrinsics, pieces, w) of `project`: the points (on the sensor row where
    sensor.row_offset_px is stated: `along_edge`, its distance s_mm along the edge's
    direction w then the last of the pieces; w None otherwise)."""
    from . import _kernels  # numba: loaded where a fit runs, not where results are read

    g = state.g
    gi = problem.global_index
    if problem.turntable_basis.shape[1]:  # the periodic terms, the estimated shapes
        phi_extra = sel.basis @ g[problem.col_turntable :]
    else:
        phi_extra = np.zeros(0)
    bp_edge = state.beta - state.psi[problem.edge_stripe]  # per edge: rho and tan once
    rho_edge = problem.scale_distance / np.cos(bp_edge)
    p = np.empty((sel.n, 3))
    rho, sg, cg, xh, zh = _kernels.camera_points(
        sel.edge,
        sel.capture,
        sel.pan_rad,
        phi_extra,
        state.delta,
        state.beta,
        rho_edge,
        float(g[gi["c_x"]]),
        float(g[gi["c_z"]]),
        p,
    )
    if problem.cone:  # the cone of a pan_over_tilt head (`cone_terms`)
        sec_t, tan_t, sec_r, tan_r = cone_terms(problem, sel, g)
        p[:, 0] = xh * sec_r - float(g[gi["c_x"]])
        p[:, 2] = zh * sec_t - xh * (tan_r * tan_t) - float(g[gi["c_z"]])
    intr = intrinsics(problem, g)
    pieces = (rho, np.tan(bp_edge), sg, cg, xh, zh)
    if not problem.row_offset_px:
        return p, intr, pieces, None
    # a stated row off the principal point (`along_edge`)
    w = edge_direction(problem, sel, g)
    s_mm = along_edge(problem, p, w, intr)
    return p + s_mm[:, None] * w, intr, (*pieces, s_mm), w


def _project(problem: Problem, points: tuple, jac: bool):
    """`project` of `_points`' points."""
    p, intr, pieces, w = points
    if w is not None and jac:
        u, du_dp, du_di = _row_gradients(problem, p, w, intr)
        return u, p, du_dp, du_di, pieces
    if not jac:
        return mrcal.project(p, problem.lensmodel, intr)[:, 0], p
    q, dq_dp, dq_di = mrcal.project(p, problem.lensmodel, intr, get_gradients=True)
    return q[:, 0], p, dq_dp[:, 0, :], dq_di[:, 0, :], pieces


ROW_ITERATIONS = 6  # Newton steps onto the row (quadratic: 1e-15 px from eta's start)


def edge_direction(problem: Problem, sel: Selection, g: np.ndarray) -> np.ndarray:
    """(n, 3): the vertical edge's direction in the camera frame of each observation of
    sel: R (0, 1, 0) of the camera raised by tau and rolled by rho on a pan_over_tilt
    head (`linecal.head.camera_rotation`; `cone_terms`), else the camera's y."""
    if not problem.cone:
        return np.broadcast_to(np.array([0.0, 1.0, 0.0]), (sel.n, 3))
    sec_t, tan_t, sec_r, tan_r = cone_terms(problem, sel, g)
    cos_t, sin_t, cos_r, sin_r = 1 / sec_t, tan_t / sec_t, 1 / sec_r, tan_r / sec_r
    return np.stack([sin_r * cos_t, np.full_like(cos_t, cos_r) * cos_t, -sin_t], axis=1)


def along_edge(problem: Problem, p0: np.ndarray, w: np.ndarray, intr: np.ndarray):
    """s (n,) mm: p0 + s w is where the edge through p0 (its crossing of the plane y = 0)
    along w meets the sensor row's rays, the points mrcal projects to v =
    sensor.row_offset_px (= v_row - cy; cy = 0 in the fit's intrinsics, fy = fx: square
    pixels). For LENSMODEL_OPENCV4 these rays are y = eta / (1 + k1 r^2 + k2 r^4), eta
    = row_offset_px / fy, r^2 = x^2 + y^2 (`linecal.head.edge_on_row`, the simulator's
    geometry); for any lens model mrcal's projection at (x, y), by Newton's method on
    v from the undistorted ray y = eta."""
    row = float(problem.row_offset_px)
    eta = row / float(intr[1])
    s_mm = eta * p0[:, 2] / (w[:, 1] - eta * w[:, 2])
    for _ in range(ROW_ITERATIONS):
        pt = p0 + s_mm[:, None] * w
        q, dq_dp, _ = mrcal.project(pt, problem.lensmodel, intr, get_gradients=True)
        s_mm = s_mm - (q[:, 1] - row) / np.einsum("ij,ij->i", dq_dp[:, 1, :], w)
    return s_mm


def _row_gradients(problem: Problem, p: np.ndarray, w: np.ndarray, intr: np.ndarray):
    """u, du/dp and du/dintrinsics of points p held on the row (v = row_offset_px) by
    sliding along w: the implicit function's gradients, du - (du.w / dv.w) dv, so that
    a change of p0 or of the intrinsics moves u as the refound crossing does."""
    q, dq_dp, dq_di = mrcal.project(p, problem.lensmodel, intr, get_gradients=True)
    du_dp, dv_dp = dq_dp[:, 0, :], dq_dp[:, 1, :]
    kappa = np.einsum("ij,ij->i", du_dp, w) / np.einsum("ij,ij->i", dv_dp, w)
    return (
        q[:, 0],
        du_dp - kappa[:, None] * dv_dp,
        dq_di[:, 0, :] - kappa[:, None] * dq_di[:, 1, :],
    )
