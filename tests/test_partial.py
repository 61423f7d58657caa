"""Which sessions the tables after a run of selected sessions describe
(linecal.workflow.partial).

On results written with the provenance writers: a session is current when its
calibration.yaml and the chain it was made from match the files and the
settings as they are now; a current failure result is listed with its failure;
every other session is "not run", saying why (never run, not selected, out of
date: an input edited, other settings). After a run that stopped, the results
across sessions no longer current are removed; after one that completed, each
failed session is one line. A lens label's drift after a run of selected sessions
takes its selected sessions and its others that are current.
"""

import dataclasses
from pathlib import Path

import pytest

from linecal import fileio, provenance
from linecal.failresult import Failure
from linecal.workflow import failure, partial

SESSIONS = ["lab/a", "lab/b", "lab/c", "lab/d", "lab/e"]


@pytest.fixture
def run(tmp_path, monkeypatch):
    monkeypatch.chdir(tmp_path)
    for s in SESSIONS[:4]:
        data, res = Path("data") / s, Path("results/sessions") / s
        data.mkdir(parents=True)
        (data / "session.yaml").write_text(f"session: {s}\n")
        p = provenance.record(
            "extract_edges", {"session_yaml": data / "session.yaml"}, {"edges": {}}
        )
        fileio.write_text_atomic(
            res / "edges.vnl", provenance.vnlog_text_with_provenance("# u\n1\n", p)
        )
        p = provenance.record("calibration", {"edges": res / "edges.vnl"}, {"session_path": s})
        if s == "lab/c":  # failed: its calibration.yaml a failure result
            made = Failure("extract_edges", f"data/{s}/captures.png", "truncated", "copy it")
            failure.form(res / "calibration.yaml")(res / "calibration.yaml", made, p, s)
        else:
            provenance.write_yaml_with_provenance(res / "calibration.yaml", {"lens": "x"}, p)
    return partial.PartialRun(
        results_dir="results",
        data_dir="data",
        sessions=SESSIONS,
        settings={"extract_edges": {"edges": {}}},
        not_selected=["lab/e"],
    )


def test_current_sessions(run):
    Path("data/lab/b/session.yaml").write_text("edited\n")
    done, failures = partial.current_sessions(run)
    assert done == ["lab/a", "lab/d"]
    assert [(f["session_path"], f["stage"]) for f in failures] == [
        ("lab/c", "extract_edges"),
        ("lab/b", "not run"),
        ("lab/e", "not run"),
    ]
    why = {f["session_path"]: f["problem"] for f in failures}
    assert why["lab/c"] == "truncated" and failures[0]["fix"] == "copy it"
    assert why["lab/b"].startswith("not rerun: its calibration.yaml is out of date (made from")
    assert why["lab/e"] == "not selected by config sessions"


def test_other_settings_are_not_current(run):
    other = dataclasses.replace(run, settings={"extract_edges": {"edges": {"noise_factor": 7.0}}})
    done, failures = partial.current_sessions(other)
    why = {f["session_path"]: f["problem"] for f in failures}
    assert done == [] and "other extract_edges settings" in why["lab/a"]


def test_the_state_of_the_other_sessions_follows_their_files(run):
    others = ["lab/a", "lab/c"]
    before = partial.sessions_state("results", "data", others)
    assert partial.sessions_state("results", "data", others) == before
    Path("data/lab/b/session.yaml").write_text("edited\n")  # a selected session's file
    assert partial.sessions_state("results", "data", others) == before
    Path("data/lab/a/session.yaml").write_text("session: lab/a, edited\n")
    edited = partial.sessions_state("results", "data", others)
    assert edited != before
    Path("results/sessions/lab/c/calibration.yaml").unlink()  # its failure result gone
    assert partial.sessions_state("results", "data", others) != edited


def test_the_record_of_the_selected_tables_is_written_last(run, monkeypatch):
    """Rule tables_of_selected's work: a table that cannot be written is its error, and
    no record is left (the next run does it again); once written, the record."""
    from linecal import LinecalError, tables

    def refuse(*a, **k):
        raise LinecalError("results/tables/table1.csv", "cannot be written", "free it")

    written = []
    monkeypatch.setattr(tables, "write_workflow_tables", refuse)
    monkeypatch.setattr(tables, "write_crosscheck", lambda cals, out: written.append(cals) or [])
    done = Path("results/logs/tables_of_selected.done")
    with pytest.raises(LinecalError, match="cannot be written"):
        partial.write_selected(run, done)
    assert not done.exists()
    monkeypatch.setattr(tables, "write_workflow_tables", lambda *a, **k: [])
    partial.write_selected(run, done)
    assert "describe the 3 of 5 sessions" in done.read_text(), done.read_text()
    assert [len(cals) for cals in written] == [3]  # lab/a, b, d: current


def test_a_run_that_stopped_leaves_no_table_of_a_removed_result(run):
    """onerror: a table made from a calibration.yaml the run removed (a crashed job's
    output) goes; one made from current results stays."""
    tables_dir = Path("results/tables")
    tables_dir.mkdir(parents=True)
    for name, sessions in (("table1.csv", ["lab/a", "lab/d"]), ("table2.csv", ["lab/a"])):
        (tables_dir / name).write_text("lens\n")
        cals = [f"results/sessions/{s}/calibration.yaml" for s in sessions]
        provenance.write_sidecar(tables_dir / name, provenance.record("tables", {"c": cals}))
    Path("results/sessions/lab/d/calibration.yaml").unlink()
    paths = [tables_dir / "table1.csv", tables_dir / "table2.csv", tables_dir / "table3.csv"]
    lines = partial.drop_not_current("results", paths, run.settings)
    assert sorted(p.name for p in tables_dir.iterdir()) == [
        "table2.csv",
        "table2.csv.provenance.yaml",
    ]
    assert len(lines) == 1 and "table1.csv" in lines[0]


def test_a_failed_session_is_one_line_after_the_run(run):
    """onsuccess: failed_sessions.csv's failures (not the sessions only not run) as the
    console's error lines, then the summary."""
    from linecal import tables

    assert partial.failure_summary("results", "data", 5) is None  # no tables yet
    failures = partial.current_sessions(run)[1]
    tables.write_with_provenance(
        "results/tables", [tables.failed_table(failures)], provenance.record("tables", {})
    )
    lines = partial.failure_summary("results", "data", 5)
    assert lines[0] == (
        "extract_edges lab/c: error: data/lab/c/captures.png: truncated. Fix: copy it"
    )
    assert len(lines) == 2 and "describe the 3 of 5 sessions" in lines[1]  # lab/e: not run


def test_the_drift_of_a_selected_run_takes_the_labels_current_sessions(run):
    """A lens label's sessions for its drift after a run of selected sessions: the
    selected ones, and of the others those with a current calibration.yaml (not one out
    of date, not one never run)."""
    Path("data/lab/b/session.yaml").write_text("edited\n")
    selected_c = dataclasses.replace(run, not_selected=["lab/a", "lab/b", "lab/e"])
    label = ["lab/a", "lab/b", "lab/c", "lab/e"]
    assert partial.drift_sessions(selected_c, label) == ["lab/a", "lab/c"]
