"""A digest of the package code a rule's work runs, so that a change of that code reruns it.

    code = CodeDigest([Path(linecal.__file__).parent], cache=".snakemake/linecal/code-digest.json")
    code.script("scripts/tables.py")          # hex: the modules the script imports, transitively
    code.script("scripts/stage.py", narrow={"linecal.workflow.stages": "_fit_mrcal"})

A rule passes its digest as a param (`params.code`), and Snakemake's params rerun
trigger reruns its jobs when the digest changed: exactly the results whose code changed.

The import graph is read from the source with ast, every import statement counted,
those inside functions too (`from linecal.a import b` is an edge to linecal.a.b where
that is a module, else to linecal.a; a package's `__init__` is a node of its own, as
in tests/test_imports.py). A script's digest covers the package modules it imports and
every module they import, transitively; `narrow` gives, for an entry module holding
several rules' work (the stage table), the one function of it this rule runs: the
module's imports outside any function, that function's own and those of the module's
functions it names are followed, not those of the others (the module's own code is
still in the digest).

Each module enters as its AST dump with docstrings removed: a docstring or comment
edit, blank lines or a reformatting change nothing; any other edit does (as does a new
Python, whose AST dump may differ). Not seen: a module imported by a computed name
(importlib), the parents' `__init__` of an imported module, and code outside the
packages: the installed libraries (their versions are in every result's provenance)
and the rules' own scripts (Snakemake's code trigger sees those).
"""

from __future__ import annotations

import ast
import hashlib
import json
import os
from collections.abc import Iterable, Mapping
from dataclasses import dataclass
from pathlib import Path

Candidates = tuple[tuple[str, ...], ...]


@dataclass(frozen=True)
class ModuleCode:
    """One module's digest (its AST dump without docstrings) and its imports: each a
    tuple of candidate module names, the first that is a module of the packages taken
    (`from a import b`: ("a.b", "a")). `top`: those of the statements that are not a
    function (they run when the module is imported; a class's methods count here);
    `functions`: each top-level function's own; `refs`: the top-level functions and
    assigned names each top-level function or assignment names; `startup`: the names
    the module's statements call when it is imported."""

    digest: str
    top: Candidates
    functions: Mapping[str, Candidates]
    refs: Mapping[str, tuple[str, ...]]
    startup: tuple[str, ...]

    def imports(self, function: str | None = None) -> Candidates:
        """Those that running `function` can reach: the module's `top`, and those of the
        functions it (or the import) names, transitively; every import when `function`
        is None or not a top-level function of the module (a lambda, a method)."""
        if function not in self.functions:
            return self.top + tuple(c for f in sorted(self.functions) for c in self.functions[f])
        seen, todo = set(), [function, *self.startup]
        while todo:
            name = todo.pop()
            if name not in seen:
                seen.add(name)
                todo.extend(self.refs.get(name, ()))
        return self.top + tuple(
            c for f in sorted(seen & set(self.functions)) for c in self.functions[f]
        )


def module_name(path: Path, root: Path) -> str:
    """The dotted name of `path`, a .py file below the package folder `root`."""
    parts = path.relative_to(root.parent).with_suffix("").parts
    return ".".join(parts[:-1] if parts[-1] == "__init__" else parts)


def _package(name: str, path: Path) -> str:
    return name if path.name == "__init__.py" else name.rpartition(".")[0]


def _candidates(node: ast.Import | ast.ImportFrom, package: str) -> list[tuple[str, ...]]:
    if isinstance(node, ast.Import):
        return [(a.name,) for a in node.names]
    base = node.module or ""
    if node.level:
        parts = package.split(".")
        up = parts[: len(parts) - node.level + 1]
        base = ".".join([*up, base] if base else up)
    return [(f"{base}.{a.name}", base) for a in node.names]


def _imports(tree: ast.AST, package: str) -> list[tuple[str, ...]]:
    return [
        c
        for node in ast.walk(tree)
        if isinstance(node, ast.Import | ast.ImportFrom)
        for c in _candidates(node, package)
    ]


_DEFS = ast.FunctionDef | ast.AsyncFunctionDef


def _without_docstrings(tree: ast.Module) -> ast.Module:
    for node in ast.walk(tree):
        if isinstance(node, ast.Module | ast.ClassDef | _DEFS):
            body = node.body
            if body and isinstance(body[0], ast.Expr) and isinstance(body[0].value, ast.Constant):
                if isinstance(body[0].value.value, str):
                    node.body = body[1:]
    return tree


def _names(node: ast.AST) -> set[str]:
    return {n.id for n in ast.walk(node) if isinstance(n, ast.Name)}


def read_module(source: bytes, name: str, path: Path) -> ModuleCode:
    """The ModuleCode of one module's source (`name` its dotted name, `path` its file)."""
    tree = ast.parse(source, str(path))
    package = _package(name, path)
    top, functions, refs, startup = [], {}, {}, set()
    for node in tree.body:
        if isinstance(node, _DEFS):
            functions[node.name] = tuple(sorted(_imports(node, package)))
            refs[node.name] = _names(node)
            continue
        top += _imports(node, package)
        startup |= {
            c.func.id
            for c in ast.walk(node)
            if isinstance(c, ast.Call) and isinstance(c.func, ast.Name)
        }
        if isinstance(node, ast.Assign | ast.AnnAssign | ast.AugAssign):
            targets = node.targets if isinstance(node, ast.Assign) else [node.target]
            for t in targets:
                for n in _names(t):
                    refs[n] = refs.get(n, set()) | _names(node)
    known = set(refs)
    dump = ast.dump(_without_docstrings(tree))
    return ModuleCode(
        hashlib.sha256(dump.encode()).hexdigest(),
        tuple(sorted(top)),
        functions,
        {k: tuple(sorted(v & known)) for k, v in sorted(refs.items())},
        tuple(sorted(startup & known)),
    )


def _tuples(candidates) -> tuple[tuple[str, ...], ...]:
    return tuple(map(tuple, candidates))


class CodeDigest:
    """The digests of code below the package folders `roots` (e.g. src/linecal and
    benchmarks/). `cache`: a JSON file of modules already read, by their content's
    SHA-256 (what a digest is, it is by content alone: the cache only saves parsing)."""

    def __init__(self, roots: Iterable[Path | str], cache: Path | str | None = None):
        self.files: dict[str, Path] = {}
        for root in map(Path, roots):
            for path in sorted(root.rglob("*.py")):
                self.files[module_name(path, root)] = path
        self.cache = Path(cache) if cache else None
        self._stored = self._read_cache()
        self._modules: dict[str, ModuleCode] = {}
        self._used: dict[str, str] = {}  # module -> its cache key
        self._changed = False

    def _read_cache(self) -> dict:
        try:
            return json.loads(self.cache.read_text()) if self.cache else {}
        except (OSError, ValueError):
            return {}  # none yet, or unreadable: read the modules again

    def module(self, name: str) -> ModuleCode:
        if name not in self._modules:
            path = self.files[name]
            source = path.read_bytes()
            key = f"{name} {hashlib.sha256(source).hexdigest()}"
            self._used[name] = key
            stored = self._stored.get(key)
            if stored is None:
                code = read_module(source, name, path)
                self._stored[key] = [code.digest, code.top, code.functions, code.refs, code.startup]
                self._changed = True
            else:
                digest, top, functions, refs, startup = stored
                code = ModuleCode(
                    digest,
                    _tuples(top),
                    {f: _tuples(c) for f, c in functions.items()},
                    {k: tuple(v) for k, v in refs.items()},
                    tuple(startup),
                )
            self._modules[name] = code
        return self._modules[name]

    def _resolve(self, candidates: Iterable[tuple[str, ...]]) -> set[str]:
        return {next((n for n in c if n in self.files), None) for c in candidates} - {None}

    def closure(self, entries: Iterable[str], narrow: Mapping[str, str] | None = None) -> list[str]:
        """The package modules `entries` import, transitively, with themselves; an entry
        in `narrow` followed through its imports outside functions and the named one's."""
        narrow = narrow or {}
        seen = {e for e in entries if e in self.files}
        todo = [(e, narrow.get(e)) for e in sorted(seen)]
        while todo:
            name, function = todo.pop()
            for dep in sorted(self._resolve(self.module(name).imports(function)) - seen):
                seen.add(dep)
                todo.append((dep, None))
        return sorted(seen)

    def digest(self, entries: Iterable[str], narrow: Mapping[str, str] | None = None) -> str:
        """The SHA-256 of the closure's modules: each its name and its code's digest."""
        lines = (f"{m} {self.module(m).digest}\n" for m in self.closure(entries, narrow))
        return hashlib.sha256("".join(lines).encode()).hexdigest()

    def script(self, script: Path | str, narrow: Mapping[str, str] | None = None) -> str:
        """The digest of the package code a rule's script imports (its entries)."""
        path = Path(script)
        entries = self._resolve(_imports(ast.parse(path.read_bytes(), str(path)), ""))
        return self.digest(entries, narrow)

    def save(self) -> None:
        """Write the cache of the modules read (when some were read anew), atomically;
        a cache that cannot be written is left (it only saves time)."""
        if not (self.cache and self._changed):
            return
        kept = {key: self._stored[key] for key in self._used.values()}
        try:
            self.cache.parent.mkdir(parents=True, exist_ok=True)
            tmp = self.cache.with_name(f".{self.cache.name}.{os.getpid()}")
            tmp.write_text(json.dumps(kept, sort_keys=True))
            os.replace(tmp, self.cache)
            self._changed = False
        except OSError:
            pass
