"""The layout a reader relies on: rule -> scripts/<rule>.py -> one library call.

Proves:
- every rule with a `script:` runs scripts/<its own name>.py, and every script
  serves exactly one rule, but for the rules made in a loop: the per-session
  stage rules, one per entry of linecal.workflow.stages.STAGES (rules/stages.smk),
  all running scripts/stage.py, and the session figures' rules, one per lens
  folder (rules/report.smk), all running scripts/session_figures.py, and the
  sessions' hand-over rules, one per lens folder (rules/handover.smk), all running
  scripts/handover.py;
- a script imports the package (and the standard library) only, never another
  script, and holds no function of its own;
- nothing edits the module search path (the package is installed, `make venv`);
- docs/code-map.md names every such rule.
"""

import ast
import re
from pathlib import Path

from linecal.workflow.stages import STAGES

ROOT = Path(__file__).resolve().parents[1]
RULE = re.compile(r"^ *rule (\w+):\n(.*?)(?=^ *rule |\Z)", re.M | re.S)  # also under an if
SCRIPT = re.compile(r'^\s+script:\n\s+"\.\./scripts/([^"]+)\.py"', re.M)


def rule_scripts() -> dict[str, str]:
    found = {}
    for smk in sorted((ROOT / "rules").glob("*.smk")):
        for name, body in RULE.findall(smk.read_text()):
            m = SCRIPT.search(body)
            if m:
                found[name] = m.group(1)
    return found


LOOP_RULE = re.compile(
    r"^for (\w+)(?:, \w+)? in [^\n]+:\n\n    rule:\n        name:\n            ([^\n]+)\n"
    r".*?        script:\n\s+\"\.\./scripts/([^\"]+)\.py\"",
    re.M | re.S,
)


def loop_rules() -> dict[str, str]:
    """The rules made in a loop ({family: script}): one per stage of the stage table
    (rules/stages.smk, each named after its stage) and one per lens folder of the
    session figures (rules/report.smk, session_figures_<folder>)."""
    found = {}
    for smk in sorted((ROOT / "rules").glob("*.smk")):
        for _, name, script in LOOP_RULE.findall(smk.read_text()):
            found[name] = script
    assert found == {
        "STAGE.name": "stage",
        "figure_rule_name(FIGURE_FOLDER)": "session_figures",
    }
    return {
        **{st.name: "stage" for st in STAGES},
        "session_figures": "session_figures",
    }


def test_every_script_is_named_after_its_one_rule():
    found = rule_scripts()
    assert len(found) >= 10, found
    assert {rule: script for rule, script in found.items() if rule != script} == {}
    scripts = sorted(p.stem for p in (ROOT / "scripts").glob("*.py"))
    served = {*found.values(), *loop_rules().values()}
    assert scripts == sorted(served), "a script that no rule runs, or a rule without one"


BENCH_SCRIPTS = {"bench_accuracy_scenario", "bench_accuracy_summary", "bench_speed", "docs"}


def test_scripts_are_adapters_over_the_package():
    stems = {p.stem for p in (ROOT / "scripts").glob("*.py")}
    for path in sorted((ROOT / "scripts").glob("*.py")):
        # the benchmark rules' adapters call the repository's benchmarks/ (not installed)
        allowed = ("linecal", "pathlib", *(("benchmarks",) if path.stem in BENCH_SCRIPTS else ()))
        tree = ast.parse(path.read_text())
        for node in ast.walk(tree):
            if isinstance(node, ast.Import):
                names = [a.name.split(".")[0] for a in node.names]
            elif isinstance(node, ast.ImportFrom):
                names = [(node.module or "").split(".")[0]]
            else:
                assert not isinstance(node, (ast.FunctionDef, ast.ClassDef)), path.name
                continue
            assert not set(names) & stems, f"{path.name} imports another script"
            assert all(n in allowed for n in names), (path.name, names)
        assert len(path.read_text().splitlines()) <= 80, f"{path.name} is not thin"


SEARCH_PATH = re.compile(r"\bsys\.path\b")
# the warm server's child takes the module search path of the job's own process (as it
# takes its folder and environment): a copy of what Snakemake gave the job, not a path
# edited to find code
MIRRORS_A_JOBS_PATH = ROOT / "src" / "linecal" / "workflow" / "warm.py"


def test_nothing_edits_the_module_search_path():
    files = [ROOT / "Snakefile", *(ROOT / "rules").glob("*.smk")]
    for folder in ("src", "scripts", "tests"):
        files += (ROOT / folder).rglob("*.py")
    edits = [str(p) for p in files if SEARCH_PATH.search(p.read_text())]
    assert edits == [str(MIRRORS_A_JOBS_PATH)]
    uses = [line.strip() for line in MIRRORS_A_JOBS_PATH.read_text().splitlines()
            if SEARCH_PATH.search(line)]  # fmt: skip
    # two lines: the job's path sent with its request, the child's set to it
    assert len(uses) == 2 and uses[0].startswith('"path": list(') and 'header["path"]' in uses[1]


def test_code_map_names_every_rule():
    text = (ROOT / "docs" / "code-map.md").read_text()
    missing = [rule for rule in {**rule_scripts(), **loop_rules()} if f"`{rule}`" not in text]
    assert missing == []


def _common_smk_tuple(name: str) -> tuple[str, ...]:
    """A tuple of strings assigned on one line at the top level of rules/common.smk."""
    m = re.search(rf"^{name} = (\(.*\))$", (ROOT / "rules" / "common.smk").read_text(), re.M)
    assert m, f"rules/common.smk assigns no {name}"
    return tuple(ast.literal_eval(m.group(1)))


def test_the_warm_servers_rules_are_those_whose_script_asks_it():
    # rules/common.smk starts the server for a run with jobs of WARM_RULES or the figure
    # rules; a script calling warm.run whose rule is not there would never find one, and
    # a rule listed whose script does not call it would start a server for nothing
    calls = {
        rule
        for rule, script in {**rule_scripts(), **loop_rules()}.items()
        if "warm.run(snakemake, __file__)" in (ROOT / "scripts" / f"{script}.py").read_text()
    }
    listed = {*_common_smk_tuple("WARM_RULES"), *_common_smk_tuple("WARM_FIGURE_RULES")}
    assert calls == listed | {"session_figures"}
