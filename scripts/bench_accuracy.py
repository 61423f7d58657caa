"""The accuracy benchmark: the paper as published, the paper on sub-pixel edges and the
generalised mrcal fit, on the same synthetic sessions, against the truth and the
Cramer-Rao bound (scripts/linecal/benchaccuracy.py says how).

    python scripts/bench_accuracy.py list --config config/config.yaml
    python scripts/bench_accuracy.py scenario --config config/config.yaml \
        --scenario 16mm-paper-z0mm-x4 --out results/benchmarks/accuracy/scenarios/16mm.csv
    python scripts/bench_accuracy.py summary --config config/config.yaml \
        --rows results/benchmarks/accuracy/scenarios/*.csv --out results/benchmarks/accuracy

`scenario` writes one row per seed and method; `summary` writes summary.csv/.md
(one row per scenario, data and method), targets.md (the issue's targets
against the measured figures) and accuracy.png, each with a provenance sidecar.
"""

import argparse
import os
import sys
from pathlib import Path

os.environ.setdefault(
    "OPENBLAS_NUM_THREADS", "1"
)  # one core per job: deterministic, no oversubscription
sys.path.insert(0, str(Path(__file__).resolve().parent))

from linecal import LinecalError, edges, linefit, paper, provenance, tables
from linecal import config as linecal_config
from linecal.studies import accuracy as ba
from linecal.workflow import stage

SUMMARY_FORMATS = {
    c: "sig3" for c in ba.SUMMARY_COLUMNS if c.endswith(("_px", "_um", "_pct")) or "_over_" in c
}
SHOWN = (
    "scenario",
    "data",
    "method",
    "converged",
    "used",
    "fx_err_mean_px",
    "fx_err_sd_px",
    "fx_err_rms_pct",
    "u0_err_mean_px",
    "u0_err_sd_px",
    "distortion_err_max_px",
    "fx_sd_over_sigma",
    "crb_fx_px",
    "fx_sd_over_crb",
    "u0_sd_over_crb",
)


def _scenario(bench, name) -> ba.Scenario:
    known = {sc.name: sc for sc in ba.scenarios(bench)}
    if name not in known:
        raise LinecalError(
            None,
            f"unknown scenario {name!r}",
            f"use one of `bench_accuracy.py list` ({len(known)} with this config)",
        )
    return known[name]


def _settings(cfg) -> dict:
    try:
        return {
            "edge_settings": edges.EdgeSettings.from_mapping(cfg.get("edges")),
            "solver": paper.PaperSettings.from_mapping(cfg.get("paper_solver")),
            "fit_settings": linefit.FitSettings.from_mapping(cfg.get("mrcal_fit")),
        }
    except ValueError as e:
        raise LinecalError(
            None, str(e), "fix the config's edges / paper_solver / mrcal_fit"
        ) from None


def _config_record(cfg) -> dict:
    keep = ("edges", "paper_solver", "mrcal_fit", "simulation")
    return {**{k: cfg.get(k) for k in keep}, "benchmarks_accuracy": cfg["benchmarks"]["accuracy"]}


def run_scenario(cfg, name, out, config_path=None, log_path=None):
    log = stage.start("bench_accuracy", log_path)
    bench = cfg["benchmarks"]["accuracy"]
    sc = _scenario(bench, name)
    rows = ba.run_scenario(cfg["simulation"], bench, sc, progress=log.info, **_settings(cfg))
    tables.write_csv(out, ba.ROW_COLUMNS, rows)
    inputs = {"config": config_path} if config_path else {}
    provenance.write_sidecar(out, provenance.record("bench_accuracy", inputs, _config_record(cfg)))
    log.info("wrote %s (%d rows)", out, len(rows))


def run_summary(cfg, row_files, out_dir, log_path=None):
    log = stage.start("bench_accuracy_summary", log_path)
    bench = cfg["benchmarks"]["accuracy"]
    rows = [r for path in row_files for r in ba.read_rows(path)]
    pitch = float(cfg["simulation"]["sensor"]["pixel_pitch_um"])
    summary = ba.summarise(rows, pitch)
    out_dir = Path(out_dir)
    out_dir.mkdir(parents=True, exist_ok=True)
    targets = ba.targets(summary, bench)
    files = {
        out_dir / "summary.csv": tables.format_csv(ba.SUMMARY_COLUMNS, summary),
        out_dir / "summary.md": tables.format_markdown(
            "Accuracy benchmark: error against the truth and the Cramer-Rao bound",
            SHOWN,
            summary,
            SUMMARY_FORMATS,
        ),
        out_dir / "targets.md": tables.format_markdown(
            "Issue 6 accuracy targets", ("target", "measured", "met"), targets
        ),
    }
    tables.write_texts(files)
    figure = out_dir / "accuracy.png"
    ba.accuracy_figure(figure, summary, bench)
    prov = provenance.record(
        "bench_accuracy_summary", {"rows": list(row_files)}, _config_record(cfg)
    )
    for path in [*files, figure]:
        provenance.write_sidecar(path, prov)
    for t in targets:
        log.info("%s: %s (%s)", t["target"], t["measured"], "met" if t["met"] else "missed")
    log.info("wrote %s", ", ".join(str(p) for p in [*files, figure]))


def main(argv=None) -> int:
    p = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    sub = p.add_subparsers(dest="command", required=True)
    for name in ("list", "scenario", "summary"):
        s = sub.add_parser(name)
        s.add_argument("--config", default="config/config.yaml", help="workflow config YAML")
    sub.choices["scenario"].add_argument("--scenario", required=True)
    sub.choices["scenario"].add_argument("--out", required=True, help="scenario CSV to write")
    sub.choices["summary"].add_argument("--rows", nargs="+", required=True)
    sub.choices["summary"].add_argument("--out", required=True, help="output directory")
    a = p.parse_args(argv)

    def go():
        cfg = linecal_config.load_config(a.config)
        if a.command == "list":
            print("\n".join(sc.name for sc in ba.scenarios(cfg["benchmarks"]["accuracy"])))
        elif a.command == "scenario":
            run_scenario(cfg, a.scenario, a.out, a.config)
        else:
            run_summary(cfg, a.rows, a.out)

    return stage.main_guard(go, "bench_accuracy")


def snakemake_main(sm) -> int:
    cfg = dict(sm.config)
    if sm.rule == "bench_accuracy_scenario":
        return stage.main_guard(
            lambda: run_scenario(
                cfg, sm.wildcards.scenario, sm.output[0], None, stage.snakemake_log(sm)
            ),
            "bench_accuracy",
        )
    return stage.main_guard(
        lambda: run_summary(
            cfg, list(sm.input.rows), Path(sm.output.summary).parent, stage.snakemake_log(sm)
        ),
        "bench_accuracy_summary",
    )


if __name__ == "__main__":
    sys.exit(snakemake_main(snakemake) if "snakemake" in globals() else main())  # noqa: F821
