# linecal: the local profile (one machine). `make run` uses it.
#
# Snakemake 9 also applies profiles/default BY ITSELF as the "workflow
# profile" to every run of this Snakefile (`snakemake` with no arguments, the
# tests, and `snakemake --profile profiles/slurm` too), and its settings win
# over those of --profile. So keep here only what is right everywhere; put
# executor settings in profiles/slurm, and per-rule resources in the rules.
# `--workflow-profile none` switches it off.

# Local parallelism (2-core machine). With --profile profiles/slurm this only
# caps the jobs that run on the submitting machine (localrules); cluster jobs
# are limited by that profile's `jobs`.
cores: 2

# Pick jobs greedily: the default ILP scheduler solves an integer program at
# every scheduling round (111 in the default run) for no gain here (no temp
# files, independent sessions); measured, it cost Snakemake's own process
# 14-20 s of CPU on the default run where greedy cost 11 s.
scheduler: greedy

# A job that was killed (SIGKILL, power loss, a cancelled Slurm job) leaves
# its output marked incomplete; rerun it instead of stopping with an error.
rerun-incomplete: true

# The console: linecal's logger (src/snakemake_logger_plugin_linecal): one
# line for the plan, one progress line with an estimate of the time left, each
# failed job once (its session, stage and error: file, problem, fix), one
# closing line. `--verbose` gives Snakemake's own console back, which then also
# prints the log of a failed job (show-failed-logs).
logger: [linecal]
show-failed-logs: true
