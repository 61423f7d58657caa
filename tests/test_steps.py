"""The per-session stages as functions of files (linecal.workflow.steps, linecal.calibration).

On one small synthetic 6 mm session (three stripes), the functions the rules
run, in order:
- simulate writes the session's four files, byte-identical on a rerun;
- extract_edges, solve_paper, fit_mrcal and write_calibration write their
  results; the generalised fit recovers the generating fx and u0 within 4 of
  its sigmas;
- fit_mrcal's camera.cameramodel reads back in mrcal (imagersize (N, 1),
  LENSMODEL_OPENCV4, the fit's intrinsics to the 10 digits written, rt_cam_ref
  zero, projecting the fit's points to the fit's u), with its provenance in a
  sidecar; residuals.vnl.gz holds u - the fit's u per observation;
- read_calibration gives back what the stages wrote, and names the file and
  the field of a broken calibration.yaml;
- a bad setting is a LinecalError naming its config block, and nothing is written.
"""

import copy

import mrcal
import numpy as np
import pytest
import yaml

from linecal import LinecalError, provenance, vnlog
from linecal.calibration import SESSION_FILES, read_calibration, write_calibration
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
    steps.solve_paper(files["session_yaml"], res / "edges.vnl", res / "paper.yaml")
    fit = steps.fit_mrcal(
        files["session_yaml"],
        res / "observations.vnl.gz",
        res / "mrcal.yaml",
        res / "camera.cameramodel",
        res / "residuals.vnl.gz",
        paper_yaml=res / "paper.yaml",
        settings=workflow_config["mrcal_fit"],
    )
    write_calibration(
        files, res / "paper.yaml", "lab/s01", res / "calibration.yaml", res / "mrcal.yaml"
    )
    truth = yaml.safe_load((data / "truth.yaml").read_text())["intrinsics"]
    return {"sim": sim_cfg, "data": data, "res": res, "files": files, "fit": fit, "truth": truth}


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
    assert "session 6mm/s01" in text and "observations.vnl.gz" in text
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


@pytest.mark.parametrize(
    ("change", "match"),
    [
        (lambda d: d.pop("sensor"), "no sensor"),
        (lambda d: d["paper"].update(u0_px=float("nan")), "paper.u0_px: nan is not a finite"),
        (lambda d: d["paper"]["history"].update(intrinsics=[]), "not a non-empty list"),
        (lambda d: d["mrcal"].pop("fx_sigma_px"), "no mrcal.fx_sigma_px"),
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
    with pytest.raises(LinecalError, match="paper_solver"):
        steps.solve_paper(
            files["session_yaml"], staged["res"] / "edges.vnl", tmp_path / "p.yaml", {"tol": 1}
        )
    with pytest.raises(LinecalError, match="bad edges settings"):
        steps.extract_edges(*files.values(), tmp_path / "e.vnl", tmp_path / "o.vnl.gz", {"x": 1})
    assert list(tmp_path.iterdir()) == []
