"""A stage's failure written as its result: what marks one, and the readers' refusal.

    first = from_doc(safeyaml.read_mapping("paper.yaml", result=True))   # Failure or None
    raise refusal("edges.vnl", first)   # the LinecalError of a reader given a failure result

A stage that fails on bad input writes every one of its outputs in a failure
form (linecal.workflow.failure writes them): a YAML result holds `status:
failed` and the first failure's `stage`, `file`, `problem` and `fix`; a vnlog
holds no legend and one `## failed: {...}` line; a camera model, a certificate
or a text file a line `linecal failed: {...}` (a camera model mrcal refuses to
load, a page that says why). Every reader of results refuses such a file with
`refusal`: a LinecalError naming it and the stage that failed, its problem and
its fix; a failed session's certificate page is `failed_certificate_html`. This
module reads no file (the readers that call it do).
"""

from __future__ import annotations

import json
import re
from collections.abc import Iterable, Mapping
from dataclasses import dataclass
from pathlib import Path

from linecal.errors import LinecalError
from linecal.htmlpage import esc, page, table_html, verdict_html

STATUS = "failed"  # a YAML failure result's `status`
FIELDS = ("stage", "file", "problem", "fix")
MARK = "linecal failed: "  # a text form's line: MARK + the fields as JSON
VNLOG_MARK = "failed: "  # a vnlog form's `## failed: {...}` comment (without the `## `)
_LINE = re.compile(r"linecal failed: (\{.*\})")


@dataclass(frozen=True)
class Failure:
    """The first failure of a session's chain: the stage, the file it names, the problem
    and the fix (LinecalError's)."""

    stage: str
    file: str | None
    problem: str
    fix: str | None

    @classmethod
    def of(cls, stage: str, error: LinecalError) -> Failure:
        return cls(stage, error.path, error.problem, error.fix)

    def fields(self) -> dict:
        """{stage, file, problem, fix}: a YAML form's keys, failed_sessions.csv's columns."""
        return {k: getattr(self, k) for k in FIELDS}

    def line(self) -> str:
        """The one line of a text form: MARK and the fields as JSON."""
        text = json.dumps(self.fields(), sort_keys=True, ensure_ascii=True)
        for c in "<>&-":  # JSON escapes: the line is safe inside an HTML comment too
            text = text.replace(c, f"\\u{ord(c):04x}")
        return MARK + text

    def sentence(self) -> str:
        """'extract_edges failed: <file>: <problem>' (without the fix)."""
        where = f"{self.file}: " if self.file else ""
        return f"{self.stage} failed: {where}{self.problem}"


def _of_fields(found) -> Failure | None:
    if not isinstance(found, Mapping) or not isinstance(found.get("stage"), str):
        return None
    return Failure(
        found["stage"],
        _text(found.get("file")),
        str(found.get("problem") or "no reason recorded"),
        _text(found.get("fix")),
    )


def _text(value) -> str | None:
    return None if value is None else str(value)


def from_doc(doc) -> Failure | None:
    """The failure a YAML result's contents state (`status: failed`), else None."""
    if not isinstance(doc, Mapping) or doc.get("status") != STATUS:
        return None
    return _of_fields(doc)


def from_comments(comments: Iterable[str]) -> Failure | None:
    """The failure of a vnlog's `## failed: {...}` comment (comments without `##`)."""
    for c in comments:
        if c.startswith(VNLOG_MARK):
            try:
                return _of_fields(json.loads(c[len(VNLOG_MARK) :]))
            except ValueError:
                return None
    return None


def from_text(text: str) -> Failure | None:
    """The failure of a text form's `linecal failed: {...}` line (a camera model, a page)."""
    found = _LINE.search(text)
    if found is None:
        return None
    try:
        return _of_fields(json.loads(found.group(1)))
    except ValueError:
        return None


def refusal(path: str | Path | None, failure: Failure) -> LinecalError:
    """A reader's error for a failure result: no result in it, the failure that made it."""
    fix = f"{failure.fix}; then" if failure.fix else "fix that failure, then"
    return LinecalError(
        path,
        f"holds no result: {failure.sentence()}",
        f"{fix} run the workflow again (results/tables/failed_sessions.csv lists it)",
    )


# here, not in linecal.certificate: every stage writes it (a failed session's page), so
# a change to the certificate's code reruns the certificate alone
def failed_certificate_html(failure: Failure, session_path: str | None, of: str = "session") -> str:
    """The certificate page of a session (or a mount: `of`) that failed: no result, the first
    failure (stage, file, problem, fix) and its marker line (`Failure.line`)."""
    what = f"{of} <code>{esc(session_path)}</code>" if session_path else f"this {of}"
    rows = [
        ("stage", failure.stage),
        ("file", failure.file or "-"),
        ("problem", failure.problem),
        ("fix", failure.fix or "-"),
    ]
    body = [
        f"<!-- {failure.line()} -->",
        f"<p>{verdict_html(False, 'No calibration.')} {what[0].upper() + what[1:]} failed: it "
        "has no result to certify. Fix the problem below and run the workflow again.</p>",
        table_html(("", ""), rows),
    ]
    return page("Calibration certificate: failed", "\n".join(body))
