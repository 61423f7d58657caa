"""The mount's Cramer-Rao bound on the contract's error model (linecal.linefit.mount:
cramer_rao_bound_mount's `shapes`): each session's smooth turntable error, Legendre
P1..PN at accuracy_deg at its sweep's ends, its amplitudes nuisance unknowns with their
N(0, 1) prior, the sessions' errors independent (docs/session-format.md accuracy_deg).

Ground truth: the catalog's 16mm-mount (3 stripes, every 16 steps, boards at 1000 and
2000 mm with their stated layout, the projection centre 8 mm in front of the pan axis),
noise-free edges, the readings put back on the physical pan; over 600 draws of the
error model (each session's amplitudes N(0, 1), its per-capture pan errors, 0.03 px of
edge noise) the spread of the joint linear MAP estimator of the shared globals and the
sessions' amplitudes: one joint Gauss-Newton step from the truth with the amplitudes as
the sessions' own globals (mrcal_fit systematic_pan_estimate: the problem's own columns
and prior, not the bound's `with_systematic_shapes`).
"""

from __future__ import annotations

import copy
from dataclasses import replace

import numpy as np
import pytest

from benchmarks import obsim
from linecal import linefit, simulate
from linecal.linefit import mount
from linecal.linefit.layout import layout
from linecal.linefit.normal import inv_spd
from linecal.linefit.problem import legendre_shapes, shape_name

NOISE_PX = 0.03
SHAPES = 3  # mrcal_fit systematic_pan_shapes' default: the contract's P1..P3
NAMES = ("fx", "u0", "k1", "k2", "c_z", "c_x")
SETTINGS = linefit.FitSettings(cross_validation=False)


def _items(cfg) -> list[tuple[dict, dict, dict]]:
    """[(noise-free obs, meta, truth)] of the two sessions of a small 16mm-mount."""
    simulation = copy.deepcopy(cfg["simulation"])
    simulation["board"]["stripes"] = 3
    entry = simulation["catalog"]["16mm-mount"]
    entry["sweep_stride_steps"] = 16
    entry["mount"]["axis_offset_mm"] = [0.0, 8.0]
    out = []
    for index in (1, 2):
        spec, seeds = simulate.session_spec(simulation, "16mm-mount", index)
        sim = simulate.simulate_session(spec, seeds, make_image=False)
        ideal = obsim.observe(sim, 0.0, np.random.default_rng(0))[1]
        out.append((ideal, dict(sim.meta), obsim.truth_geometry(sim)))
    return out


def _relaid(ms, problem, g_free=None):
    """The session on `problem`, its layout rebuilt (g_free, default the session's)."""
    lay = ms.layout
    g_free = lay.g_free if g_free is None else g_free
    return replace(
        ms,
        problem=problem,
        layout=layout(problem, g_free, lay.psi_free, lay.pan_errors, lay.active_mask),
    )


def _estimating_shapes(items, psi_free):
    """(sessions at the truth with their P1..P`SHAPES` amplitudes free globals, the
    shared globals, the offset prior); the readings on the physical pan (the simulator's
    per-capture errors out: each draw brings its own)."""
    est = replace(SETTINGS, systematic_pan_estimate=True, systematic_pan_shapes=SHAPES)
    sessions, shared, prior = mount.truth_sessions(items, NOISE_PX, NAMES, est, psi_free)
    out = []
    for ms in sessions:
        p = ms.problem
        p = replace(p, pan_rad=p.pan_rad + ms.state.delta[p.obs_capture])
        ms = replace(ms, state=replace(ms.state, delta=np.zeros_like(ms.state.delta)))
        shapes = np.isin(p.names, [shape_name(n) for n in range(1, SHAPES + 1)])
        out.append(_relaid(ms, p, ms.layout.g_free | shapes))
    return out, shared, prior


def _drawn(ms, rng):
    """The session with a draw of the contract's error model on its readings and edges."""
    p = ms.problem
    pan = rng.normal(0.0, p.sigma_pan_rad, p.n_captures)[p.obs_capture]
    shapes = legendre_shapes(p.reading_deg, SHAPES)
    e_deg = sum(rng.normal() * p.accuracy_deg * s for s in shapes)
    noise = rng.normal(0.0, NOISE_PX, p.n_obs)
    return _relaid(ms, replace(p, pan_rad=p.pan_rad + pan + np.radians(e_deg), u_px=p.u_px + noise))


def test_the_mount_bound_of_the_smooth_error_is_the_map_estimator_s_spread(workflow_config):
    """With shapes the bound's fx is several times the per-capture bound (P1 moves each
    session's angle scale, which fx takes), and the joint linear MAP estimator's spread
    over 600 draws of the error model is it within 10 % in fx, u0 and c_z (measured
    within 6 %: the board's rows and the priors of the distance scale and board yaw
    are not drawn). The information with the amplitudes as the sessions' own globals is
    the bound's to rounding."""
    items = _items(workflow_config)
    sessions, shared, prior = mount.truth_sessions(items, NOISE_PX, NAMES, SETTINGS)
    psi_free = [ms.layout.psi_free for ms in sessions]
    b = linefit.cramer_rao_bound_mount(items, NOISE_PX, NAMES, SETTINGS, psi_free, shapes=SHAPES)
    assert b["fx"] > 3 * b["without_shapes"]["fx"]  # the shapes' share: a test that can fail
    sessions, shared, prior = _estimating_shapes(items, psi_free)
    cov = inv_spd(mount.joint_information(sessions, shared, prior))
    np.testing.assert_allclose(np.sqrt(np.diag(cov)), [b[q] for q in shared], rtol=1e-6)
    rng = np.random.default_rng(5)
    base = mount._joint_step(sessions, shared, prior)
    steps = [
        mount._joint_step([_drawn(ms, rng) for ms in sessions], shared, prior) - base
        for _ in range(600)
    ]
    spread = np.std(steps, axis=0, ddof=1)
    for q in ("fx", "u0", "c_z"):
        j = shared.index(q)
        print(f"{q}: MAP spread {spread[j]:.4f}, bound {b[q]:.4f}")
        assert spread[j] == pytest.approx(b[q], rel=0.1), q


def test_without_the_smooth_error_the_mount_bound_is_the_per_capture_one(workflow_config):
    """shapes 0 gives the mount's bound as before, to the bit, which is also
    `without_shapes` of the bound with them; sessions that state no
    turntable.accuracy_deg have no smooth error to allow for (shapes ignored)."""
    items = _items(workflow_config)
    before = linefit.cramer_rao_bound_mount(items, NOISE_PX, NAMES, SETTINGS)
    off = linefit.cramer_rao_bound_mount(items, NOISE_PX, NAMES, SETTINGS, shapes=0)
    on = linefit.cramer_rao_bound_mount(items, NOISE_PX, NAMES, SETTINGS, shapes=SHAPES)
    for q in before["free_names"]:
        assert off[q] == before[q] == on["without_shapes"][q] == before["without_shapes"][q]
    assert on["fx"] > before["fx"]
    unstated = []
    for obs, meta, truth in items:
        meta = copy.deepcopy(meta)
        meta["turntable"].pop("accuracy_deg")
        unstated.append((obs, meta, truth))
    none = linefit.cramer_rao_bound_mount(unstated, NOISE_PX, NAMES, SETTINGS, shapes=SHAPES)
    plain = linefit.cramer_rao_bound_mount(unstated, NOISE_PX, NAMES, SETTINGS)
    assert all(none[q] == plain[q] for q in plain["free_names"])
