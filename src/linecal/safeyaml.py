"""Every YAML file linecal reads, read with limits; every problem a LinecalError.

    meta = read_yaml_mapping("data/6mm/s01/session.yaml", "session.yaml")
    doc = read_result_yaml("results/sessions/6mm/s01/calibration.yaml", "calibration.yaml")
    data = loads(text, "results/.../x.provenance.yaml")       # any YAML value

The limits, checked before anything is built from the file:
- a regular file only (a FIFO or a device is refused unopened: `fileio.open_regular`),
  and at most MAX_YAML_BYTES (MAX_RESULT_YAML_BYTES for the workflow's own results);
- aliases (`*name`): at most MAX_ALIASES uses, and the tree they expand to at most
  MAX_ALIAS_NODES nodes larger than the file's own (nine levels of nine aliases, a few
  hundred bytes, stand for 9**9 nodes in every reader that walks the tree);
- a key given twice in one mapping is refused with both lines (YAML would keep the last);
- an invalid date (`2026-13-45`) is refused with its line and a fix;
- numbers with underscores (YAML 1.1's `1_0.5`, read by PyYAML as 10.5) are read as
  text, as YAML 1.2 reads them: a schema asking for a number then refuses them.

What people write (session.yaml, templates) is read by PyYAML's Python parser, whose
messages the errors quote; the workflow's results, truth.yaml and the config's check by
libyaml where PyYAML has it (several times faster; the same checks, the same values),
a text libyaml refuses then by the Python parser, for its message.
"""

from __future__ import annotations

import re
from pathlib import Path

import yaml
from yaml.nodes import MappingNode, ScalarNode, SequenceNode

from linecal import failresult, fileio
from linecal.errors import LinecalError

DOCS = "docs/session-format.md"
MAX_YAML_BYTES = 1_000_000
# the results the workflow writes itself (a 16k-pixel session's mrcal.yaml is 2 MB): a
# stage never refuses a file a stage wrote
MAX_RESULT_YAML_BYTES = 256_000_000
MAX_ALIASES = 100  # alias uses in one file (linecal writes none; people rarely need any)
MAX_ALIAS_NODES = 100_000  # nodes the aliases may add to the file's own tree
_BOM = b"\xef\xbb\xbf"
_NUMBER_TAGS = ("tag:yaml.org,2002:int", "tag:yaml.org,2002:float")
_MERGE_TAG = "tag:yaml.org,2002:merge"


class _Refused(Exception):
    """A limit of this module, found while loading: (problem, fix)."""

    def __init__(self, problem: str, fix: str):
        super().__init__(problem)
        self.problem, self.fix = problem, fix


def _line(node) -> int:
    return node.start_mark.line + 1


def _children(node) -> list:
    if isinstance(node, SequenceNode):
        return node.value
    if isinstance(node, MappingNode):
        return [n for pair in node.value for n in pair]
    return []


def check_aliases(root) -> None:
    """Refuse a composed YAML tree whose aliases are too many, recursive, or expand it by
    more than MAX_ALIAS_NODES nodes (counted once per distinct node: no expansion made)."""
    visited, on_path, size = {id(root)}, {id(root)}, {}
    aliases, stack = 0, [(root, iter(_children(root)))]
    while stack:
        node, pending = stack[-1]
        child = next(pending, None)
        if child is None:
            stack.pop()
            on_path.discard(id(node))
            size[id(node)] = 1 + sum(size[id(c)] for c in _children(node))
            continue
        if id(child) in on_path:
            raise _Refused(
                f"line {_line(child)}: an alias refers to a node that contains it (a "
                "recursive structure)",
                "write the values out instead of referring back with an alias",
            )
        if id(child) in visited:
            aliases += 1
            if aliases > MAX_ALIASES:
                raise _Refused(
                    f"more than {MAX_ALIASES} YAML aliases (*name) (line {_line(child)})",
                    "write the values out instead of repeating them with anchors and aliases",
                )
            continue
        visited.add(id(child))
        on_path.add(id(child))
        stack.append((child, iter(_children(child))))
    added = size[id(root)] - len(visited)
    if added > MAX_ALIAS_NODES:
        raise _Refused(
            f"its aliases (*name) expand it by {added:,} nodes, over the limit of "
            f"{MAX_ALIAS_NODES:,} (an 'alias bomb')",
            "write the values out instead of nesting anchors and aliases",
        )


class _Limited:
    """The checks of this module, mixed into PyYAML's safe loaders."""

    anchors_possible = True  # False for a text without '&': no anchor, so no alias

    def construct_document(self, node):
        if self.anchors_possible:
            check_aliases(node)
        return super().construct_document(node)

    def construct_mapping(self, node, deep=False):
        if isinstance(node, MappingNode):
            seen: dict = {}
            for key_node, _ in node.value:
                if key_node.tag == _MERGE_TAG or not isinstance(key_node, ScalarNode):
                    continue
                key = self.construct_object(key_node)
                try:
                    first = seen.get(key)
                except TypeError:  # an unhashable key: the constructor says so
                    continue
                if first is not None:
                    raise _Refused(
                        f"line {_line(key_node)}: key {key!r} is given a second time "
                        f"(first on line {first})",
                        "give each key once (YAML would silently keep the last value)",
                    )
                seen[key] = _line(key_node)
        return super().construct_mapping(node, deep)

    def construct_yaml_timestamp(self, node):
        try:
            return super().construct_yaml_timestamp(node)
        except ValueError as e:
            raise _Refused(
                f"line {_line(node)}: {node.value!r} is not a valid date ({e})",
                "write a real date as YYYY-MM-DD, or quote the value to keep it as text",
            ) from None


def _without_underscores(resolvers: dict) -> dict:
    """YAML 1.1's implicit int and float patterns without `_` digit separators."""
    out = {}
    for first, entries in resolvers.items():
        out[first] = [
            (tag, re.compile(rx.pattern.replace("_]", "]"), rx.flags))
            if tag in _NUMBER_TAGS
            else (tag, rx)
            for tag, rx in entries
        ]
    return out


def _limited(base: type) -> type:
    cls = type(f"Limited{base.__name__}", (_Limited, base), {})
    cls.yaml_implicit_resolvers = _without_underscores(base.yaml_implicit_resolvers)
    cls.add_constructor("tag:yaml.org,2002:timestamp", _Limited.construct_yaml_timestamp)
    return cls


PYTHON_LOADER = _limited(yaml.SafeLoader)
_HAS_LIBYAML = hasattr(yaml, "CSafeLoader")
RESULT_LOADER = _limited(yaml.CSafeLoader) if _HAS_LIBYAML else PYTHON_LOADER


def _text_problem(raw: bytes) -> _Refused | None:
    """A byte-order mark past the start (a UTF-8 BOM at the start is read as UTF-8)."""
    at = raw.find(_BOM, 1)
    if at < 0:
        return None
    return _Refused(
        f"line {raw.count(b'\n', 0, at) + 1}: a byte-order mark (U+FEFF) inside the text "
        "(two files joined?)",
        "remove it: save the file as UTF-8 without a BOM",
    )


def _load(raw: bytes, loader_class: type):
    loader = loader_class(raw)
    loader.anchors_possible = b"&" in raw
    try:
        return loader.get_single_data()
    finally:
        loader.dispose()


def loads(raw: bytes | str, path: str | Path | None = None, result: bool = False):
    """The YAML value of `raw` (the text of `path`), with this module's limits; a
    LinecalError naming `path` for every problem. `result`: libyaml's loader."""
    if isinstance(raw, str):
        raw = raw.encode("utf-8", "surrogatepass")
    try:
        problem = _text_problem(raw)
        if problem is not None:
            raise problem
        try:
            return _load(raw, RESULT_LOADER if result else PYTHON_LOADER)
        except yaml.YAMLError:
            if not result or not _HAS_LIBYAML:
                raise
            return _load(raw, PYTHON_LOADER)  # the Python parser's message
    except _Refused as e:
        raise LinecalError(path, e.problem, e.fix) from None
    except yaml.YAMLError as e:
        raise LinecalError(
            path, f"not valid YAML ({str(e).splitlines()[0]})", "fix the YAML syntax"
        ) from None
    except UnicodeDecodeError as e:
        raise LinecalError(
            path,
            f"not UTF-8 text ({e.reason} at byte {e.start})",
            "save the file as UTF-8 (plain text)",
        ) from None
    except ValueError as e:  # a value the constructor could not build
        raise LinecalError(path, f"a value YAML cannot read ({e})", "correct the value") from None
    except RecursionError:
        raise LinecalError(
            path, "YAML nested too deeply to read", "write a flat key: value mapping"
        ) from None


def read_bytes(path: str | Path, what: str | None = None, result: bool = False) -> bytes:
    """The bytes of the YAML file `path`, for `loads`: a regular file, size-limited."""
    path = Path(path)
    what = what or path.name
    limit = MAX_RESULT_YAML_BYTES if result else MAX_YAML_BYTES
    try:
        return fileio.read_regular(path, what, limit, f"keep {path.name} under {limit} bytes")
    except FileNotFoundError:
        raise LinecalError(path, f"{what} is missing", f"write {path.name} (see {DOCS})") from None


def load(path: str | Path, what: str | None = None, result: bool = False):
    """The YAML value of the file `path` (`read_bytes`, then `loads`)."""
    return loads(read_bytes(path, what, result), Path(path), result)


def read_mapping(path: str | Path, what: str | None = None, result: bool = False) -> dict:
    """`load` of a file that must hold a mapping."""
    return loads_mapping(read_bytes(path, what, result), path, what, result)


def loads_mapping(
    raw: bytes, path: str | Path, what: str | None = None, result: bool = False
) -> dict:
    """`loads` of the bytes `raw` of the file `path`, which must hold a mapping."""
    path = Path(path)
    what = what or path.name
    data = loads(raw, path, result)
    if not isinstance(data, dict):
        raise LinecalError(
            path,
            f"{what} must be a YAML mapping, found {type(data).__name__}",
            f"write key: value pairs at the top level (see {DOCS})",
        )
    return data


def read_yaml_mapping(path: str | Path, what: str | None = None) -> dict:
    """A YAML file people write that must hold a mapping (session.yaml, a template)."""
    return read_mapping(path, what)


def read_result_yaml(path: str | Path, what: str | None = None) -> dict:
    """A result the workflow wrote (paper.yaml, mrcal.yaml, calibration.yaml), by libyaml;
    a file it cannot read goes to the Python parser, for its message. A stage's failure
    result (`status: failed`, linecal.failresult) is refused, naming that failure."""
    doc = read_mapping(path, what, result=True)
    failure = failresult.from_doc(doc)
    if failure is not None:
        raise failresult.refusal(path, failure)
    return doc


def read_truth(path: str | Path) -> dict:
    """A session's truth.yaml (the simulator writes it: tens of kB per session), parsed by
    libyaml (several times faster than the Python parser, the same values); a file libyaml
    refuses goes to the Python parser, for its message. The size limit of a file people
    write (MAX_YAML_BYTES)."""
    return loads_mapping(read_bytes(path, "truth.yaml"), path, "truth.yaml", result=True)
