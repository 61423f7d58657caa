"""The tables and figures across sessions after a run that did not build them all.

    run = PartialRun(results_dir="results", sessions=SESSIONS, ...)
    print(write_partial(run))    # tables, crosscheck and aggregate figures; one summary line

A run with a failed session (with or without --keep-going) cannot run the
rules across sessions (tables, crosscheck, aggregate figures: their inputs
are every session's calibration.yaml), and neither does a run of a subset
(config `sessions:`), which must not recompute the other sessions. Snakemake's
onerror hook and, after a run of selected sessions, rule tables_of_selected
(rules/tables.smk: a job, resumed when killed) then build them here, with the
functions the rules use, from the sessions whose calibration.yaml is current:
no failure record, and its provenance chain (calibration.yaml, paper.yaml,
mrcal.yaml, edges, observations) matches the data and the settings as they
are now (linecal.audit.CurrentCheck). Every other session under the data root
is listed in failed_sessions: its failure record, or "not run" and why. So the
tables always describe the sessions under the current data root, and never a
result that the current inputs did not produce.
"""

from __future__ import annotations

import contextlib
import hashlib
import logging
from collections.abc import Mapping, Sequence
from dataclasses import dataclass, field
from pathlib import Path

from linecal import audit, fileio, provenance, tables
from linecal.errors import LinecalError
from linecal.workflow import stage

LOG = logging.getLogger(__name__)


@dataclass(frozen=True)
class PartialRun:
    """What the hooks know of the run: folders, sessions, the tables' choices."""

    results_dir: str
    data_dir: str
    sessions: Sequence[str]  # every session under the data root
    truths: Mapping[str, str] = field(default_factory=dict)  # session: truth.yaml
    iteration_session: str | None = None
    builtin: str | None = None  # the simulator's folder (Tables 2-3 prefer it)
    settings: Mapping[str, Mapping] = field(default_factory=dict)  # stage: its config block
    not_selected: Sequence[str] = ()  # sessions left out by config `sessions:`
    figures: Mapping[str, str] = field(default_factory=dict)  # aggregate figure: path
    keep_going: bool = False  # the run went on past failed jobs (--keep-going)

    def calibration(self, session: str) -> Path:
        return Path(self.results_dir) / "sessions" / session / "calibration.yaml"

    @property
    def failed_dir(self) -> Path:
        return Path(self.results_dir) / "failed"


def current_sessions(run: PartialRun) -> tuple[list[str], dict[str, str]]:
    """(sessions with a current calibration.yaml, {other session: why it is not})."""
    check = audit.CurrentCheck(run.results_dir, settings=run.settings)
    failed = {f["session_path"] for f in stage.read_failures(run.failed_dir, run.sessions)}
    skipped = set(run.not_selected)
    done, why = [], {}
    for s in run.sessions:
        path = run.calibration(s)
        if s in failed:
            continue  # listed with its failure record
        if not path.exists():
            not_run = stage.NOT_FINISHED if run.keep_going else stage.NOT_RUN
            why[s] = "not selected by config sessions" if s in skipped else not_run
            continue
        reason = check.why(path)
        if reason:
            why[s] = f"not rerun: its calibration.yaml is out of date ({reason})"
            if s in skipped:
                why[s] += "; not selected by config sessions"
            continue
        done.append(s)
    return done, why


def write_partial(run: PartialRun) -> str:
    """The tables, crosscheck and aggregate figures from the current sessions; a summary.

    A table or figure that cannot describe them (accuracy_vs_truth without a
    synthetic session, the figures without any session) is removed, not left over.
    """
    try:
        return _write_partial(run)
    except OSError as e:
        if e.errno not in stage.DISK_FULL:
            raise
        return f"linecal: the tables and figures across sessions: {stage.disk_full_error(e)}"


def write_selected(run: PartialRun, done) -> None:
    """`write_partial`'s files as rule tables_of_selected's work, its summary printed, then
    its record `done` (the summary; last: a job killed before it is run again); a
    LinecalError when they cannot be written."""
    try:
        summary = _write_partial(run, strict=True)
    except OSError as e:
        if e.errno not in stage.DISK_FULL:
            raise
        raise stage.disk_full_error(e) from None
    print(summary, flush=True)  # on the console, as the onerror hook prints it
    fileio.write_bytes_atomic(done, (summary + "\n").encode())


def sessions_state(results_dir, data_dir, sessions: Sequence[str]) -> str:
    """A digest of the size and modification time of every file of `sessions` (their
    data, results and failure records): it changes when one of them does."""
    h = hashlib.sha256()
    for s in sorted(sessions):
        for top in (Path(data_dir), *(Path(results_dir) / d for d in ("sessions", "failed"))):
            folder = top / s
            for p in sorted(folder.rglob("*")) if folder.is_dir() else []:
                with contextlib.suppress(OSError):
                    st = p.stat()
                    h.update(f"{p}\0{st.st_size}\0{st.st_mtime_ns}\n".encode())
    return h.hexdigest()


def _write_partial(run: PartialRun, strict: bool = False) -> str:
    done, why = current_sessions(run)
    failures = stage.read_failures(run.failed_dir, run.sessions, done, why)
    out = Path(run.results_dir) / "tables"
    cals = [str(run.calibration(s)) for s in done]
    truths = {s: run.truths[s] for s in done if s in run.truths}
    iteration = run.iteration_session if run.iteration_session in done else None
    try:
        written = tables.write_workflow_tables(
            out, cals, iteration, truths, failures, run.builtin, run.data_dir
        )
        written += tables.write_crosscheck(cals, out)
        if not truths:
            _remove(out / f"accuracy_vs_truth.{ext}" for ext in ("csv", "md"))
        if cals and run.figures:
            from linecal.plots.figure_files import write_aggregate_figures

            write_aggregate_figures(cals, dict(run.figures))
        else:
            _remove(map(Path, run.figures.values()))
    except LinecalError as e:
        if strict:
            raise
        return f"linecal: tables from the {len(done)} current sessions: {e}"
    return (
        f"linecal: tables and figures describe the {len(done)} of {len(run.sessions)} sessions "
        f"under {run.data_dir} with a current result; the {len(failures)} others are listed in "
        f"{out / 'failed_sessions.csv'}"
    )


def _remove(paths) -> None:
    for p in paths:
        for f in (p, provenance.sidecar_path(p)):
            f.unlink(missing_ok=True)
