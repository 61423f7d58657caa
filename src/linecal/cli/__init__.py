"""linecal's command-line tools (console scripts of the package, `make check`/`make audit`):

- `linecal-check`   check one session directory before a run (linecal.check)
- `linecal-import`  a rig's own images and CSV log as a session directory (linecal.importer)
- `linecal-audit`   audit every result against its provenance (linecal.audit)
- `linecal-tables`  the paper's Tables 4-5 from a CSV with Table 1's columns (linecal.tables)
- `linecal-plan`, `linecal-align`, `linecal-verify`, `linecal-diff`, `linecal-drift`,
  `linecal-export`  the tools beside the workflow (linecal.tools, docs/tools.md)

Each parses its arguments (its docstring is the --help text), makes a few
library calls and prints; a LinecalError is one line (file, problem, fix) and
exit status 1.
"""

import argparse


def parser(prog: str, doc: str) -> argparse.ArgumentParser:
    """An argument parser whose --help is the tool's docstring `doc`."""
    summary, _, rest = doc.partition("\n\n")
    return argparse.ArgumentParser(
        prog=prog,
        description=summary,
        epilog=rest,
        formatter_class=argparse.RawDescriptionHelpFormatter,
    )
