# A run of selected sessions (config `sessions`): the drift of each lens label with a
# selected session (SELECTED_LABELS), from its selected sessions (this run's results)
# and its other sessions whose calibration.yaml is current (as the tables after such a
# run: linecal.workflow.partial.current_sessions); the other sessions are not in this
# run's DAG, so rule drift, which needs every session of the label, would rebuild them.
# Run again when one of the label's other sessions changes (params.others).


if PARTIAL:

    ruleorder: drift_of_selected > drift

    rule drift_of_selected:
        input:
            calibrations=lambda wildcards: calibration_files(
                selected_of_label(wildcards.label)
            ),
            intrinsics_covariances=lambda wildcards: [
                session_result("intrinsics_covariance", s)
                for s in selected_of_label(wildcards.label)
            ],
            session_yamls=lambda wildcards: [
                f"{DATA}/{s}/{linecal_stages.DATA_FILES['session_yaml']}"
                for s in selected_of_label(wildcards.label)
            ],
        output:
            **drift_files("{label}"),
            timing=timing("drift/{label}"),
        log:
            f"{RESULTS}/logs/drift/{{label}}.log",
        wildcard_constraints:
            label=alternatives(SELECTED_LABELS),
        conda:
            ENV
        params:
            code=code_digest("drift_of_selected.py"),
            run=partial_run_fields(),
            sessions=lambda wildcards: LENS_GROUPS[wildcards.label],
            others=lambda wildcards: linecal_partial.sessions_state(
                RESULTS,
                DATA,
                [s for s in LENS_GROUPS[wildcards.label] if s not in SELECTED],
            ),
        script:
            "../scripts/drift_of_selected.py"
