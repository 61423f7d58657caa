"""Rule audit: fails unless every result of audit_report's table is ok (linecal.audit.verdict)."""

from linecal.audit import verdict
from linecal.workflow.stage import run_rule

run_rule(snakemake, lambda: verdict(snakemake.input.table))
