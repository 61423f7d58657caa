"""Verify and drift (linecal.tools.verify) on observation-level 6 mm sweeps of the
built-in simulator (linecal.tools.sweeps; four stripes, known intrinsics):

- the calibration's stated covariance covers its error against the truth
  (chi-square 99 %, four intrinsics);
- a repeat sweep of the same lens passes; a refocus of fx by +0.05 % and a lens of
  the same label with u0 10 px and k1 0.008 away fail; with the calibration's
  intrinsics held the refocused sweep's residuals grow; with the turntable's
  systematic allowance common to both (same_turntable) the refocus stands out more;
- the same turntable is decided from what the sessions state (extra.turntable, else
  mount.id); the detection probability is the rate at which draws of the difference
  from the combined covariance exceed the threshold, and the smallest detected
  refocus is caught at 95 %; where a +0.05 % refocus is caught less often (another
  turntable: its systematic allowance), a PASS says its power is limited, by how much
  (the rate draws about the refocused truth fail), and what the same turntable resolves;
- projection_diff is eq. 15 (linecal.lensmodel, not mrcal) of B at A's rays; the
  fitted turn leaves a difference orthogonal to a turn; its sigma is the spread
  under draws from both covariances;
- lens_history: stable repeats are stable; a newest session moved by 5 sigma is
  `drifted`; a steady walk of 0.5 sigma per session is a `trend`; sessions sort by
  their captured dates.
"""

import copy
from dataclasses import replace
from pathlib import Path

import numpy as np
import pytest

from linecal import LinecalError, lensmodel, linefit
from linecal.tools import handover, sweeps, verify

ROOT = Path(__file__).resolve().parents[1]

NAMES = ("fx", "u0", "k1", "k2")


@pytest.fixture(scope="module")
def simulation(workflow_config):
    sim = copy.deepcopy(workflow_config["simulation"])
    sim["board"]["stripes"] = 4
    return sim


def blank(pixels=1436, lens="6mm"):
    return handover.LineCalibration(
        path="(test)", kind="session", name="test", lens=lens, method="mrcal",
        lensmodel="LENSMODEL_OPENCV4", intrinsics=(), pixels=pixels, names=NAMES,
        values=(), sigmas=(), covariance=np.eye(4),
    )  # fmt: skip


def known(values, cov, name="test", lens="6mm"):
    """A LineCalibration of given intrinsics and covariance."""
    return replace(
        blank(lens=lens),
        name=name,
        values=tuple(values),
        sigmas=tuple(np.sqrt(np.diag(cov))),
        intrinsics=handover.full_intrinsics("LENSMODEL_OPENCV4", NAMES, values),
        covariance=np.asarray(cov),
    )


@pytest.fixture(scope="module")
def calibrated(simulation):
    obs, meta, sim = sweeps.simulated_sweep(simulation, "06mm", 1, 0.03)
    fs = linefit.FitSettings(cross_validation=False)
    fit = linefit.fit_session(obs, meta, fs)
    cal = replace(verify.sweep_calibration(fit, blank(), fs.systematic_pan_shapes), path="s01")
    return cal, sim.truth["intrinsics"]


def test_the_stated_covariance_covers_the_truth(calibrated):
    cal, t = calibrated
    d = np.asarray(cal.values) - [t["fx_px"], t["u0_px"], t["k1"], t["k2"]]
    d2 = float(d @ np.linalg.solve(cal.covariance, d))
    assert d2 < verify.chi2_quantile(0.99, 4), f"d2 {d2:.1f}"


def test_a_repeat_passes_a_refocus_and_another_lens_fail(calibrated, simulation):
    cal, t = calibrated
    repeat = verify.verify_sweep(cal, *sweeps.simulated_sweep(simulation, "06mm", 2, 0.03)[:2])
    assert repeat.passed, repeat.summary()
    refocus = {"fx_px": t["fx_px"] * 1.0005}
    refocused = sweeps.simulated_sweep(simulation, "06mm", 3, 0.03, refocus)[:2]
    moved = verify.verify_sweep(cal, *refocused)
    assert not moved.passed, moved.summary()
    assert not moved.same_turntable  # the simulated sessions name no turntable
    obs, meta = refocused
    on_t1 = {**meta, "extra": {"turntable": "T1"}}
    common = verify.verify_sweep(cal, obs, on_t1, calibration_rig="turntable T1")
    assert common.same_turntable  # decided: both on turntable T1
    assert common.d2 > moved.d2  # the systematic allowance cancels: a sharper test
    assert common.smallest_fx_px < moved.smallest_fx_px < t["fx_px"] * 0.0005
    with pytest.raises(LinecalError, match="covariance_free"):
        verify.verify_sweep(replace(cal, covariance_free=None), *refocused, same_turntable=True)
    assert moved.rms_held_px > moved.rms_free_px
    other = {"u0_px": t["u0_px"] + 10.0, "k1": t["k1"] + 0.008}
    lens = verify.verify_sweep(cal, *sweeps.simulated_sweep(simulation, "06mm", 4, 0.03, other)[:2])
    assert not lens.passed and lens.d2 > moved.d2, lens.summary()
    assert set(lens.to_dict()["intrinsics"]) == set(NAMES)


def test_the_turntable_a_session_names():
    assert verify.rig_of({"extra": {"turntable": "RT-7"}, "mount": {"id": "m1"}}) == (
        "turntable RT-7"
    )
    assert verify.rig_of({"mount": {"id": "m1"}}) == "mount m1"
    assert verify.rig_of({"sensor": {"pixels": 10}}) is None


def test_detection_probability_is_the_rate_of_draws_that_fail():
    """Draws of the difference from the combined covariance about a true change: the
    rate at which either test fails (d2, or the refocus z2) is detection_probability's;
    no change fails at most 1 %; a change of fx alone at smallest_detected fails 95 %,
    sooner than by d2 alone (its 4-dof quantile at the same false-alarm rate)."""
    rng = np.random.default_rng(5)
    a = rng.normal(size=(4, 4))
    C = a @ a.T + 0.5 * np.eye(4)
    t, t1 = verify.thresholds(0.99, 4)
    L = np.linalg.cholesky(C)
    Ci = np.linalg.inv(C)
    for change in ([1.5, 0, 0, 0], [0, 2.0, -1.0, 0.5], [0, 0, 0, 0]):
        dp = np.asarray(change) + (L @ rng.normal(size=(4, 40000))).T
        w = dp @ Ci
        d2 = np.einsum("ij,ij->i", dp, w)
        z2 = w[:, 0] ** 2 / Ci[0, 0]
        want = verify.detection_probability(change, C)
        assert np.mean((d2 > t) | (z2 > t1)) == pytest.approx(want, abs=0.006), change
    assert verify.detection_probability([0, 0, 0, 0], C) <= 0.01
    small = verify.smallest_detected(C)
    assert verify.detection_probability([small, 0, 0, 0], C) == pytest.approx(0.95)
    lam_4dof_alone = verify.chi2_quantile(0.99, 4)  # d2 alone: its 95 % noncentrality
    from scipy.optimize import brentq
    from scipy.stats import ncx2

    lam = brentq(lambda x: ncx2.sf(lam_4dof_alone, 4, x) - 0.95, 1e-6, 1e3)
    assert small < 0.9 * np.sqrt(lam / Ci[0, 0])


def test_a_pass_on_another_turntable_says_its_power_is_limited_and_by_how_much():
    """Two calibrations of a 16 mm lens whose stated covariance is mostly the allowance
    for an unknown systematic turntable error (fx 1.6 px of it, 0.3 px the fit's own): on
    another turntable a +0.05 % refocus (2.1 px) is caught as often as draws of the
    sweep about the refocused truth fail verify (their rate), under 95 %, so a PASS
    reads "PASS, power limited" with the refocus caught 95 % of the time and the same
    turntable's; on the same turntable the refocus is caught (not limited)."""
    rng = np.random.default_rng(3)
    a = rng.normal(size=(4, 4)) * [0.3, 0.5, 1e-5, 4e-5]
    free = a @ a.T + np.diag([0.3, 0.5, 1e-5, 4e-5]) ** 2
    r = np.array([1.6, 3.0, 2e-5, -5e-5])  # the systematic error's response
    truth = np.array([4211.4, 985.6, -0.0072, 0.0804])
    cal = replace(known(truth, free + np.outer(r, r)), covariance_free=free)
    refocus = np.array([truth[0] * verify.REFOCUS_PCT / 100, 0, 0, 0])
    other = verify.compare(cal, replace(cal, values=tuple(truth + refocus)))
    same = verify.compare(cal, replace(cal, values=tuple(truth + refocus)), same_turntable=True)
    C = 2 * (free + np.outer(r, r))
    dp = refocus + (np.linalg.cholesky(C) @ rng.normal(size=(4, 20000))).T
    t, t1 = verify.thresholds(verify.QUANTILE, 4)
    w = dp @ np.linalg.inv(C)
    d2, z2 = np.einsum("ij,ij->i", dp, w), w[:, 0] ** 2 / np.linalg.inv(C)[0, 0]
    caught = float(np.mean((d2 > t) | (z2 > t1)))
    assert other.refocus_caught == pytest.approx(caught, abs=0.01) and caught < verify.POWER
    assert other.power_limited and other.smallest_fx_px > refocus[0]
    assert other.smallest_fx_same_px == pytest.approx(same.smallest_fx_px)
    assert not same.power_limited and same.smallest_fx_px < refocus[0]
    passing = verify.compare(cal, replace(cal, values=tuple(truth + np.array([0.5, 0, 0, 0]))))
    text = passing.summary()
    assert passing.passed and text.startswith("PASS, power limited"), text
    assert f"caught only {passing.refocus_caught:.0%}" in text and "--same-turntable" in text
    assert passing.to_dict()["power_limited"] is True
    assert "power limited" not in same.summary() and "resolves:" in same.summary()


def test_projection_diff_is_eq15_of_b_at_as_rays():
    a = known([1653.6, 801.0, -0.098, 0.24], np.diag([0.1, 0.2, 1e-5, 6e-5]) ** 2)
    b = known([1654.4, 803.0, -0.097, 0.24], np.diag([0.1, 0.2, 1e-5, 6e-5]) ** 2)
    d = verify.projection_diff(a, b, 57, fit_rotation=False)
    x_a = lensmodel.unproject_u(d["u_px"], *a.values)
    np.testing.assert_allclose(
        d["diff_px"], lensmodel.project_x(x_a, *b.values) - d["u_px"], atol=1e-6
    )
    r = verify.projection_diff(a, b, 57)
    x_r = np.tan(np.arctan(x_a) + np.radians(r["rotation_deg"]))
    np.testing.assert_allclose(
        r["diff_px"], lensmodel.project_x(x_r, *b.values) - r["u_px"], atol=1e-6
    )
    t_r = np.arctan(x_r)  # the turn's direction: d u_B / d angle
    h = lensmodel.project_x(np.tan(t_r + 1e-7), *b.values) - lensmodel.project_x(
        np.tan(t_r - 1e-7), *b.values
    )
    assert abs(h @ r["diff_px"]) / (np.linalg.norm(h) * np.linalg.norm(r["diff_px"])) < 1e-4


def test_projection_diff_sigma_is_the_spread_of_draws():
    rng = np.random.default_rng(3)
    L = rng.normal(size=(4, 4)) * np.array([0.2, 0.5, 2e-5, 8e-5])
    cov = L.T @ L / 4 + np.diag([0.1, 0.2, 1e-5, 6e-5]) ** 2
    a = known([1653.6, 801.0, -0.098, 0.24], cov)
    b = known([1653.6, 801.0, -0.098, 0.24], cov * 0.5)
    d = verify.projection_diff(a, b, 9, fit_rotation=False)
    u = d["u_px"]
    pa = rng.multivariate_normal(a.values, a.covariance, 4000)
    pb = rng.multivariate_normal(b.values, b.covariance, 4000)
    diffs = np.array(
        [
            lensmodel.project_x(lensmodel.unproject_u(u, *x), *y) - u
            for x, y in zip(pa, pb, strict=True)
        ]
    )
    np.testing.assert_allclose(diffs.std(axis=0), d["sigma_px"], rtol=0.06)


def history(values_fx, sigma=0.1, dates=None):
    cals = [
        known([fx, 801.0, -0.098, 0.24], np.diag([sigma, 0.2, 1e-5, 6e-5]) ** 2, name=f"s{i:02d}")
        for i, fx in enumerate(values_fx)
    ]
    return verify.lens_history(cals, dates or [""] * len(cals))


def test_lens_history_verdicts():
    rng = np.random.default_rng(5)
    assert history(1653.6 + 0.1 * rng.normal(size=6)).verdict == "stable"
    moved = history([*(1653.6 + 0.1 * rng.normal(size=5)), 1653.6 + 0.5 * np.sqrt(1.2)])
    assert moved.verdict == "drifted" and moved.sigmas_from_earlier["fx"][-1] > 2
    assert history(1653.6 + 0.05 * np.arange(8)).verdict == "trend"  # 0.5 sigma a session
    dated = history([1.0, 2.0, 3.0], dates=["2026-12-03", "2026-11-01", "2026-12-01"])
    assert dated.sessions == ("s01", "s02", "s00") and dated.dates[0] == "2026-11-01"
    assert history([1653.6]).verdict == "too few sessions"


def test_the_calibrations_turntable_is_the_one_its_fit_read(tmp_path):
    """calibration_rig reads the session.yaml the calibration's provenance names (its
    sha256 checked): its extra.turntable; None where the file is not the one read."""
    import yaml

    src = ROOT / "tests/data/foreign/sessions/25mm-foreign/s01/session.yaml"
    meta = yaml.safe_load(src.read_text())
    session_yaml = tmp_path / "data/s01/session.yaml"
    session_yaml.parent.mkdir(parents=True)
    session_yaml.write_text(yaml.safe_dump({**meta, "extra": {"turntable": "RT-7"}}))
    folder = tmp_path / "results/s01"
    folder.mkdir(parents=True)
    row = {
        "name": "session_yaml",
        "path": str(session_yaml),
        "sha256": handover.sha256(session_yaml),
    }
    (folder / "mrcal.yaml").write_text(yaml.safe_dump({"provenance": {"inputs": [row]}}))
    cal = replace(blank(), path=str(folder / "calibration.yaml"))
    assert verify.calibration_rig(cal) == "turntable RT-7"
    session_yaml.write_text(yaml.safe_dump(meta))  # changed since the fit read it
    assert verify.calibration_rig(cal) is None
