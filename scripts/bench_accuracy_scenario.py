"""Rule bench_accuracy_scenario: one scenario of the accuracy benchmark
(benchmarks.accuracy.write_scenario)."""

from benchmarks.accuracy import write_scenario
from linecal.workflow.stage import run_rule

run_rule(
    snakemake,
    lambda: write_scenario(
        dict(snakemake.config), snakemake.wildcards.scenario, snakemake.output[0]
    ),
)
