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
import math
from pathlib import Path

import mrcal
import numpy as np
import pytest
from conftest import recommend_fit_alone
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
    # session.yaml as at b598b8f: `captured` and turntable.head, which the simulator now
    # states, left out
    meta = copy.deepcopy({k: v for k, v in sim.meta.items() if k != "captured"})
    meta["turntable"].pop("head", None)
    h.update(json.dumps(meta, sort_keys=True).encode())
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
    sim = simulate.simulate_session(spec, seeds)
    assert _checksum(sim) == REV2_CHECKSUMS[lens]
    assert sim.meta["turntable"]["head"] == "tilt_over_pan"  # the geometry rendered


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
        assert (
            sim.truth["geometry"]["stripes"][s]["distance_mm"]
            == sim.truth["geometry"]["distance_mm"]
        )
    # the logged tilt goes to turntable.vnl, one value per stripe
    np.testing.assert_allclose(np.unique(sim.turntable["tilt_deg"]), tilts)


@pytest.mark.parametrize("kind", head.HEADS)
def test_roll_pitch_and_row_offset_as_mrcal_sees_them(workflow_config, kind):
    """Every edge where mrcal projects the point of its vertical line on the sensor row;
    the line vertical in the world: on a tilt_over_pan head it leans in the tilted pan
    stage's frame, a lean fixed to the stage's base, so the pan turns it as it turns the
    board's points."""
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

                # the board's vertical after the pan (its lean in a tilted stage's
                # frame turns with the board, as its points do)
                ux, uy, uz = view.up
                c, s_ = np.cos(phi), np.sin(phi)
                up = np.array([ux * c - uz * s_, uy, ux * s_ + uz * c])

                def point(t, X=X, Z=Z, view=view, up=up):
                    stage = np.array([X, 0.0, Z]) + t * up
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


# ------------------------------------------------------------ contract, revision 3 -----


def _meta(**turntable):
    return {
        "format": 1,
        "lens": "8mm",
        "session": "s01",
        "nominal_focal_length_mm": 8,
        "sensor": {"pixels": 1436, "pixel_pitch_um": 3.2},
        "turntable": {"step_deg": 0.01, **turntable},
        "source": "measured",
    }


def test_schema_takes_the_revision_3_keys_and_refuses_a_wrong_head():
    from linecal import session
    from linecal.errors import LinecalError

    meta = _meta(head="pan_over_tilt")
    meta["sensor"]["row_offset_px"] = -12.5
    assert session.validate_session_meta(meta)["turntable"]["head"] == "pan_over_tilt"
    with pytest.raises(LinecalError, match="head"):
        session.validate_session_meta(_meta(head="pan-over-tilt"))


def _turntable(tilts):
    stripe = np.repeat(np.arange(1, len(tilts) + 1), 3)
    return {
        "row": np.arange(stripe.size),
        "stripe": stripe,
        "tilt_deg": np.array([f"{t:.5f}" for t in np.repeat(tilts, 3)]),  # as read: text
    }


def test_a_logged_tilt_without_a_head_is_warned_with_its_bias():
    tilts = [-4.0, 0.0, 4.0]
    warning = head.tilt_warning(_meta(), _turntable(tilts))
    # fx cos(tau): mean of 1 - cos over -4, 0, +4 deg is 0.1624 %
    assert "turntable.head" in warning and "0.16 % low" in warning
    assert head.tilt_warning(_meta(head="tilt_over_pan"), _turntable(tilts)) is None
    assert head.tilt_warning(_meta(), _turntable([1.0, 1.0, 1.0])) is None
    odd = _turntable(tilts) | {"tilt_deg": np.array(["-"] * 9)}  # a revision-2 extra column
    assert head.tilt_warning(_meta(), odd) is None


def test_a_pan_over_tilt_head_needs_the_tilt_column():
    from linecal.errors import LinecalError

    no_tilt = {k: v for k, v in _turntable([0.0, 1.0]).items() if k != "tilt_deg"}
    with pytest.raises(LinecalError, match="tilt_deg"):
        head.check_turntable(_meta(head="pan_over_tilt"), no_tilt, "turntable.vnl")
    head.check_turntable(_meta(head="tilt_over_pan"), no_tilt, "turntable.vnl")  # not needed


# ------------------------------------------------------------------- the model -----


def _head_session(
    workflow_config, lens, head_spec, noise_px, stripes=6, stride=16, seed=1, offset=(0.8, 6.0)
):
    from benchmarks import obsim

    spec, seeds = _spec(workflow_config, lens, stripes, head_spec)
    spec["turntable"]["sweep_stride_steps"] = stride  # fewer captures: a fast fit
    spec["geometry"]["axis_offset_mm"] = list(offset)
    sim = simulate.simulate_session(spec, seeds, make_image=False)
    _, obs = obsim.observe(sim, noise_px, np.random.default_rng(seed))
    return sim, obs


def _without_head(meta, obs):
    meta = copy.deepcopy(meta)
    meta["turntable"].pop("head")
    return meta, {k: v for k, v in obs.items() if k != "tilt_deg"}


CONE = {"kind": "pan_over_tilt", "tilt_span_deg": 5.0, "tilt_offset_deg": 0.3, "pitch_deg": 0.2}
ROLLED = CONE | {"roll_deg": 0.4}


@pytest.mark.parametrize("row_px", [40.0, 200.0])
def test_a_stated_row_offset_at_the_truth_is_the_simulator(workflow_config, row_px):
    """Noise-free edges of a pan-over-tilt head with roll, pitch and the row row_px off
    the principal point, stated: the fit's model at the truth (tilt offset = the
    reading's zero + pitch) reproduces them; the same row unstated (held at 0) misses."""
    from benchmarks import obsim
    from linecal.linefit import FitSettings, cramer_rao_bound

    spec = ROLLED | ROW | {"row_offset_px": row_px}
    sim, obs = _head_session(workflow_config, "08mm", spec, 0.0, stripes=3, stride=64)
    truth = obsim.truth_geometry(sim)
    settings = FitSettings(cross_validation=False)
    bound = cramer_rao_bound(obs, sim.meta, truth, 0.03, settings=settings)
    assert bound["model_rms_px"] < 1e-3
    unstated = copy.deepcopy(sim.meta)
    del unstated["sensor"]["row_offset_px"]
    assert cramer_rao_bound(obs, unstated, truth, 0.03, settings=settings)["model_rms_px"] > 0.01


def test_the_fit_model_at_the_truth_is_the_simulator(workflow_config):
    """Noise-free edges of a pan-over-tilt head (offset, tilt zero and pitch; no roll or
    row offset): the fit's model at the true parameters reproduces them; the paper's
    plane does not (fx cos(tau) per stripe)."""
    from benchmarks import obsim
    from linecal.linefit import FitSettings, cramer_rao_bound

    sim, obs = _head_session(workflow_config, "08mm", ROLLED, 0.0)
    truth = obsim.truth_geometry(sim)
    settings = FitSettings(cross_validation=False)
    bound = cramer_rao_bound(obs, sim.meta, truth, 0.03, settings=settings)
    # 5e-5 px measured: one board distance for every stripe (their normal distances
    # differ with the board's yaw per stripe, as in revision 2), not the head
    assert bound["model_rms_px"] < 1e-3
    meta, plain = _without_head(sim.meta, obs)
    today = cramer_rao_bound(plain, meta, truth, 0.03, settings=settings)
    assert today["model_rms_px"] > 0.3


# a stated row 40 px off the principal point (sensor.row_offset_px)
ROW = {"row_offset_px": 40.0, "state_row_offset": True}


@pytest.mark.parametrize(
    "head_spec",
    [ROLLED, ROLLED | ROW, {"kind": "tilt_over_pan", "tilt_span_deg": 2.0} | ROW],
    ids=["cone", "cone-row", "plane-row"],
)
def test_the_cone_jacobian_is_the_residuals_derivative(workflow_config, head_spec):
    from benchmarks import obsim
    from linecal.linefit import FitSettings, Problem, jacobian, residuals
    from linecal.linefit.bound import truth_state
    from linecal.linefit.layout import layout, pack, unpack

    sim, obs = _head_session(workflow_config, "08mm", head_spec, 0.03, stripes=3, stride=64)
    problem = Problem.from_session(obs, sim.meta, FitSettings())
    assert ("tilt_offset" in problem.names) == (head_spec["kind"] == "pan_over_tilt")
    assert problem.row_offset_px == head_spec.get("row_offset_px")
    state = truth_state(problem, obsim.truth_geometry(sim), 0.03)
    lay = layout(
        problem, True, np.ones(problem.n_stripes, bool), True, np.ones(problem.n_obs, bool)
    )
    J = jacobian(problem, lay, state).toarray()
    x0 = pack(lay, state)
    cols = [*range(len(lay.free_names)), lay.col_psi, lay.col_psi + 1, lay.col_beta, lay.col_delta]
    for j in cols:
        h = 1e-6 * max(1.0, abs(x0[j]))
        xp, xm = x0.copy(), x0.copy()
        xp[j] += h
        xm[j] -= h
        d = (
            residuals(problem, lay, unpack(lay, xp, state))
            - residuals(problem, lay, unpack(lay, xm, state))
        ) / (2 * h)
        np.testing.assert_allclose(J[:, j], d, rtol=1e-4, atol=1e-4 * np.abs(d).max())


def test_the_head_model_removes_the_cone_bias(workflow_config):
    """fx, u0 and the tilt offset within 3 sigma with the head; fx many sigmas off
    without it (the paper's plane reads fx cos(tau) per stripe)."""
    from linecal.linefit import FitSettings, fit_session

    sim, obs = _head_session(workflow_config, "08mm", CONE, 0.03)
    settings = FitSettings(cross_validation=False)
    intr = sim.truth["intrinsics"]
    fit = fit_session(obs, sim.meta, settings)
    s = fit.stated_sigmas()
    assert abs(fit.fx_px - intr["fx_px"]) < 3 * s["fx"]
    assert abs(fit.u0_px - intr["u0_px"]) < 3 * s["u0"]
    offset = fit.values["tilt_offset"] - sim.truth["head"]["elevation_offset_deg"]
    assert abs(offset) < 3 * fit.sigmas["tilt_offset"]
    assert fit.to_dict()["head"]["tilt_offset_deg"] == fit.values["tilt_offset"]
    meta, plain = _without_head(sim.meta, obs)
    today = fit_session(plain, meta, settings)
    # (with the offset free the cone's bias goes into c as well: +12 px here, 128 sigma)
    assert abs(intr["fx_px"] - today.fx_px) > 10 * today.stated_sigmas()["fx"]
    assert "head" not in today.to_dict()


def test_the_crosscheck_names_the_head():
    from linecal.crosscheck import likely_cause

    block = {"head": {"kind": "pan_over_tilt", "tilt_offset_deg": 0.42}, "axis_offset_mm": {}}
    assert "pan_over_tilt head" in likely_cause(block) and "+0.420 deg" in likely_cause(block)
    assert "head" not in likely_cause({"axis_offset_mm": {}})


def _mount_simulation(workflow_config, stride_steps: int) -> dict:
    """The simulation config of a 5-stripe 16 mm two-distance mount at `stride_steps`,
    the centre 8 mm in front of the pan axis, no prior on the offset."""
    simulation = copy.deepcopy(workflow_config["simulation"])
    simulation["board"]["stripes"] = 5
    entry = simulation["catalog"]["16mm-mount"]
    entry["sweep_stride_steps"] = stride_steps
    entry["mount"]["axis_offset_mm"] = [0.0, 8.0]
    entry["mount"].pop("prior_sigma_mm", None)
    return simulation


@pytest.mark.parametrize("row_px", [None, 200.0], ids=["row-unstated", "row-stated"])
def test_a_mount_on_a_pan_over_tilt_head(workflow_config, row_px):
    """A two-distance mount (the catalog's 16mm-mount, 1000 and 2000 mm) on a
    pan-over-tilt head: the joint fit recovers fx, u0 and the shared tilt offset within
    3 of its sigmas (the head's globals are one value for the mount); with the row 200
    px off the principal point, stated, too (the mount fit models it)."""
    from benchmarks import obsim
    from linecal import linefit
    from linecal.linefit.bound import true_tilt_offset_deg

    simulation = _mount_simulation(workflow_config, 16)
    sessions, truth = [], None
    for index in (1, 2):
        spec, seeds = simulate.session_spec(simulation, "16mm-mount", index)
        spec["head"] = ROLLED if row_px is None else ROLLED | ROW | {"row_offset_px": row_px}
        sim = simulate.simulate_session(spec, seeds, make_image=False)
        _, obs = obsim.observe(sim, 0.03, np.random.default_rng(index))
        sessions.append((obs, dict(sim.meta)))
        truth = sim.truth
    fit = linefit.fit_mount(sessions, linefit.FitSettings(cross_validation=False))
    s = fit.sigmas
    assert abs(fit.fx_px - truth["intrinsics"]["fx_px"]) < 3 * s["fx"]
    assert abs(fit.u0_px - truth["intrinsics"]["u0_px"]) < 3 * s["u0"]
    problem = fit.session_fits[0].problem
    assert problem.row_offset_px == row_px
    offset = fit.values["tilt_offset"] - true_tilt_offset_deg(problem, truth["head"])
    assert abs(offset) < 3 * s["tilt_offset"]


def test_a_catalog_entry_makes_head_sessions(tmp_path):
    import yaml

    from linecal import config as linecal_config
    from linecal.errors import LinecalError

    root = Path(__file__).resolve().parents[1]
    raw = yaml.safe_load((root / "config" / "config.yaml").read_text())
    raw["simulation"]["catalog"]["08mm"]["head"] = {"kind": "pan_over_tilt", "tilt_span_deg": 3}
    (tmp_path / "c.yaml").write_text(yaml.safe_dump(raw))
    cfg = linecal_config.load_config(tmp_path / "c.yaml")
    spec, _ = simulate.session_spec(cfg["simulation"], "08mm", 1)
    assert spec["head"] == {"kind": "pan_over_tilt", "tilt_span_deg": 3}
    raw["simulation"]["catalog"]["08mm"]["head"] = {"kind": "pan-over-tilt"}
    (tmp_path / "c.yaml").write_text(yaml.safe_dump(raw))
    with pytest.raises(LinecalError, match="pan-over-tilt"):
        linecal_config.load_config(tmp_path / "c.yaml")


def test_a_rendered_pan_over_tilt_session_through_the_stages(workflow_config, tmp_path, caplog):
    """Rendered captures of a pan-over-tilt head (8 mm, 4 stripes over +-4 deg, tilt
    zero, pitch and roll), written as a revision-3 session and run through the edge
    stage and the fit stage (which reads each capture's tilt from turntable.vnl): fx
    and u0 within 3 of the stated sigmas, mrcal.yaml's head block; the same session
    with turntable.head left out is warned about and its fx is many sigmas off."""
    import yaml

    from linecal import session
    from linecal.workflow import steps

    head_spec = {"kind": "pan_over_tilt", "tilt_span_deg": 4.0, "tilt_offset_deg": 0.25}
    head_spec |= {"pitch_deg": -0.15, "roll_deg": 0.3}
    spec, seeds = _spec(workflow_config, "08mm", 4, head_spec)
    spec["turntable"]["sweep_stride_steps"] = 8
    sim = simulate.simulate_session(spec, seeds)
    intr = sim.truth["intrinsics"]
    fits = {}
    for name, meta in (("head", sim.meta), ("today", _without_head(sim.meta, {})[0])):
        d = tmp_path / name
        session.write_session(d, meta, sim.image, sim.turntable, sim.truth)
        with caplog.at_level("WARNING"):
            caplog.clear()
            steps.extract_edges(
                d / "session.yaml", d / "captures.png", d / "turntable.vnl",
                d / "edges.vnl", d / "observations.vnl.gz",
            )  # fmt: skip
            warned = "turntable.head" in caplog.text
        assert warned == (name == "today")
        steps.fit_mrcal(
            d / "session.yaml", d / "observations.vnl.gz", d / "mrcal.yaml", d / "res.vnl.gz"
        )
        fits[name] = yaml.safe_load((d / "mrcal.yaml").read_text())["mrcal"]
    m = fits["head"]
    assert abs(m["fx_px"] - intr["fx_px"]) < 3 * m["fx_sigma_px"]
    assert abs(m["u0_px"] - intr["u0_px"]) < 3 * m["u0_sigma_px"]
    assert m["head"]["kind"] == "pan_over_tilt" and m["head"]["tilt_offset_sigma_deg"] > 0
    t = fits["today"]
    assert "head" not in t
    assert abs(t["fx_px"] - intr["fx_px"]) > 5 * t["fx_sigma_px"]


def test_the_certificate_shows_the_head():
    from linecal.certificate import head_html

    block = {"head": {"kind": "pan_over_tilt", "tilt_offset_deg": 0.1234, "roll_deg": -0.3}}
    block["head"] |= {"tilt_offset_sigma_deg": 0.0021, "roll_held": True}
    text = "".join(head_html(block))
    assert "pan_over_tilt" in text and "0.1234 +- 0.0021 deg" in text
    assert "roll -0.3000 deg (held)" in text
    assert head_html({"fx_px": 1.0}) == [] and head_html(None) == []


def test_without_the_head_the_answer_of_record_covers_the_cone_bias(workflow_config):
    """The pan-over-tilt session of `test_the_head_model_removes_the_cone_bias` with
    turntable.head left out but its tilts logged (as `head.with_tilt` gives them), the
    fit set to mrcal_fit unstated_head: widen: the fit's own sigma misses the truth by
    many sigmas; the answer of record (linecal.recommend) widens fx and u0 by the bias
    the fit reports, and covers the truth within 3 of its sigmas, saying why. With the
    unstated_head: warn nothing is reported, as in revision 2."""
    from linecal.linefit import FitSettings, fit_session

    sim, obs = _head_session(workflow_config, "08mm", CONE, 0.03)
    meta = copy.deepcopy(sim.meta)
    meta["turntable"].pop("head")
    widen = FitSettings(cross_validation=False, unstated_head="widen")
    today = fit_session(obs, meta, widen)
    intr = sim.truth["intrinsics"]
    block = today.to_dict()
    assert abs(block["fx_px"] - intr["fx_px"]) > 10 * block["fx_sigma_px"]
    assert set(block["unstated_head_px"]) == {"fx", "u0"}
    rec = recommend_fit_alone(block, meta)
    assert rec["method"] == "mrcal" and "turntable.head" in rec["reason"]
    for q in ("fx", "u0"):
        assert abs(rec[f"{q}_px"] - intr[f"{q}_px"]) < 3 * rec[f"{q}_sigma_px"]
    # tilts not logged, or unstated_head: warn (revision 2 as before): no bias
    plain = {k: v for k, v in obs.items() if k != "tilt_deg"}
    assert "unstated_head_px" not in fit_session(plain, meta, widen).to_dict()
    warn = FitSettings(cross_validation=False, unstated_head="warn")
    assert "unstated_head_px" not in fit_session(obs, meta, warn).to_dict()


def test_off_the_axis_the_unstated_bias_is_the_cone_s(workflow_config):
    """16 mm at 1000 mm, the centre 10 mm in front of the pan axis (the head mount's
    sessions), a pan-over-tilt head over +-5 deg with a tilt zero and pitch,
    turntable.head left out: the plane takes the cone along its weak fx-c_z direction, far beyond
    one Gauss-Newton step's reach (whose response has the wrong sign there). Ground
    truth: the cone's bias is the plane's fx and u0 minus the head model's on the
    same edges (both hold c_x); the bias the fit reports reaches it, and fx and u0
    with the bias in quadrature cover the truth within 3 sigmas."""
    from linecal.linefit import FitSettings, fit_session

    spec = CONE | {"tilt_offset_deg": -0.8}
    sim, obs = _head_session(workflow_config, "16mm", spec, 0.03, offset=(0.0, 10.0))
    settings = FitSettings(cross_validation=False, unstated_head="widen")
    cone = fit_session(obs, sim.meta, settings)
    meta = copy.deepcopy(sim.meta)
    meta["turntable"].pop("head")
    plane = fit_session(obs, meta, settings)
    assert cone.converged and plane.converged
    intr, s, bias = sim.truth["intrinsics"], plane.stated_sigmas(), plane.unstated_head_px
    # the fit's own sigma misses (beyond 2.5 of it: its yaw branch's share, `fit.yaw_branch_share`,
    # widens it a little)
    assert abs(plane.fx_px - intr["fx_px"]) > 2.5 * s["fx"]
    for q in ("fx", "u0"):
        assert 0.8 < bias[q] / abs(plane.values[q] - cone.values[q]) < 1.25
        assert abs(plane.values[q] - intr[f"{q}_px"]) < 3 * math.hypot(s[q], bias[q])


def test_a_tilt_over_pan_session_is_fitted_as_today(workflow_config):
    """A tilt_over_pan head (the pan stage tilts with the camera, the paper's Section 2)
    with tilts logged per stripe and a tilt zero: the paper's plane is
    the right model (at the truth it reproduces the noise-free edges), the tilts do not
    enter the fit and no bias is reported; fx and u0 within 3 of the stated sigmas."""
    from benchmarks import obsim
    from linecal.linefit import FitSettings, cramer_rao_bound, fit_session

    spec = {"kind": "tilt_over_pan", "tilt_span_deg": 5.0, "tilt_offset_deg": 0.3}
    sim, obs = _head_session(workflow_config, "08mm", spec, 0.03)
    assert sim.meta["turntable"]["head"] == "tilt_over_pan"
    assert np.ptp(sim.turntable["tilt_deg"].astype(float)) > 9.0
    settings = FitSettings(cross_validation=False)
    exact, edges = _head_session(workflow_config, "08mm", spec, 0.0)
    truth = obsim.truth_geometry(exact)
    bound = cramer_rao_bound(edges, exact.meta, truth, 0.03, settings=settings)
    # within a third of the edge noise (the stripes' slant distances, not a cone: today's
    # cone-free plane misses a pan_over_tilt session by > 0.3 px, the test above)
    assert bound["model_rms_px"] < 0.01
    fit = fit_session(obs, sim.meta, settings)
    s, intr = fit.stated_sigmas(), sim.truth["intrinsics"]
    assert abs(fit.fx_px - intr["fx_px"]) < 3 * s["fx"]
    assert abs(fit.u0_px - intr["u0_px"]) < 3 * s["u0"]
    block = fit.to_dict()
    assert block["head"]["kind"] == "tilt_over_pan" and "unstated_head_px" not in block


def test_an_unstated_row_offset_is_in_the_sigmas(workflow_config):
    """On a pan_over_tilt head without sensor.row_offset_px the row is held at the
    principal point and its effect is in the sigmas of fx, u0, the tilt offset (beyond
    the view plane's -atan(row / fx), which the tilt offset takes) and the roll, at
    the row's 1-sigma fit.ROW_OFFSET_SIGMA_PX. Ground truth: the same session rendered
    with the row that far off (the same edge noise on the same edges) moves each by
    its share, within 25 %. Stated, no share."""
    from linecal.linefit import FitSettings, fit_session
    from linecal.linefit.fit import ROW_OFFSET_SIGMA_PX

    spec = CONE | {"roll_deg": 0.4}
    settings = FitSettings(cross_validation=False)
    exact = [
        _head_session(workflow_config, "08mm", spec | {"row_offset_px": r}, 0.0, 5, 32)
        for r in (0.0, ROW_OFFSET_SIGMA_PX)
    ]
    keys = [o["row"] * 10**6 + o["stripe"] * 10**3 + o["edge"] for _, o in exact]
    common = np.intersect1d(*keys)
    noise = np.random.default_rng(5).normal(0, 0.03, common.size)
    fits = []
    for (sim, obs), k in zip(exact, keys, strict=True):
        keep = np.isin(k, common)
        noisy = {c: np.asarray(v)[keep] for c, v in obs.items()}
        noisy["u_px"] = noisy["u_px"] + noise[np.searchsorted(common, k[keep])]
        fits.append(fit_session(noisy, sim.meta, settings))
    held, moved = fits
    view_plane_deg = -np.degrees(np.arctan(ROW_OFFSET_SIGMA_PX / held.fx_px))
    due = {"tilt_offset": view_plane_deg}
    for name in ("fx", "u0", "tilt_offset", "roll"):
        change = moved.values[name] - held.values[name] - due.get(name, 0.0)
        assert held.row_offset_share[name] == pytest.approx(abs(change), rel=0.25), name
    assert held.held_sigma_px["fx"] >= held.row_offset_share["fx"]
    s = held.stated_sigmas()
    assert s["tilt_offset"] == pytest.approx(
        np.hypot(held.sigmas["tilt_offset"], held.row_offset_share["tilt_offset"])
    )
    stated = copy.deepcopy(exact[0][0].meta)
    stated["sensor"]["row_offset_px"] = 0.0
    assert "row_offset_sigma_px" not in fit_session(exact[0][1], stated, settings).to_dict()["head"]


def test_a_stated_row_offset_is_modelled(workflow_config):
    """A pan-over-tilt session whose row is 200 px off the principal point (rolled 0.3
    deg): stated, fx, u0 and the tilt offset (the reading's zero + pitch) within 3 of
    their stated sigmas; the same row unstated (held at the principal point, its share
    taken at ROW_OFFSET_SIGMA_PX = 10 px) leaves fx and the tilt offset far outside."""
    from linecal.linefit import FitSettings, fit_session
    from linecal.linefit.bound import true_tilt_offset_deg

    spec = CONE | {"roll_deg": 0.3} | ROW | {"row_offset_px": 200.0}
    sim, obs = _head_session(workflow_config, "08mm", spec, 0.03, stripes=5, stride=32)
    settings = FitSettings(cross_validation=False)
    intr, head_truth = sim.truth["intrinsics"], sim.truth["head"]

    def z(meta):
        fit = fit_session(obs, meta, settings)
        s, tilt = fit.stated_sigmas(), true_tilt_offset_deg(fit.problem, head_truth)
        return (
            abs(fit.fx_px - intr["fx_px"]) / s["fx"],
            abs(fit.u0_px - intr["u0_px"]) / s["u0"],
            abs(fit.values["tilt_offset"] - tilt) / s["tilt_offset"],
        )

    assert max(z(sim.meta)) < 3
    unstated = copy.deepcopy(sim.meta)
    del unstated["sensor"]["row_offset_px"]
    fx_z, _, tilt_z = z(unstated)
    assert fx_z > 5 and tilt_z > 5


def test_a_systematic_turntable_error_as_accuracy_deg_defines_it(workflow_config):
    """turntable.systematic_shapes = 3: each capture's physical pan is the session
    without it plus e(r) - e(r_ref), e = sum a_n P_n((r - r_ref) / h) (Legendre, the
    amplitudes a_n and the half span h in truth.yaml), every other draw unchanged; over
    40 sessions the amplitudes have the 1-sigma turntable.accuracy_deg (chi-square)."""
    spec, seeds = _spec(workflow_config, "08mm")
    spec["turntable"]["sweep_stride_steps"] = 64
    plain = simulate.simulate_session(spec, seeds, make_image=False)
    spec["turntable"]["systematic_shapes"] = 3
    sim = simulate.simulate_session(spec, seeds, make_image=False)
    tt = sim.truth["turntable"]
    a, h = tt["systematic_legendre_deg"], tt["systematic_half_span_deg"]
    assert len(a) == 3 and "systematic_legendre_deg" not in plain.truth["turntable"]
    for s, (got, base) in enumerate(zip(sim.sweeps, plain.sweeps, strict=True)):
        r = got["reading_deg"]
        np.testing.assert_array_equal(r, base["reading_deg"])
        r_ref = sim.truth["geometry"]["stripes"][s]["reference_reading_deg"]
        e = np.polynomial.legendre.legval((r - r_ref) / h, [0.0, *a])
        e0 = np.polynomial.legendre.legval(0.0, [0.0, *a])
        np.testing.assert_allclose(got["phys_deg"] - base["phys_deg"], e - e0, atol=1e-12)
    # the half span is the sweep's: the readings reach its ends within 20 %
    r_all = np.concatenate([sw["reading_deg"] for sw in sim.sweeps])
    assert 0.8 < 0.5 * np.ptp(r_all) / h < 1.2
    draws = []
    for seed in range(40):
        sq = np.random.SeedSequence([seed, 7])
        draws += simulate.systematic_pan(spec, sq, 1.0)["systematic_deg"]
    acc = float(spec["turntable"]["accuracy_deg"])
    chi2 = float(np.sum((np.array(draws) / acc) ** 2))
    assert 120 - 4 * np.sqrt(240) < chi2 < 120 + 4 * np.sqrt(240)  # 120 draws


def test_a_pitched_camera_on_a_tilt_over_pan_head(workflow_config):
    """A camera pitched 0.2 deg on a tilt_over_pan head, tilts +-5 deg: its view plane
    is a cone about the tilted pan axis that the board's (leaning) edges cross off the
    stage's horizontal plane, a shift per edge (about pitch tan(tilt) of its bearing
    from the tilt's direction) that the free bearings take. fx and u0 within 3 of the
    stated sigmas. (Rendered with the lean turning with the camera, as the simulator did
    before, the shift was a scale of x per stripe, 1 - pitch tan(tilt), and fx ended
    far outside its sigma.)"""
    from linecal.linefit import FitSettings, fit_session

    spec = {"kind": "tilt_over_pan", "tilt_span_deg": 5.0, "tilt_offset_deg": 0.3}
    sim, obs = _head_session(workflow_config, "08mm", spec | {"pitch_deg": 0.2}, 0.03)
    fit = fit_session(obs, sim.meta, FitSettings(cross_validation=False))
    s, intr = fit.stated_sigmas(), sim.truth["intrinsics"]
    assert abs(fit.fx_px - intr["fx_px"]) < 3 * s["fx"]
    assert abs(fit.u0_px - intr["u0_px"]) < 3 * s["u0"]


@pytest.mark.parametrize("seed", [7, 11])
def test_a_session_whose_accelerated_steps_fail_converges(workflow_config, seed):
    """The benchmark's 8 mm seeds 7 and 11 with a systematic pan error of Legendre
    P1..P3 at turntable.accuracy_deg (`benchmarks/head.py --gear 0 --systematic 3
    --stride 64`): stage B's geodesic-accelerated step (seed 7), or the plain step down
    to 1/8 of its length (seed 11), raised the cost, so every iteration fell back to
    lam 1e-6 damping and crept ("not converged after 30 iterations"); with the plain
    step tried and backtracked to 1/64 they converge, fx and u0 within 3 of their
    stated sigmas of the truth."""

    from benchmarks import head as bench

    args = bench.parser().parse_args(
        ["--stride", "64", "--gear", "0", "--systematic", "3", "--models", "head"]
    )
    (row,) = bench.run_session(workflow_config["simulation"], "08mm", seed, args, 5.0)
    assert row["converged"], row.get("error")
    assert abs(row["fx_z"]) < 3 and abs(row["u0_z"]) < 3


def test_the_allowance_is_the_fit_s_response_to_a_drawn_systematic_error(workflow_config):
    """The 8 mm seed 1 session of `benchmarks/head.py --gear 0 --stride 64`, fitted with
    and without a systematic pan error of Legendre P1..P3 (`--systematic 3`, the
    amplitudes a_n in truth.yaml, every other draw the same; psi_s held in both): the
    change of fx is the sum of a_n / accuracy_deg times the fit's linear response to
    each shape at accuracy_deg (what `systematic_pan_sigma` adds in quadrature), within
    10 %; and the error is within 3 of the stated sigma."""
    from dataclasses import replace

    from benchmarks import head as bench
    from benchmarks import obsim
    from linecal.linefit import FitSettings, fit_session
    from linecal.linefit.fit import linear_responses, systematic_pan_sigma

    args = bench.parser().parse_args(["--stride", "64", "--gear", "0"])
    fits = {}
    for shapes in (0, 3):
        spec, seeds = simulate.session_spec(workflow_config["simulation"], "08mm", 1)
        spec["turntable"]["sweep_stride_steps"] = args.stride
        rng = np.random.default_rng([1, 22])
        spec["head"] = bench.draw_head(rng, 5.0, args.angle_deg, args.row_offset_px)
        spec["turntable"] |= bench.draw_gear(rng, spec["turntable"]["accuracy_deg"], 0.0)
        spec["turntable"]["systematic_shapes"] = shapes
        sim = simulate.simulate_session(spec, seeds, make_image=False)
        _, obs = obsim.observe(sim, bench.EDGE_NOISE_PX, rng)
        fits[shapes] = (fit_session(obs, sim.meta, FitSettings(cross_validation=False)), sim)
    (plain, _), (drawn, sim) = fits[0], fits[3]
    assert not any(plain.psi_free) and not any(drawn.psi_free)
    p, acc = plain.problem, plain.accuracy_deg
    r = p.reading_deg
    t = (r - 0.5 * (r.max() + r.min())) / (0.5 * np.ptp(r))
    shifted = (
        replace(p, pan_rad=p.pan_rad + np.radians(acc * np.polynomial.legendre.legval(t, c)))
        for c in ([0, 1], [0, 0, 1], [0, 0, 0, 1])
    )
    fx_resp = [
        d[p.global_index["fx"]] for d in linear_responses(p, plain.layout, plain.state, shifted)
    ]
    a = sim.truth["turntable"]["systematic_legendre_deg"]
    # the readings lag the physical pan by the error: the response to -e
    predicted = -sum(ai / acc * d for ai, d in zip(a, fx_resp, strict=True))
    change = drawn.fx_px - plain.fx_px
    assert abs(change) > 3 * plain.sigmas["fx"]  # the drawn error moves fx: a real test
    assert change == pytest.approx(predicted, rel=0.1)
    # the linear allowance (the psi decision not re-taken: settings None); the stated one
    # adds the refit where a shape at +-accuracy_deg frees psi_s (test_linefit_allowance.py)
    linear = systematic_pan_sigma(drawn.problem, drawn.layout, drawn.state, 3)["fx"]
    assert np.linalg.norm(fx_resp) == pytest.approx(linear, rel=0.2)
    assert drawn.systematic_pan_sigma_px["fx"] >= linear
    assert abs(drawn.fx_px - sim.truth["intrinsics"]["fx_px"]) < 3 * drawn.stated_sigmas()["fx"]


def test_an_unstated_row_offset_is_in_the_mount_s_sigmas(workflow_config):
    """A two-distance mount (16mm-mount, 1000 and 2000 mm) on a pan_over_tilt head
    without sensor.row_offset_px: the joint fit's stated sigmas of fx, u0 and the shared
    tilt offset (beyond the view plane's -atan(row / fx)) carry the row's share at
    fit.ROW_OFFSET_SIGMA_PX (`mount.joint_row_offset_share`; before, the covariance
    alone, as if the row were known). Ground truth: the same mount made with the row
    that far off (the same edge noise on the same edges) moves the joint fit's fx and
    tilt offset by the share, within 25 %."""
    from benchmarks import obsim
    from linecal import linefit
    from linecal.linefit.fit import ROW_OFFSET_SIGMA_PX

    simulation = _mount_simulation(workflow_config, 32)
    exact = {}
    for row_px in (0.0, ROW_OFFSET_SIGMA_PX):
        for index in (1, 2):
            spec, seeds = simulate.session_spec(simulation, "16mm-mount", index)
            spec["head"] = ROLLED | {"row_offset_px": row_px}
            sim = simulate.simulate_session(spec, seeds, make_image=False)
            exact[row_px, index] = (sim, obsim.observe(sim, 0.0, np.random.default_rng(0))[1])
    fits = {}
    for row_px in (0.0, ROW_OFFSET_SIGMA_PX):
        sessions = []
        for index in (1, 2):
            keys = [
                o["row"] * 10**6 + o["stripe"] * 10**3 + o["edge"]
                for _, o in (exact[r, index] for r in (0.0, ROW_OFFSET_SIGMA_PX))
            ]
            common = np.intersect1d(*keys)
            noise = np.random.default_rng(index).normal(0, 0.03, common.size)
            sim, obs = exact[row_px, index]
            k = keys[row_px != 0.0]
            keep = np.isin(k, common)
            noisy = {c: np.asarray(v)[keep] for c, v in obs.items()}
            noisy["u_px"] = noisy["u_px"] + noise[np.searchsorted(common, k[keep])]
            sessions.append((noisy, dict(sim.meta)))
        fits[row_px] = linefit.fit_mount(sessions, linefit.FitSettings(cross_validation=False))
    held, moved = fits[0.0], fits[ROW_OFFSET_SIGMA_PX]
    share = held.row_offset_share
    due = {"tilt_offset": -np.degrees(np.arctan(ROW_OFFSET_SIGMA_PX / held.fx_px))}
    for name in ("fx", "tilt_offset"):  # u0: the row moves it by 0.02 of its sigma
        change = moved.values[name] - held.values[name] - due.get(name, 0.0)
        assert share[name] == pytest.approx(abs(change), rel=0.25), name
    assert share["u0"] < 0.1 * held.sigmas["u0"]
    s = held.stated_sigmas()
    for name in ("fx", "u0", "tilt_offset"):  # with the smooth turntable error's share
        extra = np.hypot(share[name], held.systematic_pan_share[name])
        assert s[name] == pytest.approx(np.hypot(held.sigmas[name], extra))
    assert held.to_dict()["fx_sigma_px"] == s["fx"]


def test_the_spread_of_seeds_with_different_bounds_is_over_their_rms():
    """benchmarks/head.py's spread / bound (and spread / sigma): where the seeds' bounds
    differ (16 mm on a pan-over-tilt head: c_x held in 17 of 20 seeds, u0's bound 0.18
    px, free in 3, 8 px) the spread of errors drawn at each seed's own bound is the rms
    of the bounds; over their mean, as before, the ratio read 2.1-2.4 for a fit at its
    bound. Ground truth: errors drawn from normals of those sigmas."""
    from benchmarks import head as bench

    bounds = np.tile(np.r_[np.full(17, 0.18), np.full(3, 8.0)], 200)
    errors = np.random.default_rng(3).normal(0.0, bounds)
    spread = float(np.std(errors, ddof=1))
    assert float(bench._ratio(spread, bounds).strip(" |")) == pytest.approx(1.0, abs=0.05)
    assert spread / bounds.mean() > 2  # the mean's ratio: a fit at its bound looked 2x off


def test_the_benchmark_s_answer_of_record(workflow_config):
    """benchmarks/head.py --recommend on an 8 mm pan-over-tilt session (seed 1, stride
    64): the answer of record is chosen as the calibration stage chooses it, from the fit
    with its split-half cross-validation and the paper block; the halves agree, so it is
    the fit with its stated sigmas, within 3 of them of the truth."""
    from benchmarks import head as bench

    args = bench.parser().parse_args(["--stride", "64", "--models", "head", "--recommend"])
    (row,) = bench.run_session(workflow_config["simulation"], "08mm", 1, args, 5.0)
    assert row["cv_ok"] and row["rec_method"] == "mrcal"
    assert row["rec_fx_z"] == pytest.approx(row["fx_z"]) and abs(row["rec_fx_z"]) < 3
    assert row["rec_u0_z"] == pytest.approx(row["u0_z"]) and abs(row["rec_u0_z"]) < 3


CONTRACT_08 = (  # docs/benchmarks/accuracy.md head-cx-contract's 8 mm sessions
    "--lenses 08mm --tilt-span-deg 5 --angle-deg 0.5 --row-offset-px 10 --gear 0 --stride 64 "
    "--systematic 3 --axis-offset-x-sd-mm 2.5 --models head --recommend --stripes 0"
).split()


def test_the_benchmark_s_edge_truth_reads_the_noise_and_a_tracker_swap(workflow_config):
    """benchmarks/head.py's `edge_truth` (a rendered seed's edge positions against the
    truth): on an 8 mm observation-level session made with 0.05 px of Gaussian edge noise
    it reads that noise (within 5 %) and no swap; a track whose later half is relabelled
    as its neighbour's (a tracker swap) is counted, and only that one."""
    from benchmarks import head as bench
    from benchmarks import obsim

    args = bench.parser().parse_args(CONTRACT_08)
    sim = bench.simulated(workflow_config["simulation"], "08mm", 1, args, 5.0)[1]
    obs = obsim.observe(sim, 0.05, np.random.default_rng(5))[1]
    truth = bench.edge_truth(sim, obs)
    assert truth["edge_error_rms_px"] == pytest.approx(0.05, rel=0.05)
    assert truth["tracks_swapped"] == 0
    edge = obs["edge"].copy()
    track = np.flatnonzero((obs["stripe"] == 2) & (edge == 7))
    edge[track[track.size // 2 :]] = 8
    assert bench.edge_truth(sim, obs | {"edge": edge})["tracks_swapped"] == 1


def test_a_yaw_search_end_that_did_not_converge_is_not_chosen(workflow_config):
    """Seed 8 of head-cx-contract's 8 mm sessions: the common yaw's chi^2 profile is flat,
    its lowest grid point the range's edge (+10 deg), and stage B from there runs on along
    the valley (yaw 27 deg after 30 iterations, unconverged) with a chi^2 below the
    converged end from +2 deg; the fit is the converged end (`search.polished`), near
    the true common yaw (about 0: the board faces the middle of its edges, 0.2 deg per
    stripe) and within 3 of its stated sigmas of the true fx and u0."""
    from benchmarks import head as bench
    from linecal import linefit

    args = bench.parser().parse_args(CONTRACT_08)
    _, sim, _, obs = bench.simulated(workflow_config["simulation"], "08mm", 8, args, 5.0)
    settings = linefit.FitSettings(cross_validation=False, unstated_head="widen")
    fit = linefit.fit_session(obs, sim.meta, settings)
    assert fit.search is not None and fit.converged, fit.message
    assert any(m.delta_chi2 < 0 for m in fit.search.polished)  # the unconverged end
    assert abs(fit.yaw_deg) < 5
    block, intr = fit.to_dict(), sim.truth["intrinsics"]
    for q in ("fx", "u0"):
        assert abs(block[f"{q}_px"] - intr[f"{q}_px"]) < 3 * block[f"{q}_sigma_px"], q


def test_the_benchmark_s_answer_of_record_where_the_fit_did_not_converge(workflow_config):
    """Seed 20 of head-cx-contract's 8 mm sessions: the yaw search's only polished end
    runs off along the valley (unconverged), so the fit gives no result; the benchmark
    still states the answer of record the calibration stage gives (the paper's, widened
    for the offset it assumes away), within 3 of its own sigmas of the truth."""
    from benchmarks import head as bench

    args = bench.parser().parse_args(CONTRACT_08)
    (row,) = bench.run_session(workflow_config["simulation"], "08mm", 20, args, 5.0)
    assert not row["converged"] and row["rec_method"] == "paper"
    for q in ("fx", "u0"):
        assert row[f"rec_{q}_z"] == pytest.approx(row[f"rec_{q}_err_px"] / row[f"rec_{q}_sigma_px"])
        assert abs(row[f"rec_{q}_z"]) < 3, q
    assert "(paper 1 of 1)" in bench._recommended_z([row])  # counted, the fit's absent


def test_the_held_c_x_share_is_the_u0_error_of_an_offset_at_its_sigma(workflow_config):
    """A 35 mm pan-over-tilt session (stride 64): the data do not fix c_x, the fit holds
    it at 0 and states its share of u0's sigma, |d(u0)/d(c_x)| x range_offset_x_mm /
    HELD_RANGE_SIGMAS (`fit.held_sigma`: the 1-sigma of a c_x normal with sigma 2.5 mm).
    Ground truth: the same session made with the projection centre 2.5 mm sideways (the
    same edge noise on the same edges) moves u0 by that share, within 10 %, far beyond
    its free sigma; `benchmarks/head.py --axis-offset-x-sd-mm` draws the offset per seed
    from that normal (sigma within 15 % over 400 seeds), every other draw as without it."""
    from benchmarks import head as bench
    from benchmarks import obsim
    from linecal import linefit
    from linecal.linefit.fit import HELD_RANGE_SIGMAS

    settings = linefit.FitSettings(cross_validation=False)
    sd_mm = settings.range_offset_x_mm / HELD_RANGE_SIGMAS
    exact = {}
    for x_mm in (0.0, sd_mm):
        spec, seeds = simulate.session_spec(workflow_config["simulation"], "35mm", 1)
        spec["turntable"]["sweep_stride_steps"] = 64
        spec["geometry"]["axis_offset_mm"] = [x_mm, 0.0]
        spec["head"] = CONE
        sim = simulate.simulate_session(spec, seeds, make_image=False)
        obs = obsim.observe(sim, 0.0, np.random.default_rng(0))[1]
        exact[x_mm] = (sim, obs, obs["row"] * 10**6 + obs["stripe"] * 10**3 + obs["edge"])
    common = np.intersect1d(exact[0.0][2], exact[sd_mm][2])
    noise = np.random.default_rng(1).normal(0, 0.03, common.size)
    fits = {}
    for x_mm, (sim, obs, key) in exact.items():
        keep = np.isin(key, common)
        noisy = {c: np.asarray(v)[keep] for c, v in obs.items()}
        noisy["u_px"] = noisy["u_px"] + noise[np.searchsorted(common, key[keep])]
        fits[x_mm] = linefit.fit_session(noisy, sim.meta, settings)
    held, moved = fits[0.0], fits[sd_mm]
    assert "c_x" in held.held and "c_x" in moved.held
    share = abs(held.sensitivities["c_x"]["u0"]) * sd_mm
    change = moved.u0_px - held.u0_px
    assert abs(change) > 5 * held.sigmas["u0"]  # the offset moves u0: a real test
    assert abs(change) == pytest.approx(share, rel=0.1)
    assert held.held_sigma_px["u0"] >= share
    # the benchmark's draw: that sigma, its own stream
    opts = ["--stride", "64", "--models", "head", "--stripes", "0"]
    args = bench.parser().parse_args([*opts, "--axis-offset-x-sd-mm", f"{sd_mm:g}"])
    plain = bench.parser().parse_args(opts)
    rows = [
        bench.run_session(workflow_config["simulation"], "35mm", 2, a, 5.0)[0]
        for a in (args, plain)
    ]
    truth = [
        {k: v for k, v in r.items() if k.startswith("true_") and "axis" not in k} for r in rows
    ]
    assert truth[0] == truth[1] and rows[0]["true_axis_x_mm"] != rows[1]["true_axis_x_mm"] == 0
    spec = {"geometry": {"axis_offset_mm": [0.0, 1.0]}}
    draws = np.array([bench.axis_offset_mm(spec, s, args)[0] for s in range(1, 401)])
    assert np.std(draws) == pytest.approx(sd_mm, rel=0.15)
    assert bench.axis_offset_mm(spec, 3, args)[1] == 1.0
    assert bench.axis_offset_mm(spec, 3, plain) == [0.0, 1.0]


def test_a_mount_s_tilt_offset_with_stripes_set_up_at_a_yaw(workflow_config):
    """Two-distance mounts (16mm-mount: board.layout_mm stated) on a pan_over_tilt head,
    each stripe set up with its own yaw (board_yaw_sigma_deg 0.5): the layout's rows
    place a stripe's printed centre at the stated distance (`linefit.board`), so its
    normal distance is D cos(its yaw) and the joint tilt offset stays within 3 of its
    stated sigma of the truth. Before (one normal distance D for every stripe) the
    stripes' yaws read as scale errors of their bearings and the tilt offset took their
    pattern: the first mount's was 6 of its sigmas off."""
    from benchmarks import obsim
    from linecal import linefit
    from linecal.linefit.bound import true_tilt_offset_deg

    simulation = copy.deepcopy(workflow_config["simulation"])
    simulation["board"]["stripes"] = 5
    simulation["geometry"]["board_yaw_sigma_deg"] = 0.5
    simulation["catalog"]["16mm-mount"]["sweep_stride_steps"] = 32
    head_spec = ROLLED | {"row_offset_px": 0.0, "state_row_offset": True}
    for mount in (1, 2):
        sessions = []
        for index in (2 * mount - 1, 2 * mount):
            spec, seeds = simulate.session_spec(simulation, "16mm-mount", index)
            spec["head"] = head_spec
            sim = simulate.simulate_session(spec, seeds, make_image=False)
            _, obs = obsim.observe(sim, 0.03, np.random.default_rng(index))
            sessions.append((obs, dict(sim.meta)))
        fit = linefit.fit_mount(sessions, linefit.FitSettings(cross_validation=False))
        s = fit.stated_sigmas()
        true = true_tilt_offset_deg(fit.session_fits[0].problem, sim.truth["head"])
        assert abs(fit.values["tilt_offset"] - true) < 3 * s["tilt_offset"], mount
        assert abs(fit.fx_px - sim.truth["intrinsics"]["fx_px"]) < 3 * s["fx"], mount


def test_the_benchmark_draws_the_board_s_common_yaw(workflow_config):
    """benchmarks/head.py --board-yaw-sd-deg S: each seed's common board yaw normal with
    sigma S (its own stream: the head and c_x draws unchanged), every stripe's yaw drawn
    about it (the first stripe's by exactly the common draw: the same normal draw), and
    the bound's drawn board (`board_drawn_deg`, `at_draw`) the common S with the
    stripes' geometry.board_yaw_sigma_deg."""
    from benchmarks import head as bench

    opts = ["--stride", "64", "--models", "head", "--stripes", "0"]
    args = bench.parser().parse_args([*opts, "--board-yaw-sd-deg", "10"])
    plain = bench.parser().parse_args(opts)
    draws = np.array([bench.draw_board_yaw_deg(s, 10.0) for s in range(1, 401)])
    assert np.std(draws) == pytest.approx(10.0, rel=0.15) and abs(np.mean(draws)) < 1.5
    common = bench.draw_board_yaw_deg(3, 10.0)
    assert abs(common) > 0.5  # the premise: a yaw the stripes' 0.2 deg draws do not reach
    sims = [
        bench.simulated(workflow_config["simulation"], "08mm", 3, a, 5.0) for a in (args, plain)
    ]
    (spec, sim, _, _), (spec0, sim0, _, _) = sims
    assert spec["head"] == spec0["head"]
    assert spec["geometry"]["axis_offset_mm"] == spec0["geometry"]["axis_offset_mm"]
    yaws = [[s["yaw_deg"] for s in x.truth["geometry"]["stripes"]] for x in (sim, sim0)]
    assert yaws[0][0] - yaws[1][0] == pytest.approx(common, abs=1e-9)
    sigma = float(spec["geometry"]["board_yaw_sigma_deg"])
    assert np.std(np.array(yaws[0]) - common) < 3 * sigma  # the stripes about the common yaw
    assert bench.board_drawn_deg(spec, args.board_yaw_sd_deg) == (10.0, sigma)
    assert bench.board_drawn_deg(spec0, plain.board_yaw_sd_deg) == (0.0, sigma)
