"""Where the compiled kernels are kept, and the content key that finds them again.

numba's on-disk cache is keyed by a source file's path and time stamp, and checks only the
file a function is defined in: an FMU is unpacked into a fresh folder at every
instantiation (its path changes), and a kernel that calls into another file (every kernel
here) would load stale code after that other file changed. This module keys the cache on
the content of EVERY file whose code or constants are compiled into the kernels
(:data:`SOURCE_FILES`) and on the package's import name, and announces a first compile.
"""

from __future__ import annotations

import hashlib
import os
import sys

_KERNELS = os.path.dirname(os.path.abspath(__file__))
_PACKAGE = os.path.dirname(_KERNELS)
# the package (compressor_dynamics, or an FMU's compressor_dynamics_<hash>) and this subpackage
PACKAGE_NAME = __name__.rpartition(".")[0].rpartition(".")[0]
KERNELS_NAME = __name__.rpartition(".")[0]

# Besides kernels/*.py: the bearing laws compiled from film.py's source (films.py), the
# Radau coefficients frozen from stepping.py, the output table the output indices are
# generated from (outputs.py; the table's value is keyed too, as it depends on
# parameters.BEARINGS' order).
_OTHER_SOURCES = ("film.py", "outputs.py", "stepping.py")


def source_files(package_dir: str = _PACKAGE) -> list[str]:
    """The files the kernels' cache key covers, relative to the package folder."""
    here = os.path.join(package_dir, "kernels")
    own = sorted(f"kernels/{f}" for f in os.listdir(here) if f.endswith(".py"))
    return own + list(_OTHER_SOURCES)


SOURCE_FILES = tuple(source_files())


def content_key(package_dir: str, name: str, extra: bytes = b"", files=None) -> str:
    """The cache key of the kernels of the package in ``package_dir`` imported as ``name``: a
    hash of the name, of every file of :func:`source_files` (or of ``files``, relative to the
    package folder: its relative path and content) and of ``extra``."""
    sha = hashlib.sha256(name.encode() + b"\0")
    for rel in source_files(package_dir) if files is None else files:
        with open(os.path.join(package_dir, rel), "rb") as fh:
            sha.update(rel.encode() + b"\0" + fh.read() + b"\0")
    sha.update(extra)
    return sha.hexdigest()[:20]


def cache_dir() -> str:
    """Where compiled kernels are kept: $COMPRESSOR_DYNAMICS_CACHE, else
    $NUMBA_CACHE_DIR/compressor_dynamics, else the user cache."""
    d = os.environ.get("COMPRESSOR_DYNAMICS_CACHE")
    if not d and os.environ.get("NUMBA_CACHE_DIR"):
        d = os.path.join(os.environ["NUMBA_CACHE_DIR"], "compressor_dynamics")
    if not d:
        base = os.environ.get("XDG_CACHE_HOME") or os.path.join(os.path.expanduser("~"), ".cache")
        d = os.path.join(base, "compressor_dynamics", "numba")
    return d


def install_content_cache_locator() -> str:
    """Key numba's on-disk cache of this package's kernels by content and import name, not path.

    The cache lives in a per-user folder named by :func:`content_key`: any copy of the same
    sources under the same name finds it (an FMU ships the library as
    ``compressor_dynamics_<content hash>``, harness.fmu_build). The name is part of the key
    because a cached kernel re-imports its module by name when it is loaded: an FMU's copy
    must not load entries compiled for the host's library. The source stamp is the key too,
    so a copy whose folder was deleted since it was imported (fmpy removes an FMU's
    extraction folder) still compiles into the cache. Uses numba's cache-locator hook; if
    that internal interface is missing, numba's default caching applies. Must run before
    the kernels' modules are imported (a dispatcher picks its locator when it is created).
    Returns the cache folder.
    """
    import numba

    from ..outputs import OUTPUT_NAMES

    digest = content_key(_PACKAGE, KERNELS_NAME, repr(OUTPUT_NAMES).encode())
    cache_path = os.path.join(cache_dir(), f"kernels-{digest}-numba{numba.__version__}")
    try:
        os.utime(cache_path)  # (used: pruned only after KERNEL_CACHE_DAYS without a use)
    except OSError:
        pass
    # the files whose functions are compiled (the others only give constants)
    compiled = {os.path.join(_PACKAGE, rel) for rel in source_files() if rel.startswith("kernels/")}
    compiled.add(os.path.join(_PACKAGE, "film.py"))
    try:
        from numba.core import caching
    except ImportError:  # pragma: no cover
        return cache_path

    here = os.path.abspath(__file__)

    class _ContentCacheLocator(caching._CacheLocator):
        _file = here  # each copy of this module (host library, FMUs) installs its own

        def __init__(self, py_func, py_file):
            self._lineno = py_func.__code__.co_firstlineno

        def get_cache_path(self):
            return cache_path

        def get_source_stamp(self):
            return digest

        def get_disambiguator(self):
            return str(self._lineno)

        @classmethod
        def from_function(cls, py_func, py_file):
            return cls(py_func, py_file) if os.path.abspath(py_file) in compiled else None

    try:
        classes = caching.CacheImpl._locator_classes
        if not any(getattr(c, "_file", None) == here for c in classes):
            classes.insert(0, _ContentCacheLocator)
    except AttributeError:  # pragma: no cover - numba changed its internals
        pass
    return cache_path


# The first compile of the kernels (a cache miss) prints one line: a first run on a machine,
# or after the kernels' sources changed, spends this once (docs/performance.md has the
# figures); every later process loads the kernels from the cache.
COMPILE_NOTICE = ("{package}: compiling the numba kernels this run needs, once (later runs load them from "
                  "{cache}); this takes roughly 1-3 minutes on an idle machine, longer on a busy one")


KERNEL_CACHE_DAYS = 30
"""A compiled kernels' folder (one per version of the sources) not used for this long is removed
when another is compiled."""


def announce_first_compile(cache_path: str) -> None:
    """One line on stderr when numba starts compiling one of the kernels (a cache miss)."""
    from numba.core import event

    film = f"{PACKAGE_NAME}.film"

    class _FirstCompile(event.Listener):
        said = False

        def on_start(self, ev):
            if self.said:
                return
            func = getattr(ev.data.get("dispatcher"), "py_func", None)
            module = getattr(func, "__module__", None) or ""
            if module.startswith(KERNELS_NAME + ".") or module == film:
                self.said = True
                print(COMPILE_NOTICE.format(package=PACKAGE_NAME, cache=cache_path), file=sys.stderr, flush=True)
                # a new cache (another version of the sources): the others not used for a while go
                from .._files import prune

                prune(os.path.dirname(cache_path), "kernels-", max_age_days=KERNEL_CACHE_DAYS,
                      keep=(os.path.basename(cache_path),))

        def on_end(self, ev):
            pass

    event.register("numba:compile", _FirstCompile())
