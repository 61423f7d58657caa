"""The Cramer-Rao bound of the fit's model at the true parameters of a simulated session.

    crb = cramer_rao_bound(obs, meta, obsim.truth_geometry(sim), edge_noise_px)
    crb["fx"], crb["covariance"], crb["model_rms_px"]

The accuracy benchmark (`benchmarks.accuracy`) compares the fit with it.
"""

from __future__ import annotations

import math
from collections.abc import Mapping
from dataclasses import replace

import numpy as np

from .fit import HELD_RANGE_SIGMAS
from .layout import layout
from .noise import active_observations
from .normal import normal_equations
from .observability import observable_psi, plausible_ranges, settings_held
from .problem import ROLL, TILT_OFFSET, FitState, Problem, project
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

    Returns {name: 1-sigma bound} of the free globals (and the prior-held ones),
    `covariance` (`free_names` order, the prior-held included), `prior_sigmas` and
    `model_rms_px`, the RMS of u_px minus the model at the truth (on
    noise-free observations: the model's own mismatch with the simulator).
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
    cov = normal.covariance().aa[: lay.col_psi, : lay.col_psi]
    out = {n: float(math.sqrt(cov[j, j])) for j, n in enumerate(names)}
    return {
        **out,
        "covariance": cov,
        "free_names": names,
        "prior_sigmas": prior,
        "model_rms_px": model_rms,
    }


def held_prior_sigmas(problem: Problem, settings: FitSettings, fx0: float, held) -> dict:
    """{name: prior 1-sigma} of the globals in `held` the data could not fix: the 1-sigma
    the fit's held share gives them (`linefit.fit.held_sigma`: the plausible range,
    `observability.plausible_ranges`, over HELD_RANGE_SIGMAS); those held by the settings
    or the missing board distance (`settings_held`) are left out (known: held)."""
    fixed = settings_held(problem, settings)
    ranges = plausible_ranges(problem, settings, fx0)
    return {n: ranges[n] / HELD_RANGE_SIGMAS for n in problem.names if n in held and n not in fixed}
