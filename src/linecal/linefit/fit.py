"""`fit_session`: the fit as a sequence of named stages on (problem, layout, state).

    fit = fit_session(obs, meta, FitSettings(), initial=paper_block)

Stages (the package docstring says why): the initial state; stage A (the
paper's parameters and the bearings, c = 0, iid noise, gross outliers out);
the held globals (observability); stage B0 (which psi_s are free); stage B
(the full model, outliers re-decided each round); the result.
"""

from __future__ import annotations

import math
import time
from collections.abc import Mapping
from dataclasses import dataclass, replace

import numpy as np

from linecal import lensmodel as lm

from .layout import Layout, layout
from .noise import active_observations, noise_estimate, noise_within_captures, outliers
from .normal import normal_equations
from .observability import (
    choose_held,
    hold_candidates,
    observable_psi,
    offset_free,
    sensitivities,
    settings_held,
)
from .problem import FitState, Problem, intrinsics, project
from .result import LineFit, distortion_band, stripe_report
from .settings import FitSettings
from .solvers import levenberg_marquardt, trf

# Stage A fits these globals only (the paper's parameters), with c = 0.
STAGE_A_GLOBALS = ("fx", "u0", "k1", "k2")


def initial_globals(problem: Problem, meta: Mapping, initial: Mapping | None) -> np.ndarray:
    """Globals to start from: `initial` (fx_px, u0_px and optionally k1, k2: the paper's
    solution) when it has finite fx_px and u0_px, else the nominal focal length over
    the pixel pitch and the sensor's centre; everything else 0."""
    gi = problem.global_index
    g = np.zeros(len(problem.names))
    if initial and all(np.isfinite(float(initial.get(k, np.nan))) for k in ("fx_px", "u0_px")):
        g[gi["fx"]] = float(initial["fx_px"])
        g[gi["u0"]] = float(initial["u0_px"])
        g[gi["k1"]] = float(initial.get("k1") or 0.0)
        g[gi["k2"]] = float(initial.get("k2") or 0.0)
    else:
        pitch_mm = float(meta["sensor"]["pixel_pitch_um"]) / 1000
        g[gi["fx"]] = float(meta["nominal_focal_length_mm"]) / pitch_mm
        g[gi["u0"]] = float(meta["sensor"].get("image_center_px", (problem.pixels - 1) / 2))
    return g


def initial_bearings(problem: Problem, g: np.ndarray):
    """Bearings beta_e (rad) by back-projection with c = 0 (beta = atan x(u) + phi,
    median per edge), and psi_s (rad) facing the middle of its edges: (beta, psi)."""
    fx, u0, k1, k2 = (g[problem.global_index[n]] for n in ("fx", "u0", "k1", "k2"))
    try:
        x = lm.unproject_u(problem.u_px, fx, u0, k1, k2)
    except ValueError:
        x = lm.unproject_u(problem.u_px, fx, u0)
    b = np.arctan(x) + problem.pan_rad
    order = np.argsort(problem.obs_edge, kind="stable")
    starts = np.searchsorted(problem.obs_edge[order], np.arange(1, problem.n_edges))
    beta = np.array([np.median(v) for v in np.split(b[order], starts)])
    return beta, facing_middle(problem, beta)


def facing_middle(problem: Problem, beta: np.ndarray) -> np.ndarray:
    """psi_s (rad) of each stripe: the normal toward the middle of its edges' bearings."""
    return np.array(
        [
            0.5 * (beta[problem.edge_stripe == i].min() + beta[problem.edge_stripe == i].max())
            for i in range(problem.n_stripes)
        ]
    )


def initial_state(problem: Problem, meta: Mapping, initial: Mapping | None) -> FitState:
    """The start: `initial_globals`, `initial_bearings`, no pan errors, sigma_u 1 px."""
    g = initial_globals(problem, meta, initial)
    beta, psi = initial_bearings(problem, g)
    delta = np.zeros(problem.n_captures)
    return FitState(g=g, psi=psi, beta=beta, delta=delta, sigma_u_px=1.0, psi_prior=psi)


def stage_a(problem: Problem, state: FitState, settings: FitSettings):
    """fx, u0, k1, k2 and the bearings by trf, c = 0, psi held, iid noise; gross outliers
    (4 k sigma) out. Returns (state, outlier mask, active mask): the state with
    sigma_u from the residuals within captures and psi_s (and its prior) facing the
    middle of the fitted bearings."""
    free = np.isin(problem.names, STAGE_A_GLOBALS)
    min_obs = settings.min_edge_observations
    outlier = np.zeros(problem.n_obs, dtype=bool)
    for _ in range(2):  # gross outliers only (4 k sigma): stage B re-decides from all
        active, edge_ok = active_observations(problem, outlier, min_obs)
        lay = layout(problem, free, False, False, active)
        state = trf(problem, lay, state, settings.max_nfev).state
        new = outliers(problem, state, active, edge_ok, 4 * settings.outlier_k)
        if np.array_equal(new, outlier):
            break
        outlier = new
    active, _ = active_observations(problem, outlier, min_obs)
    sigma_u = noise_within_captures(problem, layout(problem, free, False, False, active), state)
    # psi_s faces the middle of its edges: from stage A's bearings, not the start's
    # (with the nominal focal length as the start those are scaled by its error)
    psi = facing_middle(problem, state.beta)
    return replace(state, sigma_u_px=sigma_u, psi=psi, psi_prior=psi), outlier, active


def held_globals(problem: Problem, state: FitState, active, settings: FitSettings, fx0: float):
    """{name: reason} of the globals stage B holds: by the settings or the missing
    board distance, then those the data cannot fix (at `state`, psi held, pan errors as
    modelled, every candidate at 0: over a narrow field stage A's c = 0 model drives
    the weak ones, e.g. k2, to values that change what the data fix); fx0 (px) scales
    fx's plausible range."""
    fixed = settings_held(problem, settings)
    stage_a_free = np.isin(problem.names, STAGE_A_GLOBALS)
    base = layout(problem, stage_a_free, False, problem.has_pan_errors, active)
    candidates = hold_candidates(problem, settings)
    neutral = replace(state, g=np.where(np.isin(problem.names, candidates), 0.0, state.g))
    return {**fixed, **choose_held(problem, neutral, base, candidates, fixed, settings, fx0)}


def stage_b0(problem: Problem, state: FitState, g_free, active, settings: FitSettings):
    """Which psi_s stage B frees (`observable_psi`), after (with an offset free) two
    iterations of c with psi held and iid noise: c's size is all psi's question needs.
    Returns (state, psi_free mask)."""
    if offset_free(problem, g_free):
        lay = layout(problem, g_free, False, False, active)
        state = levenberg_marquardt(problem, lay, state, 2).state
    return state, observable_psi(problem, g_free, active, state, settings.psi_hold_ratio)


@dataclass(frozen=True, eq=False)
class StageB:
    """Stage B's end: the state and layout of its last round, that round's outlier and
    edge-seen masks (over all observations), the solver's verdict, and whether the
    outliers and sigma_u settled within max_outlier_rounds."""

    state: FitState
    layout: Layout
    outlier: np.ndarray
    edge_ok: np.ndarray
    converged: bool
    message: str
    settled: bool


def stage_b(problem: Problem, state: FitState, g_free, psi_free, outlier, settings) -> StageB:
    """The full model by Levenberg-Marquardt; each round re-decides the outliers from
    all observations and re-estimates sigma_u, until neither changes."""
    converged, message, settled = False, "", False
    for _ in range(settings.max_outlier_rounds):
        active, edge_ok = active_observations(problem, outlier, settings.min_edge_observations)
        lay = layout(problem, g_free, psi_free, problem.has_pan_errors, active)
        solved = levenberg_marquardt(problem, lay, state, settings.max_iterations)
        state, converged, message = solved.state, solved.converged, solved.message
        sigma_new = noise_estimate(problem, lay, state)
        new = outliers(problem, state, active, edge_ok, settings.outlier_k)
        stable = np.array_equal(new, outlier) and abs(sigma_new / state.sigma_u_px - 1) < 0.1
        state = replace(state, sigma_u_px=sigma_new)
        if stable:
            settled = True
            break
        outlier = new
    return StageB(state, lay, outlier, edge_ok, converged, message, settled)


def fit_session(
    obs: Mapping,
    meta: Mapping,
    settings: FitSettings | None = None,
    initial: Mapping | None = None,
    progress=None,
) -> LineFit:
    """Fit the line-camera model to every observation of a session; returns a LineFit.

    obs: columns row, stripe, edge, pan_deg, u_px (arrays); meta: session.yaml
    contents; initial: the paper's solution (fx_px, u0_px, k1, k2) or None;
    progress: a callable taking one line of text per stage.
    """
    t0 = time.perf_counter()
    settings = settings or FitSettings()
    say = progress or (lambda _line: None)
    problem = Problem.from_session(obs, meta, settings)
    state = initial_state(problem, meta, initial)
    fx0 = float(state.g[problem.global_index["fx"]])
    say(f"stage A: intrinsics and bearings, {len(obs['u_px'])} observations")
    state, outlier, active = stage_a(problem, state, settings)
    held = held_globals(problem, state, active, settings, fx0)
    g_free = np.array([n not in held for n in problem.names])
    state = replace(state, g=np.where(g_free, state.g, 0.0))  # held at 0, not stage A's value
    state, psi_free = stage_b0(problem, state, g_free, active, settings)
    say(f"stage B: the full model, held: {', '.join(sorted(held)) or 'nothing'}")
    end = stage_b(problem, state, g_free, psi_free, outlier, settings)
    return _line_fit(problem, end, held, settings, t0)


def _notes(problem: Problem, end: StageB) -> list[str]:
    notes = []
    psi_free = end.layout.psi_free
    if not np.all(psi_free):
        notes.append(
            f"psi held for {int((~psi_free).sum())} of {problem.n_stripes} stripes: the data "
            "do not fix it (it acts only through the projection-centre offset)"
        )
    if not end.settled:
        notes.append("outlier rejection did not settle within max_outlier_rounds")
    if problem.accuracy_deg is None:
        notes.append("no turntable.accuracy_deg: random pan errors are not modelled")
    return notes


def _rejected(problem: Problem, end: StageB, residual_px: np.ndarray) -> list[dict]:
    """The observations stage B's last round did not use, and why."""
    out = []
    for i in np.flatnonzero(~end.layout.active_mask):
        stripe, edge = problem.edge_keys[problem.obs_edge[i]]
        outlier = end.outlier[i] and end.edge_ok[i]
        out.append(
            {
                "row": int(problem.capture_rows[problem.obs_capture[i]]),
                "stripe": int(stripe),
                "edge": int(edge),
                "residual_px": float(residual_px[i]),
                "reason": "outlier" if outlier else "edge seen too few times",
            }
        )
    return out


def _line_fit(problem: Problem, end: StageB, held, settings: FitSettings, t0: float) -> LineFit:
    """The LineFit of stage B's end: covariance with the final sigma_u, reports."""
    lay, state, g = end.layout, end.state, end.state.g
    cov_red = normal_equations(problem, lay, state).covariance()
    free_names = list(lay.free_names)
    cov = cov_red[: lay.col_psi, : lay.col_psi]
    sigmas = dict.fromkeys(problem.names)
    sigmas.update({n: float(math.sqrt(cov[i, i])) for i, n in enumerate(free_names)})
    u_fit, p_cam = project(problem, state, np.arange(problem.n_obs))
    resid = problem.u_px - u_fit
    active = lay.active_mask
    return LineFit(
        lensmodel=problem.lensmodel,
        intrinsics=intrinsics(problem, g),
        names=list(problem.names),
        values={n: float(g[i]) for i, n in enumerate(problem.names)},
        sigmas=sigmas,
        held=held,
        sensitivities=sensitivities(problem, lay, state),
        free_names=free_names,
        covariance=cov,
        distance_mm=problem.distance_mm,
        accuracy_deg=problem.accuracy_deg,
        periods_deg=list(problem.periods_deg),
        noise_px=state.sigma_u_px,
        rms_px=float(np.sqrt(np.mean(resid[active] ** 2))),
        n_observations=problem.n_obs,
        n_used=int(active.sum()),
        rejected=_rejected(problem, end, resid),
        stripes=stripe_report(problem, lay, state, cov_red),
        distortion_band=distortion_band(problem, g, free_names, cov, settings.band_points),
        converged=bool(end.converged),
        message=str(end.message),
        runtime_s=time.perf_counter() - t0,
        u_fit_px=u_fit,
        residual_px=resid,
        rejected_mask=~active,
        p_cam=p_cam,
        notes=_notes(problem, end),
        psi_free=[bool(v) for v in lay.psi_free],
    )
