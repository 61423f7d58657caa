rule solve_paper:
    input:
        session_yaml=session_file("session.yaml"),
        edges=rules.extract_edges.output.edges,
    output:
        solution=f"{RESULTS}/sessions/{{session}}/paper.yaml",
    log:
        f"{RESULTS}/logs/solve_paper/{{session}}.log",
    conda:
        ENV
    resources:
        mem_mb=1000,
        runtime=10,
    params:
        failure=f"{RESULTS}/failed/{{session}}/solve_paper.yaml",
        solver=config["paper_solver"],
        edges_variant=config["paper_edges"],
    script:
        "../scripts/solve_paper.py"


rule calibration:
    input:
        session_yaml=session_file("session.yaml"),
        captures=session_file("captures.png"),
        turntable=session_file("turntable.vnl"),
        paper=rules.solve_paper.output.solution,
    output:
        calibration=f"{RESULTS}/sessions/{{session}}/calibration.yaml",
    log:
        f"{RESULTS}/logs/calibration/{{session}}.log",
    localrule: True
    conda:
        ENV
    params:
        failure=f"{RESULTS}/failed/{{session}}/calibration.yaml",
        session_path="{session}",
    script:
        "../scripts/assemble_calibration.py"
