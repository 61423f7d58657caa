# config session_jobs: one (the default). One job per session runs its stages
# (extract_edges, solve_paper, fit_mrcal, calibration, certificate) in one process
# (linecal.workflow.chain.session_job): each stage reads its input files and writes
# its outputs, provenance, log, failure record and timing, as its own rule would
# (rules/edges.smk ... calibration.smk, certificate.smk: config session_jobs: stages).
# The figures of a session are rule session_figures (rules/report.smk); the job
# removes those drawn from the results it replaces.


rule session:
    input:
        unpack(flat_files),
        session_yaml=session_file("session.yaml"),
        captures=session_file("captures.png"),
        turntable=session_file("turntable.vnl"),
    output:
        edges=f"{RESULTS}/sessions/{{session}}/edges.vnl",
        observations=f"{RESULTS}/sessions/{{session}}/observations.vnl.gz",
        paper=f"{RESULTS}/sessions/{{session}}/paper.yaml",
        mrcal=f"{RESULTS}/sessions/{{session}}/mrcal.yaml",
        residuals=f"{RESULTS}/sessions/{{session}}/residuals.vnl.gz",
        calibration=f"{RESULTS}/sessions/{{session}}/calibration.yaml",
        model=f"{RESULTS}/sessions/{{session}}/camera.cameramodel",
        certificate=f"{RESULTS}/sessions/{{session}}/certificate.html",
        # each stage's time, CPU and peak memory (not results: the audit leaves them out)
        timing_extract_edges=f"{RULE_BENCHMARKS}/extract_edges/{{session}}.tsv",
        timing_solve_paper=f"{RULE_BENCHMARKS}/solve_paper/{{session}}.tsv",
        timing_fit_mrcal=f"{RULE_BENCHMARKS}/fit_mrcal/{{session}}.tsv",
        timing_calibration=f"{RULE_BENCHMARKS}/calibration/{{session}}.tsv",
        timing_certificate=f"{RULE_BENCHMARKS}/certificate/{{session}}.tsv",
    log:
        session=f"{RESULTS}/logs/session/{{session}}.log",
        extract_edges=f"{RESULTS}/logs/extract_edges/{{session}}.log",
        solve_paper=f"{RESULTS}/logs/solve_paper/{{session}}.log",
        fit_mrcal=f"{RESULTS}/logs/fit_mrcal/{{session}}.log",
        calibration=f"{RESULTS}/logs/calibration/{{session}}.log",
        certificate=f"{RESULTS}/logs/certificate/{{session}}.log",
    benchmark:
        f"{RULE_BENCHMARKS}/session/{{session}}.tsv"
    conda:
        ENV
    resources:
        mem_mb=3000,
        runtime=30,
    params:
        failures=failure_records(JOB_STAGES),
        stale_by_stage=session_stale_results,
        settings=session_settings(),
        session_path="{session}",
        figures=f"{FIGURES}/sessions/{{session}}",
    script:
        "../scripts/session.py"
