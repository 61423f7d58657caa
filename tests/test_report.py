"""A user's run, report and audit on a small configuration, as a user would do them.

Two lenses (6 and 16 mm) x two synthetic sessions x three stripes, in a
temporary --directory:

- the first run's console fits on a screen: the plan, the progress, one
  closing line; no job blocks, no "Shell command: None", no rule `all`
  echoing its inputs (the lines and bytes are printed for the record);
- the run draws every session's figures (one job per lens folder), and
  `make report` (`--report` alone) then holds every table as an HTML page
  titled as the paper's ("Table 4: relative standard deviations, %"), a
  certificate per session, every figure, and a landing page with the results
  per lens; a headless Chromium shows a rendered table there and in a table's
  page (Debian's chromium: installed here when CI=true and we are root with
  apt, else the browser check is skipped and says why);
- after a session is broken (truncated captures.png) and the run repeated
  with --keep-going, the failure is shown once with its file, problem and
  fix, `--report` still works and names it, without its old certificate;
  after a session is added and not yet computed, `--report` works too and
  lists it as not computed (it used to fail "marked for report but does not
  exist");
- `make audit` prints the verdict and the next step, exit 0 when all is
  well and 1 otherwise, without Snakemake's "Exiting because a job execution
  failed ... WorkflowError".
"""

import base64
import os
import re
import shutil
import subprocess
from pathlib import Path

import pytest
import yaml
from conftest import SMALL_WORKFLOW, apt_lock, copy_workflow, workflow_cmd

ROOT = Path(__file__).resolve().parents[1]
SMALL = SMALL_WORKFLOW
TABLES = {
    "table1": "Table 1: repeated calibration results",
    "table2": "Table 2: iterative process of the internal parameters (Section 2.2)",
    "table3": "Table 3: iterative process of the internal and distortion parameters",
    "table4": "Table 4: relative standard deviations, %",
    "table5": "Table 5: calibration accuracy, um",
    "accuracy_vs_truth": "Accuracy: estimate minus truth",
    "crosscheck": "Cross-check: the paper's method against the generalised fit",
    "failed_sessions": "Failed sessions: file, problem and fix",
    "sessions": "Sessions: the answer of record of every session",
}
FIGURES = ["residuals", "distortion", "convergence", "sweep", "repeatability", "applicability"]
PNG_BASE64 = "iVBORw0KGgo"  # the PNG signature, base64-encoded
BROKEN = "synthetic/06mm/s01"
# what the stage scripts print themselves (their warnings, under linecal's console)
STAGE_OUTPUT = re.compile(
    r"^(simulate|extract_edges|solve_paper|fit_mrcal|calibration|certificate|session_figures\w*"
    r"|aggregate_figures|tables|crosscheck): "
)
ADDED = "lab/16mm/new"


def snakemake(workdir: Path, *args: str, ok: bool = True) -> str:
    cmd = workflow_cmd(workdir, *args)
    r = subprocess.run(cmd, capture_output=True, text=True, check=False)
    console = r.stdout + r.stderr
    if (r.returncode == 0) != ok:
        raise AssertionError(f"snakemake exit {r.returncode}:\n{console[-6000:]}")
    return console


def embedded(html: str, name: str, mime: str = "text/html") -> list[str]:
    """The decoded files `name` that the report embeds as data URIs."""
    found = re.findall(
        rf"data:{mime};[^,]*filename={re.escape(name)};base64,([A-Za-z0-9+/=]+)", html
    )
    return [base64.b64decode(b).decode() for b in found]


@pytest.fixture(scope="module")
def run(small_workflow, tmp_path_factory):
    """A copy of the shared small run (conftest.small_workflow, its first console) and
    its report as `make report` makes it: --report alone (the run drew every session's
    figures, one job per lens folder)."""
    src, console = small_workflow
    workdir = copy_workflow(src, tmp_path_factory.mktemp("report") / "run")
    report = workdir / "report.html"
    drawn = sorted((workdir / "results" / "figures" / "sessions").rglob("*.png"))
    assert len(drawn) == 4 * 4  # four figures of each of the four sessions
    assert "Nothing to be done" in snakemake(workdir, "-n", "figures")
    snakemake(workdir, "--report", str(report))
    return {"dir": workdir, "console": console, "html": report.read_text()}


def test_first_run_console_fits_on_a_screen(run):
    console = run["console"]
    lines = console.splitlines()
    print(f"first run of the small configuration: {len(lines)} lines, {len(console)} bytes")
    ours = [line for line in lines if not STAGE_OUTPUT.match(line)]
    assert ours[0].startswith("Using workflow specific profile")
    assert re.match(r"linecal: \d+ jobs to run \(\d+ simulate, ", ours[1])
    assert re.match(r"linecal: (\d+) of \1 steps \(100%\) done in ", ours[-1])
    assert all(re.match(r"\d+ of \d+ steps \(\d+%\) done, ", x) for x in ours[2:-1]), ours
    assert len(ours) <= 14  # one progress line per tenth of the run (on a pipe)
    for noise in (
        "Shell command",
        "localrule",
        "Select jobs",
        "jobid:",
        "reason:",
        "results/figures/sessions/synthetic/16mm/s02/sweep.png, ",
    ):
        assert noise not in console, noise


def test_report_has_every_table_as_a_titled_page(run):
    html = run["html"]
    for name, title in TABLES.items():
        pages = embedded(html, f"{name}.html")
        assert len(pages) == 1, f"table {name} not in the report"
        assert f"<h1>{title}" in pages[0].replace("&#x27;", "'"), name
        assert "<table>" in pages[0], name
        assert ("<td" in pages[0]) == (name != "failed_sessions"), name  # none failed
    table4 = embedded(html, "table4.html")[0]
    assert re.search(r"<td>6mm</td><td class=\"num\">[0-9.]+</td>", table4)


def test_report_has_a_certificate_per_session_and_every_figure(run):
    html = run["html"]
    certificates = embedded(html, "certificate.html")
    assert len(certificates) == 4
    assert all(re.search(r"fx = [0-9.]+ ± [0-9.]+ px \(k = 2\)", c) for c in certificates)
    for name in FIGURES:
        png = rf"data:image/png;[^,]*filename={name}\.png;base64,{PNG_BASE64}"
        assert re.search(png, html), f"no {name}.png in the report"
    assert len(re.findall(r"filename=residuals\.png;base64,", html)) == 4  # one per session
    assert "doi.org/10.11834/jig.170066" in html and "Results per lens" in html
    assert (run["dir"] / "results" / "sessions" / BROKEN / "certificate.html").is_file()


def chromium() -> str:
    """Debian's chromium: found, or installed when CI=true as root with apt, else skip."""
    for name in ("chromium", "chromium-browser"):
        if shutil.which(name):
            return shutil.which(name)
    can = os.environ.get("CI") == "true" and os.geteuid() == 0 and shutil.which("apt-get")
    if not can:
        pytest.skip("no chromium (Debian: apt-get install chromium; CI=true installs it here)")
    env = {**os.environ, "DEBIAN_FRONTEND": "noninteractive"}
    with apt_lock():
        for cmd in (["apt-get", "update", "-qq"], ["apt-get", "install", "-y", "-qq", "chromium"]):
            subprocess.run(cmd, check=True, env=env, capture_output=True, timeout=900)
    return shutil.which("chromium")


def dump_dom(browser: str, page: Path) -> str:
    cmd = [
        browser,
        "--headless",
        "--no-sandbox",
        "--disable-gpu",
        "--disable-dev-shm-usage",
        "--virtual-time-budget=5000",
        "--dump-dom",
        page.as_uri(),
    ]
    return subprocess.run(cmd, capture_output=True, text=True, timeout=120, check=True).stdout


def test_a_browser_shows_rendered_tables(run, tmp_path):
    browser = chromium()
    landing = dump_dom(browser, run["dir"] / "report.html")  # the page after its scripts ran
    m = re.search(r"Results per lens.*?(<table>.*?</table>)", landing, re.S)
    assert m, "no rendered table on the landing page"
    rows = re.findall(r"<tr><td>(\d+mm)</td><td class=\"num\">(\d+)</td>", m.group(1))
    assert rows == [("6mm", "2"), ("16mm", "2")]
    assert re.search(r"1653\.\d+ ± \d", m.group(1)) and re.search(r"4211\.\d+ ± \d", m.group(1))
    page = tmp_path / "table4.html"
    page.write_text(embedded(run["html"], "table4.html")[0])
    dom = dump_dom(browser, page)
    assert "<h1>Table 4: relative standard deviations, %</h1>" in dom
    assert len(re.findall(r'<td class="num">', dom)) >= 8  # 2 lenses x 4 RSDs


def make_audit(workdir: Path) -> subprocess.CompletedProcess:
    cmd = ["make", "--no-print-directory", "-C", str(ROOT), "audit", f"WORKDIR={workdir}"]
    return subprocess.run(cmd, capture_output=True, text=True, check=False)


def test_make_audit_after_a_good_run(run):
    r = make_audit(run["dir"])
    assert r.returncode == 0, r.stdout + r.stderr
    assert "audit: every result matches its inputs" in r.stdout


@pytest.fixture(scope="module")
def broken(run):
    """The run repeated with --keep-going after BROKEN's captures.png was truncated."""
    png = run["dir"] / "data" / BROKEN / "captures.png"
    png.write_bytes(png.read_bytes()[:5000])
    console = snakemake(run["dir"], "--keep-going", ok=False)
    report = run["dir"] / "report_broken.html"
    snakemake(run["dir"], "--report", str(report))
    return {"console": console, "html": report.read_text()}


def test_a_failed_session_is_shown_with_its_file_problem_and_fix(broken):
    console = broken["console"]
    failed = [line for line in console.splitlines() if line.startswith("FAILED ")]
    assert failed == [
        f"FAILED extract_edges {BROKEN}: error: data/{BROKEN}/captures.png: truncated PNG "
        "('IDAT' chunk needs 8237 bytes, file has 5000). Fix: copy the file again; it is "
        f"incomplete (log: results/logs/extract_edges/{BROKEN}.log)"
    ]
    for noise in ("RuleException", "CalledProcessError", "Exiting because", "WorkflowError"):
        assert noise not in console, noise
    assert console.splitlines()[-1].startswith("linecal: 1 of ")


def test_a_failed_session_error_is_printed_once(broken):
    assert broken["console"].count("truncated PNG") == 1


def test_report_after_a_failure_names_it_without_its_old_results(broken):
    html = broken["html"]
    assert "Failed sessions (1)" in html and "truncated PNG" in html
    certificates = embedded(html, "certificate.html")
    assert len(certificates) == 3 and not any(BROKEN in c for c in certificates)


def test_make_audit_prints_its_verdict_and_the_next_step(run, broken):
    """After the failed run nothing of the broken session is left to audit (all ok); a
    good session's log edited afterwards makes its results stale: the verdict and the
    next step, not a crash."""
    assert make_audit(run["dir"]).returncode == 0
    log = next(
        p for p in sorted((run["dir"] / "data").rglob("turntable.vnl")) if BROKEN not in str(p)
    )
    before = log.read_bytes()
    try:
        log.write_bytes(before + b"## edited after the run\n")
        r = make_audit(run["dir"])
    finally:
        log.write_bytes(before)
    out = r.stdout + r.stderr
    assert r.returncode != 0
    assert re.search(r"linecal-audit: \d+ results: \d+ ok, \d+ stale", out), out
    # the results made from the log, and the report's pages made from them (which only
    # `make report` rewrites)
    assert (
        "next: make run (recomputes what changed), then make report (its pages), "
        "then make audit again"
    ) in out
    for noise in ("Exiting because", "WorkflowError", "Traceback"):
        assert noise not in out


def test_report_with_a_session_not_computed_yet(run, broken):
    source = run["dir"] / "data" / "synthetic" / "16mm" / "s01"
    shutil.copytree(source, run["dir"] / "data" / ADDED)
    (run["dir"] / "data" / ADDED / "truth.yaml").unlink()
    report = run["dir"] / "report_added.html"
    snakemake(run["dir"], "--report", str(report))
    html = report.read_text()
    assert "Not computed yet (1)" in html and ADDED in html


def test_report_before_any_run(tmp_path):
    (tmp_path / "small.yaml").write_text(yaml.safe_dump(SMALL))
    snakemake(tmp_path, "--report", str(tmp_path / "report.html"))
    html = (tmp_path / "report.html").read_text()
    assert "Not computed yet (4)" in html


def test_make_help_lists_what_a_user_runs():
    r = subprocess.run(
        ["make", "--no-print-directory", "-C", str(ROOT), "help"],
        capture_output=True,
        text=True,
        check=True,
    )
    targets = {line.split()[0] for line in r.stdout.splitlines() if line.startswith("  ")}
    assert {"run", "plan", "check", "audit", "report", "test", "clean"} <= targets
    assert {"plan-capture", "bench-realism", "verify", "export"} <= targets  # hyphenated too
