"""Small, self-contained HTML pages: the report's table pages, its landing overview and
the calibration certificates share this page shell and these helpers.

    page("Table 4: relative standard deviations, %", markdown_html(md_text))
    table_html(["lens", "fx"], [["6mm", "1653.6"]], numeric=[False, True])

Every page is one file with its style inline and no script, link or font
from outside, so it renders the same offline, inside `snakemake --report`
(which shows HTML entries in a frame) and opened on its own. Nothing here
reads the clock: the same input gives the same bytes.
"""

from __future__ import annotations

import html
import re
from collections.abc import Sequence

STYLE = """
body { font-family: system-ui, -apple-system, "Segoe UI", Roboto, sans-serif; margin: 1.5rem;
       color: #1f2328; max-width: 72rem; line-height: 1.45; }
h1 { font-size: 1.45rem; margin: 0 0 .6rem; } h2 { font-size: 1.15rem; margin: 1.4rem 0 .4rem; }
h3 { font-size: 1rem; margin: 1rem 0 .3rem; }
table { border-collapse: collapse; margin: .4rem 0 1rem; font-size: .9rem; }
th, td { border: 1px solid #d0d7de; padding: .25rem .55rem; vertical-align: top; }
th { background: #f6f8fa; text-align: left; }
td.num { text-align: right; font-variant-numeric: tabular-nums; white-space: nowrap; }
.bad { color: #cf222e; font-weight: 600; }
.note { color: #57606a; font-size: .88rem; }
.result { font-size: 1.15rem; margin: .2rem 0; font-variant-numeric: tabular-nums; }
code { font-family: ui-monospace, SFMono-Regular, Menlo, monospace; font-size: .85em; }
"""
# the report's table pages: a table wider than the page scrolls inside it, not cut off
# (the certificates keep STYLE as it is: their bytes are results)
WIDE_TABLES = "table { display: block; max-width: 100%; overflow-x: auto; }\n"


def esc(text) -> str:
    return html.escape(str(text), quote=True)


def page(title: str, body: str, style: str = STYLE) -> str:
    """A whole HTML document: `title` as its <title> and <h1>, then `body` (HTML)."""
    return (
        '<!DOCTYPE html>\n<html lang="en">\n<head>\n<meta charset="utf-8">\n'
        f"<title>{esc(title)}</title>\n<style>{style}</style>\n</head>\n<body>\n"
        f"<h1>{esc(title)}</h1>\n{body}\n</body>\n</html>\n"
    )


def verdict_html(ok: bool | None, text: str) -> str:
    """`text` marked as a pass (ok), a failure (not ok) or neither (None)."""
    color = {True: "#1a7f37", False: "#cf222e"}.get(ok)  # inline: fragments carry no style
    return (
        f'<span style="color: {color}; font-weight: 600">{esc(text)}</span>' if color else esc(text)
    )


def table_html(
    header: Sequence[str],
    rows: Sequence[Sequence],
    numeric: Sequence[bool] | None = None,
    raw: bool = False,
) -> str:
    """An HTML table; `numeric` columns right-aligned; `raw`: cells are HTML already."""
    numeric = list(numeric or [False] * len(header))
    cell = (lambda v: str(v)) if raw else esc
    head = "".join(f"<th>{esc(h)}</th>" for h in header)
    body = "".join(
        "<tr>"
        + "".join(
            f'<td class="num">{cell(v)}</td>' if num else f"<td>{cell(v)}</td>"
            for v, num in zip(row, numeric, strict=True)
        )
        + "</tr>\n"
        for row in rows
    )
    return f"<table>\n<thead><tr>{head}</tr></thead>\n<tbody>\n{body}</tbody>\n</table>\n"


_CODE = re.compile(r"`([^`]+)`")


def inline(text: str) -> str:
    """Markdown inline text as HTML: escaped, with `code` spans."""
    return _CODE.sub(lambda m: f"<code>{m.group(1)}</code>", esc(text))


def _cells(line: str) -> list[str]:
    return [c.strip() for c in line.strip().strip("|").split("|")]


def _pipe_table(lines: list[str]) -> str:
    """A Markdown pipe table (header, |---|---:| row, body) as an HTML table."""
    header, align = _cells(lines[0]), _cells(lines[1]) if len(lines) > 1 else []
    numeric = [a.endswith(":") and not a.startswith(":") for a in align] or [False] * len(header)
    numeric += [False] * (len(header) - len(numeric))
    rows = [_cells(r) for r in lines[2:]]
    rows = [(r + [""] * len(header))[: len(header)] for r in rows]
    return table_html(header, [[inline(c) for c in r] for r in rows], numeric, raw=True)


def markdown_html(text: str) -> str:
    """The Markdown that linecal writes (headings, pipe tables, paragraphs, `- ` lists) as
    HTML: a table of results/tables/*.md renders as the table it is."""
    out, block, kind = [], [], None

    def flush():
        if kind == "table":
            out.append(_pipe_table(block))
        elif kind == "list":
            out.append("<ul>" + "".join(f"<li>{inline(x)}</li>" for x in block) + "</ul>")
        elif kind == "para":
            out.append(f'<p class="note">{inline(" ".join(block))}</p>')
        block.clear()

    for line in text.splitlines():
        s = line.strip()
        new = (
            None
            if not s
            else "heading"
            if s.startswith("#")
            else "table"
            if s.startswith("|")
            else "list"
            if s.startswith(("- ", "* "))
            else "para"
        )
        if new != kind or new == "heading":
            flush()
            kind = new
        if new == "heading":
            level = min(len(s) - len(s.lstrip("#")) + 1, 4)
            out.append(f"<h{level}>{inline(s.lstrip('#').strip())}</h{level}>")
            kind = None
        elif new == "list":
            block.append(s[2:])
        elif new is not None:
            block.append(s)
    flush()
    return "\n".join(out) + "\n"
