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
(`linefit.fit_session`). Printed per scenario, and written one row per scenario to
`--out`/<variant>.csv with its provenance (`make docs` makes docs/benchmarks/mount.md's
tables from them): joint fits converged; the spread of the joint fx and u0 errors over
the median bound; the mean sigma of the joint covariance (the stated one adds the
smooth turntable error's allowance, `linefit.mount.joint_systematic_responses`); joint
errors within 2 of it; the better single-distance fit's median fx sigma; the RMS errors.
"""

from __future__ import annotations

import argparse
import copy
import math
from pathlib import Path

import numpy as np

from benchmarks import mount, sessions
from benchmarks.design import Scenario
from benchmarks.methods import BenchSettings
from linecal import config, linefit, provenance, tableformat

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
        row["fx_truth_px"] = float(data[0].truth["fx"])
        row["single_fx_sigma"] = min(
            linefit.fit_session(d.obs, d.meta, st.fit).sigmas["fx"] for d in data
        )
        rows.append(row)
    return rows


# one row per lens and offset of results/benchmarks/mount/<variant>.csv (docs/benchmarks/
# mount.md's tables, benchmarks.docpages.mount_table): spreads over the median joint
# bound, mean stated sigmas, RMS errors (px, and fx's in % of the true fx), counts
SUMMARY_COLUMNS = (
    "lens", "c_z_mm", "seeds", "converged", "fx_spread_over_bound", "u0_spread_over_bound",
    "fx_sigma_px", "fx_sigma_pct", "single_fx_sigma_px", "single_fx_sigma_pct",
    "fx_err_rms_px", "fx_err_rms_pct", "u0_err_rms_px", "fx_within_2sigma", "u0_within_2sigma",
)  # fmt: skip


def scenario_summary(lens: str, offset_mm: float, rows: list[dict]) -> dict:
    """One SUMMARY_COLUMNS row of a scenario's seeds (NaN statistics below 2 converged)."""
    ok = [r for r in rows if r.get("converged")]
    out = {"lens": lens, "c_z_mm": offset_mm, "seeds": len(rows), "converged": len(ok)}
    if len(ok) < 2:
        return {**out, **{k: math.nan for k in SUMMARY_COLUMNS if k not in out}}
    a = {k: np.array([r[k] for r in ok]) for k in ok[0] if isinstance(ok[0][k], float)}
    fx_pct = 100.0 / np.median(a["fx_truth_px"])
    rms = {k: float(np.sqrt(np.mean(a[f"{k}_err_px"] ** 2))) for k in ("fx", "u0")}
    within = {
        k: int(np.sum(np.abs(a[f"{k}_err_px"]) < 2 * a[f"{k}_sigma_px"])) for k in ("fx", "u0")
    }
    out.update(
        fx_spread_over_bound=float(a["fx_err_px"].std(ddof=1) / np.median(a["crb_fx_px"])),
        u0_spread_over_bound=float(a["u0_err_px"].std(ddof=1) / np.median(a["crb_u0_px"])),
        fx_sigma_px=float(a["fx_sigma_px"].mean()),
        single_fx_sigma_px=float(np.median(a["single_fx_sigma"])),
        fx_err_rms_px=rms["fx"],
        u0_err_rms_px=rms["u0"],
        fx_within_2sigma=within["fx"],
        u0_within_2sigma=within["u0"],
    )
    for k in ("fx_sigma", "single_fx_sigma", "fx_err_rms"):
        out[f"{k}_pct"] = out[f"{k}_px"] * fx_pct
    return out


def summary(s: dict) -> str:
    """A scenario_summary as one printed line."""
    head = f"{s['lens']} c_z {s['c_z_mm']:g} mm: {s['converged']}/{s['seeds']} converged"
    if s["converged"] < 2:
        return head
    return (
        f"{head}; fx sd/bound {s['fx_spread_over_bound']:.2f}, "
        f"u0 sd/bound {s['u0_spread_over_bound']:.2f}; fx sigma {s['fx_sigma_px']:.3f} px; "
        f"within 2 sigma fx {s['fx_within_2sigma']}/{s['converged']}, "
        f"u0 {s['u0_within_2sigma']}/{s['converged']}; "
        f"single-distance fx sigma {s['single_fx_sigma_px']:.3f} px; "
        f"fx error RMS {s['fx_err_rms_px']:.3f} px, u0 error RMS {s['u0_err_rms_px']:.3f} px"
    )


def variant(rendered: bool, distances) -> str:
    """The name of a run's results file: rendered, one-distance or two-distances."""
    if rendered:
        return "rendered"
    return "one-distance" if len(set(distances)) == 1 else "two-distances"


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
    ap.add_argument(
        "--out", type=Path, default=ROOT / "results" / "benchmarks" / "mount",
        help="folder of <variant>.csv (the docs' tables: make docs)",
    )  # fmt: skip
    args = ap.parse_args()
    table = []
    for lens in args.lenses:
        for offset_mm in args.offsets_mm:
            rows = scenario_rows(lens, offset_mm, args.seeds, args.rendered, args.distances_mm)
            table.append(scenario_summary(lens, offset_mm, rows))
            print(summary(table[-1]), flush=True)
    out = args.out / f"{variant(args.rendered, args.distances_mm)}.csv"
    out.parent.mkdir(parents=True, exist_ok=True)
    tableformat.write_csv(out, SUMMARY_COLUMNS, table)
    inputs = {"config": ROOT / "config" / "config.yaml"}
    settings = {"seeds": args.seeds, "distances_mm": list(args.distances_mm)}
    provenance.write_sidecar(out, provenance.record("bench_mount", inputs, settings, ROOT))
    print(f"wrote {out}")


if __name__ == "__main__":
    main()
