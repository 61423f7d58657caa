"""Why the stated sigma under-covers a smooth turntable error (issue 22): the psi_s decision.

    .venv/bin/python -m benchmarks.psi_decision --lenses 06mm 08mm --seeds 20

Each seed's session of `benchmarks/head.py --gear 0 --stride 64 --systematic 3` (a
pan_over_tilt head, tilts over +-5 deg, iid pan noise at accuracy_deg and each of
Legendre P1..P3 drawn at accuracy_deg: the error model the stated sigma's allowance
claims) is made twice, with the drawn smooth error ("drawn") and without it ("plain":
`simulate.systematic_pan` draws from its own stream, every other draw the same), and
both fitted (`linefit.fit_session`, no cross-validation). Per seed, from the truth:

- stage B0's psi_s decision in each session (`decision`): d2 = c' C^-1 c of its first
  psi-held solve (weighed with stage A's sigma_u, C at the re-estimated one: the rule
  before this benchmark's fix), the same after the solve is weighed with its own sigma_u
  (`settled`), and c' (C + C_sys)^-1 c there (`with allowance`: C_sys the offset's
  response to the allowance's shapes), and which layout the fit took;
- the fit's fx and u0 error in each, and the change the drawn error made (drawn - plain);
- the linear prediction of that change: minus the fit's linear response
  (`fit.linear_responses`, one Gauss-Newton step) to the drawn error itself (truth.yaml's
  amplitudes, at every reading) at the drawn fit's solution and layout, and at the plain
  fit's (the psi-held model);
- the allowance (`systematic_pan_sigma_px`) and the stated sigma.

The summary per lens: fx and u0 spread / rms stated sigma, how often each session
freed psi_s, and how far the change is from its linear prediction where the drawn fit
freed psi_s and where it held it. Writes sessions.csv and summary.md into --out; with
--doc, summary.md replaces that page's generated region `--region` (allowance-decision,
docpages.HEAD_REGIONS).
"""

from __future__ import annotations

import argparse
import math
import sys
from dataclasses import replace
from pathlib import Path

import numpy as np

from benchmarks import docpages, head, obsim
from linecal import config as linecal_config
from linecal import linefit, simulate
from linecal.errors import LinecalError
from linecal.linefit import fit as linefit_fit
from linecal.linefit.layout import layout
from linecal.linefit.noise import noise_estimate
from linecal.linefit.observability import global_normal, offset_free
from linecal.linefit.problem import Problem
from linecal.linefit.solvers import levenberg_marquardt

ROOT = Path(__file__).resolve().parents[1]
DOC_REGION = "allowance-decision"  # its generated region of the --doc page


def paired(simulation: dict, lens: str, seed: int, args) -> list:
    """[(sim, obs) plain, (sim, obs) drawn]: `benchmarks/head.py`'s session `seed` without
    and with its systematic error (`--systematic`), every other draw the same."""
    out = []
    for shapes in (0, args.systematic):
        spec, seeds = simulate.session_spec(simulation, lens, seed)
        spec["turntable"]["sweep_stride_steps"] = args.stride
        rng = np.random.default_rng([seed, 22])
        spec["head"] = head.draw_head(rng, args.tilt_span_deg, args.angle_deg, args.row_offset_px)
        spec["turntable"] |= head.draw_gear(rng, spec["turntable"]["accuracy_deg"], 0.0)
        spec["turntable"]["systematic_shapes"] = shapes
        stated_deg = float(spec["turntable"]["accuracy_deg"])
        spec["turntable"]["accuracy_deg"] = stated_deg * head.drawn_share(args)
        sim = simulate.simulate_session(spec, seeds, make_image=False)
        sim.meta["turntable"]["accuracy_deg"] = stated_deg
        _, obs = obsim.observe(sim, head.EDGE_NOISE_PX, rng)
        out.append((sim, obs))
    return out


def offset_d2(problem: Problem, g_free, active, state, shapes: int) -> float:
    """c' (C + C_sys)^-1 c of the offset at `state` (psi held; C_sys from the allowance's
    `shapes` Legendre shapes, `fit.systematic_pan_responses`; 0 shapes: C alone)."""
    lay = layout(problem, g_free, False, problem.has_pan_errors, active)
    names = list(lay.free_names)
    cov = np.linalg.inv(global_normal(problem, lay, state, names))
    ci = [names.index(n) for n in ("c_z", "c_x") if n in names]
    gc = [problem.global_index[names[i]] for i in ci]
    rows = linefit_fit.systematic_pan_responses(problem, lay, state, shapes)[:, gc]
    c = state.g[gc]
    return float(c @ np.linalg.solve(cov[np.ix_(ci, ci)] + rows.T @ rows, c))


def decision(obs, meta, settings) -> dict:
    """Stage B0's offset significance three ways (the module's docstring), the fit's own
    stages up to there (`fit.choose_start`, `fit.held_globals`)."""
    problem = Problem.from_session(obs, meta, settings)
    quiet = lambda _line: None  # noqa: E731
    start, state, _, active = linefit_fit.choose_start(problem, meta, settings, None, quiet)
    held = linefit_fit.held_globals(problem, state, active, settings, start.fx_px)
    g_free = np.array([n not in held for n in problem.names])
    if not offset_free(problem, g_free):
        return {"held": " ".join(sorted(held))}
    state = replace(state, g=np.where(g_free, state.g, 0.0))
    lay = layout(problem, g_free, False, problem.has_pan_errors, active)
    solved = levenberg_marquardt(problem, lay, state, settings.max_iterations)
    first = replace(solved.state, sigma_u_px=noise_estimate(problem, lay, solved.state))
    out = {
        "held": " ".join(sorted(held)),
        "sigma_u_stage_a_px": state.sigma_u_px,
        "sigma_u_b0_px": first.sigma_u_px,
        "d2_first": offset_d2(problem, g_free, active, first, 0),
    }
    settled, weighed = first, solved.state.sigma_u_px
    for _ in range(settings.max_outlier_rounds):  # stage B's rule: within 10 %
        if abs(settled.sigma_u_px / weighed - 1) < 0.1:
            break
        again = levenberg_marquardt(problem, lay, settled, settings.max_iterations)
        weighed = again.state.sigma_u_px
        settled = replace(again.state, sigma_u_px=noise_estimate(problem, lay, again.state))
    out["d2_settled"] = offset_d2(problem, g_free, active, settled, 0)
    out["d2_with_allowance"] = offset_d2(
        problem, g_free, active, settled, settings.systematic_pan_shapes
    )
    return out


def drawn_error_deg(sim, problem: Problem) -> np.ndarray:
    """The drawn smooth error at each observation's reading (deg), less its value at the
    reference reading: what the simulator adds to the physical angle (`_Rig.pan_error_deg`)."""
    tt = sim.truth["turntable"]
    amplitudes = tt.get("systematic_legendre_deg")
    if not amplitudes:
        return np.zeros(problem.n_obs)
    ref = sim.truth["geometry"]["stripes"][0]["reference_reading_deg"]
    half = tt["systematic_half_span_deg"]

    def error(r):
        return np.polynomial.legendre.legval((r - ref) / half, [0.0, *amplitudes])

    return error(problem.reading_deg) - error(ref)


def predicted(fit, e_deg: np.ndarray) -> dict:
    """{fx, u0: px}: minus the linear response of `fit` (its layout, its solution) to the
    readings moved by e_deg: the change the error makes to first order (the readings lag
    the physical angle by it)."""
    p = fit.problem
    shifted = replace(p, pan_rad=p.pan_rad + np.radians(e_deg))
    d = linefit_fit.linear_responses(p, fit.layout, fit.state, [shifted])[0]
    return {q: -float(d[p.global_index[q]]) for q in ("fx", "u0")}


def run_seed(simulation: dict, lens: str, seed: int, args, settings) -> dict:
    """One row: both sessions' decisions and fits, the change and its predictions."""
    (sim0, obs0), (sim1, obs1) = paired(simulation, lens, seed, args)
    row = {"lens": lens, "seed": seed}
    fits = {}
    for tag, sim, obs in (("plain", sim0, obs0), ("drawn", sim1, obs1)):
        row |= {f"{tag}_{k}": v for k, v in decision(obs, sim.meta, settings).items()}
        try:
            fit = linefit.fit_session(obs, sim.meta, settings)
        except LinecalError as e:
            row[f"{tag}_error"] = e.problem
            continue
        fits[tag] = fit
        intr = sim.truth["intrinsics"]
        stated = fit.stated_sigmas()
        row |= {
            f"{tag}_converged": bool(fit.converged),
            f"{tag}_psi_free": bool(any(fit.psi_free)),
            f"{tag}_fx_err_px": fit.fx_px - intr["fx_px"],
            f"{tag}_u0_err_px": fit.u0_px - intr["u0_px"],
            f"{tag}_fx_sigma_px": stated["fx"],
            f"{tag}_u0_sigma_px": stated["u0"],
            f"{tag}_fx_allowance_px": fit.systematic_pan_sigma_px.get("fx", 0.0),
            f"{tag}_u0_allowance_px": fit.systematic_pan_sigma_px.get("u0", 0.0),
        }
    if len(fits) < 2:
        return row
    for tag in ("drawn", "plain"):  # their observations may differ by an edge at the field's end
        e_deg = drawn_error_deg(sim1, fits[tag].problem)
        for q, v in predicted(fits[tag], e_deg).items():
            row[f"pred_{tag}_{q}_px"] = v
    for q in ("fx", "u0"):
        row[f"change_{q}_px"] = row[f"drawn_{q}_err_px"] - row[f"plain_{q}_err_px"]
    row["amplitudes_in_accuracy"] = " ".join(
        f"{a / sim1.meta['turntable']['accuracy_deg']:+.2f}"
        for a in sim1.truth["turntable"]["systematic_legendre_deg"]
    )
    return row


def _col(rows, key, where=None):
    return np.array(
        [r[key] for r in rows if key in r and (where is None or where(r)) and math.isfinite(r[key])]
    )


def _sd(v) -> float:
    return float(np.std(v, ddof=1)) if v.size > 1 else math.nan


def _rms(v) -> float:
    return float(np.sqrt(np.mean(np.square(v)))) if v.size else math.nan


def _miss(group: list[dict], q: str) -> str:
    """The rms of the change of q less its linear prediction over `group` (px), - if none."""
    if not group:
        return "-"
    return f"{_rms(np.array([r[f'change_{q}_px'] - r[f'pred_drawn_{q}_px'] for r in group])):.3f}"


def _over(sel: list[dict], key: str) -> str:
    """How many plain and drawn sessions of `sel` have the d2 `key` above 9."""
    plain = sum(r.get(f"plain_{key}", 0) > 9 for r in sel)
    return f"{plain}, {sum(r.get(f'drawn_{key}', 0) > 9 for r in sel)}"


def _amplitudes_rms(sel: list[dict]) -> str:
    """The rms over `sel` of each drawn Legendre amplitude, in accuracy_deg: 1 in the model
    (20 seeds sample it within about +-0.16)."""
    a = np.array([[float(v) for v in r["amplitudes_in_accuracy"].split()] for r in sel])
    return ", ".join(f"{v:.2f}" for v in np.sqrt(np.mean(a**2, axis=0)))


def _d2s(r: dict, tag: str) -> str:
    keys = ("d2_first", "d2_settled", "d2_with_allowance")
    return ", ".join(f"{r.get(f'{tag}_{k}', math.nan):.1f}" for k in keys)


def summary(rows: list[dict], args) -> str:
    """summary.md: the per-lens table, then one line per seed."""
    out = [
        f"Paired sessions (`python -m benchmarks.psi_decision {command(args)}`): each seed of "
        f"`benchmarks/head.py --gear 0 --stride {args.stride} --systematic {args.systematic}`"
        + (" --whole-error" if args.whole_error else "")
        + " with its drawn smooth error (drawn) and without it (plain), every other draw the "
        "same. freed: stage B0 freed psi_s (plain / drawn); spread / sigma: the drawn fits' "
        "spread over the rms of their stated sigmas; change: drawn - plain; predicted: minus "
        "the drawn fit's linear response to the drawn error (its own layout and solution); "
        "|change - predicted|: rms over the seeds whose drawn fit freed psi_s and held it; "
        "d2 > 9 (plain / drawn): how often stage B0's d2 frees psi_s, computed three ways at "
        "the same seeds (first solve, C; settled sigma_u, C; settled, C + C_sys).",
        "",
        "| lens | fits | freed: plain, drawn | fx spread / sigma | u0 spread / sigma "
        "| fx change spread, predicted, rms allowance (px) "
        "| fx rms abs(change - predicted): freed, held (px) "
        "| u0 rms abs(change - predicted): freed, held (px) "
        "| d2 > 9 first, C: plain, drawn | settled, C | settled, C + C_sys "
        "| rms drawn amplitudes P1.. (accuracy_deg) |",
        "| --- | --- | --- | --- | --- | --- | --- | --- | --- | --- | --- | --- |",
    ]
    for lens in args.lenses:
        sel = [r for r in rows if r["lens"] == lens and "change_fx_px" in r]
        if not sel:
            out.append(f"| {lens} | 0 |" + " |" * 10)
            continue
        freed = [r for r in sel if r["drawn_psi_free"]]
        held = [r for r in sel if not r["drawn_psi_free"]]

        ratio = {
            q: _sd(_col(sel, f"drawn_{q}_err_px")) / _rms(_col(sel, f"drawn_{q}_sigma_px"))
            for q in ("fx", "u0")
        }
        out.append(
            f"| {lens} | {len(sel)} | {sum(r['plain_psi_free'] for r in sel)}, {len(freed)} | "
            f"{ratio['fx']:.2f} | {ratio['u0']:.2f} | "
            f"{_sd(_col(sel, 'change_fx_px')):.3f}, {_sd(_col(sel, 'pred_drawn_fx_px')):.3f}, "
            f"{_rms(_col(sel, 'drawn_fx_allowance_px')):.3f} | "
            f"{_miss(freed, 'fx')}, {_miss(held, 'fx')} | "
            f"{_miss(freed, 'u0')}, {_miss(held, 'u0')} | "
            + " | ".join(_over(sel, k) for k in ("d2_first", "d2_settled", "d2_with_allowance"))
            + f" | {_amplitudes_rms(sel)} |"
        )
    out += [
        "",
        "Per seed: d2 (first, settled, with allowance) plain / drawn; psi_s freed plain / "
        "drawn; sigma_u of stage A and B0 (drawn, px); fx change and its predictions "
        "(drawn fit, plain fit) px; the same for u0; the drawn amplitudes P1..Pn in "
        "accuracy_deg.",
        "",
        "| lens | seed | d2 plain | d2 drawn | freed | sigma_u A, B0 | fx change, pred "
        "drawn, pred plain | u0 change, pred drawn, pred plain | amplitudes |",
        "| --- | --- | --- | --- | --- | --- | --- | --- | --- |",
    ]
    for r in rows:
        if "change_fx_px" not in r:
            out.append(f"| {r['lens']} | {r['seed']} | no fit |" + " |" * 6)
            continue

        out.append(
            f"| {r['lens']} | {r['seed']} | {_d2s(r, 'plain')} | {_d2s(r, 'drawn')} | "
            f"{'yes' if r['plain_psi_free'] else 'no'} / {'yes' if r['drawn_psi_free'] else 'no'}"
            f" | {r.get('drawn_sigma_u_stage_a_px', math.nan):.3f}, "
            f"{r.get('drawn_sigma_u_b0_px', math.nan):.3f} | "
            + " | ".join(
                f"{r[f'change_{q}_px']:+.3f}, {r[f'pred_drawn_{q}_px']:+.3f}, "
                f"{r[f'pred_plain_{q}_px']:+.3f}"
                for q in ("fx", "u0")
            )
            + f" | {r['amplitudes_in_accuracy']} |"
        )
    return "\n".join(out) + "\n"


def command(args) -> str:
    """The benchmark's arguments as given (summary.md's first line)."""
    out = f"--lenses {' '.join(args.lenses)} --seeds {args.seeds} --stride {args.stride}"
    out += f" --tilt-span-deg {args.tilt_span_deg:g} --angle-deg {args.angle_deg:g}"
    out += f" --row-offset-px {args.row_offset_px:g}"
    out += f" --systematic {args.systematic}"
    return out + (" --whole-error" if args.whole_error else "")


def parser() -> argparse.ArgumentParser:
    ap = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    ap.add_argument("--lenses", nargs="+", default=["06mm", "08mm"])
    ap.add_argument("--seeds", type=int, default=20)
    ap.add_argument("--tilt-span-deg", type=float, default=5.0)
    ap.add_argument("--angle-deg", type=float, default=0.5)
    ap.add_argument("--row-offset-px", type=float, default=10.0, help="drawn in +-this")
    ap.add_argument("--stride", type=int, default=64)
    ap.add_argument("--systematic", type=int, default=3)
    ap.add_argument("--whole-error", action="store_true")
    ap.add_argument("--config", type=Path, default=ROOT / "config" / "config.yaml")
    ap.add_argument("--out", type=Path, default=None, help="results/benchmarks/REGION")
    ap.add_argument("--doc", type=Path, default=None, help="page whose marked section to write")
    ap.add_argument("--region", default=DOC_REGION, choices=docpages.HEAD_REGIONS)
    return ap


def main(argv: list[str] | None = None) -> int:
    args = parser().parse_args(sys.argv[1:] if argv is None else argv)
    out = args.out or ROOT / "results" / "benchmarks" / args.region
    simulation = linecal_config.load_config(args.config)["simulation"]
    # the smooth error in the allowance (the decision counts its shapes)
    settings = linefit.FitSettings(
        cross_validation=False, unstated_head="widen", systematic_pan_estimate=False
    )
    rows = []
    for lens in args.lenses:
        for seed in range(1, args.seeds + 1):
            rows.append(run_seed(simulation, lens, seed, args, settings))
            r = rows[-1]
            print(
                f"{lens} seed {seed}: freed {r.get('plain_psi_free')} / {r.get('drawn_psi_free')}"
                f", fx change {r.get('change_fx_px', math.nan):+.3f} predicted "
                f"{r.get('pred_drawn_fx_px', math.nan):+.3f}",
                flush=True,
            )
    out.mkdir(parents=True, exist_ok=True)
    head.write_csv(out / "sessions.csv", rows)
    text = summary(rows, args)
    (out / "summary.md").write_text(text)
    print(text)
    if args.doc is not None:
        docpages.write_block(args.doc, args.region, text)
    return 0


if __name__ == "__main__":
    from benchmarks import one_blas_thread

    one_blas_thread()
    raise SystemExit(main())
