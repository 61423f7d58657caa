"""One geometry, many noise draws: is the fit's free sigma the spread its own noise makes?

    .venv/bin/python -m benchmarks.cover_mc --lens 06mm --seed 1 --draws 30 \
        --axis-offset-x-sd-mm 2.5

`benchmarks/head.py`'s session of (--lens, --seed) (pan_over_tilt, tilts over +-5 deg,
the head's angles in +-0.5 deg, the row in +-10 px, no smooth pan error) is simulated
once without turntable noise and observed without edge noise; each draw then adds
edge noise (EDGE_NOISE_PX) to u_px and a per-capture error normal with sigma
turntable.accuracy_deg to the pan readings (`--noise edges|pan|both`), and is fitted
(`linefit.fit_session`, no cross-validation). With the geometry fixed, the spread of
fx and u0 over the draws is what the fit's covariance (`LineFit.sigmas`: the free
sigma, no held or systematic share) claims; the seeds' geometries vary in head.py's
tables (c_x, psi_s free or held), not here. Prints per draw and the summary.
"""

from __future__ import annotations

import argparse
import itertools
import math
import sys
from pathlib import Path

import numpy as np

from benchmarks import head as bench_head
from benchmarks import obsim
from linecal import config as linecal_config
from linecal import linefit, simulate
from linecal.errors import LinecalError

ROOT = Path(__file__).resolve().parents[1]


def exact_session(simulation: dict, lens: str, seed: int, args):
    """(obs without noise, meta, truth) of head.py's session (`run_session`'s draws) with
    the turntable's per-capture noise off in the simulator; meta states accuracy_deg."""
    spec, seeds = simulate.session_spec(simulation, lens, seed)
    spec["turntable"]["sweep_stride_steps"] = args.stride
    spec["geometry"]["axis_offset_mm"] = bench_head.axis_offset_mm(spec, seed, args)
    rng = np.random.default_rng([seed, 22])
    spec["head"] = bench_head.draw_head(rng, 5.0, 0.5, 10.0)
    spec["head"]["state_row_offset"] = False
    spec["turntable"] |= bench_head.draw_gear(rng, spec["turntable"]["accuracy_deg"], 0.0)
    spec["turntable"]["systematic_shapes"] = args.systematic
    stated_deg = float(spec["turntable"]["accuracy_deg"])
    if not args.sim_pan:
        spec["turntable"]["accuracy_deg"] = 1e-12  # the draws add their own
    sim = simulate.simulate_session(spec, seeds, make_image=False)
    sim.meta["turntable"]["accuracy_deg"] = stated_deg
    _, obs = obsim.observe(sim, 0.0, np.random.default_rng(0))
    return obs, sim.meta, sim.truth, stated_deg


def noisy(obs: dict, accuracy_deg: float, rng, noise: str) -> dict:
    """obs with edge noise and/or a per-capture pan reading error (one per obs row)."""
    out = dict(obs)
    if noise in ("edges", "both"):
        out["u_px"] = obs["u_px"] + rng.normal(0.0, bench_head.EDGE_NOISE_PX, obs["u_px"].size)
    if noise in ("pan", "both"):
        rows, index = np.unique(obs["row"], return_inverse=True)
        out["pan_deg"] = obs["pan_deg"] + rng.normal(0.0, accuracy_deg, rows.size)[index]
    return out


def main(argv: list[str] | None = None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--lens", default="06mm")
    ap.add_argument("--seed", type=int, default=1)
    ap.add_argument("--seeds", type=int, default=1, help="seeds from --seed on")
    ap.add_argument("--draws", type=int, default=30, help="noise draws per seed")
    ap.add_argument("--stride", type=int, default=64)
    ap.add_argument("--axis-offset-mm", type=float, nargs=2, default=None)
    ap.add_argument("--axis-offset-x-sd-mm", type=float, default=None)
    ap.add_argument("--systematic", type=int, default=0)
    ap.add_argument(
        "--sim-pan", action="store_true", help="the simulator's own per-capture pan error kept"
    )
    ap.add_argument("--noise", choices=("edges", "pan", "both"), default="both")
    ap.add_argument("--config", type=Path, default=ROOT / "config" / "config.yaml")
    args = ap.parse_args(sys.argv[1:] if argv is None else argv)
    simulation = linecal_config.load_config(args.config)["simulation"]
    # the smooth error not estimated, as when this benchmark was recorded
    settings = linefit.FitSettings(cross_validation=False, systematic_pan_estimate=False)
    rows = []
    for seed, d in itertools.product(range(args.seed, args.seed + args.seeds), range(args.draws)):
        if d == 0:
            obs, meta, truth, acc = exact_session(simulation, args.lens, seed, args)
            intr = truth["intrinsics"]
            rng = np.random.default_rng([seed, 22, 7])
        try:
            fit = linefit.fit_session(noisy(obs, acc, rng, args.noise), meta, settings)
        except LinecalError as e:
            print(f"seed {seed} draw {d}: {e.problem}")
            continue
        row = {
            "fx": fit.fx_px - intr["fx_px"],
            "u0": fit.u0_px - intr["u0_px"],
            "fx_free": fit.sigmas["fx"],
            "u0_free": fit.sigmas["u0"],
            "psi_free": any(fit.psi_free),
            "converged": fit.converged,
            "noise_px": fit.noise_px,
            "held": " ".join(sorted(fit.held)),
        }
        rows.append(row)
        print(
            f"seed {seed} draw {d}: fx {row['fx']:+.4f} (free sigma {row['fx_free']:.4f}) "
            f"u0 {row['u0']:+.4f} ({row['u0_free']:.4f}) psi free {row['psi_free']} "
            f"converged {row['converged']} sigma_u {row['noise_px']:.4f} held {row['held']}",
            flush=True,
        )
    for group in (True, False):
        sel = [r for r in rows if r["converged"] and r["psi_free"] == group]
        if len(sel) < 2:
            continue
        for q in ("fx", "u0"):
            err = np.array([r[q] for r in sel])
            sig = math.sqrt(np.mean([r[f"{q}_free"] ** 2 for r in sel]))
            print(
                f"psi free {group}: {len(sel)} draws, {q} spread {np.std(err, ddof=1):.4f} px, "
                f"mean {err.mean():+.4f}, rms free sigma {sig:.4f}, "
                f"spread / sigma {np.std(err, ddof=1) / sig:.2f}"
            )
    return 0


if __name__ == "__main__":
    from benchmarks import one_blas_thread

    one_blas_thread()
    raise SystemExit(main())
