"""The systematic allowance where psi_s is free (issue 22): its linear response against the refit's.

    .venv/bin/python -m benchmarks.psi_free --lenses 06mm 08mm --seeds 20 --gear 0

Each seed's session of `benchmarks/head.py` (a pan_over_tilt head, tilts over +-5 deg,
the projection centre's sideways offset drawn per seed at --axis-offset-x-sd-mm) is
fitted (`linefit.fit_session`, no cross-validation), and each of the allowance's
Legendre shapes (`observability.systematic_shapes_deg`, accuracy_deg at the sweep's
ends) is added to the readings at +1 and -1 sigma and the fit's layout refitted from
its solution (`solvers.levenberg_marquardt`, converged; with --whole the shifted
session also fitted from scratch, `linefit.fit_session`): the refit's change of fx and
u0 set beside the linear response (`observability.systematic_responses`, one
Gauss-Newton step: the allowance where psi_s is held), and the fit's free sigma and
allowance beside it. The summary per lens, psi_s free and held apart: the rms over
seeds, shapes and signs of each.
"""

from __future__ import annotations

import argparse
import math
import sys
import time
from dataclasses import replace

import numpy as np

from benchmarks import head, obsim
from linecal import config as linecal_config
from linecal import linefit, simulate
from linecal.errors import LinecalError
from linecal.linefit.layout import layout
from linecal.linefit.observability import systematic_responses, systematic_shapes_deg
from linecal.linefit.solvers import levenberg_marquardt


def session(simulation: dict, lens: str, seed: int, args):
    """`benchmarks/head.py`'s session `seed` (its draws, `head.run_session`): (sim, obs)."""
    spec, seeds = simulate.session_spec(simulation, lens, seed)
    spec["turntable"]["sweep_stride_steps"] = args.stride
    spec["geometry"]["axis_offset_mm"] = head.axis_offset_mm(spec, seed, args)
    rng = np.random.default_rng([seed, 22])
    spec["head"] = head.draw_head(rng, args.tilt_span_deg, args.angle_deg, args.row_offset_px)
    spec["turntable"] |= head.draw_gear(rng, spec["turntable"]["accuracy_deg"], args.gear)
    spec["turntable"]["systematic_shapes"] = 0
    sim = simulate.simulate_session(spec, seeds, make_image=False)
    _, obs = obsim.observe(sim, head.EDGE_NOISE_PX, rng)
    return sim, obs


def reading_shape(obs, problem, n: int) -> np.ndarray:
    """Legendre P`n` of the readings over the session's span, accuracy_deg at its ends, at
    each row of obs's pan_deg (`observability.systematic_shapes_deg`)."""
    r = np.asarray(obs["pan_deg"], dtype=float)
    lo, hi = problem.reading_deg.min(), problem.reading_deg.max()
    t = (r - 0.5 * (lo + hi)) / (0.5 * (hi - lo))
    return problem.accuracy_deg * np.polynomial.legendre.legval(t, [0.0] * n + [1.0])


def run_seed(simulation: dict, lens: str, seed: int, args, settings) -> list[dict]:
    """One row per shape and sign: the linear response and the refit's change (px)."""
    sim, obs = session(simulation, lens, seed, args)
    try:
        fit = linefit.fit_session(obs, sim.meta, settings)
    except LinecalError as e:
        return [{"lens": lens, "seed": seed, "error": e.problem}]
    p, lay, st = fit.problem, fit.layout, fit.state
    gi = p.global_index
    base = {
        "lens": lens,
        "seed": seed,
        "c_x_mm": sim.truth["geometry"].get("axis_offset_mm", [math.nan])[0],
        "psi_free": bool(any(fit.psi_free)),
        "converged": bool(fit.converged),
        "fx_err": fit.fx_px - sim.truth["intrinsics"]["fx_px"],
        "fx_free_sigma": fit.sigmas["fx"],
        "fx_stated": fit.stated_sigmas()["fx"],
        "fx_allowance": fit.systematic_pan_sigma_px.get("fx", 0.0),
    }
    rows = []
    linear = systematic_responses(p, lay, st, args.shapes)
    for n, e in enumerate(systematic_shapes_deg(p, args.shapes)):
        for sign in (1.0, -1.0):
            copy = replace(p, pan_rad=p.pan_rad + np.radians(sign * e))
            lay_c = layout(copy, lay.g_free, lay.psi_free, lay.pan_errors, lay.active_mask)
            t0 = time.perf_counter()
            solved = levenberg_marquardt(copy, lay_c, st, settings.max_iterations)
            t1 = time.perf_counter()
            row = base | {"shape": n + 1, "sign": sign, "refit_converged": solved.converged}
            row["refit_s"] = t1 - t0
            shifted = dict(obs, pan_deg=obs["pan_deg"] + sign * reading_shape(obs, p, n + 1))
            whole = None
            try:  # the whole fit of the same session with the shape in its readings
                if args.whole:
                    whole = linefit.fit_session(shifted, sim.meta, settings)
                    row["whole_psi_free"] = bool(any(whole.psi_free))
            except LinecalError:
                pass
            row["whole_s"] = time.perf_counter() - t1
            for q in ("fx", "u0"):
                row[f"lin_{q}"] = sign * float(linear[n][gi[q]])
                row[f"refit_{q}"] = float(solved.state.g[gi[q]] - st.g[gi[q]])
                v = getattr(fit, f"{q}_px")
                row[f"whole_{q}"] = math.nan if whole is None else getattr(whole, f"{q}_px") - v
            rows.append(row)
    return rows


def _rms(v) -> float:
    v = np.asarray(v, dtype=float)
    return float(np.sqrt(np.mean(v**2))) if v.size else math.nan


def summary(rows: list[dict], lens: str) -> list[str]:
    sel = [r for r in rows if r["lens"] == lens and "shape" in r]
    out = []
    for free in (True, False):
        s = [r for r in sel if r["psi_free"] == free]
        if not s:
            continue
        seeds = {r["seed"]: r for r in s}
        line = f"{lens} psi {'free' if free else 'held'} ({len(seeds)} seeds):"
        for q in ("fx", "u0"):
            lin, ref = _rms([r[f"lin_{q}"] for r in s]), _rms([r[f"refit_{q}"] for r in s])
            whole = _rms([r[f"whole_{q}"] for r in s if math.isfinite(r[f"whole_{q}"])])
            line += f" {q} rms linear {lin:.4f} refit {ref:.4f} whole fit {whole:.4f};"
        errs = [r["fx_err"] for r in seeds.values()]
        line += (
            f" fx spread {np.std(errs, ddof=1) if len(errs) > 1 else math.nan:.4f},"
            f" rms free sigma {_rms([r['fx_free_sigma'] for r in seeds.values()]):.4f},"
            f" rms allowance {_rms([r['fx_allowance'] for r in seeds.values()]):.4f}"
        )
        out.append(line)
    return out


def parser() -> argparse.ArgumentParser:
    ap = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    ap.add_argument("--lenses", nargs="+", default=["06mm", "08mm"])
    ap.add_argument("--seeds", type=int, default=20)
    ap.add_argument("--first-seed", type=int, default=1)
    ap.add_argument("--tilt-span-deg", type=float, default=5.0)
    ap.add_argument("--angle-deg", type=float, default=0.5)
    ap.add_argument("--row-offset-px", type=float, default=10.0)
    ap.add_argument("--gear", type=float, default=0.0)
    ap.add_argument("--stride", type=int, default=64)
    ap.add_argument("--axis-offset-mm", type=float, nargs=2, default=None)
    ap.add_argument("--axis-offset-x-sd-mm", type=float, default=2.5)
    ap.add_argument("--shapes", type=int, default=3)
    ap.add_argument("--whole", action="store_true", help="also fit each shifted session anew")
    ap.add_argument("--config", default=str(head.ROOT / "config" / "config.yaml"))
    return ap


def main(argv: list[str] | None = None) -> int:
    args = parser().parse_args(argv)
    simulation = linecal_config.load_config(args.config)["simulation"]
    # the smooth error in the allowance (its responses are what this diagnoses)
    settings = linefit.FitSettings(
        cross_validation=False, unstated_head="widen", systematic_pan_estimate=False
    )
    rows = []
    for lens in args.lenses:
        for seed in range(args.first_seed, args.first_seed + args.seeds):
            new = run_seed(simulation, lens, seed, args, settings)
            for r in new:
                if "shape" in r:
                    print(
                        f"{lens} seed {seed} c_x {r['c_x_mm']:+.2f} psi_free {r['psi_free']}"
                        f" conv {r['converged']} P{r['shape']} {r['sign']:+.0f}:"
                        f" fx lin {r['lin_fx']:+.4f} refit {r['refit_fx']:+.4f}"
                        f" ({r['refit_converged']}), u0 lin {r['lin_u0']:+.4f}"
                        f" refit {r['refit_u0']:+.4f}; whole fx {r['whole_fx']:+.4f}"
                        f" u0 {r['whole_u0']:+.4f} psi {r.get('whole_psi_free')}"
                        f" [{r['refit_s']:.1f} s, {r['whole_s']:.1f} s]; fx err {r['fx_err']:+.4f}"
                        f" free sigma {r['fx_free_sigma']:.4f} allowance {r['fx_allowance']:.4f}",
                        flush=True,
                    )
                else:
                    print(r, flush=True)
            rows += new
        print("\n".join(summary(rows, lens)), flush=True)
    return 0


if __name__ == "__main__":
    sys.exit(main())
