"""linecal: line-scan camera calibration with a two-axis pan-tilt turntable.

The math of the workflow, importable without Snakemake:

- `lensmodel`   the line lens model of record (eq. 15; mrcal LENSMODEL_OPENCV4 on one row)
- `session`     reading and validating session directories (the README's session format)
- `simulate`    the built-in synthetic rig (board, turntable, image formation)
- `render`      image formation of one line capture (blur, pixel integration, noise)
- `edges`       sub-pixel and pixel-level edge extraction, tracking, crossings
- `paper`       the paper's solver (Sections 2.2-2.4, eqs. 5-11, 16)
- `linefit`     the generalised line-projection fit (mrcal)

The results and their files:

- `calibration` calibration.yaml, the per-session result of record: written, read, checked
- `tables`      Tables 1-5 (eq. 17), accuracy_vs_truth, failed_sessions
- `crosscheck`  the paper's method against the generalised fit, per session
- `provenance`  where every result came from; `audit` checks it
- `check`       checking one session directory before a run
- `config`      the workflow configuration and its schema (`schemas/`, package data)
- `vnlog`, `fileio`  plain-text tables; atomic, deterministic file output

Subpackages: `workflow` (the stages as functions of files, and the runner of
the rule adapters in scripts/), `plots` (figures), `cli` (the linecal-* command-line
tools). The benchmarks are not part of the package (the repository's benchmarks/).
docs/code-map.md maps every rule to the function that does its work.
"""

from linecal.errors import LinecalError

__all__ = ["LinecalError"]
