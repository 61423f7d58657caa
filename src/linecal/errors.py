"""The one error type linecal raises for bad input.

Every problem found in a user's files is a `LinecalError` that names the file,
says what is wrong and what to do about it, so the message can be shown as is:

    raise LinecalError("data/6mm/s01/captures.png",
                       "width is 1400 px but session.yaml says sensor.pixels: 1436",
                       "re-export the captures at full width or fix sensor.pixels")
"""

from __future__ import annotations

from pathlib import Path


class LinecalError(Exception):
    """Bad input: a file, the problem, and the fix."""

    def __init__(self, path: str | Path | None, problem: str, fix: str):
        self.path = None if path is None else str(path)
        self.problem = problem
        self.fix = fix
        where = f"{self.path}: " if self.path else ""
        super().__init__(f"{where}{problem}. Fix: {fix}")
