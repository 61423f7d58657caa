"""Rule docs: the docs' generated regions from results/ (benchmarks.docpages.write_docs)."""

from pathlib import Path

from benchmarks import docpages
from linecal.workflow.stage import run_rule

record = Path(snakemake.output.record)  # <results>/logs/docs/regions.md
root = Path(snakemake.scriptdir).parent  # the pages' docs/
run_rule(snakemake, lambda: docpages.write_docs(record.parents[2], record, root))
