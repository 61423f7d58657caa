"""A pan-over-tilt head that session.yaml does not state (issue 22): every path of the
answer of record carries the bias the head would leave.

Ground truth, not the code's own output: small simulated pan-over-tilt sessions
(`linecal.simulate`'s head, tilts logged per stripe, turntable.head left out) whose
true fx and u0 the simulator knows:
- the warning names turntable.head;
- a plane fit that does not converge (its iterations cut short) still reports the
  cone's fx and u0, close to the truth, and the paper's fallback is widened to cover
  its own error, which its unwidened sigma does not; likewise where the plane fit
  raises (fit_mrcal's failure block);
- each path of the record (the fit, the paper as fallback, the fit widened by its
  halves) is widened by its own distance from the cone's answer and covers the truth;
- the mount's joint result without its head is widened to cover its error, also
  where only one of its sessions logs tilts;
- where neither the cone's fit nor its refit gives a result, the logged tilts' own
  bound widens the paper's fallback (the failure block fit_mrcal writes carries it
  as a value), the fit's result is not the record, and a mount states no sigma.
"""

from __future__ import annotations

import copy
import math
from dataclasses import replace

import numpy as np
import pytest
import yaml

from linecal import head, simulate

CONE = {"kind": "pan_over_tilt", "tilt_span_deg": 5.0, "tilt_offset_deg": 0.3, "pitch_deg": 0.2}


def _session(
    workflow_config, lens="08mm", stripes=6, stride=16, seed=1, offset=(0.8, 6.0), span=None
):
    """(sim, edges, obs, meta without the head): a pan-over-tilt session whose session.yaml
    states no head, its tilts logged (obs carries tilt_deg, as `head.with_tilt` gives it,
    where they differ between stripes: not at `span` 0)."""
    from benchmarks import obsim
    from benchmarks import sessions as bench_sessions

    cfg = copy.deepcopy(workflow_config["simulation"])
    cfg["board"]["stripes"] = stripes
    spec, seeds = simulate.session_spec(cfg, lens, seed)
    spec["turntable"]["sweep_stride_steps"] = stride  # fewer captures: a fast fit
    spec["geometry"]["axis_offset_mm"] = list(offset)
    spec["head"] = CONE | {"state_head": False}
    if span is not None:
        spec["head"]["tilt_span_deg"] = span
    sim = simulate.simulate_session(spec, seeds, make_image=False)
    edges, obs = obsim.observe(sim, 0.03, np.random.default_rng(seed))
    meta = bench_sessions.session_meta(sim)
    if np.ptp(obs["tilt_deg"]) <= head.TILT_SAME_DEG:  # one tilt: not read (`head.with_tilt`)
        obs = {k: v for k, v in obs.items() if k != "tilt_deg"}
    assert "head" not in meta["turntable"] and ("tilt_deg" in obs) == (span != 0)
    return sim, edges, obs, meta


def _covers(rec: dict, intr: dict, k: float = 3.0) -> bool:
    return all(
        abs(rec[f"{q}_px"] - intr[f"{q}_px"]) < k * rec[f"{q}_sigma_px"] for q in "fx u0".split()
    )


def test_the_warning_names_the_head(workflow_config):
    sim, _, _, meta = _session(workflow_config)
    warning = head.tilt_warning(meta, sim.turntable)
    assert warning is not None and "turntable.head" in warning and "pan_over_tilt" in warning


def test_a_plane_fit_that_does_not_converge_still_widens_the_fallback(workflow_config):
    """16 mm at 1000 mm, the centre 10 mm in front of the pan axis (the head mount's
    sessions), the plane's iterations cut to 2 (as on a cone's edges at the cap): no
    result, yet mrcal.yaml carries the cone's fx and u0 (near the truth: the cone's model
    is right); the answer of record falls back to the paper's result, widened by its
    distance from the cone's, and covers the truth, which the paper's own sigma misses."""
    from benchmarks.methods import answer_of_record, paper_block
    from benchmarks.unstated_head import _unwidened
    from linecal.linefit import FitSettings, fit_session

    sim, edges, obs, meta = _session(workflow_config, "16mm", offset=(0.0, 10.0))
    intr = sim.truth["intrinsics"]
    # psi_s free as before the decision counted the allowance (d2 9.4 > 9 without it,
    # 5.5 with it: held, and then 2 iterations suffice): the plane's slow psi-free solve
    settings = FitSettings(
        cross_validation=False, unstated_head="widen", max_iterations=2, systematic_pan_shapes=0
    )
    fit = fit_session(obs, meta, settings)
    block = fit.to_dict()
    assert not fit.converged and block["fx_sigma_px"] is None
    cone = block["unstated_head_cone_px"]
    plane_error = abs(fit.values["fx"] - intr["fx_px"])
    assert abs(cone["fx"] - intr["fx_px"]) < 0.2 * plane_error
    paper = paper_block(edges, meta, 0.03)
    rec = answer_of_record(block, paper, meta)
    assert rec["method"] == "paper" and "pan_over_tilt" in rec["reason"]
    bare = answer_of_record(_unwidened(block), paper, meta)
    # the paper's fx is off by more than its own (offset-widened) sigma; widened, within it
    assert bare["method"] == "paper" and not _covers(bare, intr, 1.0)
    assert _covers(rec, intr, 1.0)
    for q in ("fx", "u0"):  # widened by the paper's own distance from the cone's answer
        d = abs(paper[0][f"{q}_px"] - cone[q])
        assert rec[f"{q}_sigma_px"] == pytest.approx(math.hypot(bare[f"{q}_sigma_px"], d))


def test_a_plane_fit_that_raises_still_widens_the_fallback(workflow_config, monkeypatch):
    """The session above, its plane fit made to raise (no usable start): the failure
    block fit_mrcal writes carries the cone's fx and u0, fitted on the same edges (near
    the truth), and the paper's fallback is widened by its distance from them, within
    one of its sigmas of the truth, which its own sigma is not."""
    from benchmarks.methods import answer_of_record, paper_block
    from benchmarks.unstated_head import _unwidened
    from linecal.errors import LinecalError
    from linecal.linefit import FitSettings, crossval, fit_session
    from linecal.linefit.fit import unstated_head_failure
    from linecal.workflow.steps import failed_fit_block

    def plane_fails(*_args, **_kwargs):
        raise LinecalError(None, "no start of the fit is usable (made to fail)", "none")

    sim, edges, obs, meta = _session(workflow_config, "16mm", offset=(0.0, 10.0))
    intr = sim.truth["intrinsics"]
    monkeypatch.setattr(crossval, "fit_observations", plane_fails)
    settings = FitSettings(cross_validation=False, unstated_head="widen")
    with pytest.raises(LinecalError) as raised:
        fit_session(obs, meta, settings)
    # the cone travels as a value into the block, not on the error
    assert not hasattr(raised.value, "unstated_head_cone_px")
    unstated = unstated_head_failure(obs, meta, settings)
    block = failed_fit_block(raised.value, "LENSMODEL_OPENCV4", unstated)
    assert block["converged"] is False and "made to fail" in block["message"]
    assert set(unstated) == {"unstated_head_cone_px", "unstated_head_bound"}
    paper = paper_block(edges, meta, 0.03)
    paper_error = abs(paper[0]["fx_px"] - intr["fx_px"])
    assert abs(block["unstated_head_cone_px"]["fx"] - intr["fx_px"]) < 0.1 * paper_error
    rec = answer_of_record(block, paper, meta)
    assert rec["method"] == "paper" and "pan_over_tilt" in rec["reason"]
    assert not _covers(answer_of_record(_unwidened(block), paper, meta), intr, 1.0)
    assert _covers(rec, intr, 1.0)


def _cone_fails(monkeypatch):
    """The cone's own fit (`unstated_head_cone_fit`) and its refit from the plane's
    solution (`unstated_head_cone`) made to give no result."""
    from linecal.errors import LinecalError
    from linecal.linefit import fit as fit_module

    def fails(*_args, **_kwargs):
        raise LinecalError(None, "the cone's fit made to fail", "none")

    def singular(*_args, **_kwargs):
        raise np.linalg.LinAlgError("the cone's refit made singular")

    monkeypatch.setattr(fit_module, "fit_observations", fails)
    monkeypatch.setattr(fit_module, "unstated_head_cone", singular)


def test_both_fits_failing_the_paper_is_widened_by_the_tilts_bound(workflow_config, monkeypatch):
    """The 16 mm session above, its plane fit and the cone's fit both made to raise: the
    failure block carries the closed-form bound of the logged tilts alone (tau_max the
    largest |tilt| plus the allowance for the zero and pitch), and the paper's fallback
    is widened by it (fx (1 - cos tau_max), its share of the farthest pixel for u0),
    covering its error within one sigma, which it does not without it."""
    from benchmarks.methods import answer_of_record, paper_block
    from linecal.errors import LinecalError
    from linecal.headbound import TILT_ZERO_DEG
    from linecal.linefit import FitSettings, crossval, fit_session
    from linecal.linefit.fit import unstated_head_failure
    from linecal.workflow.steps import failed_fit_block

    def plane_fails(*_args, **_kwargs):
        raise LinecalError(None, "no start of the fit is usable (made to fail)", "none")

    sim, edges, obs, meta = _session(workflow_config, "16mm", offset=(0.0, 10.0))
    intr = sim.truth["intrinsics"]
    monkeypatch.setattr(crossval, "fit_observations", plane_fails)
    _cone_fails(monkeypatch)
    settings = FitSettings(cross_validation=False, unstated_head="widen")
    with pytest.raises(LinecalError) as raised:
        fit_session(obs, meta, settings)
    unstated = unstated_head_failure(obs, meta, settings)
    assert set(unstated) == {"unstated_head_bound"}  # no cone: the bound alone
    tau = float(np.max(np.abs(obs["tilt_deg"]))) + TILT_ZERO_DEG
    bound = unstated["unstated_head_bound"]
    assert bound["tilt_max_deg"] == pytest.approx(tau)
    assert bound["fx_ratio"] == pytest.approx(1 - math.cos(math.radians(tau)))
    block = failed_fit_block(raised.value, "LENSMODEL_OPENCV4", unstated)
    paper = paper_block(edges, meta, 0.03)
    rec = answer_of_record(block, paper, meta)
    bare = answer_of_record(failed_fit_block(raised.value, "LENSMODEL_OPENCV4"), paper, meta)
    assert rec["method"] == bare["method"] == "paper" and "closed-form bound" in rec["reason"]
    assert not _covers(bare, intr, 1.0) and _covers(rec, intr, 1.0)
    fx_bound = bound["fx_ratio"] * paper[0]["fx_px"]
    assert rec["fx_sigma_px"] == pytest.approx(math.hypot(bare["fx_sigma_px"], fx_bound))


def test_a_converged_fit_without_the_cone_is_not_the_record(workflow_config, monkeypatch):
    """The converged plane fit of the cross-validated session, the cone's fit and refit
    made to give no result: no bias is measured, and the bound of the tilts does not
    hold for the plane (which takes the cone along its fx-c_z direction): the fit's
    result, off by more than 3 of its sigmas, is not the record; the paper's, widened
    for the offset and by the bound, covers the truth."""
    from benchmarks.methods import answer_of_record, paper_block
    from linecal.linefit import FitSettings, fit_session

    sim, edges, obs, meta = _session(workflow_config, stride=32)
    intr = sim.truth["intrinsics"]
    _cone_fails(monkeypatch)
    fit = fit_session(obs, meta, FitSettings(cross_validation=True, unstated_head="widen"))
    block = fit.to_dict()
    assert fit.converged and abs(fit.values["fx"] - intr["fx_px"]) > 3 * block["fx_sigma_px"]
    assert "unstated_head_px" not in block and "unstated_head_cone_px" not in block
    assert set(block["unstated_head_bound"]) == {"tilt_max_deg", "fx_ratio"}
    rec = answer_of_record(block, paper_block(edges, meta, 0.03), meta)
    assert rec["method"] == "paper" and "closed-form bound" in rec["reason"]
    assert any("none usable" in f for f in rec["flags"])
    assert _covers(rec, intr, 1.0)


@pytest.mark.parametrize("path", ["fit", "halves", "paper"])
def test_every_path_of_the_record_covers_its_error(workflow_config, path):
    """The converged plane fit with its split-half cross-validation; its halves made to
    disagree (the fit widened by their difference, or, where the paper agrees with the
    fit, the paper's result, here moved onto the fit's): each record is widened by its
    own distance from the cone's answer and covers the truth within 3 of its sigmas."""
    from benchmarks.methods import answer_of_record, paper_block
    from linecal.linefit import FitSettings, fit_session

    sim, edges, obs, meta = _session(workflow_config, stride=32)
    intr = sim.truth["intrinsics"]
    fit = fit_session(obs, meta, FitSettings(cross_validation=True, unstated_head="widen"))
    block = fit.to_dict()
    assert fit.converged and abs(fit.values["fx"] - intr["fx_px"]) > 3 * block["fx_sigma_px"]
    paper = paper_block(edges, meta, 0.03)
    if path != "fit":  # the halves disagree
        block["cross_validation"] = block["cross_validation"] | {"ok": False, "worst_sigma": 9.0}
    if path == "halves":  # the paper differs: not the paper's result
        paper = ({**paper[0], "fx_px": paper[0]["fx_px"] + 500.0}, paper[1])
    if path == "paper":  # the paper agrees with the fit: its result
        paper = ({**paper[0], "fx_px": fit.values["fx"], "u0_px": fit.values["u0"]}, paper[1])
    rec = answer_of_record(block, paper, meta)
    assert rec["method"] == {"fit": "mrcal", "halves": "mrcal", "paper": "paper"}[path]
    cone = block["unstated_head_cone_px"]
    assert "pan_over_tilt" in rec["reason"]
    for q in ("fx", "u0"):
        assert rec[f"{q}_sigma_px"] >= abs(rec[f"{q}_px"] - cone[q])
    assert _covers(rec, intr)


def test_the_mount_without_its_head_is_widened(workflow_config):
    """Two sessions of one camera on one pan-over-tilt head, 1000 and 2000 mm, the centre
    10 mm off the axis, no head stated: the joint fit's stated sigmas carry its distance
    from the cone's joint fit and cover the truth; without the tilts nothing is widened."""
    from linecal.linefit import FitSettings, fit_mount

    sessions, intr = [], None
    for seed, distance in ((1, 1000.0), (2, 2000.0)):
        wf = copy.deepcopy(workflow_config)
        wf["simulation"]["catalog"]["16mm"]["distance_mm"] = distance
        sim, _, obs, meta = _session(wf, "16mm", stride=32, seed=seed, offset=(0.0, 10.0))
        meta = {**meta, "mount": {"id": "m1"}, "lens": "16mm"}
        sessions.append((obs, meta))
        intr = sim.truth["intrinsics"]
    settings = FitSettings(cross_validation=False, unstated_head="widen")
    mount = fit_mount(sessions, settings)
    block = mount.to_dict()
    assert set(block["unstated_head_px"]) == {"fx", "u0"}
    assert abs(block["fx_px"] - intr["fx_px"]) > 3 * block["fx_sigma_joint_px"]
    assert _covers(block, intr)
    plain = [({k: v for k, v in o.items() if k != "tilt_deg"}, m) for o, m in sessions]
    assert "unstated_head_px" not in fit_mount(plain, replace(settings)).to_dict()


def test_a_mount_whose_sessions_partly_log_tilts_is_widened(workflow_config):
    """The mount above, its 2000 mm session reached without tilting (every stripe at
    one tilt: no tilt_deg, as `head.with_tilt` gives it), no head stated: the 1000 mm
    session's cone still biases the joint fit beyond 3 of its sigmas, and the joint
    fit again with that session on the cone (the other at tilt 0) widens the stated
    sigmas to cover the truth."""
    from linecal.linefit import FitSettings, fit_mount

    sessions, intr = [], None
    for seed, distance, span in ((1, 1000.0, 5.0), (2, 2000.0, 0.0)):
        wf = copy.deepcopy(workflow_config)
        wf["simulation"]["catalog"]["16mm"]["distance_mm"] = distance
        sim, _, obs, meta = _session(wf, "16mm", 6, 32, seed, (0.0, 10.0), span)
        sessions.append(({**obs}, {**meta, "mount": {"id": "m1"}, "lens": "16mm"}))
        intr = sim.truth["intrinsics"]
    assert "tilt_deg" in sessions[0][0] and "tilt_deg" not in sessions[1][0]
    block = fit_mount(
        sessions, FitSettings(cross_validation=False, unstated_head="widen")
    ).to_dict()
    assert set(block["unstated_head_px"]) == {"fx", "u0"}
    assert abs(block["fx_px"] - intr["fx_px"]) > 3 * block["fx_sigma_joint_px"]
    assert _covers(block, intr)


def test_a_mount_whose_cone_fails_states_no_sigma(workflow_config, monkeypatch):
    """The partly tilting mount above, the joint fit on a pan_over_tilt head made to
    fail: no bias is measured and the closed-form bound does not hold for a joint fit
    that frees the offset, so the mount states no fx and u0 sigma (its joint fit's own
    kept beside them, which misses the truth by more than 3 of them) and says why."""
    from linecal.errors import LinecalError
    from linecal.linefit import FitSettings, fit_mount
    from linecal.linefit import mount as mount_module

    def cone_fails(*_args, **_kwargs):
        raise LinecalError(None, "the cone's joint fit made to fail", "none")

    sessions, intr = [], None
    for seed, distance, span in ((1, 1000.0, 5.0), (2, 2000.0, 0.0)):
        wf = copy.deepcopy(workflow_config)
        wf["simulation"]["catalog"]["16mm"]["distance_mm"] = distance
        sim, _, obs, meta = _session(wf, "16mm", 6, 32, seed, (0.0, 10.0), span)
        sessions.append((obs, {**meta, "mount": {"id": "m1"}, "lens": "16mm"}))
        intr = sim.truth["intrinsics"]
    monkeypatch.setattr(mount_module, "fit_mount", cone_fails)  # the refit's call only
    settings = FitSettings(cross_validation=False, unstated_head="widen")
    block = fit_mount(sessions, settings).to_dict()
    assert block["fx_sigma_px"] is None and block["u0_sigma_px"] is None
    assert "unstated_head_px" not in block
    assert abs(block["fx_px"] - intr["fx_px"]) > 3 * block["fx_sigma_joint_px"]
    assert any("no fx and u0 sigma stated" in n and "made to fail" in n for n in block["notes"])


def test_the_failure_block_fit_mrcal_writes_carries_the_bound(workflow_config, tmp_path):
    """A small 6 mm session written to disk, session.yaml stating no head and its
    turntable.vnl logging a tilt per stripe (-3, 0, +3 deg), the fit made to give no
    result (min_edge_observations out of reach, the cone's fit too): mrcal.yaml's
    failure block carries the tilts' bound as a value (tau_max 3 deg + the zero's
    allowance), no cone, and calibration.yaml's answer of record is the paper's,
    widened by fx (1 - cos tau_max); the same session without the tilts writes the
    failure block as before, without it."""
    from linecal import safeyaml, session
    from linecal.calibration import SESSION_FILES, write_calibration
    from linecal.errors import LinecalError
    from linecal.headbound import TILT_ZERO_DEG
    from linecal.record import read_calibration
    from linecal.workflow import steps

    cfg = copy.deepcopy(workflow_config["simulation"])
    cfg["board"]["stripes"] = 3
    data, res = tmp_path / "data" / "s01", tmp_path / "res"
    steps.simulate(cfg, "06mm", 1, data)
    files = {n: data / f for n, f in SESSION_FILES.items()}
    meta = safeyaml.load(files["session_yaml"])
    meta["turntable"].pop("head", None)
    s = session.load_session_files(*files.values())
    table = session.read_turntable(files["turntable"])
    tilts = {1: -3.0, 2: 0.0, 3: 3.0}
    table["tilt_deg"] = np.array([tilts[int(k)] for k in table["stripe"]])
    session.write_session(data, meta, s.image, table)
    steps.extract_edges(*files.values(), res / "edges.vnl", res / "observations.vnl.gz")
    steps.solve_paper(files["session_yaml"], res / "edges.vnl", res / "paper.yaml")
    fails = {**workflow_config["mrcal_fit"], "min_edge_observations": 1_000_000}
    args = (files["session_yaml"], res / "observations.vnl.gz")
    steps.fit_mrcal(*args, res / "mrcal.yaml", res / "r.vnl.gz", fails)
    block = safeyaml.load(res / "mrcal.yaml", result=True)["mrcal"]
    assert block["converged"] is False and "unstated_head_cone_px" not in block
    tau = 3.0 + TILT_ZERO_DEG
    assert block["unstated_head_bound"]["tilt_max_deg"] == pytest.approx(tau)
    rec = write_calibration(
        files, res / "paper.yaml", "lab/s01", res / "calibration.yaml", res / "mrcal.yaml"
    )
    paper = safeyaml.load(res / "paper.yaml", result=True)["paper"]
    assert rec["method"] == "paper" and "closed-form bound" in rec["reason"]
    fx_bound = (1 - math.cos(math.radians(tau))) * paper["fx_px"]
    assert rec["fx_sigma_px"] > fx_bound
    doc = yaml.safe_load((res / "calibration.yaml").read_text())  # a broken bound: named
    doc["mrcal"]["unstated_head_bound"]["fx_ratio"] = "x"
    (res / "broken.yaml").write_text(yaml.safe_dump(doc))
    with pytest.raises(LinecalError, match=r"mrcal\.unstated_head_bound\.fx_ratio: 'x'"):
        read_calibration(res / "broken.yaml")
    plain = {k: v for k, v in table.items() if k != "tilt_deg"}
    session.write_session(data, meta, s.image, plain)
    steps.fit_mrcal(*args, res / "plain.yaml", res / "p.vnl.gz", fails)
    plain_block = safeyaml.load(res / "plain.yaml", result=True)["mrcal"]
    assert set(plain_block) == {"lensmodel", "converged", "message", "fix"}
