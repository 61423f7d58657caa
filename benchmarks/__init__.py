"""Benchmarks and studies of the method, beside the workflow's own results; not installed
with the package (pyproject finds packages under src/ only). The accuracy benchmark
(`accuracy`, its scenario design `design`, the observation-level simulator `obsim`),
the speed benchmark (`speed_benchmark`, with its measuring tools `speed`), the
randomised realism suite (`realism`), and the paper solver's comparison studies
(`paper_study`).

Importable as the top-level package `benchmarks` from the repository's root: the
Snakefile's folder is on Snakemake's sys.path, the bench_* rule adapters put it there
(`scripts/bench_*.py`), pytest has it as `pythonpath`, and by hand
`python -m benchmarks.<module>` from the root.
"""


def one_blas_thread() -> None:
    """Restart this process with BLAS on one thread (`linecal.config.BLAS_ONE_THREAD`),
    as the workflow's jobs run, unless it already is: numpy reads the thread count once,
    when it is first imported. For a benchmark run from the command line (its
    `__main__`): on a busy machine every BLAS call of the fit (the residuals' dot
    product of each cost) otherwise waits for threads that other processes hold."""
    import os
    import sys

    from linecal import config

    if all(os.environ.get(k) == v for k, v in config.BLAS_ONE_THREAD.items()):
        return
    config.set_job_environment()
    os.execv(sys.executable, [sys.executable, *sys.orig_argv[1:]])
