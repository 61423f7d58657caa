# The speed benchmark (not part of the default run):
#   snakemake --cores 2 benchmark_speed
# One job that runs the workflow from scratch several times in temporary
# folders (the default configuration; 1, 10 and 50 sessions; 2, 5 and 10
# stripes) and times edge extraction and the generalised fit on one core:
# about 15 min on 2 cores. It takes every core, so that nothing runs beside it.
# Timings are not results: no provenance, and the audit leaves them out.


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
        snakefile=workflow.main_snakefile,
        configfile=f"{workflow.basedir}/config/config.yaml",
    script:
        "../scripts/bench_speed.py"


rule benchmark_speed:
    input:
        rules.bench_speed.output,
    localrule: True
