"""Import a rig's own captures and motion log as a session directory, then check it.

    linecal-import OUT --captures FRAMES --log LOG.csv --bits N [options]
    make import ARGS="OUT --captures ... --log ... --bits ..."

Example: a folder of 12-bit captures saved as 16-bit TIFFs, a controller log
with its own column names and millisecond timestamps, and the camera's own
microsecond timestamps per image file:

    linecal-import data/lab/16mm-A/s01 --captures rig/frames --bits 12 \\
        --log rig/motion.csv --pan-column Axis1_mdeg --pan-scale 0.001 \\
        --stripe-column Line --reference-column Aligned \\
        --time-column t_ms --time-unit ms \\
        --capture-times rig/frame_times.csv --capture-file-column image \\
        --capture-time-column ts_us --capture-time-unit us --time-offset 12.5 \\
        --template rig/session-template.yaml --session s01

Captures (--captures): a folder holds one capture per PNG or TIFF file (8 or
16 bit, grayscale), in the natural order of the file names (frame_2 before
frame_10); a file of several rows is one capture, its rows averaged. A
multi-page TIFF holds one capture per page, likewise. One single-page image
holds one capture per row, or per --rows-per-capture consecutive rows
(averaged). --bits states the camera's ADC depth: samples are LSB-aligned
(0 .. 2^bits - 1, as most SDKs save 10/12-bit data) unless --msb-aligned.
captures.png stores them MSB-aligned, as the data contract says: 8-bit for
8-bit samples one row per capture, else 16-bit.

Log (--log): a CSV with a header row (delimiter , ; tab | or whitespace,
from the header; `#` lines skipped). Columns are named by the options;
--reference-first takes the first capture of each stripe as its reference
instead of a yes/no column. Records meet captures:
  --row-column NAME   by capture index (--row-base for the first capture);
  --time-column NAME  by nearest time to each capture's own time, within
                      --time-tolerance (default half the median capture
                      interval). The captures' times (--capture-times) come
                      from a CSV (a column naming each image file, else one
                      time per capture in order), `mtime` (file modification
                      times) or `name:REGEX` (the regex's first group in the
                      file name). Times are numbers (--time-unit,
                      --capture-time-unit) or ISO 8601 date-times; both must
                      increase; --time-offset is added to the captures' times.
                      Log records near no capture are left out.
  neither             record k is capture k, the counts equal.

Metadata: session.yaml keys from a YAML template (--template) and the
options below (which win); sensor.pixels comes from the images, source
defaults to measured, extra.import records how the files were read.
Flat field (--flat, --dark): folders (or images) of flat and dark rows,
converted like the captures (docs/session-format.md says how to take them).

The session is written to a temporary folder beside OUT, checked (every
check of the workflow, then an edge extraction: the summary linecal-check
prints) and only then renamed to OUT. Exit 0 with the summary; on bad input
one line naming the rig's file, the problem and the fix, exit 1, and nothing
written.
"""

from __future__ import annotations

from pathlib import Path

from linecal.cli import parser, run
from linecal.importer import (
    CaptureTimes,
    ImportRequest,
    LogColumns,
    SampleFormat,
    format_result,
    import_session,
)
from linecal.workflow.stage import start

TIME_UNITS_S = {"s": 1.0, "ms": 1e-3, "us": 1e-6, "ns": 1e-9}
# option -> session.yaml key path
META_OPTIONS = {
    "lens": ("lens",),
    "session": ("session",),
    "focal_length_mm": ("nominal_focal_length_mm",),
    "pixel_pitch_um": ("sensor", "pixel_pitch_um"),
    "image_center_px": ("sensor", "image_center_px"),
    "step_deg": ("turntable", "step_deg"),
    "accuracy_deg": ("turntable", "accuracy_deg"),
    "stripe_height_mm": ("board", "stripe_height_mm"),
    "segment_lengths_mm": ("board", "segment_lengths_mm"),
    "distance_mm": ("board", "distance_mm"),
    "source": ("source",),
    "captured": ("captured",),
    "notes": ("notes",),
    "mount_id": ("mount", "id"),
}


def _lengths(text: str) -> list[float]:
    return [float(v) for v in text.replace(",", " ").split()]


def _arguments():
    p = parser("linecal-import", __doc__, verbose=True)
    p.add_argument("out", type=Path, help="the session directory to write (e.g. data/lab/16mm/s01)")
    p.add_argument("--overwrite", action="store_true", help="replace an existing session there")
    g = p.add_argument_group("images")
    g.add_argument("--captures", type=Path, required=True, help="folder of images, or one image")
    g.add_argument("--bits", type=int, required=True, choices=range(1, 17), metavar="1..16")
    g.add_argument("--msb-aligned", action="store_true", help="samples already shifted up")
    g.add_argument("--rows-per-capture", type=int, default=1, metavar="N")
    g.add_argument("--pattern", help="file-name glob in the image folders (default PNG, TIFF)")
    g.add_argument("--flat", type=Path, help="folder (or image) of flat-field rows")
    g.add_argument("--dark", type=Path, help="folder (or image) of dark rows (with --flat)")
    g = p.add_argument_group("log")
    g.add_argument("--log", type=Path, required=True, help="the motion controller's CSV log")
    g.add_argument("--delimiter", help="field delimiter (default: from the header)")
    g.add_argument("--pan-column", default="pan_deg")
    g.add_argument("--pan-scale", type=float, default=1.0, help="degrees per unit of the pan")
    g.add_argument("--stripe-column", default="stripe")
    ref = g.add_mutually_exclusive_group()
    ref.add_argument("--reference-column", default="reference")
    ref.add_argument("--reference-first", action="store_true")
    how = g.add_mutually_exclusive_group()
    how.add_argument("--row-column", help="match records by this capture-index column")
    how.add_argument("--time-column", help="match records by nearest time (--capture-times)")
    g.add_argument("--row-base", type=int, default=0, help="row value of the first capture")
    g.add_argument("--time-unit", choices=TIME_UNITS_S, default="s")
    g.add_argument("--capture-times", help="CSV path, 'mtime' or 'name:REGEX'")
    g.add_argument("--capture-file-column", default="file")
    g.add_argument("--capture-time-column", default="time")
    g.add_argument("--capture-time-unit", choices=TIME_UNITS_S, help="default: --time-unit")
    g.add_argument("--time-offset", type=float, default=0.0, help="s added to capture times")
    g.add_argument("--time-tolerance", type=float, help="s (default half the capture interval)")
    g.add_argument("--keep-column", action="append", default=[], help="carry into turntable.vnl")
    g = p.add_argument_group("session.yaml (over --template)")
    g.add_argument("--template", type=Path, help="a YAML mapping of session.yaml keys")
    for name in ("lens", "session", "source", "captured", "notes", "mount_id"):
        g.add_argument("--" + name.replace("_", "-"))
    for name in ("focal_length_mm", "pixel_pitch_um", "image_center_px", "step_deg"):
        g.add_argument("--" + name.replace("_", "-"), type=float)
    for name in ("accuracy_deg", "stripe_height_mm", "distance_mm"):
        g.add_argument("--" + name.replace("_", "-"), type=float)
    g.add_argument("--segment-lengths-mm", type=_lengths, help="e.g. 10,20,30")
    return p


def _meta(a) -> dict:
    meta: dict = {}
    for option, keys in META_OPTIONS.items():
        value = getattr(a, option)
        if value is None:
            continue
        block = meta
        for key in keys[:-1]:
            block = block.setdefault(key, {})
        block[keys[-1]] = value
    return meta


def _request(a, p) -> ImportRequest:
    if (a.time_column is None) != (a.capture_times is None):
        p.error("--time-column and --capture-times go together")
    columns = LogColumns(
        pan=a.pan_column,
        stripe=a.stripe_column,
        reference=None if a.reference_first else a.reference_column,
        row=a.row_column,
        row_base=a.row_base,
        time=a.time_column,
        time_unit_s=TIME_UNITS_S[a.time_unit],
        pan_scale=a.pan_scale,
        keep=tuple(a.keep_column),
        delimiter=a.delimiter,
    )
    times = None
    if a.capture_times is not None:
        times = CaptureTimes(
            a.capture_times,
            file_column=a.capture_file_column,
            time_column=a.capture_time_column,
            unit_s=TIME_UNITS_S[a.capture_time_unit or a.time_unit],
            offset_s=a.time_offset,
            tolerance_s=a.time_tolerance,
        )
    if a.rows_per_capture < 1:
        p.error("--rows-per-capture must be 1 or more")
    return ImportRequest(
        captures=a.captures,
        log=a.log,
        samples=SampleFormat(a.bits, a.msb_aligned, a.rows_per_capture),
        columns=columns,
        times=times,
        meta=_meta(a),
        template=a.template,
        flat=a.flat,
        dark=a.dark,
        pattern=a.pattern,
    )


def main(argv=None) -> int:
    p = _arguments()
    a = p.parse_args(argv)
    request = _request(a, p)
    start(p.prog)
    return run(
        lambda: print(format_result(import_session(request, a.out, a.overwrite))), p.prog, a.verbose
    )
