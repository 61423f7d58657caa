"""Rule bench_speed: the speed benchmark (benchmarks.speed_benchmark.run).

BLAS on one thread in this process (its in-process fit timings) and in every process it
starts, as in the workflow's jobs: Snakemake sets the thread variables to the rule's
threads (every core), which would time the fit and the reruns on two BLAS threads. The
workflow runs it times start in a user's environment (benchmarks.speed.user_environment)."""

from linecal import jobenv

jobenv.set_job_environment()  # before numpy is imported (below)

from benchmarks import speed_benchmark  # noqa: E402
from linecal.workflow.stage import run_rule  # noqa: E402

run_rule(
    snakemake,
    lambda: speed_benchmark.run(
        {key: snakemake.output[key] for key in speed_benchmark.OUTPUTS},
        snakemake.params.snakefile,
        snakemake.params.configfile,
        quick=bool(snakemake.params.quick),
        cores=int(snakemake.params.cores),
        settings=dict(snakemake.params.settings),
        simulation=dict(snakemake.params.simulation),
    ),
)
