# config session_jobs: stages. One rule per stage of linecal.workflow.stages.STAGES
# (extract_edges -> {solve_paper, fit_mrcal} -> calibration -> certificate), each its
# own job, made from the stage table: its inputs and outputs, the config blocks it
# reads (params.settings) (rules/common.smk's stage_rule_*). scripts/stage.py runs the
# stage's work; a failure on bad input is written as its results.

for STAGE in STAGES:

    rule:
        name:
            STAGE.name
        input:
            unpack(flat_files) if STAGE.flat_field else [],
            **stage_rule_files(STAGE)[0],
        output:
            **stage_rule_files(STAGE)[1],
            timing=timing(f"{STAGE.name}/{{session}}"),
        log:
            f"{RESULTS}/logs/{STAGE.name}/{{session}}.log",
        localrule: STAGE.local
        conda:
            ENV
        resources:
            **STAGE.resources,
        params:
            **stage_rule_params(STAGE),
        script:
            "../scripts/stage.py"
