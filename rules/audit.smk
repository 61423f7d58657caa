# The audit only reads: neither rule has an input that another rule makes, so
# `snakemake audit` never regenerates a result first (a stale result is
# reported, not refreshed). audit_report reruns when anything below results/
# or the data root changed (its params carry a digest of the trees' state);
# audit then exits non-zero unless every result is ok.


rule audit_report:
    output:
        report=f"{RESULTS}/audit/audit.md",
        table=f"{RESULTS}/audit/audit.csv",
    log:
        f"{RESULTS}/logs/audit.log",
    localrule: True
    conda:
        ENV
    params:
        code=code_digest("audit_report.py"),
        data_dir=DATA,
        state=audit_state,
    script:
        "../scripts/audit_report.py"


rule audit:
    input:
        table=rules.audit_report.output.table,
    log:
        f"{RESULTS}/logs/audit_verdict.log",
    localrule: True
    conda:
        ENV
    script:
        "../scripts/audit.py"
