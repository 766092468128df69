"""Self-contained FMUs, content GUIDs and the first run (issue 16 items 2, 5, 7).

An FMU ships its Python code under content-derived module names
(compressor_dynamics_harness.fmu_build), so it runs the code it ships whatever the
process imported before; it finds its data from its own resources at every
instantiation; its GUID comes from its content. The scenarios run in child processes
(a fresh interpreter each: what it imported is what the test says).
"""
from __future__ import annotations

import ast
import json
import os
import shutil
import subprocess
import sys
import textwrap
import zipfile
from pathlib import Path

import numpy as np
import pytest

REPO = Path(__file__).resolve().parents[1]
for _p in (str(REPO), str(REPO / "fmu_src")):
    if _p not in sys.path:
        sys.path.insert(0, _p)
from compressor_dynamics_harness.build import FMU_SRC, LIBRARY, REQUIREMENTS, build_one  # noqa: E402
from compressor_dynamics_harness.fmu_build import (build_fmu, content_guid, rewrite_imports,  # noqa: E402
                                                   shipped_as)

ENV = {**os.environ, "PYTHONPATH": os.pathsep.join([str(REPO / "fmu_src"), str(REPO)])}
SCRIPT = FMU_SRC / "CompressorDynamics.py"


def child(code: str, env=None, timeout=900) -> subprocess.CompletedProcess:
    r = subprocess.run([sys.executable, "-c", textwrap.dedent(code)], capture_output=True, text=True,
                       timeout=timeout, env=env or ENV, cwd=REPO)
    assert r.returncode == 0, r.stdout[-2000:] + r.stderr[-3000:]
    return r


def last_json(r: subprocess.CompletedProcess):
    return json.loads(r.stdout.strip().splitlines()[-1])


@pytest.fixture(scope="module")
def fmu(compressor_fmu) -> Path:
    return compressor_fmu  # tests/conftest.py: built once per run


@pytest.fixture(scope="module")
def modified(tmp_path_factory):
    """An FMU built from a copy of the library whose shipped pressure table is 1.2 x the
    original (the same script), and that table as a file: (fmu, csv)."""
    tmp = tmp_path_factory.mktemp("modified")
    lib = tmp / "compressor_dynamics"
    shutil.copytree(LIBRARY, lib, ignore=shutil.ignore_patterns("__pycache__"))
    csv = lib / "data" / "ideal_cycle_kurka2012.csv"
    lines = csv.read_text().splitlines()
    rows = [ln.split(",") for ln in lines[1:]]
    csv.write_text("\n".join([lines[0]] + [f"{a},{float(p) * 1.2!r}" for a, p in rows]) + "\n")
    return build_fmu(SCRIPT, tmp / "out", [lib], list(REQUIREMENTS)), csv


# ---------------------------------------------------------------------- the code it ships
def test_modified_data_gives_its_own_numbers_after_the_host_imported_the_library(fmu, modified):
    """In a process that imported compressor_dynamics first, the FMU built from the modified
    table runs with it (equal, bit for bit, to the original FMU given that table as a file),
    and the original FMU, in the same process, with its own."""
    mod_fmu, csv = modified
    r = child(f"""
        import json, sys
        import compressor_dynamics.gas, compressor_dynamics.simulation  # the host's library first
        from fmpy import simulate_fmu
        def primary(fmu, **start):
            r = simulate_fmu(fmu, stop_time=0.01, output_interval=1e-3, output=["bearing.primary.force.x"],
                             start_values={{"model": "pinned", "pressure_source": "table", **start}})
            return [float(v) for v in r["bearing.primary.force.x"]]
        out = {{"modified": primary({str(mod_fmu)!r}), "original": primary({str(fmu)!r}),
               "original_with_file": primary({str(fmu)!r}, pressure_table={str(csv)!r}),
               "libraries": sorted(m for m in sys.modules if m.startswith("compressor_dynamics") and "." not in m)}}
        print(json.dumps(out))
        """)
    out = last_json(r)
    assert out["modified"] == out["original_with_file"]
    assert not np.allclose(out["modified"], out["original"], rtol=0.05)
    names = {shipped_as(fmu)["compressor_dynamics"], shipped_as(mod_fmu)["compressor_dynamics"]}
    assert len(names) == 2 and set(out["libraries"]) == {"compressor_dynamics", *names}


def test_three_pressure_sources_in_one_process(fmu):
    """simulate_fmu extracts the FMU into a fresh folder and deletes it afterwards: every run
    after the first finds the shipped table (and any submodule not imported yet) from its own
    instance's folder. Cycle and the shipped 1-degree table of that cycle agree; the cycle
    again gives the first run's numbers bit for bit."""
    r = child(f"""
        import json
        from fmpy import simulate_fmu
        def run(source, **start):
            r = simulate_fmu({str(fmu)!r}, stop_time=0.004, output_interval=2e-4,
                             output=["bearing.primary.force.x", "cylinder.pressure"],
                             start_values={{"model": "flexible", "pressure_source": source, **start}})
            return [float(v) for v in r["bearing.primary.force.x"]], [float(v) for v in r["cylinder.pressure"]]
        out = {{"cycle": run("cycle"), "table": run("table"), "input": run("input", pressure=5e5),
               "again": run("cycle")}}
        print(json.dumps(out))
        """)
    out = last_json(r)
    (fc, pc), (ft, pt), (fi, pi) = out["cycle"], out["table"], out["input"]
    assert out["again"] == out["cycle"]
    assert np.allclose(pt, pc, rtol=1e-3) and np.allclose(ft, fc, rtol=2e-3, atol=2.0)
    assert np.allclose(pi, 5e5, rtol=0, atol=1e-6) and not np.allclose(fi, fc, rtol=0.05)


def test_film_laws_in_later_runs_of_one_process(fmu):
    """The periodic solver keys a film law's stored orbit by a hash of the library's sources:
    taken at import, not from the folder the module was imported from, which simulate_fmu has
    deleted by the second run (that run's steps were all discarded: FileNotFoundError). Each
    run reaches its stop time; the finite law's second run repeats its first (which may have
    computed the orbit the second finds stored: the same orbit, its Newton converged from
    another start, ~1e-9 N apart in the forces)."""
    r = child(f"""
        import json
        from fmpy import simulate_fmu
        def run(law):
            r = simulate_fmu({str(fmu)!r}, stop_time=0.01, output_interval=1e-3,
                             output=["bearing.primary.force.x"],
                             start_values={{"model": "flexible", "solver.method": "periodic",
                                           **{{f"bearing.{{b}}.law": law for b in ("primary", "secondary", "eccentric")}}}})
            return float(r["time"][-1]), [float(v) for v in r["bearing.primary.force.x"]]
        print(json.dumps({{"short": run("short"), "finite": run("finite"), "again": run("finite")}}))
        """)
    out = last_json(r)
    assert [out[k][0] for k in ("short", "finite", "again")] == [0.01] * 3
    np.testing.assert_allclose(out["again"][1], out["finite"][1], rtol=1e-8, atol=1e-6)
    assert not np.allclose(out["finite"][1], out["short"][1], rtol=1e-3)


# ---------------------------------------------------------------------- GUID from the content
def test_guid_from_content(fmu, tmp_path):
    from fmpy import read_model_description

    guid = read_model_description(str(fmu)).guid
    again = build_one("CompressorDynamics", tmp_path / "again", force=True)
    assert read_model_description(str(again)).guid == guid
    with zipfile.ZipFile(fmu) as z:
        files = {n: z.read(n) for n in z.namelist()}
    md = files["modelDescription.xml"]
    assert content_guid(md, files) == guid  # the stored GUID is the content's
    changed = dict(files)
    name = next(n for n in files if n.endswith("/gas.py"))
    changed[name] = files[name] + b"\n"
    assert content_guid(md, changed) != guid
    assert content_guid(md.replace(b'guid="', b'guid="x'), files) == guid  # (the GUID itself is left out)


# ---------------------------------------------------------------------- the rewriting
def test_rewrite_imports_renames_absolute_imports_only():
    names = {"compressor_dynamics": "compressor_dynamics_0123", "fmu_support": "fmu_support_4567"}
    src = textwrap.dedent("""\
        \"\"\"compressor_dynamics in a docstring stays.\"\"\"
        import os, compressor_dynamics
        from compressor_dynamics.gas import (IdealCycle,
                                             CrankAngleTable)  # a comment
        from fmu_support import Facade
        from .gas import x
        import compressor_dynamics.simulation as sim
        path = "compressor_dynamics/data"
        def f():
            from compressor_dynamics import steady
        """)
    out = rewrite_imports(src, names)
    assert out.count("\n") == src.count("\n")  # line numbers unchanged
    tree = ast.parse(out)
    mods = [n.module for n in ast.walk(tree) if isinstance(n, ast.ImportFrom)]
    assert mods == ["compressor_dynamics_0123.gas", "fmu_support_4567", "gas", "compressor_dynamics_0123"]
    imports = [(a.name, a.asname) for n in ast.walk(tree) if isinstance(n, ast.Import) for a in n.names]
    assert ("compressor_dynamics_0123", "compressor_dynamics") in imports and ("os", None) in imports
    assert ("compressor_dynamics_0123.simulation", "sim") in imports
    assert '"compressor_dynamics/data"' in out and "compressor_dynamics in a docstring" in out
    assert "# a comment" in out
    with pytest.raises(ValueError, match="line:1: 'import compressor_dynamics.gas' cannot be renamed"):
        rewrite_imports("import compressor_dynamics.gas\n", names, "line")


# ---------------------------------------------------------------------- first run, without numba
NO_NUMBA = "import sys; sys.modules['numba'] = None  # import numba fails, as where it is not installed\n"


def test_without_numba_the_library_warns_once_and_runs_numpy():
    r = child(NO_NUMBA + textwrap.dedent("""
        import json, warnings
        warnings.simplefilter("default")
        from compressor_dynamics import parameters, simulation, gas
        P = parameters.preset("kurka2012")
        sim = simulation.Simulator(P, model="flexible", pressure=gas.IdealCycle(P))
        try:
            simulation.Simulator(P, model="flexible", pressure=gas.IdealCycle(P), solver="periodic")
            refused = None
        except ValueError as exc:
            refused = str(exc)
        print(json.dumps({"backend": sim.backend, "refused": refused}))
        """))
    out = last_json(r)
    assert out["backend"] == "numpy"
    assert "numba" in out["refused"]
    assert r.stderr.count("numba cannot be imported") == 1, r.stderr


def test_without_numba_the_fmu_warns_and_runs_and_periodic_is_a_clear_error(fmu):
    r = subprocess.run([sys.executable, "-c", NO_NUMBA + textwrap.dedent(f"""
        import json
        from fmpy import simulate_fmu
        msgs = []
        def log(env, name, status, category, message):
            msgs.append(message.decode())
        r = simulate_fmu({str(fmu)!r}, stop_time=0.002, output_interval=1e-3, logger=log, debug_logging=True,
                         start_values={{"model": "pinned", "pressure_source": "cycle"}},
                         output=["bearing.primary.force.x"])
        print(json.dumps({{"ok": bool(abs(r["bearing.primary.force.x"][-1]) > 0),
                           "warned": [m for m in msgs if "numba" in m]}}), flush=True)
        simulate_fmu({str(fmu)!r}, stop_time=0.002, output_interval=1e-3,
                     start_values={{"model": "flexible", "pressure_source": "cycle", "solver.method": "periodic"}})
        """)], capture_output=True, text=True, timeout=600, env=ENV, cwd=REPO)
    out = json.loads(r.stdout.strip().splitlines()[0])
    assert out["ok"] and len(out["warned"]) == 1 and "optional" in out["warned"][0], out
    assert "numba cannot be imported" not in r.stderr  # (once, through the FMI logger: not the library's warning too)
    assert r.returncode != 0  # pythonfmu 0.7 turns any failure of fmi2ExitInitializationMode into fmi2Fatal
    err = [ln for ln in r.stderr.splitlines() if "ERROR" in ln]
    assert len(err) == 1 and "fmi2ExitInitializationMode: solver.method 'periodic' needs" in err[0] \
        and "numba" in err[0], r.stderr[-2000:]


def test_first_compile_says_so_once(tmp_path):
    """From an empty kernel cache one line announces the compile; a second process loads the
    kernel from the cache and says nothing."""
    code = textwrap.dedent("""
        import numpy as np
        from compressor_dynamics.kernels import rigid
        a, b, out = np.array([1.0, 0, 0]), np.array([0, 1.0, 0]), np.zeros(3)
        rigid._cross(a, b, out); rigid._rot(2, 0.5, np.zeros((3, 3)))
        assert out[2] == 1.0
        """)
    env = {**ENV, "COMPRESSOR_DYNAMICS_CACHE": str(tmp_path / "cache")}
    cold, warm = child(code, env), child(code, env)
    notices = [ln for ln in cold.stderr.splitlines() if "compiling the numba kernels" in ln]
    assert len(notices) == 1 and "once" in notices[0] and "minutes" in notices[0], cold.stderr
    assert str(tmp_path / "cache") in notices[0]
    assert "compiling" not in warm.stderr, warm.stderr


def test_the_fmus_model_data_is_a_type_of_its_own_for_numba(fmu):
    """The host's library and an FMU's copy in one process: numba keys a named tuple argument by
    a fingerprint that carries its class name, so each copy's model data must have a class name
    of its own -- with a shared one, every kernel call of the copy loaded second took numba's
    slow dispatch path (docs/performance.md item 20)."""
    r = child(f"""
        import importlib, json, pathlib, sys, tempfile, zipfile
        from numba._dispatcher import compute_fingerprint
        from compressor_dynamics import gas, parameters, simulation
        d = pathlib.Path(tempfile.mkdtemp())
        zipfile.ZipFile({str(fmu)!r}).extractall(d)
        (name,) = [p.name for p in (d / "resources").iterdir() if p.name.startswith("compressor_dynamics_")]
        sys.path.insert(0, str(d / "resources"))
        fmu_lib = [importlib.import_module(name + m) for m in ("", ".gas", ".parameters", ".simulation")]
        prints = []
        for pkg, g, prm, sim in ((None, gas, parameters, simulation), fmu_lib):
            P = prm.preset()
            md = sim.Simulator(P, "flexible", "speed", g.IdealCycle(P)).compiled_model(sim.Inputs(speed=P.speed))[0]
            prints.append((type(md).__name__, compute_fingerprint(md)))
        print(json.dumps([[n, f.hex()] for n, f in prints]))
    """)
    (host_name, host_print), (fmu_name, fmu_print) = last_json(r)
    assert host_name != fmu_name and host_print != fmu_print, (host_name, fmu_name)
