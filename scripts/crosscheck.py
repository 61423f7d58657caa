"""Rule crosscheck: the paper's method against the generalised fit, per session
(linecal.crosscheck.write_crosscheck), failed sessions left out."""

from pathlib import Path

from linecal.tables import write_crosscheck
from linecal.workflow.failure import results_only
from linecal.workflow.stage import run_rule

run_rule(
    snakemake,
    lambda: write_crosscheck(
        results_only(snakemake.input.calibrations), Path(snakemake.output.csv).parent
    ),
)
