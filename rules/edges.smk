rule extract_edges:
    input:
        session_yaml=session_file("session.yaml"),
        captures=session_file("captures.png"),
        turntable=session_file("turntable.vnl"),
    output:
        edges=f"{RESULTS}/sessions/{{session}}/edges.vnl",
        observations=f"{RESULTS}/sessions/{{session}}/observations.vnl",
    log:
        f"{RESULTS}/logs/extract_edges/{{session}}.log",
    params:
        settings=config["edges"],
    conda:
        ENV
    script:
        "../scripts/extract_edges.py"
