# Synthetic sessions of the built-in rig. A catalog entry with a `flat_field`
# block also gets flat.png (and dark.png with dark_rows); each set of optional
# files is its own rule, for the lenses whose sessions have exactly those files.
from linecal import simulate as linecal_simulate


rule simulate:
    output:
        session_yaml=f"{DATA}/{SIM_FOLDER}/{{lens}}/s{{index}}/session.yaml",
        captures=f"{DATA}/{SIM_FOLDER}/{{lens}}/s{{index}}/captures.png",
        turntable=f"{DATA}/{SIM_FOLDER}/{{lens}}/s{{index}}/turntable.vnl",
        truth=f"{DATA}/{SIM_FOLDER}/{{lens}}/s{{index}}/truth.yaml",
        timing=timing(f"simulate/{SIM_FOLDER}/{{lens}}/s{{index}}"),
    log:
        f"{RESULTS}/logs/simulate/{{lens}}/s{{index}}.log",
    wildcard_constraints:
        lens=alternatives(linecal_simulate.lenses_with_files(SIM, ())),
    conda:
        ENV
    resources:
        mem_mb=lambda wildcards: linecal_simulate.memory_mb(SIM, wildcards.lens),
        runtime=10,
    params:
        code=code_digest("simulate.py"),
        simulation=simulation_params,
        lens="{lens}",
        index="{index}",
    script:
        "../scripts/simulate.py"


use rule simulate as simulate_flat with:
    output:
        session_yaml=f"{DATA}/{SIM_FOLDER}/{{lens}}/s{{index}}/session.yaml",
        captures=f"{DATA}/{SIM_FOLDER}/{{lens}}/s{{index}}/captures.png",
        turntable=f"{DATA}/{SIM_FOLDER}/{{lens}}/s{{index}}/turntable.vnl",
        truth=f"{DATA}/{SIM_FOLDER}/{{lens}}/s{{index}}/truth.yaml",
        flat=f"{DATA}/{SIM_FOLDER}/{{lens}}/s{{index}}/flat.png",
        timing=timing(f"simulate/{SIM_FOLDER}/{{lens}}/s{{index}}"),
    wildcard_constraints:
        lens=alternatives(linecal_simulate.lenses_with_files(SIM, ("flat.png",))),


use rule simulate as simulate_flat_dark with:
    output:
        session_yaml=f"{DATA}/{SIM_FOLDER}/{{lens}}/s{{index}}/session.yaml",
        captures=f"{DATA}/{SIM_FOLDER}/{{lens}}/s{{index}}/captures.png",
        turntable=f"{DATA}/{SIM_FOLDER}/{{lens}}/s{{index}}/turntable.vnl",
        truth=f"{DATA}/{SIM_FOLDER}/{{lens}}/s{{index}}/truth.yaml",
        flat=f"{DATA}/{SIM_FOLDER}/{{lens}}/s{{index}}/flat.png",
        dark=f"{DATA}/{SIM_FOLDER}/{{lens}}/s{{index}}/dark.png",
        timing=timing(f"simulate/{SIM_FOLDER}/{{lens}}/s{{index}}"),
    wildcard_constraints:
        lens=alternatives(
            linecal_simulate.lenses_with_files(SIM, ("flat.png", "dark.png"))
        ),
