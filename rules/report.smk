# Figures and certificates for users and for `snakemake --report`: four figures
# per session, two across sessions (per lens, and Section 3.3's applicability
# chart), and one calibration certificate per mount (a session's certificate is
# made by rule session, or rule certificate in rules/certificate.smk). Each output
# is a plain file with a provenance sidecar; rules/report_helpers.smk marks those
# that exist for the report, with a caption from report/. The session figures are
# drawn for `make report` and the target `figures` (and in every run with config
# session_figures: true).


rule session_figures:
    input:
        calibration=session_result("calibration"),
        edges=session_result("edges"),
        observations=session_result("observations"),
        captures=session_file("captures.png"),
        turntable=session_file("turntable.vnl"),
        residuals=session_result("residuals"),
    output:
        residuals=f"{FIGURES}/sessions/{{session}}/residuals.png",
        distortion=f"{FIGURES}/sessions/{{session}}/distortion.png",
        convergence=f"{FIGURES}/sessions/{{session}}/convergence.png",
        sweep=f"{FIGURES}/sessions/{{session}}/sweep.png",
    log:
        f"{RESULTS}/logs/session_figures/{{session}}.log",
    benchmark:
        f"{RULE_BENCHMARKS}/session_figures/{{session}}.tsv"
    conda:
        ENV
    params:
        max_rows=300,
    script:
        "../scripts/session_figures.py"


rule aggregate_figures:
    input:
        calibrations=calibration_files(),
    output:
        repeatability=f"{FIGURES}/repeatability.png",
        applicability=f"{FIGURES}/applicability.png",
    log:
        f"{RESULTS}/logs/aggregate_figures.log",
    benchmark:
        f"{RULE_BENCHMARKS}/aggregate_figures.tsv"
    conda:
        ENV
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
    script:
        "../scripts/mount_certificate.py"


# `snakemake --cores 2 figures`: every session's four figures and the two across
# sessions (`make report` asks for them before writing the report)
rule figures:
    input:
        session_figure_files(),
        [f"{FIGURES}/{name}.png" for name in AGGREGATE_FIGURES],
    localrule: True
