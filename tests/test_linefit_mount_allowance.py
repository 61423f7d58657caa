"""The mount's systematic-turntable allowance (`linefit.mount.joint_systematic_responses`)
against the truth: small simulated 16mm-mount mounts (two sessions at 1 and 2 m, 4
stripes, every 32nd step, the board's layout stated) whose turntable carries the smooth
error turntable.accuracy_deg allows for (`simulate.systematic_pan`: Legendre P1..P3 over
each session's sweep, each amplitude 1-sigma accuracy_deg, drawn per session), fitted
jointly with it and without it (every other draw the same), so that the change of fx
and u0 is the joint fit's actual response to the drawn error.
"""

from __future__ import annotations

import copy
import math
from dataclasses import replace

import numpy as np

from benchmarks import obsim
from linecal import linefit, simulate

SETTINGS = linefit.FitSettings(cross_validation=False)


def _mount(cfg, seed: int, systematic: int):
    """([(obs, meta)] of mount `seed` (sessions 2 seed - 1 and 2 seed of the catalog's
    16mm-mount), the truth's intrinsics), with `systematic` Legendre shapes of a smooth
    pan error drawn per session (0: none)."""
    simulation = copy.deepcopy(cfg["simulation"])
    simulation["board"]["stripes"] = 4
    simulation["catalog"]["16mm-mount"]["sweep_stride_steps"] = 32
    out = []
    for index in (2 * seed - 1, 2 * seed):
        spec, seeds = simulate.session_spec(simulation, "16mm-mount", index)
        spec["turntable"]["systematic_shapes"] = systematic
        sim = simulate.simulate_session(spec, seeds, make_image=False)
        _, obs = obsim.observe(sim, 0.03, np.random.default_rng([seed, index]))
        out.append((obs, dict(sim.meta)))
    return out, sim.truth["intrinsics"]


def test_stated_sigmas_cover_a_smooth_turntable_error(workflow_config):
    """Over three mounts the joint fit's covariance alone puts the truth up to 6 of its
    sigmas off (the smooth error moves fx and u0 by up to 1 and 2.6 px; its sigmas
    0.04-0.4 px), the stated sigmas, with the allowance, within 3 (measured at most
    1.2). The change the drawn error makes (drawn fit minus plain fit), in units
    of the allowance's share, has rms 0.5-1.5 over the six (fx, u0 of three mounts;
    measured about 1): the share is the spread of the joint fit over the error model's
    draws, neither a bound far above it nor below it."""
    z, z_free, z_change = [], [], []
    for seed in (1, 2, 3):
        drawn, truth = _mount(workflow_config, seed, 3)
        plain, _ = _mount(workflow_config, seed, 0)
        fit = linefit.fit_mount(drawn, SETTINGS)
        ref = linefit.fit_mount(plain, SETTINGS)
        assert fit.converged and ref.converged
        stated, block = fit.stated_sigmas(), fit.to_dict()
        for q in ("fx", "u0"):
            err = fit.values[q] - truth[f"{q}_px"]
            share = fit.systematic_pan_share[q]
            # the block states the share and the stated sigma that carries it
            assert block["systematic_pan_sigma_px"][q] == share
            assert block[f"{q}_sigma_px"] == math.hypot(fit.sigmas[q], share)
            z.append(err / stated[q])
            z_free.append(err / fit.sigmas[q])
            z_change.append((fit.values[q] - ref.values[q]) / share)
        print(f"mount {seed}: z {z[-2:]}, covariance alone {z_free[-2:]}, change {z_change[-2:]}")
    assert max(abs(v) for v in z_free) > 3  # the premise: the covariance alone misses it
    assert max(abs(v) for v in z) < 3
    assert 0.5 < math.sqrt(np.mean(np.square(z_change))) < 1.5


def test_no_accuracy_no_allowance(workflow_config):
    """Without turntable.accuracy_deg the mount allows for no smooth turntable error: its
    stated sigmas are its covariance's."""
    sessions, _ = _mount(workflow_config, 1, 0)
    sessions = [(obs, {**meta, "turntable": {**meta["turntable"]}}) for obs, meta in sessions]
    for _, meta in sessions:
        meta["turntable"].pop("accuracy_deg")
    fit = linefit.fit_mount(sessions, SETTINGS)
    assert fit.systematic_pan_share == {"fx": 0.0, "u0": 0.0}
    assert fit.stated_sigmas()["fx"] == fit.sigmas["fx"]


def test_the_stripes_centres_follow_the_joint_fit(workflow_config):
    """Mount 18 of region head-mount-contract (`benchmarks/head.py --mount --systematic 3
    --stride 16`: 16mm-mount on a pan_over_tilt head, a smooth pan error drawn per
    session, P2 at -2.4 accuracy_deg at 2 m): the board rows' stripe centres alpha_s
    matched at each session's own fit, whose bearings the error turned by up to 14
    mrad, put the joint fit's tilt offset 4.4 of its stated sigmas off the truth;
    re-centred at the joint solution (`mount.recentred`) it is within 3 (measured 0.4),
    and so are fx and u0."""
    from benchmarks import head

    args = head.parser().parse_args(
        "--lenses 16mm-mount --seeds 1 --tilt-span-deg 5 --angle-deg 0.5 --row-offset-px 10 "
        "--gear 0 --stride 16 --systematic 3 --mount --stripes 0".split()
    )
    row = head.run_mount(workflow_config["simulation"], "16mm-mount", 18, args, 5.0)[0]
    print({k: round(v, 2) for k, v in row.items() if k.endswith("_z")})
    assert row["converged"]
    for q in ("tilt_offset", "fx", "u0"):
        assert abs(row[f"{q}_z"]) < 3, q


def test_the_layout_is_matched_where_the_own_fit_turned_the_board(workflow_config):
    """Mount 5 of region head-mount-contract (as above): the 2 m session's own fit took its
    board's common yaw to -10 deg (the truth's 0), where no stripe's spacing matched
    board.layout_mm; without the layout the joint fit kept the yaw and its u0 was 3.7 px
    off, 48 of the joint model's bound at the truth (`cramer_rao_bound_mount`, 0.076 px).
    Matched over the board's common yaw (`mount.start_layout_match`), every stripe
    of both sessions matches and fx and u0 are within 3 of the bound, the yaw within
    0.5 deg of the truth's."""
    from benchmarks import head

    args = head.parser().parse_args(
        "--lenses 16mm-mount --seeds 1 --tilt-span-deg 5 --angle-deg 0.5 --row-offset-px 10 "
        "--gear 0 --stride 16 --systematic 3 --mount --stripes 0".split()
    )
    row = head.run_mount(workflow_config["simulation"], "16mm-mount", 5, args, 5.0)[0]
    print({k: round(v, 3) for k, v in row.items() if isinstance(v, float)})
    assert row["converged"]
    assert row["board_matched_1"] == row["board_matched_2"] == 10
    assert max(abs(row["board_yaw_deg_1"]), abs(row["board_yaw_deg_2"])) < 0.5
    for q in ("fx", "u0"):
        assert abs(row[f"{q}_err_px"]) < 3 * row[f"{q}_bound_px"], q
        assert abs(row[f"{q}_z"]) < 3, q


def test_the_layout_is_matched_at_the_board_s_own_yaw(workflow_config):
    """A board set up at a yaw (`benchmarks/head.py --mount --board-yaw-sd-deg 10`, mount
    1's 1 m session): its own fit keeps the common yaw near the prior's 0, where no
    stripe's spacing matches board.layout_mm; the scan over the yaw
    (`mount.start_layout_match`) matches every stripe, at a yaw within 2 deg of the
    truth's (the mean over the stripes of the true psi_s less the fit's prior centre,
    `bound.truth_state`), and starts the session there."""
    from benchmarks import head
    from linecal.linefit import mount
    from linecal.linefit.bound import truth_state

    args = head.parser().parse_args(
        "--lenses 16mm-mount --seeds 1 --tilt-span-deg 5 --angle-deg 0.5 --row-offset-px 10 "
        "--gear 0 --stride 16 --mount --stripes 0 --board-yaw-sd-deg 10".split()
    )
    sessions, items, _, _, _ = head.mount_sessions(
        workflow_config["simulation"], "16mm-mount", 1, args, 5.0
    )
    (obs, meta), truth = sessions[0], items[0][2]
    # the allowance fit (the shapes not estimated): its own fit's yaw is the premise
    settings = replace(SETTINGS, systematic_pan_estimate=False)
    fit = linefit.fit.fit_observations(obs, meta, settings)
    true_yaw = np.mean(truth_state(fit.problem, truth, 0.03).psi - fit.state.psi_prior)
    own = mount.session_layout_match(fit.problem, fit.state, fit.layout.edge_used, meta, settings)
    board, start = mount.start_layout_match(fit, meta, settings)
    print(f"true yaw {math.degrees(true_yaw):.2f} deg, own fit's {math.degrees(fit.state.yaw):.2f}")
    assert abs(fit.state.yaw - true_yaw) > math.radians(5)  # the premise: the own fit's off
    assert own.n_matched < fit.problem.n_stripes
    assert board.n_matched == fit.problem.n_stripes
    assert abs(start.yaw - true_yaw) < math.radians(2)
    assert np.allclose(start.psi, fit.state.psi_prior + start.yaw)


def test_a_board_set_up_at_a_yaw_leaves_fx_unbiased(workflow_config):
    """Mount 5 of `benchmarks/head.py --mount --board-yaw-sd-deg 10` on iid pan noise (its
    boards set up at -1.0 and +25.4 deg): with each stripe's normal distance D
    cos(psi_s - alpha_s) in the board rows and one D in the parallax, the 2 m board's
    common turn read as a 10 % distance error and fx was 4.1 px off at a covariance sigma
    of 0.017 px; with the common turn in the distance scale (`board`, D_s over
    cos(psi_0)) fx and u0 are within 3 of their covariance's sigmas of the truth."""
    from benchmarks import head

    args = head.parser().parse_args(
        "--lenses 16mm-mount --seeds 1 --tilt-span-deg 5 --angle-deg 0.5 --row-offset-px 10 "
        "--gear 0 --stride 16 --mount --stripes 0 --board-yaw-sd-deg 10".split()
    )
    sessions, _, sims, _, _ = head.mount_sessions(
        workflow_config["simulation"], "16mm-mount", 5, args, 5.0
    )
    fit = linefit.fit_mount(sessions, SETTINGS)
    truth = sims[0].truth["intrinsics"]
    print(f"yaws {fit.board_yaw_deg}, fx {fit.values['fx'] - truth['fx_px']:+.3f} px")
    assert fit.converged and abs(fit.board_yaw_deg[1]) > 20  # the premise: a turned board
    for q in ("fx", "u0"):
        assert abs(fit.values[q] - truth[f"{q}_px"]) < 3 * fit.sigmas[q], q
