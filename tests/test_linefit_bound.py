"""linefit.bound: the Bayesian Cramer-Rao bound where the fit holds a global the data
cannot fix (issue 22), against the fit's errors on simulated sessions of known truth;
and with the contract's smooth turntable error (`shapes`), against Monte Carlo draws."""

from __future__ import annotations

import numpy as np
import pytest

from linecal import simulate

HEAD = {"kind": "pan_over_tilt", "tilt_span_deg": 5.0, "tilt_offset_deg": 0.3, "pitch_deg": 0.2}
CX_MM = 2.5  # range_offset_x_mm / HELD_RANGE_SIGMAS: the held c_x's 1-sigma


def _session(workflow_config, lens: str, dx_mm: float):
    """A pan-over-tilt session of `lens`, its projection centre dx_mm sideways of the
    catalog's (head frame x), the same edge noise whatever dx_mm."""
    from benchmarks import obsim

    spec, seeds = simulate.session_spec(workflow_config["simulation"], lens, 1)
    spec["turntable"]["sweep_stride_steps"] = 64  # fewer captures: a fast fit
    x, z = spec["geometry"]["axis_offset_mm"]
    spec["geometry"]["axis_offset_mm"] = [float(x) + dx_mm, float(z)]
    spec["head"] = dict(HEAD)
    sim = simulate.simulate_session(spec, seeds, make_image=False)
    _, obs = obsim.observe(sim, 0.03, np.random.default_rng(1))
    ideal = obsim.observe(sim, 0.0, np.random.default_rng(0))[1]
    return sim, obs, ideal, obsim.truth_geometry(sim)


def test_the_held_cx_prior_makes_the_bound_cover_the_error_it_causes(workflow_config):
    """35 mm: the data cannot fix c_x and the fit holds it. A c_x of +-1 prior sigma
    (2.5 mm) moves the fit's u0 by far more than the bound over the free globals alone
    (c_x known to it); the Bayesian bound (c_x free with its prior) covers it: the half
    difference of the two fits' u0 errors (the c_x's part; the same noise) is within
    0.7-1.3 of it, and over 3x the old bound."""
    from linecal.linefit import FitSettings, cramer_rao_bound, fit_session

    settings = FitSettings(cross_validation=False)
    err, old, new = [], [], []
    for dx in (-CX_MM, CX_MM):
        sim, obs, ideal, truth = _session(workflow_config, "35mm", dx)
        fit = fit_session(obs, sim.meta, settings)
        assert fit.converged and "c_x" in fit.held
        err.append(fit.values["u0"] - sim.truth["intrinsics"]["u0_px"])
        kw = {"free_names": tuple(fit.free_names), "settings": settings}
        kw["psi_free"] = fit.psi_free
        old.append(cramer_rao_bound(ideal, sim.meta, truth, 0.03, **kw)["u0"])
        b = cramer_rao_bound(ideal, sim.meta, truth, 0.03, held=tuple(fit.held), **kw)
        assert b["prior_sigmas"]["c_x"] == pytest.approx(CX_MM)
        new.append(b["u0"])
    share = abs(err[1] - err[0]) / 2
    assert share > 3 * max(old)
    assert 0.7 < share / np.mean(new) < 1.3


def test_a_global_held_by_the_settings_gets_no_prior(workflow_config):
    """fit_axis_offset_x: hold keeps c_x known to the bound (the user's setting), while
    the same c_x held for want of information is free in it with its prior."""
    from linecal.linefit import FitSettings, cramer_rao_bound

    sim, _, ideal, truth = _session(workflow_config, "35mm", 0.0)
    names = ("fx", "u0", "k1", "c_z")
    held = FitSettings(cross_validation=False, fit_axis_offset_x="hold")
    b = cramer_rao_bound(ideal, sim.meta, truth, 0.03, names, held, held=("c_x",))
    assert b["prior_sigmas"] == {} and "c_x" not in b["free_names"]
    auto = FitSettings(cross_validation=False)
    a = cramer_rao_bound(ideal, sim.meta, truth, 0.03, names, auto, held=("c_x",))
    assert "c_x" in a["free_names"] and a["u0"] > b["u0"]


SHAPES = 3  # mrcal_fit systematic_pan_shapes' default: the contract's P1..P3
NAMES = ("fx", "u0", "k1", "k2", "c_z", "c_x", "tilt_offset")


def _exact_problem(workflow_config, accuracy_scale=10.0, axis_offset_mm=(0.8, 6.0)):
    """(problem, lay, state, meta, ideal, truth): a small 8 mm pan-over-tilt session (3
    stripes, stride 64), noise-free edges, the readings put back on the physical pan (the
    simulator's per-capture errors taken out: each draw below brings its own), psi_s
    held; turntable.accuracy_deg accuracy_scale x the lens's, so that the smooth error's
    share of fx and u0 is well above the per-capture bound (a test that can fail)."""
    import copy
    from dataclasses import replace

    from benchmarks import obsim
    from linecal.linefit import FitSettings, Problem
    from linecal.linefit.bound import truth_state
    from linecal.linefit.layout import layout

    sim_cfg = copy.deepcopy(workflow_config["simulation"])
    sim_cfg["board"]["stripes"] = 3
    spec, seeds = simulate.session_spec(sim_cfg, "08mm", 1)
    spec["turntable"]["sweep_stride_steps"] = 64
    spec["turntable"]["accuracy_deg"] *= accuracy_scale
    spec["head"] = dict(HEAD)
    spec["geometry"]["axis_offset_mm"] = list(axis_offset_mm)
    sim = simulate.simulate_session(spec, seeds, make_image=False)
    ideal = obsim.observe(sim, 0.0, np.random.default_rng(0))[1]
    truth = obsim.truth_geometry(sim)
    settings = FitSettings(cross_validation=False)
    problem = Problem.from_session(ideal, sim.meta, settings)
    state = truth_state(problem, truth, 0.03)
    problem = replace(problem, pan_rad=problem.pan_rad + state.delta[problem.obs_capture])
    state = replace(state, delta=np.zeros_like(state.delta))
    g_free = np.isin(problem.names, NAMES)
    lay = layout(problem, g_free, False, True, np.ones(problem.n_obs, dtype=bool))
    return problem, lay, state, sim.meta, ideal, truth


def _shifted(problem, shapes_deg, t, extra_rad=0.0, noise_px=0.0):
    """`problem` with the smooth error sum t_n e_n (deg) and extra_rad on its readings
    and noise_px added to its edges (a copy; the layout's observations unchanged)."""
    from dataclasses import replace

    e = np.radians(sum(tn * en for tn, en in zip(t, shapes_deg, strict=True)))
    return replace(problem, pan_rad=problem.pan_rad + e + extra_rad, u_px=problem.u_px + noise_px)


def _shape_estimator(problem, lay, state, shapes_deg, psi_free: bool):
    """(rows, r_of): fx's and u0's rows (2, n_free + shapes) of the linear MAP estimator
    of the globals and the shapes' amplitudes (x - truth = -rows @ [r, 0]), and r_of(p),
    the weighted residuals at the truth of a perturbed copy p: the dense Jacobian, the
    shapes' columns by central differences of r_of (not the bound's algebra), each
    amplitude's N(0, 1) prior row."""
    from linecal.linefit import jacobian, residuals
    from linecal.linefit.layout import layout

    def r_of(p):
        return residuals(p, layout(p, lay.g_free, psi_free, True, lay.active_mask), state)

    J = jacobian(problem, lay, state).toarray()
    h = 1e-3  # of the prior's sigma
    n_shapes = len(shapes_deg)
    J_t = np.column_stack(
        [
            r_of(_shifted(problem, shapes_deg, h * np.eye(n_shapes)[n]))
            - r_of(_shifted(problem, shapes_deg, -h * np.eye(n_shapes)[n]))
            for n in range(n_shapes)
        ]
    ) / (2 * h)
    A = np.block([[J, J_t], [np.zeros((n_shapes, J.shape[1])), np.eye(n_shapes)]])
    names = list(lay.free_names)
    rows = [names.index("fx"), names.index("u0")]
    return np.linalg.solve(A.T @ A, A.T)[rows], r_of


def _estimator_spread(problem, shapes_deg, rows, r_of, seed: int, drawn=None) -> np.ndarray:
    """The sd of fx and u0 of `_shape_estimator` over 600 draws of the contract's error
    model: the shapes' amplitudes N(0, 1), the per-capture pan error, 0.03 px of edge
    noise; drawn(r, rng) adds to the residuals what else a draw carries."""
    rng = np.random.default_rng(seed)
    est = []
    for _ in range(600):
        pan = rng.normal(0.0, problem.sigma_pan_rad, problem.n_captures)[problem.obs_capture]
        t = rng.normal(size=len(shapes_deg))
        r = r_of(_shifted(problem, shapes_deg, t, pan, rng.normal(0, 0.03, problem.n_obs)))
        if drawn is not None:
            drawn(r, rng)
        est.append(-rows @ np.r_[r, np.zeros(len(shapes_deg))])
    return np.std(est, axis=0, ddof=1)


def test_a_shape_no_angle_measurement_separates_is_the_ignorant_fit_s_spread(workflow_config):
    """P1 (an angle-scale error) alone: the data cannot separate it from fx (its amplitude's
    sd after the data is its prior's), so the bound's fx and u0 variance beyond the
    per-capture bound is what the shape does to an estimator that knows nothing of it.
    Ground truth: the model's least-squares fit (`levenberg_marquardt`, psi_s held) of
    noise-free edges with 40 draws of the shape on the readings; its fx and u0 spread
    over the draws' own spread (the response is linear: checked) within 3 % of the
    bound's."""
    from linecal.linefit import FitSettings, cramer_rao_bound
    from linecal.linefit.layout import layout
    from linecal.linefit.observability import systematic_shapes_deg
    from linecal.linefit.solvers import levenberg_marquardt

    problem, lay, state, meta, ideal, truth = _exact_problem(workflow_config)
    settings = FitSettings(cross_validation=False)
    b = cramer_rao_bound(ideal, meta, truth, 0.03, NAMES, settings, psi_free=lay.psi_free, shapes=1)
    assert b["shape_sd"][0] > 0.99  # the data say nothing of P1's amplitude
    p1 = systematic_shapes_deg(problem, 1)
    gi = problem.global_index
    t = np.random.default_rng(3).normal(size=40)
    got = []
    for tn in (0.0, *t):
        p = _shifted(problem, p1, [tn])
        lay_p = layout(p, lay.g_free, lay.psi_free, lay.pan_errors, lay.active_mask)
        solved = levenberg_marquardt(p, lay_p, state, settings.max_iterations)
        got.append(solved.state.g[[gi["fx"], gi["u0"]]])
    got = np.array(got[1:]) - got[0]
    slope = np.linalg.lstsq(t[:, None], got, rcond=None)[0][0]
    assert np.abs(got - t[:, None] * slope).max() < 0.01 * np.abs(got).max()  # linear
    for j, q in enumerate(("fx", "u0")):
        spread = np.std(got[:, j], ddof=1) / np.std(t, ddof=1)
        share = np.sqrt(b[q] ** 2 - b["without_shapes"][q] ** 2)
        assert share == pytest.approx(spread, rel=0.03), q
    assert b["fx"] > 1.5 * b["without_shapes"]["fx"]  # the shape's share is no rounding


def test_the_bound_of_the_contract_s_error_model_is_attained_by_an_estimator_of_its_shapes(
    workflow_config,
):
    """P1..P3 with their prior, the per-capture error and the edge noise, each drawn from
    its normal (600 draws): an estimator that fits the shapes' amplitudes with their
    prior (the linear MAP step at the truth, from the dense Jacobian with the shapes'
    columns by finite differences of the residuals: not the bound's algebra) has the
    bound's fx and u0 spread, within 10 %. The data separate P2 and P3 from the
    per-capture error's iid scatter (their amplitudes' sd after the data well below
    their prior's); P1 not at all."""
    from linecal.linefit import FitSettings, cramer_rao_bound
    from linecal.linefit.observability import systematic_shapes_deg

    problem, lay, state, meta, ideal, truth = _exact_problem(workflow_config)
    settings = FitSettings(cross_validation=False)
    b = cramer_rao_bound(
        ideal, meta, truth, 0.03, NAMES, settings, psi_free=lay.psi_free, shapes=SHAPES
    )
    shapes_deg = systematic_shapes_deg(problem, SHAPES)
    assert b["shape_sd"][0] > 0.99 and max(b["shape_sd"][1:]) < 0.5

    map_rows, r_of = _shape_estimator(problem, lay, state, shapes_deg, psi_free=False)
    spread = _estimator_spread(problem, shapes_deg, map_rows, r_of, seed=7)
    for j, q in enumerate(("fx", "u0")):
        assert spread[j] == pytest.approx(b[q], rel=0.1), q
    assert b["fx"] > 1.3 * b["without_shapes"]["fx"]  # the shapes' share: a real test


def test_without_the_smooth_error_the_bound_is_the_per_capture_one(workflow_config):
    """The iid limit: shapes 0 (systematic_pan_shapes off) gives the bound as before,
    to the bit, which is also `without_shapes` of the bound with them; a session that
    states no turntable.accuracy_deg has no smooth error to allow for (shapes ignored)."""
    import copy

    from linecal.linefit import FitSettings, cramer_rao_bound

    _, lay, _, meta, ideal, truth = _exact_problem(workflow_config, accuracy_scale=1.0)
    kw = {"free_names": NAMES, "settings": FitSettings(), "psi_free": lay.psi_free}
    before = cramer_rao_bound(ideal, meta, truth, 0.03, **kw)
    off = cramer_rao_bound(ideal, meta, truth, 0.03, **kw, shapes=0)
    on = cramer_rao_bound(ideal, meta, truth, 0.03, **kw, shapes=SHAPES)
    for q in NAMES:
        assert off[q] == before[q] == on["without_shapes"][q] == before["without_shapes"][q]
    assert np.array_equal(off["covariance"], before["covariance"]) and off["shape_sd"] == []
    assert on["fx"] > before["fx"] and len(on["shape_sd"]) == SHAPES
    unstated = copy.deepcopy(meta)
    del unstated["turntable"]["accuracy_deg"]
    plain = cramer_rao_bound(ideal, unstated, truth, 0.03, **kw)
    none = cramer_rao_bound(ideal, unstated, truth, 0.03, **kw, shapes=SHAPES)
    assert none["shape_sd"] == [] and all(none[q] == plain[q] for q in NAMES)


def test_the_benchmark_s_table_shows_both_bounds_where_the_sessions_carry_the_shapes():
    """benchmarks/head.py's table: rows whose bound had the smooth error (`_bound`'s
    per-capture cells present) show the spread over the per-capture bound beside the
    spread over the bound, and over the expected spread at the drawn board; rows without
    show "-"; every line has the header's cells. Ground truth: errors drawn at 2 px,
    bounds 2 px (with the shapes) and 1 px (without), expected 4 px (fx) and 1 px (u0)."""
    from benchmarks import head as bench

    args = bench.parser().parse_args(["--lenses", "08mm", "16mm", "--tilt-span-deg", "5"])
    rng = np.random.default_rng(2)
    rows = []
    for lens, shapes in (("08mm", True), ("16mm", False)):
        for seed in range(400):
            err = rng.normal(0.0, 2.0, 2)
            row = {"lens": lens, "seed": seed, "row": "drawn", "model": "head"}
            row |= {"true_tilt_span_deg": 5.0, "converged": True, "fx_err_pct": 0.0}
            row |= {"fx_err_px": err[0], "u0_err_px": err[1], "fx_bound_px": 2.0}
            row |= {"u0_bound_px": 2.0, "fx_sigma_px": 2.0, "u0_sigma_px": 2.0}
            row |= {"fx_z": err[0] / 2, "u0_z": err[1] / 2, "fx_free_sigma_px": 2.0}
            if shapes:
                row |= {"fx_bound_iid_px": 1.0, "u0_bound_iid_px": 1.0}
                row |= {"fx_at_draw_px": 4.0, "u0_at_draw_px": 1.0}
            rows.append(row)
    lines = bench.table(rows, args)[1:]
    header, body = lines[0], lines[2:]
    column = header.split(" | ").index("spread / per-capture bound: fx, u0")
    assert all(line.count("|") == header.count("|") for line in lines)
    with_shapes, without = (line.split(" | ") for line in body)
    fx, u0 = (float(v) for v in with_shapes[column].split(", "))
    assert fx == pytest.approx(2.0, rel=0.1) and u0 == pytest.approx(2.0, rel=0.1)
    assert float(with_shapes[column - 2]) == pytest.approx(1.0, rel=0.1)  # over the bound
    assert without[column] == "-"
    drawn = header.split(" | ").index("spread / expected at the drawn board: fx, u0")
    fx, u0 = (float(v) for v in with_shapes[drawn].split(", "))
    assert fx == pytest.approx(0.5, rel=0.1) and u0 == pytest.approx(2.0, rel=0.1)
    assert without[drawn] == "-"


def test_a_board_drawn_near_its_prior_s_mean_leaves_the_estimator_below_the_bound(
    workflow_config,
):
    """psi_s free, the shapes unknown: P2 and P3 trade with the board's common yaw, which
    the data then fix poorly, so the yaw prior's 10 deg enters the Bayesian bound's fx.
    A board drawn as the simulator draws it (no common yaw, each stripe's normal 0.2 deg
    off facing its edges) leaves the estimator near the prior's mean: the linear MAP step
    at the truth (dense Jacobian, the shapes' columns by finite differences, as above) over
    600 draws of the shapes, the per-capture errors, the edge noise and the stripes'
    normals has `at_draw`'s fx and u0 spread within 10 %, and fx's is well below the
    bound's (the bound is the spread where the yaw is drawn from its 10 deg prior)."""
    from dataclasses import replace

    from linecal.linefit import FitSettings, cramer_rao_bound
    from linecal.linefit.layout import layout
    from linecal.linefit.observability import systematic_shapes_deg

    # c_x at the contract's held 1-sigma, c_z 0 (the 8 mm catalog's): psi_s free
    problem, lay0, state, meta, ideal, truth = _exact_problem(workflow_config, 1.0, (CX_MM, 0.0))
    settings = FitSettings(cross_validation=False)
    stripe_deg = 0.2
    lay = layout(problem, lay0.g_free, True, True, lay0.active_mask)
    state = replace(state, psi_prior=state.psi)  # the truth at the board prior's mean
    kw = {"psi_free": lay.psi_free, "shapes": SHAPES, "board_drawn_deg": (0.0, stripe_deg)}
    b = cramer_rao_bound(ideal, meta, truth, 0.03, NAMES, settings, **kw)
    shapes_deg = systematic_shapes_deg(problem, SHAPES)

    map_rows, r_of = _shape_estimator(problem, lay, state, shapes_deg, psi_free=True)
    psi_rows = lay.active.size + np.arange(lay.n_psi_free)  # `board_prior`'s psi_s rows

    def drawn_board(r, rng):  # the stripes' yaws drawn about the prior's mean
        r[psi_rows] += rng.normal(0.0, np.radians(stripe_deg), lay.n_psi_free) / (
            problem.sigma_psi_rad
        )

    spread = _estimator_spread(problem, shapes_deg, map_rows, r_of, seed=11, drawn=drawn_board)
    for j, q in enumerate(("fx", "u0")):
        assert spread[j] == pytest.approx(b["at_draw"][q], rel=0.1), q
    assert b["fx"] > 1.5 * spread[0]  # the yaw prior's share of the bound: not rounding
