"""Rules session_figures_<lens folder>: the four figures of every session of one lens
folder, in one process (linecal.plots.figure_files.write_lens_figures); in a child of
the run's warm server when there is one (linecal.workflow.warm)."""

from linecal.workflow import warm

warm.run(snakemake, __file__)

from linecal.plots.figure_files import write_lens_figures  # noqa: E402
from linecal.workflow.stage import run_rule  # noqa: E402

run_rule(
    snakemake,
    lambda: write_lens_figures(snakemake.params.sessions, int(snakemake.params.max_rows)),
)
