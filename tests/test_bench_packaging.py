"""The product apart from its benchmarks (issue 21).

Proves: `pip install .` installs the package and none of the benchmarks (no
benchmarks/ package, no linecal.studies, no module of benchmarks/ under any name);
no module of the package imports the benchmarks; the timing tests are marked and
left out of a plain pytest run.
"""

from __future__ import annotations

import ast
import shutil
import subprocess
import sys

from conftest import ROOT


def test_the_installed_package_holds_no_benchmark(tmp_path):
    repo, target = tmp_path / "repo", tmp_path / "site"  # a copy: the build's files stay here
    for name in ("src", "benchmarks"):
        shutil.copytree(ROOT / name, repo / name, ignore=shutil.ignore_patterns("__pycache__"))
    shutil.copy(ROOT / "pyproject.toml", repo / "pyproject.toml")
    subprocess.run(
        [sys.executable, "-m", "pip", "install", "--disable-pip-version-check", "-q",
         "--no-deps", "--no-build-isolation", "--target", str(target), str(repo)],
        check=True, capture_output=True, cwd=tmp_path,
    )  # fmt: skip
    installed = {p.relative_to(target).as_posix() for p in target.rglob("*.py")}
    assert "linecal/paper.py" in installed and "linecal/workflow/chain.py" in installed
    assert not (target / "benchmarks").exists() and not (target / "linecal" / "studies").exists()
    benchmark_code = {p.read_bytes() for p in (ROOT / "benchmarks").glob("*.py")}
    benchmark_code.discard(b"")
    assert len(benchmark_code) > 10  # no file installed under any name holds one of them
    assert not benchmark_code & {p.read_bytes() for p in target.rglob("*.py")}


def test_no_package_module_imports_the_benchmarks():
    offenders = []
    for path in (ROOT / "src").rglob("*.py"):
        for node in ast.walk(ast.parse(path.read_text())):
            names = []
            if isinstance(node, ast.Import):
                names = [a.name for a in node.names]
            elif isinstance(node, ast.ImportFrom) and node.module and node.level == 0:
                names = [node.module]
            if any(
                n == "benchmarks" or n.startswith(("benchmarks.", "linecal.studies")) for n in names
            ):
                offenders.append(str(path.relative_to(ROOT)))
    assert offenders == []


def test_the_timing_tests_are_left_out_of_a_plain_run():
    plain = subprocess.run(
        [sys.executable, "-m", "pytest", "--collect-only", "-q", "tests/test_bench_speed.py"],
        cwd=ROOT, capture_output=True, text=True, check=True,
    ).stdout  # fmt: skip
    bench = subprocess.run(
        [sys.executable, "-m", "pytest", "--collect-only", "-q", "-m", "bench",
         "tests/test_bench_speed.py"],
        cwd=ROOT, capture_output=True, text=True, check=True,
    ).stdout  # fmt: skip
    assert "test_quick_benchmark_writes_every_file" not in plain
    assert "test_quick_benchmark_writes_every_file" in bench
    assert "test_growth_fits" in plain and "test_growth_fits" not in bench
