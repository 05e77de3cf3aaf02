"""The one exception a user can cause: it names the file, the field and what is wrong."""

from __future__ import annotations


class CoordError(Exception):
    """A user-facing error (bad file, bad value, unknown name); the CLI prints it on one line."""

    def __init__(self, problem: str, *, file: str | None = None, field: str | None = None):
        self.problem = problem
        self.file = file
        self.field = field
        where = ": ".join(str(p) for p in (file, field) if p)
        super().__init__(f"{where}: {problem}" if where else problem)
