"""Writing results: nothing half-written, ever.

* :func:`atomic_write` -- one file: written next to its place under a temporary name, then
  renamed over it (readers see the old file or the new one, never a part);
* :class:`ResultsFolder` -- one folder: everything is written into a temporary folder next
  to the target, which replaces the target only when the whole run succeeded.
"""
from __future__ import annotations

import os
import shutil
import tempfile
from pathlib import Path
from typing import Callable, Optional, Union

from .fmu import RunError


def atomic_write(path, content: Union[str, bytes, Callable[[Path], None]]) -> Path:
    """Write ``path`` atomically: text (UTF-8), bytes, or ``content(tmp)`` writing the
    temporary file itself (a figure's ``savefig``, given the format: the temporary name does
    not end in the suffix). The temporary file is ``.<name>.tmp-<pid>`` in the same folder
    (same file system, so the rename is atomic; out of a ``*.json`` glob of the folder); it
    is removed when writing fails. Returns ``path``."""
    path = Path(path)
    tmp = path.with_name(f".{path.name}.tmp-{os.getpid()}")
    try:
        if isinstance(content, str):
            tmp.write_text(content, encoding="utf-8")
        elif isinstance(content, (bytes, bytearray)):
            tmp.write_bytes(content)
        else:
            content(tmp)
        tmp.replace(path)
    except BaseException:
        tmp.unlink(missing_ok=True)
        raise
    return path


class ResultsFolder:
    """Write into a temporary folder next to ``target``; on success it replaces ``target``.

    ``with ResultsFolder(target) as tmp: ...`` -- if the block raises, the temporary folder
    is removed and ``target`` is untouched. An existing ``target`` is replaced only if it
    is empty or holds a summary.json (an earlier result), never an unrelated folder.
    """

    def __init__(self, target):
        self.target = Path(target).expanduser()
        self.tmp: Optional[Path] = None

    def __enter__(self) -> Path:
        t = self.target
        if t.exists() and not t.is_dir():
            raise RunError(f"--out {t}: exists and is not a folder")
        if t.is_dir() and any(t.iterdir()) and not (t / "summary.json").is_file():
            raise RunError(f"--out {t}: refusing to replace a folder that is not a compressor-fmu "
                           "result (no summary.json); choose another --out")
        parent = t.resolve().parent
        try:
            parent.mkdir(parents=True, exist_ok=True)
            self.tmp = Path(tempfile.mkdtemp(prefix=f".{t.name}.tmp-", dir=parent))
            umask = os.umask(0)
            os.umask(umask)
            self.tmp.chmod(0o777 & ~umask)  # mkdtemp makes it private; a result folder is not
        except OSError as exc:
            raise RunError(f"--out {t}: cannot write there ({exc.strerror or exc})") from None
        return self.tmp

    def __exit__(self, exc_type, exc, tb) -> bool:
        if exc_type is not None:
            shutil.rmtree(self.tmp, ignore_errors=True)
            return False
        t = self.target
        old = None
        try:
            if t.exists():
                old = t.with_name(f".{t.name}.old-{os.getpid()}")
                t.rename(old)
            self.tmp.rename(t)
        except OSError as exc2:
            if old is not None and not t.exists():
                old.rename(t)
            shutil.rmtree(self.tmp, ignore_errors=True)
            raise RunError(f"--out {t}: cannot replace it ({exc2.strerror or exc2})") from None
        if old is not None:
            shutil.rmtree(old, ignore_errors=True)
        return False
