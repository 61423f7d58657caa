# Figures for users and for `snakemake --report`: four per session, two across
# sessions (per lens, and Section 3.3's applicability chart). Each output is a
# plain PNG under results/figures/ with a provenance sidecar, and is marked for
# the report with a one-sentence caption from report/.


rule session_figures:
    input:
        calibration=rules.calibration.output.calibration,
        edges=rules.extract_edges.output.edges,
        observations=rules.extract_edges.output.observations,
        captures=session_file("captures.png"),
        turntable=session_file("turntable.vnl"),
        residuals=f"{RESULTS}/sessions/{{session}}/residuals.vnl.gz",
    output:
        residuals=report(
            f"{FIGURES}/sessions/{{session}}/residuals.png",
            caption="../report/fig_residuals.rst",
            category="Sessions",
            subcategory="Residuals",
            labels={"session": "{session}", "figure": "residuals"},
        ),
        distortion=report(
            f"{FIGURES}/sessions/{{session}}/distortion.png",
            caption="../report/fig_distortion.rst",
            category="Sessions",
            subcategory="Distortion",
            labels={"session": "{session}", "figure": "distortion"},
        ),
        convergence=report(
            f"{FIGURES}/sessions/{{session}}/convergence.png",
            caption="../report/fig_convergence.rst",
            category="Sessions",
            subcategory="Convergence (Tables 2-3)",
            labels={"session": "{session}", "figure": "convergence"},
        ),
        sweep=report(
            f"{FIGURES}/sessions/{{session}}/sweep.png",
            caption="../report/fig_sweep.rst",
            category="Sessions",
            subcategory="Sweep and edges",
            labels={"session": "{session}", "figure": "sweep"},
        ),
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
        repeatability=report(
            f"{FIGURES}/repeatability.png",
            caption="../report/fig_repeatability.rst",
            category="Lenses",
            subcategory="Repeatability",
            labels={"figure": "repeatability"},
        ),
        applicability=report(
            f"{FIGURES}/applicability.png",
            caption="../report/fig_applicability.rst",
            category="Lenses",
            subcategory="Applicability (Section 3.3)",
            labels={"figure": "applicability"},
        ),
    log:
        f"{RESULTS}/logs/aggregate_figures.log",
    benchmark:
        f"{RULE_BENCHMARKS}/aggregate_figures.tsv"
    conda:
        ENV
    script:
        "../scripts/aggregate_figures.py"
