rule tables:
    input:
        calibrations=calibration_files(),
        truths=truth_files(),
    output:
        report_table_files(),
        timing=timing("tables"),
    log:
        f"{RESULTS}/logs/tables.log",
    localrule: True
    conda:
        ENV
    params:
        code=code_digest("tables.py"),
        truth_sessions=truth_sessions(),
        sessions=SESSIONS,
        iteration_session=iteration_tables_session(),
        builtin=SIM_FOLDER,
        data_root=lambda wildcards: DATA,
    script:
        "../scripts/tables.py"


rule crosscheck:
    input:
        calibrations=calibration_files(),
    output:
        csv=f"{RESULTS}/tables/crosscheck.csv",
        md=f"{RESULTS}/tables/crosscheck.md",
        timing=timing("crosscheck"),
    log:
        f"{RESULTS}/logs/crosscheck.log",
    localrule: True
    conda:
        ENV
    params:
        code=code_digest("crosscheck.py"),
    script:
        "../scripts/crosscheck.py"


# a run of selected sessions (config `sessions`): the tables, crosscheck and aggregate
# figures from the sessions whose result is current (linecal.workflow.partial: what
# Snakemake cannot do, as the other sessions are not in this run's DAG), after
# the selected sessions' jobs; the other sessions stay as they are. A job, so that a run
# killed while it writes them is resumed (its record SELECTED_TABLES_DONE written last).
if PARTIAL:

    rule tables_of_selected:
        input:
            calibrations=calibration_files(SELECTED),
        output:
            done=SELECTED_TABLES_DONE,
            timing=timing("tables_of_selected"),
        log:
            f"{RESULTS}/logs/tables_of_selected.log",
        localrule: True
        conda:
            ENV
        params:
            code=code_digest("tables_of_selected.py"),
            run=partial_run_fields(),
            others=not_selected_state,
        script:
            "../scripts/tables_of_selected.py"
