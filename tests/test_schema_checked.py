"""session.yaml checked against the schema once per run (linecal.sessionmeta):

- the bytes that pass get their SHA-256; invalid, missing or non-regular files none;
- a process given that digest reads those bytes to the same contents without importing
  jsonschema; any other bytes at the same path (an edit after the check) are checked
  and refused with the schema's message, as without a digest;
- the digests in the jobs' environment stay under Linux's limit for one variable.
"""

from __future__ import annotations

import hashlib
import os
import subprocess
import sys

import pytest
from test_session_reader import make_session, write_meta

from linecal import LinecalError, sessionmeta


@pytest.fixture
def session_yaml(tmp_path):
    return make_session(tmp_path / "data" / "lensA" / "s01") / "session.yaml"


@pytest.fixture
def untrusted(monkeypatch):
    monkeypatch.setattr(sessionmeta, "_SCHEMA_CHECKED", set())


def test_passing_bytes_get_their_digest(tmp_path, session_yaml, untrusted):
    digest = hashlib.sha256(session_yaml.read_bytes()).hexdigest()
    assert sessionmeta.schema_checked_sha256(session_yaml) == digest
    bad = make_session(tmp_path / "data" / "lensA" / "s02")
    write_meta(bad, lambda m: m.update(lense="6mm"))
    os.mkfifo(tmp_path / "fifo.yaml")
    for path in (bad / "session.yaml", tmp_path / "missing.yaml", tmp_path / "fifo.yaml",
                 tmp_path):  # fmt: skip
        assert sessionmeta.schema_checked_sha256(path) == ""
    paths = [session_yaml, bad / "session.yaml", tmp_path / "missing.yaml", session_yaml]
    assert sessionmeta.schema_checked_environment(paths) == digest


def test_too_many_digests_give_none(session_yaml, monkeypatch):
    monkeypatch.setattr(sessionmeta, "MAX_SCHEMA_CHECKED_CHARS", 63)
    assert sessionmeta.schema_checked_environment([session_yaml]) == ""


def test_checked_bytes_read_alike_without_jsonschema(session_yaml, untrusted):
    expected = sessionmeta.read_session_meta(session_yaml)
    digest = sessionmeta.schema_checked_sha256(session_yaml)
    code = (
        "import sys\n"
        "from linecal import sessionmeta\n"
        f"sessionmeta.trust_schema_check([{digest!r}])\n"
        f"meta = sessionmeta.read_session_meta({str(session_yaml)!r})\n"
        "print(repr(meta)); print('jsonschema' in sys.modules)\n"
    )
    out = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True, check=True)
    meta, imported = out.stdout.splitlines()
    assert meta == repr(expected)
    assert imported == "False"


def test_bytes_edited_after_the_check_are_checked(session_yaml, untrusted):
    sessionmeta.trust_schema_check([sessionmeta.schema_checked_sha256(session_yaml)])
    write_meta(session_yaml.parent, lambda m: m["sensor"].update(pixels="1436"))
    with pytest.raises(LinecalError, match=r"sensor\.pixels") as e:
        sessionmeta.read_session_meta(session_yaml)
    assert "Fix:" in str(e.value) and str(session_yaml) in str(e.value)


def test_an_edited_session_yaml_is_read_again(tmp_path, session_yaml, untrusted, monkeypatch):
    """The parse and the check are made once per content (sessionmeta._read): three
    readers of one file at DAG build parse it once; an edit of the same size with the
    file's times put back is read again, as is an edit that breaks it; a reader that
    changes what it was given changes nothing the next one gets."""
    from linecal.tools import verify
    from linecal.workflow import mounts

    parses = []
    parse = sessionmeta.loads_mapping
    monkeypatch.setattr(
        sessionmeta, "loads_mapping", lambda *a, **k: parses.append(a[1]) or parse(*a, **k)
    )
    write_meta(session_yaml.parent, lambda m: m.update(mount={"id": "rig-1"}))
    data = tmp_path / "data"
    assert sessionmeta.schema_checked_sha256(session_yaml)
    assert mounts.mount_groups(data, ["lensA/s01"]) == {"rig-1": ["lensA/s01"]}
    assert verify.lens_groups(data, ["lensA/s01"]) == {"6mm": ["lensA/s01"]}
    assert len(parses) == 1, parses
    before = os.stat(session_yaml)
    text = session_yaml.read_text()
    session_yaml.write_text(text.replace("lens: 6mm", "lens: 7mm").replace("rig-1", "rig-2"))
    os.utime(session_yaml, ns=(before.st_atime_ns, before.st_mtime_ns))
    assert os.stat(session_yaml).st_size == before.st_size
    assert verify.lens_groups(data, ["lensA/s01"]) == {"7mm": ["lensA/s01"]}
    assert mounts.mount_groups(data, ["lensA/s01"]) == {"rig-2": ["lensA/s01"]}
    meta = sessionmeta.read_session_meta(session_yaml)
    meta["sensor"]["pixels"] = -1
    meta.pop("lens")
    again = sessionmeta.read_session_meta(session_yaml)
    assert again["lens"] == "7mm" and again["sensor"]["pixels"] > 0
    assert len(parses) == 2, parses
    write_meta(session_yaml.parent, lambda m: m["sensor"].update(pixels="1436"))
    with pytest.raises(LinecalError, match=r"sensor\.pixels"):
        sessionmeta.read_session_meta(session_yaml)
    assert sessionmeta.schema_checked_sha256(session_yaml) == ""
    assert verify.lens_groups(data, ["lensA/s01"]) == {}


def test_a_job_trusts_the_digests_of_its_environment(session_yaml, untrusted):
    """rule drift's job (scripts/drift.py) takes the digests the workflow put in its
    environment: the same contents, no jsonschema imported; other bytes still checked."""
    expected = sessionmeta.read_session_meta(session_yaml)
    digest = sessionmeta.schema_checked_sha256(session_yaml)
    code = (
        "import sys\n"
        "from linecal import sessionmeta\n"
        "sessionmeta.trust_job_environment()\n"
        f"meta = sessionmeta.read_session_meta({str(session_yaml)!r})\n"
        "print(repr(meta)); print('jsonschema' in sys.modules)\n"
    )
    for given, imported in ((digest, "False"), ("0" * 64, "True")):
        env = {**os.environ, sessionmeta.SCHEMA_CHECKED_ENV: given}
        out = subprocess.run(
            [sys.executable, "-c", code], capture_output=True, text=True, check=True, env=env
        )
        assert out.stdout.splitlines() == [repr(expected), imported]
