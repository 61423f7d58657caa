"""The paper's solver, as published (Zhou et al. 2017, Sections 2.2-2.4, 3.3).

Inputs are the edges of all stripes pooled: `u_px[i]`, the pixel position of
edge i in the reference capture, and `theta_rad[i]`, the pan angle that brings
edge i to the image centre `u_m_px`, minus the reference pan (theta_i > 0 for
u_i > u_m, the paper's sign convention).

    sol = solve_paper(u_px, theta_rad, u_m_px=717.5)     # u_px, theta_rad: (N,)
    sol.fx_px, sol.u0_px, sol.k1, sol.k2, sol.tan_theta0
    sol.intrinsics_history     # Table 2: Section 2.2 loop on the uncorrected data
    sol.joint_history          # Table 3: Section 2.4 loop, row 0 = Table 2's result
    sol.to_dict()              # plain types for YAML

The model (eqs. 5, 6, 15): u_i = u0 + fx * x_d(tan(theta_i + theta0)) and
u_m = u0 + fx * x_d(tan theta0) -- the image centre looks along theta0.

Section 2.2: fx from eq. 8 (tan theta_i * fx = u_i - u_m, which drops the
tan theta_i tan theta0 term of eq. 6); tan theta0 = argmin of eq. 11 (exact
given fx: eq. 9 is eq. 6 multiplied out) by Brent's bounded search; u0 from
eq. 5; then rounds of (fx by least squares of eq. 6, tan theta0 re-solved by
eq. 11 with that fx, u0 by eq. 5). Section 2.3: k1, k2 by eq. 16 with
x_i = tan(theta_i + theta0). Section 2.4: rounds of (k1, k2 by eq. 16;
undistort u_i and u_m with them; the Section 2.2 procedure on the corrected
coordinates).

Both loops use the paper's stop rule: the relative change of every parameter
below `rel_tol` (0.5 %) within `max_rounds` (15), or the session has failed.
That rule is loose (0.5 % of fx is 8 px at 6 mm), so once it is met linecal
keeps iterating the same rounds to their fixed point (until no edge's
predicted u moves by `settle_tol_px`), and reports those values; the first
`history_rounds` (10, as the paper printed) are on record for Tables 2-3, and
`iterations` is the round at which the paper's rule was met.

Two readings had to be chosen, measured on noise-free replicas of the
paper's lenses (Table 1 means, 250 edges; tests/test_paper_solver.py):
- Eq. 16 taken literally (k1, k2 fitted to what the current fx, u0 leave
  over) shrinks k by the near-collinearity of x^3 with x over the field: the
  Section 2.4 loop then contracts by only ~0.94 per round (6 mm), never meets
  the stop rule within 15 rounds and stops 4.4 px low in fx. The paper reports
  settling by round 4 with a large first step (its Table 3). With the affine
  columns [1, x] added to eq. 16 as nuisance unknowns (`distortion_step:
  affine`, the default) the loop behaves as the paper's does (first step
  +11.6 px in fx, settled by the rule at round 7) and has the same fixed point;
  `distortion_step: literal` keeps the literal reading.
- A relative rule never settles a coefficient near zero (k1 of the 16 mm
  lens): k1, k2 also count as settled when their change moves no edge by
  more than `k_abs_tol_px`.
"""

from __future__ import annotations

import math
from dataclasses import asdict, dataclass, field, fields, replace

import numpy as np
from scipy.optimize import minimize_scalar

from linecal.errors import LinecalError
from linecal.lensmodel import project_x, undistort

RECAPTURE = (
    "the paper's rule: an iteration that does not settle means the data are wrong; "
    "recapture the session (check the stripe alignment, the turntable angles and the edges)"
)


@dataclass(frozen=True)
class PaperSettings:
    """Settings of the paper's solver (config key `paper_solver`)."""

    rel_tol: float = 0.005  # the paper's stop rule: relative change < 0.5 %
    max_rounds: int = 15  # the paper: a loop not settled after 15 rounds has failed
    history_rounds: int = 10  # rounds on record for Tables 2-3 (the paper prints 10)
    tan_theta0_bounds: tuple[float, float] = (-0.2, 0.2)
    distortion_step: str = "affine"  # eq. 16 with affine nuisance columns, or "literal"
    k_abs_tol_px: float = 0.05  # k1, k2 also settled when their change moves no edge more
    settle_tol_px: float = 1e-6  # after the stop rule, iterate to this fixed-point change
    settle_max_rounds: int = 2000

    @classmethod
    def from_mapping(cls, values: dict | None) -> PaperSettings:
        values = dict(values or {})
        unknown = sorted(set(values) - {f.name for f in fields(cls)})
        if unknown:
            raise LinecalError(
                None,
                f"unknown paper_solver setting(s) {unknown}",
                f"use only {[f.name for f in fields(cls)]}",
            )
        if "tan_theta0_bounds" in values:
            values["tan_theta0_bounds"] = tuple(values["tan_theta0_bounds"])
        return cls(**values)

    def check(self) -> None:
        if self.distortion_step not in ("affine", "literal"):
            raise LinecalError(
                None, f"distortion_step {self.distortion_step!r}", "use 'affine' or 'literal'"
            )
        if self.settle_max_rounds < self.max_rounds:
            raise LinecalError(
                None, "settle_max_rounds < max_rounds", "give settle_max_rounds >= max_rounds"
            )


@dataclass
class IntrinsicsRow:
    """One round of the Section 2.2 loop (a row of Table 2)."""

    iteration: int
    fx_px: float
    tan_theta0: float
    u0_px: float


@dataclass
class JointRow:
    """One round of the Section 2.4 loop (a row of Table 3)."""

    iteration: int
    fx_px: float
    u0_px: float
    k1: float
    k2: float


@dataclass
class IntrinsicsLoop:
    """Result of one run of the Section 2.2 procedure."""

    fx_px: float
    tan_theta0: float
    u0_px: float
    converged: bool
    iterations: int
    history: list[IntrinsicsRow]


@dataclass
class PaperSolution:
    """Result of `solve_paper` (Sections 2.2-2.4)."""

    fx_px: float
    u0_px: float
    k1: float
    k2: float
    tan_theta0: float
    converged: bool
    iterations: int
    rounds_run: int
    message: str
    intrinsics_history: list[IntrinsicsRow]
    joint_history: list[JointRow]
    residuals_px: np.ndarray = field(repr=False)
    n_edges: int

    @property
    def rms_px(self) -> float:
        return float(np.sqrt(np.mean(self.residuals_px**2)))

    def to_dict(self, residuals: bool = False) -> dict:
        """Plain floats/ints/bools/lists, in a fixed key order, for YAML.

        The per-edge residuals are included only with `residuals=True`.
        """
        out = {
            "fx_px": float(self.fx_px),
            "u0_px": float(self.u0_px),
            "k1": float(self.k1),
            "k2": float(self.k2),
            "tan_theta0": float(self.tan_theta0),
            "converged": bool(self.converged),
            "iterations": int(self.iterations),
            "rounds_run": int(self.rounds_run),
            "message": str(self.message),
            "n_edges": int(self.n_edges),
            "rms_px": self.rms_px,
            "history": {
                "intrinsics": [_plain(asdict(r)) for r in self.intrinsics_history],
                "joint": [_plain(asdict(r)) for r in self.joint_history],
            },
        }
        if residuals:
            out["residuals_px"] = [float(r) for r in self.residuals_px]
        return out


def _plain(row: dict) -> dict:
    return {k: (int(v) if k == "iteration" else float(v)) for k, v in row.items()}


def initial_fx(u_px, theta_rad, u_m_px: float) -> float:
    """Eq. 8: fx = (a^T a)^-1 a^T b, a = tan(theta_i), b = u_i - u_m."""
    a = np.tan(np.asarray(theta_rad, dtype=float))
    b = np.asarray(u_px, dtype=float) - u_m_px
    return float(a @ b / (a @ a))


def eq11_objective(x, u_px, theta_rad, u_m_px: float, fx_px: float) -> float:
    """Eq. 11: f(x) = ||A x^2 + B x + C||^2 with the vectors of eqs. 9-10."""
    t = np.tan(np.asarray(theta_rad, dtype=float))
    r = (np.asarray(u_px, dtype=float) - u_m_px) / fx_px
    res = t * x * x + r * t * x + (t - r)
    return float(res @ res)


def solve_tan_theta0(
    u_px, theta_rad, u_m_px: float, fx_px: float, bounds=(-0.2, 0.2), xatol: float = 1e-12
) -> float:
    """tan(theta0) = argmin of eq. 11 by golden section + parabolic interpolation.

    That is Brent's bounded method (`minimize_scalar(method="bounded")`). Its
    own resolution is about sqrt(eps) * |x| (~1e-9 for |x| ~ 0.05) whatever
    `xatol` says. An optimum on (within 1e-6 of the width of) a bound is not an
    answer: raises LinecalError.
    """
    lo, hi = float(bounds[0]), float(bounds[1])
    if not lo < hi:
        raise LinecalError(
            None, f"tan_theta0 bounds {bounds} are empty", "give (low, high), low < high"
        )
    res = minimize_scalar(
        eq11_objective,
        bounds=(lo, hi),
        method="bounded",
        args=(u_px, theta_rad, u_m_px, fx_px),
        options={"xatol": xatol, "maxiter": 500},
    )
    x = float(res.x)
    if not res.success or not np.isfinite(x):
        raise LinecalError(None, f"Brent's search on eq. 11 failed: {res.message}", RECAPTURE)
    if min(x - lo, hi - x) <= 1e-6 * (hi - lo):
        raise LinecalError(
            None,
            f"the eq. 11 minimum for tan_theta0 lies on the search bound ({x:.6g} in "
            f"[{lo:g}, {hi:g}]): no interior optimum",
            "check the sign convention of theta (theta_i > 0 for u_i > u_m) and u_m; the paper "
            "needs |tan theta0| < 0.1, so widen tan_theta0_bounds only if that holds, else "
            "re-align the camera and recapture",
        )
    return x


def u0_from_eq5(u_m_px: float, fx_px: float, tan_theta0: float) -> float:
    """Eq. 5: u0 = u_m - fx tan(theta0)."""
    return float(u_m_px - fx_px * tan_theta0)


def fx_from_eq6(u_px, theta_rad, u0_px: float, tan_theta0: float) -> float:
    """Least squares of eq. 6, u_i - u0 = fx tan(theta_i + theta0), for fx."""
    x = np.tan(np.asarray(theta_rad, dtype=float) + math.atan(tan_theta0))
    return float(x @ (np.asarray(u_px, dtype=float) - u0_px) / (x @ x))


def intrinsics_round(
    u_px, theta_rad, u_m_px: float, tan_theta0: float, u0_px: float, bounds=(-0.2, 0.2)
) -> tuple[float, float, float]:
    """One later round of Section 2.2: fx (eq. 6), tan theta0 (eq. 11), u0 (eq. 5)."""
    fx = fx_from_eq6(u_px, theta_rad, u0_px, tan_theta0)
    t0 = solve_tan_theta0(u_px, theta_rad, u_m_px, fx, bounds)
    return fx, t0, u0_from_eq5(u_m_px, fx, t0)


def distortion_eq16(
    u_px, theta_rad, fx_px: float, u0_px: float, tan_theta0: float, affine: bool = True
):
    """Eq. 16: k1, k2 by linear least squares, D = [fx x^3, fx x^5], d = u - u0 - fx x.

    x_i = tan(theta_i + theta0), the "standard angle" coordinate of Section 2.3.
    With `affine` (linecal's default) D also holds the columns [1, x], whose
    coefficients (corrections to u0 and fx, discarded here: Section 2.4 re-solves
    them) keep k1, k2 from being fitted to what the current, distortion-biased
    fx and u0 leave over. Taken literally (`affine=False`) the k are shrunk by
    the near-collinearity of x^3 with x over the field, and the Section 2.4 loop
    contracts by only ~0.94 per round (measured: the 6 mm replica needs ~47 rounds,
    the paper reports 4); with the affine columns it settles in 5-7 rounds with
    the same fixed point (the truth, on noise-free data).
    """
    x = np.tan(np.asarray(theta_rad, dtype=float) + math.atan(tan_theta0))
    cols = [fx_px * x**3, fx_px * x**5]
    if affine:
        cols = [np.ones_like(x), x, *cols]
    d = np.asarray(u_px, dtype=float) - u0_px - fx_px * x
    k, *_ = np.linalg.lstsq(np.column_stack(cols), d, rcond=None)
    return float(k[-2]), float(k[-1])


def _settled(pairs, rel_tol: float) -> bool:
    """Stop rule: |new - old| / |old| < rel_tol for every (old, new); old == 0 needs new == 0."""
    for old, new in pairs:
        if old == 0.0:
            if new != 0.0:
                return False
        elif abs(new - old) / abs(old) >= rel_tol:
            return False
    return True


def _predicted_u(theta_rad, fx, t0, u0, k1=0.0, k2=0.0):
    return project_x(np.tan(theta_rad + math.atan(t0)), fx, u0, k1, k2)


def intrinsics_loop(u_px, theta_rad, u_m_px: float, settings: PaperSettings, record: bool = True):
    """The Section 2.2 procedure: round 0 (eqs. 8, 11, 5), then `intrinsics_round`s.

    Stops when the paper's rule (fx and u0 change by < rel_tol) has been met,
    the model's prediction of every u_i changes by < settle_tol_px (the loop's
    fixed point, which the paper's loose rule alone leaves up to ~1 px away at
    16 mm), and, when `record`, `history_rounds` rounds are on record. Fails
    (converged False) when the paper's rule is not met within max_rounds.
    """
    fx = initial_fx(u_px, theta_rad, u_m_px)
    if not (np.isfinite(fx) and fx > 0):
        raise LinecalError(
            None,
            f"eq. 8 gives fx = {fx:.6g} px (must be > 0)",
            "check the sign convention of theta (theta_i > 0 for u_i > u_m)",
        )
    bounds = settings.tan_theta0_bounds
    t0 = solve_tan_theta0(u_px, theta_rad, u_m_px, fx, bounds)
    u0 = u0_from_eq5(u_m_px, fx, t0)
    history = [IntrinsicsRow(0, fx, t0, u0)]
    pred = _predicted_u(theta_rad, fx, t0, u0)
    settled_at = None
    for r in range(1, settings.settle_max_rounds + 1):
        fx_new, t0_new, u0_new = intrinsics_round(u_px, theta_rad, u_m_px, t0, u0, bounds)
        if settled_at is None and _settled([(fx, fx_new), (u0, u0_new)], settings.rel_tol):
            settled_at = r
        pred_new = _predicted_u(theta_rad, fx_new, t0_new, u0_new)
        still = float(np.max(np.abs(pred_new - pred))) < settings.settle_tol_px
        fx, t0, u0, pred = fx_new, t0_new, u0_new, pred_new
        if record and r <= settings.history_rounds:
            history.append(IntrinsicsRow(r, fx, t0, u0))
        if settled_at is None and r >= settings.max_rounds:
            break
        if settled_at is not None and still and (not record or r >= settings.history_rounds):
            break
    return IntrinsicsLoop(
        fx, t0, u0, settled_at is not None, settled_at if settled_at is not None else r, history
    )


def joint_round(
    u_px,
    theta_rad,
    u_m_px: float,
    fx_px: float,
    u0_px: float,
    tan_theta0: float,
    settings: PaperSettings,
):
    """One Section 2.4 round: k1, k2 (eq. 16); undistort u_i and u_m; Section 2.2 on them.

    u' = u0 + fx * undistort((u - u0)/fx, k1, k2) with the current fx, u0.
    Correcting u_m as well keeps eq. 5 exact: after undistortion the centre
    pixel looks along theta0. Correcting u_i only is not equivalent: on the
    6 mm replica u_m itself moves by only 0.02 px, but the fixed point of the
    loop then moves by 0.29 px in u0, 0.01 px in fx, 1.6e-4 in tan theta0.

    Returns (k1, k2, IntrinsicsLoop on the corrected coordinates).
    """
    u = np.asarray(u_px, dtype=float)
    k1, k2 = distortion_eq16(
        u, theta_rad, fx_px, u0_px, tan_theta0, affine=settings.distortion_step == "affine"
    )
    try:
        uc = u0_px + fx_px * undistort((u - u0_px) / fx_px, k1, k2)
        umc = float(u0_px + fx_px * undistort((u_m_px - u0_px) / fx_px, k1, k2))
    except ValueError as e:
        raise LinecalError(
            None, f"k1 = {k1:.4g}, k2 = {k2:.4g} cannot be inverted over the edges ({e})", RECAPTURE
        ) from e
    return k1, k2, intrinsics_loop(uc, theta_rad, umc, settings, record=False)


def _check_input(u_px, theta_rad, u_m_px):
    u = np.asarray(u_px, dtype=float).ravel()
    th = np.asarray(theta_rad, dtype=float).ravel()
    fix = "pass one u_px and one theta_rad per edge, at least 4 edges spread over the field"
    if u.shape != th.shape:
        raise LinecalError(None, f"{u.size} u_px values but {th.size} theta_rad values", fix)
    if u.size < 4:
        raise LinecalError(None, f"only {u.size} edges (the solver needs at least 4)", fix)
    if not (np.all(np.isfinite(u)) and np.all(np.isfinite(th)) and np.isfinite(u_m_px)):
        raise LinecalError(None, "u_px, theta_rad or u_m_px contains NaN or infinity", fix)
    if np.max(np.abs(th)) < 1e-9:
        raise LinecalError(
            None,
            "every theta_rad is ~0: the pan angles carry no information",
            "give the pan angle minus the reference pan, in radians",
        )
    if np.max(np.abs(th)) >= math.pi / 2:
        raise LinecalError(
            None,
            f"|theta| reaches {np.max(np.abs(th)):.3g} rad (>= pi/2)",
            "give theta in radians, not degrees",
        )
    return u, th, float(u_m_px)


def solve_paper(
    u_px, theta_rad, u_m_px: float, settings: PaperSettings | None = None, **overrides
) -> PaperSolution:
    """Sections 2.2-2.4: fx, u0, k1, k2 and tan(theta0) from pooled edges.

    Row 0 of the joint history is the Section 2.2 result with k1 = k2 = 0;
    each later row is one `joint_round` (the whole Section 2.2 procedure,
    from eq. 8, on the corrected coordinates). The paper's stop rule covers fx,
    u0, k1, k2; a distortion coefficient also counts as settled when its change
    moves no edge by more than `k_abs_tol_px` (a relative rule can never settle
    a coefficient near zero, e.g. k1 of the 16 mm lens). After the rule is met
    the rounds go on to the fixed point (`settle_tol_px`), recording
    `history_rounds`. Raises LinecalError on bad input or a Brent optimum on a
    bound. Keyword overrides (rel_tol=..., max_rounds=...) amend `settings`.
    """
    st = replace(settings or PaperSettings(), **overrides)
    st.check()
    u, th, u_m = _check_input(u_px, theta_rad, u_m_px)
    base = intrinsics_loop(u, th, u_m, st)
    fx, t0, u0, k1, k2 = base.fx_px, base.tan_theta0, base.u0_px, 0.0, 0.0
    joint = [JointRow(0, fx, u0, k1, k2)]
    inner_ok = base.converged
    x = np.tan(th + math.atan(t0))
    x3, x5 = np.abs(x) ** 3, np.abs(x) ** 5
    pred = _predicted_u(th, fx, t0, u0)
    settled_at = None
    for r in range(1, st.settle_max_rounds + 1):
        k1n, k2n, sub = joint_round(u, th, u_m, fx, u0, t0, st)
        inner_ok = inner_ok and sub.converged
        k_moves_px = float(np.max(sub.fx_px * (abs(k1n - k1) * x3 + abs(k2n - k2) * x5)))
        k_ok = k_moves_px < st.k_abs_tol_px or _settled([(k1, k1n), (k2, k2n)], st.rel_tol)
        if settled_at is None and k_ok and _settled([(fx, sub.fx_px), (u0, sub.u0_px)], st.rel_tol):
            settled_at = r
        fx, t0, u0, k1, k2 = sub.fx_px, sub.tan_theta0, sub.u0_px, k1n, k2n
        pred_new = _predicted_u(th, fx, t0, u0, k1, k2)
        still = float(np.max(np.abs(pred_new - pred))) < st.settle_tol_px
        pred = pred_new
        if r <= st.history_rounds:
            joint.append(JointRow(r, fx, u0, k1, k2))
        if settled_at is None and r >= st.max_rounds:
            break
        if settled_at is not None and still and r >= st.history_rounds:
            break
    rounds_run = r
    converged = settled_at is not None and inner_ok
    if converged:
        message = ""
    elif settled_at is None:
        message = (
            f"fx, u0, k1, k2 did not settle to {st.rel_tol:g} relative within {st.max_rounds} "
            f"rounds (Section 2.4); {RECAPTURE}"
        )
    else:
        message = (
            f"a Section 2.2 loop did not settle to {st.rel_tol:g} relative within "
            f"{st.max_rounds} rounds; {RECAPTURE}"
        )
    residuals = u - _predicted_u(th, fx, t0, u0, k1, k2)
    return PaperSolution(
        fx_px=fx,
        u0_px=u0,
        k1=k1,
        k2=k2,
        tan_theta0=t0,
        converged=converged,
        iterations=settled_at if settled_at is not None else rounds_run,
        rounds_run=rounds_run,
        message=message,
        intrinsics_history=base.history,
        joint_history=joint,
        residuals_px=residuals,
        n_edges=int(u.size),
    )


def applicability(fx_px: float, u0_px: float, pixels: int, step_deg: float) -> dict:
    """Section 3.3: beta = field of view / pixels must exceed the turntable step alpha.

    The field is the pinhole angle spanned from u = -0.5 to u = pixels - 0.5
    with the fitted fx, u0. The paper calls 16 mm (beta ~ alpha = 0.0129 deg)
    the limit of its rig.
    """
    fov_rad = math.atan((u0_px + 0.5) / fx_px) + math.atan((pixels - 0.5 - u0_px) / fx_px)
    beta = math.degrees(fov_rad) / pixels
    return {"alpha_deg": float(step_deg), "beta_deg": float(beta), "ok": bool(beta > step_deg)}


def paper_uncertainty(u_px, theta_rad, u_m_px: float, sol: PaperSolution) -> dict:
    """1-sigma of fx, u0, k1, k2 of a paper solution, linearised, from its own residuals.

    The paper reports no uncertainty. This is the covariance of the least-squares
    fit of its model (eq. 15 with x = tan(theta_i + theta0), theta0 tied to u_m by
    eq. 5) at the solution, sigma_u^2 (J^T J)^-1 with sigma_u^2 = sum r^2 / (n - 4)
    from the residuals: pan errors show up as residual scatter. It treats the edges
    as independent, so errors common to a capture or a stripe are not in it.
    """
    u = np.asarray(u_px, dtype=float)
    th = np.asarray(theta_rad, dtype=float)
    p0 = np.array([sol.fx_px, sol.u0_px, sol.k1, sol.k2])

    def model(p):
        t0 = float(undistort((u_m_px - p[1]) / p[0], p[2], p[3]))
        return project_x(np.tan(th + math.atan(t0)), *p)

    steps = np.array([1e-3, 1e-3, 1e-6, 1e-6])
    J = np.column_stack(
        [
            (model(p0 + h * e) - model(p0 - h * e)) / (2 * h)
            for h, e in zip(steps, np.eye(4), strict=True)
        ]
    )
    r = u - model(p0)
    dof = max(u.size - 4, 1)
    sigma_u = float(np.sqrt(r @ r / dof))
    cov = sigma_u**2 * np.linalg.inv(J.T @ J)
    sd = np.sqrt(np.diag(cov))
    return {
        "fx_sigma_px": float(sd[0]),
        "u0_sigma_px": float(sd[1]),
        "k1_sigma": float(sd[2]),
        "k2_sigma": float(sd[3]),
        "noise_px": sigma_u,
        "covariance": cov.tolist(),
    }


def displacement_px(u_px, fx_px: float, u0_px: float, k1: float, k2: float):
    """Distortion displacement at pixel u: u - (u0 + fx x), x the undistorted coordinate."""
    x = undistort((np.asarray(u_px, dtype=float) - u0_px) / fx_px, k1, k2)
    return np.asarray(u_px, dtype=float) - (u0_px + fx_px * x)
