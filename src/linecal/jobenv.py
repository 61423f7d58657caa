"""The environment every job of the workflow runs in (rules/common.smk sets it for the
jobs it starts; a test run and the speed benchmark set it for themselves). Imports no
numpy, so that it can be set before numpy is first imported, when it takes effect."""

from __future__ import annotations

import contextlib
import os
import sys
from pathlib import Path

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

# glibc's allocator maps each block of 128 kB and more (a threshold that follows the
# largest block freed, up to 32 MB) from the kernel on its own and unmaps it when freed,
# and trims the heap's top once twice the threshold lies free there: a job's arrays of a
# few MB to a few tens of MB (a fit's projections and Jacobian columns, made and freed
# every iteration) are then fresh pages each time, every one a page fault and zeroed.
# Blocks below 64 MB come from the heap instead, which keeps up to 256 MB free at its
# top for the next: the same results, far fewer page faults and less CPU (measured:
# docs/benchmarks/history.md). Read when a process starts: the jobs', not this one's.
# A user's own setting is kept (these variables, or glibc.malloc tunables).
GLIBC_MALLOC = {"MALLOC_MMAP_THRESHOLD_": str(64 << 20), "MALLOC_TRIM_THRESHOLD_": str(256 << 20)}

# everything set_job_environment may set, at the value it sets
JOB_SETTINGS = {**BLAS_ONE_THREAD, **NUMPY_NO_HUGEPAGES, **GLIBC_MALLOC}


def set_job_environment() -> None:
    """BLAS_ONE_THREAD in this process's environment (and its children's), and
    NUMPY_NO_HUGEPAGES and GLIBC_MALLOC unless set: the BLAS and numpy variables
    effective only before numpy is first imported, glibc's in the processes started
    after."""
    os.environ.update(BLAS_ONE_THREAD)
    for key, value in NUMPY_NO_HUGEPAGES.items():
        os.environ.setdefault(key, value)
    if "glibc.malloc." not in os.environ.get("GLIBC_TUNABLES", ""):
        for key, value in GLIBC_MALLOC.items():
            os.environ.setdefault(key, value)


def without_job_settings(environ) -> dict[str, str]:
    """`environ` less every JOB_SETTINGS variable at the value set_job_environment gives
    it: the environment before a process set the jobs' (a user's own, other values,
    kept), e.g. the one a user's `snakemake` starts in, from a job of the workflow."""
    return {k: v for k, v in environ.items() if JOB_SETTINGS.get(k) != v}


def compile_package(package: str | Path | None = None) -> int:
    """Byte-compile the modules of `package` (a folder; default linecal's) whose .pyc is
    missing or not of the source's time and size, as the import system checks it; the
    number compiled. Every job is a new process: with PYTHONDONTWRITEBYTECODE set (the
    environment may set it) none writes what it compiles, so each would compile the
    package from source again (an editable install is not compiled at install time, as
    the venv's other packages are). rules/common.smk calls it when the workflow starts;
    py_compile writes a .pyc even with the variable set. A module that does not compile,
    or whose .pyc cannot be written (a read-only install), is left to its import."""
    import importlib.util
    import py_compile

    TIMESTAMP = py_compile.PycInvalidationMode.TIMESTAMP  # as the import system writes
    package = Path(__file__).parent if package is None else Path(package)
    compiled = 0
    for source in sorted(package.rglob("*.py")):
        cached = importlib.util.cache_from_source(str(source))
        st = source.stat()
        # a timestamp .pyc's header: magic, flags 0, source mtime and size (PEP 552)
        header = importlib.util.MAGIC_NUMBER + b"\0\0\0\0"
        header += (int(st.st_mtime) & 0xFFFFFFFF).to_bytes(4, "little")
        header += (st.st_size & 0xFFFFFFFF).to_bytes(4, "little")
        try:
            with open(cached, "rb") as f:
                if f.read(16) == header:
                    continue
        except OSError:
            pass
        try:
            py_compile.compile(str(source), cached, doraise=True, invalidation_mode=TIMESTAMP)
        except py_compile.PyCompileError:
            continue  # its import says what is wrong
        except OSError:
            continue  # a read-only install: its imports compile as before
        compiled += 1
    return compiled


# numpy's tool submodules that scipy's import touches (its array-API layer copies every
# public name of numpy, and numpy imports a submodule at its first access): f2py, the
# Fortran wrapper generator, and testing (unittest with it). No job uses them.
NUMPY_TOOLS = ("numpy.f2py", "numpy.testing")


def defer_numpy_tools() -> None:
    """NUMPY_TOOLS as lazy modules (importlib.util.LazyLoader): each runs at its first
    attribute access instead of when scipy's import copies numpy's names. A job calls it
    before scipy is first imported (`linecal.workflow.stage.run_rule`); one already
    imported is left as it is."""
    import importlib.util

    import numpy

    for name in NUMPY_TOOLS:
        spec = None if name in sys.modules else importlib.util.find_spec(name)
        if spec is None or spec.loader is None:
            continue
        spec.loader = importlib.util.LazyLoader(spec.loader)
        module = importlib.util.module_from_spec(spec)
        sys.modules[name] = module
        setattr(numpy, name.rpartition(".")[2], module)  # else numpy's __getattr__ imports it
        spec.loader.exec_module(module)


@contextlib.contextmanager
def distutils_hidden():
    """`distutils` unimportable inside (where nothing has imported it yet), for mrcal's
    first import: numpysane, mrcal's array library, takes its one version class from
    `distutils.version` where it can, else from `packaging.version` (for a legacy
    function mrcal does not call), and on Python 3.12 `distutils` is setuptools' shim,
    whose import loads all of setuptools in every job that imports mrcal. Outside the
    block the process imports distutils as before."""
    hide = "distutils" not in sys.modules and "numpysane" not in sys.modules
    if hide:
        sys.modules["distutils"] = None  # an import of it raises ImportError
    try:
        yield
    finally:
        if hide and sys.modules.get("distutils", 0) is None:
            del sys.modules["distutils"]
