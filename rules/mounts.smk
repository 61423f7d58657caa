# The joint fit of each mount: the sessions sharing mount.id in session.yaml (grouped
# when the workflow starts: MOUNTS in rules/common.smk), one set of intrinsics and one
# projection-centre offset for all of them (linecal.linefit.fit_mount); and the
# mounts table. `snakemake results/mounts/<id>/calibration.yaml`


rule mount_fit:
    input:
        session_yamls=mount_inputs("session_yaml"),
        observations=mount_inputs("observations"),
        # a pan_over_tilt head's tilts (linecal.head.with_tilt)
        turntables=mount_inputs("turntable"),
    output:
        calibration=f"{RESULTS}/mounts/{{mount}}/calibration.yaml",
        model=f"{RESULTS}/mounts/{{mount}}/camera.cameramodel",
        # the joint fit's covariance of the intrinsics, for the hand-over
        covariance=f"{RESULTS}/mounts/{{mount}}/intrinsics_covariance.json",
        timing=timing("mount_fit/{mount}"),
    log:
        f"{RESULTS}/logs/mount_fit/{{mount}}.log",
    conda:
        ENV
    resources:
        mem_mb=4000,
        runtime=30,
    params:
        code=code_digest("mount_fit.py"),
        sessions=lambda wildcards: MOUNTS[wildcards.mount],
        settings=config["mrcal_fit"],
    script:
        "../scripts/mount_fit.py"


rule mounts_table:
    input:
        calibrations=mount_calibration_files(),
    output:
        csv=f"{RESULTS}/tables/mounts.csv",
        md=f"{RESULTS}/tables/mounts.md",
        timing=timing("mounts_table"),
    log:
        f"{RESULTS}/logs/mounts_table.log",
    localrule: True
    conda:
        ENV
    params:
        code=code_digest("mounts_table.py"),
    script:
        "../scripts/mounts_table.py"
