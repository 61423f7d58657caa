"""Calibration certificates: the result of record stated as a metrology report does.

- expanded uncertainties: U = 2 sigma, rounded to two significant digits, the
  value to the same decimal (hand-computed cases);
- a calibration.yaml with a `recommended` block: the certificate states that
  method's values with U (k = 2) in px and, through the pixel pitch, in mm, and
  its flags; without the block (the format before it), the mrcal fit, said so;
- the cross-validation verdict when `mrcal.cross_validation` is there (and
  "not run" when it is not), Section 3.3's applicability both ways (saying
  which focal length it uses, the nominal verdict beside it where it differs), the
  cross-check, the inputs' SHA-256 and the software versions;
- the page is self-contained (no script, no link, nothing fetched), the same
  bytes on a rewrite, with a provenance sidecar that verifies;
- a mount's certificate states its intrinsics and projection-centre offset.

The calibration.yaml files are written here with known numbers, so every
expected string is worked out by hand from them.
"""

import copy
import html as htmllib
import re

import numpy as np
import pytest
import yaml

from linecal import lensmodel, provenance
from linecal.certificate import (
    answer_of_record,
    distortion_svg,
    expanded,
    write_certificate,
    write_mount_certificate,
)
from linecal.record import read_calibration

PITCH_UM = 3.2
PAPER = {
    "fx_px": 1653.634,
    "u0_px": 801.057,
    "k1": -0.0986,
    "k2": 0.2433,
    "tan_theta0": -0.04,
    "converged": True,
    "fx_sigma_px": 0.0712,
    "u0_sigma_px": 0.0521,
    "k1_sigma": 0.0004,
    "k2_sigma": 0.0021,
    "covariance_fx_u0_k1_k2": np.diag([0.0712, 0.0521, 0.0004, 0.0021]).__pow__(2).tolist(),
    "history": {
        "intrinsics": [{"iteration": 0, "fx_px": 1640.0, "tan_theta0": -0.04, "u0_px": 790.0}],
        "joint": [{"iteration": 0, "fx_px": 1650.0, "u0_px": 800.0, "k1": 0.0, "k2": 0.0}],
    },
}


def mrcal_block(fx=1653.602, u0=801.020, k1=-0.0983, k2=0.2418):
    u = np.linspace(0.0, 1435.0, 50)
    d = lensmodel.displacement_px(u, fx, u0, k1, k2)
    return {
        "lensmodel": "LENSMODEL_OPENCV4",
        "fx_px": fx,
        "u0_px": u0,
        "k1": k1,
        "k2": k2,
        "fx_sigma_px": 0.0143,
        "u0_sigma_px": 0.0209,
        "k1_sigma": 0.0001,
        "k2_sigma": 0.0005,
        "rms_px": 0.03,
        "noise_px": 0.03,
        "converged": True,
        "distortion_band": {
            "u_px": u.tolist(),
            "displacement_px": d.tolist(),
            "sigma_px": [0.002] * u.size,
        },
    }


def calibration_doc(tmp_path):
    """A calibration.yaml (format 1) of known numbers; inputs real files with digests."""
    inputs = []
    for name in ("captures", "turntable", "session_yaml"):
        p = tmp_path / f"{name}.bin"
        p.write_bytes(name.encode() * 10)
        inputs.append({"name": name, "path": str(p), "sha256": provenance.sha256_file(p)})
    return {
        "format": 1,
        "session_path": "lab/6mm/s01",
        "lens": "6mm",
        "session": "s01",
        "nominal_focal_length_mm": 6.0,
        "source": "lab",
        "sensor": {"pixels": 1436, "pixel_pitch_um": PITCH_UM},
        "paper": copy.deepcopy(PAPER),
        "mrcal": mrcal_block(),
        "applicability": {"alpha_deg": 0.0129, "beta_deg": 0.0348, "ok": True},
        "provenance": {
            "stage": "calibration",
            "inputs": inputs,
            "software": {"mrcal": "2.5.2.post1", "numpy": "2.5.5"},
            "git": {"commit": "0123456789abcdef", "dirty": False},
        },
    }


def certificate(tmp_path, doc) -> str:
    cal = tmp_path / "calibration.yaml"
    cal.write_text(yaml.safe_dump(doc, sort_keys=False))
    out = tmp_path / "certificate.html"
    write_certificate(cal, out)
    return htmllib.unescape(out.read_text())  # the text a reader sees


@pytest.mark.parametrize(
    "value, sigma, text",
    [
        (4211.053, 0.3607, "4211.05 ± 0.72"),  # U = 0.7214 -> 0.72
        (988.5526, 1.6648, "988.6 ± 3.3"),  # U = 3.3296 -> 3.3
        (0.0799426, 0.0011657, "0.0799 ± 0.0023"),
        (13.4754, 0.00115, "13.4754 ± 0.0023"),
        (1653.634, 6.0, "1654 ± 12"),  # U = 12: no decimals
    ],
)
def test_expanded_uncertainty_has_two_significant_digits(value, sigma, text):
    assert expanded(value, sigma) == text


def test_expanded_without_a_sigma_says_so():
    assert expanded(12.0, 0.0) == "12 (no uncertainty)"
    assert expanded(float("nan"), 0.1) == "not determined"


def test_recommended_block_is_stated_with_k2_in_px_and_mm(tmp_path):
    doc = calibration_doc(tmp_path)
    doc["recommended"] = {
        "method": "paper",
        "reason": "mrcal flagged: split halves disagree",
        "lensmodel": "LENSMODEL_OPENCV4",
        **{k: PAPER[k] for k in ("fx_px", "u0_px", "k1", "k2")},
        **{k: PAPER[k] for k in ("fx_sigma_px", "u0_sigma_px", "k1_sigma", "k2_sigma")},
        "flags": ["split halves disagree by 4.1 sigma"],
    }
    html = certificate(tmp_path, doc)
    # fx: U = 2 x 0.0712 = 0.1424 px; in mm x 0.0032: 5.2916288 mm, U 0.00045568 mm
    assert "fx = 1653.63 ± 0.14 px (k = 2), focal length 5.29163 ± 0.00046 mm" in html
    # u0: U = 0.1042 px; 801.057 x 0.0032 = 2.5633824 mm, U 0.00033344 mm
    assert "u0 = 801.06 ± 0.10 px (k = 2), 2.56338 ± 0.00033 mm from the centre of pixel 0" in html
    assert "k1 = -0.09860 ± 0.00080 (k = 2)" in html
    assert "Method: <b>paper</b>" in html
    assert "split halves disagree by 4.1 sigma" in html
    assert "Chosen here" not in html


def test_without_recommended_block_the_mrcal_fit_is_taken_and_said(tmp_path):
    doc = calibration_doc(tmp_path)
    html = certificate(tmp_path, doc)
    # mrcal: fx 1653.602, sigma 0.0143 -> U 0.0286 -> 0.029
    assert "fx = 1653.602 ± 0.029 px (k = 2)" in html
    assert "Method: <b>mrcal</b>" in html and "Chosen here" in html
    doc.pop("mrcal")
    res = answer_of_record(read_calibration(write_yaml(tmp_path, doc)), doc)
    assert res.method == "paper" and res.values["fx_px"] == PAPER["fx_px"]


def write_yaml(tmp_path, doc):
    p = tmp_path / "other.yaml"
    p.write_text(yaml.safe_dump(doc, sort_keys=False))
    return p


def test_cross_validation_verdict_when_present_and_not_run_when_absent(tmp_path):
    doc = calibration_doc(tmp_path)
    assert "Not run: this calibration.yaml has no" in certificate(tmp_path, doc)
    doc["mrcal"]["cross_validation"] = {
        "ok": False,
        "worst_sigma": 4.1,
        "worst_u_px": 1300.0,
        "threshold_sigma": 3.0,
        "halves": [
            {"stripes": [1, 3], "fx_px": 1653.5, "u0_px": 801.1},
            {"stripes": [2, 4], "fx_px": 1653.7, "u0_px": 800.9},
        ],
    }
    html = certificate(tmp_path, doc)
    assert "worst difference 4.1 sigma at u = 1300 px (limit 3 sigma): the halves disagree" in html
    assert "<td>1, 3</td>" in html and "1653.70" in html


def test_applicability_crosscheck_inputs_and_software(tmp_path):
    doc = calibration_doc(tmp_path)
    html = certificate(tmp_path, doc)
    assert "beta = 0.03480 deg per pixel" in html and "within the method's reach" in html
    # paper minus mrcal: fx +0.032 px over hypot(0.0712, 0.0143) = 0.0726 -> +0.4 sigma
    assert "fx +0.032 px (+0.4 sigma)" in html and ": agree" in html
    for entry in doc["provenance"]["inputs"]:
        assert entry["sha256"] in html
    assert "2.5.2.post1" in html and "0123456789abcdef" in html
    doc["applicability"] = {"alpha_deg": 0.0129, "beta_deg": 0.0101, "ok": False}
    assert "beyond it: a finer turntable is needed" in certificate(tmp_path, doc)


def test_section_3_3_names_its_focal_length_and_shows_both_where_they_differ(tmp_path):
    """After a run the fitted verdict holds; the nominal estimate (linecal-check's) is
    shown beside it only where its verdict differs. Nominal 6 mm on 1436 x 3.2 um:
    fx = 1875 px, u0 = u_m = 717.5 px, FOV = 2 atan(718 / 1875), beta = FOV / 1436."""

    def text(doc):  # the page's words, tags left out
        return re.sub(r"<[a-zA-Z/!][^>]*>", "", certificate(tmp_path, doc))

    doc = calibration_doc(tmp_path)
    doc["applicability"]["fx_from"] = "paper"
    words = text(doc)
    assert "Section 3.3, from the fitted fx and u0 (paper): beta = 0.03480 deg" in words
    assert "opposite verdict" not in words  # nominal and fitted both inside
    doc["applicability"] = {"alpha_deg": 0.0129, "beta_deg": 0.0101, "ok": False}
    doc["applicability"]["fx_from"] = "paper"
    words = text(doc)
    assert "(paper): beta = 0.01010 deg per pixel (field of view / pixels) <= alpha" in words
    beta = np.degrees(2 * np.arctan(718 / 1875)) / 1436  # 0.02919 deg > alpha
    assert (
        "(fx = 1875.0 px, u0 = u_m, as linecal-check estimates before a run) gives "
        f"beta = {beta:.5f} deg per pixel > alpha: the opposite verdict" in words
    )
    doc["applicability"]["fx_from"] = "nominal focal length"  # the paper's solve failed
    assert "from the nominal focal length (the paper's solve has no result)" in text(doc)


def test_certificate_is_self_contained_deterministic_and_has_provenance(tmp_path):
    doc = calibration_doc(tmp_path)
    certificate(tmp_path, doc)
    first = (tmp_path / "certificate.html").read_text()
    assert "<svg" in first and "<polygon" in first  # the curve and its k = 2 band
    without_svg_namespace = first.replace('xmlns="http://www.w3.org/2000/svg"', "")
    for fetch in ("<script", "<link", "src=", "url(", "@import", "http://", "https://"):
        assert fetch not in without_svg_namespace, fetch
    certificate(tmp_path, doc)
    assert (tmp_path / "certificate.html").read_text() == first
    assert provenance.inspect(tmp_path / "certificate.html").ok


def test_distortion_band_is_drawn_only_with_sigmas():
    u = np.linspace(0, 1435, 20)
    d = 1e-3 * (u - 700)
    with_band = distortion_svg(u, d, np.full(20, 0.01), 1436)
    points = re.search(r'<polygon points="([^"]+)"', with_band).group(1).split()
    assert len(points) == 40  # the upper edge out, the lower edge back
    assert "<polygon" not in distortion_svg(u, d, None, 1436)


def test_mount_certificate_states_one_intrinsics_set_and_the_offset(tmp_path):
    doc = {
        "mount": {"id": "rig1"},
        "sensor": {"pixels": 1436, "pixel_pitch_um": PITCH_UM},
        "mrcal": mrcal_block(),
        "sessions": ["lab/rig1/s01", "lab/rig1/s02"],
        "axis_offset_mm": [1.25, -0.4],
        "axis_offset_sigma_mm": [0.05, 0.11],
    }
    doc["mrcal"]["sessions"] = [
        {
            "session": "lab/rig1/s01",
            "distance_mm": 1000.0,
            "distance_fit_mm": 1003.2104,
            "distance_fit_sigma_mm": 0.0123,
            "board_layout": {"stripes_matched": 9, "stripes": 10, "rms_mm": 0.0081},
            "fx_minus_mount_sigmas": 0.42,
            "u0_minus_mount_sigmas": -1.31,
            "flagged": False,
        }
    ]
    path = tmp_path / "calibration.yaml"
    path.write_text(yaml.safe_dump(doc))
    write_mount_certificate(path, tmp_path / "certificate.html")
    html = (tmp_path / "certificate.html").read_text()
    assert "Calibration certificate: mount rig1" in html
    assert "2 sessions" in html and "lab/rig1/s02" in html
    assert "fx = 1653.602 ± 0.029 px (k = 2)" in html
    assert "x = 1.25 ± 0.10 mm (k = 2); z = -0.40 ± 0.22 mm (k = 2)" in html
    row = re.search(r"<tr><td>lab/rig1/s01</td>.*?</tr>", html, re.S).group(0)
    for cell in ("1000.0", "1003.210 ± 0.012", "9 of 10, 8.1 um RMS", "+0.4", "-1.3", "agrees"):
        assert cell in row, (cell, row)


def test_no_result_of_record_is_said_and_draws_no_curve(tmp_path):
    doc = calibration_doc(tmp_path)
    doc["recommended"] = {"method": "none", "reason": "neither method converged", "flags": []}
    html = certificate(tmp_path, doc)
    assert "No result of record: neither method converged." in html
    assert "<svg" not in html and "fx = " not in html


# an LENSMODEL_OPENCV8 fit: k3..k6 beside k1, k2, with sigmas whose U (k = 2) is known
OPENCV8_K = {"k3": (0.0125, 0.0011), "k4": (-0.25, 0.012), "k5": (0.031, 0.0042), "k6": (1.5, 0.26)}
OPENCV8_U = {
    "k3": "k3 = 0.0125 ± 0.0022",
    "k4": "k4 = -0.250 ± 0.024",
    "k5": "k5 = 0.0310 ± 0.0084",
    "k6": "k6 = 1.50 ± 0.52",
}


def opencv8_block():
    m = mrcal_block()
    m["lensmodel"] = "LENSMODEL_OPENCV8"
    for k, (v, s) in OPENCV8_K.items():
        m[k], m[f"{k}_sigma"] = v, s
    # mrcal's order: fx, fy, cx, cy, k1, k2, p1, p2, k3, k4, k5, k6
    m["intrinsics"] = [m["fx_px"], m["fx_px"], m["u0_px"], 0.0, m["k1"], m["k2"], 0.0, 0.0]
    m["intrinsics"] += [OPENCV8_K[k][0] for k in ("k3", "k4", "k5", "k6")]
    return m


@pytest.mark.parametrize("stated", [False, True])
def test_opencv8_certificate_states_k3_to_k6(tmp_path, stated):
    doc = calibration_doc(tmp_path)
    doc["mrcal"] = opencv8_block()
    if stated:  # the recommended block as calibration.yaml carries it
        from linecal.recommend import recommend
        from linecal.record import parse_calibration

        doc["recommended"] = recommend(parse_calibration(doc, tmp_path / "c.yaml")).to_dict()
        assert doc["recommended"]["method"] == "mrcal"
    html = certificate(tmp_path, doc)
    for k, text in OPENCV8_U.items():
        assert f"{text} (k = 2)" in html, k
        v, s = OPENCV8_K[k]
        assert f'<td>{k}</td><td class="num">{v:.6g}</td><td class="num">{s:#.2g}</td>' in html
    assert "k1 = -0.09830 ± 0.00020 (k = 2)" in html  # eq. 15's terms as before


def test_opencv8_mount_certificate_states_k3_to_k6(tmp_path):
    doc = {
        "mount": {"id": "rig8"},
        "sensor": {"pixels": 1436, "pixel_pitch_um": PITCH_UM},
        "mrcal": opencv8_block(),
        "sessions": ["lab/rig8/s01"],
        "axis_offset_mm": [1.25, -0.4],
        "axis_offset_sigma_mm": [0.05, 0.11],
    }
    doc["mrcal"]["sessions"] = []
    path = tmp_path / "calibration.yaml"
    path.write_text(yaml.safe_dump(doc))
    write_mount_certificate(path, tmp_path / "certificate.html")
    html = htmllib.unescape((tmp_path / "certificate.html").read_text())
    for text in OPENCV8_U.values():
        assert f"{text} (k = 2)" in html
