"""The docs' generated regions (benchmarks/docpages.py; rule docs, make docs).

Proves: a region is replaced, once, the prose around it kept byte for byte, and a
page without it gets it at its end; a mark without its end, or twice, is an error
naming the page; a table is made from known numbers (mean +- sd per lens of a CSV
written here, by hand arithmetic), its file's provenance commit stated; a region
whose file is missing is left as it is and said so; a file that cannot be read
leaves every page as it was, and so do broken marks on one page; a file without
provenance states the commit its declared companion names (the speed summary), or
says it is not recorded; a section is cut at the next heading of its level; every
declared region is marked once on its page in the repository, and the page the
realism suite writes is the one BLOCKS names.
"""

from __future__ import annotations

import csv
from pathlib import Path

import pytest
from conftest import ROOT

from benchmarks import docpages, realism
from linecal.errors import LinecalError


def region(name: str, text: str) -> str:
    return f"{docpages.BEGIN.format(name=name)}\n{text}\n{docpages.END}"


def test_a_region_is_replaced_once_and_the_prose_kept(tmp_path):
    page = tmp_path / "page.md"
    head, tail = "# Title\n\nprose before\n\n", "\n\nprose after\n"
    page.write_text(head + region("one", "old") + "\n\n" + region("two", "keep") + tail)
    docpages.write_block(page, "one", "first\n")
    docpages.write_block(page, "one", "second\n")
    text = page.read_text()
    assert text == head + region("one", "second") + "\n\n" + region("two", "keep") + tail
    other = tmp_path / "other.md"
    other.write_text("# Other\n")
    docpages.write_block(other, realism.DOC_REGION, "summary\n")
    assert other.read_text() == "# Other\n\n" + region("realism", "summary") + "\n"


def test_broken_marks_are_errors_naming_the_page(tmp_path):
    page = tmp_path / "page.md"
    page.write_text("x\n" + docpages.BEGIN.format(name="one") + "\nno end\n")
    with pytest.raises(LinecalError, match="no end mark") as e:
        docpages.write_block(page, "one", "t")
    assert e.value.path == str(page)
    page.write_text(region("one", "a") + region("one", "b"))
    with pytest.raises(LinecalError, match="marked twice"):
        docpages.write_block(page, "one", "t")


def test_section_stops_at_the_next_heading_of_its_level():
    text = "# Page\n\n## A\n\na text\n\n### A.1\n\nsub\n\n## B\n\nb text\n"
    assert docpages.section(text, "## A") == "a text\n\n### A.1\n\nsub\n"
    assert docpages.section(text, "## B") == "b text\n"
    with pytest.raises(LinecalError, match="no heading"):
        docpages.section(text, "## C")


def write_truth_csv(path, rows):
    columns = ["lens", "fx_err_px", "u0_err_px", "mrcal_fx_err_px", "mrcal_u0_err_px"]
    columns += ["mrcal_fx_err_sigma", "mrcal_u0_err_sigma", "distortion_err_px"]
    columns += ["mrcal_distortion_err_px"]
    with path.open("w", newline="") as f:
        w = csv.DictWriter(f, columns)
        w.writeheader()
        for r in rows:
            w.writerow(dict(zip(columns, r, strict=True)))


def test_tables_from_known_numbers_with_their_commit(tmp_path):
    results, root = tmp_path / "results", tmp_path / "repo"
    (results / "tables").mkdir(parents=True)
    (root / "docs").mkdir(parents=True)
    # 6mm: paper fx errors 0.1, 0.3 (mean 0.2, sd 0.141); fit fx errors 0.02, 0.04 at
    # 0.5 and 1 sigma (stated sigmas 0.04, 0.04: mean 0.04); 8mm: one session
    write_truth_csv(
        results / "tables" / "accuracy_vs_truth.csv",
        [
            ("6mm", 0.1, -1.0, 0.02, 0.5, 0.5, 1.0, 0.3, 0.01),
            ("6mm", 0.3, -3.0, 0.04, 1.5, 1.0, 3.0, 0.7, 0.05),
            ("8mm", 2.0, 4.0, 0.5, 0.2, 0.25, 2.0, 0.9, "nan"),
        ],
    )
    (results / "tables" / "accuracy_vs_truth.csv.provenance.yaml").write_text(
        "stage: tables\ngit:\n  commit: 0123456789abcdef0123456789abcdef01234567\n  dirty: false\n"
    )
    page = root / "docs" / "results.md"
    page.write_text("# R\n\n" + region("default-data", "old table") + "\n\nprose\n")
    blocks = [b for b in docpages.BLOCKS if b.name in ("default-data", "speed")]
    done = docpages.generate(results, root, blocks)
    text = page.read_text()
    assert text.startswith("# R\n\n") and text.endswith("\n\nprose\n") and "old" not in text
    assert "made at commit 0123456 (its provenance)" in text
    lines = {ln.split(" | ")[0]: ln.split(" | ") for ln in text.splitlines() if "mm |" in ln}
    assert lines["| 6mm"][1:4] == ["2", "+0.2 +- 0.14", "-2 +- 1.4"]
    assert lines["| 6mm"][4] == "+0.03 +- 0.014 (0.04)" and lines["| 6mm"][6] == "0.05 (0.7) |"
    assert lines["| 8mm"][1:3] == ["1", "+2 +- nan"] and lines["| 8mm"][4] == "+0.5 +- nan (2)"
    assert lines["| 8mm"][6] == "- (0.9) |"
    missing = results / "benchmarks" / "speed" / "floor.csv"
    assert done[1].endswith(f"kept as it is ({missing} does not exist)")


def test_an_unreadable_source_leaves_every_page_as_it_was(tmp_path):
    results, root = tmp_path / "results", tmp_path / "repo"
    (results / "tables").mkdir(parents=True)
    (root / "docs").mkdir(parents=True)
    (results / "tables" / "table4.md").write_text("### Table 4\n\n| a |\n")
    (results / "tables" / "accuracy_vs_truth.csv").write_text("lens,nothing_else\n6mm,1\n")
    page = root / "docs" / "results.md"
    before = "# R\n\n" + region("table4", "t4") + "\n" + region("default-data", "dd") + "\n"
    page.write_text(before)
    blocks = [b for b in docpages.BLOCKS if b.name in ("table4", "default-data")]
    with pytest.raises(LinecalError, match="cannot be read") as e:
        docpages.generate(results, root, blocks)
    assert e.value.path.endswith("accuracy_vs_truth.csv") and page.read_text() == before


def test_every_declared_region_is_marked_once_on_its_page():
    names = [(b.page, b.name) for b in docpages.BLOCKS]
    assert len(set(names)) == len(names)
    for page, name in names:
        body = (ROOT / page).read_text()
        assert body.count(docpages.BEGIN.format(name=name)) == 1, (page, name)
    realism_pages = [b.page for b in docpages.BLOCKS if b.name == realism.DOC_REGION]
    assert realism_pages == ["docs/benchmarks/accuracy.md"]  # make bench-realism's --doc
    assert "--doc docs/benchmarks/accuracy.md" in (ROOT / "Makefile").read_text()


def test_broken_marks_on_one_page_leave_every_page_as_it_was(tmp_path):
    results, root = tmp_path / "results", tmp_path / "repo"
    (results / "tables").mkdir(parents=True)
    (results / "benchmarks" / "speed").mkdir(parents=True)
    (root / "docs" / "benchmarks").mkdir(parents=True)
    (results / "tables" / "table4.md").write_text("### Table 4\n\n| a |\n")
    (results / "benchmarks" / "speed" / "summary.md").write_text("# Speed\n")
    good = root / "docs" / "results.md"
    good.write_text(region("table4", "t4") + "\n")
    broken = root / "docs" / "benchmarks" / "speed.md"
    broken.write_text(docpages.BEGIN.format(name="speed-summary") + "\nno end\n")
    blocks = [b for b in docpages.BLOCKS if b.name in ("table4", "speed-summary")]
    with pytest.raises(LinecalError, match="no end mark") as e:
        docpages.generate(results, root, blocks)
    assert e.value.path == str(broken) and good.read_text() == region("table4", "t4") + "\n"
    broken.write_text(region("speed-summary", "old") + "\n")
    docpages.generate(results, root, blocks)
    assert "| a |" in good.read_text() and "# Speed" in broken.read_text()


def test_the_speed_table_states_the_commit_its_summary_names(tmp_path):
    results, root = tmp_path / "results", tmp_path / "repo"
    speed = results / "benchmarks" / "speed"
    speed.mkdir(parents=True)
    (root / "docs").mkdir(parents=True)
    columns = "run,sessions,workflow_per_session_s,floor_per_session_s,ratio,cpu_ratio,load"
    (speed / "floor.csv").write_text(f"{columns}\ndefault,18,3.0,0.15,20.0,31.5,1.2\n")
    (speed / "summary.md").write_text("Configuration: cores 2; commit abcdef1.\n")
    page = root / "docs" / "results.md"
    page.write_text(region("speed", "") + "\n")
    docpages.generate(results, root, [b for b in docpages.BLOCKS if b.name == "speed"])
    text = page.read_text()
    assert "made at commit abcdef1 (summary.md)" in text
    assert "| default | 18 | 3.0 | 0.15 | **20.0** | 31.5 | 1.2 |" in text
    (speed / "summary.md").write_text("no commit here\n")
    docpages.generate(results, root, [b for b in docpages.BLOCKS if b.name == "speed"])
    assert "its commit not recorded" in page.read_text()


def test_the_mount_tables_from_the_benchmarks_summary(tmp_path):
    from benchmarks import bench_mount

    # two seeds of a 16 mm mount, by hand: fx errors +0.01, -0.01 px (sd 0.01414), bound
    # 0.02 -> spread / bound 0.71; RMS 0.01 px of a true fx of 4000 px: 0.00025 %
    rows = [
        {"converged": True, "fx_err_px": e, "u0_err_px": u, "crb_fx_px": 0.02,
         "crb_u0_px": 0.1, "fx_sigma_px": 0.02, "u0_sigma_px": 0.05, "fx_truth_px": 4000.0,
         "single_fx_sigma": s}
        for e, u, s in ((0.01, 0.2, 0.6), (-0.01, 0.0, 0.8))
    ] + [{"converged": False}]  # fmt: skip
    summary = bench_mount.scenario_summary("16mm", 5.0, rows)
    assert summary["fx_spread_over_bound"] == pytest.approx(0.014142 / 0.02, rel=1e-4)
    assert summary["fx_err_rms_pct"] == pytest.approx(0.00025)
    assert (summary["fx_within_2sigma"], summary["u0_within_2sigma"]) == (2, 1)
    results, root = tmp_path / "results", tmp_path / "repo"
    source = results / docpages.MOUNT / "two-distances.csv"
    source.parent.mkdir(parents=True)
    bench_mount.tableformat.write_csv(source, bench_mount.SUMMARY_COLUMNS, [summary])
    (root / "docs" / "benchmarks").mkdir(parents=True)
    page = root / "docs" / "benchmarks" / "mount.md"
    page.write_text(region("mount-two-distances", "old") + "\n")
    blocks = [b for b in docpages.BLOCKS if b.name == "mount-two-distances"]
    docpages.generate(results, root, blocks)
    row = next(ln for ln in page.read_text().splitlines() if ln.startswith("| 16mm"))
    assert row.split(" | ")[1:] == [
        "5 mm", "2/3", "0.71", "1.41", "0.02 (0.0005 %)", "0.7 (0.018 %)",
        "0.01 (0.00025 %)", "0.141", "2/2, 1/2 |",
    ]  # fmt: skip


def test_the_beyond_table_joins_the_truth_and_the_crosscheck(tmp_path, monkeypatch):
    tables = tmp_path / "beyond" / "tables"
    tables.mkdir(parents=True)
    truth_cols = ["lens", "path", "fx_err_px", "mrcal_fx_err_px", "mrcal_fx_err_sigma",
                  "mrcal_u0_err_px"]  # fmt: skip
    with (tables / "accuracy_vs_truth.csv").open("w", newline="") as f:
        w = csv.writer(f)
        w.writerow(truth_cols)
        w.writerow(["6mm", "b/06mm/s01", "13.9", "-0.01", "-0.8", "0.007"])
        w.writerow(["6mm", "b/06mm/s02", "nan", "0.011", "0.8", "-0.005"])
    with (tables / "crosscheck.csv").open("w", newline="") as f:
        w = csv.writer(f)
        w.writerow(["path", "axis_offset_z_mm", "axis_offset_z_sigma_mm"])
        w.writerow(["b/06mm/s02", "4.95", "0.006"])  # in another order than the truth's
        w.writerow(["b/06mm/s01", "4.97", "0.004"])
    text = docpages.beyond_by_lens(tables / "accuracy_vs_truth.csv")
    assert text.splitlines()[2] == (
        "| 6mm | +13.9, no result | -0.01, +0.011 (-0.8, +0.8) | +0.007, -0.005 "
        "| 4.97, 4.95 +- 0.005 |"
    )
    # the region's file is in the results folder of the config's run
    (tmp_path / "beyond.yaml").write_text(f"results_dir: {tmp_path / 'beyond'}\n")
    mine = docpages.Block("p.md", "beyond", "tables/accuracy_vs_truth.csv", docpages.beyond_by_lens,
                          config=str(tmp_path / "beyond.yaml"))  # fmt: skip
    assert mine.folder("results") == tmp_path / "beyond"
    block = next(b for b in docpages.BLOCKS if b.name == "beyond")
    assert block.folder("results") == Path("results-beyond")  # config/beyond.yaml's


# ------------------------------------------ the prose's measured sentences -----


def write_csv(path, columns, rows):
    path.parent.mkdir(parents=True, exist_ok=True)
    with path.open("w", newline="") as f:
        w = csv.writer(f)
        w.writerow(columns)
        w.writerows(rows)


PROVENANCE = "git:\n  commit: 0123456789abcdef0123456789abcdef01234567\n  dirty: {dirty}\n"


def test_the_verdict_sentence_counts_the_crosscheck_rows(tmp_path):
    tables = tmp_path / "tables"
    columns = ["lens", "session", "path", "cv_ok", "recommended", "verdict"]
    write_csv(
        tables / "crosscheck.csv",
        columns,
        [
            ("6mm", "s01", "d/06mm/s01", "true", "mrcal", "agree"),
            ("6mm", "s02", "d/06mm/s02", "false", "paper", "DIFFER (4.1 sigma): outliers"),
            ("6mm", "s03", "d/06mm/s03", "", "mrcal", "agree"),
        ],
    )
    write_csv(tables / "failed_sessions.csv", ["session_path", "stage"], [("d/06mm/s04", "x")])
    # 3 calibrated, s04 failed; mrcal recommended in s01 and s03, the paper in s02; s02
    # differs; halves compared in s01 (agree) and s02 (not)
    assert docpages.crosscheck_verdicts(tables / "crosscheck.csv") == (
        "3 sessions calibrated and 1 failed (`failed_sessions.csv`); the recommended method: "
        "mrcal in 2, paper in 1; the two methods agree within 3 sigma in 2 of 3 (verdict "
        "`agree`); the fit's split halves agree in 1 of the 2 sessions split.\n"
    )


def test_the_paper_rule_sentence_from_each_sessions_paper_yaml(tmp_path):
    results, root = tmp_path / "results", tmp_path / "repo"
    (root / "docs").mkdir(parents=True)
    for session, met in (("06mm/s01", "true"), ("06mm/s02", "false"), ("16mm/s01", "true")):
        folder = results / "sessions" / "lab" / session
        folder.mkdir(parents=True)
        (folder / "paper.yaml").write_text(
            f"paper:\n  fx_px: 1000.0\n  stop_rule:\n    met: {met}\n"
            "provenance:\n  config:\n    paper_solver:\n      rel_tol: 0.005\n"
            "      max_rounds: 15\n  " + PROVENANCE.format(dirty="false").replace("\n ", "\n   ")
        )
    page = root / "docs" / "results.md"
    page.write_text(region("paper-rule", "old") + "\n")
    blocks = [b for b in docpages.BLOCKS if b.name == "paper-rule"]
    assert docpages.sources(results, blocks) == sorted(
        str(p) for p in (results / "sessions").rglob("paper.yaml")
    )
    docpages.generate(results, root, blocks)
    text = page.read_text()
    assert "(3 files), made at commit 0123456 (their provenance)" in text
    # met in s01 of 06mm and s01 of 16mm: 2 of 3
    assert (
        "The paper's stop rule (0.5 % within 15 rounds) is met in 2 of 3 sessions: "
        "06mm 1 of 2, 16mm 1 of 1." in text
    )


def test_the_u0_bias_sentence_from_the_truth_table(tmp_path):
    path = tmp_path / "accuracy_vs_truth.csv"
    # 16mm paper u0 errors 1.0, 1.2, 1.4: mean 1.2, sd 0.2, se 0.2 / sqrt(3) = 0.115 (beyond
    # 2 se); the fit's 0.5, -0.5, 0: mean 0, se 0.5 / sqrt(3) = 0.289; 6mm paper +-0.1: se 0.1;
    # 6mm fit 0.02, 0.04: mean 0.03, se 0.01 (beyond 2 se)
    write_csv(
        path,
        ["lens", "u0_err_px", "mrcal_u0_err_px"],
        [
            ("6mm", 0.1, 0.02),
            ("6mm", -0.1, 0.04),
            ("16mm", 1.0, 0.5),
            ("16mm", 1.2, -0.5),
            ("16mm", 1.4, 0.0),
        ],
    )
    assert docpages.paper_u0_bias(path) == (
        "Mean `u0` error +- its standard error over the sessions: 6mm paper +0 +- 0.1 px, fit "
        "+0.03 +- 0.01 px; 16mm paper +1.2 +- 0.12 px, fit +0 +- 0.29 px. Beyond twice its "
        "standard error: the paper's at 16mm; the fit's at 6mm.\n"
    )


def test_the_mount_sentence_from_the_benchmarks_summary(tmp_path):
    from benchmarks import bench_mount

    path = tmp_path / "two-distances.csv"
    row = dict.fromkeys(bench_mount.SUMMARY_COLUMNS, 0)
    # 16mm: single 0.6 px over joint 0.016 px = 37.5x; 35mm: 17.5 / 0.125 = 140x, 0.0013 %
    rows = [
        row | {"lens": "16mm", "c_z_mm": 5, "seeds": 20, "converged": 20,
               "fx_spread_over_bound": 0.9, "u0_spread_over_bound": 0.8, "fx_sigma_px": 0.016,
               "fx_sigma_pct": 0.0004, "single_fx_sigma_px": 0.6, "fx_err_rms_px": 0.014,
               "u0_err_rms_px": 0.3, "fx_within_2sigma": 19, "u0_within_2sigma": 20},
        row | {"lens": "35mm", "c_z_mm": 5, "seeds": 20, "converged": 18,
               "fx_spread_over_bound": 1.1, "u0_spread_over_bound": 1.2, "fx_sigma_px": 0.125,
               "fx_sigma_pct": 0.0011, "single_fx_sigma_px": 17.5, "fx_err_rms_pct": 0.0013,
               "fx_within_2sigma": 17, "u0_within_2sigma": 16},
    ]  # fmt: skip
    bench_mount.tableformat.write_csv(path, bench_mount.SUMMARY_COLUMNS, rows)
    text = docpages.mount_summary(path)
    assert text.startswith(
        "38 of 40 joint fits converged; their `fx` and `u0` spread are 0.90-1.10 and "
        "0.80-1.20 of the joint Cramer-Rao bound; within 2 sigma (95 % expected): `fx` 36, "
        "`u0` 36 of 38; `fx`'s sigma is smaller than the better single session's by: 16mm "
        "37.5x (0.016 px, 0.0004 %); 35mm 140x (0.12 px, 0.0011 %)."
    )
    # issue 12: 35 mm fx RMS 0.0013 % < 0.02 % met; 16 mm fx 0.014 < 0.1 px but u0 0.3 > 0.25
    assert "fx_err_rms_pct at most 0.0013 (met)" in text
    assert "fx_err_rms_px at most 0.014, u0_err_rms_px at most 0.3 (missed)" in text
    assert "figures to beat" not in docpages.mount_summary(path, targets=False)


def test_the_drift_table_from_each_lens_drift_json(tmp_path):
    import json

    def doc(lens, verdict, diffs):
        sessions = [{"session": "s01"}] + [{"session": d[0]} for d in diffs]
        return {
            "lens": lens,
            "verdict": verdict,
            "history": {"sessions": sessions},
            "diffs": [
                {"session": s, "against": "s01", "max_abs_diff_px": px, "max_sigmas": z,
                 "rotation_deg": turn}
                for s, px, z, turn in diffs
            ],
        }  # fmt: skip

    a, b = tmp_path / "6mm" / "drift.json", tmp_path / "16mm" / "drift.json"
    a.parent.mkdir()
    b.parent.mkdir()
    a.write_text(json.dumps(doc("6mm", "stable", [("s02", 0.02, 0.5, 0.001)])))
    b.write_text(
        json.dumps(doc("16mm", "drifted", [("s02", 0.09, 3.0, -0.0447), ("s03", 0.05, 0.2, 0.01)]))
    )
    lines = docpages.drift_table([b, a]).splitlines()
    # 6mm first: its one pair; 16mm: the newest pair s03, and s02 farthest apart (3 sigmas)
    assert lines[2:] == [
        "| 6mm | stable | 2 | newest: s02 against s01 | 0.02 | 0.5 | +0.001 |",
        "| 16mm | drifted | 3 | newest: s03 against s01 | 0.05 | 0.2 | +0.01 |",
        "| 16mm | drifted | 3 | farthest: s02 against s01 | 0.09 | 3 | -0.0447 |",
    ]


def test_a_source_made_with_uncommitted_changes_is_flagged(tmp_path):
    results, root = tmp_path / "results", tmp_path / "repo"
    (root / "docs").mkdir(parents=True)
    source = results / "tables" / "table4.md"
    source.parent.mkdir(parents=True)
    source.write_text("### Table 4\n")
    page = root / "docs" / "results.md"
    page.write_text(region("table4", "old") + "\n")
    blocks = [b for b in docpages.BLOCKS if b.name == "table4"]
    for dirty in ("false", "true"):
        source.with_name("table4.md.provenance.yaml").write_text(PROVENANCE.format(dirty=dirty))
        done = docpages.generate(results, root, blocks)
        first = page.read_text().splitlines()[1]
        assert first.startswith(
            f"_Generated by `make docs` from `{source}`, made at commit 0123456"
        )
        assert (docpages.DIRTY in first) == (dirty == "true")
        assert done[0].startswith(
            f"- docs/results.md `table4`: {'WARNING' if dirty == 'true' else 'from'}"
        )


def test_the_committed_pages_regions_name_a_clean_commit():
    # results.md and mount.md: every region opens with the line naming its file and the
    # commit it was made at, none from a run with uncommitted changes (rerun it, make docs)
    for page in ("docs/results.md", "docs/benchmarks/mount.md"):
        body = (ROOT / page).read_text()
        names = [b.name for b in docpages.BLOCKS if b.page == page]
        for name in names:
            start, end = docpages._region(body, name)
            first = body[start:end].splitlines()[1]
            assert first.startswith("_Generated by `make docs` from `"), (page, name)
            assert "made at commit" in first and docpages.DIRTY not in first, (page, name)
