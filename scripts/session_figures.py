"""Rules session_figures_<lens folder>: the four figures of every session of one lens
folder, in one process (linecal.plots.figure_files.write_lens_figures)."""

from linecal.plots.figure_files import write_lens_figures
from linecal.workflow.stage import run_rule

run_rule(
    snakemake,
    lambda: write_lens_figures(snakemake.params.sessions, int(snakemake.params.max_rows)),
)
