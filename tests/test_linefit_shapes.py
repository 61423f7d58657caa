"""The smooth turntable error's amplitudes estimated (mrcal_fit systematic_pan_estimate).

Sessions from the simulator's geometry (`test_linefit.synthetic_observations`) with a
per-capture pan error of accuracy_deg and a smooth error of Legendre P1..P3 of the
reading over the sweep (`problem.legendre_shapes`), its amplitudes drawn and known.
What the tests prove:
- the Jacobian of the amplitudes (through the pan reading) and their prior rows match
  finite differences, and the block-built normal equations are J^T J with them;
- on a large P2/P3 error (three times accuracy_deg at the sweep's ends) the fit with
  the setting on recovers the drawn amplitudes within 3 of its sigmas, its u0 error
  against the truth is smaller than without the setting, fx's no larger, its stated
  sigmas cover fx and u0, and the allowance no longer counts the shapes;
- without turntable.accuracy_deg the setting changes nothing (no prior, no shapes);
- the default (auto), on a simulated session with a drawn smooth error: estimated where
  turntable.head: pan_over_tilt is stated (each amplitude within 3 of its sigma of the
  drawn error, fx and u0 within 3 stated sigmas), and the fit as with the setting false,
  to the bit, on the same edges as a revision-2 session (its tilts logged or not) or a
  tilt_over_pan one, and for a mount of revision-2 sessions that log tilts (the unstated
  head's pan_over_tilt hypothesis keeps the plane's decision).
"""

from __future__ import annotations

from dataclasses import replace

import numpy as np
from test_linefit import LENS_6MM, finite_difference_jacobian, session_meta, synthetic_observations

from linecal import linefit
from linecal.linefit.problem import legendre_shapes

ACCURACY_DEG = 0.002  # a few times the other tests' 0.0003: the smooth error matters
ON = linefit.FitSettings(cross_validation=False, systematic_pan_estimate=True)
OFF = linefit.FitSettings(cross_validation=False)


def with_smooth_error(obs: dict, amplitudes_deg) -> dict:
    """obs with the readings off by a smooth error: the true pan angle is the reading plus
    sum a_n P_n (the fit's and the simulator's sign, `simulate._Rig.pan_error_deg`), P_n
    over the readings' span (`legendre_shapes`)."""
    shapes = legendre_shapes(obs["pan_deg"], len(amplitudes_deg))
    error = sum(a * p for a, p in zip(amplitudes_deg, shapes, strict=True))
    return dict(obs, pan_deg=obs["pan_deg"] - error)


def test_jacobian_of_the_shapes_matches_finite_differences():
    lens = LENS_6MM
    obs = synthetic_observations(lens, stripes=2, stride=60, c_mm=(3.0, 10.0), seed=5)
    meta = session_meta(lens, accuracy_deg=ACCURACY_DEG)
    problem = linefit.Problem.from_session(obs, meta, ON)
    assert problem.shape_names == ("tt_legendre_1", "tt_legendre_2", "tt_legendre_3")
    g = linefit.initial_globals(problem, meta, {"fx_px": 1650.0, "u0_px": 800.0})
    beta, psi = linefit.initial_bearings(problem, g)
    gi = problem.global_index
    g[gi["c_z"]], g[gi["c_x"]] = 8.0, 2.0
    g[[gi[n] for n in problem.shape_names]] = [0.001, -0.003, 0.002]
    delta = np.random.default_rng(1).normal(0, 1e-5, problem.n_captures)
    state = linefit.FitState(g, psi + 0.02, beta, delta, sigma_u_px=0.02, psi_prior=psi)
    every = np.ones(len(problem.names), bool)
    lay = linefit.layout(problem, every, [True, False], True, np.ones(problem.n_obs, bool))
    J = linefit.jacobian(problem, lay, state).toarray()
    r = linefit.residuals(problem, lay, state)
    assert J.shape == (lay.n_residuals, lay.n_unknowns) and r.size == lay.n_residuals
    Jn = finite_difference_jacobian(problem, lay, state)
    rel = np.abs(J - Jn).max(axis=0) / (np.abs(Jn).max(axis=0) + 1e-12)
    assert rel.max() < 1e-5, (np.argmax(rel), rel.max())
    # each amplitude's prior row: t_n / accuracy_deg
    for n in problem.shape_names:
        col = list(lay.free_names).index(n)
        rows = np.flatnonzero(J[problem.n_obs :, col])
        assert rows.size == 1
        assert np.isclose(r[problem.n_obs + rows[0]], g[gi[n]] / ACCURACY_DEG)
    normal = linefit.normal_equations(problem, lay, state)
    H, grad = J.T @ J, J.T @ r
    Hn, gn = normal.dense()
    assert np.abs(Hn - H).max() < 1e-12 * np.abs(H).max()
    assert np.allclose(gn, grad, rtol=1e-9, atol=1e-12 * np.abs(grad).max())


# P1, P2, P3 at the sweep's ends, in accuracy_deg, per session
AMPLITUDES = ((0.5, 3.0, -3.0), (-1.0, -3.0, 2.0), (0.3, 2.0, 3.0))


def test_estimated_shapes_take_a_smooth_error_out_of_u0():
    """3 sessions (6 mm on the axis, 3 stripes every 16 steps), per-capture pan noise of
    accuracy_deg and a smooth error of P1 within accuracy_deg and P2, P3 of 2 to 3
    accuracy_deg at the sweep's ends (AMPLITUDES; larger draws made the fit without the
    setting free psi_s and stop unconverged). Without the setting the smooth error moves
    u0 by about a sigma and its allowance widens the stated sigma; with it P2 and P3 are
    fitted (the data fix them to a fraction of their prior) and u0 ends where the same
    session without the error does (within 0.3 of the move without the setting)."""
    lens = LENS_6MM
    meta = session_meta(lens, accuracy_deg=ACCURACY_DEG)
    err, moved = {"on": [], "off": []}, {"on": [], "off": []}
    for seed, amplitudes in enumerate(AMPLITUDES):
        drawn = ACCURACY_DEG * np.array(amplitudes)
        obs = synthetic_observations(
            lens, stripes=3, stride=16, pan_noise_deg=ACCURACY_DEG, seed=500 + seed
        )
        clean = linefit.fit_session(obs, meta, OFF)  # the same session without the error
        obs = with_smooth_error(obs, drawn)
        for mode, settings in (("on", ON), ("off", OFF)):
            f = linefit.fit_session(obs, meta, settings)
            assert f.converged, f.message
            stated = f.stated_sigmas()
            e = {q: f.values[q] - lens[q] for q in ("fx", "u0")}
            err[mode].append([e["fx"], e["u0"]])
            moved[mode].append(f.values["u0"] - clean.values["u0"])
            if mode == "off":
                assert f.systematic_pan_sigma_px["fx"] > 0
                continue
            assert all(abs(e[q]) < 3 * stated[q] for q in e), (seed, e, stated)
            assert f.systematic_pan_sigma_px == {"fx": 0.0, "u0": 0.0}  # not counted twice
            rows = f.to_dict()["turntable"]["legendre_shapes"]
            assert [r["legendre"] for r in rows] == [1, 2, 3]
            for r, a in zip(rows, drawn, strict=True):
                assert abs(r["amplitude_deg"] - a) < 3 * r["sigma_deg"], (seed, r, a)
            assert rows[1]["sigma_deg"] < 0.3 * ACCURACY_DEG  # P2: the data fix it
            assert rows[0]["sigma_deg"] > 0.9 * ACCURACY_DEG  # P1: only its prior (fx)
    rms = {m: np.sqrt(np.mean(np.square(v), axis=0)) for m, v in err.items()}
    shift = {m: np.sqrt(np.mean(np.square(v))) for m, v in moved.items()}
    print(f"rms error fx, u0 (px): on {rms['on']}, off {rms['off']}; u0 moved {shift}")
    assert shift["on"] < 0.3 * shift["off"]  # the smooth error's own move of u0
    assert rms["on"][1] < 0.8 * rms["off"][1]  # u0
    assert rms["on"][0] < 1.1 * rms["off"][0] + 0.01  # fx: P1 is fx's, seen by neither


def test_without_accuracy_the_setting_changes_nothing():
    lens = LENS_6MM
    obs = synthetic_observations(lens, stripes=3, stride=24, seed=15)
    meta = session_meta(lens)
    on, off = (linefit.fit_session(obs, meta, s) for s in (ON, OFF))
    assert on.problem.n_shapes == 0 and on.names == off.names
    assert on.values == off.values and on.stated_sigmas() == off.stated_sigmas()
    assert on.to_dict() == off.to_dict()


# ------------------------------------------------ the default: auto (issue 22) -----

# a pan_over_tilt head (tilts over +-5 deg, the reading's zero and the camera's pitch)
CONE = {"kind": "pan_over_tilt", "tilt_span_deg": 5.0, "tilt_offset_deg": 0.3, "pitch_deg": 0.2}


def _smooth_error_session(workflow_config, head_spec, seed=3):
    """An 8 mm session of the simulator on `head_spec` (6 stripes every 16 steps, the
    centre 0.8 mm sideways and 6 mm forward) with a smooth turntable error of Legendre
    P1..P3 drawn by the simulator (`simulate.systematic_pan`, each amplitude normal with
    sigma accuracy_deg), per-capture pan noise and 0.03 px edge noise: (sim, obs)."""
    import copy

    from benchmarks import obsim
    from linecal import simulate

    sim_cfg = copy.deepcopy(workflow_config["simulation"])
    sim_cfg["board"]["stripes"] = 6
    spec, seeds = simulate.session_spec(sim_cfg, "08mm", seed)
    spec["head"] = head_spec
    spec["turntable"]["sweep_stride_steps"] = 16
    spec["turntable"]["systematic_shapes"] = 3
    spec["geometry"]["axis_offset_mm"] = [0.8, 6.0]
    sim = simulate.simulate_session(spec, seeds, make_image=False)
    _, obs = obsim.observe(sim, 0.03, np.random.default_rng(seed))
    return sim, obs


def _drawn_in_fit_shapes(sim, problem) -> np.ndarray:
    """The simulator's drawn smooth error (its Legendre amplitudes over its own span about
    the reference reading, truth.yaml) at each observation's reading, put in the fit's
    Legendre shapes of its readings (`legendre_shapes`, and a constant) by least squares:
    exact for P1..P3 (a cubic in the reading)."""
    tt = sim.truth["turntable"]
    ref = sim.truth["geometry"]["stripes"][0]["reference_reading_deg"]
    x = (problem.reading_deg - ref) / tt["systematic_half_span_deg"]
    drawn = np.polynomial.legendre.legval(x, [0.0, *tt["systematic_legendre_deg"]])
    shapes = legendre_shapes(problem.reading_deg, problem.n_shapes)
    basis = np.column_stack([np.ones(problem.n_obs), *shapes])
    return np.linalg.lstsq(basis, drawn, rcond=None)[0][1:]


def test_the_default_estimates_the_shapes_where_a_pan_over_tilt_head_is_stated(
    workflow_config,
):
    """The workflow's default mrcal_fit block (systematic_pan_estimate: auto) on one
    simulated session with a drawn smooth error: with turntable.head: pan_over_tilt
    stated the fit estimates P1..P3, each amplitude within 3 of its sigma of the drawn
    error, fx and u0 within 3 of their stated sigmas of the truth, no allowance; the same
    edges as a revision-2 session (no turntable.head; its tilts logged or not) or on a
    stated tilt_over_pan head fit exactly as with the setting false (the allowance, no
    shapes; an unstated head's bias from the pan_over_tilt hypothesis fitted as the
    plane is)."""
    from linecal import config

    default = config.settings(linefit.FitSettings, workflow_config["mrcal_fit"], "mrcal_fit")
    assert default.systematic_pan_estimate == "auto"
    default = replace(default, cross_validation=False)
    off = replace(default, systematic_pan_estimate=False)
    sim, obs = _smooth_error_session(workflow_config, CONE)
    assert sim.meta["turntable"]["head"] == "pan_over_tilt"
    assert any(sim.truth["turntable"]["systematic_legendre_deg"])
    fit = linefit.fit_session(obs, sim.meta, default)
    assert fit.converged, fit.message
    assert fit.problem.n_shapes == 3
    assert fit.systematic_pan_sigma_px == {"fx": 0.0, "u0": 0.0}  # not in the allowance
    rows = fit.to_dict()["turntable"]["legendre_shapes"]
    drawn = _drawn_in_fit_shapes(sim, fit.problem)
    for r, a in zip(rows, drawn, strict=True):
        assert abs(r["amplitude_deg"] - a) < 3 * r["sigma_deg"], (r, a)
    intr, stated = sim.truth["intrinsics"], fit.stated_sigmas()
    for q in ("fx", "u0"):
        assert abs(fit.values[q] - intr[f"{q}_px"]) < 3 * stated[q], (q, fit.values[q])

    plain_meta = {**sim.meta, "turntable": {**sim.meta["turntable"]}}
    del plain_meta["turntable"]["head"]
    plain = {k: v for k, v in obs.items() if k != "tilt_deg"}
    tilt_over_pan = {
        **plain_meta,
        "turntable": {**plain_meta["turntable"], "head": "tilt_over_pan"},
    }
    # the tilts logged but no head stated: the pan_over_tilt hypothesis on the same edges
    # (unstated_head_px) keeps the plane's decision
    for meta, edges in ((plain_meta, plain), (tilt_over_pan, plain), (plain_meta, obs)):
        rev2 = linefit.fit_session(edges, meta, default)
        assert rev2.problem.n_shapes == 0 and rev2.systematic_pan_sigma_px["fx"] > 0
        block = rev2.to_dict()
        assert "legendre_shapes" not in block["turntable"]
        assert ("unstated_head_px" in block) == ("tilt_deg" in edges)
        assert block == linefit.fit_session(edges, meta, off).to_dict()


def test_an_unstated_head_s_mount_keeps_the_plane_s_decision(workflow_config):
    """A mount of two revision-2 sessions (16 mm at 1 and 2 m, the centre 10 mm in front
    of the pan axis) that log differing tilts and state no head
    (`test_unstated_head._session`): under the default its joint fit and its
    pan_over_tilt hypothesis (unstated_head_px) are those with the setting false, to the
    bit: the hypothesis takes the plane's sessions' decision, not the stated head's."""
    import copy

    from test_unstated_head import _session

    sessions = []
    for seed, distance in ((1, 1000.0), (2, 2000.0)):
        wf = copy.deepcopy(workflow_config)
        wf["simulation"]["catalog"]["16mm"]["distance_mm"] = distance
        _, _, obs, meta = _session(wf, "16mm", stride=32, seed=seed, offset=(0.0, 10.0))
        sessions.append((obs, {**meta, "mount": {"id": "m1"}, "lens": "16mm"}))
    default = linefit.FitSettings(cross_validation=False)
    assert default.systematic_pan_estimate == "auto"
    block = linefit.fit_mount(sessions, default).to_dict()
    assert set(block["unstated_head_px"]) == {"fx", "u0"}
    off = replace(default, systematic_pan_estimate=False)
    assert block == linefit.fit_mount(sessions, off).to_dict()
