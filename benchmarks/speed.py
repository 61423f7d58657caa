"""The speed benchmark's measuring tools (benchmarks.speed_benchmark runs them).

    run = run_monitored(["snakemake", ...], cwd=work, log_path=work / "run.log")
    run.wall_s, run.cpu_s, run.peak_rss_mb        # the whole process tree
    proc = best_of(3, lambda: run_process([python, "-c", "pass"]))  # exact CPU, peak RSS
    floor = measure_floor(python, captures_pngs)  # decode every captures.png + one pass
    jobs = read_rule_benchmarks("results/benchmarks/rules")  # the jobs' timing files
    stage_summary(jobs)                           # per rule: jobs, mean/median/max s, CPU, memory
    kept = kept_jobs(work)                        # job scripts of --skip-script-cleanup
    profile = parse_importtime(stderr)            # python -X importtime: seconds per package
    seconds = time_call(func, repeats=3)          # best of the repeats, perf_counter
    fit = linear_fit(sessions, wall_s)            # intercept, slope, r2, worst relative residual
    obs_every = subsample_captures(observations, stride=4)

Timings are not results: they differ run to run and carry no provenance. The
peak memory of a process tree is the largest sum, over one sample, of the
resident set sizes of every process in it (shared pages count once per
process, so it is an upper bound of the memory the tree needs; sampled every
MONITOR_INTERVAL_S, so a peak shorter than that can be missed, and the
monitor's own CPU is recorded beside the run: `Run.monitor_cpu_s`); that of one
process (`run_process`) is its own high-water mark (VmHWM, polled).
"""

from __future__ import annotations

import ast
import csv
import math
import os
import pickle
import platform
import re
import statistics
import subprocess
import sys
import time
from collections import Counter
from collections.abc import Callable, Mapping, Sequence
from dataclasses import dataclass, replace
from pathlib import Path

from linecal.workflow import warm
from linecal.workflow.chain import STAGES as SESSION_STAGES

# the per-session stages in pipeline order, then the ones over all sessions; "session" is
# rule session's job, whose stages write their own timings (linecal.workflow.chain)
SESSION_JOB = "session"
OUTSIDE_STAGES = "session job outside its stages"
# the rules over every session (one job each in the default run)
ACROSS_SESSIONS = ("tables", "crosscheck", "aggregate_figures", "handover", "drift")
STAGES = ("simulate", *SESSION_STAGES, OUTSIDE_STAGES, *ACROSS_SESSIONS)
_STEPS = re.compile(r"(\d+) of (\d+) steps \(\d+%\) done")
# what Snakemake sets in every job's environment (snakemake.shell: the job's threads):
# in the benchmark's own job they are the outer run's, which a user's shell has not
SNAKEMAKE_JOB_VARIABLES = warm.THREAD_VARIABLES
# the process-tree monitor's sampling interval (`run_monitored`), seconds
MONITOR_INTERVAL_S = 0.2


# ----------------------------------------------------------- process trees -----


def _start(cmd: Sequence, cwd, env, out) -> subprocess.Popen:
    """`cmd` started with stdout and stderr to `out` (a file or DEVNULL)."""
    return subprocess.Popen(
        list(map(str, cmd)),
        cwd=cwd,
        env=dict(env) if env is not None else None,
        stdout=out,
        stderr=subprocess.STDOUT,
    )


def user_environment(environ: Mapping[str, str]) -> dict[str, str]:
    """The environment a user's own `snakemake --cores 2` starts in, from that of a job of
    an outer Snakemake run of the workflow (the benchmark's): without
    SNAKEMAKE_JOB_VARIABLES and the jobs' settings the workflow put there
    (`linecal.jobenv.without_job_settings`)."""
    from linecal import jobenv

    environ = jobenv.without_job_settings(environ)
    outer = (*SNAKEMAKE_JOB_VARIABLES, warm.SOCKET_ENV)  # and the outer run's warm server
    return {k: v for k, v in environ.items() if k not in outer}


@dataclass(frozen=True)
class Run:
    """One monitored command: wall and CPU seconds (of the tree, and of the command's own
    process: Snakemake's overhead), peak memory of its tree, exit status; the monitor's
    own CPU seconds (this process's, sampling every `interval_s`)."""

    wall_s: float
    cpu_s: float
    own_cpu_s: float
    peak_rss_mb: float
    returncode: int
    samples: int
    load_before: tuple[float, float, float]
    load_after: tuple[float, float, float]
    monitor_cpu_s: float = math.nan
    interval_s: float = MONITOR_INTERVAL_S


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
    interval_s: float = MONITOR_INTERVAL_S,
) -> Run:
    """Run `cmd` to completion, sampling its process tree's memory every `interval_s`.

    CPU seconds are the user + system time of every descendant that was waited
    for (all of them, for a command that waits for its children, as Snakemake
    does); `own_cpu_s` is the command's own process at its last sample;
    `monitor_cpu_s` this process's CPU meanwhile (the sampling: it runs beside the
    command, on the same cores). stdout and stderr go to `log_path` (else are
    discarded).
    """
    import resource

    import psutil

    before = resource.getrusage(resource.RUSAGE_CHILDREN)
    load_before = os.getloadavg()
    out = open(log_path, "w") if log_path else subprocess.DEVNULL
    try:
        t0, c0 = time.perf_counter(), time.process_time()
        proc = _start(cmd, cwd, env, out)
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
        wall, monitor = time.perf_counter() - t0, time.process_time() - c0
    finally:
        if log_path:
            out.close()
    after = resource.getrusage(resource.RUSAGE_CHILDREN)
    cpu = (after.ru_utime - before.ru_utime) + (after.ru_stime - before.ru_stime)
    peak_mb, load_after = peak / 2**20, os.getloadavg()
    return Run(
        *(wall, cpu, own, peak_mb, proc.returncode, samples, load_before, load_after),
        monitor_cpu_s=monitor,
        interval_s=interval_s,
    )


@dataclass(frozen=True)
class Process:
    """One process run to its end: wall and CPU (user + system) seconds, peak resident
    memory (the high-water mark of its own address space, VmHWM, polled while it runs)."""

    wall_s: float
    cpu_s: float
    peak_rss_mb: float
    returncode: int


HWM_POLL_S = 0.01


def run_process(cmd: Sequence, cwd=None, env=None, log_path=None) -> Process:
    """Run `cmd` and wait for it with os.wait4: its own exact CPU time, and its peak memory.

    Not the kernel's ru_maxrss: Linux carries the parent's high-water mark over the
    fork and exec, so a child of a large process would report the parent's. The
    child's /proc/<pid>/status VmHWM (its address space since exec, a high-water mark
    itself) is polled every HWM_POLL_S instead; growth in its last poll interval is
    missed. stdout and stderr go to `log_path` (else are discarded)."""
    out = open(log_path, "w") if log_path else subprocess.DEVNULL
    try:
        t0 = time.perf_counter()
        proc = _start(cmd, cwd, env, out)
        status_file = f"/proc/{proc.pid}/status"
        hwm_kb = 0
        while True:
            hwm_kb = max(hwm_kb, _vm_hwm_kb(status_file))
            pid, status, usage = os.wait4(proc.pid, os.WNOHANG)
            if pid:
                break
            time.sleep(HWM_POLL_S)
        wall = time.perf_counter() - t0
        proc.returncode = os.waitstatus_to_exitcode(status)  # so Popen does not wait again
    finally:
        if log_path:
            out.close()
    return Process(wall, usage.ru_utime + usage.ru_stime, hwm_kb / 1024, proc.returncode)


def _vm_hwm_kb(status_file: str) -> int:
    """VmHWM of a /proc/<pid>/status, kB (0 once the process is gone or a zombie)."""
    try:
        with open(status_file) as f:
            for line in f:
                if line.startswith("VmHWM:"):
                    return int(line.split()[1])
    except (OSError, ValueError, IndexError):
        pass
    return 0


def best_of(repeats: int, run: Callable[[], Process]) -> Process:
    """The best wall and the best CPU seconds of `repeats` runs (each its own minimum: a
    shared machine only ever adds time), the largest peak memory; a failed run raises."""
    return best([run() for _ in range(max(1, int(repeats)))])


def best(runs: Sequence[Process]) -> Process:
    """`best_of` of runs already made."""
    failed = [p.returncode for p in runs if p.returncode != 0]
    if failed:
        raise RuntimeError(f"a measured process failed (exit {failed[0]})")
    return replace(
        runs[0],
        wall_s=min(p.wall_s for p in runs),
        cpu_s=min(p.cpu_s for p in runs),
        peak_rss_mb=max(p.peak_rss_mb for p in runs),
    )


def snakemake_steps(log_text: str) -> int | None:
    """The number of jobs a Snakemake run reported done (`N of N steps (100%) done`)."""
    found = _STEPS.findall(log_text)
    return int(found[-1][0]) if found else None


# ------------------------------------------------ Snakemake benchmark files -----


def read_rule_benchmarks(folder: str | Path) -> list[dict]:
    """One row per job from the timing files below `folder` (the rules' output `timing`,
    linecal.workflow.stage.job_timing, in the columns of Snakemake's `benchmark:` files).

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


def outside_stages(jobs: Sequence[Mapping]) -> list[dict]:
    """`jobs` with each of rule session's jobs replaced by what it spent outside its
    stages (its own seconds and CPU minus those of the stages its timing files give:
    start-up, imports, Snakemake's wrapper), rule OUTSIDE_STAGES: every second once."""
    stages: dict[str, dict] = {}
    for j in jobs:
        if j["rule"] in SESSION_STAGES:
            mine = stages.setdefault(j["job"], {"s": 0.0, "cpu_s": 0.0})
            mine["s"] += j["s"] if math.isfinite(j["s"]) else 0.0
            mine["cpu_s"] += j["cpu_s"] if math.isfinite(j["cpu_s"]) else 0.0
    out = []
    for j in jobs:
        if j["rule"] != SESSION_JOB:
            out.append(dict(j))
            continue
        inner = stages.get(j["job"], {"s": 0.0, "cpu_s": 0.0})
        out.append(
            {
                **j,
                "rule": OUTSIDE_STAGES,
                "s": j["s"] - inner["s"],
                "cpu_s": j["cpu_s"] - inner["cpu_s"],
            }
        )
    order = {r: i for i, r in enumerate(STAGES)}
    return sorted(out, key=lambda r: (order.get(r["rule"], len(order)), r["rule"], r["job"]))


def stage_summary(jobs: Sequence[Mapping]) -> list[dict]:
    """Per rule (pipeline order): jobs, mean, median, max and total seconds, mean CPU
    seconds, largest peak memory (MB), and its share of all the jobs' seconds. Rule
    session's jobs count by their stages, and apart what they spent outside them
    (`outside_stages`)."""
    jobs = outside_stages(jobs)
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


# ----------------------------------------------------------------- the floor -----

# Issue 15's floor: one process that decodes every captures.png (as the sessions are
# read: OpenCV, samples unchanged) and takes one numpy pass over its pixels. Prints the
# seconds spent in the loop and the number of pixels.
FLOOR_CODE = """
import sys, time
import cv2
import numpy as np
t0 = time.perf_counter()
pixels = total = 0
for path in sys.argv[1:]:
    img = cv2.imread(path, cv2.IMREAD_UNCHANGED)
    total += int(img.sum(dtype=np.uint64))
    pixels += img.size
print(time.perf_counter() - t0, pixels, total)
"""


@dataclass(frozen=True)
class Floor:
    """The floor over `sessions` captures files: the process (start-up, imports, decoding,
    the pass) and, inside it, the decoding and the pass alone; best of the repeats."""

    sessions: int
    megapixels: float
    process: Process
    loop_s: float

    @property
    def per_session_s(self) -> float:
        return self.process.wall_s / self.sessions

    @property
    def per_session_cpu_s(self) -> float:
        return self.process.cpu_s / self.sessions


def measure_floor(python, captures: Sequence, repeats: int = 3, scratch=None) -> Floor:
    """`FLOOR_CODE` run as its own process over the captures files."""
    out = Path(scratch or ".") / "floor.out"
    runs, loops, pixels = [], [], 0
    for _ in range(max(1, int(repeats))):
        runs.append(run_process([python, "-c", FLOOR_CODE, *captures], log_path=out))
        loop_s, pixels, _ = out.read_text().split()[:3]
        loops.append(float(loop_s))
    return Floor(len(captures), int(pixels) / 1e6, best(runs), min(loops))


# ------------------------------------------------------------ per-job costs -----


@dataclass(frozen=True)
class KeptJob:
    """A job script Snakemake kept (--skip-script-cleanup): its rule, session, file."""

    rule: str
    session: str
    script: Path


def kept_jobs(workdir) -> list[KeptJob]:
    """The job scripts of a run with --skip-script-cleanup (.snakemake/scripts), the
    rule and session of each read from the job object its preamble unpickles."""
    jobs = []
    for path in sorted((Path(workdir) / ".snakemake" / "scripts").glob("*.py")):
        job = _preamble_job(path.read_text().splitlines()[1])
        if job is not None:
            wildcards = dict(job.wildcards)
            session = wildcards.get("session") or "/".join(map(str, wildcards.values()))
            # the session figures: one job per lens folder (session_figures_<folder>)
            rule = "session_figures" if job.rule.startswith("session_figures_") else job.rule
            jobs.append(KeptJob(rule, session or "all", path))
    return sorted(jobs, key=lambda j: (j.rule, j.session))


def _preamble_job(line: str):
    """Snakemake's job object from its script preamble's pickle.loads(b'...') (None if
    the line holds none)."""
    for node in ast.walk(ast.parse(line)):
        if (
            isinstance(node, ast.Call)
            and getattr(node.func, "attr", None) == "loads"
            and node.args
            and isinstance(node.args[0], ast.Constant)
            and isinstance(node.args[0].value, bytes)
        ):
            return pickle.loads(node.args[0].value)  # the benchmark's own run wrote it
    return None


_IMPORT_LINE = re.compile(r"import time:\s+(\d+) \|\s+(\d+) \| ( *)(\S+)")


@dataclass(frozen=True)
class ImportProfile:
    """What one process imported (python -X importtime): seconds in all, per top-level
    package, and the modules imported at the top (each with what it pulled in)."""

    seconds: float
    by_package: dict[str, float]
    top_modules: tuple[str, ...]


def parse_importtime(stderr: str) -> ImportProfile:
    """The ImportProfile of `python -X importtime` output (its self times summed)."""
    by_package: Counter = Counter()
    top = []
    for line in stderr.splitlines():
        m = _IMPORT_LINE.match(line)
        if not m:
            continue
        name = m.group(4)
        by_package[name.split(".")[0]] += int(m.group(1)) / 1e6
        if not m.group(3):
            top.append(name)
    return ImportProfile(sum(by_package.values()), dict(by_package.most_common()), tuple(top))


def import_profile(python, script, cwd=None, env=None) -> tuple[ImportProfile, Process]:
    """Run a job script once under -X importtime: what it imports, and the run."""
    log = Path(script).with_suffix(".importtime")
    proc = run_process([python, "-X", "importtime", script], cwd=cwd, env=env, log_path=log)
    return parse_importtime(log.read_text(errors="replace")), proc


def imports_code(modules: Sequence[str], script=None) -> str:
    """Python code importing `modules` in order after the module-search-path lines of
    a job script's preamble (its first statement, up to `;import pickle`)."""
    head = ""
    if script is not None:
        line = Path(script).read_text().splitlines()[1]
        head = line.split(";import pickle", 1)[0] + "\n"
    return head + "".join(f"import {m}\n" for m in modules)


# ------------------------------------------------- Snakemake's own per-job cost -----

NOOP_SNAKEFILE = """
N = int(config["jobs"])


rule all:
    input:
        expand("noop/{kind}/{i}.txt", kind=config["kind"], i=range(N)),


rule noop_shell:
    output:
        "noop/shell/{i}.txt",
    shell:
        "touch {output}"


rule noop_script:
    output:
        "noop/script/{i}.txt",
    script:
        "noop.py"
"""
NOOP_SCRIPT = "open(snakemake.output[0], 'w').close()\n"


def noop_run(snakemake, folder, kind: str, jobs: int, cores: int, env=None) -> Run:
    """A Snakemake run of `jobs` no-op jobs (kind "shell": `touch`; "script": a Python
    script that touches its output) in `folder`, from scratch, in environment `env`
    (None: this process's)."""
    folder = Path(folder)
    folder.mkdir(parents=True, exist_ok=True)
    (folder / "Snakefile").write_text(NOOP_SNAKEFILE)
    (folder / "noop.py").write_text(NOOP_SCRIPT)
    cmd = [
        snakemake,
        "--snakefile", folder / "Snakefile",
        "--directory", folder,
        "--cores", str(cores),
        "--config", f"jobs={jobs}", f"kind={kind}",
        "--forceall",
    ]  # fmt: skip
    return run_monitored(cmd, cwd=folder, env=env, log_path=folder / f"{kind}-{jobs}.log")


def python_executable() -> str:
    """The interpreter of this process (the venv's: the one Snakemake's jobs run)."""
    return sys.executable
