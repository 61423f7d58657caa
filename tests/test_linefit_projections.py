"""The projections the fit keeps (linecal.linefit.problem.project): a call on the same
observations at the same state returns the doubles a fresh computation gives, any other
state or selection is computed.

What the tests prove, on the simulator's geometry (tests/test_linefit.py's observations):
- mrcal's u is the same bit for bit with and without its gradients, for every lens model
  the fit supports (the kept projection serves both kinds of call);
- a repeat of a projection, with or without gradients, by another selection object of
  the same observations, returns exactly what the projection computed afresh (the cache
  emptied) returns, a head's cone and a stated sensor row included;
- a state one bit away, another selection of as many observations, another problem
  are computed, never served from the kept one;
- at most PROJECTED_STATES projections are kept, and a fit gives the same solution to
  the bit with the projections kept and without.
"""

from __future__ import annotations

import mrcal
import numpy as np
import pytest
from test_linefit import LENS_6MM, session_meta, synthetic_observations

from linecal import linefit
from linecal.linefit import problem as lp
from linecal.linefit.settings import LENSMODELS


def _problem(settings=None, meta_extra=None, obs_extra=None):
    obs = synthetic_observations(LENS_6MM, stripes=2, stride=40, c_mm=(2.0, 6.0), seed=3)
    obs.update(obs_extra(obs) if obs_extra else {})
    meta = session_meta(LENS_6MM, accuracy_deg=0.0003)
    for key, value in (meta_extra or {}).items():
        meta[key] = {**meta.get(key, {}), **value}
    settings = settings or linefit.FitSettings(turntable_periods_deg=(7.0,))
    problem = linefit.Problem.from_session(obs, meta, settings)
    g = linefit.initial_globals(problem, meta, {"fx_px": 1650.0, "u0_px": 800.0, "k1": -0.09})
    beta, psi = linefit.initial_bearings(problem, g)
    g[problem.global_index["c_z"]] = 5.0
    delta = np.random.default_rng(1).normal(0, 1e-5, problem.n_captures)
    return problem, linefit.FitState(g, psi + 0.01, beta, delta, 0.02, psi)


def _fresh(problem, state, idx=None, jac=False):
    lp.clear_projections()
    return lp.project(problem, state, idx, jac)


def _same_bits(a, b) -> bool:
    if isinstance(a, tuple):
        return len(a) == len(b) and all(map(_same_bits, a, b))
    a, b = np.asarray(a), np.asarray(b)
    return a.shape == b.shape and a.dtype == b.dtype and a.tobytes() == b.tobytes()


@pytest.mark.parametrize("model", sorted(LENSMODELS))
def test_mrcal_u_is_the_same_with_and_without_gradients(model):
    n_intrinsics = mrcal.lensmodel_num_params(model)
    intr = np.zeros(n_intrinsics)
    intr[:3] = 1650.0, 1650.0, 800.0
    intr[4:] = np.random.default_rng(2).normal(0, 0.02, n_intrinsics - 4)
    rng = np.random.default_rng(0)
    p = np.stack([rng.uniform(-400, 400, 5000), np.zeros(5000), rng.uniform(300, 900, 5000)], 1)
    q = mrcal.project(p, model, intr)
    q_grad, _, _ = mrcal.project(p, model, intr, get_gradients=True)
    assert q.tobytes() == q_grad.tobytes()


@pytest.mark.parametrize(
    "case",
    ["plane", "cone", "row"],
)
def test_a_repeat_returns_the_fresh_doubles(case):
    if case == "plane":
        problem, state = _problem()
    else:  # a pan_over_tilt head (its tilts logged), with or without a stated sensor row
        meta_extra = {"turntable": {"head": "pan_over_tilt"}}
        if case == "row":
            meta_extra["sensor"] = {"row_offset_px": 40.0}

        def tilts(obs):
            return {"tilt_deg": np.where(obs["stripe"] == 1, -2.0, 2.0)}

        problem, state = _problem(meta_extra=meta_extra, obs_extra=tilts)
        assert problem.cone and (case == "cone" or problem.row_offset_px)
    every = np.ones(len(problem.names), bool)
    lay = linefit.layout(problem, every, [True, False], True, np.ones(problem.n_obs, bool))
    other = linefit.layout(problem, every, [False, False], True, np.ones(problem.n_obs, bool))
    assert other.obs is not lay.obs  # its own copies of the same observations
    for first, then in ((False, False), (False, True), (True, True), (True, False)):
        expected = _fresh(problem, state, lay.obs, then)
        lp.clear_projections()
        lp.project(problem, state, lay.obs, first)
        got = lp.project(problem, state, other.obs, then)
        assert _same_bits(got, expected), (first, then)
        if first or not then:  # served from the kept projection, not computed again
            assert got[0] is lp.project(problem, state, lay.obs, then)[0]


def test_another_state_selection_or_problem_is_computed():
    problem, state = _problem()
    u = _fresh(problem, state)[0]
    g = state.g.copy()
    g[problem.global_index["fx"]] = np.nextafter(g[problem.global_index["fx"]], 2e3)  # one bit
    moved = linefit.FitState(g, state.psi, state.beta, state.delta, 0.02, state.psi_prior)
    lp.project(problem, state)
    assert _same_bits(lp.project(problem, moved), _fresh(problem, moved))
    lp.project(problem, state)
    assert not _same_bits(lp.project(problem, moved)[0], u)
    # as many observations, another set of them
    idx = np.arange(problem.n_obs)
    shifted = np.roll(idx, 1)
    lp.project(problem, state, idx)
    assert _same_bits(lp.project(problem, state, shifted), _fresh(problem, state, shifted))
    # an equal problem of its own (another lens model: other doubles)
    other, _ = _problem(linefit.FitSettings(lensmodel="LENSMODEL_OPENCV8"))
    state8 = linefit.FitState(
        np.resize(state.g, len(other.names)), state.psi, state.beta, state.delta, 0.02, state.psi
    )
    lp.project(problem, state)
    assert _same_bits(lp.project(other, state8), _fresh(other, state8))


def test_a_fit_is_the_same_with_projections_kept_and_without(monkeypatch):
    obs = synthetic_observations(LENS_6MM, stripes=4, stride=16, pan_noise_deg=0.0003, seed=4)
    meta = session_meta(LENS_6MM, accuracy_deg=0.0003)
    settings = linefit.FitSettings(cross_validation=False)
    lp.clear_projections()
    kept = linefit.fit_session(obs, meta, settings)
    assert 1 <= len(lp._PROJECTED) <= lp.PROJECTED_STATES
    monkeypatch.setattr(lp, "PROJECTED_STATES", 0)
    computed = linefit.fit_session(obs, meta, settings)
    assert not lp._PROJECTED
    assert kept.values == computed.values and kept.sigmas == computed.sigmas
    assert _same_bits(kept.residual_px, computed.residual_px)
    assert _same_bits(kept.covariance, computed.covariance)
