"""Which sessions the tables after a partial run describe (linecal.workflow.partial).

On results written with the provenance writers: a session is current when its
calibration.yaml and the chain it was made from match the files and the
settings as they are now; a failed one (a failure record) is left to its
record; every other session is "not run", saying why (never run, not
selected, out of date: an input edited, other settings).
"""

import dataclasses
from pathlib import Path

import pytest

from linecal import fileio, provenance
from linecal.workflow import partial, stage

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
        provenance.write_yaml_with_provenance(res / "calibration.yaml", {"lens": "x"}, p)
    fileio.write_yaml_atomic("results/failed/lab/c/extract_edges.yaml", {"stage": "extract_edges"})
    return partial.PartialRun(
        results_dir="results",
        data_dir="data",
        sessions=SESSIONS,
        settings={"extract_edges": {"edges": {}}},
        not_selected=["lab/e"],
    )


def test_current_sessions(run):
    Path("data/lab/b/session.yaml").write_text("edited\n")
    done, why = partial.current_sessions(run)
    assert done == ["lab/a", "lab/d"]
    assert set(why) == {"lab/b", "lab/e"}  # lab/c has its failure record
    assert why["lab/b"].startswith("not rerun: its calibration.yaml is out of date (made from")
    assert why["lab/e"] == "not selected by config sessions"
    failures = stage.read_failures(run.failed_dir, run.sessions, done, why)
    assert [(f["session_path"], f["stage"]) for f in failures] == [
        ("lab/c", "extract_edges"),
        ("lab/b", "not run"),
        ("lab/e", "not run"),
    ]


def test_other_settings_are_not_current(run):
    other = dataclasses.replace(run, settings={"extract_edges": {"edges": {"noise_factor": 7.0}}})
    done, why = partial.current_sessions(other)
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
    Path("results/failed/lab/c/extract_edges.yaml").unlink()  # its failure record gone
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
