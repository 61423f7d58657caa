"""What the workflow does across sessions that Snakemake's freshness cannot.

    run = PartialRun(results_dir="results", sessions=SESSIONS, ...)
    write_selected(run, "results/logs/tables_of_selected.done")  # after config `sessions:`
    failure_summary("results", "data", len(SESSIONS))   # the lines of a run's failures
    drop_not_current("results", across_files, settings)  # after a run that stopped

A session that fails on bad input writes its failure as its results
(linecal.workflow.failure), so a full run always builds the tables through
the rules, failed_sessions.csv from those results. Three things remain that
Snakemake's own freshness cannot do:
- a run of selected sessions (config `sessions:`) must not recompute the
  other sessions, yet its tables describe every session under the data root:
  rule tables_of_selected (a job, resumed when killed) builds them with the
  rules' functions from the sessions whose calibration.yaml is current (its
  provenance chain matches the data and the settings as they are now:
  linecal.audit.CurrentCheck), lists the failure results among them in
  failed_sessions and every other session as "not run", saying why
  (`write_selected`);
- its hand-over files are those of the selected sessions, but a lens label's
  drift needs every session of the label: rule drift_of_selected draws it from
  the selected sessions and the label's others whose calibration.yaml is current
  (`drift_sessions`, `write_selected_drift`);
- a run that stopped on an error (a bug, a full disk: the failed job's outputs
  removed by Snakemake) leaves the tables and figures across sessions of an
  earlier run, which may hold a result the run removed: the onerror hook
  removes those no longer current (`drop_not_current`);
- a run that completed with a failed session says so and exits non-zero
  (the onsuccess hook, `failure_summary`).
"""

from __future__ import annotations

import contextlib
import csv
import hashlib
import logging
from collections.abc import Mapping, Sequence
from dataclasses import dataclass, field
from pathlib import Path

from linecal import audit, fileio, provenance, tables
from linecal.errors import LinecalError
from linecal.workflow import failure, stage

LOG = logging.getLogger(__name__)

NOT_RUN = "not run"  # failed_sessions' stage of a session without a current result


@dataclass(frozen=True)
class PartialRun:
    """What a run of selected sessions knows: folders, sessions, the tables' choices."""

    results_dir: str
    data_dir: str
    sessions: Sequence[str]  # every session under the data root
    truths: Mapping[str, str] = field(default_factory=dict)  # session: truth.yaml
    iteration_session: str | None = None
    builtin: str | None = None  # the simulator's folder (Tables 2-3 prefer it)
    settings: Mapping[str, Mapping] = field(default_factory=dict)  # stage: its config block
    not_selected: Sequence[str] = ()  # sessions left out by config `sessions:`
    figures: Mapping[str, str] = field(default_factory=dict)  # aggregate figure: path

    def calibration(self, session: str) -> Path:
        return Path(self.results_dir) / "sessions" / session / "calibration.yaml"


def current_sessions(run: PartialRun) -> tuple[list[str], list[dict]]:
    """(sessions with a current calibration.yaml that is a result, failed_sessions rows:
    the current failure results, then every other session as "not run" and why)."""
    check = audit.CurrentCheck(run.results_dir, settings=run.settings)
    skipped = set(run.not_selected)
    done, failed, why = [], [], {}
    for s in run.sessions:
        path = run.calibration(s)
        if not path.exists():
            why[s] = "not selected by config sessions" if s in skipped else "never run"
            continue
        reason = check.why(path)
        if reason:
            why[s] = f"not rerun: its calibration.yaml is out of date ({reason})"
            if s in skipped:
                why[s] += "; not selected by config sessions"
            continue
        found = failure.read(path)
        if found is None:
            done.append(s)
        else:
            failed.append({"session_path": s, **found.fields()})
    failed += [
        {"session_path": s, "stage": NOT_RUN, "file": None, "problem": w, "fix": None}
        for s, w in sorted(why.items())
    ]
    return done, failed


def write_selected(run: PartialRun, done) -> None:
    """Rule tables_of_selected's work: the tables, crosscheck and aggregate figures of
    the current sessions, its summary printed, then its record `done` (the summary;
    last: a job killed before it is run again); a LinecalError when they cannot be
    written. A table or figure that cannot describe them (accuracy_vs_truth without a
    synthetic session, the figures without any session) is removed, not left over."""
    try:
        summary = _write_selected(run)
    except OSError as e:
        if e.errno not in stage.DISK_FULL:
            raise
        raise stage.disk_full_error(e) from None
    print(summary, flush=True)  # on the console
    fileio.write_bytes_atomic(done, (summary + "\n").encode())


def drift_sessions(run: PartialRun, sessions: Sequence[str]) -> list[str]:
    """Of one lens label's sessions (`sessions`, in order), those a run of selected
    sessions draws its drift from: the selected ones (this run's results) and the others
    whose calibration.yaml is current (as `current_sessions`: its provenance chain
    matches the data and settings as they are now). A failure result among them the
    drift leaves out itself."""
    check = audit.CurrentCheck(run.results_dir, settings=run.settings)
    skipped = set(run.not_selected)
    out = []
    for s in sessions:
        path = run.calibration(s)
        if s not in skipped or (path.exists() and not check.why(path)):
            out.append(s)
    return out


def write_selected_drift(run: PartialRun, sessions: Sequence[str], outputs: Mapping) -> None:
    """Rule drift_of_selected's work: the drift files `outputs` of one lens label
    (`linecal.tools.verify.write_lens_drift`) from its `drift_sessions`, their provenance
    naming those sessions' files."""
    from linecal.tools.handover import FIT_COVARIANCE
    from linecal.tools.verify import write_lens_drift
    from linecal.workflow.stages import DATA_FILES

    kept = drift_sessions(run, sessions)
    cals = [str(run.calibration(s)) for s in kept]
    yamls = [str(Path(run.data_dir, s, DATA_FILES["session_yaml"])) for s in kept]
    covs = [run.calibration(s).parent / FIT_COVARIANCE for s in kept]
    inputs = {
        "calibrations": cals,
        "intrinsics_covariances": [str(c) for c in covs if c.is_file()],
        "session_yamls": yamls,
    }
    write_lens_drift(cals, yamls, dict(outputs), inputs)


def sessions_state(results_dir, data_dir, sessions: Sequence[str]) -> str:
    """A digest of the size and modification time of every file of `sessions` (their
    data and results): it changes when one of them does."""
    h = hashlib.sha256()
    for s in sorted(sessions):
        for top in (Path(data_dir), Path(results_dir) / "sessions"):
            folder = top / s
            for p in sorted(folder.rglob("*")) if folder.is_dir() else []:
                with contextlib.suppress(OSError):
                    st = p.stat()
                    h.update(f"{p}\0{st.st_size}\0{st.st_mtime_ns}\n".encode())
    return h.hexdigest()


def _write_selected(run: PartialRun) -> str:
    done, failures = current_sessions(run)
    out = Path(run.results_dir) / "tables"
    cals = [str(run.calibration(s)) for s in done]
    truths = {s: run.truths[s] for s in done if s in run.truths}
    iteration = run.iteration_session if run.iteration_session in done else None
    tables.write_workflow_tables(out, cals, iteration, truths, failures, run.builtin, run.data_dir)
    tables.write_crosscheck(cals, out)
    if not truths:
        _remove(out / f"accuracy_vs_truth.{ext}" for ext in ("csv", "md"))
    if cals and run.figures:
        from linecal.plots.figure_files import write_aggregate_figures  # matplotlib: when drawn

        write_aggregate_figures(cals, dict(run.figures))
    else:
        _remove(map(Path, run.figures.values()))
    return describe(len(done), len(run.sessions), run.data_dir, len(failures), out)


def describe(done: int, sessions: int, data_dir, others: int, tables_dir) -> str:
    """The one summary line of the tables across sessions."""
    return (
        f"linecal: tables and figures describe the {done} of {sessions} sessions "
        f"under {data_dir} with a current result; the {others} others are listed in "
        f"{Path(tables_dir) / 'failed_sessions.csv'}"
    )


def failure_summary(results_dir, data_dir, sessions: int) -> list[str] | None:
    """After a run: one line per failed session of failed_sessions.csv (its session,
    stage, file, problem, fix, as linecal's console prints a failed job) and the summary
    line last; None when no session failed (sessions only "not run" are not failures)."""
    path = Path(results_dir) / "tables" / "failed_sessions.csv"
    try:
        with open(path, newline="", encoding="utf-8") as f:
            rows = list(csv.DictReader(f))
    except OSError:
        return None
    failed = [r for r in rows if r.get("stage") != NOT_RUN]
    if not failed:
        return None
    lines = []
    for r in failed:
        where = f"{r['file']}: " if r.get("file") else ""
        fix = f". Fix: {r['fix']}" if r.get("fix") else ""
        lines.append(f"{r['stage']} {r['session_path']}: error: {where}{r['problem']}{fix}")
    return [*lines, describe(sessions - len(rows), sessions, data_dir, len(rows), path.parent)]


def drop_not_current(results_dir, paths: Sequence, settings: Mapping) -> list[str]:
    """Remove each of `paths` (and its sidecar) that exists and is not current
    (audit.CurrentCheck: made from a result that is gone, changed or out of date); a
    line per file removed."""
    check = audit.CurrentCheck(results_dir, settings=settings)
    lines = []
    for p in map(Path, paths):
        if not p.exists():
            continue
        try:
            reason = check.why(p)
        except (OSError, LinecalError) as e:
            reason = str(e)
        if reason:
            _remove([p])
            lines.append(f"linecal: removed {p}: not current after this run ({reason})")
    return lines


def _remove(paths) -> None:
    for p in paths:
        for f in (p, provenance.sidecar_path(p)):
            f.unlink(missing_ok=True)
