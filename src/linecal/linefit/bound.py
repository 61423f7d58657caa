"""The Cramer-Rao bound of the fit's model at the true parameters of a simulated session.

    crb = cramer_rao_bound(obs, meta, obsim.truth_geometry(sim), edge_noise_px)
    crb["fx"], crb["covariance"], crb["model_rms_px"]
    crb = cramer_rao_bound(..., shapes=settings.systematic_pan_shapes)  # the contract's
    crb["fx"], crb["without_shapes"]["fx"]  # with the smooth error; the per-capture alone
    crb = cramer_rao_bound(..., board_drawn_deg=(0.0, 0.2))  # the board as it was drawn
    crb["at_draw"]["fx"]  # the fit's expected spread there (not a bound)

The accuracy benchmark (`benchmarks.accuracy`) compares the fit with it.
"""

from __future__ import annotations

import math
from collections.abc import Mapping
from dataclasses import replace

import numpy as np

from .fit import HELD_RANGE_SIGMAS
from .layout import Layout, layout
from .noise import active_observations
from .normal import NormalEquations, normal_equations
from .observability import observable_psi, plausible_ranges, settings_held, systematic_shapes_deg
from .problem import ROLL, TILT_OFFSET, FitState, Problem, project
from .residuals import board_prior
from .settings import FitSettings


def true_tilt_offset_deg(problem: Problem, head: Mapping) -> float:
    """The tilt offset the fit's model has at the truth (truth.yaml's `head`): the
    reading's zero plus the camera's pitch where sensor.row_offset_px is stated (the
    row's own elevation, -atan(eta), is then in the model: `problem.along_edge`), else
    the view plane's elevation, which includes -atan(eta) (`elevation_offset_deg`)."""
    if problem.row_offset_px is not None:
        return float(head["tilt_offset_deg"]) + float(head["pitch_deg"])
    return float(head["elevation_offset_deg"])


def truth_state(problem: Problem, truth: Mapping, edge_noise_px: float) -> FitState:
    """`linecal.obsim.truth_geometry` in the fit's frames: angles from each stripe's
    median pan reading r_s, c scaled by the fit's board distance D over the board's
    true normal distance; the pan errors the simulator drew; sigma_u = edge_noise_px."""
    gi = problem.global_index
    g = np.zeros(len(problem.names))
    for name in ("fx", "u0", "k1", "k2"):
        g[gi[name]] = float(truth[name])
    stripes = truth["stripes"]
    normal_mm = np.mean([stripes[int(i)]["normal_distance_mm"] for i in problem.stripe_ids])
    scale = problem.scale_distance / normal_mm
    g[gi["c_x"]] = float(truth["c_x"]) * scale
    g[gi["c_z"]] = float(truth["c_z"]) * scale
    if problem.cone:  # revision 3: a pan_over_tilt head's common tilt offset (deg)
        g[gi[TILT_OFFSET]] = true_tilt_offset_deg(problem, truth["head"])
        g[gi[ROLL]] = float(truth["head"]["roll_deg"])
    beta, psi = np.zeros(problem.n_edges), np.zeros(problem.n_stripes)
    delta = np.zeros(problem.n_captures)
    rows = problem.capture_rows[problem.obs_capture]
    for i, sid in enumerate(problem.stripe_ids):
        t = stripes[int(sid)]
        turn = math.radians(problem.reference_pan_deg[i] - t["reference_reading_deg"])
        mine = problem.edge_stripe == i
        beta[mine] = np.asarray(t["bearing_rad"])[problem.edge_keys[mine, 1]] - turn
        psi[i] = t["psi_rad"] - turn
        k_of = problem.obs_capture[problem.obs_stripe == i]
        r_of = rows[problem.obs_stripe == i] - int(t["first_row"])
        delta[k_of] = np.radians(np.asarray(t["pan_error_deg"])[r_of])
    return FitState(
        g=g,
        psi=psi,
        beta=beta,
        delta=delta,
        sigma_u_px=float(edge_noise_px),
        psi_prior=np.zeros(problem.n_stripes),
    )


def cramer_rao_bound(
    obs: Mapping,
    meta: Mapping,
    truth: Mapping,
    edge_noise_px: float,
    free_names=("fx", "u0", "k1", "k2"),
    settings: FitSettings | None = None,
    psi_free=None,
    held=(),
    shapes: int = 0,
    board_drawn_deg: tuple[float, float] | None = None,
) -> dict:
    """The Cramer-Rao bound of the fit's model at the true parameters.

    The inverse Fisher information of the observations `obs` (the columns
    `fit_session` reads) with iid edge noise `edge_noise_px` and the per-capture
    pan errors of prior sigma meta's turntable.accuracy_deg (the simulator's
    random pan error; modelled as the fit models them), the globals
    `free_names` free (the others held at their true values), every bearing
    free, and psi_s free as `psi_free` says (one flag per stripe, e.g. a fit's
    `LineFit.psi_free`: the same layout as that fit) or, when None, where the
    offset is significant (the fit's rule, `observable_psi`, applied at the
    truth). `truth` is
    `linecal.obsim.truth_geometry` (mapped to the fit's frames by `truth_state`).

    `held`: globals the fit held for lack of information (e.g. a fit's `held`; those
    `observability.settings_held` names, held by fit_axis_offset_*: hold or for want of
    board.distance_mm, are skipped and stay held at the truth). Each is free in the
    bound with a Gaussian prior of the 1-sigma the fit's held share uses
    (`held_prior_sigmas`): the Bayesian bound of the extended model, in which a global
    the data cannot fix is not known but known to its plausible range.

    `shapes`: the readings also carry the contract's smooth error (docs/session-format.md
    turntable.accuracy_deg; `shapes` = mrcal_fit systematic_pan_shapes): Legendre
    P1..P`shapes` of the reading over the sweep (`systematic_shapes_deg`, the fit's
    allowance's), each amplitude a nuisance unknown with its prior, normal with sigma
    accuracy_deg at the sweep's ends (`with_systematic_shapes`): the Bayesian bound of
    that error model, which an estimator fitting the amplitudes with their prior
    attains. No angle measurement separates P1 from fx; P2 and P3 the data separate in
    part from the per-capture error's iid scatter (`shape_sd`), which an estimator that
    ignores them (the fit: its allowance is its response to them) does not exploit, so
    its spread may exceed this bound. 0 (or no accuracy_deg): the per-capture error
    alone, as before.

    Returns {name: 1-sigma bound} of the free globals (and the prior-held ones),
    `covariance` (`free_names` order, the prior-held included), `prior_sigmas`,
    `without_shapes` ({name: 1-sigma}: the same bound with the smooth error known, the
    per-capture error alone; = the bound where no shape applies), `shape_sd` (per shape,
    its amplitude's 1-sigma after the data in its prior's sigmas: 1 where the data do
    not separate it, as P1 from fx; far below 1 where they do, against the per-capture
    error's iid scatter), `model_rms_px`, the RMS of u_px minus the model at the
    truth (on noise-free observations: the model's own mismatch with the simulator),
    and with `board_drawn_deg` `at_draw` ({name: 1-sigma}: `expected_at_draw`).
    """
    settings = settings or FitSettings()
    problem = Problem.from_session(obs, meta, settings)
    state = truth_state(problem, truth, edge_noise_px)
    u_truth = project(problem, state)[0]
    model_rms = float(np.sqrt(np.mean((u_truth - problem.u_px) ** 2)))
    no_outliers = np.zeros(problem.n_obs, dtype=bool)
    active, _ = active_observations(problem, no_outliers, settings.min_edge_observations)
    g_free = np.isin(problem.names, list(free_names))
    prior = held_prior_sigmas(problem, settings, float(truth["fx"]), held)
    if psi_free is None:
        sigmas, shapes = settings.psi_free_offset_sigmas, settings.systematic_pan_shapes
        psi_free = observable_psi(problem, g_free, active, state, sigmas, shapes)
    else:
        psi_free = np.asarray(psi_free, dtype=bool)
        if psi_free.shape != (problem.n_stripes,):
            raise ValueError(f"psi_free needs one flag per stripe ({problem.n_stripes})")
    g_free = g_free | np.isin(problem.names, list(prior))
    lay = layout(problem, g_free, psi_free, problem.has_pan_errors, active)
    names = list(lay.free_names)
    normal = normal_equations(problem, lay, state)
    H_aa = normal.H_aa.copy()
    for n, sigma in prior.items():  # the prior's information, J^T J of its row
        H_aa[names.index(n), names.index(n)] += 1.0 / sigma**2
    normal = replace(normal, H_aa=H_aa)
    full = normal.covariance().aa
    cov_known = full[: lay.col_psi, : lay.col_psi]
    known = {n: float(math.sqrt(cov_known[j, j])) for j, n in enumerate(names)}
    cov, shape_sd = cov_known, []
    extended = with_systematic_shapes(problem, lay, normal, shapes)
    if extended is not normal:  # a shape applies
        full = extended.covariance().aa
        cov = full[: lay.col_psi, : lay.col_psi]
        shape_sd = [float(math.sqrt(v)) for v in np.diag(full)[normal.n_a :]]
    out = {n: float(math.sqrt(cov[j, j])) for j, n in enumerate(names)}
    if board_drawn_deg is not None:
        drawn = expected_at_draw(problem, lay, state, full, board_drawn_deg)
        out["at_draw"] = {n: float(math.sqrt(drawn[j, j])) for j, n in enumerate(names)}
    return {
        **out,
        "covariance": cov,
        "free_names": names,
        "prior_sigmas": prior,
        "without_shapes": known,
        "shape_sd": shape_sd,
        "model_rms_px": model_rms,
    }


def with_systematic_shapes(
    problem: Problem, lay: Layout, normal: NormalEquations, shapes: int
) -> NormalEquations:
    """`normal` (J^T J of layout lay) with the amplitudes t_n of the smooth turntable
    error (`systematic_shapes_deg`: Legendre P1..P`shapes`, accuracy_deg at the sweep's
    ends) as unknowns after a's, each with its prior t_n ~ N(0, 1): the information
    of the extended model plus the prior's precision (the Bayesian bound).

    A shape e_n (deg, per observation) moves the pan reading as a per-capture error
    does (phi = pan + delta_k, Section 2; the allowance's `pan_error_responses` adds it
    to pan_rad), so its column is J_n = du/d(delta) x radians(e_n), observation by
    observation; its rows of J^T J against [a | b | d] are J_n's sums with the data's
    columns. `normal` unchanged where no shape applies."""
    shapes_deg = systematic_shapes_deg(problem, shapes)
    if not shapes_deg:
        return normal
    c, na, n = normal.columns, normal.n_a, len(shapes_deg)
    J = np.column_stack([c.vd * np.radians(e[lay.active]) for e in shapes_deg])
    H_aa = np.zeros((na + n, na + n))
    H_aa[:na, :na] = normal.H_aa
    H_aa[:na, na:] = c.Va.T @ J
    H_aa[na:, :na] = H_aa[:na, na:].T
    H_aa[na:, na:] = J.T @ J + np.eye(n)  # the prior: t_n ~ N(0, 1), at the truth t = 0
    g_a = np.concatenate([normal.g_a, J.T @ normal.r])
    H_tb = np.array([np.bincount(c.eb, c.vb * J[:, j], normal.n_b) for j in range(n)])
    blocks = tuple(
        replace(blk, H_ab=np.vstack([blk.H_ab, H_tb[:, blk.beta]])) for blk in normal.blocks
    )
    H_ad = normal.H_ad
    if normal.has_pan_errors:
        K = normal.H_dd.size
        H_td = np.array([np.bincount(c.kk, c.vd * J[:, j], K) for j in range(n)])
        H_ad = np.vstack([H_ad, H_td])
    Va = np.asfortranarray(np.column_stack([c.Va, J]))
    return replace(normal, H_aa=H_aa, g_a=g_a, blocks=blocks, H_ad=H_ad, columns=replace(c, Va=Va))


def expected_at_draw(
    problem: Problem, lay: Layout, state: FitState, cov_a: np.ndarray, board_drawn_deg
) -> np.ndarray:
    """The error covariance of the fit's estimator (the MAP of its model and priors, to
    first order) over [free globals] where the truth's board is drawn about the board
    prior's mean with board_drawn_deg = (common yaw, each stripe's normal) 1-sigmas (deg),
    every other prior's unknown drawn from its prior: C - C dP C, C the posterior
    covariance (`cov_a`, of the a-block [free globals | yaw | free psi_s | shapes]) and
    dP the board prior's information (`residuals.board_prior`'s rows) times 1 - (drawn
    sigma / prior sigma)^2 per row (the estimate x - C J^T r, r's prior rows of the
    truth's draw). Not a bound: the spread expected of this estimator at this draw (the
    bound's C where the board is drawn from its prior, or psi_s is held)."""
    _, J_board = board_prior(problem, lay, state)
    ng = lay.col_psi
    if not J_board.size:
        return cov_a[:ng, :ng]
    yaw_deg, stripe_deg = board_drawn_deg
    ratio = np.r_[
        np.full(lay.n_psi_free, math.radians(stripe_deg) / problem.sigma_psi_rad),
        math.radians(yaw_deg) / problem.sigma_yaw_rad,
    ]
    dP = J_board.T @ ((1.0 - ratio**2)[:, None] * J_board)
    c_board = cov_a[:ng, ng : lay.col_beta]
    return cov_a[:ng, :ng] - c_board @ dP @ c_board.T


def held_prior_sigmas(problem: Problem, settings: FitSettings, fx0: float, held) -> dict:
    """{name: prior 1-sigma} of the globals in `held` the data could not fix: the 1-sigma
    the fit's held share gives them (`linefit.fit.held_sigma`: the plausible range,
    `observability.plausible_ranges`, over HELD_RANGE_SIGMAS); those held by the settings
    or the missing board distance (`settings_held`) are left out (known: held)."""
    fixed = settings_held(problem, settings)
    ranges = plausible_ranges(problem, settings, fx0)
    return {n: ranges[n] / HELD_RANGE_SIGMAS for n in problem.names if n in held and n not in fixed}
