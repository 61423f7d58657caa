"""Time the workflow against issue 15's floor: per session, per stage, per job, against the
sensor's size and the number of sessions, with one job per session and one per stage.

    outputs = {key: f"results/benchmarks/speed/{name}" for key, name in OUTPUTS.items()}
    run(outputs, "Snakefile", "config/config.yaml", cores=2, settings=cfg["benchmarks"]["speed"])

The work of rule bench_speed (`snakemake --cores 2 benchmark_speed`). Synthetic
sessions are simulated first (`snakemake --until simulate`, timed apart) and
hard-linked into a fresh folder for each timed run, which is the workflow on
those sessions as data (`simulate: false`): the calibration, not the
simulator, is what is timed, as a user's run on real data. Every run is its
own `snakemake --cores N --directory <folder>` from scratch with the given
Snakefile and config file, so it never touches the checkout's results. In one
benchmark:

- the default run (the config's sessions, the config's own settings: one job per
  session, rule session) and the floor of issue 15 on its sessions
  (`benchmarks.speed.FLOOR_CODE`: one process decoding every captures.png
  and taking one numpy pass over its pixels), measured right after it: their
  ratio, per session, and each stage's share (the timing files its stages write,
  the session job's own timing file, the figure jobs' files). The default run
  is `snakemake` with no target, rule `all` as the user runs it: it draws every
  session's figures (config session_figures: true, the default), so its ratio is
  the one with every figure; its row counts the sessions whose every figure it drew
  (`session_figures`). Only if the config leaves them out is `snakemake figures`
  run after it, timed and set against the same floor with the run ("default +
  figures");
- the same sessions with one job per stage (config session_jobs: stages,
  session_figures: true: the workflow before rule session), its floor and ratio;
- the per-job floor: interpreter start-up, each stage's imports (the very job
  scripts of that run, kept with --skip-script-cleanup, rerun under
  `python -X importtime`, then their imports alone), Snakemake's own cost per
  job (no-op rules), and each job's own time, so the work is what is left;
- the scale benchmark: one session of each sensor preset (2k-16k pixels, one job
  per stage, figures drawn), each stage rerun as its own process for its exact
  time and peak memory, against pixels x captures (a straight-line fit per stage, r2);
- sessions scaling: 1, 10, 50 and 100 small sessions (time per session,
  Snakemake's own share);
- edge extraction throughput and the generalised fit against its
  observations, in this process, on one core.

Outputs: the keys of OUTPUTS (`benchmarks.speed_report` writes them);
summary.md is the page for people. quick: tiny sizes, for the test suite.
Timings are not results: no provenance, and the audit leaves
results/benchmarks/speed out. The load average before and after every run is
recorded: on a shared machine, read the CPU columns.
"""

from __future__ import annotations

import logging
import os
import shutil
import sys
import tempfile
import time
from dataclasses import dataclass, field
from pathlib import Path

import yaml

from benchmarks import speed as benchspeed
from benchmarks import speed_report
from linecal import config, provenance, session
from linecal.errors import LinecalError
from linecal.plots import SESSION_FIGURES
from linecal.workflow import chain, warm

LOG = logging.getLogger(__name__)
SNAKEMAKE = Path(sys.executable).parent / "snakemake"
PYTHON = sys.executable
OUTPUTS = speed_report.OUTPUTS
SESSION_STAGES = benchspeed.SESSION_STAGES  # the per-session rules (workflow.chain's)
# one job per stage, every session's figures drawn: the stage rules' jobs (to rerun alone)
PER_STAGE = {"session_jobs": "stages", "session_figures": True}
AGGREGATE_STAGES = benchspeed.ACROSS_SESSIONS  # the rules over every session
JOB_STAGES = chain.JOB_STAGES  # the stages of rule session's job
SCALE_PRESETS = ("2k-16mm", "4k-25mm", "8k-12mm", "16k-35mm")


@dataclass(frozen=True)
class Sizes:
    """What one mode measures. Simulation blocks override the config's `simulation`."""

    default: dict  # the default run's sessions ({}: the config's)
    sessions: tuple[int, ...]  # the sessions series
    sessions_simulation: dict | None  # its pool (None: the default run's, which joins it)
    scale: tuple[str, ...]  # sensor presets, one session each
    scale_simulation: dict
    noop_jobs: int
    repeats: int
    fit_strides: tuple[int, ...]
    edge_sessions: int  # sessions of the default run timed in-process


def sizes_from_settings(settings: dict | None, simulation: dict | None = None) -> Sizes:
    """The Sizes of config `benchmarks.speed` (the schema's defaults filled in: the
    reduced configuration); `simulation` is the config's block (the board's stripes when
    scale_stripes is null)."""
    s = dict(settings or {})
    stripes = s.get("scale_stripes", 2)
    if stripes is None:
        stripes = ((simulation or {}).get("board") or {}).get("stripes", 10)
    sessions = tuple(int(n) for n in s.get("sessions", (1, 10, 30)))
    return Sizes(
        default={},
        sessions=sessions,
        sessions_simulation={
            "lenses": [s.get("sessions_lens", "06mm")],
            "sessions_per_lens": max(sessions),
            "board": {"stripes": int(s.get("sessions_stripes", 2))},
        },
        scale=tuple(s.get("scale", SCALE_PRESETS)),
        scale_simulation={"sessions_per_lens": 1, "board": {"stripes": int(stripes)}},
        noop_jobs=int(s.get("noop_jobs", 20)),
        repeats=int(s.get("repeats", 2)),
        fit_strides=tuple(int(n) for n in s.get("fit_strides", (16, 4, 1))),
        edge_sessions=int(s.get("edge_sessions", 3)),
    )


FULL = sizes_from_settings(
    {
        "sessions": [1, 10, 50, 100],
        "scale_stripes": 10,
        "repeats": 3,
        "fit_strides": [32, 16, 8, 4, 2, 1],
    }
)
REDUCED = sizes_from_settings({})
QUICK = Sizes(
    default={"lenses": ["06mm"], "sessions_per_lens": 2, "board": {"stripes": 1}},
    sessions=(1,),  # and the default run's 2
    sessions_simulation=None,
    scale=("2k-16mm",),
    scale_simulation={"sessions_per_lens": 1, "board": {"stripes": 1}},
    noop_jobs=3,
    repeats=1,
    fit_strides=(4, 2, 1),
    edge_sessions=1,
)


def sizes_row(sizes: Sizes, cores: int) -> dict:
    """The configuration measured, in words (summary.md's Configuration line)."""
    sim = sizes.sessions_simulation or {}
    return {
        "cores": cores,
        "default run": "the config's sessions" if not sizes.default else str(sizes.default),
        "sessions series": ", ".join(map(str, sizes.sessions))
        + (f" ({sim['lenses'][0]}, {sim['board']['stripes']} stripes)" if sim else ""),
        "scale": ", ".join(sizes.scale)
        + f" ({sizes.scale_simulation.get('board', {}).get('stripes', 'config')} stripes)",
        "repeats": sizes.repeats,
        "no-op jobs": sizes.noop_jobs,
        "fit strides": ", ".join(map(str, sizes.fit_strides)),
    }


@dataclass
class Measured:
    """Everything measured (rows of the output tables, `speed_report`)."""

    info: dict = field(default_factory=dict)
    runs: list[dict] = field(default_factory=list)
    stages: list[dict] = field(default_factory=list)
    floors: list[dict] = field(default_factory=list)
    job_floor: list[dict] = field(default_factory=list)
    imports: list[dict] = field(default_factory=list)
    snakemake: list[dict] = field(default_factory=list)
    scale: list[dict] = field(default_factory=list)
    edges: list[dict] = field(default_factory=list)
    fit: list[dict] = field(default_factory=list)
    chain: list[dict] = field(default_factory=list)
    quick: bool = False
    sizes: dict = field(default_factory=dict)  # what was measured (Sizes, as a mapping)


@dataclass(frozen=True)
class Bench:
    """Where and how the runs are made. env: the Snakemake runs' environment (a user's:
    `benchspeed.user_environment`), not this process's, which is the jobs' (the reruns
    of their scripts run in it)."""

    root: Path
    snakefile: Path
    configfile: Path
    cores: int
    repeats: int
    env: dict | None = None

    def snakemake(self, work: Path, override: dict, *extra) -> list:
        (work / "bench.yaml").write_text(yaml.safe_dump(override))
        return [
            SNAKEMAKE,
            "--snakefile", self.snakefile,
            "--directory", work,
            "--configfile", self.configfile, work / "bench.yaml",
            "--cores", str(self.cores),
            *extra,
        ]  # fmt: skip


# ------------------------------------------------------------------ the runs -----


def _slug(name: str) -> str:
    return "".join(c if c.isalnum() else "-" for c in name).strip("-")


def _checked(run: benchspeed.Run, log: Path, what: str) -> str:
    text = log.read_text(errors="replace")
    if run.returncode != 0:
        raise LinecalError(
            log,
            f"{what} failed (exit {run.returncode}): " + " | ".join(text.strip().splitlines()[-5:]),
            "run the same command by hand in that folder (keep_scratch keeps it)",
        )
    return text


def simulate_pool(b: Bench, name: str, simulation: dict) -> tuple[Path, dict]:
    """Simulate sessions once (snakemake --until simulate); their folder and a
    workflow.csv row of the simulation."""
    work = b.root / f"pool-{_slug(name)}"
    work.mkdir(parents=True)
    cmd = b.snakemake(work, {"simulation": simulation} if simulation else {}, "--until", "simulate")
    LOG.info("simulating %s in %s", name, work)
    run = benchspeed.run_monitored(cmd, cwd=work, env=b.env, log_path=work / "run.log")
    text = _checked(run, work / "run.log", f"simulating {name}")
    row = _run_row(f"simulate {name}", "simulate", work / "data", run, text, b.cores)
    return work / "data", row


def link_sessions(pool: Path, sessions, work: Path) -> Path:
    """Hard links of the sessions' files (the pool's) in work/data."""
    for rel in sessions:
        src, dst = pool / rel, work / "data" / rel
        dst.mkdir(parents=True)
        for f in src.iterdir():
            os.link(f, dst / f.name)
    return work / "data"


def workflow_run(
    b: Bench, name: str, series: str, pool: Path, sessions, keep_scripts=False, override=None
):
    """The workflow on `sessions` of `pool`, from scratch, with the config `override`
    (e.g. PER_STAGE) on top of the config file's: (work folder, its row)."""
    work = b.root / _slug(name)
    work.mkdir(parents=True)
    data = link_sessions(pool, sessions, work)
    extra = ["--skip-script-cleanup"] if keep_scripts else []
    cmd = b.snakemake(work, {"simulate": False, **(override or {})}, *extra)
    LOG.info("%s: %d sessions in %s", name, len(sessions), work)
    run = benchspeed.run_monitored(cmd, cwd=work, env=b.env, log_path=work / "run.log")
    row = _run_row(name, series, data, run, _checked(run, work / "run.log", name), b.cores)
    LOG.info(
        "%s: %d jobs, %.1f s wall, %.1f s CPU (Snakemake %.1f s), peak %.0f MB, load %.1f",
        *(name, row["jobs"] or 0, row["wall_s"], row["cpu_s"], row["snakemake_cpu_s"]),
        *(row["peak_rss_mb"], row["load_before"]),
    )
    return work, row


def _run_row(name, series, data: Path, run: benchspeed.Run, text: str, cores: int) -> dict:
    captures, megapixels, sessions = _data_size(data)
    return {
        "run": name,
        "series": series,
        "sessions": sessions,
        "captures": captures,
        "megapixels": round(megapixels, 2),
        "jobs": benchspeed.snakemake_steps(text),
        "cores": cores,
        "wall_s": round(run.wall_s, 2),
        "cpu_s": round(run.cpu_s, 2),
        "parallelism": round(run.cpu_s / run.wall_s, 2),
        "snakemake_cpu_s": round(run.own_cpu_s, 2),
        "monitor_cpu_s": round(run.monitor_cpu_s, 3),
        "peak_rss_mb": round(run.peak_rss_mb, 1),
        "data_mb": round(benchspeed.tree_size_mb(data), 1),
        "load_before": round(run.load_before[0], 2),
        "load_after": round(run.load_after[0], 2),
    }


def _data_size(data: Path) -> tuple[int, float, int]:
    """(captures, megapixels, sessions) of the sessions below `data`."""
    captures, megapixels, sessions = 0, 0.0, 0
    for rel in session.discover_sessions(data):
        n, pixels = _session_size(data / rel)
        captures += n
        megapixels += n * pixels / 1e6
        sessions += 1
    return captures, megapixels, sessions


def _session_size(folder: Path) -> tuple[int, int]:
    """(captures, pixels) of one session folder."""
    meta = session.read_session_meta(folder / "session.yaml")
    with open(folder / "turntable.vnl") as f:
        n = sum(1 for line in f if line.strip() and not line.startswith("#"))
    return n, int(meta["sensor"]["pixels"])


def rule_jobs(work: Path, run: str) -> list[dict]:
    return [
        {"run": run, **j}
        for j in benchspeed.read_rule_benchmarks(work / "results/benchmarks/rules")
    ]


# ------------------------------------------------------------- the floors -----


def figures_drawn(work: Path, rels) -> int:
    """How many of the sessions `rels` have every session figure in `work`'s results."""
    return sum(
        all(
            (
                chain.session_paths(work / "data", work / "results", rel).figures / f"{name}.png"
            ).is_file()
            for name in SESSION_FIGURES
        )
        for rel in rels
    )


def floor_row(b: Bench, row: dict, data: Path) -> dict:
    """The floor on the sessions of a run, and the run's ratio to it (wall and CPU)."""
    captures = [data / rel / "captures.png" for rel in session.discover_sessions(data)]
    f = benchspeed.measure_floor(PYTHON, captures, b.repeats, b.root)
    n = row["sessions"]
    out = {
        "run": row["run"],
        "sessions": n,
        "megapixels": round(f.megapixels, 2),
        "floor_wall_s": round(f.process.wall_s, 3),
        "floor_cpu_s": round(f.process.cpu_s, 3),
        "decode_pass_s": round(f.loop_s, 3),
        "floor_per_session_s": round(f.per_session_s, 4),
        "workflow_per_session_s": round(row["wall_s"] / n, 3),
        "ratio": round(row["wall_s"] / f.process.wall_s, 1),
        "floor_cpu_per_session_s": round(f.per_session_cpu_s, 4),
        "workflow_cpu_per_session_s": round(row["cpu_s"] / n, 3),
        "cpu_ratio": round(row["cpu_s"] / f.process.cpu_s, 1),
        "load": round(os.getloadavg()[0], 2),
    }
    LOG.info(
        "%s: floor %.3f s per session, workflow %.2f s: %.0fx (CPU %.0fx)",
        *(row["run"], out["floor_per_session_s"], out["workflow_per_session_s"]),
        *(out["ratio"], out["cpu_ratio"]),
    )
    return out


def job_floors(b: Bench, work: Path, m: Measured) -> tuple[str, dict]:
    """Per stage: start-up, imports, the job's own run (the default run's kept scripts of
    its first session, and of the rules over all sessions); Snakemake's own per-job cost.
    Returns that first session and its stages' runs ({rule: (Process, load)}: `stage_rows`)."""
    startup = benchspeed.best_of(b.repeats, lambda: benchspeed.run_process([PYTHON, "-c", "pass"]))
    kept = benchspeed.kept_jobs(work)
    first = min(j.session for j in kept if j.rule == SESSION_STAGES[0])
    runs = {}
    for rule in SESSION_STAGES + AGGREGATE_STAGES:
        job = next(j for j in kept if j.rule == rule and j.session in (first, "all"))
        profile, _ = benchspeed.import_profile(PYTHON, job.script, cwd=work)
        code = benchspeed.imports_code(profile.top_modules, job.script)
        # two at least: a process of imports alone is short, one load spike (the machine
        # is shared) would put it above the whole job it is part of
        imports = benchspeed.best_of(
            max(2, b.repeats),
            lambda code=code: benchspeed.run_process([PYTHON, "-c", code], cwd=work),
        )
        whole = benchspeed.best_of(
            b.repeats, lambda s=job.script: benchspeed.run_process([PYTHON, s], cwd=work)
        )
        m.job_floor.append(_job_floor_row(rule, job.session, startup, imports, whole, profile))
        runs[rule] = (whole, os.getloadavg()[0])
        m.imports += [
            {"rule": rule, "package": pkg, "import_s": round(sec, 4)}
            for pkg, sec in profile.by_package.items()
            if sec >= 0.005
        ]
        LOG.info(
            "%s: start-up + imports %.2f s CPU of the job's %.2f s (%s)",
            *(rule, imports.cpu_s, whole.cpu_s, m.job_floor[-1]["top_imports"]),
        )
    m.job_floor.append(kernel_load_row(b, startup))
    return first, {rule: runs[rule] for rule in SESSION_STAGES}


def _job_floor_row(rule, session_path, startup, imports, whole, profile) -> dict:
    top = sorted(profile.by_package.items(), key=lambda kv: -kv[1])[:5]
    return {
        "stage": rule,
        "session": session_path,
        "startup_s": round(startup.wall_s, 3),
        "startup_cpu_s": round(startup.cpu_s, 3),
        "imports_wall_s": round(imports.wall_s, 3),
        "imports_cpu_s": round(imports.cpu_s, 3),
        "importtime_s": round(profile.seconds, 3),
        "modules": len(profile.top_modules),
        "job_wall_s": round(whole.wall_s, 3),
        "job_cpu_s": round(whole.cpu_s, 3),
        "job_peak_mb": round(whole.peak_rss_mb, 1),
        "work_cpu_s": round(whole.cpu_s - imports.cpu_s, 3),
        "fixed_share_pct": round(100 * imports.cpu_s / whole.cpu_s, 1),
        "top_imports": " ".join(f"{k}:{v:.2f}" for k, v in top),
    }


KERNEL_IMPORT = "import numpy as np\nfrom linecal import edges, _edge_kernels\n"
KERNEL_CALL = (
    "edges.detect_edges(np.zeros((2, 64), np.uint8))\n"
    "edges.track_stripe(np.array([0, 1]), np.array([10.0, 10.5]), np.array([1, 1]),"
    " np.array([0.0, 0.1]), 0, 5.0, 100.0)\n"
)


def warm_kernels() -> float:
    """Compile the edge kernels into numba's cache if they are not there (seconds)."""
    code = KERNEL_IMPORT + KERNEL_CALL + KERNEL_CALL.replace("np.uint8", "np.uint16")
    return benchspeed.run_process([PYTHON, "-c", code]).wall_s


def warm_kernels_here() -> None:
    """Load the edge kernels (both sample types) in this process, so that the in-process
    timings leave their first-call loading out (kernel_load_row measures it apart)."""
    code = KERNEL_IMPORT + KERNEL_CALL + KERNEL_CALL.replace("np.uint8", "np.uint16")
    exec(compile(code, "<warm kernels>", "exec"), {})  # the module's own constant code


def kernel_load_row(b: Bench, startup) -> dict:
    """The edge stage's numba kernels loaded from the cache at their first call: a process
    that imports them and calls them on a tiny input, against one that only imports."""
    imports = benchspeed.best_of(
        b.repeats, lambda: benchspeed.run_process([PYTHON, "-c", KERNEL_IMPORT])
    )
    called = benchspeed.best_of(
        b.repeats, lambda: benchspeed.run_process([PYTHON, "-c", KERNEL_IMPORT + KERNEL_CALL])
    )
    return {
        "stage": "edge kernels (numba cache)",
        "session": "",
        "startup_s": round(startup.wall_s, 3),
        "startup_cpu_s": round(startup.cpu_s, 3),
        "imports_wall_s": round(imports.wall_s, 3),
        "imports_cpu_s": round(imports.cpu_s, 3),
        "job_wall_s": round(called.wall_s, 3),
        "job_cpu_s": round(called.cpu_s, 3),
        "job_peak_mb": round(called.peak_rss_mb, 1),
        "work_cpu_s": round(called.cpu_s - imports.cpu_s, 3),
        "top_imports": "first call: detect_rows (uint8), track_sweep",
    }


def snakemake_noop(b: Bench, jobs: int) -> list[dict]:
    """No-op rules (shell `touch`, and a Python script) with 1 and `jobs` jobs."""
    rows = []
    for kind in ("shell", "script"):
        for n in (1, jobs):
            folder = b.root / f"noop-{kind}-{n}"
            run = benchspeed.noop_run(SNAKEMAKE, folder, kind, n, b.cores, b.env)
            _checked(run, folder / f"{kind}-{n}.log", f"the no-op {kind} run")
            rows.append(
                {
                    "kind": kind,
                    "jobs": n,
                    "cores": b.cores,
                    "wall_s": round(run.wall_s, 3),
                    "cpu_s": round(run.cpu_s, 3),
                    "snakemake_cpu_s": round(run.own_cpu_s, 3),
                    "load": round(run.load_before[0], 2),
                }
            )
    return rows


# ----------------------------------------------------------------- the scale -----


def stage_reruns(b: Bench, work: Path, label: str, data: Path, rel: str) -> list[dict]:
    """Each per-session stage of `rel` rerun as its own process (its kept job script):
    exact CPU seconds and peak memory, with the session's size (`stage_rows`)."""
    kept = {j.rule: j for j in benchspeed.kept_jobs(work) if j.session in (rel, "all")}
    runs = {}
    for rule in SESSION_STAGES:
        p = benchspeed.run_process([PYTHON, kept[rule].script], cwd=work)
        if p.returncode != 0:
            raise LinecalError(kept[rule].script, f"{rule} failed on rerun", "run it by hand")
        runs[rule] = (p, os.getloadavg()[0])
    return stage_rows(label, data, rel, runs)


def stage_rows(label: str, data: Path, rel: str, runs: dict) -> list[dict]:
    """The scale table's rows of session `rel`'s stage runs ({rule: (Process, the load
    average just after it)})."""
    captures, pixels = _session_size(data / rel)
    rows = []
    for rule, (p, load) in runs.items():
        rows.append(
            {
                "sensor": label,
                "session": rel,
                "pixels": pixels,
                "captures": captures,
                "megapixels": round(captures * pixels / 1e6, 2),
                "stage": rule,
                "wall_s": round(p.wall_s, 3),
                "cpu_s": round(p.cpu_s, 3),
                "peak_rss_mb": round(p.peak_rss_mb, 1),
                "load": round(load, 2),
            }
        )
        LOG.info("%s %s: %.2f s CPU, peak %.0f MB", label, rule, p.cpu_s, p.peak_rss_mb)
    return rows


def scale_benchmark(b: Bench, sizes: Sizes, m: Measured) -> None:
    """One session of each sensor preset: the workflow, the floor, each stage rerun."""
    sim = {**sizes.scale_simulation, "lenses": list(sizes.scale)}
    pool, row = simulate_pool(b, "scale", sim)
    m.runs.append(row)
    for preset in sizes.scale:
        rel = next(r for r in session.discover_sessions(pool) if f"/{preset}/" in f"/{r}/")
        work, row = workflow_run(
            b, f"scale {preset}", "scale", pool, [rel], keep_scripts=True, override=PER_STAGE
        )
        m.runs.append(row)
        m.stages += rule_jobs(work, row["run"])
        m.floors.append(floor_row(b, row, work / "data"))
        m.scale += stage_reruns(b, work, preset, work / "data", rel)
        m.edges += edge_throughput(work, [rel], 1, preset)
        shutil.rmtree(work, ignore_errors=True)


# ----------------------------------------------------- in-process timings -----


def edge_throughput(work: Path, sessions, repeats: int, label: str = "default") -> list[dict]:
    """linecal.edges.extract_session on each session's captures in this process, one
    core, the kernels loaded first: the best wall and CPU seconds of the repeats (two at
    least)."""
    from linecal import edges

    warm_kernels_here()
    rows = []
    for rel in sessions:
        d = work / "data" / rel
        s = session.load_session_files(d / "session.yaml", d / "captures.png", d / "turntable.vnl")
        args = (s.image, s.stripe, s.pan_deg, s.reference_row, s.u_m_px, s.fx_guess_px)
        wall, cpu, obs = float("inf"), float("inf"), None
        for _ in range(max(2, repeats)):  # the first may load kernels warm_kernels_here missed
            t0, c0 = time.perf_counter(), time.process_time()
            _, obs = edges.extract_session(*args, edges.EdgeSettings(), flat_field=s.flat_field)
            wall = min(wall, time.perf_counter() - t0)
            cpu = min(cpu, time.process_time() - c0)
        mpx = s.image.size / 1e6
        rows.append(
            {
                "sensor": label,
                "session": rel,
                "captures": s.image.shape[0],
                "pixels": s.image.shape[1],
                "megapixels": round(mpx, 3),
                "observations": len(obs["row"]),
                "seconds": round(wall, 3),
                "cpu_s": round(cpu, 3),
                "mpx_per_s": round(mpx / wall, 2),
                "mpx_per_cpu_s": round(mpx / cpu, 2),
            }
        )
        LOG.info("edges %s: %.1f Mpx, %.2f s CPU: %.1f Mpx/s per core", rel, mpx, cpu, mpx / cpu)
        del s, args
    return rows


def fit_scaling(work: Path, rel: str, strides, repeats: int, configfile) -> list[dict]:
    """linecal.linefit.fit_session on every stride-th capture of one session, one core,
    from the nominal focal length as the workflow's fit starts (no paper.yaml needed)."""
    import numpy as np

    from linecal import linefit
    from linecal.workflow import steps

    res = work / "results" / "sessions" / rel
    obs = steps.read_observations(res / "observations.vnl.gz")
    meta = session.read_session_meta(work / "data" / rel / "session.yaml")
    fs = config.settings(
        linefit.FitSettings, config.load_config(configfile)["mrcal_fit"], "mrcal_fit"
    )
    rows = []
    for stride in strides:
        part = benchspeed.subsample_captures(obs, stride)
        try:
            seconds, fit = benchspeed.time_call(
                lambda part=part: linefit.fit_session(part, meta, fs), repeats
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
        LOG.info("fit, every %d-th capture: %d obs in %.2f s", stride, part["u_px"].size, seconds)
    return rows


# ------------------------------------------------------ one job per session -----


def session_jobs(jobs) -> list[dict]:
    """One row per rule session job of `jobs` (rule_jobs of one run): the job's wall,
    CPU and peak memory (its benchmark file), the wall seconds of each of its stages
    (their timing files) and what it spent outside them."""
    out = []
    for j in (j for j in jobs if j["rule"] == benchspeed.SESSION_JOB):
        stages = {s["rule"]: s for s in jobs if s["job"] == j["job"] and s["rule"] in JOB_STAGES}
        inside = sum(s["s"] for s in stages.values())
        out.append(
            {
                "session": j["job"],
                "job_wall_s": round(j["s"], 3),
                "job_cpu_s": round(j["cpu_s"], 3),
                "job_peak_mb": round(j["max_rss_mb"], 1),
                "outside_stages_s": round(j["s"] - inside, 3),
                **{f"{name}_s": round(stages[name]["s"], 3) for name in stages},
            }
        )
    return out


def figures_run(b: Bench, work: Path, data: Path, run_row: dict, m: Measured) -> None:
    """`snakemake figures` in a finished run's folder (the session figures a default run
    leaves out with config session_figures: false), timed; its row, its jobs, and the
    run with it against the floor of the same sessions."""
    cmd = b.snakemake(work, {"simulate": False}, "figures")
    LOG.info("figures of %s in %s", run_row["run"], work)
    log = work / "figures.log"
    run = benchspeed.run_monitored(cmd, cwd=work, env=b.env, log_path=log)
    name = f"{run_row['run']}: snakemake figures"
    row = _run_row(name, "figures", data, run, _checked(run, log, name), b.cores)
    m.runs.append(row)
    m.stages += [
        {**j, "run": name} for j in rule_jobs(work, name) if j["rule"] == "session_figures"
    ]
    both = {
        **run_row,
        "run": f"{run_row['run']} + figures",
        "wall_s": round(run_row["wall_s"] + row["wall_s"], 2),
        "cpu_s": round(run_row["cpu_s"] + row["cpu_s"], 2),
    }
    m.floors.append(floor_row(b, both, data))


# ------------------------------------------------------------------- run -----


def default_benchmark(b: Bench, sizes: Sizes, m: Measured, configfile) -> tuple[Path, list]:
    """The default run (one job per session, every session's figures) and its floor and
    stage shares (`figures_run` if it left figures out); the same sessions with one job
    per stage, its floor, per-job floor and stage reruns; in-process timings. Returns the
    pool and its sessions (the quick sessions series)."""
    pool, row = simulate_pool(b, "default", sizes.default)
    m.runs.append(row)
    rels = session.discover_sessions(pool)
    series = "default" if sizes.sessions_simulation else "default sessions"
    work, row = workflow_run(b, "default", series, pool, rels)
    row["session_figures"] = figures_drawn(work, rels)
    m.runs.append(row)
    jobs = rule_jobs(work, row["run"])
    m.stages += jobs
    m.chain = session_jobs(jobs)
    m.floors.append(floor_row(b, row, work / "data"))
    if row["session_figures"] < row["sessions"]:  # the config leaves them out of rule all
        figures_run(b, work, work / "data", row, m)
    firsts = sorted({r.rsplit("/", 1)[0]: r for r in reversed(rels)}.values())
    m.edges += edge_throughput(work, firsts[: sizes.edge_sessions], b.repeats)
    m.fit = fit_scaling(work, rels[0], sizes.fit_strides, max(1, b.repeats - 1), configfile)
    shutil.rmtree(work, ignore_errors=True)
    name = "default, one job per stage"
    work, row = workflow_run(b, name, "stages", pool, rels, keep_scripts=True, override=PER_STAGE)
    m.runs.append(row)
    m.stages += rule_jobs(work, row["run"])
    m.floors.append(floor_row(b, row, work / "data"))
    first, runs = job_floors(b, work, m)  # its job reruns are the scale table's rows too
    m.scale += stage_rows("default (06mm)", work / "data", first, runs)
    shutil.rmtree(work, ignore_errors=True)
    return pool, rels


def sessions_benchmark(b: Bench, sizes: Sizes, m: Measured, pool: Path, rels) -> None:
    """The workflow on 1 .. N sessions (the default run's pool in quick mode)."""
    if sizes.sessions_simulation is not None:
        pool, row = simulate_pool(b, "sessions", sizes.sessions_simulation)
        m.runs.append(row)
        rels = session.discover_sessions(pool)
    for n in sizes.sessions:
        if n > len(rels):
            raise ValueError(f"the sessions series asks for {n} of {len(rels)} sessions")
        work, row = workflow_run(b, f"{n} sessions", "sessions", pool, rels[:n])
        m.runs.append(row)
        m.stages += rule_jobs(work, row["run"])
        m.floors.append(floor_row(b, row, work / "data"))
        shutil.rmtree(work, ignore_errors=True)


def run(
    outputs: dict[str, str | Path],
    snakefile: str | Path,
    configfile: str | Path,
    quick: bool = False,
    cores: int = 2,
    settings: dict | None = None,
    simulation: dict | None = None,
    scratch: str | Path | None = None,
    keep_scratch: bool = False,
) -> Measured:
    """Every measurement of the benchmark, written into `outputs` (keys of OUTPUTS).
    settings: config `benchmarks.speed` (None: the reduced configuration), simulation: the
    config's `simulation` block; quick: the QUICK sizes instead. The Snakemake runs start in
    a user's environment (`benchspeed.user_environment`), its other processes in this one's
    (the jobs')."""
    sizes = QUICK if quick else sizes_from_settings(settings, simulation)
    # every process it starts runs BLAS on one thread, as the workflow's jobs do: the rule
    # holds every core, and Snakemake sets OMP/OPENBLAS/MKL_NUM_THREADS to its threads
    config.set_job_environment()
    warm.forget()  # its reruns of job scripts: in their own processes, not an outer server
    env = benchspeed.user_environment(os.environ)  # the Snakemake runs': a user's shell's
    root = Path(scratch) if scratch else Path(tempfile.mkdtemp(prefix="linecal-speed-"))
    if root.exists() and any(root.iterdir()):
        shutil.rmtree(root)
    root.mkdir(parents=True, exist_ok=True)
    b = Bench(
        *(root, Path(snakefile).resolve(), Path(configfile).resolve(), cores, sizes.repeats),
        env=env,
    )
    git = provenance.git_state()
    sizes_info = sizes_row(sizes, cores)
    sizes_info["commit"] = git["commit"][:7] + (" with uncommitted changes" if git["dirty"] else "")
    m = Measured(info=benchspeed.machine_info(), quick=quick, sizes=sizes_info)
    LOG.info("machine: %s", ", ".join(f"{k} {v}" for k, v in m.info.items()))
    try:
        LOG.info("edge kernels compiled or loaded in %.1f s", warm_kernels())
        pool, rels = default_benchmark(b, sizes, m, configfile)
        sessions_benchmark(b, sizes, m, pool, rels)
        scale_benchmark(b, sizes, m)
        m.snakemake = snakemake_noop(b, sizes.noop_jobs)
        speed_report.write_outputs({k: Path(v) for k, v in outputs.items()}, m)
    finally:
        if not keep_scratch:
            shutil.rmtree(root, ignore_errors=True)
    LOG.info("wrote %s", ", ".join(str(p) for p in outputs.values()))
    return m
