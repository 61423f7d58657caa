"""Verify and drift: is this lens still what its calibration says?

    cal = handover.load("results/sessions/lab/s01")            # the calibration
    v = verify_sweep(cal, obs, meta)                          # a new sweep's observations
    v.passed, v.d2, v.threshold, v.rms_held_px                # the verdict and its numbers
    d = projection_diff(cal_a, cal_b)                         # {u_px, diff_px, sigma_px}
    h = lens_history(cals, dates)                             # one lens over its sessions
    h.verdict, draw_history(h, "drift.png")

`verify_sweep` fits the new sweep (linecal.linefit.fit_session: its geometry and
its own intrinsics), then refits its geometry with the calibration's intrinsics
held (the prediction of the sweep by the calibration: `rms_held_px` against the
sweep's own `rms_free_px`). The verdict compares the two sets of intrinsics with
both uncertainties, dp the difference of the intrinsics, C = C_cal + C_sweep the
stated covariances (`handover.fit_covariance`: the fit's and a smooth systematic
turntable error's), by two tests, each at half the false-alarm rate 1 - `quantile`
(0.99; so at most 1 % in all): any change, d2 = dp' C^-1 dp against the chi-square
quantile of len(dp) degrees of freedom (to first order the increase of the sweep's
chi^2 when the intrinsics are held, with the calibration's own uncertainty added);
and a refocus, a change of fx with the other intrinsics as they may fall:
z2 = (e' C^-1 dp)^2 / (e' C^-1 e), e the fx axis, the generalised least-squares
estimate of that change squared over its variance, against the quantile of 1
degree of freedom (`statistics`). For a change of fx alone both have the
noncentrality dp' C^-1 dp; the one-degree test, with a lower threshold, is the
most powerful test of it, and d2 keeps any other change caught.

The same turntable: the stated covariance carries an allowance for a smooth
systematic turntable error (a gear's, a scale's) that no angle measurement sees.
Sessions on one turntable share that error: it moves both fits alike and cancels
in dp, so there only the fits' own covariances are combined (`same_turntable`).
By default (`same_turntable=None`) it is decided from what the two sessions
state (`rig_of`): the same `extra.turntable` (a name or serial the rig's
session.yaml carries), else the same `mount.id` (one mounting: one turntable);
a session that states neither is taken as on another turntable (the allowance
of each in C). What one session can resolve: a change dp is caught with the
probability that either test fails (`detection_probability`: z2 and d2 - z2 are
independent noncentral chi-squares of 1 and len(dp) - 1 degrees of freedom);
`smallest_detected` inverts it per quantity (for fx: the smallest refocus this
verify catches). Its power against a refocus of `refocus_pct` (default
REFOCUS_PCT, the issue's fx +0.05 %) is stated with every verdict: where that
refocus is caught less than 95 % of the time (`power_limited`: on another
turntable the two allowances for its unknown systematic error set the floor), a
PASS says so, by how much (the refocus caught 95 % of the time, and the chance of
catching the stated one), and what the same turntable would resolve.

`projection_diff` is mrcal-show-projection-diff for a line: each pixel u of A
sent through A's ray to B, diff = u_B - u, with its 1-sigma from both
covariances, after the one pan turn that fits B best (as mrcal fits a rotation).

`lens_history`: the sessions of one lens label in the order of their
`captured` dates (session order where none is stated), each one's fx and u0
against the weighted mean of the sessions before it, with k = 2 bands of the
combined sigma; the verdict: `drifted` where the newest session is outside
k = 2 of the earlier ones, `trend` where a weighted straight line through
all of them has a slope beyond k = 2 of its sigma, else `stable`.

`write_lens_drift` (rule drift, one job per lens label): the history's trend
figure, the projection difference of each later session against the lens's
first (its reference calibration: has the lens moved since?) with the k = 2
band of the newest pair, and drift.json holding both.
"""

from __future__ import annotations

import math
from dataclasses import dataclass, field, replace
from pathlib import Path

import numpy as np

from linecal.errors import LinecalError
from linecal.tools import handover

K_BAND = 2.0  # the drift band, in combined sigmas
QUANTILE = 0.99  # verify's chi-square quantile: 1 - QUANTILE the false-alarm rate of both tests
REFOCUS_PCT = 0.05  # the fx change (%) whose detection a verdict states (issue 24: +0.05 %)
POWER = 0.95  # a refocus caught less often than this: verify's power is limited
HISTORY_QUANTITIES = ("fx", "u0")


@dataclass(frozen=True)
class Verification:
    """A new sweep against a calibration (`verify_sweep`)."""

    calibration: str
    names: tuple[str, ...]
    calibration_values: tuple[float, ...]
    sweep_values: tuple[float, ...]
    combined_sigmas: tuple[float, ...]  # of the difference, per name
    d2: float  # Mahalanobis distance^2 of the difference
    dof: int
    threshold: float  # d2's: chi-square quantile of dof at half the false-alarm rate
    rms_free_px: float  # the sweep's residuals, its own intrinsics
    rms_held_px: float  # ... the calibration's intrinsics held, its geometry refitted
    worst_u_px: float  # where the projections differ most, in sigmas
    worst_sigmas: float
    notes: tuple[str, ...] = ()
    same_turntable: bool = False  # the systematic allowance taken as common (cancelled)
    smallest_fx_px: float = math.nan  # the refocus (fx change, px) caught with 95 %
    refocus_z2: float = 0.0  # the refocus test's statistic (`statistics`)
    refocus_threshold: float = math.inf  # its chi-square quantile of 1 dof
    refocus_pct: float = REFOCUS_PCT  # the refocus whose detection is stated
    refocus_caught: float = math.nan  # the probability this comparison catches it
    smallest_fx_same_px: float = math.nan  # on another turntable: what the same resolves

    @property
    def passed(self) -> bool:
        return self.d2 <= self.threshold and self.refocus_z2 <= self.refocus_threshold

    @property
    def power_limited(self) -> bool:
        """Is a refocus of refocus_pct caught less than POWER of the time?"""
        return bool(self.refocus_caught < POWER)

    def power_line(self) -> str:
        """What this comparison resolves, and where its power is limited, by how much."""
        fx = self.calibration_values[0]
        small = f"{self.smallest_fx_px:.3g} px ({100 * self.smallest_fx_px / fx:.3g} %)"
        target = f"{self.refocus_pct:g} % ({fx * self.refocus_pct / 100:.3g} px)"
        if not self.power_limited:
            return (
                f"resolves: a refocus of fx by {small} is caught {POWER:.0%} of the time "
                f"(one of {target}: {self.refocus_caught:.0%})"
            )
        line = (
            f"power limited: a refocus of {target} is caught only {self.refocus_caught:.0%} "
            f"of the time; {POWER:.0%} from {small}"
        )
        if self.same_turntable:
            return line + ": recapture with more stripes or a finer stride"
        if math.isfinite(self.smallest_fx_same_px):
            same = self.smallest_fx_same_px
            line += (
                f"; on the calibration's turntable {same:.3g} px "
                f"({100 * same / fx:.3g} %): its allowance for an unknown systematic "
                "turntable error sets this floor (name the turntable in both session.yaml "
                "files, extra: {turntable: NAME}, or --same-turntable)"
            )
        return line

    def to_dict(self) -> dict:
        rows = {
            n: {
                "calibration": c,
                "sweep": s,
                "difference": s - c,
                "combined_sigma": sig,
                "sigmas": (s - c) / sig if sig > 0 else math.inf,
            }
            for n, c, s, sig in zip(
                self.names,
                self.calibration_values,
                self.sweep_values,
                self.combined_sigmas,
                strict=True,
            )
        }
        return {
            "calibration": self.calibration,
            "passed": self.passed,
            "d2": self.d2,
            "dof": self.dof,
            "threshold": self.threshold,
            "refocus_z2": self.refocus_z2,
            "refocus_threshold": self.refocus_threshold,
            "quantile": QUANTILE,
            "rms_free_px": self.rms_free_px,
            "rms_held_px": self.rms_held_px,
            "worst_u_px": self.worst_u_px,
            "worst_sigmas": self.worst_sigmas,
            "same_turntable": self.same_turntable,
            "smallest_fx_px": self.smallest_fx_px,
            "refocus_pct": self.refocus_pct,
            "refocus_caught_probability": self.refocus_caught,
            "power_limited": self.power_limited,
            "smallest_fx_same_turntable_px": self.smallest_fx_same_px,
            "intrinsics": rows,
            "notes": list(self.notes),
        }

    def summary(self) -> str:
        """A few lines for the operator: the verdict, the numbers, what to do."""
        verdict = (
            "FAIL" if not self.passed else "PASS, power limited" if self.power_limited else "PASS"
        )
        lines = [
            f"{verdict}: d2 = {self.d2:.2f} against "
            f"{self.threshold:.2f} ({self.dof} dof), refocus z2 = {self.refocus_z2:.2f} "
            f"against {self.refocus_threshold:.2f} (1 dof; false alarms {1 - QUANTILE:.0%} "
            "in all)",
            f"residuals: {self.rms_free_px:.4f} px with the sweep's own intrinsics, "
            f"{self.rms_held_px:.4f} px with the calibration's",
        ]
        for n, c, s, sig in zip(
            self.names,
            self.calibration_values,
            self.sweep_values,
            self.combined_sigmas,
            strict=True,
        ):
            lines.append(f"  {n}: {c:.6g} -> {s:.6g} ({(s - c) / sig:+.2f} sigma)")
        lines.append(
            f"projection: largest difference at u = {self.worst_u_px:.0f} px, "
            f"{self.worst_sigmas:.2f} sigma"
        )
        lines.append(self.power_line())
        if not self.passed:
            lines.append(
                "next: the lens has changed (refocus, knock, temperature) or the sweep is "
                "bad: check the sweep (make check), then recalibrate (a new session, make run)"
            )
        return "\n".join([*lines, *self.notes])


def rig_of(meta) -> str | None:
    """The turntable a session.yaml states it was captured on: `extra.turntable`, else
    its `mount.id` ("mount <id>"); None where it states neither."""
    extra = (meta or {}).get("extra") or {}
    if extra.get("turntable") not in (None, ""):
        return f"turntable {extra['turntable']}"
    mount = (meta or {}).get("mount") or {}
    return f"mount {mount['id']}" if mount.get("id") else None


def calibration_rig(cal: handover.LineCalibration) -> str | None:
    """`rig_of` the session.yaml(s) a calibration's fit read (its provenance: mrcal.yaml
    beside a session's calibration.yaml, or a mount's calibration.yaml); None where
    they cannot be found or do not agree."""
    from linecal import session

    path = Path(cal.path)
    source = path if cal.kind == "mount" else path.parent / "mrcal.yaml"
    try:
        prov = handover.provenance_of(source)
        metas = [session.read_session_meta(y) for y in handover._inputs(prov, "session_yaml", path)]
    except (LinecalError, OSError):
        return None
    rigs = {rig_of(m) for m in metas}
    return rigs.pop() if len(rigs) == 1 else None


def thresholds(quantile: float, dof: int) -> tuple[float, float]:
    """(d2's, z2's) thresholds: the chi-square quantiles of dof and of 1 degree of
    freedom, each at half the false-alarm rate 1 - quantile."""
    q = 1.0 - (1.0 - quantile) / 2
    return chi2_quantile(q, dof), chi2_quantile(q, 1)


def statistics(dp, C, index: int = 0) -> tuple[float, float]:
    """(d2, z2) of a difference dp of the intrinsics, C its covariance (module
    docstring): d2 = dp' C^-1 dp; z2 = (e' C^-1 dp)^2 / (e' C^-1 e), e the axis of
    intrinsic `index` (0: fx, a refocus)."""
    dp = np.asarray(dp, dtype=float)
    w = np.linalg.solve(np.asarray(C, dtype=float), dp)
    info = float(np.linalg.inv(C)[index, index])
    return float(dp @ w), float(w[index] ** 2 / info)


def detection_probability(dp, C, quantile: float = QUANTILE, index: int = 0) -> float:
    """P(verify fails) for a true change dp of the intrinsics, C the combined
    covariance: P(z2 > t1 or d2 > t), with z2 ~ noncentral chi-square of 1 dof and
    noncentrality z2(dp), d2 - z2 independent of it, of len(dp) - 1 dof and
    d2(dp) - z2(dp) (`thresholds`, `statistics`)."""
    from scipy.integrate import quad
    from scipy.stats import chi2, ncx2

    dp = np.asarray(dp, dtype=float)
    t, t1 = thresholds(quantile, dp.size)
    lam, lam_z = statistics(dp, C, index)
    lam_r = max(lam - lam_z, 0.0)
    z2 = ncx2(1, lam_z) if lam_z > 0 else chi2(1)
    if dp.size == 1:
        return float(z2.sf(min(t, t1)))
    rest = ncx2(dp.size - 1, lam_r) if lam_r > 0 else chi2(dp.size - 1)
    # P(pass) = the integral over r = d2 - z2 of P(z2 <= min(t1, t - r)) f(r) dr
    passed = float(z2.cdf(t1) * rest.cdf(t - t1))
    passed += quad(lambda r: z2.cdf(t - r) * rest.pdf(r), t - t1, t, limit=200)[0]
    return float(min(max(1.0 - passed, 0.0), 1.0))


def smallest_detected(
    C, quantile: float = QUANTILE, index: int = 0, probability: float = 0.95
) -> float:
    """The smallest change of intrinsic `index` alone (its unit; 0: fx px, a refocus)
    caught with `probability` (`detection_probability`), C the combined covariance."""
    from scipy.optimize import brentq

    C = np.asarray(C, dtype=float)
    e = np.zeros(C.shape[0])
    e[index] = 1.0
    sigma = 1.0 / math.sqrt(float(np.linalg.inv(C)[index, index]))  # of the GLS estimate
    return (
        brentq(
            lambda k: detection_probability(k * sigma * e, C, quantile, index) - probability,
            1e-6,
            1e3,
            xtol=1e-10,
        )
        * sigma
    )


def held_intrinsics_rms(fit, cal: handover.LineCalibration, max_iterations: int = 30) -> float:
    """RMS (px) of the sweep's used observations with `cal`'s intrinsics held and the
    sweep's geometry (bearings, board, pan errors, offset) refitted from the fit's end."""
    from linecal.linefit import layout, levenberg_marquardt, project

    problem, lay, state = fit.problem, fit.layout, fit.state
    g = state.g.copy()
    gi = problem.global_index
    for n, v in zip(cal.names, cal.values, strict=True):
        g[gi[n]] = v
    g_free = lay.g_free.copy()
    for n in cal.names:
        g_free[gi[n]] = False
    held = layout(problem, g_free, lay.psi_free, lay.pan_errors, lay.active_mask)
    solved = levenberg_marquardt(problem, held, replace(state, g=g), max_iterations)
    u = project(problem, solved.state)[0]
    r = (problem.u_px - u)[held.active]
    return float(np.sqrt(np.mean(r * r)))


def sweep_calibration(fit, cal: handover.LineCalibration, shapes: int):
    """The sweep's fit as a LineCalibration on `cal`'s names (its stated covariance)."""
    stated = fit.stated_sigmas()
    sig = tuple(float(stated.get(n) or 0.0) for n in cal.names)
    vals = tuple(float(fit.values[n]) for n in cal.names)
    cov, cov_free = handover.fit_covariance(fit, cal.names, sig, shapes)
    return replace(
        cal,
        path="(the sweep)",
        values=vals,
        sigmas=sig,
        intrinsics=handover.full_intrinsics(cal.lensmodel, cal.names, vals),
        covariance=cov,
        covariance_free=cov_free,
        covariance_source="refit",
    )


def chi2_quantile(q: float, dof: int) -> float:
    from scipy.stats import chi2

    return float(chi2.ppf(q, dof))


def verify_sweep(
    cal: handover.LineCalibration,
    obs,
    meta,
    settings=None,
    quantile: float = QUANTILE,
    same_turntable: bool | None = None,
    calibration_rig: str | None = None,
    refocus_pct: float = REFOCUS_PCT,
) -> Verification:
    """The new sweep `obs` (observations.vnl's columns) of session.yaml `meta` against
    `cal` (module docstring). same_turntable: the systematic turntable allowance common
    to both (it cancels: only the fits' own covariances combined; cal needs
    `covariance_free`, a refit or an export); None: where `calibration_rig` (the
    calibration's `rig_of`, e.g. `calibration_rig(cal)`) is the sweep's. A LinecalError
    where the sweep gives no fit, or its lens model or sensor is not the calibration's."""
    from linecal import linefit

    fs = settings or linefit.FitSettings(lensmodel=cal.lensmodel)
    if fs.lensmodel != cal.lensmodel:
        fs = replace(fs, lensmodel=cal.lensmodel)
    rig = rig_of(meta)
    decided = same_turntable is None
    if decided:
        same_turntable = rig is not None and rig == calibration_rig
    if same_turntable and cal.covariance_free is None:
        if decided:
            same_turntable = False  # cannot cancel what is not separated
        else:
            raise LinecalError(
                cal.path,
                "no covariance of the fit alone (covariance_free): the stated sigmas only",
                "export the calibration first (linecal-export), or verify without --same-turntable",
            )
    pixels = int(meta["sensor"]["pixels"])
    if pixels != cal.pixels:
        raise LinecalError(
            cal.path,
            f"the calibration is of a {cal.pixels}-px line, the sweep of {pixels} px",
            "verify a sweep of the same camera",
        )
    fit = linefit.fit_session(obs, meta, replace(fs, cross_validation=False), None)
    if not fit.converged:
        raise LinecalError(None, f"the sweep's fit did not converge: {fit.message}", "recapture")
    notes = []
    if cal.covariance_source == "diagonal":
        notes.append(
            "note: the calibration's covariance is its stated sigmas only (no correlations): "
            "export it first (linecal-export) for the full one"
        )
    if same_turntable:
        why = f"both on {rig}" if decided else "as asked"
        notes.append(f"the same turntable ({why}): its systematic allowance cancels")
    elif decided:
        notes.append(
            f"turntables not known to be the same (calibration: {calibration_rig or 'none'}, "
            f"sweep: {rig or 'none'} stated): each one's systematic allowance is in C"
        )
    mine = sweep_calibration(fit, cal, fs.systematic_pan_shapes)
    v = compare(cal, mine, same_turntable, quantile, refocus_pct)
    return replace(
        v,
        rms_free_px=float(fit.rms_px),
        rms_held_px=held_intrinsics_rms(fit, cal),
        notes=tuple(notes),
    )


def compare(
    cal: handover.LineCalibration,
    mine: handover.LineCalibration,
    same_turntable: bool = False,
    quantile: float = QUANTILE,
    refocus_pct: float = REFOCUS_PCT,
) -> Verification:
    """The verdict on two calibrations of the same names (`verify_sweep` without its fit:
    the residual RMS fields NaN), with its power against a refocus of refocus_pct (on
    another turntable also what the fits' own covariances would resolve, where both
    have one)."""
    dp = np.asarray(mine.values) - np.asarray(cal.values)
    if same_turntable:
        C = np.asarray(cal.covariance_free) + np.asarray(mine.covariance_free)
        a, b = (
            replace(cal, covariance=cal.covariance_free),
            replace(mine, covariance=mine.covariance_free),
        )
    else:
        C = np.asarray(cal.covariance) + np.asarray(mine.covariance)
        a, b = cal, mine
    fx = cal.names.index("fx")
    d2, z2 = statistics(dp, C, fx)
    threshold, refocus_threshold = thresholds(quantile, len(dp))
    refocus = np.zeros(len(dp))
    refocus[fx] = cal.values[fx] * refocus_pct / 100
    same_px = math.nan
    if not same_turntable and cal.covariance_free is not None and mine.covariance_free is not None:
        own = np.asarray(cal.covariance_free) + np.asarray(mine.covariance_free)
        same_px = smallest_detected(own, quantile, fx)
    diff = projection_diff(a, b)
    z = np.abs(diff["diff_px"]) / diff["sigma_px"]
    j = int(np.argmax(z))
    return Verification(
        calibration=cal.path,
        names=cal.names,
        calibration_values=cal.values,
        sweep_values=mine.values,
        combined_sigmas=tuple(float(s) for s in np.sqrt(np.diag(C))),
        d2=d2,
        dof=len(dp),
        threshold=threshold,
        rms_free_px=math.nan,
        rms_held_px=math.nan,
        worst_u_px=float(diff["u_px"][j]),
        worst_sigmas=float(z[j]),
        same_turntable=bool(same_turntable),
        smallest_fx_px=smallest_detected(C, quantile, fx),
        refocus_z2=z2,
        refocus_threshold=refocus_threshold,
        refocus_pct=float(refocus_pct),
        refocus_caught=detection_probability(refocus, C, quantile, fx),
        smallest_fx_same_px=same_px,
    )


def projection_diff(
    a: handover.LineCalibration,
    b: handover.LineCalibration,
    points: int = 101,
    fit_rotation: bool = True,
) -> dict:
    """{u_px, diff_px, sigma_px, rotation_deg}: pixel u of A through A's ray into B,
    u_B - u, and its 1-sigma from both covariances (first order; the two independent).

    With fit_rotation (as mrcal-show-projection-diff by default) A's rays are first
    turned by the one pan angle `rotation_deg` that fits B best (least squares over
    the line): each calibration's optical axis is its own, and a shift of u0 is
    nearly a turn of the camera; the sigma is then that of the difference with the
    turn refitted (the gradients projected off the turn's direction)."""
    import mrcal

    from linecal.linefit.result import intrinsics_gradient

    u = np.linspace(0, a.pixels - 1, points)
    theta = np.radians(a.angle(u))
    rotation = 0.0

    def at(r):
        x = np.tan(theta + r)
        p = np.stack([x, np.zeros_like(x), np.ones_like(x)], axis=1)
        q, dq_dp, dq_di = mrcal.project(
            p, b.lensmodel, np.asarray(b.intrinsics), get_gradients=True
        )
        return x, q[:, 0] - u, dq_dp[:, 0, 0], dq_di[:, 0, :]

    x, diff, dq_dx, dq_di = at(rotation)
    for _ in range(4 if fit_rotation else 0):  # Gauss-Newton on the one turn
        h = dq_dx * (1.0 + x * x)
        rotation -= float(h @ diff / (h @ h))
        x, diff, dq_dx, dq_di = at(rotation)
    g_b = intrinsics_gradient(b.lensmodel, dq_di, b.names)
    # A's ray at fixed u moves by d theta / dp_A (handover: angle_gradient)
    g_a = (dq_dx * (1.0 + x * x))[:, None] * a.angle_gradient(u)
    if fit_rotation:
        h = (dq_dx * (1.0 + x * x))[:, None]
        g_a = g_a - h @ np.linalg.lstsq(h, g_a, rcond=None)[0]
        g_b = g_b - h @ np.linalg.lstsq(h, g_b, rcond=None)[0]
    var = np.einsum("ij,jk,ik->i", g_a, a.covariance, g_a)
    var += np.einsum("ij,jk,ik->i", g_b, b.covariance, g_b)
    return {
        "u_px": u,
        "diff_px": diff,
        "sigma_px": np.sqrt(np.maximum(var, 0.0)),
        "rotation_deg": math.degrees(rotation),
    }


# --- drift: one lens over its sessions -----------------------------------------------


@dataclass(frozen=True)
class LensHistory:
    """One lens label's sessions in capture order (`lens_history`)."""

    lens: str
    sessions: tuple[str, ...]
    dates: tuple[str, ...]  # as stated, or "" (then in session order)
    values: dict[str, np.ndarray]  # per quantity (HISTORY_QUANTITIES), per session
    sigmas: dict[str, np.ndarray]
    # per quantity, per session: against the weighted mean of the earlier sessions, in
    # combined sigmas (NaN for the first)
    sigmas_from_earlier: dict[str, np.ndarray]
    slope_sigmas: dict[str, float]  # the weighted line's slope over its sigma, per quantity
    verdict: str  # stable | drifted | trend | too few sessions
    reasons: tuple[str, ...] = field(default=())

    def to_dict(self) -> dict:
        return {
            "lens": self.lens,
            "verdict": self.verdict,
            "reasons": list(self.reasons),
            "k": K_BAND,
            "sessions": [
                {
                    "session": s,
                    "captured": d or None,
                    **{f"{q}_px": float(self.values[q][i]) for q in self.values},
                    **{f"{q}_sigma_px": float(self.sigmas[q][i]) for q in self.values},
                    **{
                        f"{q}_sigmas_from_earlier": float(self.sigmas_from_earlier[q][i])
                        for q in self.values
                    },
                }
                for i, (s, d) in enumerate(zip(self.sessions, self.dates, strict=True))
            ],
            "slope_sigmas": dict(self.slope_sigmas),
        }


def weighted_mean(v: np.ndarray, s: np.ndarray) -> tuple[float, float]:
    """(mean, its sigma) of values v with 1-sigma s, inverse-variance weighted."""
    w = 1.0 / (s * s)
    return float(np.sum(w * v) / np.sum(w)), float(1.0 / math.sqrt(np.sum(w)))


def lens_history(cals, dates) -> LensHistory:
    """The history of one lens (module docstring): `cals` its LineCalibrations, `dates`
    their `captured` values (str, "" where not stated); sorted by date, then session."""
    if len({c.lens for c in cals}) != 1:
        raise ValueError("lens_history takes the sessions of one lens label")
    order = sorted(range(len(cals)), key=lambda i: (str(dates[i]), cals[i].name))
    cals = [cals[i] for i in order]
    dates = tuple(str(dates[i]) for i in order)
    values, sigmas, earlier, slopes = {}, {}, {}, {}
    reasons = []
    for q in HISTORY_QUANTITIES:
        j = cals[0].names.index(q)
        v = np.array([c.values[j] for c in cals])
        s = np.array([c.sigmas[j] for c in cals])
        z = np.full(v.size, np.nan)
        for i in range(1, v.size):
            m, sm = weighted_mean(v[:i], s[:i])
            z[i] = (v[i] - m) / math.hypot(sm, s[i])
        values[q], sigmas[q], earlier[q] = v, s, z
        slopes[q] = _slope_sigmas(v, s)
        if v.size >= 2 and abs(z[-1]) > K_BAND:
            reasons.append(f"{q}: the newest session is {z[-1]:+.1f} sigma from the earlier ones")
        if v.size >= 3 and abs(slopes[q]) > K_BAND:
            reasons.append(f"{q}: a trend over the sessions, slope {slopes[q]:+.1f} sigma")
    if len(cals) < 2:
        verdict = "too few sessions"
    elif any("newest" in r for r in reasons):
        verdict = "drifted"
    elif reasons:
        verdict = "trend"
    else:
        verdict = "stable"
    return LensHistory(
        lens=cals[0].lens,
        sessions=tuple(c.name for c in cals),
        dates=dates,
        values=values,
        sigmas=sigmas,
        sigmas_from_earlier=earlier,
        slope_sigmas=slopes,
        verdict=verdict,
        reasons=tuple(reasons),
    )


def _slope_sigmas(v: np.ndarray, s: np.ndarray) -> float:
    """The slope of a weighted straight line through v over the session index, in its
    own sigmas (0 with fewer than 3 sessions)."""
    if v.size < 3:
        return 0.0
    t = np.arange(v.size, dtype=float)
    A = np.stack([np.ones_like(t), t], axis=1) / s[:, None]
    cov = np.linalg.inv(A.T @ A)
    coef = cov @ A.T @ (v / s)
    return float(coef[1] / math.sqrt(cov[1, 1]))


def draw_history(h: LensHistory, path) -> None:
    """The trend figure: per quantity, each session's value minus the weighted mean of all,
    with its k = 2 bar, and the k = 2 band of the mean; the verdict in the title."""
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    from linecal import fileio

    fig, axes = plt.subplots(len(h.values), 1, figsize=(7, 2.4 * len(h.values)), sharex=True)
    axes = np.atleast_1d(axes)
    x = np.arange(len(h.sessions))
    for ax, q in zip(axes, h.values, strict=True):
        v, s = h.values[q], h.sigmas[q]
        m, sm = weighted_mean(v, s)
        ax.errorbar(x, v - m, yerr=K_BAND * s, fmt="o", capsize=3)
        ax.axhspan(-K_BAND * sm, K_BAND * sm, color="0.85", label=f"mean, k = {K_BAND:g}")
        ax.axhline(0.0, color="0.5", lw=0.8)
        ax.set_ylabel(f"{q} - mean (px)")
        ax.legend(loc="best", fontsize=8)
    labels = [f"{n}\n{d}" if d else n for n, d in zip(h.sessions, h.dates, strict=True)]
    axes[-1].set_xticks(x, labels, fontsize=7, rotation=30)
    fig.suptitle(f"lens {h.lens}: {h.verdict} (bars k = {K_BAND:g})")
    fig.tight_layout()
    with fileio.atomic_path(path, ".png") as tmp:
        fig.savefig(tmp, dpi=100)
    plt.close(fig)


def captured_date(cal: handover.LineCalibration) -> str:
    """session.yaml's `captured` of a session's calibration ("" where not stated or the
    session.yaml its provenance names is not found)."""
    from linecal import session

    path = Path(cal.path)
    prov = handover.provenance_of(path)
    for row in prov.get("inputs", []):
        if row["name"] != "session_yaml":
            continue
        rec = Path(row["path"])
        for c in [rec, Path.cwd() / rec, *(d / rec for d in path.resolve().parents)]:
            if c.is_file():
                value = session.read_session_meta(c).get("captured")
                return "" if value is None else str(value)
    return ""


def results_histories(results_dir, lens: str | None = None) -> list[LensHistory]:
    """`lens_history` of every lens label (or `lens`) under results_dir/sessions, from the
    calibration.yaml files with a recommended result (the others are left out)."""
    import logging

    found = sorted(Path(results_dir, "sessions").rglob("calibration.yaml"))
    by_lens: dict[str, list] = {}
    for path in found:
        try:
            cal = handover.load(path)
        except LinecalError as e:
            logging.getLogger("linecal").warning("left out: %s", e)
            continue
        if lens is None or cal.lens == lens:
            by_lens.setdefault(cal.lens, []).append((cal, captured_date(cal)))
    if not by_lens:
        raise LinecalError(
            results_dir,
            "no calibration.yaml with a recommended result" + (f" of lens {lens}" if lens else ""),
            "run the workflow first (make run), or name another results folder or lens",
        )
    return [
        lens_history([c for c, _ in rows], [d for _, d in rows])
        for _, rows in sorted(by_lens.items())
    ]


def draw_diff(d: dict, path, title: str) -> None:
    """The projection difference across the line with its k = 2 band."""
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    from linecal import fileio

    fig, ax = plt.subplots(figsize=(7, 3))
    u, v, s = d["u_px"], d["diff_px"], d["sigma_px"]
    ax.fill_between(u, -K_BAND * s, K_BAND * s, color="0.85", label=f"k = {K_BAND:g}")
    ax.plot(u, v, label="u_B - u")
    ax.set_xlabel("u (px)")
    ax.set_ylabel("projection difference (px)")
    ax.set_title(title, fontsize=9)
    ax.legend(fontsize=8)
    fig.tight_layout()
    with fileio.atomic_path(path, ".png") as tmp:
        fig.savefig(tmp, dpi=100)
    plt.close(fig)


# --- drift as a workflow result: one lens label's history and diffs ------------------

DRIFT_FILES = {"history": "history.png", "diff": "diff.png", "summary": "drift.json"}


def _finite_or_none(value):
    """JSON has no NaN: a non-finite float as null, containers walked."""
    if isinstance(value, float):
        return value if math.isfinite(value) else None
    if isinstance(value, dict):
        return {k: _finite_or_none(v) for k, v in value.items()}
    if isinstance(value, list | tuple):
        return [_finite_or_none(v) for v in value]
    return value


def lens_diffs(cals_in_order) -> list[dict]:
    """`projection_diff` of each later calibration against the first (`cals_in_order`:
    a LensHistory's order), each with its largest |diff| and largest |diff| / sigma."""
    ref = cals_in_order[0]
    out = []
    for cal in cals_in_order[1:]:
        d = projection_diff(ref, cal)
        z = np.abs(d["diff_px"]) / np.where(d["sigma_px"] > 0, d["sigma_px"], np.inf)
        out.append(
            {
                "session": cal.name,
                "against": ref.name,
                "max_abs_diff_px": float(np.max(np.abs(d["diff_px"]))),
                "max_sigmas": float(np.max(z)),
                "at_u_px": float(d["u_px"][int(np.argmax(z))]),
                "rotation_deg": float(d["rotation_deg"]),
                "covariances": [ref.covariance_source, cal.covariance_source],
                "curve": d,
            }
        )
    return out


def draw_lens_diffs(lens: str, diffs: list[dict], dates: dict, path) -> None:
    """Each later session's projection difference against the lens's first across the
    line, the newest pair's k = 2 band shaded."""
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    from linecal import fileio

    fig, ax = plt.subplots(figsize=(7, 3.2))
    if diffs:
        newest = diffs[-1]["curve"]
        band = K_BAND * newest["sigma_px"]
        ax.fill_between(newest["u_px"], -band, band, color="0.85", label=f"k = {K_BAND:g}, newest")
        for d in diffs:
            when = dates.get(d["session"]) or ""
            ax.plot(d["curve"]["u_px"], d["curve"]["diff_px"], lw=1, label=f"{d['session']} {when}")
        ref = diffs[0]["against"]
        title = f"lens {lens}: each session against {ref} {dates.get(ref) or ''} (A turned)"
    else:
        ax.text(0.5, 0.5, "one session: nothing to compare", ha="center", transform=ax.transAxes)
        title = f"lens {lens}"
    ax.axhline(0.0, color="0.5", lw=0.8)
    ax.set_xlabel("u (px)")
    ax.set_ylabel("u_B - u (px)")
    ax.set_title(title, fontsize=9)
    if diffs:
        ax.legend(fontsize=7, loc="best")
    fig.tight_layout()
    with fileio.atomic_path(path, ".png") as tmp:
        fig.savefig(tmp, dpi=100)
    plt.close(fig)


def write_lens_drift(calibrations, session_yamls, outputs, inputs=None) -> LensHistory | None:
    """One lens label's drift (rule drift): `calibrations` its sessions' calibration.yaml
    (their fits' intrinsics_covariance.json beside them), `session_yamls` theirs (for
    `captured`, same order), `outputs` {DRIFT_FILES key: path}; each output with a
    provenance sidecar of `inputs` (default: both lists). The verdict is in drift.json
    and the history figure's title. A label whose every session failed gets its files as
    failure results (`_write_failed_drift`) and None: the other labels' job goes on."""
    import json

    from linecal import fileio, provenance, session
    from linecal.workflow import failure

    record = inputs or {
        "calibrations": list(calibrations),
        "intrinsics_covariances": [
            q for c in calibrations if (q := Path(c).parent / handover.FIT_COVARIANCE).is_file()
        ],
        "session_yamls": list(session_yamls),
    }
    prov = provenance.record("drift", record)
    # a failed session (its calibration.yaml a failure result) has no point in the history
    kept = [(c, y) for c, y in zip(calibrations, session_yamls, strict=True)]
    kept = [(c, y) for c, y in kept if failure.read(c) is None]
    if not kept:  # failure as data: the label's files say so, the other labels go on
        _write_failed_drift(calibrations, outputs, prov)
        return None
    cals = [handover.load(c, exported=False) for c, _ in kept]
    dates = []
    for _, y in kept:
        value = session.read_session_meta(y).get("captured")
        dates.append("" if value is None else str(value))
    h = lens_history(cals, dates)
    by_name = {c.name: c for c in cals}
    diffs = lens_diffs([by_name[n] for n in h.sessions])
    when = dict(zip(h.sessions, h.dates, strict=True))
    draw_history(h, outputs["history"])
    draw_lens_diffs(h.lens, diffs, when, outputs["diff"])
    doc = {
        "lens": h.lens,
        "verdict": h.verdict,
        "history": h.to_dict(),
        "reference": h.sessions[0],
        "diffs": [
            {k: v for k, v in d.items() if k != "curve"} | {"captured": when[d["session"]]}
            for d in diffs
        ],
    }
    text = json.dumps(_finite_or_none(fileio.to_plain(doc)), indent=1) + "\n"
    fileio.write_text_atomic(outputs["summary"], text)
    for key in DRIFT_FILES:
        provenance.write_sidecar(outputs[key], prov)
    return h


def _write_failed_drift(calibrations, outputs, prov) -> None:
    """A lens label whose every session failed: drift.json a failure result (status
    failed, the fix), its figures saying why; each with its provenance."""
    from linecal import provenance
    from linecal.failresult import Failure
    from linecal.plots.figures import failed_figure
    from linecal.workflow import failure

    failed = Failure(
        "drift",
        str(calibrations[0]) if calibrations else None,
        "every session of this lens label failed: no history to draw",
        "fix the sessions' failures (results/tables/failed_sessions.csv), then run again",
    )
    for key in DRIFT_FILES:
        if key == "summary":
            failure.form(outputs[key])(outputs[key], failed, prov, None)
        else:
            failed_figure(outputs[key], "drift: no result", [failed.sentence(), failed.fix])
            provenance.write_sidecar(outputs[key], prov)


def lens_groups(data_dir, sessions, known=None) -> dict[str, list[str]]:
    """{lens label: its session paths, in order} (what drift groups by): the label from
    `known` ({session: label}, e.g. the simulator's sessions not written yet), else
    session.yaml's `lens` (parsed and checked once per run for the same bytes:
    linecal.sessionmeta); a session whose session.yaml cannot be read is left out (its
    own stages say why)."""
    from linecal import session

    groups: dict[str, list[str]] = {}
    for s in sessions:
        label = (known or {}).get(s)
        if label is None:
            try:
                label = str(session.read_session_meta(Path(data_dir, s, "session.yaml"))["lens"])
            except (LinecalError, OSError, KeyError):
                continue
        groups.setdefault(label, []).append(s)
    return dict(sorted(groups.items()))
