"""Rule bench_accuracy_summary: the accuracy benchmark's summary, targets and figure
(benchmarks.accuracy.write_summary)."""

from pathlib import Path

from benchmarks.accuracy import write_summary
from linecal.workflow.stage import run_rule

run_rule(
    snakemake,
    lambda: write_summary(
        dict(snakemake.config), list(snakemake.input.rows), Path(snakemake.output.summary).parent
    ),
)
