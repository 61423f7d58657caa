# After a calibration (issue 24): the hand-over files of every session and mount, and
# each lens label's drift over its sessions' `captured` dates, as workflow results.
#
#   results/sessions/<session>/handover/   pixel_to_angle.vnl resample_lut.vnl
#   results/mounts/<id>/handover/          opencv.yaml covariance.json
#                                          (linecal.tools.handover.FILES; no refit:
#                                          the fit's intrinsics_covariance.json)
#   results/drift/<lens label>/            history.png diff.png drift.json
#                                          (linecal.tools.verify.DRIFT_FILES)
#
# Every session's exports run in one job, a mount's one job each, every lens label's
# drift in one job (the imports paid once, not per folder or label). A run of selected
# sessions exports those (one job, and its mounts), and draws the drift of their labels
# from the sessions that are current (rules/handover_selected.smk).

# its helpers: the hand-over files, the lens labels, rule all's share


include: "handover_helpers.smk"


# the hand-over files of every session (of the selected ones in a run of selected
# sessions: the others' stay as they are) in one job: the hand-over's imports (the fit's,
# scipy) paid once, not once per lens folder
if HANDOVER_SESSIONS:

    rule handover:
        input:
            [
                session_result(key, s)
                for s in HANDOVER_SESSIONS
                for key in ("calibration", "intrinsics_covariance")
            ],
        output:
            [
                f
                for s in HANDOVER_SESSIONS
                for f in handover_files(f"{RESULTS}/sessions/{s}")
            ],
            timing=timing("handover/sessions"),
        log:
            f"{RESULTS}/logs/handover/sessions.log",
        conda:
            ENV
        params:
            code=code_digest("handover.py"),
            entries=handover_batch(HANDOVER_SESSIONS),
        script:
            "../scripts/handover.py"


rule handover_mount:
    input:
        calibration=f"{RESULTS}/mounts/{{mount}}/calibration.yaml",
        intrinsics_covariance=f"{RESULTS}/mounts/{{mount}}/{linecal_handover.FIT_COVARIANCE}",
    output:
        handover_files(f"{RESULTS}/mounts/{{mount}}"),
        timing=timing("handover/mount_{mount}"),
    log:
        f"{RESULTS}/logs/handover/mount_{{mount}}.log",
    conda:
        ENV
    params:
        code=code_digest("handover_mount.py"),
        entries=lambda wildcards, input, output: [
            {
                "calibration": input.calibration,
                "intrinsics_covariance": input.intrinsics_covariance,
                "outputs": dict(
                    zip(
                        linecal_handover.FILES,
                        map(str, output[: len(linecal_handover.FILES)]),
                        strict=True,
                    )
                ),
            }
        ],
    script:
        "../scripts/handover_mount.py"


# every lens label's drift in one job: the figure code's and the fit's imports paid once,
# not once per label (linecal.tools.verify.write_lens_drift per label)
if LENS_GROUPS:

    rule drift:
        input:
            calibrations=drift_inputs("calibrations"),
            intrinsics_covariances=drift_inputs("intrinsics_covariances"),
            session_yamls=drift_inputs("session_yamls"),
        output:
            [f for label in LENS_GROUPS for f in drift_files(label).values()],
            timing=timing("drift"),
        log:
            f"{RESULTS}/logs/drift.log",
        conda:
            ENV
        params:
            code=code_digest("drift.py"),
            labels=drift_batch(),
        script:
            "../scripts/drift.py"


include: "handover_selected.smk"
