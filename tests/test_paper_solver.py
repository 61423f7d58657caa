"""The paper's model and solver (linecal.paper) against ground truth.

Synthetic edges come from known fx, u0, k1, k2 through the lens model of
record (eq. 15, `linecal.lensmodel`), with theta0 the direction of the image
centre u_m, over the Table 1 means of the paper's three lenses: either spread
evenly over the sensor (`synth`) or where the simulator's board puts them in
the reference captures of a session (`sim_edges`, the realistic edge set).

Proves:
- eq. 8 and eq. 11 (Brent) on hand-checkable data; a Brent optimum on a bound,
  and bad input, are LinecalErrors; too few edges is a solution with
  converged False and a message, not an exception;
- the Section 2.2 round has the truth as its fixed point, and its loop on
  distorted data behaves like the paper's Table 2; both readings of eq. 16
  have the truth as the fixed point of the Section 2.4 round;
- the analytic Jacobian of eq. 15 (theta0 through eq. 5) is the model's
  derivative; the least-squares solution recovers noise-free replicas exactly
  (fx 1e-10 relative) on all three lenses, whatever the history's reading,
  even where the paper's stop rule is not met (reported, not decisive);
- the round map's leading eigenvalue (literal eq. 16 ~0.94 at 6 mm, > 0.97 at
  16 mm) is the contraction the recorded rounds show, and neither reading
  settles by round 4 as the paper's Table 3 does;
- noisy replicas: the least-squares u0/fx spread matches the least-squares
  bound of the model and its own stated sigma; weights from per-edge sigmas
  lower the spread where the noise varies, and chi^2/dof ~ 1; the reference
  pan's error, common to a stripe, is weighted when given (and the fx sigma
  understates the spread at 16 mm when it is not);
- `common_offset_sensitivity` equals the truth's response to crossings placed
  at u_m + delta, and is ~15x smaller for least squares than for the affine
  fixed point at 16 mm;
- the Section 3.3 applicability figure and the YAML form of a solution.
"""

import functools
import itertools
import math

import numpy as np
import pytest
import yaml

from benchmarks.paper_study import (
    ESTIMATORS,
    common_offset_sensitivity,
    estimate,
    round_map_eigenvalues,
    rounds_fixed_point,
)
from linecal import paper as paper_module
from linecal import simulate
from linecal.errors import LinecalError
from linecal.lensmodel import undistort, unproject_u
from linecal.paper import (
    PaperSettings,
    applicability,
    distortion_eq16,
    edge_errors,
    eq15_model,
    initial_fx,
    intrinsics_loop,
    intrinsics_round,
    joint_round,
    least_squares_bound,
    paper_uncertainty,
    solve_paper,
    solve_tan_theta0,
)

PIXELS = 1436
U_M = 717.5
LENSES = {  # Table 1 means: fx_px, u0_px, k1, k2
    "6mm": (1653.6, 801.0, -0.0983, 0.2418),
    "8mm": (2107.8, 838.6, -0.1004, 0.5905),
    "16mm": (4211.4, 985.6, -0.0072, 0.0804),
}
CATALOG = {"6mm": "06mm", "8mm": "08mm", "16mm": "16mm"}
SIGMA_U_PX = 0.03  # the simulator's edge noise
SIGMA_THETA_RAD = math.radians(5e-4)  # a crossing's error on simulated sessions: 5-8e-4 deg
# one recorded round: the least-squares solution does not depend on where it starts
# (test_stop_rule_is_reported_not_decisive), and the Monte Carlo tests run 5x faster
ONE_ROUND = PaperSettings(max_rounds=1, history_rounds=1)


def theta_of(u_px, fx, u0, k1, k2, u_ref_px=U_M):
    """Exact theta of edges at u_px: pan from the direction of pixel u_ref_px to theirs."""
    x = unproject_u(np.asarray(u_px, dtype=float), fx, u0, k1, k2)
    return np.arctan(x) - math.atan(float(unproject_u(u_ref_px, fx, u0, k1, k2)))


def synth(fx, u0, k1, k2, n=250):
    """Noise-free edges over the sensor: (u_px, theta_rad, tan_theta0_true)."""
    t0 = float(undistort((U_M - u0) / fx, k1, k2))  # the image centre looks along theta0
    u = np.linspace(5.0, PIXELS - 6.0, n)
    return u, theta_of(u, fx, u0, k1, k2), t0


@pytest.fixture(scope="module")
def sim_edges(workflow_config):
    """sim_edges(lens, seed): the true (u_px, theta_rad) of the edges in the reference
    captures of simulated session `seed` of a catalog lens (true intrinsics = LENSES)."""

    @functools.cache
    def make(lens: str, seed: int):
        sim_cfg = workflow_config["simulation"]
        spec, seeds = simulate.session_spec(sim_cfg, CATALOG[lens], seed)
        sim = simulate.simulate_session(spec, seeds, make_image=False)
        assert sim.meta["sensor"]["pixels"] == PIXELS
        u = np.concatenate([sw["u_true_px"][0] for sw in sim.sweeps])
        u = u[np.isfinite(u) & (u >= 4) & (u <= PIXELS - 5)]
        return u, theta_of(u, *LENSES[lens])

    return make


def noisy(u, theta, seed, sigma_u=SIGMA_U_PX, sigma_theta=SIGMA_THETA_RAD):
    rng = np.random.default_rng(seed)
    return u + rng.normal(0, sigma_u, u.size), theta + rng.normal(0, sigma_theta, u.size)


# ----------------------------------------------------------------- Section 2.2


def test_initial_fx_hand():
    # b = fx a exactly: eq. 8 returns fx
    t = np.array([0.1, -0.2, 0.3, -0.05])
    assert initial_fx(U_M + 1000.0 * t, np.arctan(t), U_M) == pytest.approx(1000.0, rel=1e-14)
    # a = (1, 2), b = (2, 3): (a.b)/(a.a) = 8/5
    assert initial_fx([12.0, 13.0], np.arctan([1.0, 2.0]), 10.0) == pytest.approx(1.6, rel=1e-14)


def test_tan_theta0_exact_given_fx():
    # eq. 9 is eq. 6 multiplied out: with the true fx, Brent finds the true tan(theta0)
    fx, u0, t0 = 2000.0, 780.0, -0.031
    x = np.linspace(-0.3, 0.3, 21)
    theta = np.arctan(x) - math.atan(t0)
    u_m = u0 + fx * t0
    got = solve_tan_theta0(u0 + fx * x, theta, u_m, fx)
    assert got == pytest.approx(t0, abs=1e-10), "Brent's resolution is ~sqrt(eps)|x|"


def test_brent_on_bound_is_an_error():
    u, theta, _ = synth(1653.6, 801.0, 0.0, 0.0)  # tan theta0 = -0.0505
    with pytest.raises(LinecalError, match="bound"):
        solve_tan_theta0(u, theta, U_M, 1653.6, bounds=(-0.03, 0.2))
    with pytest.raises(LinecalError, match="bound"):
        solve_paper(u, theta, U_M, tan_theta0_bounds=(0.0, 0.2))


@pytest.mark.parametrize(
    ("u", "theta", "sigmas", "match"),
    [
        ([1.0, 2.0, np.nan, 4.0], [0.1, 0.2, 0.3, 0.4], {}, "NaN"),
        ([1.0, 2.0, 3.0, 4.0], [0.0, 0.0, 0.0, 0.0], {}, "~0"),
        ([1.0, 2.0, 3.0, 4.0], [0.1, 0.2, 0.3], {}, "theta_rad values"),
        ([1.0, 2.0, 3.0, 4.0], [10.0, 20.0, 30.0, 40.0], {}, "degrees"),
        ([1.0, 2.0, 3.0], [0.1, 0.2, 0.3], {"theta_sigma_rad": [1e-5, 1e-5]}, "one per edge"),
        ([1.0, 2.0, 3.0], [0.1, 0.2, 0.3], {"u_sigma_px": -0.1}, "u_sigma_px"),
        ([1.0, 2.0, 3.0], [0.1, 0.2, 0.3], {"u_sigma_px": 0.0}, "zero variance"),
    ],
)
def test_bad_input(u, theta, sigmas, match):
    with pytest.raises(LinecalError, match=match) as e:
        solve_paper(u, theta, U_M, **sigmas)
    assert e.value.path is None and e.value.fix


@pytest.mark.parametrize("lens", LENSES)
def test_no_distortion_round_fixed_point(lens):
    fx, u0, _, _ = LENSES[lens]
    u, theta, t0 = synth(fx, u0, 0.0, 0.0)
    fx1, t01, u01 = intrinsics_round(u, theta, U_M, t0, u0)
    assert fx1 == pytest.approx(fx, rel=1e-12)
    # Brent's own resolution, sqrt(eps) |tan theta0| ~ 1e-9, sets the floor (measured 3e-10)
    assert t01 == pytest.approx(t0, abs=2e-9)
    assert u01 == pytest.approx(u0, abs=1e-5)
    # ... and the Section 2.2 loop from eq. 8 reaches it (16 mm contracts at 0.81/round)
    st = PaperSettings(max_rounds=250, history_rounds=250, settle_tol_px=1e-9)
    loop = intrinsics_loop(u, theta, U_M, st)
    assert loop.converged
    assert loop.fx_px == pytest.approx(fx, rel=1e-10)
    assert loop.u0_px == pytest.approx(u0, abs=1e-5)


def test_section22_loop_on_distorted_data_like_table2():
    """Table 2: tan theta0 moves between rounds, steps shrink fast, stop rule met early."""
    fx, u0, k1, k2 = LENSES["6mm"]
    u, theta, _ = synth(fx, u0, k1, k2)
    s = solve_paper(u, theta, U_M)
    h = s.intrinsics_history
    assert [r.iteration for r in h] == list(range(11))
    # measured: -0.04325 -> -0.04415 (the paper: -0.0421 -> -0.0429)
    assert abs(h[1].tan_theta0 - h[0].tan_theta0) > 5e-4
    assert h[1].fx_px < h[0].fx_px and h[1].u0_px > h[0].u0_px  # as in the paper
    steps = [abs(b.fx_px - a.fx_px) for a, b in itertools.pairwise(h)]
    assert all(b < 0.3 * a for a, b in itertools.pairwise(steps[:7]))  # measured ratio 0.15
    loop = intrinsics_loop(u, theta, U_M, PaperSettings())
    assert loop.converged and loop.iterations <= 4
    # distortion left in biases fx and u0 (the paper: 1648.0 / 788.8 vs 1657.2 / 801.1)
    assert 5.0 < fx - h[-1].fx_px < 20.0 and 5.0 < u0 - h[-1].u0_px < 20.0


# ----------------------------------------------------------------- Section 2.4


@pytest.mark.parametrize("lens", LENSES)
def test_distorted_joint_round_fixed_point(lens):
    fx, u0, k1, k2 = LENSES[lens]
    u, theta, t0 = synth(fx, u0, k1, k2)
    assert distortion_eq16(u, theta, fx, u0, t0) == pytest.approx((k1, k2), abs=1e-12)
    affine = distortion_eq16(u, theta, fx, u0, t0, affine=True)
    assert affine == pytest.approx((k1, k2), abs=1e-12)
    k1r, k2r, sub = joint_round(u, theta, U_M, fx, u0, t0, PaperSettings(settle_tol_px=1e-10))
    assert (k1r, k2r) == pytest.approx((k1, k2), abs=1e-12)
    assert sub.fx_px == pytest.approx(fx, rel=1e-10)
    assert sub.u0_px == pytest.approx(u0, abs=1e-5)
    assert sub.tan_theta0 == pytest.approx(t0, abs=1e-9)


@pytest.mark.parametrize("step", ["literal", "affine"])
@pytest.mark.parametrize("lens", LENSES)
def test_rounds_fixed_point_is_the_truth(sim_edges, lens, step):
    u, theta = sim_edges(lens, 1)
    fp = rounds_fixed_point(u, theta, U_M, PaperSettings(distortion_step=step))
    assert fp.reached
    # measured: 1e-8 px (6 mm) to 2e-6 px (16 mm; Brent's resolution in tan theta0)
    assert fp.params == pytest.approx(LENSES[lens], rel=1e-8, abs=1e-5)


@pytest.mark.parametrize(("lens", "low", "high"), [("6mm", 0.9, 0.97), ("16mm", 0.97, 0.995)])
def test_literal_rounds_contract_at_the_round_maps_eigenvalue(lens, low, high):
    """Eq. 16 taken literally: the Section 2.4 loop shrinks its error by the leading
    eigenvalue of its round map each round (measured 0.938 / 0.984), so 15 rounds leave
    most of the first error; the affine reading contracts faster (0.40 / 0.90)."""
    fx, u0, k1, k2 = LENSES[lens]
    u, theta, _ = synth(fx, u0, k1, k2)
    lam = abs(round_map_eigenvalues(u, theta, U_M, PaperSettings())[0])
    assert low < lam < high
    s = solve_paper(u, theta, U_M, history_rounds=15)
    err = [abs(r.u0_px - u0) for r in s.joint_history]
    ratios = [b / a for a, b in itertools.pairwise(err[8:])]
    assert ratios == pytest.approx([lam] * len(ratios), abs=0.02)
    affine = abs(round_map_eigenvalues(u, theta, U_M, PaperSettings(distortion_step="affine"))[0])
    assert affine < lam - 0.05 and (lens != "6mm" or affine < 0.5)


def test_table3_is_not_reproduced_by_either_reading():
    """Table 3 (6 mm): fx, u0 identical at print precision (0.1 px) from round 3 on.

    Measured on the noise-free 6 mm replica: the round 3 -> 4 change of u0 is
    0.43 px (literal) and 0.35 px (affine), and the 0.5 % rule is not met
    (literal) or met at round 7 (affine).
    """
    fx, u0, k1, k2 = LENSES["6mm"]
    u, theta, _ = synth(fx, u0, k1, k2)
    for step in ("literal", "affine"):
        s = solve_paper(u, theta, U_M, distortion_step=step)
        r3, r4 = s.joint_history[3], s.joint_history[4]
        assert max(abs(r4.fx_px - r3.fx_px), abs(r4.u0_px - r3.u0_px)) > 0.1, step
        assert not (s.stop_rule.met and s.stop_rule.round <= 4), step
        assert s.converged and s.u0_px == pytest.approx(u0, abs=1e-6)  # the LS still is right


# ----------------------------------------------------------------- least squares


def test_eq15_jacobian_is_the_models_derivative():
    params = np.array(LENSES["8mm"])
    _, theta, _ = synth(*params, n=40)
    _, jac, du_dtheta, t0, dt0 = eq15_model(theta, U_M, params)
    h = np.array([1e-3, 1e-3, 1e-6, 1e-6])
    for j in range(4):
        e = np.eye(4)[j] * h[j]
        plus, minus = eq15_model(theta, U_M, params + e), eq15_model(theta, U_M, params - e)
        assert jac[:, j] == pytest.approx((plus[0] - minus[0]) / (2 * h[j]), rel=1e-6, abs=1e-6)
        assert dt0[j] == pytest.approx((plus[3] - minus[3]) / (2 * h[j]), rel=1e-6)
    dth = 1e-7
    fd = (eq15_model(theta + dth, U_M, params)[0] - eq15_model(theta - dth, U_M, params)[0]) / (
        2 * dth
    )
    assert du_dtheta == pytest.approx(fd, rel=1e-7)
    assert t0 == pytest.approx(float(undistort((U_M - params[1]) / params[0], *params[2:])))


@pytest.mark.parametrize("step", ["literal", "affine"])
@pytest.mark.parametrize("lens", LENSES)
def test_least_squares_recovers_noise_free_replicas(sim_edges, lens, step):
    fx, u0, k1, k2 = LENSES[lens]
    for u, theta in (synth(fx, u0, k1, k2)[:2], sim_edges(lens, 1)):
        s = solve_paper(u, theta, U_M, distortion_step=step)
        assert s.converged, s.message
        assert s.iterations <= 6  # measured 1-3
        # measured, worst case: fx 1.6e-12 relative, u0 2.1e-8 px, k1 6e-11, k2 1.0e-9
        assert s.fx_px == pytest.approx(fx, rel=1e-10)
        assert s.u0_px == pytest.approx(u0, abs=1e-7)
        assert (s.k1, s.k2) == pytest.approx((k1, k2), abs=1e-8)
        assert s.tan_theta0 == pytest.approx(float(undistort((U_M - u0) / fx, k1, k2)), abs=1e-10)
        assert np.max(np.abs(s.residuals_px)) < 1e-8
        assert s.joint_history[0].k1 == 0.0 and len(s.joint_history) == 11


def test_stop_rule_is_reported_not_decisive():
    fx, u0, k1, k2 = LENSES["6mm"]
    u, theta, _ = synth(fx, u0, k1, k2)
    s = solve_paper(u, theta, U_M)  # literal eq. 16: 0.94/round, not settled in 15
    assert s.stop_rule.met is False and s.stop_rule.round is None
    assert s.stop_rule.rounds_run == 15
    rows = s.joint_history
    assert 1.0 < fx - rows[-1].fx_px < 10.0  # round 10 is 6.2 px low (measured)
    assert s.converged and s.fx_px == pytest.approx(fx, rel=1e-10)
    t = solve_paper(u, theta, U_M, rel_tol=1e-12, max_rounds=1, history_rounds=1)
    assert not t.stop_rule.met and len(t.joint_history) == 2 and t.stop_rule.rounds_run == 1
    assert t.converged and t.u0_px == pytest.approx(u0, abs=1e-7)
    # 16 mm: the rule is met at round 1 although the rounds are far from their end
    fx, u0, k1, k2 = LENSES["16mm"]
    u, theta, _ = synth(fx, u0, k1, k2)
    s16 = solve_paper(u, theta, U_M)
    assert s16.stop_rule.met and s16.stop_rule.round <= 2
    assert abs(s16.joint_history[s16.stop_rule.round].u0_px - u0) > 1.0  # measured 2.5 px


@pytest.mark.parametrize(("lens", "seeds"), [("6mm", 60), ("16mm", 60)])
def test_noisy_spread_matches_bound_and_stated_sigma(sim_edges, lens, seeds):
    """Independent edge errors (0.03 px, 5e-4 deg): the least-squares solution is as
    precise as the model allows, and says so (measured sd / bound for fx, u0: 1.12, 1.03
    at 6 mm, 0.90, 0.97 at 16 mm; stated sigma / bound 0.99-1.00)."""
    truth = np.array(LENSES[lens])
    u, theta = sim_edges(lens, 1)
    bound = np.sqrt(
        np.diag(
            least_squares_bound(
                theta, U_M, truth, u_sigma_px=SIGMA_U_PX, theta_sigma_rad=SIGMA_THETA_RAD
            )
        )
    )
    err, stated = [], []
    for seed in range(seeds):
        s = solve_paper(*noisy(u, theta, seed), U_M, ONE_ROUND)
        assert s.converged, s.message
        err.append(s.params - truth)
        stated.append(s.sigmas)
    sd = np.std(err, axis=0, ddof=1)
    # chi-square 95 % range of sd / sigma for 60 samples: about 0.82-1.18
    assert sd[:2] / bound[:2] == pytest.approx([1.0, 1.0], abs=0.2), sd / bound
    assert np.mean(stated, axis=0)[:2] == pytest.approx(bound[:2], rel=0.1)
    assert np.all(np.abs(np.mean(err, axis=0)[:2]) < 3 * sd[:2] / math.sqrt(seeds))  # no bias


def test_weights_from_per_edge_sigmas(sim_edges):
    """Where the crossings' errors differ (a third of them 10x worse in theta), weighting
    by sigma_u^2 + (du/dtheta)^2 sigma_theta^2 reaches the weighted bound, the
    unweighted fit spreads as its sandwich covariance says (wider), and chi^2/dof ~ 1
    when the sigmas are right."""
    truth = np.array(LENSES["6mm"])
    u, theta = sim_edges("6mm", 1)
    sig_theta = np.where(np.arange(u.size) % 3 == 0, 10.0, 1.0) * SIGMA_THETA_RAD
    bound = least_squares_bound(theta, U_M, truth, u_sigma_px=SIGMA_U_PX, theta_sigma_rad=sig_theta)
    _, jac, du_dtheta, _, _ = eq15_model(theta, U_M, truth)
    var = SIGMA_U_PX**2 + (du_dtheta * sig_theta) ** 2
    ols = np.linalg.pinv(jac)
    sandwich = ols @ (var[:, None] * ols.T)
    sd_bound, sd_sandwich = np.sqrt(np.diag(bound)), np.sqrt(np.diag(sandwich))
    assert np.all(sd_bound[:2] < 0.9 * sd_sandwich[:2])  # the weights should matter here
    e_w, e_u, chi2 = [], [], []
    for seed in range(60):
        un, tn = noisy(u, theta, seed, sigma_theta=sig_theta)
        w = solve_paper(un, tn, U_M, ONE_ROUND, u_sigma_px=SIGMA_U_PX, theta_sigma_rad=sig_theta)
        assert w.converged and w.weighted
        e_w.append(w.params - truth)
        chi2.append(w.chi2_per_dof)
        # the plain (unweighted, no rejection) least squares: its sandwich covariance
        e_u.append(solve_paper(un, tn, U_M, ONE_ROUND, reject_sigma=0.0).params - truth)
    sd_w, sd_u = np.std(e_w, axis=0, ddof=1), np.std(e_u, axis=0, ddof=1)
    assert sd_w[:2] / sd_bound[:2] == pytest.approx([1.0, 1.0], abs=0.2)
    assert sd_u[:2] / sd_sandwich[:2] == pytest.approx([1.0, 1.0], abs=0.2)
    assert np.all(sd_w[:2] < sd_u[:2])
    assert np.mean(chi2) == pytest.approx(1.0, abs=0.05)
    # noise-free data with weights: still exact
    s = solve_paper(u, theta, U_M, u_sigma_px=SIGMA_U_PX, theta_sigma_rad=sig_theta)
    assert s.converged and s.params == pytest.approx(truth, rel=1e-10, abs=1e-8)


def test_edge_errors_whiten_to_unit_covariance():
    g = np.linspace(1000.0, 1400.0, 12)
    stripe = np.repeat([3, 1, 2], 4)
    model = edge_errors(g, 0.03, 1e-5, stripe=stripe, reference_sigma_rad=5e-6)
    c = model.matrix()
    assert c[0, 1] == pytest.approx(5e-6**2 * g[0] * g[1]) and c[0, 4] == 0.0
    w = model.whiten(np.eye(12))
    assert w @ c @ w.T == pytest.approx(np.eye(12), abs=1e-12)
    assert edge_errors(g) is None
    with pytest.raises(LinecalError, match="go together"):
        edge_errors(g, 0.03, stripe=stripe)


def test_reference_pan_error_common_to_a_stripe(workflow_config):
    """The reference capture's pan error (the turntable's 3e-4 deg) shifts every theta_i
    of its stripe: independent-edge sigmas then understate the fx spread at 16 mm;
    with `stripe` and `reference_sigma_rad` the fit weights it (generalised least
    squares), spreads as its bound says and states a sigma that covers. Measured: fx
    spread / stated sigma 1.44 without the term; with it, spread / bound 0.87 (fx),
    0.97 (u0), stated / spread 1.14, 1.02, and the fx spread 0.73x smaller."""
    truth = np.array(LENSES["16mm"])
    spec, seeds = simulate.session_spec(workflow_config["simulation"], "16mm", 1)
    sim = simulate.simulate_session(spec, seeds, make_image=False)
    u_parts = [sw["u_true_px"][0] for sw in sim.sweeps]
    stripe = np.concatenate([np.full(p.size, i) for i, p in enumerate(u_parts)])
    u = np.concatenate(u_parts)
    keep = np.isfinite(u) & (u >= 4) & (u <= PIXELS - 5)
    u, stripe = u[keep], stripe[keep]
    theta = theta_of(u, *truth)
    sigma_ref = math.radians(3e-4)
    errors = {"u_sigma_px": SIGMA_U_PX, "theta_sigma_rad": SIGMA_THETA_RAD}
    with_ref = {**errors, "stripe": stripe, "reference_sigma_rad": sigma_ref}
    bound = np.sqrt(np.diag(least_squares_bound(theta, U_M, truth, **with_ref)))
    e_plain, s_plain, e_ref, s_ref = [], [], [], []
    for seed in range(60):
        un, tn = noisy(u, theta, seed)
        tn = tn + np.random.default_rng(10_000 + seed).normal(0, sigma_ref, 10)[stripe]
        plain = solve_paper(un, tn, U_M, ONE_ROUND, **errors)
        ref = solve_paper(un, tn, U_M, ONE_ROUND, **with_ref)
        assert plain.converged and ref.converged
        e_plain.append(plain.params - truth)
        s_plain.append(plain.sigmas)
        e_ref.append(ref.params - truth)
        s_ref.append(ref.sigmas)
    sd_plain, sd_ref = np.std(e_plain, axis=0, ddof=1), np.std(e_ref, axis=0, ddof=1)
    stated_plain, stated_ref = np.mean(s_plain, axis=0), np.mean(s_ref, axis=0)
    assert sd_plain[0] > 1.2 * stated_plain[0]  # fx: confidently wrong without the term
    assert sd_ref[:2] / bound[:2] == pytest.approx([1.0, 1.0], abs=0.2)
    assert stated_ref[:2] / sd_ref[:2] == pytest.approx([1.0, 1.0], abs=0.2)
    assert sd_ref[0] < sd_plain[0]


# ----------------------------------------------------------------- common crossing offset


@pytest.mark.parametrize("lens", LENSES)
def test_common_offset_sensitivity_against_truth(sim_edges, lens):
    """Crossings all measured at u_m +- delta (the same pixels' bias): the least-squares
    solution moves by delta * sensitivity; at 16 mm about 15x less than the affine fixed
    point's (measured 14 vs 222 px of u0 per px on this edge set)."""
    truth = np.array(LENSES[lens])
    u, theta = sim_edges(lens, 1)
    delta = 0.01
    at = {d: theta_of(u, *truth, u_ref_px=U_M + d) for d in (delta, -delta)}  # crossings

    def response(name):  # two-sided, from data whose crossings really are off
        return (estimate(u, at[delta], U_M, name) - estimate(u, at[-delta], U_M, name)) / (
            2 * delta
        )

    sens = common_offset_sensitivity(u, theta, U_M, "least_squares", delta_px=delta)
    assert sens.d_params[:2] == pytest.approx(response("least_squares")[:2], rel=0.01, abs=0.02)
    # the first-order prediction, J^+ dm/du_m, from the model's own derivatives
    _, jac, du_dtheta, t0, _ = eq15_model(theta, U_M, truth)
    fx, _, k1, k2 = truth
    dm_dum = du_dtheta / (1 + t0**2) / (fx * (1 + 3 * k1 * t0**2 + 5 * k2 * t0**4))
    first_order = np.linalg.lstsq(jac, dm_dum, rcond=None)[0]
    assert sens.d_params[:2] == pytest.approx(first_order[:2], rel=0.01)
    assert abs(sens.u0_px_per_px) < 20.0  # measured 11.2 / 14.1 / 14.3
    if lens == "16mm":
        affine = common_offset_sensitivity(u, theta, U_M, "affine", delta_px=delta)
        assert affine.u0_px_per_px == pytest.approx(response("affine")[1], rel=0.02)
        assert abs(affine.u0_px_per_px) > 5 * abs(sens.u0_px_per_px)


def test_estimators():
    fx, u0, k1, k2 = LENSES["8mm"]
    u, theta, _ = synth(fx, u0, k1, k2, n=80)
    for name in ESTIMATORS:
        assert estimate(u, theta, U_M, name) == pytest.approx(LENSES["8mm"], rel=1e-8, abs=1e-5)
    with pytest.raises(LinecalError, match="estimator"):
        estimate(u, theta, U_M, "paper")


# ----------------------------------------------------------------- too little data, output


@pytest.mark.parametrize("n", [0, 3, 5])
def test_too_few_edges_is_a_solution_saying_so(n):
    fx, u0, k1, k2 = LENSES["6mm"]
    u, theta, _ = synth(fx, u0, k1, k2, n=max(n, 1))
    s = solve_paper(u[:n], theta[:n], U_M)
    assert not s.converged and f"only {n} edges" in s.message and "min_edges" in s.message
    assert math.isnan(s.fx_px) and s.n_edges == n and not s.stop_rule.met
    d = s.to_dict()
    assert d["converged"] is False and d["history"]["joint"] == []
    yaml.safe_dump(d)


def test_edges_that_do_not_determine_the_model():
    """Enough edges, but on only three distinct directions: rank < 4, no exception."""
    fx, u0, k1, k2 = LENSES["6mm"]
    u, theta, _ = synth(fx, u0, k1, k2, n=3)
    s = solve_paper(np.tile(u, 4), np.tile(theta, 4), U_M)
    assert not s.converged and "do not determine" in s.message
    assert np.all(np.isnan(s.covariance))


def test_failures_after_round_0_are_reported_not_raised(monkeypatch):
    fx, u0, k1, k2 = LENSES["6mm"]
    u, theta, _ = synth(fx, u0, k1, k2)
    # the least-squares iterations cut short: converged False, no covariance
    s = solve_paper(u, theta, U_M, ls_max_iterations=1)
    assert not s.converged and "within 1" in s.message and np.all(np.isnan(s.covariance))
    # a Section 2.4 round that cannot be computed ends the record, not the solve
    real, calls = paper_module.joint_round, []

    def failing_round(*args):
        calls.append(1)
        if len(calls) == 3:
            raise LinecalError(None, "k1, k2 cannot be inverted", "recapture")
        return real(*args)

    monkeypatch.setattr(paper_module, "joint_round", failing_round)
    s = solve_paper(u, theta, U_M)
    assert s.stop_rule.rounds_run == 2 and len(s.joint_history) == 3
    assert "round 3" in s.stop_rule.failure and not s.stop_rule.met
    assert s.converged and s.u0_px == pytest.approx(u0, abs=1e-7)


def test_uncertainty_belongs_to_the_solution(sim_edges):
    u, theta = noisy(*sim_edges("16mm", 2), seed=7)
    s = solve_paper(u, theta, U_M)
    unc = paper_uncertainty(u, theta, U_M, s)
    assert unc["u0_sigma_px"] == s.u0_sigma_px and unc["covariance"] == s.covariance.tolist()
    # s^2 (J^T J)^-1 at the solution: the bound with the residuals' noise, at the estimate
    s2 = float(s.residuals_px @ s.residuals_px) / (u.size - 4)
    again = least_squares_bound(theta, U_M, s.params, u_sigma_px=math.sqrt(s2))
    assert s.covariance == pytest.approx(again, rel=1e-6)
    assert s.noise_px == pytest.approx(math.sqrt(s2))
    with pytest.raises(LinecalError, match="not those"):
        paper_uncertainty(u[:-1], theta[:-1], U_M, s)


def test_to_dict_is_plain_yaml():
    fx, u0, k1, k2 = LENSES["8mm"]
    u, theta, _ = synth(fx, u0, k1, k2, n=40)
    u, theta = noisy(u, theta, 3)
    sol = solve_paper(u, theta, U_M, u_sigma_px=SIGMA_U_PX, theta_sigma_rad=SIGMA_THETA_RAD)
    d = sol.to_dict()
    assert list(d)[:8] == [
        "fx_px",
        "u0_px",
        "k1",
        "k2",
        "tan_theta0",
        "converged",
        "iterations",
        "message",
    ]
    assert d["n_edges"] == 40 and type(d["converged"]) is bool and d["weighted"] is True
    assert d["fx_sigma_px"] == sol.fx_sigma_px > 0
    assert list(d["stop_rule"]) == ["met", "round", "rounds_run", "failure"]
    assert d["history"]["distortion_step"] == "literal"
    assert list(d["history"]["intrinsics"][0]) == ["iteration", "fx_px", "tan_theta0", "u0_px"]
    assert list(d["history"]["joint"][0]) == ["iteration", "fx_px", "u0_px", "k1", "k2"]
    assert yaml.safe_load(yaml.safe_dump(d)) == d  # safe_dump refuses numpy types
    assert "residuals_px" not in d
    assert len(sol.to_dict(residuals=True)["residuals_px"]) == 40


def test_applicability():
    # symmetric hand case: u0 at the sensor middle, half field 10 deg -> beta = 20 deg / 1000
    fx = 500.0 / math.tan(math.radians(10.0))
    a = applicability(fx, 499.5, 1000, 0.0129)
    assert a["beta_deg"] == pytest.approx(0.02, rel=1e-12) and a["ok"]
    assert not applicability(fx, 499.5, 1000, 0.03)["ok"]
    # the paper: the 16 mm lens is at the limit of the 0.0129 deg turntable, 6 mm is not
    b16 = applicability(*LENSES["16mm"][:2], PIXELS, 0.0129)["beta_deg"]
    assert 1.0 < b16 / 0.0129 < 1.1
    assert applicability(*LENSES["6mm"][:2], PIXELS, 0.0129)["beta_deg"] > 2 * 0.0129


# ------------------------------------------------------------ gross outliers


@pytest.mark.parametrize("lens", ["6mm", "8mm", "16mm"])
def test_least_squares_shrugs_off_crossings_on_the_wrong_edge(lens, sim_edges):
    """A few crossings on a neighbouring edge (theta 0.4-18 deg off, as tracks that swapped
    gave on independent sessions) leave the least-squares answer where the clean edges
    put it: every outlier rejected (and named), no clean edge rejected, fx and u0 within
    3 sigma of the truth; with rejection off the same edges break the paper's rounds
    (eq. 11 on its bound) or move fx by many sigmas."""
    u, theta = sim_edges(lens, 1)
    u, theta = noisy(u, theta, 7)
    bad = np.array([3, 40, 77, 120, 151]) % u.size
    offsets_deg = np.array([0.4, -2.2, 4.3, -9.0, 18.0])
    theta_bad = theta.copy()
    theta_bad[bad] += np.radians(offsets_deg)
    sigmas = {"u_sigma_px": SIGMA_U_PX, "theta_sigma_rad": SIGMA_THETA_RAD}
    sol = solve_paper(u, theta_bad, U_M, ONE_ROUND, **sigmas)
    assert sol.converged
    assert set(np.flatnonzero(sol.rejected)) == set(bad)
    fx, u0 = LENSES[lens][:2]
    assert abs(sol.fx_px - fx) < 3 * sol.fx_sigma_px
    assert abs(sol.u0_px - u0) < 3 * sol.u0_sigma_px
    assert sol.to_dict()["n_rejected"] == bad.size
    try:
        plain = solve_paper(u, theta_bad, U_M, ONE_ROUND, reject_sigma=0.0, **sigmas)
    except LinecalError as e:
        assert "eq. 11" in e.problem
    else:
        assert plain.n_rejected == 0
        assert abs(plain.fx_px - fx) > 10 * sol.fx_sigma_px  # what the rejection removed


def test_rejection_leaves_clean_edges_alone(sim_edges):
    """Gaussian edges: nothing is rejected at 5 robust sigmas, the answer is the plain one."""
    u, theta = noisy(*sim_edges("8mm", 2), 11)
    sol = solve_paper(u, theta, U_M, ONE_ROUND, u_sigma_px=SIGMA_U_PX)
    plain = solve_paper(u, theta, U_M, ONE_ROUND, u_sigma_px=SIGMA_U_PX, reject_sigma=0.0)
    assert sol.n_rejected == 0
    np.testing.assert_array_equal(sol.params, plain.params)


@pytest.mark.parametrize("xatol", [1e-12, 1e-5])
def test_brent_bounded_is_scipys_bounded_method_to_the_bit(xatol):
    """paper.brent_bounded (solve_paper's eq. 11 search without importing scipy.optimize)
    takes scipy's `minimize_scalar(method="bounded")` steps: the same x to the bit and
    the same number of calls, on eq. 11 of noisy edges and on functions whose minimum
    is on a bound, at a kink, flat or NaN, and with too few calls allowed."""
    from scipy.optimize import minimize_scalar

    from linecal.paper import brent_bounded, eq11_objective

    u, theta, _ = synth(1653.6, 801.0, -0.05, 0.1)
    u = u + np.random.default_rng(3).normal(0.0, 0.03, u.size)
    cases = [
        (eq11_objective, (-0.2, 0.2), (u, theta, U_M, 1650.0), 500),
        (eq11_objective, (-0.2, 0.2), (u, theta, U_M, 1660.0), 5),  # call limit
        (lambda x: (x - 0.3) ** 2, (0.0, 0.2), (), 500),  # on the bound
        (lambda x: abs(x - 1.0 / 3.0), (-1.0, 2.0), (), 500),  # a kink
        (lambda x: 1.0, (-1.0, 1.0), (), 500),  # flat
        (lambda x: math.nan if x > 0.1 else x * x, (-1.0, 1.0), (), 500),
    ]
    for func, (lo, hi), args, maxiter in cases:
        calls = []

        def counted(x, *a, func=func, calls=calls):
            calls.append(float(x))
            return func(x, *a)

        ref = minimize_scalar(
            func, bounds=(lo, hi), method="bounded", args=args,
            options={"xatol": xatol, "maxiter": maxiter},
        )  # fmt: skip
        x, message = brent_bounded(counted, lo, hi, args, xatol=xatol, maxiter=maxiter)
        assert np.array_equal(float(x), float(ref.x), equal_nan=True)
        assert len(calls) == ref.nfev
        assert (message is None) == bool(ref.success)
        assert message in (None, ref.message)


def test_eq11_search_is_scipys_on_the_equation_to_the_bit():
    """solve_tan_theta0 (eq. 11's vectors made once per search, `paper.eq11_vectors`) finds
    scipy's bounded minimum of eq. 11 as the paper writes it, evaluated afresh at each x:
    the same x to the bit, at several focal lengths."""
    from scipy.optimize import minimize_scalar

    from linecal.paper import solve_tan_theta0

    u, theta, _ = synth(1653.6, 801.0, -0.05, 0.1)
    u = u + np.random.default_rng(5).normal(0.0, 0.03, u.size)

    def eq11(x, fx):  # ||A x^2 + B x + C||^2, eqs. 9-11
        t, r = np.tan(theta), (u - U_M) / fx
        res = t * x * x + r * t * x + (t - r)
        return float(res @ res)

    for fx in (1640.0, 1653.6, 1670.0):
        ref = minimize_scalar(
            eq11, bounds=(-0.2, 0.2), method="bounded", args=(fx,),
            options={"xatol": 1e-12, "maxiter": 500},
        )  # fmt: skip
        assert solve_tan_theta0(u, theta, U_M, fx) == float(ref.x)
