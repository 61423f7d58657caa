"""The environment every job of the workflow runs in (rules/common.smk sets it for the
jobs it starts; a test run and the speed benchmark set it for themselves). Imports no
numpy, so that it can be set before numpy is first imported, when it takes effect."""

from __future__ import annotations

import os

# Every job of the workflow runs numpy's BLAS on one thread (rules/common.smk
# puts these into the environment its jobs inherit): jobs run side by side, one
# core each, and a fixed summation order keeps results byte-identical.
BLAS_ONE_THREAD = {
    "OPENBLAS_NUM_THREADS": "1",
    "OMP_NUM_THREADS": "1",
    "MKL_NUM_THREADS": "1",
}


# numpy advises transparent huge pages for arrays of 4 MB and more (on kernels whose
# policy is `madvise`): in a job's fresh process every such first touch is a 2 MB
# page the kernel must zero (and often compact memory for): without the advice the
# default run spends less kernel CPU and wall time, with the same results (measured:
# docs/benchmarks/history.md). A user's own setting is kept.
NUMPY_NO_HUGEPAGES = {"NUMPY_MADVISE_HUGEPAGE": "0"}


def set_job_environment() -> None:
    """BLAS_ONE_THREAD in this process's environment (and its children's), and
    NUMPY_NO_HUGEPAGES unless set: effective only before numpy is first imported."""
    os.environ.update(BLAS_ONE_THREAD)
    for key, value in NUMPY_NO_HUGEPAGES.items():
        os.environ.setdefault(key, value)
