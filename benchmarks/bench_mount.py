"""The joint fit of a mount against its Cramer-Rao bound and the single-distance fits.

    OMP_NUM_THREADS=1 OPENBLAS_NUM_THREADS=1 python -m benchmarks.bench_mount --seeds 20
    ... --seeds 2 --rendered    (captures rendered and through the edge stage)

Not a test (pytest does not collect it): it prints measured figures. For every
lens (16, 25, 35 mm) and unknown offset c_z (5, 10 mm): `--seeds` mounts of the
accuracy benchmark's mount scenario (`benchmarks`: two sessions of one
camera, boards at 1000 and 2000 mm (`--distances-mm`), 4 stripes, every 4 steps, observation-level
edges with the benchmark's paper-like noise), each fitted jointly
(`benchmarks.mount.joint_row`: `linefit.fit_mount` and
`linefit.cramer_rao_bound_mount` at the truth) and each session on its own
(`linefit.fit_session`). Printed per scenario: joint fits converged; the spread
of the joint fx and u0 errors over the median bound; the mean stated sigma;
joint errors within 2 stated sigmas; the better single-distance fit's median fx
sigma.
"""

from __future__ import annotations

import argparse
import copy
from pathlib import Path

import numpy as np

from benchmarks import mount, sessions
from benchmarks.design import Scenario
from benchmarks.methods import BenchSettings
from linecal import config, linefit

ROOT = Path(__file__).resolve().parents[1]


def scenario_rows(
    lens: str, offset_mm: float, seeds: int, rendered: bool = False, distances=(1000.0, 2000.0)
) -> list[dict]:
    cfg = config.load_config(ROOT / "config" / "config.yaml")
    bench = cfg["benchmarks"]["accuracy"]
    simulation = copy.deepcopy(cfg["simulation"])
    simulation["board"]["stripes"] = 4
    st = BenchSettings()
    sc = Scenario(lens, "paper", offset_mm, 4, "mount", None, tuple(distances))
    rows = []
    for seed in range(1, seeds + 1):
        data = sessions.seed_sessions(simulation, bench, sc, seed, rendered)
        row = mount.joint_row(data, st)
        row["single_fx_sigma"] = min(
            linefit.fit_session(d.obs, d.meta, st.fit).sigmas["fx"] for d in data
        )
        rows.append(row)
    return rows


def summary(lens: str, offset_mm: float, rows: list[dict]) -> str:
    ok = [r for r in rows if r.get("converged")]
    if len(ok) < 2:
        return f"{lens} c_z {offset_mm:g} mm: {len(ok)}/{len(rows)} converged"
    a = {k: np.array([r[k] for r in ok]) for k in ok[0] if isinstance(ok[0][k], float)}
    return (
        f"{lens} c_z {offset_mm:g} mm: {len(ok)}/{len(rows)} converged; "
        f"fx sd/bound {a['fx_err_px'].std(ddof=1) / np.median(a['crb_fx_px']):.2f}, "
        f"u0 sd/bound {a['u0_err_px'].std(ddof=1) / np.median(a['crb_u0_px']):.2f}; "
        f"fx sigma {a['fx_sigma_px'].mean():.3f} px, u0 sigma {a['u0_sigma_px'].mean():.3f} px; "
        f"within 2 sigma fx {np.sum(np.abs(a['fx_err_px']) < 2 * a['fx_sigma_px'])}/{len(ok)}, "
        f"u0 {np.sum(np.abs(a['u0_err_px']) < 2 * a['u0_sigma_px'])}/{len(ok)}; "
        f"single-distance fx sigma {np.median(a['single_fx_sigma']):.3f} px; "
        f"fx error RMS {np.sqrt(np.mean(a['fx_err_px'] ** 2)):.3f} px, "
        f"u0 error RMS {np.sqrt(np.mean(a['u0_err_px'] ** 2)):.3f} px"
    )


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    ap.add_argument("--seeds", type=int, default=8)
    ap.add_argument("--lenses", nargs="+", default=["16mm", "25mm", "35mm"])
    ap.add_argument("--offsets-mm", nargs="+", type=float, default=[5.0, 10.0])
    ap.add_argument("--rendered", action="store_true", help="render the captures, extract edges")
    ap.add_argument(
        "--distances-mm", nargs="+", type=float, default=[1000.0, 2000.0],
        help="one session per board distance (e.g. 1000 1000: one distance, twice)",
    )  # fmt: skip
    args = ap.parse_args()
    for lens in args.lenses:
        for offset_mm in args.offsets_mm:
            rows = scenario_rows(lens, offset_mm, args.seeds, args.rendered, args.distances_mm)
            print(summary(lens, offset_mm, rows), flush=True)


if __name__ == "__main__":
    main()
