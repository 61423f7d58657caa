"""The jobs' allocator settings (linecal.jobenv.GLIBC_MALLOC).

What the tests prove, in child processes started with and without them:
- an array of tens of MB made and freed again and again (a fit's projections) costs
  fresh zeroed pages each time without them (glibc maps it on its own), and is reused
  from the heap with them: a tenth of the page faults or fewer;
- set_job_environment sets them for the processes it starts and keeps a user's own
  (the variables, or glibc.malloc tunables);
- with numpy's tool submodules deferred (defer_numpy_tools), importing scipy.linalg (as a
  job's fit and numba's kernels do) runs neither f2py nor numpy.testing, which still work
  at their first use; without it, it runs both.
"""

from __future__ import annotations

import os
import subprocess
import sys

import pytest

from linecal import jobenv

# 40 MB arrays, above glibc's largest dynamic threshold (32 MB), made and freed 30 times
CHURN = """
import resource, numpy as np
a = np.ones(5_000_000); del a
before = resource.getrusage(resource.RUSAGE_SELF).ru_minflt
for _ in range(30):
    a = np.ones(5_000_000); a.sum(); del a
print(resource.getrusage(resource.RUSAGE_SELF).ru_minflt - before)
"""


def _faults(env) -> int:
    out = subprocess.run(
        [sys.executable, "-c", CHURN], env=env, capture_output=True, text=True, check=True
    )
    return int(out.stdout)


@pytest.mark.skipif(not sys.platform.startswith("linux"), reason="glibc's allocator")
def test_the_settings_reuse_the_heap_instead_of_fresh_pages():
    plain = {k: v for k, v in os.environ.items() if k not in jobenv.GLIBC_MALLOC}
    plain.pop("GLIBC_TUNABLES", None)
    plain.update(jobenv.NUMPY_NO_HUGEPAGES)  # the jobs' pages: 4 kB, 9766 an array
    without = _faults(plain)
    with_them = _faults({**plain, **jobenv.GLIBC_MALLOC})
    assert with_them * 10 < without, (with_them, without)


def test_set_job_environment_keeps_a_users_own(monkeypatch):
    for key in jobenv.GLIBC_MALLOC:
        monkeypatch.delenv(key, raising=False)
    monkeypatch.delenv("GLIBC_TUNABLES", raising=False)
    jobenv.set_job_environment()
    assert {k: os.environ[k] for k in jobenv.GLIBC_MALLOC} == jobenv.GLIBC_MALLOC
    monkeypatch.setenv("MALLOC_TRIM_THRESHOLD_", "1048576")
    jobenv.set_job_environment()
    assert os.environ["MALLOC_TRIM_THRESHOLD_"] == "1048576"
    for key in jobenv.GLIBC_MALLOC:
        monkeypatch.delenv(key)
    monkeypatch.setenv("GLIBC_TUNABLES", "glibc.malloc.mmap_threshold=1048576")
    jobenv.set_job_environment()
    assert not any(k in os.environ for k in jobenv.GLIBC_MALLOC)


DEFERRED = """
import sys
from linecal import jobenv
if sys.argv[1] == "deferred":
    jobenv.defer_numpy_tools()
import scipy.linalg
ran = [m for m in ("numpy.f2py.f2py2e", "numpy.testing._private.utils") if m in sys.modules]
print(" ".join(ran) or "-")
import numpy
numpy.testing.assert_equal(scipy.linalg.det([[2.0, 0.0], [0.0, 3.0]]), 6.0)
from numpy.f2py import crackfortran  # noqa: F401
assert callable(numpy.f2py.run_main)
"""


@pytest.mark.parametrize(
    "mode, ran", [("deferred", "-"), ("plain", "numpy.f2py.f2py2e numpy.testing._private.utils")]
)
def test_numpy_tools_run_only_when_used(mode, ran):
    out = subprocess.run(
        [sys.executable, "-c", DEFERRED, mode], capture_output=True, text=True, check=True
    )
    assert out.stdout.splitlines()[0] == ran, out.stdout
