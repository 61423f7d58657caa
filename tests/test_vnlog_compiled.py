"""The compiled vnlog writer and reader (linecal._vnlog_kernels) give Python's text and
values.

Proves, against Python's own printf and float() (independent of linecal's code):
- `%d`, `%.Nf` and `%.Ng` (whole numbers) records written by the kernel are the bytes
  of `fmt % value` field by field, on random doubles of every magnitude, exact ties
  of the rounding (0.125 as %.2f), values one ulp from a tie, -0.0, negatives that
  round to zero, NaN and infinities ('-'), values too large for the fast path, and
  int64 extremes;
- records read by the kernel are float(field) bit for bit (the sign of -0.0 too), on
  random decimal fields of up to 15 significant digits with exponents; anything it
  cannot read exactly (16+ digits, a huge exponent, another width, a stray byte,
  CRLF) comes back through numpy's reader or the checking reader with the values or
  the error they give;
- the choice of path: tables below the size thresholds, and those of a process without
  numba, go through Python (the text is the same either way).
"""

import math
import sys

import numba  # noqa: F401  (loaded: the compiled paths are taken)
import numpy as np
import pytest
from hypothesis import HealthCheck, given, settings
from hypothesis import strategies as st

from linecal import LinecalError, vnlog

SETTINGS = settings(
    max_examples=200,
    deadline=None,
    suppress_health_check=[HealthCheck.too_slow, HealthCheck.function_scoped_fixture],
)


@pytest.fixture
def compiled(monkeypatch):
    """Every table through the kernels, however small."""
    monkeypatch.setattr(vnlog, "_COMPILED_MIN_ROWS", 1)
    monkeypatch.setattr(vnlog, "_COMPILED_MIN_CHARS", 1)


def printf_records(columns, formats):
    """Python's printf of each record, field by field ('-' for a non-finite float)."""
    lines = []
    for i in range(len(columns[0])):
        fields = []
        for a, fmt in zip(columns, formats, strict=True):
            v = a[i]
            if a.dtype.kind == "f":
                fields.append("-" if not math.isfinite(v) else fmt % float(v))
            else:
                fields.append(fmt % int(v))
        lines.append(" ".join(fields))
    return lines


def awkward_doubles(rng, n):
    """Doubles of every magnitude, ties of %.Nf rounding and their neighbours."""
    ties = np.array([0.5, 1.5, 2.5, 0.125, 0.375, 0.0625, 2.675, 1.005, 5e-5, 0.00015])
    parts = [
        rng.normal(0, 1, n),
        rng.normal(0, 1e4, n) * rng.choice([1e-9, 1e-3, 1, 1e6], n),
        rng.choice(ties, n) * rng.choice([1, -1, 10, 100], n),
        np.nextafter(rng.choice(ties, n), rng.choice([-np.inf, np.inf], n)),
        np.round(rng.uniform(-500, 500, n), 4) + rng.choice([0.0, 5e-5, 5e-6], n),
        rng.choice([0.0, -0.0, -1e-12, 1e-300, 5e-324, 1e15, -3e16, 1e300, np.nan, np.inf], n),
    ]
    return rng.permutation(np.concatenate(parts))


@pytest.mark.parametrize("decimals", [0, 1, 2, 4, 7, 10, 15])
def test_fixed_point_records_are_python_printf(compiled, decimals):
    rng = np.random.default_rng(decimals)
    x = awkward_doubles(rng, 3000)
    ints = rng.integers(-(2**62), 2**62, x.size)
    ints[:3] = [np.iinfo(np.int64).min, np.iinfo(np.int64).max, 0]
    flags = rng.random(x.size) < 0.5
    fmt = f"%.{decimals}f"
    table = {"i": ints, "x": x, "flag": flags, "y": -x[::-1].copy()}
    text = vnlog.format_table(table, {"x": fmt, "y": fmt}, ["made here"])
    lines = text.splitlines()
    assert lines[:2] == ["## made here", "# i x flag y"]
    assert lines[2:] == printf_records([ints, x, flags, table["y"]], ["%d", fmt, "%d", fmt])
    assert text.endswith("\n")


@pytest.mark.parametrize("digits", [1, 3, 10, 15])
def test_whole_numbers_in_g_format_are_python_printf(compiled, digits):
    """%.Ng of pixel indices kept as floats: whole numbers below 10^N as their digits,
    anything else (fractions, 10^N and above, -0.0 as '-0') as Python writes it."""
    rng = np.random.default_rng(digits)
    x = np.concatenate(
        [
            rng.integers(-2000, 2000, 500).astype(float),
            [0.0, -0.0, 10.0**digits, 10.0**digits - 1, -(10.0**digits), 0.5, 1e-7, 2.0**60],
            rng.normal(0, 1e6, 100),
            [np.nan, np.inf],
        ]
    )
    fmt = f"%.{digits}g"
    text = vnlog.format_table({"x": x}, {"x": fmt})
    assert vnlog._compiled_plan([fmt], [x])[0].tolist() == [2]
    assert text.splitlines()[1:] == printf_records([x], [fmt])


def test_an_observation_table_needs_python_for_no_record(compiled, monkeypatch):
    """Columns as observations.vnl.gz has them (%d, %.Nf, whole pixels as %.10g): the
    kernel writes every record itself (a record left to Python would still be right,
    only slow)."""
    left = []
    monkeypatch.setattr(vnlog, "_format_fields", lambda *a: left.append(a) or "")
    rng = np.random.default_rng(8)
    u = rng.uniform(0, 1436, 5000)
    table = {
        "row": np.arange(5000),
        "pan_deg": rng.integers(-3000, 3000, 5000) * 0.0129,
        "u_px": u,
        "u_pixel_px": np.round(u),
        "polarity": rng.choice([-1, 1], 5000),
        "fit_rms": rng.uniform(0, 0.01, 5000),
    }
    formats = {"pan_deg": "%.7f", "u_px": "%.4f", "fit_rms": "%.5f"}
    text = vnlog.format_table(table, formats)
    assert left == []
    cols = list(table.values())
    fmts = ["%d", "%.7f", "%.4f", "%.10g", "%d", "%.5f"]
    assert text.splitlines()[1:] == printf_records(cols, fmts)


@SETTINGS
@given(
    values=st.lists(st.floats(allow_nan=True, allow_infinity=True, width=64), min_size=1),
    decimals=st.integers(0, 15),
)
def test_any_double_is_written_as_python_writes_it(compiled, values, decimals):
    x = np.array(values)
    fmt = f"%.{decimals}f"
    text = vnlog.format_table({"x": x}, {"x": fmt})
    assert text.splitlines()[1:] == printf_records([x], [fmt])


def test_blocks_and_other_formats(compiled, monkeypatch):
    """Blocks of records join seamlessly; a column in another format (or a float column
    as %d) sends the whole table through Python, with the same text."""
    monkeypatch.setattr(vnlog, "_FORMAT_BLOCK", 7)
    x = np.r_[np.linspace(-1, 1, 30), 0.125, np.nan]
    table = {"i": np.arange(x.size), "x": x}
    text = vnlog.format_table(table, {"x": "%.2f"})
    assert text.splitlines()[1:] == printf_records([table["i"], x], ["%d", "%.2f"])
    assert vnlog._compiled_plan(["%d", "%.3e"], [table["i"], x]) is None
    assert vnlog._compiled_plan(["%d", "%d"], [table["i"], x]) is None
    assert vnlog._compiled_plan(["%d", "%.16f"], [table["i"], x]) is None
    assert vnlog._compiled_plan(["%d", "%.4f"], [table["i"], x]) is not None


def test_small_tables_and_processes_without_numba_stay_in_python(monkeypatch):
    assert not vnlog._compiled_pays(False, False)
    assert vnlog._compiled_pays(True, False)  # numba is loaded in this process
    monkeypatch.delitem(sys.modules, "numba")
    assert not vnlog._compiled_pays(True, False)
    assert vnlog._compiled_pays(True, True)  # huge: loading numba pays


DIGITS = st.text(alphabet="0123456789", min_size=1, max_size=9)


@st.composite
def decimal_field(draw):
    sign = draw(st.sampled_from(["", "-", "+"]))
    whole = draw(st.one_of(st.just(""), DIGITS))
    frac = draw(st.one_of(st.just(""), DIGITS))
    point = "." if frac or draw(st.booleans()) else ""
    if not (whole or frac):
        whole = "0"
    exp = draw(st.one_of(st.just(""), st.integers(-30, 30).map(lambda e: f"e{e}")))
    return f"{sign}{whole}{point}{frac}{exp}"


@SETTINGS
@given(fields=st.lists(st.lists(decimal_field(), min_size=3, max_size=3), min_size=1))
def test_decimal_records_are_read_as_python_floats(compiled, fields):
    text = "## note\n# a b c\n" + "\n".join(" ".join(r) for r in fields) + "\n"
    table = vnlog._numeric_fast(text)
    expected = np.array([[float(f) for f in r] for r in fields])
    for j, c in enumerate("abc"):
        assert table[c].tobytes() == expected[:, j].tobytes()


def test_the_kernel_reads_what_it_can_and_says_when_it_cannot():
    from linecal import _vnlog_kernels as kernels

    def parse(text):
        buf = np.frombuffer(text.encode(), np.uint8)
        out, rows, ok = kernels.parse_records(buf, 2, np.empty((1, 2)))
        return (out[:rows].tolist() if ok else None), ok

    got, ok = parse("1 2\n\n  \t\n# c\n-0.5 -\n3e2 .25")
    assert ok and got[:1] == [[1.0, 2.0]] and got[1][0] == -0.5 and math.isnan(got[1][1])
    assert got[2] == [300.0, 0.25]
    for bad in [
        "1 2 3\n",  # another width
        "1\n",
        "1 2\r\n",  # CRLF: Python splits lines there too
        "1234567890123456 1\n",  # 16 significant digits
        "1e400 1\n",
        "1e 2\n",
        "nan 1\n",
        "+ 1\n",
        ". 1\n",
        "1_0 2\n",
        "# a\x0cb\n1 2\n",  # a form feed in a comment: a line break for splitlines
    ]:
        assert parse(bad) == (None, False), bad


@pytest.mark.parametrize(
    "text",
    [
        "# a b\n1 2\n3\n",  # a short record: the checking reader's error
        "# a b\n1 2\r\n3 4\r\n",
        "# a b\n1 2\n0.12345678901234567 4\n",
        "1 2\n# a b\n3 4\n",  # a record before the legend
        "# a a\n1 2\n",
        "## only comments\n",
        "# a b\n1 x\n",
    ],
)
def test_what_the_kernel_leaves_is_read_as_before(compiled, tmp_path, text):
    path = tmp_path / "t.vnl"
    path.write_bytes(text.encode())

    def outcome(func):
        try:
            return {k: v.tobytes() for k, v in func(path, ("a", "b")).items()}
        except LinecalError as e:
            return str(e)

    assert outcome(vnlog.read_numeric) == outcome(vnlog._numeric_slow)


def test_a_large_observation_table_round_trips(tmp_path):
    """At the default thresholds, a 240k-record table like observations.vnl.gz: written
    and read by the kernels, the text is Python's and the values are its floats."""
    rng = np.random.default_rng(3)
    n = 240_000
    table = {
        "row": rng.integers(0, 9000, n),
        "pan_deg": rng.uniform(-30, 30, n),
        "u_px": rng.uniform(0, 1436, n),
        "polarity": rng.choice([-1, 1], n),
    }
    formats = {"pan_deg": "%.7f", "u_px": "%.4f"}
    text = vnlog.format_table(table, formats)
    sample = rng.integers(0, n, 2000)
    lines = text.splitlines()
    cols = [table[c] for c in table]
    assert [lines[1 + i] for i in sample] == printf_records(
        [a[sample] for a in cols], ["%d", "%.7f", "%.4f", "%d"]
    )
    path = tmp_path / "observations.vnl.gz"
    path.write_bytes(vnlog.encode(text, path))
    got = vnlog.read_numeric(path, ("pan_deg", "u_px"))
    expected = [float(line.split()[2]) for line in (lines[1 + i] for i in sample)]
    assert got["u_px"][sample].tolist() == expected
