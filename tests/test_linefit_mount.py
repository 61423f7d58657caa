"""The joint fit of a mount (linecal.linefit.mount: fit_mount, cramer_rao_bound_mount).

Sessions come from the simulator's geometry without images (benchmarks.obsim:
exact edge positions plus 0.03 px of noise), the catalog's 16mm-mount and
35mm-mount (boards at 1000 and 2000 mm; each stated distance off its truth by
the simulator's 5 mm spread, the stripes tilted), with the projection centre
8 mm in front of the pan axis, unknown to the fit. What the tests prove:
- the joint fit recovers fx, u0 and c_z within 4 of its sigmas at 16 and 35 mm;
- its fx sigma is far below either single-distance fit's (the ratio printed:
  measured 38x at 16 mm every 4 steps, 138x at 35 mm, with the boards' stated
  layout; 3.6x and 34x without it), because from one distance fx and c_z trade
  (fx c_z / D), from two they separate, and the layout fixes each distance;
- its sigmas are the Cramer-Rao bound of the joint model at the truth within
  1.5x (measured 0.99-1.01);
- a stated axis_offset_mm prior tighter than the data tightens c;
- its to_dict() is the per-mount mrcal block (axis_offset_mm [x, z] with its
  sigmas, one entry per session with its difference from the mount), and it makes
  an mrcal cameramodel; sessions of one camera are not flagged against their
  mount, a session whose line is stretched by 0.1 % is (and so is its partner);
- sessions that disagree on lens or sensor are refused with a LinecalError that
  names the session, the problem and the fix.
"""

from __future__ import annotations

import copy

import numpy as np
import pytest

from benchmarks import obsim
from linecal import linefit, simulate
from linecal.errors import LinecalError

C_MM = (0.0, 8.0)  # [x, z] the true projection centre in the head frame
NOISE_PX = 0.03
SETTINGS = linefit.FitSettings(cross_validation=False)


def mount_sessions(cfg, key, *, stripes=4, stride=4, seed=0):
    """[(obs, meta, truth, ideal obs)] of the two sessions of mount `key` (catalog)."""
    simulation = copy.deepcopy(cfg["simulation"])
    simulation["board"]["stripes"] = stripes
    entry = simulation["catalog"][key]
    entry["sweep_stride_steps"] = stride
    entry["mount"]["axis_offset_mm"] = list(C_MM)
    entry["mount"].pop("prior_sigma_mm", None)
    out = []
    for index in (1, 2):
        spec, seeds = simulate.session_spec(simulation, key, index)
        sim = simulate.simulate_session(spec, seeds, make_image=False)
        _, obs = obsim.observe(sim, NOISE_PX, np.random.default_rng(seed + index))
        _, ideal = obsim.observe(sim, 0.0, np.random.default_rng(0))
        out.append((obs, dict(sim.meta), obsim.truth_geometry(sim), ideal))
    return out


@pytest.fixture(scope="module", params=["16mm-mount", "35mm-mount"])
def mount(request, workflow_config):
    """(key, sessions, the joint fit, the bound at the truth)."""
    sessions = mount_sessions(workflow_config, request.param)
    fit = linefit.fit_mount([(o, m) for o, m, _, _ in sessions], SETTINGS)
    items = [(ideal, m, t) for _, m, t, ideal in sessions]
    bound = linefit.cramer_rao_bound_mount(items, NOISE_PX, fit.free_names, SETTINGS, fit.psi_free)
    return request.param, sessions, fit, bound


def test_joint_fit_recovers_the_truth(mount):
    key, sessions, fit, _ = mount
    truth = sessions[0][2]
    assert fit.converged, fit.message
    assert {"fx", "u0", "k1", "c_z", "c_x"} <= set(fit.free_names)
    for q in ("fx", "u0", "c_z"):
        z = (fit.values[q] - truth[q]) / fit.sigmas[q]
        print(f"{key} {q}: {fit.values[q]:.4f} truth {truth[q]:.4f} ({z:+.2f} sigma)")
        assert abs(z) < 4, (q, z)
    # each session's fitted distance within a few sigmas of the stated one
    for s in fit.sessions:
        assert abs(s["distance_fit_mm"] - s["distance_mm"]) < 4 * 5.0


def test_two_distances_separate_fx_from_the_offset(mount):
    key, _, fit, _ = mount
    single = [f.sigmas["fx"] for f in fit.session_fits]
    ratio = min(single) / fit.sigmas["fx"]
    print(f"{key}: fx sigma single {single} px, joint {fit.sigmas['fx']:.4f} px: {ratio:.1f}x")
    assert ratio > (20 if key == "35mm-mount" else 2.5)


def test_sigmas_are_the_bound(mount):
    key, _, fit, bound = mount
    for q in fit.free_names:
        r = fit.sigmas[q] / bound[q]
        print(f"{key} {q}: sigma / bound {r:.3f}")
        assert 1 / 1.5 < r < 1.5, (q, r)


def test_result_is_the_mount_block_and_a_cameramodel(mount):
    key, sessions, fit, _ = mount
    d = fit.to_dict()
    for k in ("lensmodel", "fx_px", "u0_px", "k1", "k2", "fx_sigma_px", "u0_sigma_px"):
        assert k in d, k
    assert d["lensmodel"] == "LENSMODEL_OPENCV4" and d["converged"]
    assert d["axis_offset_camera_mm"] == pytest.approx([fit.values["c_x"], fit.values["c_z"]])
    # the contract's head frame (z along u_m's line of sight): the simulated offset as stated
    for got, sigma, true in zip(d["axis_offset_mm"], d["axis_offset_sigma_mm"], C_MM, strict=True):
        assert abs(got - true) < 4 * sigma, (got, true, sigma)
    assert all(s > 0 for s in d["axis_offset_sigma_mm"])
    assert [s["distance_mm"] for s in d["sessions"]] == [1000.0, 2000.0]
    for s in d["sessions"]:
        diff = (s["fx_px"] - d["fx_px"]) / s["fx_minus_mount_px"]
        assert diff == pytest.approx(1.0)
        assert abs(s["fx_minus_mount_sigmas"]) < 3 and not s["flagged"]
        # 35 mm: one distance alone cannot fix c_x, the mount does
        assert s["held_in_session"] == (["c_x"] if key == "35mm-mount" else [])
    model = linefit.cameramodel(fit, sessions[0][1]["sensor"]["pixels"])
    assert model.intrinsics()[1][0] == pytest.approx(fit.fx_px)


def test_axis_offset_prior_tightens_c(workflow_config):
    sessions = mount_sessions(workflow_config, "35mm-mount")
    plain = linefit.fit_mount([(o, m) for o, m, _, _ in sessions], SETTINGS)
    # a prior tighter than the data (0.016 mm with the board's layout, 0.08 without)
    sigma_mm = round(0.5 * min(plain.sigmas["c_z"], plain.sigmas["c_x"]), 4)
    with_prior = []
    for obs, meta, _, _ in sessions:
        meta = {**meta, "mount": {**meta["mount"], "axis_offset_mm": list(C_MM)}}
        meta["mount"]["axis_offset_sigma_mm"] = sigma_mm
        with_prior.append((obs, meta))
    tight = linefit.fit_mount(with_prior, SETTINGS)
    print(f"c_z sigma {plain.sigmas['c_z']:.4f} mm, with the prior {tight.sigmas['c_z']:.4f}")
    for q in ("c_z", "c_x"):
        assert tight.sigmas[q] < 0.9 * plain.sigmas[q]
    assert tight.to_dict()["axis_offset_prior_mm"]["z"] == [8.0, sigma_mm]


def test_sessions_that_disagree_with_their_mount_are_flagged(workflow_config):
    """The second session's line stretched by 0.1 % about the centre (its fx 4 px, ~7 of
    its sigmas, off the first's): both sessions are flagged against the mount (from two
    sessions neither can be told to be the one that moved; measured -8.9 and -4.4
    sigma), where without the stretch neither is (test above)."""
    sessions = mount_sessions(workflow_config, "16mm-mount")
    (obs1, meta1, _, _), (obs2, meta2, _, _) = sessions
    u_m = (meta2["sensor"]["pixels"] - 1) / 2
    obs2 = {**obs2, "u_px": u_m + (np.asarray(obs2["u_px"]) - u_m) * 1.001}
    fit = linefit.fit_mount([(obs1, meta1), (obs2, meta2)], SETTINGS)
    entries = fit.to_dict()["sessions"]
    print("fx differences", [round(e["fx_minus_mount_sigmas"], 1) for e in entries], "sigma")
    assert all(e["flagged"] and abs(e["fx_minus_mount_sigmas"]) > 3 for e in entries)


@pytest.mark.parametrize(
    ("key", "value"), [("sensor", {"pixels": 2048, "pixel_pitch_um": 3.2}), ("lens", "other")]
)
def test_sessions_that_disagree_are_refused(workflow_config, key, value):
    sessions = mount_sessions(workflow_config, "35mm-mount", stripes=2, stride=8)
    (obs1, meta1, _, _), (obs2, meta2, _, _) = sessions
    meta2 = {**meta2, key: value, "path": "data/35mm-mount/s02"}
    with pytest.raises(LinecalError) as err:
        linefit.fit_mount([(obs1, meta1), (obs2, meta2)], SETTINGS)
    assert err.value.path == "data/35mm-mount/s02"
    assert key in err.value.problem and "mount.id" in err.value.fix
