# The docs' generated regions (not part of the default run):
#   snakemake --cores 1 docs        (make docs)
# Fills each `<!-- generated: NAME -->` region of docs/results.md and docs/benchmarks/*.md
# from the results that exist now (benchmarks.docpages.BLOCKS: tables and benchmark
# outputs); it runs no benchmark. The pages are edited in place (their prose kept);
# the record lists every region, its file and the commit that file was made at (under
# logs/: not a result, the audit leaves it out).

from benchmarks import docpages as linecal_docpages


rule docs:
    input:
        sources=linecal_docpages.sources(RESULTS),
        pages=sorted({f"{workflow.basedir}/{b.page}" for b in linecal_docpages.BLOCKS}),
        regions=f"{workflow.basedir}/benchmarks/docpages.py",
    output:
        record=f"{RESULTS}/logs/docs/regions.md",
    log:
        f"{RESULTS}/logs/docs.log",
    localrule: True
    conda:
        ENV
    params:
        code=code_digest("docs.py"),
    script:
        "../scripts/docs.py"
