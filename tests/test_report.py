"""`snakemake --report` on a small configuration: one HTML file with every table and figure.

Two lenses (6 and 16 mm) x two synthetic sessions x three stripes, run in a
temporary --directory; then the report. It must exist and embed each table
of results/tables/ (table1-5, accuracy_vs_truth, crosscheck, failed_sessions)
and at least one PNG of each figure kind (the four per session, the two
across sessions), with their captions.
"""

import re
import subprocess
import sys
from pathlib import Path

import yaml

ROOT = Path(__file__).resolve().parents[1]
SNAKEFILE = ROOT / "Snakefile"
SNAKEMAKE = Path(sys.executable).parent / "snakemake"
SMALL = {
    "simulation": {"sessions_per_lens": 2, "lenses": ["06mm", "16mm"], "board": {"stripes": 3}}
}
TABLES = [
    "table1",
    "table2",
    "table3",
    "table4",
    "table5",
    "accuracy_vs_truth",
    "crosscheck",
    "failed_sessions",
]
FIGURES = ["residuals", "distortion", "convergence", "sweep", "repeatability", "applicability"]
PNG_BASE64 = "iVBORw0KGgo"  # the PNG signature, base64-encoded


def snakemake(workdir: Path, *args: str) -> None:
    cmd = [
        str(SNAKEMAKE),
        "--snakefile", str(SNAKEFILE),
        "--directory", str(workdir),
        "--configfile", str(ROOT / "config" / "config.yaml"), str(workdir / "small.yaml"),
        "--cores", "2",
        *args,
    ]  # fmt: skip
    r = subprocess.run(cmd, capture_output=True, text=True, check=False)
    if r.returncode != 0:
        raise AssertionError(f"snakemake failed:\n{r.stdout[-3000:]}\n{r.stderr[-5000:]}")


def test_report_has_every_table_and_figure(tmp_path):
    (tmp_path / "small.yaml").write_text(yaml.safe_dump(SMALL))
    snakemake(tmp_path)
    report = tmp_path / "report.html"
    snakemake(tmp_path, "--report", str(report))
    assert report.is_file() and report.stat().st_size > 100_000
    html = report.read_text()
    for name in TABLES:
        assert re.search(rf"filename={name}\.csv;base64,", html), f"table {name} not in the report"
    for name in FIGURES:
        found = re.findall(rf"data:image/png;[^,]*filename={name}\.png;base64,{PNG_BASE64}", html)
        assert found, f"no {name}.png image in the report"
    assert len(re.findall(r"filename=residuals\.png;base64,", html)) == 4  # one per session
    assert "Zhou" in html and "doi.org/10.11834/jig.170066" in html  # report/workflow.rst
    assert "Section 3.3" in html  # the figures' captions
