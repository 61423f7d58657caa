"""The board yaw's branch (issue 22): fx against the truth with and without its share.

    .venv/bin/python -m benchmarks.yaw_branch --lenses 06mm 08mm --seeds 20 --gear 0 \
        --stride 64 --systematic 3 --axis-offset-x-sd-mm 2.5

Each seed's session of `benchmarks/head.py` (its options and draws, `head.simulated`) is
fitted (`linefit.fit_session`, no cross-validation); per seed: whether psi_s is free, the
fitted common board yaw (deg; the truth's stripes are within a degree of 0), the yaw
search's profile minima (grid yaw, chi^2 above the lowest, fx there minus the fit's),
the yaw branch's share of fx (`linefit.fit.yaw_branch_share`), fx's error against the
truth and its z in the stated sigma with and without the share, and the same of u0
(whose stated sigma does not carry its move: "with" is the stated sigma and the move in
quadrature).
Per lens: fx's and u0's spread over the rms of the stated sigmas, with and without the
share, and max |z|.
"""

from __future__ import annotations

import math
import sys

import numpy as np

from benchmarks import head
from linecal import config as linecal_config
from linecal import linefit
from linecal.errors import LinecalError


def seed_row(simulation: dict, lens: str, seed: int, args) -> dict | None:
    """One seed's fit: its yaw, share, error and sigmas (None where it gave no result)."""
    _, sim, _, obs = head.simulated(simulation, lens, seed, args, args.tilt_span_deg[0])
    try:
        fit = linefit.fit_session(obs, sim.meta, linefit.FitSettings(cross_validation=False))
    except LinecalError:
        return None
    if not fit.converged:
        return None
    stated = fit.stated_sigmas()["fx"]
    share = fit.yaw_branch_px.get("fx", 0.0)
    u0_stated = fit.stated_sigmas()["u0"]  # without the u0 move (`with_yaw_branch_share`)
    u0_share = fit.yaw_branch_px.get("u0", 0.0)
    s = fit.search
    minima = (
        []
        if s is None
        else [
            f"{s.psi0_deg[i]:+.0f} deg ({s.chi2[i] - s.chi2[s.best]:.0f}, "
            f"{s.fx_px[i] - fit.fx_px:+.2f} px)"
            for i in s.minima
        ]
    )
    return {
        "psi_free": any(fit.psi_free),
        "yaw_deg": fit.yaw_deg,
        "minima": minima,
        "share": share,
        "err": fit.fx_px - sim.truth["intrinsics"]["fx_px"],
        "stated": stated,
        "without": math.sqrt(max(stated**2 - share**2, 0.0)),
        "u0_share": u0_share,
        "u0_err": fit.u0_px - sim.truth["intrinsics"]["u0_px"],
        "u0_stated": math.hypot(u0_stated, u0_share),
        "u0_without": u0_stated,
    }


def main(argv: list[str] | None = None) -> int:
    args = head.parser().parse_args(sys.argv[1:] if argv is None else argv)
    simulation = linecal_config.load_config(args.config)["simulation"]
    for lens in args.lenses:
        rows = []
        for seed in range(args.first_seed, args.first_seed + args.seeds):
            r = seed_row(simulation, lens, seed, args)
            if r is None:
                print(f"{lens} seed {seed}: no result", flush=True)
                continue
            rows.append(r)
            print(
                f"{lens} seed {seed}: psi free {r['psi_free']}, yaw {r['yaw_deg']:+.1f} deg, "
                f"minima {', '.join(r['minima']) or '-'}; fx error {r['err']:+.2f} px, share "
                f"{r['share']:.2f}, z {r['err'] / r['without']:+.1f} without, "
                f"{r['err'] / r['stated']:+.1f} with; u0 error {r['u0_err']:+.3f} px, share "
                f"{r['u0_share']:.3f}, z {r['u0_err'] / r['u0_without']:+.1f} without, "
                f"{r['u0_err'] / r['u0_stated']:+.1f} with",
                flush=True,
            )
        for q, pre in (("fx", ""), ("u0", "u0_")):
            err = np.array([r[f"{pre}err"] for r in rows])
            spread = float(np.std(err, ddof=1))
            for key in ("without", "stated"):
                sig = np.array([r[f"{pre}{key}"] for r in rows])
                print(
                    f"{lens}: {len(rows)} fits, {q} spread {spread:.3f} px / rms sigma "
                    f"{math.sqrt(np.mean(sig**2)):.3f} ({'with' if key == 'stated' else key} "
                    f"the share) = {spread / math.sqrt(np.mean(sig**2)):.2f}, max |z| "
                    f"{np.abs(err / sig).max():.1f}"
                )
    return 0


if __name__ == "__main__":
    from benchmarks import one_blas_thread

    one_blas_thread()
    raise SystemExit(main())
