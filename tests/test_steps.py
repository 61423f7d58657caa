"""The per-session stages as functions of files (linecal.workflow.steps, linecal.calibration).

On one small synthetic 6 mm session (three stripes), the functions the rules
run, in order:
- simulate writes the session's four files, byte-identical on a rerun;
- extract_edges, solve_paper, fit_mrcal (from the nominal focal length: it
  does not read paper.yaml) and write_calibration write their results; the
  generalised fit recovers the generating fx and u0 within 4 of its sigmas and
  is the recommended result, the paper's method agreeing;
- camera.cameramodel (the recommended result) reads back in mrcal (imagersize
  (N, 1), LENSMODEL_OPENCV4, the fit's intrinsics to the 10 digits written,
  rt_cam_ref zero, projecting the fit's points to the fit's u), with its
  provenance in a sidecar; residuals.vnl.gz holds u - the fit's u per observation;
- each method may fail alone: a paper solve without a result (too few edges)
  and a fit without one are written as `converged: false` with their message,
  the other method is recommended and the failure flagged; when neither gives
  a result the calibration stage raises one error naming both, writing nothing;
- the flat-field correction is applied before the edges: captures with a 2 %
  per-pixel gain pattern and its flat give the edges of the captures without
  it (to 1e-4 px), uncorrected they are 0.04 px off; flat.png and the
  correction's summary are in the provenance;
- the paper's solver is weighted by theta_sigma_deg when edges.vnl has it,
  with the tracks' position noise (measured against a known noise) and the
  reference pan's error per stripe;
- read_calibration gives back what the stages wrote (the mount id too), and
  names the file and the field of a broken calibration.yaml;
- a bad setting is a LinecalError naming its config block, and nothing is written.
"""

import copy
import math
import shutil

import mrcal
import numpy as np
import pytest
import yaml

from linecal import LinecalError, provenance, session, vnlog
from linecal.calibration import SESSION_FILES, write_calibration
from linecal.record import read_calibration
from linecal.workflow import steps


@pytest.fixture(scope="module")
def staged(tmp_path_factory, workflow_config):
    sim_cfg = copy.deepcopy(workflow_config["simulation"])
    sim_cfg["board"]["stripes"] = 3
    root = tmp_path_factory.mktemp("steps")
    data, res = root / "data" / "lab" / "s01", root / "results" / "lab" / "s01"
    steps.simulate(sim_cfg, "06mm", 1, data)
    files = {n: data / f for n, f in SESSION_FILES.items()}
    steps.extract_edges(*files.values(), res / "edges.vnl", res / "observations.vnl.gz")
    steps.solve_paper(
        files["session_yaml"],
        res / "edges.vnl",
        res / "paper.yaml",
        observations_vnl=res / "observations.vnl.gz",
    )
    fit = steps.fit_mrcal(
        files["session_yaml"],
        res / "observations.vnl.gz",
        res / "mrcal.yaml",
        res / "residuals.vnl.gz",
        settings=workflow_config["mrcal_fit"],
    )
    calibrate(files, res, res / "paper.yaml", res / "mrcal.yaml")
    truth = yaml.safe_load((data / "truth.yaml").read_text())["intrinsics"]
    return {"sim": sim_cfg, "data": data, "res": res, "files": files, "fit": fit, "truth": truth}


def calibrate(files, out, paper_yaml, mrcal_yaml):
    """write_calibration into `out` (calibration.yaml, camera.cameramodel); the block."""
    model = out / "camera.cameramodel"
    return write_calibration(
        files, paper_yaml, "lab/s01", out / "calibration.yaml", mrcal_yaml, model
    )


def test_simulate_is_deterministic(staged, tmp_path):
    again = tmp_path / "s01"
    steps.simulate(staged["sim"], "06mm", 1, again)
    for name in (*SESSION_FILES.values(), "truth.yaml"):
        assert (again / name).read_bytes() == (staged["data"] / name).read_bytes(), name


def test_the_fit_recovers_the_truth(staged):
    block = yaml.safe_load((staged["res"] / "mrcal.yaml").read_text())["mrcal"]
    for key in ("fx_px", "u0_px"):
        err = block[key] - staged["truth"][key]
        sigma = block[key.replace("_px", "_sigma_px")]
        assert abs(err) < 4 * sigma, (key, err, sigma)


def test_cameramodel_round_trips(staged):
    res, f = staged["res"], staged["fit"]
    text = (res / "camera.cameramodel").read_text()
    assert "calibration of lab/s01: mrcal: the generalised fit converged" in text
    assert provenance.inspect(res / "camera.cameramodel").ok  # its sidecar
    model = mrcal.cameramodel(str(res / "camera.cameramodel"))
    assert tuple(model.imagersize()) == (1436, 1)
    lensmodel_name, intrinsics = model.intrinsics()
    assert lensmodel_name == "LENSMODEL_OPENCV4"
    assert np.allclose(intrinsics, f.intrinsics, rtol=1e-9, atol=1e-10)  # 10 digits in the file
    assert np.allclose(model.rt_cam_ref(), 0)
    q = mrcal.project(f.p_cam, *model.intrinsics())
    assert np.abs(q[:, 0] - f.u_fit_px).max() < 1e-6
    columns, _, _ = vnlog.read(res / "residuals.vnl.gz")
    assert columns == ["row", "stripe", "edge", "pan_deg", "u_px", "residual_px", "rejected"]
    table = vnlog.read_numeric(res / "residuals.vnl.gz", columns)
    assert np.allclose(table["residual_px"], table["u_px"] - f.u_fit_px, atol=1e-5)  # %.5f
    assert int(table["rejected"].sum()) == f.to_dict()["n_rejected"]


def test_read_calibration_gives_back_what_was_written(staged):
    cal = read_calibration(staged["res"] / "calibration.yaml")
    paper = yaml.safe_load((staged["res"] / "paper.yaml").read_text())["paper"]
    assert (cal.session_path, cal.lens, cal.session) == ("lab/s01", "6mm", "s01")
    assert (cal.pixels, cal.pixel_pitch_um) == (1436, 3.2)
    assert cal.paper["fx_px"] == paper["fx_px"] and cal.converged
    assert cal.intrinsics_history == paper["history"]["intrinsics"]
    assert cal.joint_history == paper["history"]["joint"]
    assert cal.mrcal["fx_px"] == staged["fit"].fx_px
    assert cal.applicability["ok"] is True
    rec = cal.recommended
    assert rec["method"] == "mrcal" and rec["flags"] == [], rec
    assert "paper's method agrees" in rec["reason"]
    for key in ("fx_px", "fx_sigma_px", "u0_px", "u0_sigma_px", "k1", "k2", "k1_sigma"):
        assert rec[key] == cal.mrcal[key], key
    assert cal.mount is None and "mount" not in yaml.safe_load(
        (staged["res"] / "calibration.yaml").read_text()
    )


@pytest.mark.parametrize(
    ("change", "match"),
    [
        (lambda d: d.pop("sensor"), "no sensor"),
        (lambda d: d["paper"].update(u0_px=float("nan")), "paper.u0_px: nan is not a finite"),
        (lambda d: d["paper"]["history"].update(intrinsics=[]), "not a non-empty list"),
        (lambda d: d["mrcal"].pop("fx_sigma_px"), "no mrcal.fx_sigma_px"),
        (lambda d: d["paper"].update(converged=False, fx_px="x"), "paper.fx_px: 'x' is not a"),
    ],
)
def test_a_broken_calibration_names_the_file_and_the_field(staged, tmp_path, change, match):
    doc = yaml.safe_load((staged["res"] / "calibration.yaml").read_text())
    change(doc)
    path = tmp_path / "calibration.yaml"
    path.write_text(yaml.safe_dump(doc))
    with pytest.raises(LinecalError, match=match) as e:
        read_calibration(path)
    assert e.value.path == str(path)


def test_bad_settings_write_nothing(staged, tmp_path):
    files = staged["files"]
    res = staged["res"]
    with pytest.raises(LinecalError, match="paper_solver"):
        steps.solve_paper(files["session_yaml"], res / "edges.vnl", tmp_path / "p.yaml", {"tol": 1})
    with pytest.raises(LinecalError, match="mrcal_fit"):
        obs = res / "observations.vnl.gz"
        steps.fit_mrcal(
            files["session_yaml"], obs, tmp_path / "m.yaml", tmp_path / "r.gz", {"x": 1}
        )
    with pytest.raises(LinecalError, match="bad edges settings"):
        steps.extract_edges(*files.values(), tmp_path / "e.vnl", tmp_path / "o.vnl.gz", {"x": 1})
    assert list(tmp_path.iterdir()) == []


# ------------------------------------------------------ either method may fail


@pytest.fixture(scope="module")
def failed_methods(staged, tmp_path_factory, workflow_config):
    """paper.yaml of a solve with too few edges, mrcal.yaml of a fit with no usable edge."""
    out, res, files = tmp_path_factory.mktemp("failed"), staged["res"], staged["files"]
    solver = {**workflow_config["paper_solver"], "min_edges": 10_000}
    steps.solve_paper(files["session_yaml"], res / "edges.vnl", out / "paper.yaml", solver)
    fit = {**workflow_config["mrcal_fit"], "min_edge_observations": 1_000_000}
    steps.fit_mrcal(
        files["session_yaml"],
        res / "observations.vnl.gz",
        out / "mrcal.yaml",
        out / "res.vnl.gz",
        fit,
    )
    return out


def test_a_paper_solve_without_a_result_is_written(failed_methods):
    doc = yaml.safe_load((failed_methods / "paper.yaml").read_text())
    p, appl = doc["paper"], doc["applicability"]
    assert p["converged"] is False and "min_edges" in p["message"]
    assert math.isnan(p["fx_px"]) and p["history"]["joint"] == []
    # Section 3.3 from the nominal focal length (6 mm / 3.2 um): still in range
    assert appl["fx_from"] == "nominal focal length" and appl["ok"] is True


def test_a_fit_without_a_result_is_written(failed_methods):
    m = yaml.safe_load((failed_methods / "mrcal.yaml").read_text())["mrcal"]
    assert m["converged"] is False and m["message"] and m["fix"]
    # named as bad input (fit.enough_observations), not a ZeroDivisionError of stage A
    assert "min_edge_observations" in m["message"] and "min_edge_observations" in m["fix"]
    assert m["lensmodel"] == "LENSMODEL_OPENCV4"
    columns, rows, _ = vnlog.read(failed_methods / "res.vnl.gz")
    assert columns[-2:] == ["residual_px", "rejected"] and rows == []
    assert provenance.inspect(failed_methods / "res.vnl.gz").ok


def test_the_method_that_gave_a_result_is_recommended(staged, failed_methods, tmp_path):
    res, files, truth = staged["res"], staged["files"], staged["truth"]
    rec = calibrate(files, tmp_path, failed_methods / "paper.yaml", res / "mrcal.yaml")
    assert rec["method"] == "mrcal"
    assert [f[:36] for f in rec["flags"]] == ["the paper's method gave no result: o"]
    cal = read_calibration(tmp_path / "calibration.yaml")
    assert not cal.converged and cal.intrinsics_history == [] and math.isnan(cal.paper["u0_px"])
    rec = calibrate(files, tmp_path, res / "paper.yaml", failed_methods / "mrcal.yaml")
    assert rec["method"] == "paper" and rec["flags"][0].startswith("the generalised fit gave no")
    assert "converged within Section 3.3's range" in rec["reason"]
    cal = read_calibration(tmp_path / "calibration.yaml")
    assert cal.mrcal is None and cal.mrcal_message and cal.converged
    for key in ("fx_px", "u0_px"):  # the paper's least squares on 3 stripes: within 4 sigma
        assert abs(rec[key] - truth[key]) < 4 * rec[key.replace("_px", "_sigma_px")], key
    model = mrcal.cameramodel(str(tmp_path / "camera.cameramodel"))
    p = cal.paper
    want = [p["fx_px"], p["fx_px"], p["u0_px"], 0.0, p["k1"], p["k2"], 0.0, 0.0]
    assert np.allclose(model.intrinsics()[1], want, rtol=1e-9, atol=1e-12)
    assert "calibration of lab/s01: paper:" in (tmp_path / "camera.cameramodel").read_text()


def test_neither_method_is_one_error_and_writes_nothing(staged, failed_methods, tmp_path):
    out = tmp_path / "out"
    with pytest.raises(LinecalError) as e:
        calibrate(
            staged["files"], out, failed_methods / "paper.yaml", failed_methods / "mrcal.yaml"
        )
    assert e.value.path == str(staged["data"])  # the session's folder
    assert "neither method" in e.value.problem and "min_edges" in e.value.problem
    assert "the generalised fit:" in e.value.problem and e.value.fix
    assert not out.exists()


def test_calibration_names_the_mount(staged, tmp_path):
    data = tmp_path / "s01"
    shutil.copytree(staged["data"], data)
    meta = yaml.safe_load((data / "session.yaml").read_text())
    (data / "session.yaml").write_text(yaml.safe_dump({**meta, "mount": {"id": "rig-a"}}))
    files = {n: data / f for n, f in SESSION_FILES.items()}
    calibrate(files, tmp_path, staged["res"] / "paper.yaml", staged["res"] / "mrcal.yaml")
    doc = yaml.safe_load((tmp_path / "calibration.yaml").read_text())
    assert doc["mount"] == {"id": "rig-a"}
    assert list(doc)[7:9] == ["recommended", "mount"]  # the answer right after the identity
    assert read_calibration(tmp_path / "calibration.yaml").mount == "rig-a"


# --------------------------------------------------------------- flat field


def test_the_flat_field_is_corrected_before_the_edges(staged, tmp_path):
    """Captures times a 2 % per-pixel gain pattern, with that pattern as flat.png, give
    the edges of the original captures; without the flat they are shifted."""
    src = staged["data"]
    meta = session.read_session_meta(src / "session.yaml")
    image = session.read_captures(src / "captures.png", 1436)
    turntable = session.read_turntable(src / "turntable.vnl", captures=image.shape[0])
    gain = 1 + 0.02 * np.random.default_rng(7).standard_normal(1436)
    gained = np.clip(np.rint(image * 257.0 * gain), 0, 65535).astype(np.uint16)  # 16-bit
    flat = np.tile(np.rint(0.7 * 65535 * gain).astype(np.uint16), (16, 1))
    columns = ("u_ref_px", "theta_deg")
    original = vnlog.read_numeric(staged["res"] / "edges.vnl", columns)
    rms = {}
    for name, with_flat in (("corrected", flat), ("raw", None)):
        d = tmp_path / name
        session.write_session(d, meta, gained, turntable, None, flat=with_flat)
        steps.extract_edges(
            d / "session.yaml", d / "captures.png", d / "turntable.vnl", d / "e.vnl", d / "o.vnl.gz"
        )
        got = vnlog.read_numeric(d / "e.vnl", columns)
        rms[name] = float(np.sqrt(np.nanmean((got["u_ref_px"] - original["u_ref_px"]) ** 2)))
    assert rms["corrected"] < 1e-4 < 0.02 < rms["raw"], rms  # measured 2e-5 and 0.042 px
    block = provenance.inspect(tmp_path / "corrected" / "e.vnl").block
    assert "flat" in {i["name"] for i in block["inputs"]}
    assert block["flat_field"]["files"] == ["flat.png"] and block["flat_field"]["dark_rows"] == 0
    assert "flat_field" not in provenance.inspect(tmp_path / "raw" / "e.vnl").block


# ----------------------------------------------------------- paper weights


def test_position_noise_of_known_tracks():
    """Tracks of a smooth motion (quadratic in the capture) plus N(0, 0.03 px), with gaps."""
    rng = np.random.default_rng(3)
    rows, stripes, edges, u = [], [], [], []
    for e in range(40):
        r = np.arange(200)
        r = r[(r % 37) != 5]  # a capture missed now and then
        rows.append(r)
        edges.append(np.full(r.size, e))
        stripes.append(np.full(r.size, 1 + e % 3))
        u.append(100 + 7.1 * e + 2.3 * r + 1e-3 * r**2 + rng.normal(0, 0.03, r.size))
    obs = {
        "row": np.concatenate(rows),
        "stripe": np.concatenate(stripes),
        "edge": np.concatenate(edges),
        "u_px": np.concatenate(u),
    }
    assert steps.position_noise_px(obs) == pytest.approx(0.03, rel=0.06)
    one = {k: v[:3] for k, v in obs.items()}
    assert math.isnan(steps.position_noise_px(one))  # no four consecutive captures


def test_the_paper_is_weighted_when_the_edges_have_theta_sigma(staged, tmp_path):
    res, files, truth = staged["res"], staged["files"], staged["truth"]
    edges_vnl = res / "edges.vnl"
    assert "theta_sigma_deg" in edges_vnl.read_text().split("\n# ", 1)[1].splitlines()[0]
    obs = res / "observations.vnl.gz"
    steps.solve_paper(files["session_yaml"], edges_vnl, tmp_path / "p.yaml", observations_vnl=obs)
    doc = yaml.safe_load((tmp_path / "p.yaml").read_text())
    p = doc["paper"]
    steps.solve_paper(files["session_yaml"], edges_vnl, tmp_path / "u.yaml")  # no observations
    assert (
        "unweighted (no observations"
        in yaml.safe_load((tmp_path / "u.yaml").read_text())["paper"]["weights"]
    )
    assert p["weighted"] is True and p["converged"] is True
    assert "reference pan error 0.0003 deg" in p["weights"] and "u_sigma_px 0.0" in p["weights"]
    assert "observations" in {i["name"] for i in doc["provenance"]["inputs"]}
    for key in ("fx_px", "u0_px"):
        assert abs(p[key] - truth[key]) < 4 * p[key.replace("_px", "_sigma_px")], key


def test_a_paper_result_that_folds_the_line_over_is_no_result():
    """k1, k2 that make eq. 15 non-monotonic on the sensor (a defocused, dim session's
    least squares) give no pixel-to-ray map: converged false with the reason, where
    the cross-check once raised "not monotonic" and lost the session's calibration."""
    from linecal.workflow.steps import _monotonic_over_sensor

    good = {"converged": True, "fx_px": 2107.8, "u0_px": 838.6, "k1": -0.1004, "k2": 0.5905}
    assert _monotonic_over_sensor(good, 1436) == good
    folded = _monotonic_over_sensor(good | {"k1": -3.0, "k2": 0.0}, 1436)
    assert folded["converged"] is False and "fold the line over" in folded["message"]


def test_fit_mrcal_declares_the_turntable_it_reads_for_a_tilting_head(staged, tmp_path):
    """A pan_over_tilt session (the staged one, its head stated and a zero tilt_deg
    logged): fit_mrcal reads turntable.vnl, and its provenance lists it, so that the
    audit finds mrcal.yaml stale once turntable.vnl changes; a revision-2 session's
    provenance does not list it (its results unchanged by the declaration)."""
    from linecal import audit, safeyaml

    revision2 = safeyaml.load(staged["res"] / "mrcal.yaml", result=True)["provenance"]
    assert "turntable" not in {i["name"] for i in revision2["inputs"]}
    s = session.load_session_files(*staged["files"].values())
    meta = yaml.safe_load(staged["files"]["session_yaml"].read_text())
    meta["turntable"]["head"] = "pan_over_tilt"
    table = session.read_turntable(staged["files"]["turntable"])
    table["tilt_deg"] = np.zeros(len(table["row"]))
    data, res = tmp_path / "data" / "lab" / "s01", tmp_path / "results" / "lab" / "s01"
    session.write_session(data, meta, s.image, table)
    res.mkdir(parents=True)
    shutil.copy(staged["res"] / "observations.vnl.gz", res / "observations.vnl.gz")
    steps.fit_mrcal(
        data / "session.yaml",
        res / "observations.vnl.gz",
        res / "mrcal.yaml",
        res / "residuals.vnl.gz",
        turntable_vnl=data / "turntable.vnl",
    )
    doc = safeyaml.load(res / "mrcal.yaml", result=True)
    assert doc["mrcal"]["head"]["kind"] == "pan_over_tilt"
    listed = {i["name"]: i["path"] for i in doc["provenance"]["inputs"]}
    assert listed["turntable"] == (data / "turntable.vnl").as_posix()
    assert audit.CurrentCheck(tmp_path / "results").why(res / "mrcal.yaml") == ""
    text = (data / "turntable.vnl").read_text()
    (data / "turntable.vnl").write_text(text + "# edited after the fit\n")
    assert "turntable.vnl" in audit.CurrentCheck(tmp_path / "results").why(res / "mrcal.yaml")
