"""The speed benchmark's measuring tools (linecal.studies.speed_benchmark runs them).

    run = run_monitored(["snakemake", ...], cwd=work, log_path=work / "run.log")
    run.wall_s, run.cpu_s, run.peak_rss_mb        # the whole process tree
    jobs = read_rule_benchmarks("results/benchmarks/rules")  # Snakemake benchmark: files
    stage_summary(jobs)                           # per rule: jobs, mean/median/max s, CPU, memory
    seconds = time_call(func, repeats=3)          # best of the repeats, perf_counter
    fit = linear_fit(sessions, wall_s)            # intercept, slope, r2, worst relative residual
    obs_every = subsample_captures(observations, stride=4)

Timings are not results: they differ run to run and carry no provenance. The
peak memory of a process tree is the largest sum, over one sample, of the
resident set sizes of every process in it (shared pages count once per
process, so it is an upper bound of the memory the tree needs).
"""

from __future__ import annotations

import csv
import math
import os
import platform
import re
import statistics
import subprocess
import time
from collections.abc import Callable, Mapping, Sequence
from dataclasses import dataclass
from pathlib import Path

# the per-session stages in pipeline order, then the ones over all sessions
STAGES = (
    "simulate",
    "extract_edges",
    "solve_paper",
    "fit_mrcal",
    "calibration",
    "session_figures",
    "tables",
    "crosscheck",
    "aggregate_figures",
)
_STEPS = re.compile(r"(\d+) of (\d+) steps \(\d+%\) done")


# ----------------------------------------------------------- process trees -----


@dataclass(frozen=True)
class Run:
    """One monitored command: wall and CPU seconds (of the tree, and of the command's own
    process: Snakemake's overhead), peak memory of its tree, exit status."""

    wall_s: float
    cpu_s: float
    own_cpu_s: float
    peak_rss_mb: float
    returncode: int
    samples: int
    load_before: tuple[float, float, float]
    load_after: tuple[float, float, float]


def tree_rss(root) -> int:
    """Summed resident set size (bytes) of a psutil.Process and all its descendants now."""
    import psutil

    try:
        procs = [root, *root.children(recursive=True)]
    except psutil.Error:
        return 0
    total = 0
    for p in procs:
        try:
            total += p.memory_info().rss
        except psutil.Error:
            continue  # ended between listing and reading
    return total


def run_monitored(
    cmd: Sequence[str],
    cwd: str | Path | None = None,
    env: Mapping[str, str] | None = None,
    log_path: str | Path | None = None,
    interval_s: float = 0.2,
) -> Run:
    """Run `cmd` to completion, sampling its process tree's memory every `interval_s`.

    CPU seconds are the user + system time of every descendant that was waited
    for (all of them, for a command that waits for its children, as Snakemake
    does); `own_cpu_s` is the command's own process at its last sample. stdout
    and stderr go to `log_path` (else are discarded).
    """
    import resource

    import psutil

    before = resource.getrusage(resource.RUSAGE_CHILDREN)
    load_before = os.getloadavg()
    out = open(log_path, "w") if log_path else subprocess.DEVNULL
    try:
        t0 = time.perf_counter()
        proc = subprocess.Popen(
            list(map(str, cmd)),
            cwd=cwd,
            env=dict(env) if env is not None else None,
            stdout=out,
            stderr=subprocess.STDOUT,
        )
        root = psutil.Process(proc.pid)
        peak, samples, own = 0, 0, 0.0
        while proc.poll() is None:
            peak = max(peak, tree_rss(root))
            try:
                times = root.cpu_times()
                own = times.user + times.system
            except psutil.Error:
                pass
            samples += 1
            time.sleep(interval_s)
        wall = time.perf_counter() - t0
    finally:
        if log_path:
            out.close()
    after = resource.getrusage(resource.RUSAGE_CHILDREN)
    cpu = (after.ru_utime - before.ru_utime) + (after.ru_stime - before.ru_stime)
    return Run(wall, cpu, own, peak / 2**20, proc.returncode, samples, load_before, os.getloadavg())


def snakemake_steps(log_text: str) -> int | None:
    """The number of jobs a Snakemake run reported done (`N of N steps (100%) done`)."""
    found = _STEPS.findall(log_text)
    return int(found[-1][0]) if found else None


# ------------------------------------------------ Snakemake benchmark files -----


def read_rule_benchmarks(folder: str | Path) -> list[dict]:
    """One row per job from Snakemake `benchmark:` files below `folder`.

    The layout is <folder>/<rule>/<wildcards>.tsv (a rule over all sessions:
    <folder>/<rule>.tsv, job "all"). Columns: rule, job, s, cpu_s, max_rss_mb
    (NaN where Snakemake wrote NA: a job too short to sample); with repeats,
    the mean of each.
    """
    folder = Path(folder)
    rows = []
    for path in sorted(folder.rglob("*.tsv")) if folder.is_dir() else []:
        parts = path.relative_to(folder).with_suffix("").parts
        rule, job = (parts[0], "/".join(parts[1:])) if len(parts) > 1 else (parts[0], "all")
        with open(path, newline="") as f:
            records = list(csv.DictReader(f, delimiter="\t"))
        if not records:
            continue

        def mean(key, records=records):
            values = [_number(r.get(key)) for r in records]
            return statistics.fmean(values) if values else math.nan

        rows.append(
            {
                "rule": rule,
                "job": job,
                "s": mean("s"),
                "cpu_s": mean("cpu_time"),
                "max_rss_mb": mean("max_rss"),
            }
        )
    order = {r: i for i, r in enumerate(STAGES)}
    return sorted(rows, key=lambda r: (order.get(r["rule"], len(order)), r["rule"], r["job"]))


def _number(text) -> float:
    try:
        return float(text)
    except (TypeError, ValueError):
        return math.nan


def stage_summary(jobs: Sequence[Mapping]) -> list[dict]:
    """Per rule (pipeline order): jobs, mean, median, max and total seconds, mean CPU
    seconds, largest peak memory (MB), and its share of all the jobs' seconds."""
    total_all = sum(j["s"] for j in jobs if math.isfinite(j["s"])) or math.nan
    out = []
    for rule in dict.fromkeys(j["rule"] for j in jobs):
        mine = [j for j in jobs if j["rule"] == rule]
        s = [j["s"] for j in mine if math.isfinite(j["s"])]
        cpu = [j["cpu_s"] for j in mine if math.isfinite(j["cpu_s"])]
        rss = [j["max_rss_mb"] for j in mine if math.isfinite(j["max_rss_mb"])]
        out.append(
            {
                "rule": rule,
                "jobs": len(mine),
                "mean_s": statistics.fmean(s) if s else math.nan,
                "median_s": statistics.median(s) if s else math.nan,
                "max_s": max(s) if s else math.nan,
                "total_s": sum(s),
                "mean_cpu_s": statistics.fmean(cpu) if cpu else math.nan,
                "max_rss_mb": max(rss) if rss else math.nan,
                "share_pct": 100.0 * sum(s) / total_all,
            }
        )
    return out


# --------------------------------------------------------------- timing -----


def time_call(func: Callable[[], object], repeats: int = 3) -> tuple[float, object]:
    """(best wall seconds over `repeats` calls of func, the last call's result)."""
    best, result = math.inf, None
    for _ in range(max(1, int(repeats))):
        t0 = time.perf_counter()
        result = func()
        best = min(best, time.perf_counter() - t0)
    return best, result


def linear_fit(x: Sequence[float], y: Sequence[float]) -> dict:
    """Least-squares y = intercept + slope x: also r2 and the largest |residual| / y.

    With fewer than two distinct x the slope is NaN.
    """
    import numpy as np

    x, y = np.asarray(x, dtype=float), np.asarray(y, dtype=float)
    if x.size < 2 or np.unique(x).size < 2:
        return {"intercept": math.nan, "slope": math.nan, "r2": math.nan, "max_rel_residual": 0.0}
    slope, intercept = np.polyfit(x, y, 1)
    fitted = intercept + slope * x
    ss_res = float(np.sum((y - fitted) ** 2))
    ss_tot = float(np.sum((y - y.mean()) ** 2))
    return {
        "intercept": float(intercept),
        "slope": float(slope),
        "r2": 1.0 - ss_res / ss_tot if ss_tot > 0 else 1.0,
        "max_rel_residual": float(np.max(np.abs(y - fitted) / np.abs(y))),
    }


def log_slope(x: Sequence[float], y: Sequence[float]) -> float:
    """The exponent b of y ~ x^b (least squares in log-log); 1 is linear growth."""
    import numpy as np

    x, y = np.asarray(x, dtype=float), np.asarray(y, dtype=float)
    if x.size < 2 or np.unique(x).size < 2:
        return math.nan
    return float(np.polyfit(np.log(x), np.log(y), 1)[0])


def subsample_captures(obs: Mapping, stride: int) -> dict:
    """The observations of every `stride`-th capture (row % stride == 0)."""
    keep = obs["row"] % int(stride) == 0
    return {k: v[keep] for k, v in obs.items()}


# --------------------------------------------------------------- machine -----


def machine_info() -> dict:
    """Cores, CPU model, memory, OS, and the versions of python, numpy, scipy, mrcal, snakemake."""
    import importlib.metadata

    import psutil

    model = platform.processor() or "unknown"
    try:
        for line in Path("/proc/cpuinfo").read_text().splitlines():
            if line.startswith("model name"):
                model = line.split(":", 1)[1].strip()
                break
    except OSError:
        pass
    info = {
        "cores": os.cpu_count(),
        "usable_cores": len(os.sched_getaffinity(0)) if hasattr(os, "sched_getaffinity") else None,
        "cpu": model,
        "memory_gb": round(psutil.virtual_memory().total / 2**30, 1),
        "os": platform.platform(),
        "python": platform.python_version(),
    }
    for dist in ("numpy", "scipy", "mrcal", "snakemake", "matplotlib"):
        try:
            info[dist] = importlib.metadata.version(dist)
        except importlib.metadata.PackageNotFoundError:
            info[dist] = "absent"
    return info


def tree_size_mb(folder: str | Path) -> float:
    """Bytes of every file below `folder`, in MB (0 when it does not exist)."""
    total = 0
    for dirpath, _, filenames in os.walk(folder):
        for name in filenames:
            try:
                total += (Path(dirpath) / name).stat().st_size
            except OSError:
                continue
    return total / 1e6
