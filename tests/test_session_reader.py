"""The session reader enforces the data contract (docs/session-format.md, revision 2).

A valid hand-made session loads with every field in place; each class of
malformed input is refused with a LinecalError that names the offending file,
says what is wrong and how to fix it. Revision 2: a session with a `mount`
block (with or without a prior) or with flat.png / dark.png loads, lists every
file it was read from, and a format-1 session loads exactly as before.
"""

from __future__ import annotations

import datetime
import os
import re
from pathlib import Path

import numpy as np
import pytest
import yaml

from linecal import LinecalError, pngfile, session

PIXELS = 64


def make_session(directory, rows_per_stripe=5, stripes=2, bits=8):
    directory.mkdir(parents=True, exist_ok=True)
    n = rows_per_stripe * stripes
    dtype = np.uint8 if bits == 8 else np.uint16
    image = (np.arange(n * PIXELS).reshape(n, PIXELS) % 200).astype(dtype)
    meta = {
        "format": 1,
        "lens": "6mm",
        "session": "s01",
        "nominal_focal_length_mm": 6.0,
        "sensor": {"pixels": PIXELS, "pixel_pitch_um": 3.2},
        "turntable": {"step_deg": 0.0129},
        "source": "measured",
        "captured": datetime.date(2017, 3, 1),
    }
    (directory / "session.yaml").write_text(yaml.safe_dump(meta))
    (directory / "captures.png").write_bytes(session.encode_png(image))
    lines = ["# row stripe pan_deg reference tilt_deg"]
    for r in range(n):
        s = r // rows_per_stripe + 1
        ref = int(r % rows_per_stripe == 2)
        lines.append(f"{r} {s} {-1 + 0.0129 * (r % rows_per_stripe):.4f} {ref} 0.5")
    (directory / "turntable.vnl").write_text("\n".join(lines) + "\n")
    return directory


@pytest.fixture
def good(tmp_path):
    return make_session(tmp_path / "data" / "lensA" / "s01")


def load(directory):
    return session.load_session_files(
        directory / "session.yaml", directory / "captures.png", directory / "turntable.vnl"
    )


def expect_error(directory, filename, *fragments):
    with pytest.raises(LinecalError) as e:
        load(directory)
    msg = str(e.value)
    assert filename in (e.value.path or ""), msg
    for f in fragments:
        assert f in msg, msg
    assert "Fix:" in msg
    return msg


def test_good_session_loads(good):
    s = load(good)
    assert s.image.shape == (10, PIXELS)
    assert s.u_m_px == (PIXELS - 1) / 2
    assert s.reference_row == {1: 2, 2: 7}
    assert s.meta["captured"] == "2017-03-01"  # a YAML date is accepted
    assert s.turntable["tilt_deg"][0] == 0.5  # revision 3's optional column, parsed
    assert s.fx_guess_px == pytest.approx(6000 / 3.2)


def test_sixteen_bit_png_loads(tmp_path):
    s = load(make_session(tmp_path / "s", bits=16))
    assert s.image.dtype == np.uint16


def test_discovery_and_path_rules(tmp_path, good):
    root = tmp_path / "data"
    make_session(root / "lensA" / "s02")
    assert session.discover_sessions(root) == ["lensA/s01", "lensA/s02"]
    with pytest.raises(LinecalError, match="not allowed"):
        session.check_session_path("lensA/../etc")
    with pytest.raises(LinecalError, match="not allowed"):
        session.check_session_path("lens A/s01")
    outside = make_session(tmp_path / "elsewhere" / "s09")
    os.symlink(outside, root / "lensA" / "linked")
    with pytest.raises(LinecalError, match="outside the data root"):
        session.discover_sessions(root)


def test_wrong_png_width(good):
    meta = yaml.safe_load((good / "session.yaml").read_text())
    meta["sensor"]["pixels"] = 100
    (good / "session.yaml").write_text(yaml.safe_dump(meta))
    expect_error(good, "captures.png", "width is 64 px", "sensor.pixels: 100")


def test_truncated_png(good):
    data = (good / "captures.png").read_bytes()
    (good / "captures.png").write_bytes(data[: len(data) // 2])
    expect_error(good, "captures.png", "truncated PNG")


def test_not_a_png(good):
    (good / "captures.png").write_bytes(b"GIF89a not a png")
    expect_error(good, "captures.png", "not a PNG")


def test_colour_png_refused(good):
    import cv2

    _, buf = cv2.imencode(".png", np.zeros((10, PIXELS, 3), np.uint8))
    (good / "captures.png").write_bytes(buf.tobytes())
    expect_error(good, "captures.png", "not grayscale")


def test_huge_png_refused_before_decoding(good, monkeypatch):
    monkeypatch.setattr(pngfile, "MAX_PNG_SAMPLES", 100)
    expect_error(good, "captures.png", "exceeds the limit")


def edit_log(directory, func):
    lines = (directory / "turntable.vnl").read_text().splitlines()
    (directory / "turntable.vnl").write_text("\n".join(func(lines)) + "\n")


def test_row_count_mismatch(good):
    edit_log(good, lambda lines: lines[:-1])
    expect_error(good, "turntable.vnl", "9 records but captures.png has 10 rows")


def test_row_listed_twice(good):
    edit_log(good, lambda lines: [*lines[:-1], lines[-2]])
    expect_error(good, "turntable.vnl", "row 8 is listed more than once")


def test_row_missing(good):
    edit_log(good, lambda lines: [*lines[:-1], "10 2 -0.9 0 0.5"])
    expect_error(good, "turntable.vnl", "row 9 has no record")


@pytest.mark.parametrize("bad", ["abc", "nan", "inf", "-inf"])
def test_bad_pan(good, bad):
    edit_log(good, lambda lines: [lines[0], f"0 1 {bad} 0 0.5", *lines[2:]])
    expect_error(good, "turntable.vnl", "pan_deg")


def test_missing_reference(good):
    edit_log(
        good,
        lambda lines: [
            ln.replace(" 1 0.5", " 0 0.5") if ln.startswith("2 ") else ln for ln in lines
        ],
    )
    expect_error(good, "turntable.vnl", "stripe 1 has 0 reference captures")


def test_two_references(good):
    edit_log(
        good,
        lambda lines: [
            ln.replace(" 0 0.5", " 1 0.5") if ln.startswith("3 ") else ln for ln in lines
        ],
    )
    expect_error(good, "turntable.vnl", "stripe 1 has 2 reference captures")


def test_missing_column(good):
    edit_log(good, lambda lines: ["# row stripe pan reference tilt_deg", *lines[1:]])
    expect_error(good, "turntable.vnl", "missing column(s) pan_deg")


def write_meta(directory, change):
    meta = yaml.safe_load((directory / "session.yaml").read_text())
    change(meta)
    (directory / "session.yaml").write_text(yaml.safe_dump(meta))


def test_unknown_key(good):
    write_meta(good, lambda m: m.update(lense="6mm"))
    expect_error(good, "session.yaml", "unknown key(s) lense", "extra:")


def test_unknown_nested_key(good):
    write_meta(good, lambda m: m["sensor"].update(pixel_pitch=3.2))
    expect_error(good, "session.yaml", "unknown key(s) pixel_pitch in sensor")


def test_missing_key(good):
    write_meta(good, lambda m: m.pop("turntable"))
    expect_error(good, "session.yaml", "'turntable' is a required property")


def test_mistyped_key(good):
    write_meta(good, lambda m: m["sensor"].update(pixels="1436"))
    expect_error(good, "session.yaml", "sensor.pixels")


def test_extra_is_free_form(good):
    write_meta(good, lambda m: m.update(extra={"rig": {"anything": [1, 2]}}))
    assert load(good).meta["extra"]["rig"]["anything"] == [1, 2]


@pytest.mark.parametrize("text", ["- a\n- b\n", "just a string\n", "", "a: [unclosed\n"])
def test_yaml_not_a_mapping(good, text):
    (good / "session.yaml").write_text(text)
    expect_error(good, "session.yaml")


def test_python_tags_are_not_executed(good):
    (good / "session.yaml").write_text("!!python/object/apply:os.system ['echo hi']\n")
    expect_error(good, "session.yaml", "not valid YAML")


# ---------------------------------------------------------- revision 2 -----


def test_mount_block(good):
    assert load(good).mount is None
    write_meta(good, lambda m: m.update(mount={"id": "rigA-2026.12"}))
    assert load(good).mount == session.Mount("rigA-2026.12")
    prior = {"id": "rigA", "axis_offset_mm": [0.5, 12], "axis_offset_sigma_mm": 3}
    write_meta(good, lambda m: m.update(mount=prior))
    assert load(good).mount == session.Mount("rigA", (0.5, 12.0), (3.0, 3.0))
    write_meta(good, lambda m: m["mount"].update(axis_offset_sigma_mm=[1, 4.5]))
    assert load(good).mount.axis_offset_sigma_mm == (1.0, 4.5)


@pytest.mark.parametrize(
    "mount, fragments",
    [
        ({"id": "rigA", "axis_offset_mm": [0, 12]}, ["axis_offset_mm is given without"]),
        ({"id": "rigA", "axis_offset_sigma_mm": 2}, ["axis_offset_sigma_mm is given without"]),
        ({"id": "rig A"}, ["mount.id", "letters, digits"]),
        ({"id": ".."}, ["mount.id"]),
        ({"axis_offset_mm": [0, 1], "axis_offset_sigma_mm": 1}, ["'id' is a required"]),
        ({"id": "r", "axis_offset_mm": [0], "axis_offset_sigma_mm": 1}, ["axis_offset_mm"]),
        ({"id": "r", "axis_offset_mm": [0, 1], "axis_offset_sigma_mm": 0}, ["sigma", "> 0"]),
        ({"id": "r", "axis_offset_mm": [0, 1], "axis_offset_sigma_mm": [1, 2, 3]}, ["sigma"]),
        ({"id": "r", "offset": 1}, ["unknown key(s) offset in mount"]),
        ({"id": "r", "axis_offset_mm": [0, ".inf"], "axis_offset_sigma_mm": 1}, ["not a finite"]),
    ],
)
def test_bad_mount_block(good, mount, fragments):
    text = yaml.safe_dump({"mount": mount}).replace("'.inf'", ".inf")
    (good / "session.yaml").write_text((good / "session.yaml").read_text() + text)
    expect_error(good, "session.yaml", *fragments)


def flat_rows(level=180, rows=4, width=PIXELS):
    return np.full((rows, width), level, np.uint8)


def test_flat_and_dark_load_and_are_inputs(good):
    (good / "flat.png").write_bytes(session.encode_png(flat_rows()))
    s = load(good)
    assert s.flat_field is not None and s.flat_field.dark_rows == 0
    assert [p.name for p in s.input_files()] == [
        "session.yaml", "captures.png", "turntable.vnl", "flat.png"
    ]  # fmt: skip
    (good / "dark.png").write_bytes(session.encode_png(flat_rows(level=5)))
    s = load(good)
    assert s.flat_field.dark_rows == 4
    assert [p.name for p in s.input_files()][-2:] == ["flat.png", "dark.png"]
    assert np.allclose(s.flat_field.correct(np.full(PIXELS, 5 / 255)), 0.0)
    assert (
        session.load_session_files(
            good / "session.yaml", good / "captures.png", good / "turntable.vnl", flat_field=False
        ).flat_field
        is None
    )


def test_format_1_session_is_read_as_before(good):
    s = load(good)
    assert s.flat_field is None and s.mount is None
    assert s.input_files() == [good / n for n in ("session.yaml", "captures.png", "turntable.vnl")]


def test_flat_of_the_wrong_width_named(good):
    (good / "flat.png").write_bytes(session.encode_png(flat_rows(width=PIXELS + 2)))
    msg = expect_error(good, "flat.png", "width is 66 px", "sensor.pixels: 64")
    assert "flat" in msg.split("Fix:")[1]


def test_dark_without_flat_refused(good):
    (good / "dark.png").write_bytes(session.encode_png(flat_rows(level=5)))
    expect_error(good, "dark.png", "dark.png without flat.png")


def test_flat_may_not_link_out_of_the_data_root(tmp_path, good):
    outside = tmp_path / "flat.png"
    outside.write_bytes(session.encode_png(flat_rows()))
    os.symlink(outside, good / "flat.png")
    with pytest.raises(LinecalError, match="outside the data root"):
        session.load_session(tmp_path / "data", "lensA/s01")


def test_write_session_writes_and_clears_flat_and_dark(tmp_path, good):
    s = load(good)
    out = tmp_path / "copy"
    session.write_session(out, s.meta, s.image, s.turntable, flat=flat_rows(), dark=flat_rows(5))
    assert load(out).flat_field.dark_rows == 4
    session.write_session(out, s.meta, s.image, s.turntable)
    assert not (out / "flat.png").exists() and not (out / "dark.png").exists()
    assert load(out).flat_field is None


def docs_turntable_table() -> dict[str, str]:
    """{column: meaning} of the column table under '### turntable.vnl' in the contract."""
    text = (Path(__file__).resolve().parents[1] / "docs" / "session-format.md").read_text()
    section = text.split("### turntable.vnl", 1)[1].split("\n### ", 1)[0]
    rows = re.findall(r"^\| `(\w+)` \| (.*) \|$", section, re.M)
    return dict(rows)


def test_docs_column_table_matches_the_column_spec():
    """docs/session-format.md lists exactly the declared columns, in order, each with its
    unit and its allowed words; the reader requires exactly the required ones."""
    from linecal import turntable

    table = docs_turntable_table()
    assert list(table) == [c.name for c in turntable.COLUMNS]
    for c in turntable.COLUMNS:
        meaning = table[c.name]
        assert ("degrees" in meaning) == (c.unit == "deg"), (c.name, meaning)
        assert ("integer" in meaning or "0-based" in meaning) == (c.kind == "integer"), c.name
        assert ("finite" in meaning) == (c.kind == "number"), c.name
        assert all(re.search(rf"\b{v}\b", meaning) for v in c.values), c.name
    assert turntable.TURNTABLE_COLUMNS == tuple(c.name for c in turntable.COLUMNS if c.required)


def test_optional_declared_column_parsed_and_missing_allowed(good):
    """A column declared with required=False (revision 3's tilt_deg) is parsed by its kind
    where present and not needed where absent; an undeclared column is carried as text."""
    edit_log(
        good, lambda lines: [f"{line} {'time_s' if line[0] == '#' else '1.5'}" for line in lines]
    )
    assert list(session.read_turntable(good / "turntable.vnl")["time_s"]) == ["1.5"] * 10
    edit_log(good, lambda lines: [line.rsplit(" ", 1)[0] for line in lines])
    table = session.read_turntable(good / "turntable.vnl")
    assert table["tilt_deg"].dtype == float and list(table["tilt_deg"]) == [0.5] * 10
    lines = (good / "turntable.vnl").read_text().splitlines()
    (good / "turntable.vnl").write_text(
        "\n".join(" ".join(line.split()[: 5 if line[0] == "#" else 4]) for line in lines) + "\n"
    )
    assert "tilt_deg" not in session.read_turntable(good / "turntable.vnl")
    lines[3] = lines[3].rsplit(" ", 1)[0] + " level"
    (good / "turntable.vnl").write_text("\n".join(lines) + "\n")
    with pytest.raises(LinecalError, match="line 4: tilt_deg 'level' is not a number"):
        session.read_turntable(good / "turntable.vnl")


@pytest.mark.parametrize("text", ["1_0", "\u0663", "0x10"])
def test_turntable_numbers_are_ascii_decimals(good, text):
    """int() and float() take '1_0' and other scripts' digits: the reader does not."""
    lines = (good / "turntable.vnl").read_text().splitlines()
    fields = lines[2].split()
    lines[2] = " ".join([fields[0], text, *fields[2:]])
    (good / "turntable.vnl").write_text("\n".join(lines) + "\n")
    with pytest.raises(LinecalError, match=f"line 3: stripe {text!r} is not an integer"):
        session.read_turntable(good / "turntable.vnl")


def test_turntable_columns_at_once_read_each_field_as_the_checker_does():
    """A file of good fields is parsed a column at a time (`turntable._parse_valid`): the
    values and types of the field-by-field parse (`turntable._parse`) of every spelling
    the contract allows; a bad, non-finite or beyond-int64 field leaves it to that parse."""
    from linecal import turntable

    spellings = {
        "integer": ["0", "+7", "-3", "007", "9223372036854775807"],
        "flag": ["0", "1", "1", "0", "0"],
        "number": ["1.5", "-.25", "+3.", "1e-3", "12.3456789E+2"],
    }
    present = [(c, i) for i, c in enumerate(turntable.COLUMNS)]
    rows = [
        (n, [spellings["integer" if c.kind == "integer" else c.kind][n] for c, _ in present])
        for n in range(5)
    ]
    fast = turntable._parse_valid(present, rows)
    for column, at in present:
        slow = [turntable._parse(column, fields[at], n, None) for n, fields in rows]
        assert fast[column.name].dtype == column.dtype
        assert fast[column.name].tolist() == slow, column.name
    at = {c.name: i for c, i in present}
    for name, bad in [
        ("pan_deg", "1e999"),
        ("pan_deg", "nan"),
        ("row", "1_0"),
        ("row", "9223372036854775808"),
        ("reference", "2"),
    ]:
        fields = [list(f) for _, f in rows]
        fields[2][at[name]] = bad
        assert turntable._parse_valid(present, list(enumerate(fields))) is None, bad
