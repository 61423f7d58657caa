"""The answer of record (linecal.recommend) and the cross-check of one session
(linecal.crosscheck), on hand-made blocks whose outcome is known:

- both methods converged and agree, halves agree: mrcal, no flags;
- the fit's halves disagree (cross_validation.ok false): the paper is the
  answer within Section 3.3's range when it agrees with the fit, its sigmas
  widened to cover the difference; never when it differs (an offset the paper
  assumes away: the foreign 16 mm session's +42 px at a 0.12 px sigma), then
  the fit with its sigmas widened to cover its halves' difference; none where
  neither is possible; the flag and the cross-check verdict say "halves
  disagree" with the worst sigma;
- the methods differ by more than 3 sigma: mrcal, flagged with the cause;
- a method without a result: the other, flagged, the cross-check showing the
  other's numbers alone (NaN differences) and saying which;
- outside Section 3.3's range the paper alone is not recommended.
"""

import math

import pytest

from linecal.crosscheck import COLUMNS, crosscheck_row
from linecal.recommend import recommend
from linecal.record import Calibration

PIXELS = 1436


def paper_block(fx=1653.6, u0=801.0, converged=True):
    nan = math.nan
    if not converged:
        return {
            **dict.fromkeys(("fx_px", "u0_px", "k1", "k2", "tan_theta0"), nan),
            "converged": False,
            "message": "only 3 edges with a crossing",
        }
    return {
        "fx_px": fx,
        "u0_px": u0,
        "k1": -0.0983,
        "k2": 0.2418,
        "tan_theta0": -0.05,
        "converged": True,
        "fx_sigma_px": 0.06,
        "u0_sigma_px": 0.09,
        "k1_sigma": 6e-4,
        "k2_sigma": 3e-3,
    }


def mrcal_block(fx=1653.6, u0=801.0, cv=None):
    u = [i * (PIXELS - 1) / 9 for i in range(10)]
    block = {
        "lensmodel": "LENSMODEL_OPENCV4",
        "intrinsics": [fx, fx, u0, 0.0, -0.0983, 0.2418, 0.0, 0.0],
        "fx_px": fx,
        "u0_px": u0,
        "k1": -0.0983,
        "k2": 0.2418,
        "fx_sigma_px": 0.03,
        "u0_sigma_px": 0.04,
        "k1_sigma": 2e-5,
        "k2_sigma": 1e-4,
        "rms_px": 0.03,
        "noise_px": 0.03,
        "n_observations": 1000,
        "n_rejected": 0,
        "axis_offset_mm": {"z": 0.0, "z_sigma": 0.01},
        "converged": True,
        "distortion_band": {
            "u_px": u,
            "displacement_px": [0.0] * 10,  # unused by these checks but the far end's
            "sigma_px": [0.002] * 10,
        },
    }
    if cv is not None:
        block["cross_validation"] = {"ok": cv <= 3, "worst_sigma": cv}
    return block


def calibration(paper, mrcal, in_range=True):
    from linecal import lensmodel

    if mrcal is not None and mrcal.get("converged"):
        band = mrcal["distortion_band"]
        band["displacement_px"] = [
            float(lensmodel.displacement_px(u, mrcal["fx_px"], mrcal["u0_px"], -0.0983, 0.2418))
            for u in band["u_px"]
        ]
    return Calibration(
        path="x/calibration.yaml",
        session_path="lab/s01",
        lens="6mm",
        session="s01",
        nominal_focal_length_mm=6.0,
        pixels=PIXELS,
        pixel_pitch_um=3.2,
        sensor={"pixels": PIXELS, "pixel_pitch_um": 3.2},
        paper=paper,
        intrinsics_history=[],
        joint_history=[],
        mrcal=mrcal if mrcal is None or mrcal.get("converged") else None,
        applicability={"alpha_deg": 0.0129, "beta_deg": 0.03 if in_range else 0.01, "ok": in_range},
        mrcal_message="" if mrcal is not None else "the observations do not determine fx",
    )


def test_both_agree_mrcal_is_recommended():
    cal = calibration(paper_block(), mrcal_block(cv=1.2))
    rec = recommend(cal).to_dict()
    assert rec["method"] == "mrcal" and rec["flags"] == []
    assert rec["reason"].startswith("the generalised fit converged, its split halves agree")
    assert rec["fx_px"] == 1653.6 and rec["fx_sigma_px"] == 0.03 and rec["k2_sigma"] == 1e-4
    row = crosscheck_row(cal)
    assert list(row) == COLUMNS[:3] + [c for c in COLUMNS[3:] if c in row]
    assert row["verdict"] == "agree" and row["cv_ok"] is True and row["cv_worst_sigma"] == 1.2


@pytest.mark.parametrize(("in_range", "method"), [(True, "paper"), (False, "none")])
def test_halves_disagree(in_range, method):
    cal = calibration(paper_block(), mrcal_block(cv=4.1), in_range)
    rec = recommend(cal)
    assert rec.method == method
    assert any(f.startswith("split halves disagree by 4.1 sigma") for f in rec.flags)
    assert "halves disagree by 4.1 sigma" in rec.reason
    if method == "none":
        assert rec.to_dict()["fx_px"] is None and "NOT RECOMMENDED" in rec.model_note
        assert rec.model_intrinsics[0] == 1653.6  # camera.cameramodel: the fit's values
        assert any("outside Section 3.3" in f for f in rec.flags)
    assert crosscheck_row(cal)["verdict"].startswith("halves disagree (4.1 sigma); agree")


def test_methods_that_differ_are_flagged():
    cal = calibration(paper_block(fx=1660.0), mrcal_block())  # 6.4 px over 0.067 px combined
    rec = recommend(cal)
    assert rec.method == "mrcal" and "the paper's method differs by" in rec.reason
    assert rec.flags and rec.flags[0].startswith("the two methods differ by")
    row = crosscheck_row(cal)
    assert row["fx_diff_sigma"] == pytest.approx(6.4 / math.hypot(0.06, 0.03))
    assert row["verdict"].startswith("DIFFER") and row["cv_ok"] is None


def test_a_method_without_a_result():
    cal = calibration(paper_block(converged=False), mrcal_block())
    rec = recommend(cal)
    assert rec.method == "mrcal" and rec.flags[0].startswith("the paper's method gave no result")
    row = crosscheck_row(cal)
    assert math.isnan(row["fx_paper_px"]) and math.isnan(row["fx_diff_sigma"])
    assert row["fx_mrcal_px"] == 1653.6 and "paper gave no result" in row["verdict"]
    cal = calibration(paper_block(), None)
    rec = recommend(cal)
    assert rec.method == "paper" and rec.flags[0].startswith("the generalised fit gave no result")
    # no fit measured the offset the paper assumes away: its sigmas widened for one
    # (no board distance here: fx x 0.005)
    assert rec.to_dict()["fx_sigma_px"] == pytest.approx(math.hypot(0.06, 1653.6 * 0.005))
    assert "widened" in rec.reason
    assert rec.model_intrinsics == (1653.6, 1653.6, 801.0, 0.0, -0.0983, 0.2418, 0.0, 0.0)
    row = crosscheck_row(cal)
    assert row["fx_paper_px"] == 1653.6 and math.isnan(row["fx_mrcal_px"])
    assert row["edge_u_px"] == 0.0  # the sensor end farther from u0 = 801
    assert "generalised fit gave no result" in row["verdict"]


def test_outside_section_33_the_paper_alone_is_not_recommended():
    rec = recommend(calibration(paper_block(), None, in_range=False))
    assert rec.method == "none" and "outside Section 3.3's range" in rec.reason
    assert "NOT RECOMMENDED" in rec.model_note and rec.model_intrinsics[2] == 801.0


def with_halves(block, fx_a, fx_b, u0_a, u0_b):
    block["cross_validation"]["halves"] = [
        {"fx_px": fx_a, "u0_px": u0_a, "fx_sigma_px": 0.05, "u0_sigma_px": 0.06},
        {"fx_px": fx_b, "u0_px": u0_b, "fx_sigma_px": 0.05, "u0_sigma_px": 0.06},
    ]
    return block


def test_a_paper_result_the_fit_contradicts_is_never_the_fallback():
    """Halves disagree, and the paper's fx is 42 px from the fit (an axis offset it cannot
    model): the answer is the fit, with sigmas that cover its halves' difference."""
    fit = with_halves(mrcal_block(cv=7.0), 1653.0, 1654.2, 800.5, 801.9)
    fit["axis_offset_mm"] = {"z": 9.9, "z_sigma": 0.1, "fx_per_mm": -4.2}
    cal = calibration(paper_block(fx=1695.6), fit)
    rec = recommend(cal).to_dict()
    assert rec["method"] == "mrcal"
    assert "the paper's method differs by" in rec["reason"] and "projection centre" in rec["reason"]
    assert rec["fx_px"] == 1653.6
    assert rec["fx_sigma_px"] == pytest.approx(math.hypot(0.03, 1.2))
    assert rec["u0_sigma_px"] == pytest.approx(math.hypot(0.04, 1.4))
    assert rec["fx_sigma_px"] >= 1.2 and rec["u0_sigma_px"] >= 1.4


def test_halves_disagree_the_agreeing_paper_states_the_difference():
    """Halves disagree, the paper agrees with the fit within 3 sigma: the paper's values,
    their sigmas covering the paper-minus-fit difference."""
    fit = with_halves(mrcal_block(fx=1653.45, cv=5.0), 1653.0, 1654.0, 800.0, 802.0)
    rec = recommend(calibration(paper_block(fx=1653.6, u0=801.1), fit)).to_dict()
    assert rec["method"] == "paper" and "widened" in rec["reason"]
    assert rec["fx_px"] == 1653.6
    assert rec["fx_sigma_px"] == pytest.approx(math.hypot(0.06, 0.15))
    assert rec["u0_sigma_px"] == pytest.approx(math.hypot(0.09, 0.1))


def test_the_paper_alone_states_the_offset_it_assumes_away():
    """No fit (it did not converge), the paper's fx 42 px off at a stated 0.12 px (a
    centre 10 mm off the axis at 1 m, as an independent 16 mm session had it): the answer
    is the paper's, its sigma widened by fx x 5 mm / D, so the truth is within 3 of it."""
    from dataclasses import replace

    true_fx = 4211.4
    cal = replace(calibration(paper_block(fx=true_fx + 42.2), None), board_distance_mm=1000.0)
    cal.paper["fx_sigma_px"] = 0.12
    rec = recommend(cal).to_dict()
    assert rec["method"] == "paper" and "5 mm / D" in rec["reason"]
    assert rec["fx_sigma_px"] == pytest.approx(math.hypot(0.12, (true_fx + 42.2) * 5 / 1000))
    assert abs(rec["fx_px"] - true_fx) <= 3 * rec["fx_sigma_px"]
