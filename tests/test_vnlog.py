"""The vnlog reader's and writer's fast paths give what the field-by-field ones give.

Proves:
- `read_numeric` (one numpy pass for plain decimal records) returns bit for bit
  the arrays, or raises the same LinecalError, as the checking reader
  (`_numeric_slow`), on near-valid texts with awkward fields, comments, blank
  lines, a record before the legend, '-' for empty fields;
- `format_table` (one `%` per record, in blocks of records) writes the text of
  formatting field by field: NaN and infinities as '-', integer, boolean and
  string columns, formats that do not convert exactly one value;
- a gzip vnlog is written the same way every time (mtime 0).
"""

import math

import numpy as np
import pytest
from hypothesis import HealthCheck, given, settings
from hypothesis import strategies as st

from linecal import LinecalError, vnlog

SETTINGS = settings(
    max_examples=300,
    deadline=None,
    suppress_health_check=[HealthCheck.too_slow, HealthCheck.function_scoped_fixture],
)
FIELDS = st.sampled_from(
    [
        "0", "1", "-1", "1.5", "-22.5", "1e3", "1e400", "-", "-0", "5.", "-.5", "1.5e-3",
        "nan", "inf", ".", "1e", "+1", "+-1", "1_0", "0x1", "--", "#", "E5", "\u0663",
    ]
)  # fmt: skip
LEGENDS = st.sampled_from(
    ["# a b c", "# a b c", "# a b c", "## note\n# a b c", "#!/bin/vnl\n# a b c", "# a a c", "#"]
)


@st.composite
def vnl_text(draw):
    lines = [draw(LEGENDS)]
    if draw(st.integers(0, 20)) == 0:
        lines.insert(0, "1 2 3")  # a record before the legend
    plain = st.lists(st.sampled_from(["0", "1", "-1", "1.5", "-22.5", "-", "1e3"]), min_size=3)
    for _ in range(draw(st.integers(0, 8))):
        kind = draw(st.integers(0, 19))
        if kind == 0:
            lines.append(" ".join(draw(st.lists(FIELDS, max_size=5))))
        elif kind == 1:
            lines.append(draw(st.sampled_from(["## comment", "  # indented", "", "  \t"])))
        else:
            lines.append(" ".join(draw(plain)[:3]))
    return "\n".join(lines) + draw(st.sampled_from(["\n", "", "\r\n"]))


def outcome(func, path, columns):
    try:
        return {k: v.tobytes() for k, v in func(path, columns).items()}
    except LinecalError as e:
        return ("error", str(e))


@SETTINGS
@given(text=vnl_text(), columns=st.sampled_from([("a",), ("a", "c"), ("c", "a"), ("b",)]))
def test_fast_reader_is_the_checking_reader(tmp_path, text, columns):
    path = tmp_path / "t.vnl"
    path.write_bytes(text.encode("utf-8"))
    assert outcome(vnlog.read_numeric, path, columns) == outcome(vnlog._numeric_slow, path, columns)


def test_fast_reader_reads_gzip_and_empty_fields(tmp_path):
    text = vnlog.format_table({"row": [1, 2, 3], "u": [1.5, math.nan, -2.25]}, {"u": "%.3f"})
    path = tmp_path / "t.vnl.gz"
    path.write_bytes(vnlog.encode(text, path))
    assert vnlog._numeric_fast(text) is not None  # the one-pass path is taken
    got = vnlog.read_numeric(path, ("u", "row"))
    assert got["row"].tolist() == [1.0, 2.0, 3.0]
    assert got["u"][0] == 1.5 and math.isnan(got["u"][1]) and got["u"][2] == -2.25
    assert vnlog.encode(text, path) == vnlog.encode(text, path)  # deterministic gzip


def test_a_file_read_again_is_its_new_bytes_not_the_kept_parse(tmp_path):
    """read_numeric keeps the parse of the bytes it read (a second stage of the same
    process reading them again): the same numbers, arrays of the caller's own; a file
    rewritten with other bytes is read as it is now; a column it lacks is an error."""
    path = tmp_path / "obs.vnl.gz"
    path.write_bytes(vnlog.encode(vnlog.format_table({"row": [1, 2], "u": [0.5, 1.5]}), path))
    first = vnlog.read_numeric(path, ("u",))
    first["u"][0] = 99.0  # the caller's array: the kept parse is not changed
    again = vnlog.read_numeric(path, ("u", "row"))
    assert again["u"].tolist() == [0.5, 1.5] and again["row"].tolist() == [1.0, 2.0]
    path.write_bytes(vnlog.encode(vnlog.format_table({"row": [1, 2], "u": [0.5, 2.5]}), path))
    assert vnlog.read_numeric(path, ("u",))["u"].tolist() == [0.5, 2.5]
    with pytest.raises(LinecalError, match="missing column"):
        vnlog.read_numeric(path, ("pan_deg",))


def field_by_field(table, formats):
    """format_table's records written one field at a time (the reference)."""
    lines = []
    arrays = {n: np.asarray(v) for n, v in table.items()}
    for i in range(len(next(iter(arrays.values())))):
        out = []
        for n, a in arrays.items():
            fmt = formats.get(n) or ("%d" if a.dtype.kind in "iub" else "%.10g")
            v = a[i]
            if a.dtype.kind == "f":
                out.append("-" if not np.isfinite(v) else fmt % float(v))
            elif a.dtype.kind in "iub":
                out.append(fmt % int(v))
            else:
                out.append(str(v))
        lines.append(" ".join(out))
    return lines


COLUMN = st.one_of(
    st.lists(st.floats(allow_nan=True, allow_infinity=True, width=64), min_size=4, max_size=4),
    st.lists(st.integers(-(2**40), 2**40), min_size=4, max_size=4),
    st.lists(st.booleans(), min_size=4, max_size=4),
    st.lists(st.sampled_from(["ok", "no_root", "x"]), min_size=4, max_size=4),
)
FORMAT = st.sampled_from([None, "%.4f", "%.7f", "%g", "%.3e", "%s", "%5.2f%%", "x%.1f"])


@SETTINGS
@given(columns=st.lists(st.tuples(COLUMN, FORMAT), min_size=1, max_size=4))
def test_row_formatting_is_field_formatting(columns):
    table = {f"c{i}": np.asarray(values) for i, (values, _) in enumerate(columns)}
    formats = {f"c{i}": fmt for i, (_, fmt) in enumerate(columns) if fmt}

    def attempt(func):
        try:
            return func()
        except (TypeError, ValueError, OverflowError) as e:
            return type(e)

    text = attempt(lambda: vnlog.format_table(table, formats, ["note"]))
    expected = attempt(lambda: field_by_field(table, formats))
    if isinstance(text, str):
        lines = text.splitlines()
        assert lines[:2] == ["## note", "# " + " ".join(table)]
        assert lines[2:] == expected
    else:
        assert text == expected


def test_formats_that_do_not_take_one_value():
    table = {"a": np.array([1.0, 2.0]), "b": np.array([3, 4])}
    text = vnlog.format_table(table, {"a": "%.1f%%", "b": "%d"})
    assert text.splitlines()[1:] == ["1.0% 3", "2.0% 4"]
    assert not vnlog._one_field("%*d") and not vnlog._one_field("%d %d")
    assert vnlog._one_field("%5.2f%%")


def test_records_are_formatted_in_blocks(monkeypatch):
    table = {"i": np.arange(10), "x": np.r_[np.linspace(0, 1, 9), np.nan]}
    whole = vnlog.format_table(table, {"x": "%.3f"})
    monkeypatch.setattr(vnlog, "_FORMAT_BLOCK", 3)
    assert vnlog.format_table(table, {"x": "%.3f"}) == whole
    assert whole.splitlines()[1:] == field_by_field(table, {"x": "%.3f"})
