"""Sessions of a pan-over-tilt head that session.yaml does not state (issue 22): the
warning, the answer of record and the bias the head model removes.

    .venv/bin/python -m benchmarks.unstated_head --lenses 08mm 16mm --seeds 20
    .venv/bin/python -m benchmarks.unstated_head --lenses 16mm-mount --mount --seeds 20
    .venv/bin/python -m benchmarks.unstated_head --summarise A.csv B.csv \
        --doc docs/benchmarks/accuracy.md

Per lens, tilt span and seed, the session of `benchmarks.head` (its draws: the head,
the smooth pan error, the observations at its edge noise), turntable.head left out
and its tilts logged (`head.without_head`, as `linecal.head.with_tilt` gives them):

- the warning: `linecal.head.tilt_warning` on its session.yaml and turntable.vnl;
- the answer of record as the workflow gives it (`record`): the fit with its
  split-half cross-validation and mrcal_fit unstated_head: widen, the paper block
  (`paper.solve_paper` on the sub-pixel reference edges, weighted as the workflow
  weighs them), through calibration.yaml's reader and `linecal.recommend`: its
  method (the path it took) and |error| / its stated sigma of fx and u0; beside it the
  same record without the widening (`unwidened`);
- the bias removed: the fit without the head minus the fit with it stated (no
  cross-validation), px and %.

With --mount the --lenses are catalog mounts: each session's record as above, and
the mount's joint result (`linefit.fit_mount`, widened by `with_unstated_head_mount`)
as the record of the mount. With --fallback (the sessions' records only) the record as where
neither the cone's fit nor its refit gives a result (`fallback`: the block without
the cone's values, `linecal.recommend._bounded`): its path, |error| / stated sigma,
the closed-form bound it was widened by (`linecal.headbound`) and that bound over
its answer's actual |error| (the head's bias and the rest: the cone's fit is no
measure of it, its own u0 several px off at 16 mm), and the plane fit's bias (its
`unstated_head_px`) over the bound, why the fit's result is not used; the
head-stated fit is then not run. From the command line
BLAS runs on one thread, as in the workflow's jobs (`benchmarks.one_blas_thread`).
Writes sessions.csv and summary.md into --out; --summarise CSV ..: the summary of
earlier runs' sessions.csv; --doc: that page's region `head-unstated`.
"""

from __future__ import annotations

import argparse
import csv
import math
import re
import sys
from dataclasses import replace
from pathlib import Path

import numpy as np

from benchmarks import docpages, methods, obsim
from benchmarks import head as head_bench
from benchmarks import sessions as bench_sessions
from linecal import config as linecal_config
from linecal import head, linefit, simulate
from linecal.errors import LinecalError
from linecal.headbound import HeadBound
from linecal.linefit.fit import unstated_head_failure
from linecal.workflow.steps import failed_fit_block

ROOT = Path(__file__).resolve().parents[1]
REGION = "head-unstated"
QUANTITIES = ("fx", "u0")


def session_data(simulation: dict, lens: str, index: int, args, head_spec: dict, rng):
    """(sim, edges, obs) of session `index` of `lens` on head `head_spec` (benchmarks.head's
    draws after the head: the smooth pan error, then the observations)."""
    spec, seeds = simulate.session_spec(simulation, lens, index)
    if args.stride:
        spec["turntable"]["sweep_stride_steps"] = args.stride
    spec["head"] = head_spec
    spec["turntable"] |= head_bench.draw_gear(rng, spec["turntable"]["accuracy_deg"], args.gear)
    sim = simulate.simulate_session(spec, seeds, make_image=False)
    edges, obs = obsim.observe(sim, head_bench.EDGE_NOISE_PX, rng)
    return sim, edges, obs


def _unwidened(fit_block: dict) -> dict:
    """The mrcal block without what the answer of record is widened by."""
    return {k: v for k, v in fit_block.items() if not k.startswith("unstated_head")}


def record_row(rec: dict, truth: dict, prefix: str) -> dict:
    """The record's method and |error| / stated sigma of fx and u0 (keys `prefix`_...)."""
    out = {f"{prefix}_method": rec["method"]}
    if rec["method"] == "none":
        return out
    for q in QUANTITIES:
        err = float(rec[f"{q}_px"]) - truth[f"{q}_px"]
        out[f"{prefix}_{q}_err_px"] = err
        out[f"{prefix}_{q}_sigma_px"] = float(rec[f"{q}_sigma_px"])
        out[f"{prefix}_{q}_abs_z"] = abs(err) / float(rec[f"{q}_sigma_px"])
    return out


def fallback_row(block: dict, pb, meta: dict, truth: dict) -> dict:
    """The record where the cone has no result (module docstring, --fallback): keys
    `fallback_`..."""
    stripped = ("unstated_head_cone_px", "unstated_head_px")
    bare = {k: v for k, v in block.items() if k not in stripped}
    rec = methods.answer_of_record(bare, pb, meta)
    row = record_row(rec, truth, "fallback")
    bound = block.get("unstated_head_bound")
    if not bound:
        return row
    pixels = int(meta["sensor"]["pixels"])
    at_truth = HeadBound(**bound).bias_px(truth["fx_px"], truth["u0_px"], pixels)
    for q in QUANTITIES:  # the plane fit's bias (the cone's fit minus it) over the bound
        bias = block.get("unstated_head_px", {}).get(q)
        if bias is not None:
            row[f"fallback_fit_bias_over_bound_{q}"] = bias / at_truth[q]
    if rec["method"] == "none":
        return row
    px = HeadBound(**bound).bias_px(rec["fx_px"], rec["u0_px"], pixels)
    for q in QUANTITIES:
        row[f"fallback_bound_{q}_px"] = px[q]
        err = abs(row[f"fallback_{q}_err_px"])
        row[f"fallback_bound_over_error_{q}"] = px[q] / err if err > 0 else math.inf
    return row


def session_row(sim, edges: dict, obs: dict, settings, fallback: bool = False) -> dict:
    """One session's row (module docstring)."""
    truth = sim.truth["intrinsics"]
    stated_meta = bench_sessions.session_meta(sim)  # as read: with sensor.image_center_px
    meta, o = head_bench.without_head(stated_meta, obs)
    row = {"warned": head.tilt_warning(meta, sim.turntable) is not None}
    row["tilt_in_obs"] = "tilt_deg" in o
    try:
        fit = linefit.fit_session(o, meta, settings)
        block = fit.to_dict()
    except LinecalError as e:  # the block fit_mrcal writes, with the cone and the bound
        fit, row["fit_error"] = None, e.problem
        block = failed_fit_block(e, settings.lensmodel, unstated_head_failure(o, meta, settings))
    row["fit_converged"] = bool(block.get("converged"))
    row["cv_ok"] = (block.get("cross_validation") or {}).get("ok")
    if fit is not None:
        row |= {f"bias_{q}_px": fit.unstated_head_px.get(q, math.nan) for q in QUANTITIES}
        row |= {f"today_{q}_err_px": fit.values[q] - truth[f"{q}_px"] for q in QUANTITIES}
    pb = methods.paper_block(edges, meta, head_bench.EDGE_NOISE_PX)
    row["paper_converged"] = bool(pb[0].get("converged"))
    row |= record_row(methods.answer_of_record(block, pb, meta), truth, "rec")
    row |= record_row(methods.answer_of_record(_unwidened(block), pb, meta), truth, "unwidened")
    if fallback:  # the cone's fit and refit as if they gave no result
        return row | fallback_row(block, pb, meta, truth)
    try:  # the head stated: what its model removes
        stated = linefit.fit_session(obs, stated_meta, replace(settings, cross_validation=False))
        if stated.converged:
            row |= {f"head_{q}_err_px": stated.values[q] - truth[f"{q}_px"] for q in QUANTITIES}
    except LinecalError:
        pass
    if "today_fx_err_px" in row and "head_fx_err_px" in row:
        for q in QUANTITIES:
            row[f"removed_{q}_px"] = row[f"today_{q}_err_px"] - row[f"head_{q}_err_px"]
        row["removed_fx_pct"] = 100 * row["removed_fx_px"] / truth["fx_px"]
    return row


def mount_row(items: list, settings) -> dict:
    """The mount's joint result without its head (`linefit.fit_mount`): |error| / its
    stated (widened) sigma of fx and u0, and the bias it was widened by."""
    truth = items[0][0].truth["intrinsics"]
    sessions, warned = [], True
    for sim, _, obs in items:
        meta, o = head_bench.without_head(bench_sessions.session_meta(sim), obs)
        sessions.append((o, meta))
        warned &= head.tilt_warning(meta, sim.turntable) is not None
    row = {"warned": warned}
    try:
        fit = linefit.fit_mount(sessions, replace(settings, cross_validation=False))
    except LinecalError as e:
        return row | {"rec_method": "none", "fit_error": e.problem}
    block = fit.to_dict()
    row["fit_converged"] = bool(block["converged"])
    row["rec_method"] = "mount" if fit.unstated_head_px else "mount (not widened)"
    for q in QUANTITIES:
        err = float(block[f"{q}_px"]) - truth[f"{q}_px"]
        row[f"rec_{q}_err_px"] = err
        row[f"rec_{q}_sigma_px"] = float(block[f"{q}_sigma_px"])
        row[f"rec_{q}_abs_z"] = abs(err) / float(block[f"{q}_sigma_px"])
        row[f"unwidened_{q}_abs_z"] = abs(err) / float(fit.sigmas[q])
        row[f"bias_{q}_px"] = fit.unstated_head_px.get(q, math.nan)
    row["unwidened_method"] = "mount"
    return row


def run(args) -> list[dict]:
    simulation = linecal_config.load_config(args.config)["simulation"]
    settings = linefit.FitSettings(cross_validation=True, unstated_head="widen")
    rows = []
    for lens in args.lenses:
        n = 1
        if args.mount:
            mount = simulation["catalog"][lens]["mount"]
            n = int(mount.get("sessions_per_mount", len(mount["distances_mm"])))
        for span in args.tilt_span_deg:
            for seed in range(1, args.seeds + 1):
                rng = np.random.default_rng([seed, 22])
                hs = head_bench.draw_head(rng, span, args.angle_deg, args.row_offset_px)
                base = {"lens": lens, "tilt_span_deg": span, "seed": seed}
                items = []
                for index in range(n * (seed - 1) + 1, n * seed + 1):
                    sim, edges, obs = session_data(simulation, lens, index, args, hs, rng)
                    items.append((sim, edges, obs))
                    distance = sim.meta["board"].get("distance_mm")
                    rows.append(
                        base
                        | {"record": "session", "distance_mm": distance}
                        | session_row(sim, edges, obs, settings, args.fallback)
                    )
                    _say(rows[-1])
                if args.mount and not args.fallback:  # --fallback: the sessions' records
                    rows.append(base | {"record": "mount"} | mount_row(items, settings))
                    _say(rows[-1])
    return rows


def _say(r: dict) -> None:
    z = {k: r.get(k, math.nan) for k in ("rec_fx_abs_z", "rec_u0_abs_z")}
    z |= {k: r.get(k, math.nan) for k in ("unwidened_fx_abs_z", "unwidened_u0_abs_z")}
    print(
        f"{r['lens']} +-{r['tilt_span_deg']:g} seed {r['seed']} {r['record']}: warned "
        f"{r.get('warned')}, {r.get('rec_method')}, |z| fx {z['rec_fx_abs_z']:.2f} u0 "
        f"{z['rec_u0_abs_z']:.2f} (unwidened {z['unwidened_fx_abs_z']:.1f}, "
        f"{z['unwidened_u0_abs_z']:.1f})",
        flush=True,
    )


def _max_rms(z: np.ndarray) -> str:
    """A summary cell of |z| values: "max, rms", or "-" where there are none."""
    return f"{z.max():.2f}, {math.sqrt(np.mean(z**2)):.2f}" if z.size else "-"


def _values(rows, key) -> np.ndarray:
    v = np.array([float(r[key]) for r in rows if r.get(key) not in (None, "")], dtype=float)
    return v[np.isfinite(v)]


def path_of(r: dict) -> str:
    """Which path of `linecal.recommend` a row's record took: `fit` (its halves agree),
    `fit+halves` (widened by its halves' difference), `paper` (the fit's halves disagree,
    the paper agrees with it), `paper/no fit` (the fit gave no result), `mount`, `none`."""
    method = r.get("rec_method", "none")
    converged = r.get("fit_converged") in (True, "True")
    if method == "mrcal":
        return "fit" if r.get("cv_ok") in (True, "True") else "fit+halves"
    if method == "paper":
        return "paper" if converged else "paper/no fit"
    return method


def _widening(r: dict, q: str) -> float:
    """What the record's sigma of `q` was widened by (px): sqrt(stated^2 - unwidened^2)
    where the row has both, else the bias it reports (a mount's: its widening)."""
    try:
        stated, bare = float(r[f"rec_{q}_sigma_px"]), float(r[f"unwidened_{q}_sigma_px"])
        return math.sqrt(max(stated**2 - bare**2, 0.0))
    except (KeyError, TypeError, ValueError):
        return float(r.get(f"bias_{q}_px", math.nan))


def _key(r: dict) -> tuple:
    """(lens, stride, tilt span, record) of a row: a table line of the summary."""
    stride = re.search(r"--stride (\d+)", r.get("command", ""))
    stride = stride.group(1) if stride else "the catalog's"
    return r["lens"], stride, float(r["tilt_span_deg"]), _kind(r)


def _kind(r: dict) -> str:
    """A row's record as the summary groups it: `session` (a mount's: at its distance),
    or `mount`."""
    if r["record"] == "session" and r.get("lens", "").endswith("-mount"):
        return f"session at {float(r['distance_mm']):g} mm"
    return r["record"]


def summary(rows: list[dict], command: str) -> str:
    """summary.md: per lens, tilt span and record kind (module docstring)."""
    out = [
        f"pan_over_tilt sessions with `turntable.head` left out, their tilts logged "
        f"(`python -m benchmarks.unstated_head {command}`; the sessions of "
        "`benchmarks/head.py`: the reading's zero, pitch and roll uniform in +-0.5 deg, the "
        "row 10 px off at most, a smooth pan error of 1 x accuracy_deg, 0.03 px edge "
        "noise). record: the answer of record (`linecal.recommend`, the fit with its "
        "split-half cross-validation and the paper block; mount: the joint fit; its path: "
        "fit, fit+halves: the fit (its halves agree; widened by their difference), paper: "
        "the paper agreeing with the fit, paper/no fit: the fit gave no result); |z| = "
        "|error| / its stated sigma; unwidened: the same record without the unstated "
        "head's widening; bias removed: the fit without the head minus the fit with it.",
        "",
        "| lens | stride | tilt span (deg) | record | sessions | warned "
        "| paths (`path_of`): count (max abs z fx, u0) | fx abs z: max, rms | u0 abs z: max, rms "
        "| unwidened max abs z: fx, u0 | mean widening of the record: fx, u0 px "
        "| mean bias removed: fx px (%), u0 px |",
        "| --- | --- | --- | --- | --- | --- | --- | --- | --- | --- | --- | --- |",
    ]
    forced = [r for r in rows if "fallback_method" in r]
    rows = [r for r in rows if "--fallback" not in r.get("command", "")]
    keys = dict.fromkeys(_key(r) for r in rows)
    for key in keys:
        lens, stride, span, kind = key
        sel = [r for r in rows if _key(r) == key]
        warned = sum(1 for r in sel if r.get("warned") in (True, "True"))
        paths = []
        for method in sorted({path_of(r) for r in sel}):
            on = [r for r in sel if path_of(r) == method]
            z = [_values(on, f"rec_{q}_abs_z") for q in QUANTITIES]
            zs = ", ".join(f"{v.max():.2f}" if v.size else "-" for v in z)
            paths.append(f"{method}: {len(on)} ({zs})")
        cells = [_max_rms(_values(sel, f"rec_{q}_abs_z")) for q in QUANTITIES]
        unw = [_values(sel, f"unwidened_{q}_abs_z") for q in QUANTITIES]
        unw_cell = ", ".join(f"{v.max():.1f}" if v.size else "-" for v in unw)
        widening = [np.array([_widening(r, q) for r in sel]) for q in QUANTITIES]
        widening = [v[np.isfinite(v)] for v in widening]
        widen_cell = ", ".join(f"{v.mean():.3g}" if v.size else "-" for v in widening)
        rf, rp, ru = (_values(sel, k) for k in ("removed_fx_px", "removed_fx_pct", "removed_u0_px"))
        removed = f"{rf.mean():+.3g} ({rp.mean():+.3g} %), {ru.mean():+.3g}" if rf.size else "-"
        out.append(
            f"| {lens} | {stride} | {span:g} | {kind} | {len(sel)} | {warned} of {len(sel)} "
            f"| {'; '.join(paths)} | {cells[0]} | {cells[1]} | {unw_cell} | {widen_cell} "
            f"| {removed} |"
        )
    return "\n".join(out + (fallback_summary(forced) if forced else [])) + "\n"


def fallback_summary(rows: list[dict]) -> list[str]:
    """The summary's lines of the --fallback rows: the record as where neither the
    cone's fit nor its refit gives a result (module docstring)."""
    out = [
        "",
        "The record as where neither the cone's fit nor its refit gives a result "
        "(`--fallback`: the same sessions, the block without the cone's values): the fit's "
        "result not used, the paper's widened for the offset and by the closed-form bound "
        "of the tilts (`linecal.headbound`), or none. bound / error: that bound over the "
        "answer's actual |error| (the head's bias and the rest); the fit's bias / bound: "
        "the plane fit's bias (|its value - the cone's fit|) over the same bound, why its "
        "result is not used.",
        "",
        "| lens | stride | tilt span (deg) | record | sessions | paths: count "
        "| fx abs z: max, rms "
        "| u0 abs z: max, rms | mean bound: fx, u0 px | bound / error fx: min, median "
        "| bound / error u0: min, median | the fit's bias / bound: max fx, u0 |",
        "| --- | --- | --- | --- | --- | --- | --- | --- | --- | --- | --- | --- |",
    ]
    for key in dict.fromkeys(_key(r) for r in rows):
        lens, stride, span, kind = key
        sel = [r for r in rows if _key(r) == key]
        methods_cell = "; ".join(
            f"{m}: {sum(1 for r in sel if r['fallback_method'] == m)}"
            for m in sorted({r["fallback_method"] for r in sel})
        )
        cells = [_max_rms(_values(sel, f"fallback_{q}_abs_z")) for q in QUANTITIES]
        bound = [_values(sel, f"fallback_bound_{q}_px") for q in QUANTITIES]
        bound_cell = ", ".join(f"{v.mean():.3g}" if v.size else "-" for v in bound)
        ratio = [_values(sel, f"fallback_bound_over_error_{q}") for q in QUANTITIES]
        ratio_cells = [f"{v.min():.2g}, {np.median(v):.2g}" if v.size else "-" for v in ratio]
        fit = [_values(sel, f"fallback_fit_bias_over_bound_{q}") for q in QUANTITIES]
        fit_cell = ", ".join(f"{v.max():.2g}" if v.size else "-" for v in fit)
        out.append(
            f"| {lens} | {stride} | {span:g} | {kind} | {len(sel)} | {methods_cell} | {cells[0]} "
            f"| {cells[1]} | {bound_cell} | {ratio_cells[0]} | {ratio_cells[1]} | {fit_cell} |"
        )
    return out


def read_csv(path: Path) -> list[dict]:
    with path.open(newline="") as f:
        return [{k: v for k, v in r.items() if v != ""} for r in csv.DictReader(f)]


def parser() -> argparse.ArgumentParser:
    ap = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    ap.add_argument("--lenses", nargs="+", default=["06mm", "08mm", "16mm", "35mm"])
    ap.add_argument("--seeds", type=int, default=20)
    ap.add_argument("--tilt-span-deg", type=float, nargs="+", default=[2.0, 5.0])
    ap.add_argument("--angle-deg", type=float, default=0.5)
    ap.add_argument("--row-offset-px", type=float, default=10.0)
    ap.add_argument("--gear", type=float, default=1.0)
    ap.add_argument("--stride", type=int, default=None, help="pan steps per capture")
    ap.add_argument("--mount", action="store_true", help="--lenses are mounts")
    ap.add_argument(
        "--fallback", action="store_true", help="also the record as if the cone had no result"
    )
    ap.add_argument("--config", type=Path, default=ROOT / "config" / "config.yaml")
    ap.add_argument("--out", type=Path, default=None, help="results/benchmarks/" + REGION)
    ap.add_argument("--summarise", type=Path, nargs="+", default=None)
    ap.add_argument("--doc", type=Path, default=None, help="page whose region to write")
    return ap


def command(args) -> str:
    out = f"--lenses {' '.join(args.lenses)} --seeds {args.seeds} --tilt-span-deg "
    out += " ".join(f"{x:g}" for x in args.tilt_span_deg)
    out += f" --stride {args.stride}" if args.stride else ""
    return out + (" --mount" if args.mount else "") + (" --fallback" if args.fallback else "")


def main(argv: list[str] | None = None) -> int:
    args = parser().parse_args(sys.argv[1:] if argv is None else argv)
    out = args.out or ROOT / "results" / "benchmarks" / REGION
    out.mkdir(parents=True, exist_ok=True)
    if args.summarise:
        rows = [r for p in args.summarise for r in read_csv(p)]
        lines = [next(iter(read_csv(p)), {}).get("command", "") for p in args.summarise]
        text = summary(rows, "; ".join(dict.fromkeys(lines)))
    else:
        rows = [r | {"command": command(args)} for r in run(args)]
        head_bench.write_csv(out / "sessions.csv", rows)
        text = summary(rows, command(args))
    (out / "summary.md").write_text(text)
    print(text)
    if args.doc is not None:
        docpages.write_block(args.doc, REGION, text)
    return 0


if __name__ == "__main__":
    from benchmarks import one_blas_thread

    one_blas_thread()  # as the workflow's jobs: one BLAS thread
    raise SystemExit(main())
