"""Writing output files safely: temp file + rename, never over an input."""

from __future__ import annotations

import json
import math
import os
import tempfile
from contextlib import contextmanager
from pathlib import Path

from geometry.errors import InputError


def check_output(path: str | os.PathLike, inputs: list[str | os.PathLike | None]) -> Path:
    """``path`` as a Path, refusing any output that would overwrite an input."""
    out = Path(path)
    for src in inputs:
        if src is not None and Path(src).exists() and out.exists() and out.resolve() == Path(src).resolve():
            raise InputError(out, "refusing to overwrite an input file")
    if out.exists() and out.is_dir():
        raise InputError(out, "output path is a directory")
    # Checked before any work: the nearest existing ancestor must be a directory, or the write fails late.
    parent = out.parent
    while not parent.exists() and parent != parent.parent:
        parent = parent.parent
    if parent.exists() and not parent.is_dir():
        raise InputError(parent, "output directory is a file")
    return out


@contextmanager
def atomic_path(path: str | os.PathLike):
    """Yield a temporary path beside ``path``; rename it into place on success.

    On any exception the temporary file is removed, so a failed run leaves
    nothing half-written.
    """
    out = Path(path)
    out.parent.mkdir(parents=True, exist_ok=True)
    fd, tmp = tempfile.mkstemp(prefix=f".{out.name}.", suffix=out.suffix or ".tmp", dir=out.parent)
    os.close(fd)
    try:
        yield Path(tmp)
        # mkstemp makes the file private (0600); outputs get the usual umask permissions.
        umask = os.umask(0)
        os.umask(umask)
        os.chmod(tmp, 0o666 & ~umask)
        os.replace(tmp, out)
    finally:
        if os.path.exists(tmp):
            os.unlink(tmp)


def write_text(path: str | os.PathLike, text: str) -> Path:
    """Write ``text`` atomically (UTF-8, ``\\n`` line ends)."""
    with atomic_path(path) as tmp:
        with open(tmp, "w", encoding="utf-8", newline="\n") as fh:
            fh.write(text)
            fh.flush()
            os.fsync(fh.fileno())
    return Path(path)


def write_json(path: str | os.PathLike, data) -> Path:
    """Write ``data`` as indented, key-sorted JSON atomically (byte-stable)."""
    return write_text(path, json.dumps(data, indent=2, sort_keys=True, allow_nan=False) + "\n")


def finite_or_none(data):
    """``data`` with every non-finite float (inf, NaN) replaced by None, through dicts, lists and tuples.

    JSON has no inf: a report's "smallest radius" of a layer without a turn is unbounded, and null
    says "no value" where a made-up finite number would pass for a measurement.
    """
    if isinstance(data, float):
        return data if math.isfinite(data) else None
    if isinstance(data, dict):
        return {k: finite_or_none(v) for k, v in data.items()}
    if isinstance(data, (list, tuple)):
        return [finite_or_none(v) for v in data]
    return data
