"""The speed benchmark's outputs: CSV tables, the summary page and the figure.

    write_outputs({key: path for key in OUTPUTS}, measured)   # a speed_benchmark.Measured

- summary.md         the page for people: the ratio to the floor, where the time
                     goes, the per-job floor, scale, sessions, one job per session
- workflow.csv       every run (simulations, timed workflow runs, the figures)
- stages.csv         every job of every timed run (the rules' timing files)
- stage_summary.csv  per rule of the default run: time, CPU, memory, share
- floor.csv          the floor on each run's sessions and the run's ratio to it
- job_floor.csv      per stage: start-up, imports, the job, the work left
- imports.csv        per stage and package: import seconds (python -X importtime)
- snakemake.csv      no-op Snakemake runs (Snakemake's own per-job cost)
- scale.csv          per sensor and stage: seconds, CPU, peak memory, size
- edges.csv          edge extraction in-process: Mpx/s per core
- fit.csv            the generalised fit against its observations
- chain.csv          one job per session (rule session): the job, each of its stages
- growth.csv         straight-line fits (sessions, scale per stage, fit)
- speed.png          the growth plots, the stage shares and the per-job floor
"""

from __future__ import annotations

import math
from pathlib import Path

from benchmarks import speed as benchspeed
from linecal import fileio, tableformat

OUTPUTS = {
    "summary": "summary.md",
    "workflow": "workflow.csv",
    "stages": "stages.csv",
    "stage_summary": "stage_summary.csv",
    "floor": "floor.csv",
    "job_floor": "job_floor.csv",
    "imports": "imports.csv",
    "snakemake": "snakemake.csv",
    "scale": "scale.csv",
    "edges": "edges.csv",
    "fit": "fit.csv",
    "chain": "chain.csv",
    "growth": "growth.csv",
    "figure": "speed.png",
}
TARGET_RATIO, NEXT_RATIO = 20.0, 10.0  # issue 15: x the floor per session
EDGE_TARGET_MPX_S = 30.0  # issue 15: Mpx/s per core
MEMORY_TARGET_MB = 2048.0  # issue 15: a 16k session calibrates under 2 GB
CALIBRATE = ("extract_edges", "solve_paper", "fit_mrcal", "calibration")
SESSION_JOBS = (*CALIBRATE, "session_figures", "certificate")  # a session's jobs after the data
JOB_STAGES = (*CALIBRATE, "certificate")  # rule session's stages

COLUMNS = {
    "workflow": [
        "run", "series", "sessions", "captures", "megapixels", "jobs", "cores", "wall_s",
        "cpu_s", "parallelism", "snakemake_cpu_s", "monitor_cpu_s", "peak_rss_mb", "data_mb",
        "load_before", "load_after", "session_figures",
    ],
    "stages": ["run", "rule", "job", "s", "cpu_s", "max_rss_mb"],
    "stage_summary": [
        "rule", "jobs", "mean_s", "median_s", "max_s", "total_s", "mean_cpu_s", "max_rss_mb",
        "share_pct",
    ],
    "floor": [
        "run", "sessions", "megapixels", "floor_wall_s", "floor_cpu_s", "decode_pass_s",
        "floor_per_session_s", "workflow_per_session_s", "ratio", "floor_cpu_per_session_s",
        "workflow_cpu_per_session_s", "cpu_ratio", "load",
    ],
    "job_floor": [
        "stage", "session", "startup_s", "startup_cpu_s", "imports_wall_s", "imports_cpu_s",
        "importtime_s", "modules", "job_wall_s", "job_cpu_s", "job_peak_mb", "work_cpu_s",
        "fixed_share_pct", "top_imports",
    ],
    "imports": ["rule", "package", "import_s"],
    "snakemake": ["kind", "jobs", "cores", "wall_s", "cpu_s", "snakemake_cpu_s", "load"],
    "scale": [
        "sensor", "session", "pixels", "captures", "megapixels", "stage", "wall_s", "cpu_s",
        "peak_rss_mb", "load",
    ],
    "edges": [
        "sensor", "session", "captures", "pixels", "megapixels", "observations", "seconds",
        "cpu_s", "mpx_per_s", "mpx_per_cpu_s",
    ],
    "fit": [
        "session", "capture_stride", "captures", "observations", "seconds",
        "us_per_observation", "converged", "fx_px",
    ],
    "chain": [
        "session", "job_wall_s", "job_cpu_s", "job_peak_mb", "outside_stages_s",
        *(f"{s}_s" for s in JOB_STAGES),
    ],
    "growth": [
        "series", "x", "y", "points", "intercept", "slope", "r2", "max_rel_residual", "exponent",
    ],
}  # fmt: skip


def _round(v, digits=3):
    return round(v, digits) if isinstance(v, float) and math.isfinite(v) else v


def _in(row: dict, series: str) -> bool:
    return series in row["series"].split()


# ------------------------------------------------------------- derived -----


def default_run(m) -> dict:
    return next(r for r in m.runs if _in(r, "default"))


def stage_rows(m, run: str) -> list[dict]:
    jobs = [j for j in m.stages if j["run"] == run]
    return [{k: _round(v) for k, v in s.items()} for s in benchspeed.stage_summary(jobs)]


def growth(m) -> list[dict]:
    """Straight-line fits: wall, CPU and Snakemake's CPU against sessions; each stage's CPU
    and wall seconds against megapixels (scale); the fit's seconds against observations."""
    out = []
    sessions = sorted((r for r in m.runs if _in(r, "sessions")), key=lambda r: r["sessions"])
    for y in ("wall_s", "cpu_s", "snakemake_cpu_s"):
        out.append(_fit_row("sessions", "sessions", y, sessions))
    for stage in dict.fromkeys(r["stage"] for r in m.scale):
        rows = sorted((r for r in m.scale if r["stage"] == stage), key=lambda r: r["megapixels"])
        for y in ("cpu_s", "wall_s"):
            out.append(_fit_row(f"scale {stage}", "megapixels", y, rows))
    out.append(_fit_row("scale calibrate", "megapixels", "cpu_s", calibrate_rows(m)))
    out.append(_fit_row("fit", "observations", "seconds", m.fit))
    return out


def _fit_row(series, x, y, rows) -> dict:
    xs, ys = [r[x] for r in rows], [r[y] for r in rows]
    fit = benchspeed.linear_fit(xs, ys)
    return {
        "series": series,
        "x": x,
        "y": y,
        "points": len(rows),
        **{k: _round(v, 6) for k, v in fit.items()},
        "exponent": _round(benchspeed.log_slope(xs, ys), 3),
    }


def calibrate_rows(m) -> list[dict]:
    """Per sensor: the stages of a calibration (edges to calibration.yaml) summed (CPU,
    wall) and their largest peak memory."""
    out = []
    for sensor in dict.fromkeys(r["sensor"] for r in m.scale):
        rows = [r for r in m.scale if r["sensor"] == sensor and r["stage"] in CALIBRATE]
        out.append(
            {
                **{k: rows[0][k] for k in ("sensor", "pixels", "captures", "megapixels")},
                "cpu_s": round(sum(r["cpu_s"] for r in rows), 3),
                "wall_s": round(sum(r["wall_s"] for r in rows), 3),
                "peak_rss_mb": max(r["peak_rss_mb"] for r in rows),
                "peak_stage": max(rows, key=lambda r: r["peak_rss_mb"])["stage"],
            }
        )
    return sorted(out, key=lambda r: r["megapixels"])


def noop_per_job(m) -> dict:
    """Per no-op kind: (wall, CPU, Snakemake CPU) seconds per extra job."""
    out = {}
    for kind in dict.fromkeys(r["kind"] for r in m.snakemake):
        rows = sorted((r for r in m.snakemake if r["kind"] == kind), key=lambda r: r["jobs"])
        a, b = rows[0], rows[-1]
        n = b["jobs"] - a["jobs"]
        out[kind] = {
            k: (b[k] - a[k]) / n if n else math.nan for k in ("wall_s", "cpu_s", "snakemake_cpu_s")
        } | {"start_wall_s": a["wall_s"]}
    return out


# ------------------------------------------------------------- summary -----


def findings(m) -> list[str]:
    """The measured figures in words (Markdown list items), for summary.md."""
    out = _ratio_findings(m) + _floor_findings(m) + _scale_findings(m) + _sessions_findings(m)
    return out + _chain_findings(m) + _edge_findings(m)


def _ratio_findings(m) -> list[str]:
    """The default run against the floor per session; issue 21's target (TARGET_RATIO)
    is judged on the run with every session figure: the default run when rule all drew
    them, else it with `snakemake figures` after it ("<run> + figures")."""
    d = default_run(m)
    f = next(x for x in m.floors if x["run"] == d["run"])
    shares = sorted(stage_rows(m, d["run"]), key=lambda s: -s["share_pct"])
    top = ", ".join(f"{s['rule']} {s['share_pct']:.0f} %" for s in shares[:4])
    drawn = d.get("session_figures")
    with_figures = next((x for x in m.floors if x["run"] == f"{d['run']} + figures"), None)
    judged = f if with_figures is None else with_figures
    verdict = "met" if judged["ratio"] <= TARGET_RATIO else "NOT met"
    target = f" (target {TARGET_RATIO:.0f}x with every figure: {verdict}; then {NEXT_RATIO:.0f}x)"
    figures = []
    if with_figures is not None:
        figures = [
            f"- **With the session figures** (`snakemake figures` after the run: the config "
            f"leaves them out of rule all): {with_figures['workflow_per_session_s']:.2f} s per "
            f"session: **{with_figures['ratio']:.0f}x the floor**{target}, CPU "
            f"{with_figures['cpu_ratio']:.0f}x (the same floor)."
        ]
    drew = "" if drawn is None else f"; it drew every figure of {drawn} of them"
    return [
        f"- **Against the floor:** the default run (`snakemake --cores {d['cores']}`, rule "
        f"all as the user runs it; {d['sessions']} sessions, {d['megapixels']:.0f} Mpx{drew}) "
        f"took {f['workflow_per_session_s']:.2f} s per session "
        f"(wall, {d['cores']} cores); the floor (one process decoding every captures.png and "
        f"taking one numpy pass) {f['floor_per_session_s']:.3f} s per session, of which "
        f"{f['decode_pass_s'] / f['sessions']:.3f} s the decoding and the pass: "
        f"**{f['ratio']:.0f}x the floor**{target if with_figures is None else ''}. In CPU "
        f"seconds {f['workflow_cpu_per_session_s']:.2f} s against "
        f"{f['floor_cpu_per_session_s']:.3f} s per session: {f['cpu_ratio']:.0f}x. Load "
        f"average {f['load']:.1f} on "
        f"{m.info.get('usable_cores')} cores.{_monitor_note(d)}",
        *figures,
        f"- **Where it goes** (the jobs' and stages' timing files, share of all jobs' seconds): "
        f"{top}.",
    ]


def _monitor_note(run: dict) -> str:
    """The process-tree monitor's own CPU beside a run (when its row has it)."""
    cpu = run.get("monitor_cpu_s")
    if cpu is None or not math.isfinite(cpu):
        return ""
    return (
        f" The monitor beside it (the process tree's memory sampled every "
        f"{benchspeed.MONITOR_INTERVAL_S:g} s) took {cpu:.2f} s CPU."
    )


def _floor_findings(m) -> list[str]:
    jf = {r["stage"]: r for r in m.job_floor}
    per_session = [jf[s] for s in jf if s in SESSION_JOBS]
    if not per_session:
        return []
    fixed = sum(r["imports_cpu_s"] for r in per_session)
    job = sum(r["job_cpu_s"] for r in per_session)
    noop = noop_per_job(m)
    lines = [
        f"- **Per-job floor:** Python start-up {per_session[0]['startup_cpu_s']:.3f} s CPU; "
        "start-up + imports per stage (CPU s): "
        + ", ".join(
            f"{r['stage']} {r['imports_cpu_s']:.2f} of {r['job_cpu_s']:.2f}" for r in per_session
        )
        + f". A session's {len(per_session)} jobs spend {fixed:.2f} s CPU starting and importing "
        f"of {job:.2f} s ({100 * fixed / job:.0f} %)."
    ]
    kernels = jf.get("edge kernels (numba cache)")
    if kernels:
        lines[-1] += (
            " Loading the cached edge kernels at their first call adds "
            f"{kernels['work_cpu_s']:.2f} s CPU to the edge job."
        )
    if noop:
        parts = [
            f"{k} {v['wall_s']:.2f} s wall, {v['cpu_s']:.2f} s CPU "
            f"({v['snakemake_cpu_s']:.2f} s of it Snakemake's own)"
            for k, v in noop.items()
        ]
        lines.append("- **Snakemake's own cost per job** (no-op rules): " + "; ".join(parts) + ".")
    return lines


def _scale_findings(m) -> list[str]:
    rows = calibrate_rows(m)
    if not rows:
        return []
    g = {(x["series"], x["y"]): x for x in growth(m)}
    fits = [
        f"{s} {1e3 * g[(f'scale {s}', 'cpu_s')]['slope']:.0f} ms/Mpx (r2 "
        f"{g[(f'scale {s}', 'cpu_s')]['r2']:.3f})"
        for s in dict.fromkeys(r["stage"] for r in m.scale)
        if (f"scale {s}", "cpu_s") in g
    ]
    big = rows[-1]
    verdict = "under" if big["peak_rss_mb"] < MEMORY_TARGET_MB else "NOT under"
    cal = g[("scale calibrate", "cpu_s")]
    return [
        f"- **Scale:** the largest session ({big['sensor']}, {big['pixels']} px x "
        f"{big['captures']} captures, {big['megapixels']:.0f} Mpx) calibrates (edges to "
        f"calibration.yaml) in {big['cpu_s']:.1f} s CPU ({big['wall_s']:.1f} s wall) with a peak "
        f"of {big['peak_rss_mb']:.0f} MB in {big['peak_stage']} ({verdict} 2 GB). A calibration "
        f"costs {cal['intercept']:.2f} s + {1e3 * cal['slope']:.1f} ms per Mpx of CPU (r2 "
        f"{cal['r2']:.3f}); per stage: " + ", ".join(fits) + "."
    ]


def _sessions_findings(m) -> list[str]:
    runs = sorted((r for r in m.runs if _in(r, "sessions")), key=lambda r: r["sessions"])
    if len(runs) < 2:
        return []
    g = {x["y"]: x for x in growth(m) if x["series"] == "sessions"}
    big = runs[-1]
    return [
        f"- **Sessions:** {g['wall_s']['slope']:.2f} s of wall time per session (r2 "
        f"{g['wall_s']['r2']:.4f}, exponent {g['wall_s']['exponent']:.2f}: 1 is linear) over "
        f"{', '.join(str(r['sessions']) for r in runs)} sessions; Snakemake's own process "
        f"{g['snakemake_cpu_s']['slope']:.2f} s CPU per session (exponent "
        f"{g['snakemake_cpu_s']['exponent']:.2f}), "
        f"{100 * big['snakemake_cpu_s'] / big['cpu_s']:.0f} % of all CPU at "
        f"{big['sessions']} sessions."
    ]


def _chain_findings(m) -> list[str]:
    stages = next((r for r in m.runs if _in(r, "stages")), None)
    if stages is None or not m.chain:
        return []
    d = default_run(m)
    fd = next(x for x in m.floors if x["run"] == d["run"])
    fs = next(x for x in m.floors if x["run"] == stages["run"])
    rules: dict[str, float] = {}
    for j in m.stages:
        if j["run"] == stages["run"] and j["rule"] in JOB_STAGES and math.isfinite(j["cpu_s"]):
            rules[j["job"]] = rules.get(j["job"], 0.0) + j["cpu_s"]
    per_rules = sum(rules.values()) / max(len(rules), 1)
    per_job = sum(c["job_cpu_s"] for c in m.chain) / len(m.chain)
    outside = sum(c["outside_stages_s"] for c in m.chain) / len(m.chain)
    return [
        f"- **One job per session** (rule session, the default): {per_job:.2f} s CPU per "
        f"session job ({outside:.2f} s wall of it outside its stages: start-up, imports) "
        f"against {per_rules:.2f} s in the {len(JOB_STAGES)} stage jobs of the same stages "
        f"(config session_jobs: stages). One job per stage with figures (the workflow before "
        f"rule session): {fs['workflow_per_session_s']:.2f} s per session, "
        f"**{fs['ratio']:.0f}x the floor**, CPU {fs['cpu_ratio']:.0f}x (against "
        f"{fd['ratio']:.0f}x and {fd['cpu_ratio']:.0f}x by default)."
    ]


def _edge_findings(m) -> list[str]:
    if not m.edges:
        return []
    parts = [f"{e['sensor']} {e['pixels']} px {e['mpx_per_cpu_s']:.0f}" for e in m.edges]
    return [
        f"- **Edge extraction** (in-process, Mpx per CPU second; target {EDGE_TARGET_MPX_S:.0f}): "
        + ", ".join(parts)
        + "."
    ]


FORMATS = {
    "workflow": {"wall_s": "%.1f", "cpu_s": "%.1f", "peak_rss_mb": "%.0f"},
    "stage_summary": {c: "%.2f" for c in COLUMNS["stage_summary"][2:]}
    | {"share_pct": "%.1f", "max_rss_mb": "%.0f"},
    "floor": {},
    "job_floor": {},
    "snakemake": {},
    "scale": {"peak_rss_mb": "%.0f"},
    "edges": {},
    "fit": {"seconds": "%.2f", "us_per_observation": "%.1f"},
    "chain": {},
    "growth": {"intercept": "sig3", "slope": "sig3", "r2": "%.4f", "max_rel_residual": "%.3f"},
}
TITLES = {
    "floor": "The floor of issue 15 on each run's sessions, and the run's ratio to it",
    "stage_summary": "Stages of the default run (its stages' and figure jobs' timing files; "
    "the session job outside its stages)",
    "job_floor": "Per-job floor: start-up + imports (a process importing what the job "
    "imports) against the job itself (its kept script rerun); work = job - imports, CPU s",
    "snakemake": "Snakemake's own cost: no-op rules (shell touch; a Python script)",
    "scale": "Scale: each stage of one session per sensor, rerun as its own process",
    "chain": "One job per session (rule session): each job and the wall seconds of its stages",
    "edges": "Edge extraction in this process, one core (linecal.edges.extract_session)",
    "fit": "The generalised fit against its observations (every capture_stride-th capture)",
    "growth": "Straight-line fits y = intercept + slope x (exponent of y ~ x^b: 1 = linear)",
    "workflow": "Every run, each from scratch (simulations timed apart)",
}


def summary_markdown(m, tables_rows: dict) -> str:
    quick = " (quick mode: tiny sizes, not figures of record)" if m.quick else ""
    lines = [
        f"# Speed benchmark{quick}",
        "",
        "Machine: " + ", ".join(f"{k} {v}" for k, v in m.info.items()) + ". The machine may "
        "be shared: every run records the load average (1 min) before it; CPU seconds are "
        "what the work costs, wall seconds what it took beside the rest.",
        "",
        "Configuration: " + "; ".join(f"{k} {v}" for k, v in getattr(m, "sizes", {}).items()) + ".",
        "",
        *findings(m),
        "",
    ]
    for key in ("floor", "stage_summary", "job_floor", "snakemake", "scale", "chain", "edges",
                "fit", "growth", "workflow"):  # fmt: skip
        cols = [c for c in COLUMNS[key] if key != "job_floor" or c != "top_imports"]
        lines.append(tableformat.format_markdown(TITLES[key], cols, tables_rows[key], FORMATS[key]))
    return "\n".join(lines)


# -------------------------------------------------------------- figure -----


def figure(path: Path, m, stage_summary: list[dict]) -> None:
    """speed.png: wall time against sessions, each stage's CPU against megapixels, the
    stage shares of the default run, and each stage's fixed cost against its work."""
    import matplotlib

    matplotlib.use("Agg")
    from matplotlib.figure import Figure

    fig = Figure(figsize=(11, 8), dpi=100, layout="constrained")
    axes = fig.subplots(2, 2)
    ax = axes[0, 0]
    runs = sorted((r for r in m.runs if _in(r, "sessions")), key=lambda r: r["sessions"])
    _points_and_line(ax, [r["sessions"] for r in runs], [r["wall_s"] for r in runs], "wall")
    _points_and_line(
        ax, [r["sessions"] for r in runs], [r["snakemake_cpu_s"] for r in runs], "Snakemake CPU"
    )
    ax.set(xlabel="sessions", ylabel="seconds", title="workflow against sessions")
    ax = axes[0, 1]
    for stage in dict.fromkeys(r["stage"] for r in m.scale):
        rows = sorted((r for r in m.scale if r["stage"] == stage), key=lambda r: r["megapixels"])
        _points_and_line(ax, [r["megapixels"] for r in rows], [r["cpu_s"] for r in rows], stage)
    ax.set(xlabel="pixels x captures, Mpx", ylabel="CPU seconds", title="each stage against size")
    ax = axes[1, 0]
    names = [s["rule"] for s in stage_summary]
    ax.barh(names, [s["mean_s"] for s in stage_summary], color="tab:blue", label="wall")
    ax.barh(
        names, [s["mean_cpu_s"] for s in stage_summary], color="tab:orange", height=0.4, label="CPU"
    )
    ax.invert_yaxis()
    ax.set(xlabel="seconds per job (mean)", title="stages of the default run")
    ax = axes[1, 1]
    jf = [r for r in m.job_floor if r["session"] != ""]
    ax.barh(
        [r["stage"] for r in jf],
        [r["imports_cpu_s"] for r in jf],
        color="tab:red",
        label="start-up + imports",
    )
    ax.barh(
        [r["stage"] for r in jf],
        [r["work_cpu_s"] for r in jf],
        left=[r["imports_cpu_s"] for r in jf],
        color="tab:green",
        label="work",
    )
    ax.invert_yaxis()
    ax.set(xlabel="CPU seconds per job", title="per-job floor against work")
    for ax in axes.flat:
        ax.grid(alpha=0.3)
        ax.legend(fontsize=7)
    with fileio.atomic_open(path, "wb") as f:
        fig.savefig(f, format="png", metadata={"Software": None})


def _points_and_line(ax, xs, ys, label) -> None:
    (dots,) = ax.plot(xs, ys, "o", label=label)
    fit = benchspeed.linear_fit(xs, ys)
    if fit["slope"] == fit["slope"]:
        ends = [0, max(xs)]
        ax.plot(
            ends,
            [fit["intercept"] + fit["slope"] * v for v in ends],
            "-",
            color=dots.get_color(),
            alpha=0.6,
            label=f"{fit['slope']:.3g}/unit (r2 {fit['r2']:.3f})",
        )
    ax.set_xlim(left=0)
    ax.set_ylim(bottom=0)


# -------------------------------------------------------------- output -----


def write_outputs(out: dict[str, Path], m) -> None:
    """Every table, summary.md and speed.png of `m` (a speed_benchmark.Measured)."""
    stage_summary = stage_rows(m, default_run(m)["run"])
    rows = {
        "workflow": m.runs,
        "stages": [{k: _round(v) for k, v in j.items()} for j in m.stages],
        "stage_summary": stage_summary,
        "floor": m.floors,
        "job_floor": m.job_floor,
        "imports": m.imports,
        "snakemake": m.snakemake,
        "scale": m.scale,
        "edges": m.edges,
        "fit": m.fit,
        "chain": m.chain,
        "growth": growth(m),
    }
    texts = {out[k]: tableformat.format_csv(COLUMNS[k], v) for k, v in rows.items()}
    texts[out["summary"]] = summary_markdown(m, rows)
    tableformat.write_texts(texts)
    figure(out["figure"], m, stage_summary)
