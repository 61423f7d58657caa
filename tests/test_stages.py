"""The per-session stages, declared once (linecal.workflow.stages.STAGES).

Proves:
- the table's files are the documented ones (README.md names every result), each
  read only after the stage that writes it;
- a failure of a stage leaves what the code map promises: nothing after the edges
  fail, the sibling method's result when one method fails, both methods' when the
  calibration fails;
- the rule files spell no per-session result file (each comes from the table), and
  the stage rules are one loop over the table;
- a new stage with a new output is one entry: the chain runs it in its place, logs
  and times it, and a failure of the stage it reads removes its output.
"""

import re
from dataclasses import replace
from pathlib import Path

import pytest

from linecal.errors import LinecalError
from linecal.workflow import chain, stages

ROOT = Path(__file__).resolve().parents[1]


@pytest.fixture(autouse=True)
def _restore_log(linecal_log):
    """run_stages routes linecal's logger: restored after each test (conftest)."""
    yield


def test_the_table_holds_the_contracts_files_in_a_runnable_order():
    documented = (ROOT / "README.md").read_text()
    written = set()
    for st in stages.STAGES:
        for key in st.inputs:
            assert key in stages.DATA_FILES or key in written, (st.name, key)
        assert not set(st.outputs) & written, f"{st.name} writes a key twice"
        written |= set(st.outputs)
        for name in st.outputs.values():
            assert name in documented, name
    assert set(stages.FIGURE_INPUTS) <= written


def test_what_a_failure_of_each_stage_leaves():
    kept = {st.name: set(stages.kept_on_failure(st.name)) for st in stages.STAGES}
    assert kept["extract_edges"] == set()
    fit = {"mrcal", "residuals", "intrinsics_covariance"}
    assert kept["solve_paper"] == {"edges", "observations", *fit}
    assert kept["fit_mrcal"] == {"edges", "observations", "paper"}
    assert kept["calibration"] == {"edges", "observations", "paper", *fit}
    # the certificate is read by nothing: its failure removes no other result
    assert not stages.removes_on_failure("certificate")
    assert all(stages.removes_on_failure(s) for s in ("extract_edges", "fit_mrcal"))


def test_the_rules_spell_no_session_result_file():
    names = "|".join(re.escape(n) for n in stages.result_files().values())
    spelled = re.compile(rf"sessions/\{{[^}}]*\}}/({names})")
    for smk in sorted((ROOT / "rules").glob("*.smk")):
        assert not spelled.findall(smk.read_text()), smk.name
    text = (ROOT / "rules" / "stages.smk").read_text()
    assert "for STAGE in STAGES:" in text


def _summary(f, s, session_path):
    text = Path(f["calibration"]).read_text()
    Path(f["summary"]).write_text(f"{session_path}: {len(text)} bytes\n")


def _calibrate(f, s, session_path):
    Path(f["calibration"]).write_text("fx_px: 1653.6\n")


def test_a_new_stage_is_one_entry(tmp_path):
    """A `summary` stage reading the calibration: one Stage appended to the table."""
    calibrate = replace(
        stages.by_name()["calibration"],
        inputs=("session_yaml",),
        work=_calibrate,
    )
    summary = stages.Stage("summary", ("calibration",), {"summary": "summary.txt"}, (), _summary)
    table = (calibrate, summary)
    assert stages.result_files(table)["summary"] == "summary.txt"
    assert "summary" not in stages.kept_on_failure("calibration", table)
    assert stages.depends_on("calibration", table) == {"summary"}

    results = tmp_path / "results"
    results.mkdir()
    inputs, outputs = {}, {}
    for st in table:
        i, o = stages.stage_files(st, tmp_path / "data", results, stages=table)
        inputs.update({k: v for k, v in i.items() if k in stages.DATA_FILES})
        outputs.update(o)
    assert outputs["summary"] == f"{results}/summary.txt"
    work = chain.stage_work(inputs, outputs, {}, "lab/s01", stages=table)
    logs = {name: tmp_path / "logs" / f"{name}.log" for name in work}
    timings = {name: tmp_path / "timing" / f"{name}.tsv" for name in work}
    assert chain.run_stages(work, logs, timings=timings) == 0
    assert (results / "summary.txt").read_text() == "lab/s01: 14 bytes\n"
    assert timings["summary"].read_text().startswith("\t".join(chain.TIMING_COLUMNS))


def test_a_failed_stage_removes_the_new_output(tmp_path):
    results = tmp_path / "results"
    results.mkdir()
    (results / "summary.txt").write_text("from an older calibration\n")
    (results / "edges.vnl").write_text("# edges\n")

    def fail(f, s, p):
        raise LinecalError(f["session_yaml"], "no converged method", "check the session")

    table = (
        *stages.STAGES[:3],
        replace(stages.by_name()["calibration"], work=fail),
        stages.Stage("summary", ("calibration",), {"summary": "summary.txt"}, (), _summary),
    )
    names = stages.result_files(table)
    stale = {
        "folders": [results],
        "keep": [results / names[k] for k in stages.kept_on_failure("calibration", table)],
    }
    inputs = {"session_yaml": tmp_path / "session.yaml"}
    work = chain.stage_work(inputs, {}, {}, "lab/s01", stages=table[3:4])
    logs = {"calibration": tmp_path / "calibration.log"}
    assert chain.run_stages(work, logs, stale={"calibration": stale}) == 1
    assert sorted(p.name for p in results.iterdir()) == ["edges.vnl"]
