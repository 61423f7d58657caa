# The speed benchmark (not part of the default run):
#   snakemake --cores 2 benchmark_speed
# One job that simulates sessions, then runs the workflow from scratch on them many
# times in temporary folders (the default configuration and its per-job floor; a
# series of small sessions; one session of each sensor preset, 2k to 16k pixels;
# the default run's figures and the same sessions with one job per stage) and times edge extraction and the generalised fit on one
# core. Sizes: config benchmarks.speed, the reduced configuration by default (about
# 11 min on 2 cores at load 1-2; the full one is not measured). It takes
# every core, so that nothing runs beside it. Timings are not results: no
# provenance, and the audit leaves them out. results/benchmarks/speed/summary.md
# is the page to read.


rule bench_speed:
    output:
        summary=f"{RESULTS}/benchmarks/speed/summary.md",
        workflow=report(
            f"{RESULTS}/benchmarks/speed/workflow.csv",
            caption="../report/bench_speed_workflow.rst",
            category="Benchmarks",
            subcategory="Speed",
            labels={"benchmark": "speed", "file": "workflow runs"},
        ),
        stages=f"{RESULTS}/benchmarks/speed/stages.csv",
        stage_summary=report(
            f"{RESULTS}/benchmarks/speed/stage_summary.csv",
            caption="../report/bench_speed_stages.rst",
            category="Benchmarks",
            subcategory="Speed",
            labels={"benchmark": "speed", "file": "stages"},
        ),
        floor=report(
            f"{RESULTS}/benchmarks/speed/floor.csv",
            caption="../report/bench_speed_floor.rst",
            category="Benchmarks",
            subcategory="Speed",
            labels={"benchmark": "speed", "file": "against the floor"},
        ),
        job_floor=report(
            f"{RESULTS}/benchmarks/speed/job_floor.csv",
            caption="../report/bench_speed_job_floor.rst",
            category="Benchmarks",
            subcategory="Speed",
            labels={"benchmark": "speed", "file": "per-job floor"},
        ),
        imports=f"{RESULTS}/benchmarks/speed/imports.csv",
        snakemake=f"{RESULTS}/benchmarks/speed/snakemake.csv",
        scale=report(
            f"{RESULTS}/benchmarks/speed/scale.csv",
            caption="../report/bench_speed_scale.rst",
            category="Benchmarks",
            subcategory="Speed",
            labels={"benchmark": "speed", "file": "sensor sizes"},
        ),
        edges=report(
            f"{RESULTS}/benchmarks/speed/edges.csv",
            caption="../report/bench_speed_edges.rst",
            category="Benchmarks",
            subcategory="Speed",
            labels={"benchmark": "speed", "file": "edge extraction"},
        ),
        fit=report(
            f"{RESULTS}/benchmarks/speed/fit.csv",
            caption="../report/bench_speed_fit.rst",
            category="Benchmarks",
            subcategory="Speed",
            labels={"benchmark": "speed", "file": "generalised fit"},
        ),
        chain=report(
            f"{RESULTS}/benchmarks/speed/chain.csv",
            caption="../report/bench_speed_chain.rst",
            category="Benchmarks",
            subcategory="Speed",
            labels={"benchmark": "speed", "file": "one job per session"},
        ),
        growth=report(
            f"{RESULTS}/benchmarks/speed/growth.csv",
            caption="../report/bench_speed_growth.rst",
            category="Benchmarks",
            subcategory="Speed",
            labels={"benchmark": "speed", "file": "growth"},
        ),
        figure=report(
            f"{RESULTS}/benchmarks/speed/speed.png",
            caption="../report/bench_speed_figure.rst",
            category="Benchmarks",
            subcategory="Speed",
            labels={"benchmark": "speed", "file": "figure"},
        ),
    log:
        f"{RESULTS}/logs/bench_speed.log",
    localrule: True
    conda:
        ENV
    threads: workflow.cores
    params:
        quick=False,
        cores=2,
        settings=config["benchmarks"]["speed"],
        simulation=config["simulation"],
        snakefile=workflow.main_snakefile,
        configfile=f"{workflow.basedir}/config/config.yaml",
    script:
        "../scripts/bench_speed.py"


rule benchmark_speed:
    input:
        rules.bench_speed.output,
    localrule: True
