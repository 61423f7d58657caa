"""The board's known layout (linecal.linefit.board): matching and its rows in the fit.

Sessions from the simulator's geometry without images (the catalog's 16mm-mount:
every stripe printed alike and stated as board.layout_mm; the stated distance off
its truth by the simulator's spread). What the tests prove:
- at the true bearings every stripe matches its printed run of board.layout_mm,
  the positions are the printed ones up to a shift, and the match's scale is
  the stated over the true distance;
- a stripe missing an edge in the middle, or stating another board, is left
  unmatched with its reason;
- the rows' gradient and Gauss-Newton matrix (`with_board`) are those of the
  cost they describe (finite differences over every unknown and k);
- the joint fit of a mount with the layout is more precise than without it, and
  still recovers the truth within its sigmas.
"""

from __future__ import annotations

import copy
from dataclasses import replace

import numpy as np
import pytest

from benchmarks import obsim
from linecal import linefit, simulate
from linecal.linefit import board as board_mod
from linecal.linefit.bound import truth_state
from linecal.linefit.layout import layout, pack, unpack
from linecal.linefit.normal import normal_equations
from linecal.linefit.problem import Problem
from linecal.linefit.residuals import residuals

SETTINGS = linefit.FitSettings(cross_validation=False)


def simulated(cfg, index=1, stripes=2, stride=8, noise_px=0.03, seed=0, head=None):
    simulation = copy.deepcopy(cfg["simulation"])
    simulation["board"]["stripes"] = stripes
    entry = simulation["catalog"]["16mm-mount"]
    entry["sweep_stride_steps"] = stride
    spec, seeds = simulate.session_spec(simulation, "16mm-mount", index)
    if head is not None:  # revision 3: a pan_over_tilt head
        spec["head"] = head
    sim = simulate.simulate_session(spec, seeds, make_image=False)
    _, obs = obsim.observe(sim, noise_px, np.random.default_rng(seed + index))
    return sim, obs


@pytest.fixture(scope="module")
def at_truth(workflow_config):
    """(sim, meta, problem, true state, every edge used)."""
    sim, obs = simulated(workflow_config)
    meta = dict(sim.meta)
    problem = Problem.from_session(obs, meta, SETTINGS)
    state = truth_state(problem, obsim.truth_geometry(sim), 0.03)
    return sim, meta, problem, state, np.ones(problem.n_edges, dtype=bool)


def test_true_bearings_match_the_printed_layout(at_truth):
    sim, meta, problem, state, used = at_truth
    layout_mm = meta["board"]["layout_mm"]
    board = board_mod.match_layout(problem, state, used, layout_mm, 0.01)
    assert board.n_matched == problem.n_stripes, board.stripes
    truth = obsim.truth_geometry(sim)
    for s, report in enumerate(board.stripes):
        normal_mm = truth["stripes"][report["stripe"]]["normal_distance_mm"]
        assert report["scale"] == pytest.approx(problem.scale_distance / normal_mm, rel=1e-9)
        assert report["rms_mm"] < 1e-6
        e = board.groups[s]
        X = board.x_mm[e]
        assert np.all(np.diff(X) > 0) and np.all(np.isin(X, layout_mm))


def test_a_stripe_missing_an_edge_or_another_board_is_not_matched(at_truth):
    _, meta, problem, state, used = at_truth
    layout_mm = np.asarray(meta["board"]["layout_mm"])
    gap = used.copy()
    first = np.flatnonzero(problem.edge_stripe == 0)
    gap[first[first.size // 2]] = False
    board = board_mod.match_layout(problem, state, gap, layout_mm, 0.01)
    assert not board.stripes[0]["matched"] and "misfits" in board.stripes[0]["reason"]
    assert board.stripes[1]["matched"]
    other = board_mod.match_layout(problem, state, used, np.arange(-300.0, 301.0, 15.0), 0.01)
    assert other.n_matched == 0


def test_board_rows_gradient_and_matrix_are_their_cost(at_truth):
    _check_rows_against_their_cost(*at_truth[1:])


def test_a_cone_s_board_rows_gradient_and_matrix_are_their_cost(workflow_config):
    """The same on a pan_over_tilt head, where each stripe's normal distance is
    D cos(psi_s - alpha_s) (`board`): its stripes set up with yaws of their own."""
    head = {"kind": "pan_over_tilt", "tilt_span_deg": 5.0, "tilt_offset_deg": 0.3}
    sim, obs = simulated(workflow_config, stripes=3, head=head)
    meta = dict(sim.meta)
    problem = Problem.from_session(obs, meta, SETTINGS)
    state = truth_state(problem, obsim.truth_geometry(sim), 0.03)
    used = np.ones(problem.n_edges, dtype=bool)
    board = _check_rows_against_their_cost(meta, problem, state, used)
    yaw = state.psi - board.centre_rad
    assert np.all(np.abs(yaw) > 1e-4)  # the set-up yaws: the rows' psi terms are tested


def _check_rows_against_their_cost(meta, problem, state, used):
    """The rows' gradient and Gauss-Newton matrix (`with_board`) against finite
    differences of their residuals, over every unknown and k; returns the layout."""
    rng = np.random.default_rng(3)
    board = board_mod.match_layout(problem, state, used, meta["board"]["layout_mm"], 0.01)
    g_free = np.isin(problem.names, ["fx", "u0", "k1", "c_z"])
    lay = layout(problem, g_free, True, False, np.ones(problem.n_obs, dtype=bool))
    # off the solution, so that the rows' gradient is not zero
    state = replace(state, beta=state.beta + rng.normal(0, 1e-5, state.beta.size))
    k = board.scale() * (1 + 1e-4)
    ne = board_mod.with_board(normal_equations(problem, lay, state), problem, lay, state, board, k)
    H, g = ne.dense()
    x0 = pack(lay, state)
    kc = lay.col_beta  # k: the last column of a, before the bearings

    def vector(z):
        x, kz = np.delete(z, kc), z[kc]
        st = unpack(lay, x, state)
        r_board = board_mod.board_residuals_mm(problem, board, st, kz) / board.sigma_mm
        return np.concatenate([residuals(problem, lay, st), r_board])

    z0 = np.insert(x0, kc, k)
    r0 = vector(z0)
    J = np.empty((r0.size, z0.size))
    for j in range(z0.size):
        h = 1e-7 * max(1.0, abs(z0[j]))
        zp, zm = z0.copy(), z0.copy()
        zp[j] += h
        zm[j] -= h
        J[:, j] = (vector(zp) - vector(zm)) / (2 * h)
    np.testing.assert_allclose(g, J.T @ r0, rtol=1e-4, atol=1e-6 * np.abs(J.T @ r0).max())
    JtJ = J.T @ J
    np.testing.assert_allclose(H, JtJ, rtol=1e-4, atol=1e-6 * np.abs(JtJ).max())
    return board


def test_the_layout_tightens_the_mount_and_keeps_it_true(workflow_config):
    sessions = []
    for index in (1, 2):
        sim, obs = simulated(workflow_config, index, stripes=3, stride=4)
        sessions.append((obs, dict(sim.meta), obsim.truth_geometry(sim)))
    truth = sessions[0][2]
    fits = {}
    for use in (True, False):
        st = replace(SETTINGS, use_board_layout=use)
        fits[use] = linefit.fit_mount([(o, m) for o, m, _ in sessions], st)
    with_layout, without = fits[True], fits[False]
    assert with_layout.converged, with_layout.message
    ratio = without.sigmas["fx"] / with_layout.sigmas["fx"]
    sigmas = without.sigmas["fx"], with_layout.sigmas["fx"]
    print(f"fx sigma {sigmas[0]:.3f} -> {sigmas[1]:.4f} px ({ratio:.1f}x)")
    assert ratio > 3
    for q in ("fx", "u0", "c_z"):
        z = (with_layout.values[q] - truth[q]) / with_layout.sigmas[q]
        assert abs(z) < 4, (q, z)
    for s, (_, _, t) in zip(with_layout.sessions, sessions, strict=True):
        true_mm = np.mean([v["normal_distance_mm"] for v in t["stripes"].values()])
        assert abs(s["distance_fit_mm"] - true_mm) < 4 * s["distance_fit_sigma_mm"] + 1e-3
        assert s["board_layout"]["stripes_matched"] == 3
