"""The hand-over (linecal.tools.handover, linecal-export, linecal.load) on one small
synthetic 6 mm session (three stripes) made by the stage functions the rules run:

- angle(u) and pixel(angle) are mrcal's projection of camera.cameramodel (the file
  the workflow wrote, read by mrcal): rays to 1e-9 deg, pixels round-trip to 1e-6 px;
- the true ray of every pixel (the simulator's intrinsics, eq. 15 by
  linecal.lensmodel) is within 4 sigma_angle of angle(u) with the refitted covariance,
  whose fx, u0 sigmas are the stated ones;
- sigma_angle is the spread of the angle under draws from the covariance (Monte Carlo
  through linecal.lensmodel, not mrcal);
- opencv.yaml reads back with cv2.FileStorage and cv2.projectPoints gives mrcal's u to
  1e-6 px; the resampling table maps each pinhole pixel to the calibrated pixel of the
  same ray (mrcal on camera.cameramodel, 1e-6 px);
- fit_mrcal's intrinsics_covariance.json gives the covariance a refit gives (1e-6
  relative), linecal-export takes it without refitting, and load uses it only for
  the fit its calibration.yaml names (another fit's sha256, a fit without a result:
  the diagonal);
- covariance.json is read back by load for the same calibration.yaml only;
- errors name the file: no calibration.yaml, an observation file changed since the fit.
- a mount's joint fit is handed over the same way;
- linecal-drift over a results folder calls a lens whose newest session moved by 10
  sigmas `drifted` (exit 3, its figure written); linecal-diff of identical
  calibrations is 0 px;
- the workflow's functions: the hand-over files from the fit's covariance with their
  provenance, the table's rays mrcal's to 1e-6 px; rule drift's history in the order
  of the captured dates (not the session names), `drifted` where the session dated
  last moved, each session's diff against the one dated first (0 px for a copy).
"""

import copy
import json
import shutil
from dataclasses import replace

import mrcal
import numpy as np
import pytest
import yaml

import linecal
from linecal import LinecalError, lensmodel
from linecal.calibration import SESSION_FILES, write_calibration
from linecal.cli import export
from linecal.tools import handover
from linecal.workflow import steps

PX_TOL = 1e-6  # px: the round-trip tolerance


@pytest.fixture(scope="module")
def staged(tmp_path_factory, workflow_config):
    sim_cfg = copy.deepcopy(workflow_config["simulation"])
    sim_cfg["board"]["stripes"] = 3
    root = tmp_path_factory.mktemp("handover")
    data, res = root / "data" / "lab" / "s01", root / "results" / "sessions" / "lab" / "s01"
    steps.simulate(sim_cfg, "06mm", 1, data)
    files = {n: data / f for n, f in SESSION_FILES.items()}
    steps.extract_edges(*files.values(), res / "edges.vnl", res / "observations.vnl.gz")
    steps.solve_paper(files["session_yaml"], res / "edges.vnl", res / "paper.yaml")
    steps.fit_mrcal(
        files["session_yaml"],
        res / "observations.vnl.gz",
        res / "mrcal.yaml",
        res / "residuals.vnl.gz",
        settings=workflow_config["mrcal_fit"],
        out_covariance=res / handover.FIT_COVARIANCE,
    )
    write_calibration(
        files,
        res / "paper.yaml",
        "lab/s01",
        res / "calibration.yaml",
        res / "mrcal.yaml",
        res / "camera.cameramodel",
    )
    truth = yaml.safe_load((data / "truth.yaml").read_text())["intrinsics"]
    fitted = handover.load(res)  # the fit's intrinsics_covariance.json
    refit = handover.with_refit_covariance(replace(fitted, covariance_source="diagonal"))
    return {"res": res, "truth": truth, "refit": refit, "fitted": fitted, "root": root}


def model_of(res):
    return mrcal.cameramodel(str(res / "camera.cameramodel"))


def test_angle_and_pixel_are_mrcals_projection_of_the_cameramodel(staged):
    cal = linecal.load(staged["res"] / "calibration.yaml")
    m = model_of(staged["res"])
    u = np.linspace(0, cal.pixels - 1, 97)
    v = mrcal.unproject(np.stack([u, 0 * u], 1), *m.intrinsics())
    np.testing.assert_allclose(cal.angle(u), np.degrees(np.arctan2(v[:, 0], v[:, 2])), atol=1e-9)
    a = cal.angle(u)
    np.testing.assert_allclose(cal.pixel(a), u, atol=PX_TOL)
    p = np.stack([np.sin(np.radians(a)), 0 * a, np.cos(np.radians(a))], 1)
    np.testing.assert_allclose(mrcal.project(p, *m.intrinsics())[:, 0], u, atol=PX_TOL)
    assert isinstance(cal.angle(10.0), float) and isinstance(cal.pixel(1.0), float)


def test_the_true_rays_are_within_the_stated_angle_sigma(staged):
    cal, t = staged["refit"], staged["truth"]
    assert cal.covariance_source == "refit"
    sig = np.sqrt(np.diag(cal.covariance))
    np.testing.assert_allclose(sig[:2], cal.sigmas[:2], rtol=1e-5)  # fx, u0 as stated
    assert np.all(np.linalg.eigvalsh(cal.covariance) > 0)
    u = np.linspace(0, cal.pixels - 1, 201)
    true = np.degrees(np.arctan(lensmodel.unproject_u(u, t["fx_px"], t["u0_px"], t["k1"], t["k2"])))
    z = (cal.angle(u) - true) / cal.sigma_angle(u)
    assert np.max(np.abs(z)) < 4.0, f"true ray off by {np.max(np.abs(z)):.2f} sigma"


def test_sigma_angle_is_the_spread_under_the_covariance(staged):
    cal = staged["refit"]
    rng = np.random.default_rng(7)
    draws = rng.multivariate_normal(cal.values, cal.covariance, size=4000)
    u = np.array([5.0, 400.0, 800.0, 1200.0, 1430.0])
    angles = np.array(
        [np.degrees(np.arctan(lensmodel.unproject_u(u, *d))) for d in draws]
    )  # (4000, 5): linecal.lensmodel's eq. 15, not mrcal
    np.testing.assert_allclose(angles.std(axis=0), cal.sigma_angle(u), rtol=0.06)


def test_the_exports_round_trip_through_opencv_and_mrcal(staged, tmp_path):
    import cv2

    cal = staged["refit"]
    paths = handover.write_exports(cal, tmp_path)
    fs = cv2.FileStorage(str(paths["opencv"]), cv2.FILE_STORAGE_READ)
    K, dist = fs.getNode("camera_matrix").mat(), fs.getNode("distortion_coefficients").mat()
    assert int(fs.getNode("image_width").real()) == cal.pixels
    fs.release()
    u = np.linspace(0, cal.pixels - 1, 97)
    x = np.tan(np.radians(cal.angle(u)))
    pts = np.stack([x, 0 * x, 1 + 0 * x], 1).reshape(-1, 1, 3)
    q, _ = cv2.projectPoints(pts, np.zeros(3), np.zeros(3), K, dist)
    np.testing.assert_allclose(q[:, 0, 0], u, atol=PX_TOL)
    np.testing.assert_allclose(q[:, 0, 1], 0.0, atol=PX_TOL)

    table = np.loadtxt(paths["table"])
    np.testing.assert_array_equal(table[:, 0], np.arange(cal.pixels))
    np.testing.assert_allclose(table[:, 1], cal.angle(table[:, 0]), atol=1e-9)
    lut = np.loadtxt(paths["lut"])
    m = model_of(staged["res"])
    pin = np.arctan((lut[:, 0] - cal.u0_px) / cal.fx_px)
    p = np.stack([np.sin(pin), 0 * pin, np.cos(pin)], 1)
    np.testing.assert_allclose(lut[:, 1], mrcal.project(p, *m.intrinsics())[:, 0], atol=PX_TOL)
    assert lut[:, 2].sum() > 0.9 * cal.pixels

    doc = json.loads(paths["covariance"].read_text())
    np.testing.assert_allclose(doc["covariance"], cal.covariance, rtol=1e-12)
    assert doc["names"] == ["fx", "u0", "k1", "k2"] and doc["source"] == "refit"


def test_the_fits_covariance_file_is_the_refits_covariance(staged):
    """fit_mrcal's intrinsics_covariance.json gives load the covariance a refit of the
    fit's inputs gives (linecal-export without the refit)."""
    fitted, refit = staged["fitted"], staged["refit"]
    assert fitted.covariance_source == "fit" and refit.covariance_source == "refit"
    np.testing.assert_allclose(fitted.covariance, refit.covariance, rtol=1e-6, atol=0)
    np.testing.assert_allclose(fitted.covariance_free, refit.covariance_free, rtol=1e-6)
    np.testing.assert_allclose(np.sqrt(np.diag(fitted.covariance))[:2], fitted.sigmas[:2])


def test_linecal_export_takes_the_fits_covariance_without_a_refit(staged, tmp_path, monkeypatch):
    res = tmp_path / "s01"
    shutil.copytree(staged["res"], res)

    def no_refit(cal):
        raise AssertionError("refitted although the fit's covariance file is there")

    monkeypatch.setattr(handover, "with_refit_covariance", no_refit)
    assert export.main([str(res)]) == 0
    doc = json.loads((res / "handover" / "covariance.json").read_text())
    assert doc["source"] == "fit"
    np.testing.assert_allclose(doc["covariance"], staged["refit"].covariance, rtol=1e-6)


def test_the_fits_covariance_file_is_used_for_its_own_fit_only(staged, tmp_path):
    res = tmp_path / "s01"
    shutil.copytree(staged["res"], res)
    path = res / handover.FIT_COVARIANCE
    doc = json.loads(path.read_text())
    path.write_text(json.dumps({**doc, "fit_sha256": "0" * 64}))  # another fit's
    assert handover.load(res).covariance_source == "diagonal"
    path.write_text(json.dumps({**doc, "converged": False}))
    assert handover.load(res).covariance_source == "diagonal"


def test_load_reads_the_exported_covariance_of_the_same_file_only(staged, tmp_path):
    res = tmp_path / "s01"
    shutil.copytree(staged["res"], res)
    (res / handover.FIT_COVARIANCE).unlink()
    assert handover.load(res).covariance_source == "diagonal"
    assert export.main([str(res), "--no-refit"]) == 0
    handover.write_exports(staged["refit"], res / "handover")  # the refitted covariance
    got = handover.load(res)
    assert got.covariance_source == "covariance.json"
    np.testing.assert_allclose(got.covariance, staged["refit"].covariance, rtol=1e-12)
    cal_yaml = res / "calibration.yaml"
    cal_yaml.write_text(cal_yaml.read_text() + "\n# edited\n")
    assert handover.load(res).covariance_source == "diagonal"


def test_errors_name_the_file(staged, tmp_path):
    with pytest.raises(LinecalError, match=r"no calibration\.yaml"):
        handover.load(tmp_path)
    assert export.main([str(tmp_path)]) == 1
    res = tmp_path / "s01"
    shutil.copytree(staged["res"], res)
    fit_yaml = res / "mrcal.yaml"
    doc = yaml.safe_load(fit_yaml.read_text())
    for entry in doc["provenance"]["inputs"]:
        entry["sha256"] = "0" * 64  # as if the observations had changed since the fit
    fit_yaml.write_text(yaml.safe_dump(doc))
    cal = handover.load(res)
    with pytest.raises(LinecalError, match="sha256 differs"):
        handover.with_refit_covariance(cal)


@pytest.fixture(scope="module")
def mount_result(tmp_path_factory, workflow_config):
    """A mount's joint fit written by the workflow's function (two observation-level
    sessions of the catalog's 16mm-mount, three stripes)."""
    from linecal import vnlog
    from linecal.tools import sweeps
    from linecal.workflow import mounts

    sim_cfg = copy.deepcopy(workflow_config["simulation"])
    sim_cfg["board"]["stripes"] = 3
    root = tmp_path_factory.mktemp("mount")
    yamls, observations, names = [], [], []
    for index in (1, 2):
        obs, meta, _ = sweeps.simulated_sweep(sim_cfg, "16mm-mount", index, 0.03)
        d = root / f"s{index:02d}"
        d.mkdir()
        (d / "session.yaml").write_text(yaml.safe_dump(meta))
        table = {k: obs[k] for k in steps.OBS_COLUMNS}
        (d / "observations.vnl.gz").write_bytes(
            vnlog.encode(vnlog.format_table(table), d / "observations.vnl.gz")
        )
        yamls.append(d / "session.yaml")
        observations.append(d / "observations.vnl.gz")
        names.append(f"lab/s{index:02d}")
    out = root / "mounts" / "m01"
    mounts.fit_mount(
        yamls,
        observations,
        out / "calibration.yaml",
        out / "camera.cameramodel",
        names,
        out_covariance=out / handover.FIT_COVARIANCE,
    )
    return out


def test_a_mount_is_handed_over_like_a_session(mount_result, tmp_path):
    cal = handover.load(mount_result)
    assert cal.kind == "mount" and cal.method == "mrcal"
    m = model_of(mount_result)
    u = np.linspace(0, cal.pixels - 1, 41)
    np.testing.assert_allclose(cal.pixel(cal.angle(u)), u, atol=PX_TOL)
    a = np.radians(cal.angle(u))
    p = np.stack([np.sin(a), 0 * a, np.cos(a)], 1)
    np.testing.assert_allclose(mrcal.project(p, *m.intrinsics())[:, 0], u, atol=PX_TOL)
    assert cal.covariance_source == "fit"  # the mount_fit's intrinsics_covariance.json
    full = handover.with_refit_covariance(replace(cal, covariance_source="diagonal"))
    assert full.covariance_source == "refit"
    np.testing.assert_allclose(np.sqrt(np.diag(full.covariance)), cal.sigmas, rtol=1e-6)
    np.testing.assert_allclose(cal.covariance, full.covariance, rtol=1e-6, atol=0)
    assert set(handover.write_exports(full, tmp_path)) == set(handover.FILES)


def test_drift_and_diff_over_a_results_folder(staged, tmp_path, capsys):
    """linecal-drift on three copies of the session (the third's fx moved by 10 stated
    sigmas: `drifted`), linecal-diff between the first two (identical: 0 px)."""
    from linecal.cli import diff, drift

    results = tmp_path / "results"
    for name, shift in (("s01", 0.0), ("s02", 0.0), ("s03", 10.0)):
        res = results / "sessions" / "lab" / name
        shutil.copytree(staged["res"], res)
        doc = yaml.safe_load((res / "calibration.yaml").read_text())
        rec = doc["recommended"]
        rec["fx_px"] += shift * rec["fx_sigma_px"]
        doc["session_path"] = f"lab/{name}"
        (res / "calibration.yaml").write_text(yaml.safe_dump(doc, sort_keys=False))
    figures = tmp_path / "drift"
    assert drift.main([str(results), "--figures", str(figures)]) == drift.DRIFT_STATUS
    out = capsys.readouterr().out
    assert "6mm: drifted (3 sessions)" in out and "fx: the newest session is" in out
    assert (figures / "6mm.png").stat().st_size > 0
    a, b = (results / "sessions" / "lab" / n for n in ("s01", "s02"))
    table = tmp_path / "diff.vnl"
    assert diff.main([str(a), str(b), "--no-refit", "--out", str(table)]) == 0
    np.testing.assert_allclose(np.loadtxt(table)[:, 1], 0.0, atol=PX_TOL)


def test_the_workflows_exports_need_no_refit_and_round_trip(staged, tmp_path):
    """Rule handover's function: the four files from the fit's covariance
    (no refit), each with its provenance; the table's angles are mrcal's rays of
    camera.cameramodel to 1e-6 px; load then reads the exported covariance."""
    from linecal import provenance

    res = tmp_path / "s01"
    shutil.copytree(staged["res"], res)
    outputs = handover.export_paths(res)
    entry = {
        "calibration": str(res / "calibration.yaml"),
        "intrinsics_covariance": str(res / handover.FIT_COVARIANCE),
        "outputs": {k: str(p) for k, p in outputs.items()},
    }
    handover.write_workflow_exports([entry])
    for path in outputs.values():
        found = provenance.inspect(path)
        assert found.ok and found.block["stage"] == "handover", path
    doc = json.loads(outputs["covariance"].read_text())
    assert doc["source"] == "fit"
    np.testing.assert_allclose(doc["covariance"], staged["refit"].covariance, rtol=1e-6)
    table = np.loadtxt(outputs["table"])
    a = np.radians(table[:, 1])
    p = np.stack([np.sin(a), 0 * a, np.cos(a)], 1)
    u = mrcal.project(p, *model_of(res).intrinsics())[:, 0]
    np.testing.assert_allclose(u, table[:, 0], atol=PX_TOL)
    assert handover.load(res).covariance_source == "covariance.json"
    bad = {**entry, "outputs": {**entry["outputs"], "lut": str(tmp_path / "elsewhere.vnl")}}
    with pytest.raises(LinecalError, match="FILES in one folder"):
        handover.write_workflow_exports([bad])


def test_the_drift_rule_orders_by_captured_and_diffs_against_the_first(staged, tmp_path):
    """Rule drift's function on three copies of the session: s01 (fx moved by 10 stated
    sigmas) captured last, s02 first, s03 between: the history runs s02, s03, s01 and is
    `drifted`; s03 against s02 (identical) differs by 0 px, s01 by many sigmas."""
    from linecal import provenance
    from linecal.tools import verify

    cals, yamls = [], []
    dates = {"s01": "2026-03-02", "s02": "2026-01-05", "s03": "2026-02-02"}
    for name, date in dates.items():
        res = tmp_path / "results" / name
        shutil.copytree(staged["res"], res)
        doc = yaml.safe_load((res / "calibration.yaml").read_text())
        if name == "s01":
            doc["recommended"]["fx_px"] += 10 * doc["recommended"]["fx_sigma_px"]
        doc["session_path"] = f"lab/{name}"
        (res / "calibration.yaml").write_text(yaml.safe_dump(doc, sort_keys=False))
        meta = yaml.safe_load((staged["root"] / "data/lab/s01/session.yaml").read_text())
        meta["captured"] = date
        (tmp_path / f"{name}.yaml").write_text(yaml.safe_dump(meta))
        cals.append(res / "calibration.yaml")
        yamls.append(tmp_path / f"{name}.yaml")
    outputs = {k: tmp_path / "drift" / n for k, n in verify.DRIFT_FILES.items()}
    h = verify.write_lens_drift(cals, yamls, outputs)
    assert h.sessions == ("lab/s02", "lab/s03", "lab/s01") and h.verdict == "drifted"
    doc = json.loads(outputs["summary"].read_text())
    assert doc["verdict"] == "drifted" and doc["reference"] == "lab/s02"
    diffs = {d["session"]: d for d in doc["diffs"]}
    assert diffs["lab/s03"]["max_abs_diff_px"] < PX_TOL
    assert diffs["lab/s01"]["max_sigmas"] > 2.0  # the moved fx, beyond k = 2
    assert diffs["lab/s01"]["covariances"] == ["fit", "diagonal"]  # s01 fx moved: not its fit
    assert diffs["lab/s03"]["covariances"] == ["fit", "fit"]
    for path in outputs.values():
        assert provenance.inspect(path).ok, path


def test_a_held_coefficient_is_handed_over_with_no_sigma(staged, tmp_path):
    """A coefficient the fit held (its sigma null in calibration.yaml, as the observability
    step writes for k2 at 35 mm) is handed over at its value with sigma 0, not refused."""
    res = tmp_path / "s01"
    shutil.copytree(staged["res"], res)
    path = res / "calibration.yaml"
    doc = yaml.safe_load(path.read_text())
    doc["recommended"]["k2_sigma"] = None
    path.write_text(yaml.safe_dump(doc, sort_keys=False))
    cal = handover.load(res)
    assert cal.sigmas[cal.names.index("k2")] == 0.0
    assert cal.sigmas[cal.names.index("k1")] == staged["fitted"].sigmas[2] > 0
    assert np.isfinite(cal.sigma_angle(np.array([0.0, 717.5]))).all()


def test_a_label_whose_every_session_failed_gets_failure_results(staged, tmp_path):
    """Rule drift runs every label in one job: a label whose every session failed (its
    calibration.yaml a failure result) gets drift.json as a failure result and figures
    that say why, each with its provenance, instead of stopping the other labels; the
    report's drift table leaves it out."""
    from linecal import provenance, report
    from linecal.failresult import Failure
    from linecal.tools import verify
    from linecal.workflow import failure

    cal = tmp_path / "results" / "s01" / "calibration.yaml"
    cal.parent.mkdir(parents=True)
    bad = Failure("extract_edges", "data/lab/s01/captures.png", "width is 1 px", "re-export")
    failure.form(cal)(cal, bad, provenance.record("calibration", {}), "lab/s01")
    meta = staged["root"] / "data/lab/s01/session.yaml"
    outputs = {k: tmp_path / "drift" / "6mm" / n for k, n in verify.DRIFT_FILES.items()}
    assert verify.write_lens_drift([cal], [meta], outputs) is None
    got = failure.read(outputs["summary"])
    assert got is not None and got.stage == "drift" and "every session" in got.problem
    for key in ("history", "diff"):
        assert outputs[key].read_bytes()[:8] == b"\x89PNG\r\n\x1a\n"
    for path in outputs.values():
        assert provenance.inspect(path).ok, path
    assert report.drift_summaries(tmp_path) == []
