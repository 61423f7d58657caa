"""Rule docs: the docs' generated regions from results/ (benchmarks.docpages.generate)."""

import sys
from pathlib import Path

sys.path.insert(0, str(Path(snakemake.scriptdir).parent))  # the repo root: benchmarks/

from benchmarks import docpages
from linecal.fileio import write_text_atomic
from linecal.workflow.stage import run_rule

ROOT = Path(snakemake.scriptdir).parent  # the pages' docs/


def work():
    record = Path(snakemake.output.record)  # <results>/logs/docs/regions.md
    done = docpages.generate(record.parents[2], ROOT)
    write_text_atomic(record, docpages.record_text(done))


run_rule(snakemake, work)
