"""Rule mounts_table: the mounts table, results/tables/mounts.{csv,md}
(linecal.tables.write_mounts_table); a mount whose session failed left out."""

from pathlib import Path

from linecal.tables import write_mounts_table
from linecal.workflow.failure import results_only
from linecal.workflow.stage import run_rule

run_rule(
    snakemake,
    lambda: write_mounts_table(
        Path(snakemake.output.csv).parent, results_only(snakemake.input.calibrations)
    ),
)
