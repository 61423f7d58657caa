"""linecal: line-scan camera calibration with a two-axis pan-tilt turntable.

The math of the workflow, importable without Snakemake:

- `lensmodel`   the line lens model of record (eq. 15; mrcal LENSMODEL_OPENCV4 on one row)
                and every supported mrcal lens model's coefficients (`describe`)
- `session`     reading and validating session directories (the README's session format)
- `simulate`    the built-in synthetic rig (board, turntable, image formation)
- `render`      image formation of one line capture (blur, pixel integration, noise)
- `edges`       sub-pixel and pixel-level edge extraction, tracking, crossings
- `paper`       the paper's solver (Sections 2.2-2.4, eqs. 5-11, 16)
- `linefit`     the generalised line-projection fit (mrcal)

The results and their files:

- `calibration` calibration.yaml, the per-session result of record, written (`recommend`:
                its answer of record); `record` reads and checks it
- `tables`      Tables 1-5 (eq. 17), accuracy_vs_truth, failed_sessions, mounts, crosscheck;
                `tableformat` writes every table (CSV, Markdown, provenance)
- `crosscheck`  the paper's method against the generalised fit, per session (the maths)
- `provenance`  where every result came from; `audit` checks it
- `check`       checking one session directory before a run
- `config`      the workflow configuration and its schema (`schemas/`, package data)
- `vnlog`, `fileio`  plain-text tables; atomic, deterministic file output

Subpackages: `workflow` (the stages as functions of files, and the runner of
the rule adapters in scripts/), `plots` (figures), `cli` (the linecal-* command-line
tools), `tools` (hand-over, verify and drift: docs/tools.md; `linecal.load(path)`
reads a calibration for use). The benchmarks are not part of the package (the
repository's benchmarks/).
docs/code-map.md maps every rule to the function that does its work.
"""

from linecal.errors import LinecalError

__all__ = ["LinecalError", "load"]


def load(path):
    """A calibration for use (`linecal.tools.handover.load`): `path` a calibration.yaml
    or its folder; `angle(u)`, `pixel(angle)`, `sigma_angle(u)` in deg and px."""
    from linecal.tools.handover import load as load_calibration  # imports mrcal when used

    return load_calibration(path)
