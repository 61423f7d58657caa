"""Rule aggregate_figures: the figures across sessions, per lens
(linecal.plots.figure_files.write_aggregate_figures), failed sessions left out; in a
child of the run's warm server when there is one (linecal.workflow.warm)."""

from linecal.workflow import warm

warm.run(snakemake, __file__)

from linecal.plots import AGGREGATE_FIGURES  # noqa: E402
from linecal.plots.figure_files import write_aggregate_figures  # noqa: E402
from linecal.workflow.failure import results_only  # noqa: E402
from linecal.workflow.stage import run_rule  # noqa: E402

run_rule(
    snakemake,
    lambda: write_aggregate_figures(
        results_only(snakemake.input.calibrations),
        {name: snakemake.output[name] for name in AGGREGATE_FIGURES},
    ),
)
