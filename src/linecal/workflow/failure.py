"""Failure as data: a stage that fails writes its failure as its result (issue 21 item 2).

    work, on_failure = stage_job(stage, files, settings, "lab/s01", STAGES)
    status = stage.guard(work, stage.name, on_failure)   # 0: its results, or its failure
    done, failed = split_calibrations({"lab/s01": ".../calibration.yaml", ...})

A stage of linecal.workflow.stages.STAGES that fails on bad input (a
LinecalError: a bad file, a method that cannot solve the session) writes each
of its outputs in a failure form (`FORMS`, by the file's suffix; each with its
provenance, as a result) carrying the failure (stage, file, problem, fix), and
its job succeeds. A stage whose input is a failure result does not run its
work: it writes its own failure results carrying that first failure. So a
failed session's calibration.yaml states the failure, every reader refuses its
files (linecal.failresult: "holds no result: extract_edges failed: ..."), and
the rules across sessions read them like any result: the tables list it in
failed_sessions.csv (`split_calibrations`), the cross-check and the figures
across sessions leave it out (`results_only`). Snakemake's own freshness then
decides what runs again: a failure result is newer than its inputs until one
of them changes. A bug (any other exception) or a full disk still fails the
job, and Snakemake removes its outputs.
"""

from __future__ import annotations

import json
import logging
import zlib
from collections.abc import Callable, Mapping
from pathlib import Path

from linecal import failresult, fileio, provenance, safeyaml, vnlog
from linecal.errors import LinecalError
from linecal.failresult import Failure

LOG = logging.getLogger(__name__)


def _write_yaml(path, failure: Failure, prov: Mapping, session_path) -> None:
    """Provenance inline: a sidecar the result had (a hand-over file's) is removed."""
    provenance.write_yaml_with_provenance(
        path,
        {"status": failresult.STATUS, **failure.fields()},
        prov,
        header=f"linecal: no result: {failure.sentence()}",
    )
    provenance.sidecar_path(path).unlink(missing_ok=True)


def _write_vnlog(path, failure: Failure, prov: Mapping, session_path) -> None:
    """No legend, so no reader takes it for a table: linecal's names the failure.
    Provenance inline: a sidecar the result had (a hand-over file's) is removed."""
    fields = json.dumps(failure.fields(), sort_keys=True, ensure_ascii=True)
    text = f"## {failresult.VNLOG_MARK}{fields}\n## no result: {failure.sentence()}\n"
    text = provenance.vnlog_text_with_provenance(text, prov)
    fileio.write_bytes_atomic(path, vnlog.encode(text, path))
    provenance.sidecar_path(path).unlink(missing_ok=True)  # provenance inline


def _write_text(path, failure: Failure, prov: Mapping, session_path) -> None:
    """Comment lines only (a camera model mrcal refuses to load), provenance beside it."""
    text = f"# {failure.line()}\n# no result: {failure.sentence()}\n"
    fileio.write_text_atomic(path, text)
    provenance.write_sidecar(path, prov)


def _write_json(path, failure: Failure, prov: Mapping, session_path) -> None:
    """A JSON object with `status: failed` and the failure's fields, provenance beside it."""
    doc = {"status": failresult.STATUS, **failure.fields(), "no_result": failure.sentence()}
    fileio.write_text_atomic(path, json.dumps(doc, indent=1, sort_keys=True) + "\n")
    provenance.write_sidecar(path, prov)


def _write_page(path, failure: Failure, prov: Mapping, session_path) -> None:
    fileio.write_text_atomic(path, failresult.failed_certificate_html(failure, session_path))
    provenance.write_sidecar(path, prov)


# the failure form of an output, by the end of its file name (another: a text form)
FORMS: dict[str, Callable] = {
    ".yaml": _write_yaml,
    ".vnl": _write_vnlog,
    ".vnl.gz": _write_vnlog,
    ".cameramodel": _write_text,
    ".html": _write_page,
    ".json": _write_json,
}


def form(path) -> Callable:
    """The writer of `path`'s failure form (`FORMS`; `_write_text` for another kind)."""
    name = Path(path).name
    ends = sorted((e for e in FORMS if name.endswith(e)), key=len, reverse=True)
    return FORMS[ends[0]] if ends else _write_text


HEAD_BYTES = 1 << 16  # a failure form states its failure within its first bytes


def read(path) -> Failure | None:
    """The failure a result states when it is a failure result; None for a result, a
    missing or an unreadable file (its reader then says what is wrong). Reads the file's
    first HEAD_BYTES (decompressed), and parses a YAML result only when they hold
    `status: failed`: the check costs a stage next to nothing."""
    path = Path(path)
    try:
        with open(path, "rb") as f:
            head = f.read(HEAD_BYTES)
        if path.suffix == ".gz":
            head = zlib.decompressobj(wbits=31).decompress(head, HEAD_BYTES)
        if form(path) is _write_yaml:
            if f"status: {failresult.STATUS}".encode() not in head:
                return None
            return failresult.from_doc(safeyaml.read_mapping(path, result=True))
    except (OSError, zlib.error, LinecalError):
        return None
    text = head.decode("utf-8", errors="replace")
    if form(path) is _write_json:
        try:
            doc = json.loads(text)
        except ValueError:
            return None
        if not isinstance(doc, dict) or doc.get("status") != failresult.STATUS:
            return None
        return failresult.from_doc(doc)
    if form(path) is _write_vnlog:
        lines = text.splitlines()
        return failresult.from_comments(ln[2:].strip() for ln in lines if ln.startswith("##"))
    return failresult.from_text(text)


def write_failure_results(
    st, files: Mapping, settings: Mapping, session_path: str, failure: Failure
) -> None:
    """Every output of stage `st` in its failure form, with provenance: the stage, its
    input files (those that are files) and its config blocks, as its results record."""
    inputs = {k: files[k] for k in st.inputs if k in files and Path(files[k]).is_file()}
    inputs |= {k: files[k] for k in ("flat", "dark") if st.flat_field and k in files}
    config = {b: settings[b] for b in st.settings if b in settings}
    prov = provenance.record(st.name, inputs, config)
    for key in st.outputs:
        form(files[key])(files[key], failure, prov, session_path)
    LOG.info("wrote %s as failure results: %s", ", ".join(st.outputs.values()), failure.sentence())


def upstream(st, files: Mapping, stages) -> Failure | None:
    """The first failure an input result of stage `st` (an output of one of `stages`, the
    stage table) carries (None: none is one)."""
    made_by = {key for other in stages for key in other.outputs}
    for key in st.inputs:
        if key in made_by and key in files:
            found = read(files[key])
            if found is not None:
                return found
    return None


def stage_job(st, files: Mapping, settings: Mapping, session_path: str, stages):
    """(work, on_failure) of stage `st` of `stages` (the stage table,
    linecal.workflow.stages.STAGES: passed in, so that the rules across sessions, which
    read failure results here, do not depend on every stage's code) for `stage.guard`:
    the work (or, when an input is a failure result, that failure written as the stage's
    results, the work not run) and what a LinecalError of the work writes."""

    def work():
        first = upstream(st, files, stages)
        if first is None:
            return st.work(files, settings, session_path)
        LOG.info("not run: an input is a failure result (%s)", first.sentence())
        write_failure_results(st, files, settings, session_path, first)
        return 0

    def on_failure(error: LinecalError) -> None:
        write_failure_results(st, files, settings, session_path, Failure.of(st.name, error))

    return work, on_failure


def split_calibrations(calibrations: Mapping[str, str]) -> tuple[dict[str, str], list[dict]]:
    """({session: calibration.yaml} with a result, [failed_sessions row]) of
    {session: calibration.yaml}: a failure result gives its session's row (session_path
    and the first failure's stage, file, problem, fix)."""
    done, failed = {}, []
    for session_path, path in calibrations.items():
        found = read(path)
        if found is None:
            done[session_path] = path
        else:
            failed.append({"session_path": session_path, **found.fields()})
    return done, sorted(failed, key=lambda r: r["session_path"])


def results_only(paths) -> list[str]:
    """The paths that are not failure results (the rules across sessions read these)."""
    return [p for p in paths if read(p) is None]
