"""The head as it is built (issue 22, data contract revision 3).

Ground truth, not the code's own output:
- revision-2 sessions render exactly as before the head existed: sha256 checksums of
  two rendered sessions (06 mm, 16 mm, 2 stripes, seeded) taken with the simulator at
  commit b598b8f, before any head code;
- a pan-over-tilt session's edges obey the cone's closed form (docs/method.md): u =
  fx x_d(cos(tau) X / Z) + u0, X, Z the edge's horizontal position after the pan;
- with roll, pitch and a row offset, each edge is where mrcal itself (the full
  LENSMODEL_OPENCV4 with cy) puts the point of the vertical edge line whose v is the
  sensor row's, found by root finding along the line;
- `project_xy` is mrcal.project's u at (x, y).
"""

from __future__ import annotations

import copy
import hashlib
import json

import mrcal
import numpy as np
import pytest
from scipy.optimize import brentq

from linecal import head, lensmodel, simulate

# sha256 of image, turntable, meta and truth (see _checksum) at b598b8f
REV2_CHECKSUMS = {
    "06mm": "5f977b19cc0bf20c2160787b9aad5ba426a5326c0ffd3c7b4b1f56ca57f91a08",
    "16mm": "8e9a5ec519aa5b26f75a7b162063139e63b39dfcf9c2aa73ed34cd9ee2b55a36",
}


def _checksum(sim) -> str:
    h = hashlib.sha256()
    h.update(sim.image.tobytes())
    for k in sorted(sim.turntable):
        h.update(k.encode())
        h.update(np.ascontiguousarray(sim.turntable[k]).tobytes())
    h.update(json.dumps(sim.meta, sort_keys=True).encode())
    h.update(json.dumps(sim.truth, sort_keys=True, default=str).encode())
    return h.hexdigest()


def _spec(workflow_config, lens, stripes=2, head_spec=None):
    sim_cfg = copy.deepcopy(workflow_config["simulation"])
    sim_cfg["board"]["stripes"] = stripes
    spec, seeds = simulate.session_spec(sim_cfg, lens, 1)
    if head_spec is not None:
        spec["head"] = head_spec
    return spec, seeds


@pytest.mark.parametrize("lens", sorted(REV2_CHECKSUMS))
def test_revision_2_sessions_render_as_before(workflow_config, lens):
    spec, seeds = _spec(workflow_config, lens)
    assert _checksum(simulate.simulate_session(spec, seeds)) == REV2_CHECKSUMS[lens]


def test_pan_over_tilt_edges_follow_the_cone(workflow_config):
    head_spec = {"kind": "pan_over_tilt", "tilt_span_deg": 5.0, "tilt_offset_deg": 0.3}
    spec, seeds = _spec(workflow_config, "08mm", 4, head_spec)
    sim = simulate.simulate_session(spec, seeds, make_image=False)
    lens = sim.truth["intrinsics"]
    assert sim.meta["turntable"]["head"] == "pan_over_tilt"
    assert sim.truth["head"]["elevation_offset_deg"] == pytest.approx(0.3)
    tilts = [s["tilt_deg"] for s in sim.truth["geometry"]["stripes"]]
    np.testing.assert_allclose(tilts, [-5, -5 / 3, 5 / 3, 5], atol=1e-3)
    for s, sw in enumerate(sim.sweeps):
        tau = np.radians(tilts[s] + 0.3)
        phi = np.radians(sw["phys_deg"])[:, None]
        X = sw["px_mm"] * np.cos(phi) - sw["pz_mm"] * np.sin(phi)
        Z = sw["px_mm"] * np.sin(phi) + sw["pz_mm"] * np.cos(phi)
        u = lensmodel.project_x(
            np.cos(tau) * X / Z, lens["fx_px"], lens["u0_px"], lens["k1"], lens["k2"]
        )
        ok = np.isfinite(sw["u_true_px"])
        assert ok.sum() > 1000
        np.testing.assert_allclose(sw["u_true_px"][ok], u[ok], atol=1e-8)
        # the board stands vertical at the stated distance (not distance / cos(tilt))
        assert sim.truth["geometry"]["stripes"][s]["distance_mm"] == sim.truth["geometry"][
            "distance_mm"
        ]
    # the logged tilt goes to turntable.vnl, one value per stripe
    np.testing.assert_allclose(np.unique(sim.turntable["tilt_deg"]), tilts)


@pytest.mark.parametrize("kind", head.HEADS)
def test_roll_pitch_and_row_offset_as_mrcal_sees_them(workflow_config, kind):
    """Every edge where mrcal projects the point of its vertical line on the sensor row."""
    head_spec = {
        "kind": kind,
        "tilt_span_deg": 4.0,
        "tilt_offset_deg": -0.2,
        "pitch_deg": 0.4,
        "roll_deg": 0.5,
        "row_offset_px": 40.0,
    }
    spec, seeds = _spec(workflow_config, "08mm", 2, head_spec)
    spec["geometry"]["axis_offset_mm"] = [1.5, 12.0]
    sim = simulate.simulate_session(spec, seeds, make_image=False)
    L = sim.truth["intrinsics"]
    cy = 300.0  # any principal row: v_row = cy + row_offset_px
    intr = np.array([L["fx_px"], L["fx_px"], L["u0_px"], cy, L["k1"], L["k2"], 0.0, 0.0])
    lens = simulate._Lens.from_spec(spec)
    c_x, c_z = simulate.headframe.head_to_camera(1.5, 12.0, lens.angle_m)
    for s, sw in enumerate(sim.sweeps):
        tilt = sim.truth["geometry"]["stripes"][s]["tilt_deg"]
        view = simulate.head_view(head_spec, lens, c_x, c_z, tilt)
        rows = np.linspace(0, sw["phys_deg"].size - 1, 5).astype(int)
        for r in rows:
            for e in np.flatnonzero(np.isfinite(sw["u_true_px"][r]))[::7]:
                phi = np.radians(sw["phys_deg"][r])
                X = sw["px_mm"][e] * np.cos(phi) - sw["pz_mm"][e] * np.sin(phi)
                Z = sw["px_mm"][e] * np.sin(phi) + sw["pz_mm"][e] * np.cos(phi)

                def point(t, X=X, Z=Z):
                    stage = np.array([X, 0.0, Z]) + t * view.up
                    return view.R @ stage - view.c_cam_mm

                def v_off(t):
                    return mrcal.project(point(t), "LENSMODEL_OPENCV4", intr)[1] - cy - 40.0

                t = brentq(v_off, -300.0, 300.0, xtol=1e-12)
                u = mrcal.project(point(t), "LENSMODEL_OPENCV4", intr)[0]
                assert sw["u_true_px"][r, e] == pytest.approx(u, abs=1e-6)


def test_project_xy_is_mrcal():
    x = np.linspace(-0.6, 0.6, 13)
    y = np.full(13, 0.02)
    fx, u0, k1, k2 = 2100.0, 700.0, -0.12, 0.05
    intr = np.array([fx, fx, u0, 10.0, k1, k2, 0.0, 0.0])
    q = mrcal.project(np.stack([x, y, np.ones(13)], 1), "LENSMODEL_OPENCV4", intr)
    np.testing.assert_allclose(head.project_xy(x, y, fx, u0, k1, k2), q[:, 0], atol=1e-9)
