# config session_jobs: stages. A session's calibration certificate as its own job
# (with session_jobs: one, rule session makes it).


rule certificate:
    input:
        calibration=rules.calibration.output.calibration,
    output:
        certificate=f"{RESULTS}/sessions/{{session}}/certificate.html",
    log:
        f"{RESULTS}/logs/certificate/{{session}}.log",
    benchmark:
        f"{RULE_BENCHMARKS}/certificate/{{session}}.tsv"
    localrule: True
    conda:
        ENV
    params:
        failure=f"{RESULTS}/failed/{{session}}/certificate.yaml",
    script:
        "../scripts/certificate.py"
