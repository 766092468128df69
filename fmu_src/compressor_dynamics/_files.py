"""Atomic file writes of the library: a temporary file in the target's folder, renamed over it.

Concurrent writers and readers (sweep workers, FMU instances sharing a cache) never see half
a file, and a failed write leaves no temporary file behind.
"""

from __future__ import annotations

import os
import tempfile
from typing import BinaryIO, Callable


def atomic_write(path, write: Callable[[BinaryIO], object]) -> None:
    """Write ``path`` atomically: ``write(fh)`` fills a temporary binary file in the same
    folder (created if needed), which then replaces ``path``; mode 0o644."""
    folder = os.path.dirname(os.path.abspath(path))
    os.makedirs(folder, exist_ok=True)
    fd, tmp = tempfile.mkstemp(prefix=f".{os.path.basename(path)}.", suffix=".tmp", dir=folder)
    try:
        with os.fdopen(fd, "wb") as fh:
            write(fh)
        os.chmod(tmp, 0o644)
        os.replace(tmp, path)
    except BaseException:
        try:
            os.unlink(tmp)
        except OSError:
            pass
        raise


def atomic_write_text(path, text: str) -> None:
    """:func:`atomic_write` of ``text`` as UTF-8 (newlines as given)."""
    atomic_write(path, lambda fh: fh.write(text.encode("utf-8")))
