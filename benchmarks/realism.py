"""Randomised realism suite (issue 20): the answer of record on sessions of random rigs.

    .venv/bin/python -m benchmarks.realism --observed 200 --rendered 40 --jobs 2
    make bench-realism        # the same, then its summary into docs/benchmarks/accuracy.md

Every seed draws its own rig from what real rigs vary (`draw_conditions`): the
lens (the catalog's 6, 8, 16, 25 and 35 mm and a 4 mm lens with strong barrel
distortion), blur 0.5-2.5 px, vignetting and an illumination gradient, contrast
down to 0.25 / 0.55 reflectance, an 8-16-bit ADC, PRNU, lamp flicker, strides
1-16 steps, sweeps up, down or alternating, board yaw and distance, a
projection centre off the pan axis, a non-default image centre u_m, encoder
noise and a periodic gear error, dropped frames and a gap per sweep.

Two kinds of session, each through the workflow's own stage functions
(`linecal.workflow.chain.stage_work`, the calls the rules make) so that what
is judged is the answer of record of calibration.yaml:

- observation-level: the simulator's exact edge positions plus Gaussian edge
  noise (`benchmarks.obsim.observe`; no image, tracking without error),
  then the paper's solver, the fit and the recommendation;
- rendered: the simulator's captures, written as a session, then the edge stage
  too; each track is checked against the simulator's exact edge positions (a
  track whose observations are nearest different true edges swapped).

Per session, the error of the recommended fx and u0 against the truth in px
and in the answer's own stated sigma (z). The property: |z| <= 3 in at least
99 % of the sessions with an answer, never beyond 5; `method: none` states no
value (counted apart). Writes sessions.csv (every session, its conditions) and
summary.md (the property, the worst cases) into --out; with --doc, summary.md
replaces that page's generated region `realism` (benchmarks.docpages, as make docs).
"""

from __future__ import annotations

import argparse
import copy
import csv
import logging
import math
import multiprocessing
import shutil
import sys
import tempfile
import time
from pathlib import Path

import numpy as np
import yaml

from benchmarks import docpages, obsim
from linecal import config as linecal_config
from linecal import session, simulate, vnlog
from linecal.errors import LinecalError
from linecal.workflow import chain, steps

ROOT = Path(__file__).resolve().parents[1]
# A short lens with strong barrel distortion (not in the workflow's catalog): 4 mm on the
# default 3.2 um sensor, 60 deg field, 10 % barrel at the field's edge.
STRONG_LENS = {
    "label": "4mm-strong",
    "nominal_focal_length_mm": 4,
    "fx_px": 1262.0,
    "u0_px": 742.0,
    "k1": -0.30,
    "k2": 0.08,
    "distance_mm": 400,
    "sweep_stride_steps": 4,
}
LENSES = ("04mm-strong", "06mm", "08mm", "16mm", "25mm", "35mm")
DOC_REGION = "realism"  # its generated region of the --doc page (benchmarks.docpages)


def draw_conditions(seed: int, rendered: bool) -> dict:
    """One rig, drawn from `seed` alone (the module docstring lists what varies)."""
    rng = np.random.default_rng([20, seed, int(rendered)])
    adc = int(rng.choice([8, 10, 12, 16]))
    lens = str(rng.choice(LENSES))
    # fine strides at short lenses make 15-20k captures a session: the rendered sessions
    # keep to 2-16 steps there (observation-level sessions take any)
    strides = (
        [1, 2, 4, 8, 12, 16] if not rendered or lens in ("25mm", "35mm") else [2, 4, 8, 12, 16]
    )
    return {
        "seed": seed,
        "kind": "rendered" if rendered else "observed",
        "lens": lens,
        "stride_steps": int(rng.choice(strides)),
        "direction": str(rng.choice(["up", "down", "alternate"])),
        "drop_fraction": float(rng.uniform(0.0, 0.05)),
        "gap_steps": int(rng.choice([0, 30, 60, 120])),
        "blur_sigma_px": float(rng.uniform(0.5, 2.5)),
        "vignetting_power": float(rng.uniform(0.0, 6.0)),
        "illumination_slope": float(rng.uniform(0.0, 0.15)),
        "illumination_curvature": float(rng.uniform(0.0, 0.2)),
        "white_level": float(rng.uniform(0.45, 0.85)),
        "black_ratio": float(rng.uniform(0.05, 0.25 / 0.55)),
        "adc_bits": adc,
        "png_bits": 8 if adc == 8 else 16,
        "prnu_pct": float(rng.uniform(0.0, 2.0)),
        "flicker_pct": float(rng.uniform(0.0, 1.0)),
        "full_well_e": float(rng.uniform(5000, 20000)),
        "read_noise_e": float(rng.uniform(2.0, 15.0)),
        "board_yaw_deg": float(rng.uniform(-3.0, 3.0)),
        "distance_scale": float(rng.uniform(0.7, 1.5)),
        "offset_x_mm": float(rng.uniform(-2.0, 2.0)),
        "offset_z_mm": float(rng.choice([0.0, rng.uniform(0.0, 12.0)])),
        "u_m_shift_px": float(rng.choice([0.0, rng.uniform(-40.0, 40.0)])),
        "accuracy_deg": float(rng.uniform(0.0001, 0.001)),
        "periodic_amplitude_deg": float(rng.choice([0.0, rng.uniform(0.0, 0.001)])),
        "periodic_period_deg": float(rng.uniform(1.0, 10.0)),
        "edge_noise_px": float(rng.uniform(0.01, 0.1)),
    }


def session_spec(simulation: dict, cond: dict):
    """(spec, seeds) of the built-in simulator for `cond`."""
    sim_cfg = copy.deepcopy(simulation)
    sim_cfg["catalog"]["04mm-strong"] = dict(STRONG_LENS)
    spec, seeds = simulate.session_spec(sim_cfg, cond["lens"], 1000 + cond["seed"])
    spec["turntable"].update(
        sweep_stride_steps=cond["stride_steps"],
        accuracy_deg=cond["accuracy_deg"],
        periodic_amplitude_deg=cond["periodic_amplitude_deg"],
        periodic_period_deg=cond["periodic_period_deg"],
    )
    im = spec["imaging"]
    for k in (
        "blur_sigma_px",
        "vignetting_power",
        "illumination_slope",
        "illumination_curvature",
        "white_level",
        "black_ratio",
        "adc_bits",
        "png_bits",
        "prnu_pct",
        "flicker_pct",
        "full_well_e",
        "read_noise_e",
    ):
        im[k] = cond[k]
    geo = spec["geometry"]
    geo["board_yaw_deg"] = cond["board_yaw_deg"]
    geo["distance_mm"] = float(geo["distance_mm"]) * cond["distance_scale"]
    geo["axis_offset_mm"] = [cond["offset_x_mm"], cond["offset_z_mm"]]
    pixels = int(spec["sensor"]["pixels"])
    if cond["u_m_shift_px"]:
        spec["sensor"]["image_center_px"] = (pixels - 1) / 2 + cond["u_m_shift_px"]
    spec["session_id"] = f"s{cond['seed']:03d}"
    return spec, seeds


def rig_effects(sim, cond: dict, rng: np.random.Generator):
    """The captures a real rig writes: frames dropped at random and in one gap per sweep
    (never the reference), sweeps in the drawn direction. Returns (sim with image,
    turntable and sweeps of the kept captures, kept: per stripe, for each of its rows in
    file order, its capture's index in the new sweep)."""
    tt = sim.turntable
    step = float(sim.meta["turntable"]["step_deg"])
    kept_per_stripe, rows = [], []
    sweeps = []
    for k, sw in enumerate(sim.sweeps):
        stripe = k + 1
        first = int(np.flatnonzero(tt["stripe"] == stripe)[0])
        n = sw["reading_deg"].size
        keep = rng.uniform(size=n) >= cond["drop_fraction"]
        if cond["gap_steps"]:
            r = sw["reading_deg"]
            start = rng.uniform(r[1:].min(), r[1:].max())
            keep &= ~((r >= start) & (r < start + cond["gap_steps"] * step))
        keep[0] = True
        idx = np.flatnonzero(keep)  # pan order, the reference first
        sweep_idx = idx[1:]
        down = cond["direction"] == "down" or (cond["direction"] == "alternate" and k % 2)
        order = np.r_[0, sweep_idx[::-1] if down else sweep_idx]
        kept_per_stripe.append(np.searchsorted(idx, order))  # file order -> kept sweep index
        rows.append(first + order)
        sweeps.append(
            {
                **sw,
                **{key: sw[key][idx] for key in ("u_true_px", "ahead", "reading_deg", "phys_deg")},
            }
        )
    rows = np.concatenate(rows)
    turntable = {key: np.asarray(v)[rows] for key, v in tt.items()}
    turntable["row"] = np.arange(rows.size)
    image = None if sim.image is None else sim.image[rows]
    new = simulate.SimulatedSession(
        sim.meta, image, turntable, sim.truth, sweeps, sim.flat, sim.dark
    )
    return new, kept_per_stripe


def swapped_tracks(sim, kept, results: Path) -> tuple[int, int]:
    """(tracks whose observations are nearest different true edges, tracks): each
    observation's true edge is the simulator's exact position nearest it, in its
    capture (rows of the kept captures, in file order)."""
    obs = vnlog.read_numeric(results / "observations.vnl.gz", ["row", "stripe", "edge", "u_px"])
    truth_rows = []
    for k, order in enumerate(kept):
        truth_rows.append(sim.sweeps[k]["u_true_px"][order])
    u_true = np.concatenate(
        [
            np.pad(
                t,
                ((0, 0), (0, max(x.shape[1] for x in truth_rows) - t.shape[1])),
                constant_values=np.nan,
            )
            for t in truth_rows
        ]
    )
    row = obs["row"].astype(int)
    d = np.abs(u_true[row] - obs["u_px"][:, None])
    nearest = np.nanargmin(np.where(np.isfinite(d), d, np.inf), axis=1)
    key = obs["stripe"].astype(np.int64) * 100_000 + obs["edge"].astype(np.int64)
    swapped = 0
    tracks = np.unique(key)
    for t in tracks:
        if np.unique(nearest[key == t]).size > 1:
            swapped += 1
    return swapped, int(tracks.size)


def _settings(cfg: dict) -> dict:
    return {k: cfg[k] for k in ("edges", "paper_solver", "paper_edges", "mrcal_fit")}


def _write_observed(out: Path, sim, cond: dict, rng) -> None:
    """edges.vnl and observations.vnl.gz of an observation-level session (obsim)."""
    edges, obs = obsim.observe(sim, cond["edge_noise_px"], rng)
    out.mkdir(parents=True, exist_ok=True)
    (out / "edges.vnl").write_text(vnlog.format_table(edges, steps.EDGE_FORMATS, ["obsim"]))
    text = vnlog.format_table(obs, steps.OBS_FORMATS, ["obsim"])
    (out / "observations.vnl.gz").write_bytes(vnlog.encode(text, out / "observations.vnl.gz"))


def run_session(task) -> dict:
    """One session of the suite: its conditions and the answer of record's errors."""
    cond, cfg, scratch = task
    logging.getLogger("linecal").setLevel(logging.ERROR)
    t0 = time.perf_counter()
    row = dict(cond)
    work = Path(scratch) / f"{cond['kind']}-{cond['seed']:03d}"
    shutil.rmtree(work, ignore_errors=True)
    data, results = work / "data", work / "results"
    data.mkdir(parents=True)
    rendered = cond["kind"] == "rendered"
    try:
        spec, seeds = session_spec(cfg["simulation"], cond)
        sim = simulate.simulate_session(spec, seeds, make_image=rendered)
        rng = np.random.default_rng(seeds.spawn(2)[1])
        sim, kept = rig_effects(sim, cond, rng)
        # session.yaml states the turntable's accuracy as a datasheet does: its whole error
        # (random and periodic, RMS), not the random part alone
        total = math.hypot(cond["accuracy_deg"], cond["periodic_amplitude_deg"] / math.sqrt(2))
        sim.meta["turntable"]["accuracy_deg"] = float(f"{total:.3g}")
        image = sim.image if rendered else np.zeros((1, sim.meta["sensor"]["pixels"]), np.uint8)
        session.write_session(data, sim.meta, image, sim.turntable, sim.truth)
        inputs = {
            n: data / f
            for n, f in (
                ("session_yaml", "session.yaml"),
                ("captures", "captures.png"),
                ("turntable", "turntable.vnl"),
            )
        }
        names = dict(
            edges="edges.vnl",
            observations="observations.vnl.gz",
            paper="paper.yaml",
            mrcal="mrcal.yaml",
            residuals="residuals.vnl.gz",
            calibration="calibration.yaml",
            model="camera.cameramodel",
            certificate="certificate.html",
        )
        outputs = {k: results / v for k, v in names.items()}
        results.mkdir(parents=True)
        work_of = chain.stage_work(inputs, outputs, _settings(cfg), f"realism/{work.name}")
        if rendered:
            work_of["extract_edges"]()
        else:
            _write_observed(results, sim, cond, rng)
        for stage in ("solve_paper", "fit_mrcal", "calibration"):
            work_of[stage]()
        doc = yaml.load(outputs["calibration"].read_text(), yaml.CSafeLoader)
        row |= _errors(doc, sim.truth)
        if rendered:
            row["swapped_tracks"], row["tracks"] = swapped_tracks(sim, kept, results)
        row["failure"] = ""
    except LinecalError as e:
        row |= {"method": "failed", "failure": f"{e.problem}"}
    row["runtime_s"] = time.perf_counter() - t0
    shutil.rmtree(work, ignore_errors=True)
    return row


def _errors(doc: dict, truth: dict) -> dict:
    """Errors against the truth: the answer of record's (px and z), each method's (px)."""
    intr = truth["intrinsics"]  # the simulator's truth.yaml
    true = {"fx": float(intr["fx_px"]), "u0": float(intr["u0_px"])}
    rec = doc["recommended"]
    out = {"method": rec["method"], "reason": rec["reason"]}
    for q in ("fx", "u0"):
        v, s = rec.get(f"{q}_px"), rec.get(f"{q}_sigma_px")
        err = v - true[q] if v is not None else math.nan
        out[f"{q}_err_px"] = err
        out[f"{q}_sigma_px"] = s if s is not None else math.nan
        out[f"{q}_z"] = err / s if s else math.nan
        for block in ("paper", "mrcal"):
            b = doc.get(block) or {}
            val = b.get(f"{q}_px") if b.get("converged") else None
            out[f"{block}_{q}_err_px"] = val - true[q] if val is not None else math.nan
    return out


def write_csv(path: Path, rows: list[dict]) -> None:
    keys = list(rows[0])
    for r in rows:
        keys += [k for k in r if k not in keys]
    with path.open("w", newline="") as f:
        w = csv.DictWriter(f, fieldnames=keys)
        w.writeheader()
        for r in rows:
            w.writerow({k: (f"{v:.6g}" if isinstance(v, float) else v) for k, v in r.items()})


def summary(rows: list[dict], argv: list[str], wall_s: float, note: str = "") -> str:
    """summary.md: the property per kind and overall, the worst cases."""
    lines = [
        "## Randomised realism suite (issue 20): measured",
        "",
        f"`python -m benchmarks.realism {' '.join(argv)}`, {time.strftime('%Y-%m-%d')}, "
        f"{wall_s / 60:.1f} min wall. Every number below is from results/benchmarks/realism/"
        "sessions.csv of that run (the conditions of each session are there)."
        + (f" {note}" if note else ""),
        "",
        "| sessions | answered | within 3 sigma | beyond 5 sigma | method none | failed | "
        "tracks swapped (rendered) |",
        "| --- | --- | --- | --- | --- | --- | --- |",
    ]
    for kind in ("observed", "rendered", "all"):
        sel = [r for r in rows if kind == "all" or r["kind"] == kind]
        if not sel:
            continue
        answered = [r for r in sel if r.get("method") in ("mrcal", "paper")]
        z = np.array([max(abs(r["fx_z"]), abs(r["u0_z"])) for r in answered])
        within = int(np.sum(z <= 3))
        beyond = int(np.sum(z > 5))
        none = sum(r.get("method") == "none" for r in sel)
        failed = sum(r.get("method") == "failed" for r in sel)
        rend = [r for r in sel if r["kind"] == "rendered" and "swapped_tracks" in r]
        swaps = (
            f"{sum(r['swapped_tracks'] for r in rend)} of {sum(r['tracks'] for r in rend)}"
            if rend
            else "-"
        )
        share = f"{within} ({100 * within / len(answered):.1f} %)" if answered else "-"
        lines.append(
            f"| {kind} {len(sel)} | {len(answered)} | {share} | {beyond} | {none} | {failed} | "
            f"{swaps} |"
        )
    answered = [r for r in rows if r.get("method") in ("mrcal", "paper")]
    worst = sorted(answered, key=lambda r: -max(abs(r["fx_z"]), abs(r["u0_z"])))[:8]
    lines += [
        "",
        "Worst cases (largest |z| of fx or u0 against the answer's own sigma):",
        "",
        "| kind | seed | lens | stride | method | fx err px (z) | u0 err px (z) | conditions |",
        "| --- | --- | --- | --- | --- | --- | --- | --- |",
    ]
    for r in worst:
        cond = (
            f"blur {r['blur_sigma_px']:.1f}, black/white {r['black_ratio']:.2f}, "
            f"{r['adc_bits']}-bit, offset z {r['offset_z_mm']:.1f} mm, yaw "
            f"{r['board_yaw_deg']:.1f} deg, {r['direction']}, gap {r['gap_steps']}, "
            f"drop {100 * r['drop_fraction']:.1f} %, u_m {r['u_m_shift_px']:+.0f} px"
        )
        lines.append(
            f"| {r['kind']} | {r['seed']} | {r['lens']} | {r['stride_steps']} | {r['method']} | "
            f"{r['fx_err_px']:+.3f} ({r['fx_z']:+.1f}) | {r['u0_err_px']:+.3f} "
            f"({r['u0_z']:+.1f}) | {cond} |"
        )
    others = [r for r in rows if r.get("method") in ("none", "failed")]
    if others:
        lines += ["", "Sessions without an answer:", ""]
        lines += [
            f"- {r['kind']} {r['seed']} ({r['lens']}, stride {r['stride_steps']}): "
            f"{r['method']}: {r.get('failure') or r.get('reason')}"
            for r in others
        ]
    return "\n".join(lines) + "\n"


def read_csv(path: Path) -> list[dict]:
    """The rows of a sessions.csv `write_csv` wrote, numbers as numbers."""

    def value(v: str):
        for kind in (int, float):
            try:
                return kind(v)
            except ValueError:
                pass
        return v

    with path.open(newline="") as f:
        return [{k: value(v) for k, v in r.items()} for r in csv.DictReader(f)]


def main(argv: list[str] | None = None) -> int:
    argv = sys.argv[1:] if argv is None else argv
    ap = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    ap.add_argument("--observed", type=int, default=200)
    ap.add_argument("--rendered", type=int, default=40)
    ap.add_argument("--jobs", type=int, default=2)
    ap.add_argument("--out", type=Path, default=ROOT / "results" / "benchmarks" / "realism")
    ap.add_argument("--doc", type=Path, default=None, help="page whose marked section to write")
    ap.add_argument("--config", type=Path, default=ROOT / "config" / "config.yaml")
    ap.add_argument(
        "--from-csv",
        type=Path,
        nargs="+",
        default=None,
        help="no runs: the summary of these sessions.csv files (rows of one kind from one "
        "file each; a later file's kind replaces an earlier one's), with --wall-min",
    )
    ap.add_argument("--wall-min", type=float, default=math.nan)
    ap.add_argument("--note", default="", help="a sentence on how the rows were made")
    args = ap.parse_args(argv)
    if args.from_csv:
        by_kind: dict[str, list[dict]] = {}
        for path in args.from_csv:
            rows = read_csv(path)
            for kind in {r["kind"] for r in rows}:
                by_kind[kind] = [r for r in rows if r["kind"] == kind]
        rows = sorted(
            (r for k in by_kind.values() for r in k), key=lambda r: (r["kind"], r["seed"])
        )
        args.out.mkdir(parents=True, exist_ok=True)
        write_csv(args.out / "sessions.csv", rows)
        shown = ["--from-csv", *(str(p) for p in args.from_csv)]
        text = summary(rows, shown, args.wall_min * 60, args.note)
        (args.out / "summary.md").write_text(text)
        print(text)
        if args.doc is not None:
            docpages.write_block(args.doc, DOC_REGION, text)
        return 0
    cfg = linecal_config.load_config(args.config)
    args.out.mkdir(parents=True, exist_ok=True)
    t0 = time.perf_counter()
    with tempfile.TemporaryDirectory(prefix="linecal-realism-") as scratch:
        tasks = [(draw_conditions(s, True), cfg, scratch) for s in range(args.rendered)]
        tasks += [(draw_conditions(s, False), cfg, scratch) for s in range(args.observed)]
        rows = []
        with multiprocessing.get_context("spawn").Pool(args.jobs) as pool:
            for r in pool.imap_unordered(run_session, tasks):
                rows.append(r)
                z = max(abs(r.get("fx_z", math.nan)), abs(r.get("u0_z", math.nan)))
                print(
                    f"{len(rows)}/{len(tasks)} {r['kind']} {r['seed']} {r['lens']}: "
                    f"{r.get('method')} |z| {z:.2f} {r.get('failure', '')[:80]}",
                    flush=True,
                )
    rows.sort(key=lambda r: (r["kind"], r["seed"]))
    write_csv(args.out / "sessions.csv", rows)
    text = summary(rows, argv, time.perf_counter() - t0)
    (args.out / "summary.md").write_text(text)
    print(text)
    if args.doc is not None:
        docpages.write_block(args.doc, DOC_REGION, text)
    return 0


if __name__ == "__main__":
    sys.exit(main())
