# The generalised fit needs only the edges: it runs beside the paper's solver, not after it.


rule fit_mrcal:
    input:
        session_yaml=session_file("session.yaml"),
        observations=rules.extract_edges.output.observations,
    output:
        solution=f"{RESULTS}/sessions/{{session}}/mrcal.yaml",
        residuals=f"{RESULTS}/sessions/{{session}}/residuals.vnl.gz",
    log:
        f"{RESULTS}/logs/fit_mrcal/{{session}}.log",
    benchmark:
        f"{RULE_BENCHMARKS}/fit_mrcal/{{session}}.tsv"
    conda:
        ENV
    resources:
        mem_mb=3000,
        runtime=15,
    params:
        failure=f"{RESULTS}/failed/{{session}}/fit_mrcal.yaml",
        stale=stale_results("fit_mrcal"),
        settings=config["mrcal_fit"],
    script:
        "../scripts/fit_mrcal.py"
