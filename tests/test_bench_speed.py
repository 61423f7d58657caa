"""The speed benchmark (benchmarks.speed_benchmark, its tools benchmarks.speed).

Proves:
- Snakemake `benchmark:` files are read into one row per job (rule, session,
  seconds, CPU, memory; NA as NaN) and summarised per rule in pipeline order;
- the growth fits give the slope of a straight line and the exponent of a
  power law;
- the peak memory of a process tree is the sum over its processes (a child
  and a grandchild each holding memory), and its CPU time is counted;
- the peak memory of one process is its own, not the high-water mark of the
  large process that started it (which Linux's ru_maxrss would report);
- the monitor samples a known child at its interval and states its own CPU, which
  is a small part of the child's time (it does not take a core beside the run);
- the Snakemake runs the benchmark times start in a user's environment: of a job of
  an outer Snakemake run (the benchmark's own), only what Snakemake set for the job
  (its thread variables) differs from the shell it was started from, and those go;
- `python -X importtime` output is read into seconds per top-level package and
  the modules imported at the top;
- config benchmarks.speed gives the benchmark's sizes (the reduced configuration
  by default, as config.yaml states it; scale_stripes null: the board's);
- the audit leaves the timings out (results/benchmarks/rules and speed) but
  still judges results/benchmarks/accuracy;
- the default run does not run the benchmark;
- the default run's figures are counted per session: a session counts when every one
  of its figures exists (the default run is rule all, whatever it draws);
- a session job (rule session) is summarised by its stages' timing files and what it
  spent outside them, each second once;
- issue 21's target (20x the floor per session) is judged on the run with every
  session figure: the default run when rule all drew them, else it with
  `snakemake figures` after it;
- the quick mode runs end to end (simulations, the default run (one job per session,
  every session's figures) and its floor, the run with one job per stage and the per-job floor, a
  session series, one sensor preset, no-op Snakemake runs, the in-process timings)
  and writes every table and the figure with sane numbers. It checks that figures
  are produced, not that a timing is met.

The quick mode and the process-tree sampling take wall time and bounds that a loaded
machine can break: they are marked `bench`, left out of `make test`, run by `make bench`.
"""

import csv
import math
import os
import subprocess
import sys
import tempfile
import textwrap
from pathlib import Path

import pytest
import yaml

from benchmarks import speed as benchspeed
from benchmarks import speed_benchmark, speed_report
from linecal import audit, config, jobenv
from linecal.plots import SESSION_FIGURES

ROOT = Path(__file__).resolve().parents[1]
SNAKEMAKE = Path(sys.executable).parent / "snakemake"
HEADER = "s\th:m:s\tmax_rss\tmax_vms\tmax_uss\tmax_pss\tio_in\tio_out\tmean_load\tcpu_time\n"


def read_csv(path):
    with open(path, newline="") as f:
        return list(csv.DictReader(f))


def write_tsv(path: Path, *rows: str) -> None:
    path.parent.mkdir(parents=True, exist_ok=True)
    path.write_text(HEADER + "".join(r + "\n" for r in rows))


def test_rule_benchmarks_are_read_and_summarised(tmp_path):
    rules = tmp_path / "rules"
    write_tsv(rules / "tables.tsv", "1.5\t0:00:01\t80.0\t1\t1\t1\t0\t0\t50\t1.2")
    write_tsv(
        rules / "extract_edges" / "synthetic" / "06mm" / "s01.tsv",
        "4.0\t0:00:04\t400.0\t1\t1\t1\t0\t0\t90\t3.5",
    )
    write_tsv(
        rules / "extract_edges" / "synthetic" / "06mm" / "s02.tsv",
        "6.0\t0:00:06\tNA\tNA\tNA\tNA\tNA\tNA\tNA\tNA",
    )
    write_tsv(
        rules / "simulate" / "synthetic" / "06mm" / "s01.tsv",
        "2.0\t0:00:02\t200.0\t1\t1\t1\t0\t0\t90\t1.8",
        "3.0\t0:00:03\t220.0\t1\t1\t1\t0\t0\t90\t2.2",  # a repeat: the mean
    )
    jobs = benchspeed.read_rule_benchmarks(rules)
    assert [(j["rule"], j["job"]) for j in jobs] == [
        ("simulate", "synthetic/06mm/s01"),
        ("extract_edges", "synthetic/06mm/s01"),
        ("extract_edges", "synthetic/06mm/s02"),
        ("tables", "all"),
    ]  # pipeline order
    assert jobs[0]["s"] == 2.5 and jobs[0]["cpu_s"] == 2.0 and jobs[0]["max_rss_mb"] == 210.0
    assert math.isnan(jobs[2]["cpu_s"]) and math.isnan(jobs[2]["max_rss_mb"])
    summary = {s["rule"]: s for s in benchspeed.stage_summary(jobs)}
    edges = summary["extract_edges"]
    assert edges["jobs"] == 2 and edges["mean_s"] == 5.0 and edges["max_s"] == 6.0
    assert edges["mean_cpu_s"] == 3.5 and edges["max_rss_mb"] == 400.0
    assert sum(s["share_pct"] for s in summary.values()) == pytest.approx(100.0)
    assert benchspeed.read_rule_benchmarks(tmp_path / "none") == []


def test_a_session_job_counts_by_its_stages_and_what_it_spent_outside_them(tmp_path):
    """Rule session's job (its benchmark file) and the timing files its stages write
    (linecal.workflow.stage.write_timing): each second once in the summary."""
    from linecal.workflow import stage

    rules = tmp_path / "rules"
    write_tsv(rules / "session" / "lab" / "s01.tsv", "5.0\t0:00:05\t300.0\t1\t1\t1\t0\t0\t90\t4.5")
    stage.write_timing(rules / "extract_edges" / "lab" / "s01.tsv", 2.0, 1.75, 250.0)
    stage.write_timing(rules / "fit_mrcal" / "lab" / "s01.tsv", 1.5, 1.25, 290.0)
    jobs = benchspeed.read_rule_benchmarks(rules)
    assert {j["rule"] for j in jobs} == {"session", "extract_edges", "fit_mrcal"}
    fit = next(j for j in jobs if j["rule"] == "fit_mrcal")
    assert (fit["s"], fit["cpu_s"], fit["max_rss_mb"]) == (1.5, 1.25, 290.0)
    summary = {s["rule"]: s for s in benchspeed.stage_summary(jobs)}
    assert list(summary) == ["extract_edges", "fit_mrcal", benchspeed.OUTSIDE_STAGES]
    outside = summary[benchspeed.OUTSIDE_STAGES]
    assert outside["mean_s"] == pytest.approx(1.5) and outside["mean_cpu_s"] == pytest.approx(1.5)
    assert summary["extract_edges"]["share_pct"] == pytest.approx(40.0)  # 2 of the job's 5 s
    assert sum(s["share_pct"] for s in summary.values()) == pytest.approx(100.0)


def test_growth_fits():
    line = benchspeed.linear_fit([1, 10, 50], [12.0, 57.0, 257.0])
    assert line["slope"] == pytest.approx(5.0) and line["intercept"] == pytest.approx(7.0)
    assert line["r2"] == pytest.approx(1.0) and line["max_rel_residual"] < 1e-9
    assert benchspeed.log_slope([1, 2, 4, 8], [3, 12, 48, 192]) == pytest.approx(2.0)
    assert math.isnan(benchspeed.linear_fit([3], [1.0])["slope"])
    assert benchspeed.snakemake_steps("1 of 3 steps (33%) done\n3 of 3 steps (100%) done") == 3


@pytest.mark.bench
def test_peak_memory_is_summed_over_the_process_tree(tmp_path):
    child = textwrap.dedent(
        """
        import subprocess, sys, time
        hold = "a = bytearray(150 * 2**20); a[::4096] = b'x' * len(a[::4096]); time.sleep(1.5)"
        g = subprocess.Popen([sys.executable, "-c", "import time\\n" + hold])
        exec(hold)
        g.wait()
        """
    )
    run = benchspeed.run_monitored(
        [sys.executable, "-c", child], log_path=tmp_path / "log", interval_s=0.05
    )
    assert run.returncode == 0 and run.wall_s >= 1.5 and run.samples > 5
    assert run.peak_rss_mb > 290  # two processes holding 150 MB each
    assert run.cpu_s > 0


@pytest.mark.bench
def test_the_monitor_samples_at_its_interval_and_states_its_cost(tmp_path):
    hold = "a = bytearray(100 * 2**20); a[::4096] = b'x' * len(a[::4096]); time.sleep(2.0)"
    run = benchspeed.run_monitored(
        [sys.executable, "-c", "import time\n" + hold], log_path=tmp_path / "log", interval_s=0.1
    )
    assert run.returncode == 0 and run.interval_s == 0.1 and run.peak_rss_mb > 100
    assert 10 <= run.samples <= run.wall_s / 0.1 + 1  # one sample per interval, no more
    assert 0 < run.monitor_cpu_s < 0.1 * run.wall_s, run  # a tenth of a core would fail


def test_the_timed_runs_get_a_users_environment(tmp_path):
    # an outer run of a workflow that sets the jobs' environment (as rules/common.smk
    # does), and a `script:` job of every core in it (as rule bench_speed)
    (tmp_path / "Snakefile").write_text(
        textwrap.dedent(
            """
            from linecal import jobenv
            jobenv.set_job_environment()

            rule all:
                output: "env.yaml"
                threads: workflow.cores
                script: "env.py"
            """
        )
    )
    (tmp_path / "env.py").write_text(
        "import os, yaml\nyaml.safe_dump(dict(os.environ), open(snakemake.output[0], 'w'))\n"
    )
    shell = jobenv.without_job_settings(os.environ)  # a user's (this test's has them)
    shell = {k: v for k, v in shell.items() if k not in benchspeed.SNAKEMAKE_JOB_VARIABLES}
    shell["MALLOC_TRIM_THRESHOLD_"] = "1048576"  # a user's own setting
    subprocess.run(
        [SNAKEMAKE, "--cores", "2", "-q"], cwd=tmp_path, env=shell, check=True, capture_output=True
    )
    job = yaml.safe_load((tmp_path / "env.yaml").read_text())

    def differ(env):  # the shell's bookkeeping (the last command, the folder) aside
        return {k for k in set(env) | set(shell) if env.get(k) != shell.get(k)} - {"_", "PWD"}

    assert set(benchspeed.SNAKEMAKE_JOB_VARIABLES) <= differ(job)  # the outer job's
    assert "NUMPY_MADVISE_HUGEPAGE" in differ(job)  # the workflow's, for its jobs
    user = benchspeed.user_environment(job)
    # all that is left: the temporary folder Snakemake names, the one tempfile uses anyway
    assert {user.get(k) for k in differ(user)} <= {tempfile.gettempdir()}, differ(user)
    assert user["MALLOC_TRIM_THRESHOLD_"] == "1048576"


def test_one_process_peak_memory_is_its_own(tmp_path):
    hold = "a = bytearray(200 * 2**20); a[::4096] = b'x' * len(a[::4096])"
    big = benchspeed.run_process([sys.executable, "-c", hold + "; import time; time.sleep(0.3)"])
    assert big.returncode == 0 and 200 < big.peak_rss_mb < 400 and big.cpu_s > 0
    ballast = bytearray(300 * 2**20)  # this process's high-water mark goes up by 300 MB
    ballast[::4096] = b"x" * len(ballast[::4096])
    small = benchspeed.run_process([sys.executable, "-c", "pass"], log_path=tmp_path / "log")
    assert small.returncode == 0 and small.peak_rss_mb < 100
    del ballast
    failed = benchspeed.run_process([sys.executable, "-c", "raise SystemExit(3)"])
    assert failed.returncode == 3
    with pytest.raises(RuntimeError):
        benchspeed.best([small, failed])


def test_importtime_is_read_per_package():
    stderr = (
        "import time: self [us] | cumulative | imported package\n"
        "import time:       100 |        100 |     _io\n"
        "import time:      2000 |       2100 |   numpy.core\n"
        "import time:      3000 |       5100 | numpy\n"
        "import time:       500 |        500 | yaml\n"
        "something else\n"
    )
    p = benchspeed.parse_importtime(stderr)
    assert p.by_package == pytest.approx({"numpy": 0.005, "yaml": 0.0005, "_io": 0.0001})
    assert p.seconds == pytest.approx(0.0056) and p.top_modules == ("numpy", "yaml")
    assert benchspeed.imports_code(["numpy", "yaml"]) == "import numpy\nimport yaml\n"


def test_config_gives_the_benchmark_sizes():
    cfg = config.load_config(ROOT / "config" / "config.yaml")
    settings = cfg["benchmarks"]["speed"]
    sizes = speed_benchmark.sizes_from_settings(settings, cfg["simulation"])
    assert sizes == speed_benchmark.REDUCED  # config.yaml states the schema's defaults
    assert sizes.sessions == (1, 10, 30) and sizes.sessions_simulation["sessions_per_lens"] == 30
    assert sizes.scale == speed_benchmark.SCALE_PRESETS
    assert sizes.scale_simulation["board"]["stripes"] == 2
    full = speed_benchmark.sizes_from_settings({"scale_stripes": None}, cfg["simulation"])
    assert full.scale_simulation["board"]["stripes"] == cfg["simulation"]["board"]["stripes"]
    assert speed_benchmark.FULL.sessions == (1, 10, 50, 100)
    bad = {**settings, "sessions": [0]}
    with pytest.raises(Exception, match=r"invalid configuration"):
        config.load_config(ROOT / "config" / "config.yaml", {"benchmarks": {"speed": bad}})


def test_audit_leaves_the_timings_out(tmp_path):
    results = tmp_path / "results"
    timing = results / "benchmarks" / "rules" / "fit_mrcal" / "synthetic" / "06mm" / "s01.tsv"
    write_tsv(timing, "1.0\t0:00:01\t1\t1\t1\t1\t0\t0\t1\t1")
    (results / "benchmarks" / "speed").mkdir(parents=True)
    (results / "benchmarks" / "speed" / "workflow.csv").write_text("run,wall_s\n")
    (results / "benchmarks" / "accuracy").mkdir(parents=True)
    (results / "benchmarks" / "accuracy" / "summary.csv").write_text("a\n")
    found = [p.relative_to(results).as_posix() for p in audit.result_files(results)]
    assert found == ["benchmarks/accuracy/summary.csv"]
    before = audit.state_digest(results)
    timing.write_text(HEADER + "2.0\t0:00:02\t1\t1\t1\t1\t0\t0\t1\t1\n")
    assert audit.state_digest(results) == before  # a new timing does not rerun the audit


def test_the_default_run_does_not_run_the_benchmark(tmp_path):
    small = {"simulation": {"sessions_per_lens": 2, "lenses": ["06mm"], "board": {"stripes": 1}}}
    (tmp_path / "small.yaml").write_text(yaml.safe_dump(small))
    cmd = [
        str(SNAKEMAKE),
        "--snakefile", str(ROOT / "Snakefile"),
        "--directory", str(tmp_path),
        "--configfile", str(ROOT / "config" / "config.yaml"), str(tmp_path / "small.yaml"),
        "--cores", "2", "-n",
    ]  # fmt: skip
    r = subprocess.run(cmd, capture_output=True, text=True, check=False)
    assert r.returncode == 0, r.stderr[-3000:]
    assert "session" in r.stdout and "bench_speed" not in r.stdout


def test_the_default_runs_figures_are_counted_per_session(tmp_path):
    """A session counts when every one of its figures exists (rule all may draw them)."""
    rels = ["synthetic/06mm/s01", "synthetic/06mm/s02", "lab/cam1"]
    for rel, names in zip(rels, (SESSION_FIGURES, SESSION_FIGURES[:-1], ()), strict=True):
        folder = tmp_path / "results" / "figures" / "sessions" / rel
        folder.mkdir(parents=True)
        for name in names:
            (folder / f"{name}.png").write_bytes(b"png")
    assert speed_benchmark.figures_drawn(tmp_path, rels) == 1
    assert speed_benchmark.figures_drawn(tmp_path, rels[1:]) == 0


def _measured(default_s: float, figures_s: float | None):
    """A Measured of a default run of 2 sessions over a floor of 1 s, and (figures_s not
    None) its `snakemake figures` run."""
    runs = [{"run": "default", "series": "default", "sessions": 2, "megapixels": 10.0,
             "cores": 2, "session_figures": 2 if figures_s is None else 0}]  # fmt: skip
    floor = {"sessions": 2, "floor_per_session_s": 0.5, "decode_pass_s": 0.8,
             "floor_cpu_per_session_s": 0.4, "workflow_cpu_per_session_s": 1.0,
             "cpu_ratio": 2.0, "load": 1.0}  # fmt: skip
    floors = [{**floor, "run": "default", "ratio": default_s,
               "workflow_per_session_s": default_s / 2}]  # fmt: skip
    if figures_s is not None:
        floors.append({**floor, "run": "default + figures", "ratio": default_s + figures_s,
                       "workflow_per_session_s": (default_s + figures_s) / 2})  # fmt: skip
    return speed_benchmark.Measured(info={"usable_cores": 2}, runs=runs, floors=floors)


def test_the_target_is_judged_with_every_figure():
    """Issue 21: the default run with every figure within 20x the floor per session."""
    drew_them = speed_report._ratio_findings(_measured(15.0, None))
    assert "**15x the floor** (target 20x with every figure: met" in drew_them[0]
    assert not any("With the session figures" in line for line in drew_them)
    left_them = speed_report._ratio_findings(_measured(15.0, 10.0))
    assert "**15x the floor**." in left_them[0] and "target" not in left_them[0]
    assert "**25x the floor** (target 20x with every figure: NOT met" in left_them[1]


@pytest.fixture(scope="module")
def quick(tmp_path_factory):
    out = tmp_path_factory.mktemp("speed")
    outputs = {k: out / name for k, name in speed_benchmark.OUTPUTS.items()}
    speed_benchmark.run(
        outputs, ROOT / "Snakefile", ROOT / "config" / "config.yaml", quick=True, cores=2
    )
    return out


def positive(rows, *columns):
    for row in rows:
        for c in columns:
            v = float(row[c])
            assert math.isfinite(v) and v > 0, (c, row)


@pytest.mark.bench
def test_quick_benchmark_writes_every_file(quick):
    for name in speed_benchmark.OUTPUTS.values():
        assert (quick / name).is_file() and (quick / name).stat().st_size > 50, name
    assert (quick / "speed.png").read_bytes()[:8] == b"\x89PNG\r\n\x1a\n"
    md = (quick / "summary.md").read_text()
    words = ["Against the floor", "Where it goes", "Per-job floor", "Snakemake's own", "Scale"]
    words += ["One job per session", "Edge extraction", "Configuration: cores 2"]
    words += ["The monitor beside it"]
    for w in words:
        assert w in md, w


@pytest.mark.bench
def test_quick_workflow_runs_and_floors_are_sane(quick):
    runs = {r["run"]: r for r in read_csv(quick / "workflow.csv")}
    assert set(runs) == {  # rule all drew the figures: no `snakemake figures` run after it
        "simulate default",
        "default",
        "default, one job per stage",
        "1 sessions",
        "simulate scale",
        "scale 2k-16mm",
    }
    timed = [r for r in runs.values() if r["series"] != "simulate"]
    positive(timed, "wall_s", "cpu_s", "peak_rss_mb", "jobs", "captures", "megapixels")
    assert int(runs["default"]["sessions"]) == 2 and int(runs["1 sessions"]["sessions"]) == 1
    # the default run is rule all as the user runs it: every session's figures
    assert int(runs["default"]["session_figures"]) == 2
    assert int(runs["1 sessions"]["jobs"]) < int(runs["default"]["jobs"])
    # one job per session: fewer jobs than one per stage (2 sessions x 5 stages, figures)
    assert int(runs["default"]["jobs"]) < int(runs["default, one job per stage"]["jobs"])
    assert all(50 < float(r["peak_rss_mb"]) < 20_000 for r in timed)
    # the monitor beside each run: measured, and far from a tenth of a core
    assert all(0 <= float(r["monitor_cpu_s"]) < 0.1 * float(r["wall_s"]) for r in timed)
    floors = {f["run"]: f for f in read_csv(quick / "floor.csv")}
    assert set(floors) == {r["run"] for r in timed}
    positive(floors.values(), "floor_wall_s", "floor_cpu_s", "decode_pass_s", "ratio", "load")
    d = floors["default"]
    assert float(d["decode_pass_s"]) < float(d["floor_wall_s"])
    wall = float(runs["default"]["wall_s"]) / float(d["floor_wall_s"])
    assert float(d["ratio"]) == pytest.approx(wall, rel=0.02)
    per_session = float(runs["default"]["wall_s"]) / int(runs["default"]["sessions"])
    assert float(d["workflow_per_session_s"]) == pytest.approx(per_session, rel=0.02)
    assert "with every figure" in (quick / "summary.md").read_text()


@pytest.mark.bench
def test_quick_stage_times_are_sane(quick):
    summary = read_csv(quick / "stage_summary.csv")
    # the default run: one job per session, counted by its stages and what it spent
    # outside them, and one figure job per lens folder
    assert [s["rule"] for s in summary] == [s for s in benchspeed.STAGES if s != "simulate"]
    positive([s for s in summary if s["rule"] != benchspeed.OUTSIDE_STAGES], "mean_s", "max_s")
    assert sum(float(s["share_pct"]) for s in summary) == pytest.approx(100, abs=0.5)
    jobs = [j for j in read_csv(quick / "stages.csv") if j["run"] == "default"]
    per_session = len(speed_benchmark.JOB_STAGES) + 1  # its stages' timings and the job's
    assert len(jobs) == 2 * per_session + 1 + len(speed_benchmark.AGGREGATE_STAGES)
    assert [j["job"] for j in jobs if j["rule"] == "session_figures"] == ["synthetic/06mm"]
    assert {j["job"] for j in jobs if j["rule"] == "fit_mrcal"} == {
        "synthetic/06mm/s01",
        "synthetic/06mm/s02",
    }


@pytest.mark.bench
def test_quick_job_floor_and_noop_are_sane(quick):
    floor = {r["stage"]: r for r in read_csv(quick / "job_floor.csv")}
    stages = speed_benchmark.SESSION_STAGES + speed_benchmark.AGGREGATE_STAGES
    assert set(floor) == {*stages, "edge kernels (numba cache)"}
    for stage in stages:
        r = floor[stage]
        positive([r], "startup_cpu_s", "imports_cpu_s", "job_cpu_s", "job_peak_mb", "modules")
        assert float(r["startup_cpu_s"]) < float(r["imports_cpu_s"]) <= float(r["job_cpu_s"]) + 0.2
    assert "numba" in floor["extract_edges"]["top_imports"]
    imports = read_csv(quick / "imports.csv")
    assert {"extract_edges", "fit_mrcal"} <= {i["rule"] for i in imports}
    noop = read_csv(quick / "snakemake.csv")
    assert [(r["kind"], int(r["jobs"])) for r in noop] == [
        ("shell", 1), ("shell", 3), ("script", 1), ("script", 3)
    ]  # fmt: skip
    positive(noop, "wall_s", "cpu_s", "snakemake_cpu_s")


@pytest.mark.bench
def test_quick_scale_and_chain_are_sane(quick):
    scale = read_csv(quick / "scale.csv")
    assert {r["sensor"] for r in scale} == {"default (06mm)", "2k-16mm"}
    assert [r["stage"] for r in scale if r["sensor"] == "2k-16mm"] == list(
        speed_benchmark.SESSION_STAGES
    )
    positive(scale, "pixels", "captures", "megapixels", "wall_s", "cpu_s", "peak_rss_mb")
    assert len({r["peak_rss_mb"] for r in scale}) > 2  # each process its own peak
    chain = read_csv(quick / "chain.csv")
    assert [c["session"] for c in chain] == ["synthetic/06mm/s01", "synthetic/06mm/s02"]
    stage_columns = [f"{s}_s" for s in speed_benchmark.JOB_STAGES]
    positive(chain, "job_wall_s", "job_cpu_s", "job_peak_mb", "outside_stages_s", *stage_columns)
    for c in chain:  # the job's time holds its stages'
        inside = sum(float(c[k]) for k in stage_columns)
        assert inside + float(c["outside_stages_s"]) == pytest.approx(
            float(c["job_wall_s"]), abs=0.01
        )


@pytest.mark.bench
def test_quick_edge_and_fit_timings_are_sane(quick):
    edges = {e["sensor"]: e for e in read_csv(quick / "edges.csv")}
    assert set(edges) == {"default", "2k-16mm"}
    assert int(edges["default"]["pixels"]) == 1436 and int(edges["2k-16mm"]["pixels"]) == 2048
    positive(edges.values(), "seconds", "megapixels", "mpx_per_cpu_s", "observations")
    assert all(0.5 < float(e["mpx_per_cpu_s"]) < 1000 for e in edges.values())
    fit = read_csv(quick / "fit.csv")
    assert [int(f["capture_stride"]) for f in fit] == [4, 2, 1]
    positive(fit, "seconds", "observations", "us_per_observation")
    obs = [int(f["observations"]) for f in fit]
    assert obs == sorted(obs) and obs[0] < obs[-1]
    assert all(f["converged"] == "true" for f in fit)
    growth = {(g["series"], g["y"]): g for g in read_csv(quick / "growth.csv")}
    assert {("sessions", "wall_s"), ("scale calibrate", "cpu_s"), ("fit", "seconds")} <= set(growth)
    assert float(growth[("fit", "seconds")]["slope"]) > 0
    assert int(growth[("fit", "seconds")]["points"]) == 3
