"""Rule aggregate_figures: the figures across sessions, per lens
(linecal.plots.figure_files.write_aggregate_figures), failed sessions left out."""

from linecal.plots import AGGREGATE_FIGURES
from linecal.plots.figure_files import write_aggregate_figures
from linecal.workflow.failure import results_only
from linecal.workflow.stage import run_rule

run_rule(
    snakemake,
    lambda: write_aggregate_figures(
        results_only(snakemake.input.calibrations),
        {name: snakemake.output[name] for name in AGGREGATE_FIGURES},
    ),
)
