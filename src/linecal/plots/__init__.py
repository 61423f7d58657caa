"""Figures of a calibration: `figures` draws them (matplotlib), `figure_files` reads a
session's results and writes the PNGs with their provenance.

The figure names, once: the keys of the figure rules' outputs and the PNG file
stems (rules/report.smk, rules/report_helpers.smk). Importing this package
loads no matplotlib.
"""

SESSION_FIGURES = ("residuals", "distortion", "convergence", "sweep")
AGGREGATE_FIGURES = ("repeatability", "applicability")
