rule extract_edges:
    input:
        session_yaml=session_file("session.yaml"),
        captures=session_file("captures.png"),
        turntable=session_file("turntable.vnl"),
    output:
        edges=f"{RESULTS}/sessions/{{session}}/edges.vnl",
        observations=f"{RESULTS}/sessions/{{session}}/observations.vnl.gz",
    log:
        f"{RESULTS}/logs/extract_edges/{{session}}.log",
    conda:
        ENV
    params:
        failure=f"{RESULTS}/failed/{{session}}/extract_edges.yaml",
        settings=config["edges"],
    script:
        "../scripts/extract_edges.py"
