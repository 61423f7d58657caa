"""Plan a capture: the 1-sigma of fx, u0, k1, k2 a planned setup will reach (the bound of
the fit linecal runs), per session and mount, and what to change to reach a target.

    linecal-plan --lens 16mm --distances 1000 --stride 2 --target-fx-pct 0.005
    linecal-plan --lens 06mm --focal-mm 6 --fx-px 1650 --pixels 1436 --pitch-um 3.2 \
        --stripes 12 --accuracy-deg 0.0003 --distances 600 1200 --layout-known

The rig starts from the workflow configuration's simulation block (--config,
default config/config.yaml) and its catalog lens --lens; every option given
replaces that value. Prints per session the bound, the spread of the fit over
repeat sessions (the bound, with the rig's periodic turntable error where the
simulation block has one) and the stated sigma (the bound and the fit's allowance
for a smooth systematic turntable error), the mount's bound with two or more
distances, then each change of CHANGES alone, best first, with its gain and
whether it reaches --target-fx-pct (the answer of record: the mount, else the
session's stated sigma). Exit 0 when the setup reaches the target (or none is
given), 3 when it does not.
"""

from __future__ import annotations

import json
from pathlib import Path

from linecal.cli import parser
from linecal.workflow.stage import guard, start

MISSED_STATUS = 3


def _table(pred) -> list[str]:
    lines = []
    for row in pred.sessions:
        b, s, r = row["bound"], row["stated"], row["spread"]
        lines.append(
            f"  session at {row['distance_mm']:g} mm: bound fx {b['fx']:.4g} px, u0 "
            f"{b['u0']:.4g} px, k1 {b['k1']:.3g}, k2 {b['k2']:.3g}; spread over repeat "
            f"sessions fx {r['fx']:.4g} px, u0 {r['u0']:.4g} px; stated sigma fx "
            f"{s['fx']:.4g} px, u0 {s['u0']:.4g} px"
        )
    if pred.mount is not None:
        m = pred.mount
        lines.append(
            f"  mount: bound fx {m['fx']:.4g} px, u0 {m['u0']:.4g} px, k1 {m['k1']:.3g}, "
            f"k2 {m['k2']:.3g} (as a mount's fit states it: no systematic turntable allowance)"
        )
    lines.append(f"  answer: fx 1-sigma {pred.answer_fx_pct:.4g} % of fx = {pred.fx_px:g} px")
    return lines


def main(argv=None) -> int:
    p = parser("linecal-plan", __doc__)
    p.add_argument("--config", type=Path, default=Path("config/config.yaml"))
    p.add_argument("--lens", default="16mm", help="catalog lens key of the config (16mm)")
    p.add_argument("--distances", type=float, nargs="+", help="board distances, mm")
    p.add_argument("--stride", type=int, help="pan steps between captures")
    p.add_argument("--stripes", type=int, help="stripes (sweeps) per session")
    p.add_argument("--step-deg", type=float, help="turntable step, deg")
    p.add_argument("--accuracy-deg", type=float, help="turntable 1-sigma, deg")
    p.add_argument("--layout-known", action="store_true", help="board layout printed, stated")
    p.add_argument("--noise-px", type=float, default=0.03, help="edge noise, px (0.03)")
    p.add_argument("--focal-mm", type=float, help="nominal focal length, mm")
    p.add_argument("--fx-px", type=float, help="expected fx, px (default: focal / pitch)")
    p.add_argument("--u0-px", type=float, help="expected u0, px")
    p.add_argument("--k1", type=float, help="expected k1")
    p.add_argument("--k2", type=float, help="expected k2")
    p.add_argument("--pixels", type=int, help="sensor pixels")
    p.add_argument("--pitch-um", type=float, help="pixel pitch, um")
    p.add_argument("--target-fx-pct", type=float, help="the fx 1-sigma wanted, % of fx")
    p.add_argument("--no-changes", action="store_true", help="the setup's prediction only")
    p.add_argument("--json", type=Path, help="write the prediction and the changes here")
    a = p.parse_args(argv)

    def go():
        from linecal import config, fileio
        from linecal.errors import LinecalError
        from linecal.tools import plan

        simulation = config.load_config(a.config)["simulation"]
        if a.lens not in simulation["catalog"]:
            raise LinecalError(
                a.config,
                f"no catalog lens {a.lens!r}",
                f"use one of {', '.join(simulation['catalog'])}, with --focal-mm etc.",
            )
        lens = {
            k: v
            for k, v in {
                "nominal_focal_length_mm": a.focal_mm,
                "fx_px": a.fx_px,
                "u0_px": a.u0_px,
                "k1": a.k1,
                "k2": a.k2,
            }.items()
            if v is not None
        }
        if a.focal_mm is not None and a.fx_px is None:
            pitch = a.pitch_um or simulation["sensor"]["pixel_pitch_um"]
            lens["fx_px"] = 1000.0 * a.focal_mm / pitch
        sensor = {k: v for k, v in {"pixels": a.pixels, "pixel_pitch_um": a.pitch_um}.items() if v}
        setup = plan.Setup.from_catalog(
            simulation,
            a.lens,
            distances_mm=a.distances,
            stride_steps=a.stride,
            stripes=a.stripes,
            step_deg=a.step_deg,
            accuracy_deg=a.accuracy_deg,
            layout_known=True if a.layout_known else None,
            lens=lens,
            sensor=sensor,
            edge_noise_px=a.noise_px,
        )
        pred = plan.predict(setup)
        print(f"setup: {setup.describe()}")
        print("\n".join(_table(pred)))
        changes = [] if a.no_changes else plan.rank_changes(setup)
        if changes:
            print("changes, best first (each alone):")
        for i, c in enumerate(changes, 1):
            pct = c.prediction.answer_fx_pct
            gain = pred.answer["fx"] / c.prediction.answer["fx"]
            hit = a.target_fx_pct is not None and pct <= a.target_fx_pct
            print(
                f"  {i}. {c.label}: fx {pct:.4g} % ({gain:.2f}x){' reaches target' if hit else ''}"
            )
        if a.json:
            doc = {
                "prediction": pred.to_dict(),
                "target_fx_pct": a.target_fx_pct,
                "changes": [{"label": c.label, **c.prediction.to_dict()} for c in changes],
            }
            fileio.write_text_atomic(a.json, json.dumps(fileio.to_plain(doc), indent=1) + "\n")
        if a.target_fx_pct is None or pred.answer_fx_pct <= a.target_fx_pct:
            return 0
        print(f"the setup misses the target {a.target_fx_pct:g} %")
        return MISSED_STATUS

    start(p.prog)
    return guard(go, p.prog)
