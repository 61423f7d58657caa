"""The paper's solver (linecal.paper) against ground truth.

Synthetic edges come from known fx, u0, k1, k2 through the lens model of
record (eq. 15, `linecal.lensmodel`), with theta0 the direction of the image
centre u_m, over the Table 1 means of the paper's three lenses.

Proves:
- eq. 8 and eq. 11 (Brent) on hand-checkable data; a Brent optimum on a bound,
  and bad input, are LinecalErrors;
- without distortion the truth is a fixed point of every Section 2.2 round and
  is recovered by `solve_paper` (6 mm: fx to 1e-9 relative, u0 to 1e-6 px);
- with distortion the truth is a fixed point of the Section 2.4 round (both
  readings of eq. 16) and the solver with its defaults recovers it (fx to
  1e-7 relative, u0 to 0.01 px on all three lenses); eq. 16 taken literally
  contracts only ~6 %/round, so within the paper's 15 rounds it does NOT
  settle (asserted), while linecal's reading (affine nuisance columns)
  settles the 6 mm replica within 8 rounds the way the paper's Table 3 does;
- the Section 2.2 loop on distorted data behaves like the paper's Table 2;
- noisy data (0.02 px, 0.0005 deg) land within 4 sigma of the linearised
  least-squares spread;
- non-convergence is reported with the paper's recapture advice;
- the Section 3.3 applicability figure.
"""

import itertools
import math

import numpy as np
import pytest
import yaml

from linecal.errors import LinecalError
from linecal.lensmodel import project_x, undistort, unproject_u
from linecal.paper import (
    PaperSettings,
    applicability,
    distortion_eq16,
    initial_fx,
    intrinsics_loop,
    intrinsics_round,
    joint_round,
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


def synth(fx, u0, k1, k2, n=250):
    """Noise-free edges over the sensor: (u_px, theta_rad, tan_theta0_true)."""
    t0 = float(undistort((U_M - u0) / fx, k1, k2))  # the image centre looks along theta0
    x = unproject_u(np.linspace(5.0, PIXELS - 6.0, n), fx, u0, k1, k2)
    theta = np.arctan(x) - math.atan(t0)
    u = project_x(np.tan(theta + math.atan(t0)), fx, u0, k1, k2)
    return u, theta, t0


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
    ("u", "theta", "match"),
    [
        ([1.0, 2.0, 3.0], [0.1, 0.2, 0.3], "only 3 edges"),
        ([1.0, 2.0, np.nan, 4.0], [0.1, 0.2, 0.3, 0.4], "NaN"),
        ([1.0, 2.0, 3.0, 4.0], [0.0, 0.0, 0.0, 0.0], "~0"),
        ([1.0, 2.0, 3.0, 4.0], [0.1, 0.2, 0.3], "theta_rad values"),
        ([1.0, 2.0, 3.0, 4.0], [10.0, 20.0, 30.0, 40.0], "degrees"),
    ],
)
def test_bad_input(u, theta, match):
    with pytest.raises(LinecalError, match=match) as e:
        solve_paper(u, theta, U_M)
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
    loop = intrinsics_loop(u, theta, U_M, PaperSettings(max_rounds=250, history_rounds=250))
    assert loop.converged
    assert loop.fx_px == pytest.approx(fx, rel=1e-10)
    assert loop.u0_px == pytest.approx(u0, abs=1e-5)


def test_no_distortion_recovered_with_paper_defaults():
    fx, u0, _, _ = LENSES["6mm"]
    u, theta, t0 = synth(fx, u0, 0.0, 0.0)
    s = solve_paper(u, theta, U_M)
    # measured: fx 8e-11 relative, u0 7e-8 px, k1, k2 ~ 4e-9
    assert s.fx_px == pytest.approx(fx, rel=1e-9)
    assert s.u0_px == pytest.approx(u0, abs=1e-6)
    assert s.tan_theta0 == pytest.approx(t0, abs=1e-9)
    assert abs(s.k1) < 1e-7 and abs(s.k2) < 1e-7
    assert np.max(np.abs(s.residuals_px)) < 1e-5


@pytest.mark.parametrize("lens", LENSES)
def test_distorted_joint_round_fixed_point(lens):
    fx, u0, k1, k2 = LENSES[lens]
    u, theta, t0 = synth(fx, u0, k1, k2)
    assert distortion_eq16(u, theta, fx, u0, t0) == pytest.approx((k1, k2), abs=1e-12)
    literal = distortion_eq16(u, theta, fx, u0, t0, affine=False)
    assert literal == pytest.approx((k1, k2), abs=1e-12)
    k1r, k2r, sub = joint_round(u, theta, U_M, fx, u0, t0, PaperSettings(settle_tol_px=1e-10))
    assert (k1r, k2r) == pytest.approx((k1, k2), abs=1e-12)
    assert sub.fx_px == pytest.approx(fx, rel=1e-10)
    assert sub.u0_px == pytest.approx(u0, abs=1e-5)
    assert sub.tan_theta0 == pytest.approx(t0, abs=1e-9)


@pytest.mark.parametrize(
    # fx relative, u0 px, k1, k2, tan theta0; measured with the defaults (settle_tol_px 1e-6):
    # 6 mm 1e-8 / 2e-5 px, 8 mm 2e-8 / 1e-4 px, 16 mm 3e-8 / 2e-3 px
    ("lens", "tol"),
    [
        ("6mm", (1e-7, 1e-3, 1e-6, 1e-5, 1e-7)),
        ("8mm", (1e-7, 1e-3, 1e-6, 1e-5, 1e-7)),
        ("16mm", (1e-7, 1e-2, 1e-5, 1e-4, 1e-6)),
    ],
)
def test_distorted_recovered(lens, tol):
    fx, u0, k1, k2 = LENSES[lens]
    u, theta, t0 = synth(fx, u0, k1, k2)
    s = solve_paper(u, theta, U_M)
    assert s.converged, s.message
    assert s.iterations <= 15
    assert s.fx_px == pytest.approx(fx, rel=tol[0])
    assert s.u0_px == pytest.approx(u0, abs=tol[1])
    assert s.k1 == pytest.approx(k1, abs=tol[2])
    assert s.k2 == pytest.approx(k2, abs=tol[3])
    assert s.tan_theta0 == pytest.approx(t0, abs=tol[4])
    assert len(s.joint_history) == 11  # the paper's 10 rounds on record, then on to settle
    assert s.rounds_run >= 10


def test_literal_eq16_does_not_settle_in_the_papers_rounds():
    """Eq. 16 alone heads for the truth at ~6 %/round: 15 rounds are not enough."""
    fx, u0, k1, k2 = LENSES["6mm"]
    u, theta, _ = synth(fx, u0, k1, k2)
    s = solve_paper(u, theta, U_M, distortion_step="literal")
    assert not s.converged and s.iterations == 15
    assert "recapture" in s.message
    rows = s.joint_history
    assert all(b.fx_px > a.fx_px and b.u0_px > a.u0_px for a, b in itertools.pairwise(rows))
    assert 1.0 < fx - s.fx_px < 10.0  # measured 4.4 px low
    assert 1.0 < u0 - s.u0_px < 10.0  # measured 3.7 px low


def test_replica_converges_the_papers_way():
    """Table 3: a big first step in fx, u0 and k, then settling within a few rounds.

    The paper: fx 1648.0 -> 1658.6 -> 1657.5 -> 1657.2, u0 788.8 -> 799.1 -> 800.7
    -> 801.1, k1 -0.078 at round 1, settled at round 4. Measured here: fx
    1642.2 -> 1653.8 -> 1653.5, u0 789.8 -> 797.0 -> 799.4 -> 800.4, k1 -0.115 at
    round 1, the 0.5 % rule met at round 7 (k2 is the last to settle).
    """
    fx, u0, k1, k2 = LENSES["6mm"]
    u, theta, _ = synth(fx, u0, k1, k2)
    s = solve_paper(u, theta, U_M)
    rows = s.joint_history
    assert s.converged and 3 <= s.iterations <= 8
    assert (rows[0].k1, rows[0].k2) == (0.0, 0.0)
    assert rows[0].fx_px == s.intrinsics_history[-1].fx_px  # Table 3 row 0 = Table 2 result
    assert rows[1].fx_px - rows[0].fx_px > 5.0  # the paper: +10.6 px
    assert rows[1].u0_px - rows[0].u0_px > 5.0  # the paper: +10.3 px
    assert rows[1].k1 < 0 and rows[1].k2 > 0
    assert abs(rows[4].u0_px - u0) < 0.5 and abs(rows[4].fx_px - fx) < 0.1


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


def linearised_sd(fx, u0, k1, k2, u, theta, sigma_u, sigma_theta):
    """1-sigma of (fx, u0, k1, k2) for weighted least squares of eq. 15 (theta0 from u_m)."""

    def model(p):
        t0 = float(undistort((U_M - p[1]) / p[0], p[2], p[3]))
        return project_x(np.tan(theta + math.atan(t0)), *p)

    p0 = np.array([fx, u0, k1, k2])
    h = np.array([1e-4, 1e-4, 1e-7, 1e-7])
    J = np.column_stack(
        [
            (model(p0 + h[j] * e) - model(p0 - h[j] * e)) / (2 * h[j])
            for j, e in enumerate(np.eye(4))
        ]
    )
    t0 = float(undistort((U_M - u0) / fx, k1, k2))
    x = np.tan(theta + math.atan(t0))
    du_dtheta = fx * (1 + 3 * k1 * x**2 + 5 * k2 * x**4) * (1 + x**2)
    var = sigma_u**2 + (du_dtheta * sigma_theta) ** 2
    return np.sqrt(np.diag(np.linalg.inv(J.T @ (J / var[:, None]))))


def test_noisy_within_expected_spread():
    fx, u0, k1, k2 = LENSES["6mm"]
    u, theta, _ = synth(fx, u0, k1, k2)
    sigma_u, sigma_theta = 0.02, math.radians(0.0005)
    sd = linearised_sd(fx, u0, k1, k2, u, theta, sigma_u, sigma_theta)
    # about fx 0.021 px, u0 0.033 px, k1 2.3e-4, k2 9e-4
    rng = np.random.default_rng(2017)
    s = solve_paper(
        u + rng.normal(0, sigma_u, u.size),
        theta + rng.normal(0, sigma_theta, u.size),
        U_M,
    )
    err = np.array([s.fx_px - fx, s.u0_px - u0, s.k1 - k1, s.k2 - k2])
    assert s.converged
    assert np.all(np.abs(err) < 4 * sd), f"errors / sigma = {err / sd}"
    assert 0.5 * sigma_u < np.std(s.residuals_px) < 2 * math.hypot(sigma_u, fx * sigma_theta)


def test_not_converged_reports_recapture():
    fx, u0, k1, k2 = LENSES["6mm"]
    u, theta, _ = synth(fx, u0, k1, k2)
    s = solve_paper(u, theta, U_M, rel_tol=1e-12, max_rounds=1)
    assert not s.converged and s.iterations == 1
    assert "recapture" in s.message and len(s.joint_history) == 2


def test_to_dict_is_plain_yaml():
    fx, u0, k1, k2 = LENSES["8mm"]
    u, theta, _ = synth(fx, u0, k1, k2, n=40)
    d = solve_paper(u, theta, U_M).to_dict()
    assert list(d)[:10] == [
        "fx_px",
        "u0_px",
        "k1",
        "k2",
        "tan_theta0",
        "converged",
        "iterations",
        "rounds_run",
        "message",
        "n_edges",
    ]
    assert d["n_edges"] == 40 and type(d["converged"]) is bool
    assert list(d["history"]["intrinsics"][0]) == ["iteration", "fx_px", "tan_theta0", "u0_px"]
    assert list(d["history"]["joint"][0]) == ["iteration", "fx_px", "u0_px", "k1", "k2"]
    assert yaml.safe_load(yaml.safe_dump(d)) == d  # safe_dump refuses numpy types
    assert "residuals_px" not in d
    assert len(solve_paper(u, theta, U_M).to_dict(residuals=True)["residuals_px"]) == 40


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
