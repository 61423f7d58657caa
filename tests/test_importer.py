"""linecal-import (linecal.importer): a rig's own files become the session they came from.

Ground truth is a simulated session (06mm, 3 stripes, a 12-bit ADC stored in
16-bit PNGs, with flat.png and dark.png) exported as a rig would save it:
- one 16-bit TIFF per capture, LSB-aligned 12-bit codes, named cap_1.tif ..
  cap_N.tif (natural order, not lexical);
- a `;`-separated motion log with its own column names in its own order (pan
  in millidegrees, stripe "Line", reference "Aligned" yes/no, tilt), a
  timestamp in ms, plus a decoy record between every third pair of captures;
- the camera's own timestamps per image file in microseconds on a clock 12.5 s
  behind the log's, listed in shuffled order.

The tests check:
- the round trip through the installed console script: the imported captures
  equal the simulated ones sample for sample (12-bit codes shifted back up),
  pan readings to the log's precision, stripes, references, the kept tilt
  column, flat and dark; session.yaml from a template and options;
- each bit depth (8, 10, 12, 16; LSB- and MSB-aligned), rows averaged per
  capture, multi-page TIFFs and time stamps from file names, against the
  codes they were written from;
- every refusal names the rig's file, the problem and the fix, and leaves
  nothing behind: mismatched widths and counts, samples beyond the stated
  depth, unmatched and non-monotonic times, unknown columns, references;
- a rig image whose header (PNG, classic TIFF of either byte order, several
  pages) promises more samples than a session holds, or far more than its file
  could compress to, is refused from the header, nothing decoded;
- the imported session runs through the workflow to its calibration.yaml,
  and the paper's solver recovers the simulated fx and u0.
"""

import copy
import csv
import dataclasses
import datetime
import os
import re
import shutil
import subprocess
import sys
from pathlib import Path

import cv2
import numpy as np
import pytest
import yaml
from test_workflow import snakemake  # the workflow on a work folder with small.yaml

from linecal import importer, session, simulate
from linecal.errors import LinecalError
from linecal.importer import CaptureTimes, ImportRequest, LogColumns, SampleFormat

TOOL = Path(sys.executable).parent / "linecal-import"
INTERVAL_S = 0.02  # capture interval of the exported rig
CLOCK_OFFSET_S = 12.5  # the log's clock minus the camera's
TEMPLATE = {
    "lens": "6mm",
    "session": "template-session",
    "nominal_focal_length_mm": 6,
    "sensor": {"pixel_pitch_um": 3.75},
    "turntable": {"step_deg": 0.0129, "accuracy_deg": 0.0005},
    "board": {"stripe_height_mm": 5.0, "segment_lengths_mm": [10, 20, 30], "distance_mm": 600},
    "extra": {"rig": "bench 2"},
}


@pytest.fixture(scope="module")
def sim(workflow_config):
    cfg = copy.deepcopy(workflow_config["simulation"])
    cfg["board"]["stripes"] = 3
    cfg["imaging"].update(adc_bits=12, png_bits=16, dark_offset_e=100.0)
    cfg["catalog"]["06mm"]["flat_field"] = {"flat_rows": 8, "dark_rows": 8}
    spec, seeds = simulate.session_spec(cfg, "06mm", 1)
    return simulate.simulate_session(spec, seeds)


def write_images(folder: Path, codes: np.ndarray, name="cap_{}.tif") -> list[Path]:
    folder.mkdir(parents=True, exist_ok=True)
    paths = [folder / name.format(i + 1) for i in range(codes.shape[0])]
    for i, path in enumerate(paths):
        assert cv2.imwrite(str(path), codes[i : i + 1])
    return paths


def log_times(n: int) -> np.ndarray:
    rng = np.random.default_rng(5)
    return 1000.0 + np.arange(n) * INTERVAL_S + rng.normal(0, 0.001, n)


def write_motion_log(path: Path, tt: dict, t_s: np.ndarray, decoys=True):
    """The controller's log: its own names, order and units; extra records between captures."""
    with path.open("w", newline="") as f:
        w = csv.writer(f, delimiter=";")
        w.writerow(["t_ms", "Aligned", "Axis2_deg", "Axis1_mdeg", "Line"])
        for i in range(len(t_s)):
            ref = "yes" if tt["reference"][i] else "no"
            pan_mdeg = f"{tt['pan_deg'][i] * 1e3:.4f}"
            tilt = f"{tt['tilt_deg'][i]:.5f}"
            w.writerow([f"{t_s[i] * 1e3:.3f}", ref, tilt, pan_mdeg, int(tt["stripe"][i])])
            if decoys and i % 3 == 0:
                w.writerow([f"{(t_s[i] + 0.45 * INTERVAL_S) * 1e3:.3f}", "no", "0", "1e6", 99])


def write_capture_times(path: Path, files: list[Path], t_s: np.ndarray):
    """The camera's timestamps (us, its own clock), in shuffled order."""
    rng = np.random.default_rng(6)
    with path.open("w", newline="") as f:
        w = csv.writer(f)
        w.writerow(["image", "ts_us"])
        for i in rng.permutation(len(files)):
            stamp = (t_s[i] + rng.normal(0, 0.001) - CLOCK_OFFSET_S) * 1e6
            w.writerow([files[i].name, f"{stamp:.0f}"])


@pytest.fixture(scope="module")
def rig(sim, tmp_path_factory):
    """The simulated session as a rig saves it (see the module docstring)."""
    root = tmp_path_factory.mktemp("rig")
    files = write_images(root / "frames", sim.image >> 4)
    t_s = log_times(len(files))
    write_motion_log(root / "motion.csv", sim.turntable, t_s)
    write_capture_times(root / "frame_times.csv", files, t_s)
    write_images(root / "flat", sim.flat >> 4, "flat_{}.tif")
    write_images(root / "dark", sim.dark >> 4, "dark_{}.tif")
    (root / "template.yaml").write_text(yaml.safe_dump(TEMPLATE))
    return root


RIG_ARGS = [
    "--bits", "12",
    "--pan-column", "Axis1_mdeg", "--pan-scale", "0.001",
    "--stripe-column", "Line", "--reference-column", "Aligned",
    "--time-column", "t_ms", "--time-unit", "ms",
    "--capture-file-column", "image", "--capture-time-column", "ts_us",
    "--capture-time-unit", "us", "--time-offset", str(CLOCK_OFFSET_S),
    "--keep-column", "Axis2_deg",
]  # fmt: skip


def import_cli(rig: Path, out: Path, *extra: str) -> subprocess.CompletedProcess:
    cmd = [
        str(TOOL), str(out),
        "--captures", str(rig / "frames"), "--log", str(rig / "motion.csv"),
        "--capture-times", str(rig / "frame_times.csv"),
        "--template", str(rig / "template.yaml"), "--session", "s01",
        "--flat", str(rig / "flat"), "--dark", str(rig / "dark"),
        *RIG_ARGS, *extra,
    ]  # fmt: skip
    return subprocess.run(cmd, capture_output=True, text=True, check=False)


def rig_request(rig: Path, **changes) -> ImportRequest:
    """The request RIG_ARGS make, for the library-level tests."""
    columns = LogColumns(
        pan="Axis1_mdeg",
        stripe="Line",
        reference="Aligned",
        time="t_ms",
        time_unit_s=1e-3,
        pan_scale=1e-3,
    )
    times = CaptureTimes(
        str(rig / "frame_times.csv"), "image", "ts_us", unit_s=1e-6, offset_s=CLOCK_OFFSET_S
    )
    request = ImportRequest(
        captures=rig / "frames",
        log=rig / "motion.csv",
        samples=SampleFormat(12),
        columns=columns,
        times=times,
        meta={"session": "s01"},
        template=rig / "template.yaml",
    )
    return dataclasses.replace(request, **changes)


@pytest.fixture(scope="module")
def imported(rig, tmp_path_factory):
    data = tmp_path_factory.mktemp("imported") / "lab"
    r = import_cli(rig, data / "6mm" / "s01")
    assert r.returncode == 0, r.stderr
    return data, r.stdout


def test_round_trip_equals_the_simulated_session(sim, imported):
    data, out = imported
    s = session.load_session(data, "6mm/s01")
    np.testing.assert_array_equal(s.image, sim.image)  # 12-bit codes back in 16-bit MSB form
    tt = sim.turntable
    np.testing.assert_array_equal(s.stripe, tt["stripe"])
    np.testing.assert_allclose(s.pan_deg, tt["pan_deg"], rtol=0, atol=1.01e-7)  # 1e-4 mdeg
    refs = tt["row"][tt["reference"] == 1]
    assert s.reference_row == {int(tt["stripe"][r]): int(r) for r in refs}
    np.testing.assert_allclose(s.turntable["Axis2_deg"].astype(float), tt["tilt_deg"], atol=1e-5)
    dt = s.turntable["dt_s"].astype(float)
    assert np.abs(dt).max() < 0.006  # the two clocks' jitter (1 ms each) after the offset
    directory = data / "6mm" / "s01"
    flat = session.read_png_samples(directory / "flat.png", s.pixels, session.FLAT_PNG)
    dark = session.read_png_samples(directory / "dark.png", s.pixels, session.DARK_PNG)
    np.testing.assert_array_equal(flat, sim.flat)
    np.testing.assert_array_equal(dark, sim.dark)
    assert s.flat_field is not None
    meta = s.meta
    assert meta["session"] == "s01" and meta["lens"] == "6mm" and meta["source"] == "measured"
    assert meta["sensor"]["pixels"] == 1436 and meta["turntable"]["accuracy_deg"] == 0.0005
    assert meta["extra"]["rig"] == "bench 2"
    record = meta["extra"]["import"]
    assert record["bits"] == 12 and record["matching"] == "time"
    assert record["unused_records"] == (len(tt["row"]) + 2) // 3  # the decoys
    # the console shows what was read and the checker's summary, one line per stripe
    assert f"imported {len(tt['row'])} captures of 1436 px: 12-bit samples" in out
    assert "by nearest time" in out and "3 stripes" in out
    assert not [p for p in directory.parent.iterdir() if p.name.startswith(".")]


@pytest.mark.parametrize("bits", [8, 10, 12, 16])
@pytest.mark.parametrize("msb", [False, True])
def test_each_bit_depth_in_one_multi_row_image(sim, tmp_path, bits, msb):
    """One PNG, one capture per row, at each depth: the contract's MSB-aligned samples."""
    codes = (sim.image[:40] >> (16 - bits)).astype(np.uint16)
    container = 8 if bits == 8 else 16
    stored = codes << (container - bits) if msb else codes
    path = tmp_path / "captures.png"
    cv2.imwrite(str(path), stored.astype(np.uint8 if container == 8 else np.uint16))
    got = importer.read_captures(path, SampleFormat(bits, msb_aligned=msb))
    png_bits = 8 if bits == 8 else 16
    np.testing.assert_array_equal(got.image, codes.astype(np.uint32) << (png_bits - bits))
    assert got.image.dtype == (np.uint8 if png_bits == 8 else np.uint16)
    assert got.names[3] == "captures.png row 3"


def test_rows_averaged_per_capture(sim, tmp_path):
    """Two rows per capture (row 2c and 2c + 1 differ by one code): the mean, kept in 16 bit."""
    codes = sim.image[:30] >> 8  # 8-bit codes
    pairs = np.repeat(codes, 2, axis=0).astype(np.uint8)
    pairs[1::2] = np.minimum(pairs[1::2].astype(int) + 1, 255)
    expected = np.rint((codes + pairs[1::2]) / 2 * 256).astype(np.uint16)
    one = tmp_path / "one.tif"
    cv2.imwrite(str(one), pairs)
    got = importer.read_captures(one, SampleFormat(8, rows_per_capture=2))
    np.testing.assert_array_equal(got.image, expected)
    assert got.rows_averaged == 2 and got.image.shape == (30, codes.shape[1])
    # the same pairs as a folder of 2-row files, and as a multi-page TIFF
    folder = tmp_path / "pairs"
    folder.mkdir()
    pages = [pairs[2 * c : 2 * c + 2] for c in range(30)]
    for c, page in enumerate(pages):
        cv2.imwrite(str(folder / f"c{c}.png"), page)
    np.testing.assert_array_equal(importer.read_captures(folder, SampleFormat(8)).image, expected)
    multi = tmp_path / "pages.tif"
    assert cv2.imwritemulti(str(multi), pages)
    got = importer.read_captures(multi, SampleFormat(8))
    np.testing.assert_array_equal(got.image, expected)
    assert got.names[1] == "pages.tif page 1"


def test_natural_order_and_times_from_file_names(sim, tmp_path):
    """Files named f_<us>.tif sort as numbers; `name:REGEX` gives each capture its time."""
    n = 25
    t_s = log_times(n)
    folder = tmp_path / "frames"
    folder.mkdir()
    for i in range(n):  # not zero-padded: lexical order would differ
        cv2.imwrite(str(folder / f"f_{round((t_s[i] - 999) * 1e6)}.tif"), sim.image[i : i + 1] >> 4)
    got = importer.read_captures(folder, SampleFormat(12))
    np.testing.assert_array_equal(got.image, sim.image[:n])
    times = importer.capture_times(got, CaptureTimes(r"name:f_(\d+)\.tif", unit_s=1e-6))
    np.testing.assert_allclose(times, t_s - 999, atol=1e-6)


# ------------------------------------------------------------- refusals -----


def small_rig(sim, root: Path, rows=range(60)) -> Path:
    """Captures `rows` of the simulated session (default the first 60: stripe 1 from its
    reference on, too few for its edges to reach u_m) as a rig saves them."""
    rows = np.asarray(rows)
    tt = {k: v[rows] for k, v in sim.turntable.items()}
    files = write_images(root / "frames", sim.image[rows] >> 4)
    t_s = log_times(rows.size)
    write_motion_log(root / "motion.csv", tt, t_s, decoys=False)
    write_capture_times(root / "frame_times.csv", files, t_s)
    (root / "template.yaml").write_text(yaml.safe_dump(TEMPLATE))
    return root


def refused(request: ImportRequest, out: Path) -> LinecalError:
    with pytest.raises(LinecalError) as e:
        importer.import_session(request, out)
    assert not out.exists() and not [p for p in out.parent.glob(".*")], "left something behind"
    assert e.value.fix
    return e.value


def test_mismatched_width_names_the_file(sim, tmp_path):
    rig = small_rig(sim, tmp_path / "rig")
    cv2.imwrite(str(rig / "frames" / "cap_17.tif"), (sim.image[16:17, :1400] >> 4))
    e = refused(rig_request(rig), tmp_path / "lab" / "s01")
    assert e.path.endswith("cap_17.tif") and "1400 px wide, but cap_1.tif is 1436 px" in e.problem


def test_mismatched_counts(sim, tmp_path):
    rig = small_rig(sim, tmp_path / "rig")
    (rig / "frames" / "cap_60.tif").unlink()
    in_order = LogColumns(pan="Axis1_mdeg", stripe="Line", reference="Aligned", pan_scale=1e-3)
    e = refused(rig_request(rig, columns=in_order, times=None), tmp_path / "lab" / "s01")
    assert e.path.endswith("motion.csv") and "60 records for 59 captures" in e.problem
    assert "--row-column" in e.fix and "--time-column" in e.fix
    # an image the capture-time table does not list
    cv2.imwrite(str(rig / "frames" / "cap_61.tif"), sim.image[60:61] >> 4)
    shutil.copy(rig / "frames" / "cap_59.tif", rig / "frames" / "cap_60.tif")
    e = refused(rig_request(rig), tmp_path / "lab" / "s01")
    assert e.path.endswith("frame_times.csv") and "cap_61.tif" in e.problem


def test_samples_beyond_the_stated_depth(sim, tmp_path):
    rig = small_rig(sim, tmp_path / "rig")
    cv2.imwrite(str(rig / "frames" / "cap_5.tif"), sim.image[4:5])  # MSB-aligned by mistake
    e = refused(rig_request(rig), tmp_path / "lab" / "s01")
    assert e.path.endswith("cap_5.tif") and "exceeds the 12-bit range (0 .. 4095)" in e.problem
    assert "--msb-aligned" in e.fix
    e = refused(rig_request(rig, samples=SampleFormat(12, msb_aligned=True)), tmp_path / "o")
    assert e.path.endswith("cap_1.tif") and "low 4 bits set" in e.problem
    cv2.imwrite(str(rig / "frames" / "cap_5.tif"), (sim.image[4:5] >> 8).astype(np.uint8))
    e = refused(rig_request(rig), tmp_path / "lab" / "s01")
    assert e.path.endswith("cap_5.tif")
    assert "1 rows of uint8, but cap_1.tif has 1 rows of uint16" in e.problem


def test_unmatched_times_say_how_far_apart_the_clocks_are(sim, tmp_path):
    rig = small_rig(sim, tmp_path / "rig")
    times = CaptureTimes(str(rig / "frame_times.csv"), "image", "ts_us", unit_s=1e-6)
    e = refused(rig_request(rig, times=times), tmp_path / "lab" / "s01")
    assert e.path.endswith("motion.csv") and "60 of 60 captures have no record within" in e.problem
    spans = re.search(r"captures span ([\d.]+) \.\. [\d.]+ s, the log ([\d.]+) \.\.", e.problem)
    assert float(spans[2]) - float(spans[1]) == pytest.approx(CLOCK_OFFSET_S, abs=0.01)
    assert "--time-offset" in e.fix


def test_non_monotonic_times(sim, tmp_path):
    rig = small_rig(sim, tmp_path / "rig")
    lines = (rig / "motion.csv").read_text().splitlines()
    lines[10], lines[11] = lines[11], lines[10]
    (rig / "motion.csv").write_text("\n".join(lines) + "\n")
    e = refused(rig_request(rig), tmp_path / "lab" / "s01")
    assert e.path.endswith("motion.csv") and "line 12: time" in e.problem
    assert "is not later than line 11" in e.problem
    # captures whose names sort against their times
    rig = small_rig(sim, tmp_path / "rig2")
    frames = rig / "frames"
    (frames / "cap_3.tif").rename(frames / "tmp.tif")
    (frames / "cap_4.tif").rename(frames / "cap_3.tif")
    (frames / "tmp.tif").rename(frames / "cap_4.tif")
    text = (rig / "frame_times.csv").read_text()
    text = (
        text.replace("cap_3.tif", "X").replace("cap_4.tif", "cap_3.tif").replace("X", "cap_4.tif")
    )
    (rig / "frame_times.csv").write_text(text)
    e = refused(rig_request(rig), tmp_path / "lab" / "s01")
    assert "capture times do not increase: cap_4.tif" in e.problem and "natural order" in e.fix


def test_unknown_column_lists_the_header(sim, tmp_path):
    rig = small_rig(sim, tmp_path / "rig")
    columns = dataclasses.replace(rig_request(rig).columns, pan="pan")
    e = refused(rig_request(rig, columns=columns), tmp_path / "lab" / "s01")
    assert e.path.endswith("motion.csv")
    assert "no column 'pan' (the header names 't_ms', 'Aligned', 'Axis2_deg'" in e.problem
    assert "--pan-column" in e.fix


def test_references_and_rows(sim, tmp_path):
    rig = small_rig(sim, tmp_path / "rig")
    text = (rig / "motion.csv").read_text().replace(";yes;", ";no;")
    (rig / "motion.csv").write_text(text)
    e = refused(rig_request(rig), tmp_path / "lab" / "s01")
    assert "stripe 1 has 0 reference captures" in e.problem and "--reference-first" in e.fix
    # --reference-first: the first capture of the stripe (the simulator's reference)
    first = dataclasses.replace(rig_request(rig).columns, reference=None)
    log = importer.read_log(rig / "motion.csv")
    caps = importer.read_captures(rig / "frames", SampleFormat(12))
    matching = importer.match_records(log, caps, first, rig_request(rig).times)
    tt = importer.turntable_of(log, matching, first)
    np.testing.assert_array_equal(tt["reference"], sim.turntable["reference"][:60])
    # row matching: a 1-based frame counter; a repeated and a missing row
    counter = LogColumns(pan="Axis1_mdeg", stripe="Line", reference="Aligned", row="frame")
    rows = ["frame,Axis1_mdeg,Line,Aligned\n"] + [
        f"{k + 1},{sim.turntable['pan_deg'][k] * 1e3:.4f},1,{'yes' if k == 0 else 'no'}\n"
        for k in range(60)
    ]
    (rig / "frames.csv").write_text("".join(rows))
    req = rig_request(rig, log=rig / "frames.csv", columns=counter, times=None)
    e = refused(req, tmp_path / "lab" / "s01")
    assert "line 61: row 60 is capture 60, but there are 60 captures (rows 0 .. 59)" in e.problem
    assert "--row-base" in e.fix
    based = dataclasses.replace(counter, row_base=1, pan_scale=1e-3)
    matching = importer.match_records(importer.read_log(rig / "frames.csv"), caps, based, None)
    np.testing.assert_array_equal(matching.record, np.arange(60))
    (rig / "frames.csv").write_text("".join([*rows[:5], rows[4], *rows[6:]]))
    e = refused(dataclasses.replace(req, columns=based), tmp_path / "lab" / "s01")
    assert "line 6: row 4 repeats line 5" in e.problem


def test_an_existing_session_is_replaced_only_when_asked(sim, tmp_path):
    stripe1 = np.flatnonzero(sim.turntable["stripe"] == 1)[::4]  # its whole sweep, every 4th
    rig = small_rig(sim, tmp_path / "rig", stripe1)
    out = tmp_path / "lab" / "s01"
    out.mkdir(parents=True)
    (out / "notes.txt").write_text("mine")
    with pytest.raises(LinecalError, match="exists and is not empty"):
        importer.import_session(rig_request(rig), out)
    with pytest.raises(LinecalError, match=r"holds no session\.yaml"):
        importer.import_session(rig_request(rig), out, overwrite=True)
    assert (out / "notes.txt").read_text() == "mine"
    shutil.rmtree(out)
    result = importer.import_session(rig_request(rig), out)
    assert result.captures == stripe1.size and (out / "captures.png").is_file()
    again = importer.import_session(rig_request(rig, meta={"session": "s02"}), out, overwrite=True)
    assert session.read_session_meta(out / "session.yaml")["session"] == "s02"
    assert [p.name for p in again.files] == ["captures.png", "session.yaml", "turntable.vnl"]
    assert sorted(p.name for p in out.parent.iterdir()) == ["s01"]


def test_cli_error_is_one_line_and_missing_metadata_names_the_options(sim, tmp_path):
    rig = small_rig(sim, tmp_path / "rig")
    out = tmp_path / "lab" / "s01"
    cmd = [str(TOOL), str(out), "--captures", str(rig / "frames"), "--log", str(rig / "motion.csv")]
    r = subprocess.run(
        [*cmd, "--capture-times", str(rig / "frame_times.csv"), *RIG_ARGS],
        capture_output=True,
        text=True,
        check=False,
    )
    assert r.returncode == 1 and r.stdout == ""
    (line,) = r.stderr.strip().splitlines()
    assert "session.yaml needs lens, session, nominal_focal_length_mm" in line
    assert "--lens, --session, --focal-length-mm" in line and "Fix:" in line
    assert not out.exists()


# ------------------------------------------------------------- workflow -----


def test_imported_session_runs_through_the_workflow(sim, imported, tmp_path):
    """16-bit TIFF frames (12-bit samples), a CSV log with timestamps on another clock:
    imported, then through the workflow to its certificate."""
    data, _ = imported
    (tmp_path / "small.yaml").write_text(yaml.safe_dump({"simulate": False}))
    target = "results/sessions/6mm/s01/certificate.html"
    snakemake(tmp_path, target, "--config", f"data_dir={data}")
    html = (tmp_path / target).read_text()
    assert "Calibration certificate: 6mm/s01" in html and "(k = 2)" in html
    cal = yaml.safe_load((tmp_path / "results/sessions/6mm/s01/calibration.yaml").read_text())
    truth = sim.truth["intrinsics"]
    assert cal["paper"]["converged"] is True
    assert cal["paper"]["fx_px"] == pytest.approx(truth["fx_px"], abs=1.0)
    assert cal["paper"]["u0_px"] == pytest.approx(truth["u0_px"], abs=0.3)
    assert cal["mrcal"]["fx_px"] == pytest.approx(truth["fx_px"], abs=1.0)


def test_times_of_one_multi_row_image_and_iso_log_times(sim, tmp_path):
    """Captures of one PNG get their times in order from a time-only CSV; a log in ISO 8601
    date-times (naive: UTC) matches camera times in epoch seconds; file mtimes serve too."""
    n = 40
    t_s = 1.8e9 + np.arange(n) * INTERVAL_S + np.random.default_rng(3).normal(0, 0.001, n)
    cv2.imwrite(str(tmp_path / "all.png"), sim.image[:n] >> 4)
    caps = importer.read_captures(tmp_path / "all.png", SampleFormat(12))
    (tmp_path / "times.csv").write_text("time\n" + "".join(f"{t:.6f}\n" for t in t_s))
    iso = [
        datetime.datetime.fromtimestamp(t, datetime.UTC).replace(tzinfo=None) for t in t_s + 0.002
    ]
    rows = [f"{stamp.isoformat()},{k % 7},{k + 0.5}\n" for k, stamp in enumerate(iso)]
    (tmp_path / "log.csv").write_text("when,stripe,pan_deg\n" + "".join(rows))
    columns = LogColumns(time="when", reference=None)
    log = importer.read_log(tmp_path / "log.csv")
    matching = importer.match_records(log, caps, columns, CaptureTimes(str(tmp_path / "times.csv")))
    np.testing.assert_array_equal(matching.record, np.arange(n))
    np.testing.assert_allclose(matching.dt_s, -0.002, atol=1e-5)
    # one time too few, and no file column to say which capture lacks it
    (tmp_path / "times.csv").write_text("time\n" + "".join(f"{t:.6f}\n" for t in t_s[1:]))
    with pytest.raises(LinecalError, match="39 capture times for 40 captures"):
        importer.match_records(log, caps, columns, CaptureTimes(str(tmp_path / "times.csv")))
    # a folder of files with their modification times
    files = write_images(tmp_path / "frames", sim.image[:n] >> 4)
    for path, t in zip(files, t_s, strict=True):
        os.utime(path, ns=(round(t * 1e9), round(t * 1e9)))
    caps = importer.read_captures(tmp_path / "frames", SampleFormat(12))
    np.testing.assert_allclose(importer.capture_times(caps, CaptureTimes("mtime")), t_s, atol=1e-6)


# ------------------------------------------------ header bound before decoding -----


def png_promising(width: int, height: int, bits: int = 8) -> bytes:
    """A PNG whose IHDR promises width x height grayscale samples, with one tiny IDAT:
    the chunk structure (and CRCs) of a real file, the rows not there."""
    import struct
    import zlib

    def chunk(kind: bytes, body: bytes) -> bytes:
        return (
            struct.pack(">I", len(body)) + kind + body + struct.pack(">I", zlib.crc32(kind + body))
        )

    ihdr = struct.pack(">IIBBBBB", width, height, bits, 0, 0, 0, 0)
    idat = zlib.compress(b"\0" * (width + 1))
    return b"\x89PNG\r\n\x1a\n" + chunk(b"IHDR", ihdr) + chunk(b"IDAT", idat) + chunk(b"IEND", b"")


def tiff_promising(pages: int, width: int, height: int, order: str = "<") -> bytes:
    """A classic TIFF of `pages` IFDs, each promising width x height 8-bit samples (the
    strips not there)."""
    import struct

    tag = order + "HHII"
    out, offset = bytearray((b"II*\0" if order == "<" else b"MM\0*") + b"\0\0\0\0"), 8
    struct.pack_into(order + "I", out, 4, offset)
    for k in range(pages):
        entries = [(256, 4, 1, width), (257, 4, 1, height), (258, 3, 1, 8), (277, 3, 1, 1)]
        nxt = offset + 2 + 12 * len(entries) + 4 if k < pages - 1 else 0
        out += struct.pack(order + "H", len(entries))
        for t, kind, count, value in entries:
            entry = struct.pack(tag, t, kind, count, 0)
            fmt = order + ("H" if kind == 3 else "I")
            entry = entry[:8] + struct.pack(fmt, value).ljust(4, b"\0")
            out += entry
        out += struct.pack(order + "I", nxt)
        offset = nxt
    return bytes(out)


@pytest.fixture
def no_decoding(monkeypatch):
    def refuse(*args, **kwargs):
        raise AssertionError("the image was decoded")

    for name in ("imread", "imreadmulti", "imcount", "imdecode"):
        monkeypatch.setattr(cv2, name, refuse)


@pytest.mark.parametrize(
    "name, data, problem",
    [
        # 2**16 x 2**15 = 2**31 samples: over pngfile.MAX_PNG_SAMPLES (2**30)
        ("huge.png", png_promising(65536, 32768), "more than the limit of 1,073,741,824"),
        # 4096 x 20000 x 2 bytes = 164 MB decoded from a file of a few hundred bytes
        ("bomb.png", png_promising(4096, 20_000, 16), "no capture compresses that far"),
        # two pages of 4096 x 10000 8-bit: 82 MB from a 100-byte file, either byte order
        ("bomb.tif", tiff_promising(2, 4096, 10_000), "4096 x 10000 px, 2 pages"),
        ("bomb-mm.tif", tiff_promising(2, 4096, 10_000, ">"), "no capture compresses that far"),
        ("huge.tif", tiff_promising(3, 32768, 16384), "(1,610,612,736 samples)"),
        ("photo.png", b"\xff\xd8\xff\xe0" + b"\0" * 100, "cannot be decoded as a PNG or TIFF"),
    ],
)
def test_rig_images_are_bounded_by_their_header_before_decoding(
    tmp_path, no_decoding, name, data, problem
):
    """pngfile's bounds (MAX_PNG_SAMPLES; BOMB_MIN_BYTES at MAX_COMPRESSION) on the rig's
    own images, from the header alone: refused with the file named, nothing decoded."""
    path = tmp_path / name
    path.write_bytes(data)
    with pytest.raises(LinecalError) as e:
        importer.read_image_pages(path)
    assert e.value.path == str(path) and problem in e.value.problem and e.value.fix


def test_rig_images_within_the_bound_are_read(tmp_path):
    """The header parser reads real files as written by OpenCV: a 16-bit PNG and a
    3-page TIFF, each page its own samples."""
    pages = [np.full((2, 64), 1000 * (k + 1), np.uint16) for k in range(3)]
    cv2.imwritemulti(str(tmp_path / "pages.tif"), pages)
    cv2.imwrite(str(tmp_path / "one.png"), pages[0])
    read = importer.read_image_pages(tmp_path / "pages.tif")
    assert [int(p[0, 0]) for p in read] == [1000, 2000, 3000]
    assert np.array_equal(importer.read_image_pages(tmp_path / "one.png")[0], pages[0])
