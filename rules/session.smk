# config session_jobs: one (the default). One job per session runs every stage of
# linecal.workflow.stages.STAGES in one process (linecal.workflow.chain.session_job):
# each stage reads its input files and writes its outputs (or, when it fails on bad
# input, its failure results: linecal.workflow.failure), provenance, log and timing,
# as its own rule would (rules/stages.smk: config session_jobs: stages). Its files are made from the stage table (rules/common.smk's session_*).
# The figures of a session are rule session_figures (rules/report.smk); the job
# removes those drawn from the results it replaces.


rule session:
    input:
        unpack(flat_files),
        **session_inputs(),
    output:
        # every stage's results, then each stage's time, CPU and peak memory (not
        # results: the audit leaves them out)
        **session_outputs(),
    log:
        **session_logs(),
    conda:
        ENV
    resources:
        mem_mb=3000,
        runtime=30,
    params:
        code=code_digest("session.py"),
        settings=session_settings(),
        session_path="{session}",
        figures=f"{FIGURES}/sessions/{{session}}",
    script:
        "../scripts/session.py"
