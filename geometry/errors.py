"""The one exception type for problems with what the user handed us."""

from __future__ import annotations

import os


class InputError(Exception):
    """A user-facing problem with an input file or option.

    The CLI prints ``str(err)`` as a single line and exits with code 2, so the
    message names the file (when there is one) and the problem, without a
    traceback.
    """

    def __init__(self, path: str | os.PathLike | None, reason: str):
        self.path = None if path is None else os.fspath(path)
        self.reason = " ".join(str(reason).split())  # one line, always
        super().__init__(self.reason if self.path is None else f"{self.path}: {self.reason}")

    def __reduce__(self):
        # raised in a worker process (--jobs, --scheduler), it must unpickle in the caller as itself
        return type(self), (self.path, self.reason)
