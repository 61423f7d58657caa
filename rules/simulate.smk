rule simulate:
    output:
        session_yaml=f"{DATA}/{SIM_FOLDER}/{{lens}}/s{{index}}/session.yaml",
        captures=f"{DATA}/{SIM_FOLDER}/{{lens}}/s{{index}}/captures.png",
        turntable=f"{DATA}/{SIM_FOLDER}/{{lens}}/s{{index}}/turntable.vnl",
        truth=f"{DATA}/{SIM_FOLDER}/{{lens}}/s{{index}}/truth.yaml",
    log:
        f"{RESULTS}/logs/simulate/{{lens}}/s{{index}}.log",
    conda:
        ENV
    params:
        simulation=simulation_params,
        lens="{lens}",
        index="{index}",
    script:
        "../scripts/simulate_session.py"
