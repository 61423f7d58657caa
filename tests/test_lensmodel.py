"""The lens-model descriptor (`lensmodel.describe`) against mrcal itself and the schema.

- every supported model's coefficient names and indices are mrcal's: setting one
  coefficient in mrcal's intrinsics vector moves mrcal's projection of a ray on the
  sensor row as OpenCV's formula says that coefficient does (the rational radial
  model, y = 0), and nothing else;
- the config schema's enum of mrcal_fit.lensmodel is the descriptor's list;
- every coefficient a line fit frees is either never held or ranked in HOLD_PRIORITY;
- an OPENCV8 fit's block lists k1..k6 with their sigmas, and its gradient takes each
  from its place in mrcal's vector.
"""

import mrcal
import numpy as np
import pytest
import yaml

from linecal import config, lensmodel
from linecal.linefit import LENSMODELS, FitSettings

X = np.linspace(-0.4, 0.4, 9)  # normalised coordinates x = Xc / Zc on the sensor row


def opencv_u(x, fx, cx, c: dict) -> np.ndarray:
    """OpenCV's projection of (x, 0, 1): the rational radial model, y = 0 (p2 adds 3 p2 x^2)."""
    r2 = x * x
    num = 1 + c.get("k1", 0) * r2 + c.get("k2", 0) * r2**2 + c.get("k3", 0) * r2**3
    den = 1 + c.get("k4", 0) * r2 + c.get("k5", 0) * r2**2 + c.get("k6", 0) * r2**3
    return fx * (x * num / den + 3 * c.get("p2", 0) * r2) + cx


@pytest.mark.parametrize("name", [*lensmodel.SUPPORTED, "LENSMODEL_OPENCV5"])
def test_each_coefficient_is_where_mrcal_reads_it(name):
    m = lensmodel.describe(name)
    assert m.n_intrinsics == mrcal.lensmodel_num_params(name)
    p = np.stack([X, np.zeros_like(X), np.ones_like(X)], axis=1)
    for coefficient in m.coefficients[4:]:
        if coefficient in ("p1", "cy"):
            continue  # moves v or nothing on the row
        intr = np.zeros(m.n_intrinsics)
        intr[m.index("fx")] = intr[m.index("fy")] = 1000.0
        intr[m.index("u0")] = 700.0
        intr[m.index(coefficient)] = 0.05
        u = mrcal.project(p, name, intr)[:, 0]
        np.testing.assert_allclose(u, opencv_u(X, 1000.0, 700.0, {coefficient: 0.05}), atol=1e-9)


def test_a_line_fit_frees_fx_u0_and_the_radial_terms():
    m = lensmodel.describe("LENSMODEL_OPENCV8")
    assert m.fitted == ("fx", "u0", "k1", "k2", "k3", "k4", "k5", "k6")
    assert lensmodel.describe("LENSMODEL_OPENCV4").distortion == lensmodel.EQ15_DISTORTION
    idx = {"k1": 4, "k2": 5, "k3": 8, "k4": 9, "k5": 10, "k6": 11}  # mrcal-lensmodels
    assert LENSMODELS["LENSMODEL_OPENCV8"] == (12, idx)


def test_the_schema_enum_is_the_supported_list():
    schema = yaml.safe_load(config.schema_path("config").read_text())
    prop = schema["properties"]["mrcal_fit"]["properties"]["lensmodel"]
    assert tuple(prop["enum"]) == lensmodel.SUPPORTED
    assert prop["default"] == lensmodel.DEFAULT == FitSettings().lensmodel


def test_every_freed_coefficient_has_a_hold_rank():
    for name in lensmodel.SUPPORTED:
        for c in lensmodel.describe(name).fitted:
            assert c in lensmodel.NEVER_HELD or c in lensmodel.HOLD_PRIORITY, (name, c)


def test_unknown_or_undescribed_models_are_refused():
    with pytest.raises(ValueError, match="not an mrcal lens model"):
        lensmodel.describe("LENSMODEL_NOSUCH")
    with pytest.raises(ValueError, match="OPENCVn models only"):
        lensmodel.describe("LENSMODEL_PINHOLE")
    with pytest.raises(ValueError, match="LENSMODEL_OPENCV4, LENSMODEL_OPENCV8"):
        FitSettings.from_mapping({"lensmodel": "LENSMODEL_OPENCV5"})


def test_an_opencv8_result_block_and_gradient_carry_every_freed_coefficient():
    from linecal.linefit.result import intrinsics_block, intrinsics_gradient

    names = ("fx", "u0", "k1", "k2", "k3", "k4", "k5", "k6")
    values = {n: float(i + 1) for i, n in enumerate(names)}
    sigmas = {n: 0.1 * (i + 1) for i, n in enumerate(names)}
    block = intrinsics_block("LENSMODEL_OPENCV8", [0.0] * 12, values, sigmas)
    ks = [f"k{i}" for i in range(1, 7)]
    assert list(block)[4:] == [*ks, "fx_sigma_px", "u0_sigma_px", *(f"{k}_sigma" for k in ks)]
    assert block["k6"] == 8.0 and block["k3_sigma"] == pytest.approx(0.5)
    # du/d(intrinsics) = its index: fx moves fx and fy (0 + 1), u0 is cx (2), k3 is entry 8
    du = np.arange(12.0)[None, :]
    grad = intrinsics_gradient("LENSMODEL_OPENCV8", du, [*names, "c_z"])
    assert grad.tolist() == [[1.0, 2.0, 4.0, 5.0, 8.0, 9.0, 10.0, 11.0, 0.0]]
