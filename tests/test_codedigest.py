"""A change of package code reruns exactly the rules whose work imports it.

- on a package tree written here: a module's digest covers every module it imports,
  transitively (lazy imports inside functions too); a change in one changes the digest
  of those that import it and not another's; a docstring, comment or blank-line edit
  changes nothing; a module holding several rules' work (narrowed to one function)
  follows only that function's imports; the cache gives the digests reading anew gives;
- through Snakemake (session_jobs: stages, one tiny synthetic session, on a copy of the
  repository whose package is edited): an edit of linecal.certificate reruns the
  certificate stage alone, one of linecal.tables the tables and the cross-check alone,
  one of linecal.tools.handover the hand-over files and the drift (no edge or paper
  stage), a docstring edit nothing.
"""

from __future__ import annotations

import contextlib
import os
import re
import shutil
import subprocess
from pathlib import Path

import pytest
import yaml
from conftest import workflow_cmd

from linecal.workflow.codedigest import CodeDigest

ROOT = Path(__file__).resolve().parents[1]


def write_tree(root: Path, files: dict[str, str]) -> Path:
    for name, text in files.items():
        path = root / name
        path.parent.mkdir(parents=True, exist_ok=True)
        path.write_text(text)
    return root / "pkg"


TREE = {
    "pkg/__init__.py": "",
    "pkg/a.py": "import os\n\n\ndef f():\n    from pkg.sub import b  # lazy\n    return b.g()\n",
    "pkg/sub/__init__.py": "",
    "pkg/sub/b.py": '"""b."""\n\nfrom .. import c\n\n\ndef g():\n    return c.K\n',
    "pkg/c.py": "K = 1\n",
    "pkg/d.py": "K = 2\n",
    "pkg/work.py": (
        "def _one():\n    from pkg import c\n    return c.K\n\n\n"
        "def _two():\n    return _helper()\n\n\n"
        "def _helper():\n    from pkg import d\n    return d.K\n\n\n"
        "WORK = (_one, _two)\n"
    ),
}


def test_closure_follows_lazy_imports_transitively(tmp_path):
    code = CodeDigest([write_tree(tmp_path, TREE)])
    assert code.closure(["pkg.a"]) == ["pkg.a", "pkg.c", "pkg.sub.b"]
    assert code.closure(["pkg.d"]) == ["pkg.d"]


def test_a_change_reruns_its_importers_only(tmp_path):
    pkg = write_tree(tmp_path, TREE)
    before = {m: CodeDigest([pkg]).digest([m]) for m in ("pkg.a", "pkg.d")}
    (pkg / "c.py").write_text("K = 3\n")
    after = {m: CodeDigest([pkg]).digest([m]) for m in ("pkg.a", "pkg.d")}
    assert after["pkg.a"] != before["pkg.a"]  # a -> sub.b -> c
    assert after["pkg.d"] == before["pkg.d"]


def test_docstrings_comments_and_blank_lines_change_nothing(tmp_path):
    pkg = write_tree(tmp_path, TREE)
    before = CodeDigest([pkg]).digest(["pkg.a"])
    (pkg / "sub" / "b.py").write_text(
        '"""b, now documented at length."""\n\n# a comment\nfrom .. import c\n\n\n\n'
        'def g():\n    """The constant."""\n    return c.K  # K\n'
    )
    assert CodeDigest([pkg]).digest(["pkg.a"]) == before
    (pkg / "sub" / "b.py").write_text(
        '"""b."""\n\nfrom .. import c\n\n\ndef g():\n    return -c.K\n'
    )
    assert CodeDigest([pkg]).digest(["pkg.a"]) != before


def test_narrowed_to_one_function_follows_its_imports_and_helpers(tmp_path):
    pkg = write_tree(tmp_path, TREE)
    code = CodeDigest([pkg])
    assert code.closure(["pkg.work"]) == ["pkg.c", "pkg.d", "pkg.work"]
    assert code.closure(["pkg.work"], {"pkg.work": "_one"}) == ["pkg.c", "pkg.work"]
    # _two reaches d through a helper of its module
    assert code.closure(["pkg.work"], {"pkg.work": "_two"}) == ["pkg.d", "pkg.work"]
    # a name that is no top-level function of it (a lambda, a method): all its imports
    assert code.closure(["pkg.work"], {"pkg.work": "<lambda>"}) == code.closure(["pkg.work"])
    one = code.digest(["pkg.work"], {"pkg.work": "_one"})
    (pkg / "d.py").write_text("K = 4\n")
    assert CodeDigest([pkg]).digest(["pkg.work"], {"pkg.work": "_one"}) == one


def test_the_cache_gives_what_reading_anew_gives(tmp_path):
    pkg = write_tree(tmp_path / "src", TREE)
    cache = tmp_path / "cache" / "code.json"
    first = CodeDigest([pkg], cache=cache)
    digests = [first.digest(["pkg.a"]), first.digest(["pkg.work"], {"pkg.work": "_two"})]
    first.save()
    assert cache.is_file()
    cached = CodeDigest([pkg], cache=cache)
    assert [cached.digest(["pkg.a"]), cached.digest(["pkg.work"], {"pkg.work": "_two"})] == digests
    (pkg / "c.py").write_text("K = 5\n")  # the cache is by content: a change is read anew
    assert CodeDigest([pkg], cache=cache).digest(["pkg.a"]) != digests[0]
    cache.write_text("{not json")
    assert CodeDigest([pkg], cache=cache).digest(["pkg.work"], {"pkg.work": "_two"}) == digests[1]


def test_a_script_digest_is_its_imports(tmp_path):
    pkg = write_tree(tmp_path, TREE)
    script = tmp_path / "rule.py"
    script.write_text("import numpy\nfrom pkg.a import f\n\nf()\n")
    code = CodeDigest([pkg])
    assert code.script(script) == code.digest(["pkg.a"])


# through Snakemake: the stages of one tiny session, each its own rule
TINY = {
    "simulation": {"sessions_per_lens": 1, "lenses": ["06mm"], "board": {"stripes": 2}},
    "session_jobs": "stages",
    "session_figures": False,
}


def workflow(repo: Path, work: Path, *args: str) -> str:
    """The console of the workflow of `repo` on `work` (the copy's package and benchmarks
    first on the path), TINY merged into the project's config; fails on an error."""
    cmd = workflow_cmd(work, *args, overlay="tiny.yaml", root=repo)
    env = {**os.environ, "PYTHONPATH": f"{repo / 'src'}{os.pathsep}{repo}"}
    r = subprocess.run(cmd, capture_output=True, text=True, check=False, env=env)
    assert r.returncode == 0, r.stdout[-3000:] + r.stderr[-3000:]
    return r.stdout + r.stderr


def planned_jobs(repo: Path, work: Path) -> dict[str, int]:
    """{rule: jobs} of a dry run (rule all left out)."""
    console = workflow(repo, work, "-n")
    if "Nothing to be done" in console:
        return {}
    table = re.findall(r"^(\w+)\s+(\d+)$", console, re.M)
    return {rule: int(n) for rule, n in table if rule not in ("total", "all")}


def edit(path: Path, old: str, new: str) -> None:
    """`old`'s first occurrence in `path` replaced by `new`."""
    text = path.read_text()
    assert old in text, (path, old)
    path.write_text(text.replace(old, new, 1))


def copy_if_there(src: str, dst: str) -> None:
    """shutil.copy2, a file gone meanwhile left out (a cache's temporary file renamed)."""
    with contextlib.suppress(FileNotFoundError):
        shutil.copy2(src, dst)


@pytest.fixture(scope="module")
def tiny_run(tmp_path_factory, request):
    """The repository copied (its package with it, and the package's __pycache__: the
    numba kernels compiled there are valid in the copy, whose jobs would compile them
    again otherwise), and one run of TINY on it. Where this test run makes the shared
    small run anyway, that goes first: its jobs compile the kernels the copy takes."""
    if any("small_workflow" in item.fixturenames for item in request.session.items):
        request.getfixturevalue("small_workflow")
    top = tmp_path_factory.mktemp("codedigest")
    repo, work = top / "repo", top / "work"
    skip = (".venv", ".git", "results", "data", ".snakemake", "tests", "*.tmp.*")
    ignore = shutil.ignore_patterns(*skip)
    shutil.copytree(ROOT, repo, ignore=ignore, copy_function=copy_if_there)
    work.mkdir()
    (work / "tiny.yaml").write_text(yaml.safe_dump(TINY))
    workflow(repo, work)
    assert planned_jobs(repo, work) == {}
    return repo, work


def test_editing_a_module_reruns_the_rules_that_import_it(tiny_run):
    repo, work = tiny_run
    package = repo / "src" / "linecal"
    # a docstring and a comment: nothing to do
    edit(package / "linefit" / "fit.py", '"""', '"""Edited docstring. # not code\n')
    assert planned_jobs(repo, work) == {}
    # the certificate's code: the certificate stage alone
    edit(package / "certificate.py", "\ndef ", "\ndef _probe():\n    return 1\n\n\ndef ")
    assert planned_jobs(repo, work) == {"certificate": 1}
    # the table files' code: the tables and the cross-check, no stage before calibration
    edit(package / "tableformat.py", "\ndef ", "\ndef _probe():\n    return 1\n\n\ndef ")
    jobs = planned_jobs(repo, work)
    assert {"tables", "crosscheck", "certificate"} <= set(jobs), jobs
    assert not {"extract_edges", "solve_paper", "fit_mrcal", "simulate"} & set(jobs), jobs
    # the hand-over's code: the hand-over files and the drift, which loads through it
    edit(package / "tools" / "handover.py", "\ndef ", "\ndef _probe():\n    return 1\n\n\ndef ")
    jobs = planned_jobs(repo, work)
    assert {"handover", "drift"} <= set(jobs), jobs
    assert not {"extract_edges", "solve_paper", "simulate"} & set(jobs), jobs
