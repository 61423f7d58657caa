"""Import a rig's own files as a session directory (docs/session-format.md).

    request = ImportRequest(
        captures=Path("rig/frames"),            # one image per capture (PNG/TIFF), or one image
        log=Path("rig/motion.csv"),             # the motion controller's CSV log
        samples=SampleFormat(bits=12),          # 12-bit samples, LSB-aligned in 16-bit TIFFs
        columns=LogColumns(pan="Axis1", stripe="Line", reference="Aligned", time="t_ms",
                           time_unit_s=1e-3),
        times=CaptureTimes("rig/frame_times.csv", file_column="file", time_column="ts_us",
                           unit_s=1e-6),
        meta={"lens": "16mm-A", "session": "s01", "nominal_focal_length_mm": 16, ...},
    )
    result = import_session(request, "data/lab/16mm-A/s01")   # ImportResult
    print(format_result(result))

Captures. A folder holds one capture per image file (PNG or TIFF, grayscale,
8 or 16 bit), taken in the natural order of the file names (`frame_2` before
`frame_10`); an image of several rows is one capture, its rows averaged. One
multi-page TIFF holds one capture per page, likewise. One single-page image
holds one capture per row, or per `rows_per_capture` consecutive rows
(averaged). Every image's header (a PNG's IHDR, each page of a TIFF) is bounded
before it is decoded, as session PNGs are (`check_image_header`: pngfile's
MAX_PNG_SAMPLES and compression bound).

Samples. The ADC bit depth is stated (`SampleFormat.bits`): samples are
LSB-aligned (0 .. 2**bits - 1, how most camera SDKs save 10- and 12-bit data
in 16-bit files) unless `msb_aligned`. They are stored as the contract says:
MSB-aligned, in an 8-bit PNG for 8-bit samples taken one row per capture, else
in a 16-bit PNG (an average keeps its extra precision): value = mean code x
2**(png_bits - bits).

Log. A CSV file (header row of column names; `,`, `;`, tab or `|` separated,
or whitespace; `#` lines skipped) with a pan reading and a stripe id per
record, and either a reference flag (1/0, true/false, yes/no) or
`reference=None` (the first capture of each stripe is its reference). Records
are matched to captures by one of:
- row: a column holding the capture index (`row_base` for the first capture);
- time: a timestamp column, matched to each capture's own time (from a CSV of
  per-capture times, the file modification times, or the file names) by the
  nearest record within a tolerance (default half the median interval between
  captures); both sequences must increase strictly, and no record may serve
  two captures; records no capture is near are ignored (a log may run faster
  than the camera);
- order: neither column: record k is capture k, the counts equal.
Timestamps are numbers (seconds times a unit) or ISO 8601 date-times (naive
ones read as UTC). Further log columns can be carried into turntable.vnl.

Output. session.yaml (the given metadata over an optional template, with
`sensor.pixels` from the images and an `extra.import` record of how the files
were read), captures.png, turntable.vnl, and flat.png / dark.png from their own
image folders (all rows of all images; converted as the captures), written to a
temporary folder beside the destination, checked with `linecal.check.check_session`
(the contract and an edge extraction) and only then renamed into place. Every
problem is a LinecalError naming the rig's file, the problem and the fix; a
failed import leaves nothing behind.
"""

from __future__ import annotations

import contextlib
import csv
import dataclasses
import datetime
import fnmatch
import os
import re
import secrets
import shutil
import struct
from collections.abc import Callable, Iterator
from dataclasses import dataclass, field
from functools import partial
from pathlib import Path

import numpy as np

from linecal import check, fileio, pngfile, session
from linecal.errors import LinecalError

IMAGE_SUFFIXES = (".png", ".tif", ".tiff")
BLOCK_SAMPLES = 4_000_000  # samples converted at a time from one large image
TRUE_WORDS = ("1", "true", "yes", "y", "t")
FALSE_WORDS = ("0", "false", "no", "n", "f")
VNL_NAME = re.compile(r"[^A-Za-z0-9_.]")
DELIMITERS = (",", ";", "\t", "|")
MAX_LOG_BYTES = 200_000_000  # a CSV log (or capture-time table), as turntable.vnl


# ------------------------------------------------------------- requests -----


@dataclass(frozen=True)
class SampleFormat:
    """How the rig's images hold their samples."""

    bits: int  # ADC bits of one sample, 1..16
    msb_aligned: bool = False  # shifted up in the file's 8/16-bit container (else 0..2**bits-1)
    rows_per_capture: int = 1  # one single-page image: consecutive rows averaged per capture


@dataclass(frozen=True)
class LogColumns:
    """Which columns of the motion log mean what, and how records meet captures."""

    pan: str = "pan_deg"
    stripe: str = "stripe"
    reference: str | None = "reference"  # None: the first capture of each stripe
    row: str | None = None  # the capture index of each record (row matching)
    row_base: int = 0  # the row column's value of the first capture
    time: str | None = None  # the record's timestamp (time matching)
    time_unit_s: float = 1.0  # seconds per unit of a numeric log timestamp
    pan_scale: float = 1.0  # degrees per unit of the pan column
    keep: tuple[str, ...] = ()  # further columns carried into turntable.vnl
    delimiter: str | None = None  # None: from the header line


@dataclass(frozen=True)
class CaptureTimes:
    """Where each capture's own timestamp comes from, for time matching."""

    source: str  # a CSV path, "mtime" (file modification time) or "name:REGEX" (group 1)
    file_column: str = "file"  # the CSV's image file names (absent: one time per capture, in order)
    time_column: str = "time"
    unit_s: float = 1.0  # seconds per unit of a numeric capture timestamp
    offset_s: float = 0.0  # added to every capture time (the log's clock minus the camera's)
    tolerance_s: float | None = None  # default: half the median interval between captures


@dataclass(frozen=True)
class ImportRequest:
    """Everything `import_session` reads: the rig's files and how to read them."""

    captures: Path  # a folder of images, or one image
    log: Path  # the motion log (CSV)
    samples: SampleFormat
    columns: LogColumns = LogColumns()
    times: CaptureTimes | None = None  # required with columns.time
    meta: dict = field(default_factory=dict)  # session.yaml keys, over the template's
    template: Path | None = None  # a YAML mapping of session.yaml keys
    flat: Path | None = None  # a folder of flat-field images, or one image
    dark: Path | None = None
    pattern: str | None = None  # file-name glob of the image folders (default: PNG and TIFF)


@dataclass
class Captures:
    """The captures read from the rig's images, in the session's PNG samples."""

    image: np.ndarray  # (captures, pixels) uint8/uint16, MSB-aligned
    names: list[str]  # per capture: its file name, or "<file> page/row k"
    files: list[Path]  # per capture: the file it came from
    rows_averaged: int  # image rows per capture
    source_bits: int  # the container depth of the rig's files (8 or 16)


@dataclass(frozen=True)
class Matching:
    """Which log record each capture got, and how well the times agreed."""

    mode: str  # "row", "time" or "order"
    record: np.ndarray  # (captures,) index into the log's records
    dt_s: np.ndarray | None = None  # time matching: capture time minus record time
    time_s: np.ndarray | None = None  # time matching: the time of each capture's record
    tolerance_s: float | None = None
    unused_records: int = 0


@dataclass(frozen=True)
class ImportResult:
    directory: Path
    captures: int
    pixels: int
    bits: int
    png_bits: int
    rows_averaged: int
    matching: Matching
    files: list[Path]
    check: check.SessionCheck
    notes: list[str]


# --------------------------------------------------------------- images -----


@contextlib.contextmanager
def _quiet_opencv() -> Iterator[None]:
    """OpenCV's own decoder messages off (the importer says what went wrong)."""
    import cv2

    level = cv2.utils.logging.getLogLevel()
    cv2.utils.logging.setLogLevel(cv2.utils.logging.LOG_LEVEL_SILENT)
    try:
        yield
    finally:
        cv2.utils.logging.setLogLevel(level)


def read_image_pages(path: Path) -> list[np.ndarray]:
    """The pages of a PNG or TIFF as 2-D uint8/uint16 arrays (one for a PNG)."""
    import cv2

    try:
        with fileio.open_regular(path) as f:  # a FIFO would block the decoder
            check_image_header(f, path)
    except FileNotFoundError:
        raise LinecalError(path, "file not found", "check the path") from None
    with _quiet_opencv():
        pages: list = []
        if path.is_file() and cv2.imcount(str(path)) > 1:
            ok, pages = cv2.imreadmulti(str(path), flags=cv2.IMREAD_UNCHANGED)
            pages = list(pages) if ok else []
        else:
            img = cv2.imread(str(path), cv2.IMREAD_UNCHANGED)
            pages = [] if img is None else [img]
    if not path.is_file():
        raise LinecalError(path, "file not found", "check the path")
    if not pages:
        raise LinecalError(
            path, "cannot be decoded as a PNG or TIFF image", "copy it again or re-export it"
        )
    for page in pages:
        if page.ndim != 2:
            raise LinecalError(
                path,
                f"a colour image ({page.shape[2]} channels)",
                "save the captures as single-channel (mono, grayscale) images",
            )
        if page.dtype not in (np.uint8, np.uint16):
            raise LinecalError(
                path,
                f"{page.dtype} samples",
                "save 8- or 16-bit unsigned integer samples (the camera's raw codes)",
            )
    return pages


# PNG colour types: samples per pixel (gray, RGB, palette, gray + alpha, RGBA)
_PNG_CHANNELS = {0: 1, 2: 3, 3: 1, 4: 2, 6: 4}
_TIFF_MAX_PAGES = 100_000  # an IFD chain longer than this is not a rig's file


def check_image_header(f, path: Path) -> None:
    """Refuse a rig image before decoding it when its header (a PNG's IHDR, every page
    of a TIFF) promises more samples than a session may hold, or a decoded size at a
    compression no capture reaches: pngfile's bounds (MAX_PNG_SAMPLES; BOMB_MIN_BYTES
    at MAX_COMPRESSION). `f`: the open regular file, read from its start; a file that
    is neither PNG nor TIFF is refused too (the decoder would read other formats)."""
    size = os.fstat(f.fileno()).st_size
    head = f.read(16)
    if head[:8] == b"\x89PNG\r\n\x1a\n":
        ihdr = head[12:16] == b"IHDR" and f.read(10)
        if not ihdr or len(ihdr) < 10:
            raise LinecalError(path, "not a valid PNG (no IHDR header)", "re-export the image")
        width, height, bits, colour = struct.unpack(">IIBB", ihdr)
        pages = [(width, height, _PNG_CHANNELS.get(colour, 4), bits)]
    elif head[:4] in (b"II*\0", b"MM\0*", b"II+\0", b"MM\0+"):
        pages = _tiff_pages(f, head, size, path)
    else:
        raise LinecalError(
            path, "cannot be decoded as a PNG or TIFF image", "copy it again or re-export it"
        )
    samples = sum(w * h * c for w, h, c, _ in pages)
    decoded = sum(w * h * c * (2 if b > 8 else 1) for w, h, c, b in pages)
    what = f"{pages[0][0]} x {pages[0][1]} px" + (f", {len(pages)} pages" if len(pages) > 1 else "")
    if samples > pngfile.MAX_PNG_SAMPLES:
        raise LinecalError(
            path,
            f"its header promises {what} ({samples:,} samples): more than the limit of "
            f"{pngfile.MAX_PNG_SAMPLES:,} samples per session",
            "split the captures into several sessions (e.g. a few stripes each)",
        )
    if decoded > pngfile.BOMB_MIN_BYTES and decoded / max(size, 1) > pngfile.MAX_COMPRESSION:
        raise LinecalError(
            path,
            f"a {size:,}-byte file whose header promises {what} ({decoded:,} bytes "
            f"decoded, {decoded / max(size, 1):.0f}:1): no capture compresses that far",
            "re-export the image: its header must state the rows it holds",
        )


def _tiff_pages(f, head: bytes, size: int, path: Path) -> list[tuple[int, int, int, int]]:
    """(width, height, samples per pixel, bits per sample) of every page (IFD) of a
    classic or big TIFF, from the tags alone."""
    order = "<" if head[:2] == b"II" else ">"
    big = head[2:4] in (b"+\0", b"\0+")
    # offsets and value counts are 8 bytes in a big TIFF, 4 in a classic one; the
    # number of entries of an IFD 8 and 2
    word, count_fmt, entry_size = ("Q", "Q", 20) if big else ("I", "H", 12)
    offset = struct.unpack(order + word, head[8:16] if big else head[4:8])[0]
    truncated = LinecalError(path, "truncated TIFF (an IFD lies past the end)", "copy it again")
    pages, seen = [], set()
    while offset and offset not in seen and len(pages) < _TIFF_MAX_PAGES:
        seen.add(offset)
        f.seek(offset)
        raw = f.read(struct.calcsize(count_fmt))
        if offset + len(raw) > size or len(raw) < struct.calcsize(count_fmt):
            raise truncated
        n = struct.unpack(order + count_fmt, raw)[0]
        needed = n * entry_size + struct.calcsize(word)
        if offset + len(raw) + needed > size:  # checked before reading: n is the file's word
            raise truncated
        body = f.read(needed)
        tags = {}
        for k in range(n):
            entry = body[k * entry_size : (k + 1) * entry_size]
            tag, kind = struct.unpack(order + "HH", entry[:4])
            if tag in (256, 257, 258, 277):
                count = struct.unpack(order + word, entry[4 : 4 + struct.calcsize(word)])[0]
                value = entry[12:] if big else entry[8:]
                tags[tag] = _tiff_value(f, order, kind, count, value, word)
        pages.append((tags.get(256, 0), tags.get(257, 0), tags.get(277, 1), tags.get(258, 1)))
        offset = struct.unpack(order + word, body[n * entry_size :])[0]
    if not pages:
        raise LinecalError(path, "a TIFF without pages (no IFD)", "re-export the image")
    return pages


def _tiff_value(f, order: str, kind: int, count: int, value: bytes, word: str) -> int:
    """The first value of a SHORT, LONG or LONG8 tag: inline, or at the offset the
    entry holds when its values do not fit in it (BitsPerSample of several channels)."""
    fmt = {3: "H", 4: "I", 16: "Q"}.get(kind)
    if fmt is None or count < 1:
        return 0
    width = struct.calcsize(fmt)
    if count * width > len(value):
        f.seek(struct.unpack(order + word, value)[0])
        value = f.read(width)
        if len(value) < width:
            return 0
    return struct.unpack(order + fmt, value[:width])[0]


def _natural_key(name: str):
    return [int(t) if t.isdigit() else t.lower() for t in re.split(r"(\d+)", name)]


def image_files(folder: Path, pattern: str | None = None) -> list[Path]:
    """The image files of a folder in natural order of their names (hidden files skipped)."""
    files = [
        p
        for p in folder.iterdir()
        if p.is_file()
        and not p.name.startswith(".")
        and (fnmatch.fnmatch(p.name, pattern) if pattern else p.suffix.lower() in IMAGE_SUFFIXES)
    ]
    if not files:
        wanted = pattern or " or ".join(f"*{s}" for s in IMAGE_SUFFIXES)
        raise LinecalError(folder, f"no image files ({wanted}) in the folder", "check the path")
    return sorted(files, key=lambda p: _natural_key(p.name))


def _one_page(path: Path) -> np.ndarray:
    pages = read_image_pages(path)
    if len(pages) > 1:
        raise LinecalError(
            path,
            f"{len(pages)} pages in one file of a folder of images",
            "give one image per file, or give the multi-page file alone",
        )
    return pages[0]


def _image_entries(source: Path, pattern: str | None) -> list[tuple[str, Path, Callable]]:
    """(name, file, loader of its 2-D samples) of each image of a folder, or of each page
    of one file."""
    if source.is_dir():
        return [(p.name, p, partial(_one_page, p)) for p in image_files(source, pattern)]
    if not source.is_file():
        raise LinecalError(source, "not found", "give the folder of images or the image file")
    pages = read_image_pages(source)
    if len(pages) == 1:
        return [(source.name, source, partial(pages.__getitem__, 0))]
    return [
        (f"{source.name} page {k}", source, partial(pages.__getitem__, k))
        for k in range(len(pages))
    ]


def png_bits_for(fmt: SampleFormat, rows_averaged: int) -> int:
    """8 for 8-bit samples (or fewer) taken one row per capture, else 16."""
    return 8 if fmt.bits <= 8 and rows_averaged == 1 else 16


def adc_codes(raw: np.ndarray, fmt: SampleFormat, path, where: str) -> np.ndarray:
    """The ADC codes (0 .. 2**bits - 1) of raw samples, checked against the stated depth."""
    container = 8 if raw.dtype == np.uint8 else 16
    if fmt.bits > container:
        raise LinecalError(
            path,
            f"{container}-bit image but {fmt.bits}-bit samples stated",
            f"state the bit depth the files hold (--bits {container} or less)",
        )
    if fmt.msb_aligned:
        shift = container - fmt.bits
        if shift and np.any(raw & np.array((1 << shift) - 1, raw.dtype)):
            raise LinecalError(
                path,
                f"{where}: samples have their low {shift} bits set, so they are not "
                f"{fmt.bits}-bit samples MSB-aligned in {container} bits",
                "leave out --msb-aligned (the samples are LSB-aligned) or state the right --bits",
            )
        return raw >> shift
    top = int(raw.max(initial=0))
    if top > (1 << fmt.bits) - 1:
        raise LinecalError(
            path,
            f"{where}: sample value {top} exceeds the {fmt.bits}-bit range "
            f"(0 .. {(1 << fmt.bits) - 1})",
            "state the camera's real bit depth (--bits), or --msb-aligned if the SDK "
            "shifted the samples up",
        )
    return raw


def to_png_samples(codes: np.ndarray, fmt: SampleFormat, png_bits: int) -> np.ndarray:
    """Codes (or their row means, last axis pixels) as MSB-aligned PNG samples."""
    dtype = np.uint8 if png_bits == 8 else np.uint16
    scaled = np.asarray(codes, dtype=float) * float(1 << (png_bits - fmt.bits))
    return np.clip(np.rint(scaled), 0, np.iinfo(dtype).max).astype(dtype)


def read_captures(source: Path, fmt: SampleFormat, pattern: str | None = None) -> Captures:
    """The captures of a folder of images, a multi-page TIFF or one multi-row image."""
    if fmt.rows_per_capture < 1:
        raise ValueError("rows_per_capture must be >= 1")
    source = Path(source)
    entries = _image_entries(source, pattern)
    if source.is_file() and len(entries) == 1:
        return _captures_of_rows(source, entries[0][2](), fmt)
    return _captures_of_images(source, entries, fmt)


def _check_size(captures: int, pixels: int, source) -> None:
    if captures * pixels > session.MAX_PNG_SAMPLES:
        raise LinecalError(
            source,
            f"{captures} captures x {pixels} px exceeds the limit of "
            f"{session.MAX_PNG_SAMPLES:,} samples per session",
            "split the captures into several sessions (e.g. a few stripes each)",
        )


def _captures_of_rows(path: Path, image: np.ndarray, fmt: SampleFormat) -> Captures:
    """One image: each `rows_per_capture` consecutive rows are one capture (averaged)."""
    per = fmt.rows_per_capture
    rows, pixels = image.shape
    if rows % per:
        raise LinecalError(
            path,
            f"{rows} rows is not a whole number of captures of {per} rows",
            "check --rows-per-capture, or crop the image to whole captures",
        )
    n = rows // per
    _check_size(n, pixels, path)
    png_bits = png_bits_for(fmt, per)
    out = np.empty((n, pixels), np.uint8 if png_bits == 8 else np.uint16)
    block = max(1, BLOCK_SAMPLES // (pixels * per))
    for c0 in range(0, n, block):
        c1 = min(n, c0 + block)
        raw = image[c0 * per : c1 * per]
        codes = adc_codes(raw, fmt, path, f"rows {c0 * per}..{c1 * per - 1}")
        means = codes.reshape(c1 - c0, per, pixels).mean(axis=1) if per > 1 else codes
        out[c0:c1] = to_png_samples(means, fmt, png_bits)
    names = [f"{path.name} row {c * per}" for c in range(n)]
    return Captures(out, names, [path] * n, per, 8 if image.dtype == np.uint8 else 16)


def _captures_of_images(source: Path, entries: list, fmt: SampleFormat) -> Captures:
    """One capture per image file (or page), its rows averaged; all alike in size and depth."""
    name0, path0, load0 = entries[0]
    image0 = load0()
    rows0, pixels = image0.shape
    if fmt.rows_per_capture not in (1, rows0):
        raise LinecalError(
            path0,
            f"{rows0} rows per image but {fmt.rows_per_capture} rows per capture stated",
            "leave out --rows-per-capture: every row of an image file is averaged",
        )
    _check_size(len(entries), pixels, source)
    png_bits = png_bits_for(fmt, rows0)
    out = np.empty((len(entries), pixels), np.uint8 if png_bits == 8 else np.uint16)
    for i, (name, path, load) in enumerate(entries):
        image = image0 if i == 0 else load()
        if image.shape[1] != pixels:
            raise LinecalError(
                path,
                f"{image.shape[1]} px wide, but {name0} is {pixels} px wide",
                "export every capture at the full sensor width",
            )
        if image.shape[0] != rows0 or image.dtype != image0.dtype:
            raise LinecalError(
                path,
                f"{image.shape[0]} rows of {image.dtype}, but {name0} has {rows0} rows "
                f"of {image0.dtype}",
                "export every capture with the same rows and bit depth",
            )
        codes = adc_codes(image, fmt, path, name)
        out[i] = to_png_samples(codes.mean(axis=0) if rows0 > 1 else codes[0], fmt, png_bits)
    names = [name for name, _, _ in entries]
    files = [path for _, path, _ in entries]
    return Captures(out, names, files, rows0, 8 if image0.dtype == np.uint8 else 16)


def read_rows(source: Path, fmt: SampleFormat, png_bits: int, pattern: str | None = None):
    """Every row of every image of a folder (or of one image) as PNG samples: a flat or
    a dark, whose rows linecal.flatfield averages."""
    parts, pixels = [], None
    for name, path, load in _image_entries(Path(source), pattern):
        image = load()
        if pixels is not None and image.shape[1] != pixels:
            raise LinecalError(
                path,
                f"{image.shape[1]} px wide, but the first image is {pixels} px",
                "capture every image at the full sensor width",
            )
        pixels = image.shape[1]
        parts.append(to_png_samples(adc_codes(image, fmt, path, name), fmt, png_bits))
    return np.concatenate(parts)


# ------------------------------------------------------------------ log -----


@dataclass(frozen=True)
class LogTable:
    """A CSV log: its column names and records (line number, stripped fields)."""

    path: Path
    columns: list[str]
    records: list[tuple[int, list[str]]]

    def column(self, name: str, option: str) -> tuple[list[str], list[int]]:
        """(values, line numbers) of column `name`; `option` names the setting that chose it."""
        if name not in self.columns:
            raise LinecalError(
                self.path,
                f"no column {name!r} (the header names {', '.join(map(repr, self.columns))})",
                f"name the right column with {option}",
            )
        k = self.columns.index(name)
        return [f[k] for _, f in self.records], [n for n, _ in self.records]


def _split_fields(line: str, delimiter: str | None, path=None, lineno: int = 0) -> list[str]:
    if delimiter is None:
        return line.split()
    try:
        return [f.strip() for f in next(csv.reader([line], delimiter=delimiter))]
    except csv.Error as e:  # a field over csv's limit (131,072 characters), a stray quote
        raise LinecalError(
            path,
            f"line {lineno}: not a CSV record ({e})",
            "export the log as CSV with one short value per field (check the delimiter "
            "and the quotes)",
        ) from None


def read_log(path: Path, delimiter: str | None = None, what: str = "log") -> LogTable:
    """A CSV file with a header row; the delimiter is the header's most frequent of
    `,` `;` tab `|` (whitespace when it has none) unless given."""
    path = Path(path)
    try:
        raw = fileio.read_regular(path, f"the {what}", MAX_LOG_BYTES, "split the log")
        text = raw.decode("utf-8-sig")  # a spreadsheet's BOM is read as UTF-8
    except FileNotFoundError:
        raise LinecalError(path, f"the {what} file is missing", "check the path") from None
    except UnicodeDecodeError as e:
        raise LinecalError(
            path, f"not UTF-8 text ({e.reason} at byte {e.start})", "export it as UTF-8 CSV"
        ) from None
    lines = [
        (n, line)
        for n, line in enumerate(text.splitlines(), start=1)
        if line.strip() and not line.lstrip().startswith("#")
    ]
    if len(lines) < 2:
        raise LinecalError(path, f"the {what} has no records", "give a header row and records")
    header_no, header = lines[0]
    if delimiter is None:
        counts = {d: header.count(d) for d in DELIMITERS}
        best = max(counts, key=counts.get)
        delimiter = best if counts[best] else None
    columns = _split_fields(header, delimiter, path, header_no)
    if len(set(columns)) != len(columns) or "" in columns:
        raise LinecalError(
            path,
            f"line {header_no}: the header repeats a column name or has an empty one",
            "give every column a unique name in the first (header) row",
        )
    records = []
    for n, line in lines[1:]:
        fields = _split_fields(line, delimiter, path, n)
        if len(fields) != len(columns):
            raise LinecalError(
                path,
                f"line {n}: {len(fields)} fields but the header names {len(columns)} columns",
                "give every record one value per column (and check the delimiter)",
            )
        records.append((n, fields))
    return LogTable(path, columns, records)


def parse_times(values: list[str], unit_s: float, path, lines: list[int], what: str) -> np.ndarray:
    """Timestamps in seconds: numbers times `unit_s`, or ISO 8601 date-times (naive: UTC)."""
    out = np.empty(len(values))
    kinds = set()
    for i, text in enumerate(values):
        try:
            out[i] = float(text) * unit_s
            kinds.add("number")
        except ValueError:
            try:
                stamp = datetime.datetime.fromisoformat(text)
            except ValueError:
                raise LinecalError(
                    path,
                    f"{_at(lines, i)}{what} {text!r} is neither a number nor an ISO 8601 time",
                    "write timestamps as numbers (seconds, or state their unit) or as "
                    "ISO 8601 date-times (2026-12-01T10:15:02.125)",
                ) from None
            if stamp.tzinfo is None:
                stamp = stamp.replace(tzinfo=datetime.UTC)
            out[i] = stamp.timestamp()
            kinds.add("date-time")
        if not np.isfinite(out[i]):
            raise LinecalError(path, f"{_at(lines, i)}{what} {text!r} is not finite", "fix it")
    if len(kinds) > 1:
        raise LinecalError(
            path, f"the {what}s mix numbers and date-times", "write them all in one form"
        )
    return out


def _at(lines: list[int] | None, i: int) -> str:
    return f"line {lines[i]}: " if lines else ""


# ------------------------------------------------------------- matching -----


def capture_times(captures: Captures, times: CaptureTimes) -> np.ndarray:
    """Each capture's own time in seconds (plus `offset_s`), strictly increasing."""
    if times.source == "mtime":
        _one_file_each(captures, "file modification times")
        t = np.array([os.stat(f).st_mtime_ns for f in captures.files], dtype=float) / 1e9
    elif times.source.startswith("name:"):
        t = _times_from_names(captures, times)
    else:
        t = _times_from_table(captures, times)
    t = t + times.offset_s
    back = np.flatnonzero(np.diff(t) <= 0)
    if back.size:
        i = int(back[0]) + 1
        raise LinecalError(
            captures.files[i],
            f"capture times do not increase: {captures.names[i]} at {t[i]:.6f} s is not later "
            f"than {captures.names[i - 1]} at {t[i - 1]:.6f} s",
            "name the capture files so that they sort in capture order (natural order: "
            "frame_2 before frame_10), or check the camera's timestamps",
        )
    return t


def _one_file_each(captures: Captures, what: str) -> None:
    if len(set(captures.files)) != len(captures.files):
        raise LinecalError(
            captures.files[0],
            f"{what} need one file per capture, and these captures share one file",
            "give a CSV of capture times (one per capture, in order) instead",
        )


def _times_from_names(captures: Captures, times: CaptureTimes) -> np.ndarray:
    _one_file_each(captures, "times from file names")
    try:
        regex = re.compile(times.source[len("name:") :])
    except re.error as e:
        raise LinecalError(
            None, f"capture-time pattern {times.source!r}: {e}", "fix the regex"
        ) from None
    values = []
    for path in captures.files:
        m = regex.search(path.name)
        if m is None or not m.groups():
            raise LinecalError(
                path,
                f"the file name does not match {regex.pattern!r} (with a group for the time)",
                "give a regex whose first group is the timestamp, e.g. "
                r"'name:_t(\d+)us' with --capture-time-unit us",
            )
        values.append(m.group(1))
    return parse_times(values, times.unit_s, captures.files[0].parent, [], "file-name time")


def _times_from_table(captures: Captures, times: CaptureTimes) -> np.ndarray:
    """Capture times from a CSV: by image file name when it has the file column and
    each capture has its own file, else one time per capture in capture order."""
    table = read_log(Path(times.source), what="capture-time table")
    values, lines = table.column(times.time_column, "--capture-time-column")
    t = parse_times(values, times.unit_s, table.path, lines, "capture time")
    by_file = times.file_column in table.columns and len(set(captures.files)) == len(captures.files)
    if not by_file:
        if len(values) != len(captures.names):
            raise LinecalError(
                table.path,
                f"{len(values)} capture times for {len(captures.names)} captures "
                f"(and no {times.file_column!r} column naming each image)",
                "give one time per capture in capture order, or name each capture's "
                "image file in a column (--capture-file-column)",
            )
        return t
    names, lines = table.column(times.file_column, "--capture-file-column")
    row_of: dict[str, int] = {}
    for i, name in enumerate(names):
        key = Path(name).name
        if key in row_of:
            raise LinecalError(
                table.path, f"line {lines[i]}: {key} is listed twice", "list each image once"
            )
        row_of[key] = i
    missing = [p for p in captures.files if p.name not in row_of]
    if missing:
        raise LinecalError(
            table.path,
            f"no time for {len(missing)} capture image(s), the first {missing[0].name}",
            "list every capture image with its time (or remove images that are not captures)",
        )
    return t[[row_of[p.name] for p in captures.files]]


def match_records(
    log: LogTable, captures: Captures, columns: LogColumns, times: CaptureTimes | None
) -> Matching:
    """The log record of every capture: by row index, by nearest time, or in order."""
    n = len(captures.names)
    if columns.row is not None and columns.time is not None:
        raise ValueError("match by row or by time, not both")
    if columns.row is not None:
        return _match_rows(log, n, columns)
    if columns.time is not None:
        if times is None:
            raise LinecalError(
                log.path,
                f"records are matched by time ({columns.time!r}) but the captures have no times",
                "give the captures' own times (--capture-times CSV, mtime or name:REGEX)",
            )
        return _match_times(log, captures, columns, times)
    if len(log.records) != n:
        raise LinecalError(
            log.path,
            f"{len(log.records)} records for {n} captures (matched in order)",
            "give one record per capture in capture order, or match records by a row "
            "column (--row-column) or by time (--time-column)",
        )
    return Matching("order", np.arange(n))


def _match_rows(log: LogTable, n: int, columns: LogColumns) -> Matching:
    values, lines = log.column(columns.row, "--row-column")
    record = np.full(n, -1)
    for k, text in enumerate(values):
        try:
            capture = int(text) - columns.row_base
        except ValueError:
            raise LinecalError(
                log.path, f"line {lines[k]}: row {text!r} is not an integer", "fix the row column"
            ) from None
        if not 0 <= capture < n:
            raise LinecalError(
                log.path,
                f"line {lines[k]}: row {text} is capture {capture}, but there are {n} captures "
                f"(rows {columns.row_base} .. {columns.row_base + n - 1})",
                "check --row-base and that no capture image is missing",
            )
        if record[capture] >= 0:
            raise LinecalError(
                log.path,
                f"line {lines[k]}: row {text} repeats line {lines[record[capture]]}",
                "give every capture exactly one record",
            )
        record[capture] = k
    if (record < 0).any():
        first = int(np.flatnonzero(record < 0)[0])
        raise LinecalError(
            log.path,
            f"{int((record < 0).sum())} captures have no record, the first row "
            f"{first + columns.row_base}",
            "give every capture a record (or remove the images of dropped captures)",
        )
    return Matching("row", record)


def _match_times(
    log: LogTable, captures: Captures, columns: LogColumns, times: CaptureTimes
) -> Matching:
    """Each capture to the log record nearest in time, within the tolerance; one each."""
    values, lines = log.column(columns.time, "--time-column")
    t_log = parse_times(values, columns.time_unit_s, log.path, lines, "time")
    back = np.flatnonzero(np.diff(t_log) <= 0)
    if back.size:
        k = int(back[0]) + 1
        raise LinecalError(
            log.path,
            f"line {lines[k]}: time {values[k]} is not later than line {lines[k - 1]}'s "
            f"{values[k - 1]} (times must increase)",
            "sort the log by time, drop repeated records, or check the controller's clock",
        )
    t_cap = capture_times(captures, times)
    tolerance = times.tolerance_s
    if tolerance is None:
        if t_cap.size < 2:
            raise LinecalError(
                log.path, "one capture: no interval to take a tolerance from", "state one"
            )
        tolerance = 0.5 * float(np.median(np.diff(t_cap)))
    j = np.searchsorted(t_log, t_cap)
    lo, hi = np.clip(j - 1, 0, t_log.size - 1), np.clip(j, 0, t_log.size - 1)
    record = np.where(np.abs(t_cap - t_log[lo]) <= np.abs(t_log[hi] - t_cap), lo, hi)
    dt = t_cap - t_log[record]
    far = np.flatnonzero(np.abs(dt) > tolerance)
    if far.size:
        i = int(far[0])
        raise LinecalError(
            log.path,
            f"{far.size} of {t_cap.size} captures have no record within {tolerance:g} s, the "
            f"first {captures.names[i]} at {t_cap[i]:.6f} s (nearest: line {lines[record[i]]} "
            f"at {t_log[record[i]]:.6f} s); captures span {t_cap[0]:.6f} .. {t_cap[-1]:.6f} s, "
            f"the log {t_log[0]:.6f} .. {t_log[-1]:.6f} s",
            "if the two clocks differ, add the log's clock minus the camera's (--time-offset); "
            "check the time units (--time-unit, --capture-time-unit); or widen --time-tolerance",
        )
    same = np.flatnonzero(record[1:] == record[:-1])
    if same.size:
        i = int(same[0])
        raise LinecalError(
            log.path,
            f"captures {captures.names[i]} and {captures.names[i + 1]} both match line "
            f"{lines[record[i]]} (one record per capture)",
            "narrow --time-tolerance, or check the timestamps (too coarse? a dropped record?)",
        )
    unused = len(log.records) - len(record)
    return Matching("time", record, dt, t_log[record], float(tolerance), unused)


# ------------------------------------------------------------ turntable -----


def _picked(log: LogTable, record: np.ndarray, name: str, option: str):
    values, lines = log.column(name, option)
    return [values[r] for r in record], [lines[r] for r in record]


def turntable_of(log: LogTable, matching: Matching, columns: LogColumns) -> dict:
    """turntable.vnl's columns, row r = capture r: stripe, pan_deg, reference and extras."""
    rec = matching.record
    stripe = _integers(log, *_picked(log, rec, columns.stripe, "--stripe-column"), "stripe")
    pan_text, pan_lines = _picked(log, rec, columns.pan, "--pan-column")
    pan = np.empty(rec.size)
    for i, text in enumerate(pan_text):
        try:
            pan[i] = float(text) * columns.pan_scale
        except ValueError:
            pan[i] = np.nan
        if not np.isfinite(pan[i]):
            raise LinecalError(
                log.path,
                f"line {pan_lines[i]}: pan {text!r} is not a finite number",
                "give the turntable's pan reading of every capture (--pan-column, --pan-scale)",
            )
    if columns.reference is None:
        reference = np.zeros(rec.size, int)
        reference[np.unique(stripe, return_index=True)[1]] = 1  # the first of each stripe
    else:
        reference = _flags(log, rec, columns.reference, stripe)
    out = {"row": np.arange(rec.size), "stripe": stripe, "pan_deg": pan, "reference": reference}
    if matching.time_s is not None:
        out["time_s"] = np.array([f"{v:.6f}" for v in matching.time_s - matching.time_s[0]])
        out["dt_s"] = np.array([f"{v:.6f}" for v in matching.dt_s])
    for name in columns.keep:
        key = VNL_NAME.sub("_", name)
        if key in out:
            raise LinecalError(
                log.path, f"--keep-column {name!r} would overwrite column {key}", "keep another"
            )
        values, _ = _picked(log, rec, name, "--keep-column")
        out[key] = np.array([re.sub(r"\s+", "_", v) or "-" for v in values])
    return out


def _integers(log: LogTable, values: list[str], lines: list[int], what: str) -> np.ndarray:
    out = np.empty(len(values), np.int64)
    for i, text in enumerate(values):
        try:
            number = float(text)
            if not -(2**63) <= number < 2**63 or number != int(number):  # int64, whole
                raise ValueError
        except (ValueError, OverflowError):
            raise LinecalError(
                log.path,
                f"line {lines[i]}: {what} {text!r} is not an integer",
                f"give the {what} of every record as a whole number",
            ) from None
        out[i] = int(number)
    return out


def _flags(log: LogTable, record: np.ndarray, name: str, stripe: np.ndarray) -> np.ndarray:
    """The reference column as 0/1, exactly one 1 per stripe (among the captures' records)."""
    values, lines = _picked(log, record, name, "--reference-column")
    flags = np.zeros(record.size, int)
    for i, text in enumerate(values):
        word = text.lower()
        if word not in TRUE_WORDS + FALSE_WORDS:
            raise LinecalError(
                log.path,
                f"line {lines[i]}: reference {text!r} is not a yes/no value",
                f"mark the reference capture with one of {TRUE_WORDS} and the others with "
                f"one of {FALSE_WORDS}",
            )
        flags[i] = word in TRUE_WORDS
    for s in np.unique(stripe):
        marked = [lines[i] for i in np.flatnonzero((stripe == s) & (flags == 1))]
        if len(marked) != 1:
            where = f" (lines {', '.join(map(str, marked))})" if marked else ""
            raise LinecalError(
                log.path,
                f"stripe {s} has {len(marked)} reference captures{where}",
                "mark exactly one capture per stripe (the aligned pose, image centre on the "
                "stripe centre) as the reference, or take the first of each (--reference-first)",
            )
    return flags


# ------------------------------------------------------------- metadata -----

# the keys session.yaml needs and where the importer takes them from
REQUIRED_KEYS = {
    ("lens",): "--lens",
    ("session",): "--session",
    ("nominal_focal_length_mm",): "--focal-length-mm",
    ("sensor", "pixel_pitch_um"): "--pixel-pitch-um",
    ("turntable", "step_deg"): "--step-deg",
}


def _merged(base: dict, over: dict) -> dict:
    """`over` on top of `base`, mapping by mapping."""
    out = dict(base)
    for key, value in over.items():
        if isinstance(value, dict) and isinstance(out.get(key), dict):
            out[key] = _merged(out[key], value)
        else:
            out[key] = value
    return out


def session_meta(request: ImportRequest, pixels: int, record: dict) -> dict:
    """session.yaml: the request's keys over the template's, sensor.pixels from the
    images, format 1, source measured unless given, `record` as extra.import."""
    where = request.template or "the session metadata"
    template = {}
    if request.template is not None:
        template = session.read_yaml_mapping(request.template, "session template")
    meta = _merged(template, request.meta)
    sensor = dict(meta.get("sensor") or {})
    if sensor.get("pixels", pixels) != pixels:
        raise LinecalError(
            where,
            f"sensor.pixels is {sensor['pixels']} but the captures are {pixels} px wide",
            "leave sensor.pixels out (the importer takes it from the images) or correct it",
        )
    sensor.pop("pixels", None)
    meta["sensor"] = {"pixels": pixels, **sensor}
    meta = {"format": 1, **meta}
    meta.setdefault("source", "measured")
    missing = [keys for keys in REQUIRED_KEYS if _lookup(meta, keys) is None]
    if missing:
        names = ", ".join(".".join(k) for k in missing)
        options = ", ".join(REQUIRED_KEYS[k] for k in missing)
        raise LinecalError(
            where,
            f"session.yaml needs {names}",
            f"give {options}, or put the key(s) in a template (--template)",
        )
    meta["extra"] = {**(meta.get("extra") or {}), "import": record}
    session.validate_session_meta(meta, where)
    return meta


def _lookup(meta: dict, keys: tuple[str, ...]):
    value = meta
    for key in keys:
        if not isinstance(value, dict):
            return None
        value = value.get(key)
    return value


def _import_record(request: ImportRequest, captures: Captures, matching: Matching) -> dict:
    """extra.import of session.yaml: how the rig's files were read."""
    fmt = request.samples
    record = {
        "tool": "linecal-import",
        "captures": str(request.captures),
        "log": str(request.log),
        "bits": fmt.bits,
        "msb_aligned": fmt.msb_aligned,
        "file_bits": captures.source_bits,
        "rows_per_capture": captures.rows_averaged,
        "matching": matching.mode,
    }
    if matching.dt_s is not None:
        record["time_tolerance_s"] = round(matching.tolerance_s, 9)
        record["max_abs_dt_s"] = round(float(np.abs(matching.dt_s).max()), 9)
        record["unused_records"] = matching.unused_records
    for key in ("flat", "dark"):
        if getattr(request, key) is not None:
            record[key] = str(getattr(request, key))
    return record


# -------------------------------------------------------------- writing -----


def _check_destination(out: Path, overwrite: bool) -> None:
    if not session.COMPONENT.fullmatch(out.name) or out.name in (".", ".."):
        raise LinecalError(
            out,
            f"{out.name!r} cannot be a session folder name",
            "name it with letters, digits, '.', '_' and '-' only (e.g. s01)",
        )
    if out.exists() and not out.is_dir():
        raise LinecalError(out, "exists and is not a folder", "choose a new session folder")
    if out.is_dir() and any(out.iterdir()):
        if not overwrite:
            raise LinecalError(
                out,
                "exists and is not empty",
                "choose a new session folder, or replace this session (--overwrite)",
            )
        if not (out / "session.yaml").is_file():
            raise LinecalError(
                out,
                "exists and holds no session.yaml: --overwrite only replaces a session",
                "choose a new session folder",
            )


def _source_of(request: ImportRequest) -> dict[str, object]:
    """Which of the rig's inputs each session file is made from (for error messages)."""
    return {
        "captures.png": request.captures,
        "turntable.vnl": request.log,
        "session.yaml": request.template or "the session metadata",
        "flat.png": request.flat,
        "dark.png": request.dark,
    }


def _in_rig_terms(e: LinecalError, tmp: Path, request: ImportRequest) -> LinecalError:
    """The checker's error about a session file, restated about the rig's file it came from."""
    made = Path(e.path) if e.path else None
    origin = _source_of(request).get(made.name) if made and made.parent == tmp else None
    if origin is None:
        return e
    return LinecalError(origin, f"{e.problem} (in the {made.name} made from it)", e.fix)


def _temporary_folder(out: Path) -> Path:
    """A new folder beside `out` (removing those a killed import left). Its name
    (`.<name>.importing~<hex>`) is not a valid session path, so a workflow run that
    meets one stops and names it instead of using it."""
    out.parent.mkdir(parents=True, exist_ok=True)
    for stale in out.parent.glob(f".{out.name}.importing~*"):
        shutil.rmtree(stale, ignore_errors=True)
    tmp = out.parent / f".{out.name}.importing~{secrets.token_hex(4)}"
    tmp.mkdir()  # the umask's mode, as the user's own files
    return tmp


def _checked(tmp: Path, request: ImportRequest) -> check.SessionCheck:
    """check_session of the written session; its errors restated about the rig's files."""
    try:
        return check.check_session(tmp)
    except LinecalError as e:
        restated = _in_rig_terms(e, tmp, request)
        if restated is e:
            raise
        raise restated from e


def _rename_into_place(tmp: Path, out: Path) -> None:
    if out.is_dir() and any(out.iterdir()):  # a session to replace (_check_destination)
        old = out.parent / f".{out.name}.replaced~{secrets.token_hex(4)}"
        os.rename(out, old)
        os.rename(tmp, out)
        shutil.rmtree(old)
    else:
        os.replace(tmp, out)


def _session_files(request: ImportRequest) -> tuple[dict, dict]:
    """(write_session's arguments, ImportResult's fields known before writing)."""
    captures = read_captures(request.captures, request.samples, request.pattern)
    log = read_log(request.log, request.columns.delimiter)
    matching = match_records(log, captures, request.columns, request.times)
    turntable = turntable_of(log, matching, request.columns)
    png_bits = 8 if captures.image.dtype == np.uint8 else 16
    if request.dark is not None and request.flat is None:
        raise LinecalError(
            request.dark,
            "a dark without a flat: the dark is only used to correct with a flat",
            "give the flat-field images too (--flat), or leave out --dark",
        )
    flat = dark = None
    if request.flat is not None:
        flat = read_rows(request.flat, request.samples, png_bits, request.pattern)
    if request.dark is not None:
        dark = read_rows(request.dark, request.samples, png_bits, request.pattern)
    n, pixels = captures.image.shape
    meta = session_meta(request, pixels, _import_record(request, captures, matching))
    files = {"meta": meta, "image": captures.image, "turntable": turntable}
    facts = {
        "captures": n,
        "pixels": pixels,
        "bits": request.samples.bits,
        "png_bits": png_bits,
        "rows_averaged": captures.rows_averaged,
        "matching": matching,
        "notes": _notes(captures, request.samples, matching),
    }
    return {**files, "flat": flat, "dark": dark}, facts


def import_session(request: ImportRequest, out_dir, overwrite: bool = False) -> ImportResult:
    """Read the rig's files, write the session directory `out_dir` and check it; on any
    error nothing is left (an existing session stays as it was)."""
    out = Path(out_dir)
    _check_destination(out, overwrite)
    files, facts = _session_files(request)
    tmp = _temporary_folder(out)
    try:
        session.write_session(tmp, **files)
        del files  # the checker reads the session back: hold one copy of the captures, not two
        summary = _checked(tmp, request)
        _rename_into_place(tmp, out)
    except BaseException:
        shutil.rmtree(tmp, ignore_errors=True)
        raise
    return ImportResult(
        directory=out,
        files=sorted(p for p in out.iterdir() if p.is_file()),
        check=dataclasses.replace(summary, directory=str(out)),
        **facts,
    )


def _notes(captures: Captures, fmt: SampleFormat, matching: Matching) -> list[str]:
    notes = []
    full = np.iinfo(captures.image.dtype).max
    level = float(captures.image.max(initial=0)) / full
    if level < 0.125:
        notes.append(
            f"the brightest sample is {100 * level:.1f} % of full scale: if the camera's ADC "
            f"has fewer than {fmt.bits} bits, state them (--bits); else expose longer"
        )
    if matching.unused_records:
        notes.append(f"{matching.unused_records} log records matched no capture (left out)")
    return notes


def format_result(result: ImportResult) -> str:
    """What `linecal-import` prints: what was read and how, then the checker's summary."""
    m = result.matching
    how = {"row": "by row number", "order": "in order", "time": "by nearest time"}[m.mode]
    if m.dt_s is not None:
        how += f" (tolerance {m.tolerance_s:.4g} s, largest |dt| {np.abs(m.dt_s).max():.3g} s)"
    rows = f", {result.rows_averaged} rows averaged each" if result.rows_averaged > 1 else ""
    lines = [
        f"imported {result.captures} captures of {result.pixels} px{rows}: {result.bits}-bit "
        f"samples into a {result.png_bits}-bit captures.png; log records matched {how}",
        f"wrote {result.directory}: {', '.join(p.name for p in result.files)}",
        *(f"note: {n}" for n in result.notes),
        "",
        check.format_summary(result.check),
    ]
    return "\n".join(lines)
