"""The joint fit of a mount in the accuracy benchmark: the hook for issue 12.1.

    row = joint_row(sessions, bench_settings)  # method "mrcal_mount", one row per mount

A mount is the sessions of one camera, lens and projection-centre offset at
several board distances; the joint fit (`linefit.fit_mount`) has one set of
intrinsics and one offset for all of them (issue 12), its bound
`linefit.cramer_rao_bound_mount` the joint model's at the truth. The benchmark's
mounts print one board for all sessions and state it (board.layout_mm), so the
fit and its bound use the segment lengths. A mount with a session without edges
is skipped (converged false, `failure` says why).
"""

from __future__ import annotations

import math
from collections.abc import Sequence

import numpy as np

from benchmarks.methods import FAILURES, BenchSettings, estimate_row, problem_of
from benchmarks.sessions import SessionData
from linecal import linefit

JOINT_METHOD = "mrcal_mount"


def joint_available() -> str:
    """ "" when linefit has the joint fit and its bound, else why the joint method is skipped."""
    missing = [n for n in ("fit_mount", "cramer_rao_bound_mount") if not hasattr(linefit, n)]
    if missing:
        return f"skipped: linefit has no {' / '.join(missing)} yet (issue 12, joint fit)"
    return ""


def _fit_mount(sessions: Sequence[SessionData], st: BenchSettings):
    return linefit.fit_mount([(d.obs, d.meta) for d in sessions], st.fit)


def _bound_mount(sessions: Sequence[SessionData], noise_px: float, free_names, st) -> dict:
    items = [(d.ideal_observations(st.edges), d.meta, d.truth) for d in sessions]
    return linefit.cramer_rao_bound_mount(items, noise_px, free_names, st.fit)


def joint_row(sessions: Sequence[SessionData], st: BenchSettings) -> dict:
    """The joint fit of a mount's sessions against the truth (their common intrinsics),
    with the joint bound; skipped (converged false, the reason) until linefit has it
    or when a session has no edges."""
    row = {
        "method": JOINT_METHOD,
        "data": sessions[0].data,
        "flat_field": sessions[0].flat_field,
        "board_mm": "+".join(f"{d.board_distance_mm:g}" for d in sessions),
        "session": 0,
    }
    why = joint_available() or next((d.failure for d in sessions if d.edges is None), "")
    if why:
        return {**row, "converged": False, "failure": why}
    row["n_obs"] = int(sum(np.asarray(d.obs["u_px"]).size for d in sessions))
    try:
        fit = _fit_mount(sessions, st)
    except FAILURES as e:
        return {**row, "converged": False, "failure": problem_of(e)}
    v, s = fit.values, fit.sigmas  # the covariance's, as the bound (stated: + the allowance)
    params = (v["fx"], v["u0"], v["k1"], v["k2"])
    row.update(estimate_row(sessions[0], params, s["fx"], s["u0"]))
    row.update(
        converged=bool(fit.converged),
        failure="" if fit.converged else f"did not converge: {fit.message}",
        c_z_mm=v.get("c_z", math.nan),
    )
    noise = sessions[0].noise_px if sessions[0].noise_px is not None else fit.noise_px
    try:
        bound = _bound_mount(sessions, noise, fit.free_names, st)
        row.update(crb_fx_px=bound["fx"], crb_u0_px=bound["u0"], edge_noise_px=noise)
    except FAILURES:
        pass  # NaN bound: the row says so by its empty cells
    return row
