"""The per-session stages, declared once (linecal.workflow.stages.STAGES).

Proves:
- the table's files are the documented ones (README.md names every result), each
  read only after the stage that writes it;
- every output of the table has a failure form that its reader refuses, naming
  the failure (linecal.workflow.failure.FORMS), and that reads back as that failure;
- the rule files spell no per-session result file (each comes from the table), and
  the stage rules are one loop over the table;
- a new stage with a new output is one entry: the chain runs it in its place, logs
  and times it, and a failure of the stage it reads is written as its output.
"""

import re
from dataclasses import replace
from pathlib import Path

import pytest

from linecal.errors import LinecalError
from linecal.workflow import chain, stage, stages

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


def test_every_output_has_a_failure_form_its_reader_refuses(tmp_path):
    import mrcal

    from linecal import provenance, safeyaml, vnlog
    from linecal.failresult import Failure
    from linecal.workflow import failure

    made = Failure("extract_edges", "data/lab/s01/captures.png", "width is 1436 px", "re-export")
    session_yaml = tmp_path / "session.yaml"
    session_yaml.write_text("session: s01\n")
    prov = provenance.record("x", {"session_yaml": session_yaml})
    readers = {
        ".yaml": safeyaml.read_result_yaml,
        ".vnl": vnlog.read,
        ".vnl.gz": lambda p: vnlog.read_numeric(p, ["u_px"]),
    }
    for name in stages.result_files().values():
        path = tmp_path / name
        failure.form(path)(path, made, prov, "lab/s01")
        assert failure.read(path) == made, name
        assert provenance.inspect(path).ok, name  # a result with its provenance
        ends = [e for e in readers if name.endswith(e)]
        if ends:
            with pytest.raises(LinecalError, match="holds no result: extract_edges failed: "):
                readers[max(ends, key=len)](path)
    with pytest.raises(Exception, match="Couldn't parse"):
        mrcal.cameramodel(str(tmp_path / "camera.cameramodel"))  # no model to load
    page = (tmp_path / "certificate.html").read_text()
    assert "No calibration." in page and "width is 1436 px" in page and "re-export" in page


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
    assert timings["summary"].read_text().startswith("\t".join(stage.TIMING_COLUMNS))


def test_a_failed_stage_is_written_as_the_new_output(tmp_path):
    from linecal.workflow import failure

    results = tmp_path / "results"
    results.mkdir()
    (results / "summary.txt").write_text("from an older calibration\n")
    (tmp_path / "session.yaml").write_text("session: s01\n")

    def fail(f, s, p):
        raise LinecalError(f["session_yaml"], "no converged method", "check the session")

    table = (
        replace(stages.by_name()["calibration"], inputs=("session_yaml",), work=fail),
        stages.Stage("summary", ("calibration",), {"summary": "summary.txt"}, (), _summary),
    )
    inputs = {"session_yaml": tmp_path / "session.yaml"}
    outputs = {k: results / n for k, n in stages.result_files(table).items()}
    jobs = chain.job_work(inputs, outputs, {}, "lab/s01", stages=table)
    logs = {name: tmp_path / f"{name}.log" for name in jobs}
    work = {name: w for name, (w, _) in jobs.items()}
    written = {name: f for name, (_, f) in jobs.items()}
    assert chain.run_stages(work, logs, written) == 0
    carried = failure.read(results / "summary.txt")  # the calibration's failure, carried
    assert carried is not None and carried.stage == "calibration"
    assert carried.problem == "no converged method" and carried.fix == "check the session"
    assert failure.read(results / "calibration.yaml") == carried
    assert "not run: an input is a failure result" in logs["summary"].read_text()
