"""The compiled kernels' on-disk cache is keyed on the content of every file compiled into them.

numba's own cache checks only the file a function is defined in: a kernel whose callee (in
another file) or frozen constant (stepping.py's coefficients, the output indices) changed
would load stale code and silently run it. kernels.cache keys the whole cache on the
content of every such file; these tests change each file of a copy of the package in turn
and check that the key changes, and that every module the kernels import at module level
is one of the keyed files.
"""
from __future__ import annotations

import ast
import shutil
from pathlib import Path

import pytest

from compressor_dynamics import kernels
from compressor_dynamics.kernels import cache

PACKAGE = Path(kernels.__file__).resolve().parents[1]
KERNELS = PACKAGE / "kernels"


@pytest.fixture
def copy(tmp_path):
    dest = tmp_path / "compressor_dynamics"
    shutil.copytree(PACKAGE, dest, ignore=shutil.ignore_patterns("__pycache__", "data"))
    return dest


def test_changing_any_keyed_file_changes_the_key(copy):
    base = cache.content_key(str(copy), "compressor_dynamics.kernels")
    keyed = cache.source_files(str(copy))
    assert {"kernels/mechanism.py", "kernels/radau.py", "kernels/layout.py", "film.py", "stepping.py",
            "outputs.py"} <= set(keyed)
    for rel in keyed:
        path = copy / rel
        original = path.read_bytes()
        path.write_bytes(original + b"\n# changed\n")
        assert cache.content_key(str(copy), "compressor_dynamics.kernels") != base, rel
        path.write_bytes(original)
    assert cache.content_key(str(copy), "compressor_dynamics.kernels") == base


def test_a_new_kernel_file_the_name_and_the_output_table_change_the_key_other_files_do_not(copy):
    base = cache.content_key(str(copy), "compressor_dynamics.kernels")
    (copy / "motor.py").write_text((copy / "motor.py").read_text() + "\n# not compiled into the kernels\n")
    assert cache.content_key(str(copy), "compressor_dynamics.kernels") == base
    assert cache.content_key(str(copy), "compressor_dynamics_0123456789ab.kernels") != base
    assert cache.content_key(str(copy), "compressor_dynamics.kernels", b"('another', 'table')") != base
    (copy / "kernels" / "extra.py").write_text("X = 1\n")
    assert cache.content_key(str(copy), "compressor_dynamics.kernels") != base


def _module_level_package_imports(path: Path) -> set[str]:
    """The package's modules (file names) that a kernel module imports at module level from
    outside kernels/ (``from ..x import``, ``from .. import x``)."""
    out = set()
    for node in ast.parse(path.read_text(encoding="utf-8")).body:
        if isinstance(node, ast.ImportFrom) and node.level == 2:
            if node.module:
                out.add(node.module.split(".")[0] + ".py")
            else:
                out.update(a.name + ".py" for a in node.names)
    return out


def test_every_module_the_kernels_import_is_keyed():
    """A module a kernel file imports at module level gives it code or constants that numba
    freezes: it must be one of the keyed files. parameters.py gives only the bearings' order
    to the output indices (layout.py), which the key takes through the output table's value."""
    imported = set()
    for path in sorted(KERNELS.glob("*.py")):
        imported |= _module_level_package_imports(path)
    assert {"film.py", "stepping.py", "outputs.py"} <= imported  # (the scan finds them)
    assert imported - set(cache.SOURCE_FILES) == {"parameters.py"}


@pytest.mark.skipif(not kernels.available(), reason="numba not installed")
def test_every_kernel_is_cached_under_the_content_key():
    """Every compiled function of kernels/ (and the film laws compiled from film.py) uses the
    content-keyed cache folder, none numba's default one next to its source."""
    from numba.core.registry import CPUDispatcher

    import importlib

    seen = 0
    for path in sorted(KERNELS.glob("*.py")):
        mod = importlib.import_module(f"{kernels.__name__}.{path.stem}")
        for name, obj in vars(mod).items():
            if isinstance(obj, CPUDispatcher) and obj.__module__ in (mod.__name__, "compressor_dynamics.film"):
                assert obj._cache._cache_path == kernels.CACHE_PATH, f"{path.name}: {name}"
                seen += 1
    assert seen > 60


# ---------------------------------------------------------------------- pruning the caches
def _entry(folder: Path, name: str, size: int, age_days: float, is_dir: bool = False) -> Path:
    import os
    import time

    path = folder / name
    if is_dir:
        path.mkdir()
        (path / "index").write_bytes(b"x" * size)
    else:
        path.write_bytes(b"x" * size)
    t = time.time() - age_days * 86400
    os.utime(path, (t, t))
    return path


def test_prune_removes_the_least_recently_used_beyond_the_size_and_the_old_ones(tmp_path):
    from compressor_dynamics._files import prune

    for i, age in enumerate((0.1, 1, 2, 3)):  # orbit-0 the newest
        _entry(tmp_path, f"orbit-{i}.npz", 100, age)
    _entry(tmp_path, "other.txt", 10_000, 50)  # not the cache's: never touched
    assert prune(tmp_path, "orbit-", max_bytes=250) == ["orbit-3.npz", "orbit-2.npz"]
    assert sorted(p.name for p in tmp_path.iterdir()) == ["orbit-0.npz", "orbit-1.npz", "other.txt"]
    _entry(tmp_path, "kernels-old", 10, 40, is_dir=True)
    _entry(tmp_path, "kernels-kept", 10, 90, is_dir=True)
    _entry(tmp_path, "kernels-recent", 10, 5, is_dir=True)
    assert prune(tmp_path, "kernels-", max_age_days=30, keep=("kernels-kept",)) == ["kernels-old"]
    assert {p.name for p in tmp_path.iterdir() if p.is_dir()} == {"kernels-kept", "kernels-recent"}
    assert prune(tmp_path / "missing", "orbit-", max_bytes=0) == []


def test_the_orbit_cache_keeps_its_size_and_a_taken_orbit_counts_as_used(tmp_path, monkeypatch):
    import os

    import numpy as np

    from compressor_dynamics.solvers import orbits

    monkeypatch.setattr(orbits, "_orbit_path", lambda key: str(tmp_path / f"orbit-{key}.npz"))

    class Orbit:
        Y, Z, jacobians, phi = np.zeros((3, 2)), np.zeros((2, 3, 1)), np.zeros((3, 1, 1)), np.zeros(3)

    size = None
    for i in range(4):
        orbits._save_orbit(f"k{i}", Orbit)
        size = size or os.path.getsize(tmp_path / "orbit-k0.npz")
        t = 1e9 + i  # (k0 the oldest)
        os.utime(tmp_path / f"orbit-k{i}.npz", (t, t))
    assert orbits._load_orbit("k0") is not None  # taken: now the most recently used
    monkeypatch.setattr(orbits, "ORBIT_CACHE_BYTES", 2.5 * size)
    orbits._save_orbit("k4", Orbit)
    assert sorted(p.name for p in tmp_path.iterdir()) == ["orbit-k0.npz", "orbit-k4.npz"]
