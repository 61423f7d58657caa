"""Rule audit_report: every result checked against its provenance, as a report
(linecal.audit.write_audit). The verdict is rule audit's."""

from pathlib import Path

from linecal.audit import write_audit
from linecal.workflow.stage import run_rule

run_rule(
    snakemake,
    lambda: write_audit(
        Path(snakemake.output.report).parent.parent,
        snakemake.output.report,
        snakemake.output.table,
        snakemake.params.data_dir,
    ),
)
