"""The speed benchmark (linecal.studies.speed_benchmark, its tools linecal.studies.speed).

Proves:
- Snakemake `benchmark:` files are read into one row per job (rule, session,
  seconds, CPU, memory; NA as NaN) and summarised per rule in pipeline order;
- the growth fits give the slope of a straight line and the exponent of a
  power law;
- the peak memory of a process tree is the sum over its processes (a child
  and a grandchild each holding memory), and its CPU time is counted;
- the audit leaves the timings out (results/benchmarks/rules and speed) but
  still judges results/benchmarks/accuracy;
- the default run does not run the benchmark;
- the quick mode runs end to end (three tiny workflow runs, the in-process
  timings) and writes every table and the figure with sane numbers. It checks
  that figures are produced, not that a timing is met.
"""

import csv
import math
import subprocess
import sys
import textwrap
from pathlib import Path

import pytest
import yaml

from linecal import audit
from linecal.studies import speed as benchspeed
from linecal.studies import speed_benchmark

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


def test_growth_fits():
    line = benchspeed.linear_fit([1, 10, 50], [12.0, 57.0, 257.0])
    assert line["slope"] == pytest.approx(5.0) and line["intercept"] == pytest.approx(7.0)
    assert line["r2"] == pytest.approx(1.0) and line["max_rel_residual"] < 1e-9
    assert benchspeed.log_slope([1, 2, 4, 8], [3, 12, 48, 192]) == pytest.approx(2.0)
    assert math.isnan(benchspeed.linear_fit([3], [1.0])["slope"])
    assert benchspeed.snakemake_steps("1 of 3 steps (33%) done\n3 of 3 steps (100%) done") == 3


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
    assert "extract_edges" in r.stdout and "bench_speed" not in r.stdout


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


def test_quick_benchmark_writes_every_file(quick):
    for name in (
        "workflow.csv",
        "stages.csv",
        "stage_summary.csv",
        "edges.csv",
        "fit.csv",
        "growth.csv",
        "summary.md",
        "speed.png",
    ):
        assert (quick / name).is_file() and (quick / name).stat().st_size > 100, name
    assert (quick / "speed.png").read_bytes()[:8] == b"\x89PNG\r\n\x1a\n"
    md = (quick / "summary.md").read_text()
    assert "Default run" in md and "cores 2" in md and "numpy" in md and "peak memory" in md


def test_quick_workflow_runs_are_sane(quick):
    runs = read_csv(quick / "workflow.csv")
    assert len(runs) == 3
    positive(runs, "wall_s", "cpu_s", "peak_rss_mb", "jobs", "captures", "megapixels")
    assert [int(r["sessions"]) for r in runs] == [2, 1, 1]
    by_name = {r["run"]: r for r in runs}
    one, two = by_name["1 session, 1 stripe"], by_name["1 session, 2 stripes"]
    assert int(one["captures"]) < int(two["captures"])  # more stripes, more captures
    assert int(one["jobs"]) < int(runs[0]["jobs"])  # more sessions, more jobs
    assert all(50 < float(r["peak_rss_mb"]) < 20_000 for r in runs)


def test_quick_stage_times_are_sane(quick):
    summary = read_csv(quick / "stage_summary.csv")
    assert [s["rule"] for s in summary] == list(benchspeed.STAGES)
    positive(summary, "mean_s", "max_s", "total_s")
    jobs = read_csv(quick / "stages.csv")
    assert len(jobs) == 2 * 6 + 3  # 2 sessions x 6 per-session rules, 3 over all sessions
    assert {j["job"] for j in jobs if j["rule"] == "fit_mrcal"} == {
        "synthetic/06mm/s01",
        "synthetic/06mm/s02",
    }


def test_quick_edge_and_fit_timings_are_sane(quick):
    edges = read_csv(quick / "edges.csv")
    assert len(edges) == 1
    positive(edges, "seconds", "megapixels", "mpx_per_s_per_core", "observations")
    assert 0.01 < float(edges[0]["mpx_per_s_per_core"]) < 1000
    fit = read_csv(quick / "fit.csv")
    assert [int(f["capture_stride"]) for f in fit] == [4, 2, 1]
    positive(fit, "seconds", "observations", "us_per_observation")
    obs = [int(f["observations"]) for f in fit]
    assert obs == sorted(obs) and obs[0] < obs[-1]
    assert all(f["converged"] == "true" for f in fit)
    growth = {g["series"]: g for g in read_csv(quick / "growth.csv")}
    assert set(growth) == {"sessions", "captures", "fit"}
    assert float(growth["fit"]["slope"]) > 0 and int(growth["fit"]["points"]) == 3
