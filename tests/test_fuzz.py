"""Fuzz: hostile bytes to every reader of a user's files give a result or a LinecalError.

Over session.yaml (aliases, anchors, merge keys, duplicate keys, tags, dates and
underscored numbers mixed into near-valid metadata), turntable.vnl, the PNG header
(chunks of any length, order and CRC, any IHDR) and the importer's CSV log. Each
example runs under a bound: an alarm after EXAMPLE_SECONDS (a hang fails the test
instead of stopping the suite) and Python's traced memory (tracemalloc, which numpy's
arrays report to) below EXAMPLE_MB at its peak. test_property_readers.py has the
plain-bytes properties of the same readers; this adds the hostile constructions.
"""

from __future__ import annotations

import contextlib
import signal
import struct
import tempfile
import tracemalloc
import zlib
from pathlib import Path

import numpy as np
import pytest
from hypothesis import HealthCheck, given, settings
from hypothesis import strategies as st

from linecal import LinecalError, importer, pngfile, safeyaml, session

EXAMPLE_SECONDS = 5
EXAMPLE_MB = 200
SETTINGS = settings(
    max_examples=150,
    deadline=None,  # the alarm below bounds each example, hangs included
    suppress_health_check=[HealthCheck.too_slow],
    database=None,
)


class Overrun(Exception):
    """An example ran past EXAMPLE_SECONDS."""


@contextlib.contextmanager
def bounded(seconds: float = EXAMPLE_SECONDS):
    """Fail an example that runs past `seconds` or traces over EXAMPLE_MB."""

    def alarm(signum, frame):
        raise Overrun(f"over {seconds} s")

    previous = signal.signal(signal.SIGALRM, alarm)
    signal.setitimer(signal.ITIMER_REAL, seconds)
    tracemalloc.start()
    try:
        yield
    finally:
        signal.setitimer(signal.ITIMER_REAL, 0)
        signal.signal(signal.SIGALRM, previous)
        peak = tracemalloc.get_traced_memory()[1]
        tracemalloc.stop()
    assert peak < EXAMPLE_MB * 2**20, f"traced {peak / 2**20:.0f} MB at the peak"


def outcome(func, *args, **kwargs):
    """func's result, or None for a LinecalError; anything else fails the example."""
    with bounded():
        try:
            return func(*args, **kwargs)
        except LinecalError as e:
            assert e.problem and e.fix
            return None


def test_the_bound_catches_a_hang_and_an_allocation():
    import time

    with pytest.raises(Overrun):
        with bounded(0.2):
            time.sleep(2)
    with pytest.raises(AssertionError, match="traced"):
        with bounded():
            np.ones(EXAMPLE_MB * 2**20 // 8 + 2**20)


_WORK = Path(tempfile.mkdtemp(prefix="linecal-fuzz-"))


def write(data: bytes, name: str) -> Path:
    p = _WORK / name
    p.write_bytes(data)
    return p


# ------------------------------------------------------------ session.yaml -----

VALID = (
    "format: 1\nlens: 6mm\nsession: s01\nnominal_focal_length_mm: 6.0\nsource: measured\n"
    "sensor: {pixels: 64, pixel_pitch_um: 3.2}\nturntable: {step_deg: 0.0129}\n"
    "captured: 2017-03-01\n"
)
YAML_PIECES = st.sampled_from(
    [
        "a: &a [1, 2, 3]\n",
        "b: [*a, *a, *a, *a]\n",
        "c: &c {x: *a, y: *a}\n",
        "d: [*c, *c, *c, *c, *c, *c]\n",
        "e: {<<: *c, z: 1}\n",
        "f: *undefined\n",
        "g: &g [*g]\n",
        "lens: 8mm\n",
        "nominal_focal_length_mm: 1_6.0\n",
        "captured: 2017-02-30\n",
        "h: !!python/object:os.system [ls]\n",
        "i: !!binary aGVsbG8=\n",
        "j: 0x1F\n",
        "k: 1:20\n",
        "l: .nan\n",
        "m: ~\n",
        "\ufeffn: 1\n",
        "o: 'unterminated\n",
        "p: [" * 60 + "]" * 60 + "\n",
        "q: {a: 1, a: 2}\n",
        "? [complex, key]\n: 1\n",
        "r: !!set {a, b}\n",
        "s: !!timestamp 2017-03-01T10:00:00Z\n",
        "t: &t 1\nu: [*t, *t, *t, *t, *t, *t, *t, *t, *t, *t, *t, *t]\n",
    ]
)


@st.composite
def hostile_yaml(draw) -> bytes:
    """Valid session.yaml with hostile pieces under `extra:` or at the top, or alone."""
    pieces = draw(st.lists(YAML_PIECES, min_size=1, max_size=8))
    where = draw(st.sampled_from(["extra", "top", "alone"]))
    if where == "extra":
        text = VALID + "extra:\n" + "".join("  " + p.replace("\n", "\n  ") for p in pieces)
    elif where == "top":
        text = VALID + "".join(pieces)
    else:
        text = "".join(pieces)
    return text.rstrip(" ").encode("utf-8")


def alias_levels(levels: int, width: int) -> bytes:
    lines = [f"l0: &l0 [{', '.join(['x'] * width)}]"]
    lines += [f"l{i}: &l{i} [{', '.join([f'*l{i - 1}'] * width)}]" for i in range(1, levels)]
    return (VALID + "extra:\n" + "".join(f"  {line}\n" for line in lines)).encode()


@SETTINGS
@given(hostile_yaml())
def test_session_yaml(data):
    meta = outcome(session.read_session_meta, write(data, "session.yaml"))
    if meta is not None:
        assert meta["format"] == 1 and isinstance(meta["sensor"]["pixels"], int)


@SETTINGS
@given(st.integers(1, 12), st.integers(1, 12))
def test_alias_nesting(levels, width):
    """Refused exactly when the aliases are too many or add too many nodes."""
    meta = outcome(session.read_session_meta, write(alias_levels(levels, width), "session.yaml"))
    size, added = 1 + width, 0  # level 0: a list of `width` scalars
    for _ in range(1, levels):
        added += width * size  # each alias repeats the level below, whole
        size = 1 + width * size
    aliases = (levels - 1) * width
    refused = aliases > safeyaml.MAX_ALIASES or added > safeyaml.MAX_ALIAS_NODES
    assert (meta is None) == refused, (levels, width, aliases, added)


@SETTINGS
@given(hostile_yaml())
def test_result_yaml_by_libyaml(data):
    """The results' reader (libyaml) gives what the Python parser gives, or refuses."""
    p = write(data, "calibration.yaml")
    by_c = outcome(safeyaml.read_result_yaml, p)
    by_python = outcome(safeyaml.read_yaml_mapping, p)
    assert by_c == by_python


# ----------------------------------------------------------- turntable.vnl -----

VNL_FIELDS = st.sampled_from(
    [
        *("0", "1", "2", "3", "-1", "1.5", "1e3", "1e400", "nan", "-inf", "+2", ".5"),
        *("1_0", "\u0663", "0x10", "99999999999999999999", "-", "#", "\x00", "\ufeff"),
    ]
)


@st.composite
def hostile_vnl(draw) -> bytes:
    legend = draw(
        st.sampled_from(
            [
                "# row stripe pan_deg reference",
                "# row stripe pan_deg reference tilt_deg",
                "# reference pan_deg stripe row",
                "\ufeff# row stripe pan_deg reference",
                "# row row stripe pan_deg",
            ]
        )
    )
    width = len(legend.split()) - 1
    n = draw(st.integers(0, 12))
    lines = [legend]
    for r in range(n):
        fields = [str(r), str(r // 4), f"{0.01 * r:.3f}", str(int(r % 4 == 0))][:width]
        fields += ["0.5"] * (width - len(fields))
        for _ in range(draw(st.integers(0, 2))):
            fields[draw(st.integers(0, width - 1))] = draw(VNL_FIELDS)
        lines.append(" ".join(fields))
    return ("\n".join(lines) + "\n").encode("utf-8")


@SETTINGS
@given(hostile_vnl(), st.one_of(st.none(), st.integers(0, 12)))
def test_turntable_vnl(data, captures):
    table = outcome(session.read_turntable, write(data, "turntable.vnl"), captures=captures)
    if table is not None:
        n = len(table["row"])
        assert np.array_equal(table["row"], np.arange(n)) and np.isfinite(table["pan_deg"]).all()
        assert captures is None or n == captures


# --------------------------------------------------------------- PNG header -----


def chunk(ctype: bytes, body: bytes, good_crc: bool = True) -> bytes:
    crc = zlib.crc32(ctype + body) ^ (0 if good_crc else 1)
    return struct.pack(">I", len(body)) + ctype + body + struct.pack(">I", crc)


@st.composite
def hostile_png(draw) -> tuple[bytes, int]:
    """(PNG bytes, sensor.pixels): any IHDR, chunks in any order, lengths that lie."""
    width = draw(st.one_of(st.integers(0, 80), st.sampled_from([2**31 - 1, 2**32 - 1])))
    height = draw(st.one_of(st.integers(0, 40), st.sampled_from([747_000, 2**31 - 1])))
    rows = height if height <= 40 and draw(st.integers(0, 2)) else draw(st.integers(0, 40))
    depth = draw(st.sampled_from([8, 8, 16, 1, 3]))
    colour = draw(st.sampled_from([0, 0, 0, 0, 0, 2, 4, 6]))
    ihdr = struct.pack(">IIBBBBB", width, height, depth, colour, 0, 0, 0)
    if draw(st.integers(0, 5)) == 0:
        ihdr = ihdr[: draw(st.integers(0, 13))]
    samples = np.full((rows, max(min(width, 80), 1) * (2 if depth == 16 else 1) + 1), 7, np.uint8)
    samples[:, 0] = 0  # filter byte: none
    idat = zlib.compress(samples.tobytes()) if draw(st.booleans()) else draw(st.binary(max_size=60))
    parts = [
        chunk(b"IHDR", ihdr, draw(st.integers(0, 9)) > 0),
        chunk(b"IDAT", idat, draw(st.integers(0, 9)) > 0),
        chunk(b"IEND", b""),
    ]
    if draw(st.integers(0, 5)) == 0:
        parts = draw(st.permutations(parts))
    data = b"\x89PNG\r\n\x1a\n" + b"".join(parts)
    if draw(st.integers(0, 3)) == 0:  # a lying chunk length or a cut
        at = draw(st.integers(8, len(data)))
        data = data[:at] + (
            struct.pack(">I", draw(st.integers(0, 2**32 - 1))) if draw(st.booleans()) else b""
        )
    pixels = width if draw(st.integers(0, 3)) else draw(st.integers(1, 80))
    return data, pixels


@SETTINGS
@given(hostile_png())
def test_png_header_and_decoding(case):
    data, pixels = case
    p = write(data, "captures.png")
    header = outcome(pngfile.check_header, p, pixels)
    if header is not None:
        assert header.width == pixels and header.height > 0
        image = outcome(pngfile.decode, p, header)
        if image is not None:
            assert image.shape == (header.height, pixels)


# ---------------------------------------------------------- importer's CSV -----

CSV_FIELDS = st.sampled_from(
    [
        *("0", "1", "2", "1.5", "1e30", "-1e30", "inf", "nan", "yes", "no", "", '"', '""'),
        *('"a,b"', "2026-12-01T10:15:02.125", "2026-13-01", "1_0", "\ufeff", "x" * 70),
    ]
)


@st.composite
def hostile_csv(draw) -> bytes:
    delimiter = draw(st.sampled_from([",", ";", "\t", " "]))
    header = draw(
        st.sampled_from(
            [["t", "pan", "stripe", "ref"], ["pan", "pan", "stripe"], ["t", "", "stripe", "ref"]]
        )
    )
    lines = [delimiter.join(header)]
    for k in range(draw(st.integers(0, 10))):
        fields = [str(k), f"{0.01 * k:.3f}", "1", str(int(k == 0))][: len(header)]
        for _ in range(draw(st.integers(0, 2))):
            fields[draw(st.integers(0, len(fields) - 1))] = draw(CSV_FIELDS)
        if draw(st.integers(0, 9)) == 0:
            fields.append("x" * draw(st.sampled_from([10, 131_073])))
        lines.append(delimiter.join(fields))
    bom = "\ufeff" if draw(st.booleans()) else ""
    return (bom + "\n".join(lines) + "\n").encode("utf-8")


def import_log(path: Path):
    """The importer's log reading and its per-column parsing, on every record."""
    log = importer.read_log(path)
    rec = np.arange(len(log.records))
    columns = importer.LogColumns(pan="pan", stripe="stripe", reference="ref")
    table = importer.turntable_of(log, importer.Matching("order", rec), columns)
    values, lines = log.column("t", "--time-column")
    times = importer.parse_times(values, 1.0, path, lines, "time")
    return table, times


@SETTINGS
@given(hostile_csv())
def test_importer_csv(data):
    result = outcome(import_log, write(data, "motion.csv"))
    if result is not None:
        table, times = result
        assert np.isfinite(table["pan_deg"]).all() and np.isfinite(times).all()
        assert table["stripe"].dtype == np.int64
