# Figures and certificates for users and for `snakemake --report`: four figures
# per session, two across sessions (per lens, and Section 3.3's applicability
# chart), and one calibration certificate per mount (a session's certificate is
# made by rule session, or rule certificate of rules/stages.smk). Each output
# is a plain file with a provenance sidecar; rules/report_helpers.smk marks those
# that exist for the report, with a caption from report/. The session figures are
# drawn in every run (config session_figures: true, the default), one job per lens
# folder, and by the target `figures`.


# the figures of every session of one lens folder, in one job (the figure code's
# imports and start-up paid once per folder, not per session)
for FIGURE_FOLDER, FIGURE_SESSIONS in FIGURE_BATCHES.items():

    rule:
        name:
            figure_rule_name(FIGURE_FOLDER)
        input:
            [
                path
                for files in figure_batch_sessions(FIGURE_SESSIONS)
                for key, path in files.items()
                if key != "outputs"
            ],
        output:
            session_figure_files(FIGURE_SESSIONS),
            timing=timing(f"session_figures/{FIGURE_FOLDER}"),
        log:
            f"{RESULTS}/logs/session_figures/{FIGURE_FOLDER}.log",
        conda:
            ENV
        params:
            code=code_digest("session_figures.py"),
            sessions=figure_batch_sessions(FIGURE_SESSIONS),
            max_rows=300,
        script:
            "../scripts/session_figures.py"


rule aggregate_figures:
    input:
        calibrations=calibration_files(),
    output:
        repeatability=f"{FIGURES}/repeatability.png",
        applicability=f"{FIGURES}/applicability.png",
        timing=timing("aggregate_figures"),
    log:
        f"{RESULTS}/logs/aggregate_figures.log",
    conda:
        ENV
    params:
        code=code_digest("aggregate_figures.py"),
    script:
        "../scripts/aggregate_figures.py"


# per mount (contract rev 2: results/mounts/<id>/calibration.yaml, made by the
# mount rules); `snakemake results/mounts/<id>/certificate.html`
rule mount_certificate:
    input:
        calibration=f"{RESULTS}/mounts/{{mount}}/calibration.yaml",
    output:
        certificate=f"{RESULTS}/mounts/{{mount}}/certificate.html",
    log:
        f"{RESULTS}/logs/mount_certificate/{{mount}}.log",
    localrule: True
    conda:
        ENV
    params:
        code=code_digest("mount_certificate.py"),
    script:
        "../scripts/mount_certificate.py"


# `snakemake --cores 2 figures`: every session's four figures and the two across
# sessions (`make report` asks for them before writing the report)
rule figures:
    input:
        session_figure_files(),
        [f"{FIGURES}/{name}.png" for name in AGGREGATE_FIGURES],
    localrule: True
