"""Atomic file writes of the library: a temporary file in the target's folder, renamed over it,
and the pruning of its on-disk caches.

Concurrent writers and readers (sweep workers, FMU instances sharing a cache) never see half
a file, and a failed write leaves no temporary file behind.
"""

from __future__ import annotations

import os
import shutil
import tempfile
import time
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


def _size(path: str) -> int:
    if not os.path.isdir(path):
        return os.path.getsize(path)
    return sum(os.path.getsize(os.path.join(d, f)) for d, _, files in os.walk(path) for f in files)


def prune(folder, prefix: str, max_bytes: float = float("inf"), max_age_days: float = float("inf"),
          keep=()) -> list:
    """Remove the entries of ``folder`` whose names start with ``prefix`` (files or folders),
    least recently modified first, while together they exceed ``max_bytes``, and every one not
    modified for ``max_age_days``; never those named in ``keep``. A cache's users mark an entry
    used by touching it. Returns the names removed; an entry that cannot be removed (in use
    elsewhere, gone already) is left: pruning never fails."""
    try:
        names = [n for n in os.listdir(folder) if n.startswith(prefix) and n not in keep]
    except OSError:
        return []
    entries = []
    for n in names:
        path = os.path.join(folder, n)
        try:
            entries.append((os.path.getmtime(path), _size(path), n))
        except OSError:
            continue
    entries.sort(reverse=True)  # newest first
    total = sum(e[1] for e in entries) + sum(_size(os.path.join(folder, n)) for n in keep
                                             if os.path.exists(os.path.join(folder, n)))
    now, removed = time.time(), []
    for mtime, size, n in reversed(entries):  # oldest first
        if not (total > max_bytes or now - mtime > max_age_days * 86400.0):
            continue
        path = os.path.join(folder, n)
        try:
            shutil.rmtree(path) if os.path.isdir(path) else os.unlink(path)
        except OSError:
            continue
        total -= size
        removed.append(n)
    return removed
