"""The audit (linecal.audit, the linecal-audit tool): one verdict per result (ok, stale,
orphaned, altered, unknown), its propagation downstream, the report, the exit status."""

import csv
import os
import subprocess
import sys
from pathlib import Path

import pytest

from linecal import audit, provenance, vnlog
from linecal.cli import audit as audit_cli
from linecal.workflow import stage

TOOL = Path(sys.executable).parent / "linecal-audit"  # the console script `make venv` installs
S = "sessions/lensA/s01"


@pytest.fixture
def tree(tmp_path, monkeypatch):
    """A workflow folder: data/, results/ made with the provenance writers, run from its root."""
    monkeypatch.chdir(tmp_path)
    d = Path("data/lensA/s01")
    d.mkdir(parents=True)
    (d / "session.yaml").write_text("format: 1\nlens: lensA\n")
    (d / "captures.png").write_bytes(b"\x89PNG fake " * 100)
    (d / "turntable.vnl").write_text("# row stripe pan_deg reference\n0 1 0.0 1\n")
    (tmp_path / "data/lensA/s02").mkdir()
    (tmp_path / "data/lensA/s02/session.yaml").write_text("format: 1\n")  # never processed
    r = Path("results") / S
    r.mkdir(parents=True)
    raw = {"session_yaml": d / "session.yaml", "captures": d / "captures.png"}
    raw["turntable"] = d / "turntable.vnl"
    p = provenance.record("extract_edges", {k: str(v) for k, v in raw.items()}, {"edges": {}})
    text = vnlog.format_table({"edge": [0, 1], "u_px": [1.5, 2.5]})
    (r / "edges.vnl").write_text(provenance.vnlog_text_with_provenance(text, p))
    obs = r / "observations.vnl.gz"
    obs.write_bytes(vnlog.encode(provenance.vnlog_text_with_provenance(text, p), obs))
    p = provenance.record(
        "calibration", {"session_yaml": raw["session_yaml"], "edges": r / "edges.vnl"}
    )
    provenance.write_yaml_with_provenance(r / "calibration.yaml", {"fx_px": 1653.6}, p)
    t = Path("results/tables")
    t.mkdir()
    (t / "table1.csv").write_text("lens,session,fx_px\nlensA,s01,1653.6\n")
    p = provenance.record("tables", {"calibrations": [r / "calibration.yaml"]})
    provenance.write_sidecar(t / "table1.csv", p, extra={"rows": {"lensA/s01": ["lensA/s01"]}})
    Path("results/logs").mkdir()
    Path("results/logs/tables.log").write_text("log\n")
    (t / ".table1.csv.abc.tmp").write_text("partial")
    return tmp_path


def run(results, report, table, **kw) -> int:
    """The audit's exit status: 0 when every result is ok, else 1."""
    return 0 if audit.all_ok(audit.write_audit(results, report, table, **kw)) else 1


def run_audit(tree, results="results", **kw):
    rc = run(results, tree / "out/audit.md", tree / "out/audit.csv", **kw)
    rows = list(csv.DictReader((tree / "out/audit.csv").open()))
    return rc, {r["path"]: r for r in rows}, (tree / "out/audit.md").read_text()


def verdicts(rows):
    return {k: r["verdict"] for k, r in rows.items()}


def test_all_ok(tree):
    rc, rows, report = run_audit(tree, data_dir="data")
    assert rc == 0
    assert verdicts(rows) == {
        f"{S}/calibration.yaml": "ok",
        f"{S}/edges.vnl": "ok",
        f"{S}/observations.vnl.gz": "ok",
        "tables/table1.csv": "ok",
    }  # not logs/, the sidecar, nor the temporary file
    assert "4 result files: 4 ok." in report
    assert "Every result matches" in report
    assert "- `lensA/s02`" in report and "`lensA/s01`" not in report  # s02 fed nothing
    assert "## Code and software of record" in report


def test_edited_input_is_stale_and_propagates(tree):
    (tree / "data/lensA/s01/turntable.vnl").write_text(
        "# row stripe pan_deg reference\n0 1 0.1 1\n"
    )
    rc, rows, report = run_audit(tree)
    assert rc == 1
    assert verdicts(rows) == {
        f"{S}/calibration.yaml": "stale",
        f"{S}/edges.vnl": "stale",
        f"{S}/observations.vnl.gz": "stale",
        "tables/table1.csv": "stale",
    }
    reason = rows[f"{S}/edges.vnl"]["reason"]
    assert "input turntable (data/lensA/s01/turntable.vnl) changed: recorded" in reason
    assert f"made from {S}/edges.vnl, which is stale" in rows[f"{S}/calibration.yaml"]["reason"]
    assert "4 result files: 4 stale." in report
    assert "| `sessions/lensA/s01/edges.vnl` | stale | input turntable" in report


def test_edited_result_is_altered(tree):
    cal = tree / "results" / S / "calibration.yaml"
    cal.write_text(cal.read_text().replace("1653.6", "1700.0"))
    rc, rows, _ = run_audit(tree)
    assert rc == 1
    assert rows[f"{S}/calibration.yaml"]["verdict"] == "altered"
    assert "edited after it was written" in rows[f"{S}/calibration.yaml"]["reason"]
    # the table was made from the calibration as it was: stale, naming that input
    assert rows["tables/table1.csv"]["verdict"] == "stale"
    assert "calibrations[0]" in rows["tables/table1.csv"]["reason"]
    assert rows[f"{S}/edges.vnl"]["verdict"] == "ok"


def test_edited_gzip_and_csv_are_altered(tree):
    obs = tree / "results" / S / "observations.vnl.gz"
    obs.write_bytes(obs.read_bytes()[:-20])
    (tree / "results/tables/table1.csv").write_text("lens,session,fx_px\nlensA,s01,1.0\n")
    _, rows, _ = run_audit(tree)
    assert rows[f"{S}/observations.vnl.gz"]["verdict"] == "altered"
    assert rows["tables/table1.csv"]["verdict"] == "altered"
    assert "sidecar table1.csv.provenance.yaml" in rows["tables/table1.csv"]["reason"]


def test_deleted_input_is_orphaned(tree):
    (tree / "data/lensA/s01/captures.png").unlink()
    rc, rows, _ = run_audit(tree)
    assert rc == 1
    assert rows[f"{S}/edges.vnl"]["verdict"] == "orphaned"
    assert (
        "input captures (data/lensA/s01/captures.png) no longer exists"
        in (rows[f"{S}/edges.vnl"]["reason"])
    )
    assert rows["tables/table1.csv"]["verdict"] == "orphaned"  # passed on downstream


def test_precedence_altered_over_orphaned_over_stale(tree):
    d = tree / "data/lensA/s01"
    (d / "captures.png").unlink()
    (d / "turntable.vnl").write_text("changed\n")
    _, rows, _ = run_audit(tree)
    assert rows[f"{S}/edges.vnl"]["verdict"] == "orphaned"
    assert "changed" in rows[f"{S}/edges.vnl"]["reason"]  # every reason is listed
    edges = tree / "results" / S / "edges.vnl"
    edges.write_text(edges.read_text().replace("2.5", "2.6"))
    _, rows, _ = run_audit(tree)
    assert rows[f"{S}/edges.vnl"]["verdict"] == "altered"
    assert rows[f"{S}/edges.vnl"]["reason"].startswith("edited after it was written")


def test_file_without_provenance_is_unknown(tree):
    (tree / "results/tables/table1.md").write_text("| lens |\n")
    (tree / "results" / S / "camera.cameramodel").write_text("{}\n")
    rc, rows, report = run_audit(tree)
    assert rc == 1
    assert rows["tables/table1.md"]["verdict"] == "unknown"
    assert rows[f"{S}/camera.cameramodel"]["verdict"] == "unknown"
    assert "no provenance" in rows["tables/table1.md"]["reason"]
    assert "6 result files: 4 ok, 2 unknown." in report


def test_absolute_inputs_and_root(tree, tmp_path):
    target = tree / "results/tables/table1.csv"
    p = provenance.record("tables", {"cal": (tree / "results" / S / "calibration.yaml").resolve()})
    provenance.write_sidecar(target, p)
    elsewhere = tmp_path / "elsewhere"
    elsewhere.mkdir()
    os.chdir(elsewhere)
    rc = run(tree / "results", "a.md", "a.csv", root=tree)
    assert rc == 0
    rc = run(tree / "results", "a.md", "a.csv")  # relative inputs now resolve wrongly
    assert rc == 1 and ",orphaned," in Path("a.csv").read_text()


def test_outputs_inside_results_are_not_audited_and_results_untouched(tree):
    before = {p: p.read_bytes() for p in (tree / "results").rglob("*") if p.is_file()}
    rc = run("results", "results/audit.md", "results/audit.csv")
    assert rc == 0
    assert "audit.md" not in (tree / "results/audit.csv").read_text()
    after = {p: p.read_bytes() for p in (tree / "results").rglob("*") if p.is_file()}
    assert {p: b for p, b in after.items() if p.name not in ("audit.md", "audit.csv")} == before
    assert run("results", "results/audit.md", "results/audit.csv") == 0


def test_report_is_deterministic(tree):
    (tree / "data/lensA/s01/session.yaml").write_text("changed\n")
    first = run_audit(tree)
    md, table = (tree / "out/audit.md").read_bytes(), (tree / "out/audit.csv").read_bytes()
    assert run_audit(tree) == first
    assert (tree / "out/audit.md").read_bytes() == md
    assert (tree / "out/audit.csv").read_bytes() == table


def test_main_exit_codes(tree, capsys, linecal_log):
    args = ["--report", "o.md", "--table", "o.csv"]
    assert audit_cli.main(["results", *args, "--data-dir", "data"]) == 0
    assert audit_cli.main(["nowhere", *args]) == 2
    assert audit_cli.main(["results", "--report", "o.md"]) == 2
    assert audit_cli.main(["results", *args, "--data-dir", "nodata"]) == 2
    (tree / "results/extra.txt").write_text("x")
    assert audit_cli.main(["results", *args]) == 1
    capsys.readouterr()


def test_command_line(tree):
    """The README's command, through the installed console script."""
    cmd = [str(TOOL), "results", "--report", "o.md", "--table", "o.csv", "--data-dir", "data"]
    p = subprocess.run(cmd, capture_output=True, text=True, check=False)
    assert p.returncode == 0, p.stderr
    assert "linecal-audit: 4 results: 4 ok" in p.stderr
    assert "| ok | 4 |" in Path("o.md").read_text()


def test_verdict_is_the_exit_status_of_rule_audit(tree, linecal_log):
    (tree / "results/extra.txt").write_text("x")
    out = {"report": "results/audit/audit.md", "table": "results/audit/audit.csv"}
    assert run("results", out["report"], out["table"]) == 1  # what rule audit_report writes
    stage.start("audit", "v.log")
    assert audit.verdict(out["table"]) == 1  # ... and rule audit's exit status
    assert "unknown: extra.txt" in Path("v.log").read_text()
    (tree / "results/extra.txt").unlink()
    assert run("results", out["report"], out["table"]) == 0
    assert audit.verdict(out["table"]) == 0


def test_state_digest(tree):
    d0 = audit.state_digest("results", "data", exclude=["results/audit.md"])
    assert d0 == audit.state_digest("results", "data", exclude=["results/audit.md"])
    Path("results/logs/new.log").write_text("x")
    Path("results/audit.md").write_text("x")
    Path("results/.x.yaml.123.tmp").write_text("x")
    assert audit.state_digest("results", "data", exclude=["results/audit.md"]) == d0
    f = tree / "data/lensA/s01/session.yaml"
    st = f.stat()
    os.utime(f, ns=(st.st_atime_ns, st.st_mtime_ns + 1000))
    d1 = audit.state_digest("results", "data", exclude=["results/audit.md"])
    assert d1 != d0
    Path("results/tables/table1.csv.provenance.yaml").unlink()
    assert audit.state_digest("results", "data", exclude=["results/audit.md"]) != d1
    assert audit.state_digest("results") != audit.state_digest("results", "data")


def test_empty_results(tmp_path):
    (tmp_path / "r").mkdir()
    assert run(tmp_path / "r", tmp_path / "a.md", tmp_path / "a.csv") == 0
    assert "No result files found." in (tmp_path / "a.md").read_text()


def test_current_check_follows_the_chain_and_the_settings(tree):
    """A result is current when it, and every result it was made from, matches its inputs
    and (for the stages named) the settings it was made with."""
    cal = Path("results") / S / "calibration.yaml"
    assert audit.CurrentCheck("results").why(cal) == ""
    check = audit.CurrentCheck("results", settings={"extract_edges": {"edges": {}}})
    assert check.why(cal) == ""
    check = audit.CurrentCheck("results", settings={"extract_edges": {"edges": {"x": 1}}})
    assert "made from edges.vnl" in check.why(cal) and "other extract_edges settings" in check.why(
        cal
    )
    Path("data/lensA/s01/turntable.vnl").write_text("# row stripe pan_deg reference\n0 1 0.1 1\n")
    why = audit.CurrentCheck("results").why(cal)
    assert why.startswith("made from edges.vnl, which is not current (edges.vnl is stale")
    assert audit.CurrentCheck("results").why("results/none.yaml").endswith("does not exist")
