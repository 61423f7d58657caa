"""What the data fix: held globals, free psi_s, and what holding a parameter costs.

    held = settings_held(problem, settings)                         # {name: reason}
    held |= choose_held(problem, state, base, candidates, held, settings, fx0)
    psi_free = observable_psi(problem, g_free, active_mask, state, sigmas, shapes)
    d2 = offset_significance(problem, g_free, active_mask, state, shapes)  # its test
    info = global_information(problem, lay, state)                  # [globals | psi]
    sens = sensitivities(problem, lay.free_names, info)             # d(fx, u0) / d(held)

`observable_psi` is the one rule for "which psi_s are free?" of the fit and of
its Cramer-Rao bound; `linear_responses` the fit's linear response to perturbed data
(the systematic-turntable allowance's, `systematic_responses`, which that rule takes
into the offset's significance).
"""

from __future__ import annotations

import math
from dataclasses import replace

import numpy as np

from linecal.errors import LinecalError

from .layout import Layout, layout, pack, unpack
from .normal import normal_equations, solve_spd
from .problem import ROLL, TILT_OFFSET, FitState, Problem, legendre_shapes, shape_name
from .settings import HOLD_PRIORITY, NEVER_HELD, FitSettings
from .solvers import _step

# the plausible range of a pan_over_tilt head's tilt offset and roll (deg): a tilt
# reading's zero, a camera's pitch and roll on its platform, set by eye
HEAD_ANGLE_RANGE_DEG = 1.0


def global_information(problem: Problem, base: Layout, state: FitState) -> np.ndarray:
    """The information matrix of [every global (Problem.names order) | the psi_s that
    `base` frees], marginal over the bearings and pan errors, on base's used observations.
    Its sub-blocks are the information of any subset with the other globals held."""
    lay = layout(problem, True, base.psi_free, base.pan_errors, base.active_mask)
    return normal_equations(problem, lay, state).factor(0.0).schur


def marginal(info: np.ndarray, n_globals: int, keep) -> np.ndarray:
    """The information of the globals `keep` (indices) from `global_information`, the
    globals not kept held, the psi_s (the rows after n_globals) marginalised."""
    keep = list(keep)
    A = info[np.ix_(keep, keep)]
    psi = list(range(n_globals, info.shape[0]))
    if psi:
        B = info[np.ix_(keep, psi)]
        A = A - B @ solve_spd(info[np.ix_(psi, psi)], B.T)
    return A


def global_normal(problem: Problem, base: Layout, state: FitState, names) -> np.ndarray:
    """Normal matrix of the globals `names` (in that order), the others held, marginal
    over the psi_s, bearings and pan errors that layout `base` frees."""
    info = global_information(problem, base, state)
    return marginal(info, len(problem.names), [problem.global_index[n] for n in names])


def offset_free(problem: Problem, g_free) -> bool:
    """Is either projection-centre offset (c_z, c_x) free in the mask g_free?"""
    gi = problem.global_index
    return bool(g_free[gi["c_z"]] or g_free[gi["c_x"]])


def gauss_newton_globals(problem: Problem, lay: Layout, state: FitState) -> np.ndarray:
    """The globals one Gauss-Newton step from `state` reaches (the linear response)."""
    dx, _ = _step(normal_equations(problem, lay, state), 0.0)
    if dx is None:
        raise np.linalg.LinAlgError("singular normal equations")
    return unpack(lay, pack(lay, state) + dx, state).g


def linear_responses(problem: Problem, lay: Layout, state: FitState, perturbed) -> list:
    """The fit's linear response to each perturbed copy of `problem` (its readings or
    edges moved): the change of the globals one Gauss-Newton step from `state` reaches,
    the same step of the unperturbed data subtracted. `perturbed`: any iterable."""
    base = gauss_newton_globals(problem, lay, state)
    out = []
    for shifted in perturbed:
        lay_s = layout(shifted, lay.g_free, lay.psi_free, lay.pan_errors, lay.active_mask)
        out.append(gauss_newton_globals(shifted, lay_s, state) - base)
    return out


def systematic_shapes_deg(problem: Problem, shapes: int) -> list[np.ndarray]:
    """Legendre P1..P`shapes` of the pan reading over the session's span, accuracy_deg at
    its ends (deg, one value per observation; `problem.legendre_shapes`): the smooth
    turntable errors the stated sigma allows for (`fit.systematic_pan_sigma`); none
    without accuracy_deg."""
    acc = problem.accuracy_deg
    if not acc:
        return []
    return [acc * p for p in legendre_shapes(problem.reading_deg, shapes)]


def allowance_shapes_deg(problem: Problem, g_free, shapes: int) -> list[np.ndarray]:
    """`systematic_shapes_deg` less those whose amplitude the mask g_free estimates
    (mrcal_fit systematic_pan_estimate, `Problem.shape_names`): with its prior it is in
    the covariance, and the allowance must not count it twice."""
    gi = problem.global_index
    names = [shape_name(n) for n in range(1, shapes + 1)]
    return [
        e
        for name, e in zip(names, systematic_shapes_deg(problem, shapes), strict=False)
        if name not in gi or not g_free[gi[name]]
    ]


def pan_error_responses(problem: Problem, lay: Layout, state: FitState, errors_deg):
    """(len(errors_deg), n_globals): the fit's linear response (`linear_responses`) to
    each pan-reading error (deg, one value per observation) added to the readings."""
    rows = linear_responses(
        problem,
        lay,
        state,
        (replace(problem, pan_rad=problem.pan_rad + np.radians(e)) for e in errors_deg),
    )
    return np.array(rows).reshape(len(rows), len(problem.names))


def systematic_responses(problem: Problem, lay: Layout, state: FitState, shapes: int):
    """(shapes, n_globals): the fit's linear response (`pan_error_responses`) to each of
    `systematic_shapes_deg` added to the pan readings, but those lay estimates
    (`allowance_shapes_deg`); no rows without accuracy_deg."""
    shapes_deg = allowance_shapes_deg(problem, lay.g_free, shapes)
    if not shapes_deg:
        return np.zeros((0, len(problem.names)))
    return pan_error_responses(problem, lay, state, shapes_deg)


def offset_weight(problem: Problem, g_free, active_mask, state: FitState, shapes: int = 0):
    """(the offsets' global indices, W): the inverse of the covariance of the offset c =
    (c_z, c_x, those free in g_free) at `state` with psi held (pan errors as modelled),
    C (the data's noise) plus C_sys = sum R_n R_n' (R_n: c's response to each of the
    systematic allowance's Legendre shapes, `systematic_responses`, at one sigma); with
    shapes 0, C alone. Where the offset is free, None otherwise."""
    if not offset_free(problem, g_free):
        return None
    base = layout(problem, g_free, False, problem.has_pan_errors, active_mask)
    names = list(base.free_names)
    cov = np.linalg.inv(global_normal(problem, base, state, names))
    ci = [names.index(n) for n in ("c_z", "c_x") if n in names]
    gc = [problem.global_index[names[i]] for i in ci]
    cov = cov[np.ix_(ci, ci)]
    rows = systematic_responses(problem, base, state, shapes)[:, gc]
    return gc, np.linalg.inv(cov + rows.T @ rows)


def offset_significance(
    problem: Problem, g_free, active_mask, state: FitState, shapes: int = 0
) -> float | None:
    """d2 = c' (C + C_sys)^-1 c of the offset c at `state` (`offset_weight`): how far c is
    from 0 in the sigmas of the data's noise and of a smooth turntable error of the
    stated size (each of Legendre P1..P`shapes` at accuracy_deg); None where the offset
    is held."""
    weight = offset_weight(problem, g_free, active_mask, state, shapes)
    if weight is None:
        return None
    gc, w = weight
    c = state.g[gc]
    return float(c @ w @ c)


def observable_psi(
    problem: Problem, g_free, active_mask, state: FitState, offset_sigmas: float, shapes: int = 0
) -> np.ndarray:
    """psi_s free (mask, all stripes or none) where the offset c at `state` differs from
    0 by more than offset_sigmas (`offset_significance`, psi held, pan errors as
    modelled, with the systematic allowance's `shapes`: mrcal_fit systematic_pan_shapes).

    psi acts only through c (the parallax of the board's edges, ~ c / rho_e with
    rho_e = D / cos(beta_e - psi_s)): with c held, or not distinguishable from
    0, psi_s has no effect worth fitting and, near c = 0, makes the cost a
    saddle in (c, psi) that Gauss-Newton crosses only slowly. Where c is
    significant psi is free, with its prior: holding it at a wrong board yaw
    (1 deg) biases u0 by several sigmas at 25 mm. A smooth turntable error that no
    angle measurement can see moves c (its curvature and cubic are nearly degenerate
    with c_z and c_x): the significance counts it (C_sys), so that an error the stated
    sigma already allows for does not free psi_s (where it did, the fit jumped to the
    psi-free solution, a response the allowance's linear one misses:
    docs/benchmarks/accuracy.md "The psi_s decision and the allowance").
    """
    none = np.zeros(problem.n_stripes, dtype=bool)
    # C alone first: C + C_sys >= C, so d2 with C_sys is no larger, and where C alone
    # holds psi_s the allowance's responses (three Gauss-Newton steps) are not needed
    distance2 = offset_significance(problem, g_free, active_mask, state, 0)
    if distance2 is None:
        return none
    if shapes and distance2 > offset_sigmas**2:
        distance2 = offset_significance(problem, g_free, active_mask, state, shapes)
    return none | (distance2 > offset_sigmas**2)


def settings_held(problem: Problem, settings: FitSettings) -> dict[str, str]:
    """The offsets held whatever the data say: {name: reason}."""
    held = {}
    for axis in ("z", "x"):
        mode = getattr(settings, f"fit_axis_offset_{axis}")
        if problem.distance_mm is None:
            held[f"c_{axis}"] = "held at 0: no board.distance_mm (the scale is unknown)"
        elif mode == "hold":
            held[f"c_{axis}"] = "held at 0 by the settings"
    return held


def hold_candidates(problem: Problem, settings: FitSettings) -> list[str]:
    """Globals the observability check may hold (not fx, u0, k1, nor an offset set to fit)."""
    return [
        n
        for n in problem.names
        if n not in NEVER_HELD
        and not (n.startswith("c_") and getattr(settings, f"fit_axis_offset_{n[2]}") == "fit")
    ]


def plausible_ranges(problem: Problem, settings: FitSettings, fx0: float) -> dict[str, float]:
    """The range each global plausibly spans (its units): the observability check's scale."""
    scale = {}
    for name in problem.names:
        if name == "fx":
            scale[name] = settings.range_fx_rel * fx0
        elif name == "u0":
            scale[name] = settings.range_u0_rel * problem.pixels
        elif name in problem.distortion_index:
            scale[name] = settings.range_distortion
        elif name == "c_x":
            scale[name] = settings.range_offset_x_mm
        elif name.startswith("c_"):
            scale[name] = settings.range_offset_rel * problem.scale_distance
        elif name in (TILT_OFFSET, ROLL):
            scale[name] = HEAD_ANGLE_RANGE_DEG
        else:
            scale[name] = settings.range_turntable_deg
    return scale


def choose_held(
    problem: Problem, state: FitState, base: Layout, candidates, fixed, settings, fx0: float
) -> dict[str, str]:
    """Hold candidates the data cannot fix (scaled eigen-analysis of the globals'
    normal matrix, marginal as `base` says; `fixed` already held); {name: reason}."""
    scale = plausible_ranges(problem, settings, fx0)
    names = [n for n in problem.names if n not in fixed]
    Hall = global_normal(problem, base, state, names)
    held = {}
    while True:
        idx = [names.index(n) for n in names if n not in held]
        free = [names[i] for i in idx]
        s = np.array([scale[n] for n in free])
        w, v = np.linalg.eigh(Hall[np.ix_(idx, idx)] * s[:, None] * s[None, :])
        if w[0] >= 1.0:
            return held
        pick = _dispensable(free, np.abs(v[:, 0]), candidates)
        sigma = 1 / math.sqrt(max(w[0], 1e-300))
        held[pick] = (
            f"not observable: the data fix its weakest direction to {sigma:.3g} x the "
            f"plausible range ({scale[pick]:g})"
        )


def _dispensable(free: list[str], vec: np.ndarray, candidates) -> str:
    """The candidate to hold in the weak direction vec (|components| over `free`):
    the first of HOLD_PRIORITY that takes part in it, else the largest part."""
    for group in HOLD_PRIORITY:
        for i, n in enumerate(free):
            hit = n.startswith("tt_") if group == "tt" else n == group
            if hit and n in candidates and vec[i] > 0.3 * vec.max():
                return n
    # no candidate dominates the weak direction (e.g. u0 with c_x and k2 over a
    # narrow field): hold the one that takes the largest part in it
    involved = [(vec[i], n) for i, n in enumerate(free) if n in candidates]
    if involved and max(involved)[0] > 0.1 * vec.max():
        return max(involved)[1]
    weak = ", ".join(f"{n} {vec[i]:.2f}" for i, n in enumerate(free))
    raise LinecalError(
        None,
        f"the observations do not determine the intrinsics (weakest direction: {weak})",
        "sweep the board across the whole sensor, with more stripes",
    )


def sensitivities(problem: Problem, free_names, info: np.ndarray) -> dict[str, dict[str, float]]:
    """d(fx, u0)/d(p) for every held p and for c_z, c_x: p fixed, the free globals
    refitted; info: `global_information` at the solution (psi as fitted)."""
    gi = problem.global_index
    full = marginal(info, len(problem.names), range(len(problem.names)))
    targets = [n for n in problem.names if n not in free_names]
    targets += [n for n in ("c_z", "c_x") if n not in targets]
    out = {}
    for name in targets:
        rest = [gi[n] for n in free_names if n != name]
        s = -solve_spd(full[np.ix_(rest, rest)], full[rest, gi[name]])
        out[name] = {n: float(s[a]) for a, n in enumerate(problem.names[i] for i in rest)}
        out[name] = {k: v for k, v in out[name].items() if k in ("fx", "u0")}
    return out
