"""The layout a reader relies on: rule -> scripts/<rule>.py -> one library call.

Proves:
- every rule with a `script:` runs scripts/<its own name>.py, and every script
  serves exactly one rule, but for the per-session stage rules, each made from one
  entry of linecal.workflow.stages.STAGES (rules/stages.smk), which all run
  scripts/stage.py;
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
RULE = re.compile(r"^rule (\w+):\n(.*?)(?=^rule |\Z)", re.M | re.S)
SCRIPT = re.compile(r'^\s+script:\n\s+"\.\./scripts/([^"]+)\.py"', re.M)


def rule_scripts() -> dict[str, str]:
    found = {}
    for smk in sorted((ROOT / "rules").glob("*.smk")):
        for name, body in RULE.findall(smk.read_text()):
            m = SCRIPT.search(body)
            if m:
                found[name] = m.group(1)
    return found


def stage_rules() -> dict[str, str]:
    """The rules rules/stages.smk makes, one per stage of the table, and their script."""
    text = (ROOT / "rules" / "stages.smk").read_text()
    assert "for STAGE in STAGES:" in text and "name:\n            STAGE.name" in text
    script = SCRIPT.search(text).group(1)
    return {st.name: script for st in STAGES}


def test_every_script_is_named_after_its_one_rule():
    found = rule_scripts()
    assert len(found) >= 10, found
    assert {rule: script for rule, script in found.items() if rule != script} == {}
    assert set(stage_rules().values()) == {"stage"}
    scripts = sorted(p.stem for p in (ROOT / "scripts").glob("*.py"))
    served = {*found.values(), *stage_rules().values()}
    assert scripts == sorted(served), "a script that no rule runs, or a rule without one"


def test_scripts_are_adapters_over_the_package():
    stems = {p.stem for p in (ROOT / "scripts").glob("*.py")}
    for path in sorted((ROOT / "scripts").glob("*.py")):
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
            assert all(n in ("linecal", "pathlib") for n in names), (path.name, names)
        assert len(path.read_text().splitlines()) <= 80, f"{path.name} is not thin"


SEARCH_PATH = re.compile(r"\bsys\.path\b")


def test_nothing_edits_the_module_search_path():
    files = [ROOT / "Snakefile", *(ROOT / "rules").glob("*.smk")]
    for folder in ("src", "scripts", "tests"):
        files += (ROOT / folder).rglob("*.py")
    assert [str(p) for p in files if SEARCH_PATH.search(p.read_text())] == []


def test_code_map_names_every_rule():
    text = (ROOT / "docs" / "code-map.md").read_text()
    missing = [rule for rule in {**rule_scripts(), **stage_rules()} if f"`{rule}`" not in text]
    assert missing == []
