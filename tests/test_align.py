"""linecal-align (linecal.tools.align) on rendered rows of the simulator with known
stripe-centre offsets (alignment sigma 20 px) and board yaws (sigma 3 deg), every
pan step captured (stride 1), three stripes:

- from each stripe's reference row and the lens's rays (the simulator's true
  intrinsics) the centre offset and the yaw are the truth within 4 of the sigmas
  stated;
- the pan it advises, applied (the sweep's row at that pan), brings the centre onto
  u_m within half a pan step;
- a clipped row, a dim row and a blurred row each get the matching advice;
- --watch reads the newest complete row of a growing raw file.
"""

import copy

import numpy as np
import pytest
import yaml
from scipy.ndimage import gaussian_filter1d

from linecal import simulate
from linecal.cli import align as align_cli
from linecal.tools import align, handover

NAMES = ("fx", "u0", "k1", "k2")


@pytest.fixture(scope="module")
def rendered(workflow_config):
    sim = copy.deepcopy(workflow_config["simulation"])
    sim["board"]["stripes"] = 3
    sim["geometry"]["alignment_sigma_px"] = 20.0
    sim["geometry"]["board_yaw_sigma_deg"] = 3.0
    sim["catalog"]["06mm"]["sweep_stride_steps"] = 1
    spec, seeds = simulate.session_spec(sim, "06mm", 1)
    s = simulate.simulate_session(spec, seeds)
    t = s.truth["intrinsics"]
    values = tuple(float(t[k]) for k in ("fx_px", "u0_px", "k1", "k2"))
    cal = handover.LineCalibration(
        path="(truth)", kind="session", name="truth", lens="6mm", method="mrcal",
        lensmodel="LENSMODEL_OPENCV4",
        intrinsics=handover.full_intrinsics("LENSMODEL_OPENCV4", NAMES, values),
        pixels=int(s.meta["sensor"]["pixels"]), names=NAMES, values=values,
        sigmas=(0.0,) * 4, covariance=np.zeros((4, 4)),
    )  # fmt: skip
    return s, cal


def reference_rows(s):
    tt = s.turntable
    for stripe in s.truth["geometry"]["stripes"]:
        rows = np.nonzero(tt["stripe"] == stripe["stripe"])[0]
        yield stripe, rows, rows[tt["reference"][rows] == 1][0]


def test_offset_and_yaw_are_recovered_and_the_advice_aligns(rendered):
    s, cal = rendered
    step = s.meta["turntable"]["step_deg"]
    px_per_step = cal.fx_px * np.radians(step)
    for stripe, rows, ref in reference_rows(s):
        a = align.align_row(s.image[ref], s.meta, cal)
        assert a.u_centre_px is not None, stripe
        err = a.offset_px - stripe["alignment_px"]
        assert abs(err) < 4 * a.offset_sigma_px, (stripe["stripe"], err)
        yaw_err = a.yaw_deg - stripe["yaw_deg"]
        assert abs(yaw_err) < 4 * a.yaw_sigma_deg, (stripe["stripe"], yaw_err)
        target = s.turntable["pan_deg"][ref] + a.pan_steps * step
        nxt = rows[np.argmin(np.abs(s.turntable["pan_deg"][rows] - target))]
        b = align.align_row(s.image[nxt], s.meta, cal)
        assert abs(b.offset_px) < 0.5 * px_per_step + 3 * b.offset_sigma_px, b.summary()
        assert not any(line.startswith("pan by") for line in b.advice())


def test_exposure_and_focus_advice(rendered):
    s, cal = rendered
    _, _, ref = next(reference_rows(s))
    row = s.image[ref].astype(float) / np.iinfo(s.image.dtype).max
    good = align.align_row(row, s.meta, cal)
    assert not any(x.startswith(("exposure", "focus")) for x in good.advice())
    bright = align.align_row(np.minimum(row * 2.0, 1.0), s.meta, cal)
    assert any("shorten the exposure" in x for x in bright.advice())
    dim = align.align_row(row * 0.3, s.meta, cal)
    assert any("lengthen the exposure" in x for x in dim.advice())
    blurred = align.align_row(gaussian_filter1d(row, 2.5), s.meta, cal)
    assert blurred.edge_width_px > align.WIDTH_MAX_PX
    assert any(x.startswith("focus") for x in blurred.advice())


def test_watch_reads_the_newest_complete_row(rendered, tmp_path, capsys):
    s, _ = rendered
    _, _, ref = next(reference_rows(s))
    live = tmp_path / "live.raw"
    rows = s.image[ref : ref + 3].astype("u1")
    live.write_bytes(rows.tobytes() + rows[0, :100].tobytes())  # a partial fourth row
    np.testing.assert_array_equal(align.newest_row(live, rows.shape[1]), rows[-1])
    yaml_path = tmp_path / "session.yaml"
    yaml_path.write_text(yaml.safe_dump(s.meta))
    code = align_cli.main(
        [str(yaml_path), "--watch", str(live), "--interval", "0.01", "--max-updates", "1"]
    )
    assert code == 0 and "centre u =" in capsys.readouterr().out
