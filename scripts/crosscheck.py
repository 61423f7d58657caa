"""Rule crosscheck: the paper's method against the generalised fit, per session
(linecal.crosscheck.write_crosscheck)."""

from pathlib import Path

from linecal.tables import write_crosscheck
from linecal.workflow.stage import run_rule

run_rule(
    snakemake,
    lambda: write_crosscheck(list(snakemake.input.calibrations), Path(snakemake.output.csv).parent),
)
