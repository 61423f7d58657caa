"""What Snakemake's freshness cannot see (linecal.workflow.freshness).

Proves, on results written by linecal.provenance's writers:
- results as written are intact; an edited value, a truncated file, a lost
  sidecar are each found, with a reason; failure records, logs, a writer's
  temporaries are not results;
- a file found intact is not read again until its size or mtime changes (the
  cache), and an edit is found however the cache says it was before;
- `expire` makes a result older than any input (the epoch);
- what a run wrote is entered in the cache when it ends, not read back.
"""

import os
from pathlib import Path

import pytest

from linecal import provenance
from linecal.workflow import freshness


@pytest.fixture
def results(tmp_path):
    """A results folder: one session's calibration.yaml (embedded provenance), a table
    with its sidecar, a failure record and a log."""
    data = tmp_path / "data" / "s01"
    data.mkdir(parents=True)
    (data / "session.yaml").write_text("format: 1\n")
    prov = provenance.record("calibration", {"session_yaml": data / "session.yaml"})
    res = tmp_path / "results"
    cal = res / "sessions" / "lab" / "s01" / "calibration.yaml"
    cal.parent.mkdir(parents=True)
    provenance.write_yaml_with_provenance(cal, {"fx_px": 1653.6, "u0_px": 801.0}, prov)
    table = res / "tables" / "table1.csv"
    table.parent.mkdir(parents=True)
    table.write_text("lens,fx_px\n6mm,1653.6\n")
    provenance.write_sidecar(table, provenance.record("tables", {"cal": cal}))
    for other in (res / "failed" / "lab" / "s01" / "fit_mrcal.yaml", res / "logs" / "x.log"):
        other.parent.mkdir(parents=True)
        other.write_text("stage: fit_mrcal\n")
    (cal.parent / ".calibration.yaml.tmp").write_text("half")
    return res, cal, table


def test_results_as_written_are_intact(results, tmp_path):
    res, _, _ = results
    assert freshness.altered_results(res, tmp_path / "cache.json") == {}


def test_an_edited_value_a_truncation_and_a_lost_sidecar_are_found(results, tmp_path):
    res, cal, table = results
    cal.write_text(cal.read_text().replace("1653.6", "1653.7"))
    table.with_name("table1.csv.provenance.yaml").unlink()
    found = freshness.altered_results(res, None)
    assert set(found) == {cal, table}
    assert "no longer matches" in found[cal]
    assert "no provenance" in found[table]
    cal.write_bytes(cal.read_bytes()[:20])
    assert "no provenance" in freshness.altered_results(res, None)[cal]


def test_the_cache_reads_an_intact_file_once(results, tmp_path, monkeypatch):
    res, cal, _ = results
    cache = tmp_path / "cache.json"
    assert freshness.altered_results(res, cache) == {}
    read = []
    inspect = provenance.inspect
    monkeypatch.setattr(provenance, "inspect", lambda p: read.append(p) or inspect(p))
    assert freshness.altered_results(res, cache) == {}
    assert read == []
    text = cal.read_text()
    cal.write_text(text.replace("801.0", "802.0"))  # same size, new mtime
    assert set(freshness.altered_results(res, cache)) == {cal}
    assert read == [cal]


def test_expire_makes_a_result_older_than_any_input(results):
    _, cal, _ = results
    freshness.expire([cal, Path("no/such/file")])
    assert cal.stat().st_mtime_ns == 0


def test_what_a_run_wrote_is_entered_unread(results, tmp_path, monkeypatch):
    res, cal, table = results
    cache = tmp_path / "cache.json"
    since = cal.stat().st_mtime_ns  # the run started before it wrote calibration.yaml
    os.utime(table, ns=(since - 10**9, since - 10**9))  # written by an earlier run
    assert freshness.mark_written(res, since, cache) == 1
    read = []
    inspect = provenance.inspect
    monkeypatch.setattr(provenance, "inspect", lambda p: read.append(p) or inspect(p))
    assert freshness.altered_results(res, cache) == {}
    assert read == [table]  # calibration.yaml was not read back
