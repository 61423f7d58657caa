"""The mount rules through Snakemake on a tiny simulated mount (rendered images).

One mount (the catalog's 35mm-mount: boards at 1000 and 2000 mm, the projection
centre 10 mm in front of the pan axis, a hand-measured prior of 3 mm), three
stripes, every second pan step. What the test proves:
- the sessions are grouped by their mount.id and rule mount_fit writes
  results/mounts/<id>/calibration.yaml (the mrcal block, axis_offset_mm with its
  sigmas, the session paths, each session against the mount, provenance) and a
  camera.cameramodel of the joint fit, imagersize (pixels, 1);
- the joint fit recovers fx, u0 and c_z within 4 sigma of the simulator's truth;
- the mounts table has the contract's columns and one row per mount, and the
  mount certificate is built from the calibration.yaml;
- rule handover_mount writes the mount's hand-over files from mount_fit's
  intrinsics_covariance.json (no refit): the table's rays are mrcal's projection
  of the mount's camera.cameramodel to 1e-6 px;
- without a mount in any session there is no mount job; a run of selected sessions
  (config `sessions`) builds a mount whose sessions are all selected, and no other.
"""

import csv
import re
import subprocess
from pathlib import Path

import mrcal
import pytest
import yaml
from conftest import workflow_cmd

MOUNT = "35mm-mount-m01"
TINY = {
    "simulation": {
        "sessions_per_lens": 2,
        "lenses": ["35mm-mount"],
        "board": {"stripes": 3},
        "catalog": {"35mm-mount": {"sweep_stride_steps": 2}},
    },
    "mrcal_fit": {"cross_validation": False},
}
TRUTH = {"fx": 10937.5, "u0": 690.0, "c_z": 10.0}  # config/config.yaml's 35mm-mount


def snakemake(workdir: Path, config: dict, *args: str) -> str:
    (workdir / "tiny.yaml").write_text(yaml.safe_dump(config))
    cmd = workflow_cmd(workdir, *args, overlay="tiny.yaml")
    r = subprocess.run(cmd, capture_output=True, text=True, check=False)
    if r.returncode != 0:
        raise AssertionError(f"snakemake failed:\n{r.stdout[-3000:]}\n{r.stderr[-5000:]}")
    return r.stdout + r.stderr


@pytest.fixture(scope="module")
def mount_run(tmp_path_factory):
    work = tmp_path_factory.mktemp("mount")
    targets = [f"results/mounts/{MOUNT}/certificate.html", "results/tables/mounts.csv"]
    snakemake(work, TINY, *targets)
    return work


def test_mount_fit_writes_the_contract(mount_run):
    folder = mount_run / "results" / "mounts" / MOUNT
    doc = yaml.safe_load((folder / "calibration.yaml").read_text())
    assert doc["mount"]["id"] == MOUNT
    assert doc["sessions"] == ["synthetic/35mm-mount/s01", "synthetic/35mm-mount/s02"]
    m = doc["mrcal"]
    assert m["converged"], m["message"]
    for key in ("lensmodel", "fx_px", "u0_px", "k1", "k2", "fx_sigma_px", "u0_sigma_px", "rms_px"):
        assert key in m, key
    assert len(doc["axis_offset_mm"]) == len(doc["axis_offset_sigma_mm"]) == 2
    for q, value, sigma in (
        ("fx", m["fx_px"], m["fx_sigma_px"]),
        ("u0", m["u0_px"], m["u0_sigma_px"]),
        ("c_z", doc["axis_offset_mm"][1], doc["axis_offset_sigma_mm"][1]),
    ):
        assert abs(value - TRUTH[q]) < 4 * sigma, (q, value, sigma)
    assert [s["session"] for s in m["sessions"]] == doc["sessions"]
    assert all(abs(s["fx_minus_mount_sigmas"]) < 4 for s in m["sessions"])
    assert doc["provenance"]["stage"] == "mount_fit"
    model = mrcal.cameramodel(str(folder / "camera.cameramodel"))
    assert list(model.imagersize()) == [1436, 1]
    assert model.intrinsics()[1][0] == pytest.approx(m["fx_px"])
    assert MOUNT in (folder / "certificate.html").read_text()


def test_mounts_table(mount_run):
    with open(mount_run / "results" / "tables" / "mounts.csv", newline="") as f:
        rows = list(csv.DictReader(f))
    assert list(rows[0]) == [
        "mount", "sessions", "fx_px", "fx_sigma_px", "u0_px", "u0_sigma_px",
        "k1", "k2", "axis_offset_x_mm", "axis_offset_z_mm",
    ]  # fmt: skip
    assert [r["mount"] for r in rows] == [MOUNT]
    assert float(rows[0]["fx_px"]) == pytest.approx(TRUTH["fx"], abs=5)
    assert (mount_run / "results" / "tables" / "mounts.md").is_file()


def test_a_mounts_handover_files_come_from_its_fits_covariance(mount_run):
    import json

    import numpy as np

    folder = mount_run / "results" / "mounts" / MOUNT
    snakemake(mount_run, TINY, f"results/mounts/{MOUNT}/handover/covariance.json")
    doc = json.loads((folder / "handover" / "covariance.json").read_text())
    assert doc["kind"] == "mount" and doc["source"] == "fit", doc["source"]
    table = np.loadtxt(folder / "handover" / "pixel_to_angle.vnl")
    a = np.radians(table[:, 1])
    p = np.stack([np.sin(a), 0 * a, np.cos(a)], 1)
    model = mrcal.cameramodel(str(folder / "camera.cameramodel"))
    np.testing.assert_allclose(mrcal.project(p, *model.intrinsics())[:, 0], table[:, 0], atol=1e-6)
    assert (folder / "handover" / "opencv.yaml.provenance.yaml").is_file()


def test_no_mount_no_mount_job(tmp_path):
    config = {"simulation": {"sessions_per_lens": 1, "lenses": ["06mm"]}}
    out = snakemake(tmp_path, config, "-n", "--quiet", "rules")
    assert "mount_fit" not in out and "mounts_table" not in out and "simulate" in out


def test_selected_sessions_build_their_whole_mounts(tmp_path):
    def jobs(pattern):
        out = snakemake(tmp_path, TINY, "-n", "--quiet", "rules", "--config", f"sessions={pattern}")
        return out

    assert "mount_fit" in jobs("synthetic/35mm-mount/*")
    only_one = jobs("synthetic/35mm-mount/s01")
    assert "mount_fit" not in only_one
    assert re.search(r"^session\s+1$", only_one, re.M), only_one  # its own job still runs
