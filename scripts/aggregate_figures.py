"""Rule aggregate_figures: the figures across sessions, per lens
(linecal.plots.figure_files.write_aggregate_figures)."""

from linecal.plots import AGGREGATE_FIGURES
from linecal.plots.figure_files import write_aggregate_figures
from linecal.workflow.stage import run_rule

run_rule(
    snakemake,
    lambda: write_aggregate_figures(
        list(snakemake.input.calibrations),
        {name: snakemake.output[name] for name in AGGREGATE_FIGURES},
    ),
)
