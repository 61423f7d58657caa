"""The workflow's folders: where the data and the results may be, one run per results folder.

    check_folders("data", "results", "synthetic")   # a LinecalError naming the problem
    fd = lock_results("results")                    # held until the process ends

Snakemake locks a working directory (.snakemake/locks), not the folders it
writes: two work folders whose config names one absolute results folder would
run at once, each removing the other's results. `lock_results` takes an
exclusive `flock` on the results folder itself for the life of the run's main
process (released by the kernel however the process ends, so a killed run
leaves no stale lock, and no file is made).
"""

from __future__ import annotations

import fcntl
import os
from pathlib import Path

from linecal.errors import LinecalError
from linecal.session import check_session_path

CONFIG = "config/config.yaml"


def _inside(a: Path, b: Path) -> bool:
    return a == b or b in a.parents


def check_folders(data_dir, results_dir, simulation_folder: str | None = None) -> None:
    """Refuse a results folder and a data root that are one folder, inside each other or
    a filesystem root, and a simulation folder that is not a session path (letters,
    digits, '.', '_', '-' components, no '..')."""
    for key, folder in (("data_dir", data_dir), ("results_dir", results_dir)):
        real = Path(folder).resolve()
        if real == Path(real.anchor):
            raise LinecalError(
                CONFIG,
                f"{key} {str(folder)!r} is the filesystem root {real}",
                f"set {key} to a folder of its own, e.g. --config {key}=results",
            )
    data, results = Path(data_dir).resolve(), Path(results_dir).resolve()
    if _inside(data, results) or _inside(results, data):
        raise LinecalError(
            CONFIG,
            f"results_dir {str(results_dir)!r} ({results}) and data_dir {str(data_dir)!r} "
            f"({data}) are one folder or inside each other: the results would be read as "
            "data, or the data removed as stale results",
            "give them folders side by side, e.g. --config data_dir=data results_dir=results",
        )
    if simulation_folder is not None:
        try:
            check_session_path(str(simulation_folder))
        except LinecalError as e:
            raise LinecalError(
                CONFIG,
                f"simulation.folder {str(simulation_folder)!r}: {e.problem}",
                f"{e.fix}; it is a folder below data_dir, e.g. simulation.folder: synthetic",
            ) from None


def lock_results(results_dir) -> int:
    """An exclusive lock on the folder `results_dir` itself (no file is made) for this
    process; the open descriptor (keep it: closing it releases the lock). A
    LinecalError when another run holds it."""
    folder = Path(results_dir)
    folder.mkdir(parents=True, exist_ok=True)
    fd = os.open(folder, os.O_RDONLY | os.O_DIRECTORY)
    try:
        fcntl.flock(fd, fcntl.LOCK_EX | fcntl.LOCK_NB)
    except BlockingIOError:
        os.close(fd)
        raise LinecalError(
            folder,
            f"another run (from this or another work folder) writes to {folder.resolve()} now",
            "wait for it to end, or give this run its own results_dir=...",
        ) from None
    return fd
