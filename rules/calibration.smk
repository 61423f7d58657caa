rule calibration:
    input:
        session_yaml=session_file("session.yaml"),
        captures=session_file("captures.png"),
        turntable=session_file("turntable.vnl"),
        paper=rules.solve_paper.output.solution,
        mrcal=rules.fit_mrcal.output.solution,
    output:
        calibration=f"{RESULTS}/sessions/{{session}}/calibration.yaml",
    log:
        f"{RESULTS}/logs/calibration/{{session}}.log",
    benchmark:
        f"{RULE_BENCHMARKS}/calibration/{{session}}.tsv"
    localrule: True
    conda:
        ENV
    params:
        failure=f"{RESULTS}/failed/{{session}}/calibration.yaml",
        session_path="{session}",
    script:
        "../scripts/calibration.py"
