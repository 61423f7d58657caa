"""Align (issue 24.2, "Done when"): known stripe-centre offsets and board yaws recovered.

    .venv/bin/python benchmarks/align_rows.py --sessions 5 --lens 06mm

Rendered sessions of the simulator (`linecal.simulate`, three stripes, every pan
step captured) with the stripe centre placed off u_m by N(0, 20 px) and the board
turned by N(0, 3 deg): each stripe's reference row through
`linecal.tools.align.align_row` with the lens's true rays, and again with the
nominal pinhole. Prints the errors against the truth in the sigmas stated
(offset, yaw), and the centre's offset in the sweep's row at the pan advised: at
most half a pan step off, plus that row's own measurement error (how far beyond
half a step, in its stated offset sigma).
"""

from __future__ import annotations

import argparse
import copy
import time
from pathlib import Path

import numpy as np

from linecal import config, simulate
from linecal.tools import align, handover

ROOT = Path(__file__).resolve().parents[1]
NAMES = ("fx", "u0", "k1", "k2")


def true_calibration(s) -> handover.LineCalibration:
    t = s.truth["intrinsics"]
    values = tuple(float(t[k]) for k in ("fx_px", "u0_px", "k1", "k2"))
    return handover.LineCalibration(
        path="(truth)", kind="session", name="truth", lens=s.meta["lens"], method="mrcal",
        lensmodel="LENSMODEL_OPENCV4",
        intrinsics=handover.full_intrinsics("LENSMODEL_OPENCV4", NAMES, values),
        pixels=int(s.meta["sensor"]["pixels"]), names=NAMES, values=values,
        sigmas=(0.0,) * 4, covariance=np.zeros((4, 4)),
    )  # fmt: skip


def main(argv=None) -> int:
    p = argparse.ArgumentParser(description=__doc__.partition("\n\n")[0])
    p.add_argument("--lens", default="06mm")
    p.add_argument("--sessions", type=int, default=5)
    a = p.parse_args(argv)
    sim = copy.deepcopy(config.load_config(ROOT / "config" / "config.yaml")["simulation"])
    sim["board"]["stripes"] = 3
    sim["geometry"]["alignment_sigma_px"] = 20.0
    sim["geometry"]["board_yaw_sigma_deg"] = 3.0
    sim["catalog"][a.lens]["sweep_stride_steps"] = 1
    t0 = time.perf_counter()
    z_off, z_yaw, z_yaw_nominal, after, after_sigma = [], [], [], [], []
    found = total = 0
    for i in range(1, a.sessions + 1):
        spec, seeds = simulate.session_spec(sim, a.lens, i)
        s = simulate.simulate_session(spec, seeds)
        cal = true_calibration(s)
        tt, step = s.turntable, float(s.meta["turntable"]["step_deg"])
        for stripe in s.truth["geometry"]["stripes"]:
            total += 1
            rows = np.nonzero(tt["stripe"] == stripe["stripe"])[0]
            ref = rows[tt["reference"][rows] == 1][0]
            r = align.align_row(s.image[ref], s.meta, cal)
            if r.u_centre_px is None:
                continue
            found += 1
            z_off.append((r.offset_px - stripe["alignment_px"]) / r.offset_sigma_px)
            z_yaw.append((r.yaw_deg - stripe["yaw_deg"]) / r.yaw_sigma_deg)
            n = align.align_row(s.image[ref], s.meta, None)
            if n.yaw_deg is not None:
                z_yaw_nominal.append((n.yaw_deg - stripe["yaw_deg"]) / n.yaw_sigma_deg)
            target = tt["pan_deg"][ref] + r.pan_steps * step
            nxt = rows[np.argmin(np.abs(tt["pan_deg"][rows] - target))]
            row_after = align.align_row(s.image[nxt], s.meta, cal)
            after.append(row_after.offset_px)
            after_sigma.append(row_after.offset_sigma_px)
    px_step = float(cal.fx_px * np.radians(step))

    def stats(z):
        z = np.abs(np.asarray(z))
        rms = np.sqrt(np.mean(z**2))
        return f"max |z| {z.max():.2f}, rms {rms:.2f}, within 3: {np.mean(z <= 3):.0%}"

    print(f"{a.lens}: {found} of {total} stripe centres found")
    print(f"offset (true rays): {stats(z_off)}")
    print(f"yaw (true rays): {stats(z_yaw)}")
    print(f"yaw (nominal pinhole): {stats(z_yaw_nominal)}")
    aft = np.abs(after)
    print(
        f"after the advised pan: |offset| max {aft.max():.3f} px, median {np.median(aft):.3f} px "
        f"(half a pan step: {px_step / 2:.3f} px); beyond half a step by at most "
        f"{max(0.0, float(np.max((aft - px_step / 2) / np.asarray(after_sigma)))):.2f} of "
        "that row's offset sigma"
    )
    print(f"{time.perf_counter() - t0:.0f} s")
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
