"""The paper's method against the generalised mrcal fit, through the real pipeline.

Synthetic sessions are rendered by the simulator, their edges extracted and
both solvers run on the same data (as the workflow does):
- camera on the pan axis: the generalised fit recovers fx and u0 at least as
  well as the paper's solver, and the cross-check says they agree;
- projection centre 10 mm in front of the pan axis and the board yawed 2 deg:
  the paper's fx is biased by about +fx * offset / distance (measured and
  asserted), the generalised fit recovers fx within a few of its sigmas and the
  offset within 3 of its sigmas, and the cross-check flags the session naming
  the offset as the likely cause.
"""

import copy

import numpy as np
import pytest

from linecal import edges, linefit, paper, render, simulate
from linecal.crosscheck import crosscheck_row
from linecal.record import Calibration


def pipeline(sim_cfg, lens, index=1, **overrides):
    spec, seeds = simulate.session_spec(sim_cfg, lens, index)
    for block, values in overrides.items():
        spec[block].update(values)
    sim = simulate.simulate_session(spec, seeds)
    t = sim.turntable
    ref = {
        int(s): int(t["row"][(t["stripe"] == s) & (t["reference"] == 1)][0])
        for s in np.unique(t["stripe"])
    }
    fx_guess = sim.meta["nominal_focal_length_mm"] * 1000 / sim.meta["sensor"]["pixel_pitch_um"]
    edge_table, obs = edges.extract_session(
        render.to_linear(sim.image), t["stripe"], t["pan_deg"], ref, 717.5, fx_guess
    )
    use = (edge_table["in_reference"] == 1) & np.isfinite(edge_table["theta_deg"])
    u, th = edge_table["u_ref_px"][use], np.radians(edge_table["theta_deg"][use])
    sol = paper.solve_paper(u, th, 717.5)
    p_block = {
        "fx_px": sol.fx_px,
        "u0_px": sol.u0_px,
        "k1": sol.k1,
        "k2": sol.k2,
        "tan_theta0": sol.tan_theta0,
    }
    unc = paper.paper_uncertainty(u, th, 717.5, sol)
    p_block.update({k: v for k, v in unc.items() if k != "covariance"})
    p_block["covariance_fx_u0_k1_k2"] = unc["covariance"]
    meta = {**sim.meta, "sensor": {**sim.meta["sensor"], "image_center_px": 717.5}}
    fit = linefit.fit_session(obs, meta, linefit.FitSettings(), p_block)
    sensor = meta["sensor"]
    cal = Calibration(
        path="x/calibration.yaml",
        session_path="x",
        lens=sim.meta["lens"],
        session="s01",
        nominal_focal_length_mm=sim.meta["nominal_focal_length_mm"],
        pixels=sensor["pixels"],
        pixel_pitch_um=sensor["pixel_pitch_um"],
        sensor=sensor,
        paper=p_block,
        intrinsics_history=[],
        joint_history=[],
        mrcal=fit.to_dict(),
        applicability={},
    )
    return sim.truth, p_block, fit.to_dict(), crosscheck_row(cal)


@pytest.fixture
def sim_cfg(workflow_config):
    sim = copy.deepcopy(workflow_config["simulation"])
    sim["board"]["stripes"] = 4
    return sim


def test_on_axis_both_agree_and_mrcal_is_as_good(sim_cfg):
    truth, p, m, row = pipeline(sim_cfg, "06mm")
    t = truth["intrinsics"]
    for q in ("fx_px", "u0_px"):
        err_paper, err_mrcal = abs(p[q] - t[q]), abs(m[q] - t[q])
        sigma = m[q.replace("_px", "_sigma_px")]
        assert err_mrcal < 4 * sigma, (q, err_mrcal, sigma)
        assert err_mrcal <= max(err_paper, 3 * sigma), (q, err_mrcal, err_paper)
    assert row["verdict"] == "agree", row


def test_axis_offset_biases_the_paper_and_the_fit_finds_it(sim_cfg):
    offset_mm, yaw_deg = 10.0, 2.0
    truth, p, m, row = pipeline(
        sim_cfg, "16mm", geometry={"axis_offset_mm": [0.0, offset_mm], "board_yaw_deg": yaw_deg}
    )
    t = truth["intrinsics"]
    distance = truth["geometry"]["distance_mm"]
    expected_bias = t["fx_px"] * offset_mm / distance  # about +42 px at 16 mm / 1000 mm
    bias = p["fx_px"] - t["fx_px"]
    assert bias == pytest.approx(expected_bias, rel=0.3), (bias, expected_bias)
    assert abs(m["fx_px"] - t["fx_px"]) < 4 * m["fx_sigma_px"], (m["fx_px"], m["fx_sigma_px"])
    off = m["axis_offset_mm"]
    assert not off.get("z_held")
    assert abs(off["z"] - offset_mm) < 3 * off["z_sigma"], off
    assert row["verdict"].startswith("DIFFER") and "projection centre" in row["verdict"], row
