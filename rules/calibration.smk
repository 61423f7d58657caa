# The result of record: both methods' blocks, the recommended one, and its camera model.
# A session fails here, once, only when neither method gave a result.


rule calibration:
    input:
        session_yaml=session_file("session.yaml"),
        captures=session_file("captures.png"),
        turntable=session_file("turntable.vnl"),
        paper=rules.solve_paper.output.solution,
        mrcal=rules.fit_mrcal.output.solution,
    output:
        calibration=f"{RESULTS}/sessions/{{session}}/calibration.yaml",
        model=f"{RESULTS}/sessions/{{session}}/camera.cameramodel",
    log:
        f"{RESULTS}/logs/calibration/{{session}}.log",
    benchmark:
        f"{RULE_BENCHMARKS}/calibration/{{session}}.tsv"
    localrule: True
    conda:
        ENV
    params:
        failure=f"{RESULTS}/failed/{{session}}/calibration.yaml",
        stale=stale_results("calibration"),
        session_path="{session}",
    script:
        "../scripts/calibration.py"
