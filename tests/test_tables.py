"""Every table (linecal.tables) and the Table 1 CSV tool (linecal-tables).

Proves:
- eq. 17 on hand values, sign of the mean kept;
- the paper's own Table 1 (reference/zhou2017_table1.csv), fed to the
  linecal-tables console script as a user runs it, gives the paper's Table 4 and the
  focal-length and principal-point rows of Table 5 to printed precision (the
  distortion row follows a documented reading that the paper's numbers do not
  pin down; it is checked on a hand case only);
- workflow mode on hand-written calibration.yaml files: Table 1 order
  (nominal focal length, lens, session), Tables 2 and 3 are the chosen
  session's histories, accuracy_vs_truth equals hand-computed differences;
- bad input (a malformed CSV, a broken calibration.yaml, mixed sensors, one
  session per lens) is a LinecalError naming the file, and nothing is written;
- a session whose paper solve has no result is left out of Tables 1-5 and
  named below Table 1, a lens left with one session or none is named below
  Tables 4-5 with why; no result at all gives empty tables, not an error;
- Tables 2-3 come from a stable choice (the config's session, else the first
  built-in one whose solve converged, even when a session of one's own sorts
  first), named in the title and in a note;
- output is deterministic.
"""

import copy
import subprocess
import sys
from dataclasses import replace
from pathlib import Path

import pytest
import yaml

from linecal import tables
from linecal.errors import LinecalError
from linecal.tableformat import format_csv, format_markdown, write_texts
from linecal.tables import rsd_pct, table4, table5

REPO = Path(__file__).resolve().parents[1]
TOOL = Path(sys.executable).parent / "linecal-tables"  # the console script `make venv` installs
TABLE1 = REPO / "reference" / "zhou2017_table1.csv"


def is_sidecar(path):
    return path.name.endswith(".provenance.yaml")


def read_csv(path):
    lines = Path(path).read_text().splitlines()
    cols = lines[0].split(",")
    return [dict(zip(cols, line.split(","), strict=True)) for line in lines[1:]]


def test_rsd_hand():
    assert rsd_pct([1.0, 2.0, 3.0]) == pytest.approx(50.0, rel=1e-14)  # S = 1 (n - 1), mean 2
    assert rsd_pct([-1.0, -2.0, -3.0]) == pytest.approx(-50.0, rel=1e-14)
    with pytest.raises(LinecalError, match="at least 2"):
        rsd_pct([1.0])


def table1_cli(table1_csv, out):
    """linecal-tables on a Table 1 CSV, as a user runs it."""
    cmd = [str(TOOL), "--table1", str(table1_csv), "--out", str(out)]
    cmd += ["--pixel-pitch-um", "3.2", "--pixels", "1436"]
    return subprocess.run(cmd, capture_output=True, text=True, check=False)


def test_paper_tables_4_and_5_by_hand(tmp_path):
    out = tmp_path / "out"
    r = table1_cli(TABLE1, out)
    assert r.returncode == 0, r.stderr
    names = ("table4.csv", "table4.md", "table5.csv", "table5.md")
    assert r.stdout.split() == [str(out / n) for n in names]  # it prints what it wrote
    assert sorted(p.name for p in out.iterdir() if not is_sidecar(p)) == [
        "table4.csv",
        "table4.md",
        "table5.csv",
        "table5.md",
    ]
    t4 = {row["lens"]: row for row in read_csv(out / "table4.csv")}
    paper4 = {  # Table 4, as printed: fx, u0 (3 decimals), k1, k2 (3 significant digits)
        "6mm": (0.044, 0.062, -2.29, 8.22),
        "8mm": (0.045, 0.070, -6.10, 7.99),
        "16mm": (0.033, 0.092, -35.1, 32.6),
    }
    assert list(t4) == ["6mm", "8mm", "16mm"]
    for lens, (fx, u0, k1, k2) in paper4.items():
        row = t4[lens]
        assert round(float(row["fx_rsd_pct"]), 3) == fx, lens
        assert round(float(row["u0_rsd_pct"]), 3) == u0, lens
        assert float(f"{float(row['k1_rsd_pct']):.3g}") == k1, lens
        assert float(f"{float(row['k2_rsd_pct']):.3g}") == k2, lens
    t5 = {row["lens"]: row for row in read_csv(out / "table5.csv")}
    paper5 = {"6mm": (2.3, 1.6), "8mm": (3.0, 1.9), "16mm": (4.4, 2.9)}  # focal, principal point
    for lens, (focal, pp) in paper5.items():
        assert round(float(t5[lens]["focal_um"]), 1) == focal, lens
        assert round(float(t5[lens]["principal_point_um"]), 1) == pp, lens
    md = (out / "table4.md").read_text()
    assert md.startswith("### Table 4") and "| 8mm | 0.0450 | 0.0702 | -6.10 | 7.99 |" in md


def test_table5_distortion_hand_case():
    # field x in [0, 500/1000] (u0 = -0.5, 500 px): far end x = 0.5; s_k1 = sqrt(0.02), s_k2 = 0
    rows = [
        {"lens": "L", "session": s, "fx_px": 1000.0, "u0_px": -0.5, "k1": k1, "k2": 0.0}
        for s, k1 in [("a", 0.1), ("b", 0.3)]
    ]
    (row,) = table5(rows, {"L": (2.0, 500)})
    assert row["distortion_um"] == pytest.approx(1000 * 0.02**0.5 * 0.5**3 * 2.0, rel=1e-12)
    assert row["focal_um"] == 0.0 and row["principal_point_um"] == 0.0


def test_one_session_per_lens_is_an_error():
    rows = [{"lens": "6mm", "session": "1", "fx_px": 1.0, "u0_px": 1.0, "k1": 1.0, "k2": 1.0}]
    with pytest.raises(LinecalError, match="only 1 session"):
        table4(rows)


def test_formats_deterministic():
    cols = ["lens", "a", "n", "ok"]
    rows = [{"lens": "6mm", "a": 1 / 3, "n": 4, "ok": True}]
    assert format_csv(cols, rows) == "lens,a,n,ok\n6mm,0.3333333333,4,true\n"
    md = format_markdown("T", cols, rows, {"a": "sig3"})
    assert md == "### T\n\n| lens | a | n | ok |\n|---|---:|---:|---|\n| 6mm | 0.333 | 4 | yes |\n"


def test_write_texts_all_or_nothing(tmp_path):
    with pytest.raises(TypeError):
        write_texts({tmp_path / "a.csv": "fine\n", tmp_path / "b.csv": 12345})
    assert list(tmp_path.iterdir()) == []


def test_malformed_csv_names_the_file_and_writes_nothing(tmp_path):
    bad = tmp_path / "bad.csv"
    bad.write_text(
        "lens,session,fx_px,u0_px,k1\n6mm,1,1654.0,801.0,-0.09\n6mm,2,1654.1,800.4,-0.1\n"
    )
    out = tmp_path / "out"
    r = table1_cli(bad, out)
    assert r.returncode == 1 and str(bad) in r.stderr and "k2" in r.stderr
    assert not out.exists()
    bad.write_text(
        "lens,session,fx_px,u0_px,k1,k2\n6mm,1,1654.0,801.0,-0.09,0.2\n6mm,2,abc,800.4,-0.1,0.2\n"
    )
    with pytest.raises(LinecalError, match="line 3, column fx_px") as e:
        tables.write_table1_tables(out, bad, 3.2, 1436)
    assert e.value.path == str(bad)
    assert not out.exists()


def calibration(
    session_path, lens, session, focal_mm, fx, u0, k1, k2, t0, truth=None, pitch=3.2, pixels=1436
):
    """A calibration.yaml of format 1 as the solve stage writes it (short histories)."""
    doc = {
        "format": 1,
        "session_path": session_path,
        "lens": lens,
        "session": session,
        "nominal_focal_length_mm": focal_mm,
        "source": "synthetic",
        "sensor": {"pixels": pixels, "pixel_pitch_um": pitch, "image_center_px": 717.5},
        "paper": {
            "fx_px": fx,
            "u0_px": u0,
            "k1": k1,
            "k2": k2,
            "tan_theta0": t0,
            "converged": True,
            "iterations": 1,
            "message": "",
            "n_edges": 100,
            "history": {
                "intrinsics": [
                    {"iteration": 0, "fx_px": fx - 2.0, "tan_theta0": t0 + 0.001, "u0_px": u0 - 9},
                    {"iteration": 1, "fx_px": fx - 1.0, "tan_theta0": t0, "u0_px": u0 - 8},
                ],
                "joint": [
                    {"iteration": 0, "fx_px": fx - 1.0, "u0_px": u0 - 8, "k1": 0.0, "k2": 0.0},
                    {"iteration": 1, "fx_px": fx, "u0_px": u0, "k1": k1, "k2": k2},
                ],
            },
        },
        "applicability": {"alpha_deg": 0.0129, "beta_deg": 0.03, "ok": True},
    }
    if truth is not None:
        doc["truth"] = dict(zip(["fx_px", "u0_px", "k1", "k2", "tan_theta0"], truth, strict=True))
    return doc


def write_calibrations(tmp_path, docs):
    """calibration.yaml files under results/, and each truth as data/<session_path>/truth.yaml."""
    paths = []
    for i, doc in enumerate(docs):
        doc = dict(doc)
        truth = doc.pop("truth", None)
        p = tmp_path / "results" / f"c{i}" / "calibration.yaml"
        p.parent.mkdir(parents=True)
        p.write_text(yaml.safe_dump(doc, sort_keys=False))
        paths.append(p)
        if truth is not None:
            t = tmp_path / "data" / doc["session_path"] / "truth.yaml"
            t.parent.mkdir(parents=True)
            intrinsics = {k: truth[k] for k in ("fx_px", "u0_px", "k1", "k2")}
            t.write_text(
                yaml.safe_dump({"intrinsics": intrinsics, "tan_theta0": truth["tan_theta0"]})
            )
    return paths


DOCS = [  # deliberately out of order; "16mm" sorts before "6mm" as a string
    calibration("synthetic/16mm/s02", "16mm", "s02", 16.0, 4212.0, 986.0, -0.007, 0.08, -0.064),
    calibration(
        "synthetic/06mm/s02",
        "6mm",
        "s02",
        6.0,
        1654.0,
        800.5,
        -0.097,
        0.24,
        -0.050,
        truth=(1653.6, 801.0, -0.0983, 0.2418, -0.0505),
    ),
    calibration(
        "synthetic/16mm/s01",
        "16mm",
        "s01",
        16.0,
        4211.0,
        985.0,
        -0.008,
        0.07,
        -0.063,
        truth=(4211.4, 985.6, -0.0072, 0.0804, -0.0637),
    ),
    calibration("synthetic/06mm/s01", "6mm", "s01", 6.0, 1653.0, 801.5, -0.099, 0.25, -0.051),
]


def test_workflow_tables(tmp_path):
    paths = write_calibrations(tmp_path, DOCS)
    out = tmp_path / "tables"
    truths = {
        sp: tmp_path / "data" / sp / "truth.yaml"
        for sp in ("synthetic/06mm/s02", "synthetic/16mm/s01")
    }
    tables.write_workflow_tables(out, paths, truths=truths)
    names = sorted(p.name for p in out.iterdir() if not is_sidecar(p))
    for name in names:  # every table carries its provenance: inputs, and sessions per row
        side = yaml.safe_load((out / f"{name}.provenance.yaml").read_text())
        assert side["target"] == name and len(side["result_sha256"]) == 64
        assert {i["name"].split("[")[0] for i in side["inputs"]} == {"calibrations", "truths"}
    t1_side = yaml.safe_load((out / "table1.csv.provenance.yaml").read_text())
    assert t1_side["config"] == {"iteration_session": None}  # the data contract's key
    assert t1_side["rows"][0] == {"row": 0, "sessions": ["synthetic/06mm/s01"]}
    t4_side = yaml.safe_load((out / "table4.csv.provenance.yaml").read_text())
    assert sorted(t4_side["rows"][0]["sessions"]) == ["synthetic/06mm/s01", "synthetic/06mm/s02"]
    tables_written = ["table1", "table2", "table3", "table4", "table5", "accuracy_vs_truth"]
    tables_written.append("failed_sessions")  # written by the rule too (none failed here)
    assert names == sorted(f"{t}.{e}" for t in tables_written for e in ["csv", "md"])
    assert read_csv(out / "failed_sessions.csv") == []  # none failed
    t1 = read_csv(out / "table1.csv")
    assert [(r["lens"], r["session"]) for r in t1] == [
        ("6mm", "s01"),
        ("6mm", "s02"),
        ("16mm", "s01"),
        ("16mm", "s02"),
    ]
    assert list(t1[0]) == ["lens", "session", "fx_px", "u0_px", "k1", "k2"]
    assert float(t1[2]["fx_px"]) == 4211.0 and float(t1[0]["k2"]) == 0.25
    # Tables 2 and 3 default to the first session_path in sorted order: synthetic/06mm/s01
    t2 = read_csv(out / "table2.csv")
    assert list(t2[0]) == ["iteration", "fx_px", "tan_theta0", "u0_px"]
    assert [(int(r["iteration"]), float(r["fx_px"]), float(r["u0_px"])) for r in t2] == [
        (0, 1651.0, 792.5),
        (1, 1652.0, 793.5),
    ]
    assert float(t2[0]["tan_theta0"]) == pytest.approx(-0.050)
    t3 = read_csv(out / "table3.csv")
    assert list(t3[0]) == ["iteration", "fx_px", "u0_px", "k1", "k2"]
    assert [float(r["k1"]) for r in t3] == [0.0, -0.099]
    t4 = read_csv(out / "table4.csv")
    assert [r["lens"] for r in t4] == ["6mm", "16mm"]
    assert float(t4[0]["fx_rsd_pct"]) == pytest.approx(rsd_pct([1653.0, 1654.0]), rel=1e-9)
    acc = read_csv(out / "accuracy_vs_truth.csv")
    assert [(r["lens"], r["session"], r["path"]) for r in acc] == [
        ("6mm", "s02", "synthetic/06mm/s02"),
        ("16mm", "s01", "synthetic/16mm/s01"),
    ]
    hand = [  # estimate minus truth, by hand
        {
            "fx_err_px": 0.4,
            "u0_err_px": -0.5,
            "k1_err": 0.0013,
            "k2_err": -0.0018,
            "tan_theta0_err": 0.0005,
            "fx_err_um": 1.28,
            "u0_err_um": -1.6,
        },
        {
            "fx_err_px": -0.4,
            "u0_err_px": -0.6,
            "k1_err": -0.0008,
            "k2_err": -0.0104,
            "tan_theta0_err": 0.0007,
            "fx_err_um": -1.28,
            "u0_err_um": -1.92,
        },
    ]
    for row, want in zip(acc, hand, strict=True):
        for k, v in want.items():
            assert float(row[k]) == pytest.approx(v, abs=1e-9), k
    # another iteration session; the output is byte-identical on a rerun
    before = {p.name: p.read_bytes() for p in out.iterdir()}
    tables.write_workflow_tables(out, paths, "synthetic/16mm/s02", truths)
    assert [float(r["fx_px"]) for r in read_csv(out / "table3.csv")] == [4211.0, 4212.0]
    tables.write_workflow_tables(out, paths, truths=truths)
    assert {p.name: p.read_bytes() for p in out.iterdir()} == before


def test_workflow_without_truth_has_no_accuracy_table(tmp_path):
    docs = [d for d in DOCS if "truth" not in d]
    docs += [
        calibration("real/06mm/s03", "6mm", "s03", 6.0, 1653.5, 801.0, -0.098, 0.24, -0.05),
        calibration("real/16mm/s03", "16mm", "s03", 16.0, 4211.5, 985.5, -0.007, 0.08, -0.06),
    ]
    paths = write_calibrations(tmp_path, docs)
    written = tables.write_workflow_tables(tmp_path / "t", paths)
    assert "accuracy_vs_truth.csv" not in {p.name for p in written}
    assert len(written) == 12  # Tables 1-5 and failed_sessions, CSV and Markdown


@pytest.mark.parametrize(
    ("change", "match"),
    [
        (lambda d: d["paper"].pop("k2"), "no paper.k2"),
        (lambda d: d["sensor"].update(pixel_pitch_um=5.5), "different lens names"),
        (lambda d: d["paper"]["history"]["joint"][1].update(k1="x"), "joint\\[1\\].k1"),
        (lambda d: d.update(format=2), "format 1"),
    ],
)
def test_bad_calibration_names_the_file_and_writes_nothing(tmp_path, change, match):
    docs = yaml.safe_load(yaml.safe_dump(DOCS))
    change(docs[3])
    paths = write_calibrations(tmp_path, docs)
    out = tmp_path / "tables"
    with pytest.raises(LinecalError, match=match) as e:
        tables.write_workflow_tables(out, paths)
    assert str(paths[3]) in str(e.value)  # mixed sensors: both files are named
    assert not out.exists()


def unsolved(doc):
    """The calibration.yaml of `doc`'s session with a paper solve that has no result."""
    doc = yaml.safe_load(yaml.safe_dump(doc))
    nan = float("nan")
    doc["paper"].update(fx_px=nan, u0_px=nan, k1=nan, k2=nan, tan_theta0=nan, converged=False)
    doc["paper"]["message"] = "only 3 edges with a crossing"
    doc["paper"]["history"] = {"intrinsics": [], "joint": []}
    return doc


def test_sessions_and_lenses_left_out_are_named(tmp_path):
    docs = [d for d in DOCS if d["session_path"] != "synthetic/16mm/s02"]
    docs.append(unsolved(next(d for d in DOCS if d["session_path"] == "synthetic/16mm/s02")))
    lone = calibration("real/35mm/s01", "35mm", "s01", 35.0, 10937.0, 690.0, 0.03, 0.0, 0.01)
    docs += [lone, unsolved(calibration("real/25mm/s01", "25mm", "s01", 25.0, 1, 1, 0, 0, 0))]
    out = tmp_path / "tables"
    tables.write_workflow_tables(out, write_calibrations(tmp_path, docs))
    t1 = read_csv(out / "table1.csv")
    assert [r["session"] for r in t1 if r["lens"] == "16mm"] == ["s01"]
    md1 = (out / "table1.md").read_text()
    assert "Left out: synthetic/16mm/s02: the paper's method gave no result (only 3 edges" in md1
    assert [r["lens"] for r in read_csv(out / "table4.csv")] == ["6mm"]
    for name in ("table4", "table5"):
        md = (out / f"{name}.md").read_text()
        assert "Left out: 16mm: one session only" in md
        assert "Left out: 35mm: one session only" in md
        assert "Left out: 25mm: no session's paper solve converged" in md


def test_no_paper_result_at_all_gives_empty_tables(tmp_path):
    out = tmp_path / "tables"
    tables.write_workflow_tables(out, write_calibrations(tmp_path, [unsolved(d) for d in DOCS]))
    for name in ("table1", "table2", "table3", "table4", "table5"):
        assert read_csv(out / f"{name}.csv") == [], name
    assert "no session's paper solve converged" in (out / "table2.md").read_text()
    tables.write_workflow_tables(tmp_path / "none", [])  # e.g. after every session failed
    assert read_csv(tmp_path / "none" / "table1.csv") == []


def test_tables_2_3_prefer_the_built_in_sessions(tmp_path):
    own = calibration("lab/06mm/a", "6mm", "a", 6.0, 1650.0, 800.0, -0.1, 0.25, -0.05)
    paths = write_calibrations(tmp_path, [*DOCS, own])
    out = tmp_path / "tables"
    tables.write_workflow_tables(out, paths, builtin="synthetic")
    md = (out / "table2.md").read_text()
    assert md.startswith(
        "### Table 2. Section 2.2 iterations (no distortion), session synthetic/06mm/s01"
    )
    assert "the first built-in session (synthetic/) whose paper solve converged" in md
    # without a built-in folder: the first in sorted order (lab/ before synthetic/)
    tables.write_workflow_tables(out, paths)
    assert "session lab/06mm/a" in (out / "table3.md").read_text()
    # the config's choice, unless its solve has no result
    tables.write_workflow_tables(out, paths, "synthetic/16mm/s01", builtin="synthetic")
    assert "chosen by config iteration_tables_session" in (out / "table2.md").read_text()
    docs = [unsolved(DOCS[2]) if d is DOCS[2] else d for d in DOCS]
    paths = write_calibrations(tmp_path / "b", docs)
    tables.write_workflow_tables(out, paths, "synthetic/16mm/s01", builtin="synthetic")
    md = (out / "table2.md").read_text()
    assert "session synthetic/06mm/s01" in md.splitlines()[0]
    assert "names synthetic/16mm/s01, whose paper solve did not converge" in md


def test_mounts_table_shows_every_fitted_coefficient(tmp_path):
    """An LENSMODEL_OPENCV8 mount's k3..k6 get columns; an OPENCV4 mount leaves them empty."""
    k = {"k1": -0.09, "k2": 0.21, "k3": 0.0125, "k4": -0.25, "k5": 0.031, "k6": 1.5}
    paths = []
    for mount, model, ks in (
        ("a4", "LENSMODEL_OPENCV4", ("k1", "k2")),
        ("b8", "LENSMODEL_OPENCV8", tuple(k)),
    ):
        m = {"lensmodel": model, "fx_px": 1650.0, "fx_sigma_px": 0.1, "u0_px": 800.0}
        m |= {"u0_sigma_px": 0.2, **{c: k[c] for c in ks}}
        doc = {"mount": {"id": mount}, "mrcal": m, "sessions": [f"lab/{mount}/s01"]}
        path = tmp_path / mount / "calibration.yaml"
        path.parent.mkdir()
        path.write_text(yaml.safe_dump(doc | {"axis_offset_mm": [1.0, -2.0]}))
        paths.append(path)
    tables.write_mounts_table(tmp_path / "t", paths)
    rows = read_csv(tmp_path / "t" / "mounts.csv")
    assert list(rows[0])[6:12] == ["k1", "k2", "k3", "k4", "k5", "k6"]
    assert [r["k3"] for r in rows] == ["", "0.0125"] and rows[1]["k6"] == "1.5"
    md = (tmp_path / "t" / "mounts.md").read_text()
    assert "| -0.25000 | 0.03100 | 1.50000 |" in md


def test_a_new_table1_column_is_one_declaration(tmp_path, monkeypatch):
    """One Column appended to tables.TABLE1 (the worked example in docs/code-map.md): Table 1's
    CSV and Markdown show it, the paper's reference CSV (without it) is still read and gives
    the same Tables 4-5; declared with rsd, Table 4 states its eq. 17 as well."""
    before = tmp_path / "before"
    assert table1_cli(TABLE1, before).returncode == 0
    docs = copy.deepcopy(DOCS)
    for i, d in enumerate(docs):
        d["paper"]["fx_sigma_px"] = 0.125 * (i + 1)  # 0.125, 0.25, ...: exact in binary
    new = tables.Column("fx_sigma_px", "px", "fx_sigma_px", "%.2f")
    monkeypatch.setattr(tables, "TABLE1", (*tables.TABLE1, new))
    out = tmp_path / "t"
    tables.write_workflow_tables(out, write_calibrations(tmp_path, docs))
    t1 = read_csv(out / "table1.csv")
    assert list(t1[0]) == ["lens", "session", "fx_px", "u0_px", "k1", "k2", "fx_sigma_px"]
    # sorted as Table 1 lists them: 6mm s01 (DOCS[3]), 6mm s02 (DOCS[1]), 16mm s01, 16mm s02
    assert [r["fx_sigma_px"] for r in t1] == ["0.5", "0.25", "0.375", "0.125"]
    md = (out / "table1.md").read_text()
    assert "| k2 | fx_sigma_px |" in md and "| 0.2500 | 0.50 |" in md
    rsd = ["fx_rsd_pct", "u0_rsd_pct", "k1_rsd_pct", "k2_rsd_pct"]
    assert list(read_csv(out / "table4.csv")[0]) == ["lens", *rsd]  # no rsd: not in Table 4
    after = tmp_path / "after"
    r = table1_cli(TABLE1, after)  # a subprocess: the declaration as shipped
    assert r.returncode == 0, r.stderr
    rows = tables.read_table1_csv(TABLE1)  # this process: with the new column declared
    got = tables.paper_tables(rows, {r["lens"]: (3.2, 1436) for r in rows})[0].rows
    want = read_csv(before / "table4.csv")  # %.10g in the CSV
    assert [r["lens"] for r in got] == [r["lens"] for r in want]
    for g, w in zip(got, want, strict=True):
        assert list(g) == list(w)
        assert [g[k] for k in rsd] == pytest.approx([float(w[k]) for k in rsd], rel=1e-9)
    monkeypatch.setattr(tables, "TABLE1", (*tables.TABLE1[:-1], replace(new, rsd=True)))
    tables.write_workflow_tables(out, write_calibrations(tmp_path / "rsd", docs))
    t4 = read_csv(out / "table4.csv")
    assert list(t4[0])[-1] == "fx_sigma_rsd_pct"
    # 6mm: 0.5 and 0.25, S = 0.25 / sqrt(2), mean 0.375
    assert float(t4[0]["fx_sigma_rsd_pct"]) == pytest.approx(100 * 0.25 / 2**0.5 / 0.375)
    with pytest.raises(LinecalError, match=r"missing column\(s\) fx_sigma_px"):
        tables.read_table1_csv(TABLE1)  # an RSD needs the column
