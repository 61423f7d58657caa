"""Every per-session stage in one process: a prototype of fewer, larger jobs per session.

    paths = session_paths("data", "results", "synthetic/06mm/s01")
    seconds = run_session(paths, cfg)   # {stage: wall seconds}, each stage's files written

The rules run a session as six jobs (extract_edges, solve_paper, fit_mrcal,
calibration, session_figures, certificate), each a new Python process that starts an
interpreter, unpickles Snakemake's job object and imports its own libraries
(numba and its cached kernels, scipy, mrcal, matplotlib) before it works.
`run_session` calls the very functions of those rules (scripts/<rule>.py) in
one process, in the same order, each stage writing the files of its rule at
the rule's paths: the libraries are imported once per session, not once per
job, and Snakemake schedules one job instead of six. Not wired into the rules
(the speed benchmark measures it: `linecal.studies.speed_benchmark`); a rule
running it would declare every output of the six.

`python -m linecal.workflow.chain DATA RESULTS CONFIG SESSION...` runs it on
sessions one after another (the benchmark's process per session).
"""

from __future__ import annotations

import sys
import time
from dataclasses import dataclass
from pathlib import Path

STAGES = (
    "extract_edges",
    "solve_paper",
    "fit_mrcal",
    "calibration",
    "session_figures",
    "certificate",
)
FIGURE_ROWS = 300  # rule session_figures' params.max_rows


@dataclass(frozen=True)
class SessionPaths:
    """The input and output files of one session's per-session rules."""

    session: str  # the session path below the data folder
    data: Path  # the session's data folder
    results: Path  # results/sessions/<session>
    figures: Path  # results/figures/sessions/<session>

    def data_file(self, name: str) -> Path:
        return self.data / name

    def result(self, name: str) -> Path:
        return self.results / name


def session_paths(data_dir, results_dir, session: str) -> SessionPaths:
    """The rules' paths of `session` (rules/*.smk: results/sessions/<session>/...)."""
    results_dir = Path(results_dir)
    return SessionPaths(
        session,
        Path(data_dir) / session,
        results_dir / "sessions" / session,
        results_dir / "figures" / "sessions" / session,
    )


def run_session(paths: SessionPaths, cfg: dict, stages=STAGES) -> dict[str, float]:
    """Run `stages` (in STAGES order) of one session with the workflow config `cfg`;
    wall seconds per stage. A LinecalError stops the chain (the rules would record it)."""
    from linecal.calibration import SESSION_FILES, write_calibration
    from linecal.certificate import write_certificate
    from linecal.plots import SESSION_FIGURES
    from linecal.plots.figure_files import write_session_figures
    from linecal.workflow import steps

    p, r = paths.data_file, paths.result
    work = {
        "extract_edges": lambda: steps.extract_edges(
            p("session.yaml"),
            p("captures.png"),
            p("turntable.vnl"),
            r("edges.vnl"),
            r("observations.vnl.gz"),
            dict(cfg["edges"]),
        ),
        "solve_paper": lambda: steps.solve_paper(
            p("session.yaml"),
            r("edges.vnl"),
            r("paper.yaml"),
            dict(cfg["paper_solver"]),
            cfg["paper_edges"],
            r("observations.vnl.gz"),
        ),
        "fit_mrcal": lambda: steps.fit_mrcal(
            p("session.yaml"),
            r("observations.vnl.gz"),
            r("mrcal.yaml"),
            r("residuals.vnl.gz"),
            dict(cfg["mrcal_fit"]),
        ),
        "calibration": lambda: write_calibration(
            {key: p(name) for key, name in SESSION_FILES.items()},
            r("paper.yaml"),
            paths.session,
            r("calibration.yaml"),
            r("mrcal.yaml"),
            r("camera.cameramodel"),
        ),
        "session_figures": lambda: write_session_figures(
            r("calibration.yaml"),
            r("edges.vnl"),
            r("observations.vnl.gz"),
            p("captures.png"),
            p("turntable.vnl"),
            {name: paths.figures / f"{name}.png" for name in SESSION_FIGURES},
            residuals=r("residuals.vnl.gz"),
            max_rows=FIGURE_ROWS,
        ),
        "certificate": lambda: write_certificate(r("calibration.yaml"), r("certificate.html")),
    }
    seconds = {}
    for stage in (s for s in STAGES if s in stages):
        t0 = time.perf_counter()
        work[stage]()
        seconds[stage] = time.perf_counter() - t0
    return seconds


def main(argv=None) -> int:
    """DATA RESULTS CONFIG SESSION...: run_session on each session; prints
    `session stage seconds` lines."""
    from linecal import config
    from linecal.workflow import stage

    args = list(sys.argv[1:] if argv is None else argv)
    if len(args) < 4:
        print("usage: python -m linecal.workflow.chain DATA RESULTS CONFIG SESSION...")
        return 2
    data_dir, results_dir, configfile, *sessions = args
    cfg = config.load_config(configfile)
    stage.start("chain")

    def go():
        for s in sessions:
            for name, sec in run_session(session_paths(data_dir, results_dir, s), cfg).items():
                print(f"{s} {name} {sec:.3f}", flush=True)

    return stage.guard(go, "chain")


if __name__ == "__main__":
    sys.exit(main())
