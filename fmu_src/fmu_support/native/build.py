"""Compile the native layer and put it into a built FMU (binaries/linux64).

``install_native(fmu)`` compiles, with the system C compiler (``cc``, or ``$CC``),

* ``<modelIdentifier>.so``: the loader (fmi2_loader.c), the FMU's binary; no Python symbol,
  it loads libpython itself where the host has none;
* ``<modelIdentifier>_py.so``: the Python side (fmi2_python.c + bootstrap.py), compiled
  against the building interpreter's Python.h, its Python symbols left undefined,

and replaces pythonfmu's stock binary in the FMU zip with them. Where there is no compiler
(or the platform is not Linux) it says so and leaves the FMU with pythonfmu's binary.
Stand-alone (no import of the rest of fmu_support): ``harness.fmu_build`` loads it by path.
See docs/native.md.
"""
from __future__ import annotations

import os
import shlex
import shutil
import subprocess
import sys
import sysconfig
import tempfile
import zipfile
from pathlib import Path
from typing import Optional
from xml.etree import ElementTree as ET

HERE = Path(__file__).resolve().parent
SOURCES = ("fmi2_api.h", "fmi2_loader.c", "fmi2_python.c", "bootstrap.py")
CFLAGS = ("-std=c11", "-O2", "-fPIC", "-shared", "-fvisibility=hidden", "-Wall", "-Wextra",
          "-Wno-unused-parameter", "-Wno-missing-field-initializers", "-Wno-cast-function-type")
NATIVE_MARK = "fmu_support.native"  # in the loader: tells our binary from pythonfmu's


def compiler() -> Optional[str]:
    """The C compiler to use ($CC or cc), or None where there is none."""
    cc = os.environ.get("CC") or "cc"
    return shutil.which(shlex.split(cc)[0]) and cc


def libpython() -> tuple[str, str]:
    """(path, soname) of the building interpreter's shared libpython ("" where it has none)."""
    libdir = sysconfig.get_config_var("LIBDIR") or ""
    soname = sysconfig.get_config_var("INSTSONAME") or sysconfig.get_config_var("LDLIBRARY") or ""
    for name in (soname, sysconfig.get_config_var("LDLIBRARY") or ""):
        path = Path(libdir, name)
        if name.endswith((".so", ".so.1.0")) or ".so." in name:
            if path.is_file():
                return str(path), soname
    return "", soname if ".so" in soname else ""


def _c_string(text: str) -> str:
    lines = text.splitlines()
    body = "\n".join('"' + ln.replace("\\", "\\\\").replace('"', '\\"') + '\\n"' for ln in lines)
    return f"static const char FMU_BOOTSTRAP[] =\n{body};\n"


def _define(name: str, value: str) -> str:
    escaped = value.replace("\\", "\\\\").replace('"', '\\"')
    return f'-D{name}="{escaped}"'


def compile_native(model_identifier: str, out_dir: Path, cc: Optional[str] = None,
                   guid: str = "") -> list[Path]:
    """Compile the loader and the Python side for ``model_identifier`` (GUID ``guid``; empty:
    read from modelDescription.xml at instantiation) into ``out_dir``.

    Returns the two library paths; raises RuntimeError with the compiler's message on failure.
    """
    cc = cc or compiler()
    if not cc:
        raise RuntimeError("no C compiler (cc / $CC) found")
    out_dir = Path(out_dir)
    out_dir.mkdir(parents=True, exist_ok=True)
    lib_path, soname = libpython()
    version = f"{sys.version_info.major}.{sys.version_info.minor}"
    loader, inner = out_dir / f"{model_identifier}.so", out_dir / f"{model_identifier}_py.so"
    with tempfile.TemporaryDirectory(prefix="fmu_native_") as tmp:
        Path(tmp, "bootstrap.h").write_text(_c_string((HERE / "bootstrap.py").read_text()))
        base = [*shlex.split(cc), *CFLAGS, f"-I{HERE}", f"-I{tmp}"]
        runs = [
            base + [_define("FMU_LIBPYTHON", lib_path), _define("FMU_LIBPYTHON_NAME", soname),
                    _define("FMU_PY_VERSION", version), str(HERE / "fmi2_loader.c"),
                    "-o", str(loader), "-ldl", "-lpthread"],
            base + [f"-I{sysconfig.get_paths()['include']}", _define("FMU_PY_EXECUTABLE", sys.executable),
                    _define("FMU_GUID", guid),
                    str(HERE / "fmi2_python.c"), "-o", str(inner), "-lpthread"],
        ]
        for cmd in runs:
            run = subprocess.run(cmd, capture_output=True, text=True)
            if run.returncode != 0:
                raise RuntimeError(f"compiling the native layer failed:\n{' '.join(cmd)}\n{run.stderr}")
    return [loader, inner]


def model_identity(fmu: Path) -> tuple[str, str]:
    """(CoSimulation modelIdentifier, GUID) from the FMU's modelDescription.xml."""
    with zipfile.ZipFile(fmu) as z:
        root = ET.fromstring(z.read("modelDescription.xml"))
    cs = root.find("CoSimulation")
    if cs is None or not cs.get("modelIdentifier"):
        raise ValueError(f"{fmu}: no CoSimulation modelIdentifier in modelDescription.xml")
    return cs.get("modelIdentifier"), root.get("guid") or ""


def model_identifier(fmu: Path) -> str:
    return model_identity(fmu)[0]


def _replace_binaries(fmu: Path, ident: str, files: dict[str, bytes]) -> None:
    """Rewrite the zip: binaries/linux64/<ident>*.so replaced by ``files`` (arcname -> data)."""
    tmp = fmu.with_suffix(".fmu.native.tmp")
    ours = {f"binaries/linux64/{ident}.so", f"binaries/linux64/{ident}_py.so"}
    with zipfile.ZipFile(fmu) as zin, zipfile.ZipFile(tmp, "w", zipfile.ZIP_DEFLATED) as zout:
        for item in zin.infolist():
            if item.filename not in ours:
                zout.writestr(item, zin.read(item))
        for arc, data in files.items():
            info = zipfile.ZipInfo(arc, date_time=(2020, 1, 1, 0, 0, 0))
            info.external_attr = 0o755 << 16
            info.compress_type = zipfile.ZIP_DEFLATED
            zout.writestr(info, data)
    os.replace(tmp, fmu)


def install_native(fmu: Path, log=print) -> bool:
    """Put the native layer into ``fmu`` in place of pythonfmu's linux64 binary.

    Returns True when done; False (after a message through ``log``) where it cannot be
    compiled here, the FMU keeping pythonfmu's stock binary.
    """
    fmu = Path(fmu)
    if os.environ.get("FMU_NATIVE") == "0":
        log(f"{fmu.name}: FMU_NATIVE=0: keeping pythonfmu's stock binary")
        return False
    if not sys.platform.startswith("linux"):
        log(f"{fmu.name}: native FMI layer only built on Linux; keeping pythonfmu's binary")
        return False
    cc = compiler()
    if not cc:
        log(f"{fmu.name}: no C compiler (cc or $CC) found: keeping pythonfmu's stock binary, "
            f"which returns fmi2Fatal on bad input and needs libpython preloaded in C hosts "
            f"(docs/native.md)")
        return False
    if not libpython()[0] and not libpython()[1]:
        log(f"{fmu.name}: this Python ({sys.executable}) has no shared libpython: the FMU will "
            f"only load in a host that already runs Python")
    ident, guid = model_identity(fmu)
    with tempfile.TemporaryDirectory(prefix="fmu_native_") as tmp:
        loader, inner = compile_native(ident, Path(tmp), cc, guid)
        _replace_binaries(fmu, ident, {f"binaries/linux64/{ident}.so": loader.read_bytes(),
                                       f"binaries/linux64/{ident}_py.so": inner.read_bytes()})
    return True


def install_stock(fmu: Path) -> None:
    """Put pythonfmu's stock linux64 binary back into ``fmu`` (for comparisons)."""
    import pythonfmu

    fmu = Path(fmu)
    ident = model_identifier(fmu)
    stock = Path(pythonfmu.__file__).parent / "resources" / "binaries" / "linux64" / "libpythonfmu-export.so"
    _replace_binaries(fmu, ident, {f"binaries/linux64/{ident}.so": stock.read_bytes()})


def has_native(fmu: Path) -> bool:
    """Whether ``fmu``'s linux64 binary is this native layer."""
    ident = model_identifier(fmu)
    with zipfile.ZipFile(fmu) as z:
        return f"binaries/linux64/{ident}_py.so" in z.namelist()


if __name__ == "__main__":  # python -m fmu_support.native.build FMU...
    for arg in sys.argv[1:]:
        print(arg, "native" if install_native(Path(arg)) else "stock")
