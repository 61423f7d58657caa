"""Hostile and clumsy input to the session readers and the checker (issue 23, input side).

Each case of the issue, against the file a user would write: a clear LinecalError
naming the file, within the time and memory the issue sets (5 s and 500 MB for the
alias bomb and the images, measured in a fresh process with resource.getrusage).
"""

from __future__ import annotations

import errno
import io
import os
import re
import struct
import subprocess
import sys
import textwrap
import zlib

import numpy as np
import pytest
import yaml
from test_session_reader import PIXELS, make_session

from linecal import LinecalError, check, config, fileio, importer, pngfile, safeyaml, session

pytestmark = pytest.mark.skipif(sys.platform == "win32", reason="POSIX file types")

MAX_SECONDS = 5.0
MAX_RSS_MB = 500.0


@pytest.fixture
def good(tmp_path):
    return make_session(tmp_path / "data" / "lensA" / "s01")


def alias_bomb(levels: int = 9) -> str:
    """`extra:` holding nine levels of nine aliases each: 9**9 leaves once expanded."""
    lines = ['  a0: &a0 ["lol", "lol", "lol", "lol", "lol", "lol", "lol", "lol", "lol"]']
    for i in range(1, levels):
        refs = ", ".join([f"*a{i - 1}"] * 9)
        lines.append(f"  a{i}: &a{i} [{refs}]")
    return "extra:\n" + "\n".join(lines) + "\n"


def run_measured(code: str, timeout: float = 60.0) -> tuple[str, float, float]:
    """(stdout, wall seconds, peak RSS in MB) of `code` in a fresh Python process; the
    time is of the process's work after its imports (printed by it). The peak is the
    process's own VmHWM: getrusage's ru_maxrss is not reset by exec, so in a child of a
    large pytest process it reports the parent's size at fork."""
    prelude = textwrap.dedent(
        """
        import time
        from linecal import LinecalError, check, session
        t0 = time.perf_counter()
        """
    )
    epilogue = textwrap.dedent(
        """
        print("SECONDS", time.perf_counter() - t0)
        hwm = [l for l in open("/proc/self/status") if l.startswith("VmHWM:")]
        print("RSS_MB", int(hwm[0].split()[1]) / 1024)
        """
    )
    out = subprocess.run(
        [sys.executable, "-c", prelude + textwrap.dedent(code) + epilogue],
        capture_output=True,
        text=True,
        timeout=timeout,
        check=True,
    ).stdout
    values = dict(line.split(" ", 1) for line in out.splitlines() if line.split(" ")[0].isupper())
    return out, float(values["SECONDS"]), float(values["RSS_MB"])


def test_alias_bomb_refused_quickly_and_small(good):
    text = (good / "session.yaml").read_text() + alias_bomb()
    assert 500 < len(text.encode()) - len((good / "session.yaml").read_bytes()) < 700
    (good / "session.yaml").write_text(text)
    out, seconds, rss_mb = run_measured(
        f"""
        try:
            check.check_session({str(good)!r})
        except LinecalError as e:
            print("ERROR", e)
        """
    )
    assert "ERROR" in out and "session.yaml" in out and "alias" in out, out
    assert seconds < MAX_SECONDS, out
    assert rss_mb < MAX_RSS_MB, out


def test_aliases_within_the_limits_are_read():
    doc = safeyaml.loads("base: &b {x: 1}\nfirst: *b\nsecond:\n  <<: *b\n  y: 2\n")
    assert doc == {"base": {"x": 1}, "first": {"x": 1}, "second": {"x": 1, "y": 2}}


def test_too_many_aliases_and_recursive_aliases_refused():
    many = "a: &a 1\nb: [" + ", ".join(["*a"] * (safeyaml.MAX_ALIASES + 1)) + "]\n"
    with pytest.raises(LinecalError, match="more than 100 YAML aliases"):
        safeyaml.loads(many, "x.yaml")
    with pytest.raises(LinecalError, match="recursive"):
        safeyaml.loads("a: &a [1, *a]\n", "x.yaml")


@pytest.mark.parametrize("result", [False, True], ids=["python", "libyaml"])
def test_duplicate_keys_refused_with_key_and_lines(result):
    text = "format: 1\nsensor:\n  pixels: 64\n  pixels: 65\n"
    with pytest.raises(LinecalError) as e:
        safeyaml.loads(text, "session.yaml", result=result)
    assert e.value.problem == "line 4: key 'pixels' is given a second time (first on line 3)"
    assert e.value.path == "session.yaml"


def test_duplicate_key_in_session_yaml_names_the_file(good):
    text = (good / "session.yaml").read_text() + "lens: 8mm\n"
    (good / "session.yaml").write_text(text)
    with pytest.raises(LinecalError, match="key 'lens' is given a second time") as e:
        session.read_session_meta(good / "session.yaml")
    assert e.value.path.endswith("session.yaml")


def test_invalid_date_gets_a_date_fix(good):
    meta = (good / "session.yaml").read_text().replace("2017-03-01", "2017-02-30")
    (good / "session.yaml").write_text(meta)
    with pytest.raises(LinecalError) as e:
        session.read_session_meta(good / "session.yaml")
    assert "'2017-02-30' is not a valid date (day is out of range for month)" in e.value.problem
    assert "YYYY-MM-DD" in e.value.fix


def test_underscore_numbers_are_text_not_numbers(good):
    """YAML 1.1 reads `1_0.5` as 10.5; linecal reads it as text (YAML 1.2), so the
    schema refuses it where a number belongs."""
    assert safeyaml.loads("a: 1_0.5\nb: 1_000\nc: 10.5\nd: 0x1F\n") == {
        "a": "1_0.5",
        "b": "1_000",
        "c": 10.5,
        "d": 31,
    }
    assert safeyaml.loads("a: 1_0.5\n", result=True) == {"a": "1_0.5"}
    meta = (
        (good / "session.yaml")
        .read_text()
        .replace("nominal_focal_length_mm: 6.0", "nominal_focal_length_mm: 1_0.5")
    )
    (good / "session.yaml").write_text(meta)
    with pytest.raises(LinecalError, match=r"nominal_focal_length_mm: '1_0\.5' is not of type"):
        session.read_session_meta(good / "session.yaml")


def test_byte_order_marks(good):
    path = good / "session.yaml"
    text = path.read_bytes()
    path.write_bytes(b"\xef\xbb\xbf" + text)  # a UTF-8 BOM at the start is UTF-8
    assert session.read_session_meta(path)["lens"] == "6mm"
    path.write_bytes(text + b"\xef\xbb\xbfextra: {}\n")
    with pytest.raises(LinecalError, match="byte-order mark") as e:
        session.read_session_meta(path)
    assert "without a BOM" in e.value.fix
    vnl = good / "turntable.vnl"
    vnl.write_bytes(b"\xef\xbb\xbf" + vnl.read_bytes())
    with pytest.raises(LinecalError, match="byte-order mark") as e:
        session.read_turntable(vnl)
    assert e.value.path == str(vnl) and "without a BOM" in e.value.fix


@pytest.mark.parametrize("name", ["captures.png", "turntable.vnl", "session.yaml"])
def test_fifo_refused_without_blocking(good, name):
    """A named pipe in place of a session file is refused before it is opened (an open
    would block until a writer came): run in a fresh process with a timeout."""
    (good / name).unlink()
    os.mkfifo(good / name)
    out, seconds, _ = run_measured(
        f"""
        try:
            check.check_session({str(good)!r})
        except LinecalError as e:
            print("ERROR", e)
        """,
        timeout=30,
    )
    assert f"{name}: {name} is a named pipe (FIFO), not a regular file" in out, out
    assert seconds < MAX_SECONDS


@pytest.mark.parametrize("name", ["flat.png", "dark.png"])
def test_fifo_or_dangling_flat_refused_not_skipped(good, name):
    (good / "flat.png").write_bytes(session.encode_png(np.full((4, PIXELS), 200, np.uint8)))
    if name == "dark.png":  # a named pipe
        os.mkfifo(good / name)
    else:  # a link to nothing
        (good / name).unlink()
        os.symlink(good / "gone.png", good / name)
    with pytest.raises(LinecalError) as e:
        session.load_session_files(
            good / "session.yaml", good / "captures.png", good / "turntable.vnl"
        )
    assert e.value.path.endswith(name)
    assert ("named pipe" if name == "dark.png" else "is missing") in e.value.problem


def test_folder_and_device_refused(tmp_path):
    (tmp_path / "session.yaml").mkdir()
    with pytest.raises(LinecalError, match=r"session\.yaml is a folder, not a regular file"):
        session.read_session_meta(tmp_path / "session.yaml")
    with pytest.raises(LinecalError, match="is a character device, not a regular file"):
        fileio.open_regular("/dev/zero", "captures.png")


def test_config_read_by_the_same_loader(tmp_path):
    bad = tmp_path / "config.yaml"
    bad.write_text("data_dir: data\ndata_dir: other\n")
    with pytest.raises(LinecalError, match="key 'data_dir' is given a second time"):
        config.load_config(bad)


@pytest.mark.parametrize("name", ["captures.png", "turntable.vnl", "session.yaml"])
def test_file_links_out_of_the_data_root_refused(tmp_path, good, name):
    outside = tmp_path / "elsewhere"
    outside.mkdir()
    (good / name).rename(outside / name)
    os.symlink(outside / name, good / name)
    data = tmp_path / "data"
    with pytest.raises(LinecalError, match="outside the data root"):
        session.load_session(data, "lensA/s01")
    with pytest.raises(LinecalError, match="outside the data root"):
        check.check_session(good, data_root=data)
    with pytest.raises(LinecalError, match=f"{name} resolves to .*, outside the data root"):
        session.load_session_files(*(good / n for n in session.SESSION_FILES), data_root=data)
    with pytest.raises(LinecalError, match="outside the session folder") as e:
        check.check_session(good)  # no data root: a file must stay in its session folder
    assert "--data-root" in e.value.fix


def test_file_link_inside_the_data_root_accepted(tmp_path, good):
    shared = make_session(tmp_path / "data" / "lensA" / "s02")
    (good / "captures.png").unlink()
    os.symlink(shared / "captures.png", good / "captures.png")
    data = tmp_path / "data"
    s = session.load_session(data, "lensA/s01")
    assert s.image.shape[1] == PIXELS
    assert check.load_checked(good, data).image.shape[1] == PIXELS
    files = [good / n for n in session.SESSION_FILES]
    assert session.load_session_files(*files, data_root=data).image.shape[1] == PIXELS
    with pytest.raises(LinecalError, match="outside the session folder"):
        check.load_checked(good, None)


def test_valid_session_reads_as_before(good):
    """The limits change nothing for a valid session: the same mapping as PyYAML's."""
    path = good / "session.yaml"
    expected = yaml.safe_load(path.read_text())
    expected["captured"] = expected["captured"].isoformat()
    meta = session.read_session_meta(path)
    assert {k: meta[k] for k in expected if k != "sensor"} == {
        k: v for k, v in expected.items() if k != "sensor"
    }


def name_patterns() -> list[str]:
    """Every `pattern` of the package's schemas that matches a plain name."""
    found = []

    def walk(node):
        if isinstance(node, dict):
            if isinstance(node.get("pattern"), str):
                found.append(node["pattern"])
            for v in node.values():
                walk(v)
        elif isinstance(node, list):
            for v in node:
                walk(v)

    for name in ("session", "config"):
        walk(safeyaml.load(config.schema_path(name)))
    return [p for p in found if re.search(p, "s02")]


def test_schema_name_patterns_refuse_a_final_newline():
    patterns = name_patterns()
    assert len(patterns) >= 6, patterns
    assert [p for p in patterns if re.search(p, "s02\n") or re.search(p, "s02\nx")] == []


@pytest.mark.parametrize(
    ("key", "value"), [("session", "s02\n"), ("lens", "6mm\n"), ("mount", {"id": "m1\n"})]
)
def test_names_ending_in_a_newline_refused_in_session_yaml(good, key, value):
    meta = yaml.safe_load((good / "session.yaml").read_text())
    meta[key] = value
    with pytest.raises(LinecalError, match="is not allowed"):
        session.validate_session_meta(meta, good / "session.yaml")


def test_session_path_ending_in_a_newline_refused():
    for rel in ("lensA/s02\n", "lensA\n/s02", "lensA/s02\r"):
        with pytest.raises(LinecalError, match="is not allowed"):
            session.check_session_path(rel)
    assert session.check_session_path("lensA/s02") == "lensA/s02"


# ---------------------------------------------------------------- PNG -----


def chunk(ctype: bytes, body: bytes) -> bytes:
    return struct.pack(">I", len(body)) + ctype + body + struct.pack(">I", zlib.crc32(ctype + body))


def png_bytes(width: int, height: int, bit_depth: int = 8, idat: bytes = b"") -> bytes:
    """A PNG of this header and IDAT body (not necessarily decodable)."""
    ihdr = struct.pack(">IIBBBBB", width, height, bit_depth, 0, 0, 0, 0)
    return b"\x89PNG\r\n\x1a\n" + chunk(b"IHDR", ihdr) + chunk(b"IDAT", idat) + chunk(b"IEND", b"")


def test_png_of_747000_rows_refused_before_decoding_within_limits(good):
    """1.5 MB whose header claims 747,000 rows of 1436 px at 16 bit (2.1 GB decoded)."""
    meta = (good / "session.yaml").read_text().replace(f"pixels: {PIXELS}", "pixels: 1436")
    (good / "session.yaml").write_text(meta)
    idat = zlib.compress(bytes(1_500_000), 0)  # stored: 1.5 MB on disk
    (good / "captures.png").write_bytes(png_bytes(1436, 747_000, 16, idat))
    assert 1_000_000 < (good / "captures.png").stat().st_size < 2_000_000
    out, seconds, rss_mb = run_measured(
        f"""
        try:
            check.check_session({str(good)!r})
        except LinecalError as e:
            print("ERROR", e)
        """
    )
    assert "captures.png: a 1,500," in out and "747,000 rows" in out, out
    assert seconds < MAX_SECONDS and rss_mb < MAX_RSS_MB, out


def test_png_rows_compared_with_turntable_before_decoding(good, monkeypatch):
    image = np.zeros((12, PIXELS), np.uint8)  # the turntable has 10 records
    (good / "captures.png").write_bytes(session.encode_png(image))

    def no_decode(*args):
        raise AssertionError("decoded before its rows were compared with turntable.vnl")

    monkeypatch.setattr(pngfile, "decode", no_decode)
    with pytest.raises(LinecalError, match=r"10 records but captures\.png has 12 rows") as e:
        session.load_session_files(
            good / "session.yaml", good / "captures.png", good / "turntable.vnl"
        )
    assert e.value.path.endswith("turntable.vnl")


def test_png_chunk_bodies_read_in_blocks():
    """A chunk's body is CRC-checked block by block: a 2 GB chunk is never read whole."""
    body = bytes(3 * pngfile._READ_BLOCK + 5)
    data = png_bytes(PIXELS, 10, 8, body)
    reads = []

    class Recording(io.BytesIO):
        def read(self, n=-1):
            reads.append(n)
            return super().read(n)

    assert pngfile._png_header(Recording(data), len(data), "x.png", pngfile.CAPTURES_PNG)[:2] == (
        PIXELS,
        10,
    )
    assert max(reads) == pngfile._READ_BLOCK and -1 not in reads


def test_png_chunk_longer_than_the_file_refused_unread(tmp_path):
    data = png_bytes(PIXELS, 10)
    claim = data[:33] + struct.pack(">I", 2**31) + b"IDAT" + bytes(100)
    (tmp_path / "captures.png").write_bytes(claim)
    with pytest.raises(
        LinecalError, match=f"'IDAT' chunk needs {33 + 12 + 2**31} bytes, file has 141"
    ):
        pngfile.check_header(tmp_path / "captures.png", PIXELS)


@pytest.mark.parametrize(("width", "height"), [(PIXELS, 0), (0, 10)])
def test_png_without_rows_gets_a_precise_message(tmp_path, width, height):
    (tmp_path / "captures.png").write_bytes(png_bytes(width, height))
    with pytest.raises(LinecalError) as e:
        pngfile.check_header(tmp_path / "captures.png", PIXELS)
    assert e.value.problem == (
        f"its header says {width} px x {height} rows: captures.png holds no samples"
    )


def test_png_with_a_short_ihdr_refused(tmp_path):
    data = b"\x89PNG\r\n\x1a\n" + chunk(b"IHDR", b"\x00\x01") + chunk(b"IEND", b"")
    (tmp_path / "captures.png").write_bytes(data)
    with pytest.raises(LinecalError, match="not a valid PNG"):
        pngfile.check_header(tmp_path / "captures.png", PIXELS)


# ----------------------------------------------------- importer and tools -----


def motion_log(path, stripe="1", extra=""):
    rows = ["t,pan,stripe,ref,note"]
    rows += [
        f"{k},{0.01 * k:.3f},{stripe if k == 2 else 1},{int(k == 0)},{extra}" for k in range(4)
    ]
    path.write_text("\n".join(rows) + "\n")
    return path


def test_csv_field_beyond_the_csv_limit_is_a_message(tmp_path):
    log = motion_log(tmp_path / "motion.csv", extra="x" * 131_073)
    with pytest.raises(LinecalError) as e:
        importer.read_log(log)
    assert e.value.path == str(log)
    assert e.value.problem.startswith("line 2: not a CSV record (field larger than field limit")


@pytest.mark.parametrize("stripe", ["1e30", "-1e30", "inf", "nan", "1.5", "9223372036854775808"])
def test_stripe_beyond_an_integer_is_a_message(tmp_path, stripe):
    log = importer.read_log(motion_log(tmp_path / "motion.csv", stripe=stripe))
    values, lines = log.column("stripe", "--stripe-column")
    with pytest.raises(LinecalError) as e:
        importer._integers(log, values, lines, "stripe")
    assert e.value.problem == f"line 4: stripe {stripe!r} is not an integer"
    assert e.value.path == str(log.path)


def test_log_that_is_a_fifo_or_a_folder_is_refused(tmp_path):
    os.mkfifo(tmp_path / "motion.csv")
    with pytest.raises(LinecalError, match="is a named pipe"):
        importer.read_log(tmp_path / "motion.csv")
    with pytest.raises(LinecalError, match="is a folder"):
        importer.read_log(tmp_path)
    os.mkfifo(tmp_path / "cap_1.png")
    with pytest.raises(LinecalError, match="is a named pipe"):
        importer.read_image_pages(tmp_path / "cap_1.png")


def tool_mains():
    from linecal.cli import audit as audit_cli
    from linecal.cli import check as check_cli
    from linecal.cli import import_session as import_cli

    return {
        "linecal-check": (check_cli, "check_session", ["some/session"]),
        "linecal-audit": (audit_cli, "write_audit", ["{tmp}", "--report", "r.md", "--table", "t"]),
        "linecal-import": (
            import_cli,
            "import_session",
            ["{tmp}/out", "--captures", "c", "--bits", "12", "--log", "l.csv"],
        ),
    }


@pytest.mark.parametrize("tool", ["linecal-check", "linecal-audit", "linecal-import"])
@pytest.mark.parametrize(
    ("error", "expected"),
    [
        (
            OSError(errno.ENOSPC, "No space left on device", "results/x.yaml"),
            "results/x.yaml: no space left to write it (No space left on device). Fix: free "
            "space on the device that holds the results",
        ),
        (RuntimeError("boom"), "unexpected RuntimeError (boom). Fix: this is a bug in linecal"),
    ],
    ids=["disk-full", "bug"],
)
def test_tools_end_in_one_line_without_a_traceback(
    tmp_path, capsys, monkeypatch, linecal_log, tool, error, expected
):
    module, name, argv = tool_mains()[tool]
    argv = [a.replace("{tmp}", str(tmp_path)) for a in argv]

    def fail(*args, **kwargs):
        raise error

    monkeypatch.setattr(module, name, fail)
    assert module.main(argv) == 1
    err = capsys.readouterr().err
    assert err.count("\n") == 1 and "Traceback" not in err, err
    assert err.startswith(f"{tool}: error: {expected}"), err
    if isinstance(error, OSError):  # a full disk is the user's to fix: a message even so
        assert module.main([*argv, "--verbose"]) == 1
        return
    with pytest.raises(type(error)):  # a bug: --verbose shows its traceback
        module.main([*argv, "--verbose"])


FOREIGN = os.path.join(os.path.dirname(__file__), "data", "foreign")


def test_truth_yaml_read_by_libyaml_as_by_the_python_parser(tmp_path):
    """truth.yaml is parsed by libyaml (safeyaml.read_truth): the same values as the
    Python parser on the foreign truth files, and a broken or doubled truth.yaml the
    Python parser's message, the duplicate key's lines, the size limit of people's files."""
    found = sorted(
        os.path.join(d, "truth.yaml") for d, _, files in os.walk(FOREIGN) if "truth.yaml" in files
    )
    assert found
    for path in found:
        assert safeyaml.read_truth(path) == safeyaml.read_yaml_mapping(path, "truth.yaml")
    bad = tmp_path / "truth.yaml"
    bad.write_text("intrinsics:\n  fx_px: [1, 2\n")
    with pytest.raises(LinecalError) as by_libyaml:
        safeyaml.read_truth(bad)
    with pytest.raises(LinecalError) as by_python:
        safeyaml.read_yaml_mapping(bad, "truth.yaml")
    assert by_libyaml.value.problem == by_python.value.problem
    assert "not valid YAML" in by_libyaml.value.problem
    bad.write_text("tan_theta0: 0.1\nintrinsics: {}\ntan_theta0: 0.2\n")
    with pytest.raises(LinecalError, match=r"line 3: key 'tan_theta0' is given a second time"):
        safeyaml.read_truth(bad)
    bad.write_bytes(b"a: " + b"x" * safeyaml.MAX_YAML_BYTES + b"\n")
    with pytest.raises(LinecalError, match=f"under {safeyaml.MAX_YAML_BYTES} bytes"):
        safeyaml.read_truth(bad)
