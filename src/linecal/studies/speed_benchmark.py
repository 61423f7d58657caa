"""Time the workflow: each stage per session, edge extraction throughput, the generalised
fit against its number of observations, the default run's wall time and peak memory, and
the wall time against the number of sessions and of captures.

    outputs = {key: f"results/benchmarks/speed/{name}" for key, name in OUTPUTS.items()}
    run(outputs, "Snakefile", "config/config.yaml", quick=False, cores=2)

The work of rule bench_speed (`snakemake --cores 2 benchmark_speed`). Every
workflow run is a separate `snakemake --cores N` from scratch in a directory
of its own (`--directory`, with the given Snakefile and config file and an
override file), so it never touches the checkout's
results or its .snakemake lock: the default configuration (18 sessions), then
1, 10 and 50 sessions of the 6 mm lens, and one 6 mm session with 2, 5 and 10
stripes (captures). Edge extraction and the generalised fit are also timed in
this process on one core (the workflow's jobs hold BLAS to one thread), on
sessions of the default run. Writes the `outputs` (keys of OUTPUTS):

- workflow.csv       one row per run: sessions, captures, jobs, wall and CPU s, peak memory
- stages.csv         every job of the default run (the rules' `benchmark:` files)
- stage_summary.csv  per rule of the default run: jobs, mean/median/max s, CPU s, memory
- edges.csv          edge extraction (linecal.edges.extract_session): Mpx/s on one core
- fit.csv            the generalised fit (linecal.linefit.fit_session) against observations
- growth.csv         linear fits: wall time against sessions and captures, fit time
                     against observations (slope, r2, exponent of a power law)
- summary.md         all of it, with the machine (cores, CPU, versions) and its load
- speed.png          the growth plots and the stage times

quick: tiny sizes, for the test suite (well under a minute). Timings are not
results: they carry no provenance and the audit leaves results/benchmarks/speed
out. Run it on a quiet machine: the load averages before and after each run
are recorded so that a disturbed measurement shows.
"""

from __future__ import annotations

import logging
import shutil
import sys
import tempfile
from dataclasses import dataclass, field
from pathlib import Path

import yaml

from linecal import config, fileio, session, tables
from linecal.errors import LinecalError
from linecal.studies import speed as benchspeed
from linecal.workflow import steps

LOG = logging.getLogger(__name__)
SNAKEMAKE = Path(sys.executable).parent / "snakemake"
OUTPUTS = {
    "workflow": "workflow.csv",
    "stages": "stages.csv",
    "stage_summary": "stage_summary.csv",
    "edges": "edges.csv",
    "fit": "fit.csv",
    "growth": "growth.csv",
    "summary": "summary.md",
    "figure": "speed.png",
}
TARGET_S = 180.0  # linecal's target for the default run on 2 cores


@dataclass(frozen=True)
class Plan:
    """A workflow run: its name, config override, and the growth series it belongs to."""

    name: str
    override: dict
    series: tuple[str, ...] = ()


def one_lens(sessions: int, stripes: int | None = None, lens: str = "06mm") -> dict:
    sim = {"lenses": [lens], "sessions_per_lens": sessions}
    if stripes is not None:
        sim["board"] = {"stripes": stripes}
    return {"simulation": sim}


@dataclass(frozen=True)
class Sizes:
    """What one mode measures."""

    runs: tuple[Plan, ...]
    fit_strides: tuple[int, ...]
    edge_sessions: int  # sessions of the default run timed in-process
    repeats: int


FULL = Sizes(
    runs=(
        Plan("default", {}, ("default",)),
        Plan("1 session", one_lens(1), ("sessions", "captures")),
        Plan("10 sessions", one_lens(10), ("sessions",)),
        Plan("50 sessions", one_lens(50), ("sessions",)),
        Plan("1 session, 2 stripes", one_lens(1, 2), ("captures",)),
        Plan("1 session, 5 stripes", one_lens(1, 5), ("captures",)),
    ),
    fit_strides=(32, 16, 8, 4, 2, 1),
    edge_sessions=3,
    repeats=3,
)
QUICK = Sizes(
    runs=(
        Plan("default (quick: 2 sessions, 1 stripe)", one_lens(2, 1), ("default", "sessions")),
        Plan("1 session, 1 stripe", one_lens(1, 1), ("sessions", "captures")),
        Plan("1 session, 2 stripes", one_lens(1, 2), ("captures",)),
    ),
    fit_strides=(4, 2, 1),
    edge_sessions=1,
    repeats=1,
)


@dataclass
class Measured:
    runs: list[dict] = field(default_factory=list)
    stages: list[dict] = field(default_factory=list)
    edges: list[dict] = field(default_factory=list)
    fit: list[dict] = field(default_factory=list)


# ------------------------------------------------------------ workflow runs -----


def _slug(name: str) -> str:
    return "".join(c if c.isalnum() else "-" for c in name).strip("-")


def workflow_run(plan: Plan, work: Path, cores: int, snakefile, configfile) -> dict:
    """Run the workflow from scratch in `work`; its row of workflow.csv (and its jobs)."""
    work.mkdir(parents=True, exist_ok=False)
    (work / "bench.yaml").write_text(yaml.safe_dump(plan.override or {"simulate": True}))
    cmd = [
        SNAKEMAKE,
        "--snakefile", snakefile,
        "--directory", work,
        "--configfile", configfile, work / "bench.yaml",
        "--cores", str(cores),
    ]  # fmt: skip
    LOG.info("%s: snakemake --cores %d in %s", plan.name, cores, work)
    run = benchspeed.run_monitored(cmd, cwd=work, log_path=work / "run.log")
    text = (work / "run.log").read_text(errors="replace")
    if run.returncode != 0:
        raise LinecalError(
            work / "run.log",
            f"the workflow run {plan.name!r} failed (exit {run.returncode}): "
            + " | ".join(text.strip().splitlines()[-5:]),
            "run the same command by hand in that folder (--keep-scratch keeps it)",
        )
    captures, megapixels, sessions = _data_size(work / "data")
    row = {
        "run": plan.name,
        "series": " ".join(plan.series),
        "sessions": sessions,
        "captures": captures,
        "megapixels": round(megapixels, 1),
        "jobs": benchspeed.snakemake_steps(text),
        "cores": cores,
        "wall_s": round(run.wall_s, 2),
        "cpu_s": round(run.cpu_s, 2),
        "parallelism": round(run.cpu_s / run.wall_s, 2),
        "snakemake_cpu_s": round(run.own_cpu_s, 2),
        "peak_rss_mb": round(run.peak_rss_mb, 1),
        "data_mb": round(benchspeed.tree_size_mb(work / "data"), 1),
        "results_mb": round(benchspeed.tree_size_mb(work / "results"), 1),
        "load_before": round(run.load_before[0], 2),
        "load_after": round(run.load_after[0], 2),
    }
    LOG.info(
        "%s: %d sessions, %d jobs, %.1f s wall, %.1f s CPU, peak %.0f MB (load %.2f -> %.2f)",
        plan.name,
        sessions,
        row["jobs"] or 0,
        run.wall_s,
        run.cpu_s,
        run.peak_rss_mb,
        run.load_before[0],
        run.load_after[0],
    )
    return row


def _data_size(data: Path) -> tuple[int, float, int]:
    """(captures, megapixels, sessions) of the sessions below `data`."""
    captures, megapixels, sessions = 0, 0.0, 0
    for rel in session.discover_sessions(data):
        meta = session.read_session_meta(data / rel / "session.yaml")
        with open(data / rel / "turntable.vnl") as f:
            n = sum(1 for line in f if line.strip() and not line.startswith("#"))
        captures += n
        megapixels += n * int(meta["sensor"]["pixels"]) / 1e6
        sessions += 1
    return captures, megapixels, sessions


# ---------------------------------------------------------- in-process timings -----


def edge_throughput(work: Path, sessions: list[str], repeats: int) -> list[dict]:
    """linecal.edges.extract_session on each session's captures, one core."""
    from linecal import edges

    rows = []
    for rel in sessions:
        d = work / "data" / rel
        s = session.load_session_files(d / "session.yaml", d / "captures.png", d / "turntable.vnl")
        image = s.image  # PNG samples, as the stage passes them (made linear stripe by stripe)
        settings = edges.EdgeSettings()

        def go(s=s, image=image, settings=settings, source=str(d / "captures.png")):
            return edges.extract_session(
                image,
                s.stripe,
                s.pan_deg,
                s.reference_row,
                s.u_m_px,
                s.fx_guess_px,
                settings,
                source=source,
            )

        seconds, (edge_table, obs) = benchspeed.time_call(go, repeats)
        read_s, _ = benchspeed.time_call(
            lambda d=d: steps.session_edges(
                session.load_session_files(
                    d / "session.yaml", d / "captures.png", d / "turntable.vnl"
                )
            ),
            repeats,
        )
        mpx = image.size / 1e6
        rows.append(
            {
                "session": rel,
                "captures": image.shape[0],
                "pixels": image.shape[1],
                "megapixels": round(mpx, 3),
                "observations": len(obs["row"]),
                "edges": len(edge_table["edge"]),
                "seconds": round(seconds, 3),
                "mpx_per_s_per_core": round(mpx / seconds, 3),
                "with_reading_s": round(read_s, 3),
            }
        )
        LOG.info("edges %s: %.2f Mpx in %.2f s: %.2f Mpx/s", rel, mpx, seconds, mpx / seconds)
    return rows


def fit_scaling(work: Path, rel: str, strides, repeats: int, configfile) -> list[dict]:
    """linecal.linefit.fit_session on every stride-th capture of one session, one core."""
    import numpy as np

    from linecal import linefit

    res = work / "results" / "sessions" / rel
    obs = steps.read_observations(res / "observations.vnl.gz")
    meta = session.read_session_meta(work / "data" / rel / "session.yaml")
    initial = steps.read_initial(res / "paper.yaml")
    fs = config.settings(
        linefit.FitSettings, config.load_config(configfile)["mrcal_fit"], "mrcal_fit"
    )
    rows = []
    for stride in strides:
        part = benchspeed.subsample_captures(obs, stride)
        try:
            seconds, fit = benchspeed.time_call(
                lambda part=part: linefit.fit_session(part, meta, fs, initial), repeats
            )
        except LinecalError as e:
            LOG.info("fit, every %d-th capture: %s", stride, e)
            continue
        rows.append(
            {
                "session": rel,
                "capture_stride": stride,
                "captures": int(np.unique(part["row"]).size),
                "observations": int(part["u_px"].size),
                "seconds": round(seconds, 3),
                "us_per_observation": round(1e6 * seconds / part["u_px"].size, 2),
                "converged": bool(fit.converged),
                "fx_px": round(float(fit.fx_px), 3),
            }
        )
        LOG.info(
            "fit, every %d-th capture: %d observations in %.2f s",
            stride,
            part["u_px"].size,
            seconds,
        )
    return rows


# ------------------------------------------------------------------- output -----

WORKFLOW_COLUMNS = [
    "run",
    "series",
    "sessions",
    "captures",
    "megapixels",
    "jobs",
    "cores",
    "wall_s",
    "cpu_s",
    "parallelism",
    "snakemake_cpu_s",
    "peak_rss_mb",
    "data_mb",
    "results_mb",
    "load_before",
    "load_after",
]
STAGE_COLUMNS = ["rule", "job", "s", "cpu_s", "max_rss_mb"]
SUMMARY_COLUMNS = [
    "rule",
    "jobs",
    "mean_s",
    "median_s",
    "max_s",
    "total_s",
    "mean_cpu_s",
    "max_rss_mb",
    "share_pct",
]
EDGE_COLUMNS = [
    "session",
    "captures",
    "pixels",
    "megapixels",
    "observations",
    "edges",
    "seconds",
    "mpx_per_s_per_core",
    "with_reading_s",
]
FIT_COLUMNS = [
    "session",
    "capture_stride",
    "captures",
    "observations",
    "seconds",
    "us_per_observation",
    "converged",
    "fx_px",
]
GROWTH_COLUMNS = [
    "series",
    "x",
    "y",
    "points",
    "intercept",
    "slope",
    "r2",
    "max_rel_residual",
    "exponent",
]


def growth(m: Measured) -> list[dict]:
    """Linear fits of wall time against sessions and captures, fit time against observations."""
    out = []
    for series, x, y, rows in (
        ("sessions", "sessions", "wall_s", [r for r in m.runs if "sessions" in r["series"]]),
        ("captures", "captures", "wall_s", [r for r in m.runs if "captures" in r["series"]]),
        ("fit", "observations", "seconds", m.fit),
    ):
        rows = sorted(rows, key=lambda r: r[x])
        xs, ys = [r[x] for r in rows], [r[y] for r in rows]
        fit = benchspeed.linear_fit(xs, ys)
        out.append(
            {
                "series": series,
                "x": x,
                "y": y,
                "points": len(rows),
                **{k: _round(v, 6) for k, v in fit.items()},
                "exponent": _round(benchspeed.log_slope(xs, ys), 3),
            }
        )
    return out


def _round(v, digits):
    return round(v, digits) if isinstance(v, float) and v == v else v


def _stage_rows(jobs):
    return [{k: _round(v, 3) if isinstance(v, float) else v for k, v in j.items()} for j in jobs]


def findings(m: Measured, grow: list[dict]) -> list[str]:
    """The growth figures in words (Markdown list items)."""
    g = {x["series"]: x for x in grow}
    out = []
    runs = sorted((r for r in m.runs if "sessions" in r["series"]), key=lambda r: r["sessions"])
    if len(runs) >= 2:
        a, b = runs[-2], runs[-1]
        marginal = (b["wall_s"] - a["wall_s"]) / (b["sessions"] - a["sessions"])
        out.append(
            f"- Sessions: {g['sessions']['slope']:.1f} s of wall time per session (r2 "
            f"{g['sessions']['r2']:.4f}), {marginal:.1f} s per session between the two largest "
            f"runs; a single session's jobs form one chain, so it keeps "
            f"{runs[0]['parallelism']:.2f} of the 2 cores busy."
        )
    if g["captures"]["points"] >= 2:
        out.append(
            f"- Captures (one session): {1000 * g['captures']['slope']:.2f} s per 1000 captures "
            f"on top of {g['captures']['intercept']:.1f} s for the session's jobs themselves."
        )
    if g["fit"]["points"] >= 2:
        out.append(
            f"- The generalised fit: {1e6 * g['fit']['slope']:.1f} us per observation on one "
            f"core (power-law exponent {g['fit']['exponent']:.2f})."
        )
    if m.edges:
        speeds = [e["mpx_per_s_per_core"] for e in m.edges]
        out.append(f"- Edge extraction: {min(speeds):.2f}-{max(speeds):.2f} Mpx/s on one core.")
    out.append(
        "- Snakemake samples a job's CPU time and memory about every half second: jobs "
        "shorter than that (calibration) show no CPU time and the memory of the shell only."
    )
    return out


def summary_markdown(m: Measured, summary: list[dict], grow: list[dict], info: dict, quick: bool):
    default = next(r for r in m.runs if "default" in r["series"])
    met = "met" if default["wall_s"] < TARGET_S else "NOT met"
    lines = [
        "# Speed benchmark" + (" (quick mode: tiny sizes, not figures of record)" if quick else ""),
        "",
        f"Default run ({default['run']}): {default['sessions']} sessions, {default['jobs']} jobs, "
        f"**{default['wall_s']:.1f} s wall** on {default['cores']} cores "
        f"(target < {TARGET_S:.0f} s: {met}), {default['cpu_s']:.1f} s CPU "
        f"({default['snakemake_cpu_s']:.1f} s of it Snakemake's own process), "
        f"**peak memory {default['peak_rss_mb']:.0f} MB** (summed RSS of the process tree), "
        f"{default['data_mb']:.0f} MB of data and {default['results_mb']:.0f} MB of results.",
        "",
        "Machine: "
        + ", ".join(f"{k} {v}" for k, v in info.items())
        + ". The load average (1 min) before and after each run is in the run table.",
        "",
        *findings(m, grow),
        "",
    ]
    per_session = [s for s in summary if s["rule"] in benchspeed.STAGES[:6]]
    job_s = sum(s["mean_s"] for s in per_session)
    lines += [
        tables.format_markdown(
            "Workflow runs, each from scratch",
            WORKFLOW_COLUMNS,
            m.runs,
            {"wall_s": "%.1f", "cpu_s": "%.1f", "peak_rss_mb": "%.0f"},
        ),
        tables.format_markdown(
            f"Stages of the default run (the rules' benchmark files); one session's jobs "
            f"take {job_s:.1f} s in all",
            SUMMARY_COLUMNS,
            summary,
            {c: "%.2f" for c in SUMMARY_COLUMNS[2:]} | {"share_pct": "%.1f", "max_rss_mb": "%.0f"},
        ),
        tables.format_markdown(
            "Edge extraction on one core (linecal.edges.extract_session)",
            EDGE_COLUMNS,
            m.edges,
            {"seconds": "%.2f", "mpx_per_s_per_core": "%.2f", "with_reading_s": "%.2f"},
        ),
        tables.format_markdown(
            "The generalised fit on one core against its observations "
            "(every capture_stride-th capture of one session)",
            FIT_COLUMNS,
            m.fit,
            {"seconds": "%.2f", "us_per_observation": "%.1f"},
        ),
        tables.format_markdown(
            "Growth: y = intercept + slope x (exponent: of a power law y ~ x^b, 1 = linear)",
            GROWTH_COLUMNS,
            grow,
            {"intercept": "sig3", "slope": "sig3", "r2": "%.4f", "max_rel_residual": "%.3f"},
        ),
    ]
    return "\n".join(lines)


def figure(path: Path, m: Measured, summary: list[dict], grow: list[dict]) -> None:
    """speed.png: wall time against sessions and captures, fit time against observations,
    and the mean time of each stage."""
    import matplotlib

    matplotlib.use("Agg")
    from matplotlib.figure import Figure

    fits = {g["series"]: g for g in grow}
    fig = Figure(figsize=(10, 7.5), dpi=100, layout="constrained")
    axes = fig.subplots(2, 2)
    panels = (
        (axes[0, 0], "sessions", "sessions", "wall_s", m.runs, "sessions", "wall time, s"),
        (axes[0, 1], "captures", "captures", "wall_s", m.runs, "captures", "wall time, s"),
        (axes[1, 0], "fit", "observations", "seconds", m.fit, "observations", "fit time, s"),
    )
    for ax, series, x, y, rows, xlabel, ylabel in panels:
        if series != "fit":
            rows = [r for r in rows if series in r["series"]]
        rows = sorted(rows, key=lambda r: r[x])
        xs, ys = [r[x] for r in rows], [r[y] for r in rows]
        ax.plot(xs, ys, "o", color="tab:blue", label="measured")
        g = fits.get(series)
        if g and g["slope"] == g["slope"] and xs:
            line = [0, max(xs)]
            ax.plot(
                line,
                [g["intercept"] + g["slope"] * v for v in line],
                "-",
                color="tab:orange",
                label=f"linear: {g['intercept']:.3g} + {g['slope']:.3g} x (r2 {g['r2']:.4f})",
            )
        ax.set_xlabel(xlabel)
        ax.set_ylabel(ylabel)
        ax.set_xlim(left=0)
        ax.set_ylim(bottom=0)
        ax.grid(alpha=0.3)
        ax.legend(fontsize=8)
    axes[0, 0].set_title("whole workflow against sessions (2 cores)", fontsize=10)
    axes[0, 1].set_title("whole workflow against captures (1 session)", fontsize=10)
    axes[1, 0].set_title("generalised fit against observations (1 core)", fontsize=10)
    ax = axes[1, 1]
    names = [s["rule"] for s in summary]
    ax.barh(names, [s["mean_s"] for s in summary], color="tab:blue", label="wall")
    ax.barh(names, [s["mean_cpu_s"] for s in summary], color="tab:orange", height=0.4, label="CPU")
    ax.invert_yaxis()
    ax.set_xlabel("seconds per job (mean)")
    ax.set_title("stages of the default run", fontsize=10)
    ax.grid(alpha=0.3, axis="x")
    ax.legend(fontsize=8)
    with fileio.atomic_open(path, "wb") as f:
        fig.savefig(f, format="png", metadata={"Software": None})


def write_outputs(out: dict[str, Path], m: Measured, info: dict, quick: bool) -> None:
    default = next(r for r in m.runs if "default" in r["series"])
    jobs = [j for j in m.stages if j["run"] == default["run"]]
    summary = [{k: _round(v, 3) for k, v in s.items()} for s in benchspeed.stage_summary(jobs)]
    grow = growth(m)
    tables.write_texts(
        {
            out["workflow"]: tables.format_csv(WORKFLOW_COLUMNS, m.runs),
            out["stages"]: tables.format_csv(STAGE_COLUMNS, _stage_rows(jobs)),
            out["stage_summary"]: tables.format_csv(SUMMARY_COLUMNS, summary),
            out["edges"]: tables.format_csv(EDGE_COLUMNS, m.edges),
            out["fit"]: tables.format_csv(FIT_COLUMNS, m.fit),
            out["growth"]: tables.format_csv(GROWTH_COLUMNS, grow),
            out["summary"]: summary_markdown(m, summary, grow, info, quick),
        }
    )
    figure(out["figure"], m, summary, grow)


# ---------------------------------------------------------------------- run -----


def run(
    outputs: dict[str, str | Path],
    snakefile: str | Path,
    configfile: str | Path,
    quick: bool = False,
    cores: int = 2,
    scratch: str | Path | None = None,
    keep_scratch: bool = False,
) -> Measured:
    """Every measurement of the benchmark, written into `outputs` (keys of OUTPUTS)."""
    out = {k: Path(v) for k, v in outputs.items()}
    sizes = QUICK if quick else FULL
    info = benchspeed.machine_info()
    LOG.info("machine: %s", ", ".join(f"{k} {v}" for k, v in info.items()))
    root = Path(scratch) if scratch else Path(tempfile.mkdtemp(prefix="linecal-speed-"))
    root.mkdir(parents=True, exist_ok=True)
    m = Measured()
    try:
        for plan in sizes.runs:
            work = root / _slug(plan.name)
            if work.exists():
                shutil.rmtree(work)
            m.runs.append(workflow_run(plan, work, cores, snakefile, configfile))
            m.stages += [
                {"run": plan.name, **j}
                for j in benchspeed.read_rule_benchmarks(work / "results/benchmarks/rules")
            ]
            if "default" in plan.series:
                rels = session.discover_sessions(work / "data")
                firsts = sorted({r.rsplit("/", 1)[0]: r for r in reversed(rels)}.values())
                m.edges = edge_throughput(work, firsts[: sizes.edge_sessions], sizes.repeats)
                repeats = max(1, sizes.repeats - 1)
                m.fit = fit_scaling(work, rels[0], sizes.fit_strides, repeats, configfile)
            if not keep_scratch:
                shutil.rmtree(work, ignore_errors=True)
        write_outputs(out, m, info, quick)
    finally:
        if not keep_scratch and not scratch:
            shutil.rmtree(root, ignore_errors=True)
    LOG.info("wrote %s", ", ".join(str(p) for p in out.values()))
    return m
