"""The paper's model (Zhou et al. 2017, eqs. 5, 15), solved by least squares.

Inputs are the edges of all stripes pooled: `u_px[i]`, the pixel position of
edge i in the reference capture, and `theta_rad[i]`, the pan angle that brings
edge i to the image centre `u_m_px`, minus the reference pan (theta_i > 0 for
u_i > u_m, the paper's sign convention).

    sol = solve_paper(u_px, theta_rad, u_m_px=717.5)      # u_px, theta_rad: (N,)
    sol = solve_paper(u_px, theta_rad, 717.5, u_sigma_px=0.03, theta_sigma_rad=s)  # weighted
    sol.fx_px, sol.u0_px, sol.k1, sol.k2, sol.tan_theta0   # the least-squares solution
    sol.fx_sigma_px, sol.u0_sigma_px, sol.covariance       # ... and its covariance
    sol.stop_rule                # the paper's 0.5 % / 15-round rule on its own rounds
    sol.intrinsics_history       # Table 2: Section 2.2 loop on the uncorrected data
    sol.joint_history            # Table 3: Section 2.4 loop, row 0 = Table 2's result
    sol.to_dict()                # plain types for YAML

The model (eqs. 5, 15): u_i = u0 + fx x_d(tan(theta_i + theta0)), x_d(x) =
x (1 + k1 x^2 + k2 x^4), with theta0 the direction of the image centre, u_m =
u0 + fx x_d(tan theta0) (eq. 5, with eq. 15's distortion). Four unknowns: fx,
u0, k1, k2; tan theta0 follows from them.

The reported estimate is the least-squares solution of that model: residuals
u_i - [u0 + fx x_d(tan(theta_i + theta0))], Gauss-Newton with a Levenberg-
Marquardt safeguard and the analytic Jacobian (theta0 differentiated through
eq. 5), optionally weighted by each edge's variance sigma_u^2 + (du/dtheta)^2
sigma_theta^2. It starts from the paper's own procedure, which is kept and
recorded round by round for Tables 2-3:
- Section 2.2: fx from eq. 8; tan theta0 = argmin of eq. 11 (exact given fx)
  by Brent's bounded search; u0 from eq. 5; then rounds of (fx by least
  squares of eq. 6, tan theta0 by eq. 11, u0 by eq. 5), run to their fixed
  point (`settle_tol_px`) once the paper's rule is met;
- Section 2.4: rounds of (k1, k2 by eq. 16, x_i = tan(theta_i + theta0);
  undistort u_i and u_m with them; the Section 2.2 procedure on the corrected
  coordinates), `history_rounds` of them on record.
The paper's stop rule (every parameter changing by < 0.5 % within 15
rounds) is reported as `stop_rule` (met, round); it no longer decides anything.

Meaning of the contract's fields (paper: ... converged iterations):
- `converged`: the least-squares minimum was reached (a Gauss-Newton step at
  the reported values moves no edge's prediction by more than `ls_tol_px`),
  so fx, u0, k1, k2 and their covariance belong to the estimator reported.
  False, with `message`, when there are too few edges, the edges do not
  determine the four unknowns, or the iterations fail; the values are then
  NaN or the last iterate.
- `iterations`: the Gauss-Newton iterations from the end of the Section 2.4
  rounds to that minimum.

Why not the rounds' values (studied on Table 1 replicas by the repository's
benchmarks/paper_study.py; tests/test_paper_solver.py holds the bounds).
- Eq. 16 taken literally (`distortion_step: literal`, the history's default)
  is what the paper says. Its Section 2.4 loop alternates two nearly collinear
  least-squares fits (x^3 is nearly collinear with x over the field) and
  contracts slowly: the leading eigenvalue of the round map at its fixed point
  is close to 1 (`round_map_eigenvalues`). At 6 and 8 mm it does not meet the
  0.5 % rule within 15 rounds; at 16 mm the rule is met in the first rounds
  with u0 still pixels away from where the rounds lead.
- With the columns [1, x] added to eq. 16 as nuisance unknowns
  (`distortion_step: affine`) the loop contracts faster and has the same
  noise-free fixed point, but that fixed point is not the least-squares
  solution on noisy data: its u0 spreads wider than the least-squares bound,
  and a common offset delta of the crossings (all measured on the same few
  pixels around u_m) moves its u0 many times more than the least-squares u0
  (`common_offset_sensitivity`).
- The paper's Table 3 (6 mm: first step +10.6 px in fx, +10.3 px in u0, then
  settled at its print precision by round 3-4; its steps shrink by 0.10-0.27
  per round) is not reproducible from the text: neither reading's round map
  contracts that fast, and the independent review found no other reading
  that does.
Neither reading is "the paper's behaviour"; both are kept only as the record.
"""

from __future__ import annotations

import math
from dataclasses import asdict, dataclass, field, fields, replace

import numpy as np

from linecal.errors import LinecalError
from linecal.lensmodel import distort, project_x, undistort

RECAPTURE = (
    "check the stripe alignment, the turntable angles and the edges, and recapture the session "
    "if they are wrong"
)
PARAMS = ("fx_px", "u0_px", "k1", "k2")


@dataclass(frozen=True)
class PaperSettings:
    """Settings of the paper's solver (config key `paper_solver`)."""

    rel_tol: float = 0.005  # the paper's stop rule: relative change < 0.5 %
    max_rounds: int = 15  # ... within 15 rounds (reported, no longer decisive)
    history_rounds: int = 10  # rounds on record for Tables 2-3 (the paper prints 10)
    tan_theta0_bounds: tuple[float, float] = (-0.2, 0.2)
    distortion_step: str = "literal"  # eq. 16 of the history's rounds: "literal" or "affine"
    k_abs_tol_px: float = 0.05  # k1, k2 also settled when their change moves no edge more
    settle_tol_px: float = 1e-4  # Section 2.2 loops run to this fixed-point change (px)
    settle_max_rounds: int = 2000
    min_edges: int = 6  # fewer: valid but insufficient data (4 unknowns + the noise)
    ls_tol_px: float = 1e-8  # least squares reached: a step moves no prediction by more
    ls_max_iterations: int = 50
    reject_sigma: float = 5.0  # edges beyond this many robust sigmas are left out; 0: none
    reject_rounds: int = 10  # rejection and refit, until the kept edges stay the same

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
                None, f"distortion_step {self.distortion_step!r}", "use 'literal' or 'affine'"
            )
        if self.settle_max_rounds < self.max_rounds:
            raise LinecalError(
                None, "settle_max_rounds < max_rounds", "give settle_max_rounds >= max_rounds"
            )
        if self.min_edges < 5:
            raise LinecalError(
                None, f"min_edges {self.min_edges}", "give min_edges >= 5 (4 unknowns + noise)"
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
class StopRule:
    """The paper's rule on its own rounds: every parameter changes by < rel_tol within
    max_rounds (Sections 2.2 and 2.4). `round`: the Section 2.4 round where it was met."""

    met: bool
    round: int | None
    rounds_run: int
    failure: str = ""  # why the Section 2.4 rounds stopped early, if they did

    def to_dict(self) -> dict:
        return {
            "met": bool(self.met),
            "round": None if self.round is None else int(self.round),
            "rounds_run": int(self.rounds_run),
            "failure": str(self.failure),
        }


@dataclass
class Rounds:
    """The paper's procedure (Sections 2.2, 2.4) as run: history, rule, last state."""

    intrinsics: IntrinsicsLoop
    joint_history: list[JointRow]
    stop_rule: StopRule
    fx_px: float
    u0_px: float
    k1: float
    k2: float
    tan_theta0: float

    @property
    def params(self) -> np.ndarray:
        return np.array([self.fx_px, self.u0_px, self.k1, self.k2])


@dataclass
class LeastSquaresFit:
    """Result of `least_squares_eq15`."""

    params: np.ndarray  # fx, u0, k1, k2
    tan_theta0: float
    converged: bool
    iterations: int
    message: str
    covariance: np.ndarray  # of fx, u0, k1, k2: s^2 (J^T W J)^-1
    tan_theta0_sigma: float
    residuals_px: np.ndarray
    noise_px: float  # sqrt(sum r^2 / (n - 4))
    chi2_per_dof: float  # sum w r^2 / (n - 4), weighted fits only (else NaN)


@dataclass
class PaperSolution:
    """Result of `solve_paper`: the least-squares solution, the rounds it started from."""

    fx_px: float
    u0_px: float
    k1: float
    k2: float
    tan_theta0: float
    converged: bool
    iterations: int
    message: str
    stop_rule: StopRule
    distortion_step: str
    intrinsics_history: list[IntrinsicsRow]
    joint_history: list[JointRow]
    covariance: np.ndarray = field(repr=False)
    tan_theta0_sigma: float
    noise_px: float
    weighted: bool
    chi2_per_dof: float
    residuals_px: np.ndarray = field(repr=False)
    n_edges: int
    rejected: np.ndarray = field(default_factory=lambda: np.zeros(0, dtype=bool), repr=False)

    @property
    def params(self) -> np.ndarray:
        return np.array([self.fx_px, self.u0_px, self.k1, self.k2])

    @property
    def n_rejected(self) -> int:
        return int(np.count_nonzero(self.rejected))

    @property
    def sigmas(self) -> np.ndarray:
        """1-sigma of fx, u0, k1, k2 (the square roots of the covariance's diagonal)."""
        with np.errstate(invalid="ignore"):
            return np.sqrt(np.diag(self.covariance))

    @property
    def fx_sigma_px(self) -> float:
        return float(self.sigmas[0])

    @property
    def u0_sigma_px(self) -> float:
        return float(self.sigmas[1])

    @property
    def rms_px(self) -> float:
        r = self.residuals_px
        return float(np.sqrt(np.mean(r**2))) if r.size else math.nan

    def to_dict(self, residuals: bool = False) -> dict:
        """Plain floats/ints/bools/lists, in a fixed key order, for YAML.

        The per-edge residuals are included only with `residuals=True`.
        """
        sd = self.sigmas
        out = {
            "fx_px": float(self.fx_px),
            "u0_px": float(self.u0_px),
            "k1": float(self.k1),
            "k2": float(self.k2),
            "tan_theta0": float(self.tan_theta0),
            "converged": bool(self.converged),
            "iterations": int(self.iterations),
            "message": str(self.message),
            "estimator": "least_squares_eq15",
            "weighted": bool(self.weighted),
            "n_edges": int(self.n_edges),
            "n_rejected": self.n_rejected,
            "rms_px": self.rms_kept_px,
            "noise_px": float(self.noise_px),
            "chi2_per_dof": float(self.chi2_per_dof),
            "fx_sigma_px": float(sd[0]),
            "u0_sigma_px": float(sd[1]),
            "k1_sigma": float(sd[2]),
            "k2_sigma": float(sd[3]),
            "tan_theta0_sigma": float(self.tan_theta0_sigma),
            "covariance_fx_u0_k1_k2": [[float(v) for v in row] for row in self.covariance],
            "stop_rule": self.stop_rule.to_dict(),
            "history": {
                "distortion_step": str(self.distortion_step),
                "intrinsics": [_plain(asdict(r)) for r in self.intrinsics_history],
                "joint": [_plain(asdict(r)) for r in self.joint_history],
            },
        }
        if residuals:
            out["residuals_px"] = [float(r) for r in self.residuals_px]
        return out

    @property
    def rms_kept_px(self) -> float:
        """RMS of the residuals of the edges the solution kept."""
        r = self.residuals_px[~self.rejected] if self.rejected.size else self.residuals_px
        return float(np.sqrt(np.mean(r**2))) if r.size else math.nan


def _plain(row: dict) -> dict:
    return {k: (int(v) if k == "iteration" else float(v)) for k, v in row.items()}


# --------------------------------------------------------------------- Section 2.2


def initial_fx(u_px, theta_rad, u_m_px: float) -> float:
    """Eq. 8: fx = (a^T a)^-1 a^T b, a = tan(theta_i), b = u_i - u_m."""
    a = np.tan(np.asarray(theta_rad, dtype=float))
    b = np.asarray(u_px, dtype=float) - u_m_px
    return float(a @ b / (a @ a))


def eq11_objective(x, u_px, theta_rad, u_m_px: float, fx_px: float) -> float:
    """Eq. 11: f(x) = ||A x^2 + B x + C||^2 with the vectors of eqs. 9-10."""
    return eq11_at(x, *eq11_vectors(u_px, theta_rad, u_m_px, fx_px))


def eq11_vectors(u_px, theta_rad, u_m_px: float, fx_px: float):
    """A, B, C of eqs. 9-10: A = tan(theta_i), B = r_i A, C = A - r_i, r_i = (u_i - u_m) / fx
    (fixed over a search on eq. 11: made once, `eq11_at` per x)."""
    t = np.tan(np.asarray(theta_rad, dtype=float))
    r = (np.asarray(u_px, dtype=float) - u_m_px) / fx_px
    return t, r * t, t - r


def eq11_at(x, a, b, c) -> float:
    """Eq. 11's ||A x^2 + B x + C||^2 at x of `eq11_vectors`."""
    res = a * x * x + b * x + c
    return float(res @ res)


def solve_tan_theta0(
    u_px, theta_rad, u_m_px: float, fx_px: float, bounds=(-0.2, 0.2), xatol: float = 1e-12
) -> float:
    """tan(theta0) = argmin of eq. 11 by golden section + parabolic interpolation.

    That is Brent's bounded method (`brent_bounded`, scipy's
    `minimize_scalar(method="bounded")`). Its own resolution is about
    sqrt(eps) * |x| (~1e-9 for |x| ~ 0.05) whatever `xatol` says. An optimum on
    (within 1e-6 of the width of) a bound is not an answer: raises LinecalError.
    """
    lo, hi = float(bounds[0]), float(bounds[1])
    if not lo < hi:
        raise LinecalError(
            None, f"tan_theta0 bounds {bounds} are empty", "give (low, high), low < high"
        )
    vectors = eq11_vectors(u_px, theta_rad, u_m_px, fx_px)
    x, message = brent_bounded(eq11_at, lo, hi, vectors, xatol=xatol, maxiter=500)
    x = float(x)
    if message is not None or not np.isfinite(x):
        raise LinecalError(None, f"Brent's search on eq. 11 failed: {message}", RECAPTURE)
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


def brent_bounded(func, lo: float, hi: float, args=(), xatol: float = 1e-5, maxiter: int = 500):
    """(x, None) at the minimum of func(x, *args) on [lo, hi] by Brent's bounded method
    (golden section + parabolic interpolation), or (x, why) where it stopped short (the
    call limit, a NaN; scipy's messages). The steps of scipy's `minimize_scalar(method="bounded")`
    (scipy.optimize._optimize._minimize_scalar_bounded, scipy 1.18), operation for
    operation, so its x to the bit, without importing scipy.optimize (a large import for
    one small search, paid by every session's job)."""
    sqrt_eps = math.sqrt(2.2e-16)
    golden_mean = 0.5 * (3.0 - math.sqrt(5.0))
    a, b = lo, hi
    fulc = a + golden_mean * (b - a)
    nfc, xf = fulc, fulc
    rat = e = 0.0
    x = xf
    fx = func(x, *args)
    num, message = 1, None
    fu = np.inf
    ffulc = fnfc = fx
    xm = 0.5 * (a + b)
    tol1 = sqrt_eps * np.abs(xf) + xatol / 3.0
    tol2 = 2.0 * tol1
    while np.abs(xf - xm) > (tol2 - 0.5 * (b - a)):
        golden = True
        if np.abs(e) > tol1:  # try a parabola through the three best points
            golden = False
            r = (xf - nfc) * (fx - ffulc)
            q = (xf - fulc) * (fx - fnfc)
            p = (xf - fulc) * q - (xf - nfc) * r
            q = 2.0 * (q - r)
            if q > 0.0:
                p = -p
            q = np.abs(q)
            r = e
            e = rat
            if (np.abs(p) < np.abs(0.5 * q * r)) and (p > q * (a - xf)) and (p < q * (b - xf)):
                rat = (p + 0.0) / q
                x = xf + rat
                if ((x - a) < tol2) or ((b - x) < tol2):
                    rat = tol1 * (np.sign(xm - xf) + ((xm - xf) == 0))
            else:
                golden = True
        if golden:
            e = a - xf if xf >= xm else b - xf
            rat = golden_mean * e
        x = xf + (np.sign(rat) + (rat == 0)) * np.maximum(np.abs(rat), tol1)
        fu = func(x, *args)
        num += 1
        if fu <= fx:
            if x >= xf:
                a = xf
            else:
                b = xf
            fulc, ffulc = nfc, fnfc
            nfc, fnfc = xf, fx
            xf, fx = x, fu
        else:
            if x < xf:
                a = x
            else:
                b = x
            if (fu <= fnfc) or (nfc == xf):
                fulc, ffulc = nfc, fnfc
                nfc, fnfc = x, fu
            elif (fu <= ffulc) or (fulc == xf) or (fulc == nfc):
                fulc, ffulc = x, fu
        xm = 0.5 * (a + b)
        tol1 = sqrt_eps * np.abs(xf) + xatol / 3.0
        tol2 = 2.0 * tol1
        if num >= maxiter:
            message = "Maximum number of function calls reached."
            break
    if np.isnan(xf) or np.isnan(fx) or np.isnan(fu):
        message = "NaN result encountered."
    return xf, message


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
    u_px, theta_rad, fx_px: float, u0_px: float, tan_theta0: float, affine: bool = False
):
    """Eq. 16: k1, k2 by linear least squares, D = [fx x^3, fx x^5], d = u - u0 - fx x.

    x_i = tan(theta_i + theta0), the "standard angle" coordinate of Section 2.3.
    Taken literally (the default) k1, k2 are fitted to what the current,
    distortion-biased fx and u0 leave over, and are shrunk by the near-
    collinearity of x^3 with x over the field. With `affine` D also holds the
    columns [1, x], whose coefficients (corrections to u0 and fx) are discarded
    here (Section 2.4 re-solves them). Both have the truth as their noise-free
    fixed point; see the module docstring for how their rounds behave.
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
    fixed point, which the paper's loose rule alone can leave far from it at
    16 mm), and, when `record`, `history_rounds` rounds are on record.
    `converged` False: the paper's rule was not met within max_rounds.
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


# --------------------------------------------------------------------- Section 2.4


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
    6 mm replica u_m itself moves by a small fraction of a pixel, but the fixed
    point of the loop then moves many times more (docs/benchmarks/history.md).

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


def _k_settled(k_old, k_new, x, fx, st: PaperSettings) -> bool:
    """k1, k2 settled: the paper's relative rule, or a change moving no edge by k_abs_tol_px
    (a relative rule can never settle a coefficient near zero, e.g. k1 of the 16 mm lens)."""
    moves_px = fx * (
        abs(k_new[0] - k_old[0]) * np.abs(x) ** 3 + abs(k_new[1] - k_old[1]) * np.abs(x) ** 5
    )
    return float(np.max(moves_px)) < st.k_abs_tol_px or _settled(
        zip(k_old, k_new, strict=True), st.rel_tol
    )


def section24_rounds(u_px, theta_rad, u_m_px: float, settings: PaperSettings) -> Rounds:
    """Sections 2.2 then 2.4 as the paper states them, with its stop rule reported.

    Row 0 of the joint history is the Section 2.2 result with k1 = k2 = 0;
    each later row is one `joint_round`. The rounds run until the rule is met or
    `max_rounds` have run, and at least `history_rounds` (the rows on record).
    A round that cannot be computed (k not invertible, eq. 11 on its bound)
    ends the rounds there; the failure is in `stop_rule.failure`.
    """
    st = settings
    base = intrinsics_loop(u_px, theta_rad, u_m_px, st)
    fx, t0, u0, k = base.fx_px, base.tan_theta0, base.u0_px, (0.0, 0.0)
    joint = [JointRow(0, fx, u0, *k)]
    inner_ok, met_at, failure, r = base.converged, None, "", 0
    x = np.tan(theta_rad + math.atan(t0))
    for r in range(1, max(st.max_rounds, st.history_rounds) + 1):
        try:
            k1n, k2n, sub = joint_round(u_px, theta_rad, u_m_px, fx, u0, t0, st)
        except LinecalError as e:
            failure, r = f"Section 2.4 round {r}: {e.problem}", r - 1
            break
        inner_ok = inner_ok and sub.converged
        if (
            met_at is None
            and r <= st.max_rounds
            and _k_settled(k, (k1n, k2n), x, sub.fx_px, st)
            and _settled([(fx, sub.fx_px), (u0, sub.u0_px)], st.rel_tol)
        ):
            met_at = r
        fx, t0, u0, k = sub.fx_px, sub.tan_theta0, sub.u0_px, (k1n, k2n)
        if r <= st.history_rounds:
            joint.append(JointRow(r, fx, u0, *k))
        if r >= st.history_rounds and (met_at is not None or r >= st.max_rounds):
            break
    met = met_at is not None and inner_ok
    rule = StopRule(met, met_at if met else None, r, failure)
    return Rounds(base, joint, rule, fx, u0, k[0], k[1], t0)


# --------------------------------------------------------------------- least squares


def eq15_model(theta_rad, u_m_px: float, params):
    """Eq. 15 at x_i = tan(theta_i + theta0), theta0 tied to u_m by eq. 5, and its Jacobian.

    tan theta0 = t0 solves u_m = u0 + fx x_d(t0); implicit differentiation gives
    dt0/dp = -(x_d(t0), 1, fx t0^3, fx t0^5) / (fx x_d'(t0)) for p = (fx, u0, k1, k2),
    and dx_i/dt0 = (1 + x_i^2) / (1 + t0^2). Returns (u_hat (N,), J (N, 4) =
    du_hat/dp, du_hat/dtheta (N,), t0, dt0/dp (4,)). Raises ValueError where
    x_d is not monotonic.
    """
    fx, u0, k1, k2 = (float(v) for v in params)
    t0 = float(undistort((u_m_px - u0) / fx, k1, k2))
    slope_t0 = 1.0 + 3.0 * k1 * t0**2 + 5.0 * k2 * t0**4
    dt0 = -np.array([float(distort(t0, k1, k2)), 1.0, fx * t0**3, fx * t0**5]) / (fx * slope_t0)
    x = np.tan(np.asarray(theta_rad, dtype=float) + math.atan(t0))
    du_dx = fx * (1.0 + 3.0 * k1 * x**2 + 5.0 * k2 * x**4)
    direct = np.column_stack([distort(x, k1, k2), np.ones_like(x), fx * x**3, fx * x**5])
    jac = direct + (du_dx * (1.0 + x**2) / (1.0 + t0**2))[:, None] * dt0[None, :]
    return fx * distort(x, k1, k2) + u0, jac, du_dx * (1.0 + x**2), t0, dt0


def _per_edge(name: str, s, n: int) -> np.ndarray:
    s = np.full(n, float(s)) if np.ndim(s) == 0 else np.asarray(s, dtype=float)
    if s.shape != (n,) or not np.all(np.isfinite(s)) or np.any(s < 0):
        raise LinecalError(
            None,
            f"{name} must be one finite value >= 0 or one per edge ({n})",
            f"pass {name} as a scalar or an array of {n} finite sigmas",
        )
    return s


@dataclass(frozen=True)
class EdgeErrors:
    """Covariance (px^2) of the edges' errors: diag(var_px2) + sum_s c_s c_s^T, one c_s per
    stripe (the reference pan's error times du/dtheta on that stripe's edges, 0 elsewhere)."""

    var_px2: np.ndarray  # (N,)
    common_px: np.ndarray  # (stripes, N); no rows without a per-stripe term

    def matrix(self) -> np.ndarray:
        return np.diag(self.var_px2) + self.common_px.T @ self.common_px

    def whiten(self, a):
        """C^-1/2 a (a: (N,) or (N, k)). The stripes are disjoint, so with v_s = D^-1/2 c_s,
        (I + sum v_s v_s^T)^-1/2 = I - sum (1 - 1/sqrt(1 + |v_s|^2)) v_s v_s^T / |v_s|^2."""
        sd = np.sqrt(self.var_px2)
        b = a / (sd if np.ndim(a) == 1 else sd[:, None])
        v = self.common_px / sd
        n2 = np.sum(v * v, axis=1)
        if not v.size or not np.any(n2 > 0):
            return b
        n2 = np.where(n2 > 0, n2, 1.0)
        shrink = (1.0 - 1.0 / np.sqrt(1.0 + n2)) / n2
        return b - (v.T * shrink) @ (v @ b)


def edge_errors(
    du_dtheta, u_sigma_px=None, theta_sigma_rad=None, stripe=None, reference_sigma_rad=None
) -> EdgeErrors | None:
    """The edges' error model, for weighting eq. 15's residuals.

    Each edge: sigma_u^2 + (du/dtheta)^2 sigma_theta^2 (sigmas scalar or one per
    edge). With `stripe` (one id per edge) and `reference_sigma_rad`, plus the
    reference capture's pan error, common to every theta_i of a stripe:
    reference_sigma^2 g_s g_s^T, g_s = du/dtheta on the edges of stripe s.
    None when no sigma is given (unweighted).
    """
    g = np.asarray(du_dtheta, dtype=float)
    n = g.size
    if u_sigma_px is None and theta_sigma_rad is None:
        if reference_sigma_rad is not None:
            raise LinecalError(
                None, "reference_sigma_rad without per-edge sigmas", "give u_sigma_px too"
            )
        return None
    var = np.zeros(n)
    if u_sigma_px is not None:
        var += _per_edge("u_sigma_px", u_sigma_px, n) ** 2
    if theta_sigma_rad is not None:
        var += (g * _per_edge("theta_sigma_rad", theta_sigma_rad, n)) ** 2
    if np.any(var <= 0):
        raise LinecalError(
            None, "an edge has zero variance", "give u_sigma_px > 0 or theta_sigma_rad > 0"
        )
    if (stripe is None) != (reference_sigma_rad is None):
        raise LinecalError(
            None,
            "stripe and reference_sigma_rad go together",
            "give both (the reference pan's error per stripe) or neither",
        )
    if stripe is None:
        return EdgeErrors(var, np.zeros((0, n)))
    stripe = np.asarray(stripe).ravel()
    sr = float(reference_sigma_rad)
    if stripe.shape != (n,) or not (math.isfinite(sr) and sr >= 0):
        raise LinecalError(
            None,
            f"stripe needs one id per edge ({n}) and reference_sigma_rad a value >= 0",
            "pass the edge table's stripe column and the turntable's accuracy in radians",
        )
    common = np.where(stripe[None, :] == np.unique(stripe)[:, None], g[None, :], 0.0) * sr
    return EdgeErrors(var, common)


def _whitener(errors: EdgeErrors | None):
    """a -> C^-1/2 a for the edges' error model (None: the identity)."""
    return (lambda a: a) if errors is None else errors.whiten


def _scaled_svd(a):
    """SVD of the column-scaled (whitened) Jacobian: (s, Vt, column scale)."""
    scale = np.linalg.norm(a, axis=0)
    scale = np.where(scale > 0, scale, 1.0)
    _, s, vt = np.linalg.svd(a / scale, full_matrices=False)
    return s, vt, scale


def _covariance_from(a) -> np.ndarray:
    """(A^T A)^-1 of the whitened Jacobian A, through the SVD of its scaled columns."""
    s, vt, scale = _scaled_svd(a)
    return ((vt.T / s**2) @ vt) / np.outer(scale, scale)


def least_squares_bound(theta_rad, u_m_px: float, params, **errors) -> np.ndarray:
    """Covariance of fx, u0, k1, k2 of the weighted least-squares solution of eq. 15 (eq. 5
    tying theta0), linearised at `params` for edges with the errors of
    `edge_errors(..., **errors)` (u_sigma_px, theta_sigma_rad, stripe,
    reference_sigma_rad): the bound of the paper's model for that error model."""
    _, jac, du_dtheta, _, _ = eq15_model(theta_rad, u_m_px, params)
    model = edge_errors(du_dtheta, **errors)
    if model is None:
        raise LinecalError(None, "no sigma given", "give u_sigma_px and/or theta_sigma_rad")
    return _covariance_from(model.whiten(jac))


def _lm_step(a, b, lam: float) -> np.ndarray:
    """argmin ||b - A dp||^2 + lam ||D dp||^2 (whitened A, b), D A's column norms."""
    scale = np.linalg.norm(a, axis=0)
    scale = np.where(scale > 0, scale, 1.0)
    a = a / scale
    if lam > 0:
        a = np.vstack([a, math.sqrt(lam) * np.eye(a.shape[1])])
        b = np.concatenate([b, np.zeros(a.shape[1])])
    dp, *_ = np.linalg.lstsq(a, b, rcond=None)
    return dp / scale


def _cost(u, theta, u_m, p, white) -> float:
    try:
        r = white(u - eq15_model(theta, u_m, p)[0])
    except ValueError:
        return math.inf
    c = float(r @ r)
    return c if p[0] > 0 and math.isfinite(c) else math.inf


def least_squares_eq15(
    u_px,
    theta_rad,
    u_m_px: float,
    start,
    errors: EdgeErrors | None = None,
    tol_px: float = 1e-8,
    max_iterations: int = 50,
    rcond: float = 1e-12,
) -> LeastSquaresFit:
    """Least-squares solution of eq. 15 (theta0 by eq. 5) from `start` = (fx, u0, k1, k2).

    Minimises r^T C^-1 r, C the edges' covariance (`errors`, `edge_errors`; None:
    unweighted), by Gauss-Newton, the step damped (Levenberg-Marquardt) only
    when it raises the cost beyond rounding. Converged: the Gauss-Newton step at
    the result moves no prediction by more than `tol_px`. Not converged (the
    message says why): the scaled Jacobian has rank < 4 (singular values below
    `rcond`), or no step lowers the cost, or `max_iterations`. The covariance is
    s^2 (J^T C^-1 J)^-1, s^2 = r^T C^-1 r / (n - 4).
    """
    u, th = np.asarray(u_px, dtype=float), np.asarray(theta_rad, dtype=float)
    white = _whitener(errors)
    p = np.asarray(start, dtype=float).copy()
    lam, steps, converged, message = 0.0, 0, False, ""
    while True:
        try:
            m, jac, _, _, _ = eq15_model(th, u_m_px, p)
        except ValueError:
            message = "the start values make eq. 15 non-monotonic over the edges"
            break
        a, b = white(jac), white(u - m)
        s = _scaled_svd(a)[0]
        if s[-1] < rcond * s[0]:
            message = (
                f"the edges do not determine fx, u0, k1, k2 (scaled Jacobian singular values "
                f"{s[-1]:.2g} / {s[0]:.2g}): too few edges, or too narrow a spread over the field"
            )
            break
        if float(np.max(np.abs(jac @ _lm_step(a, b, 0.0)))) < tol_px:
            converged = True
            break
        if steps == max_iterations:
            message = f"the least-squares iterations did not converge within {max_iterations}"
            break
        cost = float(b @ b)
        for _ in range(40):
            p_try = p + _lm_step(a, b, lam)
            # a rise within rounding (relative 1e-9) is no rise: near the minimum the
            # cost's own rounding (eps |u| / |r| relative) exceeds a step's gain
            if _cost(u, th, u_m_px, p_try, white) <= cost * (1 + 1e-9):
                p, lam, steps = p_try, (lam / 10 if lam > 1e-12 else 0.0), steps + 1
                break
            lam = max(10 * lam, 1e-6)
        else:
            message = "no least-squares step lowers the residuals (a local minimum or bad data)"
            break
    weighted = errors is not None
    return _fit_result(u, th, u_m_px, p, white, weighted, converged, steps, message)


def _fit_result(u, th, u_m_px, p, white, weighted, converged, steps, message):
    """LeastSquaresFit at p; the covariance only where the minimum was reached."""
    dof = u.size - 4
    try:
        m, jac, _, t0, dt0 = eq15_model(th, u_m_px, p)
    except ValueError:
        m, t0, dt0 = np.full_like(u, math.nan), math.nan, np.full(4, math.nan)
    r = u - m
    rw = white(r)
    s2 = float(rw @ rw) / dof if dof > 0 else math.nan
    cov = s2 * _covariance_from(white(jac)) if converged else np.full((4, 4), math.nan)
    return LeastSquaresFit(
        params=p,
        tan_theta0=t0,
        converged=converged,
        iterations=steps,
        message=message,
        covariance=cov,
        tan_theta0_sigma=float(np.sqrt(dt0 @ cov @ dt0)),
        residuals_px=r,
        noise_px=float(np.sqrt(r @ r / dof)) if dof > 0 else math.nan,
        chi2_per_dof=s2 if weighted else math.nan,
    )


# --------------------------------------------------------------------- the solver


def _check_input(u_px, theta_rad, u_m_px):
    """Bad input raises; valid input (even too little of it) comes back as arrays."""
    u = np.asarray(u_px, dtype=float).ravel()
    th = np.asarray(theta_rad, dtype=float).ravel()
    fix = "pass one u_px and one theta_rad per edge, spread over the field"
    if u.shape != th.shape:
        raise LinecalError(None, f"{u.size} u_px values but {th.size} theta_rad values", fix)
    if not (np.all(np.isfinite(u)) and np.all(np.isfinite(th)) and np.isfinite(u_m_px)):
        raise LinecalError(None, "u_px, theta_rad or u_m_px contains NaN or infinity", fix)
    if u.size and np.max(np.abs(th)) < 1e-9:
        raise LinecalError(
            None,
            "every theta_rad is ~0: the pan angles carry no information",
            "give the pan angle minus the reference pan, in radians",
        )
    if u.size and np.max(np.abs(th)) >= math.pi / 2:
        raise LinecalError(
            None,
            f"|theta| reaches {np.max(np.abs(th)):.3g} rad (>= pi/2)",
            "give theta in radians, not degrees",
        )
    return u, th, float(u_m_px)


def _not_solved(u, st: PaperSettings, message: str, rounds: Rounds | None = None):
    """A PaperSolution saying why there is no least-squares solution (valid, too little data)."""
    nan4 = np.full(4, math.nan)
    p = nan4 if rounds is None else rounds.params
    return PaperSolution(
        *p,
        tan_theta0=math.nan if rounds is None else rounds.tan_theta0,
        converged=False,
        iterations=0,
        message=message,
        stop_rule=StopRule(False, None, 0) if rounds is None else rounds.stop_rule,
        distortion_step=st.distortion_step,
        intrinsics_history=[] if rounds is None else rounds.intrinsics.history,
        joint_history=[] if rounds is None else rounds.joint_history,
        covariance=np.full((4, 4), math.nan),
        tan_theta0_sigma=math.nan,
        noise_px=math.nan,
        weighted=False,
        chi2_per_dof=math.nan,
        residuals_px=np.full(u.size, math.nan),
        n_edges=int(u.size),
    )


def solve_paper(
    u_px,
    theta_rad,
    u_m_px: float,
    settings: PaperSettings | None = None,
    *,
    u_sigma_px=None,
    theta_sigma_rad=None,
    stripe=None,
    reference_sigma_rad=None,
    **overrides,
) -> PaperSolution:
    """The least-squares solution of eq. 15 (theta0 by eq. 5), from the paper's rounds.

    `section24_rounds` (Sections 2.2, 2.4, their history and stop rule), then
    `least_squares_eq15` from where the rounds end, weighted when `u_sigma_px`
    and/or `theta_sigma_rad` (scalars or one per edge) are given, and with the
    reference pan's error common to a stripe when `stripe` (one id per edge) and
    `reference_sigma_rad` are (`edge_errors`, evaluated at that start).
    Fewer than `min_edges` edges, or edges that do not determine the four
    unknowns, give converged False and a message (no exception). Raises
    LinecalError on bad input (shapes, NaN, degrees, sigmas) or when eq. 8 /
    eq. 11 find no answer in round 0 (a sign-convention or alignment problem).
    Keyword overrides (rel_tol=...) amend `settings`.
    """
    st = replace(settings or PaperSettings(), **overrides)
    st.check()
    u, th, u_m = _check_input(u_px, theta_rad, u_m_px)
    errors = {
        "u_sigma_px": u_sigma_px,
        "theta_sigma_rad": theta_sigma_rad,
        "stripe": stripe,
        "reference_sigma_rad": reference_sigma_rad,
    }
    edge_errors(np.ones(u.size), **errors)  # bad sigmas raise here
    if u.size < st.min_edges:
        return _not_solved(
            u,
            st,
            f"only {u.size} edges with a crossing: the paper's model has 4 unknowns and "
            f"linecal needs at least {st.min_edges} (paper_solver.min_edges); sweep more "
            "stripes (the paper asks for 10 or more) or check why the edge stage kept so few",
        )
    screened = (
        screen_edges(u, th, st.reject_sigma) if st.reject_sigma > 0 else np.ones(u.size, bool)
    )
    rounds = section24_rounds(u[screened], th[screened], u_m, st)
    try:
        du_dtheta = eq15_model(th, u_m, rounds.params)[2]
    except ValueError:
        return _not_solved(u, st, "the rounds end at a non-monotonic k1, k2", rounds)
    fit, model, rejected = _robust_least_squares(
        u, th, u_m, rounds.params, du_dtheta, errors, st, screened
    )
    return PaperSolution(
        *fit.params,
        tan_theta0=fit.tan_theta0,
        converged=fit.converged,
        iterations=fit.iterations,
        message=fit.message,
        stop_rule=rounds.stop_rule,
        distortion_step=st.distortion_step,
        intrinsics_history=rounds.intrinsics.history,
        joint_history=rounds.joint_history,
        covariance=fit.covariance,
        tan_theta0_sigma=fit.tan_theta0_sigma,
        noise_px=fit.noise_px,
        weighted=model is not None,
        chi2_per_dof=fit.chi2_per_dof,
        residuals_px=fit.residuals_px,
        n_edges=int(u.size),
        rejected=rejected,
    )


_SCREEN_DEGREE = 7  # of theta in u: atan and the distortion to ~1e-5 deg over the field
_SCREEN_FACTOR = 2.0  # the screen is looser than the least squares' own rejection


def screen_edges(u_px, theta_rad, reject_sigma: float) -> np.ndarray:
    """(N,) bool: the edges that lie on one smooth curve theta(u), before the paper's
    rounds see them (one crossing on the wrong edge can break eq. 8 and eq. 11).

    theta is fitted as a polynomial of degree 7 in u (the positions are the reliable
    coordinate and spread over the sensor, so an outlier in theta has no leverage):
    first by least absolute deviations (iteratively reweighted), then edges beyond
    _SCREEN_FACTOR x reject_sigma robust sigmas (1.4826 x the median |residual| of
    the kept) are left out and the rest fitted again, until the kept edges stay the
    same. Gaussian edges keep every edge.
    """
    u = np.asarray(u_px, dtype=float)
    th = np.asarray(theta_rad, dtype=float)
    keep = np.ones(u.size, dtype=bool)
    if u.size <= 2 * (_SCREEN_DEGREE + 1):
        return keep
    centre, half = 0.5 * (u.max() + u.min()), max(0.5 * float(np.ptp(u)), 1.0)
    basis = np.polynomial.chebyshev.chebvander((u - centre) / half, _SCREEN_DEGREE)
    w = np.ones(u.size)
    for _ in range(30):  # least absolute deviations: weights 1 / |r|
        coef, *_ = np.linalg.lstsq(basis * w[:, None], th * w, rcond=None)
        r = np.abs(th - basis @ coef)
        w = 1.0 / np.sqrt(np.maximum(r, 1e-12 + 1e-6 * float(np.median(r))))
    for _ in range(20):
        scale = 1.4826 * float(np.median(r[keep]))
        if not scale > 0:
            break
        new_keep = r <= _SCREEN_FACTOR * reject_sigma * scale
        if np.array_equal(new_keep, keep) or new_keep.sum() <= 2 * (_SCREEN_DEGREE + 1):
            break
        keep = new_keep
        coef, *_ = np.linalg.lstsq(basis[keep], th[keep], rcond=None)
        r = np.abs(th - basis @ coef)
    return keep


def _subset_errors(errors: dict, keep: np.ndarray) -> dict:
    """The per-edge entries of solve_paper's error keywords restricted to `keep`."""
    n = keep.size
    return {
        k: (np.asarray(v)[keep] if np.ndim(v) and np.size(v) == n else v) for k, v in errors.items()
    }


def _robust_least_squares(u, th, u_m, start, du_dtheta, errors: dict, st: PaperSettings, keep):
    """`least_squares_eq15` that shrugs off a few gross outliers: (fit, model, rejected).

    The first fit is of the edges `keep` (`screen_edges`); after each fit every
    edge's residual is divided by its own marginal sigma (`edge_errors`: its own
    variance and its stripe's common term; 1 unweighted); edges beyond reject_sigma robust
    sigmas (1.4826 x the median |z| of the kept) are left out and the rest fitted
    again from the last solution, until the kept edges stay the same (at most
    reject_rounds). A rejected edge comes back when the new solution explains it.
    fit.residuals_px are every edge's, at the final solution; its covariance and
    noise are the kept edges'.
    """
    n = u.size
    keep = np.asarray(keep, dtype=bool).copy()
    p = np.asarray(start, dtype=float)
    full = edge_errors(du_dtheta, **errors)  # each edge's marginal sigma, its stripe's term too
    sd = np.ones(n) if full is None else np.sqrt(full.var_px2 + np.sum(full.common_px**2, axis=0))
    for _ in range(max(int(st.reject_rounds), 0) + 1):
        model = edge_errors(du_dtheta[keep], **_subset_errors(errors, keep))
        fit = least_squares_eq15(
            u[keep], th[keep], u_m, p, model, st.ls_tol_px, st.ls_max_iterations
        )
        if not fit.converged or st.reject_sigma <= 0:
            break
        p = fit.params
        try:
            z = (u - eq15_model(th, u_m, p)[0]) / sd
        except ValueError:
            break
        scale = 1.4826 * float(np.median(np.abs(z[keep])))
        new_keep = np.abs(z) <= st.reject_sigma * scale if scale > 0 else keep
        if np.array_equal(new_keep, keep) or new_keep.sum() < st.min_edges:
            break
        keep = new_keep
    residuals = np.full(n, math.nan)
    try:
        residuals = u - eq15_model(th, u_m, fit.params)[0]
    except ValueError:
        residuals[keep] = fit.residuals_px
    fit = replace(fit, residuals_px=residuals)
    return fit, model, ~keep


def paper_uncertainty(u_px, theta_rad, u_m_px: float, sol: PaperSolution) -> dict:
    """1-sigma of fx, u0, k1, k2 of `sol`: its own least-squares covariance (for the current
    callers; `sol.to_dict()` holds the same keys). u_px, theta_rad, u_m_px must be what
    `sol` was solved from (the edge count is checked)."""
    if np.asarray(u_px).size != sol.n_edges or np.asarray(theta_rad).size != sol.n_edges:
        raise LinecalError(None, "the edges are not those of the solution", "pass the same edges")
    d = sol.to_dict()
    return {
        **{k: d[k] for k in ("fx_sigma_px", "u0_sigma_px", "k1_sigma", "k2_sigma", "noise_px")},
        "covariance": d["covariance_fx_u0_k1_k2"],
    }


def applicability(fx_px: float, u0_px: float, pixels: int, step_deg: float) -> dict:
    """Section 3.3: beta = field of view / pixels must exceed the turntable step alpha.

    The field is the pinhole angle spanned from u = -0.5 to u = pixels - 0.5
    with the fitted fx, u0. The paper calls 16 mm (beta ~ alpha = 0.0129 deg)
    the limit of its rig.
    """
    fov_rad = math.atan((u0_px + 0.5) / fx_px) + math.atan((pixels - 0.5 - u0_px) / fx_px)
    beta = math.degrees(fov_rad) / pixels
    return {"alpha_deg": float(step_deg), "beta_deg": float(beta), "ok": bool(beta > step_deg)}
