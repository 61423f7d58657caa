"""Rule bench_accuracy_scenario: one scenario of the accuracy benchmark
(benchmarks.accuracy.write_scenario)."""

import sys
from pathlib import Path

sys.path.insert(0, str(Path(snakemake.scriptdir).parent))  # the repo root: benchmarks/

from benchmarks.accuracy import write_scenario
from linecal.workflow.stage import run_rule

run_rule(
    snakemake,
    lambda: write_scenario(
        dict(snakemake.config), snakemake.wildcards.scenario, snakemake.output[0]
    ),
)
