"""linecal: line-scan camera calibration with a two-axis pan-tilt turntable.

The math of the workflow, importable without Snakemake:

- `lensmodel`  the line lens model of record (eq. 15; mrcal LENSMODEL_OPENCV4 on one row)
- `session`    reading and validating session directories (shared/spec/session-format.md)
- `simulate`   the built-in synthetic rig (board, turntable, image formation)
- `render`     image formation of one line capture (blur, pixel integration, noise)
- `edges`      sub-pixel and pixel-level edge extraction, tracking, crossings
- `paper`      the paper's solver (Sections 2.2-2.4, eqs. 5-11, 16)
- `tables`     Tables 1-5 (eq. 17) and the comparison against truth
- `vnlog`      plain-text vnlog tables
- `fileio`     atomic, deterministic file output
"""

from linecal.errors import LinecalError

__all__ = ["LinecalError"]
