"""`fit_observations`: the fit as a sequence of named stages on (problem, layout, state).

    fit = fit_observations(obs, meta, settings, held=...)  # one fit, no cross-validation

Stages (the package docstring says why): the start (`start.fit_start`: the
rates of the tracked edges, or a given `initial`); stage A (the paper's
parameters and the bearings, c = 0, iid noise, gross outliers out); the held
globals (observability); stage B0 (the offset with psi held; are psi_s
free?); the global search over the board yaw where it is poorly fixed
(`search.yaw_search`); stage B (the full model, outliers re-decided each
round); the result. `crossval.fit_session` adds the split-half cross-validation.
"""

from __future__ import annotations

import math
import time
from collections.abc import Mapping
from dataclasses import dataclass, replace

import numpy as np

from linecal import lensmodel as lm
from linecal.errors import LinecalError
from linecal.head import as_pan_over_tilt
from linecal.headbound import HeadBound

from .layout import Layout, layout
from .noise import active_observations, noise_estimate, noise_within_captures, outliers
from .normal import inv_spd
from .observability import (
    allowance_shapes_deg,
    choose_held,
    gauss_newton_globals,
    global_information,
    hold_candidates,
    linear_responses,
    observable_psi,
    offset_free,
    offset_weight,
    plausible_ranges,
    sensitivities,
    settings_held,
    systematic_responses,
)
from .problem import ROLL, TILT_OFFSET, FitState, Problem, intrinsics, project
from .result import LineFit, distortion_band, stripe_report
from .search import needs_search, polished, subsample, yaw_search
from .settings import FitSettings, for_session
from .solvers import levenberg_marquardt
from .start import FitStart, fit_start, start_candidates

# Stage A fits these globals only (the paper's parameters), with c = 0.
STAGE_A_GLOBALS = ("fx", "u0", *lm.EQ15_DISTORTION)
START_COST_MARGIN = 0.9  # a later start must lower stage A's cost by 10 % to win
SIGMA_U_SETTLED = 0.1  # sigma_u within 10 % of the one a solve weighed with: settled


def initial_globals(problem: Problem, meta: Mapping, initial: Mapping | None) -> np.ndarray:
    """Globals to start from (`start_globals` of `start.fit_start`): `initial` (fx_px,
    u0_px, optionally k1, k2) when it has finite fx_px and u0_px, else fx and u0 from
    the rates of the tracked edges; everything else 0."""
    return start_globals(problem, fit_start(problem, meta, initial))


def start_globals(problem: Problem, start: FitStart) -> np.ndarray:
    """The globals of `start`: fx, u0, k1, k2 as it says, everything else 0."""
    gi = problem.global_index
    g = np.zeros(len(problem.names))
    g[gi["fx"]], g[gi["u0"]] = start.fx_px, start.u0_px
    g[gi["k1"]], g[gi["k2"]] = start.k1, start.k2
    return g


def initial_bearings(problem: Problem, g: np.ndarray):
    """Bearings beta_e (rad) by back-projection with c = 0 (beta = atan x(u) + phi,
    median per edge), and psi_s (rad) facing the middle of its edges: (beta, psi)."""
    fx, u0, k1, k2 = (g[problem.global_index[n]] for n in ("fx", "u0", "k1", "k2"))
    try:
        x = lm.unproject_u(problem.u_px, fx, u0, k1, k2)
    except ValueError:
        x = lm.unproject_u(problem.u_px, fx, u0)
    beta = median_per(problem.obs_edge, np.arctan(x) + problem.pan_rad, problem.n_edges)
    return beta, facing_middle(problem, beta)


def median_per(index: np.ndarray, values: np.ndarray, n: int) -> np.ndarray:
    """(n,) np.median of `values` over each value 0..n-1 of `index` (NaN where none), with
    one sort instead of a median per group; the same numbers (the middle value, or the
    mean of the two middle ones). Non-finite values: a median per group."""
    counts = np.bincount(index, minlength=n)
    if not np.all(np.isfinite(values)) or not np.all(counts):
        order = np.argsort(index, kind="stable")
        starts = np.searchsorted(index[order], np.arange(1, n))
        with np.errstate(invalid="ignore"):
            groups = np.split(values[order], starts)
            return np.array([np.median(v) if v.size else np.nan for v in groups])
    v = _sorted_per(index, values)
    starts = np.concatenate([[0], np.cumsum(counts)[:-1]])
    return 0.5 * (v[starts + (counts - 1) // 2] + v[starts + counts // 2])


def _sorted_per(index: np.ndarray, values: np.ndarray) -> np.ndarray:
    """values[np.lexsort((values, index))] of finite values: the values by index, then
    value, as one sort of the int64 key index * n + (the value's rank). Where a value is 0
    (-0.0 and 0.0 tie but differ), lexsort itself: its ties keep their order."""
    n = values.size
    if np.any(values == 0) or int(index.max(initial=0)) >= np.iinfo(np.int64).max // max(n, 1):
        return values[np.lexsort((values, index))]
    by_value = np.argsort(values)  # ties are equal doubles (no 0): any order of them
    rank = np.empty(n, np.int64)
    rank[by_value] = np.arange(n)
    return values[by_value][np.sort(index * n + rank) % n]


def facing_middle(problem: Problem, beta: np.ndarray) -> np.ndarray:
    """psi_s (rad) of each stripe: the normal toward the middle of its edges' bearings."""
    return np.array(
        [
            0.5 * (beta[problem.edge_stripe == i].min() + beta[problem.edge_stripe == i].max())
            for i in range(problem.n_stripes)
        ]
    )


def initial_state(
    problem: Problem, meta: Mapping, initial: Mapping | None, start: FitStart | None = None
) -> FitState:
    """The start (`start`, else `fit_start`): its globals, `initial_bearings`, no pan
    errors, sigma_u 1 px."""
    g = start_globals(problem, start or fit_start(problem, meta, initial))
    beta, psi = initial_bearings(problem, g)
    delta = np.zeros(problem.n_captures)
    return FitState(g=g, psi=psi, beta=beta, delta=delta, sigma_u_px=1.0, psi_prior=psi)


def stage_a(problem: Problem, state: FitState, settings: FitSettings):
    """fx, u0, k1, k2 and the bearings (Gauss-Newton), c = 0, psi held, iid noise, on
    every n-th capture (stage_a_max_observations: a start needs no more), then every
    bearing by back-projection; gross outliers (4 k sigma) out of all observations.
    Returns (state, outlier mask, active mask): the state with sigma_u from the
    residuals within captures and psi_s (and its prior) facing the middle of the
    fitted bearings."""
    free = np.isin(problem.names, STAGE_A_GLOBALS)
    min_obs = settings.min_edge_observations
    outlier = np.zeros(problem.n_obs, dtype=bool)
    for _ in range(2):  # gross outliers only (4 k sigma): stage B re-decides from all
        active, edge_ok = active_observations(problem, outlier, min_obs)
        used, _ = active_observations(
            problem, ~subsample(problem, active, settings.stage_a_max_observations), min_obs
        )
        lay = layout(problem, free, False, False, used)
        solved = levenberg_marquardt(problem, lay, state, settings.max_iterations)
        beta = np.where(
            lay.edge_used, solved.state.beta, initial_bearings(problem, solved.state.g)[0]
        )
        state = replace(solved.state, beta=beta)
        new = outliers(problem, state, active, edge_ok, 4 * settings.outlier_k)
        if np.array_equal(new, outlier):
            break
        outlier = new
    active, _ = active_observations(problem, outlier, min_obs)
    sigma_u = noise_within_captures(problem, lay, state, solved.normal)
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
    # the estimated shapes' amplitudes have their prior: free, and left out of the analysis
    known = fixed | dict.fromkeys(problem.shape_names, "estimated with its prior")
    return {**fixed, **choose_held(problem, neutral, base, candidates, known, settings, fx0)}


def stage_b0(problem: Problem, state: FitState, g_free, active, settings: FitSettings):
    """With an offset free: the full model with psi held (pan errors as modelled), the
    offset's significance at the noise of that model, and so whether psi_s is free
    (`observable_psi`, with the systematic allowance's shapes). Returns (state, psi_free
    mask, the solved psi-held model or None): stage B continues from it where psi stays
    held.

    The significance is taken where the psi-held model weighs its data with its own
    sigma_u (`reweighted`): stage A's sigma_u carries its misfit (the offset, a
    pan_over_tilt head's angles: stage A fits neither), and the offset of a solve
    weighed with it moves with a smooth turntable error further than the model's
    response at its own noise, which C_sys is (docs/benchmarks/accuracy.md "The psi_s
    decision and the allowance"). The state returned is the first solve's."""
    none = np.zeros(problem.n_stripes, dtype=bool)
    if not offset_free(problem, g_free):
        return state, none, None
    lay = layout(problem, g_free, False, problem.has_pan_errors, active)
    solved = levenberg_marquardt(problem, lay, state, settings.max_iterations)
    # stage A's sigma_u carries its c = 0 misfit (x2 at 35 mm)
    sigma_u = noise_estimate(problem, lay, solved.state, solved.normal)
    state = replace(solved.state, sigma_u_px=sigma_u)
    decided = reweighted(problem, lay, state, solved.state.sigma_u_px, settings)
    psi_free = observable_psi(
        problem,
        g_free,
        active,
        decided,
        settings.psi_free_offset_sigmas,
        settings.systematic_pan_shapes,
    )
    return state, psi_free, (None if psi_free.any() else solved)


def reweighted(problem: Problem, lay: Layout, state: FitState, weighed_px: float, settings):
    """`state` (sigma_u re-estimated after a solve weighed with weighed_px) solved again
    with its sigma_u until that settles (within SIGMA_U_SETTLED, at most
    max_outlier_rounds solves, stage B's rule): `state` itself where it already has."""
    for _ in range(settings.max_outlier_rounds):
        if abs(state.sigma_u_px / weighed_px - 1) < SIGMA_U_SETTLED:
            break
        solved = levenberg_marquardt(problem, lay, state, settings.max_iterations)
        weighed_px = solved.state.sigma_u_px
        state = replace(solved.state, sigma_u_px=noise_estimate(problem, lay, solved.state))
    return state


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


def stage_b(
    problem: Problem, state: FitState, g_free, psi_free, outlier, settings, first=None
) -> StageB:
    """The full model by Levenberg-Marquardt; each round re-decides the outliers from
    all observations and re-estimates sigma_u, until neither changes (sigma_u within
    10 % of the one the round's solve weighed with). first: a Solved of the first
    round's layout (stage B0's), used instead of solving it again."""
    converged, message, settled = False, "", False
    for _ in range(settings.max_outlier_rounds):
        active, edge_ok = active_observations(problem, outlier, settings.min_edge_observations)
        lay = layout(problem, g_free, psi_free, problem.has_pan_errors, active)
        solved = first or levenberg_marquardt(problem, lay, state, settings.max_iterations)
        first = None
        state, converged, message = solved.state, solved.converged, solved.message
        sigma_new = noise_estimate(problem, lay, state, solved.normal)
        new = outliers(problem, state, active, edge_ok, settings.outlier_k)
        settled_u = abs(sigma_new / state.sigma_u_px - 1) < SIGMA_U_SETTLED
        stable = np.array_equal(new, outlier) and settled_u
        state = replace(state, sigma_u_px=sigma_new)
        if stable:
            settled = True
            break
        outlier = new
    return StageB(state, lay, outlier, edge_ok, converged, message, settled)


def fit_observations(
    obs: Mapping,
    meta: Mapping,
    settings: FitSettings | None = None,
    initial: Mapping | None = None,
    held: Mapping[str, str] | None = None,
    progress=None,
) -> LineFit:
    """One fit of `obs` (no cross-validation): `fit_session`'s stages. held: the globals
    to hold at 0 ({name: reason}) instead of those the observability check picks.
    Raises LinecalError where the observations cannot give a result."""
    t0 = time.perf_counter()
    settings = settings or FitSettings()
    say = progress or (lambda _line: None)
    problem = Problem.from_session(obs, meta, settings)
    try:
        return _stages(problem, meta, settings, initial, held, say, t0)
    except np.linalg.LinAlgError as e:
        raise LinecalError(
            None,
            f"the fit's normal equations are singular ({e}): the observations do not fix "
            "every free parameter",
            "sweep the board across the whole sensor, with more stripes; or hold the offset "
            "(mrcal_fit: fit_axis_offset_z / fit_axis_offset_x: hold)",
        ) from None


def choose_start(problem: Problem, meta, settings: FitSettings, initial, say):
    """Stage A from every sane start (`start.start_candidates`), the one with the lowest
    cost kept: (start, stage A's state, outlier and active masks). The cost is the
    median |residual| over every observation after stage A (robust, and the same set
    of observations for every start: each start's stage A rejects its own outliers).
    A later start wins only with a cost below START_COST_MARGIN x the best so far (two
    starts that reach one minimum tie: the earlier, preferred one is kept). The start
    records every candidate, its cost or why it was not used."""
    tried, best = [], None
    for cand in start_candidates(problem, meta, initial):
        row = {"source": cand.source, "fx_px": float(cand.fx_px), "u0_px": float(cand.u0_px)}
        why = cand.sane(problem.pixels)
        if why:
            tried.append(row | {"used": False, "reason": why})
            continue
        say(
            f"start ({cand.source}): fx {cand.fx_px:.1f} px, u0 {cand.u0_px:.1f} px; "
            f"stage A: intrinsics and bearings, {problem.n_obs} observations"
        )
        try:
            state, outlier, active = stage_a(
                problem, initial_state(problem, meta, initial, cand), settings
            )
            cost = float(np.median(np.abs(problem.u_px - project(problem, state)[0])))
        except (LinecalError, np.linalg.LinAlgError, ValueError) as e:
            tried.append(row | {"used": False, "reason": f"stage A failed: {e}"})
            continue
        if not math.isfinite(cost):
            tried.append(row | {"used": False, "reason": "stage A ended without finite residuals"})
            continue
        tried.append(row | {"used": True, "median_abs_residual_px": cost})
        if best is None or cost < START_COST_MARGIN * best[0]:  # ties: the preferred start
            best = (cost, cand, state, outlier, active)
    if best is None:
        reasons = "; ".join(f"{t['source']}: {t['reason']}" for t in tried)
        raise LinecalError(
            None,
            f"no start of the fit is usable ({reasons})",
            "check nominal_focal_length_mm, pixel_pitch_um and sensor.image_center_px in "
            "session.yaml, and that the edge stage tracked the edges across the sensor",
        )
    _, cand, state, outlier, active = best
    if len(tried) > 1:
        cand = replace(cand, candidates=tuple(tried))
        say(f"start chosen: {cand.source} (lowest median |residual| after stage A)")
    return cand, state, outlier, active


def enough_observations(problem: Problem, settings: FitSettings) -> None:
    """Raise LinecalError where the edges seen at least min_edge_observations times
    hold no more observations than stage A's unknowns (its globals and their bearings)."""
    min_obs = settings.min_edge_observations
    used, _ = active_observations(problem, np.zeros(problem.n_obs, dtype=bool), min_obs)
    n_used = int(np.count_nonzero(used))
    n_edges = int(np.unique(problem.obs_edge[used]).size)
    if n_used <= len(STAGE_A_GLOBALS) + n_edges:
        raise LinecalError(
            None,
            f"{n_used} observations of {n_edges} edges are seen at least "
            f"{min_obs} times (mrcal_fit: min_edge_observations): too few for the "
            f"{len(STAGE_A_GLOBALS)} intrinsics and a bearing per edge",
            "lower mrcal_fit: min_edge_observations, or sweep the board so that each edge "
            "crosses more of the sensor",
        )


def _stages(problem: Problem, meta, settings: FitSettings, initial, held, say, t0) -> LineFit:
    enough_observations(problem, settings)
    start, state, outlier, active = choose_start(problem, meta, settings, initial, say)
    if held is None:
        held = held_globals(problem, state, active, settings, start.fx_px)
    held = dict(held)
    g_free = np.array([n not in held for n in problem.names])
    state = replace(state, g=np.where(g_free, state.g, 0.0))  # held at 0, not stage A's value
    state, psi_free, first = stage_b0(problem, state, g_free, active, settings)
    search, starts = None, [state]
    if needs_search(problem, state, g_free, psi_free, active, settings):
        say("global search: the board yaw, the offset fitted at each")
        search, starts = yaw_search(problem, state, g_free, active, settings)
    say(f"stage B: the full model, held: {', '.join(sorted(held)) or 'nothing'}")
    ends = [stage_b(problem, s, g_free, psi_free, outlier, settings, first) for s in starts]
    best = 0
    if search is not None:
        offsets = [float(search.psi0_deg[i]) for i in search.minima[: len(starts)]]
        best, search = polished(problem, search, ends, offsets)
    return _line_fit(problem, ends[best], held, settings, t0, start, search)


HELD_RANGE_SIGMAS = 2.0  # a held global's plausible range is taken as 2 of its sigmas


def held_sigma(problem: Problem, held, sens, settings: FitSettings, fx0: float) -> dict:
    """{fx, u0: 1-sigma px} that what the fit holds leaves in fx and u0.

    Each held global (held at 0) may be anywhere in its plausible range
    (`observability.plausible_ranges`, taken as HELD_RANGE_SIGMAS sigmas) and moves fx,
    u0 by its sensitivity (d(fx, u0)/d(it), the free globals refitted) per unit; in
    quadrature. (The turntable's smooth systematic errors: `systematic_pan_sigma`.)"""
    ranges = plausible_ranges(problem, settings, fx0)
    out = {}
    for q in ("fx", "u0"):
        terms = [
            (sens[n].get(q, 0.0) * ranges[n] / HELD_RANGE_SIGMAS) ** 2
            for n in held
            if n in sens and n in ranges
        ]
        out[q] = float(math.sqrt(sum(terms)))
    return out


def systematic_pan_sigma(
    problem: Problem, lay: Layout, state: FitState, shapes: int = 3, settings=None
) -> dict:
    """{fx, u0: 1-sigma px} of a smooth systematic turntable error of the stated size.

    turntable.accuracy_deg is a datasheet's whole error: besides the per-capture error
    the fit models, the readings may carry a smooth error over the sweep (a gear's
    periodic error, a scale error) that no angle measurement can see: its linear part
    is degenerate with fx, its curvature and cubic with the distortion and the offset
    c_z. Each of Legendre P1..P`shapes` (mrcal_fit: systematic_pan_shapes) of the
    reading over the session's span, with accuracy_deg at its ends,
    is added to the pan readings and the fit's linear response (one Gauss-Newton step
    from its solution, the same step of the unperturbed data subtracted) taken as one
    sigma's worth; in quadrature. Each shape takes the whole accuracy_deg, not a share
    (the smooth error's rms over the sweep is then sqrt(1/3 + 1/5 + 1/7) = 0.82
    accuracy_deg, within the stated 1-sigma, docs/session-format.md): an error within
    accuracy_deg at every reading (a gear's periodic error over about the sweep's span)
    projects on P1 and P3 at nearly full size at once
    (tests/test_linefit.py::test_stated_sigma_covers_a_gear_error). With `settings`
    whose systematic_psi_flip is set, where a shape may change stage B0's psi_s
    decision, its response adds the jump to the other layout's solution
    (`systematic_pan_responses`). Zero without accuracy_deg."""
    return pan_sigma_of(problem, systematic_pan_responses(problem, lay, state, shapes, settings))


def systematic_pan_responses(
    problem: Problem, lay: Layout, state: FitState, shapes: int, settings: FitSettings | None = None
):
    """(shapes, n_globals): the fit's response to each of Legendre P1..P`shapes` of the pan
    reading over the session's span, accuracy_deg at its ends (`systematic_pan_sigma`);
    no rows without accuracy_deg, nor for the shapes the layout estimates (mrcal_fit
    systematic_pan_estimate: their amplitudes with their prior are in the covariance,
    `allowance_shapes_deg`).

    Linear (one Gauss-Newton step, `linear_responses`) where psi_s is held; with
    `settings`, where the layout frees psi_s, the converged refit's (`refit_responses`).
    With `settings` whose systematic_psi_flip is set (mrcal_fit; off by default), where
    the shape at its 1-sigma size (t ~ N(0, 1) times accuracy_deg) may change stage B0's
    decision on psi_s: the fit then jumps to the other layout's solution, a
    response no linearisation has (docs/benchmarks/accuracy.md `allowance-contract`).
    That shape's row adds the jump's mean square over t (`_psi_flip_responses`)."""
    if settings is not None and np.any(lay.psi_free):
        rows = refit_responses(problem, lay, state, shapes, settings)
    else:
        rows = systematic_responses(problem, lay, state, shapes)
    if settings is None or not settings.systematic_psi_flip or not offset_free(problem, lay.g_free):
        return rows
    shapes_deg = allowance_shapes_deg(problem, lay.g_free, shapes)
    return _psi_flip_responses(problem, lay, state, shapes_deg, rows, settings)


def refit_responses(problem: Problem, lay: Layout, state: FitState, shapes: int, settings):
    """(shapes, n_globals): the converged refit's response to each of Legendre
    P1..P`shapes` (`systematic_pan_responses`), for a layout with psi_s free.

    There the cost is curved along the offset and psi_s (the flat (c, psi) saddle): one
    Gauss-Newton step overshoots what the minimiser does (P2, P3), and the refit's change
    is not odd in the shape's sign (docs/benchmarks/accuracy.md "The held c_x's share
    sampled"). Each shape is added at +1 and -1 sigma, the layout
    refitted from `state` (`levenberg_marquardt`, the fit's own solver and iterations);
    the row is the rms of the two changes in each global, d = sqrt((d+^2 + d-^2) / 2),
    signed as d+ - d-: the two-point mean square of t ~ N(0, 1) times the shape. Shapes
    the layout estimates are left out (`allowance_shapes_deg`)."""

    def refit(e_deg: np.ndarray) -> np.ndarray:
        copy = replace(problem, pan_rad=problem.pan_rad + np.radians(e_deg))
        lay_c = layout(copy, lay.g_free, lay.psi_free, lay.pan_errors, lay.active_mask)
        return levenberg_marquardt(copy, lay_c, state, settings.max_iterations).state.g - state.g

    shapes_deg = allowance_shapes_deg(problem, lay.g_free, shapes)
    return two_sided_responses(shapes_deg, refit, len(problem.names))


def two_sided_responses(shapes_deg, refit, n_columns: int) -> np.ndarray:
    """(len(shapes_deg), n_columns): each shape's row of `refit_responses` from refit(e),
    the change the refit makes with e (deg) added to the pan readings, taken at +1 and -1
    sigma (e and -e): sqrt((d+^2 + d-^2) / 2), signed as d+ - d-. The mount's joint fit
    passes its own refit (`mount.joint_systematic_responses`)."""
    rows = np.zeros((len(shapes_deg), n_columns))
    for n, e in enumerate(shapes_deg):
        up, down = (refit(sign * e) for sign in (1.0, -1.0))
        rows[n] = np.where(up - down < 0, -1.0, 1.0) * np.sqrt(0.5 * (up**2 + down**2))
    return rows


def _psi_held_solution(problem: Problem, lay: Layout, state: FitState, settings: FitSettings):
    """(layout, state) of the psi-held model (stage B0's) at the fit's solution: the fit's
    own where psi_s is held, else refitted from it with psi_s back at its prior."""
    held = layout(problem, lay.g_free, False, lay.pan_errors, lay.active_mask)
    if not np.any(lay.psi_free):
        return held, state
    start = replace(state, psi=state.psi_prior)
    return held, levenberg_marquardt(problem, held, start, settings.max_iterations).state


def _psi_flip_responses(problem, lay, state, shapes_deg, rows, settings: FitSettings):
    """`rows` (the linear responses) with the psi_s decision's jump where a shape may change
    it (`systematic_pan_responses`).

    Stage B0 frees psi_s where d2 = c' W c > psi_free_offset_sigmas^2 (c the offset
    at the psi-held solution, W = (C + C_sys)^-1: `observable_psi`). With the shape at t
    accuracy_deg (t ~ N(0, 1)) c moves linearly, d2(t) = A t^2 + 2 B t + C0, so the
    decision flips on an interval of t whose probability P_s on each side s = +-1 is
    exact for that quadratic. The jump J_s: the other layout's solution of the copy at
    s accuracy_deg (the psi-held model's linear solution, or the psi-free model
    refitted from the fit's solution) minus the linear response s r. The row: r with
    the jumps' mean square added, sqrt(r^2 + sum_s P_s J_s^2) in each global, r's
    sign kept; unchanged where P_s < FLIP_MIN_PROBABILITY on both sides."""
    freed = bool(np.any(lay.psi_free))
    held_lay, held = _psi_held_solution(problem, lay, state, settings)
    shifted = [replace(problem, pan_rad=problem.pan_rad + np.radians(e)) for e in shapes_deg]
    held_rows = rows if not freed else np.array(linear_responses(problem, held_lay, held, shifted))
    g_held = gauss_newton_globals(problem, held_lay, held)  # the psi-held solution
    gc, w = offset_weight(
        problem, held_lay.g_free, held_lay.active_mask, held, settings.systematic_pan_shapes
    )
    c0 = g_held[gc]
    limit = settings.psi_free_offset_sigmas**2
    out = rows.copy()
    for n, e in enumerate(shapes_deg):
        dc = held_rows[n][gc]
        probability = _flip_probability(
            float(dc @ w @ dc), float(c0 @ w @ dc), float(c0 @ w @ c0) - limit, freed
        )
        extra = np.zeros(len(problem.names))
        for sign, p_flip in probability.items():
            if p_flip < FLIP_MIN_PROBABILITY:
                continue
            if freed:  # the copy keeps psi_s held: the psi-held model's solution
                other = g_held + sign * held_rows[n]
            else:  # the copy frees psi_s: the psi-free model refitted from the fit's
                copy = replace(problem, pan_rad=problem.pan_rad + np.radians(sign * e))
                all_free = np.ones(problem.n_stripes, dtype=bool)
                free_lay = layout(copy, lay.g_free, all_free, lay.pan_errors, lay.active_mask)
                other = levenberg_marquardt(copy, free_lay, state, settings.max_iterations).state.g
            jump = other - state.g - sign * rows[n]
            extra += p_flip * jump**2
        if extra.any():
            out[n] = np.where(rows[n] < 0, -1.0, 1.0) * np.sqrt(rows[n] ** 2 + extra)
    return out


FLIP_MIN_PROBABILITY = 1e-3  # a psi decision that flips less often: no jump added


def _flip_probability(a: float, b: float, c: float, freed: bool) -> dict[float, float]:
    """{+1: P, -1: P}: the probability, t ~ N(0, 1), that q(t) = a t^2 + 2 b t + c (a >= 0)
    gives the other decision than the fit's (`freed`: q > 0), on the side t > 0 and
    t < 0."""

    def mass(lo: float, hi: float) -> float:  # of N(0, 1) on (lo, hi)
        return max(0.0, 0.5 * (math.erf(hi / math.sqrt(2)) - math.erf(lo / math.sqrt(2))))

    disc = b * b - a * c
    if a <= 0 or disc <= 0:  # q keeps one sign (c's; a = 0: the shape does not move c)
        other = (c > 0) != freed
        return {1.0: 0.5 * other, -1.0: 0.5 * other}
    lo, hi = (-b - math.sqrt(disc)) / a, (-b + math.sqrt(disc)) / a  # q < 0 between them
    inf = math.inf
    if freed:  # flips where q < 0: between the roots
        return {1.0: mass(max(lo, 0.0), hi), -1.0: mass(lo, min(hi, 0.0))}
    return {  # flips where q > 0: beyond the roots
        1.0: mass(max(hi, 0.0), inf) + mass(0.0, max(lo, 0.0)),
        -1.0: mass(-inf, min(lo, 0.0)) + mass(min(hi, 0.0), 0.0),
    }


def pan_sigma_of(problem: Problem, responses, names=("fx", "u0")) -> dict:
    """{name: its unit}, by default {fx, u0: px}: the root sum of squares of `responses`'
    entries of each of `names` (globals of `problem`)."""
    gi = problem.global_index
    sq = dict.fromkeys(names, 0.0)
    for d in responses:  # plain sums, in order (sum() of floats compensates since 3.12)
        for q in sq:
            sq[q] += float(d[gi[q]]) ** 2
    return {q: math.sqrt(v) for q, v in sq.items()}


UNSTATED_ITERATIONS = 60  # the solver's iterations of the cone's refit (`unstated_head_bias`)


def _as_cone(problem: Problem, lay: Layout, state: FitState):
    """(problem, layout, state) of the pan_over_tilt head on the unstated tilts of the
    plane's `problem`: TILT_OFFSET (free, at 0) and ROLL (held at 0: its share is a
    fraction of the tilt's) inserted before the turntable terms, the plane's solution
    as the start."""
    c = problem.col_turntable
    names = (*problem.names[:c], TILT_OFFSET, ROLL, *problem.names[c:])
    cone = replace(
        problem,
        names=names,
        global_index={n: i for i, n in enumerate(names)},
        col_turntable=c + 2,
        tilt_rad=problem.unstated_tilt_rad,
        head="pan_over_tilt",
        unstated_tilt_rad=None,
    )
    g_free = np.insert(np.asarray(lay.g_free, dtype=bool), c, [True, False])
    cone_lay = layout(cone, g_free, lay.psi_free, lay.pan_errors, lay.active_mask)
    return cone, cone_lay, replace(state, g=np.insert(state.g, c, [0.0, 0.0]))


def unstated_head_cone(problem: Problem, lay: Layout, state: FitState) -> dict:
    """{fx, u0: px} of the pan_over_tilt head's model on the unstated tilts of the plane's
    `problem` (`Problem.unstated_tilt_rad`), refitted from the plane's `state` with its
    layout (`_as_cone`, the fit's solver, UNSTATED_ITERATIONS): where the head's own fit
    of the edges (`unstated_head_cone_fit`) gives no result. Empty without tilts or
    where the refit ends on no finite value (the record then falls back on
    `unstated_head_bound`)."""
    if problem.unstated_tilt_rad is None:
        return {}
    cone, cone_lay, start = _as_cone(problem, lay, state)
    g = levenberg_marquardt(cone, cone_lay, start, UNSTATED_ITERATIONS).state.g
    out = {k: float(g[cone.global_index[k]]) for k in ("fx", "u0")}
    return out if all(math.isfinite(v) for v in out.values()) else {}


def _unstated_tilts(obs: Mapping, meta: Mapping, settings: FitSettings):
    """obs's tilt_deg where session.yaml states no head and the logged tilts differ
    between stripes (obs carries them then, `linecal.head.with_tilt`) and mrcal_fit
    unstated_head is widen; else None."""
    turntable = meta.get("turntable") or {}
    if "tilt_deg" not in obs or settings.unstated_head != "widen" or turntable.get("head"):
        return None
    return np.asarray(obs["tilt_deg"], dtype=float)


def unstated_head_cone_fit(obs: Mapping, meta: Mapping, settings: FitSettings) -> dict:
    """{fx, u0: px} of the fit of `obs` on a pan_over_tilt head (session.yaml's
    turntable.head set to it: the fit the session gets with the head stated), where
    obs carries unstated tilts (`_unstated_tilts`): the answer of the other hypothesis
    on the same edges, from which recommend measures the answer of record (the plane's
    or the paper's); empty otherwise or where that fit gives no result. Its own fit,
    not the plane's solution refitted: the plane frees psi_s where the cone's misfit
    makes the offset look significant, and with psi_s free the cone's refit stops
    along u0's weak direction, short of the head's fit. The smooth error's amplitudes
    estimated or not as in the plane's fit (`settings.for_session` of `meta`)."""
    if _unstated_tilts(obs, meta, settings) is None:
        return {}
    try:
        cone = fit_observations(obs, as_pan_over_tilt(meta), for_session(settings, meta))
    except LinecalError:
        return {}
    out = {q: float(cone.values[q]) for q in ("fx", "u0")}
    return out if all(math.isfinite(v) for v in out.values()) else {}


def unstated_head_bound(obs: Mapping, meta: Mapping, settings: FitSettings) -> dict:
    """mrcal.yaml's unstated_head_bound ({tilt_max_deg, fx_ratio}): the closed-form
    bound of the logged tilts alone (`linecal.headbound.HeadBound`), where obs carries
    unstated tilts (`_unstated_tilts`); empty otherwise. What the answer of record falls
    back on where neither the cone's fit nor its refit gives a result."""
    tilt_deg = _unstated_tilts(obs, meta, settings)
    return {} if tilt_deg is None else HeadBound.from_tilts(tilt_deg).to_dict()


def unstated_head_bias(problem: Problem, lay: Layout, state: FitState, cone=None) -> dict:
    """{fx, u0: px}: how far the paper's pan plane may be off on a pan_over_tilt head that
    session.yaml does not state (its tilts logged per capture, `Problem.unstated_tilt_rad`).

    The cone moves each edge from u(x_h, z_h) to u(x_h, z_h sec tau) (`linecal.head`,
    docs/method.md "The head"; tau the tilt reading plus the unknown tilt zero and
    pitch). The bias is the plane's fx and u0 minus those of the cone's model on the
    same edges (`unstated_head_cone_fit`, else `unstated_head_cone`): not a linear
    response, which with the centre off the axis misses it (the plane takes the cone
    along its weak fx-c_z direction, a response sharply peaked in the tilt zero;
    docs/method.md "The head"). A bias, not a sigma: recommend widens the answer of
    record by it. cone: the cone's {fx, u0} where already taken (else
    `unstated_head_cone`). Empty without tilts or where the cone has no result: no bias
    is measured then (not a bias of 0)."""
    cone = unstated_head_cone(problem, lay, state) if cone is None else cone
    if not cone:
        return {}
    gi = problem.global_index
    return {k: abs(float(state.g[gi[k]]) - cone[k]) for k in ("fx", "u0")}


def unstated_head_failure(
    obs: Mapping, meta: Mapping, settings: FitSettings, failures=(LinecalError,)
) -> dict:
    """The unstated head's keys of the block of a plane fit of `obs` that gave no result
    (`linecal.workflow.steps.failed_fit_block` writes them): unstated_head_cone_px
    ({fx, u0: px}, `unstated_head_cone_fit`, where that fit gives one: `failures`, the
    caller's exceptions of a fit without a result, are none) and unstated_head_bound
    (`unstated_head_bound`), where obs carries unstated tilts; empty otherwise (the
    block as without a head). recommend measures the paper's fallback from them."""
    try:
        cone = unstated_head_cone_fit(obs, meta, settings)
    except failures:  # the plane's failure again, on the cone
        cone = {}
    bound = unstated_head_bound(obs, meta, settings)
    return {
        **({"unstated_head_cone_px": cone} if cone else {}),
        **({"unstated_head_bound": bound} if bound else {}),
    }


# the unstated sensor.row_offset_px (v_row - cy) of a pan_over_tilt head taken as this
# 1-sigma (px): a lens's principal point within a few tens of rows of the sensor's middle
ROW_OFFSET_SIGMA_PX = 10.0


def row_offset_sigma(problem: Problem, lay: Layout, state: FitState) -> dict:
    """{fx, u0: 1-sigma px; tilt_offset, roll: 1-sigma deg} that an unstated row offset
    leaves in fx, u0 and the head's angles on a pan_over_tilt head (the row held at the
    principal point, `linecal.head`).

    The row's rays (`problem.along_edge`: mrcal's projection at (x, y), v = the row)
    leave the plane y = 0 by eta = row_offset_px / fx: the view plane tilts by
    atan(eta), which the fitted tilt offset takes (it is the view plane's elevation,
    so -atan(eta) is no error of it), x scales by sqrt(1 + eta^2) and the distortion
    reads r^2 = x^2 + y^2. Each edge is moved to where the model with the row at +-
    ROW_OFFSET_SIGMA_PX puts it, and the fit's response taken from the solution with
    its tilt offset moved by that -atan(eta) (one Gauss-Newton step from there, the
    unperturbed step subtracted: the second-order terms of a step of atan(eta) are
    of the size of the rest), the larger of the two taken as one sigma. Zero off a
    cone, or where sensor.row_offset_px is stated (then modelled)."""
    if not problem.cone or problem.row_offset_px is not None:
        return {"fx": 0.0, "u0": 0.0, TILT_OFFSET: 0.0, ROLL: 0.0}
    gi = problem.global_index
    u = project(problem, state)[0]
    fx = float(state.g[gi["fx"]])
    base = gauss_newton_globals(problem, lay, state)
    tilt_free = TILT_OFFSET in lay.free_names
    out = dict.fromkeys(("fx", "u0", TILT_OFFSET, ROLL), 0.0)
    for row_px in (-ROW_OFFSET_SIGMA_PX, ROW_OFFSET_SIGMA_PX):
        du = project(replace(problem, row_offset_px=row_px), state)[0] - u
        shifted = replace(problem, u_px=problem.u_px + du)
        due_deg = -math.degrees(math.atan(row_px / fx)) if tilt_free else 0.0
        g = state.g.copy()
        g[gi[TILT_OFFSET]] += due_deg  # the view plane's elevation: where the fit goes
        lay_s = layout(shifted, lay.g_free, lay.psi_free, lay.pan_errors, lay.active_mask)
        d = gauss_newton_globals(shifted, lay_s, replace(state, g=g)) - base
        moved = {"fx": d[gi["fx"]], "u0": d[gi["u0"]], TILT_OFFSET: d[gi[TILT_OFFSET]] - due_deg}
        moved[ROLL] = d[gi[ROLL]]
        for name, v in moved.items():
            out[name] = max(out[name], abs(float(v)))
    return out


def with_unstated_head(
    fit: LineFit, cone: Mapping | None = None, bound: Mapping | None = None
) -> LineFit:
    """The fit with `unstated_head_bias` and the cone's fx and u0 (`cone`: those of
    `unstated_head_cone_fit`, else `unstated_head_cone`) and `bound`
    (`unstated_head_bound`) where its problem has unstated tilts, converged or not
    (where the plane did not converge, recommend's fallback is widened by its distance
    from the cone's; where the cone has no result, by the bound); and on a converged
    pan_over_tilt head without sensor.row_offset_px `row_offset_sigma` in its
    held_sigma_px (and so its stated sigmas)."""
    p = fit.problem
    if p is None or not (p.cone or p.unstated_tilt_rad is not None):
        return fit
    if not p.cone:  # also where the plane did not converge: a fallback is widened by it
        fit = replace(fit, unstated_head_bound=dict(bound or {}))
        try:
            cone = dict(cone) if cone else unstated_head_cone(p, fit.layout, fit.state)
        except np.linalg.LinAlgError:
            return fit
        bias = unstated_head_bias(p, fit.layout, fit.state, cone)
        return replace(fit, unstated_head_px=bias, unstated_head_cone_px=cone)
    if not fit.converged:
        return fit
    if p.row_offset_px is not None:  # stated: reported, not held (`row_offset_sigma`)
        return fit
    try:
        row = row_offset_sigma(p, fit.layout, fit.state)
    except np.linalg.LinAlgError:
        return fit
    held = {q: math.hypot(fit.held_sigma_px.get(q, 0.0), row[q]) for q in ("fx", "u0")}
    return replace(fit, held_sigma_px=held, row_offset_share=row)


def with_systematic_pan_sigma(
    fit: LineFit, shapes: int, settings: FitSettings | None = None
) -> LineFit:
    """The fit with `systematic_pan_sigma` in its held_sigma_px (and so its stated sigmas);
    with `settings` whose systematic_psi_flip is set, the psi_s decision's jumps in it
    (`systematic_pan_responses`)."""
    try:
        responses = systematic_pan_responses(fit.problem, fit.layout, fit.state, shapes, settings)
    except np.linalg.LinAlgError:
        return fit
    extra = pan_sigma_of(fit.problem, responses)
    held = {q: math.hypot(fit.held_sigma_px.get(q, 0.0), extra[q]) for q in extra}
    return replace(
        fit,
        held_sigma_px=held,
        systematic_pan_sigma_px=extra,
        systematic_pan_responses=responses,
    )


def yaw_branch_share(search) -> dict:
    """{fx, u0: px} of the yaw search's chosen minimum away from the board facing its
    edges: where the search ran (`search.yaw_search`, psi_s free and the common yaw
    poorly fixed), fx and u0 of the profile at the chosen minimum's grid point minus
    those at the grid point nearest yaw 0 (psi_s at their prior centres); empty
    without a search.

    Near yaw 0 the board's normal enters the parallax only to second order (rho_e =
    D / cos(beta_e - psi_s)), so the cost along the common yaw, with the offset and fx
    refitted along its c_z (psi - psi_0) valley, is flat at yaw 0 and curved away
    from it: a perturbation of size t (a smooth turntable error, edge and pan noise)
    moves the minimum out by ~sqrt(t), the fit's fx and u0 with it, and the
    covariance and the allowance, taken at that minimum where the yaw is better
    fixed, shrink as it moves (docs/benchmarks/accuracy.md "The board yaw's branch",
    tests/test_linefit_allowance.py). The move from yaw 0 is what such a perturbation
    did, where the truth is near the board facing its edges (Section 3.2's adjustment),
    or a real yaw: fx's is taken as one sigma's worth (`with_yaw_branch_share`)."""
    if search is None or not len(search.psi0_deg):
        return {}
    grid = np.asarray(search.psi0_deg, dtype=float)
    chosen = search.polished[0].psi0_deg if search.polished else grid[search.best]
    i = int(np.argmin(np.abs(grid - chosen)))
    c = int(np.argmin(np.abs(grid)))
    return {
        q: float(getattr(search, f"{q}_px")[i] - getattr(search, f"{q}_px")[c])
        for q in ("fx", "u0")
    }


def yaw_minima_share(search) -> dict:
    """{fx, u0: px} of the yaw profile's other minima: the rms distance of fx and u0 from
    the chosen minimum's over stage B's polished minima (`search.polished`), each
    weighted by its posterior mass exp(-delta_chi2 / 2) (the chosen's 1; an end with
    delta_chi2 < 0 did not stop and is no minimum: left out); empty without a search.

    On a board yawed by more than the grid's reach the profile can have two minima
    of nearly equal chi^2 (the two branches of the hyperbola c_z (psi - psi_0) =
    const, `search`) with fx px apart: the data do not choose, the yaw prior tips it,
    and the covariance at either one knows nothing of the other. A mixture's mean
    square about the reported minimum (modes' widths taken equal) is what that
    choice leaves in fx (docs/benchmarks/accuracy.md "The board's common yaw drawn")."""
    if search is None or not search.polished:
        return {}
    chosen = search.polished[0]
    ms = [m for m in search.polished[1:] if m.delta_chi2 >= 0]
    w = np.array([1.0, *(math.exp(-0.5 * m.delta_chi2) for m in ms)])
    p = w[1:] / w.sum()
    out = {}
    for q in ("fx", "u0"):
        d = np.array([getattr(m, f"{q}_px") - getattr(chosen, f"{q}_px") for m in ms])
        out[q] = float(math.sqrt(p @ d**2)) if ms else 0.0
    return out


def with_yaw_branch_share(fit: LineFit) -> LineFit:
    """The fit with `yaw_branch_share`'s fx (its size) and `yaw_minima_share`'s in
    quadrature in its held_sigma_px (and so its stated fx sigma) where the yaw search
    ran, both in yaw_branch_px (in quadrature, fx and u0); the fit itself elsewhere. fx
    only: the valley moves fx (by ~2 c_z fx / D, `search`), and u0's own sigma covered
    u0's error there while its move over-covered it (docs/benchmarks/accuracy.md "The
    board yaw's branch")."""
    move = yaw_branch_share(fit.search)
    if not move:
        return fit
    minima = yaw_minima_share(fit.search)
    share = {q: math.hypot(move[q], minima.get(q, 0.0)) for q in move}
    held = dict(fit.held_sigma_px)
    held["fx"] = math.hypot(held.get("fx", 0.0), share["fx"])
    return replace(fit, held_sigma_px=held, yaw_branch_px=share)


def _notes(problem: Problem, end: StageB, start: FitStart) -> list[str]:
    notes = list(start.notes)
    if not np.any(end.layout.psi_free):
        notes.append(
            "psi held (the board normals facing the middle of their edges): it acts only "
            "through the projection-centre offset, held or not distinguishable from 0"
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


def _line_fit(
    problem: Problem, end: StageB, held, settings: FitSettings, t0: float, start, search
) -> LineFit:
    """The LineFit of stage B's end: covariance with the final sigma_u, reports."""
    lay, state, g = end.layout, end.state, end.state.g
    # every observation's projection first: the information's projection (its gradients,
    # on the used ones) is then the one `project` keeps, for the allowance's step from here
    u_fit, p_cam = project(problem, state)
    info = global_information(problem, lay, state)  # every global: the sensitivities too
    free_names = list(lay.free_names)
    ng = len(problem.names)
    keep = [problem.global_index[n] for n in free_names] + list(range(ng, info.shape[0]))
    cov_a = inv_spd(info[np.ix_(keep, keep)])  # [free globals | free psi]
    ng_free = lay.col_psi
    cov = cov_a[:ng_free, :ng_free]
    sigmas = dict.fromkeys(problem.names)
    sigmas.update({n: float(math.sqrt(cov[i, i])) for i, n in enumerate(free_names)})
    resid = problem.u_px - u_fit
    active = lay.active_mask
    sens = sensitivities(problem, free_names, info)
    return LineFit(
        lensmodel=problem.lensmodel,
        intrinsics=intrinsics(problem, g),
        names=list(problem.names),
        values={n: float(g[i]) for i, n in enumerate(problem.names)},
        sigmas=sigmas,
        held=held,
        sensitivities=sens,
        held_sigma_px=held_sigma(problem, held, sens, settings, start.nominal_fx_px),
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
        stripes=stripe_report(problem, lay, state, cov_a),
        distortion_band=distortion_band(problem, g, free_names, cov, settings.band_points),
        converged=bool(end.converged),
        message=str(end.message),
        runtime_s=time.perf_counter() - t0,
        u_fit_px=u_fit,
        residual_px=resid,
        rejected_mask=~active,
        p_cam=p_cam,
        notes=_notes(problem, end, start),
        psi_free=[bool(v) for v in lay.psi_free],
        yaw_deg=math.degrees(state.yaw),
        yaw_sigma_deg=math.degrees(math.sqrt(cov_a[ng_free, ng_free])) if lay.yaw_free else None,
        start=start,
        search=search,
        problem=problem,
        layout=lay,
        state=state,
    )
