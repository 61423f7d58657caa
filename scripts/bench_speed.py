"""Rule bench_speed: the speed benchmark (linecal.studies.speed_benchmark.run)."""

from linecal.studies import speed_benchmark
from linecal.workflow.stage import run_rule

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
