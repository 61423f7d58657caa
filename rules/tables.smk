rule tables:
    input:
        calibrations=calibration_files(),
        truths=truth_files(),
    output:
        report_table_files(),
    log:
        f"{RESULTS}/logs/tables.log",
    benchmark:
        f"{RULE_BENCHMARKS}/tables.tsv"
    localrule: True
    conda:
        ENV
    params:
        truth_sessions=truth_sessions(),
        sessions=SESSIONS,
        failed_dir=f"{RESULTS}/failed",
        iteration_session=iteration_tables_session(),
        builtin=SIM_FOLDER,
        data_root=lambda wildcards: DATA,
    script:
        "../scripts/tables.py"


rule crosscheck:
    input:
        calibrations=calibration_files(),
    output:
        csv=report(
            f"{RESULTS}/tables/crosscheck.csv",
            caption="../report/crosscheck.rst",
            category="Tables",
            subcategory="Checks",
            labels={"table": "crosscheck"},
        ),
        md=f"{RESULTS}/tables/crosscheck.md",
    log:
        f"{RESULTS}/logs/crosscheck.log",
    benchmark:
        f"{RULE_BENCHMARKS}/crosscheck.tsv"
    localrule: True
    conda:
        ENV
    script:
        "../scripts/crosscheck.py"
