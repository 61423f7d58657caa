"""The accuracy benchmark: the paper and the generalised fit on the same synthetic
sessions, against the truth and the Cramer-Rao bounds (issues 11 and 12).

    for sc in scenarios(bench):                       # the config's benchmarks.accuracy
        rows += run_scenario(simulation, bench, sc, settings)
    summary = summary.summarise(rows, pixel_pitch_um)  # one row per scenario and method

Scenarios (`benchmarks.design`): session scenarios (a lens of the simulator's
catalog, an edge-noise level, the projection centre's offset c_z in front of
the pan axis, the sweep stride), observation-level seeds
(`benchmarks.obsim`) and, at the baseline noise and offset, rendered seeds
through the edge stage for every lens x stride; fixed-pattern scenarios (a
camera PRNU shared by its sessions, rendered with flat/dark captures, edges
extracted raw and flat-field corrected); mount scenarios (one session per
board distance, each fitted on its own and the mount jointly). Each seed is a
complete simulator session (the default rig: ten stripes, the paper's 0.0129
deg turntable with 0.0003 deg random error).

Methods (`benchmarks.methods`, `benchmarks.mount`): `paper_published` (pixel edges,
nearest capture, the paper's rounds and stop rule), `paper_subpixel` (the paper
block: least squares of eq. 15 on sub-pixel edges, with its bound and its
sensitivity to a common crossing offset), `mrcal` (the fit from the tracked
edges alone, with its split-half cross-validation) and, on mounts,
`mrcal_mount` (the joint fit: skipped with its reason until linefit has it).
"""

from __future__ import annotations

import logging
import time
from collections.abc import Mapping, Sequence
from pathlib import Path

from benchmarks import summary as summ
from benchmarks.accuracy_figure import accuracy_figure
from benchmarks.design import HEAD_KINDS, Scenario, scenarios, seed_plan
from benchmarks.methods import SESSION_METHODS, BenchSettings, session_rows
from benchmarks.mount import JOINT_METHOD, joint_available, joint_row
from benchmarks.sessions import seed_sessions
from benchmarks.targets import targets
from linecal import config, linefit, paper, provenance, tableformat
from linecal import edges as edges_mod
from linecal.errors import LinecalError

LOG = logging.getLogger(__name__)
METHODS = (*SESSION_METHODS, JOINT_METHOD)


def scenario_columns(sc: Scenario, focal_mm: float) -> dict:
    """The columns every row of `sc` shares."""
    return {
        "scenario": sc.name,
        "kind": sc.kind,
        "lens": sc.lens,
        "focal_mm": focal_mm,
        "noise": sc.noise,
        "offset_mm": sc.offset_mm,
        "stride": sc.stride,
        "prnu_pct": sc.prnu_pct,
    }


def run_seed(
    simulation: Mapping,
    bench: Mapping,
    sc: Scenario,
    seed: int,
    rendered: bool = False,
    settings: BenchSettings | None = None,
) -> list[dict]:
    """The methods on every session of seed `seed` of `sc` (rendered: through the image
    and the edge stage), and on a mount the joint fit; one output row per method and
    session (`summary.ROW_COLUMNS`)."""
    st = settings or BenchSettings(u_sigma_px=float(bench["noise_px"][bench["baseline"]["noise"]]))
    sessions = seed_sessions(simulation, bench, sc, seed, rendered, st.edges)
    focal_mm = float(sessions[0].meta["nominal_focal_length_mm"])
    common = {**scenario_columns(sc, focal_mm), "seed": seed}
    rows = []
    for k, data in enumerate(sessions, start=1):
        session = k if sc.is_mount else 1
        rows += [{**common, **r, "session": session} for r in session_rows(data, st)]
    if sc.is_mount:
        rows.append({**common, **joint_row(sessions, st)})
    return [summ.output_row(r) for r in rows]


def run_scenario(simulation, bench, sc: Scenario, progress=None, settings=None) -> list[dict]:
    """Every seed of `sc` (`design.seed_plan`: observation-level, then rendered)."""
    rows = []
    for seed, rendered in seed_plan(sc, bench):
        t0, c0 = time.perf_counter(), time.process_time()
        rows += run_seed(simulation, bench, sc, seed, rendered, settings)
        if progress is not None:
            kind = "rendered" if rendered else "observations"
            progress(
                f"{sc.name} seed {seed} ({kind}): {time.perf_counter() - t0:.1f} s wall, "
                f"{time.process_time() - c0:.1f} s CPU"
            )
    return rows


# ------------------------------------------------------------------ files -----

SUMMARY_FORMATS = {
    c: "sig3"
    for c in summ.SUMMARY_COLUMNS
    if c.endswith(("_px", "_um", "_pct")) or "_over_" in c or c.endswith("_per_px")
}
SUMMARY_SHOWN = (  # the columns of summary.md (summary.csv has them all)
    "scenario",
    "data",
    "flat_field",
    "board_mm",
    "method",
    "converged",
    "used",
    "wrong",
    "cv_flagged",
    "fx_err_mean_px",
    "fx_err_sd_px",
    "fx_err_rms_pct",
    "u0_err_mean_px",
    "u0_err_sd_px",
    "distortion_err_max_px",
    "fx_sd_over_sigma",
    "u0_sd_over_sigma",
    "crb_fx_px",
    "fx_sd_over_crb",
    "u0_sd_over_crb",
    "u0_sd_over_crb_ls",
    "u0_per_px",
)
MOUNT_SHOWN = (
    "scenario",
    "data",
    "board_mm",
    "method",
    "runs",
    "used",
    "fx_err_sd_px",
    "fx_err_rms_px",
    "fx_err_rms_pct",
    "u0_err_sd_px",
    "u0_err_rms_px",
    "fx_sd_over_sigma",
    "crb_fx_px",
    "crb_u0_px",
    "fx_sd_over_crb",
    "u0_sd_over_crb",
)


def scenario_named(bench: Mapping, name: str) -> Scenario:
    """The scenario of the design `bench` called `name`, else a LinecalError."""
    known = {sc.name: sc for sc in scenarios(bench)}
    if name not in known:
        raise LinecalError(
            None,
            f"unknown scenario {name!r}",
            f"use one of {', '.join(known)} (config benchmarks.accuracy)",
        )
    return known[name]


def bench_settings(cfg: Mapping) -> BenchSettings:
    """The methods' settings from the validated workflow config."""
    bench = cfg["benchmarks"]["accuracy"]
    return BenchSettings(
        edges=config.settings(edges_mod.EdgeSettings, cfg.get("edges"), "edges"),
        solver=config.settings(paper.PaperSettings, cfg.get("paper_solver"), "paper_solver"),
        fit=config.settings(linefit.FitSettings, cfg.get("mrcal_fit"), "mrcal_fit"),
        u_sigma_px=float(bench["noise_px"][bench["baseline"]["noise"]]),
    )


def _config_record(cfg: Mapping) -> dict:
    keep = ("edges", "paper_solver", "mrcal_fit", "simulation")
    return {**{k: cfg.get(k) for k in keep}, "benchmarks_accuracy": cfg["benchmarks"]["accuracy"]}


def write_scenario(cfg: Mapping, name: str, out) -> None:
    """One scenario's CSV (one row per seed, session and method) with its provenance
    sidecar; cfg: the validated workflow config."""
    bench = cfg["benchmarks"]["accuracy"]
    sc = scenario_named(bench, name)
    rows = run_scenario(cfg["simulation"], bench, sc, LOG.info, bench_settings(cfg))
    tableformat.write_csv(out, summ.ROW_COLUMNS, rows)
    provenance.write_sidecar(out, provenance.record("bench_accuracy", {}, _config_record(cfg)))
    LOG.info("wrote %s (%d rows)", out, len(rows))


def head_context(cfg: Mapping) -> tuple[dict[str, float], dict[str, float]]:
    """({head scenario: its tilt span, deg}, {lens: true fx, px}) for `summary.head_table`."""
    bench, catalog = cfg["benchmarks"]["accuracy"], cfg["simulation"]["catalog"]
    heads = [sc for sc in scenarios(bench) if sc.kind in HEAD_KINDS]
    return (
        {sc.name: sc.tilt_span_deg for sc in heads},
        {sc.lens: float(catalog[sc.lens]["fx_px"]) for sc in heads},
    )


def summary_texts(cfg: Mapping, rows: Sequence[Mapping]) -> tuple[dict[str, str], dict]:
    """{file name: text} of the summary's tables, and {"summary", "fixed_pattern",
    "targets"}: their rows."""
    bench = cfg["benchmarks"]["accuracy"]
    summary = summ.summarise(rows, float(cfg["simulation"]["sensor"]["pixel_pitch_um"]))
    min_edges = bench_settings(cfg).solver.min_edges
    sessions = summ.sessions_table(rows, bench, min_edges)
    fixed = summ.fixed_pattern_table(rows)
    found = targets(summary, sessions, fixed, bench, joint_available())
    md = tableformat.format_markdown
    texts = {
        "summary.csv": tableformat.format_csv(summ.SUMMARY_COLUMNS, summary),
        "summary.md": md(
            "Accuracy benchmark: error against the truth and the Cramer-Rao bounds",
            SUMMARY_SHOWN,
            summary,
            SUMMARY_FORMATS,
        ),
        "sessions.md": md(
            "Sessions per lens and stride (baseline noise and offset): edge stage, crossings, "
            "paper block and fit",
            summ.SESSION_TABLE_COLUMNS,
            sessions,
            {"crossings_median": "%.0f", "tracks_median": "%.0f"},
        ),
        "lens_stride.md": md(
            "Lens x stride (baseline noise and offset): sessions calibrated per method, "
            "the fit's error over its sigma (z rms, within 2 sigma), sigma and spread "
            "over the Cramer-Rao bound",
            summ.LENS_STRIDE_COLUMNS,
            summ.lens_stride_table(rows, bench),
            {c: "sig3" for c in summ.LENS_STRIDE_COLUMNS if c.endswith(("_rms", "_crb"))},
        ),
        "fixed_pattern.md": md(
            "Fixed pattern (a camera's PRNU): u0 error raw and flat-field corrected",
            summ.FIXED_PATTERN_COLUMNS,
            fixed,
            {c: "sig3" for c in summ.FIXED_PATTERN_COLUMNS if c.endswith("_px")},
        ),
        "mount.md": md(
            "Mounts: each session fitted on its own and the mount jointly",
            MOUNT_SHOWN,
            [r for r in summary if r["kind"] == "mount"],
            SUMMARY_FORMATS,
        ),
        "head.md": md(
            "The head factor (pan_over_tilt): the fit with turntable.head stated and without "
            "it on the same sessions (mrcal_no_head: sigmas widened by the bias it reports); "
            "bias removed = mean error without minus with the head; spread over the extended "
            "model's bound (crb)",
            summ.HEAD_COLUMNS,
            summ.head_table(rows, *head_context(cfg)),
            {c: "sig3" for c in summ.HEAD_COLUMNS if c.endswith(("_px", "_pct", "_max"))}
            | {c: "%.2f" for c in summ.HEAD_COLUMNS if "_over_" in c},
        ),
        "targets.md": md("Accuracy targets", ("target", "measured", "met"), found),
    }
    return texts, {"summary": summary, "fixed_pattern": fixed, "targets": found}


def write_summary(cfg: Mapping, row_files: Sequence, out_dir) -> list[dict]:
    """summary.csv/.md, sessions.md, fixed_pattern.md, mount.md, head.md, targets.md and
    accuracy.png in `out_dir`, each with a provenance sidecar; the targets."""
    rows = [r for path in row_files for r in summ.read_rows(path)]
    texts, made = summary_texts(cfg, rows)
    out_dir = Path(out_dir)
    files = {out_dir / name: text for name, text in texts.items()}
    tableformat.write_texts(files)
    figure = out_dir / "accuracy.png"
    accuracy_figure(figure, made["summary"], made["fixed_pattern"], cfg["benchmarks"]["accuracy"])
    prov = provenance.record(
        "bench_accuracy_summary", {"rows": list(row_files)}, _config_record(cfg)
    )
    for path in [*files, figure]:
        provenance.write_sidecar(path, prov)
    for t in made["targets"]:
        LOG.info("%s: %s (%s)", t["target"], t["measured"], t["met"])
    return made["targets"]
