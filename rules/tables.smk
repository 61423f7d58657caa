rule tables:
    input:
        calibrations=calibration_files(),
        truths=truth_files(),
    output:
        table_files(),
    log:
        f"{RESULTS}/logs/tables.log",
    conda:
        ENV
    params:
        out_dir=f"{RESULTS}/tables",
        data_dir=DATA,
        iteration_session=iteration_tables_session(),
    script:
        "../scripts/make_tables.py"
