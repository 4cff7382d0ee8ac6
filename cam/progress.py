"""Progress lines on stderr, silenced by ``--quiet``."""

from __future__ import annotations

import sys
import time


class Progress:
    """Writes one line per event to stderr unless ``quiet``.

    Lines start with the seconds since the run began, so a user watching a
    long plan sees which stage and layer it is on and how fast it goes.
    """

    def __init__(self, quiet: bool = False, stream=None):
        self.quiet = quiet
        self.stream = stream if stream is not None else sys.stderr
        self.t0 = time.perf_counter()

    def __call__(self, message: str) -> None:
        if not self.quiet:
            print(f"[{time.perf_counter() - self.t0:7.2f}s] {message}", file=self.stream, flush=True)

    def warn(self, message: str) -> None:
        """Warnings are printed even when quiet: they are about the result."""
        print(f"warning: {message}", file=self.stream, flush=True)
