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
