"""The workflow on sessions linecal did not make (tests/data/foreign, its README).

An independent simulator (other code, the physics rendered its own way, the
truth kept apart) wrote four sessions: the paper's 6 mm lens at a coarse
stride, 16 mm with the projection centre 10 mm in front of the pan axis and
sweeps alternating in direction, a low-contrast 8-bit 8 mm session, and 25 mm
past the paper's Section 3.3 limit. One run of the default workflow on them,
judged against their truth only (never against linecal's own earlier output):

- every session is calibrated, and the answer of record is within 3 of its own
  stated sigmas of the true fx and u0;
- where the paper's method applies (6 and 8 mm, the centre on the axis) its
  least-squares result is within 1 px in fx and 0.3 px in u0;
- no track swaps: along every track the azimuth an observation implies under
  the true camera (pan + atan of its undistorted ray) steps by less than a
  third of the board's narrowest segment between captures, and every reference
  edge's crossing is the true edge's (its theta within 0.005 deg of the truth,
  its polarity the truth's).
"""

from __future__ import annotations

import math
import subprocess

import numpy as np
import pytest
import yaml
from conftest import ROOT, workflow_cmd

from linecal import lensmodel, vnlog
from linecal.record import read_calibration

FOREIGN = ROOT / "tests" / "data" / "foreign"
LABELS = sorted(p.name for p in (FOREIGN / "sessions").iterdir())
PAPER_APPLIES = {"6mm-foreign", "8mm-lowcontrast-foreign"}


@pytest.fixture(scope="module")
def foreign_run(tmp_path_factory):
    """One default run of the workflow with the foreign sessions as its data root."""
    work = tmp_path_factory.mktemp("foreign")
    overlay = {"data_dir": str(FOREIGN / "sessions"), "simulate": False}
    (work / "foreign.yaml").write_text(yaml.safe_dump(overlay))
    r = subprocess.run(
        workflow_cmd(work, "--keep-going", overlay="foreign.yaml"),
        capture_output=True,
        text=True,
        check=False,
    )
    if r.returncode != 0:
        raise AssertionError(f"snakemake exit {r.returncode}:\n{(r.stdout + r.stderr)[-6000:]}")
    return work / "results" / "sessions"


def truth_of(label: str) -> dict:
    return yaml.load(
        (FOREIGN / "truth" / label / "s01" / "truth.yaml").read_text(), yaml.CSafeLoader
    )


def test_the_foreign_sessions_are_all_there():
    assert LABELS == [
        "16mm-offset-foreign",
        "25mm-foreign",
        "6mm-foreign",
        "8mm-lowcontrast-foreign",
    ]


@pytest.mark.parametrize("label", LABELS)
def test_the_answer_of_record_is_within_three_of_its_sigmas(foreign_run, label):
    cal = read_calibration(foreign_run / label / "s01" / "calibration.yaml")
    rec, true = cal.recommended, truth_of(label)["camera"]
    assert rec["method"] in ("mrcal", "paper"), rec["reason"]
    for q in ("fx", "u0"):
        err, sigma = rec[f"{q}_px"] - true[f"{q}_px"], rec[f"{q}_sigma_px"]
        assert sigma > 0 and abs(err) <= 3 * sigma, (q, err, sigma, rec["reason"])


@pytest.mark.parametrize("label", sorted(PAPER_APPLIES))
def test_the_paper_block_where_the_paper_applies(foreign_run, label):
    """Measured after the tracker and the robust least squares (issue 20): 6 mm
    fx -0.03 px, u0 -0.05 px; 8 mm low contrast fx -0.14 px, u0 -0.28 px."""
    cal = read_calibration(foreign_run / label / "s01" / "calibration.yaml")
    true = truth_of(label)["camera"]
    assert cal.converged, cal.paper.get("message")
    assert abs(cal.paper["fx_px"] - true["fx_px"]) < 1.0
    assert abs(cal.paper["u0_px"] - true["u0_px"]) < 0.3


def _true_azimuth(true: dict, pan_deg, u_px):
    """pan + the true camera's ray angle of u (rad): constant along one edge for a camera
    on the pan axis, slowly varying with an offset (c / D of the pan change)."""
    x = lensmodel.unproject_u(u_px, true["fx_px"], true["u0_px"], true["k1"], true["k2"])
    return np.radians(pan_deg) + np.arctan(x)


@pytest.mark.parametrize("label", LABELS)
def test_no_track_swaps(foreign_run, label):
    truth = truth_of(label)
    true = truth["camera"]
    meta = yaml.safe_load((FOREIGN / "sessions" / label / "s01" / "session.yaml").read_text())
    narrowest_rad = (
        min(meta["board"]["segment_lengths_mm"]) / truth["geometry"]["board_distance_mm"]
    )
    results = foreign_run / label / "s01"
    obs = vnlog.read_numeric(results / "observations.vnl.gz", ["stripe", "edge", "pan_deg", "u_px"])
    order = np.lexsort((obs["pan_deg"], obs["edge"], obs["stripe"]))
    stripe, edge = obs["stripe"][order], obs["edge"][order]
    az = _true_azimuth(true, obs["pan_deg"][order], obs["u_px"][order])
    same = (stripe[1:] == stripe[:-1]) & (edge[1:] == edge[:-1])
    steps = np.abs(np.diff(az))[same]
    assert steps.max() < narrowest_rad / 3, (
        f"a track steps by {math.degrees(steps.max()):.3f} deg "
        f"(narrowest segment {math.degrees(narrowest_rad):.3f} deg)"
    )

    edges = vnlog.read_numeric(
        results / "edges.vnl", ["stripe", "polarity", "in_reference", "u_ref_px", "theta_deg"]
    )
    n_checked = 0
    for st in truth["stripes"]:
        tu = np.array([e["u_ref_px"] if e["u_ref_px"] is not None else np.nan for e in st["edges"]])
        tth = np.array([e.get("theta_reading_deg", np.nan) for e in st["edges"]], dtype=float)
        tpol = np.array([e["polarity"] for e in st["edges"]])
        rows = np.flatnonzero(
            (edges["stripe"] == st["id"])
            & (edges["in_reference"] == 1)
            & np.isfinite(edges["theta_deg"])
        )
        for i in rows:
            k = int(np.nanargmin(np.abs(tu - edges["u_ref_px"][i])))
            assert abs(edges["u_ref_px"][i] - tu[k]) < 0.5
            assert edges["polarity"][i] == tpol[k]
            assert abs(edges["theta_deg"][i] - tth[k]) < 0.005, (st["id"], i)
            n_checked += 1
    # measured: 137-160 of 160 at 16 mm, 129-140 of 140 at 25 mm, 260 of 270 at 6 mm,
    # 230 of 230 at 8 mm reach u_m; far fewer only if tracks are cut before it
    n_ref = int(np.sum(edges["in_reference"] == 1))
    assert n_checked >= 0.9 * n_ref, (n_checked, n_ref)
