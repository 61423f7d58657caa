"""Provenance blocks, their three on-disk forms, and the digests that reveal edits."""

import gzip
import hashlib
import json
import math
import re
import subprocess

import pytest
import yaml

from linecal import LinecalError, provenance, vnlog


def verify(path):
    """(the provenance block or None, whether the file matches its digest)."""
    found = provenance.inspect(path)
    return found.block, found.ok


HEX64 = re.compile(r"[0-9a-f]{64}")


@pytest.fixture
def inputs(tmp_path, monkeypatch):
    """Two input files, named relative to the working directory (as Snakemake gives them)."""
    monkeypatch.chdir(tmp_path)
    (tmp_path / "data").mkdir()
    (tmp_path / "data" / "turntable.vnl").write_text("# row stripe pan_deg reference\n0 1 0 1\n")
    (tmp_path / "data" / "session.yaml").write_text("format: 1\n")
    return {"turntable": "data/turntable.vnl", "session_yaml": "data/session.yaml"}


@pytest.fixture
def prov(inputs):
    return provenance.record("solve", inputs, {"rel_tol": 0.005, "a": {"z": 1, "b": [2, 1]}})


def test_sha256_file_matches_hashlib(tmp_path):
    p = tmp_path / "x.bin"
    data = bytes(range(256)) * 5000
    p.write_bytes(data)
    assert provenance.sha256_file(p) == hashlib.sha256(data).hexdigest()


def test_software_versions_shape():
    sw = provenance.software_versions()
    assert list(sw) == sorted(sw)
    expected = {
        "python",
        "numpy",
        "scipy",
        "mrcal",
        "opencv",
        "snakemake",
        "pyyaml",
        "numba",
        "isal",
    }
    assert set(sw) == expected
    assert all(isinstance(v, str) and v for v in sw.values())
    assert sw["numpy"] != "absent" and sw["pyyaml"] == yaml.__version__


def test_absent_module_is_absent():
    assert provenance._module_version("no_such_module_linecal", "no-such") == "absent"


def test_git_state_of_the_repo():
    g = provenance.git_state()
    assert set(g) == {"commit", "dirty"}
    if g["commit"] == "unknown":
        assert g["dirty"] is None
    else:
        assert re.fullmatch(r"[0-9a-f]{40}", g["commit"])
        assert isinstance(g["dirty"], bool)
    assert provenance.git_state() == g  # cached: the same answer


def test_git_state_outside_a_repo_or_without_git(tmp_path, monkeypatch):
    assert provenance.git_state(tmp_path) == {"commit": "unknown", "dirty": None}

    def no_git(*args, **kwargs):
        raise FileNotFoundError("git")

    monkeypatch.setattr(subprocess, "run", no_git)
    provenance._git_state.cache_clear()
    try:
        assert provenance.git_state(tmp_path / "other") == {"commit": "unknown", "dirty": None}
    finally:
        provenance._git_state.cache_clear()


def test_record_block(prov, inputs):
    assert list(prov) == ["stage", "inputs", "config", "software", "git"]
    assert [e["name"] for e in prov["inputs"]] == ["session_yaml", "turntable"]
    for e in prov["inputs"]:
        assert e["path"] == inputs[e["name"]]
        assert e["sha256"] == provenance.sha256_file(e["path"])
    assert list(prov["config"]) == ["a", "rel_tol"] and list(prov["config"]["a"]) == ["b", "z"]
    assert prov["config"]["a"]["b"] == [2, 1]  # lists keep their order


def test_record_lists_extra_and_errors(inputs):
    p = provenance.record("tables", {"cal": [inputs["turntable"]] * 11}, extra={"rows": {"r": []}})
    assert [e["name"] for e in p["inputs"]][:3] == ["cal[00]", "cal[01]", "cal[02]"]
    assert p["rows"] == {"r": []} and list(p)[-1] == "rows"
    with pytest.raises(LinecalError, match="not found"):
        provenance.record("x", {"gone": "data/nothing.png"})
    with pytest.raises(ValueError, match="reserved"):
        provenance.record("x", {}, extra={"inputs": 1})


def test_record_is_deterministic(inputs):
    a = provenance.record("s", inputs, {"b": 1, "a": 2})
    b = provenance.record("s", dict(reversed(inputs.items())), {"a": 2, "b": 1})
    assert json.dumps(a) == json.dumps(b)


# -------------------------------------------------------------------- YAML -----


def test_yaml_result_layout_and_verify(tmp_path, prov):
    out = tmp_path / "calibration.yaml"
    data = {"format": 1, "paper": {"fx_px": 1653.6, "k1": -0.0983}}
    provenance.write_yaml_with_provenance(out, data, prov, header="linecal calibration of x")
    text = out.read_text()
    assert text.startswith("# linecal calibration of x\nformat: 1\n")
    doc = yaml.safe_load(text)
    assert list(doc) == ["format", "paper", "provenance"]
    assert doc["paper"] == data["paper"]
    last = text.splitlines()[-1]
    assert re.fullmatch(r"  result_sha256: [0-9a-f]{64}", last)
    # the digest covers every byte before the last line
    body = text[: text.rindex(last)].encode()
    assert doc["provenance"]["result_sha256"] == hashlib.sha256(body).hexdigest()
    assert {k: v for k, v in doc["provenance"].items() if k != "result_sha256"} == prov
    block, ok = verify(out)
    assert ok and block["inputs"] == prov["inputs"]


def test_yaml_edit_is_detected(tmp_path, prov):
    out = tmp_path / "r.yaml"
    provenance.write_yaml_with_provenance(out, {"fx_px": 1653.6}, prov)
    out.write_text(out.read_text().replace("1653.6", "1653.7"))
    block, ok = verify(out)
    assert block is not None and not ok
    out.write_text(out.read_text() + "extra: 1\n")  # appended after the digest line
    assert verify(out)[1] is False


def test_yaml_without_provenance(tmp_path):
    out = tmp_path / "plain.yaml"
    out.write_text("a: 1\n")
    assert verify(out) == (None, False)


def test_yaml_writer_refuses_a_provenance_key(tmp_path, prov):
    with pytest.raises(ValueError):
        provenance.write_yaml_with_provenance(tmp_path / "x.yaml", {"provenance": 1}, prov)
    with pytest.raises(ValueError):
        provenance.write_yaml_with_provenance(tmp_path / "x.yaml", {"a": 1}, {})


def test_yaml_awkward_values_round_trip(tmp_path, inputs):
    config = {"s": "m\n\nprovenance:\n  result_sha256: x\n", "nan": math.nan, "u": "µm ü"}
    p = provenance.record("x", inputs, config)
    out = tmp_path / "r.yaml"
    data = {"note": "a\nprovenance:\nb", "list": [{"provenance": "x"}]}
    provenance.write_yaml_with_provenance(out, data, p)
    block, ok = verify(out)
    assert ok and block["config"]["s"] == config["s"] and math.isnan(block["config"]["nan"])
    assert yaml.safe_load(out.read_text())["note"] == data["note"]


def test_yaml_is_deterministic(tmp_path, prov):
    a, b = tmp_path / "a.yaml", tmp_path / "b.yaml"
    for p in (a, b):
        provenance.write_yaml_with_provenance(p, {"x": [1.5, 2]}, prov, header="h")
    assert a.read_bytes() == b.read_bytes()


# ------------------------------------------------------------------- vnlog -----


def vnlog_text():
    return vnlog.format_table({"edge": [0, 1], "u_px": [1.5, 2.25]}, comments=["made by test"])


def test_vnlog_result_layout_and_verify(tmp_path, prov):
    text = provenance.vnlog_text_with_provenance(vnlog_text(), prov)
    lines = text.splitlines()
    assert lines[0].startswith("## provenance {") and json.loads(lines[0][14:]) == prov
    assert re.fullmatch(r"## result-sha256 [0-9a-f]{64}", lines[-1])
    assert lines[1:-1] == vnlog_text().splitlines()
    body = text[: text.rindex(lines[-1])].encode()
    assert lines[-1].split()[-1] == hashlib.sha256(body).hexdigest()
    out = tmp_path / "edges.vnl"
    out.write_text(text)
    columns, rows, _ = vnlog.read(out)  # still a plain vnlog for the project's reader
    assert columns == ["edge", "u_px"] and [r[1] for r in rows] == [["0", "1.5"], ["1", "2.25"]]
    block, ok = verify(out)
    assert ok and block == prov
    out.write_text(text.replace("2.25", "2.26"))
    assert verify(out) == (prov, False)


def test_gzip_vnlog(tmp_path, prov):
    out = tmp_path / "observations.vnl.gz"
    text = provenance.vnlog_text_with_provenance(vnlog_text(), prov)
    out.write_bytes(vnlog.encode(text, out))
    assert verify(out) == (prov, True)
    assert vnlog.read(out)[0] == ["edge", "u_px"]
    raw = out.read_bytes()
    out.write_bytes(raw[:-12])  # truncated
    assert verify(out) == (prov, False)
    out.write_bytes(gzip.compress(text.replace("1.5", "1.6").encode(), mtime=0))
    assert verify(out) == (prov, False)


def test_vnlog_without_provenance(tmp_path):
    out = tmp_path / "x.vnl"
    out.write_text(vnlog_text())
    assert verify(out) == (None, False)


def test_vnlog_is_deterministic(prov):
    a = provenance.vnlog_text_with_provenance(vnlog_text(), prov)
    assert a == provenance.vnlog_text_with_provenance(vnlog_text(), prov)


# ----------------------------------------------------------------- sidecars -----


def test_sidecar(tmp_path, prov):
    target = tmp_path / "table1.csv"
    target.write_text("lens,session\n6mm,s01\n")
    rows = {"6mm/s01": ["synthetic/06mm/s01"]}
    side = provenance.write_sidecar(target, prov, extra={"rows": rows})
    assert side.name == "table1.csv.provenance.yaml"
    doc = yaml.safe_load(side.read_text())
    assert doc["target"] == "table1.csv" and doc["rows"] == rows
    assert doc["result_sha256"] == provenance.sha256_file(target)
    block, ok = verify(target)
    assert ok and block["inputs"] == prov["inputs"]
    first = side.read_bytes()
    provenance.write_sidecar(target, prov, extra={"rows": rows})
    assert side.read_bytes() == first
    target.write_text("lens,session\n6mm,s02\n")
    assert verify(target)[1] is False
    assert verify(tmp_path / "other.csv") == (None, False)


def test_inspect_dispatch(tmp_path, prov):
    y = tmp_path / "a.yaml"
    provenance.write_yaml_with_provenance(y, {"a": 1}, prov)
    v = tmp_path / "a.vnl"
    v.write_text(provenance.vnlog_text_with_provenance(vnlog_text(), prov))
    c = tmp_path / "a.csv"
    c.write_text("a\n1\n")
    provenance.write_sidecar(c, prov)
    png = tmp_path / "a.png"
    png.write_bytes(b"\x89PNG\r\n\x1a\n")
    kinds = {p.name: provenance.inspect(p) for p in (y, v, c, png)}
    assert {k: i.kind for k, i in kinds.items()} == {
        "a.yaml": "yaml",
        "a.vnl": "text",
        "a.csv": "sidecar",
        "a.png": None,
    }
    assert all(i.ok for k, i in kinds.items() if k != "a.png")
    assert all(HEX64.fullmatch(i.recorded) for k, i in kinds.items() if k != "a.png")
