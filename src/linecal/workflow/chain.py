"""A session's stages in one process: the job of rule session (config session_jobs: one).

    # scripts/session.py, run by Snakemake's `script:` directive
    run_rule(snakemake, lambda: session_job(inputs, outputs, logs, settings, session_path))

The stages are linecal.workflow.stages.STAGES (each declared once there: files,
config blocks, work). With config `session_jobs: stages` each is its own job: a
new Python process that starts an interpreter, unpickles Snakemake's job object
and imports its own libraries (numba and its cached kernels, scipy, mrcal)
before it works. `session_job` runs the same stages, the very functions their
rules call (scripts/stage.py, linecal.workflow.failure.stage_job), in one
process and in the same order. Each stage stays a file-based step: it reads its
input files and writes its output files at its rule's paths, with their
provenance, its own log (results/logs/<stage>/...) and its timing (a
Snakemake-style benchmark file, results/benchmarks/rules/<stage>/). A stage
that fails on bad input writes its failure as its results, and the stages
after it write that failure as theirs (linecal.workflow.failure): the job
succeeds, and the session's calibration.yaml states the failure. A bug or a
full disk stops the job non-zero, and Snakemake removes the job's outputs. A
stage reading a table an earlier stage of the job has read (observations.vnl.gz:
solve_paper, then fit_mrcal) still reads the file; its parse is reused when the
bytes are the same (`vnlog.read_numeric`).

The session figures are not a stage of this job (rule session_figures, drawn for
`make report` and the target `figures`, or in every run with config
`session_figures: true`).

`python -m linecal.workflow.chain DATA RESULTS CONFIG SESSION...` runs the stages
and the session figures on sessions one after another, outside Snakemake
(`run_session`).
"""

from __future__ import annotations

import functools
import sys
import time
from collections.abc import Callable, Mapping
from dataclasses import dataclass
from pathlib import Path

from linecal.workflow import failure
from linecal.workflow import stages as stage_table
from linecal.workflow.stage import peak_rss_mb, write_timing

# the stages of rule session's job, in the order it runs them
JOB_STAGES = tuple(st.name for st in stage_table.STAGES)
# what `run_session` runs: the job's stages, then the session figures
STAGES = (*JOB_STAGES, "session_figures")
FIGURE_ROWS = 300  # rule session_figures' params.max_rows
# each stage's timing file: TIMING_COLUMNS, by write_timing (linecal.workflow.stage)


@dataclass(frozen=True)
class SessionPaths:
    """The input and output files of one session's per-session rules."""

    session_path: str  # below the data folder
    data: Path  # the session's data folder
    results: Path  # results/sessions/<session_path>
    figures: Path  # results/figures/sessions/<session_path>

    def data_file(self, name: str) -> Path:
        return self.data / name

    def result(self, name: str) -> Path:
        return self.results / name


def session_paths(data_dir, results_dir, session_path: str) -> SessionPaths:
    """The rules' paths of a session (rules/*.smk: results/sessions/<session_path>/...)."""
    results_dir = Path(results_dir)
    return SessionPaths(
        session_path,
        Path(data_dir) / session_path,
        results_dir / "sessions" / session_path,
        results_dir / "figures" / "sessions" / session_path,
    )


def stage_work(
    inputs: Mapping, outputs: Mapping, settings: Mapping, session_path: str, stages=None
) -> dict[str, Callable[[], object]]:
    """{stage: its work} of `stages` (default stages.STAGES) on the files named in
    `inputs` (session_yaml, captures, turntable, and flat / dark when the session has
    them) and `outputs` (the stages' output keys), with the config blocks in `settings`
    (edges, paper_solver, paper_edges, mrcal_fit), each the call its stage rule makes."""
    files = {**inputs, **outputs}
    return {
        st.name: functools.partial(st.work, files, settings, session_path)
        for st in (stage_table.STAGES if stages is None else stages)
    }


def job_work(
    inputs: Mapping, outputs: Mapping, settings: Mapping, session_path: str, stages=None
) -> dict[str, tuple[Callable[[], object], Callable]]:
    """{stage: (work, on_failure)} as `stage_work`, each a stage of rule session's job:
    a failure written as its results (linecal.workflow.failure.stage_job)."""
    files = {**inputs, **outputs}
    table = stage_table.STAGES if stages is None else stages
    return {st.name: failure.stage_job(st, files, settings, session_path, table) for st in table}


def run_stages(
    work: Mapping[str, Callable[[], object]],
    logs: Mapping,
    on_failure: Mapping | None = None,
    timings: Mapping | None = None,
    session_log=None,
    notes=(),
) -> int:
    """Run `work`'s stages in order, each under `stage.guard` with its log and its
    `on_failure` (by stage: a LinecalError written as its results); stop at the first
    whose status is not 0 and return it (0: all ran). Every stage's log is removed
    first, so a stage not reached leaves none. Each finished stage's wall and CPU
    seconds go to its `timings` file and, with `session_log`, one line each there,
    after the lines `notes`."""
    from linecal.workflow import stage

    on_failure, timings = on_failure or {}, timings or {}
    for name in work:
        Path(logs[name]).unlink(missing_ok=True)
    done, failed, stopped, status = [], [], None, 0
    for name, func in work.items():
        stage.start(name, logs[name])
        t0, c0 = time.perf_counter(), time.process_time()
        written = on_failure.get(name)
        if written is not None:
            written = functools.partial(_noting, failed, name, written)
        status = stage.guard(func, name, written)
        wall_s, cpu_s = time.perf_counter() - t0, time.process_time() - c0
        if status != 0:
            stopped = name
            break
        done.append((name, wall_s, cpu_s))
        if name in timings:
            write_timing(timings[name], wall_s, cpu_s, peak_rss_mb())
    if session_log is not None:
        log = stage.start("session", session_log)
        for note in notes:
            log.info("%s", note)
        for name, wall_s, cpu_s in (d for d in done if d[0] not in failed):
            log.info("%s done in %.2f s (%.2f s CPU)", name, wall_s, cpu_s)
        for name in failed:  # its error line is in its own log (printed once from there)
            log.info("%s failed, see %s; its failure is its results and theirs after it",
                     name, logs[name])  # fmt: skip
        if stopped is not None:
            log.info("%s stopped the job, see %s; the stages after it did not run",
                     stopped, logs[stopped])  # fmt: skip
        log.info("peak memory %.0f MB", peak_rss_mb())
    return status


def _noting(failed: list, name: str, write: Callable, error) -> object:
    failed.append(name)
    return write(error)


def session_job(
    inputs: Mapping,
    outputs: Mapping,
    logs: Mapping,
    settings: Mapping,
    session_path: str,
    figures=None,
) -> int:
    """Rule session's work: JOB_STAGES of one session (`job_work`, `run_stages`).
    `outputs` also holds each stage's timing file as "timing_<stage>", `logs` each
    stage's log and the job's own ("session"). figures: the session's figure folder,
    emptied first: figures drawn from the results this job replaces would be stale
    (`make figures` draws them again; `stage.remove_stale` says why Snakemake cannot).
    The stages leave out the schema check of session.yaml bytes the workflow checked
    when it built its jobs (linecal.sessionmeta.SCHEMA_CHECKED_ENV)."""
    from linecal import sessionmeta
    from linecal.workflow import stage

    sessionmeta.trust_job_environment()

    removed = stage.remove_stale([figures]) if figures is not None else []
    notes = [f"removed the older figures of this session: {', '.join(p.name for p in removed)}"]
    jobs = job_work(inputs, outputs, settings, session_path)
    return run_stages(
        {name: work for name, (work, _) in jobs.items()},
        logs,
        {name: written for name, (_, written) in jobs.items()},
        {name: outputs[f"timing_{name}"] for name in jobs},
        session_log=logs["session"],
        notes=notes if removed else (),
    )


def run_session(paths: SessionPaths, cfg: dict, stages=STAGES) -> dict[str, float]:
    """Run `stages` (in STAGES order, figures included) of one session with the workflow
    config `cfg`, outside Snakemake; wall seconds per stage. A LinecalError stops it."""
    from linecal.plots import SESSION_FIGURES
    from linecal.plots.figure_files import write_session_figures

    p, r = paths.data_file, paths.result
    inputs = {key: p(name) for key, name in stage_table.DATA_FILES.items()}
    outputs = {key: r(name) for key, name in stage_table.result_files().items()}
    work = stage_work(inputs, outputs, cfg, paths.session_path)
    work["session_figures"] = lambda: write_session_figures(
        r("calibration.yaml"),
        r("edges.vnl"),
        r("observations.vnl.gz"),
        p("captures.png"),
        p("turntable.vnl"),
        {name: paths.figures / f"{name}.png" for name in SESSION_FIGURES},
        residuals=r("residuals.vnl.gz"),
        max_rows=FIGURE_ROWS,
    )
    seconds = {}
    for name in (s for s in STAGES if s in stages):
        t0 = time.perf_counter()
        work[name]()
        seconds[name] = time.perf_counter() - t0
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
