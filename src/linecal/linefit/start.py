"""Where the fit starts: fx and u0 from the tracked edges alone (no crossings, no paper).

    start = fit_start(problem, meta, initial)   # FitStart: fx_px, u0_px, source, notes
    start = track_start(problem, meta)          # from the tracks alone
    u_mid_px, rate_px = edge_rates(problem)  # |du/dpan| between successive captures

An edge tracked through the sweep moves across the line at the rate

    |du/dphi| = fx (1 + x^2) x_d'(x),    x_d' = 1 + 3 k1 x^2 + 5 k2 x^4

(eq. 15 with x = tan(beta - phi)): an even function of x, smallest (fx) where
x = 0, i.e. at u = u0. Over the sensor it is close to the parabola
fx + (1 + 3 k1) (u - u0)^2 / fx (exact for a pinhole), so a fit of the rate
between successive captures against their mean position, even in u - u0
(quartic, for wide fields) with u0 searched over the sensor, gives fx (the
value at the vertex) and u0 (the vertex). Where the field is too narrow for
the vertex to be placed on the sensor, u0 starts at the image centre and fx is
the rate there. A projection-centre offset c scales the rate by ~(1 + c_z / D):
the start is that close, and stage A and B take it from there.

The nominal focal length over the pixel pitch is the fallback only (catalog
lenses differ from it by up to 16 %), and a start far from it is noted.
"""

from __future__ import annotations

import math
from collections.abc import Mapping
from dataclasses import dataclass

import numpy as np

from linecal import lensmodel as lm
from linecal.errors import LinecalError

from .problem import Problem

MIN_RATES = 20  # successive-capture pairs needed for a start from the tracks
MAX_RATES = 20_000  # rate samples the vertex search uses (every n-th)
MAX_GAP = 2.5  # pairs further apart than this x the median pan step are not used


@dataclass(frozen=True)
class FitStart:
    """The fit's start: fx, u0 (px), k1, k2; where they came from ("tracks": the rates;
    "initial": given by the caller; "nominal": focal length over pitch, image centre),
    the nominal fx, the rate samples used, notes."""

    fx_px: float
    u0_px: float
    source: str
    nominal_fx_px: float
    n_rates: int
    notes: tuple[str, ...] = ()
    k1: float = 0.0
    k2: float = 0.0
    candidates: tuple[dict, ...] = ()  # every start tried (`fit.choose_start`), if several

    def to_dict(self) -> dict:
        out = {
            "source": self.source,
            "fx_px": float(self.fx_px),
            "u0_px": float(self.u0_px),
            "k1": float(self.k1),
            "k2": float(self.k2),
            "nominal_fx_px": float(self.nominal_fx_px),
            "n_rates": int(self.n_rates),
            "notes": list(self.notes),
        }
        if self.candidates:
            out["candidates"] = [dict(c) for c in self.candidates]
        return out

    def sane(self, pixels: int) -> str:
        """Why this start is not worth a fit ('' if it is): u0 off the sensor, or fx
        beyond a factor 2 of the nominal focal length."""
        if not (math.isfinite(self.fx_px) and math.isfinite(self.u0_px)):
            return "not finite"
        if not 0.0 <= self.u0_px <= pixels - 1:
            return f"u0 {self.u0_px:.1f} px is off the sensor (0-{pixels - 1})"
        if not self.nominal_fx_px / 2 <= self.fx_px <= 2 * self.nominal_fx_px:
            return f"fx {self.fx_px:.1f} px is beyond 2x the nominal {self.nominal_fx_px:.1f} px"
        return ""


def nominal_fx_px(meta: Mapping) -> float:
    """The nominal focal length over the pixel pitch (px)."""
    pitch_mm = float(meta["sensor"]["pixel_pitch_um"]) / 1000
    return float(meta["nominal_focal_length_mm"]) / pitch_mm


def image_centre_px(problem: Problem, meta: Mapping) -> float:
    """sensor.image_center_px, or the middle of the line."""
    return float(meta["sensor"].get("image_center_px", (problem.pixels - 1) / 2))


def edge_rates(problem: Problem):
    """(u_mid_px, rate_px): per pair of successive captures of one edge (no gap over
    MAX_GAP x the median pan step), their mean position and -du/dpan (px per rad of
    pan reading; positive in the session format's sign convention)."""
    order = np.lexsort((problem.reading_deg, problem.obs_edge))
    edge = problem.obs_edge[order]
    u = problem.u_px[order]
    pan = np.radians(problem.reading_deg[order])
    dpan, du = np.diff(pan), np.diff(u)
    ok = (edge[1:] == edge[:-1]) & (dpan > 0)
    if not ok.any():
        return np.zeros(0), np.zeros(0)
    ok &= dpan <= MAX_GAP * np.median(dpan[ok])
    return 0.5 * (u[1:] + u[:-1])[ok], -(du[ok] / dpan[ok])


def _robust_polyfit(t: np.ndarray, y: np.ndarray, powers):
    """Least squares of y on t**powers, three rounds dropping points beyond 5 robust
    sigmas (tracking slips, pan errors): (coefficients, inlier mask)."""
    A = np.stack([t**p for p in powers], axis=1)
    keep = np.ones(t.size, dtype=bool)
    for _ in range(3):
        coef = np.linalg.lstsq(A[keep], y[keep], rcond=None)[0]
        r = y - A @ coef
        mad = 1.4826 * np.median(np.abs(r[keep] - np.median(r[keep])))
        keep = np.abs(r) <= 5 * max(mad, 1e-12)
    return coef, keep


def _even_fit(t: np.ndarray, y: np.ndarray, t0: float):
    """Least squares of y on 1, (t - t0)^2, (t - t0)^4: (coefficients, residual sum)."""
    d2 = (t - t0) ** 2
    A = np.stack([np.ones_like(t), d2, d2 * d2], axis=1)
    Aty = A.T @ y
    coef = np.linalg.solve(A.T @ A, Aty)
    return coef, float(y @ y - coef @ Aty)


def _vertex(u_mid, rate, centre, half):
    """(fx, u0) where the rate, an even function of u - u0 (quartic), is smallest;
    None where the field is too narrow to place it on the sensor."""
    step = max(1, rate.size // MAX_RATES)  # a start needs no more
    t, rate = (u_mid[::step] - centre) / half, rate[::step]
    p, keep = _robust_polyfit(t, rate, (0, 1, 2))
    if p[2] <= 0 or abs(p[1] / (2 * p[2])) > 1:
        return None
    t, y = t[keep], rate[keep]
    grid = np.linspace(-1, 1, 41)
    best = int(np.argmin([_even_fit(t, y, g)[1] for g in grid]))
    lo, hi = grid[max(best - 1, 0)], grid[min(best + 1, grid.size - 1)]
    for _ in range(30):  # golden section on the residual sum
        a, b = hi - 0.618 * (hi - lo), lo + 0.618 * (hi - lo)
        if _even_fit(t, y, a)[1] < _even_fit(t, y, b)[1]:
            hi = b
        else:
            lo = a
    t0 = 0.5 * (lo + hi)
    return _even_fit(t, y, t0)[0][0], centre + half * t0


def fit_start(problem: Problem, meta: Mapping, initial: Mapping | None = None) -> FitStart:
    """The start: `initial` (fx_px, u0_px and optionally k1, k2, e.g. a paper block)
    where it has finite fx_px and u0_px, else `track_start`."""
    values = {k: (initial or {}).get(k) for k in ("fx_px", "u0_px", *lm.EQ15_DISTORTION)}
    try:
        fx, u0, k1, k2 = (float(values[k] or 0.0) for k in values)
    except (TypeError, ValueError):
        fx = u0 = math.nan
    if not (math.isfinite(fx) and math.isfinite(u0) and fx > 0):
        return track_start(problem, meta)
    k1, k2 = (k if math.isfinite(k) else 0.0 for k in (k1, k2))
    return FitStart(fx, u0, "initial", nominal_fx_px(meta), 0, (), k1, k2)


def start_candidates(problem: Problem, meta: Mapping, initial: Mapping | None) -> list[FitStart]:
    """The starts worth a stage A, in order of preference: `initial` (when it has finite
    fx_px and u0_px), the tracks' rates (`track_start`), the nominal focal length at the
    image centre; each only once (a start within 1 % in fx and 2 px in u0 of an earlier
    one is the same start)."""
    out: list[FitStart] = []
    if initial is not None:
        given = fit_start(problem, meta, initial)
        if given.source == "initial":
            out.append(given)
    tracks = track_start(problem, meta)
    out.append(tracks)
    nominal = nominal_fx_px(meta)
    out.append(FitStart(nominal, image_centre_px(problem, meta), "nominal", nominal, 0))
    unique: list[FitStart] = []
    for s in out:
        if not any(
            abs(s.fx_px - t.fx_px) <= 0.01 * t.fx_px and abs(s.u0_px - t.u0_px) <= 2.0
            for t in unique
        ):
            unique.append(s)
    return unique


def track_start(problem: Problem, meta: Mapping) -> FitStart:
    """fx and u0 (px) from the rate at which the tracked edges cross the line."""
    nominal = nominal_fx_px(meta)
    centre = image_centre_px(problem, meta)
    u_mid, rate = edge_rates(problem)
    if rate.size < MIN_RATES:
        note = f"only {rate.size} successive-capture pairs: fx starts at the nominal value"
        return FitStart(nominal, centre, "nominal", nominal, int(rate.size), (note,))
    if np.median(rate) <= 0:
        raise LinecalError(
            None,
            "the tracked edges move toward larger u as pan_deg increases: the opposite of "
            "the session format's pan sign (a positive pan turns the view toward +u)",
            "negate pan_deg in turntable.vnl (or mirror the captures) and rerun the edge stage",
        )
    half = max((problem.pixels - 1) / 2, 1.0)
    notes = []
    vertex = _vertex(u_mid, rate, centre, half)
    if vertex is None:
        fx = float(_robust_polyfit((u_mid - centre) / half, rate, (0, 2))[0][0])
        u0 = centre
        notes.append("field too narrow to place u0 from the tracks: it starts at the centre")
    else:
        fx, u0 = (float(v) for v in vertex)
    if not (nominal / 3 < fx < 3 * nominal) or not math.isfinite(fx):
        notes.append(
            f"fx from the tracks ({fx:.1f} px) is far from the nominal focal length "
            f"({nominal:.1f} px): check nominal_focal_length_mm and pixel_pitch_um"
        )
        if not (math.isfinite(fx) and fx > 0):
            return FitStart(nominal, centre, "nominal", nominal, int(rate.size), tuple(notes))
    return FitStart(fx, u0, "tracks", nominal, int(rate.size), tuple(notes))
