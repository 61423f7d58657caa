"""docs/mrcal-tools.md's claims that need no gnuplot, on a line camera's model as the
workflow writes it (LENSMODEL_OPENCV4, imagersize (1436, 1), no optimization_inputs):

- mrcal-to-cahvor works (Dimensions 1436 1) and writes where --outdir says;
- mrcal-reproject-points maps pixels between two sessions' models (checked
  against the models' own project/unproject);
- mrcal-show-projection-uncertainty says it cannot compute and exits 0;
- mrcal-convert-lensmodel fails without --sampled, and with --sampled
  --intrinsics-only matches the line to better than 0.001 px;
- mrcal-is-within-valid-intrinsics-region fails: no region is defined.
"""

import subprocess
import sys
from pathlib import Path

import numpy as np
import pytest

mrcal = pytest.importorskip("mrcal")
BIN = Path(sys.executable).parent


def model(path, fx, u0, k1, k2):
    intrinsics = np.array([fx, fx, u0, 0.0, k1, k2, 0.0, 0.0])
    mrcal.cameramodel(intrinsics=("LENSMODEL_OPENCV4", intrinsics), imagersize=(1436, 1)).write(
        str(path)
    )
    return path


def tool(*args, stdin=None):
    cmd = [str(BIN / args[0]), *map(str, args[1:])]
    return subprocess.run(cmd, input=stdin, capture_output=True, text=True, timeout=120)


@pytest.fixture(scope="module")
def models(tmp_path_factory):
    d = tmp_path_factory.mktemp("models")
    return (
        model(d / "a.cameramodel", 4211.05, 988.55, -0.0072, 0.0799),
        model(d / "b.cameramodel", 4211.70, 985.70, -0.0137, 0.1944),
    )


def test_to_cahvor_works_and_writes_where_asked(models, tmp_path):
    r = tool("mrcal-to-cahvor", "--outdir", tmp_path, models[0])
    assert r.returncode == 0, r.stderr
    assert "Dimensions = 1436 1" in (tmp_path / "a.cahvor").read_text()


def test_reproject_points_maps_pixels_between_models(models):
    r = tool("mrcal-reproject-points", *models, stdin="# x y\n100 0\n700 0\n1400 0\n")
    assert r.returncode == 0, r.stderr
    got = np.array(
        [
            [float(v) for v in line.split()]
            for line in r.stdout.splitlines()
            if line and not line.startswith("#")
        ]
    )
    a, b = (mrcal.cameramodel(str(m)) for m in models)
    q = np.array([[100.0, 0.0], [700.0, 0.0], [1400.0, 0.0]])
    expected = mrcal.project(mrcal.unproject(q, *a.intrinsics()), *b.intrinsics())
    assert np.allclose(got[:, 0], expected[:, 0], atol=1e-4)


def test_projection_uncertainty_cannot_be_computed_yet_exits_zero(models, tmp_path):
    r = tool("mrcal-show-projection-uncertainty", "--hardcopy", tmp_path / "u.png", models[0])
    assert r.returncode == 0
    assert "optimization_inputs are unavailable" in r.stderr + r.stdout
    assert not (tmp_path / "u.png").exists()


def test_convert_lensmodel_only_sampled_intrinsics_only(models, tmp_path):
    r = tool("mrcal-convert-lensmodel", "--outdir", tmp_path, "LENSMODEL_OPENCV8", models[0])
    assert r.returncode != 0 and "Pass --sampled" in r.stderr
    r = tool(
        "mrcal-convert-lensmodel",
        "--sampled",
        "--intrinsics-only",
        "--outdir",
        tmp_path,
        "LENSMODEL_OPENCV8",
        models[0],
    )
    assert r.returncode == 0, r.stderr
    a = mrcal.cameramodel(str(models[0]))
    c = mrcal.cameramodel(str(tmp_path / "a-LENSMODEL_OPENCV8.cameramodel"))
    q = np.c_[np.linspace(0, 1435, 30), np.zeros(30)]
    back = mrcal.project(mrcal.unproject(q, *a.intrinsics()), *c.intrinsics())
    assert np.max(np.abs(back[:, 0] - q[:, 0])) < 1e-3


def test_valid_intrinsics_region_is_not_defined(models):
    r = tool(
        "mrcal-is-within-valid-intrinsics-region",
        "--cols-xy",
        "x",
        "y",
        models[0],
        stdin="# x y\n100 0\n",
    )
    assert r.returncode != 0 and "no valid-intrinsics region" in r.stderr
