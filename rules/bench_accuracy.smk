# The accuracy benchmark (not part of the default run):
#   snakemake --cores 2 benchmark_accuracy
# One job per scenario (config benchmarks.accuracy: sessions, lens x edge noise x
# offset x stride; fixed pattern, lens x PRNU; mounts, lens x offset x board
# distances; the head factor, lens x tilt span, and mounts on a pan_over_tilt head),
# then the summary tables, the targets and the figure.


rule bench_accuracy_scenario:
    output:
        f"{BENCH_DIR}/accuracy/scenarios/{{scenario}}.csv",
    log:
        f"{RESULTS}/logs/bench_accuracy/{{scenario}}.log",
    wildcard_constraints:
        scenario=alternatives(BENCH_SCENARIOS),
    conda:
        ENV
    resources:
        mem_mb=3000,
        runtime=240,
    script:
        "../scripts/bench_accuracy_scenario.py"


rule bench_accuracy_summary:
    input:
        rows=expand(
            f"{BENCH_DIR}/accuracy/scenarios/{{scenario}}.csv",
            scenario=BENCH_SCENARIOS,
        ),
    output:
        summary=report(
            f"{BENCH_DIR}/accuracy/summary.csv",
            caption="../report/bench_accuracy.rst",
            category="Benchmarks",
            subcategory="Accuracy",
            labels={"benchmark": "accuracy", "file": "summary"},
        ),
        summary_md=f"{BENCH_DIR}/accuracy/summary.md",
        sessions=report(
            f"{BENCH_DIR}/accuracy/sessions.md",
            caption="../report/bench_accuracy_sessions.rst",
            category="Benchmarks",
            subcategory="Accuracy",
            labels={"benchmark": "accuracy", "file": "sessions"},
        ),
        lens_stride=report(
            f"{BENCH_DIR}/accuracy/lens_stride.md",
            caption="../report/bench_accuracy_lens_stride.rst",
            category="Benchmarks",
            subcategory="Accuracy",
            labels={"benchmark": "accuracy", "file": "lens x stride"},
        ),
        fixed_pattern=report(
            f"{BENCH_DIR}/accuracy/fixed_pattern.md",
            caption="../report/bench_accuracy_fixed_pattern.rst",
            category="Benchmarks",
            subcategory="Accuracy",
            labels={"benchmark": "accuracy", "file": "fixed pattern"},
        ),
        mount=report(
            f"{BENCH_DIR}/accuracy/mount.md",
            caption="../report/bench_accuracy_mount.rst",
            category="Benchmarks",
            subcategory="Accuracy",
            labels={"benchmark": "accuracy", "file": "mount"},
        ),
        head=report(
            f"{BENCH_DIR}/accuracy/head.md",
            caption="../report/bench_accuracy_head.rst",
            category="Benchmarks",
            subcategory="Accuracy",
            labels={"benchmark": "accuracy", "file": "head"},
        ),
        targets=report(
            f"{BENCH_DIR}/accuracy/targets.md",
            caption="../report/bench_accuracy_targets.rst",
            category="Benchmarks",
            subcategory="Accuracy",
            labels={"benchmark": "accuracy", "file": "targets"},
        ),
        figure=report(
            f"{BENCH_DIR}/accuracy/accuracy.png",
            caption="../report/bench_accuracy_figure.rst",
            category="Benchmarks",
            subcategory="Accuracy",
            labels={"benchmark": "accuracy", "file": "figure"},
        ),
    log:
        f"{RESULTS}/logs/bench_accuracy_summary.log",
    localrule: True
    conda:
        ENV
    script:
        "../scripts/bench_accuracy_summary.py"


rule benchmark_accuracy:
    input:
        rules.bench_accuracy_summary.output,
    localrule: True
