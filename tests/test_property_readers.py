"""Property: any bytes given to the session readers give a result or a LinecalError.

Also: any flat / dark samples give a FlatField whose gain is finite and
positive, or a LinecalError.

Raw bytes rarely get past the first check, so most examples are built from
near-valid pieces (a legend, records, YAML keys) with awkward values mixed in.

The examples they found (integers beyond int64, a non-string nested key,
YAML nested thousands deep) are pinned as regression tests at the end.
"""

import atexit
import shutil
import tempfile
from pathlib import Path

import numpy as np
import pytest
import yaml
from hypothesis import HealthCheck, given, settings
from hypothesis import strategies as st

from linecal import LinecalError, session, vnlog
from linecal.flatfield import FlatField

SETTINGS = settings(
    max_examples=200,
    deadline=None,
    suppress_health_check=[HealthCheck.too_slow, HealthCheck.function_scoped_fixture],
)

TOKENS = st.sampled_from(
    [
        "0", "1", "2", "-1", "00", "1.5", "-22.5", "1e3", "1e400", "nan", "inf", "-", "#", "##",
        "0x10", "1_0", "\u0663", "99999999999999999999", "-9223372036854775809", "row",
        "stripe", "pan_deg", "reference", "tilt_deg", "", "\t", "\x00", "é",
    ]
)  # fmt: skip
LEGENDS = st.sampled_from(
    [
        "# row stripe pan_deg reference",
        "# row stripe pan_deg reference tilt_deg",
        "# stripe row reference pan_deg",
        "# row row stripe",
        "#",
        "#!/usr/bin/vnl",
        "## comment",
        "",
    ]
)


FIELDS = st.one_of(st.integers(-1, 4).map(str), TOKENS.filter(lambda t: t.strip()))


@st.composite
def vnl_text(draw):
    """A legend, then records mostly with one field per column, sometimes an odd line."""
    legend = draw(LEGENDS)
    width = max(len(legend.split()) - 1, 1)
    lines = [legend]
    for _ in range(draw(st.integers(0, 8))):
        if draw(st.integers(0, 7)) == 0:
            lines.append(" ".join(draw(st.lists(TOKENS, max_size=6))))
        else:
            lines.append(" ".join(draw(st.lists(FIELDS, min_size=width, max_size=width))))
    return "\n".join(lines) + draw(st.sampled_from(["\n", "", "\r\n"]))


VNL_BYTES = st.one_of(
    st.binary(max_size=400),
    vnl_text().map(lambda t: t.encode("utf-8", "surrogatepass")),
    st.text(max_size=300).map(lambda t: t.encode("utf-8", "surrogatepass")),
)

GOOD_META = {
    "format": 1,
    "lens": "6mm",
    "session": "s01",
    "nominal_focal_length_mm": 6.0,
    "sensor": {"pixels": 1436, "pixel_pitch_um": 3.2, "image_center_px": 717.5},
    "turntable": {"step_deg": 0.0129, "accuracy_deg": 0.0005},
    "board": {"stripe_height_mm": 5, "segment_lengths_mm": [10, 20], "distance_mm": 600},
    "source": "synthetic",
    "captured": "2017-03-01",
    "notes": "",
    "mount": {"id": "rigA", "axis_offset_mm": [0.0, 12.0], "axis_offset_sigma_mm": 3.0},
    "extra": {},
}
SCALARS = st.one_of(
    st.none(),
    st.booleans(),
    st.integers(min_value=-(2**70), max_value=2**70),
    st.floats(allow_nan=True, allow_infinity=True),
    st.text(max_size=8),
    st.sampled_from(["2017-02-30", "2017-03-01", ".nan", "-.inf", "0x1F", "1e400", "~"]),
)
VALUES = st.recursive(
    SCALARS,
    lambda inner: st.one_of(
        st.lists(inner, max_size=3),
        st.dictionaries(st.one_of(st.text(max_size=6), st.integers(0, 3)), inner, max_size=3),
    ),
    max_leaves=6,
)
KEYS = st.sampled_from(
    [
        *("format", "lens", "sensor", "pixels", "pixel_pitch_um", "image_center_px"),
        *("turntable", "step_deg", "board", "layout_mm", "source", "captured", "extra"),
        *("mount", "id", "axis_offset_mm", "axis_offset_sigma_mm"),
        *("typo", 1, None, True),
    ]
)


@st.composite
def session_yaml_bytes(draw):
    kind = draw(st.integers(0, 4))
    if kind == 0:
        return draw(st.binary(max_size=300))
    if kind == 1:
        return draw(st.text(max_size=200)).encode("utf-8", "surrogatepass")
    if kind == 4:  # nesting: flow or block collections, some deep
        depth = draw(st.one_of(st.integers(1, 20), st.integers(20, 5000)))
        opener, closer = draw(st.sampled_from([("[", "]"), ("{a: ", "}"), ("- ", "")]))
        return (opener * depth + "1" + closer * draw(st.integers(0, depth))).encode()
    meta = {k: (dict(v) if isinstance(v, dict) else v) for k, v in GOOD_META.items()}
    for _ in range(draw(st.integers(1, 4))):
        where = draw(st.sampled_from([None, "sensor", "turntable", "board", "mount", "extra"]))
        target = meta if where is None or not isinstance(meta.get(where), dict) else meta[where]
        key = draw(KEYS)
        if draw(st.booleans()) and target:
            target.pop(draw(st.sampled_from(sorted(target, key=str))), None)
        target[key] = draw(VALUES)
    text = yaml.safe_dump(meta, allow_unicode=True)
    if kind == 3:  # a splice of bytes into otherwise good YAML
        cut = draw(st.integers(0, len(text)))
        text = text[:cut] + draw(st.text(max_size=10)) + text[cut:]
    return text.encode("utf-8", "surrogatepass")


_WORK = Path(tempfile.mkdtemp(prefix="linecal-prop-"))
atexit.register(shutil.rmtree, _WORK, ignore_errors=True)


def write(data: bytes, name: str) -> Path:
    """`data` as the file `name` (one scratch folder, each example overwrites it)."""
    p = _WORK / name
    p.write_bytes(data)
    return p


@SETTINGS
@given(VNL_BYTES)
def test_vnlog_read_gives_a_table_or_a_linecal_error(data):
    p = write(data, "table.vnl")
    try:
        columns, rows, _ = vnlog.read(p)
    except LinecalError:
        return
    assert columns and all(len(f) == len(columns) for _, f in rows)


@SETTINGS
@given(VNL_BYTES, st.one_of(st.none(), st.integers(0, 4)))
def test_read_turntable_gives_a_table_or_a_linecal_error(data, captures):
    p = write(data, "turntable.vnl")
    try:
        t = session.read_turntable(p, captures=captures)
    except LinecalError:
        return
    n = len(t["row"])
    assert n > 0 and np.array_equal(t["row"], np.arange(n))
    assert np.isfinite(t["pan_deg"]).all()


@SETTINGS
@given(session_yaml_bytes())
def test_read_session_meta_gives_a_mapping_or_a_linecal_error(data):
    p = write(data, "session.yaml")
    try:
        meta = session.read_session_meta(p)
    except LinecalError:
        return
    assert isinstance(meta, dict) and meta["format"] == 1
    assert 0 <= meta["sensor"]["image_center_px"] <= meta["sensor"]["pixels"] - 1
    mount = session.Mount.from_meta(meta)
    if mount is not None and mount.axis_offset_mm is not None:
        assert all(np.isfinite(mount.axis_offset_mm)) and min(mount.axis_offset_sigma_mm) > 0


def samples(shape_rows):
    """uint8 samples: levels with a pattern (flat-like, striped, noisy) or raw draws."""
    pattern = st.sampled_from(["flat", "steps", "noise", "raw"])
    return st.tuples(pattern, st.integers(0, 255), st.integers(1, shape_rows), st.integers(0, 9))


def make_samples(kind, level, rows, seed, pixels=48):
    rng = np.random.default_rng(seed)
    base = np.full((rows, pixels), float(level))
    if kind == "steps":
        base *= np.where(np.arange(pixels) // 6 % 2, 1.0, 0.1)
    if kind == "noise":
        base *= 1 + rng.normal(0, 0.2, (rows, pixels))
    if kind == "raw":
        base = rng.integers(0, 256, (rows, pixels))
    return np.clip(np.rint(base), 0, 255).astype(np.uint8)


@SETTINGS
@given(samples(4), st.one_of(st.none(), samples(4)))
def test_flat_field_gives_a_correction_or_a_linecal_error(flat, dark):
    try:
        ff = FlatField.from_samples(
            make_samples(*flat), None if dark is None else make_samples(*dark)
        )
    except LinecalError:
        return
    assert np.all(np.isfinite(ff.gain)) and np.all(ff.gain > 0)
    assert np.all(np.isfinite(ff.correct(np.full(48, 0.5))))


# ------------------------------- examples the property tests found, pinned -----

VALID_TOP = (
    "format: 1\nlens: 6mm\nsession: s01\nnominal_focal_length_mm: 6\nsource: measured\n"
    "turntable: {step_deg: 0.01}\n"
)


def test_the_valid_top_is_valid():
    meta = session.read_session_meta(
        write((VALID_TOP + "sensor: {pixels: 64, pixel_pitch_um: 3.2}\n").encode(), "session.yaml")
    )
    assert meta["sensor"]["image_center_px"] == 31.5


@pytest.mark.parametrize("record", ["99999999999999999999 1 0 1", "0 -9223372036854775809 0 1"])
def test_turntable_huge_integer(record):
    p = write(f"# row stripe pan_deg reference\n{record}\n".encode(), "turntable.vnl")
    with pytest.raises(LinecalError):
        session.read_turntable(p, captures=None)


def test_session_yaml_nested_non_string_key():
    text = VALID_TOP + "sensor: {pixels: 64, pixel_pitch_um: 3.2, 1: x}\n"
    with pytest.raises(LinecalError):
        session.read_session_meta(write(text.encode(), "session.yaml"))


@pytest.mark.parametrize("text", ["[" * 5000, "- " * 1000 + "1"])
def test_session_yaml_deep_nesting(text):
    with pytest.raises(LinecalError):
        session.read_session_meta(write(text.encode(), "session.yaml"))
